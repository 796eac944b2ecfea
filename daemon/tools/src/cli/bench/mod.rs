//! `hatn bench`: the per-tick budget. This minimal version measures the cross-process IPC
//! latency only ([`ipc`]), on the simulated intersection.

use std::path::PathBuf;

use anyhow::{Context, bail};
use hatn_types::{AgentState, MAX_AGENTS, PerceptionSnapshot};

use crate::sim::{SimConfig, simulate};

pub mod ipc;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Measure only the IPC round trip through a hatnd child process (and its raw iceoryx2
    /// floor).
    #[arg(long)]
    pub ipc_only: bool,
    /// Measured IPC round trips (after a warm-up), through hatnd and through the floor each.
    #[arg(long, default_value_t = 1000)]
    pub ipc_rounds: usize,
    /// Vehicles per snapshot (at most 128), replayed from the simulated intersection.
    #[arg(long, default_value_t = 32)]
    pub vehicles: usize,
    /// Model directory hatnd serves (none: constant speed along inferred paths).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// With --model: hatnd adapts online (MEKF).
    #[arg(long)]
    pub adapt: bool,
    /// Run as the raw iceoryx2 echo of the IPC floor under this prefix.
    #[arg(long, hide = true)]
    pub serve_pong: Option<String>,
}

/// The simulated intersection's vehicles along their tracks (those seen for at least 6 s).
fn simulated_tracks() -> anyhow::Result<(crate::sim::SimOutput, Vec<Vec<AgentState>>)> {
    let sim = simulate(&SimConfig {
        duration_s: 60.0,
        ..SimConfig::default()
    })
    .context("simulating the intersection")?;
    let tracks: Vec<Vec<AgentState>> = sim
        .recording
        .tracks
        .iter()
        .filter(|t| t.points.len() >= 60)
        .map(|t| t.points.iter().map(|p| t.agent_state(p)).collect())
        .collect();
    if tracks.is_empty() {
        bail!("the simulation kept no vehicle for 6 s");
    }
    Ok((sim, tracks))
}

/// `n` vehicles at step `k`: vehicle `i` replays track `i % tracks`, shifted in time so they
/// spread over the map (wrapping around at the end of its track).
fn fill_from_tracks(s: &mut PerceptionSnapshot, k: u64, n: usize, tracks: &[Vec<AgentState>]) {
    s.clear(k, k * ipc::TICK_NS);
    for i in 0..n.min(MAX_AGENTS) {
        let t = &tracks[i % tracks.len()];
        let a = t[(k as usize + 13 * i) % t.len()];
        s.push(AgentState {
            track_id: 7000 + i as u32,
            ..a
        });
    }
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if let Some(prefix) = &args.serve_pong {
        return ipc::serve_pong(prefix);
    }
    if args.vehicles > MAX_AGENTS {
        bail!("--vehicles: at most {MAX_AGENTS}");
    }
    let (sim, tracks) = simulated_tracks()?;
    let dir = std::env::temp_dir().join(format!("hatn-bench-{}", std::process::id()));
    let files = sim
        .write(&dir)
        .with_context(|| format!("writing the scene under {}", dir.display()))?;
    let n = args.vehicles;
    let report = ipc::measure_ipc(ipc::IpcOptions {
        map: Some(&files.map),
        model: args.model.as_deref(),
        adapt: args.adapt,
        rounds: args.ipc_rounds,
        fill: &mut |k, s| fill_from_tracks(s, k, n, &tracks),
    });
    // The scene was only hatnd's map.
    let _ = std::fs::remove_dir_all(&dir);
    let report = report?;
    if args.json {
        let out = serde_json::json!({ "vehicles": n, "ipc": report });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).context("writing JSON")?
        );
    } else {
        println!(
            "hatn bench: IPC round trip through hatnd, {n} vehicles, {} rounds",
            report.rounds
        );
        println!("  daemon: {}", report.daemon);
        println!(
            "  latency  p50 {:8.1} us  p99 {:8.1} us  (publish -> frame seen by a second client)",
            report.latency_p50_us, report.latency_p99_us
        );
        println!(
            "  compute  p50 {:8.1} us  p99 {:8.1} us  (the frames' compute_ns)",
            report.compute_p50_us, report.compute_p99_us
        );
        println!(
            "  overhead p50 {:8.1} us  p99 {:8.1} us  (latency - compute)",
            report.overhead_p50_us, report.overhead_p99_us
        );
        println!(
            "  raw iceoryx2 p50 {:6.1} us  p99 {:8.1} us  (the floor: same payloads, echo process)",
            report.raw_iceoryx2_p50_us, report.raw_iceoryx2_p99_us
        );
    }
    Ok(())
}
