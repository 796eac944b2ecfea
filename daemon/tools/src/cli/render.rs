//! `hatn render`: a PNG of the map (lanelet bounds, reference paths, conflict points) and the
//! vehicles of one frame labelled by track id, with their last second as a trail; optionally
//! one ego's Dynamic Insertion Areas in the style of the paper's Figure 3.

use std::path::PathBuf;

use anyhow::{Context, bail};
use glam::DVec2;
use hatn_types::{T_F, T_H};

use crate::render::style::track_color;
use crate::render::{Emphasis, GraphView, SceneRenderer, TrajectoryKind, VehicleShape, scene_key};
use hatn_core::data::{ReadOptions, Recording, Window, read_recording};
use hatn_core::map::Map;
use hatn_core::scene::{Routing, SceneConfig, SemanticGraph, build_scene};

/// Frames of trail drawn behind each vehicle (1 s at 10 Hz).
const TRAIL_FRAMES: i64 = 10;

#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Lanelet2 map (.osm).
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
    /// INTERACTION recording (.csv).
    #[arg(long)]
    pub tracks: PathBuf,
    /// Frame number (the recording's `frame_id`).
    #[arg(long)]
    pub frame: i64,
    /// Output PNG; missing directories are created.
    #[arg(long)]
    pub out: PathBuf,
    /// Image width in pixels (height follows the map's aspect).
    #[arg(long, default_value_t = 1600)]
    pub width: u32,
    /// Colour each reference path and label it with its id (default: faint, unlabelled).
    #[arg(long)]
    pub paths: bool,
    /// Also draw each vehicle's true next 3 s (dashed).
    #[arg(long)]
    pub future: bool,
    /// Draw this track's Dynamic Insertion Areas (ego black, interacting vehicles bright,
    /// others faded), shaded by the insertion label.
    #[arg(long, value_name = "TRACK_ID")]
    pub graph: Option<u32>,
    /// Show only a square of this half-width (metres) around --around, else the --graph ego,
    /// else the map centre.
    #[arg(long, value_name = "METRES")]
    pub zoom: Option<f64>,
    /// Centre the --zoom view on this track.
    #[arg(long, value_name = "TRACK_ID", requires = "zoom")]
    pub around: Option<u32>,
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    if !(200..=20_000).contains(&args.width) {
        bail!("--width must be 200..=20000 px, got {}", args.width);
    }
    let map = Map::load_with(
        &args.map,
        crate::cli::projection(args.origin, &args.projection),
    )
    .with_context(|| "loading the map")?;
    let rec = read_recording(&args.tracks, &ReadOptions::default())
        .with_context(|| "reading the recording")?;
    let (first, last) = (rec.first_frame(), rec.last_frame());
    if rec.tracks.is_empty() {
        bail!("{} has no vehicle tracks", args.tracks.display());
    }
    if args.frame < first || args.frame > last {
        bail!(
            "frame {} is not in {} (its frames are {first}..={last})",
            args.frame,
            args.tracks.display()
        );
    }

    let graph = match args.graph {
        Some(ego) => Some(graph_view(&map, &rec, ego, args.frame)?),
        None => None,
    };

    let mut r = match args.zoom {
        Some(half) => {
            if !(half.is_finite() && half > 1.0) {
                bail!("--zoom must be more than 1 m, got {half}");
            }
            let centre = match args.around.or(graph.as_ref().map(|g| g.ego)) {
                Some(id) => position_of(&rec, id, args.frame).with_context(|| {
                    format!("track {id} is not present at frame {}", args.frame)
                })?,
                None => (map.min + map.max) * 0.5,
            };
            SceneRenderer::with_view(&map, args.width, centre - half, centre + half)?
        }
        None => SceneRenderer::new(&map, args.width)?,
    };
    r.draw_map()?;
    r.draw_reference_paths(args.paths)?;
    r.draw_conflict_points()?;
    if let Some(g) = &graph {
        r.draw_dias(&g.dias)?;
    }

    let emphasis = |id: u32| match &graph {
        None => Emphasis::Normal,
        Some(g) if g.ego == id => Emphasis::Ego,
        Some(g) if g.interacting.contains(&id) => Emphasis::Normal,
        Some(_) => Emphasis::Faded,
    };
    let mut vehicles = Vec::new();
    for (i, p) in rec.at_frame(args.frame) {
        let t = &rec.tracks[i];
        let color = track_color(t.id);
        let em = emphasis(t.id);
        let trail = t.positions(args.frame - TRAIL_FRAMES..=args.frame);
        if em != Emphasis::Faded {
            let trail_color = if em == Emphasis::Ego {
                crate::render::style::BLACK
            } else {
                color
            };
            r.draw_trajectory(&trail, trail_color, TrajectoryKind::Past)?;
            if args.future {
                let future = t.positions(args.frame..=args.frame + T_F as i64);
                r.draw_trajectory(&future, trail_color, TrajectoryKind::TrueFuture)?;
            }
        }
        vehicles.push(VehicleShape::observed(t, p, color, em));
    }
    r.draw_vehicles(&vehicles)?;
    if let Some(g) = &graph {
        r.draw_dia_labels(&g.dias)?;
    }

    let seconds = rec
        .at_frame(args.frame)
        .next()
        .map(|(_, p)| format!(" (t = {:.1} s)", p.timestamp_ms as f64 / 1000.0))
        .unwrap_or_default();
    let mut title = format!(
        "{} | {} | frame {}{seconds} | {} vehicles",
        map.name,
        rec.name,
        args.frame,
        vehicles.len()
    );
    if let Some(g) = &graph {
        title.push_str(&format!(
            " | ego {}: {} DIAs, shaded by insertion label",
            g.ego,
            g.dias.len()
        ));
    }
    r.draw_header(&title, &scene_key(graph.is_some(), args.future))?;
    r.save(&args.out)?;
    println!(
        "wrote {} ({}x{} px, {} vehicles{})",
        args.out.display(),
        r.canvas().width(),
        r.canvas().height(),
        vehicles.len(),
        graph
            .as_ref()
            .map(|g| format!(", {} DIAs", g.dias.len()))
            .unwrap_or_default()
    );
    Ok(())
}

fn position_of(rec: &Recording, track_id: u32, frame: i64) -> Option<DVec2> {
    rec.tracks
        .iter()
        .find(|t| t.id == track_id)
        .and_then(|t| t.at_frame(frame))
        .map(|p| p.pos)
}

/// The adapter from `scene` to what the renderer draws: the ego's semantic graph at `frame`
/// (routes inferred from the past, as the daemon sees them), each DIA weighted by the insertion
/// label (1 for the DIA the ego actually inserts into, 0 otherwise).
fn graph_view(map: &Map, rec: &Recording, ego: u32, frame: i64) -> anyhow::Result<GraphView> {
    let Some(idx) = rec.tracks.iter().position(|t| t.id == ego) else {
        bail!("track {ego} is not in {}", rec.name);
    };
    let track = &rec.tracks[idx];
    if track.at_frame(frame).is_none() {
        bail!(
            "track {ego} is not present at frame {frame} (it spans {}..={})",
            track.first_frame(),
            track.last_frame()
        );
    }
    let current = (frame - track.first_frame()) as usize;
    if current + 1 < T_H {
        bail!(
            "track {ego} has {} frames of history at frame {frame}; its graph needs {T_H} (try frame {} or later)",
            current + 1,
            track.first_frame() + T_H as i64 - 1
        );
    }
    let mut routing = Routing::inferred(map, rec);
    let window = Window {
        track: idx,
        current,
    };
    let scene = build_scene(&mut routing, window, &SceneConfig::default())
        .with_context(|| format!("track {ego} is on no reference path at frame {frame}"))?;
    let graph = SemanticGraph::from_scene(&scene, &routing);
    let weights = graph.label_weights();
    Ok(GraphView::of(&graph, &scene, &routing, &weights))
}
