//! The traffic simulation: arrivals, vehicles, the per-step update and the recording.
//!
//! Each vehicle drives along its route's centreline. Its acceleration is the smallest of:
//! the free-road term, the curve-speed limit ahead, car following (every vehicle ahead on a
//! lanelet it shares with ours, or has only just diverged from), its hold line while it has
//! not been let go, and the start of any conflict zone that a vehicle ordered before it has
//! not yet cleared. Who passes a conflict first is decided once, when a vehicle is let go
//! past its hold line (see [`super::control`]); the order is a global priority key, so the
//! "waits for" relation between vehicles cannot form a cycle and traffic cannot gridlock.

use std::collections::VecDeque;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::control;
use super::driver::{DriverParams, follow_accel, free_accel, gaussian, uniform};
use super::network::{GRID, Network};
use super::vehicle::{LateralNoise, Phase, PlannedChange, Sample, Vehicle, VehicleSpec};
use hatn_core::frenet::Frenet;

/// Simulation step; the recording is written every second step (10 Hz).
pub const DT: f64 = 0.05;
pub const STEPS_PER_FRAME: u64 = 2;
/// Bound on the magnitude of a vehicle's total (longitudinal and lateral) acceleration,
/// kept below the ±4 m/s² the recordings must respect so rounding cannot push it over.
pub const MAX_TOTAL_ACCEL: f64 = 3.6;
/// How quickly acceleration may rise (m/s³); braking may set in faster.
const JERK_UP: f64 = 6.0;
const JERK_DOWN: f64 = 30.0;
/// Leaders farther than this do not affect a driver.
const LOOKAHEAD: f64 = 120.0;

/// A vehicle's finished (or cut-off) record.
#[derive(Debug, Clone)]
pub struct FinishedVehicle {
    pub track_id: u32,
    pub spec: VehicleSpec,
    pub spawn_time: f64,
    pub changed_at: Option<f64>,
    pub samples: Vec<Sample>,
}

/// Arrival and density settings.
#[derive(Debug, Clone, Copy)]
pub struct TrafficParams {
    pub seed: u64,
    /// Mean arrivals per second at each entry (Poisson); zero for none.
    pub arrival_rate: f64,
    pub vehicles_max: usize,
    /// Share of drivers who change behaviour during their trip.
    pub change_fraction: f64,
}

pub struct Simulation {
    pub net: Network,
    params: TrafficParams,
    rng: ChaCha8Rng,
    pub vehicles: Vec<Vehicle>,
    pub finished: Vec<FinishedVehicle>,
    next_arrival: Vec<f64>,
    backlog: Vec<VecDeque<VehicleSpec>>,
    next_track_id: u32,
    steps: u64,
    pub max_simultaneous: usize,
}

/// Rounds to 3 decimals the way the INTERACTION files print (no negative zero).
pub fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0 + 0.0
}

impl Simulation {
    pub fn new(net: Network, params: TrafficParams) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let entries = net.routes_by_entry.len();
        let next_arrival = (0..entries)
            .map(|_| exponential(&mut rng, params.arrival_rate))
            .collect();
        Self {
            net,
            params,
            rng,
            vehicles: Vec::new(),
            finished: Vec::new(),
            next_arrival,
            backlog: vec![VecDeque::new(); entries],
            next_track_id: 1,
            steps: 0,
            max_simultaneous: 0,
        }
    }

    pub fn time(&self) -> f64 {
        self.steps as f64 * DT
    }

    /// Draws a vehicle for `entry` (its route by the routes' weights).
    pub fn draw_vehicle(&mut self, entry: usize) -> VehicleSpec {
        let routes = &self.net.routes_by_entry[entry];
        let total: f64 = routes.iter().map(|&r| self.net.routes[r].weight).sum();
        let mut pick = self.rng.random::<f64>() * total;
        let mut route = routes[routes.len() - 1];
        for &r in routes {
            pick -= self.net.routes[r].weight;
            if pick < 0.0 {
                route = r;
                break;
            }
        }
        let rng = &mut self.rng;
        let length = (gaussian(rng, 4.5, 0.35, 3.6, 5.4) * 100.0).round() / 100.0;
        let width = (gaussian(rng, 1.85, 0.08, 1.6, 2.05) * 100.0).round() / 100.0;
        let driver = DriverParams::sample(rng);
        let rolls_stop = rng.random::<f64>() < driver.rolling_stop_probability;
        let change = (rng.random::<f64>() < self.params.change_fraction).then(|| PlannedChange {
            after_s: uniform(rng, 4.0, 15.0),
            driver: driver.changed(rng),
        });
        let noise = LateralNoise::sample(rng);
        VehicleSpec {
            route,
            length,
            width,
            driver,
            rolls_stop,
            change,
            noise,
        }
    }

    /// Puts a vehicle on its route at centre arc length `s` and speed `v`; returns its id.
    pub fn spawn(&mut self, spec: VehicleSpec, s: f64, v: f64, phase: Phase) -> u32 {
        let track_id = self.next_track_id;
        self.next_track_id += 1;
        let profile = speed_profile(&self.net, spec.route, &spec.driver);
        let key = if phase == Phase::Committed {
            self.vehicles
                .iter()
                .filter(|v| v.phase == Phase::Committed)
                .map(|v| v.key)
                .fold(0.0, f64::max)
                + 1.0
        } else {
            0.0
        };
        self.vehicles.push(Vehicle {
            track_id,
            driver: spec.driver,
            spec,
            s,
            v,
            a: 0.0,
            phase,
            key,
            spawn_time: self.time(),
            changed_at: None,
            profile,
            braking_for: Vec::new(),
            samples: Vec::new(),
        });
        track_id
    }

    pub fn vehicle(&self, track_id: u32) -> Option<&Vehicle> {
        self.vehicles.iter().find(|v| v.track_id == track_id)
    }

    /// Advances one step of [`DT`].
    pub fn step(&mut self) {
        let t = self.time();
        self.arrivals(t);
        self.behaviour_changes(t);
        control::update_phases(&self.net, &mut self.vehicles, t);
        let accels: Vec<f64> = (0..self.vehicles.len())
            .map(|i| self.acceleration(i))
            .collect();
        for (veh, a_cmd) in self.vehicles.iter_mut().zip(accels) {
            let a = a_cmd.clamp(veh.a - JERK_DOWN * DT, veh.a + JERK_UP * DT);
            let v_new = veh.v + a * DT;
            if v_new < 0.0 {
                // Stops within the step.
                if a < 0.0 {
                    veh.s += veh.v * veh.v / (-2.0 * a);
                }
                veh.v = 0.0;
            } else {
                veh.s += (veh.v + v_new) / 2.0 * DT;
                veh.v = v_new;
            }
            veh.a = a;
        }
        self.steps += 1;
        if self.steps.is_multiple_of(STEPS_PER_FRAME) {
            self.record((self.steps / STEPS_PER_FRAME) as i64);
        }
        // Vehicles leave when their front reaches the end of the exit lane.
        let mut i = 0;
        while i < self.vehicles.len() {
            let veh = &self.vehicles[i];
            if veh.front() >= self.net.routes[veh.spec.route].length {
                let veh = self.vehicles.remove(i);
                self.finish(veh);
            } else {
                i += 1;
            }
        }
    }

    fn finish(&mut self, veh: Vehicle) {
        self.finished.push(FinishedVehicle {
            track_id: veh.track_id,
            spec: veh.spec,
            spawn_time: veh.spawn_time,
            changed_at: veh.changed_at,
            samples: veh.samples,
        });
    }

    /// Ends the run: every vehicle still in the scene is cut off, as in a real recording.
    pub fn finish_all(mut self) -> (Network, Vec<FinishedVehicle>, usize) {
        let remaining = std::mem::take(&mut self.vehicles);
        for v in remaining {
            self.finish(v);
        }
        let mut done = std::mem::take(&mut self.finished);
        done.sort_by_key(|f| f.track_id);
        done.retain(|f| !f.samples.is_empty());
        (self.net, done, self.max_simultaneous)
    }

    fn record(&mut self, frame: i64) {
        self.max_simultaneous = self.max_simultaneous.max(self.vehicles.len());
        for veh in &mut self.vehicles {
            let route = &self.net.routes[veh.spec.route];
            let d = veh.spec.noise.offset(veh.s);
            let p = route.line.to_cartesian(Frenet { s: veh.s, d });
            let psi = route.heading(veh.s);
            veh.samples.push(Sample {
                frame,
                x: round3(p.x),
                y: round3(p.y),
                vx: round3(veh.v * psi.cos()),
                vy: round3(veh.v * psi.sin()),
                psi: round3(psi),
            });
        }
    }

    fn arrivals(&mut self, t: f64) {
        if self.params.arrival_rate > 0.0 {
            for e in 0..self.next_arrival.len() {
                while self.next_arrival[e] <= t {
                    let spec = self.draw_vehicle(e);
                    self.backlog[e].push_back(spec);
                    self.next_arrival[e] += exponential(&mut self.rng, self.params.arrival_rate);
                }
            }
        }
        for e in 0..self.backlog.len() {
            if self.vehicles.len() >= self.params.vehicles_max {
                return;
            }
            let Some(spec) = self.backlog[e].front() else {
                continue;
            };
            if let Some((s, v)) = self.entry_space(e, spec)
                && let Some(spec) = self.backlog[e].pop_front()
            {
                self.spawn(spec, s, v, Phase::Approaching);
            }
        }
    }

    /// Where (centre arc length) and how fast a new vehicle can enter at `entry`, if there
    /// is room behind the last vehicle there.
    fn entry_space(&self, entry: usize, spec: &VehicleSpec) -> Option<(f64, f64)> {
        let p = &spec.driver;
        let route = &self.net.routes[spec.route];
        let mut v = 0.9 * p.desired_speed;
        let last = self
            .vehicles
            .iter()
            .filter(|veh| self.net.routes[veh.spec.route].entry == entry)
            .min_by(|a, b| a.rear().total_cmp(&b.rear()));
        if let Some(veh) = last {
            let gap = veh.rear() - spec.length;
            if gap < p.min_gap + 1.0 {
                return None;
            }
            let v_eq = ((gap - p.min_gap) / p.time_headway).max(0.0);
            v = v.min(v_eq).min(veh.v + 2.0);
        }
        let room = route.hold_s - spec.length - p.min_gap - 1.0;
        v = v.min((2.0 * 1.2 * room.max(0.0)).sqrt());
        let s = spec.length / 2.0;
        Some((s, v.min(route_profile_start(&self.net, spec)).max(0.0)))
    }

    fn behaviour_changes(&mut self, t: f64) {
        for i in 0..self.vehicles.len() {
            let veh = &self.vehicles[i];
            let Some(change) = veh.spec.change else {
                continue;
            };
            if veh.changed_at.is_none() && t >= veh.spawn_time + change.after_s {
                let profile = speed_profile(&self.net, veh.spec.route, &change.driver);
                let veh = &mut self.vehicles[i];
                veh.driver = change.driver;
                veh.profile = profile;
                veh.changed_at = Some(t);
            }
        }
    }

    /// The acceleration vehicle `i` wants now (before jerk limits).
    fn acceleration(&self, i: usize) -> f64 {
        let me = &self.vehicles[i];
        let p = &me.driver;
        let route = &self.net.routes[me.spec.route];
        let mut a = free_accel(p, me.v).min(curve_accel(me));

        // Car following: vehicles on our lane ahead (shared lanelets, or just diverged).
        for (q, couplings) in self.net.couplings[me.spec.route].iter().enumerate() {
            if couplings.is_empty() {
                continue;
            }
            for other in self.vehicles.iter().filter(|o| o.spec.route == q) {
                if other.track_id == me.track_id {
                    continue;
                }
                for c in couplings {
                    let s_on_mine = other.s - c.offset;
                    if s_on_mine < c.lo || s_on_mine > c.hi || s_on_mine <= me.s {
                        continue;
                    }
                    let gap = s_on_mine - me.s - (me.spec.length + other.spec.length) / 2.0;
                    if gap < LOOKAHEAD {
                        a = a.min(follow_accel(p, me.v, gap, other.v, other.a));
                    }
                }
            }
        }

        // Hold line, and conflict zones held by vehicles ordered before us.
        a = a.min(control::rule_accel(&self.net, &self.vehicles, i));

        let a_lat = me.v * me.v * route.curvature_at(me.s);
        let cap = (MAX_TOTAL_ACCEL * MAX_TOTAL_ACCEL - a_lat * a_lat)
            .max(1.0)
            .sqrt();
        a.clamp(-cap, p.max_accel.min(cap))
    }
}

/// Braking needed to respect the allowed speed over the next 40 m.
fn curve_accel(me: &Vehicle) -> f64 {
    let mut a = f64::INFINITY;
    let k0 = (me.s / GRID).ceil().max(0.0) as usize;
    let k1 = (((me.s + 40.0) / GRID).ceil() as usize).min(me.profile.len().saturating_sub(1));
    for k in k0..=k1 {
        let dist = (k as f64 * GRID - me.s).max(0.5);
        let vk = me.profile[k];
        if vk < me.v {
            a = a.min((vk * vk - me.v * me.v) / (2.0 * dist));
        }
    }
    a
}

/// The allowed speed along `route` for `driver`: desired speed, capped in bends by the
/// driver's accepted lateral acceleration, with braking into each bend spread back at a
/// gentle deceleration.
pub fn speed_profile(net: &Network, route: usize, driver: &DriverParams) -> Vec<f64> {
    let r = &net.routes[route];
    let mut prof: Vec<f64> = r
        .curvature
        .iter()
        .map(|&k| {
            let v_curve = if k > 1e-4 {
                (driver.lateral_accel / k).sqrt()
            } else {
                f64::INFINITY
            };
            driver.desired_speed.min(v_curve)
        })
        .collect();
    let decel = 0.6 * driver.comfortable_decel;
    for k in (0..prof.len().saturating_sub(1)).rev() {
        let next = prof[k + 1];
        prof[k] = prof[k].min((next * next + 2.0 * decel * GRID).sqrt());
    }
    prof
}

fn route_profile_start(net: &Network, spec: &VehicleSpec) -> f64 {
    let prof = speed_profile(net, spec.route, &spec.driver);
    prof.first().copied().unwrap_or(spec.driver.desired_speed)
}

fn exponential(rng: &mut ChaCha8Rng, rate: f64) -> f64 {
    if rate <= 0.0 {
        return f64::INFINITY;
    }
    let u: f64 = rng.random::<f64>();
    -(1.0 - u).max(1e-12).ln() / rate
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_matches_the_dataset_files() {
        assert_eq!(format!("{}", round3(1013.8139999)), "1013.814");
        assert_eq!(format!("{}", round3(-0.0001)), "0");
        assert_eq!(format!("{}", round3(4.3)), "4.3");
    }
}
