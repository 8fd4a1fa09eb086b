//! Dataset functions of `seabo._core`: the annotate pipeline of seabo-data and the `seabo`
//! command line, so that `seabo.datasets` and the `seabo` console script run the same Rust code.
//!
//! Wire it with `datasets::register(m)?;` in the `#[pymodule]` and these dependencies in
//! seabo-py's Cargo.toml: `seabo-data = { path = "../seabo-data" }`, `seabo-cli = { path = "../seabo-cli" }`.

use std::path::PathBuf;

use pyo3::exceptions::{PyFileExistsError, PyFileNotFoundError, PyKeyboardInterrupt, PyNotImplementedError, PyValueError};
use pyo3::prelude::*;
use seabo_core::SeaboConfig;
use seabo_data::{AnnotateOptions, D4rlOptions, DataError, ExpertSelect, ExpertSpec, Format, Progress};

fn data_error(e: DataError) -> PyErr {
    let msg = e.to_string();
    match e {
        DataError::NotFound { .. } => PyFileNotFoundError::new_err(msg),
        DataError::Exists { .. } => PyFileExistsError::new_err(msg),
        DataError::Unsupported { .. } => PyNotImplementedError::new_err(msg),
        DataError::Interrupted => PyKeyboardInterrupt::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// Relabels `dataset` with SEABO rewards into the new Minari dataset `out_id`; returns the
/// report as a JSON string. `expert` is a dataset id/path or `"self"`.
#[pyfunction]
#[pyo3(signature = (dataset, expert, out_id, *, expert_episodes=None, expert_ids=None, format=None, force=false, root=None, env_id=None, progress=true, config_json=None))]
#[allow(clippy::too_many_arguments)]
fn _annotate_dataset(
    py: Python<'_>,
    dataset: String,
    expert: String,
    out_id: String,
    expert_episodes: Option<usize>,
    expert_ids: Option<Vec<usize>>,
    format: Option<String>,
    force: bool,
    root: Option<PathBuf>,
    env_id: Option<String>,
    progress: bool,
    config_json: Option<String>,
) -> PyResult<String> {
    let config: SeaboConfig = match config_json {
        Some(s) => serde_json::from_str(&s).map_err(|e| PyValueError::new_err(format!("invalid SEABO config: {e}")))?,
        None => SeaboConfig::default(),
    };
    let select = match (expert_ids, expert_episodes) {
        (Some(ids), _) => ExpertSelect::Ids(ids),
        (None, Some(n)) => ExpertSelect::Best(n),
        (None, None) => ExpertSelect::Best(1),
    };
    let format = format.map(|f| f.parse::<Format>()).transpose().map_err(data_error)?;
    let opts = AnnotateOptions {
        dataset,
        expert: ExpertSpec { dataset: (expert != "self").then_some(expert), select },
        out_id,
        config,
        format,
        force,
        root,
        d4rl: D4rlOptions { env_id, max_episode_steps: None },
    };
    let progress = if progress { Progress::stderr() } else { Progress::hidden() };
    let report = py.detach(|| seabo_data::annotate(&opts, &progress)).map_err(data_error)?;
    serde_json::to_string(&report).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Runs the `seabo` command line with `argv` (program name first); returns its exit code.
#[pyfunction]
fn _cli_main(py: Python<'_>, argv: Vec<String>) -> i32 {
    py.detach(|| seabo_cli::run(argv))
}

/// Adds the dataset functions to `seabo._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_annotate_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(_cli_main, m)?)?;
    Ok(())
}
