//! `hatn bench --json`: the whole report with the built-in model and online adaptation (the
//! full pipeline) on two small vehicle counts: every figure docs/performance.md quotes is
//! there and sane, and the latency picture is written. Behaviour only, never timings.

#![allow(clippy::unwrap_used)]

use hatn_e2e::*;

#[test]
fn bench_reports_every_figure_of_the_full_pipeline() {
    let _heavy = heavy();
    quiet_iceoryx();
    let dir = std::env::temp_dir().join(format!("hatn-e2e-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plot = dir.join("latency.png");
    let plot_arg = plot.to_string_lossy().into_owned();
    let v = hatn_json(&[
        "bench",
        "--json",
        "--vehicles",
        "4,8",
        "--ticks",
        "3",
        "--warm-up",
        "12",
        "--ipc-rounds",
        "5",
        "--plot",
        &plot_arg,
    ]);
    assert!(v["adapt"].is_object(), "adaptation is on by default: {v}");
    assert_eq!(num(&v, &["stage_vehicles"]), 8.0);
    for n in ["4", "8"] {
        for key in [
            "tick_p50_us",
            "tick_p99_us",
            "tick_one_thread_p50_us",
            "tick_one_thread_p99_us",
        ] {
            let t = num(&v, &[key, n]);
            assert!(t.is_finite() && t > 0.0, "{key}[{n}] = {t}");
        }
        assert!(num(&v, &["tick_p99_us", n]) >= num(&v, &["tick_p50_us", n]));
        // After 12 warm-up ticks every vehicle has a full history: the model serves them.
        let served = num(&v, &["model_served_fraction", n]);
        assert!(served > 0.5 && served <= 1.0, "served {served}");
        assert!(num(&v, &["allocations_per_tick", n]) >= 0.0);
    }
    for stage in [
        "scene_and_graph",
        "sgn",
        "edn",
        "mekf",
        "route_inference",
        "tick",
    ] {
        let t = num(&v, &["stages_us", stage]);
        assert!(t.is_finite() && t > 0.0, "stage {stage} = {t}");
    }
    // The filter update is part of the adaptation's time.
    let filter = num(&v, &["stages_us", "mekf_filter_update"]);
    assert!(
        filter > 0.0 && filter <= num(&v, &["stages_us", "mekf"]),
        "filter {filter}"
    );
    assert!(num(&v, &["flops_per_tick"]) > 0.0);
    assert!(
        v["flops_per_tick_64"].is_null(),
        "64 vehicles were not asked for"
    );
    assert_eq!(v["flops_by_stage_64"], serde_json::json!({}));
    // The counting allocator is the hatn binary's: memory per vehicle is measured.
    let bytes = num(&v, &["bytes_per_vehicle"]);
    assert!(
        bytes > num(&v, &["bytes_per_slot_preallocated"]),
        "bytes {bytes}"
    );
    let overhead = num(&v, &["ipc_overhead_p99_us"]);
    let raw = num(&v, &["raw_iceoryx2_p99_us"]);
    assert!(overhead.is_finite() && raw.is_finite() && raw > 0.0);
    // Both legs are measured, and the announced frames reach the planner awake (all but a
    // frame whose announcement came together with it).
    let ipc = &v["ipc"];
    for leg in [
        "inbound_p99_us",
        "outbound_p99_us",
        "plain_overhead_p99_us",
        "plain_inbound_p99_us",
    ] {
        assert!(num(ipc, &[leg]).is_finite(), "{leg}");
    }
    assert!(num(ipc, &["frames_met_awake"]) > 0.0);
    assert!(std::fs::metadata(&plot).is_ok_and(|m| m.len() > 0));
    let _ = std::fs::remove_dir_all(&dir);
}

/// At 64 vehicles the FLOPs are split by stage, the parts summing to the tick's, each with the
/// speed its stage ran them at.
#[test]
fn bench_splits_the_flops_of_a_64_vehicle_tick_by_stage() {
    let _heavy = heavy();
    quiet_iceoryx();
    let v = hatn_json(&[
        "bench",
        "--json",
        "--no-ipc",
        "--vehicles",
        "64",
        "--ticks",
        "2",
        "--warm-up",
        "12",
    ]);
    let total = num(&v, &["flops_per_tick_64"]);
    let mut sum = 0.0;
    for stage in ["sgn", "edn", "mekf"] {
        let flops = num(&v, &["flops_by_stage_64", stage]);
        assert!(flops > 0.0, "{stage}: {flops}");
        let speed = num(&v, &["gflops_by_stage_64", stage]);
        assert!(speed.is_finite() && speed > 0.0, "{stage}: {speed} GFLOP/s");
        sum += flops;
    }
    assert!((sum - total).abs() <= 1e-9 * total, "{sum} against {total}");
}

#[test]
fn bench_refuses_a_vehicle_count_that_does_not_fit_a_snapshot() {
    let out = std::process::Command::new(hatn_path())
        .args(["bench", "--vehicles", "0", "--no-ipc"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--vehicles"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one clear line: {err}");
}
