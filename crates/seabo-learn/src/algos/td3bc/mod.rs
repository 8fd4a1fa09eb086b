//! TD3+BC (Fujimoto & Gu, 2021), the SEABO paper's second base learner.

pub mod agent;
pub mod config;
pub(crate) mod fused;

#[cfg(feature = "burn-reference")]
pub use crate::algos::actor_critic::twin_critic_loss;
#[cfg(feature = "burn-reference")]
pub use crate::nets::actor::{bc_loss, td3bc_actor_loss};
pub use agent::Td3BcAgent;
pub use config::Td3BcConfig;

use seabo_core::{OptionSpec, ValueType};

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;

/// TD3+BC in the registry ([`crate::algos::LEARNERS`]).
pub const ENTRY: LearnerEntry =
    LearnerEntry::new("td3bc", "TD3+BC", "TD3 with a behaviour-cloning term, Fujimoto and Gu 2021").options(&[
        OptionSpec::value(
            "td3bc_alpha",
            &["td3bc.alpha"],
            ValueType::Number,
            "alpha of lambda = alpha / mean abs(Q), the weight of Q against BC",
        ),
    ]);

impl Algo {
    /// TD3+BC.
    #[allow(non_upper_case_globals)]
    pub const Td3bc: Algo = Algo(&ENTRY);
}

impl LearnerConfig for Td3BcConfig {
    fn validate(&self) -> Result<()> {
        Td3BcConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        Td3BcConfig::obs_norm(self, dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(Td3BcAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
