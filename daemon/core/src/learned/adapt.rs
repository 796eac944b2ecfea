//! Online adaptation of one vehicle's EDN output layer by the modified extended Kalman filter
//! MEKF_λ (the paper's Appendix C, Algorithm 1, as the reference MEKF_MAME implements it).
//!
//! At each perception step, the first τ positions of the prediction made τ steps ago are
//! compared with the τ positions observed since (in that prediction's Frenet frame) and the
//! error corrects the parameters θ of the output layer:
//!
//! - θ: the output layer (`[dense, 2]` weight and bias, [`super::net::OutputLayer`]), starting
//!   at the trained values; P₀ = p0 · I, R = σ_r · I (2τ × 2τ), Q = σ_q · I.
//! - The predicted positions and H (2τ × n), their exact Jacobian with respect to θ: by
//!   default re-predicted from that prediction's decoder start with the current θ
//!   ([`MekfConfig::relinearize`], [`super::net::Edn::first_steps_from_context`]); MEKF_MAME
//!   uses the prediction as made, with the θ of then
//!   ([`super::net::Edn::decode_with_jacobian`]).
//! - K = P Hᵀ (H P Hᵀ + R)⁻¹; θ += K e; P = λ⁻¹ (P − K H P + Q) (the paper prints the last
//!   with a typo; this is the reference's form).
//! - Guards: P is kept symmetric; a non-finite value, an error beyond [`MAX_ERROR_M`], a
//!   parameter drift beyond [`MAX_DRIFT`] or an innovation covariance that is not positive
//!   definite resets the filter to the trained layer.
//!
//! [`VehicleAdaptation`] is one vehicle's filter with the memory of its last τ predictions and
//! observations: the one state `hatn eval --adapt` and hatnd keep per vehicle.

use glam::DVec2;
use hatn_types::T_F;
use serde::{Deserialize, Serialize};

use super::net::{Edn, Increments, Scratch};
use crate::frenet::Frenet;
use crate::map::{Map, PathId};

/// An error this large (m, any coordinate of any adapted step) is a track or map problem, not
/// a driving style.
pub const MAX_ERROR_M: f32 = 2.0;
/// Largest |θ − θ₀| of any parameter before the state is judged diverged.
pub const MAX_DRIFT: f32 = 10.0;
/// Longest adaptation window τ (steps).
pub const MAX_TAU: usize = 10;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MekfConfig {
    /// Initial parameter covariance P₀ = p0 · I.
    pub p0: f32,
    /// Forgetting factor λ (1: remember everything).
    pub lambda: f32,
    /// Measurement noise R = σ_r · I (m²).
    pub sigma_r: f32,
    /// Process noise Q = σ_q · I.
    pub sigma_q: f32,
    /// Steps τ of each correction (1 to [`MAX_TAU`]).
    pub tau: usize,
    /// Decoding steps that use the adapted layer (τ to T_F); the trained layer decodes the
    /// rest. The layer is corrected on τ-step errors, and a correction of the decoder's
    /// residual acts like an acceleration, so its error grows with the square of the horizon:
    /// this keeps it to the near future it was fitted for.
    pub horizon: usize,
    /// Linearise each correction at the current parameters: re-predict the τ observed steps
    /// from the stored decoder start with θ now (error and Jacobian both), instead of using the
    /// prediction made τ steps ago with the θ of then (MEKF_MAME's way). With τ > 1 every
    /// observation enters τ corrections; measured against the stale prediction, the later ones
    /// re-apply what the earlier already corrected, and the filter overshoots.
    pub relinearize: bool,
}

impl Default for MekfConfig {
    /// MEKF_MAME's p0, λ and σ_q; τ, σ_r and the horizon swept on MA 010–011 with the model
    /// trained on MA 000–011 (`hatn eval --adapt`, ADE at 0.3 s and 3 s against the trained
    /// layer on the same samples):
    /// - σ_r (m²): MEKF_MAME's 1 barely moves θ on millimetre errors; 1e-2 … 1e-5 cut the
    ///   0.3 s error more and more, 1e-6 overshoots (resets).
    /// - τ: 2 beats 1 (−21 % against −7 % at 0.3 s) and 3 (−15 %); ADE 1 (the re-predicted
    ///   past) keeps falling with τ, the paper's trade-off.
    /// - relinearize: linearised at the prediction's parameters (MEKF_MAME), τ ≥ 3 diverges
    ///   (+216 % at τ = 3, σ_r 1e-5); at the current ones no setting swept diverged.
    /// - horizon: over all 30 steps the adapted residual acts as an acceleration and ADE at 3 s
    ///   rises 2–7 %; adapting the first 3 steps keeps the 0.3 s gain and leaves 3 s unchanged.
    fn default() -> Self {
        Self {
            p0: 1e-2,
            lambda: 1.0 - 1e-6,
            sigma_r: 1e-5,
            sigma_q: 0.0,
            tau: 2,
            horizon: 3,
            relinearize: true,
        }
    }
}

impl MekfConfig {
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.p0.is_finite() && self.p0 > 0.0,
            "mekf p0 must be positive, got {}",
            self.p0
        );
        anyhow::ensure!(
            self.lambda > 0.0 && self.lambda <= 1.0,
            "mekf lambda must be in (0, 1], got {}",
            self.lambda
        );
        anyhow::ensure!(
            self.sigma_r.is_finite() && self.sigma_r > 0.0,
            "mekf sigma_r must be positive, got {}",
            self.sigma_r
        );
        anyhow::ensure!(
            self.sigma_q.is_finite() && self.sigma_q >= 0.0,
            "mekf sigma_q must not be negative, got {}",
            self.sigma_q
        );
        anyhow::ensure!(
            (1..=MAX_TAU).contains(&self.tau),
            "mekf tau must be 1 to {MAX_TAU}, got {}",
            self.tau
        );
        anyhow::ensure!(
            (self.tau..=T_F).contains(&self.horizon),
            "mekf horizon must be tau ({}) to {T_F}, got {}",
            self.tau,
            self.horizon
        );
        Ok(())
    }
}

/// One vehicle's filter.
#[derive(Debug, Clone)]
pub struct Mekf {
    cfg: MekfConfig,
    base: Vec<f32>,
    pub theta: Vec<f32>,
    /// n × n, row-major. The filter's own arithmetic is in f64: with τ > 2 the rows of H are
    /// nearly parallel (successive positions), H P Hᵀ spans four or five decades above R, and
    /// f32 loses P's positive definiteness within a few hundred corrections.
    p: Vec<f64>,
    /// P Hᵀ, n × m.
    pht: Vec<f64>,
    /// H P Hᵀ + R, then its Cholesky factor, m × m.
    s: Vec<f64>,
    /// K, n × m.
    k: Vec<f64>,
    /// Corrections since the last reset...
    pub updates: u64,
    /// ...and since the filter was made.
    pub corrections: u64,
    pub resets: u64,
}

/// What [`Mekf::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    Adapted,
    /// The state was reset to the trained layer.
    Reset,
}

impl Mekf {
    /// A filter starting at the trained output layer `base`; sized once for τ = `cfg.tau`.
    pub fn new(base: &[f32], cfg: MekfConfig) -> Self {
        let n = base.len();
        let m = 2 * cfg.tau.clamp(1, MAX_TAU);
        let mut f = Self {
            cfg,
            base: base.to_vec(),
            theta: base.to_vec(),
            p: vec![0.0; n * n],
            pht: vec![0.0; n * m],
            s: vec![0.0; m * m],
            k: vec![0.0; n * m],
            updates: 0,
            corrections: 0,
            resets: 0,
        };
        f.reset();
        f.resets = 0;
        f
    }

    pub fn config(&self) -> &MekfConfig {
        &self.cfg
    }

    /// Back to the trained layer with P = P₀.
    pub fn reset(&mut self) {
        let n = self.theta.len();
        self.theta.copy_from_slice(&self.base);
        self.p.fill(0.0);
        for i in 0..n {
            self.p[i * n + i] = f64::from(self.cfg.p0);
        }
        self.updates = 0;
        self.resets += 1;
    }

    /// `diag(H P Hᵀ)` for a Jacobian `h` (`m × n`) into `out` (m): the parameter part of the
    /// predicted positions' variance.
    pub fn output_variance(&self, h: &[f32], out: &mut [f32]) {
        let n = self.theta.len();
        for (r, o) in out.iter_mut().enumerate() {
            let hr = &h[r * n..(r + 1) * n];
            let mut acc = 0.0f64;
            for (i, &hi) in hr.iter().enumerate() {
                if hi == 0.0 {
                    continue;
                }
                let row = &self.p[i * n..(i + 1) * n];
                let ph: f64 = row.iter().zip(hr).map(|(p, h)| p * f64::from(*h)).sum();
                acc += f64::from(hi) * ph;
            }
            *o = acc.max(0.0) as f32;
        }
    }

    /// One correction from the error `e` (observed − predicted, m, `m` values) of a prediction
    /// whose Jacobian was `h` (`m × n`, row-major).
    pub fn update(&mut self, h: &[f32], e: &[f32]) -> Update {
        let n = self.theta.len();
        let m = e.len();
        if m == 0
            || m * m > self.s.len()
            || h.len() != m * n
            || !e.iter().all(|v| v.is_finite() && v.abs() <= MAX_ERROR_M)
            || !h.iter().all(|v| v.is_finite())
        {
            self.reset();
            return Update::Reset;
        }
        // P Hᵀ (n × m).
        for r in 0..n {
            let row = &self.p[r * n..(r + 1) * n];
            for c in 0..m {
                let hc = &h[c * n..(c + 1) * n];
                self.pht[r * m + c] = row.iter().zip(hc).map(|(p, h)| p * f64::from(*h)).sum();
            }
        }
        // S = H P Hᵀ + R (m × m), then its Cholesky factor L (lower, in place).
        let s = &mut self.s[..m * m];
        for a in 0..m {
            let ha = &h[a * n..(a + 1) * n];
            for b in 0..=a {
                let v: f64 = (0..n).map(|j| f64::from(ha[j]) * self.pht[j * m + b]).sum();
                let v = v + if a == b {
                    f64::from(self.cfg.sigma_r)
                } else {
                    0.0
                };
                s[a * m + b] = v;
                s[b * m + a] = v;
            }
        }
        if !cholesky_in_place(s, m) {
            self.reset();
            return Update::Reset;
        }
        // K = P Hᵀ S⁻¹: each row of K solves S kᵀ = (P Hᵀ)ᵀ's column.
        for r in 0..n {
            let k = &mut self.k[r * m..(r + 1) * m];
            k.copy_from_slice(&self.pht[r * m..(r + 1) * m]);
            cholesky_solve(s, m, k);
        }
        // θ += K e; P = λ⁻¹ (P − K (P Hᵀ)ᵀ + Q).
        let inv_lambda = 1.0 / f64::from(self.cfg.lambda);
        let sigma_q = f64::from(self.cfg.sigma_q);
        let mut diverged = false;
        for r in 0..n {
            let k = &self.k[r * m..(r + 1) * m];
            let step: f64 = k.iter().zip(e).map(|(k, e)| k * f64::from(*e)).sum();
            self.theta[r] += step as f32;
            diverged |=
                !self.theta[r].is_finite() || (self.theta[r] - self.base[r]).abs() > MAX_DRIFT;
            let row = &mut self.p[r * n..(r + 1) * n];
            for (j, v) in row.iter_mut().enumerate() {
                let pj = &self.pht[j * m..(j + 1) * m];
                let khp: f64 = k.iter().zip(pj).map(|(k, p)| k * p).sum();
                *v = (*v - khp + if r == j { sigma_q } else { 0.0 }) * inv_lambda;
            }
        }
        // Keep P symmetric (rounding breaks it slowly) and positive on its diagonal.
        for r in 0..n {
            for j in r + 1..n {
                let v = 0.5 * (self.p[r * n + j] + self.p[j * n + r]);
                self.p[r * n + j] = v;
                self.p[j * n + r] = v;
            }
            diverged |= !(self.p[r * n + r].is_finite() && self.p[r * n + r] > 0.0);
        }
        if diverged {
            self.reset();
            return Update::Reset;
        }
        self.updates += 1;
        self.corrections += 1;
        Update::Adapted
    }
}

/// Cholesky factor (lower) of the symmetric `m × m` matrix `a`, in place; `false` when it is not
/// positive definite.
fn cholesky_in_place(a: &mut [f64], m: usize) -> bool {
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= a[j * m + k] * a[j * m + k];
        }
        if !(d.is_finite() && d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * m + j] = d;
        for i in j + 1..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= a[i * m + k] * a[j * m + k];
            }
            a[i * m + j] = v / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place with the factor of [`cholesky_in_place`].
fn cholesky_solve(l: &[f64], m: usize, b: &mut [f64]) {
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i * m + k] * b[k];
        }
        b[i] = v / l[i * m + i];
    }
    for i in (0..m).rev() {
        let mut v = b[i];
        for k in i + 1..m {
            v -= l[k * m + i] * b[k];
        }
        b[i] = v / l[i * m + i];
    }
}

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
        self.filter.cfg.relinearize
    }

    /// Decoding steps that use the adapted layer ([`MekfConfig::horizon`]).
    pub fn horizon(&self) -> usize {
        self.filter.cfg.horizon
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
        let relinearize = self.filter.cfg.relinearize;
        if relinearize {
            let r = &pending.replay;
            s.set_context(&r.context);
            let mut inc: Increments = [0.0; 2 * hatn_types::T_F];
            let (prev, goal) = (r.prev, r.goal_m);
            edn.first_steps_from_context(prev, goal, &self.filter.theta, self.tau, s, &mut inc);
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for k in 0..self.tau {
                a += inc[2 * k];
                b += inc[2 * k + 1];
                self.positions[2 * k] = a;
                self.positions[2 * k + 1] = b;
            }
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
        let update = self.filter.update(h, &self.error[..m]);
        if update == Update::Reset {
            self.clear_memory();
        }
        Some(Correction {
            frame: from,
            update,
        })
    }

    /// Remembers the prediction made at `frame` from `then` on `path`: its increments, the
    /// Jacobian of its first τ positions ([`super::net::Scratch::jacobian`]; needed unless the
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
        let (mut s, mut d) = (0.0f32, 0.0f32);
        for k in 0..self.tau {
            s += increments[2 * k];
            d += increments[2 * k + 1];
            p.positions[2 * k] = s;
            p.positions[2 * k + 1] = d;
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::net::OUTPUT_SCALE;

    /// The Jacobian (2 × n) of `y = s (Wᵀ a + b)` with respect to `(W, b)`.
    fn layer_jacobian(a: &[f32]) -> Vec<f32> {
        let dense = a.len();
        let n = 2 * dense + 2;
        let mut h = vec![0.0; 2 * n];
        for c in 0..2 {
            for i in 0..dense {
                h[c * n + 2 * i + c] = OUTPUT_SCALE * a[i];
            }
            h[c * n + 2 * dense + c] = OUTPUT_SCALE;
        }
        h
    }

    /// A linear "first step" y = s (Wᵀ a + b) with a known true layer: the filter started from
    /// a perturbed layer must move toward the truth as errors come in.
    #[test]
    fn recovers_a_perturbed_output_layer() {
        let dense = 8;
        let n = 2 * dense + 2;
        let truth: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.7).sin()).collect();
        let mut start = truth.clone();
        start[2 * dense] += 0.5; // bias of s
        start[2 * dense + 1] -= 0.3; // bias of d
        let cfg = MekfConfig {
            p0: 1.0,
            lambda: 0.99,
            sigma_r: 1e-3,
            sigma_q: 0.0,
            tau: 1,
            horizon: T_F,
            relinearize: false,
        };
        let mut f = Mekf::new(&start, cfg);
        let y = |theta: &[f32], a: &[f32]| -> [f32; 2] {
            let mut out = [theta[2 * dense], theta[2 * dense + 1]];
            for i in 0..dense {
                out[0] += a[i] * theta[2 * i];
                out[1] += a[i] * theta[2 * i + 1];
            }
            [out[0] * OUTPUT_SCALE, out[1] * OUTPUT_SCALE]
        };
        let err = |f: &Mekf, a: &[f32]| {
            let (p, q) = (y(&f.theta, a), y(&truth, a));
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        };
        let probe: Vec<f32> = (0..dense).map(|i| (i as f32 * 1.3).cos() * 0.5).collect();
        let before = err(&f, &probe);
        for t in 0..20 {
            let a: Vec<f32> = (0..dense)
                .map(|i| ((t * dense + i) as f32 * 0.37).sin())
                .collect();
            let (p, q) = (y(&f.theta, &a), y(&truth, &a));
            assert_eq!(
                f.update(&layer_jacobian(&a), &[q[0] - p[0], q[1] - p[1]]),
                Update::Adapted
            );
        }
        let after = err(&f, &probe);
        assert!(after < before / 10.0, "error {before} -> {after}");
    }

    /// The filter on a real (random) decoder with τ = 3: started from a perturbed output
    /// layer and corrected by the errors of the first three positions against a decoder with
    /// the true layer, its short-term error falls tenfold within a few dozen corrections.
    #[test]
    fn recovers_a_perturbed_decoder_output_layer_over_three_steps() {
        use crate::learned::features::EDN_IN;
        use crate::learned::net::{Scratch, random_edn};
        use hatn_types::{T_F, T_H};
        let (edn, history) = random_edn(8, 6, 5);
        let truth = edn.output_parameters();
        let n = truth.len();
        let mut start = truth.clone();
        start[n - 2] += 0.3;
        start[n - 1] -= 0.2;
        start[0] += 0.2;
        let cfg = MekfConfig {
            p0: 1.0,
            lambda: 0.99,
            sigma_r: 1e-4,
            sigma_q: 0.0,
            tau: 3,
            horizon: T_F,
            relinearize: false,
        };
        let mut f = Mekf::new(&start, cfg);
        let mut s = Scratch::default();
        let (mut inc, mut target) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
        let first_positions =
            |theta: &[f32], hist: &[f32], s: &mut Scratch, out: &mut [f32; 2 * T_F]| {
                edn.encode(hist, s);
                edn.decode_with_jacobian(hist, 10.0, Some(theta), T_F, 3, s, out);
                let (mut a, mut b) = (0.0, 0.0);
                let mut pos = [0.0f32; 6];
                for k in 0..3 {
                    a += out[2 * k];
                    b += out[2 * k + 1];
                    pos[2 * k] = a;
                    pos[2 * k + 1] = b;
                }
                pos
            };
        let error = |p: &[f32; 6], q: &[f32; 6]| -> f32 {
            p.iter()
                .zip(q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max)
        };
        let before = error(
            &first_positions(&start, &history, &mut s, &mut inc),
            &first_positions(&truth, &history, &mut s, &mut target),
        );
        for t in 0..40 {
            // A vehicle whose speed and offset drift a little from step to step.
            let hist: Vec<f32> = history
                .iter()
                .enumerate()
                .map(|(i, v)| match i % EDN_IN {
                    0 => v * (1.0 + 0.1 * (t as f32 * 0.9 + (i / EDN_IN) as f32).sin()),
                    _ => v + 0.05 * (t as f32 * 0.3).cos(),
                })
                .collect();
            assert_eq!(hist.len(), T_H * EDN_IN);
            let want = first_positions(&truth, &hist, &mut s, &mut target);
            let got = first_positions(&f.theta.clone(), &hist, &mut s, &mut inc);
            let e: Vec<f32> = want.iter().zip(&got).map(|(a, b)| a - b).collect();
            assert_eq!(
                f.update(&s.jacobian.clone(), &e),
                Update::Adapted,
                "step {t}"
            );
        }
        let theta = f.theta.clone();
        let after = error(
            &first_positions(&theta, &history, &mut s, &mut inc),
            &first_positions(&truth, &history, &mut s, &mut target),
        );
        assert!(after < before / 10.0, "error {before} -> {after}");
    }

    /// Perception that pauses, repeats and jumps: a correction needs the prediction made τ
    /// frames before and every frame since; a gap only skips corrections, a repeated or earlier
    /// frame forgets the memory rather than mixing steps.
    #[test]
    fn corrections_follow_the_perception_clock() {
        use crate::data::test_map::{osm, v};
        use crate::map::Map;
        let map = Map::from_osm_str("straight", &osm(&[vec![v(0.0, 0.0), v(300.0, 0.0)]]))
            .expect("a straight road");
        let line = &map.path(0).line;
        let dense = 4;
        let n = 2 * dense + 2;
        let cfg = MekfConfig {
            tau: 2,
            horizon: 3,
            ..MekfConfig::default()
        };
        let mut a = VehicleAdaptation::new(&vec![0.1; n], cfg);
        // Unused by this filter (it does not relinearise), but `observe` takes them.
        let (edn, _) = crate::learned::net::random_edn(4, dense, 1);
        let mut scratch = crate::learned::net::Scratch::default();
        // Predicts 1 m per frame along the road; the vehicle drives 1.02 m per frame.
        let mut inc = [0.0f32; 2 * T_F];
        for k in 0..T_F {
            inc[2 * k] = 1.0;
        }
        let jacobian = layer_jacobian(&[0.5; 4]);
        let jacobian: Vec<f32> = jacobian.iter().chain(&jacobian).copied().collect();
        let pos = |frame: i64| v(10.0 + 1.02 * frame as f64, 0.0);
        let mut step = |a: &mut VehicleAdaptation, frame: i64| {
            let c = a.observe(&map, &edn, &mut scratch, frame, pos(frame));
            let now = line.project(pos(frame));
            a.record(
                frame,
                0,
                now,
                &inc,
                Some(&jacobian),
                &[0.0; 4],
                [1.0, 0.0],
                30.0,
            );
            c.map(|c| c.frame)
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

    #[test]
    fn absurd_errors_reset_instead_of_diverging() {
        let base = vec![0.1f32; 2 * 4 + 2];
        let mut f = Mekf::new(&base, MekfConfig::default());
        let h = layer_jacobian(&[0.5f32; 4]);
        assert_eq!(f.update(&h, &[0.01, -0.01]), Update::Adapted);
        assert_ne!(f.theta, base);
        for e in [[50.0, 0.0], [f32::NAN, 0.0], [0.0, f32::INFINITY]] {
            assert_eq!(f.update(&h, &e), Update::Reset);
            assert_eq!(f.theta, base);
        }
        assert_eq!(
            f.update(&layer_jacobian(&[f32::NAN; 4]), &[0.0, 0.0]),
            Update::Reset
        );
        // Many large-but-plausible errors: never a non-finite parameter.
        let mut g = Mekf::new(
            &base,
            MekfConfig {
                p0: 100.0,
                lambda: 0.5,
                ..MekfConfig::default()
            },
        );
        for t in 0..500 {
            let s = if t % 2 == 0 { 1.9 } else { -1.9 };
            g.update(&h, &[s, -s]);
            assert!(g.theta.iter().all(|v| v.is_finite()));
        }
    }
}
