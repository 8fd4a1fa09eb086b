//! The interface every learner (IQL, TD3+BC, BC) implements, so that the trainer, the
//! checkpoints and the evaluation are written once.

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::nets::host::{Batch, NamedArray, ObsNorm};

/// Named statistics of one update (losses, means), averaged and logged by the trainer.
pub type Stats = Vec<(&'static str, f64)>;

/// A learner: parameters, targets, optimiser state and step counter of one algorithm.
///
/// Tensor names (in [`Learner::export`], and so in checkpoints) are `NETWORK.LAYER.KIND`,
/// e.g. `actor.0.weight`, with weights in PyTorch's `nn.Linear` layout (`out x in`) and
/// biases `out`; target networks are prefixed `target_`, Adam moments `adam_m.` / `adam_v.`.
pub trait Learner: Send {
    /// One gradient step on `batch` (observations already normalised).
    fn update(&mut self, batch: &Batch) -> Result<Stats>;
    /// Deterministic actions in `[-1, 1]` for raw observations (row-major, `n x obs_dim`).
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>>;
    /// Every tensor of the learner state.
    fn export(&self) -> Vec<NamedArray>;
    /// Replaces the learner state by `arrays` (as made by [`Learner::export`]) at `step`.
    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()>;
    /// Gradient steps taken.
    fn step(&self) -> u64;
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// The observation normalisation applied by [`Learner::act`] (and to training batches).
    fn obs_norm(&self) -> &ObsNorm;
    /// Sets the observation normalisation.
    fn set_obs_norm(&mut self, norm: ObsNorm);
}

/// A learner's hyper-parameters, as the registry ([`crate::algos`]) sees them: what the
/// trainer needs besides the learner itself.
pub trait LearnerConfig {
    /// Checks every field, naming the first one out of range.
    fn validate(&self) -> Result<()>;
    /// Minibatch size.
    fn batch_size(&self) -> usize;
    /// The observation normalisation for `dataset` (none when the learner does not normalise).
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm>;
    /// Whether the learner's batches need [`Batch::next_actions`] (ReBRAC's critic penalty).
    fn needs_next_actions(&self) -> bool {
        false
    }
    /// A fresh learner for a run of `total_steps` steps, initialised from `seed`.
    fn build(&self, obs_dim: usize, action_dim: usize, total_steps: u64, seed: u64) -> Result<Box<dyn Learner>>;
}
