//! Evaluation in real Gymnasium environments through pyo3, the online env of fine-tuning,
//! TensorBoard / W&B logging and the learning-curve plot. The Python side of all of them is
//! the `seabo.host` module of the seabo package; this module calls its functions.
//!
//! Works with the host interpreter when called from Python, and with an embedded one when a
//! Rust binary calls [`init_embedded_python`] first.

use std::path::{Path, PathBuf};

use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::error::{LearnError, Result};
use crate::eval::EnvRecipe;
use crate::eval::{Evaluator, Policy, PolicyInput};

fn py_err(py: Python<'_>, context: &str, e: PyErr) -> LearnError {
    let tb = e.traceback(py).and_then(|t| t.format().ok()).map(|t| format!("\n{t}")).unwrap_or_default();
    LearnError::Eval(format!("{context}: {e}{tb}"))
}

/// Starts the embedded interpreter (a no-op inside a running Python) and makes the packages
/// of a virtual environment importable: `venv`, else `$VIRTUAL_ENV`, else nothing. Checks
/// that `gymnasium` imports.
pub fn init_embedded_python(venv: Option<&Path>) -> Result<()> {
    Python::initialize();
    let venv: Option<PathBuf> =
        venv.map(Path::to_path_buf).or_else(|| std::env::var_os("VIRTUAL_ENV").map(PathBuf::from));
    Python::attach(|py| -> Result<()> {
        if let Some(venv) = &venv {
            let found = add_site_packages(py, venv).map_err(|e| py_err(py, "setting up sys.path", e))?;
            if !found {
                let ver = py.version_info();
                return Err(LearnError::Eval(format!(
                    "{} has no lib/python{}.{}/site-packages: is it a virtual environment of the \
                     Python this binary embeds ({})?",
                    venv.display(),
                    ver.major,
                    ver.minor,
                    Python::version_str().lines().next().unwrap_or("")
                )));
            }
        }
        py.import("gymnasium").map_err(|e| {
            LearnError::Eval(format!(
                "cannot import gymnasium ({e}); install it (pip install 'gymnasium[mujoco]') and \
                 activate its virtual environment, or pass --python VENV"
            ))
        })?;
        Ok(())
    })
}

/// `site.addsitedir` of `venv`'s site-packages (POSIX or Windows layout), its entries moved to
/// the front of `sys.path` so that the venv's packages win; whether `venv` had one.
fn add_site_packages(py: Python<'_>, venv: &Path) -> PyResult<bool> {
    let ver = py.version_info();
    let candidates = [
        venv.join("lib").join(format!("python{}.{}", ver.major, ver.minor)).join("site-packages"),
        venv.join("Lib").join("site-packages"),
    ];
    let found: Vec<PathBuf> = candidates.into_iter().filter(|c| c.is_dir()).collect();
    let path = py.import("sys")?.getattr("path")?;
    let before = PyList::new(py, path.try_iter()?.collect::<PyResult<Vec<_>>>()?)?;
    let site = py.import("site")?;
    for dir in &found {
        site.call_method1("addsitedir", (dir.to_string_lossy().into_owned(),))?;
    }
    let (mut added, mut kept) = (Vec::new(), Vec::new());
    for p in path.try_iter()? {
        let p = p?;
        if before.contains(&p)? {
            kept.push(p)
        } else {
            added.push(p)
        }
    }
    path.call_method0("clear")?;
    path.call_method1("extend", (PyList::new(py, added.into_iter().chain(kept))?,))?;
    Ok(!found.is_empty())
}

/// The `seabo.host` module: the Python side of evaluation, fine-tuning envs, logging and plots.
fn host(py: Python<'_>) -> Result<Bound<'_, PyModule>> {
    py.import("seabo.host").map_err(|e| {
        LearnError::Eval(format!(
            "cannot import seabo.host ({e}); install seabo in the Python environment (pip install seabo) \
             and activate it, or pass --python VENV"
        ))
    })
}

/// The arguments `(spec_json, env_id)` of `seabo.host.make_env` for `recipe`.
fn recipe_args(recipe: &EnvRecipe) -> (Option<&str>, Option<&str>) {
    match recipe {
        EnvRecipe::Spec(json) => (Some(json.as_str()), None),
        EnvRecipe::Id(id) => (None, Some(id.as_str())),
    }
}

fn cannot_make(recipe: &EnvRecipe, e: impl std::fmt::Display) -> LearnError {
    LearnError::Eval(format!("Gymnasium cannot make environment `{}`: {e}", recipe.id()))
}

fn make_env<'py>(py: Python<'py>, recipe: &EnvRecipe) -> Result<Bound<'py, PyAny>> {
    host(py)?.getattr("make_env").and_then(|f| f.call1(recipe_args(recipe))).map_err(|e| cannot_make(recipe, e))
}

/// Runs episodes of a Gymnasium environment with a Rust policy, side by side in one vector
/// env (`seabo.host.VectorEpisodes`): `lockstep` at a time, one policy call per step for all
/// of them.
pub struct GymEvaluator {
    /// Per episode of the last evaluation: reached its goal (`None`: the env never says).
    successes: Option<Vec<bool>>,
    recipe: EnvRecipe,
    lockstep: usize,
    obs_dim: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
}

impl GymEvaluator {
    /// Checks that the environment of `recipe` can be made and has (flattened) observations
    /// of width `obs_dim` and a Box action space of width `action_dim`; `lockstep` episodes
    /// run as one batch.
    pub fn new(recipe: &EnvRecipe, obs_dim: usize, action_dim: usize, lockstep: usize) -> Result<Self> {
        let env_id = recipe.id();
        let env_id = env_id.as_str();
        Python::attach(|py| -> Result<Self> {
            let env = make_env(py, recipe)?;
            let spaces = box_spaces(py, &env, env_id);
            let _ = env.call_method0("close");
            let (obs_width, low, high) = spaces?;
            if low.len() != action_dim {
                return Err(LearnError::ActionSpace(format!(
                    "`{env_id}` has {} action dimensions, the policy {action_dim}",
                    low.len()
                )));
            }
            if obs_width != obs_dim {
                return Err(LearnError::Eval(format!(
                    "`{env_id}` has {obs_width} observation dimensions, the policy {obs_dim}: pass the env id \
                     the run was trained in (--env-id)"
                )));
            }
            Ok(GymEvaluator {
                successes: None,
                recipe: recipe.clone(),
                lockstep: lockstep.max(1),
                obs_dim,
                action_low: low,
                action_high: high,
            })
        })
    }

    /// Steps the episodes of `run` (a `VectorEpisodes`) to their ends; their returns.
    fn run_episodes(&self, py: Python<'_>, run: &Bound<'_, PyAny>, policy: &Policy<'_>) -> Result<Vec<f64>> {
        let a_dim = self.action_low.len();
        loop {
            let obs: Vec<f64> = run
                .call_method0("observations")
                .and_then(|o| o.call_method0("ravel")?.call_method0("tolist")?.extract())
                .map_err(|e| py_err(py, "observations", e))?;
            if obs.is_empty() {
                break;
            }
            let rows = obs.len() / self.obs_dim.max(1);
            let (episodes, rewards): (Vec<usize>, Vec<f64>) =
                run.call_method0("running").and_then(|r| r.extract()).map_err(|e| py_err(py, "running episodes", e))?;
            let actions = policy(&PolicyInput { observations: &obs, episodes: &episodes, rewards: &rewards })?;
            if actions.len() != rows * a_dim {
                return Err(LearnError::Eval(format!(
                    "policy returned {} values for {rows} rows of {a_dim} actions",
                    actions.len()
                )));
            }
            let env_actions: Vec<f64> = actions
                .chunks(a_dim.max(1))
                .flat_map(|a| to_env_action(a, &self.action_low, &self.action_high))
                .collect();
            run.call_method1("step", (env_actions,)).map_err(|e| py_err(py, "env.step", e))?;
        }
        run.getattr("returns").and_then(|r| r.extract()).map_err(|e| py_err(py, "returns", e))
    }
}

impl Evaluator for GymEvaluator {
    fn successes(&self) -> Option<Vec<bool>> {
        self.successes.clone()
    }

    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, seed: u64) -> Result<Vec<f64>> {
        self.successes = None;
        if episodes == 0 {
            return Ok(Vec::new());
        }
        Python::attach(|py| -> Result<Vec<f64>> {
            let (spec, id) = recipe_args(&self.recipe);
            let run = host(py)?
                .getattr("VectorEpisodes")
                .and_then(|c| c.call1((spec, id, episodes, seed, self.lockstep)))
                .map_err(|e| cannot_make(&self.recipe, e))?;
            let returns = self.run_episodes(py, &run, policy);
            let _ = run.call_method0("close");
            let returns = returns?;
            self.successes =
                run.getattr("successes").and_then(|s| s.extract()).map_err(|e| py_err(py, "successes", e))?;
            Ok(returns)
        })
    }
}

/// Actions in `[-1, 1]` mapped onto the bounds `[low, high]` of an action space.
fn to_env_action(unit: &[f64], low: &[f64], high: &[f64]) -> Vec<f64> {
    unit.iter()
        .zip(low.iter().zip(high))
        .map(|(&x, (&lo, &hi))| (lo + (x.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)).clamp(lo, hi))
        .collect()
}

/// The spaces of `env`: `(observation width, action low, action high)`, refused unless both
/// are Boxes (after flattening) with bounded actions.
fn box_spaces(py: Python<'_>, env: &Bound<'_, PyAny>, env_id: &str) -> Result<(usize, Vec<f64>, Vec<f64>)> {
    let spaces = py.import("gymnasium.spaces").map_err(|e| py_err(py, "gymnasium.spaces", e))?;
    let boxcls = spaces.getattr("Box").map_err(|e| py_err(py, "gymnasium.spaces.Box", e))?;
    let aspace = env.getattr("action_space").map_err(|e| py_err(py, "action_space", e))?;
    let ospace = env.getattr("observation_space").map_err(|e| py_err(py, "observation_space", e))?;
    let describe = |space: &Bound<'_, PyAny>| space.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into());
    let is_box = |s: &Bound<'_, PyAny>| s.is_instance(&boxcls).unwrap_or(false);
    if !is_box(&aspace) {
        return Err(LearnError::ActionSpace(format!("`{env_id}` has actions {}", describe(&aspace))));
    }
    if !is_box(&ospace) {
        return Err(LearnError::Eval(format!("`{env_id}` has observations {}, not a Box", describe(&ospace))));
    }
    let flat = |s: &Bound<'_, PyAny>, attr: &str| -> PyResult<Vec<f64>> {
        s.getattr(attr)?.call_method1("astype", ("float64",))?.call_method0("ravel")?.call_method0("tolist")?.extract()
    };
    let low = flat(&aspace, "low").map_err(|e| py_err(py, "action_space.low", e))?;
    let high = flat(&aspace, "high").map_err(|e| py_err(py, "action_space.high", e))?;
    let olow = flat(&ospace, "low").map_err(|e| py_err(py, "observation_space.low", e))?;
    if low.iter().chain(&high).any(|x| !x.is_finite()) {
        return Err(LearnError::ActionSpace(format!("`{env_id}` has unbounded actions")));
    }
    Ok((olow.len(), low, high))
}

/// The expert a SEABO env gets from a run: its transitions `(s, a, s')`, widths, the
/// labeller's config (JSON) and the key's observation leaves.
pub struct OnlineExpert {
    /// Expert observations, actions and next observations, row-major.
    pub transitions: (Vec<f64>, Vec<f64>, Vec<f64>),
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// The labeller config as JSON (`{"name": "seabo", "alpha": ...}`).
    pub config_json: String,
    /// The key leaves (`auto`, `all`, `observation,achieved_goal`).
    pub key_leaves: String,
}

/// A Gymnasium environment stepped one transition at a time ([`crate::finetune`]).
pub struct GymOnlineEnv {
    env: Py<PyAny>,
    host: Py<PyModule>,
    obs_dim: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
}

impl GymOnlineEnv {
    /// `gymnasium.make(env_id)` (a `SEABO-*` id with `expert`'s transitions and config).
    pub fn new(env_id: &str, expert: Option<&OnlineExpert>) -> Result<Self> {
        Python::attach(|py| -> Result<Self> {
            let m = host(py)?;
            let ex = expert.map(|x| {
                let (s, a, s2) = &x.transitions;
                (s.clone(), a.clone(), s2.clone(), x.obs_dim, x.action_dim)
            });
            let (cfg, leaves) =
                expert.map_or((None, None), |x| (Some(x.config_json.as_str()), Some(x.key_leaves.as_str())));
            let env = m
                .getattr("make_online")
                .and_then(|f| f.call1((env_id, ex, cfg, leaves)))
                .map_err(|e| LearnError::Eval(format!("Gymnasium cannot make environment `{env_id}`: {e}")))?;
            let (obs_dim, action_low, action_high) = box_spaces(py, &env, env_id)?;
            Ok(Self { env: env.unbind(), host: m.unbind(), obs_dim, action_low, action_high })
        })
    }
}

impl crate::eval::OnlineEnv for GymOnlineEnv {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_dim(&self) -> usize {
        self.action_low.len()
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>> {
        Python::attach(|py| {
            let f = self.host.bind(py).getattr("reset").map_err(|e| py_err(py, "env.reset", e))?;
            f.call1((self.env.bind(py), seed)).and_then(|r| r.extract()).map_err(|e| py_err(py, "env.reset", e))
        })
    }
    fn step(&mut self, action: &[f64]) -> Result<crate::eval::EnvStep> {
        let act = to_env_action(action, &self.action_low, &self.action_high);
        Python::attach(|py| {
            let f = self.host.bind(py).getattr("step").map_err(|e| py_err(py, "env.step", e))?;
            let (observation, reward, true_reward, terminated, truncated) =
                f.call1((self.env.bind(py), act)).and_then(|r| r.extract()).map_err(|e| py_err(py, "env.step", e))?;
            Ok(crate::eval::EnvStep { observation, reward, true_reward, terminated, truncated })
        })
    }
}

impl Drop for GymOnlineEnv {
    fn drop(&mut self) {
        Python::attach(|py| {
            let _ = self.env.bind(py).call_method0("close");
        });
    }
}

/// Draws the evaluation curve of `metrics.jsonl` in `run_dir` into `learning_curve.png` with
/// matplotlib; returns the PNG's path, or `None` when the run has no evaluations.
pub fn plot_learning_curve(run_dir: &Path, title: &str) -> Result<Option<PathBuf>> {
    let metrics = run_dir.join(crate::train::METRICS_FILE);
    let png = run_dir.join(crate::eval::LEARNING_CURVE_FILE);
    Python::attach(|py| -> Result<Option<PathBuf>> {
        let drew: bool = host(py)?
            .getattr("plot_learning_curve")
            .and_then(|f| f.call1((metrics.to_string_lossy().into_owned(), png.to_string_lossy().into_owned(), title)))
            .and_then(|r| r.extract())
            .map_err(|e| py_err(py, "plotting the learning curve", e))?;
        Ok(drew.then_some(png))
    })
}

/// TensorBoard (tensorboardX's `SummaryWriter`) and Weights & Biases logging through Python.
pub struct PyLogger {
    inner: Py<PyAny>,
}

impl PyLogger {
    /// Opens the writers: TensorBoard event files in `run_dir/tensorboard`, a W&B run in
    /// `project` named `name` with `config` (JSON), its id derived from the run directory.
    pub fn new(run_dir: &Path, tensorboard: bool, wandb: Option<&str>, name: &str, config: &str) -> Result<Self> {
        Python::attach(|py| {
            let inner = host(py)?
                .getattr("Logger")
                .and_then(|c| c.call1((run_dir.to_string_lossy().into_owned(), tensorboard, wandb, name, config)))
                .map_err(|e| LearnError::Config(format!("cannot start logging: {e}")))?;
            Ok(Self { inner: inner.unbind() })
        })
    }
}

impl crate::train::ScalarLogger for PyLogger {
    fn log(&mut self, group: &str, step: u64, values: &[(String, f64)]) -> Result<()> {
        Python::attach(|py| {
            self.inner
                .bind(py)
                .call_method1("log", (group, step, values.to_vec()))
                .map(|_| ())
                .map_err(|e| py_err(py, "logging scalars", e))
        })
    }
    fn close(&mut self) -> Result<()> {
        Python::attach(|py| {
            self.inner.bind(py).call_method0("close").map(|_| ()).map_err(|e| py_err(py, "closing the logs", e))
        })
    }
}
