//! The SGN and EDN forward passes in plain f32, from a [`WeightFile`]: what hatnd and
//! `hatn eval --model` run. They compute what `hatn-model`'s burn networks compute (its parity
//! test holds them to 1e-4 m), with the three GRU gates fused into one matrix per input and every
//! buffer in a reusable [`Scratch`], so a warmed-up forward allocates nothing.

use hatn_types::{T_F, T_H};

use super::features::{EDN_IN, GOAL_SCALE, SGN_IN, SgnInput};
use super::weights::WeightFile;
use crate::scene::MAX_NODES;

/// Score of a masked attention key or insertion logit (burn's `min_float` default; finite, so
/// a softmax over it is exactly zero there and never NaN).
pub const MASKED: f32 = -1.0e4;
/// Bounds of the GMM's log standard deviations (in units of [`GOAL_SCALE`]).
pub const LOG_SIGMA_MIN: f32 = -4.0;
pub const LOG_SIGMA_MAX: f32 = 3.0;
/// Scale of the EDN decoder's output: the change of the increment per step (m), small.
pub const RESIDUAL_SCALE: f32 = 0.1;
/// EDN decoder input: previous increment (2), goal (1), decoding step (1).
pub const DECODER_IN: usize = 4;
/// Most GMM components a served model may have (fixed-size outputs).
pub const MAX_COMPONENTS: usize = 8;

use super::kernels::{gru_update, matmul_add, tanh_in_place};

/// A dense layer, `y = x W + b`.
#[derive(Debug, Clone)]
pub struct Linear {
    pub d_in: usize,
    pub d_out: usize,
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Linear {
    pub fn load(w: &mut WeightFile, name: &str, d_in: usize, d_out: usize) -> anyhow::Result<Self> {
        Ok(Self {
            d_in,
            d_out,
            w: w.take(&format!("{name}.weight"), &[d_in, d_out])?,
            b: w.take(&format!("{name}.bias"), &[d_out])?,
        })
    }

    /// `x [rows, d_in]` -> `y [rows, d_out]` (overwritten).
    pub fn forward(&self, x: &[f32], rows: usize, y: &mut [f32]) {
        let y = &mut y[..rows * self.d_out];
        for row in y.chunks_exact_mut(self.d_out) {
            row.copy_from_slice(&self.b);
        }
        matmul_add(x, rows, self.d_in, &self.w, self.d_out, y);
    }

    /// The weight `[d_in, d_out]` and bias, for adaptation.
    pub fn parameters(&self) -> (&[f32], &[f32]) {
        (&self.w, &self.b)
    }
}

/// The gates of a GRU as burn names them, in the order of the fused columns.
const GATES: [&str; 3] = ["update", "reset", "new"];

/// A GRU (burn's, `reset_after`: `n = tanh(W_n x + b_n + r * (U_n h + c_n))`), gates fused:
/// `wx [d_in, 3h]`, `wh [h, 3h]`, columns `z | r | n`.
#[derive(Debug, Clone)]
pub struct Gru {
    pub d_in: usize,
    pub hidden: usize,
    wx: Vec<f32>,
    bx: Vec<f32>,
    wh: Vec<f32>,
    bh: Vec<f32>,
}

/// Fuses three `[rows, h]` matrices side by side into `[rows, 3h]`.
fn fuse(parts: &[Vec<f32>; 3], rows: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0; rows * 3 * h];
    for r in 0..rows {
        for (g, part) in parts.iter().enumerate() {
            out[r * 3 * h + g * h..r * 3 * h + (g + 1) * h]
                .copy_from_slice(&part[r * h..(r + 1) * h]);
        }
    }
    out
}

impl Gru {
    pub fn load(
        w: &mut WeightFile,
        name: &str,
        d_in: usize,
        hidden: usize,
    ) -> anyhow::Result<Self> {
        let mut take = |gate: &str, part: &str, shape: &[usize]| {
            w.take(&format!("{name}.{gate}.{part}"), shape)
        };
        let mut wx = [Vec::new(), Vec::new(), Vec::new()];
        let mut bx = wx.clone();
        let mut wh = wx.clone();
        let mut bh = wx.clone();
        for (g, gate) in GATES.iter().enumerate() {
            wx[g] = take(gate, "input.weight", &[d_in, hidden])?;
            bx[g] = take(gate, "input.bias", &[hidden])?;
            wh[g] = take(gate, "hidden.weight", &[hidden, hidden])?;
            bh[g] = take(gate, "hidden.bias", &[hidden])?;
        }
        Ok(Self {
            d_in,
            hidden,
            wx: fuse(&wx, d_in, hidden),
            bx: fuse(&bx, 1, hidden),
            wh: fuse(&wh, hidden, hidden),
            bh: fuse(&bh, 1, hidden),
        })
    }

    /// Runs `seqs` sequences of `steps` inputs (`x [seqs, steps, d_in]`) from the states in
    /// `h [seqs, hidden]` and leaves the last states there.
    pub fn run(&self, x: &[f32], seqs: usize, steps: usize, h: &mut [f32], s: &mut GruScratch) {
        let g3 = 3 * self.hidden;
        s.gx.resize(seqs * steps * g3, 0.0);
        s.gh.resize(seqs * g3, 0.0);
        // Input parts of every step at once: one matrix product over all sequences and steps.
        for row in s.gx.chunks_exact_mut(g3) {
            row.copy_from_slice(&self.bx);
        }
        matmul_add(x, seqs * steps, self.d_in, &self.wx, g3, &mut s.gx);
        for t in 0..steps {
            for row in s.gh.chunks_exact_mut(g3) {
                row.copy_from_slice(&self.bh);
            }
            matmul_add(h, seqs, self.hidden, &self.wh, g3, &mut s.gh);
            for q in 0..seqs {
                let gx = &s.gx[(q * steps + t) * g3..(q * steps + t + 1) * g3];
                let gh = &s.gh[q * g3..(q + 1) * g3];
                gru_update(gx, gh, &mut h[q * self.hidden..(q + 1) * self.hidden]);
            }
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct GruScratch {
    gx: Vec<f32>,
    gh: Vec<f32>,
}

/// burn's `MultiHeadAttention` without dropout, self-attention with padded keys masked.
#[derive(Debug, Clone)]
pub struct Attention {
    query: Linear,
    key: Linear,
    value: Linear,
    output: Linear,
    heads: usize,
}

impl Attention {
    pub fn load(
        w: &mut WeightFile,
        name: &str,
        d_model: usize,
        heads: usize,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            heads > 0 && d_model.is_multiple_of(heads),
            "{name}: {d_model} is not a multiple of {heads} heads"
        );
        let mut lin = |part: &str| Linear::load(w, &format!("{name}.{part}"), d_model, d_model);
        Ok(Self {
            query: lin("query")?,
            key: lin("key")?,
            value: lin("value")?,
            output: lin("output")?,
            heads,
        })
    }

    /// `x [n, d]` of one graph, `real[j]` false for padding -> `out [n, d]`.
    fn forward(&self, x: &[f32], n: usize, real: &[bool], out: &mut [f32], s: &mut AttnScratch) {
        let d = self.query.d_out;
        let dk = d / self.heads;
        s.q.resize(n * d, 0.0);
        s.k.resize(n * d, 0.0);
        s.v.resize(n * d, 0.0);
        s.ctx.resize(n * d, 0.0);
        s.w.resize(n, 0.0);
        self.query.forward(x, n, &mut s.q);
        self.key.forward(x, n, &mut s.k);
        self.value.forward(x, n, &mut s.v);
        let scale = (dk as f32).sqrt();
        for h in 0..self.heads {
            let cols = h * dk..(h + 1) * dk;
            for i in 0..n {
                let qi = &s.q[i * d + cols.start..i * d + cols.end];
                let mut max = f32::NEG_INFINITY;
                for (j, (w, &is_real)) in s.w[..n].iter_mut().zip(&real[..n]).enumerate() {
                    let kj = &s.k[j * d + cols.start..j * d + cols.end];
                    *w = if is_real {
                        qi.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>() / scale
                    } else {
                        MASKED
                    };
                    max = max.max(*w);
                }
                let mut sum = 0.0;
                for w in &mut s.w[..n] {
                    *w = (*w - max).exp();
                    sum += *w;
                }
                let ci = &mut s.ctx[i * d + cols.start..i * d + cols.end];
                ci.fill(0.0);
                for j in 0..n {
                    let a = s.w[j] / sum;
                    let vj = &s.v[j * d + cols.start..j * d + cols.end];
                    for (c, &v) in ci.iter_mut().zip(vj) {
                        *c += a * v;
                    }
                }
            }
        }
        self.output.forward(&s.ctx, n, out);
    }
}

#[derive(Debug, Clone, Default)]
pub struct AttnScratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    ctx: Vec<f32>,
    w: Vec<f32>,
}

/// Sizes of the SGN, read from the model's config.
#[derive(Debug, Clone, Copy)]
pub struct SgnSizes {
    pub rnn_hidden: usize,
    pub embed: usize,
    pub heads: usize,
    pub latent: usize,
    pub components: usize,
    /// Encode the T_H past steps (else the current one only).
    pub temporal: bool,
}

/// The Semantic Graph Network (see `hatn-model`'s `net` module for the architecture).
#[derive(Debug, Clone)]
pub struct Sgn {
    sizes: SgnSizes,
    f1_rec: Gru,
    f2_rec: Gru,
    f1_enc: Linear,
    f2_enc: Linear,
    attention: Attention,
    f4_enc: Linear,
    f3_enc: Linear,
    f1_out: Linear,
    f2_out: Linear,
}

/// What the SGN says about one graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgnOutput {
    pub nodes: usize,
    /// Insertion probabilities, zero for non-candidates and padding, summing to one.
    pub insertion: [f32; MAX_NODES],
    /// Node 0's (the ego's) goal mixture: weights, means and standard deviations (m).
    pub pi: [f32; MAX_COMPONENTS],
    pub mu_m: [f32; MAX_COMPONENTS],
    pub sigma_m: [f32; MAX_COMPONENTS],
    pub components: usize,
}

impl SgnOutput {
    /// The ego's expected 3 s travelled distance (m): node 0's mixture mean.
    pub fn goal_mean_m(&self) -> f32 {
        (0..self.components)
            .map(|k| self.pi[k] * self.mu_m[k])
            .sum()
    }

    pub fn insertion_argmax(&self) -> usize {
        (0..self.nodes)
            .max_by(|&a, &b| self.insertion[a].total_cmp(&self.insertion[b]))
            .unwrap_or(0)
    }
}

impl Default for SgnOutput {
    fn default() -> Self {
        Self {
            nodes: 0,
            insertion: [0.0; MAX_NODES],
            pi: [0.0; MAX_COMPONENTS],
            mu_m: [0.0; MAX_COMPONENTS],
            sigma_m: [0.0; MAX_COMPONENTS],
            components: 0,
        }
    }
}

impl Sgn {
    pub fn load(w: &mut WeightFile, z: SgnSizes) -> anyhow::Result<Self> {
        anyhow::ensure!(
            (1..=MAX_COMPONENTS).contains(&z.components),
            "{} GMM components; at most {MAX_COMPONENTS} are served",
            z.components
        );
        let h = z.rnn_hidden;
        let e = z.embed;
        Ok(Self {
            sizes: z,
            f1_rec: Gru::load(w, "sgn.f1_rec", SGN_IN, h)?,
            f2_rec: Gru::load(w, "sgn.f2_rec", SGN_IN, h)?,
            f1_enc: Linear::load(w, "sgn.f1_enc", h, e)?,
            f2_enc: Linear::load(w, "sgn.f2_enc", h, e)?,
            attention: Attention::load(w, "sgn.attention", e, z.heads)?,
            f4_enc: Linear::load(w, "sgn.f4_enc", 2 * e, e)?,
            f3_enc: Linear::load(w, "sgn.f3_enc", 2 * e, z.latent)?,
            f1_out: Linear::load(w, "sgn.f1_out", z.latent, 1)?,
            f2_out: Linear::load(w, "sgn.f2_out", z.latent, 3 * z.components)?,
        })
    }

    /// One graph (its real nodes come first, as [`super::features::sgn_input`] stores them).
    pub fn forward(&self, x: &SgnInput, s: &mut Scratch, out: &mut SgnOutput) {
        let n = x.node.iter().take_while(|&&v| v > 0.0).count().max(1);
        let z = self.sizes;
        let (h, e) = (z.rnn_hidden, z.embed);
        s.h.clear();
        s.h.resize(n * h, 0.0);
        s.h_rel.clear();
        s.h_rel.resize(n * h, 0.0);
        if z.temporal {
            let rows = n * T_H * SGN_IN;
            self.f1_rec
                .run(&x.abs[..rows], n, T_H, &mut s.h, &mut s.gru);
            self.f2_rec
                .run(&x.rel[..rows], n, T_H, &mut s.h_rel, &mut s.gru);
        } else {
            // Only the current step of every node.
            last_steps(&x.abs, n, &mut s.last);
            self.f1_rec.run(&s.last, n, 1, &mut s.h, &mut s.gru);
            last_steps(&x.rel, n, &mut s.last);
            self.f2_rec.run(&s.last, n, 1, &mut s.h_rel, &mut s.gru);
        }
        // [e | e_rel] side by side, then tanh.
        s.e.resize(n * e, 0.0);
        s.e_rel.resize(n * e, 0.0);
        self.f1_enc.forward(&s.h, n, &mut s.e);
        self.f2_enc.forward(&s.h_rel, n, &mut s.e_rel);
        tanh_in_place(&mut s.e);
        tanh_in_place(&mut s.e_rel);
        for (j, r) in s.real.iter_mut().enumerate() {
            *r = j < n && x.node[j] > 0.0;
        }
        s.h_bar.resize(n * e, 0.0);
        self.attention
            .forward(&s.e_rel, n, &s.real, &mut s.h_bar, &mut s.attn);
        s.cat.resize(n * 2 * e, 0.0);
        for i in 0..n {
            s.cat[i * 2 * e..i * 2 * e + e].copy_from_slice(&s.e[i * e..(i + 1) * e]);
            s.cat[i * 2 * e + e..(i + 1) * 2 * e].copy_from_slice(&s.e_rel[i * e..(i + 1) * e]);
        }
        s.h_tilde.resize(n * e, 0.0);
        self.f4_enc.forward(&s.cat, n, &mut s.h_tilde);
        tanh_in_place(&mut s.h_tilde);
        for i in 0..n {
            s.cat[i * 2 * e..i * 2 * e + e].copy_from_slice(&s.h_bar[i * e..(i + 1) * e]);
            s.cat[i * 2 * e + e..(i + 1) * 2 * e].copy_from_slice(&s.h_tilde[i * e..(i + 1) * e]);
        }
        s.z.resize(n * z.latent, 0.0);
        self.f3_enc.forward(&s.cat, n, &mut s.z);
        s.logit.resize(n, 0.0);
        self.f1_out.forward(&s.z, n, &mut s.logit);

        out.nodes = n;
        out.insertion = [0.0; MAX_NODES];
        let candidate = |i: usize| x.candidate[i] > 0.0;
        let max = (0..n)
            .filter(|&i| candidate(i))
            .map(|i| s.logit[i])
            .fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for i in (0..n).filter(|&i| candidate(i)) {
            out.insertion[i] = (s.logit[i] - max).exp();
            sum += out.insertion[i];
        }
        if sum > 0.0 {
            out.insertion[..n].iter_mut().for_each(|p| *p /= sum);
        }

        // Only node 0's mixture is served: the GMM head on its latent state.
        let k = z.components;
        s.gmm.resize(3 * k, 0.0);
        self.f2_out.forward(&s.z[..z.latent], 1, &mut s.gmm);
        let max = s.gmm[..k].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let total: f32 = s.gmm[..k].iter().map(|v| (v - max).exp()).sum();
        out.components = k;
        for c in 0..k {
            out.pi[c] = (s.gmm[c] - max).exp() / total;
            out.mu_m[c] = s.gmm[k + c] * GOAL_SCALE;
            out.sigma_m[c] =
                s.gmm[2 * k + c].clamp(LOG_SIGMA_MIN, LOG_SIGMA_MAX).exp() * GOAL_SCALE;
        }
    }
}

/// The current step `[n, SGN_IN]` of node features `[n, T_H, SGN_IN]`.
fn last_steps(x: &[f32], n: usize, out: &mut Vec<f32>) {
    out.clear();
    for i in 0..n {
        let at = (i * T_H + T_H - 1) * SGN_IN;
        out.extend_from_slice(&x[at..at + SGN_IN]);
    }
}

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
}

/// Future increments of s and d (m), `[T_F, 2]` flattened.
pub type Increments = [f32; 2 * T_F];

/// How much the first output step moves per unit of an output-layer parameter.
pub const OUTPUT_SCALE: f32 = RESIDUAL_SCALE;

impl Edn {
    pub fn load(
        w: &mut WeightFile,
        hidden: usize,
        dense: usize,
        intention: super::config::IntentionSignal,
    ) -> anyhow::Result<Self> {
        Ok(Self {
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
        s.context.clear();
        s.context.resize(self.hidden, 0.0);
        self.encoder
            .run(&history[..T_H * EDN_IN], 1, T_H, &mut s.context, &mut s.gru);
    }

    /// Decodes from the context in `s.context` toward `goal_m`; the current increment is the
    /// history's last `(ds, dd)`.
    pub fn decode(&self, history: &[f32], goal_m: f32, s: &mut Scratch, out: &mut Increments) {
        self.decode_adapted(history, goal_m, None, T_F, s, out);
    }

    /// [`Edn::decode`] with the output layer's parameters replaced by `output` (laid out as
    /// [`OutputLayer`]: the `[dense, 2]` weight row-major, then the bias), as online adaptation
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
        let last = (T_H - 1) * EDN_IN;
        let prev = [history[last], history[last + 1]];
        self.decode_steps(prev, goal_m, output, adapted_steps, 0, T_F, s, out);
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
        let last = (T_H - 1) * EDN_IN;
        let prev = [history[last], history[last + 1]];
        let tau = tau.clamp(1, T_F);
        self.decode_steps(
            prev,
            goal_m,
            output,
            adapted_steps.max(tau),
            tau,
            T_F,
            s,
            out,
        );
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
        mut prev: [f32; 2],
        goal_m: f32,
        output: Option<&[f32]>,
        adapted_steps: usize,
        tau: usize,
        steps: usize,
        s: &mut Scratch,
        out: &mut Increments,
    ) {
        s.state.clear();
        s.state.extend_from_slice(&s.context);
        let goal = if self.goal_input {
            goal_m / GOAL_SCALE
        } else {
            0.0
        };
        let dense = self.dense2.d_out;
        let n_theta = 2 * dense + 2;
        s.y1.resize(self.dense1.d_out, 0.0);
        s.y2.resize(dense, 0.0);
        if tau > 0 {
            s.jac.prepare(tau, self.hidden, self.dense1.d_out, dense);
            s.jacobian.clear();
            s.jacobian.resize(2 * tau * n_theta, 0.0);
        }
        for k in 0..steps.min(T_F) {
            let step = if self.time_input {
                (k + 1) as f32 / T_F as f32
            } else {
                0.0
            };
            let input = [prev[0], prev[1], goal, step];
            if k < tau {
                s.jac.h_prev.clear();
                s.jac.h_prev.extend_from_slice(&s.state);
            }
            self.decoder.run(&input, 1, 1, &mut s.state, &mut s.gru);
            self.dense1.forward(&s.state, 1, &mut s.y1);
            tanh_in_place(&mut s.y1);
            self.dense2.forward(&s.y1, 1, &mut s.y2);
            tanh_in_place(&mut s.y2);
            let mut y = [0.0f32; 2];
            let output = output.filter(|_| k < adapted_steps);
            match output {
                Some(theta) => {
                    y = [theta[2 * dense], theta[2 * dense + 1]];
                    for (i, &a) in s.y2.iter().enumerate() {
                        y[0] += a * theta[2 * i];
                        y[1] += a * theta[2 * i + 1];
                    }
                }
                None => self.output.forward(&s.y2, 1, &mut y),
            }
            if k < tau {
                self.differentiate_step(k, output, s);
            }
            prev = [
                prev[0] + y[0] * RESIDUAL_SCALE,
                prev[1] + y[1] * RESIDUAL_SCALE,
            ];
            out[2 * k] = prev[0];
            out[2 * k + 1] = prev[1];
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
                let acc: f32 = row.iter().zip(&j.g2).map(|(w, g)| w * g).sum();
                j.g1[p] = acc * (1.0 - s.y1[p] * s.y1[p]);
            }
            for q in 0..hid {
                let row = &d1[q * n1..(q + 1) * n1];
                j.v[c * hid + q] = row.iter().zip(&j.g1).map(|(w, g)| w * g).sum();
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
                    let coef = scale * v.iter().zip(t).map(|(a, b)| a * b).sum::<f32>();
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
        // Position k = position k - 1 + increment k.
        for r in 0..2 {
            let dst = (2 * k + r) * n_theta;
            for i in 0..n_theta {
                let before = if k > 0 {
                    s.jacobian[dst - 2 * n_theta + i]
                } else {
                    0.0
                };
                s.jacobian[dst + i] = before + now[r * n_theta + i];
            }
        }
    }

    /// The output layer's parameters as one vector ([`OutputLayer`] layout).
    pub fn output_parameters(&self) -> Vec<f32> {
        let (w, b) = self.output.parameters();
        let mut theta = w.to_vec();
        theta.extend_from_slice(b);
        theta
    }
}

/// Every buffer of a forward pass, reused between calls (one per thread).
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    gru: GruScratch,
    attn: AttnScratch,
    h: Vec<f32>,
    h_rel: Vec<f32>,
    e: Vec<f32>,
    e_rel: Vec<f32>,
    real: [bool; MAX_NODES],
    h_bar: Vec<f32>,
    cat: Vec<f32>,
    h_tilde: Vec<f32>,
    z: Vec<f32>,
    logit: Vec<f32>,
    last: Vec<f32>,
    gmm: Vec<f32>,
    context: Vec<f32>,
    state: Vec<f32>,
    y1: Vec<f32>,
    y2: Vec<f32>,
    jac: JacobianScratch,
    /// The Jacobian of [`Edn::decode_with_jacobian`]'s last call.
    pub jacobian: Vec<f32>,
}

impl Scratch {
    /// Sets the decoder context (as [`Edn::encode`] leaves it), for
    /// [`Edn::decode_from_context`].
    pub fn set_context(&mut self, context: &[f32]) {
        self.context.clear();
        self.context.extend_from_slice(context);
    }

    /// The context of the last [`Edn::encode`].
    pub fn context(&self) -> &[f32] {
        &self.context
    }
}

/// Buffers of [`Edn::decode_with_jacobian`].
#[derive(Debug, Clone, Default)]
struct JacobianScratch {
    /// The decoder state before this step.
    h_prev: Vec<f32>,
    /// `∂h/∂inc_j` for each earlier step j and coordinate: `[tau, 2, hidden]`.
    tangents: Vec<f32>,
    dgh: Vec<f32>,
    g1: Vec<f32>,
    g2: Vec<f32>,
    /// `Wᵀ ∂a/∂h`, `[2, hidden]`.
    v: Vec<f32>,
    /// `∂inc_k/∂θ` per step, `[tau, 2, n]`.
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
    use super::kernels::{sigmoid, tanh};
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

/// The adapted parameters of the EDN's output layer: `W [dense, 2]` row-major, then `b [2]`;
/// `2 dense + 2` values.
pub type OutputLayer = [f32];

/// A randomly initialised EDN and an input history, for tests of the decoder's derivatives.
#[cfg(test)]
pub(crate) fn random_edn(hidden: usize, dense: usize, seed: u64) -> (Edn, Vec<f32>) {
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
    let edn = Edn::load(
        &mut w,
        hidden,
        dense,
        super::config::IntentionSignal::GoalTime,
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

    #[test]
    fn the_first_steps_jacobian_matches_finite_differences() {
        let (edn, history) = random_edn(8, 6, 3);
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
