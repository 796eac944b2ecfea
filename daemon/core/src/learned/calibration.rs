//! The served uncertainty: a per-step radius `sigma` (m) around mode 0 that holds the true
//! position with probability [`ONE_SIGMA_COVERAGE`] on validation data, written beside the
//! weights by `hatn eval --model DIR --calibrate` and served by hatnd as each mode's `sigma`.
//! `2 sigma` is the band planners use as "2σ"; `hatn eval` reports how often each holds.

use std::path::Path;

use anyhow::Context as _;
use hatn_types::T_F;
use serde::{Deserialize, Serialize};

pub const CALIBRATION_FILE: &str = "calibration.json";
/// What a 1σ band of a one-dimensional Gaussian holds.
pub const ONE_SIGMA_COVERAGE: f64 = 0.6827;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Fraction of validation positions within `sigma_m` (per step).
    pub coverage: f64,
    /// Validation samples it was fitted on.
    pub samples: usize,
    /// The radius per future step (T_F values, m).
    pub sigma_m: Vec<f32>,
}

impl Calibration {
    /// The per-step radius holding [`ONE_SIGMA_COVERAGE`] of `errors` (displacements of mode 0
    /// from the truth, per step); `None` without samples.
    pub fn from_errors(errors: &[[f32; T_F]]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let mut column = vec![0.0f32; errors.len()];
        let sigma_m = (0..T_F)
            .map(|k| {
                for (c, e) in column.iter_mut().zip(errors) {
                    *c = e[k];
                }
                column.sort_by(f32::total_cmp);
                let at = ((errors.len() as f64 * ONE_SIGMA_COVERAGE).ceil() as usize)
                    .clamp(1, errors.len());
                // Never zero: a planner divides by it.
                column[at - 1].max(1e-3)
            })
            .collect();
        Some(Self {
            coverage: ONE_SIGMA_COVERAGE,
            samples: errors.len(),
            sigma_m,
        })
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.sigma_m.len() == T_F,
            "sigma_m has {} steps, the model predicts {T_F}",
            self.sigma_m.len()
        );
        anyhow::ensure!(
            self.sigma_m.iter().all(|s| s.is_finite() && *s > 0.0),
            "sigma_m must be positive numbers"
        );
        Ok(())
    }

    /// Reads `dir`'s calibration; `None` when the model has none.
    pub fn load(dir: &Path) -> anyhow::Result<Option<Self>> {
        let path = dir.join(CALIBRATION_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let c: Self = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a calibration", path.display()))?;
        c.validate()
            .with_context(|| format!("invalid calibration {}", path.display()))?;
        Ok(Some(c))
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(CALIBRATION_FILE);
        let text = serde_json::to_string_pretty(self).context("encoding the calibration")?;
        std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
    }
}

/// How often the truth falls within 1σ and 2σ, per future step.
#[derive(Debug, Clone, Copy)]
pub struct Coverage {
    inside: [[u64; 2]; T_F],
    samples: u64,
}

impl Default for Coverage {
    fn default() -> Self {
        Self {
            inside: [[0; 2]; T_F],
            samples: 0,
        }
    }
}

impl Coverage {
    pub fn add(&mut self, errors: &[f32; T_F], sigma: &[f32]) {
        for (k, (e, s)) in errors.iter().zip(sigma).enumerate() {
            self.inside[k][0] += u64::from(*e <= *s);
            self.inside[k][1] += u64::from(*e <= 2.0 * s);
        }
        self.samples += 1;
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Fractions within `[1σ, 2σ]` at step `k` (0-based; 0.1 s each).
    pub fn at(&self, k: usize) -> [f64; 2] {
        let n = self.samples.max(1) as f64;
        [self.inside[k][0] as f64 / n, self.inside[k][1] as f64 / n]
    }

    /// Over all steps.
    pub fn overall(&self) -> [f64; 2] {
        let n = (self.samples.max(1) * T_F as u64) as f64;
        let sum = |i: usize| self.inside.iter().map(|v| v[i]).sum::<u64>() as f64 / n;
        [sum(0), sum(1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fitted_radius_holds_its_coverage_and_round_trips() {
        let errors: Vec<[f32; T_F]> = (0..1000)
            .map(|i| std::array::from_fn(|k| (i as f32 / 1000.0) * (k + 1) as f32))
            .collect();
        let c = Calibration::from_errors(&errors).expect("samples");
        let mut cov = Coverage::default();
        for e in &errors {
            cov.add(e, &c.sigma_m);
        }
        for k in [0, 9, 29] {
            let [one, two] = cov.at(k);
            assert!((one - ONE_SIGMA_COVERAGE).abs() < 0.002, "step {k}: {one}");
            assert_eq!(two, 1.0);
        }
        let dir = tempfile::tempdir().expect("tempdir");
        assert_eq!(Calibration::load(dir.path()).expect("absent is fine"), None);
        c.save(dir.path()).expect("saving");
        assert_eq!(Calibration::load(dir.path()).expect("loads"), Some(c));
        std::fs::write(dir.path().join(CALIBRATION_FILE), "{\"coverage\": 1}").expect("write");
        assert!(Calibration::load(dir.path()).is_err());
    }
}
