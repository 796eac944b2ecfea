//! `hatn demo` from scratch, and the online score of a replay against `hatn eval` on the same
//! recording: both score the same samples with the served predictor (path_cv when hatnd has
//! the map, constant velocity without), so they must agree within 1%; with the learned model
//! (`--model`) online and offline run the same code on the same inputs: within 1e-5 m where
//! the offline run is replay's own (on the recording as sent, f32; only the predictions'
//! rounding to f32 on the way back remains), within 1e-4 m against `hatn eval` on the file.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use hatn_e2e::*;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 0.01 * b.abs().max(1e-9)
}

#[test]
fn demo_then_replay_matches_eval_within_one_percent() {
    let _heavy = heavy();
    let dir = std::env::temp_dir().join(unique_prefix("replay"));
    let dirs = dir.display().to_string();

    // The README's job: simulate, serve, replay, summarise, draw; exit 0.
    let demo = hatn_json(&["demo", "--json", "--duration-s", "40", "--out", &dirs]);
    assert!(num(&demo, &["vehicles"]) > 0.0);
    assert!(num(&demo, &["ticks"]) > 0.0);
    assert!(num(&demo, &["replay", "latency", "p99_us"]) > 0.0);
    let picture = demo["picture"].as_str().unwrap();
    assert!(Path::new(picture).is_file());
    // The demo serves its built-in model, and scores it offline beside what hatnd served.
    assert!(num(&demo, &["replay", "model_predictions"]) > 0.0);
    for metric in ["ade_3s", "ade_0_3s"] {
        let online = num(&demo, &["replay", "online", metric]);
        let offline = num(&demo, &["replay", "offline_hatn", metric]);
        assert!(
            (online - offline).abs() < 1e-5,
            "demo {metric}: {online} vs {offline}"
        );
    }

    let map = dir.join("maps/SIM_Intersection.osm").display().to_string();
    let tracks = dir
        .join("recorded_trackfiles/SIM_Intersection/vehicle_tracks_000.csv")
        .display()
        .to_string();
    let eval = hatn_json(&["eval", "--map", &map, "--tracks", &tracks, "--json"]);

    // With the map hatnd serves path_cv (eval's "path_cv" column); without one, constant
    // velocity (eval's "cv").
    for (with_map, method) in [(true, "path_cv"), (false, "cv")] {
        let prefix = unique_prefix("replay");
        let extra: &[&str] = if with_map { &["--map", &map] } else { &[] };
        let _d = Daemon::start_with(&prefix, extra);
        let replay = hatn_json(&[
            "replay", "--map", &map, "--tracks", &tracks, "--rate", "max", "--json", "--prefix",
            &prefix,
        ]);
        assert_eq!(num(&replay, &["unanswered"]), 0.0);
        assert_eq!(num(&replay, &["stale"]), 0.0);
        assert_eq!(num(&replay, &["missing_predictions"]), 0.0);
        assert_eq!(num(&replay, &["samples"]), num(&eval, &["samples"]));
        if with_map {
            assert!(num(&replay, &["route_predictions"]) > 0.0);
        } else {
            assert_eq!(num(&replay, &["route_predictions"]), 0.0);
        }
        for metric in ["ade_3s", "fde_3s", "ade_0_3s", "fde_0_3s"] {
            let online = num(&replay, &["online", metric]);
            let offline = num(&eval, &["methods", method, metric]);
            eprintln!("{metric}: online {online:.6} m, hatn eval {method} {offline:.6} m");
            assert!(
                close(online, offline),
                "{metric} ({method}): online {online} vs eval {offline}"
            );
        }
    }

    // The learned model: hatnd --model against `hatn eval --model --route inferred`.
    let model = dir.join("model").display().to_string();
    let eval = hatn_json(&[
        "eval", "--map", &map, "--tracks", &tracks, "--model", &model, "--route", "inferred",
        "--json",
    ]);
    let prefix = unique_prefix("replay");
    let _d = Daemon::start_with(&prefix, &["--map", &map, "--model", &model]);
    let replay = hatn_json(&[
        "replay", "--map", &map, "--tracks", &tracks, "--rate", "max", "--json", "--prefix",
        &prefix, "--model", &model,
    ]);
    assert_eq!(num(&replay, &["unanswered"]), 0.0);
    assert_eq!(num(&replay, &["missing_predictions"]), 0.0);
    assert!(num(&replay, &["model_predictions"]) > 0.0);
    for metric in ["ade_3s", "fde_3s", "ade_0_3s", "fde_0_3s"] {
        let online = num(&replay, &["online", metric]);
        let offline = num(&eval, &["methods", "hatn", metric]);
        eprintln!("{metric}: online {online:.6} m, hatn eval hatn {offline:.6} m");
        assert!(
            (online - offline).abs() < 1e-4,
            "{metric} (hatn): online {online} vs eval {offline}"
        );
    }
    drop(_d);

    // With online adaptation: hatnd --model --adapt against `hatn eval --adapt --route
    // inferred` on the samples the model serves (replay scores both).
    let prefix = unique_prefix("replay-adapt");
    let _d = Daemon::start_with(&prefix, &["--map", &map, "--model", &model, "--adapt"]);
    let replay = hatn_json(&[
        "replay", "--map", &map, "--tracks", &tracks, "--rate", "max", "--json", "--prefix",
        &prefix, "--model", &model, "--adapt",
    ]);
    assert_eq!(num(&replay, &["unanswered"]), 0.0);
    for metric in ["ade_3s", "fde_3s", "ade_0_3s", "fde_0_3s"] {
        let online = num(&replay, &["online_model", metric]);
        let offline = num(&replay, &["offline_hatn_adapted", metric]);
        eprintln!("{metric}: online {online:.6} m, hatn eval --adapt {offline:.6} m");
        assert!(
            (online - offline).abs() < 1e-5,
            "{metric} (hatn_adapted): online {online} vs eval {offline}"
        );
    }
    assert_ne!(
        num(&replay, &["offline_hatn_adapted", "ade_0_3s"]),
        num(&replay, &["offline_hatn", "ade_0_3s"]),
        "adaptation changed nothing"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
