//! The linear fallback's weight learned online from the scene itself (`edn.linear_online`).
//!
//! The EDN learned one scene's traffic; the linear map of a car's own past (`edn.linear`) holds
//! as well elsewhere. How much of each to serve depends on the scene, and the scene tells: every
//! second, mode 0 of each predicted vehicle is kept twice, as the EDN alone would serve it (`a`)
//! and as the fallback alone would (`b`); once its 3 s have been observed (`y`), the weight that
//! would have served it best is known. The served weight is the blend that would have missed
//! least, in distance, over what has been observed so far, starting from (and shrunk toward) the
//! configured `edn.linear_blend`, `w₀`:
//!
//! `w = clamp((Σ c ⟨y − a, b − a⟩ + K w₀) / (Σ c |b − a|² + K), 0, 1)`
//!
//! summed over every step of every kept prediction, each step weighed by `c = 1 / |r|`, `r` the
//! distance the prediction as served missed by (at least [`RESIDUAL_FLOOR_M`]): one reweighted
//! least-squares step toward the least total distance (what ADE scores), so that a few
//! predictions that missed by metres do not decide the weight as they would a least-squares
//! fit. Older evidence is forgotten with a half-life; `K` (m) is the prior's weight. hatnd and `hatn eval` keep predictions at the same instants
//! (the first tick of each second of the perception clock; for recordings, frames that are
//! multiples of 10) and fold each prediction's evidence after the tick that completes its 3 s,
//! so both serve the same weights.

use glam::DVec2;
use hatn_types::T_F;

use super::config::EdnConfig;
use crate::Trajectory;

/// Predictions are kept for evidence once per this period of the perception clock.
pub const EVIDENCE_PERIOD_NS: u64 = 1_000_000_000;
/// A step's distance weight `1 / |r|` stops growing below this miss (m).
pub const RESIDUAL_FLOOR_M: f64 = 0.1;
/// The same period in 10 Hz recording frames.
pub const EVIDENCE_PERIOD_FRAMES: i64 = 10;

/// Whether a tick at `now` is the first of its evidence period after the tick at `previous`.
pub fn is_evidence_tick(previous: Option<u64>, now: u64) -> bool {
    previous.is_none_or(|p| p / EVIDENCE_PERIOD_NS != now / EVIDENCE_PERIOD_NS)
}

/// Whether a recording frame is one hatnd keeps for evidence (recordings are replayed with the
/// stamp of frame `f` at `f` × 100 ms plus whole seconds).
pub fn is_evidence_frame(frame: i64) -> bool {
    frame.rem_euclid(EVIDENCE_PERIOD_FRAMES) == 0
}

/// How the served weight follows the scene (the `edn.linear_*` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnlineWeightConfig {
    /// The weight before any evidence, and what evidence is shrunk toward.
    pub prior: f64,
    /// The prior's weight, in the units of `Σ c |b − a|²` (m).
    pub prior_m: f64,
    /// Evidence folded this many folds ago counts half (folds come once a second).
    pub half_life_folds: f64,
}

impl OnlineWeightConfig {
    /// The online weight of a model's config; `None` unless it has a fallback served online.
    pub fn of(edn: &EdnConfig) -> Option<Self> {
        (edn.linear && edn.linear_online).then_some(Self {
            prior: edn.linear_blend,
            prior_m: edn.linear_prior_m,
            half_life_folds: edn.linear_half_life_s * 1e9 / EVIDENCE_PERIOD_NS as f64,
        })
    }
}

/// The fallback's weight `model` serves now: `None` without a fallback, the weight learned
/// online where it is (`online`), else the configured `edn.linear_blend`.
pub fn served_weight(model: &crate::LearnedModel, online: Option<&OnlineWeight>) -> Option<f32> {
    model
        .edn
        .has_fallback()
        .then(|| online.map_or(model.config.edn.linear_blend as f32, OnlineWeight::weight))
}

/// What the observed futures of some kept predictions say about the blend.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Evidence {
    /// `Σ c ⟨y − a, b − a⟩` (m).
    pub agreement: f64,
    /// `Σ c |b − a|²` (m).
    pub spread: f64,
    pub predictions: u32,
}

impl Evidence {
    /// Adds one prediction: the EDN's mode 0 alone, the fallback's alone, the weight it was
    /// served with, and the positions observed at the same steps.
    pub fn add(
        &mut self,
        learned: &Trajectory,
        linear: &Trajectory,
        served_weight: f32,
        observed: &[DVec2; T_F],
    ) {
        let w = f64::from(served_weight);
        for ((a, b), y) in learned.iter().zip(linear).zip(observed) {
            let (d, e) = (*b - *a, *y - *a);
            let c = 1.0 / (e - w * d).length().max(RESIDUAL_FLOOR_M);
            self.agreement += c * e.dot(d);
            self.spread += c * d.length_squared();
        }
        self.predictions += 1;
    }

    pub fn merge(&mut self, other: &Evidence) {
        self.agreement += other.agreement;
        self.spread += other.spread;
        self.predictions += other.predictions;
    }
}

/// The served weight and the evidence it comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnlineWeight {
    config: OnlineWeightConfig,
    forgetting: f64,
    total: Evidence,
    folds: u64,
}

impl OnlineWeight {
    pub fn new(config: OnlineWeightConfig) -> Self {
        let forgetting = if config.half_life_folds.is_finite() && config.half_life_folds > 0.0 {
            0.5f64.powf(1.0 / config.half_life_folds)
        } else {
            1.0
        };
        Self {
            config,
            forgetting,
            total: Evidence::default(),
            folds: 0,
        }
    }

    /// Folds the evidence completed at one tick (nothing when it holds no prediction).
    pub fn fold(&mut self, e: &Evidence) {
        if e.predictions == 0 {
            return;
        }
        let t = &mut self.total;
        t.agreement = self.forgetting * t.agreement + e.agreement;
        t.spread = self.forgetting * t.spread + e.spread;
        t.predictions += e.predictions;
        self.folds += 1;
    }

    /// The weight to serve now.
    pub fn weight(&self) -> f32 {
        let c = &self.config;
        let w = (self.total.agreement + c.prior_m * c.prior) / (self.total.spread + c.prior_m);
        if w.is_finite() {
            w.clamp(0.0, 1.0) as f32
        } else {
            c.prior.clamp(0.0, 1.0) as f32
        }
    }

    /// Predictions folded so far.
    pub fn predictions(&self) -> u32 {
        self.total.predictions
    }

    /// Forgets every evidence (a new perception clock: another drive, another scene).
    pub fn reset(&mut self) {
        self.total = Evidence::default();
        self.folds = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(prior_m: f64, half_life_folds: f64) -> OnlineWeightConfig {
        OnlineWeightConfig {
            prior: 0.375,
            prior_m,
            half_life_folds,
        }
    }

    fn line(y: f64) -> Trajectory {
        std::array::from_fn(|k| DVec2::new(k as f64, y))
    }

    #[test]
    fn starts_at_the_prior_and_moves_to_the_blend_that_misses_least() {
        let mut w = OnlineWeight::new(config(10.0, f64::INFINITY));
        assert_eq!(w.weight(), 0.375);
        // The truth lies a quarter of the way from the EDN's prediction to the fallback's.
        let (a, b, y) = (line(0.0), line(4.0), line(1.0));
        for _ in 0..1000 {
            let mut e = Evidence::default();
            e.add(&a, &b, w.weight(), &y);
            w.fold(&e);
        }
        assert!((w.weight() - 0.25).abs() < 1e-3, "{}", w.weight());
        assert_eq!(w.predictions(), 1000);
    }

    #[test]
    fn a_few_large_misses_do_not_decide_the_weight() {
        // Nine in ten predictions are best served at 0.2, one in ten misses by metres whatever
        // the weight: least squares would serve 0.48, the distance-weighted fit stays near 0.2.
        let mut w = OnlineWeight::new(config(1.0, f64::INFINITY));
        let (a, b) = (line(0.0), line(1.0));
        for _ in 0..100 {
            let mut e = Evidence::default();
            for i in 0..10 {
                let y = if i == 0 { 3.0 } else { 0.2 };
                e.add(&a, &b, w.weight(), &line(y));
            }
            w.fold(&e);
        }
        assert!((w.weight() - 0.2).abs() < 0.05, "{}", w.weight());
    }

    #[test]
    fn stays_within_zero_and_one() {
        let mut w = OnlineWeight::new(config(1.0, f64::INFINITY));
        let mut e = Evidence::default();
        e.add(&line(0.0), &line(1.0), 0.375, &line(-5.0));
        w.fold(&e);
        assert_eq!(w.weight(), 0.0);
        let mut e = Evidence::default();
        for _ in 0..10 {
            e.add(&line(0.0), &line(1.0), 0.0, &line(9.0));
        }
        w.fold(&e);
        assert_eq!(w.weight(), 1.0);
    }

    #[test]
    fn old_evidence_fades_with_the_half_life() {
        let mut w = OnlineWeight::new(config(1e-9, 10.0));
        let (a, b) = (line(0.0), line(1.0));
        let fold = |w: &mut OnlineWeight, y: f64| {
            let mut e = Evidence::default();
            e.add(&a, &b, w.weight(), &line(y));
            w.fold(&e);
        };
        for _ in 0..100 {
            fold(&mut w, 0.0);
        }
        assert!(w.weight() < 1e-6);
        // After a change of scene the weight follows the new one within a few half-lives.
        for _ in 0..80 {
            fold(&mut w, 1.0);
        }
        assert!(w.weight() > 0.98, "{}", w.weight());
        w.reset();
        assert_eq!(w.predictions(), 0);
    }

    #[test]
    fn empty_folds_change_nothing() {
        let mut w = OnlineWeight::new(config(10.0, 5.0));
        let before = w;
        w.fold(&Evidence::default());
        assert_eq!(w, before);
    }

    #[test]
    fn evidence_ticks_are_the_first_of_each_second() {
        assert!(is_evidence_tick(None, 5));
        assert!(!is_evidence_tick(Some(1_100_000_000), 1_200_000_000));
        assert!(is_evidence_tick(Some(1_900_000_000), 2_000_000_000));
        assert!(is_evidence_tick(Some(1_950_000_000), 2_050_000_000));
        assert!(is_evidence_frame(20) && !is_evidence_frame(21) && is_evidence_frame(-10));
    }
}
