//! `hatn bench`: the per-tick budget as a user picks a daemon by it. The engine as hatnd runs
//! it (the same settings, the learned model with online adaptation: validation, histories,
//! route inference, scenes and graphs, SGN, EDN, MEKF) ticks on 8, 32, 64 and 128 vehicles of
//! a replayed scene, on one thread and on two; then a real hatnd child serves a client in
//! another process beside a raw iceoryx2 echo of the same payloads, measured in the same run.
//!
//! What it prints: tick p50/p99 per vehicle count and thread count, where the time of a
//! 64-vehicle tick goes (per-stage CPU time on one thread), the floating-point work of that
//! tick, the memory each vehicle costs (heap as allocated, MEKF included), and the IPC
//! overhead against the iceoryx2 floor. A quick run takes well under a minute.

mod floor;
pub mod ipc;
pub mod raw;
pub mod report;
pub mod traffic;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context as _;

use hatn_core::data::{ReadOptions, read_file};
use hatn_core::engine::{Engine, EngineConfig, HatnPredictor, PathCv, Predictor, PrepareWork};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::model::StageFlops;
use hatn_core::learned::net::Work;
use hatn_core::map::Map;
use hatn_types::{MAX_AGENTS, PerceptionSnapshot, PredictionFrame, status};
use hatnd::{ServiceConfig, Settings};

use report::BenchReport;
use traffic::Traffic;

pub const VEHICLES: [usize; 4] = [8, 32, 64, 128];
/// The vehicle count whose tick is split into stages (and the IPC measurement's).
const STAGE_VEHICLES: usize = 64;

/// [`STAGE_VEHICLES`], or the largest count asked for below it (the smallest if none is).
fn stage_vehicles(asked: &[usize]) -> usize {
    let below = asked.iter().copied().filter(|&n| n <= STAGE_VEHICLES).max();
    below
        .or_else(|| asked.iter().copied().min())
        .unwrap_or(STAGE_VEHICLES)
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print one JSON object (the figures below) instead of tables.
    #[arg(long)]
    pub json: bool,
    /// What is served: `builtin` (the default model), a model directory, or `none` (constant
    /// speed along inferred paths).
    #[arg(long, default_value = "builtin")]
    pub model: String,
    /// Without online adaptation (with a model it is on: the full pipeline).
    #[arg(long)]
    pub no_adapt: bool,
    /// Vehicle counts to tick on (the stage split and the IPC measurement use 64, or the
    /// largest below it).
    #[arg(long, value_delimiter = ',', default_values_t = VEHICLES)]
    pub vehicles: Vec<usize>,
    /// Measured ticks per vehicle count and thread count (after --warm-up ticks).
    #[arg(long, default_value_t = 150)]
    pub ticks: usize,
    #[arg(long, default_value_t = 20)]
    pub warm_up: usize,
    /// Measured IPC round trips (after a warm-up), through hatnd and through the raw
    /// iceoryx2 floor each.
    #[arg(long, default_value_t = 500)]
    pub ipc_rounds: usize,
    /// Start IPC rounds this many milliseconds apart, as perception publishes (100 for 10 Hz);
    /// 0 starts each right after the last answer.
    #[arg(long, default_value_t = 0.0)]
    pub ipc_period_ms: f64,
    /// Skip the IPC measurement.
    #[arg(long, conflicts_with = "ipc_only")]
    pub no_ipc: bool,
    /// Measure only the IPC round trip (at the stage vehicle count), no engine ticks.
    #[arg(long)]
    pub ipc_only: bool,
    /// Write the tick-latency distribution (64 and 128 vehicles, one and two threads) as PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Replay this INTERACTION recording instead of the simulated intersection (needs --map).
    #[arg(long, requires = "map")]
    pub tracks: Option<PathBuf>,
    /// Map of --tracks.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// The raw iceoryx2 echo child of the IPC measurement...
    #[arg(long, hide = true)]
    pub serve_pong: Option<String>,
    /// ...and how long it works before each answer, ns.
    #[arg(long, hide = true, default_value_t = 0)]
    pub serve_pong_hold_ns: u64,
}

/// What the predictor says about its stages, for those that say (the learned one).
#[derive(Debug, Clone, Copy, Default)]
struct Probe {
    work: Work,
    prepare: PrepareWork,
}

trait Probed: Predictor + Sized {
    fn probe(engine: &Engine<Self>) -> Option<Probe>;
    fn flops(&self, _work: &Work) -> Option<StageFlops> {
        None
    }
}

impl Probed for HatnPredictor {
    fn probe(engine: &Engine<Self>) -> Option<Probe> {
        Some(Probe {
            work: HatnPredictor::work(engine.track_states()),
            prepare: engine.predictor().prepare_work(),
        })
    }
    fn flops(&self, work: &Work) -> Option<StageFlops> {
        Some(self.model().flops_by_stage(work))
    }
}

impl Probed for PathCv {
    fn probe(_: &Engine<Self>) -> Option<Probe> {
        None
    }
}

/// One measured tick.
#[derive(Debug, Clone, Copy, Default)]
struct TickSample {
    wall_ns: u64,
    /// CPU time of the calling thread during the tick: the whole tick's on one thread, and
    /// unlike `wall_ns` not stretched by other processes' time slices.
    cpu_ns: u64,
    validate_ns: u64,
    history_ns: u64,
    predict_ns: u64,
    prepare_ns: u64,
    served: usize,
    vehicles: usize,
    /// Heap allocations during the tick (any thread).
    allocations: Option<usize>,
    work: Work,
    prepare: PrepareWork,
    flops: Option<StageFlops>,
}

/// The ticks of one engine (one vehicle count, one thread count), and its memory.
struct TickRun {
    samples: Vec<TickSample>,
    slot_bytes: Option<f64>,
    grown_bytes: Option<f64>,
}

/// The snapshot written and the frame read each tick (several KiB each: on the heap).
struct Buffers {
    snap: Box<PerceptionSnapshot>,
    out: Box<PredictionFrame>,
}

fn run_ticks<P: Probed>(
    cfg: EngineConfig,
    predictor: P,
    traffic: &Traffic,
    n: usize,
    args: &BenchArgs,
    io: &mut Buffers,
) -> anyhow::Result<TickRun> {
    let (warm_up, ticks) = (args.warm_up, args.ticks);
    let (snap, out) = (&mut *io.snap, &mut *io.out);
    let before = crate::heap::live_bytes();
    let mut engine = Engine::new(cfg, predictor, Some(traffic.map.clone()))
        .context("starting the engine's second thread")?;
    let created = crate::heap::live_bytes();
    let mut samples = Vec::with_capacity(ticks);
    // Without warm-up ticks, what serving grows shows only once the engine has run: measured
    // as of its creation (nothing grown yet).
    let mut after_warm_up = if warm_up == 0 { created } else { None };
    for k in 1..=(warm_up + ticks) as u64 {
        let wrote = traffic.fill(snap, k, n);
        let probe = P::probe(&engine);
        let allocations_before = crate::heap::allocations();
        let cpu0 = thread_cpu_ns();
        let t0 = Instant::now();
        let report = engine
            .tick(snap, out)
            .map_err(|e| anyhow::anyhow!("tick {k} rejected: {e}"))?;
        let wall_ns = t0.elapsed().as_nanos() as u64;
        let cpu_ns = thread_cpu_ns().saturating_sub(cpu0);
        let allocations = crate::heap::allocations()
            .zip(allocations_before)
            .map(|(a, b)| a - b);
        if k as usize == warm_up {
            after_warm_up = crate::heap::live_bytes();
        }
        if (k as usize) <= warm_up {
            continue;
        }
        let served = out
            .agents()
            .iter()
            .filter(|a| a.status & status::MODEL != 0)
            .count();
        let mut s = TickSample {
            wall_ns,
            cpu_ns,
            validate_ns: report.validate_ns,
            history_ns: report.history_ns,
            predict_ns: report.predict_ns,
            prepare_ns: report.prepare_ns,
            served,
            vehicles: wrote,
            allocations,
            ..TickSample::default()
        };
        if let (Some(a), Some(b)) = (probe, P::probe(&engine)) {
            s.work = b.work.since(&a.work);
            s.prepare = PrepareWork {
                ticks: b.prepare.ticks - a.prepare.ticks,
                recording_ns: b.prepare.recording_ns - a.prepare.recording_ns,
                routes_ns: b.prepare.routes_ns - a.prepare.routes_ns,
            };
            s.flops = engine.predictor().flops(&s.work);
        }
        samples.push(s);
    }
    let slots = engine.config().max_tracks.max(1) as f64;
    let per = |a: Option<usize>, b: Option<usize>, by: f64| match (a, b) {
        (Some(a), Some(b)) => Some((b as f64 - a as f64) / by),
        _ => None,
    };
    Ok(TickRun {
        samples,
        slot_bytes: per(before, created, slots),
        grown_bytes: per(created, after_warm_up, n.max(1) as f64),
    })
}

/// CPU time the calling thread has used, ns (0 where the clock cannot be read).
fn thread_cpu_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec to write; the clock id is a constant the kernel knows.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } != 0 {
        return 0;
    }
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// What is served and how.
enum Served {
    Model {
        model: Arc<LearnedModel>,
        adapt: Option<MekfConfig>,
        dir: PathBuf,
        label: String,
    },
    PathCv,
}

fn engine_config(threads: usize, served: &Served) -> anyhow::Result<EngineConfig> {
    // hatnd's own resolution of its settings, so the bench runs what the daemon runs.
    let model = match served {
        Served::Model { dir, .. } => Some(dir.clone()),
        Served::PathCv => None,
    };
    let cfg = ServiceConfig::resolve(Settings {
        threads: Some(threads),
        model,
        ..Settings::default()
    })?;
    Ok(cfg.engine)
}

/// Every tick run of the bench, by thread count then vehicle count.
type Runs = BTreeMap<(usize, usize), TickRun>;

fn measure(args: &BenchArgs, traffic: &Traffic, served: &Served) -> anyhow::Result<Runs> {
    // SAFETY: all-zero bytes are a valid snapshot and frame (integers and floats only); both
    // are several KiB, so they live on the heap.
    let mut io = unsafe {
        Buffers {
            snap: Box::<PerceptionSnapshot>::new_zeroed().assume_init(),
            out: Box::<PredictionFrame>::new_zeroed().assume_init(),
        }
    };
    let mut runs = Runs::new();
    for threads in [1, 2] {
        let cfg = engine_config(threads, served)?;
        for &n in &args.vehicles {
            let run = match served {
                Served::Model { model, adapt, .. } => {
                    let mut p = HatnPredictor::new(model.clone(), PathCv::default());
                    if let Some(m) = adapt {
                        p = p.with_adaptation(*m);
                    }
                    run_ticks(cfg, p, traffic, n, args, &mut io)?
                }
                Served::PathCv => run_ticks(cfg, PathCv::default(), traffic, n, args, &mut io)?,
            };
            runs.insert((threads, n), run);
        }
    }
    Ok(runs)
}

fn plot(path: &Path, runs: &Runs, title: &str) -> anyhow::Result<()> {
    let mut series = Vec::new();
    for n in [64usize, 128] {
        for threads in [1usize, 2] {
            let Some(run) = runs.get(&(threads, n)) else {
                continue;
            };
            let mut wall: Vec<u64> = run.samples.iter().map(|s| s.wall_ns).collect();
            let curve: Vec<f64> = (1..=100)
                .map(|p| report::percentile_us(&mut wall, p as f64 / 100.0) / 1e3)
                .collect();
            let label = format!(
                "{n} vehicles, {threads} thread{}",
                if threads == 1 { "" } else { "s" }
            );
            series.push((label, curve));
        }
    }
    crate::render::plot::line_plot(path, title, &series, "percentile", "tick (ms)")
        .with_context(|| format!("drawing {}", path.display()))
}

fn load_served(args: &BenchArgs, scratch: &Path) -> anyhow::Result<Served> {
    let adapt = (!args.no_adapt).then(MekfConfig::default);
    let (dir, label) = match args.model.as_str() {
        "none" => return Ok(Served::PathCv),
        "builtin" => (
            super::demo::write_builtin_model(&scratch.join("model"))?,
            String::from("builtin model (sim-intersection)"),
        ),
        d => (PathBuf::from(d), format!("model {d}")),
    };
    let model = LearnedModel::load(&dir).with_context(|| format!("--model {}", dir.display()))?;
    Ok(Served::Model {
        model: Arc::new(model),
        adapt,
        dir,
        label,
    })
}

fn load_traffic(args: &BenchArgs) -> anyhow::Result<Traffic> {
    match (&args.tracks, &args.map) {
        (Some(tracks), Some(map_path)) => {
            let map = Map::load(map_path)
                .with_context(|| format!("loading the map {}", map_path.display()))?;
            let recs = read_file(tracks, &ReadOptions::default())
                .with_context(|| format!("reading {}", tracks.display()))?;
            let rec = recs
                .first()
                .with_context(|| format!("{} holds no recording", tracks.display()))?;
            Traffic::recorded(Arc::new(map), map_path, rec)
        }
        _ => Traffic::simulated(),
    }
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if let Some(prefix) = &args.serve_pong {
        return raw::serve_pong(
            prefix,
            std::time::Duration::from_nanos(args.serve_pong_hold_ns),
        );
    }
    anyhow::ensure!(args.ticks > 0, "--ticks must be positive");
    anyhow::ensure!(
        !args.vehicles.is_empty() && args.vehicles.iter().all(|&n| (1..=MAX_AGENTS).contains(&n)),
        "--vehicles: counts from 1 to {MAX_AGENTS}"
    );
    let started = Instant::now();
    let scratch = std::env::temp_dir().join(format!("hatn-bench-{}", std::process::id()));
    let result = bench(&args, &scratch, started);
    let _ = std::fs::remove_dir_all(&scratch);
    let r = result?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).context("encoding the report")?
        );
    } else {
        print!("{}", report::table(&r));
    }
    Ok(())
}

fn bench(args: &BenchArgs, scratch: &Path, started: Instant) -> anyhow::Result<BenchReport> {
    let traffic = load_traffic(args)?;
    let served = load_served(args, scratch)?;
    let runs = if args.ipc_only {
        Runs::new()
    } else {
        measure(args, &traffic, &served)?
    };
    // On this thread, the one the one-thread ticks ran on, right after them.
    let floor = (!args.ipc_only).then(|| {
        floor::measure(match &served {
            Served::Model { model, .. } => Some(model.as_ref()),
            Served::PathCv => None,
        })
    });
    if let Some(p) = args.plot.as_ref().filter(|_| !args.ipc_only) {
        let title = format!("tick latency, {} ({})", traffic.name, report::machine().cpu);
        plot(p, &runs, &title)?;
    }
    let ipc = if args.no_ipc {
        None
    } else {
        let map = traffic.map_file(scratch)?;
        let (model, adapt) = match &served {
            Served::Model { dir, adapt, .. } => (Some(dir.as_path()), adapt.is_some()),
            Served::PathCv => (None, false),
        };
        let n = stage_vehicles(&args.vehicles);
        anyhow::ensure!(
            args.ipc_period_ms.is_finite() && (0.0..=10_000.0).contains(&args.ipc_period_ms),
            "--ipc-period-ms {} must be between 0 and 10000",
            args.ipc_period_ms
        );
        let period = std::time::Duration::from_secs_f64(args.ipc_period_ms / 1e3);
        let mut fill = |k: u64, s: &mut PerceptionSnapshot| {
            traffic.fill(s, k, n);
        };
        Some(ipc::measure_ipc(ipc::IpcOptions {
            map: Some(map.as_path()),
            model,
            adapt,
            rounds: args.ipc_rounds,
            period,
            fill: &mut fill,
        })?)
    };
    Ok(report::report(
        args, &traffic, &served, &runs, ipc, floor, started,
    ))
}
