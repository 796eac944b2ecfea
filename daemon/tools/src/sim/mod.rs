//! Synthetic scenes: the project's own Lanelet2 maps and traffic, in the INTERACTION layout.
//!
//! Two scenes, [`SceneKind::Intersection`] (`SIM_Intersection`, four arms, all-way stop) and
//! [`SceneKind::Roundabout`] (`SIM_Roundabout`, four arms, entering traffic yields). Vehicles
//! arrive at random (seeded Poisson arrivals per entry), each with a route, a size and its
//! own driver ([`DriverParams`]); they follow one another by IDM/ACC, stop or yield at their
//! entry's line, and choose their gap at conflict points by gap acceptance (see `control`).
//! A share of the drivers change behaviour during their trip; what every driver was, and when
//! it changed, is recorded beside the tracks (`vehicle_tracks_000.drivers.json`).
//!
//! [`simulate`] returns the OSM text, the recording (rounded exactly as written) and the
//! drivers; [`SimOutput::write`] lays them out as the dataset does:
//! `DIR/maps/<scene>.osm`, `DIR/recorded_trackfiles/<scene>/vehicle_tracks_000.csv`.
//! The same configuration gives byte-identical files.

mod control;
pub mod csv_writer;
pub mod driver;
pub mod layout;
pub mod network;
pub mod osm_writer;
pub mod traffic;
pub mod vehicle;
pub mod verify;

use std::path::{Path, PathBuf};

use glam::DVec2;
use hatn_types::{AgentKind, MAX_AGENTS};

pub use csv_writer::{BehaviourChange, DriverRecord};
pub use driver::DriverParams;
pub use layout::Layout;
pub use network::{Network, NetworkError};
pub use traffic::{Simulation, TrafficParams};
pub use vehicle::{Phase, VehicleSpec};

use hatn_core::data::{Recording, Track, TrackPoint};

/// Which synthetic scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneKind {
    Intersection,
    Roundabout,
}

impl SceneKind {
    /// The scene's map and recording folder name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Intersection => layout::intersection::NAME,
            Self::Roundabout => layout::roundabout::NAME,
        }
    }

    /// Mean arrivals per second at each entry: busy, but below what the scene can serve.
    pub fn default_arrival_rate(self) -> f64 {
        match self {
            Self::Intersection => 0.06,
            Self::Roundabout => 0.08,
        }
    }

    fn default_arm_length(self) -> f64 {
        match self {
            Self::Intersection => 60.0,
            Self::Roundabout => 50.0,
        }
    }
}

/// Arrival rate per entry used in dense mode when none is given: more than any entry can
/// serve, so queues fill the arms.
pub const DENSE_ARRIVAL_RATE: f64 = 0.5;

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub scene: SceneKind,
    pub seed: u64,
    pub duration_s: f64,
    /// Dense mode: keep up to this many vehicles in the scene at once (at most
    /// [`MAX_AGENTS`]); arms are lengthened so that many fit, and unless `arrival_rate` is
    /// given, arrivals saturate the entries. `None`: normal traffic, capped at [`MAX_AGENTS`].
    pub vehicles_max: Option<usize>,
    /// Mean arrivals per second per entry; `None` for the scene's default.
    pub arrival_rate: Option<f64>,
    /// Share of drivers who change behaviour during their trip.
    pub change_fraction: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scene: SceneKind::Intersection,
            seed: 1,
            duration_s: 600.0,
            vehicles_max: None,
            arrival_rate: None,
            change_fraction: 0.25,
        }
    }
}

impl SimConfig {
    pub fn arm_length(&self) -> f64 {
        let base = self.scene.default_arm_length();
        match self.vehicles_max {
            // Room for the queues: a queued car takes about 7 m of one arm, so the four
            // incoming lanes alone hold N vehicles when each is 2 N metres long.
            Some(n) => base.max(2.0 * n as f64),
            None => base,
        }
    }

    fn traffic(&self) -> TrafficParams {
        let dense = self.vehicles_max.is_some();
        TrafficParams {
            seed: self.seed,
            arrival_rate: self.arrival_rate.unwrap_or(if dense {
                DENSE_ARRIVAL_RATE
            } else {
                self.scene.default_arrival_rate()
            }),
            vehicles_max: self.vehicles_max.unwrap_or(MAX_AGENTS),
            change_fraction: self.change_fraction,
        }
    }

    fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::Config(m));
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 86_400.0) {
            return bad(format!(
                "duration must be between 0 and 86400 s, got {}",
                self.duration_s
            ));
        }
        if let Some(n) = self.vehicles_max
            && !(1..=MAX_AGENTS).contains(&n)
        {
            return bad(format!("vehicles-max must be 1..={MAX_AGENTS}, got {n}"));
        }
        if let Some(r) = self.arrival_rate
            && !(r.is_finite() && (0.0..=10.0).contains(&r))
        {
            return bad(format!(
                "arrival rate must be 0..=10 vehicles/s per entry, got {r}"
            ));
        }
        if !(0.0..=1.0).contains(&self.change_fraction) {
            return bad(format!(
                "change fraction must be 0..=1, got {}",
                self.change_fraction
            ));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid simulation settings: {0}")]
    Config(String),
    #[error(transparent)]
    Network(#[from] NetworkError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Counts from one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimStats {
    pub frames: i64,
    pub tracks: usize,
    /// Tracks that left through their exit (the others were cut off at the end).
    pub completed: usize,
    pub max_simultaneous: usize,
}

#[derive(Debug, Clone)]
pub struct SimOutput {
    pub scene_name: String,
    /// The Lanelet2 map, as written to `maps/<scene>.osm`.
    pub osm: String,
    /// The tracks, exactly as the CSV holds them (rounded to 3 decimals).
    pub recording: Recording,
    /// Per track, in track order.
    pub drivers: Vec<DriverRecord>,
    pub stats: SimStats,
}

/// Paths written by [`SimOutput::write`].
#[derive(Debug, Clone)]
pub struct WrittenFiles {
    pub map: PathBuf,
    pub tracks: PathBuf,
    pub drivers: PathBuf,
}

impl SimOutput {
    pub fn tracks_csv(&self) -> String {
        csv_writer::tracks_csv(&self.recording)
    }

    pub fn drivers_json(&self) -> String {
        csv_writer::drivers_json(&self.drivers)
    }

    /// Writes the map, the tracks and the drivers sidecar under `dir` in the dataset layout.
    pub fn write(&self, dir: &Path) -> Result<WrittenFiles, SimError> {
        let maps = dir.join("maps");
        let tracks_dir = dir.join("recorded_trackfiles").join(&self.scene_name);
        for d in [&maps, &tracks_dir] {
            std::fs::create_dir_all(d).map_err(|e| SimError::Io {
                path: d.clone(),
                source: e,
            })?;
        }
        let files = WrittenFiles {
            map: maps.join(format!("{}.osm", self.scene_name)),
            tracks: tracks_dir.join("vehicle_tracks_000.csv"),
            drivers: tracks_dir.join("vehicle_tracks_000.drivers.json"),
        };
        for (path, text) in [
            (&files.map, self.osm.clone()),
            (&files.tracks, self.tracks_csv()),
            (&files.drivers, self.drivers_json()),
        ] {
            std::fs::write(path, text).map_err(|e| SimError::Io {
                path: path.clone(),
                source: e,
            })?;
        }
        Ok(files)
    }
}

/// The scene's map and routes (arms of the given length).
pub fn build_layout(kind: SceneKind, arm_length: f64) -> Layout {
    match kind {
        SceneKind::Intersection => layout::intersection::build(arm_length),
        SceneKind::Roundabout => layout::roundabout::build(arm_length),
    }
}

/// Runs a simulation.
pub fn simulate(cfg: &SimConfig) -> Result<SimOutput, SimError> {
    simulate_with_progress(cfg, &mut |_, _| {})
}

/// Runs a simulation, calling `progress(frames_done, frames_total)` now and then.
pub fn simulate_with_progress(
    cfg: &SimConfig,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SimOutput, SimError> {
    cfg.validate()?;
    let layout = build_layout(cfg.scene, cfg.arm_length());
    let osm = osm_writer::write_osm(&layout);
    let net = Network::build(&layout)?;
    let frames = (cfg.duration_s * 10.0).round().max(1.0) as u64;
    let mut sim = Simulation::new(net, cfg.traffic());
    for f in 0..frames {
        for _ in 0..traffic::STEPS_PER_FRAME {
            sim.step();
        }
        if f % 100 == 99 || f + 1 == frames {
            progress(f + 1, frames);
        }
    }
    Ok(into_output(cfg.scene.name(), osm, sim, frames as i64))
}

/// Turns a finished simulation into the recording and the drivers list.
pub fn into_output(scene_name: &str, osm: String, sim: Simulation, frames: i64) -> SimOutput {
    let (net, finished, max_simultaneous) = sim.finish_all();
    let mut tracks = Vec::with_capacity(finished.len());
    let mut drivers = Vec::with_capacity(finished.len());
    let mut completed = 0;
    for f in &finished {
        let route = &net.routes[f.spec.route];
        if f.samples.last().is_some_and(|s| s.frame < frames) {
            completed += 1;
        }
        tracks.push(Track {
            id: f.track_id,
            kind: AgentKind::Car,
            length: f.spec.length,
            width: f.spec.width,
            points: f
                .samples
                .iter()
                .map(|s| TrackPoint {
                    frame: s.frame,
                    timestamp_ms: s.frame * 100,
                    pos: DVec2::new(s.x, s.y),
                    vel: DVec2::new(s.vx, s.vy),
                    yaw: s.psi,
                })
                .collect(),
        });
        let change = match (f.spec.change, f.changed_at) {
            (Some(c), Some(t)) => Some(BehaviourChange {
                time_s: t,
                frame_id: (t / 0.1).floor() as i64 + 1,
                driver: c.driver,
            }),
            _ => None,
        };
        drivers.push(DriverRecord {
            track_id: f.track_id,
            route: route.label.clone(),
            route_index: f.spec.route,
            entry: net.entry_names[route.entry].clone(),
            exit: net.entry_names[route.exit].clone(),
            length: f.spec.length,
            width: f.spec.width,
            spawn_time_s: f.spawn_time,
            driver: f.spec.driver,
            rolls_stop: f.spec.rolls_stop,
            change,
        });
    }
    SimOutput {
        scene_name: scene_name.to_owned(),
        osm,
        recording: Recording {
            name: "vehicle_tracks_000".to_owned(),
            path: PathBuf::from("recorded_trackfiles")
                .join(scene_name)
                .join("vehicle_tracks_000.csv"),
            tracks,
        },
        drivers,
        stats: SimStats {
            frames,
            tracks: finished.len(),
            completed,
            max_simultaneous,
        },
    }
}
