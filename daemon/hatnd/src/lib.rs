//! The `hatnd` service: iceoryx2 in, engine tick, iceoryx2 out; config, lifecycle, health.
//!
//! Services of one deployment (prefix `P`, see [`hatn_types::service`]):
//! - `P/perception`: publish-subscribe of [`PerceptionSnapshot`], plus an event service of the
//!   same name that writers notify so the daemon wakes at once (it also polls every `poll_ms`);
//!   around the moment the next snapshot is due it stays runnable instead (`spin_for_input_ms`,
//!   see `pacing`).
//! - `P/predictions`: publish-subscribe of [`PredictionFrame`] with a history of one, so a
//!   client that connects or wakes late still borrows the newest frame in place (this is the
//!   latest-frame query: zero-copy, unlike a blackboard, whose reads copy), plus an event service
//!   notified after every frame and, unless `announce_frames = false`, shortly before it
//!   ([`hatn_types::service::frame_event`]).
//! - `P/heartbeat`: publish-subscribe of [`Heartbeat`], after every frame and every
//!   `heartbeat_ms` when idle; clients judge staleness and restarts by it.
//!
//! The service holds the loaded model but runs no network itself: it hands snapshots to the
//! [`Engine`] (with [`HatnPredictor`] under `--model`) and publishes what
//! it writes. Frames are written in place in the loaned shared-memory sample (~150 KiB, never
//! on the stack).

pub mod config;
mod pacing;
mod ports;
mod systemd;

use std::hash::{BuildHasher, Hasher};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hatn_types::service::frame_event;
use hatn_types::{Heartbeat, LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame, ServiceNames};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;

pub use config::{ServiceConfig, Settings};
pub use ports::{Ipc, MAX_CLIENTS, MAX_PERCEPTION_WRITERS};

/// The shared memory hatnd needs is not to be had: another hatnd serves the prefix, a service
/// is held by another wire layout or left corrupted, or iceoryx2's files are not accessible.
/// Somewhere in the chain of an error [`run`] returns, it tells these apart from faults of
/// hatnd itself (the `hatnd` binary exits 69, `EX_UNAVAILABLE`, on it, and 70 on the rest).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Unavailable(pub String);

fn unavailable(line: String) -> anyhow::Error {
    anyhow::Error::new(Unavailable(line))
}

/// Whether the shared memory was not to be had ([`Unavailable`]) anywhere in `e`'s chain.
pub fn is_unavailable(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<Unavailable>())
}

use hatn_engine::{ConstantVelocity, Engine, HatnPredictor, PathCv, Predictor, SnapshotRejection};
use hatn_geometry::map::Map;
use hatn_learned::LearnedModel;

/// Everything hatnd loads before it opens any IPC; a failure here is the one line it refuses
/// to start with.
pub struct Loaded {
    pub config: ServiceConfig,
    pub map: Option<Arc<Map>>,
    pub model: Option<Arc<LearnedModel>>,
}

/// Loads the map and checks the model directory.
pub fn load(config: ServiceConfig) -> anyhow::Result<Loaded> {
    let map = match &config.map {
        Some(path) => {
            let m = Map::load_with(path, config.projection.clone()).context("loading the map")?;
            tracing::info!(
                map = %m.name,
                map_id = %hatn_types::map_id_hex(m.id),
                projection = %m.projection,
                lanelets = m.lanelets.len(),
                paths = m.reference_paths.len(),
                "map loaded"
            );
            Some(Arc::new(m))
        }
        None => None,
    };
    let model = match &config.model {
        Some(dir) => {
            if map.is_none() {
                bail!(
                    "model {}: the learned model needs the map its scenes are built on (--map)",
                    dir.display()
                );
            }
            let m = LearnedModel::load(dir).with_context(|| format!("model {}", dir.display()))?;
            let e = &m.config.edn;
            let fallback = match (e.linear, e.linear_online) {
                (false, _) => String::from("none"),
                (true, false) => format!("fixed at {}", e.linear_blend),
                (true, true) => format!("learned online from {}", e.linear_blend),
            };
            tracing::info!(model = %dir.display(), adapt = ?config.adapt, linear_fallback = %fallback, "model loaded");
            Some(Arc::new(m))
        }
        None => None,
    };
    Ok(Loaded { config, map, model })
}

/// How [`run`] is stopped.
#[derive(Clone, Default)]
pub struct RunOptions {
    /// Install SIGINT/SIGTERM handling (the binary does; in-process users do not).
    pub handle_signals: bool,
    /// Set to stop the loop (checked at least every `poll_ms`).
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a run did, logged at shutdown.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    pub instance: u64,
    pub ticks: u64,
    pub rejected_snapshots: u64,
    pub rejected_agents: u64,
    pub unpublished_ticks: u64,
    /// Snapshots of a backlog taken into the histories without a frame of their own.
    pub skipped_snapshots: u64,
}

/// Serves until stopped: with a map, the route-aware [`PathCv`] (one mode per path inferred
/// online); without one, constant velocity.
pub fn run(loaded: Loaded, opts: RunOptions) -> anyhow::Result<RunSummary> {
    const THREAD: &str = "starting the engine's second thread";
    match (loaded.map.clone(), loaded.model.clone()) {
        (Some(map), Some(model)) => {
            let mut predictor = HatnPredictor::new(model, PathCv::default());
            if let Some(mekf) = loaded.config.adapt {
                predictor = predictor.with_adaptation(mekf);
            }
            let engine = Engine::new(loaded.config.engine, predictor, Some(map)).context(THREAD)?;
            serve(&loaded.config, engine, opts)
        }
        (Some(map), None) => {
            let engine =
                Engine::new(loaded.config.engine, PathCv::default(), Some(map)).context(THREAD)?;
            serve(&loaded.config, engine, opts)
        }
        (None, _) => {
            let engine = Engine::new(loaded.config.engine, ConstantVelocity::default(), None)
                .context(THREAD)?;
            serve(&loaded.config, engine, opts)
        }
    }
}

fn random_instance() -> u64 {
    // RandomState is seeded from the OS per process; mix in pid and time for good measure.
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    if let Ok(t) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(t.as_nanos());
    }
    h.finish() | 1
}

/// How often a service busy with back-to-back snapshots looks for a termination request.
const SIGNAL_LOOK_EVERY: Duration = Duration::from_millis(1);

/// Rate limit for warnings about bad input: the first few, then every 100th.
fn should_warn(count: u64) -> bool {
    count <= 5 || count.is_multiple_of(100)
}

/// Serves `engine` under `config.prefix` until a signal or `opts.stop`.
pub fn serve<P: Predictor>(
    config: &ServiceConfig,
    mut engine: Engine<P>,
    opts: RunOptions,
) -> anyhow::Result<RunSummary> {
    // iceoryx2 says only "internal error" to a process of another user than its files'.
    hatn_types::access::check().map_err(|e| unavailable(e.to_string()))?;
    let node = NodeBuilder::new()
        .signal_handling_mode(if opts.handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        })
        .create::<Ipc>()
        .map_err(|e| {
            unavailable(format!(
                "cannot create the iceoryx2 node (shared memory under iceoryx2's root, \
                 /tmp/iceoryx2 by default): {}",
                ports::words(&e)
            ))
        })?;
    // A killed hatnd or client leaves its ports in shared memory; remove them before opening.
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups + cleaned.failed_cleanups > 0 {
        tracing::info!(
            cleaned = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "removed resources of dead iceoryx2 nodes"
        );
    }
    let prefix = config.prefix.as_str();
    let ports = ports::open(&node, prefix)?;
    // Read before the first wait: the watchdog's deadline bounds every wait of the loop.
    let mut systemd = systemd::Systemd::from_env();
    let instance = random_instance();
    // The machine's monotonic clock, which every client reads too (hatn_types::clock).
    let clock_ns = hatn_types::clock::monotonic_ns;
    // Used when no shared-memory frame can be loaned, so the histories still advance.
    // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
    let mut scratch: Box<PredictionFrame> = unsafe { Box::new_zeroed().assume_init() };

    tracing::info!(
        prefix,
        predictor = engine.predictor().name(),
        map = engine.map().map(|m| m.name.as_str()).unwrap_or("none"),
        map_id = %hatn_types::map_id_hex(engine.map().map_or(0, |m| m.id)),
        threads = engine.config().threads,
        layout = LAYOUT_VERSION,
        pid = std::process::id(),
        perception = %ServiceNames::new(prefix).full(hatn_types::service::PERCEPTION),
        predictions = %ServiceNames::new(prefix).full(hatn_types::service::PREDICTIONS),
        "hatnd serving"
    );

    let heartbeat_every = Duration::from_millis(config.heartbeat_ms);
    let poll = Duration::from_millis(config.poll_ms);
    let cleanup_every = Duration::from_secs_f64(config.cleanup_every_s);
    let mut next_cleanup = Instant::now() + cleanup_every;
    let mut hb_seq = 0u64;
    let mut last_source_seq = 0u64;
    let mut summary = RunSummary {
        instance,
        ..RunSummary::default()
    };
    let mut ipc_errors = 0u64;

    // Looked up once: each `process::id()` is a system call.
    let pid = std::process::id();
    // What frame the served coordinates are in, for clients to check.
    let (map_id, projection) = engine
        .map()
        .map_or((0, hatn_types::projection_kind::NONE), |m| {
            (m.id, m.projection.kind())
        });
    let mut send_heartbeat = |engine: &Engine<P>, last_source_seq: u64, skipped: u64| {
        hb_seq += 1;
        let s = engine.stats();
        let beat = Heartbeat {
            layout_version: LAYOUT_VERSION,
            pid,
            instance,
            seq: hb_seq,
            stamp_ns: clock_ns(),
            ticks: s.ticks,
            rejected_snapshots: s.rejected_snapshots,
            rejected_agents: s.rejected_agents,
            last_source_seq,
            skipped_snapshots: skipped,
            duplicate_snapshots: s.duplicate_snapshots,
            tracked_agents: engine.tracks().active() as u32,
            projection,
            map_id,
        };
        if let Err(e) = ports.heartbeat.send_copy(beat) {
            tracing::warn!(error = ?e, "sending a heartbeat failed");
        }
    };
    send_heartbeat(&engine, 0, 0);
    let mut next_heartbeat = Instant::now() + heartbeat_every;
    // Every port is open and the first heartbeat is out: clients can connect.
    systemd.ready(&format!("serving prefix {prefix}"));
    // When the loop last found the input queue empty: whatever it takes later has waited at
    // most since then (the bound each frame carries as `input_wait_ns`).
    let mut last_empty = Instant::now();
    let mut pacing = pacing::Pacing::new(config.spin_for_input);

    // Looking for a termination request takes iceoryx2's process-wide signal lock (about 3 µs
    // here, on the way from one frame to the next snapshot): while snapshots keep coming it is
    // looked at once per millisecond, else on every turn (a signal also ends the wait early).
    let mut next_signal_look = Instant::now();
    let mut took_snapshot = false;
    loop {
        let now = Instant::now();
        if !took_snapshot || now >= next_signal_look {
            next_signal_look = now + SIGNAL_LOOK_EVERY;
            match node.wait(Duration::ZERO) {
                Err(NodeWaitFailure::TerminationRequest) => {
                    tracing::info!("termination requested");
                    break;
                }
                // Another signal interrupted the (zero) sleep: nothing to stop for.
                Err(NodeWaitFailure::Interrupt) | Ok(()) => {}
            }
        }
        if opts
            .stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
        {
            break;
        }
        let mut wait = next_heartbeat.saturating_duration_since(now).min(poll);
        if let Some(ping) = systemd.next_ping() {
            wait = wait.min(ping.saturating_duration_since(now));
        }
        let mut polled_in = false;
        if let Some((from, until)) = pacing.window() {
            if now < from {
                wait = wait.min(from - now);
            } else if now < until {
                polled_in = poll_for_input(&ports, until.min(now + wait));
                wait = Duration::ZERO;
            }
        }
        // A snapshot found by polling is taken at once: its notification is drained by the
        // next wait (which then returns at once, after the frame, not before it).
        // Bounded: a writer that never notifies is still served within `poll_ms`, and
        // heartbeats keep their period while no perception arrives.
        // On time (see hatn_types::wait): a wait for a snapshot due must end before it lands.
        if !polled_in && let Err(e) = hatn_types::wait::wait_events(&ports.perception_events, wait)
        {
            // Interrupted by a signal, or the event side broke: the poll still serves input.
            tracing::debug!(error = ?e, "waiting for perception wake-ups failed");
            std::thread::sleep(wait.min(Duration::from_millis(1)));
        }
        // Everything queued: the newest snapshot is answered, older ones (a backlog after a
        // stall) only feed the histories, so no frame answers stale input.
        let mut newest = None;
        loop {
            match ports.perception.receive() {
                Ok(Some(sample)) => {
                    if let Some(older) = newest.replace(sample) {
                        summary.skipped_snapshots += 1;
                        let _ = engine.observe(older.payload());
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    ipc_errors += 1;
                    if should_warn(ipc_errors) {
                        tracing::warn!(error = ?e, "receiving a snapshot failed");
                    }
                    break;
                }
            }
        }
        took_snapshot = newest.is_some();
        let taken = Instant::now();
        let input_wait = taken - last_empty;
        last_empty = taken;
        if let Some(sample) = newest {
            pacing.arrived(taken);
            let snapshot: &PerceptionSnapshot = sample.payload();
            let published = tick_and_publish(
                &mut engine,
                &Output {
                    ports: &ports,
                    instance,
                    map_id,
                    announce: config.announce_frames,
                    clock_ns: &clock_ns,
                },
                snapshot,
                &mut scratch,
                Received {
                    at: taken,
                    waited: input_wait,
                },
            );
            match published {
                Ok(Some(p)) => {
                    last_source_seq = snapshot.seq;
                    if !p {
                        summary.unpublished_ticks += 1;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    ipc_errors += 1;
                    if should_warn(ipc_errors) {
                        tracing::warn!("{e:#}");
                    }
                }
            }
            drop(sample);
            send_heartbeat(&engine, last_source_seq, summary.skipped_snapshots);
            next_heartbeat = Instant::now() + heartbeat_every;
        }
        let now = Instant::now();
        // From the loop itself: a loop that stops turning stops the pings.
        systemd.ping(now);
        if now >= next_heartbeat {
            send_heartbeat(&engine, last_source_seq, summary.skipped_snapshots);
            next_heartbeat = now + heartbeat_every;
        }
        if now >= next_cleanup {
            // Dead clients hold samples and port slots until their nodes are removed.
            let c = node.try_cleanup_dead_nodes();
            if c.cleanups > 0 {
                tracing::info!(cleaned = c.cleanups, "removed resources of dead clients");
            }
            next_cleanup = now + cleanup_every;
        }
    }
    systemd.stopping();
    let s = engine.stats();
    summary.ticks = s.ticks;
    summary.rejected_snapshots = s.rejected_snapshots;
    summary.rejected_agents = s.rejected_agents;
    tracing::info!(
        ticks = s.ticks,
        rejected_snapshots = s.rejected_snapshots,
        rejected_agents = s.rejected_agents,
        skipped_snapshots = summary.skipped_snapshots,
        duplicate_snapshots = s.duplicate_snapshots,
        clock_resets = s.clock_resets,
        track_restarts = s.track_restarts,
        "hatnd stopped"
    );
    Ok(summary)
}

/// Stays runnable until a snapshot is queued or `until`, giving the CPU to anything else
/// runnable between looks: a snapshot that lands meanwhile is taken without a wake-up.
/// Returns whether one is queued.
fn poll_for_input(ports: &ports::Ports, until: Instant) -> bool {
    while Instant::now() < until {
        match ports.perception.has_samples() {
            Ok(true) => return true,
            Ok(false) => {}
            // Left to the receive that follows.
            Err(_) => return false,
        }
        std::thread::yield_now();
    }
    false
}

/// Where and how the service publishes its frames.
#[derive(Clone, Copy)]
struct Output<'a> {
    ports: &'a ports::Ports,
    /// This run's instance id, in every frame.
    instance: u64,
    /// The map's identity, in every frame.
    map_id: u64,
    /// Whether frames are announced before they are published (`announce_frames`).
    announce: bool,
    clock_ns: &'a dyn Fn() -> u64,
}

/// When the service took a snapshot out of its queue, and how long it may have waited there.
#[derive(Debug, Clone, Copy)]
struct Received {
    at: Instant,
    waited: Duration,
}

/// Runs one tick into a loaned frame and publishes it. `Ok(Some(true))`: published;
/// `Ok(Some(false))`: ticked into the scratch frame (no sample could be loaned);
/// `Ok(None)`: the snapshot was rejected.
fn tick_and_publish<P: Predictor>(
    engine: &mut Engine<P>,
    output: &Output<'_>,
    snapshot: &PerceptionSnapshot,
    scratch: &mut PredictionFrame,
    received: Received,
) -> anyhow::Result<Option<bool>> {
    let Output {
        ports,
        instance,
        map_id,
        announce,
        clock_ns,
    } = *output;
    let loaned = ports.predictions.loan_uninit();
    let mut sample = match loaned {
        Ok(mut s) => {
            // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only), so
            // zeroing the loaned memory in place initialises it fully.
            unsafe {
                std::ptr::write_bytes(s.payload_mut().as_mut_ptr(), 0, 1);
                Some(s.assume_init())
            }
        }
        Err(e) => {
            tracing::warn!(error = ?e, "no frame could be loaned; ticking without publishing");
            None
        }
    };
    let out: &mut PredictionFrame = match sample.as_mut() {
        Some(s) => s.payload_mut(),
        None => scratch,
    };
    let soon = || {
        if announce {
            // Best effort: a lost announcement only means the reader wakes on the frame.
            let _ = ports
                .frame_events
                .notify_with_custom_event_id(EventId::new(frame_event::SOON));
        }
    };
    let report = match engine.tick_announcing(snapshot, out, &soon) {
        Ok(r) => r,
        Err(SnapshotRejection::Duplicate { stamp_ns }) => {
            // A stalled perception republishing: nothing new to answer.
            tracing::debug!(seq = snapshot.seq, stamp_ns, "duplicate snapshot skipped");
            return Ok(None);
        }
        Err(rejection) => {
            let n = engine.stats().rejected_snapshots;
            if should_warn(n) {
                tracing::warn!(
                    seq = snapshot.seq,
                    rejected_snapshots = n,
                    "snapshot skipped: {rejection}"
                );
            }
            return Ok(None);
        }
    };
    out.instance = instance;
    out.map_id = map_id;
    let t_send = Instant::now();
    out.compute_ns = (t_send - received.at).as_nanos() as u64;
    out.input_wait_ns = received.waited.as_nanos() as u64;
    out.published_ns = clock_ns();
    let seq = out.seq;
    let Some(sample) = sample else {
        return Ok(Some(false));
    };
    sample
        .send()
        .map_err(|e| anyhow::anyhow!("publishing frame {seq} failed: {}", ports::words(&e)))?;
    let _ = ports
        .frame_events
        .notify_with_custom_event_id(EventId::new(frame_event::PUBLISHED));
    tracing::debug!(
        seq,
        source_seq = snapshot.seq,
        agents = report.agents,
        rejected = report.rejected,
        tracked = report.tracked,
        validate_us = report.validate_ns as f64 / 1e3,
        history_us = report.history_ns as f64 / 1e3,
        predict_us = report.predict_ns as f64 / 1e3,
        publish_us = t_send.elapsed().as_nanos() as f64 / 1e3,
        "tick"
    );
    if report.rejected > 0 {
        tracing::debug!(seq, rejected = report.rejected, "agents rejected");
    }
    Ok(Some(true))
}
