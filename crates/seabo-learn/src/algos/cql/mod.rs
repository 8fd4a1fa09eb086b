//! Conservative Q-Learning (Kumar et al., 2020), CQL(H) on SAC as CORL runs it: the learner
//! of the SEABO rebuttal's Kitchen and Adroit tables.

pub mod agent;
pub mod config;
pub(crate) mod fused;
mod init;
pub(crate) mod policy;
#[cfg(feature = "burn-reference")]
pub mod reference;
pub(crate) mod state;

pub use agent::CqlAgent;
pub use config::CqlConfig;
pub use state::Draws;

use seabo_core::{OptionSpec, ValueType};

use crate::dataset::{OfflineDataset, RewardScaling};
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;

/// CQL in the registry ([`crate::algos::LEARNERS`]), with CORL's locomotion normalisation of
/// the dataset's own rewards (`normalize_reward`; the learner's `reward_scale` and
/// `reward_bias` follow it).
pub const ENTRY: LearnerEntry =
    LearnerEntry::new("cql", "CQL", "conservative Q-learning on SAC, Kumar et al. 2020, with CORL's settings")
        .scaling(RewardScaling::Locomotion)
        .options(&[
            OptionSpec::value(
                "cql_alpha",
                &["cql.cql_alpha"],
                ValueType::Number,
                "weight of the conservative penalty (times the tuned alpha' with --cql-lagrange)",
            ),
            OptionSpec::switch(
                "cql_lagrange",
                &["cql.lagrange"],
                "tune the penalty's weight towards --set cql.target_action_gap (CORL's AntMaze setting)",
            ),
        ]);

impl Algo {
    /// CQL.
    #[allow(non_upper_case_globals)]
    pub const Cql: Algo = Algo(&ENTRY);
}

impl LearnerConfig for CqlConfig {
    fn validate(&self) -> Result<()> {
        CqlConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        CqlConfig::obs_norm(self, dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(CqlAgent::new(self.clone(), obs_dim, action_dim, seed)?))
    }
}
