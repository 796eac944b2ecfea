//! `hatn eval`: score the baselines (and a learned model) on recordings in the paper's
//! Table 2 layout.

use std::path::PathBuf;

use anyhow::Context as _;

use hatn_core::data::{ReadOptions, read_recordings};
use hatn_core::eval::{
    EvalAccumulator, EvalConfig, EvalReport, assign_recording, evaluate_recording_with, fit_ridge,
};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::eval::{AdaptationScores, ModelColumn, score_adaptation};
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
    /// With --model: also replay every vehicle in time order with online adaptation of its EDN
    /// output layer (MEKF, τ = 1) and score the adapted model beside the trained one.
    #[arg(long, requires = "model")]
    pub adapt: bool,
    /// MEKF initial covariance P0 = p0 · I.
    #[arg(long, default_value_t = MekfConfig::default().p0)]
    pub mekf_p0: f32,
    /// MEKF forgetting factor λ.
    #[arg(long, default_value_t = MekfConfig::default().lambda)]
    pub mekf_lambda: f32,
    /// MEKF measurement noise R = σ_r · I.
    #[arg(long, default_value_t = MekfConfig::default().sigma_r)]
    pub mekf_sigma_r: f32,
    /// MEKF process noise Q = σ_q · I.
    #[arg(long, default_value_t = MekfConfig::default().sigma_q)]
    pub mekf_sigma_q: f32,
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
    let mut adaptation = AdaptationScores::default();
    let mekf = MekfConfig {
        p0: args.mekf_p0,
        lambda: args.mekf_lambda,
        sigma_r: args.mekf_sigma_r,
        sigma_q: args.mekf_sigma_q,
    };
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
        if let (true, Some(m)) = (args.adapt, &model) {
            score_adaptation(
                &mut routing,
                &assigned,
                m,
                &cfg.scene,
                mekf,
                args.stride,
                &mut adaptation,
            );
        }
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
    let adapt_json = args.adapt.then(|| {
        serde_json::json!({
            "samples": adaptation.base.samples(),
            "hatn": adaptation.base.summary(),
            "hatn_adapted": adaptation.adapted.summary(),
            "updates": adaptation.updates,
            "resets": adaptation.resets,
            "mekf": {"p0": mekf.p0, "lambda": mekf.lambda, "sigma_r": mekf.sigma_r, "sigma_q": mekf.sigma_q},
        })
    });
    if args.json {
        let mut v = report.json();
        if let (Some(a), Some(obj)) = (adapt_json, v.as_object_mut()) {
            obj.insert("adaptation".into(), a);
        }
        println!("{v}");
    } else {
        print!("{}", report.table());
        if args.adapt {
            let (b, a) = (adaptation.base.summary(), adaptation.adapted.summary());
            println!(
                "adaptation (MEKF, tau 1; p0 {}, lambda {}, sigma_r {}, sigma_q {}) on {} samples: ADE 0.3 s {:.4} -> {:.4}, ADE 3 s {:.4} -> {:.4}, FDE 3 s {:.4} -> {:.4}; {} updates, {} resets",
                mekf.p0,
                mekf.lambda,
                mekf.sigma_r,
                mekf.sigma_q,
                adaptation.base.samples(),
                b.ade_0_3s,
                a.ade_0_3s,
                b.ade_3s,
                a.ade_3s,
                b.fde_3s,
                a.fde_3s,
                adaptation.updates,
                adaptation.resets
            );
        }
    }
    Ok(())
}
