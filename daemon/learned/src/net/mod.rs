//! The SGN and EDN forward passes in plain f32, from a [`WeightFile`]: what hatnd and
//! `hatn eval --model` run. They compute what `hatn-model`'s burn networks compute (its parity
//! test holds them to 1e-4 m), with the three GRU gates fused into one matrix per input and every
//! buffer in a reusable [`Scratch`], so a warmed-up forward allocates nothing.

use hatn_types::T_H;

use super::features::{GOAL_SCALE, SGN_IN, SgnInput};
use super::weights::WeightFile;
use crate::scene::{GOAL_HORIZON_S, MAX_NODES};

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

use crate::numeric::kernels::{dot, exp, gru_update, matmul_add, tanh_in_place};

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

    /// Floating-point operations of one row (a multiply-add counts two).
    pub fn flops(&self) -> u64 {
        (2 * self.d_in * self.d_out) as u64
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

    /// Floating-point operations of one step of one sequence (the two fused products).
    pub fn step_flops(&self) -> u64 {
        (2 * 3 * self.hidden * (self.d_in + self.hidden)) as u64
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
                    *w = if is_real { dot(qi, kj) / scale } else { MASKED };
                    max = max.max(*w);
                }
                let mut sum = 0.0;
                for w in &mut s.w[..n] {
                    *w = exp(*w - max);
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
    /// The goal means are offsets from the ego's constant-speed distance
    /// (`SgnConfig::goal_from_speed`).
    pub goal_from_speed: bool,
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

    /// Floating-point operations of one node of a graph, and of one node pair of its
    /// attention (scores and weighted sum over every head).
    pub fn flops_per_node_and_pair(&self) -> (u64, u64) {
        let steps = if self.sizes.temporal { T_H as u64 } else { 1 };
        let a = &self.attention;
        let per_node = steps * (self.f1_rec.step_flops() + self.f2_rec.step_flops())
            + self.f1_enc.flops()
            + self.f2_enc.flops()
            + a.query.flops()
            + a.key.flops()
            + a.value.flops()
            + a.output.flops()
            + self.f4_enc.flops()
            + self.f3_enc.flops()
            + self.f1_out.flops();
        (per_node, 4 * self.sizes.embed as u64)
    }

    /// Floating-point operations of node 0's goal mixture head (once per graph).
    pub fn flops_per_graph(&self) -> u64 {
        self.f2_out.flops()
    }

    /// One graph (its real nodes come first, as [`super::features::sgn_input`] stores them).
    pub fn forward(&self, x: &SgnInput, s: &mut Scratch, out: &mut SgnOutput) {
        let n = x.node.iter().take_while(|&&v| v > 0.0).count().max(1);
        s.work.sgn_graphs += 1;
        s.work.sgn_nodes += n as u64;
        s.work.sgn_pairs += (n * n) as u64;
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
        let prior_m = if z.goal_from_speed {
            x.rear_speed_now(0) * GOAL_HORIZON_S
        } else {
            0.0
        };
        for c in 0..k {
            out.pi[c] = (s.gmm[c] - max).exp() / total;
            out.mu_m[c] = s.gmm[k + c] * GOAL_SCALE + prior_m;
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
    /// Rows of `context` (each [`Edn::context_width`] wide), and the buffer [`Scratch::select_contexts`]
    /// builds them in.
    context_rows: usize,
    selected: Vec<f32>,
    /// The decoder's input and output of each row at one step, and each row's increment.
    decoder_in: Vec<f32>,
    decoder_out: Vec<f32>,
    prev: Vec<[f32; 2]>,
    chain: Vec<[f32; 2]>,
    jac: edn::JacobianScratch,
    /// The Jacobian of [`Edn::decode_with_jacobian`]'s last call.
    pub jacobian: Vec<f32>,
    /// How the linear fallback is served through this scratch (`hatn_core::learned::fallback`).
    pub fallback: FallbackServing,
    /// With `fallback.keep_unblended`: row 0's increments of the last decode before the blend
    /// (the EDN's own) and the fallback's alone, in that order.
    pub unblended: Unblended,
    /// What the passes through this scratch have done, summed since it was made.
    pub work: Work,
}

/// The linear fallback's weight in the increments decoded through one [`Scratch`], and whether
/// the unblended increments are kept (what the online weight learns from).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FallbackServing {
    /// `None`: the model's configured `edn.linear_blend`.
    pub weight: Option<f32>,
    pub keep_unblended: bool,
}

/// Row 0's increments before the fallback's blend and the fallback's alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unblended(pub [edn::Increments; 2]);

impl Default for Unblended {
    fn default() -> Self {
        Self([[0.0; 2 * hatn_types::T_F]; 2])
    }
}

/// Time and work of the model's stages, summed over the calls that used one [`Scratch`]
/// (hatnd keeps one per track slot): what `hatn bench` splits a tick by, and counts its
/// floating-point operations from ([`super::LearnedModel::flops_by_stage`]). Reading the clock costs
/// tens of nanoseconds; a vehicle costs hundreds of microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Work {
    /// Vehicles the model served.
    pub vehicles: u64,
    /// Routing, scene and semantic graph of those vehicles.
    pub scene_ns: u64,
    /// Model inputs (features) and the route candidates of the modes.
    pub inputs_ns: u64,
    pub sgn_ns: u64,
    /// Encoding and decoding every mode, back to map coordinates.
    pub edn_ns: u64,
    /// Online adaptation's corrections (re-prediction, Jacobian, filter update)...
    pub mekf_ns: u64,
    /// ...of which the filter update.
    pub filter_ns: u64,
    /// SGN forwards, their nodes, and the node pairs of their attention.
    pub sgn_graphs: u64,
    pub sgn_nodes: u64,
    pub sgn_pairs: u64,
    pub edn_encodes: u64,
    pub edn_decode_steps: u64,
    /// GRU tangents carried through a decoding step (the Jacobian's work).
    pub tangent_steps: u64,
    /// Jacobian steps formed (one per differentiated decoding step).
    pub jacobian_steps: u64,
    /// Filter updates, and the outputs (2τ) each had.
    pub mekf_updates: u64,
    pub mekf_outputs: u64,
}

impl Work {
    /// `self - earlier`, field by field (what happened between two readings).
    pub fn since(&self, earlier: &Work) -> Work {
        let d = |a: u64, b: u64| a.saturating_sub(b);
        Work {
            vehicles: d(self.vehicles, earlier.vehicles),
            scene_ns: d(self.scene_ns, earlier.scene_ns),
            inputs_ns: d(self.inputs_ns, earlier.inputs_ns),
            sgn_ns: d(self.sgn_ns, earlier.sgn_ns),
            edn_ns: d(self.edn_ns, earlier.edn_ns),
            mekf_ns: d(self.mekf_ns, earlier.mekf_ns),
            filter_ns: d(self.filter_ns, earlier.filter_ns),
            sgn_graphs: d(self.sgn_graphs, earlier.sgn_graphs),
            sgn_nodes: d(self.sgn_nodes, earlier.sgn_nodes),
            sgn_pairs: d(self.sgn_pairs, earlier.sgn_pairs),
            edn_encodes: d(self.edn_encodes, earlier.edn_encodes),
            edn_decode_steps: d(self.edn_decode_steps, earlier.edn_decode_steps),
            tangent_steps: d(self.tangent_steps, earlier.tangent_steps),
            jacobian_steps: d(self.jacobian_steps, earlier.jacobian_steps),
            mekf_updates: d(self.mekf_updates, earlier.mekf_updates),
            mekf_outputs: d(self.mekf_outputs, earlier.mekf_outputs),
        }
    }

    /// Adds `other` into `self`.
    pub fn add(&mut self, o: &Work) {
        self.vehicles += o.vehicles;
        self.scene_ns += o.scene_ns;
        self.inputs_ns += o.inputs_ns;
        self.sgn_ns += o.sgn_ns;
        self.edn_ns += o.edn_ns;
        self.mekf_ns += o.mekf_ns;
        self.filter_ns += o.filter_ns;
        self.sgn_graphs += o.sgn_graphs;
        self.sgn_nodes += o.sgn_nodes;
        self.sgn_pairs += o.sgn_pairs;
        self.edn_encodes += o.edn_encodes;
        self.edn_decode_steps += o.edn_decode_steps;
        self.tangent_steps += o.tangent_steps;
        self.jacobian_steps += o.jacobian_steps;
        self.mekf_updates += o.mekf_updates;
        self.mekf_outputs += o.mekf_outputs;
    }
}

/// Nanoseconds since `t0`, for [`Work`]'s clocks.
pub fn ns_since(t0: std::time::Instant) -> u64 {
    t0.elapsed().as_nanos() as u64
}

impl Scratch {
    /// Sets the decoder context (as [`Edn::encode`] leaves it), for
    /// [`Edn::decode_from_context`].
    pub fn set_context(&mut self, context: &[f32]) {
        self.context.clear();
        self.context.extend_from_slice(context);
        self.context_rows = 1;
    }

    /// Replaces the contexts by `rows` of them (each an index into the current ones, which may
    /// repeat), so decoding rows can share an encoding.
    pub fn select_contexts(&mut self, rows: &[usize]) {
        let hidden = self.context.len() / self.context_rows.max(1);
        self.selected.clear();
        for &r in rows {
            self.selected
                .extend_from_slice(&self.context[r * hidden..(r + 1) * hidden]);
        }
        std::mem::swap(&mut self.context, &mut self.selected);
        self.context_rows = rows.len();
    }

    /// Every row's context of the last [`Edn::encode_rows`] (`[rows, hidden]`).
    pub fn contexts(&self) -> &[f32] {
        &self.context
    }

    /// The context of the last [`Edn::encode`] (its first row's, after [`Edn::encode_rows`]).
    pub fn context(&self) -> &[f32] {
        &self.context[..self.context.len() / self.context_rows.max(1)]
    }
}

/// The adapted parameters of the EDN's output layer: `W [dense, 2]` row-major, then `b [2]`;
/// `2 dense + 2` values.
pub type OutputLayer = [f32];

mod edn;

#[cfg(test)]
pub(crate) use edn::random_edn;
pub use edn::{DecodeRow, Edn, Increments, OUTPUT_SCALE};
