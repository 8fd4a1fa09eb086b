//! SQIL (Reddy, Dragan and Levine, ICLR 2020, "SQIL: Imitation Learning via Reinforcement
//! Learning with Sparse Rewards"), offline as the SEABO paper's Table 4 runs it on TD3+BC:
//! the expert's transitions at reward 1, every unlabeled transition at 0, and SQIL's balanced
//! replay (half of each minibatch from the demonstrations, Algorithm 1) as copies of the
//! expert's episodes added to the data, enough that they are `expert_share` of its steps: a
//! uniform minibatch then holds that share in expectation.

use serde::{Deserialize, Serialize};

use super::{Episodes, Labeller, LabellerKind};
use crate::error::{Result, SeaboError};
use crate::KeyMode;

/// SQIL's rewards and the expert's share of the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SqilConfig {
    /// The reward of the expert's transitions. Default 1.
    pub expert_reward: f64,
    /// The reward of every unlabeled transition. Default 0.
    pub unlabeled_reward: f64,
    /// The expert's share of the labelled data's steps, in (0, 1): its episodes are added
    /// as many times as that takes (at least once). Default 0.5 (SQIL's balanced batches).
    pub expert_share: f64,
}

impl Default for SqilConfig {
    fn default() -> Self {
        Self { expert_reward: 1.0, unlabeled_reward: 0.0, expert_share: 0.5 }
    }
}

impl LabellerKind for SqilConfig {
    const NAME: &'static str = "sqil";
    const DISPLAY_NAME: &'static str = "SQIL";
    const SUMMARY: &'static str = "the expert's transitions at 1 and half the data, the rest at 0, Reddy et al. 2020";
    const OFFLINE_ONLY: Option<&'static str> =
        Some("it adds the expert's transitions to a dataset at one reward and gives the rest another");

    fn check(&self) -> Result<()> {
        if !(self.expert_reward.is_finite() && self.unlabeled_reward.is_finite()) {
            return Err(SeaboError::InvalidConfig(format!(
                "sqil.expert_reward and sqil.unlabeled_reward must be finite, got {} and {}",
                self.expert_reward, self.unlabeled_reward
            )));
        }
        if !(self.expert_share > 0.0 && self.expert_share < 1.0) {
            return Err(SeaboError::InvalidConfig(format!(
                "sqil.expert_share must be in (0, 1), got {}",
                self.expert_share
            )));
        }
        Ok(())
    }

    fn key_mode(&self) -> KeyMode {
        KeyMode::Ss
    }

    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
        if expert.check(KeyMode::Ss)? == 0 {
            return Err(SeaboError::EmptyExpert);
        }
        Ok(Box::new(SqilLabeller(self.clone())))
    }
}

/// SQIL fit to an expert (it only needs to know that there is one).
struct SqilLabeller(SqilConfig);

impl Labeller for SqilLabeller {
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>> {
        Ok(vec![self.0.unlabeled_reward; episodes.check(KeyMode::Ss)?])
    }

    fn expert_reward(&self) -> Option<f64> {
        Some(self.0.expert_reward)
    }

    fn expert_copies(&self, data_steps: usize, expert_steps: usize) -> usize {
        let share = self.0.expert_share;
        let copies = share / (1.0 - share) * data_steps as f64 / expert_steps.max(1) as f64;
        (copies.round() as usize).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_expert_is_copied_to_its_share_of_the_data() {
        let l = SqilLabeller(SqilConfig::default());
        assert_eq!(l.expert_copies(1_000_000, 1000), 1000); // half of 2M steps
        assert_eq!(l.expert_copies(10, 1000), 1); // at least once
        let third = SqilLabeller(SqilConfig { expert_share: 0.25, ..Default::default() });
        assert_eq!(third.expert_copies(30_000, 1000), 10); // 10k of 40k steps
        assert!(SqilConfig { expert_share: 1.0, ..Default::default() }.check().is_err());
    }
}
