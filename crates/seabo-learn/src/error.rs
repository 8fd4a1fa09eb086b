//! Errors of the learners and the run pipeline.

use std::path::PathBuf;

/// Everything that can go wrong while building, training, saving or evaluating a learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid config: {0}")]
    Config(String),
    /// The run directory already holds a run.
    #[error("{dir} already holds a run; continue it with --resume {dir} (seabo.train(resume=...)) or choose another --out", dir = .0.display())]
    RunExists(PathBuf),
    /// The dataset is malformed (array lengths disagree, non-finite values, no transitions…).
    #[error("invalid dataset: {0}")]
    Dataset(String),
    /// The action space is not a bounded continuous Box (e.g. Discrete), which the learners
    /// cannot act in.
    #[error("unsupported action space: {0} (the learners need bounded continuous Box actions)")]
    ActionSpace(String),
    /// The SEABO reward kernel refused its input.
    #[error(transparent)]
    Seabo(#[from] seabo_core::SeaboError),
    /// Reading the dataset or the expert failed, or a long loop was interrupted (Ctrl-C):
    /// [`seabo_data::DataError::Interrupted`] is the one interruption error of seabo.
    #[error(transparent)]
    Data(#[from] seabo_data::DataError),
    /// A checkpoint could not be read, or does not fit this agent.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Evaluation in the environment failed (Gymnasium missing, unknown env id, …).
    #[error("evaluation: {0}")]
    Eval(String),
    /// A file-system operation failed.
    #[error("{context}")]
    Io {
        /// What was being done, with the path.
        context: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON or TOML file could not be parsed or written.
    #[error("{0}")]
    Format(String),
}

impl LearnError {
    /// Whether this is a stop on request (Ctrl-C), after which a run can be resumed.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, LearnError::Data(seabo_data::DataError::Interrupted))
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, LearnError>;

/// Wraps an I/O error with what was being done.
pub(crate) fn io_err(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> LearnError {
    let context = context.into();
    move |source| LearnError::Io { context, source }
}
