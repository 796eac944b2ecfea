//! INTERACTION recordings: CSV reader, tracks, sample windows, splits, offline path assignment.

pub mod assign;
pub mod footprint;
pub mod kinematics;
mod reader;
/// Small hand-made maps, for the tests of this crate and of the crates built on it.
#[doc(hidden)]
pub mod test_map;
pub mod windows;

use std::path::PathBuf;

use glam::DVec2;
use hatn_types::AgentKind;

pub use reader::{
    DataError, ReadOptions, case_track_id, expand_paths, parse_csv, read_file, read_recording,
    read_recordings,
};
pub use windows::{Window, windows};

/// One observation of one agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    /// Frame number of the recording (10 Hz, shared by all tracks of one file).
    pub frame: i64,
    pub timestamp_ms: i64,
    pub pos: DVec2,
    pub vel: DVec2,
    /// Heading, radians.
    pub yaw: f64,
}

/// One agent's observations, contiguous in frames (`points[i].frame == first_frame + i`).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub id: u32,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    pub points: Vec<TrackPoint>,
}

impl Track {
    pub fn first_frame(&self) -> i64 {
        self.points.first().map_or(0, |p| p.frame)
    }

    pub fn last_frame(&self) -> i64 {
        self.points.last().map_or(-1, |p| p.frame)
    }

    /// Positions at `frames` that the track covers, in frame order (trails, true futures).
    pub fn positions(&self, frames: std::ops::RangeInclusive<i64>) -> Vec<DVec2> {
        frames
            .filter_map(|f| self.at_frame(f).map(|q| q.pos))
            .collect()
    }

    /// This track's observation `p` as the perception side sends it on the wire.
    pub fn agent_state(&self, p: &TrackPoint) -> hatn_types::AgentState {
        hatn_types::AgentState {
            track_id: self.id,
            kind: self.kind as u8,
            _reserved: [0; 3],
            x: p.pos.x as f32,
            y: p.pos.y as f32,
            vx: p.vel.x as f32,
            vy: p.vel.y as f32,
            yaw: p.yaw as f32,
            length: self.length as f32,
            width: self.width as f32,
        }
    }

    /// The observation at `frame`, if the track covers it.
    pub fn at_frame(&self, frame: i64) -> Option<&TrackPoint> {
        let i = frame - self.first_frame();
        if i < 0 {
            return None;
        }
        self.points.get(i as usize)
    }
}

/// One recording file.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// File stem, e.g. `vehicle_tracks_000`.
    pub name: String,
    pub path: PathBuf,
    /// Sorted by track id.
    pub tracks: Vec<Track>,
}

impl Recording {
    pub fn first_frame(&self) -> i64 {
        self.tracks
            .iter()
            .map(Track::first_frame)
            .min()
            .unwrap_or(0)
    }

    pub fn last_frame(&self) -> i64 {
        self.tracks
            .iter()
            .map(Track::last_frame)
            .max()
            .unwrap_or(-1)
    }

    /// Agents present at `frame`: (track index, observation).
    pub fn at_frame(&self, frame: i64) -> impl Iterator<Item = (usize, &TrackPoint)> + '_ {
        self.tracks
            .iter()
            .enumerate()
            .filter_map(move |(i, t)| t.at_frame(frame).map(|p| (i, p)))
    }
}
