//! Accelerations of recorded tracks, from consecutive velocity samples.

use super::Track;

/// Time between two observations, seconds: from the timestamps, or the nominal 10 Hz step
/// where the timestamps do not advance.
fn step_s(a_ms: i64, b_ms: i64) -> f64 {
    let dt = (b_ms - a_ms) as f64 * 1e-3;
    if dt > 0.0 {
        dt
    } else {
        f64::from(hatn_types::DT_S)
    }
}

/// Longitudinal accelerations (m/s²): the change of speed between consecutive observations
/// over their time step. Turning at constant speed gives zero here; see [`vector_accels`].
pub fn longitudinal_accels(track: &Track) -> impl Iterator<Item = f64> + '_ {
    track.points.windows(2).map(|w| {
        (w[1].vel.length() - w[0].vel.length()) / step_s(w[0].timestamp_ms, w[1].timestamp_ms)
    })
}

/// Magnitudes of the full acceleration vector (m/s²), centripetal part included.
pub fn vector_accels(track: &Track) -> impl Iterator<Item = f64> + '_ {
    track
        .points
        .windows(2)
        .map(|w| (w[1].vel - w[0].vel).length() / step_s(w[0].timestamp_ms, w[1].timestamp_ms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::TrackPoint;
    use glam::DVec2;
    use hatn_types::AgentKind;

    #[test]
    fn accelerations_from_velocity_steps() {
        let pt = |i: i64, vel: DVec2| TrackPoint {
            frame: i,
            timestamp_ms: i * 100,
            pos: DVec2::ZERO,
            vel,
            yaw: 0.0,
        };
        let t = Track {
            id: 1,
            kind: AgentKind::Car,
            length: 4.0,
            width: 2.0,
            points: vec![
                pt(0, DVec2::new(10.0, 0.0)),
                pt(1, DVec2::new(10.3, 0.0)),
                // Same speed, turned 90 degrees.
                pt(2, DVec2::new(0.0, 10.3)),
            ],
        };
        let lon: Vec<f64> = longitudinal_accels(&t).collect();
        assert!((lon[0] - 3.0).abs() < 1e-9 && lon[1].abs() < 1e-9);
        let vec: Vec<f64> = vector_accels(&t).collect();
        assert!((vec[1] - 10.3 * 2f64.sqrt() / 0.1).abs() < 1e-9);
    }
}
