//! SMODICE (Ma et al., ICML 2022, "Versatile Offline Imitation from Observations and Examples
//! via Regularized State-Occupancy Matching"): the offline imitation baseline of the SEABO
//! paper's Tables 4 and 5, trained from the expert's states beside the unlabeled data instead
//! of on rewards: a state discriminator trained first gives the rewards of a KL-regularised
//! value, whose importance weights weight behaviour cloning.

pub mod agent;
pub mod config;
pub(crate) mod disc;
pub(crate) mod fused;
#[cfg(feature = "burn-reference")]
pub mod reference;
pub(crate) mod state;

pub use agent::SmodiceAgent;
pub use config::{Divergence, SmodiceConfig};
pub use state::Draws;

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerData, LearnerEntry};
use crate::nets::host::ObsNorm;

/// SMODICE in the registry ([`crate::algos::LEARNERS`]): it learns from the expert's states.
pub const ENTRY: LearnerEntry = LearnerEntry::new(
    "smodice",
    "SMODICE",
    "offline imitation of the expert's states by state-occupancy matching, Ma et al. 2022",
)
.data(LearnerData::Demonstrations);

impl Algo {
    /// SMODICE.
    #[allow(non_upper_case_globals)]
    pub const Smodice: Algo = Algo(&ENTRY);
}

impl LearnerConfig for SmodiceConfig {
    fn validate(&self) -> Result<()> {
        SmodiceConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        SmodiceConfig::obs_norm(self, dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(SmodiceAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
