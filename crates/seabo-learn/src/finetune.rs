//! Offline-to-online fine-tuning: a run trained offline continues in an environment, as the IQL
//! authors' `train_finetune.py` and CORL's `finetune/iql.py` do it. The replay buffer starts as
//! the run's offline data (with the rewards it was trained on) and grows by the policy's own
//! transitions; each online step is one environment step (the learner's action plus its
//! exploration noise) and one gradient step on a minibatch drawn uniformly from the whole
//! buffer. Online rewards get the offline data's reward scaling ([`RewardMap`]).
//!
//! A fine-tuning folder holds `finetune.json` (the [`FinetuneRecord`]), `metrics.jsonl`
//! (`train` lines, an `episode` line per online episode with the reward trained on and the
//! true return, `eval` lines) and `checkpoint.safetensors` (the learner, the online
//! transitions `replay.*`, and the [`OnlineState`]).
//!
//! Checkpoints are taken at episode ends, where an environment's state is its reset seed
//! alone: a resumed fine-tuning replays from the last one and ends bit-identical to one never
//! stopped. Ctrl-C saves the state of the last episode end, so the episode under way is run
//! again on resume.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, Checkpoint, CheckpointHeader, OnlineState};
use crate::config::{FinetuneConfig, TrainConfig};
use crate::dataset::{normalized_score, OfflineDataset, RewardMap};
use crate::error::{io_err, LearnError, Result};
use crate::eval::{Evaluator, OnlineEnv};
use crate::learner::{Learner, OnlinePhase};
use crate::nets::host::{Batch, NamedArray};
use crate::train::{self, BatchNeeds, EvalRecord, LogWindow, TrainData, TrainOptions};

/// The prefix of the online transitions' arrays in a fine-tuning checkpoint.
pub const REPLAY_PREFIX: &str = "replay";

/// What a fine-tuning call did.
#[derive(Clone, Debug)]
pub struct FinetuneSummary {
    /// Online steps taken in total.
    pub online_steps: u64,
    /// Online steps (an env step and a gradient step each) per second in this call.
    pub steps_per_second: f64,
    /// Online episodes finished.
    pub episodes: u64,
    /// The last evaluation, if any.
    pub last_eval: Option<EvalRecord>,
}

/// The offline side of a fine-tuning: the run's data, the rewards it trained on and their
/// scaling, and its final checkpoint.
pub struct OfflineStart<'a> {
    /// The run's transitions.
    pub data: &'a OfflineDataset,
    /// The rewards it trained on (scaled).
    pub rewards: &'a [f64],
    /// Their scaling.
    pub reward_map: RewardMap,
    /// The run's checkpoint (where a fresh fine-tuning starts).
    pub checkpoint: &'a Checkpoint,
}

#[derive(Serialize)]
struct EpisodeLine {
    kind: &'static str,
    step: u64,
    episode: u64,
    length: u64,
    /// Undiscounted return of the reward trained on (before scaling).
    #[serde(rename = "return")]
    ret: f64,
    /// Undiscounted return of the environment's own reward.
    true_return: f64,
    normalized: Option<f64>,
}

/// The state at an episode end, which a checkpoint stores.
struct Snapshot {
    arrays: Vec<NamedArray>,
    learner_step: u64,
    online_step: u64,
    episodes: u64,
    buffer_len: usize,
    sampler_word_pos: u128,
    explore_word_pos: u128,
    window: LogWindow,
}

/// A fine-tuning under way.
struct Online<'a> {
    offline: &'a OfflineStart<'a>,
    cfg: FinetuneConfig,
    train_cfg: TrainConfig,
    phase: OnlinePhase,
    learner: Box<dyn Learner>,
    buffer: TrainData,
    sampler: ChaCha8Rng,
    explore: ChaCha8Rng,
    window: LogWindow,
    online_step: u64,
    episodes: u64,
    ckpt_path: PathBuf,
}

/// The learner of `c` switched to its online rule for `phase`, or an error naming the algorithm.
fn online_learner(c: &Checkpoint, phase: &OnlinePhase) -> Result<Box<dyn Learner>> {
    let mut learner = c.learner()?;
    learner.go_online(phase).map_err(|_| {
        LearnError::Config(format!(
            "{} has no online fine-tuning in seabo; fine-tune an IQL or TD3+BC run",
            c.header.config.algo.display_name()
        ))
    })?;
    Ok(learner)
}

/// Checks that `offline` can be fine-tuned with `cfg` (an algorithm with an online form),
/// before anything is written.
pub fn check_offline(offline: &Checkpoint, cfg: &FinetuneConfig) -> Result<()> {
    cfg.validate()?;
    let phase = OnlinePhase { start_step: offline.header.step, steps: cfg.steps, bc_decay: cfg.bc_decay };
    online_learner(offline, &phase).map(|_| ())
}

impl<'a> Online<'a> {
    /// A fresh fine-tuning of `offline` with `cfg`, or with `resume` the one stored in
    /// `ckpt_path`.
    fn open(offline: &'a OfflineStart<'a>, cfg: FinetuneConfig, ckpt_path: PathBuf, resume: bool) -> Result<Self> {
        let resumed = if resume { Some(checkpoint::load(&ckpt_path)?) } else { None };
        let start = resumed.as_ref().unwrap_or(offline.checkpoint);
        let state = match &resumed {
            Some(c) => Some(c.header.online.clone().ok_or_else(|| LearnError::Checkpoint {
                path: ckpt_path.clone(),
                reason: "not a fine-tuning checkpoint (it has no online state)".into(),
            })?),
            None => None,
        };
        if let Some(s) = state.as_ref().filter(|s| s.reward_map != offline.reward_map) {
            return Err(LearnError::Checkpoint {
                path: ckpt_path,
                reason: format!(
                    "the fine-tuning scaled its online rewards by {:?}, the run's data gives {:?} now: \
                     has the run's dataset or reward scaling changed since?",
                    s.reward_map, offline.reward_map
                ),
            });
        }
        let cfg = state.as_ref().map_or(cfg, |s| s.config.clone());
        cfg.validate()?;
        let phase = state.as_ref().map_or(
            OnlinePhase { start_step: offline.checkpoint.header.step, steps: cfg.steps, bc_decay: cfg.bc_decay },
            |s| s.phase,
        );
        let learner = online_learner(start, &phase)?;
        let train_cfg = start.header.config.clone();
        let mut buffer = TrainData::new(offline.data, offline.rewards, learner.obs_norm(), &BatchNeeds::default());
        if buffer.fingerprint != offline.checkpoint.header.data_fingerprint {
            return Err(LearnError::Checkpoint {
                path: ckpt_path,
                reason: format!(
                    "the run was trained on other data or rewards ({}) than its dataset gives now ({}): \
                     has the dataset changed since?",
                    offline.checkpoint.header.data_fingerprint, buffer.fingerprint
                ),
            });
        }
        let mut sampler = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x6f6e_6c69_6e65_0001);
        let mut explore = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x6f6e_6c69_6e65_0002);
        let (mut window, mut online_step, mut episodes): (LogWindow, u64, u64) = (Default::default(), 0, 0);
        if let (Some(c), Some(s)) = (&resumed, &state) {
            buffer.import_appended(&c.arrays, REPLAY_PREFIX)?;
            sampler.set_word_pos(c.header.sampler_word_pos);
            explore.set_word_pos(s.explore_word_pos);
            window = c.header.log_window.clone();
            (online_step, episodes) = (s.online_step, s.episodes);
        }
        Ok(Self {
            offline,
            cfg,
            train_cfg,
            phase,
            learner,
            buffer,
            sampler,
            explore,
            window,
            online_step,
            episodes,
            ckpt_path,
        })
    }

    /// The learner's action for `obs` with its exploration noise, in `[-1, 1]`.
    fn explore(&mut self, obs: &[f64]) -> Result<Vec<f64>> {
        let mean = self.learner.act(obs)?;
        let e = self.learner.exploration();
        Ok(mean
            .iter()
            .zip(&e.std)
            .map(|(&m, &std)| {
                let z: f64 = self.explore.sample(StandardNormal);
                (m + (std * z).clamp(-e.clip, e.clip)).clamp(-1.0, 1.0)
            })
            .collect())
    }

    /// The state now (call at an episode end).
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            arrays: self.learner.export(),
            learner_step: self.learner.step(),
            online_step: self.online_step,
            episodes: self.episodes,
            buffer_len: self.buffer.len(),
            sampler_word_pos: self.sampler.get_word_pos(),
            explore_word_pos: self.explore.get_word_pos(),
            window: self.window.clone(),
        }
    }

    /// Writes `snap` as the checkpoint.
    fn save(&self, snap: &Snapshot) -> Result<()> {
        let h = &self.offline.checkpoint.header;
        let header = CheckpointHeader {
            format: checkpoint::FORMAT.to_string(),
            seabo_version: env!("CARGO_PKG_VERSION").to_string(),
            config: self.train_cfg.clone(),
            step: snap.learner_step,
            sampler_word_pos: snap.sampler_word_pos,
            data_fingerprint: h.data_fingerprint.clone(),
            log_window: snap.window.clone(),
            online: Some(OnlineState {
                config: self.cfg.clone(),
                phase: self.phase,
                reward_map: self.offline.reward_map,
                online_step: snap.online_step,
                episodes: snap.episodes,
                explore_word_pos: snap.explore_word_pos,
            }),
            ..h.clone()
        };
        let mut arrays = snap.arrays.clone();
        arrays.extend(self.buffer.export_range(self.offline.data.len()..snap.buffer_len, REPLAY_PREFIX));
        checkpoint::save(&self.ckpt_path, &header, &arrays)
    }
}

impl Online<'_> {
    /// One environment step of the episode under way (the env reset at its start): the
    /// learner's exploring action, its transition pushed to the buffer. Whether the episode ended.
    fn env_step(&mut self, env: &mut dyn OnlineEnv, episode: &mut Episode) -> Result<bool> {
        let obs_dim = self.offline.checkpoint.header.obs_dim;
        let o = match episode.obs.take() {
            Some(o) => o,
            None => env.reset(episode_seed(self.cfg.seed, self.episodes))?,
        };
        // the buffer holds exactly what the env got: f32 actions, as Gymnasium's Box
        let action: Vec<f64> = self.explore(&o)?.iter().map(|&x| x as f32 as f64).collect();
        let st = env.step(&action)?;
        if st.observation.len() != obs_dim || !st.reward.is_finite() {
            return Err(LearnError::Eval(format!(
                "the environment returned an observation of {} values (expected {obs_dim}) and reward {}",
                st.observation.len(),
                st.reward
            )));
        }
        let norm = self.learner.obs_norm();
        let unit: Vec<f32> = action.iter().map(|&x| x as f32).collect();
        let reward = self.offline.reward_map.apply(st.reward) as f32;
        let (now, next) = (norm.apply(&o, obs_dim), norm.apply(&st.observation, obs_dim));
        self.buffer.push(&now, &unit, reward, &next, st.terminated)?;
        episode.ret += st.reward;
        episode.true_ret += st.true_reward.unwrap_or(st.reward);
        episode.len += 1;
        let end = st.terminated || st.truncated;
        if !end {
            episode.obs = Some(st.observation);
        }
        Ok(end)
    }

    /// The `episode` line of the episode just ended (its true return normalised by `refs`),
    /// and the next one begun.
    fn end_episode(&mut self, episode: &mut Episode, refs: (Option<f64>, Option<f64>)) -> Result<String> {
        let normalized = match refs {
            (Some(lo), Some(hi)) => normalized_score(episode.true_ret, lo, hi),
            _ => None,
        };
        let line = EpisodeLine {
            kind: "episode",
            step: self.online_step,
            episode: self.episodes,
            length: episode.len,
            ret: episode.ret,
            true_return: episode.true_ret,
            normalized,
        };
        self.episodes += 1;
        *episode = Episode::default();
        json(&line)
    }
}

/// Refuses `env` (called `name` in the error) unless its widths are the run's `(observations,
/// actions)`; `run_env` is the run's dataset env.
fn check_widths(env: &dyn OnlineEnv, name: &str, (obs, act): (usize, usize), run_env: &str) -> Result<()> {
    if env.obs_dim() == obs && env.action_dim() == act {
        return Ok(());
    }
    Err(LearnError::Config(format!(
        "{name} has {} observation and {} action dimensions, the run {obs} and {act}: fine-tune in the \
         environment of the run's dataset ({run_env})",
        env.obs_dim(),
        env.action_dim()
    )))
}

/// The reset seed of online episode `episode`.
fn episode_seed(seed: u64, episode: u64) -> u64 {
    seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(episode) ^ 0x6570_6973_6f64_6500
}

/// Fine-tunes `offline` online in `env` into `out_dir` (created if needed): see the module doc.
/// With `options.resume`, continues the fine-tuning stored there (its configuration replaces
/// `cfg`). `evaluator` scores the policy (without exploration noise) in the evaluation env.
pub fn finetune(
    offline: &OfflineStart<'_>,
    cfg: FinetuneConfig,
    out_dir: &Path,
    env: &mut dyn OnlineEnv,
    mut evaluator: Option<&mut dyn Evaluator>,
    options: &TrainOptions,
) -> Result<FinetuneSummary> {
    let h = &offline.checkpoint.header;
    check_widths(env, "the environment", (h.obs_dim, h.action_dim), &h.env_id)?;
    let ckpt_path = checkpoint_in(out_dir, options.resume)?;
    let mut run = Online::open(offline, cfg, ckpt_path, options.resume)?;
    let mut write_line = metrics_writer(out_dir, options.resume, run.online_step)?;
    let (steps, start) = (run.cfg.steps, run.online_step);
    let end = options.stop_after.map_or(steps, |k| (start + k).min(steps));
    let bar = train::progress_bar(options.progress, steps, start);
    let refs = (h.ref_min_score, h.ref_max_score);
    let mut batch = Batch::default();
    let (mut last_eval, mut snapshot, mut last_checkpoint) = (None, run.snapshot(), start);
    let mut episode = Episode::default();
    let t0 = Instant::now();
    for _ in start..end {
        let episode_end = run.env_step(env, &mut episode)?;
        run.buffer.sample(&mut run.sampler, run.train_cfg.batch_size(), &mut batch);
        train::add_to_window(&mut run.window, &run.learner.update(&batch)?);
        run.online_step += 1;
        let done = run.online_step;
        bar.inc(1);
        if episode_end {
            write_line(run.end_episode(&mut episode, refs)?)?;
        }
        if done % run.cfg.log_every == 0 || done == steps {
            train::log_train(&mut run.window, done, &mut write_line, None)?;
        }
        let eval_due = (run.cfg.eval_every > 0 && done % run.cfg.eval_every == 0) || done == steps;
        if let Some(ev) = evaluator.as_deref_mut().filter(|_| eval_due) {
            let mut rec = train::evaluate_learner(
                run.learner.as_ref(),
                ev,
                run.cfg.eval_episodes,
                train::eval_seed(run.cfg.seed, done),
                0.0,
                refs,
            )?;
            rec.step = done;
            write_line(json(&train::EvalLine { kind: "eval", record: &rec })?)?;
            train::show_eval(&bar, &rec);
            last_eval = Some(rec);
        }
        if episode_end || done == steps {
            snapshot = run.snapshot();
            let every = run.cfg.checkpoint_every;
            if done == steps || (every > 0 && done - last_checkpoint >= every) {
                run.save(&snapshot)?;
                last_checkpoint = done;
            }
        }
        if options.should_stop.is_some_and(|f| f()) {
            run.save(&snapshot)?;
            bar.abandon();
            return Err(seabo_data::DataError::Interrupted.into());
        }
    }
    bar.finish();
    let secs = t0.elapsed().as_secs_f64();
    Ok(FinetuneSummary {
        online_steps: run.online_step,
        steps_per_second: (run.online_step - start) as f64 / secs.max(1e-9),
        episodes: run.episodes,
        last_eval,
    })
}

/// The checkpoint path of a fine-tuning in `out_dir` (created): a fresh one must find none,
/// a resumed one must find it.
fn checkpoint_in(out_dir: &Path, resume: bool) -> Result<PathBuf> {
    std::fs::create_dir_all(out_dir).map_err(io_err(format!("creating {}", out_dir.display())))?;
    let ckpt_path = out_dir.join(checkpoint::CHECKPOINT_FILE);
    if resume && !ckpt_path.exists() {
        return Err(LearnError::Checkpoint {
            path: ckpt_path,
            reason: "nothing to resume: the fine-tuning has no checkpoint yet (its first comes at the first \
                     episode end after --checkpoint-every steps); delete the folder and fine-tune again"
                .into(),
        });
    }
    if !resume && ckpt_path.exists() {
        return Err(LearnError::RunExists(out_dir.to_path_buf()));
    }
    Ok(ckpt_path)
}

/// A writer of `metrics.jsonl` lines in `out_dir`: a new file, or on `resume` the old one cut
/// back to `step`.
fn metrics_writer(out_dir: &Path, resume: bool, step: u64) -> Result<impl FnMut(String) -> Result<()>> {
    let path = out_dir.join(train::METRICS_FILE);
    if resume {
        train::truncate_metrics(&path, step)?;
    }
    let mut file = train::open_metrics(&path, !resume)?;
    Ok(move |line: String| writeln!(file, "{line}").map_err(io_err(format!("writing {}", path.display()))))
}

/// The online episode under way: the observation to act on (none at its start) and its sums.
#[derive(Default)]
struct Episode {
    obs: Option<Vec<f64>>,
    ret: f64,
    true_ret: f64,
    len: u64,
}

/// A metrics line as JSON.
fn json<T: Serialize>(line: &T) -> Result<String> {
    serde_json::to_string(line).map_err(|e| LearnError::Format(e.to_string()))
}

/// What `finetune.json` holds: one record of a fine-tuning, which resume reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinetuneRecord {
    /// The seabo version that wrote it.
    pub seabo_version: String,
    /// The offline run it continues.
    pub run_dir: PathBuf,
    /// "IQL + SEABO (...), fine-tuned in SEABO-Hopper".
    pub label: String,
    /// The environment it steps (Gymnasium id).
    pub env_id: String,
    /// Whose reward it trains on: "seabo" (the run's expert and labeller config, in a SEABO
    /// env) or "env" (the environment's own).
    pub reward: String,
    /// Its configuration.
    pub config: FinetuneConfig,
    /// Where it stands.
    pub status: crate::run::RunStatus,
    /// Online steps taken.
    pub online_step: u64,
    /// Wall time of all calls so far, seconds.
    pub wall_time_s: f64,
    /// The last evaluation, if any.
    pub last_eval: Option<EvalRecord>,
    /// The machines it ran on, as in `run.json`.
    #[serde(default)]
    pub machines: Vec<crate::machine::MachineInfo>,
}

/// The record's file name.
pub const FINETUNE_FILE: &str = "finetune.json";
/// The folder inside the run directory a fine-tuning writes to unless told otherwise.
pub const DEFAULT_FOLDER: &str = "finetune";

impl FinetuneRecord {
    /// The record of a fine-tuning starting now: `previous`'s counters and machines when it
    /// resumes one, this machine added.
    #[cfg(feature = "python")]
    fn begin(
        previous: Option<FinetuneRecord>,
        req: &FinetuneRequest,
        label: String,
        env_id: String,
        reward: String,
        config: FinetuneConfig,
    ) -> Self {
        let mut record = FinetuneRecord {
            seabo_version: env!("CARGO_PKG_VERSION").to_string(),
            run_dir: req.run_dir.clone(),
            label,
            env_id,
            reward,
            config,
            status: crate::run::RunStatus::Running,
            online_step: previous.as_ref().map_or(0, |p| p.online_step),
            wall_time_s: previous.as_ref().map_or(0.0, |p| p.wall_time_s),
            last_eval: previous.as_ref().and_then(|p| p.last_eval.clone()),
            machines: previous.map_or_else(Vec::new, |p| p.machines),
        };
        crate::machine::MachineInfo::detect().append_to(&mut record.machines);
        record
    }

    /// Records how the call of [`finetune`] ended (interrupted: at its checkpoint's step),
    /// saved into `out_dir`; its summary, or its error.
    #[cfg(feature = "python")]
    fn end(&mut self, result: Result<FinetuneSummary>, out_dir: &Path) -> Result<FinetuneSummary> {
        use crate::run::RunStatus;
        let summary = match result {
            Ok(s) => s,
            Err(e) => {
                if e.is_interrupted() {
                    self.status = RunStatus::Interrupted;
                    let ckpt = checkpoint::load(&out_dir.join(checkpoint::CHECKPOINT_FILE)).ok();
                    if let Some(s) = ckpt.and_then(|c| c.header.online) {
                        self.online_step = s.online_step;
                    }
                    self.save(out_dir)?;
                }
                return Err(e);
            }
        };
        self.status = if summary.online_steps >= self.config.steps { RunStatus::Finished } else { RunStatus::Running };
        self.online_step = summary.online_steps;
        if summary.last_eval.is_some() {
            self.last_eval = summary.last_eval.clone();
        }
        self.save(out_dir)?;
        Ok(summary)
    }

    /// Reads `dir/finetune.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        crate::run::read_record(dir, FINETUNE_FILE, "holds no fine-tuning")
    }

    /// Writes `dir/finetune.json` atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        crate::run::write_record(dir, FINETUNE_FILE, self)
    }
}

/// A fine-tuning: which run, where to, in which environment, with what.
#[derive(Clone, Debug)]
pub struct FinetuneRequest {
    /// The offline run (a `seabo train` run directory).
    pub run_dir: PathBuf,
    /// Where the fine-tuning goes (`None`: `RUN_DIR/finetune`).
    pub out_dir: Option<PathBuf>,
    /// The Gymnasium id to step (`SEABO-Hopper`: SEABO's reward from the run's expert; `Hopper-v5`:
    /// the true reward). `None` on resume: the record's.
    pub env_id: Option<String>,
    /// The configuration (on resume, the record's wins).
    pub config: FinetuneConfig,
    /// Evaluate in the run's evaluation environment (its true reward).
    pub evaluate: bool,
}

impl FinetuneRequest {
    /// The folder the fine-tuning writes to.
    pub fn out_dir(&self) -> PathBuf {
        self.out_dir.clone().unwrap_or_else(|| self.run_dir.join(DEFAULT_FOLDER))
    }
}

/// What a fine-tuning call did.
#[derive(Clone, Debug, Serialize)]
pub struct FinetuneReport {
    /// The fine-tuning folder.
    pub out_dir: PathBuf,
    /// Online steps taken in total.
    pub online_steps: u64,
    /// Online episodes finished.
    pub episodes: u64,
    /// The label, online steps per second, last evaluation and learning curve.
    #[serde(flatten)]
    pub summary: crate::run::CallSummary,
}

/// Fine-tunes (or with `resume`, continues fine-tuning) the run of `req` in its environment,
/// stepped through Gymnasium in-process: checks the run's learner and the environment's spaces
/// before anything is written, then [`finetune`].
#[cfg(feature = "python")]
pub fn run_finetune(req: &FinetuneRequest, resume: bool, hooks: &crate::run::RunHooks) -> Result<FinetuneReport> {
    let t0 = Instant::now();
    let out_dir = req.out_dir();
    let previous = if resume { Some(FinetuneRecord::load(&out_dir)?) } else { None };
    if !resume && out_dir.join(FINETUNE_FILE).exists() {
        return Err(LearnError::RunExists(out_dir));
    }
    let config = previous.as_ref().map_or_else(|| req.config.clone(), |p| p.config.clone());
    let env_id = match (&previous, &req.env_id) {
        (Some(p), _) => p.env_id.clone(),
        (None, Some(id)) => id.clone(),
        (None, None) => return Err(LearnError::Config("name the environment to fine-tune in (--env)".into())),
    };
    let run = crate::run::RunRecord::load(&req.run_dir)?;
    let offline = checkpoint::load(&checkpoint::path_in(&req.run_dir)?)?;
    check_offline(&offline, &config)?;
    let progress = if hooks.progress { seabo_data::Progress::stderr() } else { seabo_data::Progress::hidden() };
    let mut request = run.request.clone();
    request.run_dir = req.run_dir.clone();
    let loaded = crate::run::load_data(&request, &progress)?;
    let (mut env, reward) = online_env(&env_id, &request, &loaded)?;
    check_widths(&env, &format!("`{env_id}`"), (run.obs_dim, run.action_dim), &run.env_id)?;
    let mut evaluator = match (&run.eval_env, req.evaluate) {
        (Some(recipe), true) => {
            Some(crate::gym::GymEvaluator::new(recipe, run.obs_dim, run.action_dim, config.eval_episodes)?)
        }
        (None, true) => {
            return Err(LearnError::Eval(
                "the run's dataset names no environment to evaluate in: pass --no-eval".into(),
            ))
        }
        (_, false) => None,
    };
    std::fs::create_dir_all(&out_dir).map_err(io_err(format!("creating {}", out_dir.display())))?;
    let label = format!("{}, fine-tuned in {env_id}", run.label);
    let mut record = FinetuneRecord::begin(previous, req, label, env_id, reward, config.clone());
    record.save(&out_dir)?;
    let wall_before = record.wall_time_s;
    let start = OfflineStart {
        data: &loaded.data,
        rewards: &loaded.rewards,
        reward_map: loaded.reward_map,
        checkpoint: &offline,
    };
    let options =
        TrainOptions { resume, progress: hooks.progress, stop_after: hooks.stop_after, should_stop: hooks.should_stop };
    let ev = evaluator.as_mut().map(|e| e as &mut dyn Evaluator);
    let result = finetune(&start, config, &out_dir, &mut env, ev, &options);
    record.wall_time_s = wall_before + t0.elapsed().as_secs_f64();
    let summary = record.end(result, &out_dir)?;
    let learning_curve = if evaluator.is_some() { crate::run::plot(&out_dir, &record.label) } else { None };
    let call = crate::run::CallSummary {
        label: record.label,
        steps_per_second: summary.steps_per_second,
        last_eval: record.last_eval,
        learning_curve,
    };
    Ok(FinetuneReport { out_dir, online_steps: summary.online_steps, episodes: summary.episodes, summary: call })
}

/// The Gymnasium env `env_id` to fine-tune in, and what its reward is, in words. A `SEABO-*`
/// env rewards with the run's own expert and SEABO config when the run trained on SEABO's.
#[cfg(feature = "python")]
fn online_env(
    env_id: &str,
    request: &crate::run::RunRequest,
    loaded: &crate::run::RunData,
) -> Result<(crate::gym::GymOnlineEnv, String)> {
    use crate::run::Rewards;
    let seabo_env = env_id.contains("SEABO-");
    let expert = match (&request.rewards, &loaded.expert_transitions) {
        (Rewards::Expert { labeller, key_leaves, .. }, Some(t)) if seabo_env && labeller.name() == "seabo" => {
            Some(crate::gym::OnlineExpert {
                transitions: t.clone(),
                obs_dim: loaded.data.obs_dim,
                action_dim: loaded.data.action_dim,
                config_json: serde_json::to_string(labeller).map_err(|e| LearnError::Format(e.to_string()))?,
                key_leaves: key_leaves.to_string(),
            })
        }
        _ => None,
    };
    let reward = match (&expert, seabo_env) {
        (Some(_), _) => "seabo: the run's expert and labeller config",
        (None, true) => "seabo: the environment's default expert",
        (None, false) => "env: the environment's own",
    };
    let offline_labelled = matches!(request.rewards, Rewards::Expert { .. });
    if offline_labelled != seabo_env {
        eprintln!(
            "warning: the run trained on {} rewards and `{env_id}` gives {}: the replay buffer will hold both \
             reward functions",
            if offline_labelled { "labelled" } else { "the dataset's" },
            if seabo_env { "SEABO's" } else { "its own" }
        );
    }
    Ok((crate::gym::GymOnlineEnv::new(env_id, expert.as_ref())?, reward.to_string()))
}

#[cfg(test)]
mod tests;
