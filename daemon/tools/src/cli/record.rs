//! `hatn record`: what a running hatnd saw and said (perception snapshots, prediction frames,
//! heartbeats) into one MCAP file, with the scene `hatn view` shows, until Ctrl-C (SIGINT),
//! SIGTERM or `--duration-s`.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, bail};

use crate::observe::{signalled, stop_on_signals};
use crate::recording::session::{self, RecordOptions, RecordSummary};
use hatn_core::map::Map;

#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Service prefix of the hatnd to record.
    #[arg(long, default_value = hatn_types::service::DEFAULT_PREFIX)]
    pub prefix: String,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many seconds of recording (counted from when hatnd answers).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Lanelet2 map hatnd serves, drawn once into the recording's scene.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn text(s: &RecordSummary) -> String {
    let mut out = format!(
        "recorded {}: {} snapshots, {} frames, {} heartbeats, {} scene updates in {:.1} s",
        s.path.display(),
        s.counts.snapshots,
        s.counts.frames,
        s.counts.heartbeats,
        s.counts.scene_updates,
        s.wall_s
    );
    if s.frames_missed > 0 || s.dropped > 0 {
        out += &format!(
            "\n  incomplete: {} frames missed (the reader fell behind), {} messages dropped (the writer fell behind)",
            s.frames_missed, s.dropped
        );
    }
    out
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let duration = match args.duration_s {
        Some(d) if d.is_finite() && d > 0.0 => Some(Duration::from_secs_f64(d)),
        Some(_) => bail!("--duration-s must be a positive number of seconds"),
        None => None,
    };
    let map = match &args.map {
        Some(p) => Some(Arc::new(
            Map::load(p).with_context(|| format!("loading map {}", p.display()))?,
        )),
        None => None,
    };
    stop_on_signals();
    let rec = session::start(RecordOptions {
        prefix: args.prefix.clone(),
        out: args.out.clone(),
        map,
        duration,
    })?;
    while !rec.wait_ready(Duration::from_millis(100)) {
        if signalled() || rec.ended() {
            break;
        }
    }
    if !rec.ended() && !signalled() {
        eprintln!(
            "hatn record: recording hatnd on prefix '{}' into {} (Ctrl-C to stop)",
            args.prefix,
            args.out.display()
        );
    }
    while !signalled() && !rec.ended() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let summary = rec.finish()?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).context("writing JSON")?
        );
    } else {
        println!("{}", text(&summary));
    }
    Ok(())
}
