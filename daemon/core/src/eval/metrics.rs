//! Displacement errors of predicted trajectories: ADE and FDE at 0.3 s and 3 s, mean and
//! standard deviation over samples, the mean error at each future step, and ADE at 3 s split
//! along and across the true direction of travel (how fast against where to).

use glam::DVec2;
use hatn_types::T_F;
use serde::Serialize;

/// Steps in 0.3 s.
pub const SHORT_STEPS: usize = 3;

/// Running errors of one method.
#[derive(Debug, Clone)]
pub struct ErrorAccumulator {
    ade_3s: Welford,
    fde_3s: Welford,
    ade_0_3s: Welford,
    fde_0_3s: Welford,
    by_step: [f64; T_F],
    /// Sums over samples of the mean |error| along and across the direction of travel.
    along_3s: f64,
    across_3s: f64,
}

impl Default for ErrorAccumulator {
    fn default() -> Self {
        Self {
            ade_3s: Welford::default(),
            fde_3s: Welford::default(),
            ade_0_3s: Welford::default(),
            fde_0_3s: Welford::default(),
            by_step: [0.0; T_F],
            along_3s: 0.0,
            across_3s: 0.0,
        }
    }
}

impl ErrorAccumulator {
    pub fn add(&mut self, predicted: &[DVec2; T_F], truth: &[DVec2; T_F]) {
        let e: [f64; T_F] = std::array::from_fn(|k| predicted[k].distance(truth[k]));
        self.ade_3s.add(e.iter().sum::<f64>() / T_F as f64);
        self.fde_3s.add(e[T_F - 1]);
        self.ade_0_3s
            .add(e[..SHORT_STEPS].iter().sum::<f64>() / SHORT_STEPS as f64);
        self.fde_0_3s.add(e[SHORT_STEPS - 1]);
        for (s, x) in self.by_step.iter_mut().zip(e) {
            *s += x;
        }
        let (mut along, mut across) = (0.0, 0.0);
        for k in 0..T_F {
            // The true direction of travel at step k, by the central difference of the truth;
            // a car standing still has none, and all of its error counts as along.
            let dir =
                (truth[(k + 1).min(T_F - 1)] - truth[k.saturating_sub(1)]).normalize_or_zero();
            let err = predicted[k] - truth[k];
            if dir == DVec2::ZERO {
                along += err.length();
            } else {
                along += err.dot(dir).abs();
                across += err.perp_dot(dir).abs();
            }
        }
        self.along_3s += along / T_F as f64;
        self.across_3s += across / T_F as f64;
    }

    pub fn samples(&self) -> usize {
        self.ade_3s.n as usize
    }

    pub fn summary(&self) -> ErrorSummary {
        ErrorSummary {
            ade_3s: self.ade_3s.mean(),
            ade_3s_std: self.ade_3s.std(),
            fde_3s: self.fde_3s.mean(),
            fde_3s_std: self.fde_3s.std(),
            ade_0_3s: self.ade_0_3s.mean(),
            ade_0_3s_std: self.ade_0_3s.std(),
            fde_0_3s: self.fde_0_3s.mean(),
            fde_0_3s_std: self.fde_0_3s.std(),
            ade_along_3s: self.along_3s / self.ade_3s.n.max(1.0),
            ade_across_3s: self.across_3s / self.ade_3s.n.max(1.0),
        }
    }

    /// Mean error at each future step.
    pub fn by_step(&self) -> Vec<f64> {
        let n = self.ade_3s.n.max(1.0);
        self.by_step.iter().map(|s| s / n).collect()
    }
}

/// Mean and (population) standard deviation of each metric, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorSummary {
    pub ade_3s: f64,
    pub ade_3s_std: f64,
    pub fde_3s: f64,
    pub fde_3s_std: f64,
    pub ade_0_3s: f64,
    pub ade_0_3s_std: f64,
    pub fde_0_3s: f64,
    pub fde_0_3s_std: f64,
    /// Mean |error| over the 3 s along the true direction of travel, metres.
    pub ade_along_3s: f64,
    /// Mean |error| over the 3 s across it.
    pub ade_across_3s: f64,
}

/// Numerically stable running mean and variance.
#[derive(Debug, Clone, Copy, Default)]
pub struct Welford {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Welford {
    pub fn add(&mut self, x: f64) {
        self.n += 1.0;
        let d = x - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (x - self.mean);
    }

    pub fn mean(&self) -> f64 {
        if self.n > 0.0 { self.mean } else { f64::NAN }
    }

    pub fn std(&self) -> f64 {
        if self.n > 0.0 {
            (self.m2 / self.n).sqrt()
        } else {
            f64::NAN
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_offset_gives_that_error_everywhere() {
        let truth: [DVec2; T_F] = std::array::from_fn(|k| DVec2::new(k as f64, 0.0));
        let pred: [DVec2; T_F] = std::array::from_fn(|k| DVec2::new(k as f64, 2.0));
        let mut acc = ErrorAccumulator::default();
        acc.add(&pred, &truth);
        acc.add(&truth, &truth);
        let s = acc.summary();
        assert!((s.ade_3s - 1.0).abs() < 1e-12 && (s.ade_3s_std - 1.0).abs() < 1e-12);
        assert!((s.fde_0_3s - 1.0).abs() < 1e-12);
        assert!(acc.by_step().iter().all(|&e| (e - 1.0).abs() < 1e-12));
    }

    #[test]
    fn errors_split_along_and_across_the_direction_of_travel() {
        // A quarter circle driven at 1 m per step: a prediction 0.5 m behind on the circle is
        // all along it, one 0.3 m to the outside all across.
        let r = 30.0 / std::f64::consts::FRAC_PI_2;
        let on = |s: f64| DVec2::new(r * (s / r).sin(), r - r * (s / r).cos());
        let truth: [DVec2; T_F] = std::array::from_fn(|k| on(k as f64 + 1.0));
        let behind: [DVec2; T_F] = std::array::from_fn(|k| on(k as f64 + 0.5));
        let outside: [DVec2; T_F] = std::array::from_fn(|k| {
            let p = on(k as f64 + 1.0);
            p + (p - DVec2::new(0.0, r)).normalize() * 0.3
        });
        let split = |pred: &[DVec2; T_F]| {
            let mut acc = ErrorAccumulator::default();
            acc.add(pred, &truth);
            let s = acc.summary();
            (s.ade_along_3s, s.ade_across_3s)
        };
        let (along, across) = split(&behind);
        assert!(
            (along - 0.5).abs() < 1e-3 && across < 1e-2,
            "{along} / {across}"
        );
        let (along, across) = split(&outside);
        assert!(
            along < 1e-3 && (across - 0.3).abs() < 1e-3,
            "{along} / {across}"
        );
        // A car that stands still has no direction: its error all counts as along.
        let parked = [DVec2::new(5.0, 5.0); T_F];
        let mut acc = ErrorAccumulator::default();
        acc.add(&[DVec2::new(5.0, 7.0); T_F], &parked);
        let s = acc.summary();
        assert_eq!((s.ade_along_3s, s.ade_across_3s), (2.0, 0.0));
    }
}
