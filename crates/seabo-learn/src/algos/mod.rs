//! The learners, one folder each (its config, agent, fused CPU gradients and burn reference),
//! and the registry through which the trainer, checkpoints and the run pipeline reach them.
//! A learner implements [`crate::learner::LearnerConfig`] on its config; adding one is its
//! folder, a line below, and its table in [`crate::config::TrainConfig`].

pub mod bc;
pub mod iql;
pub mod rebrac;
pub mod td3bc;

use crate::config::TrainConfig;
use crate::error::Result;
use crate::learner::Learner;

/// A fresh learner of `cfg.algo` for observations of `obs_dim` and actions of `action_dim`.
pub fn new_learner(cfg: &TrainConfig, obs_dim: usize, action_dim: usize) -> Result<Box<dyn Learner>> {
    cfg.learner().build(obs_dim, action_dim, cfg.steps, cfg.seed)
}
