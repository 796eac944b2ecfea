//! The two networks in burn: the Semantic Graph Network (SGN) and the Encoder-Decoder Network
//! (EDN), as the paper's appendices A and B and its Table 5 describe them.
//!
//! SGN, per graph of N nodes over T_H steps:
//! - `f1_rec`, `f2_rec`: GRUs over each node's absolute and relative features; their last
//!   hidden states are embedded by `f1_enc`, `f2_enc` (dense + tanh).
//! - relationship reasoning: attention of every node over every real node of its graph on the
//!   embedded relative features (burn's `MultiHeadAttention`, padding masked), giving h̄_i.
//! - `f4_enc` (dense + tanh) over [ĥ_i, ĥ'_i], then `f3_enc` (dense, no activation) over
//!   [h̄_i, h̃_i] gives the latent node state z_i.
//! - `f1_out`: one insertion logit per node, softmax over the candidates only (the paper's
//!   normalised sigmoid, written as a softmax); `f2_out`: a K-component 1-D GMM over the node's
//!   goal (logits of the mixing weights, means, log standard deviations), in units of
//!   [`GOAL_SCALE`].
//!
//! EDN: a GRU encoder over the T_H past Frenet steps gives the context (its last hidden state),
//! the decoder GRU starts from it; at each of the T_F steps its input is the previous output
//! increment (the current one first), the goal and the decoding step (k / T_F), the paper's
//! best "Input" integration of both intention signals; two dense tanh layers and a linear one
//! map its state to the change of the increment of s and d (m), added to the previous one
//! (outputs are increments, as the paper's best representation; the residual form makes
//! constant speed along the path the starting point). No dropout: the data are plenty and
//! training stays deterministic.

use burn::module::Param;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::gru::{Gru, GruConfig};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{log_softmax, tanh};
use hatn_types::{T_F, T_H};

use hatn_core::learned::config::{EdnConfig, SgnConfig};
use hatn_core::learned::features::{EDN_IN, GOAL_SCALE, SGN_IN, SGN_SCALE};
use hatn_core::scene::{GOAL_HORIZON_S, REAR_SPEED};
// Shared with the served forward pass, so the two cannot disagree.
use hatn_core::learned::net::{DECODER_IN, LOG_SIGMA_MAX, LOG_SIGMA_MIN, MASKED, RESIDUAL_SCALE};
use hatn_core::learned::weights::WeightFile;
use hatn_core::scene::MAX_NODES;

#[derive(Module, Debug)]
pub struct Sgn {
    f1_rec: Gru,
    f2_rec: Gru,
    f1_enc: Linear,
    f2_enc: Linear,
    attention: MultiHeadAttention,
    f4_enc: Linear,
    f3_enc: Linear,
    f1_out: Linear,
    f2_out: Linear,
    components: usize,
    /// Encode the T_H past steps (else the current one only).
    temporal: bool,
    /// The goal means are offsets from each node's constant-speed distance.
    goal_from_speed: bool,
}

/// What the SGN says about a batch of graphs.
#[derive(Debug, Clone)]
pub struct SgnOutput {
    /// `[B, N]` log-probabilities of insertion (masked nodes at a large negative value).
    pub insertion_logp: Tensor<2>,
    /// `[B, N, K]` log mixing weights, means (goal / GOAL_SCALE) and log standard deviations.
    pub log_pi: Tensor<3>,
    pub mu: Tensor<3>,
    pub log_sigma: Tensor<3>,
}

impl SgnOutput {
    /// `[B, N]` mixture means of every node's goal (m).
    pub fn goal_mean(&self) -> Tensor<2> {
        (self.log_pi.clone().exp() * self.mu.clone())
            .sum_dim(2)
            .squeeze_dim::<2>(2)
            .mul_scalar(GOAL_SCALE)
    }
}

/// One batch of SGN inputs on a device.
#[derive(Debug, Clone)]
pub struct SgnBatch {
    /// `[B, N, T_H, SGN_IN]`
    pub abs: Tensor<4>,
    pub rel: Tensor<4>,
    /// `[B, N]` 1 for real nodes / candidates.
    pub node: Tensor<2>,
    pub candidate: Tensor<2>,
}

impl Sgn {
    pub fn new(c: &SgnConfig, device: &Device) -> Self {
        let gru = |d_in| GruConfig::new(d_in, c.rnn_hidden, true).init(device);
        let lin = |a, b| LinearConfig::new(a, b).init(device);
        Self {
            f1_rec: gru(SGN_IN),
            f2_rec: gru(SGN_IN),
            f1_enc: lin(c.rnn_hidden, c.embed),
            f2_enc: lin(c.rnn_hidden, c.embed),
            attention: MultiHeadAttentionConfig::new(c.embed, c.heads)
                .with_dropout(0.0)
                .init(device),
            f4_enc: lin(2 * c.embed, c.embed),
            f3_enc: lin(2 * c.embed, c.latent),
            f1_out: lin(c.latent, 1),
            f2_out: lin(c.latent, 3 * c.gmm_components),
            components: c.gmm_components,
            temporal: c.temporal,
            goal_from_speed: c.goal_from_speed,
        }
    }

    fn encode(&self, gru: &Gru, x: Tensor<4>) -> Tensor<2> {
        let x = if self.temporal {
            x
        } else {
            x.slice(s![.., .., T_H - 1..T_H, ..])
        };
        let [b, n, t, f] = x.dims();
        let h = gru.forward(x.reshape([b * n, t, f]), None);
        let [_, _, hidden] = h.dims();
        h.slice(s![.., t - 1, ..]).reshape([b * n, hidden])
    }

    pub fn forward(&self, x: &SgnBatch) -> SgnOutput {
        let [b, n, _, _] = x.abs.dims();
        let h = self.encode(&self.f1_rec, x.abs.clone());
        let h_rel = self.encode(&self.f2_rec, x.rel.clone());
        let e = tanh(self.f1_enc.forward(h));
        let e_rel = tanh(self.f2_enc.forward(h_rel));
        let [_, embed] = e.dims();
        let e = e.reshape([b, n, embed]);
        let e_rel = e_rel.reshape([b, n, embed]);
        let pad = x.node.clone().lower_elem(0.5);
        let h_bar = self
            .attention
            .forward(MhaInput::self_attn(e_rel.clone()).mask_pad(pad))
            .context;
        let h_tilde = tanh(self.f4_enc.forward(Tensor::cat(vec![e, e_rel], 2)));
        let z = self.f3_enc.forward(Tensor::cat(vec![h_bar, h_tilde], 2));
        let logits: Tensor<2> = self.f1_out.forward(z.clone()).squeeze_dim(2);
        let not_candidate = x.candidate.clone().lower_elem(0.5);
        let insertion_logp = log_softmax(logits.mask_fill(not_candidate, MASKED), 1);
        let gmm = self.f2_out.forward(z);
        let k = self.components;
        let log_pi = log_softmax(gmm.clone().slice(s![.., .., 0..k]), 2);
        let mut mu = gmm.clone().slice(s![.., .., k..2 * k]);
        if self.goal_from_speed {
            // The rear boundary's speed now, as the served SGN reads it
            // (`SgnInput::rear_speed_now`), times 3 s, in units of GOAL_SCALE.
            let speed = x
                .abs
                .clone()
                .slice(s![.., .., T_H - 1..T_H, REAR_SPEED..REAR_SPEED + 1])
                .reshape([b, n, 1]);
            let prior = speed.mul_scalar(SGN_SCALE[REAR_SPEED] * GOAL_HORIZON_S / GOAL_SCALE);
            mu = mu + prior.expand([b, n, k]);
        }
        let log_sigma = gmm
            .slice(s![.., .., 2 * k..3 * k])
            .clamp(LOG_SIGMA_MIN, LOG_SIGMA_MAX);
        SgnOutput {
            insertion_logp,
            log_pi,
            mu,
            log_sigma,
        }
    }
}

impl Sgn {
    /// The weights under the names the served networks read (`hatn_core::learned::net`).
    pub fn export(&self, w: &mut WeightFile) -> anyhow::Result<()> {
        export_gru(w, "sgn.f1_rec", &self.f1_rec)?;
        export_gru(w, "sgn.f2_rec", &self.f2_rec)?;
        for (name, l) in [
            ("sgn.f1_enc", &self.f1_enc),
            ("sgn.f2_enc", &self.f2_enc),
            ("sgn.f4_enc", &self.f4_enc),
            ("sgn.f3_enc", &self.f3_enc),
            ("sgn.f1_out", &self.f1_out),
            ("sgn.f2_out", &self.f2_out),
            ("sgn.attention.query", &self.attention.query),
            ("sgn.attention.key", &self.attention.key),
            ("sgn.attention.value", &self.attention.value),
            ("sgn.attention.output", &self.attention.output),
        ] {
            export_linear(w, name, l)?;
        }
        Ok(())
    }
}

impl Edn {
    pub fn export(&self, w: &mut WeightFile) -> anyhow::Result<()> {
        export_gru(w, "edn.encoder", &self.encoder)?;
        export_gru(w, "edn.decoder", &self.decoder)?;
        export_linear(w, "edn.dense1", &self.dense1)?;
        export_linear(w, "edn.dense2", &self.dense2)?;
        if let Some(skip) = &self.skip {
            export_linear(w, "edn.skip", skip)?;
        }
        export_linear(w, "edn.output", &self.output)?;
        if let Some(gain) = &self.gain {
            let (shape, v) = values(gain.val())?;
            w.insert("edn.gain", shape, v);
        }
        Ok(())
    }
}

fn values<const D: usize>(t: Tensor<D>) -> anyhow::Result<(Vec<usize>, Vec<f32>)> {
    let shape = t.dims().to_vec();
    let v = t
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading a weight: {e:?}"))?;
    Ok((shape, v))
}

/// A parameter no gradient reaches (fitted by least squares, not trained).
fn fixed<const D: usize>(t: Tensor<D>) -> Param<Tensor<D>> {
    Param::from_tensor(t).set_require_grad(false)
}

fn export_linear(w: &mut WeightFile, name: &str, l: &Linear) -> anyhow::Result<()> {
    let (shape, v) = values(l.weight.val())?;
    w.insert(format!("{name}.weight"), shape, v);
    let bias = l
        .bias
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("{name} has no bias"))?;
    let (shape, v) = values(bias.val())?;
    w.insert(format!("{name}.bias"), shape, v);
    Ok(())
}

fn export_gru(w: &mut WeightFile, name: &str, g: &Gru) -> anyhow::Result<()> {
    for (gate, c) in [
        ("update", &g.update_gate),
        ("reset", &g.reset_gate),
        ("new", &g.new_gate),
    ] {
        export_linear(w, &format!("{name}.{gate}.input"), &c.input_transform)?;
        export_linear(w, &format!("{name}.{gate}.hidden"), &c.hidden_transform)?;
    }
    Ok(())
}

/// SGN loss terms (means over what is labelled).
pub struct SgnLoss {
    pub total: Tensor<1>,
    pub goal_nll: Tensor<1>,
    pub insertion_ce: Tensor<1>,
}

/// `L = L_goal + β L_insertion`: the goal NLL of every node with a known goal (the paper trains
/// every node's goal, not only the ego's: more interaction reasoning, more data) and the
/// insertion cross-entropy of every labelled graph.
pub fn sgn_loss(
    out: &SgnOutput,
    goal: Tensor<2>,
    goal_mask: Tensor<2>,
    label_onehot: Tensor<2>,
    labelled: usize,
    beta: f64,
) -> SgnLoss {
    let g: Tensor<3> = goal.div_scalar(GOAL_SCALE).unsqueeze_dim(2);
    let z = (g - out.mu.clone()) / out.log_sigma.clone().exp();
    // log N(g; mu, sigma) per component, then log-sum-exp with the mixing weights.
    let log_n = z.powf_scalar(2.0).mul_scalar(-0.5)
        - out.log_sigma.clone()
        - 0.5 * (2.0 * std::f32::consts::PI).ln();
    let joint = out.log_pi.clone() + log_n;
    let max = joint.clone().max_dim(2).detach();
    let lse: Tensor<2> = ((joint - max.clone()).exp().sum_dim(2).log() + max).squeeze_dim(2);
    let valid = goal_mask.clone().sum().clamp_min(1.0);
    let goal_nll = -(lse * goal_mask).sum() / valid;
    let insertion_ce = -(out.insertion_logp.clone() * label_onehot)
        .sum()
        .div_scalar(labelled.max(1) as f32);
    SgnLoss {
        total: goal_nll.clone() + insertion_ce.clone().mul_scalar(beta as f32),
        goal_nll,
        insertion_ce,
    }
}

#[derive(Module, Debug)]
pub struct Edn {
    encoder: Gru,
    decoder: Gru,
    dense1: Linear,
    dense2: Linear,
    output: Linear,
    /// The history's linear path to the increments (`EdnConfig::skip`), from zero.
    skip: Option<Linear>,
    /// Per step and coordinate, how much of the decoder's change of the increment is kept
    /// (`[T_F * 2]`, `EdnConfig::skip_gain`), fitted with the skip path; none: all of it.
    gain: Option<Param<Tensor<1>>>,
    /// Intention inputs of the decoder (off: fed as zeros).
    goal_input: bool,
    time_input: bool,
}

impl Edn {
    pub fn new(c: &EdnConfig, device: &Device) -> Self {
        Self {
            encoder: GruConfig::new(EDN_IN, c.rnn_hidden, true).init(device),
            decoder: GruConfig::new(DECODER_IN, c.rnn_hidden, true).init(device),
            dense1: LinearConfig::new(c.rnn_hidden, c.dense).init(device),
            dense2: LinearConfig::new(c.dense, c.dense).init(device),
            output: LinearConfig::new(c.dense, 2).init(device),
            // Zero until training sets it (`Edn::set_skip`).
            skip: c.skip.then(|| {
                LinearConfig::new(T_H * EDN_IN, 2 * T_F)
                    .with_initializer(Initializer::Zeros)
                    .init(device)
            }),
            // One until training sets it (`Edn::with_skip`).
            gain: c
                .skip_gain
                .then(|| fixed(Tensor::<1>::ones([2 * T_F], device))),
            goal_input: c.intention.goal(),
            time_input: c.intention.time(),
        }
    }

    /// This EDN with a skip path of `weight` and `bias` (as [`Edn::set_skip`] takes them),
    /// whether or not it had one, and the gains `gain` (`[T_F * 2]`) on the decoder's changes
    /// (none: the decoder's changes kept whole).
    pub fn with_skip(
        mut self,
        weight: Vec<f32>,
        bias: Vec<f32>,
        gain: Option<Vec<f32>>,
        device: &Device,
    ) -> Self {
        self.skip = Some(LinearConfig::new(T_H * EDN_IN, 2 * T_F).init(device));
        self.set_skip(weight, bias, device);
        self.gain = gain.map(|g| fixed(Tensor::from_data(TensorData::new(g, [2 * T_F]), device)));
        self
    }

    /// Sets the skip path (`[T_H * EDN_IN, 2 T_F]` row-major, and its bias); a model without
    /// one is left as it is.
    pub fn set_skip(&mut self, weight: Vec<f32>, bias: Vec<f32>, device: &Device) {
        if let Some(l) = self.skip.as_mut() {
            let w =
                Tensor::<2>::from_data(TensorData::new(weight, [T_H * EDN_IN, 2 * T_F]), device);
            let b = Tensor::<1>::from_data(TensorData::new(bias, [2 * T_F]), device);
            l.weight = fixed(w);
            l.bias = Some(fixed(b));
        }
    }

    /// `history [B, T_H, EDN_IN]`, `goal [B]` (m) -> future increments `[B, T_F, 2]` (m).
    pub fn forward(&self, history: Tensor<3>, goal: Tensor<1>) -> Tensor<3> {
        let [b, t, _] = history.dims();
        debug_assert_eq!(t, T_H);
        let device = history.device();
        let enc = self.encoder.forward(history.clone(), None);
        let [_, _, hidden] = enc.dims();
        let mut state: Tensor<2> = enc.slice(s![.., t - 1, ..]).reshape([b, hidden]);
        let goal_scale = if self.goal_input {
            GOAL_SCALE.recip()
        } else {
            0.0
        };
        let goal: Tensor<2> = goal.mul_scalar(goal_scale).unsqueeze_dim(1);
        // Fixed (no gradient reaches it): fitted once by least squares, see `Edn::set_skip`.
        // On detached copies, so that no graph is recorded for it at all (a recorded branch
        // that backward never visits is kept alive by the parameters: training slowed down
        // epoch after epoch).
        let skip: Option<Tensor<3>> = self.skip.as_ref().map(|l| {
            let w = l.weight.val().detach();
            let x = history.clone().detach().reshape([b, T_H * EDN_IN]);
            let y = match &l.bias {
                Some(bias) => x.matmul(w) + bias.val().detach().unsqueeze_dim::<2>(0),
                None => x.matmul(w),
            };
            y.reshape([b, T_F, 2])
        });
        let gain: Option<Tensor<2>> = self
            .gain
            .as_ref()
            .map(|g| g.val().detach().reshape([T_F, 2]));
        // The current increment (last past step, channels ds, dd) starts the decoding.
        let mut prev: Tensor<2> = history.slice(s![.., t - 1, 0..2]).reshape([b, 2]);
        let start = prev.clone();
        // The decoder's running increment; what it is fed back (`prev`) adds the skip path.
        let mut chain = prev.clone();
        let mut outs = Vec::with_capacity(T_F);
        for k in 0..T_F {
            let step_input = if self.time_input {
                (k + 1) as f32 / T_F as f32
            } else {
                0.0
            };
            let step = Tensor::<2>::full([b, 1], step_input, &device);
            let input =
                Tensor::cat(vec![prev.clone(), goal.clone(), step], 1).unsqueeze_dim::<3>(1);
            state = self
                .decoder
                .forward(input, Some(state))
                .reshape([b, hidden]);
            let y = tanh(self.dense1.forward(state.clone()));
            let y = tanh(self.dense2.forward(y));
            // Residual on the previous increment: a zero output continues at constant speed
            // along the path, so the network only learns the change (and the first steps, where
            // motion is nearly constant, start right).
            chain = chain + self.output.forward(y).mul_scalar(RESIDUAL_SCALE);
            // What is kept of the decoder's change since the start.
            let kept = match &gain {
                Some(g) => {
                    start.clone()
                        + (chain.clone() - start.clone()) * g.clone().slice(s![k..k + 1, ..])
                }
                None => chain.clone(),
            };
            let y = match &skip {
                Some(skip) => kept + skip.clone().slice(s![.., k, ..]).reshape([b, 2]),
                None => kept,
            };
            outs.push(y.clone());
            prev = y;
        }
        Tensor::stack(outs, 1)
    }
}

/// Mean displacement (m) between predicted and true positions, both given as increments
/// `[B, T_F, 2]`: what ADE measures, so what the EDN minimises.
pub fn edn_loss(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let diff = (pred - target).cumsum(1);
    (diff.powf_scalar(2.0).sum_dim(2) + 1e-6).sqrt().mean()
}

/// The EDN's training loss: [`edn_loss`] with step k (1-based) weighted `1 + near_weight / k`,
/// the weights normalised to a mean of 1 (see `EdnConfig::near_weight`).
pub fn edn_training_loss(pred: Tensor<3>, target: Tensor<3>, near_weight: f64) -> Tensor<1> {
    if near_weight == 0.0 {
        return edn_loss(pred, target);
    }
    let device = pred.device();
    let raw: Vec<f32> = (1..=T_F)
        .map(|k| (1.0 + near_weight / k as f64) as f32)
        .collect();
    let mean = raw.iter().sum::<f32>() / T_F as f32;
    let w: Vec<f32> = raw.iter().map(|v| v / mean).collect();
    let w = Tensor::<3>::from_data(TensorData::new(w, [1, T_F, 1]), &device);
    let diff = (pred - target).cumsum(1);
    ((diff.powf_scalar(2.0).sum_dim(2) + 1e-6).sqrt() * w).mean()
}

/// Nodes in a batch's padded tensors.
pub const NODES: usize = MAX_NODES;
