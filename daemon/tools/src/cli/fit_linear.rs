//! `hatn fit-linear`: fit (or refit) a model directory's linear fallback (`edn.linear`) on its
//! training recordings and set its blend, without training the networks again. `hatn train`
//! fits the same fallback, the same way, as its last stage.

use std::path::PathBuf;

use anyhow::Context as _;

use hatn_core::data::{ReadOptions, read_recordings};
use hatn_core::learned::calibration::CALIBRATION_FILE;
use hatn_core::learned::model::{CONFIG_FILE, WEIGHTS_FILE};
use hatn_core::learned::weights::WeightFile;
use hatn_core::map::Map;
use hatn_model::HatnConfig;
use hatn_model::model::insert_linear;
use hatn_model::train::fit_linear;

#[derive(Debug, clap::Args)]
pub struct FitLinearArgs {
    /// Model directory (`hatn train --out`) to add the fallback to.
    #[arg(long)]
    pub model: PathBuf,
    /// Lanelet2 map (.osm) of the recordings.
    #[arg(long)]
    pub map: PathBuf,
    /// Projection of the map: auto (the map's own statement, else UTM as INTERACTION), utm,
    /// utm:LAT,LON, tmerc:LAT,LON[,K], '+proj=tmerc ...', mgrs:GRID or local, as hatnd's
    /// --projection.
    #[arg(long, value_parser = crate::cli::parse_projection, value_name = "PROJECTION")]
    pub projection: Option<hatn_core::map::ProjectionSetting>,
    /// The model's training recordings (files, or directories of *.csv).
    #[arg(long, num_args = 1.., required = true)]
    pub tracks: Vec<PathBuf>,
    /// The fallback's weight in every served increment, 0 to 1 (default: the config's
    /// `edn.linear_blend`, or the built-in default where the model has no fallback yet).
    #[arg(long)]
    pub blend: Option<f64>,
}

pub fn run(args: FitLinearArgs) -> anyhow::Result<()> {
    let config_path = args.model.join(CONFIG_FILE);
    let mut config = HatnConfig::load(&config_path)?;
    let blend = args.blend.unwrap_or(if config.edn.linear {
        config.edn.linear_blend
    } else {
        HatnConfig::default().edn.linear_blend
    });
    if !config.edn.linear {
        // A model without a fallback gets the default way of serving one.
        let d = HatnConfig::default().edn;
        config.edn.linear_online = d.linear_online;
        config.edn.linear_prior_m = d.linear_prior_m;
        config.edn.linear_half_life_s = d.linear_half_life_s;
    }
    config.edn.linear = true;
    config.edn.linear_blend = blend;
    config.validate().context("--blend")?;
    let map = Map::load_with(&args.map, args.projection.clone().unwrap_or_default())
        .with_context(|| format!("loading map {}", args.map.display()))?;
    let recs =
        read_recordings(&args.tracks, &ReadOptions::default()).context("reading --tracks")?;
    let train = super::train::dataset(&map, &recs, config.train.stride, "train", false);
    anyhow::ensure!(train.n > 0, "no training samples in --tracks");
    let (weight, bias) = fit_linear(&train)?;
    // A directory from before (`weights.bin`) is rewritten as safetensors, its old file removed.
    let (mut weights, _) = WeightFile::load_dir(&args.model)?;
    insert_linear(&mut weights, weight, bias);
    weights.save(&args.model.join(WEIGHTS_FILE))?;
    hatn_model::model::remove_legacy_weights(&args.model)?;
    config.save(&config_path)?;
    eprintln!(
        "linear fallback fitted on {} samples, blend {blend}, written to {}",
        train.n,
        args.model.display()
    );
    if args.model.join(CALIBRATION_FILE).exists() {
        eprintln!(
            "note: {CALIBRATION_FILE} was fitted to the model before; run `hatn eval --calibrate` again"
        );
    }
    Ok(())
}
