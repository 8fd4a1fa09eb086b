//! The Decision Transformer (Chen et al., NeurIPS 2021, "Decision Transformer: Reinforcement
//! Learning via Sequence Modeling"): the SEABO rebuttal's sequence learner, a GPT over
//! (return-to-go, state, action) tokens trained to predict the data's actions and evaluated
//! conditioned on a target return; with a labeller, its rewards make the returns-to-go.

pub mod agent;
pub mod config;
pub(crate) mod gpt;
#[cfg(feature = "burn-reference")]
pub(crate) mod reference;

pub use agent::DtAgent;
pub use config::{Activation, DtConfig, ReturnsToGo};
pub use gpt::Masks;

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;
use crate::windows::WindowSpec;

/// The Decision Transformer in the registry ([`crate::algos::LEARNERS`]).
pub const ENTRY: LearnerEntry = LearnerEntry::new(
    "dt",
    "Decision Transformer",
    "a return-conditioned GPT over (return-to-go, state, action) tokens, Chen et al. 2021",
);

impl Algo {
    /// The Decision Transformer.
    #[allow(non_upper_case_globals)]
    pub const Dt: Algo = Algo(&ENTRY);
}

impl LearnerConfig for DtConfig {
    fn validate(&self) -> Result<()> {
        DtConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        DtConfig::obs_norm(self, dataset)
    }
    fn windows(&self) -> Option<WindowSpec> {
        Some(WindowSpec { len: self.context_len, top_fraction: self.pct_traj })
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(DtAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
