//! One vehicle's adaptation state: its filter and the memory of its last τ predictions and
//! observations, keyed by perception frame.

use glam::DVec2;

use super::{MAX_TAU, Mekf, MekfConfig, Update};
use crate::frenet::Frenet;
use crate::map::{Map, PathId};
use crate::net::{Edn, Increments, Scratch};

/// A prediction waiting for its τ observations.
#[derive(Debug, Clone)]
struct Pending {
    frame: i64,
    path: PathId,
    then: Frenet,
    /// First τ positions relative to `then` (Frenet `(s, d)`, interleaved).
    positions: [f32; 2 * MAX_TAU],
    /// Their Jacobian, `2τ × n`.
    jacobian: Vec<f32>,
    /// What re-decoding this prediction with later parameters needs (ADE 1 and 3).
    replay: Replay,
}

/// The decoder's starting point of a prediction: its context, current increment and goal.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    pub context: Vec<f32>,
    pub prev: [f32; 2],
    pub goal_m: f32,
}

/// One correction: the frame of the prediction it corrected (τ frames ago; for the paper's
/// ADE 1 and 3) and what the filter did.
#[derive(Debug, Clone, Copy)]
pub struct Correction {
    pub frame: i64,
    pub update: Update,
}

/// One vehicle's adaptation state: its filter, the predictions of its last τ frames, and the
/// positions observed since. Sized once; [`VehicleAdaptation::reset`] keeps its buffers.
#[derive(Debug, Clone)]
pub struct VehicleAdaptation {
    pub filter: Mekf,
    tau: usize,
    /// Ring of the last τ + 1 predictions (slot = frame mod (τ + 1)); `frame` `i64::MIN` when
    /// empty.
    pending: Vec<Pending>,
    /// Ring of the last τ observed positions (slot = frame mod τ).
    observed: Vec<Option<(i64, DVec2)>>,
    error: [f32; 2 * MAX_TAU],
    /// The corrected prediction's first τ positions (relative Frenet, interleaved).
    positions: [f32; 2 * MAX_TAU],
}

impl VehicleAdaptation {
    pub fn new(base: &[f32], cfg: MekfConfig) -> Self {
        let tau = cfg.tau.clamp(1, MAX_TAU);
        let n = base.len();
        let slot = || Pending {
            frame: i64::MIN,
            path: 0,
            then: Frenet::default(),
            positions: [0.0; 2 * MAX_TAU],
            jacobian: vec![0.0; 2 * tau * n],
            replay: Replay::default(),
        };
        Self {
            filter: Mekf::new(base, cfg),
            tau,
            pending: (0..=tau).map(|_| slot()).collect(),
            observed: vec![None; tau],
            error: [0.0; 2 * MAX_TAU],
            positions: [0.0; 2 * MAX_TAU],
        }
        .emptied()
    }

    fn emptied(mut self) -> Self {
        self.clear_memory();
        self
    }

    fn clear_memory(&mut self) {
        for p in &mut self.pending {
            p.frame = i64::MIN;
        }
        self.observed.fill(None);
    }

    pub fn tau(&self) -> usize {
        self.tau
    }

    /// Whether corrections re-predict the past ([`MekfConfig::relinearize`]); otherwise
    /// [`VehicleAdaptation::record`] needs each prediction's Jacobian.
    pub fn relinearizes(&self) -> bool {
        self.filter.config().relinearize
    }

    /// Decoding steps that use the adapted layer ([`MekfConfig::horizon`]).
    pub fn horizon(&self) -> usize {
        self.filter.config().horizon
    }

    /// Back to the trained layer, forgetting every prediction and observation.
    pub fn reset(&mut self) {
        self.filter.reset();
        self.clear_memory();
    }

    /// The parameters to predict with now.
    pub fn theta(&self) -> &[f32] {
        &self.filter.theta
    }

    /// Whether the parameters have moved from the trained ones since the last reset.
    pub fn adapted(&self) -> bool {
        self.filter.updates > 0
    }

    /// The spread (m) the filter expects of this vehicle's corrected positions around its
    /// prediction: the square root of the mean diagonal of its innovation covariance
    /// H P Hᵀ + R at the last correction. It shrinks as the filter learns the vehicle (P
    /// falls along the directions its errors excite) and depends on the decoder's state
    /// through H. What the served `sigma` scales with
    /// ([`crate::calibration::Calibration::sigma_into`]); `None` before the first
    /// correction since the last reset (the prediction is then the trained layer's).
    pub fn spread_m(&self) -> Option<f32> {
        self.adapted()
            .then(|| self.filter.innovation_variance.max(0.0).sqrt() as f32)
    }

    /// The position observed at `frame`: when the prediction made τ frames ago and every
    /// frame since are known, corrects the filter with their error (in that prediction's
    /// Frenet frame on `map`). A frame that repeats or goes back forgets the memory. With
    /// [`MekfConfig::relinearize`] the τ steps are re-predicted by `edn` with the current
    /// parameters (using `s`, whose context it overwrites).
    pub fn observe(
        &mut self,
        map: &Map,
        edn: &Edn,
        s: &mut Scratch,
        frame: i64,
        pos: DVec2,
    ) -> Option<Correction> {
        let tau = self.tau as i64;
        let newest = self.observed.iter().flatten().map(|o| o.0).max();
        if newest.is_some_and(|f| f >= frame) {
            self.clear_memory();
        }
        self.observed[frame.rem_euclid(tau) as usize] = Some((frame, pos));
        let from = frame - tau;
        let slot = from.rem_euclid(tau + 1) as usize;
        let pending = &self.pending[slot];
        if pending.frame != from {
            return None;
        }
        for k in 1..=tau {
            let (f, _) = self.observed[(from + k).rem_euclid(tau) as usize]?;
            if f != from + k {
                return None;
            }
        }
        let (path, then) = (pending.path, pending.then);
        let relinearize = self.filter.config().relinearize;
        if relinearize {
            let r = &pending.replay;
            s.set_context(&r.context);
            let mut inc: Increments = [0.0; 2 * hatn_types::T_F];
            let (prev, goal) = (r.prev, r.goal_m);
            edn.first_steps_from_context(prev, goal, &self.filter.theta, self.tau, s, &mut inc);
            running_positions(&inc, self.tau, &mut self.positions);
        } else {
            self.positions = pending.positions;
        }
        let line = &map.path(path).line;
        let reach = 2.0 + 8.0 * tau as f64;
        for k in 1..=tau {
            let (_, p) = self.observed[(from + k).rem_euclid(tau) as usize]?;
            let at = line.project_near(p, then.s - 2.0, then.s + reach);
            let i = 2 * (k - 1) as usize;
            self.error[i] = (at.s - (then.s + f64::from(self.positions[i]))) as f32;
            self.error[i + 1] = (at.d - (then.d + f64::from(self.positions[i + 1]))) as f32;
        }
        let m = 2 * self.tau;
        let h = if relinearize {
            &s.jacobian[..]
        } else {
            &self.pending[slot].jacobian[..]
        };
        s.work.mekf_updates += 1;
        s.work.mekf_outputs += m as u64;
        let t_filter = std::time::Instant::now();
        let update = self.filter.update(h, &self.error[..m]);
        s.work.filter_ns += crate::net::ns_since(t_filter);
        if update == Update::Reset {
            self.clear_memory();
        }
        Some(Correction {
            frame: from,
            update,
        })
    }

    /// Remembers the prediction made at `frame` from `then` on `path`: its increments, the
    /// Jacobian of its first τ positions ([`crate::net::Scratch::jacobian`]; needed unless the
    /// filter relinearises) and where its decoder started.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        frame: i64,
        path: PathId,
        then: Frenet,
        increments: &Increments,
        jacobian: Option<&[f32]>,
        context: &[f32],
        prev: [f32; 2],
        goal_m: f32,
    ) {
        let slot = frame.rem_euclid(self.tau as i64 + 1) as usize;
        let p = &mut self.pending[slot];
        if jacobian.is_some_and(|j| j.len() != p.jacobian.len()) {
            p.frame = i64::MIN;
            return;
        }
        p.frame = frame;
        p.path = path;
        p.then = then;
        running_positions(increments, self.tau, &mut p.positions);
        if let Some(j) = jacobian {
            p.jacobian.copy_from_slice(j);
        }
        p.replay.context.clear();
        p.replay.context.extend_from_slice(context);
        p.replay.prev = prev;
        p.replay.goal_m = goal_m;
    }

    /// Where the prediction made at `frame` started, while it is remembered.
    pub fn replay_of(&self, frame: i64) -> Option<(PathId, Frenet, &Replay)> {
        let slot = frame.rem_euclid(self.tau as i64 + 1) as usize;
        let p = &self.pending[slot];
        (p.frame == frame).then_some((p.path, p.then, &p.replay))
    }
}

/// The first `tau` positions (relative Frenet `(s, d)`, interleaved) of a prediction: the
/// running sums of its increments.
fn running_positions(increments: &Increments, tau: usize, out: &mut [f32; 2 * MAX_TAU]) {
    let (mut s, mut d) = (0.0f32, 0.0f32);
    for k in 0..tau {
        s += increments[2 * k];
        d += increments[2 * k + 1];
        out[2 * k] = s;
        out[2 * k + 1] = d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adapt::test_support::layer_jacobian;
    use hatn_types::T_F;

    /// A straight road and a filter (τ = 2, over a 4-wide output layer, linearised at the
    /// prediction) whose vehicle is predicted 1 m per frame along it.
    struct Road {
        map: Map,
        edn: Edn,
        scratch: Scratch,
        increments: Increments,
        jacobian: Vec<f32>,
    }

    impl Road {
        fn config() -> MekfConfig {
            MekfConfig {
                tau: 2,
                horizon: 3,
                relinearize: false,
                ..MekfConfig::default()
            }
        }

        fn new() -> Self {
            use crate::data::test_map::{osm, v};
            let map = Map::from_osm_str("straight", &osm(&[vec![v(0.0, 0.0), v(300.0, 0.0)]]))
                .expect("a straight road");
            // Unused by this filter (it does not relinearise), but `observe` takes them.
            let (edn, _) = crate::net::random_edn(4, 4, 1);
            let mut increments = [0.0f32; 2 * T_F];
            for k in 0..T_F {
                increments[2 * k] = 1.0;
            }
            let jacobian = layer_jacobian(&[0.5; 4]);
            let jacobian = jacobian.iter().chain(&jacobian).copied().collect();
            Self {
                map,
                edn,
                scratch: Scratch::default(),
                increments,
                jacobian,
            }
        }

        fn vehicle(&self) -> VehicleAdaptation {
            VehicleAdaptation::new(&[0.1; 2 * 4 + 2], Self::config())
        }

        /// The vehicle seen at `pos` at `frame`, then predicted from there: the frame of the
        /// prediction that observation corrected, if any.
        fn step(&mut self, a: &mut VehicleAdaptation, frame: i64, pos: DVec2) -> Option<i64> {
            let c = a.observe(&self.map, &self.edn, &mut self.scratch, frame, pos);
            let now = self.map.path(0).line.project(pos);
            a.record(
                frame,
                0,
                now,
                &self.increments,
                Some(&self.jacobian),
                &[0.0; 4],
                [1.0, 0.0],
                30.0,
            );
            c.map(|c| c.frame)
        }
    }

    /// Perception that pauses, repeats and jumps: a correction needs the prediction made τ
    /// frames before and every frame since; a gap only skips corrections, a repeated or earlier
    /// frame forgets the memory rather than mixing steps.
    #[test]
    fn corrections_follow_the_perception_clock() {
        let mut road = Road::new();
        let mut a = road.vehicle();
        // The vehicle drives 1.02 m per frame.
        let mut step = |a: &mut VehicleAdaptation, frame: i64| {
            road.step(a, frame, glam::dvec2(10.0 + 1.02 * frame as f64, 0.0))
        };
        assert_eq!(step(&mut a, 0), None);
        assert_eq!(step(&mut a, 1), None);
        assert_eq!(step(&mut a, 2), Some(0));
        assert_eq!(step(&mut a, 3), Some(1));
        assert!(a.adapted() && a.theta() != [0.1; 10]);
        // Frame 4 is lost: frames 5 and 6 each miss one of their two observations.
        assert_eq!(step(&mut a, 5), None);
        assert_eq!(step(&mut a, 6), None);
        assert_eq!(step(&mut a, 7), Some(5));
        // A repeated frame, then one from the past: the memory is forgotten each time.
        assert_eq!(step(&mut a, 7), None);
        assert_eq!(step(&mut a, 8), None);
        assert_eq!(step(&mut a, 4), None);
        assert_eq!(step(&mut a, 5), None);
        assert_eq!(step(&mut a, 6), Some(4));
        let updates = a.filter.updates;
        assert_eq!(updates, 4);
        a.reset();
        assert!(!a.adapted() && a.theta() == [0.1; 10]);
        assert_eq!(step(&mut a, 100), None);
    }

    /// The served spread is the filter's: none before a vehicle's first correction, wide
    /// while the filter has seen little of it, narrowing as P learns it but never below the
    /// measurement noise R, none again after a reset.
    #[test]
    fn the_spread_narrows_as_the_filter_learns_the_vehicle() {
        let mut road = Road::new();
        let mut a = road.vehicle();
        let mut spreads = Vec::new();
        for frame in 0..40i64 {
            road.step(&mut a, frame, glam::dvec2(10.0 + 1.02 * frame as f64, 0.0));
            spreads.push(a.spread_m());
        }
        assert_eq!(spreads[..2], [None, None]);
        let spreads: Vec<f32> = spreads[2..].iter().map(|s| s.expect("corrected")).collect();
        let (first, last) = (spreads[0], spreads[spreads.len() - 1]);
        assert!(
            spreads.windows(2).all(|w| w[1] <= w[0] * 1.0001),
            "the spread widened on a vehicle driving steadily: {spreads:?}"
        );
        assert!(first > 3.0 * last, "spread {first} m, then {last} m");
        assert!(
            last >= Road::config().sigma_r.sqrt() * 0.999,
            "below R: {last} m"
        );
        a.reset();
        assert_eq!(a.spread_m(), None);
    }
}
