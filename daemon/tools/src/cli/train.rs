//! `hatn train`: build the offline dataset (oracle routes, labels from the future), train the
//! SGN then the EDN with a validation pass each epoch and early stopping, and write the best
//! model (config.json, sgn.bpk, edn.bpk) and a JSON-lines training log into the output directory.

use std::io::{IsTerminal, Write as _};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use hatn_core::data::{ReadOptions, Recording, read_recordings, windows};
use hatn_core::map::Map;
use hatn_core::scene::SceneConfig;
use hatn_model::config::IntentionSignal;
use hatn_model::train::{EpochLog, Progress, train_from};
use hatn_model::{CpuBackend, Dataset, HatnConfig};

pub const LOG_FILE: &str = "train_log.jsonl";

/// When the EDN's skip path is fitted, if at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SkipFit {
    /// Fitted after the EDN has trained without one, with gains on the EDN's changes of each
    /// increment (`edn.skip_gain`).
    After,
    /// Fitted to what the EDN leaves, after it has trained without one (no gains).
    AfterWithoutGain,
    /// Fitted to the targets before the EDN trains, and held while it does.
    Before,
    /// No skip path.
    None,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Lanelet2 map (.osm) of the recordings.
    #[arg(long)]
    pub map: PathBuf,
    /// Projection of the map: auto (the map's own statement, else UTM as INTERACTION), utm,
    /// utm:LAT,LON, tmerc:LAT,LON[,K], '+proj=tmerc ...', mgrs:GRID or local, as hatnd's
    /// --projection.
    #[arg(long, value_parser = crate::cli::parse_projection, value_name = "PROJECTION")]
    pub projection: Option<hatn_core::map::ProjectionSetting>,
    /// Training recordings (files, or directories of *.csv).
    #[arg(long, num_args = 1.., required = true)]
    pub tracks: Vec<PathBuf>,
    /// Validation recordings (choose epochs and weights; never trained on).
    #[arg(long, num_args = 1.., required = true)]
    pub val: Vec<PathBuf>,
    /// Output directory for the model and the training log.
    #[arg(long)]
    pub out: PathBuf,
    /// Most epochs of every stage (default: the config's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of the initial weights and the batch order.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Window stride (frames) of the training samples (default: the config's).
    #[arg(long)]
    pub stride: Option<usize>,
    /// A config JSON to start from (default: built-in sizes; see config.json of any model).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The small sizes of the tests (fast, for simulated scenes).
    #[arg(long, conflicts_with = "config")]
    pub tiny: bool,
    /// Ablation (the paper's Table 4): what the EDN decoder is told of the intention.
    #[arg(long, value_enum)]
    pub intention: Option<IntentionSignal>,
    /// Ablation: the SGN encodes only the current step of each node, not the T_H past steps.
    #[arg(long)]
    pub no_temporal: bool,
    /// Centre each node's goal mixture on its vehicle's constant-speed 3 s distance
    /// (`sgn.goal_from_speed`, off by default; the network learns the departure from it).
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    pub goal_from_speed: Option<bool>,
    /// Extra loss weight of the near horizon (`edn.near_weight`: step k weighs 1 + W/k).
    #[arg(long, value_name = "W")]
    pub near_weight: Option<f64>,
    /// Take the SGN of this model directory (trained with the same SGN settings) and train only
    /// the EDN: for the EDN's ablations, which do not change the SGN.
    #[arg(long, value_name = "DIR")]
    pub sgn_from: Option<PathBuf>,
    /// The EDN's linear skip path from the history to the increments (`edn.skip`,
    /// `edn.skip_after`, `edn.skip_gain`): fitted after the EDN has trained without it, with
    /// gains on the EDN's changes (the default) or without, before (and held while the EDN
    /// trains), or none. See docs/results.md on the skip path and position noise.
    #[arg(long, value_enum)]
    pub skip: Option<SkipFit>,
    /// Weight of the linear fallback in every served increment (`edn.linear_blend`, 0 to 1;
    /// 0 leaves the EDN's increments exactly).
    #[arg(long, value_name = "W")]
    pub linear_blend: Option<f64>,
    /// CPU backend.
    #[arg(long, value_enum, default_value_t = CpuBackend::Flex)]
    pub backend: CpuBackend,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

struct Bars {
    bar: ProgressBar,
    quiet: bool,
}

impl Progress for Bars {
    fn stage(&mut self, name: &'static str, epochs: usize, batches: usize) {
        self.bar.set_length((epochs * batches) as u64);
        self.bar.set_position(0);
        self.bar.set_message(name);
    }

    fn batch(&mut self, loss: f64) {
        self.bar.inc(1);
        self.bar.set_prefix(format!("{loss:.4}"));
    }

    fn epoch(&mut self, l: &EpochLog) {
        if !self.quiet {
            self.bar.println(format!(
                "{} epoch {}: train {:.4}  val {:.4}  metric {:.4}  extra {:.4}{}  ({:.0} s)",
                l.stage,
                l.epoch,
                l.train_loss,
                l.val_loss,
                l.val_metric,
                l.val_extra,
                if l.best { "  best" } else { "" },
                l.seconds
            ));
        }
    }
}

fn bar(quiet: bool, template: &str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

pub(crate) fn dataset(
    map: &Map,
    recs: &[Recording],
    stride: usize,
    what: &str,
    quiet: bool,
) -> Dataset {
    let total: usize = recs.iter().map(|r| windows(r, stride).len()).sum();
    let b = bar(quiet, "{msg} [{bar:40}] {pos}/{len} windows, {eta}");
    b.set_length(total as u64);
    b.set_message(format!("building {what} samples"));
    let (d, stats) = Dataset::build(map, recs, stride, &SceneConfig::default(), |n| {
        b.inc(n as u64)
    });
    b.finish_and_clear();
    if !quiet {
        eprintln!(
            "{what}: {} samples from {} windows ({} without a path, {} without a full future, {} labels dropped)",
            d.n, stats.windows, stats.unassigned, stats.no_future, stats.labels_dropped
        );
    }
    d
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let mut config = match (&args.config, args.tiny) {
        (Some(p), _) => HatnConfig::load(p)?,
        (None, true) => HatnConfig::tiny(),
        (None, false) => HatnConfig::default(),
    };
    if let Some(e) = args.epochs {
        config.train.sgn_epochs = e;
        config.train.edn_epochs = e;
        config.train.edn_epochs_predicted_goal = config.train.edn_epochs_predicted_goal.min(e);
    }
    if let Some(s) = args.seed {
        config.train.seed = s;
    }
    if let Some(s) = args.stride {
        anyhow::ensure!(s > 0, "--stride must be at least 1");
        config.train.stride = s;
    }
    if let Some(i) = args.intention {
        config.edn.intention = i;
    }
    if args.no_temporal {
        config.sgn.temporal = false;
    }
    if let Some(on) = args.goal_from_speed {
        config.sgn.goal_from_speed = on;
    }
    if let Some(fit) = args.skip {
        config.edn.skip = fit != SkipFit::None;
        config.edn.skip_after = matches!(fit, SkipFit::After | SkipFit::AfterWithoutGain);
        config.edn.skip_gain = fit == SkipFit::After;
    }
    if let Some(w) = args.near_weight {
        config.edn.near_weight = w;
    }
    if let Some(w) = args.linear_blend {
        config.edn.linear = true;
        config.edn.linear_blend = w;
    }
    config.validate()?;

    let map = Map::load_with(&args.map, args.projection.clone().unwrap_or_default())
        .with_context(|| format!("loading map {}", args.map.display()))?;
    let train_recs =
        read_recordings(&args.tracks, &ReadOptions::default()).context("reading --tracks")?;
    let val_recs = read_recordings(&args.val, &ReadOptions::default()).context("reading --val")?;
    let train_set = dataset(&map, &train_recs, config.train.stride, "train", args.quiet);
    // Validation on the protocol's stride, as `hatn eval` scores.
    let val_set = dataset(&map, &val_recs, 10, "validation", args.quiet);

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let log_path = args.out.join(LOG_FILE);
    let mut log = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let command: Vec<String> = std::env::args().collect();
    writeln!(
        log,
        "{}",
        serde_json::json!({
            "command": command,
            "backend": args.backend.name(),
            "train_samples": train_set.n,
            "val_samples": val_set.n,
            "config": config,
        })
    )
    .with_context(|| format!("writing {}", log_path.display()))?;

    let mut bars = Bars {
        bar: bar(
            args.quiet,
            "{msg} loss {prefix} [{bar:40}] {pos}/{len} batches, {eta}",
        ),
        quiet: args.quiet,
    };
    let model = train_from(
        &config,
        &train_set,
        &val_set,
        args.backend,
        args.sgn_from.as_deref(),
        &mut bars,
        &mut |line| {
            let text = serde_json::to_string(line).context("encoding a log line")?;
            writeln!(log, "{text}").with_context(|| format!("writing {}", log_path.display()))
        },
    )?;
    bars.bar.finish_and_clear();
    model.save(&args.out)?;
    let secs = t0.elapsed().as_secs_f64();
    writeln!(log, "{}", serde_json::json!({"wall_s": secs}))
        .with_context(|| format!("writing {}", log_path.display()))?;
    if !args.quiet {
        eprintln!(
            "model written to {} in {secs:.0} s ({} backend)",
            args.out.display(),
            args.backend.name()
        );
    }
    Ok(())
}
