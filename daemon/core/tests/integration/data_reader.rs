//! Property tests of the INTERACTION CSV reader: well-formed files round-trip exactly, and any
//! malformed line is reported as an error naming that line, never a panic.

use std::path::Path;

use glam::DVec2;
use hatn_core::data::{DataError, ReadOptions, Recording, Track, TrackPoint, parse_csv};
use hatn_types::AgentKind;
use proptest::prelude::*;

const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width";

fn kind_name(k: AgentKind) -> &'static str {
    match k {
        AgentKind::Truck => "truck_bus",
        AgentKind::Bus => "bus",
        AgentKind::Motorcycle => "motorcycle",
        _ => "car",
    }
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![-2000.0f64..2000.0, Just(0.0), Just(-0.0), Just(1e-300)]
}

fn arb_track(id: u32) -> impl Strategy<Value = Track> {
    (
        prop_oneof![
            Just(AgentKind::Car),
            Just(AgentKind::Truck),
            Just(AgentKind::Bus),
            Just(AgentKind::Motorcycle)
        ],
        0.5f64..20.0,
        0.5f64..4.0,
        0i64..5000,
        proptest::collection::vec((finite(), finite(), finite(), finite(), -4.0f64..4.0), 1..8),
    )
        .prop_map(move |(kind, length, width, first, pts)| Track {
            id,
            kind,
            length,
            width,
            points: pts
                .into_iter()
                .enumerate()
                .map(|(i, (x, y, vx, vy, yaw))| TrackPoint {
                    frame: first + i as i64,
                    timestamp_ms: (first + i as i64) * 100,
                    pos: DVec2::new(x, y),
                    vel: DVec2::new(vx, vy),
                    yaw,
                })
                .collect(),
        })
}

/// Tracks with distinct ids, sorted by id.
fn arb_tracks() -> impl Strategy<Value = Vec<Track>> {
    arb_tracks_below(100_000)
}

fn arb_tracks_below(max_id: u32) -> impl Strategy<Value = Vec<Track>> {
    proptest::collection::btree_set(0u32..max_id, 1..6)
        .prop_flat_map(|ids| ids.into_iter().map(arb_track).collect::<Vec<_>>())
}

fn rows(tracks: &[Track]) -> Vec<String> {
    let mut out = Vec::new();
    for t in tracks {
        for p in &t.points {
            out.push(format!(
                "{},{},{},{},{},{},{},{},{},{},{}",
                t.id,
                p.frame,
                p.timestamp_ms,
                kind_name(t.kind),
                p.pos.x,
                p.pos.y,
                p.vel.x,
                p.vel.y,
                p.yaw,
                t.length,
                t.width
            ));
        }
    }
    out
}

fn parse(lines: &[String]) -> Result<Vec<Recording>, DataError> {
    let text = format!("{HEADER}\n{}\n", lines.join("\n"));
    parse_csv(Path::new("p.csv"), text.as_bytes(), &ReadOptions::default())
}

/// The file line (1-based, header is line 1) of row `i`.
fn line_of_row(i: usize) -> u64 {
    i as u64 + 2
}

fn assert_line_error(
    result: Result<Vec<Recording>, DataError>,
    line: u64,
) -> Result<(), TestCaseError> {
    match result {
        Err(e @ DataError::Line { .. }) => {
            let msg = e.to_string();
            if let DataError::Line { line: l, path, .. } = &e {
                prop_assert_eq!(*l, line, "{}", msg);
                prop_assert_eq!(path.as_path(), Path::new("p.csv"));
            }
            let prefix = format!("p.csv:{line}:");
            prop_assert!(msg.starts_with(&prefix), "{}", msg);
        }
        Err(e) => prop_assert!(false, "expected a line error, got {}", e),
        Ok(_) => prop_assert!(false, "malformed line {} was accepted", line),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn well_formed_rows_round_trip(tracks in arb_tracks(), seed in any::<u64>()) {
        let mut lines = rows(&tracks);
        // Row order in a file does not matter.
        let n = lines.len();
        for i in (1..n).rev() {
            lines.swap(i, (seed.wrapping_mul(i as u64 + 7) % (i as u64 + 1)) as usize);
        }
        let recs = parse(&lines).unwrap();
        prop_assert_eq!(recs.len(), 1);
        prop_assert_eq!(&recs[0].tracks, &tracks);
    }

    #[test]
    fn garbage_lines_are_errors_naming_the_line(
        tracks in arb_tracks(),
        at in any::<prop::sample::Index>(),
        garbage in "[^\r\n]{1,80}",
    ) {
        let mut lines = rows(&tracks);
        let i = at.index(lines.len() + 1);
        lines.insert(i, garbage);
        assert_line_error(parse(&lines), line_of_row(i))?;
    }

    #[test]
    fn truncated_lines_are_errors(
        tracks in arb_tracks(),
        at in any::<prop::sample::Index>(),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut lines = rows(&tracks);
        let i = at.index(lines.len());
        // Cut anywhere before the last separator, so at least one field is lost.
        let last_comma = lines[i].rfind(',').unwrap();
        lines[i].truncate(cut.index(last_comma + 1));
        if lines[i].is_empty() {
            // A blank line is skipped by CSV readers; drop the row instead of testing it.
            return Ok(());
        }
        assert_line_error(parse(&lines), line_of_row(i))?;
    }

    #[test]
    fn swapped_fields_are_errors(
        tracks in arb_tracks(),
        at in any::<prop::sample::Index>(),
        other in prop_oneof![0usize..3, 4usize..11],
    ) {
        let mut lines = rows(&tracks);
        let i = at.index(lines.len());
        let mut fields: Vec<&str> = lines[i].split(',').collect();
        // agent_type (column 3) is the only text column: swapped with any number, both break.
        fields.swap(3, other);
        lines[i] = fields.join(",");
        assert_line_error(parse(&lines), line_of_row(i))?;
    }

    #[test]
    fn non_finite_values_are_errors(
        tracks in arb_tracks(),
        at in any::<prop::sample::Index>(),
        column in 4usize..11,
        bad in prop_oneof![Just("NaN"), Just("nan"), Just("inf"), Just("-inf"), Just("infinity"), Just("1e999")],
    ) {
        let mut lines = rows(&tracks);
        let i = at.index(lines.len());
        let mut fields: Vec<&str> = lines[i].split(',').collect();
        fields[column] = bad;
        lines[i] = fields.join(",");
        assert_line_error(parse(&lines), line_of_row(i))?;
    }

    #[test]
    fn duplicated_rows_are_errors(tracks in arb_tracks(), at in any::<prop::sample::Index>()) {
        let mut lines = rows(&tracks);
        let i = at.index(lines.len());
        let dup = lines[i].clone();
        lines.push(dup);
        assert_line_error(parse(&lines), line_of_row(lines.len() - 1))?;
    }

    #[test]
    fn arbitrary_bytes_never_panic(body in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut text = format!("{HEADER}\n").into_bytes();
        text.extend(body);
        let _ = parse_csv(Path::new("p.csv"), text.as_slice(), &ReadOptions::default());
    }

    #[test]
    fn case_layout_round_trips_with_combined_ids(
        tracks in arb_tracks_below(1000),
        case in 0u32..4000,
    ) {
        let text = format!(
            "case_id,{HEADER}\n{}\n",
            rows(&tracks).iter().map(|r| format!("{case}.0,{r}")).collect::<Vec<_>>().join("\n")
        );
        let recs = parse_csv(Path::new("c.csv"), text.as_bytes(), &ReadOptions::default()).unwrap();
        prop_assert_eq!(recs.len(), 1);
        prop_assert_eq!(&recs[0].name, &format!("c_case{case}"));
        let expected: Vec<Track> = tracks
            .iter()
            .map(|t| Track { id: case * 1000 + t.id, ..t.clone() })
            .collect();
        prop_assert_eq!(&recs[0].tracks, &expected);
    }
}

/// Examples of the reader's documented behaviour, one case each.
mod examples {
    use super::*;
    use hatn_core::data::read_recordings;

    const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width";

    fn parse(text: &str) -> Result<Vec<Recording>, DataError> {
        parse_csv(Path::new("t.csv"), text.as_bytes(), &ReadOptions::default())
    }

    fn line_of(e: DataError) -> u64 {
        match e {
            DataError::Line { line, .. } => line,
            other => panic!("expected a line error, got {other}"),
        }
    }

    #[test]
    fn reads_tracks_sorted_and_contiguous() {
        let text = format!(
            "{HEADER}\n\
             2,5,500,car,1,2,3,4,0.5,4.5,1.8\n\
             1,2,200,car,1,2,3,4,0.5,4.5,1.8\n\
             1,1,100,car,0,0,3,4,0.5,4.5,1.8\n\
             2,6,600,truck_bus,1,2,3,4,0.5,4.5,1.8\n"
        );
        let err = parse(&text).unwrap_err();
        // Track 2 changes its kind on line 5.
        assert_eq!(line_of(err), 5);

        let text = text.replace("truck_bus", "car");
        let recs = parse(&text).unwrap();
        assert_eq!(recs.len(), 1);
        let r = &recs[0];
        assert_eq!(r.name, "t");
        assert_eq!(r.tracks.iter().map(|t| t.id).collect::<Vec<_>>(), [1, 2]);
        assert_eq!(r.tracks[0].points[0].frame, 1);
        assert_eq!(r.tracks[0].points[1].pos, DVec2::new(1.0, 2.0));
        assert_eq!(r.tracks[1].first_frame(), 5);
        assert_eq!(r.tracks[1].length, 4.5);
    }

    #[test]
    fn rejects_a_frame_gap_naming_the_line() {
        let text = format!(
            "{HEADER}\n1,1,100,car,0,0,1,0,0,4,2\n1,2,200,car,0,0,1,0,0,4,2\n1,4,400,car,0,0,1,0,0,4,2\n"
        );
        let err = parse(&text).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("t.csv:4:"), "{msg}");
        assert!(msg.contains("jumps from frame 2 to frame 4"), "{msg}");
    }

    #[test]
    fn rejects_a_duplicated_frame() {
        let text = format!("{HEADER}\n1,1,100,car,0,0,1,0,0,4,2\n1,1,100,car,0,0,1,0,0,4,2\n");
        let msg = parse(&text).unwrap_err().to_string();
        assert!(msg.starts_with("t.csv:3:"), "{msg}");
        assert!(msg.contains("twice (also on line 2)"), "{msg}");
    }

    #[test]
    fn rejects_bad_fields() {
        for (bad, what) in [
            ("1,1,100,car,0,0,1,0,0,4", "expected 11 fields"),
            ("1,1,100,car,0,0,1,0,0,4,2,9", "expected 11 fields"),
            ("1,1,100,car,NaN,0,1,0,0,4,2", "not finite"),
            ("1,1,100,car,inf,0,1,0,0,4,2", "not finite"),
            ("1,1,100,car,abc,0,1,0,0,4,2", "not a number"),
            ("x,1,100,car,0,0,1,0,0,4,2", "track_id"),
            ("-1,1,100,car,0,0,1,0,0,4,2", "out of range"),
            ("1,1.5,100,car,0,0,1,0,0,4,2", "frame_id"),
            ("1,1,100,spaceship,0,0,1,0,0,4,2", "unknown agent_type"),
            ("1,1,100,car,0,0,1,0,0,0,2", "footprint"),
        ] {
            let text = format!("{HEADER}\n1,0,0,car,0,0,1,0,0,4,2\n{bad}\n");
            let msg = parse(&text).unwrap_err().to_string();
            assert!(msg.starts_with("t.csv:3:"), "{bad}: {msg}");
            assert!(msg.contains(what), "{bad}: {msg}");
        }
    }

    #[test]
    fn rejects_bad_headers() {
        let msg = parse("").unwrap_err().to_string();
        assert!(msg.contains("no header"), "{msg}");
        let msg = parse("a,b,c\n1,2,3\n").unwrap_err().to_string();
        assert!(
            msg.starts_with("t.csv:1:") && msg.contains("track_id"),
            "{msg}"
        );
    }

    #[test]
    fn keeps_pedestrians_only_when_asked() {
        let text = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\n\
                    P3,1,100,pedestrian/bicycle,0,0,0,1\n\
                    P3,2,200,pedestrian/bicycle,0,0.1,0,1\n";
        let recs = parse(text).unwrap();
        assert!(recs[0].tracks.is_empty());
        let all = ReadOptions {
            vehicles_only: false,
        };
        let recs = parse_csv(Path::new("p.csv"), text.as_bytes(), &all).unwrap();
        let t = &recs[0].tracks[0];
        assert_eq!(t.id, 3);
        assert_eq!(t.kind, AgentKind::Pedestrian);
        assert!((t.points[0].yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn vehicles_only_drops_non_vehicles_in_a_mixed_file() {
        let text = format!("{HEADER}\n1,1,100,car,0,0,1,0,0,4,2\n2,1,100,bicycle,0,0,1,0,0,2,1\n");
        let recs = parse(&text).unwrap();
        assert_eq!(recs[0].tracks.len(), 1);
        assert_eq!(recs[0].tracks[0].id, 1);
    }

    #[test]
    fn case_layout_gives_one_recording_per_case_and_unique_ids() {
        let text = format!(
            "case_id,{HEADER}\n\
             1.0,1,1,100,car,0,0,1,0,0,4,2\n\
             1.0,1,2,200,car,0.1,0,1,0,0,4,2\n\
             1.0,2,1,100,car,5,0,1,0,0,4,2\n\
             2.0,1,1,100,car,9,9,1,0,0,4,2\n"
        );
        let recs = parse(&text).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[0].name, "t_case1");
        assert_eq!(recs[1].name, "t_case2");
        let ids: Vec<u32> = recs[0].tracks.iter().map(|t| t.id).collect();
        assert_eq!(ids, [1001, 1002]);
        assert_eq!(recs[1].tracks[0].id, 2001);
        assert_eq!(recs[1].tracks[0].points[0].pos, DVec2::new(9.0, 9.0));
        // Same track id and frame in two cases is no duplicate.
        assert_eq!(recs[0].tracks[0].points.len(), 2);

        let text = format!("case_id,{HEADER}\n1,1000,1,100,car,0,0,1,0,0,4,2\n");
        let msg = parse(&text).unwrap_err().to_string();
        assert!(
            msg.starts_with("t.csv:2:") && msg.contains("below 1000"),
            "{msg}"
        );
    }

    #[test]
    fn header_only_is_an_empty_recording() {
        let recs = parse(&format!("{HEADER}\n")).unwrap();
        assert_eq!(recs.len(), 1);
        assert!(recs[0].tracks.is_empty());
    }

    #[test]
    fn directories_are_read_in_name_order_and_must_hold_csv() {
        let dir = tempfile::tempdir().unwrap();
        let row = |id: u32| format!("{HEADER}\n{id},1,100,car,0,0,1,0,0,4,2\n");
        std::fs::write(dir.path().join("b.csv"), row(2)).unwrap();
        std::fs::write(dir.path().join("a.csv"), row(1)).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "not a track file").unwrap();
        let recs = read_recordings(&[dir.path().to_path_buf()], &ReadOptions::default()).unwrap();
        let names: Vec<&str> = recs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["a", "b"]);

        let empty = tempfile::tempdir().unwrap();
        let msg = read_recordings(&[empty.path().to_path_buf()], &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(msg.contains("no .csv"), "{msg}");
        let missing = dir.path().join("missing.csv");
        assert!(read_recordings(&[missing], &ReadOptions::default()).is_err());
        assert!(read_recordings(&[], &ReadOptions::default()).is_err());
    }
}
