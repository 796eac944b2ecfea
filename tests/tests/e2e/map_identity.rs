//! The map's identity on the wire: hatnd's heartbeat and frames carry the id of its map (file
//! and projection) and the projection's kind; two hatnd on one map agree, two maps differ, and
//! a client configured for one map refuses the frames of another. The maps are the project's
//! own simulated scenes (`hatn simulate`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use hatn_client::{Client, ClientConfig, Freshness, StaleReason};
use hatn_e2e::*;
use hatn_types::{map_id_hex, projection_kind};

/// The simulated map of `scene`, written under `dir`.
fn simulated_map(dir: &Path, scene: &str) -> PathBuf {
    run(
        Command::new(hatn_path()).args([
            "simulate",
            "--scene",
            scene,
            "--duration-s",
            "5",
            "--quiet",
            "--out",
            &dir.display().to_string(),
        ]),
        "hatn simulate",
    );
    let maps = dir.join("maps");
    let found = std::fs::read_dir(&maps)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.extension().is_some_and(|e| e == "osm")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().to_lowercase().contains(scene))
        });
    found.unwrap_or_else(|| panic!("no {scene} map in {}", maps.display()))
}

fn map_of(client: &Client) -> (u64, u32) {
    client.map().expect("a heartbeat")
}

/// What `hatn inspect` says of the map: (projection, map id).
fn inspected(map: &Path, tracks_dir: &Path) -> (String, String) {
    let v = hatn_json(&[
        "inspect",
        "--map",
        &map.display().to_string(),
        "--tracks",
        &tracks_dir.display().to_string(),
        "--json",
    ]);
    (
        v["projection"].as_str().unwrap().to_owned(),
        v["map_id"].as_str().unwrap().to_owned(),
    )
}

#[test]
fn map_ids_tell_maps_apart_and_a_client_refuses_another_maps_frames() {
    let dir = std::env::temp_dir().join(format!("hatn-e2e-mapid-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let intersection = simulated_map(&dir, "intersection");
    let roundabout = simulated_map(&dir, "roundabout");
    let map_arg = |m: &PathBuf| m.display().to_string();

    let (pa, pb, pc) = (
        unique_prefix("mapid-a"),
        unique_prefix("mapid-b"),
        unique_prefix("mapid-c"),
    );
    let _a = Daemon::start_with(&pa, &["--map", &map_arg(&intersection)]);
    let _b = Daemon::start_with(&pb, &["--map", &map_arg(&roundabout)]);
    let _c = Daemon::start_with(&pc, &["--map", &map_arg(&intersection)]);
    let (ca, cb, cc) = (connect(&pa), connect(&pb), connect(&pc));
    let (ida, kinda) = map_of(&ca);
    let (idb, _) = map_of(&cb);
    let (idc, kindc) = map_of(&cc);
    println!(
        "map ids: intersection {} and {}, roundabout {}",
        map_id_hex(ida),
        map_id_hex(idc),
        map_id_hex(idb)
    );
    assert_ne!(ida, 0);
    assert_eq!(ida, idc, "two hatnd on one map");
    assert_ne!(ida, idb, "two maps");
    assert_eq!((kinda, kindc), (projection_kind::UTM, projection_kind::UTM));
    // The id the tools print is the one on the wire.
    let tracks = dir.join("recorded_trackfiles");
    let scene_tracks = std::fs::read_dir(&tracks)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().to_lowercase().contains("intersection"))
        .unwrap();
    assert_eq!(
        inspected(&intersection, &scene_tracks),
        ("utm:0,0".to_owned(), map_id_hex(ida))
    );
    drop((ca, cb, cc));

    // A planner configured for the intersection, pointed at the roundabout's hatnd: every
    // frame is stale (OtherMap), never fresh; on the intersection's hatnd it is served.
    quiet_iceoryx();
    let expecting = |prefix: &str| ClientConfig {
        expect_map: Some(ida),
        ..client_config(prefix)
    };
    let mut wrong = Client::connect(&expecting(&pb)).unwrap();
    let mut right = Client::connect(&expecting(&pc)).unwrap();
    for seq in 1..=3 {
        let snap = traffic(seq, 4);
        wrong.publish(&snap).unwrap();
        let f = wrong_frame(&mut wrong, seq);
        assert_eq!(
            f,
            Freshness::Stale(StaleReason::OtherMap {
                frame_map: idb,
                expected: ida
            })
        );
        let (frame, _fresh) = exchange(&mut right, &snap).expect("a frame");
        assert_eq!(frame.map_id, ida);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The freshness of the frame answering snapshot `seq`.
fn wrong_frame(c: &mut Client, seq: u64) -> Freshness {
    for _ in 0..50 {
        if let Some(f) = c.wait_next(Duration::from_millis(100)).unwrap()
            && f.source_seq == seq
        {
            return f.freshness();
        }
    }
    panic!("no frame answered snapshot {seq}");
}
