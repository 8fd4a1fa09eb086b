//! Reward labellers behind one interface: each turns an expert's episodes into a
//! [`Labeller`] that gives every step of an unlabeled episode a reward.
//!
//! | name | method | its authors' defaults |
//! |---|---|---|
//! | `seabo` | nearest expert transition (Lyu et al., 2024) | [`SeaboConfig`] |
//! | `otr` | entropic optimal transport per episode (Luo et al., 2023) | [`OtrConfig`] |
//! | `pwil` | greedy Wasserstein matching (Dadashi et al., 2021) | [`PwilConfig`] |
//! | `uds` | unlabeled at 0, the expert's own transitions added at 1 (Yu et al., 2022) | [`UdsConfig`] |
//! | `sqil` | the expert's transitions at 1 and half the data, the rest at 0 (Reddy et al., 2020) | [`SqilConfig`] |
//!
//! A labeller is one module here (its config, implementing [`LabellerKind`]) plus one line in
//! [`labellers!`], the registry; a labeller that is trained (ORIL's discriminator) lives with
//! the learners in `seabo-learn`.

mod otr;
mod pwil;
mod sqil;
mod uds;

use serde::{Deserialize, Serialize};

pub use otr::{OtrConfig, OtrLabeller};
pub use pwil::{PwilConfig, PwilLabeller, PwilRewarder};
pub use sqil::SqilConfig;
pub use uds::UdsConfig;

use crate::error::{Result, SeaboError};
use crate::options::OptionSpec;
use crate::{ExpertIndex, KeyMode, SeaboConfig, Transitions};

/// Consecutive episodes as one block of transitions: episode `e` is the next `lengths[e]`
/// rows of `transitions`.
#[derive(Debug, Clone, Copy)]
pub struct Episodes<'a> {
    /// Every episode's transitions, one after another.
    pub transitions: Transitions<'a>,
    /// The number of steps of each episode, in order.
    pub lengths: &'a [usize],
}

impl<'a> Episodes<'a> {
    /// One episode.
    pub fn one(transitions: Transitions<'a>, lengths: &'a [usize]) -> Self {
        Self { transitions, lengths }
    }

    /// The episodes one at a time, each as its own [`Transitions`].
    pub fn iter(&self) -> impl Iterator<Item = Transitions<'a>> + '_ {
        let t = self.transitions;
        let mut start = 0;
        self.lengths.iter().map(move |&n| {
            let (o, a) = (t.obs_dim, t.action_dim);
            let part = Transitions {
                observations: &t.observations[start * o..(start + n) * o],
                actions: if t.actions.is_empty() { &[] } else { &t.actions[start * a..(start + n) * a] },
                next_observations: &t.next_observations[start * o..(start + n) * o],
                obs_dim: o,
                action_dim: a,
            };
            start += n;
            part
        })
    }

    /// Checks that the lengths add up to the transitions (actions required unless `mode` is
    /// [`KeyMode::Ss`]) and returns the number of steps.
    pub fn check(&self, mode: KeyMode) -> Result<usize> {
        let n = self.transitions.len(mode)?;
        let total: usize = self.lengths.iter().sum();
        if total != n {
            return Err(SeaboError::Shape(format!(
                "the episode lengths add up to {total} steps but there are {n} transitions"
            )));
        }
        Ok(n)
    }
}

/// A labeller fit to an expert: the rewards of unlabeled episodes.
pub trait Labeller: Send + Sync {
    /// The reward of every step of `episodes`, in order (one value per transition).
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>>;

    /// Whether the expert's own transitions are added to the data, and at what reward (UDS).
    fn expert_reward(&self) -> Option<f64> {
        None
    }

    /// How many times the expert's episodes are added ([`Labeller::expert_reward`]) to data
    /// of `data_steps` steps, the expert holding `expert_steps` (UDS: once).
    fn expert_copies(&self, _data_steps: usize, _expert_steps: usize) -> usize {
        1
    }
}

/// What a labeller's config tells the registry ([`labellers!`]): its names, its named
/// options, what it can do, and how it is fit to an expert. Each labeller's module
/// implements it for its config.
pub trait LabellerKind: Sized {
    /// The name the command line and config files use (also its config table's).
    const NAME: &'static str;
    /// The name in titles and summaries.
    const DISPLAY_NAME: &'static str;
    /// What it does, with its source, in a few words (`--labeller`'s help).
    const SUMMARY: &'static str;
    /// Its named options (`--otr-use-actions`), besides `--set NAME.FIELD=VALUE`.
    const OPTIONS: &'static [OptionSpec] = &[];
    /// Why it cannot reward one environment step at a time (`None`: it can).
    const OFFLINE_ONLY: Option<&'static str> = None;
    /// Whether its rewards are on the scale of a dataset's own rewards, so that a learner
    /// scales them as it scales those (OTR's are; SEABO's lie in `(0, alpha]`).
    const LIKE_DATASET_REWARDS: bool = false;

    /// Checks every hyper-parameter's range.
    fn check(&self) -> Result<()>;

    /// Which parts of a transition it reads (for checking widths and actions).
    fn key_mode(&self) -> KeyMode;

    /// The labeller fit to `expert` (one or more expert episodes); `self` is checked.
    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>>;
}

/// The registry from one line per labeller, `Variant(Config)`: [`LabellerConfig`], whose
/// methods reach each config's [`LabellerKind`].
macro_rules! labellers {
    ($($variant:ident($config:ty)),* $(,)?) => {
        /// Which labeller, with its hyper-parameters; as JSON `{"name": "otr", ...fields}`.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "name", rename_all = "lowercase", deny_unknown_fields)]
        pub enum LabellerConfig {
            $(#[doc = concat!("`", stringify!($config), "`.")] $variant($config),)*
        }

        impl LabellerConfig {
            /// Every labeller's name, as the command line and config files spell it (`oril`
            /// is trained, in `seabo-learn`).
            pub const NAMES: [&'static str; [$(stringify!($variant)),*].len()] =
                [$(<$config as LabellerKind>::NAME),*];

            /// The labeller called `name` from its table of fields (without the name), read
            /// from `d`, so that errors name the field (`epsilon: invalid type ...`).
            pub fn deserialize_named<'de, D: serde::Deserializer<'de>>(
                name: &str,
                d: D,
            ) -> std::result::Result<Self, D::Error> {
                $(if name == <$config as LabellerKind>::NAME {
                    return Ok(Self::$variant(<$config>::deserialize(d)?));
                })*
                Err(serde::de::Error::custom(format!(
                    "unknown labeller {name:?}: expected one of {}",
                    Self::NAMES.join(", ")
                )))
            }

            /// The named options of every labeller ([`LabellerKind::OPTIONS`]), in registry order.
            pub fn options() -> impl Iterator<Item = &'static OptionSpec> {
                [$(<$config as LabellerKind>::OPTIONS),*].into_iter().flatten()
            }

            /// The registry's facts about the labeller called `name`: its display name, why it
            /// is offline only, whether its rewards are on the dataset's scale.
            pub fn about(name: &str) -> Option<LabellerAbout> {
                $(if name == <$config as LabellerKind>::NAME {
                    return Some(LabellerAbout::of::<$config>());
                })*
                None
            }

            /// The labeller's name.
            pub fn name(&self) -> &'static str {
                match self { $(Self::$variant(_) => <$config as LabellerKind>::NAME,)* }
            }

            /// The name in titles and summaries.
            pub fn display_name(&self) -> &'static str {
                match self { $(Self::$variant(_) => <$config as LabellerKind>::DISPLAY_NAME,)* }
            }

            /// Checks every hyper-parameter's range.
            pub fn validate(&self) -> Result<()> {
                match self { $(Self::$variant(c) => c.check(),)* }
            }

            /// Which parts of a transition the labeller reads (for checking widths and actions).
            pub fn key_mode(&self) -> KeyMode {
                match self { $(Self::$variant(c) => c.key_mode(),)* }
            }

            /// The labeller fit to `expert` (one or more expert episodes).
            pub fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
                self.validate()?;
                match self { $(Self::$variant(c) => c.fit(expert),)* }
            }
        }
    };
}

labellers! {
    Seabo(SeaboConfig),
    Otr(otr::OtrConfig),
    Pwil(pwil::PwilConfig),
    Uds(uds::UdsConfig),
    Sqil(sqil::SqilConfig),
}

/// What the registry knows of a labeller besides its config ([`LabellerConfig::about`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabellerAbout {
    /// [`LabellerKind::DISPLAY_NAME`].
    pub display_name: &'static str,
    /// [`LabellerKind::SUMMARY`].
    pub summary: &'static str,
    /// [`LabellerKind::OFFLINE_ONLY`].
    pub offline_only: Option<&'static str>,
    /// [`LabellerKind::LIKE_DATASET_REWARDS`].
    pub like_dataset_rewards: bool,
}

impl LabellerAbout {
    fn of<K: LabellerKind>() -> Self {
        Self {
            display_name: K::DISPLAY_NAME,
            summary: K::SUMMARY,
            offline_only: K::OFFLINE_ONLY,
            like_dataset_rewards: K::LIKE_DATASET_REWARDS,
        }
    }
}

impl Default for LabellerConfig {
    fn default() -> Self {
        Self::Seabo(SeaboConfig::default())
    }
}

/// SEABO in the registry: the kernel's own labeller.
impl LabellerKind for SeaboConfig {
    const NAME: &'static str = "seabo";
    const DISPLAY_NAME: &'static str = "SEABO";
    const SUMMARY: &'static str = "the squashed distance to the nearest expert transition, Lyu et al. 2024";
    const OPTIONS: &'static [OptionSpec] = SeaboConfig::OPTIONS;

    fn check(&self) -> Result<()> {
        self.validate()
    }

    fn key_mode(&self) -> KeyMode {
        self.mode
    }

    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
        Ok(Box::new(ExpertIndex::from_transitions(&expert.transitions, self.clone())?))
    }
}

/// SEABO as a [`Labeller`]: every transition against the expert index, in one batch.
impl Labeller for ExpertIndex {
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>> {
        episodes.check(self.config().mode)?;
        self.rewards_for_transitions(&episodes.transitions)
    }
}

/// Checks that every value of `values` (rows of `width`) is finite, naming `what`.
pub(crate) fn check_finite(values: &[f64], width: usize, what: &'static str) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(SeaboError::NonFinite { what, row: i / width.max(1), col: i % width.max(1), value: values[i] }),
        None => Ok(()),
    }
}

/// Rows `s` or `(s, a)` of `t`, row-major, and their width: the atoms of OTR and PWIL.
pub(crate) fn atoms(t: &Transitions<'_>, with_actions: bool) -> Result<(Vec<f64>, usize)> {
    if with_actions {
        Ok((crate::build_keys(KeyMode::Sa, t)?, t.obs_dim + t.action_dim))
    } else {
        Ok((t.observations.to_vec(), t.obs_dim))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registry_round_trips_through_its_names() {
        for name in LabellerConfig::NAMES {
            let c: LabellerConfig = serde_json::from_value(serde_json::json!({ "name": name })).unwrap();
            assert_eq!(c.name(), name);
            c.validate().unwrap();
        }
        let bad = serde_json::from_value::<LabellerConfig>(serde_json::json!({ "name": "gail" }));
        assert!(bad.unwrap_err().to_string().contains("unknown variant"));
    }

    #[test]
    fn episodes_split_into_their_own_transitions() {
        let obs: Vec<f64> = (0..10).map(f64::from).collect();
        let act: Vec<f64> = (0..5).map(f64::from).collect();
        let lengths = [2, 3];
        let t = Transitions { observations: &obs, actions: &act, next_observations: &obs, obs_dim: 2, action_dim: 1 };
        let e = Episodes::one(t, &lengths);
        assert_eq!(e.check(KeyMode::Sa).unwrap(), 5);
        let parts: Vec<_> = e.iter().collect();
        assert_eq!(parts[1].observations, &obs[4..10]);
        assert_eq!(parts[1].actions, &act[2..5]);
        let wrong = [2, 2];
        assert!(Episodes::one(t, &wrong).check(KeyMode::Sa).is_err());
    }
}
