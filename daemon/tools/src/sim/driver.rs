//! Drivers: the parameters that make each vehicle behave its own way, how they are drawn,
//! and the car-following law (IDM with the ACC model's constant-acceleration heuristic, so a
//! driver brakes as hard as the situation needs rather than as hard as plain IDM would).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One driver's behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriverParams {
    /// Desired speed on a straight, free road (m/s).
    pub desired_speed: f64,
    /// Desired time headway to the vehicle ahead (s).
    pub time_headway: f64,
    /// Gap kept to the vehicle ahead when stopped (m).
    pub min_gap: f64,
    /// Maximum acceleration (m/s²).
    pub max_accel: f64,
    /// Comfortable deceleration (m/s²).
    pub comfortable_decel: f64,
    /// Lateral acceleration accepted in bends (m/s²): sets the speed through curves.
    pub lateral_accel: f64,
    /// Smallest time gap (s) between clearing a conflict zone and the next vehicle with a
    /// claim on it arriving, for this driver to go in front of that vehicle.
    pub accepted_gap: f64,
    /// Time (s) this driver leaves after a vehicle it lets pass has cleared the conflict zone,
    /// before arriving there itself.
    pub follow_gap: f64,
    /// How long this driver stands at a stop line before it may go (s).
    pub stop_duration: f64,
    /// Probability that this driver rolls through a stop line when it is its turn.
    pub rolling_stop_probability: f64,
    /// Speed of a rolling stop (m/s).
    pub rolling_speed: f64,
}

/// Standard normal by Box-Muller (two uniforms), so draws do not depend on a distribution
/// crate's algorithm.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-12);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

pub fn gaussian(rng: &mut ChaCha8Rng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    (mean + sd * normal(rng)).clamp(lo, hi)
}

impl DriverParams {
    /// A random driver. `aggressiveness` in [0, 1] ties short headways, small accepted gaps
    /// and rolling stops together, as they go together in real drivers.
    pub fn sample(rng: &mut ChaCha8Rng) -> Self {
        let z = rng.random::<f64>();
        let desired_speed = gaussian(rng, 10.5 + 1.5 * z, 1.2, 7.5, 15.0);
        Self {
            desired_speed,
            time_headway: (2.0 - 1.0 * z) * uniform(rng, 0.85, 1.15),
            min_gap: uniform(rng, 1.6, 2.6),
            max_accel: uniform(rng, 1.4, 2.2) + 0.4 * z,
            comfortable_decel: uniform(rng, 1.5, 2.5),
            lateral_accel: uniform(rng, 1.9, 2.5) + 0.3 * z,
            accepted_gap: (3.0 - 2.2 * z) * uniform(rng, 0.85, 1.15),
            follow_gap: (1.2 - 0.8 * z) * uniform(rng, 0.8, 1.2),
            stop_duration: uniform(rng, 0.4, 2.0) * (1.2 - 0.6 * z),
            rolling_stop_probability: 0.05 + 0.45 * z,
            rolling_speed: uniform(rng, 1.5, 2.5),
        }
    }

    /// The same driver, changed: e.g. in a hurry (faster, shorter gaps) or more careful.
    pub fn changed(&self, rng: &mut ChaCha8Rng) -> Self {
        let hurry = rng.random::<f64>() < 0.5;
        let (speed, gap) = if hurry {
            (uniform(rng, 1.1, 1.3), uniform(rng, 0.45, 0.7))
        } else {
            (uniform(rng, 0.7, 0.9), uniform(rng, 1.4, 1.9))
        };
        Self {
            desired_speed: (self.desired_speed * speed).clamp(6.0, 16.0),
            time_headway: (self.time_headway * gap).clamp(0.6, 3.0),
            max_accel: (self.max_accel / gap.sqrt()).clamp(0.9, 2.6),
            accepted_gap: (self.accepted_gap * gap).clamp(0.5, 4.5),
            follow_gap: (self.follow_gap * gap).clamp(0.2, 2.0),
            ..*self
        }
    }
}

/// Car-following acceleration towards a leader `gap` metres ahead (front to rear) moving at
/// `v_lead` with acceleration `a_lead` (a standstill obstacle: both zero). IDM (delta = 4)
/// blended with the constant-acceleration heuristic (ACC model, coolness 0.99).
pub fn follow_accel(p: &DriverParams, v: f64, gap: f64, v_lead: f64, a_lead: f64) -> f64 {
    let (a, b) = (p.max_accel, p.comfortable_decel);
    if gap <= 0.01 {
        return -9.0;
    }
    let dv = v - v_lead;
    let s_star = p.min_gap + (v * p.time_headway + v * dv / (2.0 * (a * b).sqrt())).max(0.0);
    let a_idm = free_accel(p, v) - a * (s_star / gap).powi(2);
    let a_l = a_lead.min(a);
    let a_cah = if v_lead * dv <= -2.0 * gap * a_l && v_lead * v_lead - 2.0 * gap * a_l > 1e-9 {
        v * v * a_l / (v_lead * v_lead - 2.0 * gap * a_l)
    } else {
        a_l - dv.max(0.0).powi(2) / (2.0 * gap)
    };
    if a_idm >= a_cah {
        a_idm
    } else {
        const COOLNESS: f64 = 0.99;
        (1.0 - COOLNESS) * a_idm + COOLNESS * (a_cah + b * ((a_idm - a_cah) / b).tanh())
    }
}

/// IDM free-road term.
pub fn free_accel(p: &DriverParams, v: f64) -> f64 {
    p.max_accel * (1.0 - (v / p.desired_speed.max(0.1)).powi(4))
}
