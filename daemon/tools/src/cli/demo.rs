//! `hatn demo`: the whole product in one command. Simulates a scene (or takes a recording),
//! starts hatnd as a child process, replays the scene through the real client as live
//! perception, prints a summary (vehicles, ticks, online ADE/FDE, latency seen by the client),
//! draws one predicted frame, and always stops the child.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hatn_client::{Client, ClientConfig};
use hatn_types::T_F;
use plotters::prelude::RGBAColor;
use serde::Serialize;

use super::daemon::{serve_child, start_daemon};
use super::replay::{self, KeptFrame, Rate, ReplayOptions, ReplayReport};
use crate::recording::session::{self, RecordOptions, RecordSummary};
use crate::render::header::Swatch;
use crate::render::style::track_color;
use crate::render::{KeyItem, SceneRenderer, TrajectoryKind, VehicleShape, scene_key};
use crate::sim::{SceneKind, SimConfig, simulate};
use hatn_core::data::{ReadOptions, Recording, read_file};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::calibration::CALIBRATION_FILE;
use hatn_core::learned::model::{CONFIG_FILE, WEIGHTS_FILE};
use hatn_core::map::Map;

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Synthetic scene to simulate.
    #[arg(long, value_enum, default_value_t = SceneKind::Intersection)]
    pub scene: SceneKind,
    /// Simulated seconds (10 frames each).
    #[arg(long, default_value_t = 60.0)]
    pub duration_s: f64,
    /// Simulation seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Replay this INTERACTION recording instead of simulating (needs --map).
    #[arg(long)]
    pub tracks: Option<PathBuf>,
    /// Map of --tracks.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Projection of --map, as hatnd's --projection (hatnd gets the same) [default: auto]
    #[arg(long, value_parser = crate::cli::parse_projection, value_name = "PROJECTION", requires = "map")]
    pub projection: Option<hatn_core::map::ProjectionSetting>,
    /// Publishing rate: frames per second, or `max`.
    #[arg(long, default_value = "max")]
    pub rate: Rate,
    /// Directory for the scene files and the picture [default: <temp dir>/hatn-demo]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What hatnd serves: `builtin` (the default model, trained by `hatn train` on simulated
    /// intersections; see `daemon/tools/models/README.md`), a model directory, or `none`
    /// (constant speed along inferred paths).
    #[arg(long, default_value = "builtin")]
    pub model: String,
    /// Also record the run (snapshots, frames, heartbeats, and the scene `hatn view` shows)
    /// into this MCAP file, to open in Foxglove or replay with `hatn replay --mcap`.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Model directory of the daemon child.
    #[arg(long, hide = true)]
    pub serve_model: Option<PathBuf>,
    /// Run as the daemon child (used when no hatnd binary sits beside hatn).
    #[arg(long, hide = true)]
    pub serve_prefix: Option<String>,
    /// Further hatnd flags of the daemon child, one each (e.g. `--serve-arg=--adapt`).
    #[arg(long, hide = true, allow_hyphen_values = true)]
    pub serve_arg: Vec<String>,
}

#[derive(Debug, Serialize)]
struct Summary {
    scene: String,
    /// How the daemon was started: the hatnd binary, or this binary in daemon mode.
    daemon: String,
    vehicles: usize,
    ticks: u64,
    samples: usize,
    picture: Option<PathBuf>,
    replay: ReplayReport,
    recording: Option<RecordSummary>,
}

/// The default model's files, compiled in so the demo works from any directory.
const BUILTIN_MODEL: [(&str, &[u8]); 3] = [
    (
        CONFIG_FILE,
        include_bytes!("../../models/sim-intersection/config.json"),
    ),
    (
        WEIGHTS_FILE,
        include_bytes!("../../models/sim-intersection/weights.safetensors"),
    ),
    (
        CALIBRATION_FILE,
        include_bytes!("../../models/sim-intersection/calibration.json"),
    ),
];

pub(crate) fn write_builtin_model(dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for (name, bytes) in BUILTIN_MODEL {
        let path = dir.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(dir.to_path_buf())
}

/// The scene to replay.
struct DemoScene {
    /// The map file hatnd gets, when the map loads.
    map_path: Option<PathBuf>,
    map: Option<Map>,
    recs: Vec<Recording>,
    name: String,
}

/// Simulates the scene (or reads the given one).
fn scene(args: &DemoArgs, out: &Path) -> anyhow::Result<DemoScene> {
    if args.tracks.is_some() != args.map.is_some() {
        bail!("--tracks and --map go together");
    }
    if let (Some(tracks), Some(map_path)) = (&args.tracks, &args.map) {
        let map = Map::load_with(map_path, args.projection.clone().unwrap_or_default())
            .with_context(|| format!("loading map {}", map_path.display()))?;
        let recs = read_file(tracks, &ReadOptions::default())
            .with_context(|| format!("reading {}", tracks.display()))?;
        let name = format!("{} on {}", tracks.display(), map.name);
        return Ok(DemoScene {
            map_path: Some(map_path.clone()),
            map: Some(map),
            recs,
            name,
        });
    }
    let cfg = SimConfig {
        scene: args.scene,
        seed: args.seed,
        duration_s: args.duration_s,
        ..SimConfig::default()
    };
    let sim = simulate(&cfg).context("simulating the scene")?;
    let files = sim
        .write(out)
        .with_context(|| format!("writing the scene under {}", out.display()))?;
    let name = format!(
        "{} (simulated, seed {}, {:.0} s)",
        sim.scene_name, args.seed, args.duration_s
    );
    // Scoring and the picture use the map; without one the demo still runs.
    let map = match Map::from_osm_str(&sim.scene_name, &sim.osm) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!(
                "the simulated map does not load ({e}); scoring every window, no picture"
            );
            None
        }
    };
    let map_path = map.as_ref().map(|_| files.map.clone());
    Ok(DemoScene {
        map_path,
        map,
        recs: vec![sim.recording],
        name,
    })
}

fn draw(map: &Map, rec: &Recording, kept: &KeptFrame, path: &Path) -> anyhow::Result<()> {
    let mut r = SceneRenderer::new(map, 1400)?;
    r.draw_map()?;
    r.draw_reference_paths(false)?;
    r.draw_conflict_points()?;
    let mut vehicles = Vec::new();
    for (i, p) in rec.at_frame(kept.frame) {
        let t = &rec.tracks[i];
        let color = track_color(t.id);
        let trail = t.positions(kept.frame - 10..=kept.frame);
        r.draw_trajectory(&trail, color, TrajectoryKind::Past)?;
        let truth = t.positions(kept.frame..=kept.frame + T_F as i64);
        r.draw_trajectory(&truth, color, TrajectoryKind::TrueFuture)?;
        if let Some((_, pred)) = kept.predictions.iter().find(|(id, _)| *id == t.id) {
            let mut line = vec![p.pos];
            line.extend_from_slice(pred);
            r.draw_trajectory(&line, color, TrajectoryKind::Predicted)?;
        }
        vehicles.push(VehicleShape::observed(
            t,
            p,
            color,
            crate::render::Emphasis::Normal,
        ));
    }
    r.draw_vehicles(&vehicles)?;
    let mut key = scene_key(false, true);
    key.push(KeyItem::new(
        Swatch::Line {
            color: RGBAColor(0, 0, 0, 0.9),
            width: 2,
        },
        "predicted by hatnd (dot = 1 s)",
    ));
    // One title line leaves two for the key.
    let title = format!(
        "{} frame {}: {} vehicles, as hatnd predicted them",
        map.name,
        kept.frame,
        vehicles.len()
    );
    r.draw_header(&title, &key)?;
    r.save(path)?;
    Ok(())
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    // iceoryx2's own console log: problems only.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if let Some(prefix) = &args.serve_prefix {
        return serve_child(
            prefix,
            args.map.clone(),
            args.serve_model.clone(),
            &args.serve_arg,
        );
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("hatn-demo"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let DemoScene {
        map_path,
        map,
        recs,
        name: scene_name,
    } = scene(&args, &out)?;
    // Scored as hatnd receives them (see `hatn replay`).
    let recs: Vec<Recording> = recs.iter().map(Recording::as_sent).collect();
    if recs.iter().all(|r| r.tracks.is_empty()) {
        bail!("the scene has no vehicles");
    }
    let map = map.map(Arc::new);
    let model_dir = match args.model.as_str() {
        "none" => None,
        "builtin" => Some(write_builtin_model(&out.join("model"))?),
        dir => Some(PathBuf::from(dir)),
    };
    // Loaded here too, to score it offline beside what hatnd serves (and to fail early).
    let model = match &model_dir {
        Some(dir) => Some(
            LearnedModel::load(dir)
                .with_context(|| format!("loading --model {}", dir.display()))?,
        ),
        None => None,
    };
    if model.is_some() && map_path.is_none() {
        bail!("the model needs the scene's map, which did not load");
    }

    let prefix = format!("hatn-demo-{}", std::process::id());
    let projection = args
        .projection
        .as_ref()
        .map(|p| format!("--projection={p}"));
    let extra: Vec<&str> = projection.iter().map(String::as_str).collect();
    let (mut daemon, how) =
        start_daemon(&prefix, map_path.as_deref(), model_dir.as_deref(), &extra)?;
    let client = Client::connect(&ClientConfig {
        timeout: Duration::from_secs(20),
        ..ClientConfig::new(prefix.clone())
    });
    let mut client = match client {
        Ok(c) => c,
        Err(e) => {
            if let Some(st) = daemon.stop().filter(|s| !s.success()) {
                bail!("hatnd exited ({st}) before serving: see its error above");
            }
            return Err(e).context("connecting to the demo's hatnd");
        }
    };
    let recording = match &args.record {
        Some(out) => {
            let rec = session::start(RecordOptions {
                prefix: prefix.clone(),
                out: out.clone(),
                map: map.clone(),
                duration: None,
            })?;
            if !rec.wait_ready(Duration::from_secs(20)) {
                // It says why (the error comes with finish).
                rec.finish()?;
                bail!("the recorder did not reach the demo's hatnd");
            }
            Some(rec)
        }
        None => None,
    };
    let (mut report, kept) = replay::replay(
        &mut client,
        map.as_deref(),
        &recs,
        &ReplayOptions {
            rate: args.rate,
            answer_timeout: Duration::from_secs(5),
            keep_busiest: true,
        },
    )?;
    // The heartbeat after the last frame may still be on its way.
    let waited = Instant::now();
    while client
        .last_heartbeat()
        .is_some_and(|h| h.ticks < report.answered)
        && waited.elapsed() < Duration::from_secs(1)
    {
        client.daemon_alive();
        std::thread::sleep(Duration::from_millis(5));
    }
    let ticks = client.last_heartbeat().map_or(0, |h| h.ticks);
    let recording = match recording {
        Some(r) => {
            // Frames the recorder has not taken yet are waiting in its queue: a moment more.
            std::thread::sleep(Duration::from_millis(200));
            Some(r.finish().context("recording the demo")?)
        }
        None => None,
    };
    if let (Some(model), Some(map)) = (&model, &map) {
        report.offline_hatn = Some(replay::offline_hatn(map, &recs, model)?);
    }
    drop(client);
    let stopped = daemon.stop();

    let picture = match (&map, &kept) {
        (Some(m), Some(k)) => {
            let path = out.join("predicted-frame.png");
            draw(m, &recs[k.recording], k, &path).context("drawing the predicted frame")?;
            Some(path)
        }
        _ => None,
    };
    let summary = Summary {
        scene: scene_name,
        daemon: how,
        vehicles: report.vehicles,
        ticks,
        samples: report.samples,
        picture,
        replay: report,
        recording,
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).context("writing JSON")?
        );
    } else {
        println!("hatn demo: {}", summary.scene);
        println!("  daemon: {}", summary.daemon);
        println!(
            "  vehicles {}, hatnd ticks {}",
            summary.vehicles, summary.ticks
        );
        println!("{}", replay::text(&summary.replay, &prefix));
        match &summary.picture {
            Some(p) => println!("  picture of one predicted frame: {}", p.display()),
            None => println!("  no picture (the map did not load)"),
        }
        if let Some(r) = &summary.recording {
            println!("  {}", super::record::text(r));
        }
    }
    if let Some(st) = stopped
        && !st.success()
    {
        bail!("hatnd did not stop cleanly ({st})");
    }
    if summary.replay.answered == 0 {
        bail!("hatnd answered no frame");
    }
    Ok(())
}
