//! DemoDICE (Kim et al., ICLR 2022, "DemoDICE: Offline Imitation Learning with Supplementary
//! Imperfect Demonstrations"): the offline imitation baseline of the SEABO paper's Table 4,
//! trained on an expert's demonstrations beside the unlabeled data instead of on rewards.

pub mod agent;
pub mod config;
pub(crate) mod fused;
#[cfg(feature = "burn-reference")]
pub mod reference;
pub(crate) mod state;

pub use agent::DemodiceAgent;
pub use config::DemodiceConfig;
pub use state::Draws;

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerData, LearnerEntry};
use crate::nets::host::ObsNorm;

/// DemoDICE in the registry ([`crate::algos::LEARNERS`]): it learns from the expert's
/// demonstrations, not from rewards.
pub const ENTRY: LearnerEntry = LearnerEntry::new(
    "demodice",
    "DemoDICE",
    "offline imitation of the expert's demonstrations by stationary distribution correction, Kim et al. 2022",
)
.data(LearnerData::Demonstrations);

impl Algo {
    /// DemoDICE.
    #[allow(non_upper_case_globals)]
    pub const Demodice: Algo = Algo(&ENTRY);
}

impl LearnerConfig for DemodiceConfig {
    fn validate(&self) -> Result<()> {
        self.validate_as("demodice")
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        DemodiceConfig::obs_norm(self, dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(DemodiceAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
