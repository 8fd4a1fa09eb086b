//! TD7 (Fujimoto et al., 2023), offline: the rebuttal's TD7 + SEABO learner.

pub mod agent;
pub mod config;
pub(crate) mod fused;
#[cfg(feature = "burn-reference")]
mod reference;
mod state;

pub use agent::Td7Agent;
pub use config::Td7Config;

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;

/// TD7 in the registry ([`crate::algos::LEARNERS`]).
pub const ENTRY: LearnerEntry =
    LearnerEntry::new("td7", "TD7", "TD3 with SALE embeddings, LAP and a BC term, Fujimoto et al. 2023");

impl Algo {
    /// TD7.
    #[allow(non_upper_case_globals)]
    pub const Td7: Algo = Algo(&ENTRY);
}

impl LearnerConfig for Td7Config {
    fn validate(&self) -> Result<()> {
        Td7Config::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        Td7Config::obs_norm(self, dataset)
    }
    fn prioritized(&self) -> bool {
        self.prioritized
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(Td7Agent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
