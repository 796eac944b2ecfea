//! `hatn simulate`: generate a synthetic scene (map and traffic) in the INTERACTION layout.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::sim::{SceneKind, SimConfig, simulate_with_progress};

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Which scene.
    #[arg(long, value_enum)]
    pub scene: SceneKind,
    /// Random seed: the same seed and settings give byte-identical files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated time (seconds).
    #[arg(long, default_value_t = 600.0)]
    pub duration_s: f64,
    /// Output directory; writes maps/<scene>.osm and
    /// recorded_trackfiles/<scene>/vehicle_tracks_000.csv (+ .drivers.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Dense mode: keep up to N vehicles (at most 128) in the scene at once. Arms are
    /// lengthened to hold them and, unless --arrival-rate is given, arrivals saturate the
    /// entries.
    #[arg(long, value_name = "N")]
    pub vehicles_max: Option<usize>,
    /// Mean arrivals per second at each entry (default: the scene's own).
    #[arg(long, value_name = "VEH_PER_S")]
    pub arrival_rate: Option<f64>,
    /// Share of drivers who change behaviour during their trip.
    #[arg(long, default_value_t = 0.25)]
    pub change_fraction: f64,
    /// No progress bar and no summary line.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let cfg = SimConfig {
        scene: args.scene,
        seed: args.seed,
        duration_s: args.duration_s,
        vehicles_max: args.vehicles_max,
        arrival_rate: args.arrival_rate,
        change_fraction: args.change_fraction,
    };
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("simulating {msg} [{bar:40}] {pos}/{len} frames, {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(cfg.scene.name());
        bar
    };
    let out = simulate_with_progress(&cfg, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .context("simulating")?;
    bar.finish_and_clear();
    let files = out
        .write(&args.out)
        .with_context(|| format!("writing the scene under {}", args.out.display()))?;
    if !args.quiet {
        eprintln!(
            "{}: {} vehicles ({} left the scene, up to {} at once) over {} frames -> {}, {}",
            out.scene_name,
            out.stats.tracks,
            out.stats.completed,
            out.stats.max_simultaneous,
            out.stats.frames,
            files.map.display(),
            files.tracks.display()
        );
    }
    Ok(())
}
