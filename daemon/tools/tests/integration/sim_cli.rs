//! `hatn simulate` end to end: the dataset layout, byte-identical reruns, clear errors.

use std::path::Path;
use std::process::Command;

fn simulate(out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hatn"))
        .args(["simulate", "--scene", "roundabout", "--seed", "3"])
        .args(["--duration-s", "20", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("hatn runs")
}

#[test]
fn writes_the_dataset_layout_and_reruns_identically() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        let res = simulate(out, &[]);
        assert!(
            res.status.success(),
            "{}",
            String::from_utf8_lossy(&res.stderr)
        );
        assert!(res.stderr.is_empty(), "--quiet prints nothing");
    }
    for file in [
        "maps/SIM_Roundabout.osm",
        "recorded_trackfiles/SIM_Roundabout/vehicle_tracks_000.csv",
        "recorded_trackfiles/SIM_Roundabout/vehicle_tracks_000.drivers.json",
    ] {
        let x = std::fs::read(a.join(file)).expect("written");
        let y = std::fs::read(b.join(file)).expect("written");
        assert!(!x.is_empty(), "{file} is empty");
        assert!(x == y, "{file} differs between runs with the same seed");
    }
}

#[test]
fn bad_settings_give_one_clear_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let res = simulate(dir.path(), &["--vehicles-max", "500"]);
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("vehicles-max"), "{err}");
}
