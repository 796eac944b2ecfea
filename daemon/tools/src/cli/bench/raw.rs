//! The floor of the IPC measurement: a raw iceoryx2 ping-pong with the payload types and the
//! mechanism hatnd's ports use (publish-subscribe plus an event notification each way), against
//! an echo child process (`hatn bench --serve-pong PREFIX`).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use hatn_types::{LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame, ServiceNames};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::ipc::{Ipc, Round, START_TIMEOUT, TICK_NS};
use crate::cli::daemon::ChildDaemon;

/// The raw services' names under a prefix: snapshots go out on `ping`, frames come back on
/// `pong`, each a publish-subscribe service plus an event service of the same name.
const PING: &str = "raw-ping";
const PONG: &str = "raw-pong";
/// The seq of the snapshot that stops the echo.
const STOP_SEQ: u64 = u64::MAX;
/// Seqs of the handshake snapshots, far from the measured ones (1, 2, ...).
const HELLO_SEQ: u64 = 1 << 62;
/// The echo stops when no snapshot arrived for this long (its parent is gone or stuck).
const ECHO_IDLE_LIMIT: Duration = Duration::from_secs(5);
/// Longest sleep of the echo between looks at its input, its parent and signals.
const ECHO_POLL: Duration = Duration::from_millis(100);

/// One side of the raw ping-pong: publishes `Out` and notifies, waits for and receives `In`.
struct RawPorts<
    In: ZeroCopySend + std::fmt::Debug + 'static,
    Out: ZeroCopySend + std::fmt::Debug + 'static,
> {
    publisher: Publisher<Ipc, Out, ()>,
    notifier: Notifier<Ipc>,
    subscriber: Subscriber<Ipc, In, ()>,
    listener: Listener<Ipc>,
}

fn service_name(prefix: &str, leaf: &str) -> anyhow::Result<ServiceName> {
    let full = ServiceNames::new(prefix).full(leaf);
    ServiceName::new(&full).map_err(|e| anyhow!("invalid service name '{full}': {e:?}"))
}

/// Sized as hatnd sizes its services: perception keeps no history and buffers 8, predictions
/// keep the newest (history 1) and buffer 2; safe overflow everywhere. Both sides open them
/// with the same settings.
fn raw_pubsub<T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<Ipc>,
    prefix: &str,
    leaf: &str,
    history: usize,
    buffer: usize,
) -> anyhow::Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>> {
    node.service_builder(&service_name(prefix, leaf)?)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow!("opening or creating '{prefix}/{leaf}': {e:?}"))
}

fn raw_event(
    node: &Node<Ipc>,
    prefix: &str,
    leaf: &str,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>> {
    node.service_builder(&service_name(prefix, leaf)?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .open_or_create()
        .map_err(|e| anyhow!("opening or creating event '{prefix}/{leaf}': {e:?}"))
}

impl<In: ZeroCopySend + std::fmt::Debug + 'static, Out: ZeroCopySend + std::fmt::Debug + 'static>
    RawPorts<In, Out>
{
    fn open(
        node: &Node<Ipc>,
        prefix: &str,
        (in_leaf, in_history, in_buffer): (&str, usize, usize),
        (out_leaf, out_history, out_buffer): (&str, usize, usize),
    ) -> anyhow::Result<Self> {
        let input = raw_pubsub::<In>(node, prefix, in_leaf, in_history, in_buffer)?;
        let output = raw_pubsub::<Out>(node, prefix, out_leaf, out_history, out_buffer)?;
        let publisher = output
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| anyhow!("creating the publisher of '{prefix}/{out_leaf}': {e:?}"))?;
        let subscriber = input
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("creating the subscriber of '{prefix}/{in_leaf}': {e:?}"))?;
        let notifier = raw_event(node, prefix, out_leaf)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("creating the notifier of '{prefix}/{out_leaf}': {e:?}"))?;
        let listener = raw_event(node, prefix, in_leaf)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("creating the listener of '{prefix}/{in_leaf}': {e:?}"))?;
        Ok(Self {
            publisher,
            notifier,
            subscriber,
            listener,
        })
    }
}

const PING_SIZE: (&str, usize, usize) = (PING, 0, 8);
const PONG_SIZE: (&str, usize, usize) = (PONG, 1, 2);

/// The ping side of the raw iceoryx2 floor: publishes snapshots to an echo process
/// (`hatn bench --serve-pong PREFIX`, see [`serve_pong`]) and waits for the frames it returns.
/// Stops the echo on drop.
pub struct RawPing {
    ports: RawPorts<PredictionFrame, PerceptionSnapshot>,
    seq: u64,
    echo: ChildDaemon,
    finished: bool,
    /// How long the echo works before each answer.
    hold: Duration,
    // Last: the ports must go before their node.
    _node: Node<Ipc>,
}

impl RawPing {
    /// Creates the services under `prefix`, starts `exe bench --serve-pong PREFIX` (a `hatn`
    /// binary) and waits until it answers.
    pub fn start(exe: &Path, prefix: &str) -> anyhow::Result<Self> {
        Self::start_holding(exe, prefix, Duration::ZERO)
    }

    /// [`RawPing::start`] with an echo that works (spins) for `hold` before each answer.
    pub fn start_holding(exe: &Path, prefix: &str, hold: Duration) -> anyhow::Result<Self> {
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let node = NodeBuilder::new()
            // A measurement must not take the application's SIGINT/SIGTERM.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("creating an iceoryx2 node: {e:?}"))?;
        // Created before the echo starts, so the two never race to create them.
        let ports = RawPorts::open(&node, prefix, PONG_SIZE, PING_SIZE)?;
        let mut cmd = Command::new(exe);
        cmd.args(["bench", "--serve-pong", prefix])
            .arg(format!("--serve-pong-hold-ns={}", hold.as_nanos()));
        crate::cli::daemon::exit_with_parent(&mut cmd);
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the echo {} bench --serve-pong", exe.display()))?;
        let mut ping = Self {
            ports,
            seq: 0,
            echo: ChildDaemon::adopt(child),
            finished: false,
            hold,
            _node: node,
        };
        ping.handshake()?;
        Ok(ping)
    }

    /// Sends hellos until one is answered: a snapshot sent before the echo's subscriber exists
    /// is lost (no history).
    fn handshake(&mut self) -> anyhow::Result<()> {
        let start = Instant::now();
        let mut i = 0;
        loop {
            if let Some(st) = self.echo.exited() {
                bail!("the echo process exited ({st}) before answering");
            }
            if start.elapsed() >= START_TIMEOUT {
                bail!("the echo process did not answer within {START_TIMEOUT:?}");
            }
            let seq = HELLO_SEQ + i;
            i += 1;
            self.send(seq, &mut |_, _| {})?;
            // Each answer takes the echo's hold: a hello answered after the next was sent would
            // never match.
            if self
                .answer(seq, Instant::now() + Duration::from_millis(50) + self.hold)?
                .is_some()
            {
                return Ok(());
            }
        }
    }

    fn send(
        &self,
        seq: u64,
        fill: &mut dyn FnMut(u64, &mut PerceptionSnapshot),
    ) -> anyhow::Result<Instant> {
        let mut sample = self
            .ports
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a snapshot: {e:?}"))?;
        // SAFETY: the snapshot is ~5 KiB, so it is initialised in place, never on the stack;
        // placement_default initialises every field, after which assume_init is sound.
        let mut sample = unsafe {
            PerceptionSnapshot::placement_default(sample.payload_mut().as_mut_ptr());
            sample.assume_init()
        };
        sample.payload_mut().clear(seq, seq.saturating_mul(TICK_NS));
        fill(seq, sample.payload_mut());
        let sent = Instant::now();
        sample
            .send()
            .map_err(|e| anyhow!("publishing a snapshot: {e:?}"))?;
        self.ports
            .notifier
            .notify()
            .map_err(|e| anyhow!("notifying the echo: {e:?}"))?;
        Ok(sent)
    }

    /// Waits until `deadline` for the frame answering snapshot `seq`: when it was seen and its
    /// `compute_ns`; `None` on time-out. Older answers are skipped.
    fn answer(&self, seq: u64, deadline: Instant) -> anyhow::Result<Option<(Instant, u64)>> {
        loop {
            while let Some(s) = self
                .ports
                .subscriber
                .receive()
                .map_err(|e| anyhow!("receiving a frame: {e:?}"))?
            {
                if s.payload().source_seq == seq {
                    return Ok(Some((Instant::now(), s.payload().compute_ns)));
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Woken by the echo's notification; bounded (see hatn_types::wait).
            hatn_types::wait::wait_events(&self.ports.listener, left.min(ECHO_POLL))
                .map_err(|e| anyhow!("waiting for a frame: {e:?}"))?;
        }
    }

    /// Fills the next snapshot (k = 1, 2, ...) in place, publishes it and waits for its echo.
    /// `compute_ns` of the result is the echo's own time.
    pub fn round_trip(
        &mut self,
        fill: &mut dyn FnMut(u64, &mut PerceptionSnapshot),
        timeout: Duration,
    ) -> anyhow::Result<Round> {
        self.seq += 1;
        let k = self.seq;
        let sent = self.send(k, fill)?;
        match self.answer(k, sent + timeout)? {
            Some((seen, compute_ns)) => Ok(Round {
                latency: seen - sent,
                compute_ns,
                outbound_ns: 0,
            }),
            None => match self.echo.exited() {
                Some(st) => bail!("the echo process exited ({st})"),
                None => bail!("the echo did not answer snapshot {k} within {timeout:?}"),
            },
        }
    }

    /// Stops the echo (a stop snapshot, then SIGTERM/SIGKILL if it lingers); fails when it did
    /// not exit cleanly.
    pub fn finish(mut self) -> anyhow::Result<()> {
        match self.shut_down() {
            Some(st) if st.success() => Ok(()),
            Some(st) => bail!("the echo process did not stop cleanly ({st})"),
            None => bail!("the echo process could not be reaped"),
        }
    }

    fn shut_down(&mut self) -> Option<std::process::ExitStatus> {
        self.finished = true;
        if self.echo.exited().is_none() {
            // Best effort: a lost stop only means SIGTERM below.
            let _ = self.send(STOP_SEQ, &mut |_, _| {});
            if let Some(st) = self.echo.wait_exit(Duration::from_secs(2)) {
                return Some(st);
            }
        }
        self.echo.stop()
    }
}

impl Drop for RawPing {
    fn drop(&mut self) {
        if !self.finished {
            self.shut_down();
        }
    }
}

/// The parent's pid, to notice it going away (the echo is then re-parented).
fn parent_pid() -> i32 {
    // SAFETY: getppid(2) has no preconditions and cannot fail.
    unsafe { libc::getppid() }
}

/// The echo of the raw floor (`hatn bench --serve-pong PREFIX`): answers the newest snapshot
/// with a frame carrying its seq as `source_seq`, as hatnd's loop does, until a stop snapshot,
/// SIGINT/SIGTERM, its parent going away, or [`ECHO_IDLE_LIMIT`] without input.
pub fn serve_pong(prefix: &str, hold: Duration) -> anyhow::Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let parent = parent_pid();
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Ipc>()
        .map_err(|e| anyhow!("creating an iceoryx2 node: {e:?}"))?;
    let ports: RawPorts<PerceptionSnapshot, PredictionFrame> =
        RawPorts::open(&node, prefix, PING_SIZE, PONG_SIZE)?;
    let mut last_input = Instant::now();
    let mut seq = 0u64;
    loop {
        match node.wait(Duration::ZERO) {
            Err(NodeWaitFailure::TerminationRequest) => return Ok(()),
            Err(NodeWaitFailure::Interrupt) | Ok(()) => {}
        }
        if parent_pid() != parent || last_input.elapsed() >= ECHO_IDLE_LIMIT {
            return Ok(());
        }
        if hatn_types::wait::wait_events(&ports.listener, ECHO_POLL).is_err() {
            // Interrupted by a signal: look at the input anyway, as hatnd does.
            std::thread::sleep(Duration::from_millis(1));
        }
        let mut newest = None;
        while let Some(s) = ports
            .subscriber
            .receive()
            .map_err(|e| anyhow!("receiving a snapshot: {e:?}"))?
        {
            newest = Some(s);
        }
        let taken = Instant::now();
        let Some(snapshot) = newest else {
            continue;
        };
        last_input = taken;
        let (source_seq, stamp_ns) = (snapshot.payload().seq, snapshot.payload().stamp_ns);
        if source_seq == STOP_SEQ {
            return Ok(());
        }
        // Busy, as a daemon computing its tick is (a sleep would idle the CPU instead).
        while taken.elapsed() < hold {
            std::hint::spin_loop();
        }
        let mut frame = ports
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a frame: {e:?}"))?;
        // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only), so
        // zeroing the loaned memory in place (as hatnd does) initialises it fully.
        let mut frame = unsafe {
            std::ptr::write_bytes(frame.payload_mut().as_mut_ptr(), 0, 1);
            frame.assume_init()
        };
        seq += 1;
        let f = frame.payload_mut();
        f.layout_version = LAYOUT_VERSION;
        f.seq = seq;
        f.source_seq = source_seq;
        f.stamp_ns = stamp_ns;
        f.published_ns = hatn_types::clock::monotonic_ns();
        f.compute_ns = u64::try_from(taken.elapsed().as_nanos()).unwrap_or(u64::MAX);
        frame
            .send()
            .map_err(|e| anyhow!("publishing a frame: {e:?}"))?;
        // A lost wake-up only delays the answer to the ping's next look.
        let _ = ports.notifier.notify();
        drop(snapshot);
    }
}
