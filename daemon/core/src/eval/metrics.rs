//! Displacement errors of predicted trajectories: ADE and FDE at 0.3 s and 3 s, mean and
//! standard deviation over samples, and the mean error at each future step.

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
}

impl Default for ErrorAccumulator {
    fn default() -> Self {
        Self {
            ade_3s: Welford::default(),
            fde_3s: Welford::default(),
            ade_0_3s: Welford::default(),
            fde_0_3s: Welford::default(),
            by_step: [0.0; T_F],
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
}
