//! UDS (Yu et al., ICML 2022, "How to Leverage Unlabeled Data in Offline Reinforcement
//! Learning"): every unlabeled transition gets one reward (0), and the expert's own
//! transitions are added to the data at another (1), as the SEABO paper's baseline does.

use serde::{Deserialize, Serialize};

use super::{Episodes, Labeller, LabellerKind};
use crate::error::{Result, SeaboError};
use crate::KeyMode;

/// UDS's two rewards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UdsConfig {
    /// The reward of every unlabeled transition. Default 0.
    pub unlabeled_reward: f64,
    /// The reward of the expert's transitions, added to the data. Default 1.
    pub expert_reward: f64,
}

impl Default for UdsConfig {
    fn default() -> Self {
        Self { unlabeled_reward: 0.0, expert_reward: 1.0 }
    }
}

impl UdsConfig {
    /// Checks that both rewards are finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.unlabeled_reward.is_finite() && self.expert_reward.is_finite()) {
            return Err(SeaboError::InvalidConfig(format!(
                "uds.unlabeled_reward and uds.expert_reward must be finite, got {} and {}",
                self.unlabeled_reward, self.expert_reward
            )));
        }
        Ok(())
    }
}

/// UDS in the registry.
impl LabellerKind for UdsConfig {
    const NAME: &'static str = "uds";
    const DISPLAY_NAME: &'static str = "UDS";
    const SUMMARY: &'static str = "0 for the data, the expert's transitions added at 1, Yu et al. 2022";
    const OFFLINE_ONLY: Option<&'static str> = Some(
        "it gives the data one reward and adds the expert's transitions at another, which changes the dataset, \
         not a step's reward",
    );

    fn check(&self) -> Result<()> {
        self.validate()
    }

    fn key_mode(&self) -> KeyMode {
        KeyMode::Ss
    }

    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
        Ok(Box::new(UdsLabeller::new(expert, self.clone())?))
    }
}

/// UDS fit to an expert (it only needs to know that there is one).
pub(crate) struct UdsLabeller(UdsConfig);

impl UdsLabeller {
    pub(crate) fn new(expert: &Episodes<'_>, config: UdsConfig) -> Result<Self> {
        if expert.check(KeyMode::Ss)? == 0 {
            return Err(SeaboError::EmptyExpert);
        }
        Ok(Self(config))
    }
}

impl Labeller for UdsLabeller {
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>> {
        Ok(vec![self.0.unlabeled_reward; episodes.check(KeyMode::Ss)?])
    }

    fn expert_reward(&self) -> Option<f64> {
        Some(self.0.expert_reward)
    }
}
