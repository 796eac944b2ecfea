//! Training: the SGN first (goal NLL + β insertion CE), then the EDN on ground-truth goals,
//! then a few EDN epochs on the trained SGN's goals. Each stage validates every epoch, keeps its
//! best weights and stops early after `patience` epochs without improvement. Batches are drawn
//! in an order fixed by the seed, and weights are initialised from the device seed, so the same
//! seed and data give the same weights. burn keeps one generator per device for the whole
//! process: that holds while nothing else in the process draws from it during `train`.

use std::time::Instant;

use anyhow::Context as _;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use hatn_types::T_F;
use serde::Serialize;

use crate::dataset::Dataset;
use crate::model::{CpuBackend, Hatn, edn_history, node_rows, nodes_in, rows, sgn_batch, to_vec};
use crate::net::{Edn, Sgn, SgnLoss, SgnOutput, edn_loss, edn_training_loss, sgn_loss};
use hatn_core::learned::config::HatnConfig;

/// One line of the JSON-lines training log.
#[derive(Debug, Clone, Serialize)]
pub struct EpochLog {
    pub stage: &'static str,
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    /// SGN: ego goal error (m); EDN: ADE 3 s (m) with the SGN's goals.
    pub val_metric: f64,
    /// SGN: insertion accuracy; EDN: ADE 3 s with the true goals.
    pub val_extra: f64,
    pub best: bool,
    pub seconds: f64,
}

/// What the caller hears while training runs.
pub trait Progress {
    fn stage(&mut self, name: &'static str, epochs: usize, batches_per_epoch: usize);
    fn batch(&mut self, loss: f64);
    fn epoch(&mut self, log: &EpochLog);
}

/// A silent [`Progress`].
pub struct Quiet;

impl Progress for Quiet {
    fn stage(&mut self, _: &'static str, _: usize, _: usize) {}
    fn batch(&mut self, _: f64) {}
    fn epoch(&mut self, _: &EpochLog) {}
}

/// A small deterministic generator for the batch order (splitmix64).
struct Shuffle(u64);

impl Shuffle {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (self.next() % (i as u64 + 1)) as usize;
            p.swap(i, j);
        }
        p
    }
}

fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_scalar::<f32>())
}

fn label_onehot(d: &Dataset, idx: &[usize], n: usize, device: &Device) -> (Tensor<2>, usize) {
    let mut v = vec![0.0f32; idx.len() * n];
    let mut labelled = 0;
    for (r, &i) in idx.iter().enumerate() {
        if let Ok(l) = usize::try_from(d.label[i])
            && l < n
        {
            v[r * n + l] = 1.0;
            labelled += 1;
        }
    }
    (
        Tensor::from_data(TensorData::new(v, [idx.len(), n]), device),
        labelled,
    )
}

/// Per-node values (`[MAX_NODES]` per row) of rows `idx`, cut to `n` nodes.
fn per_node(src: &[f32], idx: &[usize], n: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(
        TensorData::new(node_rows(src, 1, idx, n), [idx.len(), n]),
        device,
    )
}

fn targets(d: &Dataset, idx: &[usize], device: &Device) -> Tensor<3> {
    Tensor::from_data(
        TensorData::new(
            rows(&d.target, Dataset::TARGET_ROW, idx),
            [idx.len(), T_F, 2],
        ),
        device,
    )
}

fn vector(v: Vec<f32>, device: &Device) -> Tensor<1> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

/// The SGN on rows `idx` (cut to their largest graph's nodes, returned) and its loss.
fn sgn_forward_loss(
    sgn: &Sgn,
    d: &Dataset,
    idx: &[usize],
    cfg: &HatnConfig,
    device: &Device,
) -> (SgnOutput, usize, SgnLoss) {
    let n = nodes_in(d, idx);
    let out = sgn.forward(&sgn_batch(d, idx, n, device));
    let (onehot, labelled) = label_onehot(d, idx, n, device);
    let loss = sgn_loss(
        &out,
        per_node(&d.goal, idx, n, device),
        per_node(&d.goal_mask, idx, n, device),
        onehot,
        labelled,
        cfg.sgn.beta,
    );
    (out, n, loss)
}

/// One SGN optimisation step on rows `idx`; returns the loss.
pub fn sgn_step(
    sgn: Sgn,
    optim: &mut burn::optim::ModuleOptimizer,
    d: &Dataset,
    idx: &[usize],
    cfg: &HatnConfig,
    device: &Device,
) -> (Sgn, f64) {
    let (_, _, loss) = sgn_forward_loss(&sgn, d, idx, cfg, device);
    let value = scalar(loss.total.clone());
    let grads = GradientsParams::from_grads(loss.total.backward(), &sgn);
    (optim.step(cfg.train.sgn_lr, sgn, grads), value)
}

/// One EDN optimisation step on rows `idx` with goals `goal` (m, one per row).
#[allow(clippy::too_many_arguments)]
pub fn edn_step(
    edn: Edn,
    optim: &mut burn::optim::ModuleOptimizer,
    d: &Dataset,
    idx: &[usize],
    goal: Vec<f32>,
    lr: f64,
    near_weight: f64,
    device: &Device,
) -> (Edn, f64) {
    let pred = edn.forward(edn_history(d, idx, device), vector(goal, device));
    let loss = edn_training_loss(pred, targets(d, idx, device), near_weight);
    let value = scalar(loss.clone());
    let grads = GradientsParams::from_grads(loss.backward(), &edn);
    (optim.step(lr, edn, grads), value)
}

struct SgnVal {
    loss: f64,
    goal_err: f64,
    accuracy: f64,
    /// Node-0 goal means (m) per row.
    goals: Vec<f32>,
}

fn sgn_validate(
    sgn: &Sgn,
    d: &Dataset,
    cfg: &HatnConfig,
    device: &Device,
) -> anyhow::Result<SgnVal> {
    let all: Vec<usize> = (0..d.n).collect();
    let (mut loss, mut err, mut right, mut labelled) = (0.0, 0.0, 0usize, 0usize);
    let mut goals = Vec::with_capacity(d.n);
    for chunk in all.chunks(512) {
        let (out, n, terms) = sgn_forward_loss(sgn, d, chunk, cfg, device);
        loss += scalar(terms.total) * chunk.len() as f64;
        let g = to_vec(out.goal_mean())?;
        let p = to_vec(out.insertion_logp)?;
        for (r, &i) in chunk.iter().enumerate() {
            let g0 = g[r * n];
            goals.push(g0);
            err += f64::from((g0 - d.ego_goal[i]).abs());
            if let Ok(l) = usize::try_from(d.label[i]) {
                labelled += 1;
                let row = &p[r * n..(r + 1) * n];
                let best = row
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map_or(0, |(i, _)| i);
                right += usize::from(best == l);
            }
        }
    }
    let n = d.n.max(1) as f64;
    Ok(SgnVal {
        loss: loss / n,
        goal_err: err / n,
        accuracy: right as f64 / labelled.max(1) as f64,
        goals,
    })
}

/// ADE at 3 s (Frenet displacement, m) of the EDN on every row with goals `goal`.
fn edn_validate(edn: &Edn, d: &Dataset, goal: &[f32], device: &Device) -> f64 {
    let all: Vec<usize> = (0..d.n).collect();
    let mut sum = 0.0;
    for chunk in all.chunks(512) {
        let g: Vec<f32> = chunk.iter().map(|&i| goal[i]).collect();
        let pred = edn.forward(edn_history(d, chunk, device), vector(g, device));
        sum += scalar(edn_loss(pred, targets(d, chunk, device))) * chunk.len() as f64;
    }
    sum / d.n.max(1) as f64
}

/// What every EDN epoch trains and validates on.
struct EdnEpochs<'a> {
    train: &'a Dataset,
    val: &'a Dataset,
    /// Validation goals: the SGN's (what the EDN is chosen on) and the true ones (reported).
    val_goals: &'a [f32],
    val_true: &'a [f32],
    batch: usize,
    near_weight: f64,
    inner: &'a Device,
    device: &'a Device,
}

impl EdnEpochs<'_> {
    /// One epoch on the training rows toward `goals` (one per row) at `lr`, then validation;
    /// `best` says whether it beat `best_so_far`.
    #[allow(clippy::too_many_arguments)]
    fn epoch(
        &self,
        stage: &'static str,
        epoch: usize,
        mut edn: Edn,
        optim: &mut burn::optim::ModuleOptimizer,
        goals: &[f32],
        lr: f64,
        best_so_far: f64,
        shuffle: &mut Shuffle,
        progress: &mut dyn Progress,
    ) -> (Edn, Edn, EpochLog) {
        let t0 = Instant::now();
        let order = shuffle.permutation(self.train.n);
        let mut total = 0.0;
        for chunk in order.chunks(self.batch) {
            let goal = chunk.iter().map(|&i| goals[i]).collect();
            let (next, loss) = edn_step(
                edn,
                optim,
                self.train,
                chunk,
                goal,
                lr,
                self.near_weight,
                self.device,
            );
            edn = next;
            total += loss * chunk.len() as f64;
            progress.batch(loss);
        }
        let e = edn.valid();
        let ade = edn_validate(&e, self.val, self.val_goals, self.inner);
        let ade_true = edn_validate(&e, self.val, self.val_true, self.inner);
        let line = EpochLog {
            stage,
            epoch,
            train_loss: total / self.train.n as f64,
            val_loss: ade,
            val_metric: ade,
            val_extra: ade_true,
            best: ade < best_so_far,
            seconds: t0.elapsed().as_secs_f64(),
        };
        progress.epoch(&line);
        (edn, e, line)
    }
}

/// Ridge strength of the EDN's skip path (relative, on standardised features as the ridge
/// baselines): the history repeats `d_t` in every step, so some is needed.
const SKIP_ALPHA: f64 = 1e-6;

/// The EDN's skip path (`EdnConfig::skip`) fitted by least squares on the training rows: the
/// linear map of the history to what the future increments add to the current one (the
/// decoder's starting point). Returns the weight `[T_H * EDN_IN, 2 T_F]` and the bias.
pub fn fit_skip(d: &Dataset) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    fit_skip_on(d, None)
}

/// The linear fallback (`EdnConfig::linear`) fitted on the training rows: the same least
/// squares as a skip path fitted before training, alone, so it predicts the increments by
/// itself.
pub fn fit_linear(d: &Dataset) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    fit_skip(d).context("fitting the linear fallback")
}

/// A skip path fitted after training: its weight `[T_H * EDN_IN, 2 T_F]` and bias, and with
/// `EdnConfig::skip_gain` the gains `[2 T_F]` on the decoder's changes.
pub type FittedSkip = (Vec<f32>, Vec<f32>, Option<Vec<f32>>);

/// The skip path fitted to the targets of `d` with the trained EDN's increments `predicted`
/// (per row, `2 T_F`): plain, toward what the EDN leaves, or with `gain`, each increment
/// column `k` as the current increment plus `g_k` times the EDN's change of it plus the skip
/// path, `g_k` fitted with the skip path's weights by the same least squares (one solve per
/// column, as each column has its own EDN change).
pub fn fit_skip_after(d: &Dataset, predicted: &[f32], gain: bool) -> anyhow::Result<FittedSkip> {
    use hatn_core::baselines::ridge::Moments;
    use hatn_core::learned::features::EDN_IN;
    use hatn_types::T_H;
    if !gain {
        let (w, b) = fit_skip_on(d, Some(predicted))?;
        return Ok((w, b, None));
    }
    let (p, q) = (T_H * EDN_IN, 2 * T_F);
    let last = (T_H - 1) * EDN_IN;
    let mut columns: Vec<Moments> = (0..q).map(|_| Moments::new(p + 1, 1)).collect();
    let mut x = vec![0.0; p + 1];
    for i in 0..d.n {
        let h = &d.edn[i * p..(i + 1) * p];
        for (to, v) in x.iter_mut().zip(h) {
            *to = f64::from(*v);
        }
        for (k, m) in columns.iter_mut().enumerate() {
            let current = h[last + k % 2];
            x[p] = f64::from(predicted[i * q + k] - current);
            m.add(&x, &[f64::from(d.target[i * q + k] - current)]);
        }
    }
    let (mut weight, mut bias, mut gains) = (vec![0.0f32; p * q], vec![0.0f32; q], vec![0.0; q]);
    for (k, m) in columns.iter().enumerate() {
        let fit = m
            .solve(SKIP_ALPHA)
            .map_err(|e| anyhow::anyhow!("fitting the EDN skip path's column {k}: {e:?}"))?;
        let (a, c) = fit.raw();
        for i in 0..p {
            weight[i * q + k] = a[i] as f32;
        }
        gains[k] = a[p] as f32;
        bias[k] = c[0] as f32;
    }
    Ok((weight, bias, Some(gains)))
}

/// [`fit_skip`] toward what is left of the targets after `predicted` (per row, the `2 T_F`
/// increments a trained EDN gives), or, without it, after the current increment.
fn fit_skip_on(d: &Dataset, predicted: Option<&[f32]>) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    use hatn_core::baselines::ridge::Moments;
    use hatn_core::learned::features::EDN_IN;
    use hatn_types::T_H;
    let (p, q) = (T_H * EDN_IN, 2 * T_F);
    let mut m = Moments::new(p, q);
    let (mut x, mut y) = (vec![0.0; p], vec![0.0; q]);
    for i in 0..d.n {
        let h = &d.edn[i * p..(i + 1) * p];
        let last = (T_H - 1) * EDN_IN;
        for (to, v) in x.iter_mut().zip(h) {
            *to = f64::from(*v);
        }
        for (k, to) in y.iter_mut().enumerate() {
            let base = match predicted {
                Some(p) => p[i * q + k],
                None => h[last + k % 2],
            };
            *to = f64::from(d.target[i * q + k] - base);
        }
        m.add(&x, &y);
    }
    let fit = m
        .solve(SKIP_ALPHA)
        .map_err(|e| anyhow::anyhow!("fitting the EDN skip path: {e:?}"))?;
    let (a, c) = fit.raw();
    Ok((
        a.iter().map(|&v| v as f32).collect(),
        c.iter().map(|&v| v as f32).collect(),
    ))
}

/// Trains a model on `train`, choosing epochs and weights on `val`; `log` gets every epoch.
pub fn train(
    config: &HatnConfig,
    train: &Dataset,
    val: &Dataset,
    backend: CpuBackend,
    progress: &mut dyn Progress,
    log: &mut dyn FnMut(&EpochLog) -> anyhow::Result<()>,
) -> anyhow::Result<Hatn> {
    train_from(config, train, val, backend, None, progress, log)
}

/// [`train`] with the SGN of `sgn_from` (a model directory whose `sgn` config is `config`'s)
/// instead of training one: only the EDN is trained, toward that SGN's goals. For the EDN's
/// own ablations, which the SGN does not depend on (its 12 epochs are most of the time).
pub fn train_from(
    config: &HatnConfig,
    train: &Dataset,
    val: &Dataset,
    backend: CpuBackend,
    sgn_from: Option<&std::path::Path>,
    progress: &mut dyn Progress,
    log: &mut dyn FnMut(&EpochLog) -> anyhow::Result<()>,
) -> anyhow::Result<Hatn> {
    config.validate()?;
    anyhow::ensure!(train.n > 0, "no training samples");
    anyhow::ensure!(val.n > 0, "no validation samples");
    let inner = backend.device();
    let device = inner.clone().autodiff();
    device.seed(config.train.seed);
    let skip_after = config.edn.skip && config.edn.skip_after;
    // A skip path fitted after training is absent while the EDN trains.
    let mut training = config.clone();
    training.edn.skip &= !skip_after;
    training.edn.skip_gain &= !skip_after;
    let mut model = Hatn::new(training, device.clone());
    if config.edn.skip && !skip_after {
        let (w, b) = fit_skip(train)?;
        model.edn.set_skip(w, b, &device);
    }
    let mut shuffle = Shuffle(config.train.seed);
    let tc = &config.train;
    let batches = train.n.div_ceil(tc.batch);
    let adam = || {
        AdamConfig::new()
            .with_grad_clipping(Some(GradientClippingConfig::Norm(tc.clip_norm as f32)))
            .init()
    };

    // Stage 1: SGN.
    if let Some(dir) = sgn_from {
        let from = Hatn::load(dir, inner.clone())
            .with_context(|| format!("reading the SGN of {}", dir.display()))?;
        anyhow::ensure!(
            from.config.sgn == config.sgn,
            "the SGN of {} was trained with other settings (its config.json's \"sgn\") than this training's",
            dir.display()
        );
        model.sgn = from.sgn.to_device(&device).train();
    }
    let sgn_epochs = if sgn_from.is_some() { 0 } else { tc.sgn_epochs };
    progress.stage("sgn", sgn_epochs, batches);
    let mut sgn = model.sgn;
    let mut optim = adam();
    let mut best_sgn = (f64::INFINITY, sgn.valid(), Vec::new());
    if sgn_epochs == 0 {
        best_sgn.2 = sgn_validate(&sgn.valid(), val, config, &inner)?.goals;
    }
    let mut since_best = 0;
    for epoch in 0..sgn_epochs {
        let t0 = Instant::now();
        let order = shuffle.permutation(train.n);
        let mut total = 0.0;
        for chunk in order.chunks(tc.batch) {
            let (next, loss) = sgn_step(sgn, &mut optim, train, chunk, config, &device);
            sgn = next;
            total += loss * chunk.len() as f64;
            progress.batch(loss);
        }
        let v = sgn_validate(&sgn.valid(), val, config, &inner)?;
        let best = v.loss < best_sgn.0;
        let line = EpochLog {
            stage: "sgn",
            epoch,
            train_loss: total / train.n as f64,
            val_loss: v.loss,
            val_metric: v.goal_err,
            val_extra: v.accuracy,
            best,
            seconds: t0.elapsed().as_secs_f64(),
        };
        progress.epoch(&line);
        log(&line)?;
        if best {
            best_sgn = (v.loss, sgn.valid(), v.goals);
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= tc.patience {
                break;
            }
        }
    }
    let (_, sgn_valid, val_goals) = best_sgn;
    let val_true: Vec<f32> = val.ego_goal.clone();

    // Stage 2: EDN on the true goals, chosen on the validation ADE with the SGN's goals.
    let mut edn_net = model.edn;
    let mut optim = adam();
    let mut best_edn = (f64::INFINITY, edn_net.valid());
    let edn = EdnEpochs {
        train,
        val,
        val_goals: &val_goals,
        val_true: &val_true,
        batch: tc.batch,
        near_weight: config.edn.near_weight,
        inner: &inner,
        device: &device,
    };
    progress.stage("edn", tc.edn_epochs, batches);
    since_best = 0;
    for epoch in 0..tc.edn_epochs {
        let (next, e, line) = edn.epoch(
            "edn",
            epoch,
            edn_net,
            &mut optim,
            &train.ego_goal,
            tc.edn_lr,
            best_edn.0,
            &mut shuffle,
            progress,
        );
        edn_net = next;
        log(&line)?;
        if line.best {
            best_edn = (line.val_metric, e);
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= tc.patience {
                break;
            }
        }
    }

    // The SGN's goals on the training rows (what the EDN will be served), once.
    let mut train_goals = None;
    // Stage 3: EDN on the SGN's goals, from the best so far.
    if tc.edn_epochs_predicted_goal > 0 {
        let train_goals: &[f32] =
            train_goals.insert(sgn_validate(&sgn_valid, train, config, &inner)?.goals);
        progress.stage("edn_sgn_goal", tc.edn_epochs_predicted_goal, batches);
        let mut edn_net = best_edn.1.clone().to_device(&device).train();
        let mut optim = adam();
        let lr = tc.edn_lr * 0.3;
        for epoch in 0..tc.edn_epochs_predicted_goal {
            let (next, e, line) = edn.epoch(
                "edn_sgn_goal",
                epoch,
                edn_net,
                &mut optim,
                train_goals,
                lr,
                best_edn.0,
                &mut shuffle,
                progress,
            );
            edn_net = next;
            log(&line)?;
            if line.best {
                best_edn = (line.val_metric, e);
            }
        }
    }

    let mut edn_best = best_edn.1;
    if skip_after {
        let t0 = Instant::now();
        let train_goals = match train_goals {
            Some(g) => g,
            None => sgn_validate(&sgn_valid, train, config, &inner)?.goals,
        };
        let predicted = edn_predict(&edn_best, train, &train_goals, &inner);
        let (w, b, gain) = fit_skip_after(train, &predicted, config.edn.skip_gain)?;
        edn_best = edn_best.with_skip(w, b, gain, &inner);
        let ade = edn_validate(&edn_best, val, &val_goals, &inner);
        let line = EpochLog {
            stage: "skip_after",
            epoch: 0,
            train_loss: f64::NAN,
            val_loss: ade,
            val_metric: ade,
            val_extra: edn_validate(&edn_best, val, &val_true, &inner),
            best: ade < best_edn.0,
            seconds: t0.elapsed().as_secs_f64(),
        };
        progress.epoch(&line);
        log(&line)?;
    }

    let linear = if config.edn.linear {
        Some(fit_linear(train)?)
    } else {
        None
    };
    Ok(Hatn {
        config: config.clone(),
        sgn: sgn_valid,
        edn: edn_best,
        linear,
        device: inner,
    })
}

/// The EDN's increments (`2 T_F` per row, row-major) on every row of `d` toward `goal`.
fn edn_predict(edn: &Edn, d: &Dataset, goal: &[f32], device: &Device) -> Vec<f32> {
    let all: Vec<usize> = (0..d.n).collect();
    let mut out = Vec::with_capacity(d.n * 2 * T_F);
    for chunk in all.chunks(512) {
        let g: Vec<f32> = chunk.iter().map(|&i| goal[i]).collect();
        let pred = edn.forward(edn_history(d, chunk, device), vector(g, device));
        out.extend(pred.into_data().iter::<f32>());
    }
    out
}
