//! [`SeaboConfig`]: every knob of the reward, with the paper's defaults.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SeaboError};
use crate::options::{OptionSpec, ValueType};

/// Which parts of a transition form the search key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum KeyMode {
    /// `(s, a, s')` concatenated in that order (the paper's default).
    #[default]
    Sas,
    /// `(s, a)`.
    Sa,
    /// `(s, s')`: state-only imitation, no expert actions needed.
    Ss,
}

/// Distance between two keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum Metric {
    /// L2 distance (the paper's default).
    #[default]
    Euclidean,
    /// L1 distance.
    Manhattan,
    /// `1 - cos(angle)` between the two keys.
    Cosine,
}

/// Which search algorithm answers the queries. All but `hnsw` are exact and give the same
/// distances; `auto` only ever picks an exact one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum SearchBackend {
    /// Pick from the key width, expert size and query count.
    #[default]
    Auto,
    /// `kiddo` KD-tree (widths up to [`crate::MAX_KDTREE_WIDTH`]).
    Kdtree,
    /// Ball tree (centroid balls split on the widest coordinate, triangle-inequality pruning;
    /// any width, every metric). Only ever used when named.
    Balltree,
    /// Blocked SIMD brute force (GEMM screening with an exact re-check).
    Brute,
    /// Exact search behind a principal-axes lower-bound screen (euclidean and cosine): most
    /// expert keys are skipped by a bound, the rest checked in f64.
    Pca,
    /// **Approximate**: an HNSW graph (`hnsw_rs`), for experts of a whole dataset. Rewards are
    /// exact distances to the keys the graph finds, which may miss the true nearest (see
    /// `benchmarks/bench_ann.py` for recall); tuned by `hnsw_m`, `hnsw_ef_construction`,
    /// `hnsw_ef_search`. Only ever used when named.
    Hnsw,
}

/// The SEABO reward `r = alpha * exp(-beta * d / |A|) - bias * alpha`, where `d` is the
/// distance from a transition's key to its `k`-th nearest expert key.
///
/// Defaults follow Lyu et al. (ICLR 2024) and the authors' code.
///
/// ```
/// let c = seabo_core::SeaboConfig::default();
/// assert_eq!((c.alpha, c.beta, c.k), (1.0, 0.5, 1));
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeaboConfig {
    /// Reward scale, > 0. Default 1.
    pub alpha: f64,
    /// Squashing strength, >= 0. Default 0.5.
    pub beta: f64,
    /// Use the distance to the k-th nearest expert key (1-based). Default 1.
    pub k: usize,
    /// Key layout. Default `sas`.
    pub mode: KeyMode,
    /// Distance. Default `euclidean`.
    pub metric: Metric,
    /// Divide the distance by the action dimension `|A|` (false = the authors' `--no_action_dim`). Default true.
    pub divide_by_action_dim: bool,
    /// Subtracted as `bias * alpha` from every reward (sparse-goal tasks). Default 0.
    pub bias: f64,
    /// Search backend. Default `auto`.
    pub backend: SearchBackend,
    /// `hnsw` backend only: links per key and layer (M; twice that on the bottom layer), 2..=256.
    /// Default 16.
    pub hnsw_m: usize,
    /// `hnsw` backend only: candidate list size while building the graph (efConstruction). Default 100.
    pub hnsw_ef_construction: usize,
    /// `hnsw` backend only: candidate list size per query (efSearch; at least k is used). Default 64.
    pub hnsw_ef_search: usize,
}

impl Default for SeaboConfig {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 0.5,
            k: 1,
            mode: KeyMode::Sas,
            metric: Metric::Euclidean,
            divide_by_action_dim: true,
            bias: 0.0,
            backend: SearchBackend::Auto,
            hnsw_m: 16,
            hnsw_ef_construction: 100,
            hnsw_ef_search: 64,
        }
    }
}

impl SeaboConfig {
    /// SEABO's named options (`seabo train --beta`, `seabo annotate --beta`); their defaults
    /// are [`SeaboConfig::default`]'s, their ranges [`SeaboConfig::validate`]'s.
    pub const OPTIONS: &'static [OptionSpec] = &[
        OptionSpec::value("alpha", &["seabo.alpha"], ValueType::Number, "reward scale alpha, > 0"),
        OptionSpec::value("beta", &["seabo.beta"], ValueType::Number, "squashing strength beta, >= 0"),
        OptionSpec::value("k", &["seabo.k"], ValueType::Count, "distance to the k-th nearest expert transition"),
        OptionSpec::value(
            "mode",
            &["seabo.mode"],
            ValueType::Choice(&KeyMode::NAMES),
            "key layout: sas = (s, a, s'), sa = (s, a), ss = (s, s')",
        ),
        OptionSpec::value("metric", &["seabo.metric"], ValueType::Choice(&Metric::NAMES), "distance"),
        OptionSpec::value("bias", &["seabo.bias"], ValueType::Number, "subtract bias * alpha from every reward"),
        OptionSpec::value(
            "backend",
            &["seabo.backend"],
            ValueType::Choice(&SearchBackend::NAMES),
            "search backend: auto, kdtree, balltree, brute or pca, all exact; or hnsw, approximate, for experts of a \
             whole dataset (never picked by auto; its hnsw_* fields come from the env spec, else the defaults)",
        ),
        OptionSpec::negated(
            "no_action_dim",
            &["seabo.divide_by_action_dim"],
            "do not divide the distance by the action dimension (the authors' --no_action_dim)",
        ),
    ];

    /// Checks value ranges: `alpha > 0`, `beta >= 0`, `k >= 1`, all finite; `hnsw_m` in 2..=256,
    /// `hnsw_ef_*` >= 1.
    pub fn validate(&self) -> Result<()> {
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(SeaboError::InvalidConfig(format!("alpha must be a finite number > 0, got {}", self.alpha)));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(SeaboError::InvalidConfig(format!("beta must be a finite number >= 0, got {}", self.beta)));
        }
        if !self.bias.is_finite() {
            return Err(SeaboError::InvalidConfig(format!("bias must be finite, got {}", self.bias)));
        }
        if self.k == 0 {
            return Err(SeaboError::InvalidConfig("k must be >= 1 (1 = nearest neighbour)".into()));
        }
        if !(2..=256).contains(&self.hnsw_m) {
            return Err(SeaboError::InvalidConfig(format!("hnsw_m must be between 2 and 256, got {}", self.hnsw_m)));
        }
        if self.hnsw_ef_construction == 0 || self.hnsw_ef_search == 0 {
            return Err(SeaboError::InvalidConfig("hnsw_ef_construction and hnsw_ef_search must be >= 1".into()));
        }
        Ok(())
    }

    /// Turns a distance into a reward with this config's squashing.
    #[inline]
    pub fn squash(&self, distance: f64, action_dim: usize) -> f64 {
        let scale = if self.divide_by_action_dim { action_dim.max(1) as f64 } else { 1.0 };
        self.alpha * (-self.beta * distance / scale).exp() - self.bias * self.alpha
    }
}

impl std::fmt::Display for KeyMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            KeyMode::Sas => "sas",
            KeyMode::Sa => "sa",
            KeyMode::Ss => "ss",
        })
    }
}

impl KeyMode {
    /// Every key layout's name, as config files and the command line spell it.
    pub const NAMES: [&'static str; 3] = ["sas", "sa", "ss"];
}

impl Metric {
    /// Every distance's name (`l2`, `l1` and `cityblock` are read as aliases).
    pub const NAMES: [&'static str; 3] = ["euclidean", "manhattan", "cosine"];
}

impl SearchBackend {
    /// Every search backend's name.
    pub const NAMES: [&'static str; 6] = ["auto", "kdtree", "balltree", "brute", "pca", "hnsw"];
}

impl std::str::FromStr for KeyMode {
    type Err = SeaboError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "sas" => Ok(KeyMode::Sas),
            "sa" => Ok(KeyMode::Sa),
            "ss" => Ok(KeyMode::Ss),
            _ => Err(SeaboError::InvalidConfig(format!(
                "unknown mode {s:?}: expected one of {}",
                Self::NAMES.join(", ")
            ))),
        }
    }
}

impl std::str::FromStr for Metric {
    type Err = SeaboError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "euclidean" | "l2" => Ok(Metric::Euclidean),
            "manhattan" | "l1" | "cityblock" => Ok(Metric::Manhattan),
            "cosine" => Ok(Metric::Cosine),
            _ => Err(SeaboError::InvalidConfig(format!(
                "unknown metric {s:?}: expected one of {}",
                Self::NAMES.join(", ")
            ))),
        }
    }
}

impl std::str::FromStr for SearchBackend {
    type Err = SeaboError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(SearchBackend::Auto),
            "kdtree" | "kd-tree" | "kiddo" => Ok(SearchBackend::Kdtree),
            "balltree" | "ball-tree" | "ball_tree" => Ok(SearchBackend::Balltree),
            "brute" | "brute-force" | "bruteforce" => Ok(SearchBackend::Brute),
            "pca" => Ok(SearchBackend::Pca),
            "hnsw" => Ok(SearchBackend::Hnsw),
            _ => Err(SeaboError::InvalidConfig(format!(
                "unknown backend {s:?}: expected one of {} (all exact but hnsw)",
                Self::NAMES.join(", ")
            ))),
        }
    }
}

impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Metric::Euclidean => "euclidean",
            Metric::Manhattan => "manhattan",
            Metric::Cosine => "cosine",
        })
    }
}

impl std::fmt::Display for SearchBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SearchBackend::Auto => "auto",
            SearchBackend::Kdtree => "kdtree",
            SearchBackend::Balltree => "balltree",
            SearchBackend::Brute => "brute",
            SearchBackend::Pca => "pca",
            SearchBackend::Hnsw => "hnsw",
        })
    }
}

/// Config files and keywords read these enums as their command line does (any case, the
/// aliases), so that a bad name gets the same error everywhere.
macro_rules! from_string {
    ($($t:ty),*) => {$(
        impl TryFrom<String> for $t {
            type Error = SeaboError;
            fn try_from(s: String) -> Result<Self> {
                s.parse()
            }
        }
    )*};
}
from_string!(KeyMode, Metric, SearchBackend);
