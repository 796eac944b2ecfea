//! INTERACTION recordings: tracks, sample windows, splits, offline path assignment (the CSV
//! reader is `hatn-core`'s `data`).

pub mod assign;
pub mod footprint;
pub mod kinematics;
/// Small hand-made maps, for the tests of this crate and of the crates built on it.
#[doc(hidden)]
pub mod test_map;
pub mod windows;

use std::path::PathBuf;

use glam::DVec2;
use hatn_types::AgentKind;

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

    /// This track as hatnd receives it: every value [`Track::agent_state`] sends, rounded to
    /// f32. At INTERACTION's kilometre coordinates the rounding moves a position by up to
    /// 6e-5 m, which moves ADE and FDE by about 1e-4 m; scoring what hatnd served against an
    /// offline run on these inputs compares the computation alone.
    pub fn as_sent(&self) -> Track {
        let wire = |v: f64| f64::from(v as f32);
        Track {
            id: self.id,
            kind: self.kind,
            length: wire(self.length),
            width: wire(self.width),
            points: self
                .points
                .iter()
                .map(|p| TrackPoint {
                    pos: DVec2::new(wire(p.pos.x), wire(p.pos.y)),
                    vel: DVec2::new(wire(p.vel.x), wire(p.vel.y)),
                    yaw: wire(p.yaw),
                    ..*p
                })
                .collect(),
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
    /// Every track [`Track::as_sent`].
    pub fn as_sent(&self) -> Recording {
        Recording {
            name: self.name.clone(),
            path: self.path.clone(),
            tracks: self.tracks.iter().map(Track::as_sent).collect(),
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_track_as_sent_is_what_the_wire_carries() {
        let p = |frame: i64, x: f64| TrackPoint {
            frame,
            timestamp_ms: frame * 100,
            pos: DVec2::new(1_033.364_012_345, x),
            vel: DVec2::new(0.123_456_789, -4.987_654_321),
            yaw: 1.376_000_123_4,
        };
        let track = Track {
            id: 7,
            kind: AgentKind::Car,
            length: 4.421_234_5,
            width: 1.623_456_7,
            points: vec![p(1, 990.401_987_654), p(2, 990.411_012_345)],
        };
        let sent = track.as_sent();
        for (a, b) in track.points.iter().zip(&sent.points) {
            assert_eq!(track.agent_state(a), sent.agent_state(b));
            assert_ne!(a.pos, b.pos, "f64 positions round at kilometre coordinates");
            assert!(a.pos.distance(b.pos) < 1e-4);
            assert_eq!((a.frame, a.timestamp_ms), (b.frame, b.timestamp_ms));
        }
        assert_eq!(sent.as_sent(), sent);
    }
}
