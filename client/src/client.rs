//! The connection to hatnd: connect, borrow frames, wait, publish snapshots, follow restarts.

use std::time::{Duration, Instant};

use hatn_types::{
    Heartbeat, LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame, ServiceNames, service,
};
use std::sync::Arc;

use iceoryx2::port::ReceiveError;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::{Service, ipc, ipc_threadsafe};

use crate::frame::SharedSample;
use crate::freshness::{FrameStamps, judge, silent_for};
use crate::ports::{Opened, Ports, check_prefix, open_perception, open_ports};
use crate::{AgentRef, ClientConfig, ClientError, FrameRef, Freshness, SharedFrame, SnapshotLoan};
use hatn_types::clock::monotonic_ns;

pub(crate) type FrameSample<S> = Sample<S, PredictionFrame, ()>;

/// The newest frame's sample: owned, or shared once [`Client::share_held`] handed it out
/// (allocating only then, so a Rust planner's loop allocates nothing per frame).
enum Held<S: Service> {
    Own(FrameSample<S>),
    Shared(Arc<SharedSample<S>>),
}

impl<S: Service> Held<S> {
    fn sample(&self) -> &FrameSample<S> {
        match self {
            Held::Own(s) => s,
            Held::Shared(s) => &s.0,
        }
    }
}

/// Counters of what a client saw, for diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClientStats {
    pub frames_received: u64,
    pub heartbeats_received: u64,
    /// Daemon instances seen after the first (restarts).
    pub daemon_restarts: u64,
    /// Port rebuilds after an IPC error.
    pub reconnects: u64,
    /// Frames [`Client::wait_next`] found while staying awake after the daemon announced
    /// them ([`ClientConfig::spin_for_frame`]).
    pub frames_met_awake: u64,
}

/// A connection to `hatnd`, over iceoryx2's single-threaded `ipc` service by default (not
/// `Send`: use one per thread); [`ThreadSafeClient`] may move between threads.
pub struct Client<S: Service = ipc::Service> {
    config: ClientConfig,
    node: Node<S>,
    ports: Option<Ports<S>>,
    held: Option<Held<S>>,
    /// (instance, seq) of the last frame [`Client::wait_next`] returned.
    last_returned: Option<(u64, u64)>,
    /// The newest heartbeat received.
    heartbeat: Option<Heartbeat>,
    last_rebuild_try: Option<Instant>,
    cleaned_for_silence: bool,
    stats: ClientStats,
}

/// How long one poll sleeps while waiting, so heartbeats and restarts are noticed.
pub(crate) const WAIT_SLICE: Duration = Duration::from_millis(20);
/// Least time between two attempts to rebuild broken ports.
const REBUILD_INTERVAL: Duration = Duration::from_millis(100);

/// A [`Client`] over iceoryx2's `ipc_threadsafe` service (the same shared memory, ports
/// behind locks): `Send`, for callers that move it between threads (the Python binding).
pub type ThreadSafeClient = Client<ipc_threadsafe::Service>;

impl Client {
    /// Opens the daemon's services under `config.prefix`, waiting up to `config.timeout` for the
    /// daemon and for its first heartbeat. Fails with [`ClientError::IncompatibleLayout`] when
    /// the daemon speaks another wire layout.
    pub fn connect(config: &ClientConfig) -> Result<Self, ClientError> {
        Self::connect_on(config)
    }
}

impl<S: Service> Client<S> {
    /// [`Client::connect`] over the iceoryx2 service type `S`
    /// (`ThreadSafeClient::connect_on(&config)`).
    pub fn connect_on(config: &ClientConfig) -> Result<Self, ClientError> {
        check_prefix(&config.prefix)?;
        // iceoryx2 says only "internal error" to a process of another user than its files'.
        hatn_types::access::check()?;
        let node = NodeBuilder::new()
            // A library must not take the application's SIGINT/SIGTERM.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| ClientError::ipc("creating a node", e))?;
        // A crashed process leaves its ports behind; clear them before opening.
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::debug!(cleaned = cleaned.cleanups, "removed dead iceoryx2 nodes");
        }
        let start = Instant::now();
        let ports = loop {
            match open_ports(&node, &config.prefix)? {
                Opened::Yes(p) => break p,
                other if start.elapsed() >= config.timeout => {
                    return Err(other.error(&config.prefix, config.timeout));
                }
                _ => std::thread::sleep(WAIT_SLICE),
            }
        };
        let mut client = Self {
            config: config.clone(),
            node,
            ports: Some(ports),
            held: None,
            last_returned: None,
            heartbeat: None,
            last_rebuild_try: None,
            cleaned_for_silence: false,
            stats: ClientStats::default(),
        };
        while client.heartbeat.is_none() {
            client.pump_heartbeat();
            if client.heartbeat.is_some() {
                break;
            }
            if start.elapsed() >= config.timeout {
                return Err(ClientError::Timeout {
                    prefix: config.prefix.clone(),
                    waited: config.timeout,
                });
            }
            std::thread::sleep(WAIT_SLICE);
        }
        if let Some(hb) = client.heartbeat
            && hb.layout_version != LAYOUT_VERSION
        {
            return Err(ClientError::IncompatibleLayout {
                prefix: config.prefix.clone(),
                service: ServiceNames::new(&config.prefix).full(service::HEARTBEAT),
                ours: LAYOUT_VERSION,
            });
        }
        Ok(client)
    }

    pub fn config(&self) -> &ClientConfig {
        &self.config
    }

    pub fn stats(&self) -> ClientStats {
        self.stats
    }

    /// The newest heartbeat seen, if any.
    pub fn last_heartbeat(&self) -> Option<&Heartbeat> {
        self.heartbeat.as_ref()
    }

    /// The map of the daemon beating now: its id ([`Heartbeat::map_id`], 0 without a map) and
    /// how it is projected ([`Heartbeat::projection`], a [`hatn_types::projection_kind`]).
    pub fn map(&self) -> Option<(u64, u32)> {
        self.heartbeat.map(|h| (h.map_id, h.projection))
    }

    /// Whether the daemon beat within [`ClientConfig::heartbeat_timeout`].
    pub fn daemon_alive(&mut self) -> bool {
        self.pump_heartbeat();
        self.heartbeat
            .is_some_and(|h| silent_for(&h) <= self.config.heartbeat_timeout)
    }

    /// The newest frame, borrowed in place, or `None` before the first frame arrived. A daemon
    /// that is gone or restarting shows in the frame's [`Freshness`], not as an error; the only
    /// errors are those waiting cannot mend ([`ClientError::is_lasting`]).
    pub fn latest(&mut self) -> Result<Option<FrameRef<'_, S>>, ClientError> {
        self.pump()?;
        Ok(self.held_ref())
    }

    /// The newest prediction of one track, borrowed in place (errors as for
    /// [`Client::latest`]).
    pub fn get(&mut self, track_id: u32) -> Result<Option<AgentRef<'_>>, ClientError> {
        self.pump()?;
        let Some(frame) = self.held_ref() else {
            return Ok(None);
        };
        let freshness = frame.freshness;
        Ok(frame
            .sample
            .payload()
            .get(track_id)
            .map(|prediction| AgentRef {
                prediction,
                freshness,
            }))
    }

    /// Waits up to `timeout` for a frame newer than the last one this call returned.
    /// `Ok(None)` on time-out.
    ///
    /// While the daemon announces its frames, the wait stays runnable from the announcement
    /// to the frame (see [`ClientConfig::spin_for_frame`]).
    pub fn wait_next(&mut self, timeout: Duration) -> Result<Option<FrameRef<'_, S>>, ClientError>
    where
        Listener<S>: FileDescriptorBased,
    {
        let deadline = Instant::now() + timeout;
        let mut awake_until: Option<Instant> = None;
        loop {
            self.pump()?;
            let key = self.held.as_ref().map(|s| {
                let f = s.sample().payload();
                (f.instance, f.seq)
            });
            if key.is_some() && key != self.last_returned {
                self.last_returned = key;
                if awake_until.is_some() {
                    self.stats.frames_met_awake += 1;
                }
                return Ok(self.held_ref());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if awake_until.is_some_and(|until| now < until) {
                // Runnable, but behind the daemon's threads: when one of them finishes, this
                // CPU switches here instead of halting.
                std::thread::yield_now();
                continue;
            }
            awake_until = None;
            let slice = (deadline - now).min(WAIT_SLICE);
            match &self.ports {
                Some(p) => {
                    let mut announced = false;
                    // Woken by the daemon's notification, or after the slice (never unbounded:
                    // see hatn_types::wait).
                    let waited = hatn_types::wait::wait_events_with(&p.frame_events, slice, |id| {
                        announced |= id == service::frame_event::SOON;
                    });
                    if waited.is_err() {
                        self.break_ports("waiting for a frame");
                    } else if announced && !self.config.spin_for_frame.is_zero() {
                        awake_until = Some(Instant::now() + self.config.spin_for_frame);
                    }
                }
                None => std::thread::sleep(slice),
            }
        }
    }

    /// Copies `snapshot` into shared memory and publishes it; returns how many daemons got it.
    pub fn publish(&mut self, snapshot: &PerceptionSnapshot) -> Result<usize, ClientError> {
        let mut loan = self.loan_snapshot(snapshot.seq, snapshot.stamp_ns)?;
        // SAFETY: both point to a valid PerceptionSnapshot (plain old data) and do not overlap
        // (one is in this process's memory, the other a freshly loaned chunk).
        unsafe {
            std::ptr::copy_nonoverlapping(snapshot, &mut *loan as *mut PerceptionSnapshot, 1);
        }
        loan.send()
    }

    /// Loans an empty snapshot (this layout version, `seq`, `stamp_ns`) in shared memory, so the
    /// perception side writes its agents in place.
    pub fn loan_snapshot(
        &mut self,
        seq: u64,
        stamp_ns: u64,
    ) -> Result<SnapshotLoan<S>, ClientError> {
        self.ensure_ports()?;
        // The prefix is borrowed, never copied: publishing allocates nothing.
        let prefix = &self.config.prefix;
        let Some(ports) = self.ports.as_mut() else {
            return Err(ClientError::Timeout {
                prefix: prefix.clone(),
                waited: Duration::ZERO,
            });
        };
        if ports.perception.is_none() {
            ports.perception = Some(open_perception(&self.node, prefix)?);
        }
        let Some(perception) = ports.perception.as_ref() else {
            return Err(ClientError::ipc("opening perception", "not open"));
        };
        let mut sample = perception
            .publisher
            .loan_uninit()
            .map_err(|e| ClientError::ipc("loaning a snapshot", e))?;
        // SAFETY: the snapshot is ~5 KiB, so it is initialised in place, never on the stack;
        // placement_default initialises every field, after which assume_init is sound.
        let mut sample = unsafe {
            PerceptionSnapshot::placement_default(sample.payload_mut().as_mut_ptr());
            sample.assume_init()
        };
        sample.payload_mut().clear(seq, stamp_ns);
        Ok(SnapshotLoan {
            sample,
            notifier: Arc::clone(&perception.notifier),
            yield_after: self.config.yield_after_publish,
        })
    }

    /// The frame [`Client::latest`] or [`Client::wait_next`] returned last (the newest taken
    /// in), as an owned handle; `None` before the first frame. Takes nothing in.
    pub fn share_held(&mut self) -> Option<SharedFrame<S>> {
        let sample = match self.held.take()? {
            Held::Own(s) => Arc::new(SharedSample(s)),
            Held::Shared(s) => s,
        };
        self.held = Some(Held::Shared(Arc::clone(&sample)));
        let (freshness, age) = self.judge(sample.payload());
        Some(SharedFrame {
            sample,
            freshness,
            age,
        })
    }

    fn held_ref(&self) -> Option<FrameRef<'_, S>> {
        let sample = self.held.as_ref()?.sample();
        let (freshness, age) = self.judge(sample.payload());
        Some(FrameRef {
            sample,
            freshness,
            age,
        })
    }

    fn judge(&self, frame: &PredictionFrame) -> (Freshness, Option<Duration>) {
        judge(
            &self.config,
            self.heartbeat.as_ref(),
            FrameStamps::of(frame),
            monotonic_ns(),
        )
    }

    /// Takes in everything that arrived: the newest heartbeat and the newest frame. While the
    /// daemon is away (ports not open yet, services being recreated) that is nothing, and the
    /// frames' freshness says so; only what waiting cannot mend is an error.
    fn pump(&mut self) -> Result<(), ClientError> {
        match self.ensure_ports() {
            Ok(()) => {}
            Err(e) if e.is_lasting() => return Err(e),
            Err(_) => return Ok(()),
        }
        self.pump_heartbeat();
        let mut broke = false;
        let mut took = false;
        if let Some(p) = &self.ports {
            loop {
                match p.predictions.receive() {
                    Ok(Some(s)) => {
                        self.stats.frames_received += 1;
                        took = true;
                        // Replacing drops the older sample, returning it to the daemon.
                        self.held = Some(Held::Own(s));
                    }
                    Ok(None) => break,
                    // The caller still holds a shared frame, so the one just taken and it are
                    // all the daemon lends: serve that one, take the rest once the caller lets
                    // go. Only shared frames can be held past the limit; the ports are fine.
                    Err(ReceiveError::ExceedsMaxBorrows) if took => break,
                    Err(ReceiveError::ExceedsMaxBorrows) => return Err(ClientError::TooManyFrames),
                    Err(e) => {
                        tracing::debug!(error = ?e, "receiving a frame failed");
                        broke = true;
                        break;
                    }
                }
            }
        }
        if broke {
            self.break_ports("receiving a frame");
        }
        Ok(())
    }

    fn pump_heartbeat(&mut self) {
        let mut broke = false;
        if let Some(p) = &self.ports {
            loop {
                match p.heartbeat.receive() {
                    Ok(Some(s)) => {
                        let beat = *s.payload();
                        self.stats.heartbeats_received += 1;
                        if let Some(prev) = self.heartbeat
                            && prev.instance != beat.instance
                        {
                            self.stats.daemon_restarts += 1;
                            tracing::info!(
                                pid = beat.pid,
                                "hatnd restarted; following the new instance"
                            );
                        }
                        self.heartbeat = Some(beat);
                        self.cleaned_for_silence = false;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::debug!(error = ?e, "receiving a heartbeat failed");
                        broke = true;
                        break;
                    }
                }
            }
        }
        if broke {
            self.break_ports("receiving a heartbeat");
        }
        // A silent daemon may have died: clear its ports so a restarted one attaches cleanly.
        if !self.cleaned_for_silence
            && self
                .heartbeat
                .is_some_and(|h| silent_for(&h) > self.config.heartbeat_timeout)
        {
            self.cleaned_for_silence = true;
            let c = self.node.try_cleanup_dead_nodes();
            tracing::debug!(cleaned = c.cleanups, "hatnd silent; cleaned dead nodes");
        }
    }

    fn break_ports(&mut self, what: &str) {
        tracing::warn!("{what} failed; reconnecting to hatnd");
        self.ports = None;
    }

    /// Rebuilds the ports after an error, at most every [`REBUILD_INTERVAL`], without waiting.
    fn ensure_ports(&mut self) -> Result<(), ClientError> {
        if self.ports.is_some() {
            return Ok(());
        }
        if self
            .last_rebuild_try
            .is_some_and(|t| t.elapsed() < REBUILD_INTERVAL)
        {
            return Err(ClientError::Timeout {
                prefix: self.config.prefix.clone(),
                waited: Duration::ZERO,
            });
        }
        self.last_rebuild_try = Some(Instant::now());
        self.node.try_cleanup_dead_nodes();
        match open_ports(&self.node, &self.config.prefix)? {
            Opened::Yes(p) => {
                self.ports = Some(p);
                self.stats.reconnects += 1;
                Ok(())
            }
            other => Err(other.error(&self.config.prefix, Duration::ZERO)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_is_checked() {
        assert!(check_prefix("hatn").is_ok());
        assert!(check_prefix("test-1/x_y").is_ok());
        assert!(check_prefix("").is_err());
        assert!(check_prefix("a b").is_err());
    }

    #[test]
    fn connect_times_out_with_one_clear_line() {
        let cfg = ClientConfig {
            timeout: Duration::from_millis(100),
            ..ClientConfig::new(format!("hatn-client-unit-{}", std::process::id()))
        };
        let e = Client::connect(&cfg).err().unwrap();
        let line = e.to_string();
        assert!(line.contains("no hatnd answered"), "{line}");
        assert!(!line.contains('\n'));
    }
}
