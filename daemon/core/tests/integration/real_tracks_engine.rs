//! The engine's input checks against real traffic: every INTERACTION recording beside the
//! project (`../shared/data/interaction`) replayed through [`Engine::tick`] must not restart
//! a single track (the motion check judges positions, and real cars never teleport). Skipped,
//! with a line saying so, when the data is absent.

use crate::common;

use std::path::PathBuf;

use hatn_core::data::{ReadOptions, read_file};
use hatn_core::engine::{ConstantVelocity, Engine, EngineConfig};
use hatn_types::{LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame};

fn recordings(scene: &str) -> Option<Vec<PathBuf>> {
    let dir = common::interaction(
        "real_traffic_never_restarts_a_track",
        &format!("recorded_trackfiles/{scene}"),
    )?;
    let entries = std::fs::read_dir(&dir).expect("listing the recordings");
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    files.sort();
    Some(files)
}

#[test]
fn real_traffic_never_restarts_a_track() {
    for scene in ["DR_USA_Intersection_MA", "DR_USA_Roundabout_SR"] {
        let Some(files) = recordings(scene) else {
            continue;
        };
        let mut ticks = 0;
        for file in &files {
            let recs = read_file(file, &ReadOptions::default()).expect("reading a recording");
            for rec in recs {
                let cfg = EngineConfig {
                    threads: 1,
                    ..EngineConfig::default()
                };
                let mut engine = Engine::new(cfg, ConstantVelocity::default(), None).unwrap();
                // SAFETY: all-zero bytes are valid for these plain-old-data types.
                let mut snap: Box<PerceptionSnapshot> = unsafe { Box::new_zeroed().assume_init() };
                let mut out: Box<PredictionFrame> = unsafe { Box::new_zeroed().assume_init() };
                for frame in rec.first_frame()..=rec.last_frame() {
                    snap.layout_version = LAYOUT_VERSION;
                    snap.clear(frame as u64, (frame as u64 + 1) * 100_000_000);
                    for t in &rec.tracks {
                        if let Some(p) = t.at_frame(frame)
                            && snap.agents().len() < MAX_AGENTS
                        {
                            snap.push(t.agent_state(p));
                        }
                    }
                    engine
                        .tick(&snap, &mut out)
                        .expect("a recorded frame is accepted");
                    ticks += 1;
                }
                assert_eq!(
                    engine.stats().track_restarts,
                    0,
                    "{}: real tracks restarted",
                    rec.name
                );
                assert_eq!(engine.stats().rejected_agents, 0, "{}", rec.name);
            }
        }
        eprintln!(
            "{scene}: {} recordings, {ticks} ticks, no track restarted",
            files.len()
        );
    }
}
