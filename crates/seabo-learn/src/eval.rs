//! The environment interfaces (an evaluator runs a batched policy for some episodes; an online
//! env takes one step at a time) and the recipe of the evaluation environment.

use seabo_data::Dataset;
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// The file name of the learning-curve plot a run with evaluations draws.
pub const LEARNING_CURVE_FILE: &str = "learning_curve.png";

/// What a policy sees at one step of the episodes running side by side.
#[derive(Clone, Copy, Debug)]
pub struct PolicyInput<'a> {
    /// `n x obs_dim` raw observations, one row per running episode.
    pub observations: &'a [f64],
    /// Each row's episode (its index among the evaluation's episodes): a new index starts an
    /// episode.
    pub episodes: &'a [usize],
    /// The reward each row's episode got at its previous step (0 at its first).
    pub rewards: &'a [f64],
}

/// A batched policy: a [`PolicyInput`] of `n` rows in, `n x action_dim` actions out.
pub type Policy<'a> = dyn Fn(&PolicyInput<'_>) -> Result<Vec<f64>> + 'a;

/// A policy that remembers the steps of each running episode ([`PolicyInput::episodes`]), as the
/// Decision Transformer acts on its history ([`crate::Learner::episode_policy`]).
pub trait EpisodePolicy {
    /// The actions of one step, `n x action_dim`.
    fn act(&mut self, input: &PolicyInput<'_>) -> Result<Vec<f64>>;
}

/// Runs a policy in an environment and reports the undiscounted return of each episode.
pub trait Evaluator {
    /// Runs `episodes` episodes seeded from `seed` (the Gymnasium evaluator: episode `i` from
    /// `seed + i`), possibly several side by side: the policy then gets one row per running
    /// episode, in slot order. A deterministic policy's returns do not depend on how many run
    /// at once; a noisy policy's do (its draws follow the rows).
    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, seed: u64) -> Result<Vec<f64>>;

    /// Whether each episode of the last [`Evaluator::evaluate`] reached its goal, for
    /// goal-reaching tasks (an env reporting `info["success"]` or `info["is_success"]`);
    /// `None` when the environment reports no success.
    fn successes(&self) -> Option<Vec<bool>> {
        None
    }
}

/// One step of an environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvStep {
    /// The next observation (flattened).
    pub observation: Vec<f64>,
    /// The reward the learner trains on (a SEABO env's: SEABO's).
    pub reward: f64,
    /// The environment's own reward, when the reward is another (a SEABO env's
    /// `info["env_reward"]`).
    pub true_reward: Option<f64>,
    /// The episode ended in a terminal state (not bootstrapped).
    pub terminated: bool,
    /// The episode was cut (a time limit).
    pub truncated: bool,
}

/// An environment stepped one transition at a time, as online fine-tuning does
/// ([`crate::finetune`]; Gymnasium through pyo3: `crate::gym::GymOnlineEnv`).
pub trait OnlineEnv {
    /// Observation width (flattened).
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// Starts an episode from `seed`; returns the first observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>>;
    /// Takes `action` (each value in `[-1, 1]`, mapped by the env onto its action bounds).
    fn step(&mut self, action: &[f64]) -> Result<EnvStep>;
}

/// Mean and (population) standard deviation of `xs`; the standard deviation is 0 for one
/// value, and the mean NaN for none.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, 0.0);
    }
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
    (m, v.sqrt())
}

/// How to build the evaluation environment: Gymnasium's own `EnvSpec` JSON (as Minari stores
/// `env_spec` / `eval_env_spec`, with kwargs, `max_episode_steps` and additional wrappers),
/// or a bare id.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvRecipe {
    /// `gymnasium.make(EnvSpec.from_json(...))`, as `MinariDataset.recover_environment` does.
    Spec(String),
    /// `gymnasium.make(id)`.
    Id(String),
}

impl EnvRecipe {
    /// The environment's id.
    pub fn id(&self) -> String {
        match self {
            EnvRecipe::Id(id) => id.clone(),
            EnvRecipe::Spec(json) => serde_json::from_str::<serde_json::Value>(json)
                .ok()
                .and_then(|v| v.get("id")?.as_str().map(str::to_string))
                .unwrap_or_default(),
        }
    }

    /// The evaluation env of `ds`: an explicit `env_id` wins; else the dataset's
    /// `eval_env_spec`, else its `env_spec`, as `recover_environment(eval_env=True)`.
    pub fn of_dataset(ds: &Dataset, env_id: Option<&str>) -> Option<Self> {
        if let Some(id) = env_id {
            return Some(EnvRecipe::Id(id.to_string()));
        }
        ["eval_env_spec", "env_spec"].iter().find_map(|k| match ds.metadata.get(*k)? {
            serde_json::Value::String(s) if !s.is_empty() => Some(EnvRecipe::Spec(s.clone())),
            v @ serde_json::Value::Object(_) => Some(EnvRecipe::Spec(v.to_string())),
            _ => None,
        })
    }
}
