//! `hatn eval --speed --json`: the model's time per batch of vehicles, burn beside the fast
//! path (batched over the vehicles and one vehicle at a time) and the fast path with online
//! adaptation, for 8, 32, 64 and 128 vehicles in one run.

#![allow(clippy::unwrap_used)]

use std::process::Command;

use hatn_e2e::*;

#[test]
fn eval_speed_reports_every_path_at_every_batch_size() {
    let _heavy = heavy();
    let dir = std::env::temp_dir().join(unique_prefix("speed"));
    let out = run(
        Command::new(hatn_path())
            .args([
                "simulate",
                "--scene",
                "intersection",
                "--duration-s",
                "30",
                "--quiet",
            ])
            .arg("--out")
            .arg(&dir),
        "hatn simulate",
    );
    assert_succeeded(&out, "hatn simulate");
    let map = dir.join("maps/SIM_Intersection.osm");
    let tracks = dir.join("recorded_trackfiles/SIM_Intersection/vehicle_tracks_000.csv");
    let model = repo_root().join("daemon/tools/models/sim-intersection");
    let report = json(
        &run(
            Command::new(hatn_path())
                .args(["eval", "--speed", "--json"])
                .arg("--map")
                .arg(&map)
                .arg("--tracks")
                .arg(&tracks)
                .arg("--model")
                .arg(&model),
            "hatn eval --speed",
        ),
        "hatn eval --speed",
    );
    for key in [
        "burn_forward_us",
        "fast_forward_us",
        "fast_adapt_us",
        "fast_speedup",
        "fast_per_vehicle_us",
        "fast_adapt_per_vehicle_us",
        "burn_edn_us",
        "fast_edn_us",
        "fast_edn_per_vehicle_us",
    ] {
        for n in ["8", "32", "64", "128"] {
            let v = num(&report, &[key, n]);
            assert!(v.is_finite() && v > 0.0, "{key}[{n}] = {v}");
        }
    }
    assert!(num(&report, &["samples"]) > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}
