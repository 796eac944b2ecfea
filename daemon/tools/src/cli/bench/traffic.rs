//! The traffic `hatn bench` and the criterion benches tick on: the vehicles of a simulated
//! intersection (or of a recording) replayed on its map, exactly `n` of them every tick.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;
use hatn_core::data::Recording;
use hatn_core::map::Map;
use hatn_types::{AgentState, MAX_AGENTS, PerceptionSnapshot};

use crate::sim::{SimConfig, simulate};

/// Perception period, ns (10 Hz).
pub const TICK_NS: u64 = 100_000_000;
/// Fewest observations a replayed track needs (6 s: a model window and then some).
const MIN_TRACK_POINTS: usize = 60;

pub struct Traffic {
    pub map: Arc<Map>,
    /// Where the map's file is (hatnd loads it), when it came from one.
    pub map_path: Option<PathBuf>,
    /// The map's Lanelet2 text, for a simulated scene (written out for a daemon child).
    pub osm: Option<String>,
    /// Each kept track's states as the perception side sends them.
    pub tracks: Vec<Vec<AgentState>>,
    pub name: String,
}

impl Traffic {
    /// The built-in synthetic intersection, 60 s of traffic.
    pub fn simulated() -> anyhow::Result<Self> {
        let sim = simulate(&SimConfig {
            duration_s: 60.0,
            ..SimConfig::default()
        })
        .context("simulating the bench scene")?;
        let map =
            Map::from_osm_str(&sim.scene_name, &sim.osm).context("loading the simulated map")?;
        Self::new(
            Arc::new(map),
            None,
            Some(sim.osm),
            &sim.recording,
            sim.scene_name,
        )
    }

    /// A recording on its map (already loaded from `map_path`).
    pub fn recorded(map: Arc<Map>, map_path: &Path, rec: &Recording) -> anyhow::Result<Self> {
        let name = rec.name.clone();
        Self::new(map, Some(map_path.to_path_buf()), None, rec, name)
    }

    fn new(
        map: Arc<Map>,
        map_path: Option<PathBuf>,
        osm: Option<String>,
        rec: &Recording,
        name: String,
    ) -> anyhow::Result<Self> {
        let tracks: Vec<Vec<AgentState>> = rec
            .tracks
            .iter()
            .filter(|t| t.kind.is_vehicle() && t.points.len() >= MIN_TRACK_POINTS)
            .map(|t| t.points.iter().map(|p| t.agent_state(p)).collect())
            .collect();
        anyhow::ensure!(
            !tracks.is_empty(),
            "{name}: no vehicle is seen for {} s or more",
            MIN_TRACK_POINTS / 10
        );
        Ok(Self {
            map,
            map_path,
            osm,
            tracks,
            name,
        })
    }

    /// The map file a daemon child loads: the recording's, or the simulated map written to
    /// `dir`.
    pub fn map_file(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        if let Some(p) = &self.map_path {
            return Ok(p.clone());
        }
        let osm = self
            .osm
            .as_deref()
            .context("the bench scene has neither a map file nor map text")?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.osm", self.name));
        std::fs::write(&path, osm).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    /// Snapshot `k` with `n` vehicles (at most [`MAX_AGENTS`]): vehicle `i` replays track
    /// `i % tracks`, shifted in time so they spread over the map, wrapping around at the end of
    /// its track (where its track restarts, as a real one would after a jump). Returns how
    /// many it wrote.
    pub fn fill(&self, s: &mut PerceptionSnapshot, k: u64, n: usize) -> usize {
        fill_from_tracks(s, k, n, &self.tracks)
    }
}

/// [`Traffic::fill`] over any tracks.
pub fn fill_from_tracks(
    s: &mut PerceptionSnapshot,
    k: u64,
    n: usize,
    tracks: &[Vec<AgentState>],
) -> usize {
    s.clear(k, k * TICK_NS);
    if tracks.is_empty() {
        return 0;
    }
    for i in 0..n.min(MAX_AGENTS) {
        let t = &tracks[i % tracks.len()];
        let a = t[(k as usize + 13 * i) % t.len()];
        s.push(AgentState {
            track_id: 7000 + i as u32,
            ..a
        });
    }
    s.len as usize
}
