//! ReBRAC (Tarasov et al., 2023), the strongest ensemble-free learner of CORL's tables:
//! TD3+BC with LayerNorm critics, deeper networks, larger batches and BC penalties in both the
//! actor's and the critics' losses.

pub mod agent;
pub mod config;
pub(crate) mod fused;
#[cfg(feature = "burn-reference")]
pub mod reference;

pub use agent::RebracAgent;
pub use config::RebracConfig;

use seabo_core::{OptionSpec, ValueType};

use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;

/// ReBRAC in the registry ([`crate::algos::LEARNERS`]).
pub const ENTRY: LearnerEntry = LearnerEntry::new(
    "rebrac",
    "ReBRAC",
    "TD3+BC with LayerNorm critics and BC penalties in both losses, Tarasov et al. 2023",
)
.options(&[
    OptionSpec::value(
        "actor_bc_coef",
        &["rebrac.actor_bc_coef"],
        ValueType::Number,
        "weight of the actor's BC penalty sum (pi(s) - a)^2 (tuned per dataset: docs/learners.md)",
    ),
    OptionSpec::value(
        "critic_bc_coef",
        &["rebrac.critic_bc_coef"],
        ValueType::Number,
        "weight of the critic target's BC penalty sum (a' - a_next)^2 (tuned per dataset: docs/learners.md)",
    ),
]);

impl Algo {
    /// ReBRAC.
    #[allow(non_upper_case_globals)]
    pub const Rebrac: Algo = Algo(&ENTRY);
}

impl LearnerConfig for RebracConfig {
    fn validate(&self) -> Result<()> {
        RebracConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        RebracConfig::obs_norm(self, dataset)
    }
    fn needs_next_actions(&self) -> bool {
        true
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(RebracAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
