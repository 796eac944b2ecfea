//! The served uncertainty: a per-step radius `sigma` (m) around mode 0 that holds the true
//! position with probability [`ONE_SIGMA_COVERAGE`] on validation data, written beside the
//! weights by `hatn eval --model DIR --calibrate` and served by hatnd as each mode's `sigma`.
//! `2 sigma` is the band planners use as "2σ"; `hatn eval` reports how often each holds.
//!
//! With online adaptation the radius of a vehicle whose filter has corrected it instead grows
//! with that filter's spread ([`crate::adapt::VehicleAdaptation::spread_m`]; wide
//! while it has seen little of the vehicle, narrowing as it learns it), fitted on validation
//! data too (`hatn eval --calibrate --adapt`, [`AdaptedCalibration`]).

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
    /// The radius of adapted predictions (absent: adapted vehicles get `sigma_m` too).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapted: Option<AdaptedCalibration>,
}

/// The radius of a prediction from an adapted output layer: at step k,
/// `sigma_per_spread[k] · sqrt(u² + spread_offset_m2[k])` for the vehicle's filter spread u,
/// holding [`ONE_SIGMA_COVERAGE`] on validation data. The offset is fitted per step (the least
/// quantile loss, see `pinball`): the spread decides where it tells the error apart, one
/// radius for all where it does not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptedCalibration {
    /// Validation samples with a spread it was fitted on.
    pub samples: usize,
    /// Radius per unit of offset spread, per future step (T_F values).
    pub sigma_per_spread: Vec<f32>,
    /// Added to the squared spread (m²), per future step (T_F values).
    pub spread_offset_m2: Vec<f32>,
}

/// The quantile (pinball) loss of the radius `radius` for the error `error` at the level
/// [`ONE_SIGMA_COVERAGE`]: its expectation is least at the true conditional quantile, so the
/// fit prefers the band that holds its coverage for every kind of vehicle, not the narrowest
/// on average (which gives up on the erratic ones).
fn pinball(error: f32, radius: f32) -> f64 {
    let miss = f64::from(error - radius);
    if miss > 0.0 {
        ONE_SIGMA_COVERAGE * miss
    } else {
        (ONE_SIGMA_COVERAGE - 1.0) * miss
    }
}

/// The offsets [`Calibration::fit_adapted`] tries, as multiples of the median squared spread:
/// from the spread alone to, in effect, one radius for all.
const OFFSET_GRID: [f32; 9] = [0.0, 0.0625, 0.25, 1.0, 4.0, 16.0, 64.0, 256.0, 1024.0];

/// Smallest served radius (m): a planner divides by it.
const MIN_SIGMA_M: f32 = 1e-3;

/// Per column k of `rows`, the value below which [`ONE_SIGMA_COVERAGE`] of them lie.
fn one_sigma_quantiles(rows: &[[f32; T_F]]) -> Vec<f32> {
    let mut column = vec![0.0f32; rows.len()];
    let at = ((rows.len() as f64 * ONE_SIGMA_COVERAGE).ceil() as usize).clamp(1, rows.len());
    (0..T_F)
        .map(|k| {
            for (c, e) in column.iter_mut().zip(rows) {
                *c = e[k];
            }
            column.sort_by(f32::total_cmp);
            column[at - 1]
        })
        .collect()
}

impl Calibration {
    /// The per-step radius holding [`ONE_SIGMA_COVERAGE`] of `errors` (displacements of mode 0
    /// from the truth, per step); `None` without samples.
    pub fn from_errors(errors: &[[f32; T_F]]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let sigma_m = one_sigma_quantiles(errors)
            .into_iter()
            .map(|s| s.max(MIN_SIGMA_M))
            .collect();
        Some(Self {
            coverage: ONE_SIGMA_COVERAGE,
            samples: errors.len(),
            sigma_m,
            adapted: None,
        })
    }

    /// Fits [`Calibration::adapted`] to the adapted predictions' `errors` and the filter spread
    /// each was served with (`None`: not corrected yet, served `sigma_m`); `false` (and
    /// nothing changed) without a sample that has a positive spread.
    pub fn fit_adapted(&mut self, errors: &[[f32; T_F]], spreads: &[Option<f32>]) -> bool {
        let fitted: Vec<(&[f32; T_F], f32)> = errors
            .iter()
            .zip(spreads)
            .filter_map(|(e, u)| u.filter(|u| *u > 0.0 && u.is_finite()).map(|u| (e, u * u)))
            .collect();
        if fitted.is_empty() {
            return false;
        }
        let mut squared: Vec<f32> = fitted.iter().map(|f| f.1).collect();
        squared.sort_by(f32::total_cmp);
        let median = squared[squared.len() / 2];
        let mut sigma_per_spread = vec![0.0f32; T_F];
        let mut spread_offset_m2 = vec![0.0f32; T_F];
        let mut best_loss = vec![f64::INFINITY; T_F];
        let mut ratios = vec![[0.0f32; T_F]; fitted.len()];
        let mut scales = vec![0.0f32; fitted.len()];
        for multiple in OFFSET_GRID {
            let offset = multiple * median;
            for ((r, s), (e, u2)) in ratios.iter_mut().zip(&mut scales).zip(&fitted) {
                *s = (u2 + offset).sqrt();
                *r = e.map(|v| v / *s);
            }
            for (k, c) in one_sigma_quantiles(&ratios).into_iter().enumerate() {
                let loss = fitted
                    .iter()
                    .zip(&scales)
                    .map(|((e, _), s)| pinball(e[k], c * s))
                    .sum::<f64>();
                if loss < best_loss[k] {
                    best_loss[k] = loss;
                    sigma_per_spread[k] = c;
                    spread_offset_m2[k] = offset;
                }
            }
        }
        self.adapted = Some(AdaptedCalibration {
            samples: fitted.len(),
            sigma_per_spread,
            spread_offset_m2,
        });
        true
    }

    /// The radius (m) at each step for a prediction whose vehicle's filter spread is `spread`
    /// (`None`: not adapted), into `out` (T_F values).
    pub fn sigma_into(&self, spread: Option<f32>, out: &mut [f32]) {
        match (&self.adapted, spread) {
            (Some(a), Some(u)) => {
                let steps = a.sigma_per_spread.iter().zip(&a.spread_offset_m2);
                for (o, (c, w)) in out.iter_mut().zip(steps) {
                    *o = (c * (u * u + w).sqrt()).max(MIN_SIGMA_M);
                }
            }
            _ => {
                for (o, s) in out.iter_mut().zip(&self.sigma_m) {
                    *o = *s;
                }
            }
        }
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
        if let Some(a) = &self.adapted {
            anyhow::ensure!(
                a.sigma_per_spread.len() == T_F,
                "adapted.sigma_per_spread has {} steps, the model predicts {T_F}",
                a.sigma_per_spread.len()
            );
            anyhow::ensure!(
                a.sigma_per_spread
                    .iter()
                    .all(|s| s.is_finite() && *s >= 0.0),
                "adapted.sigma_per_spread must be non-negative numbers"
            );
            // A negative offset would make sqrt(u² + w) NaN for a vehicle whose filter is sure.
            anyhow::ensure!(
                a.spread_offset_m2.len() == T_F,
                "adapted.spread_offset_m2 has {} steps, the model predicts {T_F}",
                a.spread_offset_m2.len()
            );
            anyhow::ensure!(
                a.spread_offset_m2
                    .iter()
                    .all(|w| w.is_finite() && *w >= 0.0),
                "adapted.spread_offset_m2 must be non-negative numbers"
            );
        }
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
    /// Sum of the radii (m), per step: how sharp the band is at its coverage.
    sigma_sum: [f64; T_F],
    samples: u64,
}

impl Default for Coverage {
    fn default() -> Self {
        Self {
            inside: [[0; 2]; T_F],
            sigma_sum: [0.0; T_F],
            samples: 0,
        }
    }
}

impl Coverage {
    pub fn add(&mut self, errors: &[f32; T_F], sigma: &[f32]) {
        for (k, (e, s)) in errors.iter().zip(sigma).enumerate() {
            self.inside[k][0] += u64::from(*e <= *s);
            self.inside[k][1] += u64::from(*e <= 2.0 * s);
            self.sigma_sum[k] += f64::from(*s);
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

    /// The mean radius (m) at step `k`.
    pub fn mean_sigma(&self, k: usize) -> f64 {
        self.sigma_sum[k] / self.samples.max(1) as f64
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

    /// Errors proportional to each vehicle's spread: the adapted fit holds its coverage within
    /// each group of vehicles, where one radius for all over-covers the steady ones and
    /// under-covers the erratic ones.
    #[test]
    fn the_adapted_radius_follows_the_spread() {
        let mut errors = Vec::new();
        let mut spreads = Vec::new();
        for i in 0..2000 {
            let u = if i % 2 == 0 { 0.01f32 } else { 0.04 };
            let z = (i / 2) as f32 / 1000.0;
            errors.push(std::array::from_fn(|k| u * z * (k + 1) as f32));
            spreads.push(Some(u));
        }
        // Samples served before their first correction do not enter the fit.
        errors.push([100.0; T_F]);
        spreads.push(None);
        let mut c = Calibration::from_errors(&errors).expect("samples");
        assert!(c.fit_adapted(&errors, &spreads));
        let a = c.adapted.as_ref().expect("fitted");
        assert_eq!(a.samples, 2000);
        let mut sigma = [0.0f32; T_F];
        for u in [0.01f32, 0.04] {
            c.sigma_into(Some(u), &mut sigma);
            let mut group = Coverage::default();
            for (e, s) in errors.iter().zip(&spreads) {
                if *s == Some(u) {
                    group.add(e, &sigma);
                }
            }
            let [one, _] = group.overall();
            assert!((one - ONE_SIGMA_COVERAGE).abs() < 0.01, "spread {u}: {one}");
        }
        c.sigma_into(None, &mut sigma);
        assert_eq!(sigma.to_vec(), c.sigma_m);
        let dir = tempfile::tempdir().expect("tempdir");
        c.save(dir.path()).expect("saving");
        assert_eq!(
            Calibration::load(dir.path()).expect("loads"),
            Some(c.clone())
        );
        assert!(!c.fit_adapted(&errors[..1], &[None]));
        // A file whose adapted offsets are short or negative is refused, as its radii are.
        for bad in [vec![0.0f32; T_F - 1], vec![-1.0f32; T_F]] {
            let mut broken = c.clone();
            broken.adapted.as_mut().expect("fitted").spread_offset_m2 = bad;
            broken.save(dir.path()).expect("saving");
            assert!(Calibration::load(dir.path()).is_err());
        }
    }
}
