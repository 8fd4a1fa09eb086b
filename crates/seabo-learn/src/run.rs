//! The run pipeline: a typed [`RunRequest`] (dataset, reward source, learner and its config,
//! evaluation, run directory) in, a run directory out. `seabo train` maps its flags to a
//! [`RunSpec`], `seabo.train(...)` its keywords; [`RunSpec::resolve`] builds the request once,
//! and [`run`] loads the data, computes the rewards (one SEABO index per run), builds the
//! evaluator from the dataset's own environment spec and trains.
//!
//! A run directory holds `run.json` (the [`RunRecord`]: version, the full request, status,
//! wall time; `--resume` reads it), `metrics.jsonl` (losses and every evaluation's
//! per-episode returns) and `checkpoint.safetensors`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use seabo_data::{
    D4rlOptions, Dataset, DatasetLabels, ExpertSelect, KeyLeaves, LabelSource, PreparedLabelling, Progress,
};
use serde::{Deserialize, Serialize};

use crate::config::{Algo, TrainConfig};
use crate::dataset::{OfflineDataset, RewardMap, RewardScaling};
use crate::error::{io_err, LearnError, Result};
use crate::eval::Evaluator;
pub use crate::eval::{EnvRecipe, LEARNING_CURVE_FILE};
use crate::labellers::RunLabeller;
use crate::learner::LearnerData;
use crate::overlay::{merge, Merged, Setting};
use crate::train::{EvalRecord, TrainOptions};

/// The run record's file name.
pub const RUN_FILE: &str = "run.json";

/// The dataset of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetRef {
    /// A Minari id (under `$MINARI_DATASETS_PATH`), a dataset folder, or a D4RL `.hdf5` file.
    pub source: String,
    /// Gymnasium id of a D4RL file's environment (also the evaluation env, overriding the
    /// dataset's spec).
    pub env_id: Option<String>,
    /// For D4RL files without `timeouts`: end episodes after this many steps.
    pub max_episode_steps: Option<usize>,
}

impl DatasetRef {
    fn d4rl(&self) -> D4rlOptions {
        D4rlOptions { env_id: self.env_id.clone(), max_episode_steps: self.max_episode_steps }
    }
}

/// The expert SEABO searches against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertRef {
    /// Another dataset (id, path or D4RL file), or `None` for the dataset's own episodes.
    pub dataset: Option<String>,
    /// Which of its episodes.
    pub episodes: ExpertSelect,
}

impl ExpertRef {
    fn spec(&self) -> seabo_data::ExpertSpec {
        seabo_data::ExpertSpec { dataset: self.dataset.clone(), select: self.episodes.clone() }
    }
    fn describe(&self) -> String {
        let of = self.dataset.as_deref().unwrap_or("the dataset itself");
        match &self.episodes {
            ExpertSelect::Best(1) => format!("best episode of {of}"),
            ExpertSelect::Best(n) => format!("best {n} episodes of {of}"),
            ExpertSelect::BestNearOrigin(1) => format!("best episode near the origin of {of}"),
            ExpertSelect::BestNearOrigin(n) => format!("best {n} episodes near the origin of {of}"),
            ExpertSelect::Ids(ids) => format!("episodes {ids:?} of {of}"),
        }
    }
}

/// Where the training rewards come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Rewards {
    /// The dataset's own rewards.
    Dataset,
    /// Rewards from an expert by a labeller (SEABO, OTR, PWIL, UDS: the seabo-core kernels;
    /// ORIL: trained here), computed in-process. In `run.json`: `kind = "seabo"` (the name of
    /// every expert-labelled source, whatever the labeller) and the labeller as `config`
    /// (`{"name": "otr", ...}`; a bare SEABO config in runs of an earlier seabo).
    #[serde(rename = "seabo")]
    Expert {
        /// The expert.
        expert: ExpertRef,
        /// The labeller and its configuration.
        #[serde(rename = "config")]
        labeller: RunLabeller,
        /// The observation leaves of the key (Dict / Tuple observations).
        #[serde(default, with = "key_leaves_text")]
        key_leaves: KeyLeaves,
    },
    /// No rewards (behaviour cloning).
    None,
    /// No rewards, and an expert's demonstrations beside the data (DemoDICE): the expert's
    /// episodes are added to the data (unless they come from it) and marked.
    Demonstrations {
        /// The expert.
        expert: ExpertRef,
    },
}

/// [`KeyLeaves`] in `run.json`: as its text (`auto`, `all`, `observation,achieved_goal`).
mod key_leaves_text {
    use seabo_data::KeyLeaves;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(k: &KeyLeaves, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&k.to_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<KeyLeaves, D::Error> {
        crate::overlay::key_leaves_from(&serde_json::Value::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

/// A fully resolved run: everything [`run`] needs, and what `run.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRequest {
    /// The dataset.
    pub dataset: DatasetRef,
    /// The reward source.
    pub rewards: Rewards,
    /// The learner, its hyper-parameters, evaluation and logging.
    pub config: TrainConfig,
    /// Evaluate in the dataset's Gymnasium environment.
    pub evaluate: bool,
    /// The run directory.
    pub run_dir: PathBuf,
}

impl RunRequest {
    /// "IQL + SEABO (best episode of D)", "IQL on true rewards", "BC", "10%-BC": for titles and
    /// summaries.
    pub fn label(&self) -> String {
        let algo = self.config.algo.display_name();
        match &self.rewards {
            Rewards::Dataset => format!("{algo} on true rewards"),
            Rewards::Expert { expert, labeller, .. } => {
                format!("{algo} + {} ({})", labeller.display_name(), expert.describe())
            }
            Rewards::None if self.config.bc.top_fraction < 1.0 => {
                format!("{}%-{algo}", (1e4 * self.config.bc.top_fraction).round() / 100.0)
            }
            Rewards::None => algo.to_string(),
            Rewards::Demonstrations { expert } => format!("{algo} ({})", expert.describe()),
        }
    }
}

/// The raw options of a run, as a caller gives them (flags, keywords); [`RunSpec::resolve`]
/// fills in the defaults once.
#[derive(Clone, Debug, Default)]
pub struct RunSpec {
    /// The dataset.
    pub dataset: DatasetRef,
    /// The run directory.
    pub run_dir: PathBuf,
    /// SEABO's expert: a dataset, `"self"`, or `None` for the dataset's rewards (BC: none).
    pub expert: Option<String>,
    /// The best N expert episodes [default: 1].
    pub expert_episodes: Option<usize>,
    /// These expert episode ids.
    pub expert_ids: Option<Vec<usize>>,
    /// How the best expert episodes are ranked [default: the dataset environment's spec, else
    /// by return].
    pub expert_rule: Option<seabo_data::ExpertRule>,
    /// A learner preset ([`crate::presets`]), applied first.
    pub preset: Option<String>,
    /// A TOML file of `TrainConfig` fields, applied after the preset.
    pub config_file: Option<PathBuf>,
    /// Options and `--set` paths, applied last ([`crate::overlay`]).
    pub settings: Vec<Setting>,
    /// Do not evaluate.
    pub no_eval: bool,
}

impl RunSpec {
    /// The run request: the train config from its defaults, the preset, the config file and
    /// the settings, in that order; the SEABO config from the dataset environment's spec
    /// (`envs/*.toml`) and the settings. Reads the dataset's metadata only.
    pub fn resolve(&self) -> Result<RunRequest> {
        if self.expert.is_none()
            && (self.expert_episodes.is_some() || self.expert_ids.is_some() || self.expert_rule.is_some())
        {
            return Err(LearnError::Config(
                "expert_episodes, expert_ids and expert_rule need an expert (a dataset id, a path, or \"self\")".into(),
            ));
        }
        if self.expert_episodes.is_some() && self.expert_ids.is_some() {
            return Err(LearnError::Config("give expert_episodes or expert_ids, not both".into()));
        }
        let mut base = match &self.preset {
            Some(name) => crate::presets::apply(name, &TrainConfig::default())?,
            None => TrainConfig::default(),
        };
        if let Some(path) = &self.config_file {
            base = crate::presets::overlay_toml_file(&base, path)?;
        }
        let env = seabo_data::recorded_env_spec(&self.dataset.source, self.dataset.env_id.as_deref()).map_err(|e| {
            match e {
                // a broken embedded spec stays a config error (a ValueError in Python)
                seabo_data::DataError::EnvSpec(e) => LearnError::Config(e.to_string()),
                e => e.into(),
            }
        })?;
        let env_rule = env.as_ref().map(|s| s.expert_rule).unwrap_or_default();
        let seabo_base = env.map(|s| s.seabo).unwrap_or_default();
        let Merged { train: config, labeller, key_leaves } =
            merge(&base, &seabo_base, &self.settings, self.expert.is_some())?;
        if self.expert.is_none() && labeller.name() != "seabo" {
            return Err(LearnError::Config(format!(
                "labeller {} labels rewards from an expert: give one (a dataset id, a path, or \"self\")",
                labeller.name()
            )));
        }
        let expert = self.expert.as_ref().map(|e| ExpertRef {
            dataset: (e != "self").then(|| e.clone()),
            episodes: ExpertSelect::from_flags(
                self.expert_ids.clone(),
                self.expert_episodes,
                self.expert_rule.unwrap_or(env_rule),
            ),
        });
        let algo = config.algo.name();
        let rewards = match (expert, config.algo.entry().data) {
            (Some(_), LearnerData::Transitions) => {
                return Err(LearnError::Config(format!("algo {algo} trains on no rewards: leave out the expert")))
            }
            (None, LearnerData::Transitions) => Rewards::None,
            (None, LearnerData::Demonstrations) => {
                return Err(LearnError::Config(format!(
                "algo {algo} imitates an expert's demonstrations: give an expert (a dataset id, a path, or \"self\")"
            )))
            }
            (Some(_), LearnerData::Demonstrations) if labeller.name() != "seabo" => {
                return Err(LearnError::Config(format!(
                    "algo {algo} learns from the expert's demonstrations, not from rewards: leave out the labeller {}",
                    labeller.name()
                )))
            }
            (Some(expert), LearnerData::Demonstrations) => Rewards::Demonstrations { expert },
            (None, LearnerData::Rewards) => Rewards::Dataset,
            (Some(expert), LearnerData::Rewards) => Rewards::Expert { expert, labeller, key_leaves },
        };
        Ok(RunRequest {
            dataset: self.dataset.clone(),
            rewards,
            config,
            evaluate: !self.no_eval,
            run_dir: self.run_dir.clone(),
        })
    }
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunStatus {
    /// Training (or killed while training: the checkpoint tells where to resume).
    Running,
    /// Stopped on request; resume continues it.
    Interrupted,
    /// All steps done.
    Finished,
}

/// What `run.json` holds: one record of a run, which resume reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The seabo version that wrote it.
    pub seabo_version: String,
    /// The full resolved request.
    pub request: RunRequest,
    /// A human name of the run ("IQL + SEABO (best episode of ...)").
    pub label: String,
    /// Where it stands.
    pub status: RunStatus,
    /// Gradient steps taken.
    pub step: u64,
    /// Wall time of all calls so far, seconds.
    pub wall_time_s: f64,
    /// The environment the policy is evaluated in (Gymnasium id).
    pub env_id: String,
    /// How that environment is built (the dataset's recorded env spec, or an id).
    pub eval_env: Option<EnvRecipe>,
    /// Observation width (flattened).
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Reference returns of normalised scores, from the dataset's metadata.
    pub ref_min_score: Option<f64>,
    /// Reference returns of normalised scores, from the dataset's metadata.
    pub ref_max_score: Option<f64>,
    /// Where those reference returns come from: `"dataset"` (its metadata), `"seabo reference
    /// table (<source>)"` (the env spec's `[reference]`), or none: the scores are raw returns.
    #[serde(default)]
    pub score_reference: Option<String>,
    /// The expert's episodes, when the run has one (a labeller's, or demonstrations).
    pub expert: Option<seabo_data::ExpertInfo>,
    /// The observation leaves SEABO's key used (in flatten order), when the rewards are
    /// SEABO's and the observations a Dict or Tuple.
    #[serde(default)]
    pub key_leaves: Option<Vec<String>>,
    /// The last evaluation, if any.
    pub last_eval: Option<EvalRecord>,
    /// The machines the run ran on, in order: one entry, and one more for each resume on a
    /// machine (CPU, SIMD path, threads, package versions) unlike the one before.
    #[serde(default)]
    pub machines: Vec<crate::machine::MachineInfo>,
}

impl RunRecord {
    /// Reads `run_dir/run.json`.
    pub fn load(run_dir: &Path) -> Result<Self> {
        read_record(run_dir, RUN_FILE, "is not a seabo run directory")
    }

    /// Writes `run_dir/run.json` atomically.
    pub fn save(&self) -> Result<()> {
        write_record(&self.request.run_dir, RUN_FILE, self)
    }
}

/// Reads the JSON record `dir/file`; a missing one is a config error saying `dir` `what`.
pub(crate) fn read_record<T: serde::de::DeserializeOwned>(dir: &Path, file: &str, what: &str) -> Result<T> {
    let p = dir.join(file);
    let text = std::fs::read_to_string(&p).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            LearnError::Config(format!("{} {what}: it has no {file}", dir.display()))
        } else {
            LearnError::Io { context: format!("reading {}", p.display()), source: e }
        }
    })?;
    serde_json::from_str(&text).map_err(|e| LearnError::Format(format!("{}: {e}", p.display())))
}

/// Writes `record` as pretty JSON to `dir/file` through a temporary file and a rename.
pub(crate) fn write_record<T: Serialize>(dir: &Path, file: &str, record: &T) -> Result<()> {
    let p = dir.join(file);
    let tmp = dir.join(format!(".{file}.tmp"));
    let text = serde_json::to_string_pretty(record).map_err(|e| LearnError::Format(e.to_string()))?;
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, &p))
        .map_err(io_err(format!("writing {}", p.display())))
}

/// Converts a seabo-data dataset to the learners' flat transitions.
pub fn to_offline(ds: &Dataset, env_id: &str) -> OfflineDataset {
    let (observations, actions, next_observations) = ds.all_transitions();
    let mut rewards = Vec::new();
    let mut terminations = Vec::new();
    let mut truncations = Vec::new();
    for e in &ds.episodes {
        rewards.extend_from_slice(&e.rewards);
        terminations.extend_from_slice(&e.terminations);
        let mut t = e.truncations.clone();
        // An episode cut without either flag (e.g. the end of a file) still ends here.
        if let (Some(last), Some(&term)) = (t.last_mut(), e.terminations.last()) {
            *last = *last || !term;
        }
        truncations.extend(t);
    }
    let reference = dataset_reference(ds, env_id);
    OfflineDataset {
        env_id: env_id.to_string(),
        obs_dim: ds.obs_dim(),
        action_dim: ds.action_dim(),
        observations,
        actions,
        rewards,
        next_observations,
        terminations,
        truncations,
        ref_min_score: reference.as_ref().map(|r| r.min),
        ref_max_score: reference.as_ref().map(|r| r.max),
        action_bounds: ds.action_space.bounds(),
        demonstrations: Vec::new(),
    }
}

/// The reference returns of a run's normalised scores, and where they come from.
#[derive(Clone, Debug, PartialEq)]
pub struct ScoreReference {
    /// The return scored 0 (a random policy's).
    pub min: f64,
    /// The return scored 100 (an expert's).
    pub max: f64,
    /// `"dataset"`, or `"seabo reference table (<source>)"`.
    pub source: String,
}

/// The reference returns for a dataset whose metadata holds `own` (`ref_min_score`,
/// `ref_max_score`), recorded in `env_id`: its own when it has both, else the reference table of
/// the env spec wrapping `env_id` (`envs/*.toml`), else none (scores stay raw returns).
pub fn score_reference(own: (Option<f64>, Option<f64>), env_id: &str) -> Option<ScoreReference> {
    if let (Some(min), Some(max)) = own {
        return Some(ScoreReference { min, max, source: "dataset".into() });
    }
    // the specs are embedded at build time and checked by seabo-envs' tests
    let r = seabo_envs::reference_for(env_id).ok().flatten()?;
    Some(ScoreReference { min: r.random, max: r.expert, source: format!("seabo reference table ({})", r.source) })
}

/// [`score_reference`] of dataset `ds`, recorded in `env_id`.
pub fn dataset_reference(ds: &Dataset, env_id: &str) -> Option<ScoreReference> {
    let num = |k: &str| ds.metadata.get(k).and_then(|v| v.as_f64());
    score_reference((num("ref_min_score"), num("ref_max_score")), env_id)
}

/// How [`run`] reports and stops.
#[derive(Clone, Debug, Default)]
pub struct RunHooks {
    /// Progress bars on stderr.
    pub progress: bool,
    /// Polled every step: `true` stops the run with a checkpoint (and the error
    /// [`seabo_data::DataError::Interrupted`]).
    pub should_stop: Option<fn() -> bool>,
    /// Stop after this many steps as if killed (no checkpoint at the stop); for tests.
    pub stop_after: Option<u64>,
}

impl RunHooks {
    /// Hooks of an interactive run: progress bars when `progress`, and a stop (with a
    /// checkpoint) when the embedder asks for cancellation ([`seabo_data::atomic::check_cancel`]:
    /// Ctrl-C in the binary, Python's signal handling in the bindings).
    pub fn interruptible(progress: bool) -> Self {
        Self { progress, should_stop: Some(|| seabo_data::atomic::check_cancel().is_err()), stop_after: None }
    }
}

/// What a training call did, offline ([`RunReport`]) or online
/// ([`crate::finetune::FinetuneReport`]).
#[derive(Clone, Debug, Serialize)]
pub struct CallSummary {
    /// "IQL + SEABO (...)", as in the record.
    pub label: String,
    /// Steps per second in this call (gradient steps offline, environment steps online).
    pub steps_per_second: f64,
    /// The last evaluation, if any.
    pub last_eval: Option<EvalRecord>,
    /// The learning-curve PNG, when evaluated.
    pub learning_curve: Option<PathBuf>,
}

/// What a run call did.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Gradient steps taken in total.
    pub steps: u64,
    /// The label, speed, last evaluation and learning curve.
    #[serde(flatten)]
    pub summary: CallSummary,
}

/// The training data of a request: transitions, rewards (scaled), expert info, and the
/// evaluation env.
pub struct RunData {
    /// Transitions with the dataset's rewards.
    pub data: OfflineDataset,
    /// The training rewards (scaled as the config says; zeros for BC).
    pub rewards: Vec<f64>,
    /// The scaling that made them, fixed by this data (fine-tuning scales new rewards so).
    pub reward_map: RewardMap,
    /// The expert, when the run has one (a labeller's, or demonstrations).
    pub expert: Option<seabo_data::ExpertInfo>,
    /// The expert's transitions `(s, a, s')` (flattened observations), for expert rewards.
    pub expert_transitions: Option<(Vec<f64>, Vec<f64>, Vec<f64>)>,
    /// The observation leaves of SEABO's key, for SEABO rewards on Dict / Tuple observations.
    pub key_leaves: Option<Vec<String>>,
    /// The evaluation environment, if the dataset names one.
    pub env: Option<EnvRecipe>,
    /// Where the normalised scores' reference returns come from ([`ScoreReference::source`]).
    pub score_reference: Option<String>,
}

/// Loads the data of `req` and computes its rewards (the SEABO index is built once).
pub fn load_data(req: &RunRequest, progress: &Progress) -> Result<RunData> {
    let d4rl = req.dataset.d4rl();
    let mut ds = seabo_data::load(&req.dataset.source, &d4rl, progress)?;
    if req.config.algo == Algo::Bc && req.config.bc.top_fraction < 1.0 {
        ds = top_episodes(ds, req.config.bc.top_fraction)?;
    }
    let env = EnvRecipe::of_dataset(&ds, req.dataset.env_id.as_deref());
    let env_id = env.as_ref().map(EnvRecipe::id).unwrap_or_default();
    let (data, raw, scaling, expert, key_leaves) = match &req.rewards {
        Rewards::Dataset | Rewards::None => {
            let data = to_offline(&ds, &env_id);
            data.validate()?;
            let (raw, scaling) = match req.rewards {
                Rewards::None => (vec![0.0; data.len()], RewardScaling::None),
                _ => (data.rewards.clone(), req.config.reward_scaling(None)),
            };
            (data, raw, scaling, None, None)
        }
        Rewards::Expert { expert, labeller, key_leaves } => {
            let labels = labelled_rewards(&mut ds, expert, labeller, key_leaves, &d4rl, req.config.seed, progress)?;
            let data = to_offline(&ds, &env_id);
            data.validate()?;
            let leaves = Some(labels.key_leaves).filter(|l| l.iter().any(|n| !n.is_empty()));
            let expert = Some((labels.expert, labels.expert_transitions));
            (data, labels.rewards, req.config.reward_scaling(Some(labeller.name())), expert, leaves)
        }
        Rewards::Demonstrations { expert } => {
            let (data, info, transitions) = with_demonstrations(&mut ds, expert, &d4rl, &env_id, progress)?;
            let raw = vec![0.0; data.len()];
            (data, raw, RewardScaling::None, Some((info, transitions)), None)
        }
    };
    let reward_map = RewardMap::of(&raw, &data, scaling)?;
    let rewards = raw.iter().map(|&r| reward_map.apply(r)).collect();
    let (expert, expert_transitions) = expert.map_or((None, None), |(i, t)| (Some(i), Some(t)));
    let score_reference = dataset_reference(&ds, &env_id).map(|r| r.source);
    Ok(RunData { data, rewards, reward_map, expert, expert_transitions, key_leaves, env, score_reference })
}

/// The labels by `labeller` of every transition of `ds` against `expert`, through seabo-data's
/// relabel pipeline (ORIL trained from `seed`); UDS's expert transitions are appended to `ds`
/// (at their reward, which ends the rewards).
fn labelled_rewards(
    ds: &mut Dataset,
    expert: &ExpertRef,
    labeller: &RunLabeller,
    key_leaves: &KeyLeaves,
    d4rl: &D4rlOptions,
    seed: u64,
    progress: &Progress,
) -> Result<DatasetLabels> {
    let spec = labeller.spec(seed)?;
    let source = LabelSource::Loaded(&*ds);
    let prepared = PreparedLabelling::prepare(source, &expert.spec(), &spec, key_leaves, d4rl, progress)?;
    Ok(prepared.label_dataset(ds, progress)?)
}

/// The training data of `ds` with the demonstrations of `expert` marked
/// ([`OfflineDataset::demonstrations`]): the expert's episodes, added after `ds`'s unless they
/// are `ds`'s own; and what the run records of the expert, and its transitions.
fn with_demonstrations(
    ds: &mut Dataset,
    expert: &ExpertRef,
    d4rl: &D4rlOptions,
    env_id: &str,
    progress: &Progress,
) -> Result<(OfflineDataset, seabo_data::ExpertInfo, (Vec<f64>, Vec<f64>, Vec<f64>))> {
    let (episodes, info) = seabo_data::choose_demonstrations(ds, &expert.spec(), d4rl, progress)?;
    let transitions = seabo_data::transitions_of(episodes.iter(), ds.obs_dim());
    if !info.from_self {
        let first_id = ds.episodes.len();
        ds.episodes.extend(episodes.into_iter().enumerate().map(|(k, mut e)| {
            e.id = first_id + k;
            e
        }));
    }
    let mut start = 0;
    let mut demonstrations = Vec::new();
    for (k, e) in ds.episodes.iter().enumerate() {
        let chosen = if info.from_self {
            info.episode_ids.contains(&e.id)
        } else {
            k >= ds.episodes.len() - info.episode_ids.len()
        };
        if chosen && e.steps() > 0 {
            demonstrations.push(start..start + e.steps());
        }
        start += e.steps();
    }
    let mut data = to_offline(ds, env_id);
    data.demonstrations = demonstrations;
    data.validate()?;
    Ok((data, info, transitions))
}

/// `ds` with only its `ceil(fraction * episodes)` highest-return episodes (ties: lower id
/// first), in their order in `ds`: the data of "%BC" (`bc.top_fraction`).
pub fn top_episodes(mut ds: Dataset, fraction: f64) -> Result<Dataset> {
    let n = ((fraction * ds.episodes.len() as f64).ceil() as usize).clamp(1, ds.episodes.len().max(1));
    let mut keep = seabo_data::expert::best_episodes(&ds, n)?; // positions in ds.episodes
    keep.sort_unstable();
    let mut position = 0;
    ds.episodes.retain(|_| {
        position += 1;
        keep.binary_search(&(position - 1)).is_ok()
    });
    Ok(ds)
}

/// Starts (or with `resume`, continues) the run of `req`; see the module doc.
pub fn run(req: &RunRequest, resume: bool, hooks: &RunHooks) -> Result<RunReport> {
    let t0 = Instant::now();
    let progress = if hooks.progress { Progress::stderr() } else { Progress::hidden() };
    let run_dir = &req.run_dir;
    let previous = if resume { Some(RunRecord::load(run_dir)?) } else { None };
    if !resume && run_dir.join(RUN_FILE).exists() {
        return Err(LearnError::RunExists(run_dir.clone()));
    }
    let loaded = load_data(req, &progress)?;
    if hooks.progress {
        if let Some(info) = &loaded.expert {
            eprintln!(
                "expert: episode(s) {:?} of {} ({} transitions)",
                info.episode_ids, info.dataset_id, info.transitions
            );
        }
    }
    let mut evaluator = if req.evaluate { Some(make_evaluator(req, &loaded)?) } else { None };
    std::fs::create_dir_all(run_dir).map_err(io_err(format!("creating {}", run_dir.display())))?;
    // before run.json: a logger that cannot start (tensorboardX missing) leaves no run behind
    let mut logger = make_logger(req)?;
    let mut record = RunRecord {
        seabo_version: env!("CARGO_PKG_VERSION").to_string(),
        request: req.clone(),
        label: req.label(),
        status: RunStatus::Running,
        step: previous.as_ref().map_or(0, |p| p.step),
        wall_time_s: previous.as_ref().map_or(0.0, |p| p.wall_time_s),
        env_id: loaded.data.env_id.clone(),
        eval_env: loaded.env.clone(),
        obs_dim: loaded.data.obs_dim,
        action_dim: loaded.data.action_dim,
        ref_min_score: loaded.data.ref_min_score,
        ref_max_score: loaded.data.ref_max_score,
        score_reference: loaded.score_reference.clone(),
        expert: loaded.expert.clone(),
        key_leaves: loaded.key_leaves.clone(),
        last_eval: previous.as_ref().and_then(|p| p.last_eval.clone()),
        machines: previous.as_ref().map_or_else(Vec::new, |p| p.machines.clone()),
    };
    crate::machine::MachineInfo::detect().append_to(&mut record.machines);
    record.save()?;
    let wall_before = record.wall_time_s;
    let options =
        TrainOptions { resume, progress: hooks.progress, stop_after: hooks.stop_after, should_stop: hooks.should_stop };
    let result = crate::train::train(
        &loaded.data,
        &loaded.rewards,
        req.config.clone(),
        run_dir,
        evaluator.as_mut().map(|e| e.as_mut() as &mut dyn Evaluator),
        logger.as_mut().map(|l| l.as_mut() as &mut dyn crate::train::ScalarLogger),
        &options,
    );
    record.wall_time_s = wall_before + t0.elapsed().as_secs_f64();
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            if e.is_interrupted() {
                record.status = RunStatus::Interrupted;
                if let Ok(c) = crate::checkpoint::load(&run_dir.join(crate::checkpoint::CHECKPOINT_FILE)) {
                    record.step = c.header.step;
                }
                record.save()?;
            }
            return Err(e);
        }
    };
    record.status = if summary.steps >= req.config.steps { RunStatus::Finished } else { RunStatus::Running };
    record.step = summary.steps;
    if summary.last_eval.is_some() {
        record.last_eval = summary.last_eval.clone();
    }
    record.save()?;
    let learning_curve = if evaluator.is_some() { plot(run_dir, &record.label) } else { None };
    let call = CallSummary {
        label: record.label,
        steps_per_second: summary.steps_per_second,
        last_eval: record.last_eval,
        learning_curve,
    };
    Ok(RunReport { run_dir: run_dir.clone(), steps: summary.steps, summary: call })
}

/// The request of the run stored in `run_dir` (its `run.json`), pointed at `run_dir` (the
/// folder may have moved since).
pub fn resume_request(run_dir: &Path) -> Result<RunRequest> {
    let mut req = RunRecord::load(run_dir)?.request;
    req.run_dir = run_dir.to_path_buf();
    Ok(req)
}

/// Continues the run stored in `run_dir` (its `run.json` request).
pub fn resume(run_dir: &Path, hooks: &RunHooks) -> Result<RunReport> {
    run(&resume_request(run_dir)?, true, hooks)
}

/// The learning curve of `run_dir`'s evaluations (a warning instead when it cannot be drawn).
#[cfg(feature = "python")]
pub(crate) fn plot(run_dir: &Path, title: &str) -> Option<PathBuf> {
    crate::gym::plot_learning_curve(run_dir, title).unwrap_or_else(|e| {
        eprintln!("warning: no learning curve: {e}");
        None
    })
}

#[cfg(not(feature = "python"))]
pub(crate) fn plot(_run_dir: &Path, _title: &str) -> Option<PathBuf> {
    None
}

/// The TensorBoard / Weights & Biases logger the config asks for, if any.
#[cfg(feature = "python")]
fn make_logger(req: &RunRequest) -> Result<Option<Box<dyn crate::train::ScalarLogger>>> {
    let c = &req.config;
    if !c.tensorboard && c.wandb.is_none() {
        return Ok(None);
    }
    // W&B's run name: what ran, on what, with which seed (a sweep's runs are all `seedN` folders)
    let name = format!("{} on {}, seed {}", req.label(), req.dataset.source, c.seed);
    let config = serde_json::to_string(&req).map_err(|e| LearnError::Format(e.to_string()))?;
    Ok(Some(Box::new(crate::gym::PyLogger::new(&req.run_dir, c.tensorboard, c.wandb.as_deref(), &name, &config)?)))
}

#[cfg(not(feature = "python"))]
fn make_logger(req: &RunRequest) -> Result<Option<Box<dyn crate::train::ScalarLogger>>> {
    if req.config.tensorboard || req.config.wandb.is_some() {
        return Err(LearnError::Config("TensorBoard and W&B logging need the `python` feature of seabo-learn".into()));
    }
    Ok(None)
}

/// The evaluator of a run: its dataset's Gymnasium environment.
#[cfg(feature = "python")]
pub fn make_evaluator(req: &RunRequest, loaded: &RunData) -> Result<Box<dyn Evaluator>> {
    let Some(env) = &loaded.env else {
        return Err(LearnError::Eval(
            "the dataset names no environment (no env_spec in its metadata): pass --env-id, or --no-eval".into(),
        ));
    };
    let lockstep = req.config.eval.lockstep.unwrap_or(req.config.eval.episodes.max(1));
    Ok(Box::new(crate::gym::GymEvaluator::new(env, loaded.data.obs_dim, loaded.data.action_dim, lockstep)?))
}

/// The evaluator of a run (this build has no Python: evaluation is unavailable).
#[cfg(not(feature = "python"))]
pub fn make_evaluator(_req: &RunRequest, _loaded: &RunData) -> Result<Box<dyn Evaluator>> {
    Err(LearnError::Eval("this build of seabo-learn has no Python (feature `python`): pass --no-eval".into()))
}

/// Evaluates the checkpoint of the run in `run_dir` in its dataset's environment (or
/// `env_id`), `episodes` episodes from `seed`, with observation noise `obs_noise`.
#[cfg(feature = "python")]
pub fn evaluate(
    run_dir: &Path,
    episodes: usize,
    seed: u64,
    obs_noise: f64,
    lockstep: Option<usize>,
    env_id: Option<&str>,
) -> Result<EvalRecord> {
    if episodes == 0 {
        return Err(LearnError::Config("episodes must be at least 1".into()));
    }
    let record = RunRecord::load(run_dir)?;
    let env = match env_id {
        Some(id) => EnvRecipe::Id(id.to_string()),
        None => record
            .eval_env
            .clone()
            .ok_or_else(|| LearnError::Eval("the run's dataset names no environment: pass env_id (--env-id)".into()))?,
    };
    let mut ev =
        crate::gym::GymEvaluator::new(&env, record.obs_dim, record.action_dim, lockstep.unwrap_or(episodes.max(1)))?;
    crate::train::evaluate_run(run_dir, &mut ev, episodes, seed, obs_noise)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_table_is_used_only_where_a_dataset_has_no_scores_of_its_own() {
        let own = score_reference((Some(15.98), Some(3560.22)), "Hopper-v5").unwrap();
        assert_eq!((own.min, own.max, own.source.as_str()), (15.98, 3560.22, "dataset"));
        let table = score_reference((None, None), "Hopper-v5").unwrap();
        assert_eq!((table.min, table.max), (-20.272305, 3234.3));
        assert!(table.source.starts_with("seabo reference table (D4RL"), "{}", table.source);
        // half a pair is no reference: the table's pair is used whole
        assert_eq!(score_reference((Some(1.0), None), "Hopper-v5").unwrap().max, 3234.3);
        assert_eq!(score_reference((None, None), "CartPole-v1"), None);
    }
}
