//! The cross-process IPC cost of a tick: a perception client publishes a snapshot to a real
//! hatnd child process, a second client (the planner) waits for the frame answering it. What
//! the planner sees beyond the daemon's own compute time is the IPC overhead; beside it, the
//! floor: a raw iceoryx2 ping-pong with the same payload types and the same mechanism
//! (publish-subscribe plus an event notification each way) against an echo process
//! ([`super::raw`]).

use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hatn_client::{Client, ClientConfig};
use hatn_types::PerceptionSnapshot;
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;

use super::raw::RawPing;
use crate::cli::daemon::{ChildDaemon, start_daemon};

pub(super) type Ipc = ipc::Service;

pub use super::traffic::TICK_NS;
/// Round trips before measuring: hatnd's histories fill (T_H steps) and its model, caches and
/// the shared-memory pages are warm.
pub const WARMUP_ROUNDS: usize = 30;
/// Longest wait for one answer before the measurement fails.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest wait for hatnd or the echo to start answering.
pub(super) const START_TIMEOUT: Duration = Duration::from_secs(20);

/// What [`measure_ipc`] measures against.
pub struct IpcOptions<'a> {
    /// hatnd `--map`.
    pub map: Option<&'a Path>,
    /// hatnd `--model` (a model directory).
    pub model: Option<&'a Path>,
    /// hatnd `--adapt`.
    pub adapt: bool,
    /// Measured round trips (after [`WARMUP_ROUNDS`]), through hatnd and through the floor each.
    pub rounds: usize,
    /// Rounds start this far apart, as perception publishes (zero: each right after the last
    /// answer).
    pub period: Duration,
    /// Writes snapshot number k (k = 1, 2, ...; stamps must increase: use k * [`TICK_NS`]).
    pub fill: &'a mut dyn FnMut(u64, &mut PerceptionSnapshot),
}

/// What [`measure_ipc`] measured, microseconds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct IpcReport {
    pub rounds: usize,
    /// Client-visible: publish -> the frame answering it seen by the second client.
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    /// The frames' `compute_ns` (hatnd from taking the snapshot to publishing the frame).
    pub compute_p50_us: f64,
    pub compute_p99_us: f64,
    /// Per round: latency minus that frame's `compute_ns`.
    pub overhead_p50_us: f64,
    pub overhead_p99_us: f64,
    /// The overhead's legs: publish to hatnd taking the snapshot (`inbound`), and the frame's
    /// `published_ns` to the planner seeing it (`outbound`). hatnd expects each snapshot (its
    /// `spin_for_input_ms`), and announces each frame.
    pub inbound_p50_us: f64,
    pub inbound_p99_us: f64,
    pub outbound_p50_us: f64,
    pub outbound_p99_us: f64,
    /// Of the measured rounds, those whose frame the planner met awake after hatnd announced
    /// it (`hatn_types::service::frame_event::SOON`).
    pub frames_met_awake: u64,
    /// The same through a plain hatnd, as before either existed (`--announce-frames false
    /// --spin-for-input-ms 0`): it sleeps until each snapshot's notification, the planner until
    /// each frame's.
    pub plain_latency_p50_us: f64,
    pub plain_latency_p99_us: f64,
    pub plain_compute_p50_us: f64,
    pub plain_overhead_p50_us: f64,
    pub plain_overhead_p99_us: f64,
    pub plain_inbound_p50_us: f64,
    pub plain_inbound_p99_us: f64,
    pub plain_outbound_p50_us: f64,
    pub plain_outbound_p99_us: f64,
    /// `--ipc-period-ms`: how far apart rounds started (zero: back to back).
    pub period_ms: f64,
    /// The floor, comparable to the overhead: a raw iceoryx2 round trip with the same payload
    /// types against an echo process, minus the echo's own time from taking the snapshot to
    /// publishing the frame (loaning and zeroing it, as hatnd does inside `compute_ns`).
    pub raw_iceoryx2_p50_us: f64,
    pub raw_iceoryx2_p99_us: f64,
    /// The same floor with an echo busy for `echo_hold_us` (hatnd's median compute) before
    /// each answer, so the waiting client sleeps as long as it does on hatnd.
    pub raw_iceoryx2_held_p50_us: f64,
    pub raw_iceoryx2_held_p99_us: f64,
    pub echo_hold_us: f64,
    /// How hatnd was started (the hatnd binary, or `hatn` in daemon mode).
    pub daemon: String,
}

/// One round trip: publish to the answer seen, and the answering side's own time in it.
#[derive(Debug, Clone, Copy)]
pub struct Round {
    pub latency: Duration,
    /// The frame's `compute_ns`.
    pub compute_ns: u64,
    /// From the frame's `published_ns` to the frame seen (both on the machine's monotonic
    /// clock); zero where the answer carries no publication stamp.
    pub outbound_ns: u64,
}

/// A service prefix no other run (or measurement of this run) uses.
fn unique_prefix() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "hatn-bench-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Starts hatnd (and then the echo) as child processes, measures `opts.rounds` round trips
/// through each, and stops both children, on errors too.
pub fn measure_ipc(opts: IpcOptions<'_>) -> anyhow::Result<IpcReport> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if opts.rounds == 0 {
        bail!("the IPC measurement needs at least one round");
    }
    let prefix = unique_prefix();
    let mut opts = opts;
    let (hatnd, how) = through_hatnd(&format!("{prefix}-a"), &mut opts, true)?;
    // As deployed before either existed: hatnd sleeps until the snapshot, the planner until
    // the frame.
    let (plain, _) = through_hatnd(&format!("{prefix}-u"), &mut opts, false)?;

    let exe = std::env::current_exe().context("finding the current executable")?;
    let raw = raw_floor(&exe, &prefix, "raw", Duration::ZERO, &mut opts)?;
    // The same echo, busy for hatnd's median compute before it answers: the waiting side then
    // sleeps as long as it does on hatnd, and on a virtual machine an idle vCPU's wake-up
    // costs far more than the transport (that cost is the platform's, not hatnd's).
    let hold = Duration::from_nanos(hatnd.compute.value_at_quantile(0.5));
    let held = raw_floor(&exe, &prefix, "held", hold, &mut opts)?;

    let us = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e3;
    Ok(IpcReport {
        rounds: opts.rounds,
        latency_p50_us: us(&hatnd.latency, 0.5),
        latency_p99_us: us(&hatnd.latency, 0.99),
        compute_p50_us: us(&hatnd.compute, 0.5),
        compute_p99_us: us(&hatnd.compute, 0.99),
        overhead_p50_us: us(&hatnd.overhead, 0.5),
        overhead_p99_us: us(&hatnd.overhead, 0.99),
        inbound_p50_us: us(&hatnd.inbound, 0.5),
        inbound_p99_us: us(&hatnd.inbound, 0.99),
        outbound_p50_us: us(&hatnd.outbound, 0.5),
        outbound_p99_us: us(&hatnd.outbound, 0.99),
        frames_met_awake: hatnd.met_awake,
        plain_latency_p50_us: us(&plain.latency, 0.5),
        plain_latency_p99_us: us(&plain.latency, 0.99),
        plain_compute_p50_us: us(&plain.compute, 0.5),
        plain_overhead_p50_us: us(&plain.overhead, 0.5),
        plain_overhead_p99_us: us(&plain.overhead, 0.99),
        plain_inbound_p50_us: us(&plain.inbound, 0.5),
        plain_inbound_p99_us: us(&plain.inbound, 0.99),
        plain_outbound_p50_us: us(&plain.outbound, 0.5),
        plain_outbound_p99_us: us(&plain.outbound, 0.99),
        period_ms: opts.period.as_secs_f64() * 1e3,
        raw_iceoryx2_p50_us: us(&raw, 0.5),
        raw_iceoryx2_p99_us: us(&raw, 0.99),
        raw_iceoryx2_held_p50_us: us(&held, 0.5),
        raw_iceoryx2_held_p99_us: us(&held, 0.99),
        echo_hold_us: hold.as_nanos() as f64 / 1e3,
        daemon: how,
    })
}

/// Round trips through a hatnd child under `prefix` that expects snapshots and announces frames,
/// or does neither (`helped`; the planner client waits with its default settings), and how
/// hatnd was started. The child is stopped before returning, so it does not disturb what is
/// measured next.
fn through_hatnd(
    prefix: &str,
    opts: &mut IpcOptions<'_>,
    helped: bool,
) -> anyhow::Result<(HatndHistograms, String)> {
    let mut extra = vec!["--announce-frames", if helped { "true" } else { "false" }];
    if !helped {
        extra.extend(["--spin-for-input-ms", "0"]);
    }
    if opts.adapt {
        extra.push("--adapt");
    }
    let (mut daemon, how) = start_daemon(prefix, opts.map, opts.model, &extra)?;
    let measured = measure_hatnd(prefix, &mut daemon, opts);
    let stopped = daemon.stop();
    let hatnd = match measured {
        Ok(h) => h,
        Err(e) => {
            return match stopped.filter(|s| !s.success()) {
                Some(st) => Err(e.context(format!("hatnd exited ({st}); see its error above"))),
                None => Err(e),
            };
        }
    };
    if let Some(st) = stopped.filter(|s| !s.success()) {
        bail!("hatnd did not stop cleanly ({st})");
    }
    Ok((hatnd, how))
}

/// The floor's round trips (minus the echo's own time) through an echo that works for `hold`
/// before answering each snapshot.
fn raw_floor(
    exe: &Path,
    prefix: &str,
    leaf: &str,
    hold: Duration,
    opts: &mut IpcOptions<'_>,
) -> anyhow::Result<Histogram<u64>> {
    let mut ping = RawPing::start_holding(exe, &format!("{prefix}-{leaf}"), hold)?;
    let mut raw = histogram()?;
    let mut pace = Pace::new(opts.period);
    for i in 0..WARMUP_ROUNDS + opts.rounds {
        pace.next();
        let r = ping.round_trip(opts.fill, ANSWER_TIMEOUT + hold)?;
        if i >= WARMUP_ROUNDS {
            record(
                &mut raw,
                r.latency.saturating_sub(Duration::from_nanos(r.compute_ns)),
            )?;
        }
    }
    ping.finish()?;
    Ok(raw)
}

/// Nanoseconds, 1 ns to 60 s, three significant digits.
fn histogram() -> anyhow::Result<Histogram<u64>> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).context("creating a latency histogram")
}

fn record(h: &mut Histogram<u64>, d: Duration) -> anyhow::Result<()> {
    let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX).max(1);
    h.record(ns).context("recording a latency")
}

struct HatndHistograms {
    latency: Histogram<u64>,
    compute: Histogram<u64>,
    overhead: Histogram<u64>,
    /// The overhead's two legs: the snapshot's way in (publish to hatnd taking it) and the
    /// frame's way out (hatnd publishing it to the planner seeing it).
    inbound: Histogram<u64>,
    outbound: Histogram<u64>,
    /// Measured frames the planner met awake after an announcement.
    met_awake: u64,
}

/// Starts rounds `period` apart (at once when zero, or when a round ran past its start).
struct Pace {
    period: Duration,
    next: Option<Instant>,
}

impl Pace {
    fn new(period: Duration) -> Self {
        Self { period, next: None }
    }

    /// Sleeps until the next round's start.
    fn next(&mut self) {
        if self.period.is_zero() {
            return;
        }
        let now = Instant::now();
        let at = self.next.map_or(now, |t| t.max(now));
        if at > now {
            std::thread::sleep(at - now);
        }
        self.next = Some(at + self.period);
    }
}

fn measure_hatnd(
    prefix: &str,
    daemon: &mut ChildDaemon,
    opts: &mut IpcOptions<'_>,
) -> anyhow::Result<HatndHistograms> {
    let (rounds, fill) = (opts.rounds, &mut *opts.fill);
    let mut pair = HatnPair::connect(prefix, START_TIMEOUT).context("connecting to hatnd")?;
    let mut h = HatndHistograms {
        latency: histogram()?,
        compute: histogram()?,
        overhead: histogram()?,
        inbound: histogram()?,
        outbound: histogram()?,
        met_awake: 0,
    };
    // The planner's count when measuring starts: warm-up frames are not counted.
    let mut met_in_warm_up = 0;
    let mut pace = Pace::new(opts.period);
    for i in 0..WARMUP_ROUNDS + rounds {
        pace.next();
        if i == WARMUP_ROUNDS {
            met_in_warm_up = pair.planner.stats().frames_met_awake;
        }
        let r = pair.round_trip(fill, ANSWER_TIMEOUT);
        let r = match r {
            Ok(r) => r,
            Err(e) if daemon.exited().is_some() => return Err(e.context("hatnd is gone")),
            Err(e) => return Err(e),
        };
        if i >= WARMUP_ROUNDS {
            let compute = Duration::from_nanos(r.compute_ns);
            record(&mut h.latency, r.latency)?;
            record(&mut h.compute, compute)?;
            let overhead = r.latency.saturating_sub(compute);
            let outbound = Duration::from_nanos(r.outbound_ns);
            record(&mut h.overhead, overhead)?;
            record(&mut h.inbound, overhead.saturating_sub(outbound))?;
            record(&mut h.outbound, outbound)?;
        }
    }
    h.met_awake = pair.planner.stats().frames_met_awake - met_in_warm_up;
    Ok(h)
}

/// Two clients of one hatnd: one only publishes snapshots (the perception side), the other
/// only waits for frames (the planner), as in a deployment.
pub struct HatnPair {
    perception: Client,
    planner: Client,
    seq: u64,
}

impl HatnPair {
    /// Connects both clients to the hatnd serving `prefix`, waiting up to `timeout` for it.
    pub fn connect(prefix: &str, timeout: Duration) -> anyhow::Result<Self> {
        let config = ClientConfig {
            timeout,
            ..ClientConfig::new(prefix)
        };
        let perception = Client::connect(&config).context("connecting the perception client")?;
        let planner = Client::connect(&config).context("connecting the planner client")?;
        Ok(Self {
            perception,
            planner,
            seq: 0,
        })
    }

    /// Fills the next snapshot in place, publishes it and waits on the planner until the frame
    /// answering it arrives. The clock runs from just before the publish to the frame seen.
    pub fn round_trip(
        &mut self,
        fill: &mut dyn FnMut(u64, &mut PerceptionSnapshot),
        timeout: Duration,
    ) -> anyhow::Result<Round> {
        self.seq += 1;
        let k = self.seq;
        let mut snapshot = self
            .perception
            .loan_snapshot(k, k * TICK_NS)
            .context("loaning a snapshot")?;
        fill(k, &mut snapshot);
        let sent = Instant::now();
        snapshot.send().context("publishing a snapshot")?;
        let deadline = sent + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                bail!("hatnd did not answer snapshot {k} within {timeout:?}");
            }
            match self.planner.wait_next(left) {
                Ok(Some(f)) if f.source_seq == k => {
                    let latency = sent.elapsed();
                    let seen_ns = hatn_types::clock::monotonic_ns();
                    return Ok(Round {
                        latency,
                        compute_ns: f.compute_ns,
                        outbound_ns: seen_ns.saturating_sub(f.published_ns),
                    });
                }
                // An older frame (or none yet): keep waiting.
                Ok(_) => {}
                Err(e) => return Err(e).context("waiting for a frame"),
            }
        }
    }
}
