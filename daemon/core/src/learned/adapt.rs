//! Online adaptation of one vehicle's EDN output layer by the modified extended Kalman filter
//! MEKF_λ (the paper's Appendix C, Algorithm 1, as the reference MEKF_MAME implements it),
//! with τ = 1: after each perception step the error of the first predicted position, made one
//! step ago, against where the vehicle is now, corrects the parameters θ of the output layer.
//!
//! - θ: the output layer (`[dense, 2]` weight and bias, [`super::net::OutputLayer`]), starting
//!   at the trained values; P₀ = p0 · I, R = σ_r · I (2 × 2), Q = σ_q · I.
//! - The first predicted position is linear in θ (`y₁ = y₀ + s (Wᵀ a₁ + b)`, `a₁` the decoder's
//!   last hidden layer at step 1, `s` [`OUTPUT_SCALE`]), so its Jacobian H (2 × n) is exact:
//!   `∂y₁,c / ∂W[i, c] = s a₁[i]`, `∂y₁,c / ∂b[c] = s`.
//! - K = P Hᵀ (H P Hᵀ + R)⁻¹; θ += K e; P = λ⁻¹ (P − K H P + Q) (the paper prints the last
//!   with a typo; this is the reference's form).
//! - Guards: P is kept symmetric; a non-finite value, an error beyond [`MAX_ERROR_M`] or a
//!   parameter drift beyond [`MAX_DRIFT`] resets the filter to the trained layer.

use super::net::OUTPUT_SCALE;

/// An error this large (m, one step) is a track or map problem, not a driving style.
pub const MAX_ERROR_M: f32 = 2.0;
/// Largest |θ − θ₀| of any parameter before the state is judged diverged.
pub const MAX_DRIFT: f32 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MekfConfig {
    pub p0: f32,
    pub lambda: f32,
    pub sigma_r: f32,
    pub sigma_q: f32,
}

impl Default for MekfConfig {
    /// MEKF_MAME's defaults but σ_r: its 1 (m²) barely moves θ on centimetre errors. Swept on
    /// MA 010–011 (σ_r 1, 1e-2, 1e-3, 1e-4, 1e-6; λ 1 − 1e-6, 0.999, 0.99, 0.9; p0 1e-3 to 1):
    /// smaller σ_r or λ cut the 0.3 s error more (up to 8 %) but raise the 3 s error (up to
    /// 7 %, and diverge at λ 0.9); 1e-2 is the strongest that keeps 3 s within 1 %.
    fn default() -> Self {
        Self {
            p0: 1e-2,
            lambda: 1.0 - 1e-6,
            sigma_r: 1e-2,
            sigma_q: 0.0,
        }
    }
}

/// One vehicle's filter.
#[derive(Debug, Clone)]
pub struct Mekf {
    cfg: MekfConfig,
    base: Vec<f32>,
    pub theta: Vec<f32>,
    /// n × n, row-major.
    p: Vec<f32>,
    /// P Hᵀ, n × 2.
    pht: Vec<f32>,
    pub updates: u64,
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
    /// A filter starting at the trained output layer `base`.
    pub fn new(base: &[f32], cfg: MekfConfig) -> Self {
        let n = base.len();
        let mut f = Self {
            cfg,
            base: base.to_vec(),
            theta: base.to_vec(),
            p: vec![0.0; n * n],
            pht: vec![0.0; 2 * n],
            updates: 0,
            resets: 0,
        };
        f.reset();
        f.resets = 0;
        f
    }

    pub fn reset(&mut self) {
        let n = self.theta.len();
        self.theta.copy_from_slice(&self.base);
        self.p.fill(0.0);
        for i in 0..n {
            self.p[i * n + i] = self.cfg.p0;
        }
        self.resets += 1;
    }

    /// One correction from the first-step error `e` (observed − predicted, m) of the prediction
    /// whose first-step hidden layer was `a1` (the decoder's, [`super::net::Scratch`]'s
    /// `first_features`).
    pub fn update(&mut self, a1: &[f32], e: [f32; 2]) -> Update {
        let n = self.theta.len();
        let dense = (n - 2) / 2;
        if a1.len() != dense
            || !e.iter().all(|v| v.is_finite() && v.abs() <= MAX_ERROR_M)
            || !a1.iter().all(|v| v.is_finite())
        {
            self.reset();
            return Update::Reset;
        }
        // H is sparse: row c has s·a1[i] at 2i + c and s at 2·dense + c.
        let h = |c: usize, j: usize| -> f32 {
            if j < 2 * dense {
                if j % 2 == c {
                    OUTPUT_SCALE * a1[j / 2]
                } else {
                    0.0
                }
            } else if j - 2 * dense == c {
                OUTPUT_SCALE
            } else {
                0.0
            }
        };
        // P Hᵀ (n × 2), exploiting H's sparsity.
        for r in 0..n {
            let row = &self.p[r * n..(r + 1) * n];
            for c in 0..2 {
                let mut acc = OUTPUT_SCALE * row[2 * dense + c];
                for i in 0..dense {
                    acc += row[2 * i + c] * OUTPUT_SCALE * a1[i];
                }
                self.pht[r * 2 + c] = acc;
            }
        }
        // S = H P Hᵀ + R (2 × 2).
        let mut sm = [[0.0f32; 2]; 2];
        for (c, row) in sm.iter_mut().enumerate() {
            for (d, v) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for j in 0..n {
                    let hv = h(c, j);
                    if hv != 0.0 {
                        acc += hv * self.pht[j * 2 + d];
                    }
                }
                *v = acc + if c == d { self.cfg.sigma_r } else { 0.0 };
            }
        }
        let det = sm[0][0] * sm[1][1] - sm[0][1] * sm[1][0];
        if !(det.is_finite() && det > 0.0) {
            self.reset();
            return Update::Reset;
        }
        let inv = [
            [sm[1][1] / det, -sm[0][1] / det],
            [-sm[1][0] / det, sm[0][0] / det],
        ];
        // K = P Hᵀ S⁻¹ (n × 2); θ += K e; P = λ⁻¹ (P − K (P Hᵀ)ᵀ + Q).
        let inv_lambda = 1.0 / self.cfg.lambda;
        let mut k = [0.0f32; 2];
        let mut diverged = false;
        for r in 0..n {
            k[0] = self.pht[r * 2] * inv[0][0] + self.pht[r * 2 + 1] * inv[1][0];
            k[1] = self.pht[r * 2] * inv[0][1] + self.pht[r * 2 + 1] * inv[1][1];
            self.theta[r] += k[0] * e[0] + k[1] * e[1];
            diverged |=
                !self.theta[r].is_finite() || (self.theta[r] - self.base[r]).abs() > MAX_DRIFT;
            // Row r of K H P is k · (P Hᵀ)ᵀ restricted to row r.
            let row = &mut self.p[r * n..(r + 1) * n];
            for (j, v) in row.iter_mut().enumerate() {
                let khp = k[0] * self.pht[j * 2] + k[1] * self.pht[j * 2 + 1];
                *v = (*v - khp + if r == j { self.cfg.sigma_q } else { 0.0 }) * inv_lambda;
            }
        }
        // Keep P symmetric (rounding breaks it slowly) and positive on its diagonal.
        for r in 0..n {
            for j in r + 1..n {
                let m = 0.5 * (self.p[r * n + j] + self.p[j * n + r]);
                self.p[r * n + j] = m;
                self.p[j * n + r] = m;
            }
            diverged |= !(self.p[r * n + r].is_finite() && self.p[r * n + r] > 0.0);
        }
        if diverged {
            self.reset();
            return Update::Reset;
        }
        self.updates += 1;
        Update::Adapted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            assert_eq!(f.update(&a, [q[0] - p[0], q[1] - p[1]]), Update::Adapted);
        }
        let after = err(&f, &probe);
        assert!(after < before / 10.0, "error {before} -> {after}");
    }

    #[test]
    fn absurd_errors_reset_instead_of_diverging() {
        let base = vec![0.1f32; 2 * 4 + 2];
        let mut f = Mekf::new(&base, MekfConfig::default());
        let a = [0.5f32; 4];
        assert_eq!(f.update(&a, [0.01, -0.01]), Update::Adapted);
        assert_ne!(f.theta, base);
        for e in [[50.0, 0.0], [f32::NAN, 0.0], [0.0, f32::INFINITY]] {
            assert_eq!(f.update(&a, e), Update::Reset);
            assert_eq!(f.theta, base);
        }
        assert_eq!(f.update(&[f32::NAN; 4], [0.0, 0.0]), Update::Reset);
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
            g.update(&a, [s, -s]);
            assert!(g.theta.iter().all(|v| v.is_finite()));
        }
    }
}
