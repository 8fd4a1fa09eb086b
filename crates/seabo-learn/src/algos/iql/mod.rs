//! Implicit Q-Learning (Kostrikov et al., 2021), the SEABO paper's main base learner.

pub mod agent;
pub mod config;
mod fused;
#[cfg(feature = "burn-reference")]
pub mod losses;
mod nets;

pub use agent::{IqlAgent, UpdateStats};
pub use config::{ActorKind, IqlConfig};

use seabo_core::{OptionSpec, ValueType};

use crate::dataset::{OfflineDataset, RewardScaling};
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerEntry};
use crate::nets::host::ObsNorm;

/// IQL in the registry ([`crate::algos::LEARNERS`]), with the IQL authors' locomotion scaling
/// for true rewards and for OTR's (otr/train_offline.py scales its rewards so); SEABO's and the
/// other labellers' are used as they are.
pub const ENTRY: LearnerEntry = LearnerEntry::new("iql", "IQL", "implicit Q-learning, Kostrikov et al. 2022")
    .scaling(RewardScaling::Locomotion)
    .options(&[
        OptionSpec::value("expectile", &["iql.expectile"], ValueType::Number, "expectile of the value regression"),
        OptionSpec::value(
            "temperature",
            &["iql.temperature"],
            ValueType::Number,
            "AWR inverse temperature (0 gives behaviour cloning)",
        ),
        OptionSpec::value(
            "actor",
            &["iql.actor"],
            ValueType::Choice(&["deterministic", "gaussian"]),
            "deterministic or gaussian actor",
        ),
        OptionSpec::value(
            "actor_dropout",
            &["iql.actor_dropout"],
            ValueType::Number,
            "dropout rate on the actor's hidden layers in training, never in evaluation (0: off)",
        ),
    ]);

impl Algo {
    /// IQL.
    #[allow(non_upper_case_globals)]
    pub const Iql: Algo = Algo(&ENTRY);
}

impl LearnerConfig for IqlConfig {
    fn validate(&self) -> Result<()> {
        IqlConfig::validate(self)
    }
    fn batch_size(&self) -> usize {
        self.batch_size
    }
    /// The dataset's mean and standard deviation when `normalize_states` is on.
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        if !self.normalize_states {
            return Ok(ObsNorm::default());
        }
        let (m, s) = dataset.observation_stats();
        ObsNorm::new(m, s, dataset.obs_dim)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        Ok(Box::new(IqlAgent::new(self.clone(), obs_dim, action_dim, total_steps, seed)?))
    }
}
