//! A vehicle's state as the traffic step and the right-of-way rules both see it: what it is
//! ([`VehicleSpec`]), where it stands with respect to its hold line ([`Phase`]), and the
//! travel-time estimate both use to judge gaps.
//!
//! Its own module so the dependency runs one way: `traffic` drives `control`, and both read
//! these types, instead of `control` reaching back into `traffic`.

use rand_chacha::ChaCha8Rng;

use super::driver::{DriverParams, uniform};
use super::network::GRID;
/// A driver's planned change of behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedChange {
    /// Seconds after entering the scene.
    pub after_s: f64,
    pub driver: DriverParams,
}

/// Smooth lateral wander (two sinusoids in travelled distance, so a stopped car stays put).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LateralNoise {
    pub amp: [f64; 2],
    pub wavelength: [f64; 2],
    pub phase: [f64; 2],
}

impl LateralNoise {
    pub fn sample(rng: &mut ChaCha8Rng) -> Self {
        let mut n = Self::default();
        for k in 0..2 {
            n.amp[k] = uniform(rng, 0.0, 0.03);
            n.wavelength[k] = uniform(rng, 25.0, 60.0);
            n.phase[k] = uniform(rng, 0.0, std::f64::consts::TAU);
        }
        n
    }

    pub fn offset(&self, s: f64) -> f64 {
        (0..2)
            .map(|k| {
                self.amp[k] * (std::f64::consts::TAU * s / self.wavelength[k] + self.phase[k]).sin()
            })
            .sum()
    }
}

/// Everything that makes one vehicle, drawn when it arrives.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    pub route: usize,
    pub length: f64,
    pub width: f64,
    pub driver: DriverParams,
    /// Whether this driver rolls through stop lines (drawn from its probability).
    pub rolls_stop: bool,
    pub change: Option<PlannedChange>,
    pub noise: LateralNoise,
}

/// Where a vehicle is with respect to its hold line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Driving towards the hold line.
    Approaching,
    /// At the line (stopped, rolling, or within decision distance of a yield line), waiting
    /// for its turn and a gap; `arrived` orders all-way-stop traffic.
    AtLine { arrived: f64, eligible_at: f64 },
    /// Let go: it has a priority key and drives through.
    Committed,
}

#[derive(Debug, Clone)]
pub struct Vehicle {
    pub track_id: u32,
    pub spec: VehicleSpec,
    /// Current behaviour (the spec's, until a planned change happens).
    pub driver: DriverParams,
    /// Arc length of the vehicle's centre along its route.
    pub s: f64,
    pub v: f64,
    pub a: f64,
    pub phase: Phase,
    /// Priority at conflicts once committed: lower goes first.
    pub key: f64,
    pub spawn_time: f64,
    pub changed_at: Option<f64>,
    /// Allowed speed along the route every [`GRID`] metres (curves, desired speed).
    pub(crate) profile: Vec<f64>,
    /// Conflicts this vehicle has started braking for (kept until the zone is free).
    pub(crate) braking_for: Vec<usize>,
    pub(crate) samples: Vec<Sample>,
}

impl Vehicle {
    pub fn front(&self) -> f64 {
        self.s + self.spec.length / 2.0
    }

    pub fn rear(&self) -> f64 {
        self.s - self.spec.length / 2.0
    }

    /// Allowed speed at arc length `s`.
    pub fn profile_at(&self, s: f64) -> f64 {
        let i = ((s / GRID).floor().max(0.0) as usize).min(self.profile.len().saturating_sub(1));
        self.profile
            .get(i)
            .copied()
            .unwrap_or(self.driver.desired_speed)
    }

    /// Lowest allowed speed on `[a, b]`.
    pub fn profile_min(&self, a: f64, b: f64) -> f64 {
        let last = self.profile.len().saturating_sub(1);
        let i0 = ((a / GRID).floor().max(0.0) as usize).min(last);
        let i1 = ((b / GRID).ceil().max(0.0) as usize).min(last);
        self.profile[i0..=i1.max(i0)]
            .iter()
            .copied()
            .fold(self.driver.desired_speed, f64::min)
    }
}

/// One recorded state (already rounded as the CSV writes it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub frame: i64,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub psi: f64,
}

/// Time to cover `dist` starting at speed `v`, accelerating at `accel` up to `cap`.
pub fn travel_time(dist: f64, v: f64, accel: f64, cap: f64) -> f64 {
    if dist <= 0.0 {
        return 0.0;
    }
    let cap = cap.max(0.5);
    if v >= cap {
        return dist / v;
    }
    let accel = accel.max(0.1);
    let t1 = (cap - v) / accel;
    let d1 = (v + cap) / 2.0 * t1;
    if d1 >= dist {
        (-v + (v * v + 2.0 * accel * dist).sqrt()) / accel
    } else {
        t1 + (dist - d1) / cap
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn travel_time_accelerates_then_cruises() {
        // From rest at 2 m/s² to 10 m/s takes 5 s and 25 m; 75 m more at 10 m/s is 7.5 s.
        assert!((travel_time(100.0, 0.0, 2.0, 10.0) - 12.5).abs() < 1e-9);
        // Within the acceleration phase: d = a t² / 2.
        assert!((travel_time(9.0, 0.0, 2.0, 10.0) - 3.0).abs() < 1e-9);
        assert_eq!(travel_time(-1.0, 3.0, 2.0, 10.0), 0.0);
        assert!((travel_time(30.0, 10.0, 2.0, 10.0) - 3.0).abs() < 1e-9);
    }
}
