//! The model's hyper-parameters: sizes, loss weights, learning rates, saved as `config.json`
//! beside the weights so a model directory is self-describing.

use std::path::Path;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

/// Bumped when the meaning of the inputs or the layout of the weights changes, so an old model
/// directory is refused instead of silently mispredicting.
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SgnConfig {
    /// Hidden size of the two GRU encoders (absolute and relative node features).
    pub rnn_hidden: usize,
    /// Size of the node embeddings (f1_enc, f2_enc) and of the attention model.
    pub embed: usize,
    /// Heads of the relationship-reasoning attention.
    pub heads: usize,
    /// Size of the latent node state z.
    pub latent: usize,
    /// Components of the goal GMM of each node.
    pub gmm_components: usize,
    /// Weight β of the insertion cross-entropy in `L = L_goal + β L_insertion`.
    pub beta: f64,
    /// Whether the node encoders read the T_H past steps (the paper's temporal encoding) or
    /// only the current one (its "without temporal encoding" ablation).
    #[serde(default = "yes")]
    pub temporal: bool,
    /// Whether each node's goal mixture is centred on its rear-boundary vehicle's constant-speed
    /// 3 s distance (the means are offsets from it) instead of on zero: the network learns how
    /// far a vehicle departs from its speed, not the distance itself. Off by default (why:
    /// `CHANGELOG.md`, 2026-12-22). A config without the key (models trained before it) means
    /// false.
    #[serde(default)]
    pub goal_from_speed: bool,
}

fn yes() -> bool {
    true
}

/// What the EDN decoder is told of the intention (the paper's Table 4 ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum IntentionSignal {
    /// Neither the goal nor the decoding step.
    None,
    /// The SGN's goal only.
    Goal,
    /// The goal and the decoding step (the full model).
    #[default]
    GoalTime,
}

impl IntentionSignal {
    pub fn goal(self) -> bool {
        self != Self::None
    }

    pub fn time(self) -> bool {
        self == Self::GoalTime
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdnConfig {
    /// Hidden size of the encoder and decoder GRUs (the context vector).
    pub rnn_hidden: usize,
    /// Width of the decoder's dense layers.
    pub dense: usize,
    /// Intention inputs of the decoder (inputs switched off are fed as zeros).
    #[serde(default)]
    pub intention: IntentionSignal,
    /// Extra training weight of the near horizon: step k (1-based) of the loss weighs
    /// `1 + near_weight / k` (normalised to a mean of 1). The decoder is autoregressive, so
    /// with equal weights its first outputs are tuned for the far steps they feed; this
    /// buys back the first tenths of a second. 0: plain mean displacement (and what a config
    /// without the key means).
    #[serde(default)]
    pub near_weight: f64,
    /// A linear path from the whole history straight to the 30 increments, added to what the
    /// decoder predicts and fed back with it (`edn.skip`), fitted by least squares on the
    /// training rows. The recurrent path alone estimates the current speed only to a few
    /// millimetres per step; a linear map of the past does better. On by default (fitted
    /// after training, `skip_after`); false is what a config without the key means.
    #[serde(default)]
    pub skip: bool,
    /// With `skip`: the skip path is fitted after the EDN has trained without it, on what the
    /// trained EDN leaves on the training rows (toward the SGN's goals, as served), instead of
    /// before the EDN trains (then held while it trains). Served the same way. A skip path
    /// fitted on smoothed tracks amplifies noise in the positions it is served (less so fitted
    /// after than before); fitted on tracks as noisy as those served, it still helps
    /// (`docs/results.md`, "The skip path and position noise"). Ignored without `skip`; false
    /// is what a config without the key means.
    #[serde(default)]
    pub skip_after: bool,
    /// With `skip_after`: the same least-squares fit also weighs, per step and coordinate, how
    /// much of the decoder's own change of the increment is kept (`edn.gain`: each increment is
    /// the current one plus gain × the decoder's change plus the skip path). The decoder's
    /// first changes are mostly noise the linear path estimates better, so the fitted gains
    /// start below 1 and reach about 1 at long horizons. False: the decoder's change is kept
    /// whole, and what a config without the key means.
    #[serde(default)]
    pub skip_gain: bool,
    /// A linear fallback (`edn.linear`): the linear map of the whole history to the future
    /// increments, fitted alone by least squares on the training rows after training, which
    /// every served increment moves toward by `linear_blend`. What the decoder learned of one
    /// scene's traffic holds less on another; the linear map of a car's own past holds as well
    /// there, so a blend chosen on scenes never trained on (`docs/transfer.md`) serves both.
    /// False is what a config without the key means.
    #[serde(default)]
    pub linear: bool,
    /// With `linear`: the fallback's weight in every served increment, in [0, 1] (0: the
    /// EDN's increments exactly).
    #[serde(default)]
    pub linear_blend: f64,
    /// With `linear`: the served weight is learned online from the scene, starting from
    /// `linear_blend` (`learned::fallback`: each second's predictions, once their 3 s are
    /// observed, say which blend would have served them best). False: `linear_blend` always,
    /// and what a config without the key means.
    #[serde(default)]
    pub linear_online: bool,
    /// With `linear_online`: the weight of `linear_blend` against the evidence, in its units
    /// (metres: squared distances between the EDN's and the fallback's predictions, each
    /// divided by the distance the served one missed by).
    #[serde(default = "default_linear_prior_m")]
    pub linear_prior_m: f64,
    /// With `linear_online`: evidence this many seconds old counts half.
    #[serde(default = "default_linear_half_life_s")]
    pub linear_half_life_s: f64,
}

fn default_linear_prior_m() -> f64 {
    250.0
}

fn default_linear_half_life_s() -> f64 {
    600.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub seed: u64,
    pub batch: usize,
    pub sgn_lr: f64,
    pub edn_lr: f64,
    /// Most epochs of each network.
    pub sgn_epochs: usize,
    /// EDN epochs on ground-truth goals (teacher forcing of the intention)...
    pub edn_epochs: usize,
    /// ...then this many on the SGN's predicted goals, so the EDN learns how far to trust them.
    pub edn_epochs_predicted_goal: usize,
    /// Early stopping: stop a stage after this many epochs without a better validation score.
    pub patience: usize,
    /// Window stride (frames) of the training samples.
    pub stride: usize,
    /// Gradient-norm clip.
    pub clip_norm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HatnConfig {
    pub format_version: u32,
    pub sgn: SgnConfig,
    pub edn: EdnConfig,
    pub train: TrainConfig,
}

impl Default for HatnConfig {
    fn default() -> Self {
        Self {
            format_version: FORMAT_VERSION,
            // Sized so that training on 12 MA recordings fits 45 minutes on one core (the SGN
            // runs one GRU sequence per node: its cost is in these sizes).
            sgn: SgnConfig {
                rnn_hidden: 32,
                embed: 32,
                heads: 4,
                latent: 32,
                gmm_components: 3,
                beta: 1.0,
                temporal: true,
                goal_from_speed: false,
            },
            edn: EdnConfig {
                rnn_hidden: 64,
                dense: 64,
                intention: IntentionSignal::GoalTime,
                near_weight: 30.0,
                skip: true,
                skip_after: true,
                skip_gain: true,
                linear: true,
                linear_blend: 0.375,
                linear_online: true,
                linear_prior_m: default_linear_prior_m(),
                linear_half_life_s: default_linear_half_life_s(),
            },
            train: TrainConfig {
                seed: 1,
                batch: 64,
                sgn_lr: 1e-3,
                edn_lr: 1e-3,
                sgn_epochs: 20,
                edn_epochs: 12,
                edn_epochs_predicted_goal: 4,
                patience: 3,
                stride: 5,
                clip_norm: 5.0,
            },
        }
    }
}

impl HatnConfig {
    /// A small model for tests and quick runs.
    pub fn tiny() -> Self {
        let mut c = Self::default();
        c.sgn.rnn_hidden = 16;
        c.sgn.embed = 16;
        c.sgn.heads = 2;
        c.sgn.latent = 16;
        c.sgn.gmm_components = 2;
        c.edn.rnn_hidden = 16;
        c.edn.dense = 16;
        c.train.batch = 16;
        c
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.format_version == FORMAT_VERSION,
            "model format {} but this hatn reads format {FORMAT_VERSION}",
            self.format_version
        );
        let s = &self.sgn;
        anyhow::ensure!(
            s.rnn_hidden > 0 && s.embed > 0 && s.latent > 0 && s.gmm_components > 0,
            "sgn sizes must be positive"
        );
        anyhow::ensure!(
            s.heads > 0 && s.embed.is_multiple_of(s.heads),
            "sgn.embed ({}) must be a multiple of sgn.heads ({})",
            s.embed,
            s.heads
        );
        anyhow::ensure!(
            self.edn.rnn_hidden > 0 && self.edn.dense > 0,
            "edn sizes must be positive"
        );
        anyhow::ensure!(
            self.edn.near_weight.is_finite() && self.edn.near_weight >= 0.0,
            "edn.near_weight must be finite and not negative"
        );
        anyhow::ensure!(
            !self.edn.skip_gain || (self.edn.skip && self.edn.skip_after),
            "edn.skip_gain needs edn.skip and edn.skip_after (the gains are fitted with the skip path after training)"
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.edn.linear_blend),
            "edn.linear_blend must be within [0, 1]"
        );
        anyhow::ensure!(
            self.edn.linear_prior_m.is_finite() && self.edn.linear_prior_m > 0.0,
            "edn.linear_prior_m must be positive"
        );
        anyhow::ensure!(
            self.edn.linear_half_life_s > 0.0,
            "edn.linear_half_life_s must be positive"
        );
        anyhow::ensure!(self.train.batch > 0, "train.batch must be positive");
        Ok(())
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(self).context("encoding the config")?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
    }

    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let c: Self = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a HATN model config", path.display()))?;
        c.validate()
            .with_context(|| format!("invalid config {}", path.display()))?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_from_before_the_goal_prior_loads_without_it() {
        let mut with_prior = HatnConfig::default();
        with_prior.sgn.goal_from_speed = true;
        let mut value = serde_json::to_value(with_prior).unwrap();
        assert_eq!(value["sgn"]["goal_from_speed"], true);
        value["sgn"]
            .as_object_mut()
            .unwrap()
            .remove("goal_from_speed");
        let old: HatnConfig = serde_json::from_value(value).unwrap();
        assert!(!old.sgn.goal_from_speed);
        old.validate().unwrap();
    }
}
