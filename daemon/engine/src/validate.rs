//! Input validation: whatever bytes arrive, nothing here panics, and every problem is named.

use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, status};

/// Limits an agent's values must respect to be believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest |x| or |y|, metres.
    pub max_abs_coord_m: f32,
    /// Largest speed, m/s.
    pub max_speed_mps: f32,
    /// Largest length or width, metres.
    pub max_size_m: f32,
    /// Largest acceleration believed between two snapshots of one track, m/s².
    pub max_accel_mps2: f32,
    /// Largest deviation of a track's new position from its own constant-velocity motion,
    /// beyond what `max_accel_mps2` allows, before the track is taken to be another object
    /// (perception noise and jitter live in this margin), metres.
    pub max_jump_m: f32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_abs_coord_m: 1.0e6,
            max_speed_mps: 90.0,
            max_size_m: 50.0,
            max_accel_mps2: 12.0,
            max_jump_m: 2.0,
        }
    }
}

/// Why a whole snapshot was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotRejection {
    #[error("snapshot layout v{found}, expected v{LAYOUT_VERSION}")]
    BadLayout { found: u32 },
    #[error("snapshot time {stamp_ns} ns is before the previous {previous_ns} ns")]
    TimeBackwards { stamp_ns: u64, previous_ns: u64 },
    #[error("snapshot time {stamp_ns} ns jumps too far ahead of the previous {previous_ns} ns")]
    TimeJump { stamp_ns: u64, previous_ns: u64 },
    #[error("snapshot time {stamp_ns} ns repeats the previous snapshot's")]
    Duplicate { stamp_ns: u64 },
}

/// Snapshot-level checks that need no state (time is judged by the engine's perception clock).
pub fn check_header(snap: &PerceptionSnapshot) -> Result<(), SnapshotRejection> {
    if snap.layout_version != LAYOUT_VERSION {
        return Err(SnapshotRejection::BadLayout {
            found: snap.layout_version,
        });
    }
    Ok(())
}

/// Whether `len` claims more agents than a snapshot holds.
pub fn is_truncated(snap: &PerceptionSnapshot) -> bool {
    snap.len as usize > MAX_AGENTS
}

/// Status bits for one agent's values alone: 0 when believable, else [`status::REJECTED_INVALID`].
pub fn check_agent(a: &AgentState, limits: &Limits) -> u32 {
    let finite = [a.x, a.y, a.vx, a.vy, a.yaw, a.length, a.width]
        .iter()
        .all(|v| v.is_finite());
    if !finite {
        return status::REJECTED_INVALID;
    }
    let in_range = a.x.abs() <= limits.max_abs_coord_m
        && a.y.abs() <= limits.max_abs_coord_m
        && (a.vx * a.vx + a.vy * a.vy).sqrt() <= limits.max_speed_mps
        && (0.0..=limits.max_size_m).contains(&a.length)
        && (0.0..=limits.max_size_m).contains(&a.width);
    if in_range {
        0
    } else {
        status::REJECTED_INVALID
    }
}

/// Marks all but one copy of a repeated track id with [`status::REJECTED_DUPLICATE`] in
/// `flags` (one entry per agent, already holding [`check_agent`]'s verdict), without
/// allocating. The copy kept is the first one with believable values, so a corrupt first copy
/// does not shadow a good one.
pub fn mark_duplicates(agents: &[AgentState], flags: &mut [u32]) {
    let n = agents.len().min(flags.len()).min(MAX_AGENTS);
    let mut order = [(0u32, false, 0u16); MAX_AGENTS];
    for (i, a) in agents.iter().take(n).enumerate() {
        order[i] = (a.track_id, flags[i] != 0, i as u16);
    }
    let order = &mut order[..n];
    // By id, valid copies before invalid ones, then by position: each id's first entry wins.
    order.sort_unstable();
    for w in 1..n {
        if order[w].0 == order[w - 1].0 {
            flags[order[w].2 as usize] |= status::REJECTED_DUPLICATE;
        }
    }
}

/// Whether a track's new position `pos`, `dt_s` after its last one `last`, is motion the
/// object could have made: within `max_speed_mps` of travel, and within `max_jump_m` plus what
/// `max_accel_mps2` allows of its own constant-velocity motion `vel` (from its past positions).
/// Otherwise the id now names another object (a reused id, or a teleport of a bad association).
pub fn is_plausible_motion(
    last: glam::DVec2,
    vel: glam::DVec2,
    pos: glam::DVec2,
    dt_s: f64,
    limits: &Limits,
) -> bool {
    if dt_s.is_nan() || dt_s <= 0.0 {
        return true;
    }
    let travelled = (pos - last).length();
    let speed_ok = travelled <= limits.max_speed_mps as f64 * dt_s + limits.max_jump_m as f64;
    let expected = last + vel * dt_s;
    let allowed = limits.max_jump_m as f64 + 0.5 * limits.max_accel_mps2 as f64 * dt_s * dt_s;
    speed_ok && (pos - expected).length() <= allowed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent(id: u32) -> AgentState {
        AgentState {
            track_id: id,
            kind: 1,
            x: 1.0,
            y: 2.0,
            vx: 3.0,
            vy: 0.0,
            yaw: 0.0,
            length: 4.5,
            width: 1.8,
            ..Default::default()
        }
    }

    #[test]
    fn non_finite_and_out_of_range_are_invalid() {
        let l = Limits::default();
        assert_eq!(check_agent(&agent(1), &l), 0);
        for bad in [
            AgentState {
                x: f32::NAN,
                ..agent(1)
            },
            AgentState {
                vy: f32::INFINITY,
                ..agent(1)
            },
            AgentState {
                yaw: f32::NEG_INFINITY,
                ..agent(1)
            },
            AgentState { x: 1e9, ..agent(1) },
            AgentState {
                vx: 500.0,
                ..agent(1)
            },
            AgentState {
                length: -1.0,
                ..agent(1)
            },
        ] {
            assert_eq!(check_agent(&bad, &l), status::REJECTED_INVALID, "{bad:?}");
        }
    }

    #[test]
    fn later_duplicates_are_marked() {
        let a = [agent(5), agent(3), agent(5), agent(5), agent(4)];
        let mut f = [0u32; 5];
        mark_duplicates(&a, &mut f);
        assert_eq!(f[0], 0);
        assert_eq!(f[1], 0);
        assert_eq!(f[2], status::REJECTED_DUPLICATE);
        assert_eq!(f[3], status::REJECTED_DUPLICATE);
        assert_eq!(f[4], 0);
    }

    #[test]
    fn the_valid_copy_of_a_duplicate_is_kept() {
        let l = Limits::default();
        let bad = AgentState {
            x: f32::NAN,
            ..agent(5)
        };
        let a = [bad, agent(3), agent(5), agent(5)];
        let mut f: Vec<u32> = a.iter().map(|x| check_agent(x, &l)).collect();
        mark_duplicates(&a, &mut f);
        assert_eq!(f[0], status::REJECTED_INVALID | status::REJECTED_DUPLICATE);
        assert_eq!(f[1], 0);
        assert_eq!(f[2], 0, "the first valid copy is kept");
        assert_eq!(f[3], status::REJECTED_DUPLICATE);
    }

    #[test]
    fn motion_is_judged_from_positions() {
        use glam::DVec2;
        let l = Limits::default();
        let last = DVec2::new(0.0, 0.0);
        let vel = DVec2::new(10.0, 0.0);
        // On its way, with noise and hard braking.
        assert!(is_plausible_motion(
            last,
            vel,
            DVec2::new(1.0, 0.0),
            0.1,
            &l
        ));
        assert!(is_plausible_motion(
            last,
            vel,
            DVec2::new(0.5, 1.0),
            0.1,
            &l
        ));
        // A teleport, or another object under the same id.
        assert!(!is_plausible_motion(
            last,
            vel,
            DVec2::new(30.0, 0.0),
            0.1,
            &l
        ));
        assert!(!is_plausible_motion(
            last,
            vel,
            DVec2::new(1.0, 6.0),
            0.1,
            &l
        ));
        // After a longer gap more is possible, but not everything.
        assert!(is_plausible_motion(
            last,
            vel,
            DVec2::new(10.0, 3.0),
            1.0,
            &l
        ));
        assert!(!is_plausible_motion(
            last,
            vel,
            DVec2::new(-40.0, 0.0),
            1.0,
            &l
        ));
    }
}
