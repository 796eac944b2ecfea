//! `hatn eval`: score the baselines (and a learned model) on recordings in the paper's
//! Table 2 layout.

use std::path::PathBuf;

use anyhow::Context as _;

use hatn_core::data::{ReadOptions, read_recordings};
use hatn_core::eval::{
    EvalAccumulator, EvalConfig, EvalReport, assign_recording, evaluate_recording_with, fit_ridge,
};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::eval::ModelColumn;
use hatn_core::map::Map;
use hatn_core::scene::{RouteMode, Routing};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Lanelet2 map (.osm) of the recordings.
    #[arg(long)]
    pub map: PathBuf,
    /// Projection origin LAT,LON in degrees (default: the map's own; lat/lon (0, 0) for
    /// INTERACTION maps, whose recordings are in that frame).
    #[arg(long, value_parser = crate::cli::parse_origin, value_name = "LAT,LON")]
    pub origin: Option<hatn_core::map::Origin>,
    /// Track files, or directories of them (their *.csv files, in name order).
    #[arg(long, num_args = 1.., required = true)]
    pub tracks: Vec<PathBuf>,
    /// Directory of a trained HATN model (`hatn train --out`) to score beside the baselines.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// One sample every this many frames.
    #[arg(long, default_value_t = 10)]
    pub stride: usize,
    /// Reference paths: each vehicle's true one (oracle, as the paper) or inferred from the past.
    #[arg(long, value_enum, default_value_t = RouteMode::Oracle)]
    pub route: RouteMode,
    /// Map of the --fit recordings (default: --map).
    #[arg(long, requires = "fit")]
    pub fit_map: Option<PathBuf>,
    /// Recordings to fit the linear baselines (ridge, ridge_path) on; without it their columns
    /// are left out.
    #[arg(long, num_args = 1..)]
    pub fit: Vec<PathBuf>,
    /// Stride of the fitting windows.
    #[arg(long, default_value_t = 1)]
    pub fit_stride: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write a plot (PNG) of the mean error at each future step per method.
    #[arg(long, value_name = "PNG")]
    pub error_by_step: Option<PathBuf>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    if args.stride == 0 {
        anyhow::bail!("--stride must be at least 1");
    }
    let model = match &args.model {
        Some(dir) => Some(
            LearnedModel::load(dir)
                .with_context(|| format!("loading --model {}", dir.display()))?,
        ),
        None => None,
    };
    let map = Map::load_with(&args.map, args.origin.unwrap_or_default())
        .with_context(|| format!("loading map {}", args.map.display()))?;
    let recordings =
        read_recordings(&args.tracks, &ReadOptions::default()).context("reading --tracks")?;

    let ridge = if args.fit.is_empty() {
        None
    } else {
        let fit_map = match &args.fit_map {
            Some(p) => {
                Some(Map::load(p).with_context(|| format!("loading --fit-map {}", p.display()))?)
            }
            None => None,
        };
        let fit_recs =
            read_recordings(&args.fit, &ReadOptions::default()).context("reading --fit")?;
        let models = fit_ridge(fit_map.as_ref().unwrap_or(&map), &fit_recs, args.fit_stride)?;
        Some(models)
    };

    let cfg = EvalConfig {
        stride: args.stride,
        route: args.route,
        ..EvalConfig::default()
    };
    let mut acc = EvalAccumulator::with_methods(ridge.is_some(), model.is_some());
    for rec in &recordings {
        let assigned = assign_recording(&map, rec);
        let mut routing = match args.route {
            RouteMode::Oracle => Routing::oracle(&map, rec, assigned.clone()),
            RouteMode::Inferred => Routing::inferred(&map, rec),
        };
        let mut predictor = model.as_ref().map(ModelColumn::new);
        evaluate_recording_with(
            &mut routing,
            &assigned,
            ridge.as_ref(),
            predictor
                .as_mut()
                .map(|p| p as &mut dyn hatn_core::eval::LearnedPredictor),
            &cfg,
            &mut acc,
        )
        .with_context(|| format!("scoring the model on {}", rec.name))?;
    }
    let report = EvalReport::new(
        map.name.clone(),
        recordings.len(),
        args.route,
        args.stride,
        &acc,
        ridge.as_ref(),
    );

    if let Some(png) = &args.error_by_step {
        let series = report.step_series();
        crate::render::plot::line_plot(
            png,
            &format!("{}: mean error by future step", map.name),
            &series,
            "future step (0.1 s)",
            "mean displacement error (m)",
        )
        .with_context(|| format!("writing {}", png.display()))?;
    }
    if args.json {
        println!("{}", report.json());
    } else {
        print!("{}", report.table());
    }
    Ok(())
}
