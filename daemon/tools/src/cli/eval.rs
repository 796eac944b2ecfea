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
    /// output layer (MEKF over the last τ steps) and score the adapted model beside the
    /// trained one (`hatn_adapted`), with the paper's ADE 1–4.
    #[arg(long, requires = "model")]
    pub adapt: bool,
    #[command(flatten)]
    pub mekf: crate::cli::MekfArgs,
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
    let mekf = args.mekf.config()?;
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
    let adapt_json = args.adapt.then(|| adaptation_json(&adaptation, &mekf));
    if args.json {
        let mut v = report.json();
        if let (Some(a), Some(obj)) = (adapt_json, v.as_object_mut()) {
            obj.insert("adaptation".into(), a);
        }
        println!("{v}");
    } else {
        print!("{}", report.table());
        if args.adapt {
            print!("{}", adaptation_table(&adaptation, &mekf));
        }
    }
    Ok(())
}

const PAPER_ADE: [&str; 4] = [
    "ADE 1 (past tau steps, re-predicted)",
    "ADE 2 (next tau steps)",
    "ADE 3 (past horizon, re-predicted)",
    "ADE 4 (next horizon)",
];

pub fn adaptation_json(a: &AdaptationScores, mekf: &MekfConfig) -> serde_json::Value {
    let paper: serde_json::Map<String, serde_json::Value> = a
        .paper
        .ade
        .iter()
        .enumerate()
        .map(|(i, [base, adapted])| {
            (
                format!("ade{}", i + 1),
                serde_json::json!({"hatn": base.mean(), "hatn_adapted": adapted.mean()}),
            )
        })
        .collect();
    serde_json::json!({
        "samples": a.base.samples(),
        "hatn": a.base.summary(),
        "hatn_adapted": a.adapted.summary(),
        "paper": paper,
        "updates": a.updates,
        "resets": a.resets,
        "mekf": mekf,
    })
}

fn change(before: f64, after: f64) -> String {
    format!("{:+.1} %", 100.0 * (after - before) / before)
}

pub fn adaptation_table(a: &AdaptationScores, mekf: &MekfConfig) -> String {
    let (b, x) = (a.base.summary(), a.adapted.summary());
    let mut out = format!(
        "\nonline adaptation (MEKF, tau {}, p0 {}, lambda {}, sigma_r {}, sigma_q {}) on {} samples, {} corrections, {} resets\n",
        mekf.tau,
        mekf.p0,
        mekf.lambda,
        mekf.sigma_r,
        mekf.sigma_q,
        a.base.samples(),
        a.updates,
        a.resets
    );
    out += &format!(
        "  {:<38} {:>9} {:>13} {:>9}\n",
        "metric (m)", "hatn", "hatn_adapted", "change"
    );
    for (name, p, q) in [
        ("ADE 0.3 s", b.ade_0_3s, x.ade_0_3s),
        ("ADE 3 s", b.ade_3s, x.ade_3s),
        ("FDE 3 s", b.fde_3s, x.fde_3s),
    ] {
        out += &format!("  {name:<38} {p:>9.4} {q:>13.4} {:>9}\n", change(p, q));
    }
    for (name, [p, q]) in PAPER_ADE.iter().zip(&a.paper.ade) {
        let (p, q) = (p.mean(), q.mean());
        out += &format!("  {name:<38} {p:>9.4} {q:>13.4} {:>9}\n", change(p, q));
    }
    out
}
