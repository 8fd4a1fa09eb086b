//! TD7's hyper-parameters.

use serde::{Deserialize, Serialize};

use crate::algos::checks::{Checks, Interval};
use crate::backend::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::ObsNorm;
use crate::nets::input::state_norm;

/// TD7 hyper-parameters, defaults as its authors' offline runs (`sfujim/TD7`, `TD7.py`
/// `Hyperparameters`, `main.py --offline`: checkpoints off, LAP on).
///
/// The authors' encoder, critic and actor widths (`enc_hdim`, `critic_hdim`, `actor_hdim`, 256
/// each) are one `hidden_size` here. Their offline buffer keeps the states as the dataset holds
/// them (no normalisation; SALE's `AvgL1Norm` keeps the embeddings' scale), so
/// `normalize_states` is off. The exploration and checkpoint settings of their online form do
/// not apply offline and are left out. The run length (the authors' 1M steps) is the
/// trainer's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td7Config {
    /// Width of every hidden layer of the encoder, the critics and the actor.
    pub hidden_size: usize,
    /// Width of the state embedding `z_s` and of the state-action embedding `z_sa`.
    pub zs_dim: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Discount factor γ.
    pub discount: f64,
    /// Every this many updates the target networks and the fixed encoders become copies
    /// (and the value clip takes the targets' range seen since).
    pub target_update_rate: u64,
    /// Standard deviation σ of the target policy smoothing noise (the authors'
    /// `target_policy_noise`).
    pub policy_noise: f64,
    /// The smoothing noise is clipped to `[-noise_clip, noise_clip]`.
    pub noise_clip: f64,
    /// The actor is updated every this many updates.
    pub policy_freq: u64,
    /// LAP's exponent α: a row's priority is `max(|δ|, min_priority)^α`.
    pub lap_alpha: f64,
    /// LAP's floor of the TD error in the priorities, and the Huber loss's threshold.
    pub min_priority: f64,
    /// Draw the minibatches by LAP's priorities (off: uniformly).
    pub prioritized: bool,
    /// λ of the behaviour cloning term `λ · mean |Q| · mean (π(s) - a)²`.
    pub lmbda: f64,
    /// Adam learning rate of the encoder.
    pub encoder_lr: f64,
    /// Adam learning rate of the twin critics.
    pub critic_lr: f64,
    /// Adam learning rate of the actor.
    pub actor_lr: f64,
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

impl Default for Td7Config {
    fn default() -> Self {
        Self {
            hidden_size: 256,
            zs_dim: 256,
            batch_size: 256,
            discount: 0.99,
            target_update_rate: 250,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            lap_alpha: 0.4,
            min_priority: 1.0,
            prioritized: true,
            lmbda: 0.1,
            encoder_lr: 3e-4,
            critic_lr: 3e-4,
            actor_lr: 3e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            normalize_states: false,
            state_std_eps: 1e-3,
            backend: GradientBackend::Fused,
        }
    }
}

impl Td7Config {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let c = Checks("td7");
        c.at_least_one(&[
            ("hidden_size", self.hidden_size as u64),
            ("zs_dim", self.zs_dim as u64),
            ("batch_size", self.batch_size as u64),
            ("target_update_rate", self.target_update_rate),
            ("policy_freq", self.policy_freq),
        ])?;
        c.within(Interval::UNIT, &[("discount", self.discount)])?;
        c.non_negative(&[
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
            ("lap_alpha", self.lap_alpha),
            ("lmbda", self.lmbda),
            ("encoder_lr", self.encoder_lr),
            ("critic_lr", self.critic_lr),
            ("actor_lr", self.actor_lr),
            ("state_std_eps", self.state_std_eps),
        ])?;
        c.require(self.min_priority > 0.0 && self.min_priority.is_finite(), || {
            format!("min_priority must be finite and > 0, got {}", self.min_priority)
        })?;
        c.adam(self.adam_beta1, self.adam_beta2, self.adam_eps)?;
        // A GPU backend missing from this build fails here, before a run writes anything.
        self.backend.device()?;
        Ok(())
    }

    /// `(s - mean) / (std + eps)` over the dataset's states (population std) when
    /// `normalize_states` is on; none by default, as the authors.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }
}
