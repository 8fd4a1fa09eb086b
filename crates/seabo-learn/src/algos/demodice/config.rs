//! DemoDICE's hyper-parameters.

use serde::{Deserialize, Serialize};

use seabo_core::KeyMode;

use crate::algos::checks::{Checks, Interval};
use crate::backend::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::ObsNorm;
use crate::nets::input::state_norm;

/// DemoDICE hyper-parameters, defaults as its authors run it on the D4RL locomotion tasks
/// (`geon-hyeong/imitation-dice`, `config/default_config.py`, the configuration `lfd_mujoco.py`
/// reads: one expert trajectory beside imperfect data).
///
/// **Networks.** A cost (discriminator) `c(s, a)`, a value `ν(s)` and a `tanh`-Gaussian actor,
/// ReLU MLPs of two hidden layers of `hidden_size` units; the cost's and the value's output
/// layers have no bias (the authors' `use_last_layer_bias_*` off). Every weight starts from
/// Keras's `he_normal` (a normal truncated at two standard deviations, of standard deviation
/// `sqrt(2 / fan_in)`), every bias at 0. The actor's mean is clipped to `[-7, 7]`, its log
/// standard deviation to `[-5, 2]`.
///
/// **States** are normalised by the mean and standard deviation of the dataset (the authors'
/// imperfect data) plus `state_std_eps`. The authors' constant-zero absorbing column (their
/// `using_absorbing` off) is left out: it changes nothing but the width of the inputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemodiceConfig {
    /// The cost's input: `sa` (DemoDICE's `(s, a)`) or `ss` (LobsDICE's `(s, s')`: the
    /// expert's states alone, learning from observations).
    pub cost_key: KeyMode,
    /// Width of every hidden layer of the three networks.
    pub hidden_size: usize,
    /// Minibatch size (of the data, and as many expert transitions and initial states).
    pub batch_size: usize,
    /// Adam learning rate of the cost and the value.
    pub critic_lr: f64,
    /// Adam learning rate of the actor.
    pub actor_lr: f64,
    /// Discount factor γ.
    pub discount: f64,
    /// The weight α of the divergence from the data's distribution: the value's loss is
    /// `(1 + α) log Σ exp(A / (1 + α)) + (1 - γ) mean ν(s₀)`.
    pub alpha: f64,
    /// Weight of the cost's gradient penalty `mean (‖∇ log(1/D - 1)‖ - 1)²` on mixed inputs.
    pub cost_grad_penalty: f64,
    /// Weight of the value's gradient penalty `mean ‖∇ν‖²` on mixed states.
    pub nu_grad_penalty: f64,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε (Keras's default; the authors' Keras Adam adds it to the uncorrected `√v`).
    pub adam_eps: f64,
    /// Normalise states with the dataset's mean and standard deviation (done by the trainer).
    pub normalize_states: bool,
    /// Added to the standard deviation of the state normalisation.
    pub state_std_eps: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
}

impl Default for DemodiceConfig {
    fn default() -> Self {
        Self {
            cost_key: KeyMode::Sa,
            hidden_size: 256,
            batch_size: 512,
            critic_lr: 3e-4,
            actor_lr: 3e-4,
            discount: 0.99,
            alpha: 0.1,
            cost_grad_penalty: 0.1,
            nu_grad_penalty: 1e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-7,
            normalize_states: true,
            state_std_eps: 1e-3,
            backend: GradientBackend::Fused,
        }
    }
}

impl DemodiceConfig {
    /// Checks every field, naming the first one out of range (and `table`, the config table
    /// it was read from).
    pub fn validate_as(&self, table: &'static str) -> Result<()> {
        let c = Checks(table);
        c.require(self.cost_key != KeyMode::Sas, || "cost_key must be sa or ss, got sas".into())?;
        c.at_least_one(&[("hidden_size", self.hidden_size as u64), ("batch_size", self.batch_size as u64)])?;
        c.within(Interval::UNIT_BELOW_1, &[("discount", self.discount)])?;
        c.non_negative(&[
            ("critic_lr", self.critic_lr),
            ("actor_lr", self.actor_lr),
            ("alpha", self.alpha),
            ("cost_grad_penalty", self.cost_grad_penalty),
            ("nu_grad_penalty", self.nu_grad_penalty),
            ("state_std_eps", self.state_std_eps),
        ])?;
        c.adam(self.adam_beta1, self.adam_beta2, self.adam_eps)?;
        self.backend.device()?;
        Ok(())
    }

    /// The authors' state normalisation for `dataset` (`(s - mean) / (std + eps)`, population
    /// std), or none when `normalize_states` is off.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }
}
