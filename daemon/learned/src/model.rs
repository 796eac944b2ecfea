//! A model directory as served: `config.json` and `weights.safetensors` (written by `hatn train`),
//! evaluated by the plain-f32 networks of [`super::net`], and `calibration.json` (written by
//! `hatn eval --calibrate`) when it has one.

use std::path::Path;

use anyhow::Context as _;

use super::adapt::Mekf;
use super::calibration::Calibration;
use super::config::HatnConfig;
use super::features::SgnInput;
use super::net::{Edn, Increments, Scratch, Sgn, SgnOutput, SgnSizes, Work};
use super::weights::WeightFile;

pub const CONFIG_FILE: &str = "config.json";
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// The weights of a directory from before `weights.safetensors` ([`WeightFile::load_dir`]).
pub const LEGACY_WEIGHTS_FILE: &str = "weights.bin";

/// The SGN and EDN of one model directory.
#[derive(Debug, Clone)]
pub struct LearnedModel {
    pub config: HatnConfig,
    pub sgn: Sgn,
    pub edn: Edn,
    /// The served per-step uncertainty, when the directory has been calibrated.
    pub calibration: Option<Calibration>,
}

impl LearnedModel {
    /// Loads `dir`; every failure names the file and what is wrong with it.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        Self::load_configured(dir, |_| ())
    }

    /// [`LearnedModel::load`] with the directory's config changed by `edit` first (what
    /// `hatn eval` overrides to choose a setting without a directory per value).
    pub fn load_configured(dir: &Path, edit: impl FnOnce(&mut HatnConfig)) -> anyhow::Result<Self> {
        anyhow::ensure!(dir.is_dir(), "no model directory at {}", dir.display());
        let mut config = HatnConfig::load(&dir.join(CONFIG_FILE))?;
        edit(&mut config);
        let (weights, path) = WeightFile::load_dir(dir)?;
        let mut model = Self::from_weights(config, weights)
            .with_context(|| format!("{} does not match {CONFIG_FILE}", path.display()))?;
        model.calibration = Calibration::load(dir)?;
        Ok(model)
    }

    /// Builds the networks from `weights`, which must hold exactly what `config` describes.
    pub fn from_weights(config: HatnConfig, mut weights: WeightFile) -> anyhow::Result<Self> {
        config.validate()?;
        let c = &config.sgn;
        let sizes = SgnSizes {
            rnn_hidden: c.rnn_hidden,
            embed: c.embed,
            heads: c.heads,
            latent: c.latent,
            components: c.gmm_components,
            temporal: c.temporal,
            goal_from_speed: c.goal_from_speed,
        };
        let sgn = Sgn::load(&mut weights, sizes)?;
        let e = &config.edn;
        let edn = Edn::load(
            &mut weights,
            e.rnn_hidden,
            e.dense,
            e.intention,
            e.skip,
            e.skip_gain,
            e.linear.then_some(e.linear_blend as f32),
        )?;
        if let Some(extra) = weights
            .order
            .iter()
            .find(|n| weights.tensors.contains_key(*n))
        {
            anyhow::bail!("unexpected tensor {extra}");
        }
        Ok(Self {
            config,
            sgn,
            edn,
            calibration: None,
        })
    }

    /// Floating-point operations of `work` by stage (a multiply-add counts two; activations and
    /// the geometry around the networks are not counted): SGN, EDN (encoding and decoding),
    /// online adaptation (the Jacobian's tangents and rows, and the filter update). `hatn
    /// bench`'s FLOP figures; [`StageFlops::total`] is the tick's.
    pub fn flops_by_stage(&self, work: &Work) -> StageFlops {
        let (node, pair) = self.sgn.flops_per_node_and_pair();
        let (tangent, jacobian_step) = self.edn.jacobian_flops();
        let n_theta = self.edn.output_parameters_len();
        let filter = work
            .mekf_outputs
            .checked_div(work.mekf_updates)
            .map_or(0, |m| {
                work.mekf_updates * Mekf::update_flops(n_theta, m as usize)
            });
        StageFlops {
            sgn: work.sgn_nodes * node
                + work.sgn_pairs * pair
                + work.sgn_graphs * self.sgn.flops_per_graph(),
            edn: work.edn_encodes * self.edn.encode_flops()
                + work.edn_decode_steps * self.edn.decode_step_flops(),
            mekf: work.tangent_steps * tangent + work.jacobian_steps * jacobian_step + filter,
        }
    }

    /// SGN, then EDN toward node 0's expected goal: what `hatn eval --model` scores.
    pub fn predict(
        &self,
        sgn_in: &SgnInput,
        edn_in: &[f32],
        s: &mut Scratch,
    ) -> (SgnOutput, Increments) {
        let mut intention = SgnOutput::default();
        self.sgn.forward(sgn_in, s, &mut intention);
        let mut inc = [0.0; hatn_types::T_F * 2];
        self.edn.encode(edn_in, s);
        self.edn
            .decode(edn_in, intention.goal_mean_m(), s, &mut inc);
        (intention, inc)
    }
}

/// Floating-point operations by stage (see [`LearnedModel::flops_by_stage`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageFlops {
    pub sgn: u64,
    pub edn: u64,
    pub mekf: u64,
}

impl StageFlops {
    pub fn total(&self) -> u64 {
        self.sgn + self.edn + self.mekf
    }
}
