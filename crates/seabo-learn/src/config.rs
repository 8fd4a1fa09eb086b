//! Hyper-parameters of IQL and of a training run, with the defaults of the IQL and SEABO
//! authors. Every field is serde-(de)serializable, so a TOML file can override any subset.

use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};

/// Kind of actor trained by advantage-weighted regression.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorKind {
    /// `tanh(mlp(s))`, trained with weighted squared error (the authors' deterministic actor).
    Deterministic,
    /// Gaussian with mean `tanh(mlp(s))` and a learned state-independent log-std, trained with
    /// weighted log-likelihood; evaluation uses the mean.
    Gaussian,
}

/// Which implementation computes the gradients. Both run the same math; their results
/// differ only by float rounding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GradientBackend {
    /// Hand-written gradients on `gemm`, in parallel over the networks (CPU; the fastest).
    #[default]
    Fused,
    /// burn's autodiff on its `flex` CPU backend (the reference implementation).
    Burn,
    /// burn's autodiff on the default wgpu adapter (Vulkan, Metal, DX12); needs the cargo
    /// feature `wgpu`.
    Wgpu,
    /// burn's autodiff on CUDA device 0; needs the cargo feature `cuda`.
    Cuda,
}

impl GradientBackend {
    /// Every backend's name, as the command line and config files spell it.
    pub const NAMES: [&'static str; 4] = ["fused", "burn", "wgpu", "cuda"];

    /// The burn device this backend computes on, or an error naming the cargo feature a
    /// GPU backend needs when this build lacks it.
    pub fn device(self) -> Result<burn::tensor::Device> {
        let missing = |feature: &str| {
            Err(LearnError::Config(format!(
                "this build has no `{feature}` backend: rebuild with the cargo feature `{feature}` \
                 (e.g. `cargo install --path crates/seabo-cli --features {feature}`), or use \
                 --gradient-backend fused"
            )))
        };
        match self {
            GradientBackend::Fused | GradientBackend::Burn => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "wgpu")]
            GradientBackend::Wgpu => Ok(burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            GradientBackend::Wgpu => missing("wgpu"),
            #[cfg(feature = "cuda")]
            GradientBackend::Cuda => Ok(burn::tensor::Device::cuda(0)),
            #[cfg(not(feature = "cuda"))]
            GradientBackend::Cuda => missing("cuda"),
        }
    }
}

impl std::str::FromStr for GradientBackend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "fused" => Ok(GradientBackend::Fused),
            "burn" => Ok(GradientBackend::Burn),
            "wgpu" => Ok(GradientBackend::Wgpu),
            "cuda" => Ok(GradientBackend::Cuda),
            o => Err(format!("{o:?}: expected one of {}", GradientBackend::NAMES.join(", "))),
        }
    }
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
}

/// IQL hyper-parameters (Kostrikov et al., 2021; defaults as in the authors' code).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IqlConfig {
    /// Width of each of the two hidden layers of every network.
    pub hidden_size: usize,
    /// Discount factor γ.
    pub discount: f64,
    /// Polyak rate τ of the target critics.
    pub tau: f64,
    /// Expectile of the value regression.
    pub expectile: f64,
    /// Inverse temperature β of advantage-weighted regression.
    pub temperature: f64,
    /// Upper clip of the AWR weights `exp(β (Q - V))`.
    pub max_weight: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam learning rate of the actor (start of the cosine schedule).
    pub actor_lr: f64,
    /// Adam learning rate of the twin critics.
    pub critic_lr: f64,
    /// Adam learning rate of the value network.
    pub value_lr: f64,
    /// Anneal the actor's learning rate with a cosine schedule over the run's steps.
    pub cosine_actor_lr: bool,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Actor kind.
    pub actor: ActorKind,
    /// Lower clip of the Gaussian actor's log-std.
    pub log_std_min: f64,
    /// Upper clip of the Gaussian actor's log-std.
    pub log_std_max: f64,
    /// Dropout rate on the actor's two hidden layers during training (inverted dropout: kept
    /// units scaled by `1 / (1 - rate)`; the masks of step `t` are drawn from the run's seed
    /// and `t`); evaluation never drops. 0 turns it off. The IQL authors used 0.1 for Adroit
    /// and Kitchen.
    pub actor_dropout: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
    /// Normalise observations with the dataset's mean and standard deviation (std floored at
    /// 1e-3); the IQL authors did not for locomotion.
    pub normalize_states: bool,
}

impl Default for IqlConfig {
    fn default() -> Self {
        Self {
            hidden_size: 256,
            discount: 0.99,
            tau: 0.005,
            expectile: 0.7,
            temperature: 3.0,
            max_weight: 100.0,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            cosine_actor_lr: true,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            actor: ActorKind::Deterministic,
            log_std_min: -5.0,
            log_std_max: 2.0,
            actor_dropout: 0.0,
            backend: GradientBackend::Fused,
            normalize_states: false,
        }
    }
}

impl IqlConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(LearnError::Config(m));
        if self.hidden_size == 0 {
            return bad("hidden_size must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad(format!("discount must be in [0, 1], got {}", self.discount));
        }
        if !(0.0..=1.0).contains(&self.tau) {
            return bad(format!("tau must be in [0, 1], got {}", self.tau));
        }
        if !(self.expectile > 0.0 && self.expectile < 1.0) {
            return bad(format!("expectile must be in (0, 1), got {}", self.expectile));
        }
        if !(self.temperature.is_finite() && self.temperature >= 0.0) {
            return bad(format!("temperature must be finite and >= 0, got {}", self.temperature));
        }
        if !(self.max_weight > 0.0) {
            return bad(format!("max_weight must be > 0, got {}", self.max_weight));
        }
        if self.batch_size == 0 {
            return bad("batch_size must be at least 1".into());
        }
        for (name, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr), ("value_lr", self.value_lr)] {
            if !(lr.is_finite() && lr >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {lr}"));
            }
        }
        if !(0.0..1.0).contains(&self.adam_beta1) || !(0.0..1.0).contains(&self.adam_beta2) {
            return bad("adam_beta1 and adam_beta2 must be in [0, 1)".into());
        }
        if !(self.adam_eps > 0.0) {
            return bad("adam_eps must be > 0".into());
        }
        if !(self.log_std_min < self.log_std_max) {
            return bad("log_std_min must be below log_std_max".into());
        }
        if !(0.0..1.0).contains(&self.actor_dropout) {
            return bad(format!("actor_dropout must be in [0, 1), got {}", self.actor_dropout));
        }
        // A GPU backend missing from this build fails here, before a run writes anything.
        self.backend.device()?;
        Ok(())
    }
}

/// The learning algorithm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Implicit Q-Learning (Kostrikov et al., 2021), the SEABO paper's main base learner.
    #[default]
    Iql,
    /// TD3+BC (Fujimoto & Gu, 2021), the SEABO paper's second base learner.
    Td3bc,
    /// Behaviour cloning: TD3+BC's actor on the squared error to the dataset's actions; no rewards.
    Bc,
}

impl Algo {
    /// Every algorithm's name, as the command line and config files spell it.
    pub const NAMES: [&'static str; 3] = ["iql", "td3bc", "bc"];

    /// The algorithm's own reward scaling: what its authors applied to `source` rewards.
    pub fn default_scaling(self, seabo: bool) -> RewardScaling {
        match (self, seabo) {
            // IQL's locomotion scaling for true rewards; SEABO rewards are used as they are.
            (Algo::Iql, false) => RewardScaling::Locomotion,
            _ => RewardScaling::None,
        }
    }

    /// The name in titles and summaries.
    pub fn display_name(self) -> &'static str {
        match self {
            Algo::Iql => "IQL",
            Algo::Td3bc => "TD3+BC",
            Algo::Bc => "BC",
        }
    }

    /// The config table holding the algorithm called `name`'s hyper-parameters.
    pub fn table_of(name: &str) -> &'static str {
        match name {
            "td3bc" => "td3bc",
            "bc" => "bc",
            _ => "iql",
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        serde_json::from_value(serde_json::Value::String(s.to_string()))
            .map_err(|_| format!("{s:?}: expected one of {}", Algo::NAMES.join(", ")))
    }
}

/// How rewards are rescaled before training; `None` fields take the algorithm's default
/// ([`Algo::default_scaling`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Scaling applied to the dataset's own rewards [the algorithm's: IQL locomotion].
    pub dataset_scaling: Option<RewardScaling>,
    /// Scaling applied to SEABO rewards (already in `[0, alpha]`) [the algorithm's: none].
    pub seabo_scaling: Option<RewardScaling>,
}

/// Evaluation in the dataset's environment during training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate every this many steps (0: only at the end).
    pub every: u64,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Episodes run in lockstep as one policy batch (`None`: all of them).
    pub lockstep: Option<usize>,
    /// Standard deviation of Gaussian noise added to every observation the policy sees
    /// (the stochastic-environment setting of the SEABO authors' rebuttal); 0 for none.
    pub obs_noise: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { every: 5000, episodes: 10, lockstep: None, obs_noise: 0.0 }
    }
}

/// A training run: the algorithm, its length, seeding, evaluation, logging and checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The learning algorithm.
    pub algo: Algo,
    /// Number of gradient steps.
    pub steps: u64,
    /// Seed of parameter initialisation, minibatch sampling and evaluation episodes.
    pub seed: u64,
    /// Write a checkpoint every this many steps (0: only at the end).
    pub checkpoint_every: u64,
    /// Average the training losses over and log them every this many steps.
    pub log_every: u64,
    /// Reward handling.
    pub reward: RewardConfig,
    /// Evaluation.
    pub eval: EvalConfig,
    /// Also write TensorBoard event files (`RUN_DIR/tensorboard/`, with the `tensorboardX`
    /// package) beside `metrics.jsonl`.
    pub tensorboard: bool,
    /// Also log to this Weights & Biases project (the `wandb` package; `WANDB_MODE=offline`
    /// works without network).
    pub wandb: Option<String>,
    /// IQL hyper-parameters.
    pub iql: IqlConfig,
    /// TD3+BC hyper-parameters.
    pub td3bc: crate::td3bc::Td3BcConfig,
    /// BC hyper-parameters.
    pub bc: crate::bc::BcConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::default(),
            steps: 1_000_000,
            seed: 0,
            checkpoint_every: 50_000,
            log_every: 1000,
            reward: RewardConfig::default(),
            eval: EvalConfig::default(),
            tensorboard: false,
            wandb: None,
            iql: IqlConfig::default(),
            td3bc: crate::td3bc::Td3BcConfig::default(),
            bc: crate::bc::BcConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            return Err(LearnError::Config("steps must be at least 1".into()));
        }
        if self.log_every == 0 {
            return Err(LearnError::Config("log_every must be at least 1".into()));
        }
        if self.eval.episodes == 0 {
            return Err(LearnError::Config(
                "eval.episodes must be at least 1 (to train without evaluating, pass --no-eval)".into(),
            ));
        }
        if self.eval.lockstep == Some(0) {
            return Err(LearnError::Config("eval.lockstep must be at least 1".into()));
        }
        if !(self.eval.obs_noise.is_finite() && self.eval.obs_noise >= 0.0) {
            return Err(LearnError::Config(format!(
                "eval.obs_noise must be finite and >= 0, got {}",
                self.eval.obs_noise
            )));
        }
        match self.algo {
            Algo::Iql => self.iql.validate(),
            Algo::Td3bc => self.td3bc.validate(),
            Algo::Bc => self.bc.validate(),
        }
    }

    /// The observation normalisation of this run's algorithm for `dataset` (none when its
    /// `normalize_states` is off).
    pub fn obs_norm(&self, dataset: &crate::OfflineDataset) -> Result<crate::ObsNorm> {
        match self.algo {
            Algo::Iql if self.iql.normalize_states => {
                let (m, s) = dataset.observation_stats();
                crate::ObsNorm::new(m, s, dataset.obs_dim)
            }
            Algo::Iql => Ok(crate::ObsNorm::default()),
            Algo::Td3bc => self.td3bc.obs_norm(dataset),
            Algo::Bc => self.bc.obs_norm(dataset),
        }
    }

    /// The scaling of the training rewards (`seabo`: SEABO rewards, else the dataset's).
    pub fn reward_scaling(&self, seabo: bool) -> RewardScaling {
        let set = if seabo { self.reward.seabo_scaling } else { self.reward.dataset_scaling };
        set.unwrap_or_else(|| self.algo.default_scaling(seabo))
    }

    /// Minibatch size of the chosen algorithm.
    pub fn batch_size(&self) -> usize {
        match self.algo {
            Algo::Iql => self.iql.batch_size,
            Algo::Td3bc => self.td3bc.batch_size,
            Algo::Bc => self.bc.batch_size,
        }
    }

    /// Parses a TOML document; fields it leaves out keep their defaults.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| LearnError::Config(format!("TOML: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Serialises to TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).expect("TrainConfig always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_parse_and_gpu_ones_name_their_feature() {
        for name in GradientBackend::NAMES {
            let b: GradientBackend = name.parse().unwrap();
            assert_eq!(serde_json::to_string(&b).unwrap(), format!("\"{name}\""));
        }
        assert!("gpu".parse::<GradientBackend>().unwrap_err().contains("fused, burn, wgpu, cuda"));
        assert!(GradientBackend::Fused.device().is_ok() && GradientBackend::Burn.device().is_ok());
        #[cfg(not(feature = "cuda"))]
        {
            let e = GradientBackend::Cuda.device().unwrap_err().to_string();
            assert!(e.contains("cargo feature `cuda`") && e.contains("--gradient-backend fused"), "{e}");
        }
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = TrainConfig::default();
        assert_eq!(c.steps, 1_000_000);
        assert_eq!(c.iql.expectile, 0.7);
        assert_eq!(c.iql.temperature, 3.0);
        assert_eq!(c.iql.batch_size, 256);
        assert_eq!(c.iql.discount, 0.99);
        assert_eq!(c.iql.tau, 0.005);
        assert_eq!(c.iql.actor_dropout, 0.0);
        assert_eq!(c.algo, Algo::Iql);
        assert_eq!(c.reward_scaling(false), RewardScaling::Locomotion);
        assert_eq!(c.reward_scaling(true), RewardScaling::None);
        assert!(!c.iql.normalize_states && c.td3bc.normalize_states);
        assert_eq!((c.td3bc.alpha, c.td3bc.policy_noise, c.td3bc.noise_clip, c.td3bc.policy_delay), (2.5, 0.2, 0.5, 2));
    }

    #[test]
    fn toml_overrides_a_subset_and_roundtrips() {
        let c = TrainConfig::from_toml_str("steps = 10\n[iql]\nexpectile = 0.9\nactor = \"gaussian\"\n").unwrap();
        assert_eq!(c.steps, 10);
        assert_eq!(c.iql.expectile, 0.9);
        assert_eq!(c.iql.actor, ActorKind::Gaussian);
        assert_eq!(c.iql.temperature, 3.0);
        let back = TrainConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn bad_values_are_named() {
        let e = TrainConfig::from_toml_str("[iql]\nexpectile = 1.5\n").unwrap_err().to_string();
        assert!(e.contains("expectile"), "{e}");
        let e = TrainConfig::from_toml_str("[iql]\nactor_dropout = 1.0\n").unwrap_err().to_string();
        assert!(e.contains("actor_dropout must be in [0, 1), got 1"), "{e}");
        let e = TrainConfig::from_toml_str("[eval]\nepisodes = 0\n").unwrap_err().to_string();
        assert!(e.contains("eval.episodes must be at least 1"), "{e}");
        let e = TrainConfig::from_toml_str("stepz = 3\n").unwrap_err().to_string();
        assert!(e.contains("stepz"), "{e}");
    }
}
