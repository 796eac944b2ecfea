//! What `hatn bench` reports: the JSON object and the tables, from the tick runs, the floor and
//! the IPC measurement of one run.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;

use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::model::StageFlops;
use hatn_core::learned::net::Work;

use super::floor::Floor;
use super::traffic::Traffic;
use super::{BenchArgs, Runs, STAGE_VEHICLES, Served, TickSample, ipc, stage_vehicles};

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
    /// The one-thread tick's CPU time (p50): what other processes on the machine do not add.
    pub tick_one_thread_cpu_p50_us: PerVehicles,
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
    /// This machine's floor, measured in the same run (see [`Floor`]).
    pub floor: Option<Floor>,
    /// `flops_per_tick_64` at the floor's peak on one core, µs...
    pub floor_us_64: Option<f64>,
    /// ...and the tick's CPU time (one thread, p50, `tick_one_thread_cpu_p50_us`) over it: 1
    /// would be every FLOP at peak and nothing else.
    pub floor_ratio_64: Option<f64>,
    /// The two-thread tick (p50) over the floor on two cores.
    pub floor_ratio_two_threads_64: Option<f64>,
    /// Each network stage's time (p50, one thread) over its own FLOPs at peak.
    pub floor_ratio_by_stage_64: BTreeMap<String, f64>,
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

/// Nearest-rank percentile `q` (0..=1) of `v` (sorted here); `None` when empty.
pub(super) fn percentile(v: &mut [u64], q: f64) -> Option<u64> {
    v.sort_unstable();
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len().max(1));
    v.get(rank - 1).copied()
}

/// [`percentile`] of nanoseconds, in µs (NaN when empty).
pub(super) fn percentile_us(v: &mut [u64], q: f64) -> f64 {
    percentile(v, q).map_or(f64::NAN, |ns| ns as f64 / 1e3)
}

fn p50_of(samples: &[TickSample], f: impl Fn(&TickSample) -> u64) -> f64 {
    let mut v: Vec<u64> = samples.iter().map(f).collect();
    percentile_us(&mut v, 0.5)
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
    put("tick_cpu", &|s| s.cpu_ns);
    st
}

pub(super) fn machine() -> Machine {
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

pub(super) fn report(
    args: &BenchArgs,
    traffic: &Traffic,
    served: &Served,
    runs: &Runs,
    ipc: Option<ipc::IpcReport>,
    floor: Option<Floor>,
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
        tick_one_thread_cpu_p50_us: PerVehicles::new(),
        model_served_fraction: PerVehicles::new(),
        allocations_per_tick: PerVehicles::new(),
        stage_vehicles: stage_vehicles(&args.vehicles),
        stages_us: BTreeMap::new(),
        flops_per_tick: None,
        flops_per_tick_64: None,
        model_gflops_64: None,
        flops_by_stage_64: BTreeMap::new(),
        gflops_by_stage_64: BTreeMap::new(),
        floor,
        floor_us_64: None,
        floor_ratio_64: None,
        floor_ratio_two_threads_64: None,
        floor_ratio_by_stage_64: BTreeMap::new(),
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
            let mut cpu: Vec<u64> = run.samples.iter().map(|s| s.cpu_ns).collect();
            r.tick_one_thread_cpu_p50_us
                .insert(key.clone(), percentile_us(&mut cpu, 0.5));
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
    if let (Some(floor), Some(flops)) = (&r.floor, r.flops_per_tick_64) {
        let at_peak = floor.at_peak_us(flops);
        r.floor_us_64 = Some(at_peak);
        let key = STAGE_VEHICLES.to_string();
        r.floor_ratio_64 = r.tick_one_thread_cpu_p50_us.get(&key).map(|t| t / at_peak);
        r.floor_ratio_two_threads_64 = r.tick_p50_us.get(&key).map(|t| t / (at_peak / 2.0));
        for (stage, flops) in &r.flops_by_stage_64 {
            if let Some(t) = r.stages_us.get(stage)
                && *flops > 0.0
            {
                r.floor_ratio_by_stage_64
                    .insert(stage.clone(), t / floor.at_peak_us(*flops));
            }
        }
    }
    r.wall_s = started.elapsed().as_secs_f64();
    r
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
        "  {:>8} {:>12} {:>12} {:>12} {:>12} {:>12} {:>8} {:>8}\n",
        "vehicles",
        "1 thr p50",
        "1 thr p99",
        "1 thr CPU",
        "2 thr p50",
        "2 thr p99",
        "model",
        "allocs"
    );
    let mut counts: Vec<usize> = r
        .tick_one_thread_p50_us
        .keys()
        .filter_map(|k| k.parse().ok())
        .collect();
    counts.sort_unstable();
    for n in counts {
        out += &format!(
            "  {:>8} {:>10.0}us {:>10.0}us {:>10.0}us {:>10.0}us {:>10.0}us {:>7.0}% {:>8.0}\n",
            n,
            keyed(&r.tick_one_thread_p50_us, n),
            keyed(&r.tick_one_thread_p99_us, n),
            keyed(&r.tick_one_thread_cpu_p50_us, n),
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
    if let Some(f) = &r.floor {
        out += &format!(
            "floor (same run): one core's peak {:.1} GFLOP/s (AVX2 FMA {}, AVX-512 FMA {}, portable {:.1}); the kernels on the model's shapes, 64 rows: {}\n",
            f.peak_gflops,
            optional_rate(f.peak_avx2_fma_gflops),
            optional_rate(f.peak_avx512_fma_gflops),
            f.peak_portable_gflops,
            f.kernel_gflops
                .iter()
                .map(|(k, v)| format!("{k} {v:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let (Some(at_peak), Some(ratio)) = (r.floor_us_64, r.floor_ratio_64) {
        out += &format!(
            "  the 64-vehicle tick's FLOPs at peak: {at_peak:.0}us on one core; the tick's CPU time is {ratio:.1}x that on one thread, {:.1}x the two-core floor on two; by stage: {}\n",
            r.floor_ratio_two_threads_64.unwrap_or(f64::NAN),
            r.floor_ratio_by_stage_64
                .iter()
                .map(|(k, v)| format!("{k} {v:.1}x"))
                .collect::<Vec<_>>()
                .join(", ")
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

fn optional_rate(rate: Option<f64>) -> String {
    rate.map_or_else(|| String::from("n/a"), |g| format!("{g:.1}"))
}
