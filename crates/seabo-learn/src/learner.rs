//! The interface every learner (IQL, TD3+BC, BC, ReBRAC) implements, so that the trainer, the
//! checkpoints and the evaluation are written once.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::backend::{Device, GradientBackend};
use crate::dataset::{OfflineDataset, RewardScaling};
use crate::error::{LearnError, Result};
use crate::eval::EpisodePolicy;
use crate::nets::host::{Batch, NamedArray, ObsNorm};
use crate::windows::WindowSpec;

/// A learner's entry in the registry ([`crate::algos::LEARNERS`]): what the run pipeline, the
/// help texts and the reports know of it besides its hyper-parameters (its table in
/// [`crate::algos::LearnerTables`], under the same name).
#[derive(Debug, PartialEq, Eq)]
pub struct LearnerEntry {
    /// The name the command line and config files use, and the name of its config table.
    pub name: &'static str,
    /// The name in titles and summaries.
    pub display_name: &'static str,
    /// What it is, with its source, in a few words (`--algo`'s help).
    pub summary: &'static str,
    /// Its named options (`--expectile`), besides `--set NAME.FIELD=VALUE`.
    pub options: &'static [seabo_core::OptionSpec],
    /// The scaling its authors applied to the dataset's own rewards, and to a labeller's
    /// whose rewards are on that scale ([`seabo_core::LabellerKind::LIKE_DATASET_REWARDS`]);
    /// other labellers' rewards are not scaled.
    pub dataset_scaling: RewardScaling,
    /// What it trains on besides the data's transitions.
    pub data: LearnerData,
}

/// What a learner trains on besides the data's transitions ([`LearnerEntry::data`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LearnerData {
    /// Rewards: the dataset's own, or a labeller's from an expert.
    Rewards,
    /// Nothing more (BC): a run takes no expert.
    Transitions,
    /// An expert's demonstrations beside the data, and no rewards (DemoDICE): a run needs an
    /// expert and labels nothing; the batches hold [`crate::Batch::expert_observations`] and
    /// its kin.
    Demonstrations,
}

/// The learning algorithm: one registered learner ([`crate::algos::LEARNERS`]; each learner's
/// module names its own, e.g. `Algo::Iql`). Written as the learner's name (`"iql"`).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Algo(pub(crate) &'static LearnerEntry);

impl Algo {
    /// The learner's registry entry.
    pub fn entry(self) -> &'static LearnerEntry {
        self.0
    }

    /// The name, as the command line and config files spell it (also its config table's).
    pub fn name(self) -> &'static str {
        self.0.name
    }

    /// The name in titles and summaries.
    pub fn display_name(self) -> &'static str {
        self.0.display_name
    }

    /// The algorithm's own reward scaling: what its authors applied to the dataset's rewards
    /// (`labeller` `None`) or to a labeller's.
    pub fn default_scaling(self, labeller: Option<&str>) -> RewardScaling {
        match labeller {
            Some(l) if !crate::labellers::RunLabeller::about(l).like_dataset_rewards => RewardScaling::None,
            _ => self.0.dataset_scaling,
        }
    }
}

impl LearnerEntry {
    /// The entry of the learner called `name` (`display_name` in titles; `summary` in help
    /// texts) that trains on rewards, scales none and has no named options of its own.
    pub const fn new(name: &'static str, display_name: &'static str, summary: &'static str) -> Self {
        Self {
            name,
            display_name,
            summary,
            options: &[],
            dataset_scaling: RewardScaling::None,
            data: LearnerData::Rewards,
        }
    }

    /// This entry with what it trains on ([`LearnerEntry::data`]; rewards unless said).
    pub const fn data(self, data: LearnerData) -> Self {
        Self { data, ..self }
    }

    /// This entry with the scaling of the dataset's rewards ([`LearnerEntry::dataset_scaling`]).
    pub const fn scaling(self, dataset: RewardScaling) -> Self {
        Self { dataset_scaling: dataset, ..self }
    }

    /// This entry with its named options.
    pub const fn options(self, options: &'static [seabo_core::OptionSpec]) -> Self {
        Self { options, ..self }
    }
}

impl std::fmt::Debug for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0.name)
    }
}

/// What every learner keeps besides its networks: its widths, the steps it has taken and the
/// observation normalisation it acts with.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnerCore {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Gradient steps taken.
    pub step: u64,
    /// Applied by [`Learner::act`] (and to training batches).
    pub obs_norm: ObsNorm,
}

impl LearnerCore {
    /// A learner of `obs_dim`-wide observations and `action_dim`-wide actions, at step 0.
    pub fn new(obs_dim: usize, action_dim: usize) -> Result<Self> {
        if obs_dim == 0 || action_dim == 0 {
            return Err(LearnError::Config(format!(
                "obs_dim and action_dim must be positive, got {obs_dim} and {action_dim}"
            )));
        }
        Ok(Self { obs_dim, action_dim, step: 0, obs_norm: ObsNorm::default() })
    }

    /// [`LearnerCore::new`], the device of `backend`'s gradients, and the random stream of the
    /// networks' initialisation (ChaCha8 seeded with `seed`).
    pub(crate) fn start(
        obs_dim: usize,
        action_dim: usize,
        backend: GradientBackend,
        seed: u64,
    ) -> Result<(Self, Device, ChaCha8Rng)> {
        let core = Self::new(obs_dim, action_dim)?;
        Ok((core, backend.device()?, ChaCha8Rng::seed_from_u64(seed)))
    }
}

/// Named statistics of one update (losses, means), averaged and logged by the trainer.
pub type Stats = Vec<(&'static str, f64)>;

/// Refuses the statistics of update `t` when a loss among them (a name ending in `_loss`) is
/// not finite: training diverged, and `hint` says what to check.
pub(crate) fn check_losses(stats: &Stats, t: u64, hint: &str) -> Result<()> {
    if stats.iter().any(|(k, v)| k.ends_with("_loss") && !v.is_finite()) {
        return Err(LearnError::Dataset(format!("training diverged at step {t}: {stats:?} ({hint})")));
    }
    Ok(())
}

/// A learner: parameters, targets, optimiser state and step counter of one algorithm.
///
/// Tensor names (in [`Learner::export`], and so in checkpoints) are `NETWORK.LAYER.KIND`,
/// e.g. `actor.0.weight`, with weights in PyTorch's `nn.Linear` layout (`out x in`) and
/// biases `out`; target networks are prefixed `target_`, Adam moments `adam_m.` / `adam_v.`.
pub trait Learner: Send {
    /// One gradient step on `batch` (observations already normalised).
    fn update(&mut self, batch: &Batch) -> Result<Stats>;
    /// Deterministic actions in `[-1, 1]` for raw observations (row-major, `n x obs_dim`).
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>>;
    /// Every tensor of the learner state.
    fn export(&self) -> Vec<NamedArray>;
    /// Replaces the learner state by `arrays` (as made by [`Learner::export`]) at `step`.
    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()>;
    /// The widths, step count and observation normalisation.
    fn core(&self) -> &LearnerCore;
    /// [`Learner::core`], to change.
    fn core_mut(&mut self) -> &mut LearnerCore;
    /// Gradient steps taken.
    fn step(&self) -> u64 {
        self.core().step
    }
    /// Observation width.
    fn obs_dim(&self) -> usize {
        self.core().obs_dim
    }
    /// Action width.
    fn action_dim(&self) -> usize {
        self.core().action_dim
    }
    /// The observation normalisation applied by [`Learner::act`] (and to training batches).
    fn obs_norm(&self) -> &ObsNorm {
        &self.core().obs_norm
    }
    /// Sets the observation normalisation.
    fn set_obs_norm(&mut self, norm: ObsNorm) {
        self.core_mut().obs_norm = norm;
    }
    /// Switches to the algorithm's online update rule for fine-tuning ([`crate::finetune`]);
    /// refused by learners without an online form.
    fn go_online(&mut self, phase: &OnlinePhase) -> Result<()> {
        let _ = phase;
        Err(no_online_form())
    }
    /// How the learner explores online now (after [`Learner::go_online`]).
    fn exploration(&self) -> Exploration {
        Exploration::none(self.action_dim())
    }
    /// Trains what the learner fits once before its first update (SMODICE's discriminator) on
    /// minibatches that `draw(rows, batch)` samples (`rows` rows of the data and, for a learner
    /// of demonstrations, as many of the expert's and of initial states); returns its
    /// statistics. The trainer calls it before a fresh run's first update (a resumed run's
    /// checkpoint holds what it trained). Nothing, by default.
    fn pretrain(&mut self, draw: &mut dyn FnMut(usize, &mut Batch)) -> Result<Stats> {
        let _ = draw;
        Ok(Vec::new())
    }
    /// The rewards of the data's rows (`observations`: row-major, normalised) for a learner
    /// that makes its own (SMODICE: its discriminator's logits), which the trainer stores in
    /// place of the data's once [`Learner::pretrain`] is done (and again after a resume, from
    /// the checkpoint's state). `None`, by default: the data's rewards stay.
    fn own_rewards(&self, observations: &[f32]) -> Option<Vec<f32>> {
        let _ = observations;
        None
    }
    /// What a learner conditioned on returns (the Decision Transformer) learns of the training
    /// episodes: each one's return of the training rewards and its length, given by the trainer
    /// before the first update of a fresh or resumed run. Nothing, by default.
    fn see_episodes(&mut self, episodes: &[(f64, usize)]) {
        let _ = episodes;
    }
    /// A policy that keeps a history of each running episode (the Decision Transformer's), made
    /// fresh for each evaluation; `None` (every other learner): [`Learner::act`] on each step's
    /// observations.
    fn episode_policy(&self) -> Option<Box<dyn EpisodePolicy + '_>> {
        None
    }
    /// The new sampling priorities of the last update's batch rows, in the batch's order, for
    /// a learner that samples by priority ([`LearnerConfig::prioritized`], TD7's LAP); the
    /// trainer stores them for those rows. `None` (every other learner) leaves them.
    fn priorities(&self) -> Option<&[f32]> {
        None
    }
}

/// [`Learner::go_online`]'s refusal by a learner without an online form.
pub(crate) fn no_online_form() -> LearnError {
    LearnError::Config("this learner has no online form to fine-tune".into())
}

/// The online phase of fine-tuning, as a learner's update rule sees it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnlinePhase {
    /// The learner's step when the online phase began (its offline steps).
    pub start_step: u64,
    /// Online steps planned.
    pub steps: u64,
    /// Decay the weight of a behaviour-cloning term linearly from 1 to 0 over the phase
    /// (TD3+BC); otherwise it is kept.
    pub bc_decay: bool,
}

impl OnlinePhase {
    /// The behaviour-cloning weight at learner step `step`.
    pub fn bc_weight(&self, step: u64) -> f64 {
        if !self.bc_decay {
            return 1.0;
        }
        let done = step.saturating_sub(self.start_step) as f64;
        (1.0 - done / self.steps.max(1) as f64).clamp(0.0, 1.0)
    }
}

/// How a learner explores online: Gaussian noise `clamp(std_j * z, -clip, clip)` on each action
/// dimension `j` of its deterministic action, the result clamped to `[-1, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Exploration {
    /// Per action dimension.
    pub std: Vec<f64>,
    /// Bound of each noise value (infinite: none).
    pub clip: f64,
}

impl Exploration {
    /// No exploration noise on any of `action_dim` dimensions.
    pub fn none(action_dim: usize) -> Self {
        Exploration { std: vec![0.0; action_dim], clip: 0.0 }
    }
}

/// A learner's hyper-parameters, as the registry ([`crate::algos`]) sees them: what the
/// trainer needs besides the learner itself.
pub trait LearnerConfig {
    /// Checks every field, naming the first one out of range.
    fn validate(&self) -> Result<()>;
    /// Minibatch size.
    fn batch_size(&self) -> usize;
    /// The observation normalisation for `dataset` (none when the learner does not normalise).
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm>;
    /// Whether the learner's batches need [`Batch::next_actions`] (ReBRAC's critic penalty).
    fn needs_next_actions(&self) -> bool {
        false
    }
    /// Whether the trainer draws each batch row in proportion to a priority that the learner
    /// reports after each update ([`Learner::priorities`]; every row starts at 1), instead of
    /// uniformly: TD7's LAP.
    fn prioritized(&self) -> bool {
        false
    }
    /// The windows of consecutive steps the learner's batches hold instead of rows, for a
    /// learner of sequences (the Decision Transformer; [`Batch::window`]); `None` by default.
    fn windows(&self) -> Option<WindowSpec> {
        None
    }
    /// A fresh learner for a run of `total_steps` steps, initialised from `seed`.
    fn build(&self, obs_dim: usize, action_dim: usize, total_steps: u64, seed: u64) -> Result<Box<dyn Learner>>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loss_that_is_not_finite_stops_training_with_its_step_and_hint() {
        check_losses(&vec![("q_loss", 1.0), ("q_mean", f64::NAN)], 3, "hint").unwrap();
        let e = check_losses(&vec![("q_loss", 1.0), ("pi_loss", f64::INFINITY)], 3, "lower the rate").unwrap_err();
        let e = e.to_string();
        assert!(e.contains("diverged at step 3") && e.contains("pi_loss") && e.contains("lower the rate"), "{e}");
    }
}
