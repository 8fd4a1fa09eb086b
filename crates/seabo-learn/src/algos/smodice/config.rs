//! SMODICE's hyper-parameters.

use serde::{Deserialize, Serialize};

use crate::algos::checks::{Checks, Interval};
use crate::backend::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::ObsNorm;
use crate::nets::input::state_norm;

/// The f-divergence of the value's loss (the authors' `f`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Divergence {
    /// KL: the loss `(1 - γ) mean V(s₀) + log mean exp(e)`, the weights `exp(e)`.
    #[default]
    Kl,
    /// χ²: the loss `(1 - γ) mean V(s₀) + mean (e²/2 + e)`, the weights `relu(e + 1)` (the
    /// authors' choice for Kitchen).
    Chi,
}

/// SMODICE hyper-parameters, defaults as its authors run it on the D4RL locomotion tasks from
/// observations (`JasonMa2016/SMODICE`, `configs/oil_observations_default.py` read by
/// `run_oil_observations.py`; `smodice_pytorch.py`, `discriminator_pytorch.py`,
/// `networks_pytorch.py`).
///
/// **Networks.** A value `V(s)` and a `tanh`-Gaussian actor, ReLU MLPs of two hidden layers of
/// `hidden_size` units, Xavier-uniform weights and zero biases (the authors' `weights_init_`);
/// the actor's mean is clipped to `±mean_clip`, its log standard deviation to
/// `[log_std_min, log_std_max]`. A state discriminator of two `tanh` hidden layers of
/// `disc_hidden_size` units (PyTorch's default initialisation), trained before the updates.
///
/// **States** are normalised by the mean and standard deviation of the data (the union of the
/// dataset and the expert's episodes) plus `state_std_eps`, for every network.
///
/// The authors' `actor_lr` (3e-5) is read by nothing in their code (every optimiser takes
/// `lr`) and is not a field. Their absorbing states (`absorbing_state`) are left out: the rows
/// they append after each terminal transition enter no other row's target (the terminal flag
/// masks their next value) and are a small part of the data (one per terminal transition:
/// 397 of the 200,066 rows of the shared Hopper medium data, 0.2%); the flag column they
/// append is zero elsewhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmodiceConfig {
    /// Width of the value's and the actor's hidden layers.
    pub hidden_size: usize,
    /// Minibatch size (of the data, and as many initial states).
    pub batch_size: usize,
    /// Adam learning rate of the value, the actor and the entropy coefficient.
    pub lr: f64,
    /// Discount factor γ.
    pub discount: f64,
    /// The f-divergence of the value's loss and the weights it gives.
    pub divergence: Divergence,
    /// L2 weight decay of the value's Adam (PyTorch's `weight_decay`, added to the gradient).
    pub v_l2_reg: f64,
    /// The actor's mean is clipped to `[-mean_clip, mean_clip]`.
    pub mean_clip: f64,
    /// Lower clip of the actor's log standard deviation.
    pub log_std_min: f64,
    /// Upper clip of the actor's log standard deviation.
    pub log_std_max: f64,
    /// Tune an entropy coefficient `α` (from 1) towards `target_entropy`, and add
    /// `α mean log π(ã|s)` at sampled actions `ã` to the actor's loss.
    pub entropy_constraint: bool,
    /// The entropy target (none: `-action_dim`).
    pub target_entropy: Option<f64>,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Width of the discriminator's hidden layers.
    pub disc_hidden_size: usize,
    /// Discriminator minibatch steps before the first update: the authors' 1000 passes
    /// (`disc_iterations`) over a 1000-step expert trajectory in minibatches of 256.
    pub disc_steps: u64,
    /// Expert rows and data rows per discriminator minibatch (each).
    pub disc_batch_size: usize,
    /// Adam learning rate of the discriminator.
    pub disc_lr: f64,
    /// Weight of the discriminator's gradient penalty `mean (‖∇ₓD(x̃)‖ - 1)²` at inputs mixed
    /// between the expert's and the data's.
    pub disc_grad_penalty: f64,
    /// Normalise states with the data's mean and standard deviation (done by the trainer).
    pub normalize_states: bool,
    /// Added to the standard deviation of the state normalisation.
    pub state_std_eps: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
}

impl Default for SmodiceConfig {
    fn default() -> Self {
        Self {
            hidden_size: 256,
            batch_size: 512,
            lr: 3e-4,
            discount: 0.99,
            divergence: Divergence::Kl,
            v_l2_reg: 1e-4,
            mean_clip: 7.24,
            log_std_min: -5.0,
            log_std_max: 2.0,
            entropy_constraint: true,
            target_entropy: None,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            disc_hidden_size: 256,
            disc_steps: 4000,
            disc_batch_size: 256,
            disc_lr: 3e-4,
            disc_grad_penalty: 10.0,
            normalize_states: true,
            state_std_eps: 1e-10,
            backend: GradientBackend::Fused,
        }
    }
}

impl SmodiceConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let c = Checks("smodice");
        c.at_least_one(&[
            ("hidden_size", self.hidden_size as u64),
            ("batch_size", self.batch_size as u64),
            ("disc_hidden_size", self.disc_hidden_size as u64),
            ("disc_batch_size", self.disc_batch_size as u64),
        ])?;
        c.within(Interval::UNIT_BELOW_1, &[("discount", self.discount)])?;
        c.non_negative(&[
            ("lr", self.lr),
            ("v_l2_reg", self.v_l2_reg),
            ("mean_clip", self.mean_clip),
            ("disc_lr", self.disc_lr),
            ("disc_grad_penalty", self.disc_grad_penalty),
            ("state_std_eps", self.state_std_eps),
        ])?;
        c.require(self.log_std_min.is_finite() && self.log_std_max.is_finite(), || {
            format!("log_std_min and log_std_max must be finite, got {} and {}", self.log_std_min, self.log_std_max)
        })?;
        c.require(self.log_std_min <= self.log_std_max, || {
            format!("log_std_min ({}) must not exceed log_std_max ({})", self.log_std_min, self.log_std_max)
        })?;
        if let Some(t) = self.target_entropy {
            c.require(t.is_finite(), || format!("target_entropy must be finite, got {t}"))?;
        }
        c.adam(self.adam_beta1, self.adam_beta2, self.adam_eps)?;
        self.backend.device()?;
        Ok(())
    }

    /// The entropy target for `action_dim`-wide actions.
    pub fn target_entropy_for(&self, action_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(action_dim as f64))
    }

    /// The authors' state normalisation for `dataset` (`(s - mean) / (std + eps)`, population
    /// std), or none when `normalize_states` is off.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }
}
