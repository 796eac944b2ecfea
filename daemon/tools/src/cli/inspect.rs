//! `hatn inspect`: load a map and recordings, assign every vehicle to its reference path, and
//! report what was read (counts, fit to the map, sample windows, footprint overlaps,
//! accelerations), as text or as one JSON object.

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use hatn_core::data::assign::{AssignOptions, Assigner};
use hatn_core::data::footprint::collisions;
use hatn_core::data::kinematics::{longitudinal_accels, vector_accels};
use hatn_core::data::windows::DEFAULT_STRIDE;
use hatn_core::data::{ReadOptions, read_recordings, windows};
use hatn_core::map::Map;

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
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
    /// INTERACTION track files, or directories of them (their *.csv, in name order).
    #[arg(long, required = true, num_args = 1..)]
    pub tracks: Vec<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Frames between sample windows.
    #[arg(long, default_value_t = DEFAULT_STRIDE)]
    pub stride: usize,
}

/// Longitudinal acceleration above which a step counts as harsh (m/s²); issue 3's bound.
const HARSH_ACCEL_MPS2: f64 = 4.0;
/// Unassigned and colliding vehicles listed by id (the counts are always complete).
const MAX_LISTED: usize = 50;

#[derive(Debug, Serialize)]
struct RecordingReport {
    name: String,
    path: String,
    frames: i64,
    vehicles: usize,
    assigned_vehicles: usize,
    windows: usize,
    collisions: usize,
    unassigned_track_ids: Vec<u32>,
}

#[derive(Debug, Serialize)]
struct Overlap {
    recording: String,
    frame: i64,
    track_a: u32,
    track_b: u32,
}

#[derive(Debug, Serialize)]
struct Report {
    map: String,
    lanelets: usize,
    reference_paths: usize,
    /// Of them, lanes of two-lane lanelets (paths beside a centreline, see `map::paths`).
    lane_paths: usize,
    conflict_points: usize,
    recordings: usize,
    vehicles: usize,
    assigned_vehicles: usize,
    assigned_fraction: f64,
    /// Mean |d| over every frame of every assigned vehicle.
    mean_abs_lateral_offset_m: f64,
    /// Mean heading error against the path over the same frames, degrees.
    mean_heading_error_deg: f64,
    vehicle_frames: usize,
    windows: usize,
    stride: usize,
    /// Vehicle pairs whose footprints overlap, counted once per frame.
    collisions: usize,
    /// Distinct vehicle pairs that overlap in at least one frame.
    colliding_pairs: usize,
    /// From consecutive speed differences (m/s²).
    max_abs_accel_mps2: f64,
    /// Fraction of consecutive-frame steps with |longitudinal acceleration| > 4 m/s².
    accel_above_4_fraction: f64,
    /// From consecutive velocity-vector differences, centripetal part included (m/s²).
    max_accel_vector_mps2: f64,
    vehicles_per_path: Vec<usize>,
    paths_without_vehicles: Vec<u32>,
    /// Lat/lon (degrees) of the map frame's origin.
    origin_lat_lon: (f64, f64),
    /// How the map was projected (a `--projection` value that gives it again).
    projection: String,
    /// The map's identity, as hatnd's heartbeat carries it and clients expect it.
    map_id: String,
    /// Largest |curvature| over all reference paths, 1/m.
    path_max_curvature_1pm: f64,
    /// Largest distance of a lanelet centreline from its smoothed reference path, metres.
    path_max_offset_from_centreline_m: f64,
    /// Largest Cartesian -> Frenet -> Cartesian error over every observed position of an
    /// assigned vehicle within `ROUNDTRIP_WITHIN_M` of its path, metres ...
    frenet_track_roundtrip_max_m: f64,
    /// ... and how many positions that was.
    frenet_track_roundtrip_points: usize,
    per_recording: Vec<RecordingReport>,
    first_collisions: Vec<Overlap>,
}

pub fn run(args: InspectArgs) -> anyhow::Result<()> {
    let map = Map::load_with(
        &args.map,
        crate::cli::projection(args.origin, &args.projection),
    )
    .context("loading the map")?;
    let recs = read_recordings(&args.tracks, &ReadOptions::default()).context("reading tracks")?;
    let report = inspect(&map, &recs, args.stride);
    if args.json {
        let text = serde_json::to_string_pretty(&report).context("writing JSON")?;
        println!("{text}");
    } else {
        print_text(&report);
    }
    Ok(())
}

fn inspect(map: &Map, recs: &[hatn_core::data::Recording], stride: usize) -> Report {
    let assigner = Assigner::new(map, AssignOptions::default());
    let mut vehicles_per_path = vec![0usize; map.reference_paths.len()];
    let (mut vehicles, mut assigned, mut frames, mut windows_total) = (0, 0, 0, 0);
    let (mut sum_abs_d, mut sum_heading, mut assigned_frames) = (0.0, 0.0, 0usize);
    let (mut max_accel, mut max_vec_accel, mut steps, mut harsh) = (0.0f64, 0.0f64, 0usize, 0usize);
    let (mut roundtrip_max, mut roundtrip_points) = (0.0f64, 0usize);
    let mut collisions_total = 0;
    let mut pairs = std::collections::BTreeSet::new();
    let mut first_collisions = Vec::new();
    let mut per_recording = Vec::with_capacity(recs.len());
    for rec in recs {
        let mut unassigned = Vec::new();
        let mut rec_assigned = 0;
        for track in &rec.tracks {
            vehicles += 1;
            frames += track.points.len();
            for a in longitudinal_accels(track) {
                steps += 1;
                harsh += usize::from(a.abs() > HARSH_ACCEL_MPS2);
                max_accel = max_accel.max(a.abs());
            }
            max_vec_accel = vector_accels(track).fold(max_vec_accel, f64::max);
            match assigner.assign(track) {
                Some(a) => {
                    let line = &map.path(a.path).line;
                    for (p, f) in track.points.iter().zip(&a.frenet) {
                        if f.d.abs() <= ROUNDTRIP_WITHIN_M {
                            roundtrip_max =
                                roundtrip_max.max(line.to_cartesian(*f).distance(p.pos));
                            roundtrip_points += 1;
                        }
                    }
                    rec_assigned += 1;
                    vehicles_per_path[a.path as usize] += 1;
                    sum_abs_d += a.frenet.iter().map(|f| f.d.abs()).sum::<f64>();
                    sum_heading += a.mean_heading_err * a.frenet.len() as f64;
                    assigned_frames += a.frenet.len();
                }
                None => unassigned.push(track.id),
            }
        }
        assigned += rec_assigned;
        let rec_windows = windows(rec, stride).len();
        windows_total += rec_windows;
        let overlaps = collisions(rec);
        collisions_total += overlaps.len();
        for c in &overlaps {
            pairs.insert((rec.name.clone(), c.a, c.b));
            if first_collisions.len() < MAX_LISTED {
                first_collisions.push(Overlap {
                    recording: rec.name.clone(),
                    frame: c.frame,
                    track_a: c.a,
                    track_b: c.b,
                });
            }
        }
        unassigned.truncate(MAX_LISTED);
        per_recording.push(RecordingReport {
            name: rec.name.clone(),
            path: rec.path.display().to_string(),
            frames: rec.last_frame() - rec.first_frame() + 1,
            vehicles: rec.tracks.len(),
            assigned_vehicles: rec_assigned,
            windows: rec_windows,
            collisions: overlaps.len(),
            unassigned_track_ids: unassigned,
        });
    }
    let ratio = |a: f64, b: usize| if b == 0 { 0.0 } else { a / b as f64 };
    Report {
        map: map.name.clone(),
        lanelets: map.lanelets.len(),
        reference_paths: map.reference_paths.len(),
        lane_paths: map
            .reference_paths
            .iter()
            .filter(|p| p.lane_offset_m != 0.0)
            .count(),
        conflict_points: map.conflict_points.len(),
        recordings: recs.len(),
        vehicles,
        assigned_vehicles: assigned,
        assigned_fraction: ratio(assigned as f64, vehicles),
        mean_abs_lateral_offset_m: ratio(sum_abs_d, assigned_frames),
        mean_heading_error_deg: ratio(sum_heading, assigned_frames).to_degrees(),
        vehicle_frames: frames,
        windows: windows_total,
        stride: stride.max(1),
        collisions: collisions_total,
        colliding_pairs: pairs.len(),
        max_abs_accel_mps2: max_accel,
        accel_above_4_fraction: ratio(harsh as f64, steps),
        max_accel_vector_mps2: max_vec_accel,
        paths_without_vehicles: (0..vehicles_per_path.len() as u32)
            .filter(|&p| vehicles_per_path[p as usize] == 0)
            .collect(),
        vehicles_per_path,
        origin_lat_lon: map.origin,
        projection: map.projection.to_string(),
        map_id: hatn_types::map_id_hex(map.id),
        path_max_curvature_1pm: map
            .reference_paths
            .iter()
            .flat_map(|p| {
                p.line
                    .arc_lengths()
                    .iter()
                    .map(|&s| p.line.curvature_at(s).abs())
            })
            .fold(0.0, f64::max),
        path_max_offset_from_centreline_m: map
            .reference_paths
            .iter()
            .map(|p| p.max_offset_from_centreline_m)
            .fold(0.0, f64::max),
        frenet_track_roundtrip_max_m: roundtrip_max,
        frenet_track_roundtrip_points: roundtrip_points,
        per_recording,
        first_collisions,
    }
}

/// Positions this close to their path (|d|, metres) count for the Frenet round trip.
const ROUNDTRIP_WITHIN_M: f64 = 5.0;

fn print_text(r: &Report) {
    println!(
        "map {}: {} lanelets, {} reference paths ({} of them lanes of two-lane lanelets), {} conflict points",
        r.map, r.lanelets, r.reference_paths, r.lane_paths, r.conflict_points
    );
    println!("projection {}, map id {}", r.projection, r.map_id);
    println!(
        "{} recordings, {} vehicles ({} frames), {} windows at stride {}",
        r.recordings, r.vehicles, r.vehicle_frames, r.windows, r.stride
    );
    println!(
        "assigned to a reference path: {} of {} ({:.1} %), mean |d| {:.3} m, mean heading error {:.1} deg",
        r.assigned_vehicles,
        r.vehicles,
        100.0 * r.assigned_fraction,
        r.mean_abs_lateral_offset_m,
        r.mean_heading_error_deg
    );
    println!(
        "footprint overlaps: {} (vehicle pairs x frames), {} distinct pairs",
        r.collisions, r.colliding_pairs
    );
    println!(
        "acceleration: max |longitudinal| {:.2} m/s2, {:.3} % of steps above {HARSH_ACCEL_MPS2}, max |vector| {:.2} m/s2",
        r.max_abs_accel_mps2,
        100.0 * r.accel_above_4_fraction,
        r.max_accel_vector_mps2
    );
    println!(
        "reference paths: max |curvature| {:.3} 1/m, smoothed up to {:.2} m off the lanelet centrelines; Frenet round trip of {} track positions within {ROUNDTRIP_WITHIN_M} m of their path: max {:.2e} m",
        r.path_max_curvature_1pm,
        r.path_max_offset_from_centreline_m,
        r.frenet_track_roundtrip_points,
        r.frenet_track_roundtrip_max_m
    );
    if !r.paths_without_vehicles.is_empty() {
        println!("paths with no vehicle: {:?}", r.paths_without_vehicles);
    }
    for rec in &r.per_recording {
        println!(
            "  {}: {} frames, {} vehicles, {} assigned, {} windows, {} overlaps{}",
            rec.name,
            rec.frames,
            rec.vehicles,
            rec.assigned_vehicles,
            rec.windows,
            rec.collisions,
            if rec.unassigned_track_ids.is_empty() {
                String::new()
            } else {
                format!(", unassigned {:?}", rec.unassigned_track_ids)
            }
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;
    use hatn_core::data::test_map::crossing;
    use hatn_core::data::{Recording, Track, TrackPoint};
    use hatn_types::AgentKind;

    fn straight(id: u32, from: DVec2, vel: DVec2, frames: i64) -> Track {
        Track {
            id,
            kind: AgentKind::Car,
            length: 4.0,
            width: 2.0,
            points: (0..frames)
                .map(|i| TrackPoint {
                    frame: i,
                    timestamp_ms: i * 100,
                    pos: from + vel * (i as f64 * 0.1),
                    vel,
                    yaw: vel.y.atan2(vel.x),
                })
                .collect(),
        }
    }

    #[test]
    fn report_counts_assignments_windows_and_overlaps() {
        let map = crossing();
        // Both reach the crossing at (1000, 1000) at frame 40, so their boxes overlap there.
        let east = straight(1, DVec2::new(970.0, 1000.0), DVec2::new(7.5, 0.0), 60);
        let north = straight(2, DVec2::new(1000.0, 970.0), DVec2::new(0.0, 7.5), 60);
        let rec = Recording {
            name: "r".into(),
            path: "r.csv".into(),
            tracks: vec![east, north],
        };
        let r = inspect(&map, &[rec], 10);
        assert_eq!((r.vehicles, r.assigned_vehicles), (2, 2));
        assert_eq!(r.assigned_fraction, 1.0);
        assert!(r.mean_abs_lateral_offset_m < 1e-6);
        // Current frames 10 and 20 have 9 past and 30 future frames in 0..60.
        assert_eq!(r.windows, 4);
        // |dx|, |dy| < 3 m (half length + half width) from frame 37 to 43.
        assert_eq!(r.collisions, 7);
        assert_eq!(r.colliding_pairs, 1);
        assert_eq!(r.max_abs_accel_mps2, 0.0);
        assert!(r.paths_without_vehicles.is_empty());
        let json = serde_json::to_value(&r).unwrap();
        for key in [
            "lanelets",
            "reference_paths",
            "lane_paths",
            "conflict_points",
            "vehicles",
            "assigned_vehicles",
            "assigned_fraction",
            "mean_abs_lateral_offset_m",
            "windows",
            "collisions",
            "max_abs_accel_mps2",
            "path_max_curvature_1pm",
            "frenet_track_roundtrip_max_m",
        ] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
    }

    #[test]
    fn missing_files_give_one_line_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        let map_path = dir.path().join("m.osm");
        let err = run(InspectArgs {
            map: map_path.clone(),
            tracks: vec![dir.path().to_path_buf()],
            json: true,
            stride: 10,
            origin: None,
            projection: None,
        })
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains("m.osm") && !msg.contains('\n'), "{msg}");

        std::fs::write(
            &map_path,
            hatn_core::data::test_map::osm(&[vec![DVec2::new(0.0, 0.0), DVec2::new(10.0, 0.0)]]),
        )
        .unwrap();
        let err = run(InspectArgs {
            map: map_path,
            tracks: vec![dir.path().to_path_buf()],
            json: true,
            stride: 10,
            origin: None,
            projection: None,
        })
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("no .csv") && msg.contains(&dir.path().display().to_string()),
            "{msg}"
        );
    }
}
