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

#[cfg(test)]
mod test_support;
#[cfg(test)]
pub(crate) use test_support::{random_edn, random_edn_gained, random_edn_linear, random_edn_with};

#[cfg(test)]
mod tests;
