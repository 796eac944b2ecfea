//! Smoothing of evenly sampled centrelines with curvature continuity.
//!
//! A Whittaker-Henderson smoother (the discrete smoothing spline): the points `x` minimise
//! `|x - y|^2 + lambda |D3 x|^2`, with `D3` the third difference. Penalising the third
//! difference penalises the change of curvature, so the result has continuous curvature, and
//! quadratics (straight lines, steady bends) pass through almost unchanged. The normal
//! equations `(I + lambda D3^T D3) x = y` are banded (half-bandwidth 3), solved by a banded
//! Cholesky in O(n); hand-written because it is twenty lines and needs no dense matrix.

use glam::DVec2;

/// Half-bandwidth of `D3^T D3`.
const BAND: usize = 3;
/// The third-difference stencil.
const STENCIL: [f64; 4] = [-1.0, 3.0, -3.0, 1.0];

/// The smoothing strength at which a wiggle of wavelength `cutoff_m` keeps half its amplitude,
/// for points `step_m` apart (the smoother's gain at angular frequency w is
/// `1 / (1 + lambda (2 sin(w / 2))^6)`).
pub fn lambda_for_cutoff(cutoff_m: f64, step_m: f64) -> f64 {
    let w = std::f64::consts::TAU * step_m / cutoff_m;
    (2.0 * (w / 2.0).sin()).powi(-6)
}

/// Smoothed copy of `y` (see the module docs); fewer than 4 points are returned as they are.
pub fn whittaker(y: &[DVec2], lambda: f64) -> Vec<DVec2> {
    whittaker_weighted(y, &vec![1.0; y.len()], lambda)
}

/// [`whittaker`] with a weight per point: `x` minimises `sum w_i |x_i - y_i|^2 + lambda
/// |D3 x|^2`, so a heavier point is held closer to its datum.
pub fn whittaker_weighted(y: &[DVec2], w: &[f64], lambda: f64) -> Vec<DVec2> {
    let n = y.len();
    if n <= BAND || lambda.is_nan() || lambda <= 0.0 || w.len() != n {
        return y.to_vec();
    }
    // The smoother reproduces sequences linear in the index exactly, so smoothing only the
    // residual from the chord gives the same result; with map coordinates around 1 km and
    // lambda near 1e7, solving for the raw points would lose millimetres to rounding.
    let (first, last) = (y[0], y[n - 1]);
    let chord = |i: usize| first.lerp(last, i as f64 / (n - 1) as f64);
    let residual: Vec<DVec2> = y.iter().enumerate().map(|(i, p)| *p - chord(i)).collect();
    let mut x = solve(&residual, w, lambda);
    for (i, p) in x.iter_mut().enumerate() {
        *p += chord(i);
    }
    x
}

/// [`whittaker`] that keeps every point within `max_offset` (metres, to within a few
/// centimetres) of its datum: where the smoothed line strays further, those points' weights
/// grow and the line is smoothed again, so a strong smoothing rounds gentle bends as it
/// likes but cannot carry a sharp corner off into the next lane.
pub fn whittaker_within(y: &[DVec2], lambda: f64, max_offset: f64) -> Vec<DVec2> {
    /// Re-weightings tried; each one brings the worst points most of the way to the bound.
    const ROUNDS: usize = 12;
    let mut w = vec![1.0; y.len()];
    let mut x = whittaker(y, lambda);
    for _ in 0..ROUNDS {
        let mut strayed = false;
        for ((wi, xi), yi) in w.iter_mut().zip(&x).zip(y) {
            let offset = xi.distance(*yi);
            if offset > max_offset {
                *wi *= (offset / max_offset).powi(4).min(1e6);
                strayed = true;
            }
        }
        if !strayed {
            break;
        }
        x = whittaker_weighted(y, &w, lambda);
    }
    x
}

/// Solves `(W + lambda D3^T D3) x = W y`.
fn solve(y: &[DVec2], w: &[f64], lambda: f64) -> Vec<DVec2> {
    let n = y.len();
    // a[i][k] = A[i][i - k], the lower band of A = W + lambda D^T D.
    let mut a = vec![[0.0f64; BAND + 1]; n];
    for r in 0..n - BAND {
        for (p, cp) in STENCIL.iter().enumerate() {
            for (q, cq) in STENCIL.iter().enumerate().take(p + 1) {
                a[r + p][p - q] += lambda * cp * cq;
            }
        }
    }
    for (row, wi) in a.iter_mut().zip(w) {
        row[0] += wi;
    }
    // In-place banded Cholesky: a becomes L (A is positive definite: positive weights plus a
    // Gram matrix).
    for i in 0..n {
        for k in (0..=BAND.min(i)).rev() {
            let j = i - k;
            let mut sum = a[i][k];
            for m in (j.saturating_sub(BAND)).max(i.saturating_sub(BAND))..j {
                sum -= a[i][i - m] * a[j][j - m];
            }
            a[i][k] = if k == 0 {
                sum.max(1e-300).sqrt()
            } else {
                sum / a[j][0]
            };
        }
    }
    let mut x: Vec<DVec2> = y.iter().zip(w).map(|(p, wi)| *p * *wi).collect();
    for i in 0..n {
        let mut v = x[i];
        for k in 1..=BAND.min(i) {
            v -= x[i - k] * a[i][k];
        }
        x[i] = v / a[i][0];
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in 1..=BAND.min(n - 1 - i) {
            v -= x[i + k] * a[i + k][k];
        }
        x[i] = v / a[i][0];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_parabolas_and_removes_wiggles() {
        let pts: Vec<DVec2> = (0..200)
            .map(|i| {
                let x = i as f64 * 0.5;
                DVec2::new(x, 0.01 * x * x)
            })
            .collect();
        let out = whittaker(&pts, 1000.0);
        for (a, b) in pts.iter().zip(&out) {
            assert!(a.distance(*b) < 1e-6, "{a} -> {b}");
        }
        // A 2 m wiggle (4 samples per period) of 10 cm on a line: nearly gone.
        let wiggly: Vec<DVec2> = (0..200)
            .map(|i| {
                DVec2::new(
                    i as f64 * 0.5,
                    0.1 * (i as f64 * std::f64::consts::FRAC_PI_2).sin(),
                )
            })
            .collect();
        let out = whittaker(&wiggly, 1000.0);
        for p in &out[20..180] {
            assert!(p.y.abs() < 1e-3, "{p}");
        }
    }

    #[test]
    fn a_bounded_smoothing_rounds_a_corner_within_the_bound() {
        // A right-angled corner sampled every 0.5 m: smoothing as strongly as reference paths
        // are smoothed cuts it by metres; bounded, by at most 1 m, and still smoothly.
        let pts: Vec<DVec2> = (0..400)
            .map(|i| {
                let t = i as f64 * 0.5;
                if t < 100.0 {
                    DVec2::new(t, 0.0)
                } else {
                    DVec2::new(100.0, t - 100.0)
                }
            })
            .collect();
        let lambda = lambda_for_cutoff(60.0, 0.5);
        let free = whittaker(&pts, lambda);
        let cut = |x: &[DVec2]| {
            x.iter()
                .zip(&pts)
                .map(|(a, b)| a.distance(*b))
                .fold(0.0, f64::max)
        };
        assert!(cut(&free) > 3.0, "unbounded cut {}", cut(&free));
        let bounded = whittaker_within(&pts, lambda, 1.0);
        assert!(cut(&bounded) < 1.05, "bounded cut {}", cut(&bounded));
        // No kink left: the turn per 0.5 m step changes gradually (continuous curvature).
        let turn = |i: usize| {
            let (a, b) = (bounded[i] - bounded[i - 1], bounded[i + 1] - bounded[i]);
            a.perp_dot(b).atan2(a.dot(b))
        };
        // A circular arc cutting the corner by 1 m has a radius of 2.4 m; the bounded line
        // bends no tighter than 4 m (0.125 rad per 0.5 m step).
        for i in 2..bounded.len() - 2 {
            assert!(turn(i).abs() < 0.125, "turn {} at {i}", turn(i));
            assert!((turn(i + 1) - turn(i)).abs() < 0.01, "turn jumps at {i}");
        }
        // Points already within the bound are smoothed as before.
        let gentle: Vec<DVec2> = (0..200)
            .map(|i| DVec2::new(i as f64 * 0.5, (i as f64 * 0.02).sin()))
            .collect();
        assert_eq!(
            whittaker_within(&gentle, 1000.0, 5.0),
            whittaker(&gentle, 1000.0)
        );
    }

    #[test]
    fn a_roundabout_ring_moves_inwards_by_half_a_metre_at_most() {
        // Entry straight, three quarters of a 20 m ring, exit straight, every 0.5 m. At the
        // reference paths' 60 m the ring's middle moves inwards by 0.5 m (2.5 % of its
        // radius; 0.3 m at 40 m, 1.8 m at 100 m), the joints with the straights by 0.9 m.
        let r = 20.0;
        let arc = 1.5 * std::f64::consts::PI * r;
        let at = |t: f64| -> DVec2 {
            if t < 40.0 {
                DVec2::new(t - 40.0, -r)
            } else if t < 40.0 + arc {
                let a = (t - 40.0) / r;
                DVec2::new(r * a.sin(), -r * a.cos())
            } else {
                DVec2::new(-r, 0.0) + DVec2::new(0.0, -(t - 40.0 - arc))
            }
        };
        let n = ((80.0 + arc) / 0.5) as usize;
        let pts: Vec<DVec2> = (0..=n).map(|i| at(i as f64 * 0.5)).collect();
        let out = whittaker_within(&pts, lambda_for_cutoff(60.0, 0.5), 2.5);
        let mid = (40.0 + 0.5 * arc) / 0.5;
        let off = |i: usize| (out[i].length() - r).abs();
        let worst_middle = (mid as usize - 20..mid as usize + 20)
            .map(off)
            .fold(0.0, f64::max);
        let worst = (0..out.len())
            .map(|i| out[i].distance(pts[i]))
            .fold(0.0, f64::max);
        assert!(
            worst_middle < 0.6,
            "the ring's middle moved by {worst_middle} m"
        );
        assert!(worst < 1.0, "moved by {worst} m");
    }

    #[test]
    fn matches_a_dense_solve() {
        let y: Vec<DVec2> = (0..9)
            .map(|i| DVec2::new(i as f64, ((i * 7) % 5) as f64))
            .collect();
        let lambda = 3.0;
        let x = whittaker(&y, lambda);
        // Residual of (I + lambda D^T D) x = y, computed densely.
        let n = y.len();
        let mut dx = vec![DVec2::ZERO; n - 3];
        for r in 0..n - 3 {
            for (p, c) in STENCIL.iter().enumerate() {
                dx[r] += x[r + p] * *c;
            }
        }
        let mut ax = x.clone();
        for r in 0..n - 3 {
            for (p, c) in STENCIL.iter().enumerate() {
                ax[r + p] += dx[r] * (*c * lambda);
            }
        }
        for (a, b) in ax.iter().zip(&y) {
            assert!(a.distance(*b) < 1e-9, "{a} vs {b}");
        }
    }
}
