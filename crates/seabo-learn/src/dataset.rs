//! A plain in-memory offline dataset of transitions, independent of any file format.

use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};

/// Offline transitions, concatenated episode after episode, all arrays row-major.
///
/// Transition `i` is `(observations[i], actions[i], rewards[i], next_observations[i])`; an
/// episode ends at a transition whose `terminations` or `truncations` flag is set (and at the
/// last transition). Terminations stop bootstrapping, truncations do not.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OfflineDataset {
    /// Gymnasium id of the environment the data comes from (e.g. `Hopper-v5`).
    pub env_id: String,
    /// Width of one observation.
    pub obs_dim: usize,
    /// Width of one action.
    pub action_dim: usize,
    /// `n x obs_dim`.
    pub observations: Vec<f64>,
    /// `n x action_dim`.
    pub actions: Vec<f64>,
    /// `n` rewards.
    pub rewards: Vec<f64>,
    /// `n x obs_dim`.
    pub next_observations: Vec<f64>,
    /// `n` flags: the episode ended in a terminal state.
    pub terminations: Vec<bool>,
    /// `n` flags: the episode was cut (time limit) after this transition.
    pub truncations: Vec<bool>,
    /// Return of a random policy, for normalised scores.
    pub ref_min_score: Option<f64>,
    /// Return of an expert policy, for normalised scores.
    pub ref_max_score: Option<f64>,
    /// The action space's finite `(low, high)` bounds, `action_dim` each, when the dataset
    /// records them: the learners see actions mapped from them onto `[-1, 1]`, the range the
    /// evaluation maps back from. `None` (D4RL files, arrays) takes actions as in `[-1, 1]`.
    pub action_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// The rows of an expert's demonstrations (whole episodes), for a learner that imitates
    /// them ([`crate::LearnerData::Demonstrations`]); empty otherwise.
    pub demonstrations: Vec<std::ops::Range<usize>>,
}

/// How rewards are rescaled before training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardScaling {
    /// Leave rewards unchanged.
    None,
    /// IQL's locomotion scaling: `r * 1000 / (max - min episode return over the dataset)`.
    Locomotion,
    /// IQL's AntMaze shift: `r - 1` (a sparse 0/1 goal reward becomes -1 per step, 0 at the goal).
    Antmaze,
    /// ReBRAC's AntMaze scaling: `r * 100` (CORL's `rebrac.py`, "like in LAPO").
    Times100,
}

/// D4RL's normalized score of an episode return: `100 * (ret - ref_min) / (ref_max - ref_min)`
/// (0 a random policy, 100 the expert); `None` when the two reference returns are equal.
pub fn normalized_score(ret: f64, ref_min: f64, ref_max: f64) -> Option<f64> {
    (ref_max != ref_min).then(|| 100.0 * (ret - ref_min) / (ref_max - ref_min))
}

impl OfflineDataset {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Checks shapes and values, naming the first problem.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let bad = |m: String| Err(LearnError::Dataset(m));
        if n == 0 {
            return bad("no transitions".into());
        }
        if self.obs_dim == 0 || self.action_dim == 0 {
            return bad(format!(
                "obs_dim and action_dim must be positive (got {} and {})",
                self.obs_dim, self.action_dim
            ));
        }
        let checks = [
            ("observations", self.observations.len(), n * self.obs_dim),
            ("next_observations", self.next_observations.len(), n * self.obs_dim),
            ("actions", self.actions.len(), n * self.action_dim),
            ("terminations", self.terminations.len(), n),
            ("truncations", self.truncations.len(), n),
        ];
        for (name, got, want) in checks {
            if got != want {
                return bad(format!("{name} has {got} values, expected {want} for {n} transitions"));
            }
        }
        if let Some((lo, hi)) = &self.action_bounds {
            let finite = lo.iter().zip(hi).all(|(l, h)| l.is_finite() && h.is_finite() && l < h);
            if lo.len() != self.action_dim || hi.len() != self.action_dim || !finite {
                return bad(format!(
                    "action_bounds must be {} finite (low, high) pairs with low < high",
                    self.action_dim
                ));
            }
        }
        if let Some(r) = self.demonstrations.iter().find(|r| r.is_empty() || r.end > n) {
            return bad(format!("demonstration rows {r:?} are not a range of rows of the {n} transitions"));
        }
        for (name, v) in [
            ("observations", &self.observations),
            ("next_observations", &self.next_observations),
            ("actions", &self.actions),
            ("rewards", &self.rewards),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return bad(format!("{name} holds a non-finite value at flat index {i}"));
            }
        }
        Ok(())
    }

    /// `(start, end)` index ranges of the episodes (end exclusive).
    pub fn episode_ranges(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 0..self.len() {
            if self.terminations[i] || self.truncations[i] {
                out.push((start, i + 1));
                start = i + 1;
            }
        }
        if start < self.len() {
            out.push((start, self.len()));
        }
        out
    }

    /// Undiscounted return of every episode.
    pub fn episode_returns(&self) -> Vec<f64> {
        self.episode_ranges().iter().map(|&(a, b)| self.rewards[a..b].iter().sum()).collect()
    }

    /// Per-dimension mean and standard deviation of the observations (std floored at 1e-3).
    pub fn observation_stats(&self) -> (Vec<f64>, Vec<f64>) {
        let d = self.obs_dim;
        let n = self.len() as f64;
        let mut mean = vec![0.0; d];
        for row in self.observations.chunks_exact(d) {
            for (m, x) in mean.iter_mut().zip(row) {
                *m += x;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0; d];
        for row in self.observations.chunks_exact(d) {
            for ((v, x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (x - m) * (x - m);
            }
        }
        let std = var.iter().map(|v| (v / n).sqrt().max(1e-3)).collect();
        (mean, std)
    }
}

/// Rewards after `scaling`. Locomotion scaling divides by the spread of episode returns and
/// fails when all episodes have the same return.
pub fn scale_rewards(rewards: &[f64], dataset: &OfflineDataset, scaling: RewardScaling) -> Result<Vec<f64>> {
    let map = RewardMap::of(rewards, dataset, scaling)?;
    Ok(rewards.iter().map(|&r| map.apply(r)).collect())
}

/// A [`RewardScaling`] fixed by the data it was computed on; online fine-tuning applies the
/// offline data's map to the rewards of new steps, as the IQL authors' fine-tuning does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardMap {
    /// The scaling.
    pub scaling: RewardScaling,
    /// The spread of episode returns (max - min) locomotion scaling divides by.
    pub spread: f64,
}

impl RewardMap {
    /// The map of `scaling` on `rewards` (one per transition of `dataset`).
    pub fn of(rewards: &[f64], dataset: &OfflineDataset, scaling: RewardScaling) -> Result<Self> {
        let mut spread = 1.0;
        if scaling == RewardScaling::Locomotion {
            let probe = OfflineDataset { rewards: rewards.to_vec(), ..dataset.clone() };
            let returns = probe.episode_returns();
            let max = returns.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let min = returns.iter().cloned().fold(f64::INFINITY, f64::min);
            spread = max - min;
            if !(spread > 0.0) {
                return Err(LearnError::Dataset(format!(
                    "locomotion reward scaling needs episodes with different returns \
                     ({} episodes, all returning {max}); use reward scaling `none`",
                    returns.len()
                )));
            }
        }
        Ok(Self { scaling, spread })
    }

    /// One reward, scaled.
    pub fn apply(&self, r: f64) -> f64 {
        match self.scaling {
            RewardScaling::None => r,
            RewardScaling::Antmaze => r - 1.0,
            RewardScaling::Times100 => r * 100.0,
            RewardScaling::Locomotion => r * 1000.0 / self.spread,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn two_episodes() -> OfflineDataset {
        OfflineDataset {
            env_id: "Test-v0".into(),
            obs_dim: 1,
            action_dim: 1,
            observations: vec![0.0, 1.0, 2.0, 10.0, 11.0],
            actions: vec![0.1, 0.2, 0.3, 0.4, 0.5],
            rewards: vec![1.0, 1.0, 1.0, 5.0, 7.0],
            next_observations: vec![1.0, 2.0, 3.0, 11.0, 12.0],
            terminations: vec![false, false, true, false, false],
            truncations: vec![false, false, false, false, true],
            ref_min_score: Some(0.0),
            ref_max_score: Some(20.0),
            action_bounds: None,
            demonstrations: Vec::new(),
        }
    }

    #[test]
    fn episodes_and_returns() {
        let d = two_episodes();
        d.validate().unwrap();
        assert_eq!(d.episode_ranges(), vec![(0, 3), (3, 5)]);
        assert_eq!(d.episode_returns(), vec![3.0, 12.0]);
    }

    #[test]
    fn locomotion_scaling_divides_by_return_spread() {
        let d = two_episodes();
        let r = scale_rewards(&d.rewards, &d, RewardScaling::Locomotion).unwrap();
        let f = 1000.0 / 9.0;
        assert!((r[0] - f).abs() < 1e-9 && (r[4] - 7.0 * f).abs() < 1e-9);
        let flat = OfflineDataset { rewards: vec![1.0, 1.0, 1.0, 1.0, 2.0], ..d };
        let e = scale_rewards(&flat.rewards, &flat, RewardScaling::Locomotion).unwrap_err();
        assert!(e.to_string().contains("different returns"), "{e}");
    }

    #[test]
    fn the_antmaze_scalings_shift_or_multiply_and_parse_by_name() {
        let d = two_episodes();
        let shift = scale_rewards(&d.rewards, &d, RewardScaling::Antmaze).unwrap();
        let times = scale_rewards(&d.rewards, &d, RewardScaling::Times100).unwrap();
        for ((&r, s), t) in d.rewards.iter().zip(shift).zip(times) {
            assert_eq!((s, t), (r - 1.0, r * 100.0));
        }
        let parsed: RewardScaling = serde_json::from_str("\"times100\"").unwrap();
        assert_eq!(parsed, RewardScaling::Times100);
    }

    #[test]
    fn normalized_score_maps_the_reference_returns_onto_0_and_100() {
        assert_eq!(normalized_score(-20.0, -20.0, 3180.0), Some(0.0));
        assert_eq!(normalized_score(1580.0, -20.0, 3180.0), Some(50.0));
        assert_eq!(normalized_score(5.0, 7.0, 7.0), None); // not inf or NaN
    }

    #[test]
    fn validation_names_the_bad_array() {
        let mut d = two_episodes();
        d.actions.pop();
        assert!(d.validate().unwrap_err().to_string().contains("actions has 4 values"));
        let mut d = two_episodes();
        d.rewards[2] = f64::NAN;
        assert!(d.validate().unwrap_err().to_string().contains("rewards"));
        let d = OfflineDataset { action_bounds: Some((vec![1.0], vec![1.0])), ..two_episodes() };
        assert!(d.validate().unwrap_err().to_string().contains("action_bounds"));
    }
}
