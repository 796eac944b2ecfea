//! `hatn eval`: score the baselines (and a learned model) on recordings in the paper's
//! Table 2 layout.

use std::path::PathBuf;

use anyhow::Context as _;

use hatn_core::data::{ReadOptions, read_recordings};
use hatn_core::eval::learned::{AdaptationScores, ModelColumn, score_adaptation};
use hatn_core::eval::{
    EvalAccumulator, EvalConfig, EvalReport, assign_recording, evaluate_recording_with, fit_ridge,
};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::calibration::{CALIBRATION_FILE, Calibration, Coverage};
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
    /// Projection of the map: auto (the map's own statement, else UTM as INTERACTION), utm,
    /// utm:LAT,LON, tmerc:LAT,LON[,K], '+proj=tmerc ...', mgrs:GRID or local, as hatnd's
    /// --projection.
    #[arg(long, value_parser = crate::cli::parse_projection, value_name = "PROJECTION", conflicts_with = "origin")]
    pub projection: Option<hatn_core::map::ProjectionSetting>,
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
    /// With --model: serve with this weight of the model's linear fallback instead of its
    /// config's `edn.linear_blend` (0 to 1; the model must have one: `hatn fit-linear`); with
    /// the weight learned online, where it starts.
    #[arg(long, requires = "model", value_name = "W")]
    pub linear_blend: Option<f64>,
    /// With --model: learn the fallback's weight online from the recordings (`true`) or serve
    /// `edn.linear_blend` throughout (`false`), instead of the config's `edn.linear_online`.
    #[arg(long, requires = "model", value_name = "BOOL")]
    pub linear_online: Option<bool>,
    #[command(flatten)]
    pub mekf: crate::cli::MekfArgs,
    /// With --model: instead of scoring, time the model per batch of 8, 32, 64 and 128
    /// vehicles (burn forward, the served fast path, and fast path + MEKF) on the recordings'
    /// samples.
    #[arg(long, requires = "model")]
    pub speed: bool,
    /// With --model: fit the served uncertainty (the per-step radius holding 68 % of these
    /// recordings' true positions around mode 0) and write it to the model directory's
    /// calibration.json; run it on validation recordings, then measure coverage on others.
    #[arg(long, requires = "model")]
    pub calibrate: bool,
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
    let mut model = match &args.model {
        Some(dir) => Some(
            LearnedModel::load_configured(dir, |c| {
                if let Some(w) = args.linear_blend {
                    c.edn.linear_blend = w;
                }
                if let Some(on) = args.linear_online {
                    c.edn.linear_online = on;
                }
            })
            .with_context(|| format!("loading --model {}", dir.display()))?,
        ),
        None => None,
    };
    let map = Map::load_with(
        &args.map,
        crate::cli::projection(args.origin, &args.projection),
    )
    .with_context(|| format!("loading map {}", args.map.display()))?;
    let recordings =
        read_recordings(&args.tracks, &ReadOptions::default()).context("reading --tracks")?;
    if let (true, Some(dir)) = (args.speed, &args.model) {
        let report = crate::cli::speed::speed(&map, &recordings, dir, args.mekf.config()?)?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string(&report).context("writing JSON")?
            );
        } else {
            print!("{}", crate::cli::speed::table(&report));
        }
        return Ok(());
    }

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
    // One column for every recording, in the order given: what it learns online of the scene
    // carries over, as it does in one hatnd that is replayed these recordings one after another.
    let mut predictor = model.as_ref().map(ModelColumn::new);
    for rec in &recordings {
        let assigned = assign_recording(&map, rec);
        let mut routing = match args.route {
            RouteMode::Oracle => Routing::oracle(&map, rec, assigned.clone()),
            RouteMode::Inferred => Routing::inferred(&map, rec),
        };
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
        // The time-ordered pass: adaptation, and the per-sample errors of calibration and
        // coverage.
        let calibrated = model.as_ref().is_some_and(|m| m.calibration.is_some());
        if let (true, Some(m)) = (args.adapt || args.calibrate || calibrated, &model) {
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
    if let (true, Some(m), Some(dir)) = (args.calibrate, model.as_mut(), &args.model) {
        let mut c = Calibration::from_errors(&adaptation.base_errors)
            .context("no samples to calibrate the model on")?;
        let adapted =
            args.adapt && c.fit_adapted(&adaptation.adapted_errors, &adaptation.adapted_spreads);
        c.save(dir)?;
        eprintln!(
            "calibrated {} on {} samples: sigma {:.3} m at 0.3 s, {:.3} at 1 s, {:.3} at 2 s, {:.3} at 3 s",
            dir.join(CALIBRATION_FILE).display(),
            c.samples,
            c.sigma_m[2],
            c.sigma_m[9],
            c.sigma_m[19],
            c.sigma_m[29]
        );
        if let (true, Some(a)) = (adapted, &c.adapted) {
            let at = |k: usize| {
                format!(
                    "{:.2} x sqrt(u^2 + {:.4}^2)",
                    a.sigma_per_spread[k],
                    a.spread_offset_m2[k].sqrt()
                )
            };
            eprintln!(
                "  adapted ({} samples; u the filter spread, m): {} at 0.3 s, {} at 1 s, {} at 3 s",
                a.samples,
                at(2),
                at(9),
                at(29)
            );
        }
        m.calibration = Some(c);
    }
    let coverage = model
        .as_ref()
        .and_then(|m| m.calibration.as_ref())
        .map(|c| coverage_of(&adaptation, c, args.adapt));
    let adapt_json = args.adapt.then(|| adaptation_json(&adaptation, &mekf));
    if args.json {
        let mut v = report.json();
        if let (Some(a), Some(obj)) = (adapt_json, v.as_object_mut()) {
            obj.insert("adaptation".into(), a);
        }
        if let (Some(c), Some(obj)) = (&coverage, v.as_object_mut()) {
            obj.insert("coverage".into(), coverage_json(c));
        }
        println!("{v}");
    } else {
        print!("{}", report.table());
        if args.adapt {
            print!("{}", adaptation_table(&adaptation, &mekf));
        }
        if let Some(c) = &coverage {
            print!("{}", coverage_table(c));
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

/// The horizons coverage is reported at (0-based steps) and their names.
const COVERAGE_AT: [(usize, &str); 4] = [(2, "0.3s"), (9, "1s"), (19, "2s"), (29, "3s")];

/// Coverage of the calibrated radius around mode 0, trained and (with `--adapt`) adapted, each
/// sample with the radius hatnd serves it (adapted: scaled by the vehicle's filter spread where
/// the calibration has an adapted fit).
pub fn coverage_of(
    a: &AdaptationScores,
    c: &Calibration,
    adapted: bool,
) -> Vec<(&'static str, Coverage)> {
    // `spreads`: each sample's filter spread (`None` for the trained layer).
    let cover = |errors: &[[f32; hatn_types::T_F]], spreads: Option<&[Option<f32>]>| {
        let mut cov = Coverage::default();
        let mut sigma = [0.0f32; hatn_types::T_F];
        for (i, e) in errors.iter().enumerate() {
            c.sigma_into(
                spreads.and_then(|s| s.get(i).copied().flatten()),
                &mut sigma,
            );
            cov.add(e, &sigma);
        }
        cov
    };
    let mut out = vec![("hatn", cover(&a.base_errors, None))];
    if adapted {
        out.push((
            "hatn_adapted",
            cover(&a.adapted_errors, Some(&a.adapted_spreads)),
        ));
    }
    out
}

fn coverage_json(c: &[(&str, Coverage)]) -> serde_json::Value {
    let mut obj = serde_json::Map::new();
    for (name, cov) in c {
        let mut m = serde_json::Map::new();
        for (k, at) in COVERAGE_AT {
            let [one, two] = cov.at(k);
            m.insert(
                at.into(),
                serde_json::json!({"1sigma": one, "2sigma": two, "mean_sigma_m": cov.mean_sigma(k)}),
            );
        }
        let [one, two] = cov.overall();
        m.insert(
            "all".into(),
            serde_json::json!({"1sigma": one, "2sigma": two}),
        );
        m.insert("samples".into(), cov.samples().into());
        obj.insert((*name).into(), m.into());
    }
    obj.into()
}

fn coverage_table(c: &[(&str, Coverage)]) -> String {
    let mut out = String::from(
        "\ncoverage of the served sigma (fraction of true positions within 1 sigma / 2 sigma; mean 1 sigma, m)\n",
    );
    out += &format!("  {:<14}", "method");
    for (_, at) in COVERAGE_AT {
        out += &format!(" {at:>13}");
    }
    out += &format!(" {:>13} {:>10}\n", "all steps", "sigma 3 s");
    for (name, cov) in c {
        out += &format!("  {name:<14}");
        for (k, _) in COVERAGE_AT {
            let [one, two] = cov.at(k);
            out += &format!("   {one:.3}/{two:.3}");
        }
        let [one, two] = cov.overall();
        out += &format!(
            "   {one:.3}/{two:.3} {:>10.3}\n",
            cov.mean_sigma(hatn_types::T_F - 1)
        );
    }
    out
}
