//! CQL's hyper-parameters.

use serde::{Deserialize, Serialize};

use crate::algos::checks::{Checks, Interval};
use crate::backend::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::ObsNorm;
use crate::nets::input::state_norm;

/// CQL(H) hyper-parameters, defaults as CORL runs CQL on the D4RL locomotion datasets
/// (`tinkoff-ai/CORL`, `algorithms/offline/cql.py` and `configs/offline/cql/hopper/*.yaml`,
/// after the CQL authors' `young-geng/CQL`).
///
/// **Rewards.** CORL normalises locomotion rewards (`normalize_reward: true`): `r · 1000 /
/// (max - min episode return)` (the trainer's locomotion scaling, for the dataset's own
/// rewards), then `r · reward_scale + reward_bias` with its `TrainConfig`'s values 5 and -1
/// (the file defines both fields twice; the later definitions hold). This learner applies the
/// second step to every batch, whatever labelled it; set `reward_scale = 1`, `reward_bias = 0`
/// to train on rewards as they are. CORL's AntMaze runs set `reward_scale = 10`,
/// `reward_bias = -5`, `lagrange`, `max_target_backup`, `target_action_gap = 0.8`,
/// `clip_diff_min = -200`, `cql_alpha = 5`, `critic_layers = 5`, `actor_lr = 1e-4` and no
/// state normalisation.
///
/// **Networks.** A `tanh`-Gaussian actor and twin critics, ReLU MLPs of `hidden_size` units.
/// The actor's log standard deviation is `clamp(m · raw + c, -20, 2)` with `m` and `c` trained
/// scalars (CORL's `log_std_multiplier` and `log_std_offset`). CORL initialises the critics
/// orthogonally (gain √2 hidden, 1e-2 output, zero biases) and the actor with PyTorch's default
/// hidden layers and a Xavier-uniform output layer of gain 1e-2 (its `orthogonal_init` flag
/// does not reach the actor); so does this learner. CORL's `bc_steps` (0 in its configs) is not
/// offered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CqlConfig {
    /// Width of every hidden layer of the actor and of each critic.
    pub hidden_size: usize,
    /// Hidden layers of the actor.
    pub actor_layers: usize,
    /// Hidden layers of each critic (CORL's `q_n_hidden_layers`).
    pub critic_layers: usize,
    /// Discount factor γ.
    pub discount: f64,
    /// Polyak rate τ of the target critics (CORL's `soft_target_update_rate`).
    pub tau: f64,
    /// The target critics take their Polyak step every this many updates.
    pub target_update_period: u64,
    /// Adam learning rate of the actor and of the entropy temperature (CORL's `policy_lr`).
    pub actor_lr: f64,
    /// Adam learning rate of the critics and of the Lagrange multiplier (CORL's `qf_lr`).
    pub critic_lr: f64,
    /// The entropy temperature is `alpha_multiplier · exp(log α)`.
    pub alpha_multiplier: f64,
    /// Tune the entropy temperature towards `target_entropy` (else it is `alpha_multiplier`).
    pub auto_entropy: bool,
    /// The target entropy of the temperature's tuning (`None`: minus the action width).
    pub target_entropy: Option<f64>,
    /// Subtract `α log π(a'|s')` from the TD target.
    pub backup_entropy: bool,
    /// Actions sampled per state for the conservative penalty (of each of three kinds).
    pub n_actions: usize,
    /// Importance-weight the log-sum-exp: subtract each sample's log density (CQL(H)'s
    /// estimator); else the data action's Q and the samples' unweighted.
    pub importance_sample: bool,
    /// Tune the penalty's weight `α'` by dual gradient descent towards `target_action_gap`.
    pub lagrange: bool,
    /// The Lagrange variant's target gap between the log-sum-exp and the data's Q.
    pub target_action_gap: f64,
    /// Temperature of the log-sum-exp.
    pub temperature: f64,
    /// Weight of the conservative penalty (CORL's `cql_alpha`; times `α'` with `lagrange`).
    pub cql_alpha: f64,
    /// The TD target's next action: the best of `n_actions` samples (else one sample).
    pub max_target_backup: bool,
    /// Lower clip of the penalty's per-row difference (`None`: none).
    pub clip_diff_min: Option<f64>,
    /// Upper clip of the penalty's per-row difference (`None`: none).
    pub clip_diff_max: Option<f64>,
    /// Initial value of the actor's trained log-std multiplier.
    pub log_std_multiplier: f64,
    /// Initial value of the actor's trained log-std offset.
    pub log_std_offset: f64,
    /// Rewards become `r · reward_scale + reward_bias` in every update.
    pub reward_scale: f64,
    /// See `reward_scale`.
    pub reward_bias: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Normalise states with the dataset's mean and standard deviation (done by the trainer).
    pub normalize_states: bool,
    /// Added to the standard deviation of the state normalisation.
    pub state_std_eps: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
}

impl Default for CqlConfig {
    fn default() -> Self {
        Self {
            hidden_size: 256,
            actor_layers: 3,
            critic_layers: 3,
            discount: 0.99,
            tau: 5e-3,
            target_update_period: 1,
            actor_lr: 3e-5,
            critic_lr: 3e-4,
            alpha_multiplier: 1.0,
            auto_entropy: true,
            target_entropy: None,
            backup_entropy: false,
            n_actions: 10,
            importance_sample: true,
            lagrange: false,
            target_action_gap: -1.0,
            temperature: 1.0,
            cql_alpha: 10.0,
            max_target_backup: false,
            clip_diff_min: None,
            clip_diff_max: None,
            log_std_multiplier: 1.0,
            log_std_offset: -1.0,
            reward_scale: 5.0,
            reward_bias: -1.0,
            batch_size: 256,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            normalize_states: true,
            state_std_eps: 1e-3,
            backend: GradientBackend::Fused,
        }
    }
}

impl CqlConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let c = Checks("cql");
        c.at_least_one(&[
            ("hidden_size", self.hidden_size as u64),
            ("actor_layers", self.actor_layers as u64),
            ("critic_layers", self.critic_layers as u64),
            ("batch_size", self.batch_size as u64),
            ("n_actions", self.n_actions as u64),
            ("target_update_period", self.target_update_period),
        ])?;
        c.within(Interval::UNIT, &[("discount", self.discount), ("tau", self.tau)])?;
        c.non_negative(&[
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_multiplier", self.alpha_multiplier),
            ("cql_alpha", self.cql_alpha),
            ("state_std_eps", self.state_std_eps),
        ])?;
        c.require(self.temperature > 0.0 && self.temperature.is_finite(), || {
            format!("temperature must be finite and > 0, got {}", self.temperature)
        })?;
        let finite = [
            ("target_action_gap", self.target_action_gap),
            ("log_std_multiplier", self.log_std_multiplier),
            ("log_std_offset", self.log_std_offset),
            ("reward_scale", self.reward_scale),
            ("reward_bias", self.reward_bias),
        ];
        for (name, v) in finite.into_iter().chain(self.target_entropy.map(|v| ("target_entropy", v))) {
            c.require(v.is_finite(), || format!("{name} must be finite, got {v}"))?;
        }
        if let (Some(lo), Some(hi)) = (self.clip_diff_min, self.clip_diff_max) {
            c.require(lo <= hi, || format!("clip_diff_min ({lo}) must not exceed clip_diff_max ({hi})"))?;
        }
        c.adam(self.adam_beta1, self.adam_beta2, self.adam_eps)?;
        self.backend.device()?;
        Ok(())
    }

    /// The state normalisation of CORL's code for `dataset` (`(s - mean) / (std + eps)`,
    /// population std), or none when `normalize_states` is off.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }

    /// The entropy target for `action_dim`-wide actions.
    pub fn target_entropy(&self, action_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(action_dim as f64))
    }
}
