//! hatnd: the HATN prediction service. See `hatnd --help` and daemon/hatnd/deploy/.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use hatnd::{self as service, RunOptions, ServiceConfig, Settings};
use tracing_subscriber::EnvFilter;

/// HATN prediction daemon: reads perception snapshots from iceoryx2 shared memory
/// (PREFIX/perception), predicts every agent 3 s ahead, and publishes prediction frames in
/// shared memory (PREFIX/predictions) with a heartbeat (PREFIX/heartbeat). Stop it with
/// SIGINT or SIGTERM.
///
/// Settings come from defaults, then the --config TOML file (keys are the flag names with
/// underscores, see daemon/hatnd/deploy/hatnd.toml), then the flags below.
#[derive(Debug, Parser)]
#[command(name = "hatnd", version)]
struct Args {
    /// TOML config file; flags override its values
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Load and check map, model and config, print the resolved settings, and exit
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    settings: Settings,
}

fn resolve(args: &Args) -> anyhow::Result<ServiceConfig> {
    let file = match &args.config {
        Some(p) => Settings::from_file(p)?,
        None => Settings::default(),
    };
    ServiceConfig::resolve(args.settings.clone().over(file)).context("bad settings")
}

fn init_tracing(filter: Option<&str>) -> anyhow::Result<()> {
    let filter = match filter {
        Some(f) => EnvFilter::try_new(f).with_context(|| format!("bad log filter '{f}'"))?,
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    // iceoryx2's own log speaks to the console; keep it to real problems.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let result = resolve(&args).and_then(|config| {
        init_tracing(config.log.as_deref())?;
        let loaded = service::load(config)?;
        if args.check {
            println!("{:#?}", loaded.config);
            return Ok(());
        }
        service::run(
            loaded,
            RunOptions {
                handle_signals: true,
                stop: None,
            },
        )
        .map(|_| ())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One clear line: the whole context chain, no backtrace.
            eprintln!("hatnd: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
