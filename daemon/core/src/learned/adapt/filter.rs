//! The MEKF_λ of one vehicle's output layer (see the module above for the update it runs).

use super::{MAX_DRIFT, MAX_ERROR_M, MAX_TAU, MekfConfig};
use crate::baselines::linalg::{cholesky, cholesky_solve};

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
    /// H in f64, m × n.
    h: Vec<f64>,
    /// (P Hᵀ)ᵀ = H P, m × n (rows contiguous, so every product below runs along rows).
    hp: Vec<f64>,
    /// H P Hᵀ + R, then its Cholesky factor, m × m.
    s: Vec<f64>,
    /// Kᵀ = S⁻¹ H P, m × n.
    kt: Vec<f64>,
    /// Mean diagonal of the innovation covariance H P Hᵀ + R at the last correction (m²): how
    /// far the filter expected the corrected positions to fall from its prediction.
    pub innovation_variance: f64,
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
            h: vec![0.0; m * n],
            hp: vec![0.0; m * n],
            s: vec![0.0; m * m],
            kt: vec![0.0; m * n],
            innovation_variance: 0.0,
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
        self.innovation_variance = 0.0;
        self.updates = 0;
        self.resets += 1;
    }

    /// Floating-point operations of one update with `m` outputs over `n` parameters: H P,
    /// H P Hᵀ (its lower half), the gain's solve, θ, and P's upper triangle (the Cholesky
    /// factor of the m × m matrix is negligible).
    pub fn update_flops(n: usize, m: usize) -> u64 {
        (2 * n * n * m + m * (m + 1) * n + 2 * n * m * m + 2 * n * m + n * (n + 1) * m) as u64
    }

    /// One correction from the error `e` (observed − predicted, m, `m` values) of a prediction
    /// whose Jacobian was `h` (`m × n`, row-major).
    pub fn update(&mut self, h: &[f32], e: &[f32]) -> Update {
        #[cfg(target_arch = "x86_64")]
        if crate::learned::kernels::wide() {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            return unsafe { self.update_wide(h, e) };
        }
        self.update_body(h, e)
    }

    /// [`Mekf::update`] compiled for AVX2 and FMA (four f64 lanes; the same arithmetic, in
    /// the same order, as the portable build).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn update_wide(&mut self, h: &[f32], e: &[f32]) -> Update {
        self.update_body(h, e)
    }

    #[inline(always)]
    fn update_body(&mut self, h: &[f32], e: &[f32]) -> Update {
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
        for (to, from) in self.h[..m * n].iter_mut().zip(h) {
            *to = f64::from(*from);
        }
        let h = &self.h[..m * n];
        // H P (m × n): P is symmetric, so row c is P h_c. Row by row of P, so each is read
        // from memory once for all m products (P is 130 × 130 f64, 135 KB a vehicle).
        for j in 0..n {
            let pj = &self.p[j * n..(j + 1) * n];
            for c in 0..m {
                self.hp[c * n + j] = dot(pj, &h[c * n..(c + 1) * n]);
            }
        }
        // S = H P Hᵀ + R (m × m), then its Cholesky factor L (lower, in place).
        let s = &mut self.s[..m * m];
        for a in 0..m {
            for b in 0..=a {
                let v = dot(&h[a * n..(a + 1) * n], &self.hp[b * n..(b + 1) * n])
                    + if a == b {
                        f64::from(self.cfg.sigma_r)
                    } else {
                        0.0
                    };
                s[a * m + b] = v;
                s[b * m + a] = v;
            }
        }
        self.innovation_variance = (0..m).map(|a| s[a * m + a]).sum::<f64>() / m as f64;
        if cholesky(s, m).is_err() {
            self.reset();
            return Update::Reset;
        }
        // Kᵀ = S⁻¹ H P: one solve with n right-hand sides.
        let kt = &mut self.kt[..m * n];
        kt.copy_from_slice(&self.hp[..m * n]);
        cholesky_solve(s, m, kt, n);
        // θ += K e; P = λ⁻¹ (P − K H P + Q), which is symmetric: its upper triangle is
        // computed (row by row, along rows) and mirrored, so rounding never breaks symmetry.
        let inv_lambda = 1.0 / f64::from(self.cfg.lambda);
        let sigma_q = f64::from(self.cfg.sigma_q);
        let mut diverged = false;
        for r in 0..n {
            let step: f64 = (0..m).map(|c| kt[c * n + r] * f64::from(e[c])).sum();
            self.theta[r] += step as f32;
            diverged |=
                !self.theta[r].is_finite() || (self.theta[r] - self.base[r]).abs() > MAX_DRIFT;
            let row = &mut self.p[r * n + r..(r + 1) * n];
            for c in 0..m {
                let k = kt[c * n + r];
                for (v, hp) in row.iter_mut().zip(&self.hp[c * n + r..(c + 1) * n]) {
                    *v -= k * hp;
                }
            }
            row[0] += sigma_q;
            for v in row.iter_mut() {
                *v *= inv_lambda;
            }
            diverged |= !(row[0].is_finite() && row[0] > 0.0);
        }
        // The mirror in tiles, so the column-wise writes stay within a few cache lines.
        const TILE: usize = 16;
        for r0 in (0..n).step_by(TILE) {
            for j0 in (r0..n).step_by(TILE) {
                for r in r0..(r0 + TILE).min(n) {
                    for j in j0.max(r + 1)..(j0 + TILE).min(n) {
                        self.p[j * n + r] = self.p[r * n + j];
                    }
                }
            }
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

/// `a · b` in four independent sums, so it pipelines and vectorises (a single running sum
/// must add in order).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (a4, a_rest) = a.split_at(a.len() - a.len() % 4);
    let (b4, b_rest) = b.split_at(a4.len().min(b.len()));
    for (x, y) in a4.chunks_exact(4).zip(b4.chunks_exact(4)) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = a_rest.iter().zip(b_rest).map(|(x, y)| x * y).sum();
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::adapt::test_support::layer_jacobian;
    use crate::learned::net::OUTPUT_SCALE;
    use hatn_types::T_F;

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
