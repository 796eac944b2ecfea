//! Online adaptation of one vehicle's EDN output layer by the modified extended Kalman filter
//! MEKF_λ (the paper's Appendix C, Algorithm 1, as the reference MEKF_MAME implements it).
//!
//! At each perception step, the first τ positions of the prediction made τ steps ago are
//! compared with the τ positions observed since (in that prediction's Frenet frame) and the
//! error corrects the parameters θ of the output layer:
//!
//! - θ: the output layer (`[dense, 2]` weight and bias, [`super::net::OutputLayer`]), starting
//!   at the trained values; P₀ = p0 · I, R = σ_r · I (2τ × 2τ), Q = σ_q · I.
//! - The predicted positions and H (2τ × n), their exact Jacobian with respect to θ: by
//!   default re-predicted from that prediction's decoder start with the current θ
//!   ([`MekfConfig::relinearize`], [`super::net::Edn::first_steps_from_context`]); MEKF_MAME
//!   uses the prediction as made, with the θ of then
//!   ([`super::net::Edn::decode_with_jacobian`]).
//! - K = P Hᵀ (H P Hᵀ + R)⁻¹; θ += K e; P = λ⁻¹ (P − K H P + Q) (the paper prints the last
//!   with a typo; this is the reference's form).
//! - Guards: P is kept symmetric; a non-finite value, an error beyond [`MAX_ERROR_M`], a
//!   parameter drift beyond [`MAX_DRIFT`] or an innovation covariance that is not positive
//!   definite resets the filter to the trained layer.
//!
//! [`VehicleAdaptation`] is one vehicle's filter with the memory of its last τ predictions and
//! observations: the one state `hatn eval --adapt` and hatnd keep per vehicle.
//!
//! `filter`: the filter itself; `vehicle`: the per-vehicle state around it.

use hatn_types::T_F;
use serde::{Deserialize, Serialize};

mod filter;
mod vehicle;

pub use filter::{Mekf, Update};
pub use vehicle::{Correction, Replay, VehicleAdaptation};

/// An error this large (m, any coordinate of any adapted step) is a track or map problem, not
/// a driving style.
pub const MAX_ERROR_M: f32 = 2.0;
/// Largest |θ − θ₀| of any parameter before the state is judged diverged.
pub const MAX_DRIFT: f32 = 10.0;
/// Longest adaptation window τ (steps).
pub const MAX_TAU: usize = 10;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MekfConfig {
    /// Initial parameter covariance P₀ = p0 · I.
    pub p0: f32,
    /// Forgetting factor λ (1: remember everything).
    pub lambda: f32,
    /// Measurement noise R = σ_r · I (m²).
    pub sigma_r: f32,
    /// Process noise Q = σ_q · I.
    pub sigma_q: f32,
    /// Steps τ of each correction (1 to [`MAX_TAU`]).
    pub tau: usize,
    /// Decoding steps that use the adapted layer (τ to T_F); the trained layer decodes the
    /// rest. The layer is corrected on τ-step errors, and a correction of the decoder's
    /// residual acts like an acceleration, so its error grows with the square of the horizon:
    /// this keeps it to the near future it was fitted for.
    pub horizon: usize,
    /// Linearise each correction at the current parameters: re-predict the τ observed steps
    /// from the stored decoder start with θ now (error and Jacobian both), instead of using the
    /// prediction made τ steps ago with the θ of then (MEKF_MAME's way). With τ > 1 every
    /// observation enters τ corrections; measured against the stale prediction, the later ones
    /// re-apply what the earlier already corrected, and the filter overshoots.
    pub relinearize: bool,
}

impl Default for MekfConfig {
    /// MEKF_MAME's p0 and λ; τ, σ_r, σ_q and the horizon chosen by `hatn eval --adapt` on
    /// validation recordings (the sweeps are in `CHANGELOG.md`):
    /// - σ_r (m²): small, since the errors corrected are millimetres (MEKF_MAME's 1 barely
    ///   moves θ on them; a much smaller one overshoots and resets).
    /// - τ: 2, the short-term gain's peak; a longer τ fits the re-predicted past better (ADE 1)
    ///   and the near future worse, the paper's trade-off.
    /// - relinearize: on, since at the prediction's parameters (MEKF_MAME) the filter diverges
    ///   from τ = 3.
    /// - horizon: 3, since over all 30 steps the adapted residual acts as an acceleration and
    ///   the 3 s error rises.
    /// - σ_q: some process noise, since without it P collapses along the directions a
    ///   vehicle's errors excite and the filter stops following it; forgetting (λ < 1) does
    ///   about the same, so λ keeps MEKF_MAME's value.
    fn default() -> Self {
        Self {
            p0: 1e-2,
            lambda: 1.0 - 1e-6,
            sigma_r: 1e-5,
            sigma_q: 1e-5,
            tau: 2,
            horizon: 3,
            relinearize: true,
        }
    }
}

impl MekfConfig {
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.p0.is_finite() && self.p0 > 0.0,
            "mekf p0 must be positive, got {}",
            self.p0
        );
        anyhow::ensure!(
            self.lambda > 0.0 && self.lambda <= 1.0,
            "mekf lambda must be in (0, 1], got {}",
            self.lambda
        );
        anyhow::ensure!(
            self.sigma_r.is_finite() && self.sigma_r > 0.0,
            "mekf sigma_r must be positive, got {}",
            self.sigma_r
        );
        anyhow::ensure!(
            self.sigma_q.is_finite() && self.sigma_q >= 0.0,
            "mekf sigma_q must not be negative, got {}",
            self.sigma_q
        );
        anyhow::ensure!(
            (1..=MAX_TAU).contains(&self.tau),
            "mekf tau must be 1 to {MAX_TAU}, got {}",
            self.tau
        );
        anyhow::ensure!(
            (self.tau..=T_F).contains(&self.horizon),
            "mekf horizon must be tau ({}) to {T_F}, got {}",
            self.tau,
            self.horizon
        );
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    use crate::net::OUTPUT_SCALE;

    /// The Jacobian (2 × n) of `y = s (Wᵀ a + b)` with respect to `(W, b)`.
    pub(crate) fn layer_jacobian(a: &[f32]) -> Vec<f32> {
        let dense = a.len();
        let n = 2 * dense + 2;
        let mut h = vec![0.0; 2 * n];
        for c in 0..2 {
            for i in 0..dense {
                h[c * n + 2 * i + c] = OUTPUT_SCALE * a[i];
            }
            h[c * n + 2 * dense + c] = OUTPUT_SCALE;
        }
        h
    }
}
