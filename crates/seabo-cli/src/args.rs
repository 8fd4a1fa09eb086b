//! Argument groups shared by several subcommands.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use seabo_core::{Backend, KeyMode, Metric, SeaboConfig};
use seabo_data::{D4rlOptions, ExpertSelect, ExpertSpec, Progress};

/// The SEABO reward config (defaults: the paper's).
#[derive(Debug, Clone, Args)]
pub struct RewardArgs {
    /// Key layout: sas = (s, a, s'), sa = (s, a), ss = (s, s').
    #[arg(long, default_value = "sas", value_parser = parse_mode)]
    pub mode: KeyMode,
    /// Use the distance to the k-th nearest expert transition.
    #[arg(long, default_value_t = 1)]
    pub k: usize,
    /// Reward scale alpha (> 0).
    #[arg(long, default_value_t = 1.0)]
    pub alpha: f64,
    /// Squashing strength beta (>= 0).
    #[arg(long, default_value_t = 0.5)]
    pub beta: f64,
    /// Distance: euclidean, manhattan or cosine.
    #[arg(long, default_value = "euclidean", value_parser = parse_metric)]
    pub metric: Metric,
    /// Do not divide the distance by the action dimension (the authors' --no_action_dim).
    #[arg(long)]
    pub no_action_dim: bool,
    /// Subtract bias * alpha from every reward.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub bias: f64,
    /// Search backend: auto, kdtree or brute (all exact).
    #[arg(long, default_value = "auto", value_parser = parse_backend)]
    pub backend: Backend,
}

fn parse_mode(s: &str) -> Result<KeyMode, String> {
    s.parse().map_err(|e: seabo_core::SeaboError| e.to_string())
}
fn parse_metric(s: &str) -> Result<Metric, String> {
    s.parse().map_err(|e: seabo_core::SeaboError| e.to_string())
}
fn parse_backend(s: &str) -> Result<Backend, String> {
    s.parse().map_err(|e: seabo_core::SeaboError| e.to_string())
}

impl RewardArgs {
    /// The kernel config.
    pub fn config(&self) -> SeaboConfig {
        SeaboConfig {
            alpha: self.alpha,
            beta: self.beta,
            k: self.k,
            mode: self.mode,
            metric: self.metric,
            divide_by_action_dim: !self.no_action_dim,
            bias: self.bias,
            backend: self.backend,
        }
    }
}

/// Which expert episodes to search against.
#[derive(Debug, Clone, Args)]
pub struct ExpertArgs {
    /// Expert dataset (Minari id, path, or D4RL file), or "self" for the dataset's own best episodes.
    #[arg(long)]
    pub expert: Option<String>,
    /// Use the best N episodes (by return) of the expert [default: 1].
    #[arg(long, value_name = "N", conflicts_with = "expert_ids")]
    pub expert_episodes: Option<usize>,
    /// Use these expert episode ids, e.g. 0,5,7.
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub expert_ids: Option<Vec<usize>>,
}

impl ExpertArgs {
    /// The expert spec, or `None` when no --expert was given.
    pub fn spec(&self) -> Result<Option<ExpertSpec>> {
        let Some(e) = &self.expert else {
            if self.expert_episodes.is_some() || self.expert_ids.is_some() {
                bail!("--expert-episodes and --expert-ids need --expert (a dataset id, a path, or \"self\")");
            }
            return Ok(None);
        };
        let select = match (&self.expert_ids, self.expert_episodes) {
            (Some(ids), _) => ExpertSelect::Ids(ids.clone()),
            (None, Some(n)) => ExpertSelect::Best(n),
            (None, None) => ExpertSelect::Best(1),
        };
        let dataset = if e == "self" { None } else { Some(e.clone()) };
        Ok(Some(ExpertSpec { dataset, select }))
    }
}

/// Options for D4RL HDF5 inputs.
#[derive(Debug, Clone, Args)]
pub struct D4rlArgs {
    /// Gymnasium id of a D4RL input's environment (e.g. Hopper-v5): sets env_spec and reference scores.
    #[arg(long)]
    pub env_id: Option<String>,
    /// For D4RL files without `timeouts`: end episodes after this many steps.
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
}

impl D4rlArgs {
    /// The reader options.
    pub fn options(&self) -> D4rlOptions {
        D4rlOptions { env_id: self.env_id.clone(), max_episode_steps: self.max_episode_steps }
    }
}

/// Output control.
#[derive(Debug, Clone, Args)]
pub struct OutputArgs {
    /// Print one JSON object on stdout instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
}

impl OutputArgs {
    /// Progress bars unless quiet or JSON.
    pub fn progress(&self) -> Progress {
        if self.quiet || self.json {
            Progress::hidden()
        } else {
            Progress::stderr()
        }
    }
}

/// Where new datasets go.
#[derive(Debug, Clone, Args)]
pub struct RootArgs {
    /// Datasets folder for the output id [default: $MINARI_DATASETS_PATH or ~/.minari/datasets].
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}
