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
/// underscores, see daemon/hatnd/deploy/hatnd.toml), then the flags below; RUST_LOG, when set,
/// wins over the file's `log`. Under systemd (Type=notify) hatnd reports READY=1 once its
/// services are open and pings the watchdog (WatchdogSec=) from its loop.
///
/// Exit status: 0 stopped by a signal; 2 bad command line; 78 bad configuration (the file,
/// a value, the map or the model: restarting will not help); 69 the shared memory is not to
/// be had (another hatnd serves the prefix, a service is held by another wire layout or left
/// corrupted, or iceoryx2's files belong to another user); 70 an internal error.
#[derive(Debug, Parser)]
#[command(name = "hatnd", version)]
struct Args {
    /// TOML config file; flags override its values
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Load and check map, model and config, print the resolved configuration as TOML (a
    /// file --config takes), and exit
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    settings: Settings,
}

/// Why hatnd stops with an error, by the exit status a service manager acts on (sysexits.h).
#[derive(Debug, thiserror::Error)]
enum Failure {
    /// EX_CONFIG: the configuration is wrong; systemd does not restart (RestartPreventExitStatus).
    #[error("{0:#}")]
    Config(anyhow::Error),
    /// EX_UNAVAILABLE: the shared memory is not to be had (see `hatnd::Unavailable`).
    #[error("{0:#}")]
    Unavailable(anyhow::Error),
    /// EX_SOFTWARE: anything else.
    #[error("{0:#}")]
    Internal(anyhow::Error),
}

impl Failure {
    fn exit_code(&self) -> u8 {
        match self {
            Failure::Config(_) => 78,
            Failure::Unavailable(_) => 69,
            Failure::Internal(_) => 70,
        }
    }

    /// An error of serving: unavailable shared memory is told apart from the rest.
    fn of_serving(e: anyhow::Error) -> Self {
        if service::is_unavailable(&e) {
            Failure::Unavailable(e)
        } else {
            Failure::Internal(e)
        }
    }
}

/// Defaults, then the file, then RUST_LOG (the log filter only), then the flags.
fn resolve(args: &Args) -> anyhow::Result<ServiceConfig> {
    let file = match &args.config {
        Some(p) => Settings::from_file(p)?,
        None => Settings::default(),
    };
    let env = Settings::from_rust_log(std::env::var_os("RUST_LOG"))?;
    // Named as what the operator set, since no file or flag shows it.
    if args.settings.log.is_none()
        && let Some(f) = &env.log
    {
        EnvFilter::builder()
            .parse(f)
            .map_err(|e| anyhow::anyhow!("RUST_LOG = '{f}' is not a tracing filter: {e}"))?;
    }
    ServiceConfig::resolve(args.settings.clone().over(env).over(file)).context("bad settings")
}

fn init_tracing(filter: &str) -> anyhow::Result<()> {
    let filter = EnvFilter::builder()
        .parse(filter)
        .with_context(|| format!("bad log filter '{filter}'"))?;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    Ok(())
}

fn main_inner(args: &Args) -> Result<(), Failure> {
    let config = resolve(args).map_err(Failure::Config)?;
    init_tracing(config.log.as_deref().unwrap_or(hatnd::config::DEFAULT_LOG))
        .map_err(Failure::Config)?;
    let loaded = service::load(config).map_err(Failure::Config)?;
    if args.check {
        // The user hatnd runs as must own iceoryx2's files, as it will when serving.
        hatn_types::access::check().map_err(|e| Failure::Unavailable(e.into()))?;
        let toml = loaded.config.to_toml().map_err(Failure::Config)?;
        print!("{toml}");
        if let Some(m) = &loaded.map {
            // What clients expect (hatn_client::ClientConfig::expect_map); a comment, so the
            // output stays a file --config takes.
            println!(
                "# map_id {} (projection {})",
                hatn_types::map_id_hex(m.id),
                m.projection
            );
        }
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
    .map_err(Failure::of_serving)
}

fn main() -> ExitCode {
    // Usage errors exit 2 (clap's own), --help and --version 0.
    let args = Args::parse();
    // iceoryx2's own log speaks to the console; keep it to real problems.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match main_inner(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One clear line: the whole context chain, no backtrace.
            let line = e.to_string();
            let line: Vec<&str> = line
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            eprintln!("hatnd: error: {}", line.join(" "));
            ExitCode::from(e.exit_code())
        }
    }
}
