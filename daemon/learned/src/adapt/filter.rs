//! The MEKF_λ of one vehicle's output layer (see the module above for the update it runs).

use super::{MAX_DRIFT, MAX_ERROR_M, MAX_TAU, MekfConfig};
use crate::numeric::linalg::{cholesky, cholesky_solve};

/// One vehicle's filter.
#[derive(Debug, Clone)]
pub struct Mekf {
    cfg: MekfConfig,
    base: Vec<f32>,
    pub theta: Vec<f32>,
    /// P's upper triangle, packed by rows (row r holds columns r..n, from [`row_start`]): P is
    /// symmetric, and this halves what each update reads and writes and what each vehicle
    /// holds (68 KB for 130 parameters, against 135 KB for all of P). The filter's own arithmetic is in f64:
    /// with τ > 2 the rows of H are nearly parallel (successive positions), H P Hᵀ spans four
    /// or five decades above R, and f32 loses P's positive definiteness within a few hundred
    /// corrections.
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
            p: vec![0.0; row_start(n, n)],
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
            self.p[row_start(n, i)] = f64::from(self.cfg.p0);
        }
        self.innovation_variance = 0.0;
        self.updates = 0;
        self.resets += 1;
    }

    /// Floating-point operations of one update with `m` outputs over `n` parameters: H P
    /// (from P's upper triangle, each of its off-diagonal entries used twice), H P Hᵀ (its
    /// lower half), the gain's solve, θ, and P's upper triangle (the Cholesky factor of the
    /// m × m matrix is negligible).
    pub fn update_flops(n: usize, m: usize) -> u64 {
        (2 * n * n * m + m * (m + 1) * n + 2 * n * m * m + 2 * n * m + n * (n + 1) * m) as u64
    }

    /// One correction from the error `e` (observed − predicted, m, `m` values) of a prediction
    /// whose Jacobian was `h` (`m × n`, row-major).
    pub fn update(&mut self, h: &[f32], e: &[f32]) -> Update {
        #[cfg(target_arch = "x86_64")]
        if crate::numeric::kernels::wide() {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            return unsafe { self.update_wide(h, e) };
        }
        self.update_body::<false>(h, e)
    }

    /// [`Mekf::update`] compiled for AVX2 and FMA (four f64 lanes; the same arithmetic, in
    /// the same order, as the portable build).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn update_wide(&mut self, h: &[f32], e: &[f32]) -> Update {
        self.update_body::<true>(h, e)
    }

    #[inline(always)]
    fn update_body<const WIDE: bool>(&mut self, h: &[f32], e: &[f32]) -> Update {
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
        // H P (m × n): P is symmetric, so row c is P h_c, formed from P's upper triangle row
        // by row: row j gives (P h_c)_j its part from columns j.. and adds h_c[j] P[j, i] to
        // (P h_c)_i for i > j (the lower half's P[i, j]).
        let hp = &mut self.hp[..m * n];
        hp.fill(0.0);
        for j in 0..n {
            let row = &self.p[row_start(n, j)..row_start(n, j + 1)];
            let mut c = 0;
            #[cfg(target_arch = "x86_64")]
            if WIDE {
                while c + 4 <= m {
                    // SAFETY: WIDE is only set where the CPU has AVX2 (`Mekf::update_wide`).
                    unsafe { symmetric_rows_avx::<4>(row, j, n, h, c, hp) };
                    c += 4;
                }
                while c < m {
                    // SAFETY: as above.
                    unsafe { symmetric_rows_avx::<1>(row, j, n, h, c, hp) };
                    c += 1;
                }
            }
            for c in c..m {
                symmetric_row(row, j, n, h, c, hp);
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
        // θ += K e; P = λ⁻¹ (P − K H P + Q), which is symmetric: its upper triangle is all that
        // is kept, computed row by row along rows.
        let inv_lambda = 1.0 / f64::from(self.cfg.lambda);
        let sigma_q = f64::from(self.cfg.sigma_q);
        let mut diverged = false;
        for r in 0..n {
            let step: f64 = (0..m).map(|c| kt[c * n + r] * f64::from(e[c])).sum();
            self.theta[r] += step as f32;
            diverged |=
                !self.theta[r].is_finite() || (self.theta[r] - self.base[r]).abs() > MAX_DRIFT;
            let row = &mut self.p[row_start(n, r)..row_start(n, r + 1)];
            let hp_row = |c: usize| &self.hp[c * n + r..(c + 1) * n];
            let mut c = 0;
            while c + 4 <= m {
                let k = [0, 1, 2, 3].map(|g| kt[(c + g) * n + r]);
                downdate::<WIDE, 4>(row, k, [0, 1, 2, 3].map(|g| hp_row(c + g)));
                c += 4;
            }
            while c < m {
                downdate::<WIDE, 1>(row, [kt[c * n + r]], [hp_row(c)]);
                c += 1;
            }
            row[0] += sigma_q;
            for v in row.iter_mut() {
                *v *= inv_lambda;
            }
            diverged |= !(row[0].is_finite() && row[0] > 0.0);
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

/// Where row `r` of an `n × n` upper triangle packed by rows starts (`row_start(n, n)`: its
/// length).
#[inline(always)]
fn row_start(n: usize, r: usize) -> usize {
    r * (2 * n - r + 1) / 2
}

/// Row `j` of P's upper triangle (`row`, columns `j..n`) into row `c` of H P (`hp`, `m × n`,
/// from H `h`): `hp_c[j] += row · h_c[j..]`, and `hp_c[i] += h_c[j] row[i - j]` for `i > j`.
/// The portable build's; [`symmetric_rows_avx`] is the same arithmetic in the same order.
#[inline(always)]
fn symmetric_row(row: &[f64], j: usize, n: usize, h: &[f64], c: usize, hp: &mut [f64]) {
    let hc = &h[c * n + j..(c + 1) * n];
    let out = &mut hp[c * n + j..(c + 1) * n];
    let len = row.len().min(hc.len()).min(out.len());
    let (row, hc, out) = (&row[..len], &hc[..len], &mut out[..len]);
    let hj = hc[0];
    // What rows before j gave hp_c[j]; the scaled add below also adds P[j, j] h_c[j] to it,
    // which the dot product already has.
    let before = out[0];
    let whole = len / 8 * 8;
    // Eight partial sums, four lanes by two: two vectors' worth, so the adds do not wait on
    // each other (the compiler's own vectorisation of this loop was scalar code, hence the
    // AVX2 version by hand).
    let (mut lo, mut hi) = ([0.0f64; 4], [0.0f64; 4]);
    for i in (0..whole).step_by(8) {
        for l in 0..4 {
            lo[l] += row[i + l] * hc[i + l];
            hi[l] += row[i + 4 + l] * hc[i + 4 + l];
            out[i + l] += row[i + l] * hj;
            out[i + 4 + l] += row[i + 4 + l] * hj;
        }
    }
    let mut tail = 0.0;
    for i in whole..len {
        tail += row[i] * hc[i];
        out[i] += row[i] * hj;
    }
    let sum: [f64; 4] = std::array::from_fn(|l| lo[l] + hi[l]);
    out[0] = before + ((sum[0] + sum[2]) + (sum[1] + sum[3]) + tail);
}

/// [`symmetric_row`] for rows `c .. c + G` of H at once in AVX2 (each vector of P's row loaded
/// once for all of them), with the same arithmetic in the same order as `G` calls of it:
/// lanes `l` and `l + 4` of each eight summed apart, then lane by lane.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn symmetric_rows_avx<const G: usize>(
    row: &[f64],
    j: usize,
    n: usize,
    h: &[f64],
    c: usize,
    hp: &mut [f64],
) {
    use std::arch::x86_64::*;
    let len = n - j;
    assert!(row.len() >= len && (c + G) * n <= h.len().min(hp.len()));
    let whole = len / 8 * 8;
    let at = |g: usize| (c + g) * n + j;
    let hj: [f64; G] = std::array::from_fn(|g| h[at(g)]);
    let before: [f64; G] = std::array::from_fn(|g| hp[at(g)]);
    let scale = hj.map(|v| _mm256_set1_pd(v));
    let mut lo = [_mm256_setzero_pd(); G];
    let mut hi = [_mm256_setzero_pd(); G];
    let p = row.as_ptr();
    let x = h.as_ptr();
    let y = hp.as_mut_ptr();
    for i in (0..whole).step_by(8) {
        // SAFETY: i + 8 <= whole <= len, so every access is within row j of the triangle and
        // within rows c .. c + G of H and H P (asserted above).
        unsafe {
            let (p0, p1) = (_mm256_loadu_pd(p.add(i)), _mm256_loadu_pd(p.add(i + 4)));
            for g in 0..G {
                let o = at(g) + i;
                let (x0, x1) = (_mm256_loadu_pd(x.add(o)), _mm256_loadu_pd(x.add(o + 4)));
                lo[g] = _mm256_add_pd(lo[g], _mm256_mul_pd(p0, x0));
                hi[g] = _mm256_add_pd(hi[g], _mm256_mul_pd(p1, x1));
                let (y0, y1) = (_mm256_loadu_pd(y.add(o)), _mm256_loadu_pd(y.add(o + 4)));
                _mm256_storeu_pd(y.add(o), _mm256_add_pd(y0, _mm256_mul_pd(p0, scale[g])));
                _mm256_storeu_pd(y.add(o + 4), _mm256_add_pd(y1, _mm256_mul_pd(p1, scale[g])));
            }
        }
    }
    for g in 0..G {
        let mut sum = [0.0f64; 4];
        // SAFETY: `sum` is four f64 long.
        unsafe { _mm256_storeu_pd(sum.as_mut_ptr(), _mm256_add_pd(lo[g], hi[g])) };
        let o = at(g);
        let mut tail = 0.0;
        for i in whole..len {
            tail += row[i] * h[o + i];
            hp[o + i] += row[i] * hj[g];
        }
        hp[o] = before[g] + ((sum[0] + sum[2]) + (sum[1] + sum[3]) + tail);
    }
}

/// `row[i] -= Σ_g k[g] hp[g][i]` in the order of g: rows `c .. c + G` of K H P off one row of
/// P's upper triangle, in one pass. `WIDE`: in AVX2, the same arithmetic.
#[inline(always)]
fn downdate<const WIDE: bool, const G: usize>(row: &mut [f64], k: [f64; G], hp: [&[f64]; G]) {
    let len = hp.iter().fold(row.len(), |l, h| l.min(h.len()));
    let row = &mut row[..len];
    let hp = hp.map(|h| &h[..len]);
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if WIDE {
        done = len / 4 * 4;
        // SAFETY: WIDE is only set where the CPU has AVX2 (`Mekf::update_wide`); every slice
        // is `len >= done` long.
        unsafe { downdate_avx(row, k, hp, done) };
    }
    for i in done..len {
        let mut x = row[i];
        for g in 0..G {
            x -= k[g] * hp[g][i];
        }
        row[i] = x;
    }
}

/// [`downdate`]'s first `done` values (a multiple of 4) in AVX2.
///
/// # Safety
/// The CPU has AVX2, and `row` and every `hp[g]` are at least `done` long.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn downdate_avx<const G: usize>(row: &mut [f64], k: [f64; G], hp: [&[f64]; G], done: usize) {
    use std::arch::x86_64::*;
    let k = k.map(|v| _mm256_set1_pd(v));
    let v = row.as_mut_ptr();
    for i in (0..done).step_by(4) {
        // SAFETY: i + 4 <= done, within every slice (the caller's contract).
        unsafe {
            let mut x = _mm256_loadu_pd(v.add(i));
            for g in 0..G {
                x = _mm256_sub_pd(
                    x,
                    _mm256_mul_pd(k[g], _mm256_loadu_pd(hp[g].as_ptr().add(i))),
                );
            }
            _mm256_storeu_pd(v.add(i), x);
        }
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
    use crate::adapt::test_support::layer_jacobian;
    use crate::net::OUTPUT_SCALE;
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
        use crate::features::EDN_IN;
        use crate::net::{Scratch, random_edn};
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

    /// The packed, grouped update against the filter's equations on a dense P, for τ of 1 to
    /// 5 (every group size of H's rows): θ and P agree to rounding over a run of corrections.
    #[test]
    fn the_packed_update_is_the_dense_definition() {
        let n = 2 * 7 + 2;
        for tau in 1..=5 {
            let m = 2 * tau;
            let cfg = MekfConfig {
                p0: 0.5,
                lambda: 0.98,
                sigma_r: 1e-3,
                sigma_q: 1e-4,
                tau,
                horizon: T_F,
                relinearize: false,
            };
            let base: Vec<f32> = (0..n).map(|i| (i as f32 * 0.3).cos() * 0.2).collect();
            let mut f = Mekf::new(&base, cfg);
            let mut p = vec![0.0f64; n * n];
            for i in 0..n {
                p[i * n + i] = 0.5;
            }
            let mut theta: Vec<f64> = base.iter().map(|&v| f64::from(v)).collect();
            for t in 0..12 {
                let h: Vec<f32> = (0..m * n)
                    .map(|i| ((i * 7 + t * 13) as f32 * 0.21).sin() * 0.3)
                    .collect();
                let e: Vec<f32> = (0..m)
                    .map(|i| ((i + 3 * t) as f32 * 0.9).cos() * 0.05)
                    .collect();
                assert_eq!(f.update(&h, &e), Update::Adapted, "tau {tau} step {t}");
                let hd: Vec<f64> = h.iter().map(|&v| f64::from(v)).collect();
                // P Hᵀ (n × m), S = H P Hᵀ + R, K = P Hᵀ S⁻¹ (through Sᵀ = S).
                let mut pht = vec![0.0; n * m];
                for i in 0..n {
                    for c in 0..m {
                        pht[i * m + c] = (0..n).map(|j| p[i * n + j] * hd[c * n + j]).sum();
                    }
                }
                let mut sm = vec![0.0; m * m];
                for a in 0..m {
                    for b in 0..m {
                        sm[a * m + b] = (0..n).map(|j| hd[a * n + j] * pht[j * m + b]).sum::<f64>()
                            + if a == b { 1e-3f32 as f64 } else { 0.0 };
                    }
                }
                cholesky(&mut sm, m).unwrap_or_else(|_| panic!("S not positive definite"));
                // Kᵀ = S⁻¹ (P Hᵀ)ᵀ
                let mut kt = vec![0.0; m * n];
                for c in 0..m {
                    for i in 0..n {
                        kt[c * n + i] = pht[i * m + c];
                    }
                }
                cholesky_solve(&sm, m, &mut kt, n);
                for i in 0..n {
                    theta[i] += (0..m).map(|c| kt[c * n + i] * f64::from(e[c])).sum::<f64>();
                }
                let mut next = vec![0.0; n * n];
                for i in 0..n {
                    for j in 0..n {
                        let khp: f64 = (0..m).map(|c| kt[c * n + i] * pht[j * m + c]).sum();
                        let q = if i == j { 1e-4f32 as f64 } else { 0.0 };
                        next[i * n + j] = (p[i * n + j] - khp + q) / 0.98f32 as f64;
                    }
                }
                p = next;
                for i in 0..n {
                    assert!(
                        (f64::from(f.theta[i]) - theta[i]).abs() < 1e-5,
                        "tau {tau} step {t} theta {i}"
                    );
                    for j in i..n {
                        let got = f.p[row_start(n, i) + j - i];
                        assert!(
                            (got - p[i * n + j]).abs() < 1e-9 * (1.0 + p[i * n + j].abs()),
                            "tau {tau} step {t} P[{i}, {j}]: {got} against {}",
                            p[i * n + j]
                        );
                    }
                }
            }
        }
    }

    /// The AVX2 build of the update and the portable one keep P and θ bit for bit the same
    /// (both add in the same order, neither fuses its multiply-adds), τ of 1 to 3.
    #[test]
    fn the_wide_update_is_the_portable_one() {
        let n = 2 * 9 + 2;
        for tau in 1..=3 {
            let m = 2 * tau;
            let cfg = MekfConfig {
                tau,
                ..MekfConfig::default()
            };
            let base: Vec<f32> = (0..n).map(|i| (i as f32 * 0.3).sin() * 0.2).collect();
            let (mut wide, mut portable) = (Mekf::new(&base, cfg), Mekf::new(&base, cfg));
            for t in 0..8 {
                let h: Vec<f32> = (0..m * n)
                    .map(|i| ((i * 5 + t * 11) as f32 * 0.17).cos() * 0.3)
                    .collect();
                let e: Vec<f32> = (0..m).map(|i| ((i + t) as f32).sin() * 0.02).collect();
                let a = wide.update(&h, &e);
                let b = portable.update_body::<false>(&h, &e);
                assert_eq!(a, b);
                assert_eq!(wide.theta, portable.theta, "tau {tau} step {t}");
                assert_eq!(wide.p, portable.p, "tau {tau} step {t}");
            }
        }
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
