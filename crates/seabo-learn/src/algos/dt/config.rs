//! The Decision Transformer's hyper-parameters.

use serde::{Deserialize, Serialize};

use crate::algos::checks::{Checks, Interval};
use crate::backend::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::ObsNorm;
use crate::nets::input::state_norm;

/// The activation inside each block's MLP (HF's `ACT2FN` names).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// `max(x, 0)`: the authors' `--activation_function` default.
    #[default]
    Relu,
    /// GPT2's own: `x/2 (1 + tanh(√(2/π) (x + 0.044715 x³)))` (HF's `gelu_new`).
    GeluNew,
}

/// How the return-to-go that conditions an evaluation episode falls after each step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReturnsToGo {
    /// By the reward the environment gives (over `scale`): the authors' `evaluate_episode_rtg`,
    /// for a run on the dataset's own rewards.
    #[default]
    EnvReward,
    /// By `target_return / target_length` per step whatever the environment gives: for a run on
    /// a labeller's rewards (SEABO's), which the evaluation environment does not report.
    Schedule,
}

/// Decision Transformer hyper-parameters, defaults as its authors run it on the D4RL
/// locomotion tasks (`kzl/decision-transformer`, `gym/experiment.py`; the Hopper ones where
/// they depend on the task).
///
/// **Model.** A GPT over `context_len` steps of (return-to-go, state, action) tokens:
/// `n_layer` pre-LayerNorm blocks of `embed_dim` units, `n_head` heads, MLPs 4 × wide; no
/// position embeddings (a learned timestep embedding of `max_ep_len` rows instead); the action
/// of a step is `tanh` of a linear head at its state token.
///
/// **Training.** Windows of `context_len` steps from trajectories drawn in proportion to their
/// lengths, left-padded (the authors' padding values, -10 for actions, are not kept: no real
/// token sees the padding); the masked mean squared error of the actions; AdamW with decoupled
/// weight decay on every tensor, its rate warmed up linearly over `warmup_steps`, gradients
/// clipped to norm `grad_clip`.
///
/// **Evaluation** conditions on `target_return` (none: the highest return of an episode of the
/// training rewards, the one return the data shows reachable), over `scale`, and lowers it
/// after each step as `returns_to_go` says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DtConfig {
    /// Steps per window (the authors' `K`).
    pub context_len: usize,
    /// Windows per minibatch.
    pub batch_size: usize,
    /// Width of the tokens and of the blocks.
    pub embed_dim: usize,
    /// Transformer blocks.
    pub n_layer: usize,
    /// Attention heads (each `embed_dim / n_head` wide).
    pub n_head: usize,
    /// The activation of the blocks' MLPs.
    pub activation: Activation,
    /// Dropout rate of the attention weights and of both residual branches of each block.
    pub dropout: f64,
    /// Dropout rate of the embeddings: GPT2Config's `embd_pdrop` default, which the authors'
    /// `--dropout` does not set.
    pub embd_dropout: f64,
    /// AdamW's learning rate after the warmup.
    pub lr: f64,
    /// AdamW's decoupled weight decay (every tensor, biases and LayerNorms included).
    pub weight_decay: f64,
    /// Updates of the linear warmup: update `t` (from 1) runs at `lr · min(t / warmup_steps, 1)`.
    pub warmup_steps: u64,
    /// The gradients' global norm is clipped to this.
    pub grad_clip: f64,
    /// Rows of the timestep embedding; later timesteps take the last.
    pub max_ep_len: usize,
    /// Returns-to-go are divided by this.
    pub scale: f64,
    /// The return an evaluation episode is conditioned on (none: the best episode return of the
    /// training rewards).
    pub target_return: Option<f64>,
    /// How the conditioning return falls during an evaluation episode.
    pub returns_to_go: ReturnsToGo,
    /// Windows come from the highest-return episodes holding this share of the steps (at least
    /// the best episode).
    pub pct_traj: f64,
    /// The blocks' and `ln_f`'s LayerNorm ε (`embed_ln` keeps PyTorch's 1e-5).
    pub layer_norm_eps: f64,
    /// Standard deviation of the transformer's initial weights.
    pub init_std: f64,
    /// AdamW β1.
    pub adam_beta1: f64,
    /// AdamW β2.
    pub adam_beta2: f64,
    /// AdamW ε.
    pub adam_eps: f64,
    /// Normalise states with the data's mean and standard deviation (done by the trainer).
    pub normalize_states: bool,
    /// Added to the standard deviation of the state normalisation.
    pub state_std_eps: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
}

impl Default for DtConfig {
    fn default() -> Self {
        Self {
            context_len: 20,
            batch_size: 64,
            embed_dim: 128,
            n_layer: 3,
            n_head: 1,
            activation: Activation::Relu,
            dropout: 0.1,
            embd_dropout: 0.1,
            lr: 1e-4,
            weight_decay: 1e-4,
            warmup_steps: 10_000,
            grad_clip: 0.25,
            max_ep_len: 1000,
            scale: 1000.0,
            target_return: None,
            returns_to_go: ReturnsToGo::EnvReward,
            pct_traj: 1.0,
            layer_norm_eps: 1e-5,
            init_std: 0.02,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            normalize_states: true,
            state_std_eps: 1e-6,
            backend: GradientBackend::Fused,
        }
    }
}

impl DtConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let c = Checks("dt");
        c.at_least_one(&[
            ("context_len", self.context_len as u64),
            ("batch_size", self.batch_size as u64),
            ("embed_dim", self.embed_dim as u64),
            ("n_layer", self.n_layer as u64),
            ("n_head", self.n_head as u64),
            ("warmup_steps", self.warmup_steps),
            ("max_ep_len", self.max_ep_len as u64),
        ])?;
        c.require(self.embed_dim % self.n_head == 0, || {
            format!("embed_dim ({}) must be a multiple of n_head ({})", self.embed_dim, self.n_head)
        })?;
        c.within(Interval::UNIT_BELOW_1, &[("dropout", self.dropout), ("embd_dropout", self.embd_dropout)])?;
        c.within(Interval::UNIT_ABOVE_0, &[("pct_traj", self.pct_traj)])?;
        c.non_negative(&[
            ("lr", self.lr),
            ("weight_decay", self.weight_decay),
            ("grad_clip", self.grad_clip),
            ("state_std_eps", self.state_std_eps),
            ("init_std", self.init_std),
        ])?;
        c.require(self.scale.is_finite() && self.scale > 0.0, || format!("scale must be > 0, got {}", self.scale))?;
        c.require(self.layer_norm_eps.is_finite() && self.layer_norm_eps > 0.0, || {
            format!("layer_norm_eps must be > 0, got {}", self.layer_norm_eps)
        })?;
        if let Some(t) = self.target_return {
            c.require(t.is_finite(), || format!("target_return must be finite, got {t}"))?;
        }
        c.adam(self.adam_beta1, self.adam_beta2, self.adam_eps)?;
        self.backend.device()?;
        Ok(())
    }

    /// The authors' state normalisation for `dataset` (`(s - mean) / (std + eps)`), or none
    /// when `normalize_states` is off.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }
}
