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

pub mod ipc;
pub mod traffic;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context as _;
use serde::Serialize;

use hatn_core::data::{ReadOptions, read_file};
use hatn_core::engine::{Engine, EngineConfig, HatnPredictor, PathCv, Predictor, PrepareWork};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::model::StageFlops;
use hatn_core::learned::net::Work;
use hatn_core::map::Map;
use hatn_types::{MAX_AGENTS, PerceptionSnapshot, PredictionFrame, status};
use hatnd::{ServiceConfig, Settings};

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

/// Microseconds keyed by vehicle count.
pub type PerVehicles = BTreeMap<String, f64>;

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpus: usize,
    pub cpu: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub scene: String,
    pub served: String,
    pub adapt: Option<MekfConfig>,
    pub machine: Machine,
    pub ticks: usize,
    /// hatnd's default: two compute threads.
    pub tick_p50_us: PerVehicles,
    pub tick_p99_us: PerVehicles,
    pub tick_one_thread_p50_us: PerVehicles,
    pub tick_one_thread_p99_us: PerVehicles,
    /// Share of the vehicles the model served (the rest: fallbacks, e.g. short histories).
    pub model_served_fraction: PerVehicles,
    /// Heap allocations per tick after warm-up (median, one thread): none once the buffers
    /// have grown (a slot's scene buffers grow when it first meets a larger scene).
    pub allocations_per_tick: PerVehicles,
    /// The vehicle count of `stages_us`, `flops_per_tick_64` and the IPC figures: 64 unless
    /// `--vehicles` leaves it out.
    pub stage_vehicles: usize,
    /// p50 per stage of a 64-vehicle tick, CPU time on one thread.
    pub stages_us: BTreeMap<String, f64>,
    /// Floating-point operations of one tick at `stage_vehicles` (mean)...
    pub flops_per_tick: Option<f64>,
    /// ...the same at 64 vehicles (null when `--vehicles` leaves 64 out).
    pub flops_per_tick_64: Option<f64>,
    /// `flops_per_tick_64` over the time of the networks and filters (SGN, EDN, MEKF).
    pub model_gflops_64: Option<f64>,
    /// `flops_per_tick_64` by stage (`sgn`, `edn`, `mekf`), and each stage's FLOPs over its
    /// own time: where the arithmetic is, and how fast each stage runs it.
    pub flops_by_stage_64: BTreeMap<String, f64>,
    pub gflops_by_stage_64: BTreeMap<String, f64>,
    /// All per-vehicle state: the slot the engine preallocates for a track plus what serving
    /// a vehicle grows (buffers, route inference, filter), heap as allocated.
    pub bytes_per_vehicle: Option<f64>,
    pub bytes_per_slot_preallocated: Option<f64>,
    pub bytes_per_vehicle_grown: Option<f64>,
    pub ipc_overhead_p99_us: Option<f64>,
    pub raw_iceoryx2_p99_us: Option<f64>,
    /// The floor with the echo busy for hatnd's median compute (the same wait for the client).
    pub raw_iceoryx2_held_p99_us: Option<f64>,
    pub ipc: Option<ipc::IpcReport>,
    pub wall_s: f64,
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
        let t0 = Instant::now();
        let report = engine
            .tick(snap, out)
            .map_err(|e| anyhow::anyhow!("tick {k} rejected: {e}"))?;
        let wall_ns = t0.elapsed().as_nanos() as u64;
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

/// Nearest-rank percentile `q` (0..=1) of `v` (sorted here); `None` when empty.
fn percentile(v: &mut [u64], q: f64) -> Option<u64> {
    v.sort_unstable();
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len().max(1));
    v.get(rank - 1).copied()
}

/// [`percentile`] of nanoseconds, in µs (NaN when empty).
fn percentile_us(v: &mut [u64], q: f64) -> f64 {
    percentile(v, q).map_or(f64::NAN, |ns| ns as f64 / 1e3)
}

fn p50_of(samples: &[TickSample], f: impl Fn(&TickSample) -> u64) -> f64 {
    let mut v: Vec<u64> = samples.iter().map(f).collect();
    percentile_us(&mut v, 0.5)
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

fn stages_of(samples: &[TickSample]) -> BTreeMap<String, f64> {
    let mut st = BTreeMap::new();
    let mut put = |name: &str, f: &dyn Fn(&TickSample) -> u64| {
        st.insert(name.to_owned(), p50_of(samples, f));
    };
    put("validate", &|s| s.validate_ns);
    put("histories", &|s| s.history_ns);
    put("online_recording", &|s| s.prepare.recording_ns);
    put("route_inference", &|s| s.prepare.routes_ns);
    put("scene_and_graph", &|s| s.work.scene_ns);
    put("model_inputs", &|s| s.work.inputs_ns);
    put("sgn", &|s| s.work.sgn_ns);
    put("edn", &|s| s.work.edn_ns);
    put("mekf", &|s| s.work.mekf_ns);
    put("mekf_filter_update", &|s| s.work.filter_ns);
    // Fallback predictions of the vehicles the model does not serve, and writing the frame.
    put("other", &|s| {
        let w = &s.work;
        let model = w.scene_ns + w.inputs_ns + w.sgn_ns + w.edn_ns + w.mekf_ns;
        s.predict_ns.saturating_sub(s.prepare_ns + model)
    });
    put("tick", &|s| s.wall_ns);
    st
}

fn machine() -> Machine {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_owned())
        })
        .unwrap_or_else(|| String::from("unknown"));
    Machine {
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu,
    }
}

fn report(
    args: &BenchArgs,
    traffic: &Traffic,
    served: &Served,
    runs: &Runs,
    ipc: Option<ipc::IpcReport>,
    started: Instant,
) -> BenchReport {
    let mut r = BenchReport {
        scene: traffic.name.clone(),
        served: match served {
            Served::Model { label, .. } => label.clone(),
            Served::PathCv => String::from("path_cv (no model)"),
        },
        adapt: match served {
            Served::Model { adapt, .. } => *adapt,
            Served::PathCv => None,
        },
        machine: machine(),
        ticks: args.ticks,
        tick_p50_us: PerVehicles::new(),
        tick_p99_us: PerVehicles::new(),
        tick_one_thread_p50_us: PerVehicles::new(),
        tick_one_thread_p99_us: PerVehicles::new(),
        model_served_fraction: PerVehicles::new(),
        allocations_per_tick: PerVehicles::new(),
        stage_vehicles: stage_vehicles(&args.vehicles),
        stages_us: BTreeMap::new(),
        flops_per_tick: None,
        flops_per_tick_64: None,
        model_gflops_64: None,
        flops_by_stage_64: BTreeMap::new(),
        gflops_by_stage_64: BTreeMap::new(),
        bytes_per_vehicle: None,
        bytes_per_slot_preallocated: None,
        bytes_per_vehicle_grown: None,
        ipc_overhead_p99_us: ipc.as_ref().map(|i| i.overhead_p99_us),
        raw_iceoryx2_p99_us: ipc.as_ref().map(|i| i.raw_iceoryx2_p99_us),
        raw_iceoryx2_held_p99_us: ipc.as_ref().map(|i| i.raw_iceoryx2_held_p99_us),
        ipc,
        wall_s: 0.0,
    };
    for ((threads, n), run) in runs {
        let key = n.to_string();
        let mut wall: Vec<u64> = run.samples.iter().map(|s| s.wall_ns).collect();
        let (p50, p99) = (
            percentile_us(&mut wall, 0.5),
            percentile_us(&mut wall, 0.99),
        );
        if *threads == 1 {
            r.tick_one_thread_p50_us.insert(key.clone(), p50);
            r.tick_one_thread_p99_us.insert(key.clone(), p99);
            let (served, all) = run
                .samples
                .iter()
                .fold((0, 0), |(a, b), s| (a + s.served, b + s.vehicles));
            r.model_served_fraction
                .insert(key.clone(), served as f64 / all.max(1) as f64);
            let mut allocs: Vec<u64> = run
                .samples
                .iter()
                .filter_map(|s| s.allocations.map(|a| a as u64))
                .collect();
            if let Some(median) = percentile(&mut allocs, 0.5) {
                r.allocations_per_tick.insert(key, median as f64);
            }
            if *n == r.stage_vehicles {
                r.stages_us = stages_of(&run.samples);
                let measured: Vec<(StageFlops, Work)> = run
                    .samples
                    .iter()
                    .filter_map(|s| s.flops.map(|f| (f, s.work)))
                    .collect();
                if !measured.is_empty() {
                    let ticks = measured.len() as f64;
                    let at_64 = *n == STAGE_VEHICLES;
                    for (name, flops, ns) in [
                        (
                            "sgn",
                            measured.iter().map(|(f, _)| f.sgn).sum::<u64>(),
                            measured.iter().map(|(_, w)| w.sgn_ns).sum::<u64>(),
                        ),
                        (
                            "edn",
                            measured.iter().map(|(f, _)| f.edn).sum(),
                            measured.iter().map(|(_, w)| w.edn_ns).sum(),
                        ),
                        (
                            "mekf",
                            measured.iter().map(|(f, _)| f.mekf).sum(),
                            measured.iter().map(|(_, w)| w.mekf_ns).sum(),
                        ),
                    ] {
                        if at_64 {
                            r.flops_by_stage_64
                                .insert(name.to_owned(), flops as f64 / ticks);
                            if ns > 0 {
                                r.gflops_by_stage_64
                                    .insert(name.to_owned(), flops as f64 / ns as f64);
                            }
                        }
                    }
                    let total: u64 = measured.iter().map(|(f, _)| f.total()).sum();
                    let mean = total as f64 / ticks;
                    r.flops_per_tick = Some(mean);
                    r.flops_per_tick_64 = at_64.then_some(mean);
                    let model_ns: u64 = measured
                        .iter()
                        .map(|(_, w)| w.sgn_ns + w.edn_ns + w.mekf_ns)
                        .sum();
                    r.model_gflops_64 = (model_ns > 0).then(|| total as f64 / model_ns as f64);
                }
            }
            if Some(n) == args.vehicles.iter().max() {
                r.bytes_per_slot_preallocated = run.slot_bytes;
                r.bytes_per_vehicle_grown = run.grown_bytes;
                r.bytes_per_vehicle = run.slot_bytes.zip(run.grown_bytes).map(|(a, b)| a + b);
            }
        } else {
            r.tick_p50_us.insert(key.clone(), p50);
            r.tick_p99_us.insert(key, p99);
        }
    }
    r.wall_s = started.elapsed().as_secs_f64();
    r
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
                .map(|p| percentile_us(&mut wall, p as f64 / 100.0) / 1e3)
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
        return ipc::serve_pong(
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
        print!("{}", table(&r));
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
    if let Some(p) = args.plot.as_ref().filter(|_| !args.ipc_only) {
        let title = format!("tick latency, {} ({})", traffic.name, machine().cpu);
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
    Ok(report(args, &traffic, &served, &runs, ipc, started))
}

fn keyed(m: &PerVehicles, n: usize) -> f64 {
    m.get(&n.to_string()).copied().unwrap_or(f64::NAN)
}

pub fn table(r: &BenchReport) -> String {
    let mut out = format!(
        "hatn bench: {} on {}, {} ticks each ({} x {})\n",
        r.served, r.scene, r.ticks, r.machine.cpus, r.machine.cpu
    );
    out += &format!(
        "  {:>8} {:>12} {:>12} {:>12} {:>12} {:>8} {:>8}\n",
        "vehicles", "1 thr p50", "1 thr p99", "2 thr p50", "2 thr p99", "model", "allocs"
    );
    let mut counts: Vec<usize> = r
        .tick_one_thread_p50_us
        .keys()
        .filter_map(|k| k.parse().ok())
        .collect();
    counts.sort_unstable();
    for n in counts {
        out += &format!(
            "  {:>8} {:>10.0}us {:>10.0}us {:>10.0}us {:>10.0}us {:>7.0}% {:>8.0}\n",
            n,
            keyed(&r.tick_one_thread_p50_us, n),
            keyed(&r.tick_one_thread_p99_us, n),
            keyed(&r.tick_p50_us, n),
            keyed(&r.tick_p99_us, n),
            100.0 * keyed(&r.model_served_fraction, n),
            keyed(&r.allocations_per_tick, n)
        );
    }
    if !r.stages_us.is_empty() {
        out += &format!(
            "stages of a {}-vehicle tick (p50, one thread):\n",
            r.stage_vehicles
        );
        for (k, v) in &r.stages_us {
            out += &format!("  {k:<18} {v:>9.0}us\n");
        }
    }
    if let Some(f) = r.flops_per_tick {
        out += &format!(
            "work of a {}-vehicle tick: {:.1} MFLOP ({:.1} GFLOP/s in the networks and filters)\n",
            r.stage_vehicles,
            f / 1e6,
            r.model_gflops_64.unwrap_or(f64::NAN)
        );
    }
    if let Some(b) = r.bytes_per_vehicle {
        out += &format!(
            "memory per vehicle: {:.0} KiB ({:.0} KiB preallocated per track slot, {:.0} KiB grown serving it)\n",
            b / 1024.0,
            r.bytes_per_slot_preallocated.unwrap_or(f64::NAN) / 1024.0,
            r.bytes_per_vehicle_grown.unwrap_or(f64::NAN) / 1024.0
        );
    }
    if let Some(i) = &r.ipc {
        out += &format!(
            "IPC ({} vehicles, {} rounds{}): client-visible p50 {:.0}us p99 {:.0}us; minus compute p50 {:.0}us p99 {:.0}us (in {:.0}/{:.0}us, out {:.0}/{:.0}us; {} frames met awake); raw iceoryx2 p50 {:.0}us p99 {:.0}us, with the echo busy {:.0}us p50 {:.0}us p99 {:.0}us\n",
            r.stage_vehicles,
            i.rounds,
            if i.period_ms > 0.0 {
                format!(", {} ms apart", i.period_ms)
            } else {
                String::new()
            },
            i.latency_p50_us,
            i.latency_p99_us,
            i.overhead_p50_us,
            i.overhead_p99_us,
            i.inbound_p50_us,
            i.inbound_p99_us,
            i.outbound_p50_us,
            i.outbound_p99_us,
            i.frames_met_awake,
            i.raw_iceoryx2_p50_us,
            i.raw_iceoryx2_p99_us,
            i.echo_hold_us,
            i.raw_iceoryx2_held_p50_us,
            i.raw_iceoryx2_held_p99_us
        );
        out += &format!(
            "  plain (--announce-frames false --spin-for-input-ms 0): client-visible p50 {:.0}us p99 {:.0}us; minus compute p50 {:.0}us p99 {:.0}us (in {:.0}/{:.0}us, out {:.0}/{:.0}us)\n",
            i.plain_latency_p50_us,
            i.plain_latency_p99_us,
            i.plain_overhead_p50_us,
            i.plain_overhead_p99_us,
            i.plain_inbound_p50_us,
            i.plain_inbound_p99_us,
            i.plain_outbound_p50_us,
            i.plain_outbound_p99_us
        );
    }
    out += &format!("wall time {:.1} s\n", r.wall_s);
    out
}
