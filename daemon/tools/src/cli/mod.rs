//! The `hatn` command line: one file per subcommand, each owning its argument struct.

use clap::{Parser, Subcommand};
use hatn_core::learned::adapt::MekfConfig;

pub mod bench;
pub mod convert_model;
pub mod daemon;
pub mod demo;
pub mod eval;
pub mod fit_linear;
pub mod inspect;
pub mod record;
pub mod render;
pub mod replay;
pub mod replay_mcap;
pub mod simulate;
pub mod speed;
pub mod train;
pub mod view;

#[derive(Debug, Parser)]
#[command(
    name = "hatn",
    version,
    about = "HATN driving-behaviour prediction: inspect, render, simulate, evaluate, replay, view, record, train, fit-linear, convert-model, demo, bench"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load a Lanelet2 map and INTERACTION recordings and print what was read.
    Inspect(inspect::InspectArgs),
    /// Draw a map, its reference paths and conflict points, and the vehicles of one frame.
    Render(render::RenderArgs),
    /// Generate a synthetic scene (map and traffic) in the INTERACTION layout.
    Simulate(simulate::SimulateArgs),
    /// Score the baselines (and a learned model) on recordings, in the paper's Table 2 layout.
    Eval(eval::EvalArgs),
    /// Publish a recording (CSV, or an MCAP file of `hatn record`) to a running hatnd as live
    /// perception and score what comes back.
    Replay(replay::ReplayArgs),
    /// Show a running hatnd live in Foxglove (a WebSocket server, foxglove.sdk.v1).
    View(view::ViewArgs),
    /// Record what a running hatnd sees and says into an MCAP file (opens in Foxglove).
    Record(record::RecordArgs),
    /// Train the SGN and the EDN on recordings and write a model directory.
    Train(train::TrainArgs),
    /// Fit a model directory's linear fallback on its training recordings and set its blend.
    FitLinear(fit_linear::FitLinearArgs),
    /// Convert a model directory from before (`weights.bin`) to `weights.safetensors`,
    /// checked bit for bit.
    ConvertModel(convert_model::ConvertModelArgs),
    /// Simulate a scene, start hatnd, replay it through the client, and summarise.
    Demo(demo::DemoArgs),
    /// Measure the per-tick latency, its stages, memory per vehicle, and the IPC overhead.
    Bench(bench::BenchArgs),
}

/// `--origin LAT,LON` (degrees): the projection origin of a map, instead of the map's own.
pub fn parse_origin(v: &str) -> Result<hatn_core::map::Origin, String> {
    v.parse()
}

/// `--projection` (see hatnd's): how a map's lat/lon become metres.
pub fn parse_projection(v: &str) -> Result<hatn_core::map::ProjectionSetting, String> {
    v.parse()
}

/// The projection `--origin` or `--projection` asks for (clap lets only one be given).
pub fn projection(
    origin: Option<hatn_core::map::Origin>,
    projection: &Option<hatn_core::map::ProjectionSetting>,
) -> hatn_core::map::ProjectionSetting {
    match (origin, projection) {
        (_, Some(p)) => p.clone(),
        (Some(o), None) => o.into(),
        (None, None) => hatn_core::map::ProjectionSetting::Auto,
    }
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Inspect(a) => inspect::run(a),
        Command::Render(a) => render::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Replay(a) => replay::run(a),
        Command::View(a) => view::run(a),
        Command::Record(a) => record::run(a),
        Command::Train(a) => train::run(a),
        Command::FitLinear(a) => fit_linear::run(a),
        Command::ConvertModel(a) => convert_model::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Bench(a) => bench::run(a),
    }
}

/// The online adaptation settings of `hatn eval --adapt` and `hatn replay --adapt` (hatnd's
/// `--mekf-*` settings, with the same defaults).
#[derive(Debug, Clone, clap::Args)]
pub struct MekfArgs {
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
    /// Steps τ of each MEKF correction (1 to 10).
    #[arg(long, alias = "tau", default_value_t = MekfConfig::default().tau)]
    pub mekf_tau: usize,
    /// Decoding steps that use the adapted layer (tau to 30; the trained layer after them).
    #[arg(long, default_value_t = MekfConfig::default().horizon)]
    pub mekf_horizon: usize,
    /// Linearise each correction at the current parameters (re-predict the past).
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL",
          default_value_t = MekfConfig::default().relinearize)]
    pub mekf_relinearize: bool,
}

impl MekfArgs {
    pub fn config(&self) -> anyhow::Result<MekfConfig> {
        let c = MekfConfig {
            p0: self.mekf_p0,
            lambda: self.mekf_lambda,
            sigma_r: self.mekf_sigma_r,
            sigma_q: self.mekf_sigma_q,
            tau: self.mekf_tau,
            horizon: self.mekf_horizon,
            relinearize: self.mekf_relinearize,
        };
        c.validate()?;
        Ok(c)
    }
}
