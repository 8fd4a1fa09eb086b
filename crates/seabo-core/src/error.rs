//! The one error type of the kernel.

/// Everything that can go wrong when building an index or querying it.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SeaboError {
    /// The expert has no transitions to search.
    #[error("the expert has no transitions: pass at least one (s, a, s') row")]
    EmptyExpert,
    /// `k` is larger than the number of expert transitions (k = 0 is an [`SeaboError::InvalidConfig`]).
    #[error("k = {k} is invalid for an expert with {expert_len} transitions: k must be between 1 and {expert_len}")]
    InvalidK { k: usize, expert_len: usize },
    /// Query keys are not as wide as the expert keys.
    #[error("key width mismatch: the expert keys have {expected} columns but the {what} have {found}")]
    WidthMismatch { what: &'static str, expected: usize, found: usize },
    /// A flat buffer whose length is not a multiple of its row width, or arrays with different row counts.
    #[error("shape error: {0}")]
    Shape(String),
    /// NaN or infinity in the data.
    #[error("{what} contain a non-finite value ({value}) at row {row}, column {col}")]
    NonFinite { what: &'static str, row: usize, col: usize, value: f64 },
    /// A configuration value out of range.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
    /// The cosine metric needs vectors of non-zero length.
    #[error("{what} row {row} has zero length, so its cosine distance is undefined; use metric \"euclidean\" or \"manhattan\"")]
    ZeroNorm { what: &'static str, row: usize },
    /// A backend was forced that cannot serve this request.
    #[error("backend {backend} cannot serve this request: {reason}")]
    BackendUnavailable { backend: &'static str, reason: String },
}

/// Result alias for the kernel.
pub type Result<T> = std::result::Result<T, SeaboError>;
