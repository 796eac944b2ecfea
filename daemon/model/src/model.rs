//! A trained HATN: config + SGN + EDN, saved as a directory (`config.json`, `sgn.bpk`,
//! `edn.bpk`, burnpack, and `weights.safetensors`, the copy hatnd serves), and its batched
//! forward pass.

use std::path::Path;

use anyhow::Context as _;
use burn::prelude::*;
use hatn_types::{T_F, T_H};

use crate::dataset::Dataset;
use crate::net::{Edn, Sgn, SgnBatch, SgnOutput};
use hatn_core::learned::config::HatnConfig;
use hatn_core::learned::features::{EDN_IN, SGN_IN};
use hatn_core::scene::MAX_NODES;

pub use hatn_core::learned::model::{CONFIG_FILE, LEGACY_WEIGHTS_FILE, WEIGHTS_FILE};
use hatn_core::learned::weights::WeightFile;
pub const SGN_FILE: &str = "sgn.bpk";
pub const EDN_FILE: &str = "edn.bpk";

/// The CPU backend to run on (see the crate docs for the measurement that chose the default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
pub enum CpuBackend {
    #[default]
    Flex,
    #[cfg(feature = "ndarray")]
    Ndarray,
}

impl CpuBackend {
    pub fn device(self) -> Device {
        match self {
            CpuBackend::Flex => Device::flex(),
            // Deprecated upstream in favour of flex; kept to measure the two against each other.
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            CpuBackend::Ndarray => Device::ndarray(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            CpuBackend::Flex => "flex",
            #[cfg(feature = "ndarray")]
            CpuBackend::Ndarray => "ndarray",
        }
    }
}

pub struct Hatn {
    pub config: HatnConfig,
    pub sgn: Sgn,
    pub edn: Edn,
    /// The linear fallback (`EdnConfig::linear`): weight `[T_H * EDN_IN, 2 T_F]` and bias,
    /// fitted after training ([`crate::train::fit_linear`]); served, not run by burn.
    pub linear: Option<(Vec<f32>, Vec<f32>)>,
    pub device: Device,
}

/// Per sample: the SGN's insertion probabilities and node-0 goal, and the EDN's increments.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// `[MAX_NODES]`, zero for non-candidates, summing to one.
    pub insertion: Vec<f32>,
    /// The ego's predicted 3 s travelled distance (m): node 0's mixture mean.
    pub goal_m: f32,
    /// `[T_F, 2]` increments of s and d (m).
    pub increments: Vec<f32>,
}

impl Prediction {
    /// The most probable insertion node.
    pub fn insertion_argmax(&self) -> usize {
        self.insertion
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i)
    }
}

/// Nodes the batch `idx` needs: its largest graph (nodes are stored first, padding after), so
/// small graphs do not pay for `MAX_NODES` GRU sequences each.
pub fn nodes_in(d: &Dataset, idx: &[usize]) -> usize {
    idx.iter()
        .map(|&i| {
            d.node[i * MAX_NODES..(i + 1) * MAX_NODES]
                .iter()
                .take_while(|&&v| v > 0.0)
                .count()
        })
        .max()
        .unwrap_or(1)
        .max(1)
}

/// The first `n` of each `row`-wide block of `src` per row `idx`, where a block is `per_node`
/// values per node.
pub fn node_rows(src: &[f32], per_node: usize, idx: &[usize], n: usize) -> Vec<f32> {
    let row = MAX_NODES * per_node;
    let mut v = Vec::with_capacity(idx.len() * n * per_node);
    for &i in idx {
        v.extend_from_slice(&src[i * row..i * row + n * per_node]);
    }
    v
}

/// Rows `idx` of a dataset as SGN tensors, cut to `n` nodes.
pub fn sgn_batch(d: &Dataset, idx: &[usize], n: usize, device: &Device) -> SgnBatch {
    let b = idx.len();
    let per = T_H * SGN_IN;
    let shape4 = [b, n, T_H, SGN_IN];
    SgnBatch {
        abs: Tensor::from_data(
            TensorData::new(node_rows(&d.abs, per, idx, n), shape4),
            device,
        ),
        rel: Tensor::from_data(
            TensorData::new(node_rows(&d.rel, per, idx, n), shape4),
            device,
        ),
        node: Tensor::from_data(
            TensorData::new(node_rows(&d.node, 1, idx, n), [b, n]),
            device,
        ),
        candidate: Tensor::from_data(
            TensorData::new(node_rows(&d.candidate, 1, idx, n), [b, n]),
            device,
        ),
    }
}

pub fn rows(src: &[f32], row: usize, idx: &[usize]) -> Vec<f32> {
    let mut v = Vec::with_capacity(idx.len() * row);
    for &i in idx {
        v.extend_from_slice(&src[i * row..(i + 1) * row]);
    }
    v
}

pub fn edn_history(d: &Dataset, idx: &[usize], device: &Device) -> Tensor<3> {
    Tensor::from_data(
        TensorData::new(
            rows(&d.edn, Dataset::EDN_ROW, idx),
            [idx.len(), T_H, EDN_IN],
        ),
        device,
    )
}

pub fn to_vec(t: Tensor<2>) -> anyhow::Result<Vec<f32>> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading a tensor: {e:?}"))
}

fn to_vec3(t: Tensor<3>) -> anyhow::Result<Vec<f32>> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading a tensor: {e:?}"))
}

impl Hatn {
    /// Fresh weights from `config` (initialised from the device's seed).
    pub fn new(config: HatnConfig, device: Device) -> Self {
        let sgn = Sgn::new(&config.sgn, &device);
        let edn = Edn::new(&config.edn, &device);
        // A fresh fallback is the zero map: the current increment held (training fits it).
        let linear = config
            .edn
            .linear
            .then(|| (vec![0.0; T_H * EDN_IN * 2 * T_F], vec![0.0; 2 * T_F]));
        Self {
            config,
            sgn,
            edn,
            linear,
            device,
        }
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        self.config.save(&dir.join(CONFIG_FILE))?;
        self.sgn
            .clone()
            .save_file(dir.join(SGN_FILE))
            .map_err(|e| anyhow::anyhow!("writing {}: {e:?}", dir.join(SGN_FILE).display()))?;
        self.edn
            .clone()
            .save_file(dir.join(EDN_FILE))
            .map_err(|e| anyhow::anyhow!("writing {}: {e:?}", dir.join(EDN_FILE).display()))?;
        self.weight_file()?.save(&dir.join(WEIGHTS_FILE))?;
        remove_legacy_weights(dir)
    }

    /// The weights as hatnd serves them (`weights.safetensors`).
    pub fn weight_file(&self) -> anyhow::Result<WeightFile> {
        let mut w = WeightFile::default();
        self.sgn.export(&mut w)?;
        self.edn.export(&mut w)?;
        if self.config.edn.linear {
            let Some((weight, bias)) = &self.linear else {
                anyhow::bail!("edn.linear is set but no linear fallback was fitted");
            };
            insert_linear(&mut w, weight.clone(), bias.clone());
        }
        Ok(w)
    }

    /// Loads a model directory for inference on `device` (no autodiff).
    pub fn load(dir: &Path, device: Device) -> anyhow::Result<Self> {
        anyhow::ensure!(dir.is_dir(), "no model directory at {}", dir.display());
        let config = HatnConfig::load(&dir.join(CONFIG_FILE))?;
        let fresh = Self::new(config.clone(), device.clone());
        let sgn_path = dir.join(SGN_FILE);
        let sgn = fresh.sgn.try_load_file(&sgn_path).map_err(|e| {
            anyhow::anyhow!("{} does not match {CONFIG_FILE}: {e:?}", sgn_path.display())
        })?;
        let edn_path = dir.join(EDN_FILE);
        let edn = fresh.edn.try_load_file(&edn_path).map_err(|e| {
            anyhow::anyhow!("{} does not match {CONFIG_FILE}: {e:?}", edn_path.display())
        })?;
        // The linear fallback is not a burn module: it is read back from the served weights.
        let linear = if config.edn.linear {
            let (mut w, path) = WeightFile::load_dir(dir)?;
            Some(take_linear(&mut w).with_context(|| format!("reading {}", path.display()))?)
        } else {
            None
        };
        Ok(Self {
            config,
            sgn,
            edn,
            linear,
            device,
        })
    }

    /// Moves the EDN's increments `inc` of `history` toward the linear fallback's as served
    /// (`EdnConfig::linear_blend`; nothing without a fallback).
    fn blend_linear(&self, history: &[f32], inc: &mut [f32]) {
        let Some((weight, bias)) = &self.linear else {
            return;
        };
        let blend = self.config.edn.linear_blend as f32;
        if blend == 0.0 {
            return;
        }
        let q = 2 * T_F;
        let last = (T_H - 1) * EDN_IN;
        for (k, v) in inc.iter_mut().enumerate().take(q) {
            let lin: f32 = bias[k]
                + history
                    .iter()
                    .enumerate()
                    .map(|(i, h)| h * weight[i * q + k])
                    .sum::<f32>();
            *v += blend * (history[last + k % 2] + lin - *v);
        }
    }

    /// The SGN on rows `idx`, with the number of nodes of its outputs.
    pub fn sgn_forward(&self, d: &Dataset, idx: &[usize]) -> (SgnOutput, usize) {
        let n = nodes_in(d, idx);
        (self.sgn.forward(&sgn_batch(d, idx, n, &self.device)), n)
    }

    /// SGN then EDN (on the SGN's node-0 goal) for rows `idx`, in batches of `batch`.
    pub fn predict(
        &self,
        d: &Dataset,
        idx: &[usize],
        batch: usize,
    ) -> anyhow::Result<Vec<Prediction>> {
        let mut out = Vec::with_capacity(idx.len());
        for chunk in idx.chunks(batch.max(1)) {
            let (sgn, nodes) = self.sgn_forward(d, chunk);
            let goal = sgn.goal_mean();
            let goal0: Tensor<1> = goal.slice(s![.., 0..1]).squeeze_dim(1);
            let inc = self
                .edn
                .forward(edn_history(d, chunk, &self.device), goal0.clone());
            let p = to_vec(sgn.insertion_logp.exp())?;
            let g = goal0
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("reading a tensor: {e:?}"))?;
            let mut y = to_vec3(inc)?;
            for (r, &i) in chunk.iter().enumerate() {
                let history = &d.edn[i * Dataset::EDN_ROW..][..T_H * EDN_IN];
                self.blend_linear(history, &mut y[r * T_F * 2..(r + 1) * T_F * 2]);
            }
            for (r, _) in chunk.iter().enumerate() {
                let mut ins = vec![0.0f32; MAX_NODES];
                ins[..nodes].copy_from_slice(&p[r * nodes..(r + 1) * nodes]);
                for (n, v) in ins.iter_mut().enumerate() {
                    if d.candidate[chunk[r] * MAX_NODES + n] <= 0.0 {
                        *v = 0.0;
                    }
                }
                let sum: f32 = ins.iter().sum();
                if sum > 0.0 {
                    ins.iter_mut().for_each(|v| *v /= sum);
                }
                out.push(Prediction {
                    insertion: ins,
                    goal_m: g[r],
                    increments: y[r * T_F * 2..(r + 1) * T_F * 2].to_vec(),
                });
            }
        }
        Ok(out)
    }
}

/// Removes `dir`'s `weights.bin` from before, if any: once `weights.safetensors` is written it
/// no longer matches the directory, and a hatn from before would still serve it.
pub fn remove_legacy_weights(dir: &Path) -> anyhow::Result<()> {
    let old = dir.join(LEGACY_WEIGHTS_FILE);
    match std::fs::remove_file(&old) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(e).with_context(|| format!("removing {}", old.display()))
        }
        _ => Ok(()),
    }
}

const LINEAR_WEIGHT: &str = "edn.linear.weight";
const LINEAR_BIAS: &str = "edn.linear.bias";

/// Puts the linear fallback's tensors into `w`, replacing any there.
pub fn insert_linear(w: &mut WeightFile, weight: Vec<f32>, bias: Vec<f32>) {
    w.insert(LINEAR_WEIGHT, vec![T_H * EDN_IN, 2 * T_F], weight);
    w.insert(LINEAR_BIAS, vec![2 * T_F], bias);
}

/// Takes the linear fallback's weight and bias out of `w`, as [`insert_linear`] put them.
fn take_linear(w: &mut WeightFile) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    let weight = w.take(LINEAR_WEIGHT, &[T_H * EDN_IN, 2 * T_F])?;
    let bias = w.take(LINEAR_BIAS, &[2 * T_F])?;
    Ok((weight, bias))
}
