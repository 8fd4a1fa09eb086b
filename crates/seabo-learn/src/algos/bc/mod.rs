//! Behaviour cloning: TD3+BC's actor on the squared error to the dataset's actions.

pub mod agent;
pub mod config;

pub use agent::BcAgent;
pub use config::BcConfig;

use seabo_core::{OptionSpec, ValueType};

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerData, LearnerEntry};
use crate::nets::host::ObsNorm;

/// BC in the registry ([`crate::algos::LEARNERS`]).
pub const ENTRY: LearnerEntry =
    LearnerEntry::new("bc", "BC", "TD3+BC's actor on the squared error to the dataset's actions; no rewards")
        .options(&[OptionSpec::value(
            "top_fraction",
            &["bc.top_fraction"],
            ValueType::Number,
            "train on this fraction of the episodes, those of highest return (0.1: the paper's 10%-BC)",
        )])
        .data(LearnerData::Transitions);

impl Algo {
    /// BC.
    #[allow(non_upper_case_globals)]
    pub const Bc: Algo = Algo(&ENTRY);
}

impl LearnerConfig for BcConfig {
    fn validate(&self) -> Result<()> {
        BcConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        BcConfig::obs_norm(self, dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(BcAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
