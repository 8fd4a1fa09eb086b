//! `seabo._core`: the Rust kernel seen from Python. numpy in, numpy out; every kernel error
//! becomes a `ValueError` carrying its message; no panic crosses the boundary.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
/// mimalloc keeps the trainer's MiB-sized tensors instead of returning them to the kernel
/// (Rust allocations only; Python and numpy keep their own allocators).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod datasets;
mod envs;
mod labellers;
mod train;

use seabo_core::{build_keys, key_width, ExpertIndex, KeyMode, SeaboConfig, SeaboError, Transitions};

fn value_error(e: SeaboError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A C-contiguous float64 view of any array-like (zero-copy for C-contiguous float64 input).
struct Matrix<'py> {
    array: PyReadonlyArray2<'py, f64>,
}

impl<'py> Matrix<'py> {
    fn new(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Self> {
        let np = obj.py().import("numpy")?;
        let converted = np
            .call_method1("ascontiguousarray", (obj, "float64"))
            .map_err(|e| PyValueError::new_err(format!("{name} must be a numeric array: {e}")))?;
        let ndim: usize = converted.getattr("ndim")?.extract()?;
        if ndim != 2 {
            let shape: Vec<usize> = converted.getattr("shape")?.extract()?;
            return Err(PyValueError::new_err(format!(
                "{name} must be a 2-D array (rows, columns), got shape {shape:?}; reshape a single row with x[None, :]"
            )));
        }
        Ok(Self { array: converted.extract()? })
    }
    fn rows(&self) -> usize {
        self.array.shape()[0]
    }
    fn cols(&self) -> usize {
        self.array.shape()[1]
    }
    fn slice(&self) -> &[f64] {
        self.array.as_slice().expect("ascontiguousarray returns a C-contiguous array")
    }
}

fn optional_matrix<'py>(obj: Option<&Bound<'py, PyAny>>, name: &str) -> PyResult<Option<Matrix<'py>>> {
    match obj {
        Some(o) if !o.is_none() => Ok(Some(Matrix::new(o, name)?)),
        _ => Ok(None),
    }
}

/// A 1-D float vector from a numpy array (float64 or float32, read without a numpy call) or
/// any 1-D array-like.
fn vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    // `cast` tests the type without building an exception, as a failed `extract` would: the
    // wrappers call this three times per env step, mostly with float32 actions.
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        return Ok(a.readonly().as_array().to_vec());
    }
    if let Ok(a) = obj.cast::<PyArray1<f32>>() {
        return Ok(a.readonly().as_array().iter().map(|&x| x as f64).collect());
    }
    let converted = obj
        .py()
        .import("numpy")?
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| PyValueError::new_err(format!("{name} must be a numeric array: {e}")))?;
    let a = converted.extract::<numpy::PyReadonlyArray1<'_, f64>>().map_err(|_| {
        PyValueError::new_err(format!("{name} must be a 1-D array (one transition); use rewards() for a batch of rows"))
    })?;
    Ok(a.as_array().to_vec())
}

/// [`vector`], appended to `out`; returns how many values it appended.
fn append_vector(obj: &Bound<'_, PyAny>, name: &str, out: &mut Vec<f64>) -> PyResult<usize> {
    let start = out.len();
    // Contiguous arrays are copied straight from their buffer, skipping rust-numpy's borrow
    // registry (a shared-borrow bookkeeping round trip that costs about as much as the search).
    // SAFETY: the GIL is held for the whole copy, and nothing in this extension ever borrows a
    // caller's array mutably, so no Rust reference aliases the data while it is read.
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        match unsafe { a.as_slice() } {
            Ok(s) => out.extend_from_slice(s),
            Err(_) => out.extend(a.readonly().as_array().iter()),
        }
    } else if let Ok(a) = obj.cast::<PyArray1<f32>>() {
        match unsafe { a.as_slice() } {
            Ok(s) => out.extend(s.iter().map(|&x| x as f64)),
            Err(_) => out.extend(a.readonly().as_array().iter().map(|&x| x as f64)),
        }
    } else {
        out.extend(vector(obj, name)?);
    }
    Ok(out.len() - start)
}

/// A Python value as JSON: `None`, a bool, an int, a float, a str (numpy's scalars too), or a
/// list, tuple or str-keyed dict of such values.
pub(crate) fn py_json(v: &Bound<'_, PyAny>) -> PyResult<serde_json::Value> {
    use serde_json::Value;
    if v.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, item) in d.iter() {
            map.insert(k.extract()?, py_json(&item)?);
        }
        return Ok(Value::Object(map));
    }
    if v.cast::<pyo3::types::PyList>().is_ok() || v.cast::<pyo3::types::PyTuple>().is_ok() {
        return Ok(Value::Array(v.try_iter()?.map(|item| py_json(&item?)).collect::<PyResult<_>>()?));
    }
    if let Ok(i) = v.extract::<i64>() {
        return Ok(Value::from(i));
    }
    if let Ok(x) = v.extract::<f64>() {
        // JSON has no NaN or infinity (serde_json would make them null, i.e. "not given").
        return match serde_json::Number::from_f64(x) {
            Some(n) => Ok(Value::Number(n)),
            None => Err(PyValueError::new_err(format!("{} is not a finite number", v.repr()?))),
        };
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(Value::String(s));
    }
    Err(PyTypeError::new_err(format!(
        "expected a number, a string, a bool, or a list or dict of them, got {}",
        v.repr()?
    )))
}

/// The SEABO config of keyword arguments: [`SeaboConfig::default`] with the fields given (a
/// field the config lacks is a `TypeError` naming the fields it has), checked.
fn make_config(config: Option<&Bound<'_, PyDict>>) -> PyResult<SeaboConfig> {
    let mut fields = serde_json::Map::new();
    for (k, v) in config.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        let value = py_json(&v).map_err(|e| {
            let msg = format!("{key}: {}", e.value(v.py()));
            if e.is_instance_of::<PyValueError>(v.py()) {
                PyValueError::new_err(msg)
            } else {
                PyTypeError::new_err(msg)
            }
        })?;
        if !value.is_null() {
            fields.insert(key, value);
        }
    }
    let config: SeaboConfig = serde_path_to_error::deserialize(serde_json::Value::Object(fields)).map_err(|e| {
        let msg = format!("SEABO config: {e}");
        if msg.contains("unknown field") {
            PyTypeError::new_err(msg)
        } else {
            PyValueError::new_err(msg)
        }
    })?;
    config.validate().map_err(value_error)?;
    Ok(config)
}

/// The transitions (observations, actions, next_observations) hold, checked to agree.
fn transitions_of<'m>(
    mode: KeyMode,
    obs: &'m Matrix,
    act: Option<&'m Matrix>,
    next: &'m Matrix,
    action_dim: Option<usize>,
    who: &str,
) -> PyResult<Transitions<'m>> {
    if obs.rows() != next.rows() || act.is_some_and(|a| a.rows() != obs.rows()) {
        return Err(PyValueError::new_err(format!(
            "{who}: arrays disagree on the number of transitions: {} observations, {} actions, {} next_observations",
            obs.rows(),
            act.map_or(0, |a| a.rows()),
            next.rows()
        )));
    }
    if next.cols() != obs.cols() {
        return Err(PyValueError::new_err(format!(
            "{who}: observations have {} columns but next_observations have {}",
            obs.cols(),
            next.cols()
        )));
    }
    let action_dim = match (act, action_dim) {
        (Some(a), _) => a.cols(),
        (None, Some(d)) if mode == KeyMode::Ss => d,
        (None, _) if mode == KeyMode::Ss => {
            return Err(PyValueError::new_err(format!(
                "{who}: without actions, pass action_dim= (|A|, by which the reward divides the distance)"
            )))
        }
        (None, _) => {
            return Err(PyValueError::new_err(format!(
                "{who}: mode {mode} keys hold actions: pass actions, or use mode=\"ss\" (s, s') with action_dim="
            )))
        }
    };
    Ok(Transitions {
        observations: obs.slice(),
        actions: act.map(|a| a.slice()).unwrap_or(&[]),
        next_observations: next.slice(),
        obs_dim: obs.cols(),
        action_dim,
    })
}

/// SEABO reward annotator: an index over one expert's transitions.
///
/// The reward of a transition is ``alpha * exp(-beta * d / |A|) - bias * alpha`` where ``d`` is
/// the distance from its key ``(s, a, s')`` (or ``(s, a)``, ``(s, s')``) to the k-th nearest
/// expert key. Arrays may be float32 or float64 (any array-like); rewards are float64.
///
/// Example:
///     >>> import numpy as np, seabo
///     >>> obs = np.zeros((4, 2)); act = np.zeros((4, 1)); nxt = np.ones((4, 2))
///     >>> ann = seabo.Annotator(obs, act, nxt)
///     >>> ann.rewards(obs, act, nxt)
///     array([1., 1., 1., 1.])
#[pyclass(module = "seabo._core", frozen)]
struct Annotator {
    index: ExpertIndex,
    keys: Vec<f64>,
}

#[pymethods]
impl Annotator {
    #[new]
    #[pyo3(signature = (expert_observations, expert_actions, expert_next_observations, *, action_dim=None, **config))]
    fn new(
        py: Python<'_>,
        expert_observations: &Bound<'_, PyAny>,
        expert_actions: Option<&Bound<'_, PyAny>>,
        expert_next_observations: &Bound<'_, PyAny>,
        action_dim: Option<usize>,
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = make_config(config)?;
        let obs = Matrix::new(expert_observations, "expert_observations")?;
        let act = optional_matrix(expert_actions, "expert_actions")?;
        let next = Matrix::new(expert_next_observations, "expert_next_observations")?;
        let t = transitions_of(config.mode, &obs, act.as_ref(), &next, action_dim, "expert")?;
        let keys = build_keys(config.mode, &t).map_err(|e| PyValueError::new_err(format!("expert: {e}")))?;
        let (mode, width) = (config.mode, key_width(config.mode, t.obs_dim, t.action_dim));
        let index = py
            .detach(|| ExpertIndex::new(&keys, width, t.action_dim, config))
            // a NaN is named by the array it is in, not by a column of the key
            .map_err(|e| value_error(e.about_transitions(mode, &t, true)))?;
        Ok(Self { index, keys })
    }

    /// Builds an annotator from a ready ``(n, width)`` key matrix; ``action_dim`` is ``|A|``.
    #[staticmethod]
    #[pyo3(signature = (keys, action_dim, **config))]
    fn from_keys(
        py: Python<'_>,
        keys: &Bound<'_, PyAny>,
        action_dim: usize,
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = make_config(config)?;
        let m = Matrix::new(keys, "keys")?;
        Self::build(py, m.slice().to_vec(), m.cols(), action_dim, config)
    }

    /// SEABO reward of each transition: a float64 array with one entry per row.
    #[pyo3(signature = (observations, actions, next_observations))]
    fn rewards<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        actions: Option<&Bound<'py, PyAny>>,
        next_observations: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.query(py, observations, actions, next_observations, ExpertIndex::rewards_for_transitions)
    }

    /// Distance of each transition's key to its k-th nearest expert key (float64).
    #[pyo3(signature = (observations, actions, next_observations))]
    fn distances<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        actions: Option<&Bound<'py, PyAny>>,
        next_observations: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.query(py, observations, actions, next_observations, ExpertIndex::distances_for_transitions)
    }

    /// SEABO reward of one transition given as 1-D arrays: the per-step call of the Gymnasium
    /// wrappers (no batch to build, float64/float32 numpy arrays read in place).
    #[pyo3(signature = (observation, action, next_observation))]
    fn reward(
        &self,
        observation: &Bound<'_, PyAny>,
        action: Option<&Bound<'_, PyAny>>,
        next_observation: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        let mode = self.index.config().mode;
        if let (KeyMode::Sas, Some(a)) = (mode, action) {
            if !a.is_none() {
                // the wrappers' per-step call: the key (s, a, s') is written in place, one
                // allocation, then searched without the batch machinery
                let mut key = Vec::with_capacity(self.index.width());
                let ns = append_vector(observation, "observation", &mut key)?;
                let na = append_vector(a, "action", &mut key)?;
                let ns2 = append_vector(next_observation, "next_observation", &mut key)?;
                if ns != ns2 {
                    return Err(PyValueError::new_err(format!(
                        "observation has {ns} entries but next_observation has {ns2}"
                    )));
                }
                self.check_query_widths(key_width(mode, ns, na), na)?;
                return self.index.reward_one(&key).map_err(value_error);
            }
        }
        let s = vector(observation, "observation")?;
        let a = match action {
            Some(a) if !a.is_none() => Some(vector(a, "action")?),
            _ => None,
        };
        let s2 = vector(next_observation, "next_observation")?;
        let action_dim = match (&a, mode) {
            (Some(a), _) => a.len(),
            (None, KeyMode::Ss) => self.index.action_dim(),
            (None, _) => return Err(PyValueError::new_err(format!("mode {mode} needs the action"))),
        };
        if s.len() != s2.len() {
            return Err(PyValueError::new_err(format!(
                "observation has {} entries but next_observation has {}",
                s.len(),
                s2.len()
            )));
        }
        let t = Transitions {
            observations: &s,
            actions: a.as_deref().unwrap_or(&[]),
            next_observations: &s2,
            obs_dim: s.len(),
            action_dim,
        };
        self.check_query_widths(key_width(mode, s.len(), action_dim), action_dim)?;
        let key = build_keys(mode, &t).map_err(value_error)?;
        self.index.reward_one(&key).map_err(value_error)
    }

    /// SEABO reward of each row of a ready ``(n, key_width)`` key matrix.
    fn rewards_from_keys<'py>(&self, py: Python<'py>, keys: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = Matrix::new(keys, "keys")?;
        if m.cols() != self.index.width() {
            return Err(value_error(SeaboError::WidthMismatch {
                what: "keys",
                expected: self.index.width(),
                found: m.cols(),
            }));
        }
        let keys = m.slice();
        let out = py.detach(|| self.index.rewards(keys)).map_err(value_error)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// The full config as a dict (alpha, beta, k, mode, metric, divide_by_action_dim, bias, backend,
    /// hnsw_m, hnsw_ef_construction, hnsw_ef_search).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, self.index.config())
    }

    /// Width of one key.
    #[getter]
    fn key_width(&self) -> usize {
        self.index.width()
    }
    /// ``|A|``, the action dimension the squashing divides by.
    #[getter]
    fn action_dim(&self) -> usize {
        self.index.action_dim()
    }
    /// Number of expert transitions in the index.
    #[getter]
    fn expert_size(&self) -> usize {
        self.index.len()
    }
    /// The search backend in use ("kdtree", "brute", "pca"; "hnsw" only when asked for).
    #[getter]
    fn backend(&self) -> String {
        self.index.backend().to_string()
    }

    fn __len__(&self) -> usize {
        self.index.len()
    }

    fn __repr__(&self) -> String {
        let c = self.index.config();
        format!(
            "Annotator(expert_size={}, key_width={}, action_dim={}, mode={:?}, metric={:?}, k={}, alpha={}, beta={}, bias={}, backend={:?})",
            self.index.len(),
            self.index.width(),
            self.index.action_dim(),
            c.mode.to_string(),
            c.metric.to_string(),
            c.k,
            c.alpha,
            c.beta,
            c.bias,
            self.index.backend().to_string()
        )
    }

    /// Pickles as its expert keys plus config (the index is rebuilt on load).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let py = slf.py();
        let this = slf.get();
        let width = this.index.width();
        let keys = PyArray1::from_slice(py, &this.keys).reshape([this.keys.len() / width, width])?;
        let ctor = py.import("seabo._core")?.getattr("_annotator_from_state")?;
        let args = (keys, this.index.action_dim(), this.config(py)?).into_pyobject(py)?.into_any();
        Ok((ctor, args))
    }
}

impl Annotator {
    fn build(py: Python<'_>, keys: Vec<f64>, width: usize, action_dim: usize, config: SeaboConfig) -> PyResult<Self> {
        let index = py.detach(|| ExpertIndex::new(&keys, width, action_dim, config)).map_err(value_error)?;
        Ok(Self { index, keys })
    }

    /// Runs `kernel` on transitions given as arrays, with the GIL released. Their keys are built
    /// chunk by chunk inside the search (no key matrix: 1M Hopper transitions would need 200 MB),
    /// and the kernel checks their widths against the expert's.
    fn query<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        act: Option<&Bound<'py, PyAny>>,
        next: &Bound<'py, PyAny>,
        kernel: fn(&ExpertIndex, &Transitions<'_>) -> seabo_core::Result<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let obs = Matrix::new(obs, "observations")?;
        let act = optional_matrix(act, "actions")?;
        let next = Matrix::new(next, "next_observations")?;
        let mode = self.index.config().mode;
        let t = transitions_of(mode, &obs, act.as_ref(), &next, Some(self.index.action_dim()), "queries")?;
        let out = py.detach(|| kernel(&self.index, &t)).map_err(value_error)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Errors when queries' keys or actions are not as wide as the expert's.
    fn check_query_widths(&self, width: usize, action_dim: usize) -> PyResult<()> {
        if width != self.index.width() {
            return Err(value_error(SeaboError::WidthMismatch {
                what: "queries' keys",
                expected: self.index.width(),
                found: width,
            }));
        }
        if self.index.config().mode != KeyMode::Ss && action_dim != self.index.action_dim() {
            return Err(PyValueError::new_err(format!(
                "the expert's actions have {} columns but the queries' have {action_dim}",
                self.index.action_dim()
            )));
        }
        Ok(())
    }
}

/// Rebuilds a pickled [`Annotator`].
#[pyfunction]
fn _annotator_from_state(
    py: Python<'_>,
    keys: &Bound<'_, PyAny>,
    action_dim: usize,
    config: &Bound<'_, PyDict>,
) -> PyResult<Annotator> {
    // pickles from before the hnsw backend lack its keys: the defaults fill them in
    let config = make_config(Some(config))?;
    let m = Matrix::new(keys, "keys")?;
    Annotator::build(py, m.slice().to_vec(), m.cols(), action_dim, config)
}

/// A kernel config as the dict `Annotator.config` returns (its serde fields).
fn config_dict<'py>(py: Python<'py>, c: &SeaboConfig) -> PyResult<Bound<'py, PyDict>> {
    let json = serde_json::to_string(c).expect("SeaboConfig serialises");
    Ok(py.import("json")?.call_method1("loads", (json,))?.cast_into::<PyDict>()?)
}

/// `SeaboConfig::default()` as a dict: the one source of the reward defaults Python fills in.
#[pyfunction]
fn _seabo_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    config_dict(py, &SeaboConfig::default())
}

/// The compiled core of seabo.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Annotator>()?;
    m.add_class::<labellers::Labeller>()?;
    m.add_class::<labellers::PwilRewarder>()?;
    m.add_function(wrap_pyfunction!(_annotator_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_seabo_defaults, m)?)?;
    datasets::register(m)?;
    envs::register(m)?;
    train::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
