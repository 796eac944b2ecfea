//! Where a vehicle has driven (the trail route inference holds candidates to).

use glam::DVec2;

use crate::data::Track;
use crate::frenet::Polyline;
use crate::ring::Ring;

/// Trail positions kept per track: with [`TRAIL_SPACING_M`], the last 96 m driven, more than a
/// roundabout's entry to exit.
pub const TRAIL_CAP: usize = 24;
/// Distance driven between two trail positions, metres.
pub const TRAIL_SPACING_M: f64 = 4.0;
/// How far a trail position may lie from a path that contains it: a lane change within one
/// road, or the lane paths of a two-lane lanelet, stay within it; another road does not.
const TRAIL_OFF_PATH_M: f64 = 3.0;

/// Where a vehicle has driven: a position every [`TRAIL_SPACING_M`] metres, the last
/// [`TRAIL_CAP`] of them (a fixed ring; pushing never allocates). Built the same way from a
/// recording's points ([`RouteTrail::of_track`]) and from the daemon's perception, one
/// observation at a time ([`RouteTrail::push`]), so both see the same trail.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RouteTrail {
    points: Ring<DVec2, TRAIL_CAP>,
}

impl RouteTrail {
    /// The trail of `track` over its points up to `current`.
    pub fn of_track(track: &Track, current: usize) -> Self {
        let mut trail = Self::default();
        for p in track.points.iter().take(current.saturating_add(1)) {
            trail.push(p.pos);
        }
        trail
    }

    /// Adds an observed position: kept when it is the first, or [`TRAIL_SPACING_M`] from the
    /// newest kept one.
    pub fn push(&mut self, pos: DVec2) {
        if let Some(newest) = self.newest()
            && (pos - newest).length_squared() < TRAIL_SPACING_M * TRAIL_SPACING_M
        {
            return;
        }
        if !pos.is_finite() {
            return;
        }
        self.points.push(pos);
    }

    pub fn clear(&mut self) {
        self.points.clear();
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn newest(&self) -> Option<DVec2> {
        self.points.back(0).copied()
    }

    /// Newest first.
    pub fn iter_back(&self) -> impl Iterator<Item = DVec2> + '_ {
        self.points.iter_back().copied()
    }

    /// How many trail positions, newest first, lie on `line` behind `now` (the current
    /// position, at `now_s` on it), each behind the one after it: the part of the trail the
    /// path contains.
    pub(super) fn support(&self, line: &Polyline, now: DVec2, now_s: f64) -> usize {
        let (mut s, mut at) = (now_s, now);
        let mut held = 0;
        for p in self.iter_back() {
            let gap = (at - p).length();
            let Some(f) = line.project_near_within(p, s - gap - 3.0, s + 1.0, TRAIL_OFF_PATH_M)
            else {
                break;
            };
            if f.s > s + 1.0 {
                break;
            }
            held += 1;
            s = f.s;
            at = p;
        }
        held
    }
}
