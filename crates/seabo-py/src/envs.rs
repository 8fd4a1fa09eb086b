//! The embedded environment specs (`envs/*.toml`, crate seabo-envs) for `seabo.envs`.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// Every registered environment spec as one JSON list (id, base_id, expert_dataset,
/// expert_episodes, seabo), sorted by id.
#[pyfunction]
fn _env_specs() -> PyResult<String> {
    let specs = seabo_envs::all().map_err(|e| PyValueError::new_err(e.to_string()))?;
    serde_json::to_string(&specs).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Adds the spec function to `seabo._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_env_specs, m)?)
}
