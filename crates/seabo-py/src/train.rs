//! `seabo.train(...)`: the `seabo train` command run in-process, evaluating in the host
//! interpreter's Gymnasium, returning its report instead of printing it.

use clap::Parser;
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use seabo_cli::{Cli, Command};

/// Parses `argv` (`["seabo", "train", ...]`) with the command's own parser, trains, and returns
/// the report as JSON. Usage errors raise `ValueError`, Ctrl-C `KeyboardInterrupt` (the run keeps
/// a checkpoint to resume), anything else `RuntimeError` with the whole cause chain.
#[pyfunction]
fn _train(py: Python<'_>, argv: Vec<String>) -> PyResult<String> {
    let cli = Cli::try_parse_from(argv).map_err(|e| PyValueError::new_err(e.render().to_string()))?;
    let Command::Train(args) = cli.command else {
        return Err(PyValueError::new_err("_train runs only `seabo train`"));
    };
    // Ctrl-C stops the run the Python way (see `datasets::interruptible`)
    let report = crate::datasets::interruptible(py, || {
        seabo_data::atomic::reset_cancel();
        seabo_cli::cmd::train::train(&args)
    })?
    .map_err(|e| {
        let msg = format!("{e:#}");
        if matches!(e.downcast_ref::<seabo_data::DataError>(), Some(seabo_data::DataError::Interrupted)) {
            PyKeyboardInterrupt::new_err(msg)
        } else {
            PyRuntimeError::new_err(msg)
        }
    })?;
    serde_json::to_string(&report).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Adds the training function to `seabo._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_train, m)?)
}
