//! Every labeller of [`seabo_core::labeller`] over numpy episodes (`Labeller`), and PWIL's
//! online rewarder for the Gymnasium wrappers (`PwilRewarder`).

use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use seabo_core::labeller::{PwilConfig, PwilRewarder as CorePwil};
use seabo_core::{Episodes, LabellerConfig, SeaboError, Transitions};

use crate::{vector, Matrix};

fn value_error(e: SeaboError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A labeller config from its JSON (`{"name": "otr", ...}`).
fn config_of(json: &str) -> PyResult<LabellerConfig> {
    let c: LabellerConfig = serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("labeller: {e}")))?;
    c.validate().map_err(value_error)?;
    Ok(c)
}

/// Episodes given as stacked `(observations, actions, next_observations)` and their lengths.
struct Stacked<'py> {
    obs: Matrix<'py>,
    act: Matrix<'py>,
    next: Matrix<'py>,
    lengths: Vec<usize>,
}

impl<'py> Stacked<'py> {
    fn new(
        observations: &Bound<'py, PyAny>,
        actions: &Bound<'py, PyAny>,
        next_observations: &Bound<'py, PyAny>,
        lengths: Vec<usize>,
        who: &str,
    ) -> PyResult<Self> {
        let s = Self {
            obs: Matrix::new(observations, &format!("{who} observations"))?,
            act: Matrix::new(actions, &format!("{who} actions"))?,
            next: Matrix::new(next_observations, &format!("{who} next_observations"))?,
            lengths,
        };
        if s.obs.rows() != s.act.rows() || s.obs.rows() != s.next.rows() || s.obs.cols() != s.next.cols() {
            return Err(PyValueError::new_err(format!(
                "{who}: observations {:?}, actions {:?} and next_observations {:?} disagree",
                (s.obs.rows(), s.obs.cols()),
                (s.act.rows(), s.act.cols()),
                (s.next.rows(), s.next.cols())
            )));
        }
        Ok(s)
    }

    fn episodes(&self) -> Episodes<'_> {
        Episodes::one(
            Transitions {
                observations: self.obs.slice(),
                actions: self.act.slice(),
                next_observations: self.next.slice(),
                obs_dim: self.obs.cols(),
                action_dim: self.act.cols(),
            },
            &self.lengths,
        )
    }
}

/// A labeller (``"seabo"``, ``"otr"``, ``"pwil"``, ``"uds"``) fit to expert episodes; use
/// :func:`seabo.label`.
#[pyclass(module = "seabo._core", frozen)]
pub struct Labeller {
    inner: Box<dyn seabo_core::Labeller>,
    config: LabellerConfig,
}

#[pymethods]
impl Labeller {
    #[new]
    fn new(
        py: Python<'_>,
        config_json: &str,
        expert_observations: &Bound<'_, PyAny>,
        expert_actions: &Bound<'_, PyAny>,
        expert_next_observations: &Bound<'_, PyAny>,
        expert_lengths: Vec<usize>,
    ) -> PyResult<Self> {
        let config = config_of(config_json)?;
        let e = Stacked::new(expert_observations, expert_actions, expert_next_observations, expert_lengths, "expert")?;
        let episodes = e.episodes();
        let inner =
            py.detach(|| config.fit(&episodes)).map_err(|err| PyValueError::new_err(format!("expert: {err}")))?;
        Ok(Self { inner, config })
    }

    /// The reward of every step of the episodes (float64, one per row).
    fn label<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        actions: &Bound<'py, PyAny>,
        next_observations: &Bound<'py, PyAny>,
        lengths: Vec<usize>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let d = Stacked::new(observations, actions, next_observations, lengths, "dataset")?;
        let episodes = d.episodes();
        let r = py.detach(|| self.inner.label(&episodes)).map_err(value_error)?;
        Ok(PyArray1::from_vec(py, r))
    }

    /// The reward UDS and SQIL give the expert's own transitions, added to the data (else None).
    #[getter]
    fn expert_reward(&self) -> Option<f64> {
        self.inner.expert_reward()
    }

    /// How many times the expert's episodes are added to data of ``data_steps`` steps when the
    /// expert holds ``expert_steps`` (UDS: 1; SQIL: enough for its ``expert_share``).
    fn expert_copies(&self, data_steps: usize, expert_steps: usize) -> usize {
        self.inner.expert_copies(data_steps, expert_steps)
    }

    /// The labeller's name.
    #[getter]
    fn name(&self) -> &'static str {
        self.config.name()
    }

    /// The labeller's full config, as JSON.
    #[getter]
    fn config_json(&self) -> String {
        serde_json::to_string(&self.config).expect("a labeller config serialises")
    }
}

/// PWIL's online rewarder: ``reset()`` at each episode's start, then ``reward(obs, action)``
/// per step (the observation the action was taken in).
#[pyclass(module = "seabo._core")]
#[derive(Clone)]
pub struct PwilRewarder {
    inner: CorePwil,
}

#[pymethods]
impl PwilRewarder {
    #[new]
    fn new(
        config_json: &str,
        expert_observations: &Bound<'_, PyAny>,
        expert_actions: &Bound<'_, PyAny>,
        expert_lengths: Vec<usize>,
    ) -> PyResult<Self> {
        let config: PwilConfig = match config_of(config_json)? {
            LabellerConfig::Pwil(c) => c,
            other => {
                return Err(PyValueError::new_err(format!(
                    "PwilRewarder takes a pwil config, not {} ({} needs whole episodes or has no online form)",
                    other.name(),
                    other.name()
                )))
            }
        };
        let obs = Matrix::new(expert_observations, "expert observations")?;
        let act = Matrix::new(expert_actions, "expert actions")?;
        if obs.rows() != act.rows() {
            return Err(PyValueError::new_err(format!(
                "expert: {} observations but {} actions",
                obs.rows(),
                act.rows()
            )));
        }
        let t = Transitions {
            observations: obs.slice(),
            actions: act.slice(),
            next_observations: obs.slice(),
            obs_dim: obs.cols(),
            action_dim: act.cols(),
        };
        let inner = CorePwil::new(&Episodes::one(t, &expert_lengths), config)
            .map_err(|e| PyValueError::new_err(format!("expert: {e}")))?;
        Ok(Self { inner })
    }

    /// Every expert atom back at full mass: call at each episode's start.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The reward of the next step, taken at ``observation`` with ``action``.
    fn reward(&mut self, observation: &Bound<'_, PyAny>, action: &Bound<'_, PyAny>) -> PyResult<f64> {
        let s = vector(observation, "observation")?;
        let a = vector(action, "action")?;
        self.inner.reward(&s, &a).map_err(value_error)
    }

    /// An independent copy (same expert, its own mass): one per sub-environment.
    fn copy(&self) -> Self {
        self.clone()
    }

    /// The observation width the rewarder takes.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
}
