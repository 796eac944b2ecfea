//! Linear baselines fitted by ridge regression on training recordings.
//!
//! - `ridge` ([`RidgePlain`], map-free): inputs are the 9 past positions relative to the
//!   current one and the 10 past velocities, all rotated into the frame of the current position
//!   and heading (38 features); outputs the 30 future positions in that frame.
//! - `ridge_path` ([`RidgePath`]): along the vehicle's reference path, inputs are the 9 past
//!   increments of s and of d, the current d, the 10 past speeds along the path and the current
//!   heading relative to it (30 features); outputs the 30 future increments of s and d, summed up
//!   and mapped back to x, y. On paths with full stops (stop lines where traffic halts, not
//!   yield lines) a correction from 5 stop-line features (how near the next and the last one
//!   are, the braking the next one asks for) is added, fitted after the motion model on what it
//!   leaves: so a map without full stops gets the motion model alone, and what MA's all-way
//!   stop taught is not applied at a roundabout's yield lines.
//!
//! Features are standardised, the intercept is not penalised, and the normal equations
//! `(XᵀX + λ n I) W = XᵀY` are solved by Cholesky in f64 from accumulated moments, so fitting
//! never holds the training set in memory. λ is chosen from [`LAMBDA_GRID`] by the mean
//! displacement error (m) on a validation split of the fit set (the caller decides which
//! samples are validation: [`validation_split`]), and the model is then refitted on all of it.

use glam::DVec2;
use hatn_types::{T_F, T_H};

use super::Trajectory;
use crate::data::Track;
use crate::frenet::{Frenet, Polyline};
use crate::map::{Map, ReferencePath};
use crate::numeric::linalg::{NotPositiveDefinite, cholesky, cholesky_solve};
use crate::scene::TrackPath;
use crate::scene::interaction::along_path;
use crate::scene::motion::velocity;

/// Relative ridge strengths tried (λ = α · n on standardised features).
pub const LAMBDA_GRID: [f64; 11] = [
    1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0,
];

/// How the fit recordings are split for choosing λ: with at least two recordings, the last
/// ⌈20 %⌉ of them (in the order given) validate; with one, its windows whose current frame lies
/// in the last 20 % of the recording's frames. Returns, per recording, `None` (all validation
/// or all training, see the bool) or `Some(frame)`: windows at or after `frame` validate.
pub fn validation_split(n_recordings: usize, frames: &[(i64, i64)]) -> Vec<(bool, Option<i64>)> {
    if n_recordings >= 2 {
        let n_val = n_recordings.div_ceil(5);
        (0..n_recordings)
            .map(|i| (i >= n_recordings - n_val, None))
            .collect()
    } else {
        frames
            .iter()
            .map(|&(a, b)| (false, Some(a + ((b - a) as f64 * 0.8) as i64)))
            .collect()
    }
}

/// Sums needed to solve a ridge regression with intercept.
#[derive(Debug, Clone)]
pub struct Moments {
    p: usize,
    q: usize,
    n: f64,
    sx: Vec<f64>,
    sy: Vec<f64>,
    xx: Vec<f64>,
    xy: Vec<f64>,
}

impl Moments {
    pub fn new(p: usize, q: usize) -> Self {
        Self {
            p,
            q,
            n: 0.0,
            sx: vec![0.0; p],
            sy: vec![0.0; q],
            xx: vec![0.0; p * p],
            xy: vec![0.0; p * q],
        }
    }

    pub fn samples(&self) -> usize {
        self.n as usize
    }

    pub fn add(&mut self, x: &[f64], y: &[f64]) {
        debug_assert_eq!((x.len(), y.len()), (self.p, self.q));
        self.n += 1.0;
        for i in 0..self.p {
            self.sx[i] += x[i];
            let xi = x[i];
            let row = &mut self.xx[i * self.p..(i + 1) * self.p];
            for (j, r) in row.iter_mut().enumerate().skip(i) {
                *r += xi * x[j];
            }
            let row = &mut self.xy[i * self.q..(i + 1) * self.q];
            for (r, &yj) in row.iter_mut().zip(y) {
                *r += xi * yj;
            }
        }
        for (s, &yj) in self.sy.iter_mut().zip(y) {
            *s += yj;
        }
    }

    pub fn merge(&mut self, other: &Moments) {
        self.n += other.n;
        for (a, b) in self.sx.iter_mut().zip(&other.sx) {
            *a += b;
        }
        for (a, b) in self.sy.iter_mut().zip(&other.sy) {
            *a += b;
        }
        for (a, b) in self.xx.iter_mut().zip(&other.xx) {
            *a += b;
        }
        for (a, b) in self.xy.iter_mut().zip(&other.xy) {
            *a += b;
        }
    }

    /// Ridge solution with `λ = alpha · n` on standardised features.
    pub fn solve(&self, alpha: f64) -> Result<LinearModel, NotPositiveDefinite> {
        let (p, q, n) = (self.p, self.q, self.n.max(1.0));
        let mean_x: Vec<f64> = self.sx.iter().map(|s| s / n).collect();
        let mean_y: Vec<f64> = self.sy.iter().map(|s| s / n).collect();
        let cov = |i: usize, j: usize| {
            let (a, b) = if i <= j { (i, j) } else { (j, i) };
            self.xx[a * p + b] / n - mean_x[a] * mean_x[b]
        };
        // Constant features get scale 1 and a zero column; the ridge term keeps A definite.
        let scale: Vec<f64> = (0..p)
            .map(|i| {
                let v = cov(i, i);
                if v > 1e-12 { v.sqrt() } else { 1.0 }
            })
            .collect();
        let mut a = vec![0.0; p * p];
        for i in 0..p {
            for j in 0..p {
                a[i * p + j] = cov(i, j) / (scale[i] * scale[j]);
            }
            a[i * p + i] += alpha.max(1e-12);
        }
        let mut w = vec![0.0; p * q];
        for i in 0..p {
            for c in 0..q {
                w[i * q + c] = (self.xy[i * q + c] / n - mean_x[i] * mean_y[c]) / scale[i];
            }
        }
        cholesky(&mut a, p)?;
        cholesky_solve(&a, p, &mut w, q);
        Ok(LinearModel {
            p,
            q,
            mean_x,
            scale,
            mean_y,
            w,
        })
    }
}

/// `y = mean_y + ((x - mean_x) / scale) W`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    p: usize,
    q: usize,
    mean_x: Vec<f64>,
    scale: Vec<f64>,
    mean_y: Vec<f64>,
    w: Vec<f64>,
}

impl LinearModel {
    /// The model as `y = x A + c` on the raw features: `A` (`[p, q]` row-major) and `c`.
    pub fn raw(&self) -> (Vec<f64>, Vec<f64>) {
        let mut a = vec![0.0; self.p * self.q];
        let mut c = self.mean_y.clone();
        for i in 0..self.p {
            for j in 0..self.q {
                let v = self.w[i * self.q + j] / self.scale[i];
                a[i * self.q + j] = v;
                c[j] -= self.mean_x[i] * v;
            }
        }
        (a, c)
    }

    pub fn predict(&self, x: &[f64]) -> Vec<f64> {
        let mut y = self.mean_y.clone();
        let rows = self.w.chunks_exact(self.q);
        for (((xi, m), sc), row) in x.iter().zip(&self.mean_x).zip(&self.scale).zip(rows) {
            let z = (xi - m) / sc;
            if z != 0.0 {
                for (yc, wc) in y.iter_mut().zip(row) {
                    *yc += z * wc;
                }
            }
        }
        y
    }
}

/// What was fitted and how λ was chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeFit {
    pub model: LinearModel,
    pub alpha: f64,
    pub train_samples: usize,
    pub validation_samples: usize,
    /// Mean displacement error (m) on the validation split at the chosen α.
    pub validation_ade: f64,
}

/// Accumulates one linear task's training moments and validation rows, then picks λ.
#[derive(Debug, Clone)]
pub struct RidgeTrainer {
    train: Moments,
    val_x: Vec<f64>,
    val_y: Vec<f64>,
    val: Moments,
    /// Maps a prediction and a target to the mean displacement error (m).
    error: fn(&[f64], &[f64]) -> f64,
}

impl RidgeTrainer {
    pub fn new(p: usize, q: usize, error: fn(&[f64], &[f64]) -> f64) -> Self {
        Self {
            train: Moments::new(p, q),
            val_x: Vec::new(),
            val_y: Vec::new(),
            val: Moments::new(p, q),
            error,
        }
    }

    /// Whether no row was added.
    pub fn is_empty(&self) -> bool {
        self.train.samples() == 0 && self.val_x.is_empty()
    }

    pub fn add(&mut self, x: &[f64], y: &[f64], validation: bool) {
        if validation {
            self.val_x.extend_from_slice(x);
            self.val_y.extend_from_slice(y);
            self.val.add(x, y);
        } else {
            self.train.add(x, y);
        }
    }

    /// Picks α on the validation rows (if any), then refits on everything.
    pub fn finish(self) -> Result<RidgeFit, NotPositiveDefinite> {
        let (p, q) = (self.train.p, self.train.q);
        let n_val = self.val_x.len() / p.max(1);
        let mut best: Option<(f64, f64)> = None;
        if n_val > 0 && self.train.samples() > p {
            for alpha in LAMBDA_GRID {
                // Near-collinear features can defeat the tiniest α; the larger ones then win.
                let Ok(model) = self.train.solve(alpha) else {
                    continue;
                };
                let mut sum = 0.0;
                for r in 0..n_val {
                    let pred = model.predict(&self.val_x[r * p..(r + 1) * p]);
                    sum += (self.error)(&pred, &self.val_y[r * q..(r + 1) * q]);
                }
                let ade = sum / n_val as f64;
                if best.is_none_or(|(_, b)| ade < b) {
                    best = Some((alpha, ade));
                }
            }
        }
        let (alpha, validation_ade) = best.unwrap_or((1e-4, f64::NAN));
        let train_samples = self.train.samples();
        let mut all = self.train;
        all.merge(&self.val);
        Ok(RidgeFit {
            model: all.solve(alpha)?,
            alpha,
            train_samples,
            validation_samples: n_val,
            validation_ade,
        })
    }
}

fn rotate(v: DVec2, cos: f64, sin: f64) -> DVec2 {
    DVec2::new(cos * v.x - sin * v.y, sin * v.x + cos * v.y)
}

/// Mean Euclidean distance of interleaved (x, y) sequences.
fn mean_displacement(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() / 2;
    (0..n)
        .map(|k| DVec2::new(a[2 * k] - b[2 * k], a[2 * k + 1] - b[2 * k + 1]).length())
        .sum::<f64>()
        / n.max(1) as f64
}

/// Mean displacement of the cumulative sums of interleaved increment sequences.
fn mean_cumulative_displacement(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() / 2;
    let (mut ea, mut eb, mut sum) = (DVec2::ZERO, DVec2::ZERO, 0.0);
    for k in 0..n {
        ea += DVec2::new(a[2 * k], a[2 * k + 1]);
        eb += DVec2::new(b[2 * k], b[2 * k + 1]);
        sum += (ea - eb).length();
    }
    sum / n.max(1) as f64
}

/// The map-free linear model (see the module docs).
pub struct RidgePlain;

impl RidgePlain {
    pub const FEATURES: usize = 2 * (T_H - 1) + 2 * T_H;
    pub const TARGETS: usize = 2 * T_F;

    pub fn trainer() -> RidgeTrainer {
        RidgeTrainer::new(Self::FEATURES, Self::TARGETS, mean_displacement)
    }

    /// Features at observation `current`; `None` without a full history.
    pub fn features(track: &Track, current: usize) -> Option<Vec<f64>> {
        let first = (current + 1).checked_sub(T_H)?;
        let now = track.points.get(current)?;
        let (sin, cos) = (-now.yaw).sin_cos();
        let mut x = Vec::with_capacity(Self::FEATURES);
        for p in &track.points[first..current] {
            let r = rotate(p.pos - now.pos, cos, sin);
            x.extend([r.x, r.y]);
        }
        for i in first..=current {
            let r = rotate(velocity(track, i), cos, sin);
            x.extend([r.x, r.y]);
        }
        Some(x)
    }

    /// Targets at observation `current`; `None` without a full future.
    pub fn targets(track: &Track, current: usize) -> Option<Vec<f64>> {
        let now = track.points.get(current)?;
        let future = track.points.get(current + 1..=current + T_F)?;
        let (sin, cos) = (-now.yaw).sin_cos();
        Some(
            future
                .iter()
                .flat_map(|p| {
                    let r = rotate(p.pos - now.pos, cos, sin);
                    [r.x, r.y]
                })
                .collect(),
        )
    }

    pub fn predict(model: &LinearModel, track: &Track, current: usize) -> Option<Trajectory> {
        let now = track.points.get(current)?;
        let y = model.predict(&Self::features(track, current)?);
        let (sin, cos) = now.yaw.sin_cos();
        Some(std::array::from_fn(|k| {
            now.pos + rotate(DVec2::new(y[2 * k], y[2 * k + 1]), cos, sin)
        }))
    }
}

/// Stop lines farther ahead or behind than this are not seen.
const STOP_RANGE_M: f64 = 40.0;
pub const STOP_FEATURES: usize = 5;

/// What the path's full stops (not its yield lines) say at arc length `s` and speed
/// `speed`: of the next one within [`STOP_RANGE_M`], that it is there, its nearness (1 at
/// the line, 0 at the range) and the braking (m/s², at most 10) that stopping at it would
/// take; of the last one passed within the range, that it is there and its nearness. All 0
/// out of range.
fn stop_line_features(path: &ReferencePath, s: f64, speed: f64) -> [f64; STOP_FEATURES] {
    let mut out = [0.0; STOP_FEATURES];
    if let Some(gap) = path.next_full_stop(s).map(|stop| stop - s)
        && gap < STOP_RANGE_M
    {
        out[0] = 1.0;
        out[1] = 1.0 - gap / STOP_RANGE_M;
        out[2] = (speed.max(0.0).powi(2) / (2.0 * gap.max(1.0))).min(10.0);
    }
    if let Some(past) = path
        .full_stop_s
        .iter()
        .rev()
        .find(|&&x| x < s)
        .map(|x| s - x)
        && past < STOP_RANGE_M
    {
        out[3] = 1.0;
        out[4] = 1.0 - past / STOP_RANGE_M;
    }
    out
}

/// ridge_path's two fitted parts: the motion model on every path, and the stop-line
/// correction, fitted after it on its residuals and applied on paths with full stops only, so
/// that on a map without them (or one that does not draw them) ridge_path is the motion model
/// alone, exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgePathModels<'a> {
    pub motion: &'a LinearModel,
    pub stop: Option<&'a LinearModel>,
}

/// The Frenet linear model along the reference path (see the module docs).
pub struct RidgePath;

impl RidgePath {
    pub const FEATURES: usize = 2 * (T_H - 1) + 1 + T_H + 1;
    pub const TARGETS: usize = 2 * T_F;

    pub fn trainer() -> RidgeTrainer {
        RidgeTrainer::new(Self::FEATURES, Self::TARGETS, mean_cumulative_displacement)
    }

    pub fn features(
        map: &Map,
        track: &Track,
        route: &TrackPath,
        current: usize,
    ) -> Option<Vec<f64>> {
        let first = (current + 1).checked_sub(T_H)?;
        let f = route.frenet.get(first..=current)?;
        let line = &map.path(route.path).line;
        let mut x = Vec::with_capacity(Self::FEATURES);
        for w in f.windows(2) {
            x.push(driven(line, w[0], w[1]));
        }
        for w in f.windows(2) {
            x.push(w[1].d - w[0].d);
        }
        x.push(f[T_H - 1].d);
        let mut heading_now = 0.0;
        for (i, fi) in f.iter().enumerate() {
            let p = &track.points[first + i];
            let (speed, heading) =
                along_path(map, route.path, *fi, velocity(track, first + i), p.yaw);
            x.push(speed);
            heading_now = heading;
        }
        x.push(heading_now);
        Some(x)
    }

    pub fn targets(map: &Map, route: &TrackPath, current: usize) -> Option<Vec<f64>> {
        let f = route.frenet.get(current..=current + T_F)?;
        let line = &map.path(route.path).line;
        Some(
            f.windows(2)
                .flat_map(|w| [driven(line, w[0], w[1]), w[1].d - w[0].d])
                .collect(),
        )
    }

    /// The stop-line features at window `current` (see [`stop_line_features`]); `None` on a
    /// path without full stops.
    pub fn stop_features(
        map: &Map,
        track: &Track,
        route: &TrackPath,
        current: usize,
    ) -> Option<[f64; STOP_FEATURES]> {
        let path = map.path(route.path);
        if path.full_stop_s.is_empty() {
            return None;
        }
        let f = *route.frenet.get(current)?;
        let p = track.points.get(current)?;
        let (speed, _) = along_path(map, route.path, f, velocity(track, current), p.yaw);
        Some(stop_line_features(path, f.s, speed))
    }

    /// A trainer for the stop-line correction, fitted on what the motion model leaves.
    pub fn stop_trainer() -> RidgeTrainer {
        RidgeTrainer::new(STOP_FEATURES, Self::TARGETS, mean_cumulative_displacement)
    }

    /// The predicted increments: the motion model's, plus the stop-line correction where the
    /// path has full stops and one was fitted.
    pub fn increments(
        models: RidgePathModels<'_>,
        map: &Map,
        track: &Track,
        route: &TrackPath,
        current: usize,
    ) -> Option<Vec<f64>> {
        let mut y = models
            .motion
            .predict(&Self::features(map, track, route, current)?);
        if let Some(stop) = models.stop
            && let Some(z) = Self::stop_features(map, track, route, current)
        {
            for (a, b) in y.iter_mut().zip(stop.predict(&z)) {
                *a += b;
            }
        }
        Some(y)
    }

    pub fn predict(
        models: RidgePathModels<'_>,
        map: &Map,
        track: &Track,
        route: &TrackPath,
        current: usize,
    ) -> Option<Trajectory> {
        let y = Self::increments(models, map, track, route, current)?;
        let line: &Polyline = &map.path(route.path).line;
        let mut f: Frenet = route.frenet[current];
        Some(std::array::from_fn(|k| {
            // Midpoint rule: the scale at the middle of the step, as `driven` measures it.
            let (dist, dd) = (y[2 * k], y[2 * k + 1]);
            let half = Frenet {
                s: f.s + 0.5 * dist / line.scale_at(f),
                d: f.d + 0.5 * dd,
            };
            f.s += dist / line.scale_at(half);
            f.d += dd;
            line.to_cartesian(f)
        }))
    }
}

/// Distance driven along the path from `a` to `b`: the increment of s scaled to the vehicle's
/// lateral offset (at the step's midpoint), so that a steady speed is a steady increment on the
/// inside of a bend as on the outside and on a straight.
fn driven(line: &Polyline, a: Frenet, b: Frenet) -> f64 {
    let mid = Frenet {
        s: 0.5 * (a.s + b.s),
        d: 0.5 * (a.d + b.d),
    };
    (b.s - a.s) * line.scale_at(mid)
}

/// Both fitted linear baselines.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeModels {
    pub plain: RidgeFit,
    pub path: RidgeFit,
    /// The stop-line correction of ridge_path; `None` where no fit path has full stops.
    pub path_stop: Option<RidgeFit>,
}

impl RidgeModels {
    pub fn ridge_path(&self) -> RidgePathModels<'_> {
        RidgePathModels {
            motion: &self.path.model,
            stop: self.path_stop.as_ref().map(|f| &f.model),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_linear_map() {
        // y = x A + b with a known A, plus a little noise; ridge at tiny α must recover it.
        let (p, q) = (5, 3);
        let a: Vec<f64> = (0..p * q).map(|i| (i as f64 * 0.37).sin()).collect();
        let b = [0.5, -1.0, 2.0];
        let mut trainer = RidgeTrainer::new(p, q, mean_displacement);
        let mut state = 12345u64;
        let mut rand = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for r in 0..2000 {
            let x: Vec<f64> = (0..p).map(|i| rand() * (i + 1) as f64 + 3.0).collect();
            let y: Vec<f64> = (0..q)
                .map(|c| b[c] + (0..p).map(|i| x[i] * a[i * q + c]).sum::<f64>() + 1e-3 * rand())
                .collect();
            trainer.add(&x, &y, r % 5 == 0);
        }
        let fit = trainer.finish().unwrap();
        assert!(fit.alpha <= 1e-4, "chose alpha {}", fit.alpha);
        let x = [1.0, -2.0, 0.5, 4.0, 0.0];
        let y = fit.model.predict(&x);
        for c in 0..q {
            let truth = b[c] + (0..p).map(|i| x[i] * a[i * q + c]).sum::<f64>();
            assert!(
                (y[c] - truth).abs() < 1e-2,
                "output {c}: {} vs {truth}",
                y[c]
            );
        }
    }
}
