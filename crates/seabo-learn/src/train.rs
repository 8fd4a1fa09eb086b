//! The training loop: minibatch sampling, logging to JSONL, periodic evaluation,
//! checkpoints and resumption of a killed run.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointHeader};
use crate::config::TrainConfig;
use crate::dataset::{normalized_score, OfflineDataset};
use crate::error::{io_err, LearnError, Result};
use crate::eval::{mean_std, Evaluator, PolicyInput};
use crate::learner::{Learner, LearnerData};
use crate::nets::host::{Batch, NamedArray, ObsNorm};
use crate::priorities::SumTree;
use crate::windows::{EpisodeWindows, WindowSpec};

pub use crate::config::new_learner;

/// Metrics, one JSON object per line.
pub const METRICS_FILE: &str = "metrics.jsonl";

/// The checkpoint array (shape `[n]`, one per transition) of the sampling priorities of a
/// learner that samples by priority ([`crate::LearnerConfig::prioritized`]); learners' imports
/// look their tensors up by name and pass over it.
pub const PRIORITIES_ARRAY: &str = "sampler.priorities";

/// Somewhere besides `metrics.jsonl` that scalars go (TensorBoard, Weights & Biases).
pub trait ScalarLogger {
    /// Logs `values` under `group/` (`train`, `eval`) at `step`.
    fn log(&mut self, group: &str, step: u64, values: &[(String, f64)]) -> Result<()>;
    /// Flushes and closes.
    fn close(&mut self) -> Result<()>;
}

/// Knobs of a training call that are not part of the run's configuration.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Continue from the run directory's checkpoint (its configuration wins).
    pub resume: bool,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Stop after this many steps of this call as if killed (no checkpoint at the stop, so
    /// a resume restarts from the last periodic one); for tests of resumption.
    pub stop_after: Option<u64>,
    /// Polled every step; when it returns true the run saves a checkpoint and returns
    /// [`seabo_data::DataError::Interrupted`] (the CLI wires Ctrl-C to it).
    pub should_stop: Option<fn() -> bool>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self { resume: false, progress: true, stop_after: None, should_stop: None }
    }
}

/// One evaluation.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EvalRecord {
    /// Gradient steps taken.
    pub step: u64,
    /// Episodes run.
    pub episodes: usize,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Standard deviation of the returns.
    pub return_std: f64,
    /// Mean normalised score, when the dataset has reference scores.
    pub normalized_mean: Option<f64>,
    /// Standard deviation of the normalised scores.
    pub normalized_std: Option<f64>,
    /// Each episode's return.
    #[serde(default)]
    pub returns: Vec<f64>,
    /// Each episode's normalised score (empty without reference scores).
    #[serde(default)]
    pub normalized: Vec<f64>,
    /// Std of the Gaussian observation noise the policy saw (0: none).
    #[serde(default)]
    pub obs_noise: f64,
    /// Fraction of episodes that reached the goal, for goal-reaching tasks (AntMaze, ...).
    #[serde(default)]
    pub success_rate: Option<f64>,
}

/// What a training call did.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    /// Gradient steps taken in total.
    pub steps: u64,
    /// Steps per second in this call.
    pub steps_per_second: f64,
    /// The last evaluation, if any.
    pub last_eval: Option<EvalRecord>,
    /// The run directory.
    pub run_dir: PathBuf,
}

#[derive(Serialize)]
struct TrainLine<'a> {
    kind: &'a str,
    step: u64,
    #[serde(flatten)]
    stats: &'a BTreeMap<String, f64>,
}

#[derive(Serialize)]
pub(crate) struct EvalLine<'a> {
    pub kind: &'a str,
    #[serde(flatten)]
    pub record: &'a EvalRecord,
}

/// The dataset's actions as the learners see them: mapped from the action space's bounds onto
/// `[-1, 1]` (dimensions bounded by exactly `[-1, 1]` are left as they are, bit for bit), then
/// clamped; without bounds, only clamped.
fn unit_actions(d: &OfflineDataset) -> Vec<f32> {
    let a_dim = d.action_dim.max(1);
    let unit = |a: f64, j: usize| match &d.action_bounds {
        Some((lo, hi)) if (lo[j], hi[j]) != (-1.0, 1.0) => 2.0 * (a - lo[j]) / (hi[j] - lo[j]) - 1.0,
        _ => a,
    };
    d.actions.iter().enumerate().map(|(i, &a)| unit(a, i % a_dim).clamp(-1.0, 1.0) as f32).collect()
}

/// Training arrays in the layout the agent reads; fine-tuning's replay buffer appends to them.
pub(crate) struct TrainData {
    n: usize,
    obs_dim: usize,
    action_dim: usize,
    observations: Vec<f32>,
    next_observations: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    not_done: Vec<f32>,
    /// Each transition's next action (empty unless the learner needs them).
    next_actions: Vec<f32>,
    /// The rows of the expert's demonstrations and the first rows of the episodes (both empty
    /// unless the learner imitates demonstrations).
    expert_rows: Vec<usize>,
    starts: Vec<usize>,
    /// Of the data it was built from (appended transitions leave it as it was).
    pub(crate) fingerprint: String,
    /// Each row's sampling priority, for a learner that samples by priority (else none).
    tree: Option<SumTree>,
    /// The rows of the last minibatch, in its order (their priorities come back in it).
    batch_rows: Vec<usize>,
    /// The rows of the expert and initial-state draws being sampled (reused).
    rows: Vec<usize>,
    /// For a learner of windows: the episodes they are cut from (else none).
    windows: Option<EpisodeWindows>,
}

/// The action of each transition's next step in its episode (an episode's last transition
/// repeats its own: a terminal one is never bootstrapped, and a truncated one has no next step
/// in the data).
fn next_actions(d: &OfflineDataset, actions: &[f32]) -> Vec<f32> {
    let a = d.action_dim;
    let mut out = actions.to_vec();
    for i in 0..d.len().saturating_sub(1) {
        if !(d.terminations[i] || d.truncations[i]) {
            out[i * a..(i + 1) * a].copy_from_slice(&actions[(i + 1) * a..(i + 2) * a]);
        }
    }
    out
}

/// What a learner's batches hold besides the rows' transitions (all off by default).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BatchNeeds {
    /// Each row's next action ([`crate::learner::LearnerConfig::needs_next_actions`]).
    pub next_actions: bool,
    /// The expert's demonstrations and the episodes' first states
    /// ([`LearnerData::Demonstrations`]).
    pub demonstrations: bool,
    /// Rows drawn by priority ([`crate::learner::LearnerConfig::prioritized`]).
    pub prioritized: bool,
    /// Windows of steps instead of rows ([`crate::learner::LearnerConfig::windows`]).
    pub windows: Option<WindowSpec>,
}

impl BatchNeeds {
    /// What the learner of `cfg` asks for.
    fn of(cfg: &TrainConfig) -> Self {
        let learner = cfg.learner();
        Self {
            next_actions: learner.needs_next_actions(),
            demonstrations: cfg.algo.entry().data == LearnerData::Demonstrations,
            prioritized: learner.prioritized(),
            windows: learner.windows(),
        }
    }
}

impl TrainData {
    /// The training arrays of `d` with `rewards`, observations normalised by `norm`, and what
    /// `needs` asks for: each row's next action; the rows of `d`'s demonstrations and of its
    /// episodes' first states; a sampling priority per row, each 1 (TD7's `load_D4RL`); the
    /// episodes that windows are cut from.
    pub(crate) fn new(d: &OfflineDataset, rewards: &[f64], norm: &ObsNorm, needs: &BatchNeeds) -> Self {
        let (with_next_actions, with_demonstrations, prioritized) =
            (needs.next_actions, needs.demonstrations, needs.prioritized);
        let observations = norm.apply(&d.observations, d.obs_dim);
        let next_observations = norm.apply(&d.next_observations, d.obs_dim);
        let actions = unit_actions(d);
        let next_actions = if with_next_actions { next_actions(d, &actions) } else { Vec::new() };
        let windows = needs.windows.map(|spec| EpisodeWindows::new(spec, d.episode_ranges(), rewards));
        let rewards: Vec<f32> = rewards.iter().map(|&r| r as f32).collect();
        let not_done: Vec<f32> = d.terminations.iter().map(|&t| if t { 0.0 } else { 1.0 }).collect();
        // FNV-1a over every value the sampler can return.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for arr in [&observations, &next_observations, &actions, &rewards, &not_done] {
            for v in arr.iter() {
                h = (h ^ v.to_bits() as u64).wrapping_mul(0x0100_0000_01b3);
            }
        }
        let (expert_rows, starts) = if with_demonstrations {
            let starts = d.episode_ranges().into_iter().map(|(start, _)| start).collect();
            (d.demonstrations.iter().flat_map(|r| r.clone()).collect(), starts)
        } else {
            (Vec::new(), Vec::new())
        };
        let mut fingerprint = format!("n={} obs={} act={} fnv={h:016x}", d.len(), d.obs_dim, d.action_dim);
        if with_demonstrations {
            fingerprint += &format!(" demonstrations={:?}", d.demonstrations);
        }
        TrainData {
            n: d.len(),
            obs_dim: d.obs_dim,
            action_dim: d.action_dim,
            fingerprint,
            expert_rows,
            starts,
            observations,
            next_observations,
            actions,
            rewards,
            not_done,
            next_actions,
            tree: prioritized.then(|| SumTree::new(d.len(), 1.0)),
            windows,
            batch_rows: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// Replaces every row's reward by `rewards` (a learner's own, [`Learner::own_rewards`]).
    fn set_rewards(&mut self, rewards: Vec<f32>) -> Result<()> {
        if rewards.len() != self.n {
            return Err(LearnError::Config(format!(
                "the learner labelled {} rows of data holding {} (it must label every row)",
                rewards.len(),
                self.n
            )));
        }
        if let Some(i) = rewards.iter().position(|r| !r.is_finite()) {
            return Err(LearnError::Dataset(format!("the learner's reward of row {i} is {}", rewards[i])));
        }
        if let Some(w) = &mut self.windows {
            w.set_rewards(&rewards.iter().map(|&r| f64::from(r)).collect::<Vec<_>>());
        }
        self.rewards = rewards;
        Ok(())
    }

    /// The episodes' returns and lengths, for a learner of windows (else none).
    fn episodes(&self) -> Option<Vec<(f64, usize)>> {
        self.windows.as_ref().map(EpisodeWindows::episodes)
    }

    /// Transitions held.
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    /// Refuses to append to data sampled by priority or as episode windows: fine-tuning samples
    /// rows uniformly, and TD7 and the Decision Transformer, the learners that sample so, have
    /// no online form.
    fn appendable(&self) -> Result<()> {
        if self.windows.is_some() {
            return Err(LearnError::Config("data sampled as episode windows takes no appended transitions".into()));
        }
        match self.tree {
            Some(_) => Err(LearnError::Config("data sampled by priority takes no appended transitions".into())),
            None => Ok(()),
        }
    }

    /// Appends one transition (observations already normalised, the action in `[-1, 1]`);
    /// refused for data sampled by priority.
    pub(crate) fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) -> Result<()> {
        self.appendable()?;
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(action);
        self.rewards.push(reward);
        self.next_observations.extend_from_slice(next_obs);
        self.not_done.push(if terminated { 0.0 } else { 1.0 });
        self.n += 1;
        Ok(())
    }

    /// Transitions `range`, as named arrays (`PREFIX.observations`, ...).
    pub(crate) fn export_range(&self, range: std::ops::Range<usize>, prefix: &str) -> Vec<NamedArray> {
        let (o, a, n) = (self.obs_dim, self.action_dim, range.len());
        let arr = |name: &str, v: &[f32], w: usize| NamedArray {
            name: format!("{prefix}.{name}"),
            shape: vec![n, w],
            values: v[range.start * w..range.end * w].to_vec(),
        };
        vec![
            arr("observations", &self.observations, o),
            arr("actions", &self.actions, a),
            arr("rewards", &self.rewards, 1),
            arr("next_observations", &self.next_observations, o),
            arr("not_done", &self.not_done, 1),
        ]
    }

    /// Appends the transitions [`TrainData::export_range`] wrote under `prefix` (refused for
    /// data sampled by priority).
    pub(crate) fn import_appended(&mut self, arrays: &[NamedArray], prefix: &str) -> Result<()> {
        self.appendable()?;
        let get = |name: &str, w: usize| -> Result<&[f32]> {
            let full = format!("{prefix}.{name}");
            let a = arrays.iter().find(|a| a.name == full).ok_or_else(|| LearnError::Format(format!("no `{full}`")))?;
            if a.shape.len() != 2 || a.shape[1] != w || a.values.len() != a.shape[0] * w {
                return Err(LearnError::Format(format!("`{full}` has shape {:?}, expected [n, {w}]", a.shape)));
            }
            Ok(&a.values)
        };
        let (o, a) = (self.obs_dim, self.action_dim);
        let (obs, act, rew, next, nd) = (
            get("observations", o)?,
            get("actions", a)?,
            get("rewards", 1)?,
            get("next_observations", o)?,
            get("not_done", 1)?,
        );
        let n = rew.len();
        if obs.len() != n * o || act.len() != n * a || next.len() != n * o || nd.len() != n {
            return Err(LearnError::Format(format!("the `{prefix}.*` arrays hold different numbers of transitions")));
        }
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(act);
        self.rewards.extend_from_slice(rew);
        self.next_observations.extend_from_slice(next);
        self.not_done.extend_from_slice(nd);
        self.n += n;
        Ok(())
    }

    /// A minibatch of `size` transitions drawn with replacement by `rng` into `out`, uniformly
    /// or, for data sampled by priority, each row in proportion to its priority: the row
    /// indices first, then each array gathered in one pass over them.
    pub(crate) fn sample(&mut self, rng: &mut ChaCha8Rng, size: usize, out: &mut Batch) {
        if let Some(w) = &self.windows {
            let (o, a) = (self.obs_dim, self.action_dim);
            return w.sample(rng, size, (&self.observations, o), (&self.actions, a), out);
        }
        let n = self.n;
        self.batch_rows.clear();
        match &self.tree {
            None => self.batch_rows.extend((0..size).map(|_| rng.random_range(0..n))),
            Some(t) => self.batch_rows.extend((0..size).map(|_| t.find(rng.random::<f64>() * t.total()))),
        }
        let (o, a, rows) = (self.obs_dim, self.action_dim, &self.batch_rows);
        out.size = size;
        gather(&self.observations, o, rows, &mut out.observations);
        gather(&self.next_observations, o, rows, &mut out.next_observations);
        gather(&self.actions, a, rows, &mut out.actions);
        gather(&self.rewards, 1, rows, &mut out.rewards);
        gather(&self.not_done, 1, rows, &mut out.not_done);
        // empty unless the learner needs them
        let next_width = if self.next_actions.is_empty() { 0 } else { a };
        gather(&self.next_actions, next_width, rows, &mut out.next_actions);
        // then, for a learner that imitates demonstrations, as many of theirs and first states
        let (o, a) = if self.expert_rows.is_empty() { (0, 0) } else { (o, a) };
        let mut draw = |from: &[usize], rows: &mut Vec<usize>| {
            rows.clear();
            if !from.is_empty() {
                rows.extend((0..size).map(|_| from[rng.random_range(0..from.len())]));
            }
        };
        draw(&self.expert_rows, &mut self.rows);
        gather(&self.observations, o, &self.rows, &mut out.expert_observations);
        gather(&self.actions, a, &self.rows, &mut out.expert_actions);
        gather(&self.next_observations, o, &self.rows, &mut out.expert_next_observations);
        draw(&self.starts, &mut self.rows);
        gather(&self.observations, o, &self.rows, &mut out.initial_observations);
    }

    /// Sets the priorities of the last minibatch's rows to `priorities` (in the batch's order;
    /// a row drawn twice takes its last, as torch's index assignment on the CPU), as `learner` reported
    /// them at `step`.
    pub(crate) fn set_priorities(&mut self, priorities: &[f32], learner: &str, step: u64) -> Result<()> {
        let Some(tree) = &mut self.tree else {
            return Err(LearnError::Config(format!(
                "{learner} reported sampling priorities, and its config does not sample by priority"
            )));
        };
        if priorities.len() != self.batch_rows.len() {
            return Err(LearnError::Config(format!(
                "{learner} reported {} priorities for a batch of {} rows (it must report one per row)",
                priorities.len(),
                self.batch_rows.len()
            )));
        }
        if let Some(i) = priorities.iter().position(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(LearnError::Dataset(format!(
                "training diverged at step {step}: {learner} reported priority {} for row {i} of its batch \
                 (priorities must be finite and non-negative)",
                priorities[i]
            )));
        }
        for (&row, &p) in self.batch_rows.iter().zip(priorities) {
            tree.set(row, p);
        }
        if tree.total() == 0.0 {
            return Err(LearnError::Dataset(format!(
                "at step {step} every sampling priority {learner} reported is 0: nothing is left to draw"
            )));
        }
        Ok(())
    }

    /// The sampling priorities as the checkpoint array [`PRIORITIES_ARRAY`] (none unless the
    /// data is sampled by priority).
    fn export_priorities(&self) -> Option<NamedArray> {
        let tree = self.tree.as_ref()?;
        Some(NamedArray { name: PRIORITIES_ARRAY.into(), shape: vec![self.n], values: tree.leaves() })
    }

    /// Replaces the sampling priorities by the checkpoint array [`PRIORITIES_ARRAY`] of
    /// `arrays` (nothing to do unless the data is sampled by priority); what is wrong with it.
    fn import_priorities(&mut self, arrays: &[NamedArray]) -> std::result::Result<(), String> {
        if self.tree.is_none() {
            return Ok(());
        }
        let a = arrays.iter().find(|a| a.name == PRIORITIES_ARRAY).ok_or_else(|| {
            format!("no `{PRIORITIES_ARRAY}`: the run samples by priority and its checkpoint holds none")
        })?;
        if a.shape != [self.n] || a.values.len() != self.n {
            return Err(format!("`{PRIORITIES_ARRAY}` has shape {:?}, the data {} rows", a.shape, self.n));
        }
        if let Some(i) = a.values.iter().position(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(format!("`{PRIORITIES_ARRAY}` holds {} at row {i}", a.values[i]));
        }
        if !a.values.iter().any(|&p| p > 0.0) {
            return Err(format!("`{PRIORITIES_ARRAY}` is all zeros"));
        }
        self.tree = Some(SumTree::from_leaves(&a.values));
        Ok(())
    }
}

/// Rows `rows` of the row-major `src` (`width` values each) into `out`, replacing its contents.
fn gather(src: &[f32], width: usize, rows: &[usize], out: &mut Vec<f32>) {
    out.resize(rows.len() * width, 0.0);
    if width == 0 {
        return;
    }
    for (dst, &i) in out.chunks_exact_mut(width).zip(rows) {
        dst.copy_from_slice(&src[i * width..(i + 1) * width]);
    }
}

/// Evaluates `learner` with `evaluator` (Gaussian noise of std `obs_noise` on every observation
/// the policy sees, seeded by `seed`) and names the scores after the dataset's references.
pub fn evaluate_learner(
    learner: &dyn Learner,
    evaluator: &mut dyn Evaluator,
    episodes: usize,
    seed: u64,
    obs_noise: f64,
    ref_scores: (Option<f64>, Option<f64>),
) -> Result<EvalRecord> {
    let noise = std::cell::RefCell::new(ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_6500));
    let memory = std::cell::RefCell::new(learner.episode_policy());
    let policy = |input: &PolicyInput<'_>| {
        let noisy: Vec<f64>;
        let mut input = *input;
        if obs_noise > 0.0 {
            let mut rng = noise.borrow_mut();
            noisy = input.observations.iter().map(|&x| x + obs_noise * rng.sample::<f64, _>(StandardNormal)).collect();
            input.observations = &noisy;
        }
        match memory.borrow_mut().as_mut() {
            Some(p) => p.act(&input),
            None => learner.act(input.observations),
        }
    };
    let returns = evaluator.evaluate(&policy, episodes, seed)?;
    let (return_mean, return_std) = mean_std(&returns);
    let normalized: Vec<f64> = match ref_scores {
        (Some(lo), Some(hi)) => returns.iter().filter_map(|&r| normalized_score(r, lo, hi)).collect(),
        _ => Vec::new(),
    };
    let norm = (!normalized.is_empty()).then(|| mean_std(&normalized));
    let success_rate = evaluator
        .successes()
        .filter(|s| !s.is_empty())
        .map(|s| s.iter().filter(|&&x| x).count() as f64 / s.len() as f64);
    Ok(EvalRecord {
        step: learner.step(),
        episodes: returns.len(),
        return_mean,
        return_std,
        normalized_mean: norm.map(|n| n.0),
        normalized_std: norm.map(|n| n.1),
        returns,
        normalized,
        obs_noise,
        success_rate,
    })
}

pub(crate) fn eval_seed(seed: u64, step: u64) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(step)
}

/// Trains `cfg.algo` on `dataset` with the training `rewards` (one per transition, already
/// scaled) into `run_dir` (created if needed): metrics in `metrics.jsonl`, checkpoints in
/// `checkpoint.safetensors`. With `options.resume`, continues the run stored in `run_dir`
/// from its last checkpoint (its stored configuration replaces `cfg`), giving the same final
/// parameters as an uninterrupted run.
pub fn train(
    dataset: &OfflineDataset,
    rewards: &[f64],
    cfg: TrainConfig,
    run_dir: &Path,
    mut evaluator: Option<&mut dyn Evaluator>,
    mut logger: Option<&mut dyn ScalarLogger>,
    options: &TrainOptions,
) -> Result<TrainSummary> {
    check_inputs(dataset, rewards)?;
    let mut run = Session::open(dataset, rewards, cfg, run_dir, options.resume)?;
    let (steps, start) = (run.cfg.steps, run.learner.step());
    if start == 0 {
        run.pretrain(options.progress, logger.as_deref_mut())?;
    }
    if let Some(r) = run.learner.own_rewards(&run.data.observations) {
        run.data.set_rewards(r)?;
    }
    if let Some(episodes) = run.data.episodes() {
        run.learner.see_episodes(&episodes);
    }
    let end = options.stop_after.map_or(steps, |k| (start + k).min(steps));
    let bar = progress_bar(options.progress, steps, start);
    let mut batch = Batch::default();
    let mut last_eval = None;
    let t0 = Instant::now();
    for step in start..end {
        run.update(&mut batch)?;
        let done = step + 1;
        bar.inc(1);
        if let Some(rec) = run.log_and_evaluate(done, evaluator.as_deref_mut(), logger.as_deref_mut())? {
            show_eval(&bar, &rec);
            last_eval = Some(rec);
        }
        let stop = options.should_stop.is_some_and(|f| f());
        if stop || (run.cfg.checkpoint_every > 0 && done % run.cfg.checkpoint_every == 0) || done == steps {
            run.checkpoint(done)?;
        }
        if stop {
            bar.abandon();
            return Err(seabo_data::DataError::Interrupted.into());
        }
    }
    bar.finish();
    if let Some(l) = logger.as_deref_mut() {
        l.close()?;
    }
    let secs = t0.elapsed().as_secs_f64();
    Ok(TrainSummary {
        steps: run.learner.step(),
        steps_per_second: (run.learner.step() - start) as f64 / secs.max(1e-9),
        last_eval,
        run_dir: run_dir.to_path_buf(),
    })
}

/// A run being trained: its learner, sampler, log window and files.
struct Session<'a> {
    dataset: &'a OfflineDataset,
    cfg: TrainConfig,
    learner: Box<dyn Learner>,
    data: TrainData,
    rng: ChaCha8Rng,
    window: LogWindow,
    metrics: std::fs::File,
    metrics_path: PathBuf,
    ckpt_path: PathBuf,
}

impl<'a> Session<'a> {
    /// The run in `run_dir` (created if needed): a fresh one of `cfg`, or with `resume` the one
    /// its checkpoint holds (whose stored configuration replaces `cfg`), sampler and log window
    /// restored.
    fn open(
        dataset: &'a OfflineDataset,
        rewards: &[f64],
        cfg: TrainConfig,
        run_dir: &Path,
        resume: bool,
    ) -> Result<Self> {
        std::fs::create_dir_all(run_dir).map_err(io_err(format!("creating {}", run_dir.display())))?;
        let ckpt_path = checkpoint::path_in(run_dir)?;
        let metrics_path = run_dir.join(METRICS_FILE);
        let resumed = open_checkpoint(run_dir, &ckpt_path, resume)?;
        let cfg = match &resumed {
            Some(c) => c.header.config.clone(),
            None => cfg,
        };
        cfg.validate()?;
        let learner = make_learner(resumed.as_ref(), &cfg, dataset)?;
        let needs = BatchNeeds::of(&cfg);
        if needs.demonstrations && dataset.demonstrations.is_empty() {
            return Err(LearnError::Config(format!(
                "{} imitates an expert's demonstrations and the data marks none: give an expert \
                 (`--expert DATASET`, or `--expert self`)",
                cfg.algo.name()
            )));
        }
        let mut data = TrainData::new(dataset, rewards, learner.obs_norm(), &needs);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut window: LogWindow = (BTreeMap::new(), 0);
        let metrics = match &resumed {
            Some(c) => {
                restore(c, &ckpt_path, &metrics_path, &mut data, &mut rng, &mut window)?;
                open_metrics(&metrics_path, false)?
            }
            None => open_metrics(&metrics_path, true)?,
        };
        Ok(Self { dataset, cfg, learner, data, rng, window, metrics, metrics_path, ckpt_path })
    }

    /// What the learner trains before its first update ([`Learner::pretrain`]), on minibatches
    /// of the run's sampler; its statistics, if it reports any, written as a `pretrain` line
    /// at step 0; with `progress`, a counter of its minibatches on stderr.
    fn pretrain(&mut self, progress: bool, logger: Option<&mut (dyn ScalarLogger + '_)>) -> Result<()> {
        let (data, rng, learner) = (&mut self.data, &mut self.rng, &mut self.learner);
        let bar = if progress { ProgressBar::new_spinner() } else { ProgressBar::hidden() };
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] pretraining: {pos} minibatches ({per_sec})")
                .expect("valid template"),
        );
        let stats = rayon::scope(|_| {
            learner.pretrain(&mut |rows, batch| {
                bar.inc(1);
                data.sample(rng, rows, batch)
            })
        });
        bar.finish_and_clear();
        let stats = stats?;
        if stats.is_empty() {
            return Ok(());
        }
        let stats: BTreeMap<String, f64> = stats.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        let line = serde_json::to_string(&TrainLine { kind: "pretrain", step: 0, stats: &stats })
            .map_err(|e| LearnError::Format(e.to_string()))?;
        writeln!(self.metrics, "{line}").map_err(io_err(format!("writing {}", self.metrics_path.display())))?;
        if let Some(l) = logger {
            l.log("pretrain", 0, &stats.into_iter().collect::<Vec<_>>())?;
        }
        Ok(())
    }

    /// One gradient step on a fresh minibatch, its statistics added to the log window and the
    /// batch rows' new priorities, if the learner reports them, stored.
    fn update(&mut self, batch: &mut Batch) -> Result<()> {
        let (data, rng, learner, size) = (&mut self.data, &mut self.rng, &mut self.learner, self.cfg.batch_size());
        // On one of rayon's threads, so that the update's parallel passes start and end there
        // instead of each waking the pool from this thread and waiting for it.
        let stats = rayon::scope(|_| {
            data.sample(rng, size, batch);
            learner.update(batch)
        })?;
        if let Some(p) = self.learner.priorities() {
            self.data.set_priorities(p, self.cfg.algo.name(), self.learner.step())?;
        }
        add_to_window(&mut self.window, &stats);
        Ok(())
    }

    /// After step `done`: the log line and the evaluation that fall due; returns the evaluation.
    fn log_and_evaluate<'e, 'l>(
        &mut self,
        done: u64,
        evaluator: Option<&mut (dyn Evaluator + 'e)>,
        mut logger: Option<&mut (dyn ScalarLogger + 'l)>,
    ) -> Result<Option<EvalRecord>> {
        let (metrics, path) = (&mut self.metrics, &self.metrics_path);
        let mut write_line = |line: String| -> Result<()> {
            writeln!(metrics, "{line}").map_err(io_err(format!("writing {}", path.display())))
        };
        let cfg = &self.cfg;
        if done % cfg.log_every == 0 || done == cfg.steps {
            log_train(&mut self.window, done, &mut write_line, logger.as_deref_mut())?;
        }
        let eval_now = (cfg.eval.every > 0 && done % cfg.eval.every == 0) || done == cfg.steps;
        match (eval_now, evaluator) {
            (true, Some(ev)) => {
                let rec = evaluate_step(self.learner.as_ref(), ev, cfg, self.dataset, done, &mut write_line, logger)?;
                Ok(Some(rec))
            }
            _ => Ok(None),
        }
    }

    /// A checkpoint of the state after step `done`.
    fn checkpoint(&self, done: u64) -> Result<()> {
        let sampler = (self.rng.get_word_pos(), self.data.fingerprint.clone(), self.window.clone());
        let (learner, priorities) = (self.learner.as_ref(), self.data.export_priorities());
        save_checkpoint(&self.ckpt_path, &self.cfg, self.dataset, learner, done, sampler, priorities)
    }
}

/// The summed training statistics since the last log line, and the steps they cover.
pub(crate) type LogWindow = (BTreeMap<String, f64>, u64);

/// Adds one update's statistics to the log window; a name's key is allocated only the first
/// time the window sees it (each sum starts from `0.0`, so a first `-0.0` is summed to `0.0`).
pub(crate) fn add_to_window(window: &mut LogWindow, stats: &[(&str, f64)]) {
    for &(k, v) in stats {
        match window.0.get_mut(k) {
            Some(sum) => *sum += v,
            None => {
                window.0.insert(k.to_string(), 0.0 + v);
            }
        }
    }
    window.1 += 1;
}

/// Refuses rewards that do not match the dataset, or are not finite.
fn check_inputs(dataset: &OfflineDataset, rewards: &[f64]) -> Result<()> {
    dataset.validate()?;
    if rewards.len() != dataset.len() {
        return Err(LearnError::Dataset(format!("{} rewards for {} transitions", rewards.len(), dataset.len())));
    }
    if let Some(i) = rewards.iter().position(|r| !r.is_finite()) {
        return Err(LearnError::Dataset(format!("training reward {i} is {}", rewards[i])));
    }
    Ok(())
}

/// The checkpoint to resume from (`resume`), or none for a fresh run (refused when the run
/// directory already has a checkpoint).
fn open_checkpoint(run_dir: &Path, ckpt_path: &Path, resume: bool) -> Result<Option<checkpoint::Checkpoint>> {
    if resume {
        if !ckpt_path.exists() {
            return Err(LearnError::Checkpoint {
                path: ckpt_path.to_path_buf(),
                reason: "nothing to resume: the run directory has no checkpoint (the run stopped before its \
                         first one, which comes after --checkpoint-every steps); delete the directory \
                         and train again, or choose another --out"
                    .into(),
            });
        }
        return Ok(Some(checkpoint::load(ckpt_path)?));
    }
    if ckpt_path.exists() {
        return Err(LearnError::RunExists(run_dir.to_path_buf()));
    }
    Ok(None)
}

/// The resumed checkpoint's learner, or a fresh one with its observation normalisation; either
/// must fit the dataset's widths.
fn make_learner(
    resumed: Option<&checkpoint::Checkpoint>,
    cfg: &TrainConfig,
    dataset: &OfflineDataset,
) -> Result<Box<dyn Learner>> {
    let learner = match resumed {
        Some(c) => c.learner()?,
        None => {
            let mut l = new_learner(cfg, dataset.obs_dim, dataset.action_dim)?;
            l.set_obs_norm(cfg.obs_norm(dataset)?);
            l
        }
    };
    if learner.obs_dim() != dataset.obs_dim || learner.action_dim() != dataset.action_dim {
        return Err(LearnError::Config(format!(
            "the checkpoint's learner is {}/{} (observation/action) wide, the dataset {}/{}: this run \
             directory was trained on another dataset; choose another --out",
            learner.obs_dim(),
            learner.action_dim(),
            dataset.obs_dim,
            dataset.action_dim
        )));
    }
    Ok(learner)
}

/// Restores the sampler (its position and priorities) and the log window of checkpoint `c`
/// (refused when it was trained on other data) and drops the metric lines written after it.
fn restore(
    c: &checkpoint::Checkpoint,
    ckpt_path: &Path,
    metrics_path: &Path,
    data: &mut TrainData,
    rng: &mut ChaCha8Rng,
    window: &mut LogWindow,
) -> Result<()> {
    if c.header.data_fingerprint != data.fingerprint {
        return Err(LearnError::Checkpoint {
            path: ckpt_path.to_path_buf(),
            reason: format!(
                "it was trained on other data or rewards ({}), not these ({})",
                c.header.data_fingerprint, data.fingerprint
            ),
        });
    }
    data.import_priorities(&c.arrays)
        .map_err(|reason| LearnError::Checkpoint { path: ckpt_path.to_path_buf(), reason })?;
    rng.set_word_pos(c.header.sampler_word_pos);
    *window = c.header.log_window.clone();
    truncate_metrics(metrics_path, c.header.step)
}

/// The metrics file, opened for appending (emptied first with `fresh`).
pub(crate) fn open_metrics(path: &Path, fresh: bool) -> Result<std::fs::File> {
    if fresh {
        std::fs::write(path, "").map_err(io_err(format!("writing {}", path.display())))?;
    }
    std::fs::OpenOptions::new().append(true).open(path).map_err(io_err(format!("opening {}", path.display())))
}

/// An evaluation's score (else its return) as the progress bar's message.
pub(crate) fn show_eval(bar: &ProgressBar, rec: &EvalRecord) {
    bar.set_message(match rec.normalized_mean {
        Some(n) => format!("score {n:.1} (return {:.0})", rec.return_mean),
        None => format!("return {:.1}", rec.return_mean),
    });
}

/// A progress bar over `steps` at `start` (hidden without `show`).
pub(crate) fn progress_bar(show: bool, steps: u64, start: u64) -> ProgressBar {
    let bar = if show { ProgressBar::new(steps) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(start);
    bar.reset_eta();
    bar
}

/// Writes the window's averages as the training line of step `done` and empties the window.
pub(crate) fn log_train(
    window: &mut LogWindow,
    done: u64,
    write_line: &mut impl FnMut(String) -> Result<()>,
    logger: Option<&mut (dyn ScalarLogger + '_)>,
) -> Result<()> {
    let avg: BTreeMap<String, f64> = window.0.iter().map(|(k, v)| (k.clone(), v / window.1 as f64)).collect();
    let line = TrainLine { kind: "train", step: done, stats: &avg };
    write_line(serde_json::to_string(&line).map_err(|e| LearnError::Format(e.to_string()))?)?;
    if let Some(l) = logger {
        l.log("train", done, &avg.iter().map(|(k, v)| (k.clone(), *v)).collect::<Vec<_>>())?;
    }
    *window = (BTreeMap::new(), 0);
    Ok(())
}

/// Evaluates the learner at step `done` and writes the evaluation line.
fn evaluate_step(
    learner: &dyn Learner,
    ev: &mut dyn Evaluator,
    cfg: &TrainConfig,
    dataset: &OfflineDataset,
    done: u64,
    write_line: &mut impl FnMut(String) -> Result<()>,
    logger: Option<&mut (dyn ScalarLogger + '_)>,
) -> Result<EvalRecord> {
    let refs = (dataset.ref_min_score, dataset.ref_max_score);
    let rec = evaluate_learner(learner, ev, cfg.eval.episodes, eval_seed(cfg.seed, done), cfg.eval.obs_noise, refs)?;
    let line = EvalLine { kind: "eval", record: &rec };
    write_line(serde_json::to_string(&line).map_err(|e| LearnError::Format(e.to_string()))?)?;
    if let Some(l) = logger {
        let mut v = vec![("return_mean".to_string(), rec.return_mean), ("return_std".to_string(), rec.return_std)];
        if let (Some(m), Some(s)) = (rec.normalized_mean, rec.normalized_std) {
            v.extend([("normalized_mean".to_string(), m), ("normalized_std".to_string(), s)]);
        }
        if let Some(s) = rec.success_rate {
            v.push(("success_rate".to_string(), s));
        }
        l.log("eval", done, &v)?;
    }
    Ok(rec)
}

/// Saves the learner at step `done` with the sampler's state `(word position, data
/// fingerprint, log window)` and its priorities ([`PRIORITIES_ARRAY`]), if it samples by them.
fn save_checkpoint(
    path: &Path,
    cfg: &TrainConfig,
    dataset: &OfflineDataset,
    learner: &dyn Learner,
    done: u64,
    sampler: (u128, String, LogWindow),
    priorities: Option<NamedArray>,
) -> Result<()> {
    let norm = learner.obs_norm().stats.clone();
    let header = CheckpointHeader {
        format: checkpoint::FORMAT.to_string(),
        seabo_version: env!("CARGO_PKG_VERSION").to_string(),
        config: cfg.clone(),
        step: done,
        obs_dim: dataset.obs_dim,
        action_dim: dataset.action_dim,
        env_id: dataset.env_id.clone(),
        ref_min_score: dataset.ref_min_score,
        ref_max_score: dataset.ref_max_score,
        obs_mean: norm.as_ref().map(|n| n.0.clone()),
        obs_std: norm.map(|n| n.1),
        sampler_word_pos: sampler.0,
        data_fingerprint: sampler.1,
        log_window: sampler.2,
        online: None,
    };
    let mut arrays = learner.export();
    arrays.extend(priorities);
    checkpoint::save(path, &header, &arrays)
}

/// Drops the metric lines written after `step` (by a run killed after its last checkpoint).
pub(crate) fn truncate_metrics(path: &Path, step: u64) -> Result<()> {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(_) => return Ok(()),
    };
    let mut keep = String::new();
    for line in std::io::BufReader::new(file).lines() {
        let line = line.map_err(io_err(format!("reading {}", path.display())))?;
        let v: serde_json::Value = match serde_json::from_str(&line) {
            Ok(v) => v,
            Err(_) => continue, // a line cut by the kill
        };
        if v.get("step").and_then(|s| s.as_u64()).is_some_and(|s| s <= step) {
            keep.push_str(&line);
            keep.push('\n');
        }
    }
    std::fs::write(path, keep).map_err(io_err(format!("writing {}", path.display())))
}

/// Loads the checkpoint of `run_dir` and evaluates it.
pub fn evaluate_run(
    run_dir: &Path,
    evaluator: &mut dyn Evaluator,
    episodes: usize,
    seed: u64,
    obs_noise: f64,
) -> Result<EvalRecord> {
    let c = checkpoint::load(&checkpoint::path_in(run_dir)?)?;
    let learner = c.learner()?;
    evaluate_learner(
        learner.as_ref(),
        evaluator,
        episodes,
        seed,
        obs_noise,
        (c.header.ref_min_score, c.header.ref_max_score),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_are_mapped_from_their_bounds_onto_the_unit_box() {
        let d = OfflineDataset {
            action_dim: 2,
            actions: vec![0.4, -3.0, -0.2, 1.5, 0.1, 9.0],
            action_bounds: Some((vec![-0.4, -3.0], vec![0.4, 3.0])),
            ..OfflineDataset::default()
        };
        let want = [1.0, -1.0, -0.5, 0.5, 0.25, 1.0];
        for (got, want) in unit_actions(&d).iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        // [-1, 1] bounds and no bounds: the values as they are (clamped), bit for bit
        let raw = vec![1e-9, -0.3, 2.0, -0.7];
        let unit = OfflineDataset { action_dim: 2, actions: raw.clone(), ..OfflineDataset::default() };
        let want: Vec<f32> = raw.iter().map(|a| a.clamp(-1.0, 1.0) as f32).collect();
        assert_eq!(unit_actions(&unit), want);
        let bounded = OfflineDataset { action_bounds: Some((vec![-1.0; 2], vec![1.0; 2])), ..unit };
        assert_eq!(unit_actions(&bounded), want);
    }

    /// `n` one-step transitions whose observation is the row's index.
    fn rows_dataset(n: usize) -> OfflineDataset {
        OfflineDataset {
            obs_dim: 1,
            action_dim: 1,
            observations: (0..n).map(|i| i as f64).collect(),
            next_observations: (0..n).map(|i| i as f64).collect(),
            actions: vec![0.0; n],
            rewards: vec![0.0; n],
            terminations: vec![true; n],
            truncations: vec![false; n],
            ..OfflineDataset::default()
        }
    }

    fn train_data(d: &OfflineDataset, prioritized: bool) -> TrainData {
        TrainData::new(d, &d.rewards, &ObsNorm::default(), &BatchNeeds { prioritized, ..BatchNeeds::default() })
    }

    #[test]
    fn uniform_sampling_draws_its_rows_as_before() {
        let d = rows_dataset(37);
        let mut data = train_data(&d, false);
        let (mut rng, mut batch) = (ChaCha8Rng::seed_from_u64(5), Batch::default());
        let mut again = rng.clone();
        for _ in 0..5 {
            data.sample(&mut rng, 16, &mut batch);
            let want: Vec<f32> = (0..16).map(|_| again.random_range(0..37) as f32).collect();
            assert_eq!(batch.observations, want);
        }
        assert_eq!(rng.get_word_pos(), again.get_word_pos());
        let e = data.set_priorities(&[1.0; 16], "bc", 5).unwrap_err().to_string();
        assert!(e.contains("bc reported sampling priorities"), "{e}");
    }

    #[test]
    fn prioritized_sampling_draws_rows_by_the_priorities_the_learner_reports() {
        let d = rows_dataset(10);
        let mut data = train_data(&d, true);
        let (mut rng, mut batch) = (ChaCha8Rng::seed_from_u64(6), Batch::default());
        // a batch's priorities land on its rows, the last of a row drawn twice winning (12 draws
        // of 10 rows: some row is drawn twice)
        data.sample(&mut rng, 12, &mut batch);
        let p: Vec<f32> = (0..12).map(|k| k as f32 + 0.5).collect();
        data.set_priorities(&p, "td7", 1).unwrap();
        let mut want = vec![1.0f32; 10];
        for (k, &row) in data.batch_rows.iter().enumerate() {
            want[row] = p[k];
        }
        assert_eq!(data.tree.as_ref().unwrap().leaves(), want);
        // then row 3 at 9, row 5 at 0, the others at 1
        data.tree = Some(SumTree::from_leaves(&[1.0, 1.0, 1.0, 9.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]));
        let mut counts = [0usize; 10];
        for _ in 0..500 {
            data.sample(&mut rng, 64, &mut batch);
            assert_eq!(batch.observations, data.batch_rows.iter().map(|&r| r as f32).collect::<Vec<_>>());
            data.batch_rows.iter().for_each(|&r| counts[r] += 1);
        }
        assert_eq!(counts[5], 0, "{counts:?}");
        // row 3 takes 9/17 of the 32000 draws (about 16941), each other row 1/17 (about 1882)
        assert!((16_000..18_000).contains(&counts[3]), "{counts:?}");
        assert!(counts.iter().enumerate().all(|(i, &c)| i == 3 || i == 5 || (1_600..2_200).contains(&c)), "{counts:?}");
        // the learner's mistakes
        let err = |data: &mut TrainData, p: &[f32]| data.set_priorities(p, "td7", 9).unwrap_err().to_string();
        let e = err(&mut data, &[1.0; 63]);
        assert!(e.contains("td7 reported 63 priorities for a batch of 64 rows"), "{e}");
        for bad in [f32::NAN, f32::INFINITY, -1.0] {
            let mut p = vec![1.0; 64];
            p[7] = bad;
            let e = err(&mut data, &p);
            assert!(e.contains("step 9") && e.contains(&format!("priority {bad} for row 7")), "{e}");
        }
        let mut one = train_data(&rows_dataset(1), true);
        one.sample(&mut rng, 4, &mut batch);
        let e = err(&mut one, &[0.0; 4]);
        assert!(e.contains("every sampling priority td7 reported is 0"), "{e}");
        // nor does it take appended transitions
        let e = data.push(&[0.0], &[0.0], 0.0, &[0.0], false).unwrap_err().to_string();
        assert!(e.contains("sampled by priority"), "{e}");
    }

    #[test]
    fn sampling_priorities_round_trip_through_a_checkpoint() {
        let dir = std::env::temp_dir().join(format!("seabo-train-priorities-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (path, metrics) = (dir.join(checkpoint::CHECKPOINT_FILE), dir.join(METRICS_FILE));
        let d = rows_dataset(40);
        let cfg = TrainConfig::default();
        let learner = new_learner(&cfg, 1, 1).unwrap();
        let mut data = train_data(&d, true);
        let (mut rng, mut values, mut batch) =
            (ChaCha8Rng::seed_from_u64(7), ChaCha8Rng::seed_from_u64(8), Batch::default());
        for step in 0..30 {
            data.sample(&mut rng, 16, &mut batch);
            let p: Vec<f32> = (0..16).map(|_| if values.random_bool(0.2) { 0.0 } else { values.random() }).collect();
            data.set_priorities(&p, "td7", step).unwrap();
        }
        let sampler = (rng.get_word_pos(), data.fingerprint.clone(), LogWindow::default());
        save_checkpoint(&path, &cfg, &d, learner.as_ref(), 30, sampler, data.export_priorities()).unwrap();
        let c = checkpoint::load(&path).unwrap();
        let saved = c.arrays.iter().find(|a| a.name == PRIORITIES_ARRAY).unwrap();
        assert_eq!((&saved.shape, &saved.values), (&vec![40], &data.tree.as_ref().unwrap().leaves()));
        c.learner().unwrap(); // the learner's import passes over the array
        let (mut resumed, mut rng2, mut window) =
            (train_data(&d, true), ChaCha8Rng::seed_from_u64(7), LogWindow::default());
        restore(&c, &path, &metrics, &mut resumed, &mut rng2, &mut window).unwrap();
        assert!(resumed.tree == data.tree);
        let mut batch2 = Batch::default();
        for _ in 0..20 {
            data.sample(&mut rng, 16, &mut batch);
            resumed.sample(&mut rng2, 16, &mut batch2);
            assert_eq!(resumed.batch_rows, data.batch_rows);
        }
        // a checkpoint without the priorities, or with another number of them, is refused
        let mut broken = checkpoint::Checkpoint { header: c.header.clone(), arrays: c.arrays.clone() };
        broken.arrays.retain(|a| a.name != PRIORITIES_ARRAY);
        let e = restore(&broken, &path, &metrics, &mut train_data(&d, true), &mut rng2, &mut window).unwrap_err();
        assert!(e.to_string().contains("no `sampler.priorities`"), "{e}");
        broken.arrays.push(NamedArray { name: PRIORITIES_ARRAY.into(), shape: vec![39], values: vec![1.0; 39] });
        let e = restore(&broken, &path, &metrics, &mut train_data(&d, true), &mut rng2, &mut window).unwrap_err();
        assert!(e.to_string().contains("shape [39]"), "{e}");
        // a uniform run's checkpoint holds none
        assert!(train_data(&d, false).export_priorities().is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_learners_import_passes_over_the_sampling_priorities() {
        for &entry in crate::algos::LEARNERS {
            let cfg = TrainConfig { algo: crate::config::Algo(entry), ..TrainConfig::default() };
            let mut arrays = new_learner(&cfg, 3, 2).unwrap().export();
            arrays.push(NamedArray { name: PRIORITIES_ARRAY.into(), shape: vec![5], values: vec![1.0; 5] });
            let mut learner = new_learner(&TrainConfig { seed: 1, ..cfg }, 3, 2).unwrap();
            learner.import(&arrays, 4).unwrap_or_else(|e| panic!("{}: {e}", entry.name));
            assert!(learner.export() == arrays[..arrays.len() - 1], "{}", entry.name);
        }
    }
}
