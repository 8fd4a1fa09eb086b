//! # seabo-learn
//!
//! The learners of seabo side by side ([`algos`]: Implicit Q-Learning (Kostrikov et al., 2021)
//! and TD3+BC (Fujimoto & Gu, 2021) as the SEABO authors ran them, and behaviour cloning), on
//! shared building blocks ([`nets`]), one trainer ([`train`]), checkpoints ([`checkpoint`],
//! safetensors) and Gymnasium evaluation.
//! [`run`] is the run pipeline that `seabo train`, `seabo.train()` and sweeps share: a typed
//! [`RunRequest`] (dataset, reward source, learner config, evaluation, run directory) in, a
//! run directory out.

pub mod algos;
pub mod backend;
pub mod config;
pub mod dataset;
pub mod error;
pub mod finetune;
pub mod labellers;
pub mod learner;
pub mod machine;
pub mod nets;
pub mod overlay;
pub mod presets;
mod priorities;
pub mod run;
pub mod windows;

/// The former module paths of the learners.
pub use algos::iql::agent;
#[cfg(feature = "burn-reference")]
pub use algos::iql::losses;
pub use algos::{bc, td3bc};

pub use agent::{IqlAgent, UpdateStats};
pub use algos::iql::{ActorKind, IqlConfig};
pub use config::{Algo, EvalConfig, GradientBackend, RewardConfig, RewardScaling, TrainConfig};
pub use dataset::{scale_rewards, OfflineDataset};
pub use error::{LearnError, Result};
pub use nets::{Batch, NamedArray, ObsNorm};
pub mod checkpoint;
pub mod eval;
pub mod train;

pub use config::new_learner;
pub use eval::{EpisodePolicy, Evaluator, Policy, PolicyInput};
pub use learner::{Learner, LearnerConfig, LearnerData, Stats};
pub use run::{run, Rewards, RunHooks, RunRecord, RunReport, RunRequest, RunSpec};
pub use train::{evaluate_run, train, EvalRecord, TrainOptions, TrainSummary};
#[cfg(feature = "python")]
pub mod gym;
