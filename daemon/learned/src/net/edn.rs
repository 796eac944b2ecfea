//! The Encoder-Decoder Network served: encoder, the autoregressive decoder (optionally with
//! an adapted output layer for its first steps), and the exact Jacobian of its first τ
//! positions with respect to that layer, which online adaptation linearises.

use hatn_types::{T_F, T_H};

use super::super::features::{EDN_IN, GOAL_SCALE};
use super::super::weights::WeightFile;
#[cfg(test)]
use super::GATES;
use super::{DECODER_IN, Gru, Linear, RESIDUAL_SCALE, Scratch};
use crate::numeric::kernels::{dot, matmul_add, tanh_in_place};

/// The Encoder-Decoder Network (see `hatn-model`'s `net` module).
#[derive(Debug, Clone)]
pub struct Edn {
    pub hidden: usize,
    /// Intention inputs of the decoder (off: fed as zeros).
    goal_input: bool,
    time_input: bool,
    encoder: Gru,
    decoder: Gru,
    dense1: Linear,
    dense2: Linear,
    /// The output layer (what online adaptation adjusts).
    pub output: Linear,
    /// The linear path from the flattened history `[T_H * EDN_IN]` to the increments, added
    /// to the decoder's (`EdnConfig::skip`).
    skip: Option<Linear>,
    /// How much of the decoder's own change of each increment is kept, per step and coordinate
    /// (`[T_F, 2]` flattened, `EdnConfig::skip_gain`); none: all of it.
    gain: Option<Vec<f32>>,
    /// The linear fallback (`EdnConfig::linear`): a linear map of the flattened history to
    /// what the future increments add to the current one, fitted alone on the training rows,
    /// and its weight in every served increment (`EdnConfig::linear_blend`).
    linear: Option<(Linear, f32)>,
}

/// Future increments of s and d (m), `[T_F, 2]` flattened.
pub type Increments = [f32; 2 * T_F];

/// Where one row of [`Edn::decode_rows`] starts: the current increment `(ds, dd)` (the
/// history's last), the 3 s travelled distance it is decoded toward (m), and the output layer
/// of its first adapted steps (`None`: the trained one; laid out as [`super::OutputLayer`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeRow<'a> {
    pub prev: [f32; 2],
    pub goal_m: f32,
    pub output: Option<&'a [f32]>,
}

impl<'a> DecodeRow<'a> {
    /// The row of a history `[T_H, EDN_IN]` toward `goal_m` with the output layer `output`.
    pub fn of(history: &[f32], goal_m: f32, output: Option<&'a [f32]>) -> Self {
        let last = (T_H - 1) * EDN_IN;
        Self {
            prev: [history[last], history[last + 1]],
            goal_m,
            output,
        }
    }
}

/// How much the first output step moves per unit of an output-layer parameter.
pub const OUTPUT_SCALE: f32 = RESIDUAL_SCALE;

impl Edn {
    pub fn load(
        w: &mut WeightFile,
        hidden: usize,
        dense: usize,
        intention: super::super::config::IntentionSignal,
        skip: bool,
        gain: bool,
        linear_blend: Option<f32>,
    ) -> anyhow::Result<Self> {
        let skip = if skip {
            Some(Linear::load(w, "edn.skip", T_H * EDN_IN, 2 * T_F)?)
        } else {
            None
        };
        let gain = if gain {
            Some(w.take("edn.gain", &[2 * T_F])?)
        } else {
            None
        };
        let linear = match linear_blend {
            Some(blend) => Some((Linear::load(w, "edn.linear", T_H * EDN_IN, 2 * T_F)?, blend)),
            None => None,
        };
        Ok(Self {
            skip,
            gain,
            linear,
            hidden,
            goal_input: intention.goal(),
            time_input: intention.time(),
            encoder: Gru::load(w, "edn.encoder", EDN_IN, hidden)?,
            decoder: Gru::load(w, "edn.decoder", DECODER_IN, hidden)?,
            dense1: Linear::load(w, "edn.dense1", hidden, dense)?,
            dense2: Linear::load(w, "edn.dense2", dense, dense)?,
            output: Linear::load(w, "edn.output", dense, 2)?,
        })
    }

    /// The context of a history `[T_H, EDN_IN]`, left in `s.context`.
    pub fn encode(&self, history: &[f32], s: &mut Scratch) {
        self.encode_rows(&history[..T_H * EDN_IN], 1, s);
    }

    /// The gain on the decoder's change of coordinate `c` of step `k`'s increment.
    #[inline]
    fn gain(&self, k: usize, c: usize) -> f32 {
        self.gain.as_ref().map_or(1.0, |g| g[2 * k + c])
    }

    /// Floats of one row's context: the encoder's last state, then the skip path's
    /// increments when the model has one, then the linear fallback's increments when it has
    /// one (they too are fixed by the history alone).
    pub fn context_width(&self) -> usize {
        self.hidden + self.skip_width() + self.linear_width()
    }

    fn skip_width(&self) -> usize {
        self.skip.as_ref().map_or(0, |l| l.d_out)
    }

    /// Whether the model has a linear fallback (`EdnConfig::linear`).
    pub fn has_fallback(&self) -> bool {
        self.linear.is_some()
    }

    fn linear_width(&self) -> usize {
        self.linear.as_ref().map_or(0, |(l, _)| l.d_out)
    }

    /// The contexts of `rows` histories stored one after another (`[rows, T_H, EDN_IN]`), left
    /// in `s.context` (`[rows, context_width]`): one GRU pass whose products share each
    /// weight load over the rows.
    pub fn encode_rows(&self, histories: &[f32], rows: usize, s: &mut Scratch) {
        s.work.edn_encodes += rows as u64;
        let histories = &histories[..rows * T_H * EDN_IN];
        s.context_rows = rows;
        if self.skip.is_none() && self.linear.is_none() {
            s.context.clear();
            s.context.resize(rows * self.hidden, 0.0);
            self.encoder
                .run(histories, rows, T_H, &mut s.context, &mut s.gru);
            return;
        }
        s.state.clear();
        s.state.resize(rows * self.hidden, 0.0);
        self.encoder
            .run(histories, rows, T_H, &mut s.state, &mut s.gru);
        let (skip_w, linear_w) = (self.skip_width(), self.linear_width());
        s.y1.resize(rows * skip_w, 0.0);
        if let Some(skip) = &self.skip {
            skip.forward(histories, rows, &mut s.y1);
        }
        s.y2.resize(rows * linear_w, 0.0);
        if let Some((linear, _)) = &self.linear {
            linear.forward(histories, rows, &mut s.y2);
        }
        s.context.clear();
        for r in 0..rows {
            s.context
                .extend_from_slice(&s.state[r * self.hidden..(r + 1) * self.hidden]);
            s.context
                .extend_from_slice(&s.y1[r * skip_w..(r + 1) * skip_w]);
            s.context
                .extend_from_slice(&s.y2[r * linear_w..(r + 1) * linear_w]);
        }
    }

    /// Decodes from the context in `s.context` toward `goal_m`; the current increment is the
    /// history's last `(ds, dd)`.
    pub fn decode(&self, history: &[f32], goal_m: f32, s: &mut Scratch, out: &mut Increments) {
        self.decode_adapted(history, goal_m, None, T_F, s, out);
    }

    /// [`Edn::decode`] with the output layer's parameters replaced by `output` (laid out as
    /// [`super::OutputLayer`]: the `[dense, 2]` weight row-major, then the bias), as online adaptation
    /// tunes them, for the first `adapted_steps` steps (the trained layer after them).
    pub fn decode_adapted(
        &self,
        history: &[f32],
        goal_m: f32,
        output: Option<&[f32]>,
        adapted_steps: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        let row = [DecodeRow::of(history, goal_m, output)];
        self.decode_rows(&row, adapted_steps, 0, T_F, s, std::slice::from_mut(out));
    }

    /// [`Edn::decode_adapted`] that also leaves in `s.jacobian` the exact Jacobian of the first
    /// `tau` predicted positions (relative Frenet `(s, d)`, the running sums of the increments)
    /// with respect to the output layer's parameters: `[2 tau, 2 dense + 2]` row-major, row
    /// `2 (k - 1) + c` for coordinate `c` of step `k`. What the MEKF linearises. Needs
    /// `adapted_steps >= tau`.
    #[allow(clippy::too_many_arguments)]
    pub fn decode_with_jacobian(
        &self,
        history: &[f32],
        goal_m: f32,
        output: Option<&[f32]>,
        adapted_steps: usize,
        tau: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        let tau = tau.clamp(1, T_F);
        let row = [DecodeRow::of(history, goal_m, output)];
        let adapted_steps = adapted_steps.max(tau);
        self.decode_rows(&row, adapted_steps, tau, T_F, s, std::slice::from_mut(out));
    }

    /// Decodes from the context in `s.context` and the current increment `prev`; with
    /// `tau > 0`, differentiates the first `tau` steps (see [`Edn::decode_with_jacobian`]).
    ///
    /// The parameters θ reach step k's output directly (`out_k = Wᵀ a_k + b`) and through the
    /// increments fed back to the decoder, so `∂h_k/∂θ = Σ_{j<k} (∂h_k/∂inc_j) (∂inc_j/∂θ)`:
    /// only the `hidden × 2` sensitivities `∂h_k/∂inc_j` are carried forward (two GRU
    /// tangents per earlier step), never a `hidden × n` matrix.
    pub fn decode_from_context(
        &self,
        prev: [f32; 2],
        goal_m: f32,
        output: Option<&[f32]>,
        adapted_steps: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        self.decode_steps(prev, goal_m, output, adapted_steps, 0, T_F, s, out);
    }

    /// The first `tau` steps only of [`Edn::decode_from_context`] with the adapted layer
    /// `output`, and their Jacobian in `s.jacobian` (see [`Edn::decode_with_jacobian`]): the
    /// correction's re-prediction of the past.
    pub fn first_steps_from_context(
        &self,
        prev: [f32; 2],
        goal_m: f32,
        output: &[f32],
        tau: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        let tau = tau.clamp(1, T_F);
        self.decode_steps(prev, goal_m, Some(output), tau, tau, tau, s, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn decode_steps(
        &self,
        prev: [f32; 2],
        goal_m: f32,
        output: Option<&[f32]>,
        adapted_steps: usize,
        tau: usize,
        steps: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        let rows = [DecodeRow {
            prev,
            goal_m,
            output,
        }];
        self.decode_rows(
            &rows,
            adapted_steps,
            tau,
            steps,
            s,
            std::slice::from_mut(out),
        );
    }

    /// Decodes `rows.len()` rows at once from the contexts in `s.context` (`[rows, hidden]`, as
    /// [`Edn::encode_rows`] leaves them), each from its own current increment toward its own
    /// goal with its own output layer for the first `adapted_steps` steps: every
    /// product of a step shares its weight loads over the rows (one row's 30 steps stream the
    /// decoder's weights from L2 30 times). With `tau > 0`, differentiates row 0's first `tau`
    /// steps (see [`Edn::decode_with_jacobian`]).
    #[allow(clippy::too_many_arguments)]
    pub fn decode_rows(
        &self,
        rows: &[DecodeRow<'_>],
        adapted_steps: usize,
        tau: usize,
        steps: usize,
        s: &mut Scratch,
        out: &mut [Increments],
    ) {
        let n = rows.len().min(out.len());
        let hid = self.hidden;
        let width = self.context_width();
        let with_skip = self.skip.is_some();
        s.state.clear();
        for row in s.context.chunks_exact(width).take(n) {
            s.state.extend_from_slice(&row[..hid]);
        }
        let dense = self.dense2.d_out;
        let n_theta = 2 * dense + 2;
        let n1 = self.dense1.d_out;
        s.y1.resize(n * n1, 0.0);
        s.y2.resize(n * dense, 0.0);
        s.decoder_in.resize(n * DECODER_IN, 0.0);
        s.decoder_out.resize(n * 2, 0.0);
        s.prev.clear();
        s.prev.extend(rows[..n].iter().map(|r| r.prev));
        // The decoder's own running increment; `prev` (what it is fed back) adds the skip path.
        s.chain.clear();
        s.chain.extend_from_slice(&s.prev);
        if tau > 0 {
            s.jac.prepare(tau, hid, n1, dense);
            s.jacobian.clear();
            s.jacobian.resize(2 * tau * n_theta, 0.0);
        }
        let steps = steps.min(T_F);
        s.work.edn_decode_steps += (n * steps) as u64;
        for k in 0..steps {
            let step = if self.time_input {
                (k + 1) as f32 / T_F as f32
            } else {
                0.0
            };
            for (q, (row, prev)) in rows[..n].iter().zip(&s.prev).enumerate() {
                let goal = if self.goal_input {
                    row.goal_m / GOAL_SCALE
                } else {
                    0.0
                };
                s.decoder_in[q * DECODER_IN..(q + 1) * DECODER_IN]
                    .copy_from_slice(&[prev[0], prev[1], goal, step]);
            }
            if k < tau {
                s.jac.h_prev.clear();
                s.jac.h_prev.extend_from_slice(&s.state[..hid]);
            }
            self.decoder
                .run(&s.decoder_in, n, 1, &mut s.state, &mut s.gru);
            self.dense1.forward(&s.state, n, &mut s.y1);
            tanh_in_place(&mut s.y1);
            self.dense2.forward(&s.y1, n, &mut s.y2);
            tanh_in_place(&mut s.y2);
            let adapted = k < adapted_steps;
            for (q, (row, y)) in rows
                .iter()
                .zip(s.decoder_out.chunks_exact_mut(2))
                .enumerate()
            {
                let a = &s.y2[q * dense..(q + 1) * dense];
                match row.output.filter(|_| adapted) {
                    Some(theta) => {
                        y.copy_from_slice(&theta[2 * dense..2 * dense + 2]);
                        for (i, &a) in a.iter().enumerate() {
                            y[0] += a * theta[2 * i];
                            y[1] += a * theta[2 * i + 1];
                        }
                    }
                    None => self.output.forward(a, 1, y),
                }
            }
            if k < tau {
                self.differentiate_step(k, rows[0].output.filter(|_| adapted), s);
            }
            for (q, ((((prev, chain), y), inc), row)) in s
                .prev
                .iter_mut()
                .zip(&mut s.chain)
                .zip(s.decoder_out.chunks_exact(2))
                .zip(&mut *out)
                .zip(rows)
                .enumerate()
            {
                *chain = [
                    chain[0] + y[0] * RESIDUAL_SCALE,
                    chain[1] + y[1] * RESIDUAL_SCALE,
                ];
                // What is kept of the decoder's change since the start (written out rather than
                // through `gain()`, so that a model without gains keeps `chain` bit for bit).
                let kept = match &self.gain {
                    Some(g) => {
                        let start = row.prev;
                        [
                            start[0] + g[2 * k] * (chain[0] - start[0]),
                            start[1] + g[2 * k + 1] * (chain[1] - start[1]),
                        ]
                    }
                    None => *chain,
                };
                // The skip path and the gains are fixed, so the Jacobian is the chain's scaled
                // by the gains (`differentiate_step`).
                *prev = if with_skip {
                    let skip = &s.context[q * width + hid + 2 * k..];
                    [kept[0] + skip[0], kept[1] + skip[1]]
                } else {
                    kept
                };
                inc[2 * k] = prev[0];
                inc[2 * k + 1] = prev[1];
            }
        }
        // The linear fallback: each served increment moves toward the current one plus the
        // linear map of the history, by the blend (the decoder is fed its own increments, so
        // the decoder's state does not depend on it). The Jacobian of the positions scales
        // with what is kept of the decoder's.
        if let Some((_, configured)) = &self.linear {
            let blend = s.fallback.weight.unwrap_or(*configured);
            let skip_w = self.skip_width();
            for (q, (inc, row)) in out.iter_mut().zip(rows).take(n).enumerate() {
                let lin = &s.context[q * width + hid + skip_w..(q + 1) * width];
                if q == 0 && s.fallback.keep_unblended {
                    s.unblended.0[0] = *inc;
                }
                for k in 0..steps {
                    for c in 0..2 {
                        let linear = row.prev[c] + lin[2 * k + c];
                        if q == 0 && s.fallback.keep_unblended {
                            s.unblended.0[1][2 * k + c] = linear;
                        }
                        inc[2 * k + c] += blend * (linear - inc[2 * k + c]);
                    }
                }
            }
            if tau > 0 {
                let keep = 1.0 - blend;
                for j in &mut s.jacobian {
                    *j *= keep;
                }
            }
        }
    }

    /// Step `k` of the Jacobian (see [`Edn::decode_from_context`]), after its forward pass:
    /// carries `∂h/∂inc_j` through this GRU step, then forms `∂inc_k/∂θ` and adds it to the
    /// position rows.
    fn differentiate_step(&self, k: usize, output: Option<&[f32]>, s: &mut Scratch) {
        let hid = self.hidden;
        let dense = self.dense2.d_out;
        let n_theta = 2 * dense + 2;
        let g3 = 3 * hid;
        s.work.jacobian_steps += 1;
        s.work.tangent_steps += (2 * k) as u64;
        let j = &mut s.jac;
        let (gx, gh) = (&s.gru.gx[..g3], &s.gru.gh[..g3]);
        // Sensitivities of this step's state to the earlier increments: old ones through the
        // hidden path, the newest (this step's input) through the input path.
        for t in 0..k.saturating_sub(1) * 2 {
            let tangent = &mut j.tangents[t * hid..(t + 1) * hid];
            j.dgh.fill(0.0);
            matmul_add(tangent, 1, hid, &self.decoder.wh, g3, &mut j.dgh);
            gru_tangent(gx, gh, &j.h_prev, None, &j.dgh, tangent);
        }
        if k > 0 {
            for c in 0..2 {
                let t = (k - 1) * 2 + c;
                let dgx = &self.decoder.wx[c * g3..(c + 1) * g3];
                j.dgh.fill(0.0);
                let tangent = &mut j.tangents[t * hid..(t + 1) * hid];
                tangent.fill(0.0);
                gru_tangent(gx, gh, &j.h_prev, Some(dgx), &j.dgh, tangent);
            }
        }
        // V = Wᵀ ∂a/∂h (2 × hidden): the output's sensitivity to this step's state.
        let (w_out, _) = self.output.parameters();
        let w_out = output.map_or(w_out, |theta| &theta[..2 * dense]);
        let (d1, _) = self.dense1.parameters();
        let (d2, _) = self.dense2.parameters();
        let n1 = self.dense1.d_out;
        for c in 0..2 {
            for i in 0..dense {
                let a = s.y2[i];
                j.g2[i] = w_out[2 * i + c] * (1.0 - a * a);
            }
            for p in 0..n1 {
                let row = &d2[p * dense..(p + 1) * dense];
                let acc = dot(row, &j.g2);
                j.g1[p] = acc * (1.0 - s.y1[p] * s.y1[p]);
            }
            for q in 0..hid {
                let row = &d1[q * n1..(q + 1) * n1];
                j.v[c * hid + q] = dot(row, &j.g1);
            }
        }
        // ∂inc_k/∂θ = ∂inc_{k-1}/∂θ + s (E(a_k) + Σ_j V ∂h_k/∂inc_j ∂inc_j/∂θ).
        let scale = RESIDUAL_SCALE;
        let (done, rest) = j.inc.split_at_mut(k * 2 * n_theta);
        let now = &mut rest[..2 * n_theta];
        if k > 0 {
            now.copy_from_slice(&done[(k - 1) * 2 * n_theta..]);
        } else {
            now.fill(0.0);
        }
        for c in 0..2 {
            let row = &mut now[c * n_theta..(c + 1) * n_theta];
            for i in 0..dense {
                row[2 * i + c] += scale * s.y2[i];
            }
            row[2 * dense + c] += scale;
        }
        for step in 0..k {
            for c in 0..2 {
                let v = &j.v[c * hid..(c + 1) * hid];
                for c2 in 0..2 {
                    let t = &j.tangents[(step * 2 + c2) * hid..(step * 2 + c2 + 1) * hid];
                    // The fed-back increment is the gain times the chain's change.
                    let coef = scale * dot(v, t) * self.gain(step, c2);
                    if coef == 0.0 {
                        continue;
                    }
                    let src = &done[(step * 2 + c2) * n_theta..(step * 2 + c2 + 1) * n_theta];
                    for (o, x) in now[c * n_theta..(c + 1) * n_theta].iter_mut().zip(src) {
                        *o += coef * x;
                    }
                }
            }
        }
        // Position k = position k - 1 + increment k (the gain times the chain's).
        for r in 0..2 {
            let g = self.gain(k, r);
            let dst = (2 * k + r) * n_theta;
            for i in 0..n_theta {
                let before = if k > 0 {
                    s.jacobian[dst - 2 * n_theta + i]
                } else {
                    0.0
                };
                s.jacobian[dst + i] = before + g * now[r * n_theta + i];
            }
        }
    }

    /// Floating-point operations of encoding one history.
    pub fn encode_flops(&self) -> u64 {
        T_H as u64 * self.encoder.step_flops()
    }

    /// Floating-point operations of one decoding step.
    pub fn decode_step_flops(&self) -> u64 {
        self.decoder.step_flops() + self.dense1.flops() + self.dense2.flops() + self.output.flops()
    }

    /// Floating-point operations of carrying one GRU tangent through a decoding step, and of
    /// forming one step's Jacobian rows (the output's sensitivity through the dense layers, the
    /// tangents' contributions, the running sums).
    pub fn jacobian_flops(&self) -> (u64, u64) {
        let (hid, n1, dense) = (self.hidden, self.dense1.d_out, self.dense2.d_out);
        let n_theta = 2 * dense + 2;
        let tangent = 2 * hid * 3 * hid + 12 * hid + 2 * (2 * hid + 2 * n_theta);
        let step = 2 * (2 * (dense * n1 + n1 * hid)) + 2 * n_theta * 4;
        (tangent as u64, step as u64)
    }

    /// How many parameters the output layer has (`2 dense + 2`).
    pub fn output_parameters_len(&self) -> usize {
        2 * self.output.d_in + 2
    }

    /// The output layer's parameters as one vector ([`super::OutputLayer`] layout).
    pub fn output_parameters(&self) -> Vec<f32> {
        let (w, b) = self.output.parameters();
        let mut theta = w.to_vec();
        theta.extend_from_slice(b);
        theta
    }
}

/// Buffers of [`Edn::decode_with_jacobian`].
#[derive(Debug, Clone, Default)]
pub(super) struct JacobianScratch {
    /// The decoder state before this step.
    h_prev: Vec<f32>,
    /// `∂h/∂inc_j` for each earlier step j and coordinate: `[tau, 2, hidden]`.
    tangents: Vec<f32>,
    dgh: Vec<f32>,
    g1: Vec<f32>,
    g2: Vec<f32>,
    /// `Wᵀ ∂a/∂h`, `[2, hidden]`.
    v: Vec<f32>,
    /// `∂chain_k/∂θ` per step, `[tau, 2, n]` (the increment's, before the gain).
    inc: Vec<f32>,
}

impl JacobianScratch {
    fn prepare(&mut self, tau: usize, hidden: usize, dense1: usize, dense: usize) {
        let n_theta = 2 * dense + 2;
        self.tangents.clear();
        self.tangents.resize(2 * tau * hidden, 0.0);
        self.dgh.resize(3 * hidden, 0.0);
        self.g1.resize(dense1, 0.0);
        self.g2.resize(dense, 0.0);
        self.v.resize(2 * hidden, 0.0);
        self.inc.clear();
        self.inc.resize(2 * tau * n_theta, 0.0);
    }
}

/// The tangent of one GRU step (burn's `reset_after` form, [`super::kernels::gru_update`]) at
/// pre-activations `gx`, `gh` from state `h_prev`: given the tangents of the input part `dgx`
/// (`None`: zero) and of the hidden part `dgh` (`dh_prev · U`), and `dh_prev` in `dh`,
/// overwrites `dh` with the tangent of the new state.
fn gru_tangent(
    gx: &[f32],
    gh: &[f32],
    h_prev: &[f32],
    dgx: Option<&[f32]>,
    dgh: &[f32],
    dh: &mut [f32],
) {
    use crate::numeric::kernels::{sigmoid, tanh};
    let n = h_prev.len();
    for q in 0..n {
        let z = sigmoid(gx[q] + gh[q]);
        let r = sigmoid(gx[n + q] + gh[n + q]);
        let c = tanh(gx[2 * n + q] + r * gh[2 * n + q]);
        let x = |g: usize| dgx.map_or(0.0, |d| d[g * n + q]);
        let dz = z * (1.0 - z) * (x(0) + dgh[q]);
        let dr = r * (1.0 - r) * (x(1) + dgh[n + q]);
        let dc = (1.0 - c * c) * (x(2) + dr * gh[2 * n + q] + r * dgh[2 * n + q]);
        dh[q] = dz * (h_prev[q] - c) + (1.0 - z) * dc + z * dh[q];
    }
}

/// A randomly initialised EDN and an input history, for tests of the decoder's derivatives.
#[cfg(test)]
pub(crate) fn random_edn(hidden: usize, dense: usize, seed: u64) -> (Edn, Vec<f32>) {
    random_edn_with(hidden, dense, seed, false)
}

/// [`random_edn`], with a random skip path when `skip`.
#[cfg(test)]
pub(crate) fn random_edn_with(
    hidden: usize,
    dense: usize,
    seed: u64,
    skip: bool,
) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, skip, false, None)
}

/// [`random_edn_with`] with a skip path and gains (0.3 to 1.1) on the decoder's changes.
#[cfg(test)]
pub(crate) fn random_edn_gained(hidden: usize, dense: usize, seed: u64) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, true, true, None)
}

/// [`random_edn_gained`] with a linear fallback of weight `blend`.
#[cfg(test)]
pub(crate) fn random_edn_linear(
    hidden: usize,
    dense: usize,
    seed: u64,
    blend: f32,
) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, true, true, Some(blend))
}

#[cfg(test)]
fn random_edn_full(
    hidden: usize,
    dense: usize,
    seed: u64,
    skip: bool,
    gain: bool,
    linear: Option<f32>,
) -> (Edn, Vec<f32>) {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.8
    };
    let mut w = WeightFile::default();
    let mut add = |w: &mut WeightFile, name: String, shape: Vec<usize>| {
        let len = shape.iter().product();
        w.insert(name, shape, (0..len).map(|_| next()).collect());
    };
    for (net, d_in) in [("encoder", EDN_IN), ("decoder", DECODER_IN)] {
        for gate in GATES {
            let p = format!("edn.{net}.{gate}");
            add(&mut w, format!("{p}.input.weight"), vec![d_in, hidden]);
            add(&mut w, format!("{p}.input.bias"), vec![hidden]);
            add(&mut w, format!("{p}.hidden.weight"), vec![hidden, hidden]);
            add(&mut w, format!("{p}.hidden.bias"), vec![hidden]);
        }
    }
    for (name, d_in, d_out) in [
        ("dense1", hidden, dense),
        ("dense2", dense, dense),
        ("output", dense, 2),
    ] {
        add(&mut w, format!("edn.{name}.weight"), vec![d_in, d_out]);
        add(&mut w, format!("edn.{name}.bias"), vec![d_out]);
    }
    if skip {
        add(
            &mut w,
            "edn.skip.weight".into(),
            vec![T_H * EDN_IN, 2 * T_F],
        );
        add(&mut w, "edn.skip.bias".into(), vec![2 * T_F]);
    }
    if gain {
        let g: Vec<f32> = (0..2 * T_F).map(|_| 0.7 + next()).collect();
        w.insert("edn.gain", vec![2 * T_F], g);
    }
    if linear.is_some() {
        let n = T_H * EDN_IN * 2 * T_F;
        let weight: Vec<f32> = (0..n).map(|_| 0.1 * next()).collect();
        let bias: Vec<f32> = (0..2 * T_F).map(|_| next()).collect();
        w.insert("edn.linear.weight", vec![T_H * EDN_IN, 2 * T_F], weight);
        w.insert("edn.linear.bias", vec![2 * T_F], bias);
    }
    let edn = Edn::load(
        &mut w,
        hidden,
        dense,
        super::super::config::IntentionSignal::GoalTime,
        skip,
        gain,
        linear,
    )
    .expect("a complete random EDN");
    // A vehicle at about 8 m/s: increments of 0.8 m along the path, small lateral ones.
    let history = (0..T_H * EDN_IN)
        .map(|i| match i % EDN_IN {
            0 => 0.8,
            1 => 0.01 * (i as f32).sin(),
            _ => 0.3 * (i as f32 * 0.7).cos(),
        })
        .collect();
    (edn, history)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative positions (running sums of the increments) of the first `tau` steps.
    fn positions(inc: &Increments, tau: usize) -> Vec<f32> {
        let (mut s, mut d) = (0.0, 0.0);
        let mut out = Vec::new();
        for k in 0..tau {
            s += inc[2 * k];
            d += inc[2 * k + 1];
            out.extend([s, d]);
        }
        out
    }

    /// The work counters `hatn bench` turns into FLOPs count what was run.
    #[test]
    fn passes_count_their_work() {
        let (edn, history) = random_edn(8, 6, 4);
        let theta = edn.output_parameters();
        let mut s = Scratch::default();
        let mut inc = [0.0; 2 * T_F];
        edn.encode(&history, &mut s);
        edn.decode(&history, 10.0, &mut s, &mut inc);
        assert_eq!(s.work.edn_encodes, 1);
        assert_eq!(s.work.edn_decode_steps, T_F as u64);
        assert_eq!(s.work.jacobian_steps, 0);
        // Three differentiated steps carry 0, 2 and 4 tangents.
        edn.first_steps_from_context([0.5, 0.0], 10.0, &theta, 3, &mut s, &mut inc);
        assert_eq!(s.work.edn_decode_steps, T_F as u64 + 3);
        assert_eq!(s.work.jacobian_steps, 3);
        assert_eq!(s.work.tangent_steps, 6);
        let before = s.work;
        edn.encode(&history, &mut s);
        let step = s.work.since(&before);
        assert_eq!((step.edn_encodes, step.edn_decode_steps), (1, 0));
        // One decoding step: the GRU's two fused products, two dense layers and the output.
        let (h, d) = (8u64, 6u64);
        let expected = 2 * 3 * h * (DECODER_IN as u64 + h) + 2 * h * d + 2 * d * d + 2 * d * 2;
        assert_eq!(edn.decode_step_flops(), expected);
    }

    /// Rows decoded together give, bit for bit, what each gives alone (the products sum in the
    /// same order), each with its own goal, start and output layer; row 0's Jacobian too.
    #[test]
    fn rows_decoded_together_match_rows_decoded_alone() {
        for skip in [false, true] {
            rows_together_match_alone(random_edn_with(8, 6, 5, skip));
        }
        rows_together_match_alone(random_edn_gained(8, 6, 5));
        rows_together_match_alone(random_edn_linear(8, 6, 5, 0.4));
    }

    fn rows_together_match_alone((edn, base): (Edn, Vec<f32>)) {
        let rows = 7;
        let histories: Vec<Vec<f32>> = (0..rows)
            .map(|r| {
                base.iter()
                    .enumerate()
                    .map(|(i, v)| v + 0.05 * ((r * 31 + i) as f32).sin())
                    .collect()
            })
            .collect();
        let theta = edn.output_parameters();
        let adapted: Vec<f32> = theta
            .iter()
            .enumerate()
            .map(|(i, t)| t + 0.2 * (i as f32).cos())
            .collect();
        let layer = |r: usize| match r % 3 {
            0 => Some(&adapted[..]),
            1 => None,
            _ => Some(&theta[..]),
        };
        let goal = |r: usize| 8.0 + r as f32;
        let mut s = Scratch::default();
        let mut alone = vec![[0.0f32; 2 * T_F]; rows];
        let mut jacobian = Vec::new();
        for r in 0..rows {
            edn.encode(&histories[r], &mut s);
            if r == 0 {
                edn.decode_with_jacobian(
                    &histories[r],
                    goal(r),
                    layer(r),
                    4,
                    3,
                    &mut s,
                    &mut alone[r],
                );
                jacobian = s.jacobian.clone();
            } else {
                edn.decode_adapted(&histories[r], goal(r), layer(r), 4, &mut s, &mut alone[r]);
            }
        }
        let stacked: Vec<f32> = histories.concat();
        edn.encode_rows(&stacked, rows, &mut s);
        let specs: Vec<DecodeRow<'_>> = (0..rows)
            .map(|r| DecodeRow::of(&histories[r], goal(r), layer(r)))
            .collect();
        let mut together = vec![[0.0f32; 2 * T_F]; rows];
        edn.decode_rows(&specs, 4, 3, T_F, &mut s, &mut together);
        assert_eq!(together, alone);
        assert_eq!(s.jacobian, jacobian);
        assert_eq!(s.work.edn_decode_steps, (2 * rows * T_F) as u64);
    }

    #[test]
    fn the_first_steps_jacobian_matches_finite_differences() {
        for skip in [false, true] {
            jacobian_matches_finite_differences(random_edn_with(8, 6, 3, skip));
        }
        jacobian_matches_finite_differences(random_edn_gained(8, 6, 3));
        jacobian_matches_finite_differences(random_edn_linear(8, 6, 3, 0.4));
    }

    /// The linear fallback moves every served increment toward the current one plus its
    /// linear map of the history by the blend; at 0 it leaves the EDN's bit for bit.
    #[test]
    fn the_linear_fallback_blends_every_increment_toward_its_own() {
        let (gained, history) = random_edn_gained(8, 6, 7);
        let start = DecodeRow::of(&history, 10.0, None).prev;
        let mut s = Scratch::default();
        let mut plain = [0.0; 2 * T_F];
        gained.encode(&history, &mut s);
        gained.decode(&history, 10.0, &mut s, &mut plain);
        for blend in [0.0f32, 0.3, 1.0] {
            let (edn, _) = random_edn_linear(8, 6, 7, blend);
            let mut lin = [0.0f32; 2 * T_F];
            let (layer, _) = edn.linear.as_ref().expect("a fallback");
            layer.forward(&history, 1, &mut lin);
            let mut out = [0.0; 2 * T_F];
            edn.encode(&history, &mut s);
            edn.decode(&history, 10.0, &mut s, &mut out);
            if blend == 0.0 {
                assert_eq!(out, plain);
                continue;
            }
            for i in 0..2 * T_F {
                let want = plain[i] + blend * (start[i % 2] + lin[i] - plain[i]);
                assert!(
                    (out[i] - want).abs() < 1e-5,
                    "{i}: {} against {want}",
                    out[i]
                );
            }
        }
    }

    /// The skip path adds to every increment what the history alone fixes.
    #[test]
    fn the_skip_path_adds_a_linear_map_of_the_history() {
        let (plain, history) = random_edn_with(8, 6, 7, false);
        let (with, _) = random_edn_with(8, 6, 7, true);
        let skip = with.skip.clone().expect("a skip path");
        let mut linear = [0.0f32; 2 * T_F];
        skip.forward(&history, 1, &mut linear);
        let mut s = Scratch::default();
        let (mut a, mut b) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
        plain.encode(&history, &mut s);
        plain.decode(&history, 10.0, &mut s, &mut a);
        with.encode(&history, &mut s);
        assert_eq!(s.context().len(), 8 + 2 * T_F);
        with.decode(&history, 10.0, &mut s, &mut b);
        // The same weights otherwise (the skip's are drawn last): the first step differs by
        // the skip's first increment exactly as far as the decoder is concerned.
        assert!((b[0] - a[0] - linear[0]).abs() < 1e-5 && (b[1] - a[1] - linear[1]).abs() < 1e-5);
        assert!(a.iter().zip(&b).any(|(x, y)| x != y));
    }

    /// The gains keep a share of the decoder's change of each increment: the first step (whose
    /// input does not depend on them) is the start plus the gain times the ungained change.
    #[test]
    fn the_gains_scale_the_decoders_change_of_each_increment() {
        let (plain, history) = random_edn_with(8, 6, 7, true);
        let (gained, _) = random_edn_gained(8, 6, 7);
        let g = gained.gain.clone().expect("gains");
        let mut skip = [0.0f32; 2 * T_F];
        plain
            .skip
            .as_ref()
            .expect("a skip path")
            .forward(&history, 1, &mut skip);
        let start = DecodeRow::of(&history, 10.0, None).prev;
        let mut s = Scratch::default();
        let (mut a, mut b) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
        plain.encode(&history, &mut s);
        plain.decode(&history, 10.0, &mut s, &mut a);
        gained.encode(&history, &mut s);
        gained.decode(&history, 10.0, &mut s, &mut b);
        for c in 0..2 {
            let change = a[c] - skip[c] - start[c];
            let want = start[c] + g[c] * change + skip[c];
            assert!(
                (b[c] - want).abs() < 1e-5,
                "coordinate {c}: {} against {want}",
                b[c]
            );
        }
        assert!(a.iter().zip(&b).all(|(x, y)| x != y));
    }

    fn jacobian_matches_finite_differences((edn, history): (Edn, Vec<f32>)) {
        let mut theta = edn.output_parameters();
        // Away from the trained point, so the feedback through the decoder is exercised.
        theta
            .iter_mut()
            .enumerate()
            .for_each(|(i, t)| *t += 0.3 * (i as f32).sin());
        let n = theta.len();
        let mut s = Scratch::default();
        let mut inc = [0.0; 2 * T_F];
        for tau in [1, 2, 4, 9] {
            edn.encode(&history, &mut s);
            edn.decode_with_jacobian(&history, 12.0, Some(&theta), T_F, tau, &mut s, &mut inc);
            let jac = s.jacobian.clone();
            assert_eq!(jac.len(), 2 * tau * n);
            let mut worst = 0.0f32;
            for i in 0..n {
                let eps = 1e-2;
                let mut plus = theta.clone();
                plus[i] += eps;
                let mut minus = theta.clone();
                minus[i] -= eps;
                edn.decode_adapted(&history, 12.0, Some(&plus), T_F, &mut s, &mut inc);
                let p = positions(&inc, tau);
                edn.decode_adapted(&history, 12.0, Some(&minus), T_F, &mut s, &mut inc);
                let m = positions(&inc, tau);
                for r in 0..2 * tau {
                    let numeric = (p[r] - m[r]) / (2.0 * eps);
                    worst = worst.max((numeric - jac[r * n + i]).abs());
                }
            }
            assert!(worst < 1e-3, "tau {tau}: worst Jacobian error {worst}");
        }
        // The increments are those of the plain decode.
        let mut plain = [0.0; 2 * T_F];
        edn.decode_adapted(&history, 12.0, Some(&theta), T_F, &mut s, &mut plain);
        edn.decode_with_jacobian(&history, 12.0, Some(&theta), T_F, 3, &mut s, &mut inc);
        assert_eq!(plain, inc);
    }
}
