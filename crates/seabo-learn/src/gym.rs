//! Evaluation in real Gymnasium environments through pyo3, and the learning-curve plot.
//!
//! Works with the host interpreter when called from Python, and with an embedded one when a
//! Rust binary calls [`init_embedded_python`] first.

use std::ffi::CString;
use std::path::{Path, PathBuf};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::error::{LearnError, Result};
use crate::eval::EnvRecipe;
use crate::eval::{Evaluator, Policy};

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
            let code = CString::new(
                "import sys, site, glob, os\n\
                 def add(venv):\n\
                 \x20   v = f'python{sys.version_info[0]}.{sys.version_info[1]}'\n\
                 \x20   cands = [os.path.join(venv, 'lib', v, 'site-packages'), os.path.join(venv, 'Lib', 'site-packages')]\n\
                 \x20   found = [c for c in cands if os.path.isdir(c)]\n\
                 \x20   before = list(sys.path)\n\
                 \x20   for c in found:\n\
                 \x20       site.addsitedir(c)\n\
                 \x20   added = [p for p in sys.path if p not in before]\n\
                 \x20   sys.path[:] = added + [p for p in sys.path if p not in added]\n\
                 \x20   return found\n",
            )
            .expect("no NUL");
            let m = PyModule::from_code(py, &code, c"seabo_venv.py", c"seabo_venv")
                .map_err(|e| py_err(py, "setting up sys.path", e))?;
            let found: Vec<String> = m
                .getattr("add")
                .and_then(|f| f.call1((venv.to_string_lossy().into_owned(),)))
                .and_then(|r| r.extract())
                .map_err(|e| py_err(py, "setting up sys.path", e))?;
            if found.is_empty() {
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

/// The Python side of making and stepping environments: the recorded env of a dataset
/// (evaluation) and an env by id (fine-tuning), with one install hint for both.
const ENV_CODE: &str = r#"
import json
import numpy as np
import gymnasium as gym

ROBOTICS = ("gymnasium_robotics", "AntMaze", "PointMaze", "Adroit", "Kitchen")

def _made(build, text):
    """`build()`, with the install hint when the env needs gymnasium-robotics; Dict and Tuple
    observations flattened in gymnasium.spaces.flatten order."""
    if any(k in text for k in ROBOTICS):
        try:
            from seabo._compat import patch_gymnasium_robotics
            patch_gymnasium_robotics()
        except ImportError:
            pass  # no seabo or no gymnasium-robotics here: build() says what is missing
    try:
        env = build()
    except (ImportError, ModuleNotFoundError, gym.error.Error) as e:
        if any(k in text for k in ROBOTICS):
            raise RuntimeError(f"{e}: this environment needs gymnasium-robotics: pip install 'seabo[robotics]'") from e
        raise
    if isinstance(env.observation_space, (gym.spaces.Dict, gym.spaces.Tuple)):
        env = gym.wrappers.FlattenObservation(env)
    return env

def make(spec_json, env_id):
    """The env as MinariDataset.recover_environment builds it (kwargs, max_episode_steps and
    additional wrappers of the recorded EnvSpec)."""
    if spec_json is not None:
        from gymnasium.envs.registration import EnvSpec
        return _made(lambda: gym.make(EnvSpec.from_json(spec_json)), spec_json)
    return _made(lambda: gym.make(env_id), env_id)

def make_online(env_id, expert, config_json, key_leaves):
    """`gymnasium.make(env_id)`; a SEABO env (the seabo package registers them) gets the run's
    expert transitions and labeller config, so that its online reward is the one the run was
    trained on."""
    if "SEABO-" in env_id:
        import seabo  # noqa: F401  (registers the SEABO-* ids)
    kwargs = {}
    if expert is not None:
        from seabo.wrappers import CONFIG_KEYS
        (s, a, s2), (o, na) = expert[:3], expert[3:]
        s, a, s2 = (np.asarray(x, dtype=np.float64).reshape(-1, w) for x, w in ((s, o), (a, na), (s2, o)))
        config = {k: v for k, v in json.loads(config_json).items() if k in CONFIG_KEYS}
        kwargs = dict(expert=(s, a, s2), key_leaves=key_leaves, **config)
    return _made(lambda: gym.make(env_id, **kwargs), env_id)

def step(env, action):
    obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
    true = info.get("env_reward")
    return (np.asarray(obs, dtype=np.float64).ravel().tolist(), float(reward),
            None if true is None else float(true), bool(terminated), bool(truncated))

def reset(env, seed):
    obs, _ = env.reset(seed=seed)
    return np.asarray(obs, dtype=np.float64).ravel().tolist()
"#;

/// [`ENV_CODE`] as a module.
fn env_code(py: Python<'_>) -> Result<Bound<'_, PyModule>> {
    let code = CString::new(ENV_CODE).expect("no NUL");
    PyModule::from_code(py, &code, c"seabo_env.py", c"seabo_env").map_err(|e| py_err(py, "environment code", e))
}

fn make_env<'py>(py: Python<'py>, recipe: &EnvRecipe) -> Result<Bound<'py, PyAny>> {
    let m = env_code(py)?;
    let (spec, id) = match recipe {
        EnvRecipe::Spec(json) => (Some(json.as_str()), None),
        EnvRecipe::Id(id) => (None, Some(id.as_str())),
    };
    m.getattr("make")
        .and_then(|f| f.call1((spec, id)))
        .map_err(|e| LearnError::Eval(format!("Gymnasium cannot make environment `{}`: {e}", recipe.id())))
}

/// Runs episodes of a Gymnasium environment with a Rust policy, several in lockstep.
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
}

impl Evaluator for GymEvaluator {
    fn successes(&self) -> Option<Vec<bool>> {
        self.successes.clone()
    }

    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, seed: u64) -> Result<Vec<f64>> {
        let a_dim = self.action_low.len();
        Python::attach(|py| -> Result<Vec<f64>> {
            let np = py.import("numpy").map_err(|e| py_err(py, "import numpy", e))?;
            let width = self.lockstep.min(episodes.max(1));
            let mut envs = Vec::new();
            for _ in 0..width {
                envs.push(make_env(py, &self.recipe)?);
            }
            let to_vec = |obs: &Bound<'_, PyAny>| -> PyResult<Vec<f64>> {
                np.call_method1("asarray", (obs, "float64"))?.call_method0("ravel")?.call_method0("tolist")?.extract()
            };
            let mut returns = vec![0.0; episodes];
            let mut success: Vec<Option<bool>> = vec![None; episodes];
            // slot -> (episode, observation)
            let mut slots: Vec<Option<(usize, Vec<f64>)>> = vec![None; width];
            let mut next_episode = 0;
            let reset = |slot: usize, ep: usize| -> Result<(usize, Vec<f64>)> {
                let kw = PyDict::new(py);
                kw.set_item("seed", seed.wrapping_add(ep as u64)).map_err(|e| py_err(py, "reset", e))?;
                let out = envs[slot].call_method("reset", (), Some(&kw)).map_err(|e| py_err(py, "env.reset", e))?;
                let obs = out.get_item(0).and_then(|o| to_vec(&o)).map_err(|e| py_err(py, "env.reset", e))?;
                Ok((ep, obs))
            };
            for (slot, s) in slots.iter_mut().enumerate() {
                if next_episode < episodes {
                    *s = Some(reset(slot, next_episode)?);
                    next_episode += 1;
                }
            }
            loop {
                let active: Vec<usize> = (0..width).filter(|&i| slots[i].is_some()).collect();
                if active.is_empty() {
                    break;
                }
                let mut obs = Vec::with_capacity(active.len() * self.obs_dim);
                for &i in &active {
                    obs.extend_from_slice(&slots[i].as_ref().unwrap().1);
                }
                let actions = policy(&obs)?;
                if actions.len() != active.len() * a_dim {
                    return Err(LearnError::Eval(format!(
                        "policy returned {} values for {} rows of {a_dim} actions",
                        actions.len(),
                        active.len()
                    )));
                }
                for (row, &i) in active.iter().enumerate() {
                    let act =
                        to_env_action(&actions[row * a_dim..(row + 1) * a_dim], &self.action_low, &self.action_high);
                    let arr = np
                        .call_method1(
                            "asarray",
                            (PyList::new(py, &act).map_err(|e| py_err(py, "action", e))?, "float32"),
                        )
                        .map_err(|e| py_err(py, "action", e))?;
                    let out = envs[i].call_method1("step", (arr,)).map_err(|e| py_err(py, "env.step", e))?;
                    let (o, r, term, trunc): (Bound<'_, PyAny>, f64, bool, bool) = (
                        out.get_item(0).map_err(|e| py_err(py, "env.step", e))?,
                        out.get_item(1).and_then(|x| x.extract()).map_err(|e| py_err(py, "env.step reward", e))?,
                        out.get_item(2).and_then(|x| x.extract()).map_err(|e| py_err(py, "env.step terminated", e))?,
                        out.get_item(3).and_then(|x| x.extract()).map_err(|e| py_err(py, "env.step truncated", e))?,
                    );
                    let ep = slots[i].as_ref().unwrap().0;
                    returns[ep] += r;
                    // Goal-reaching envs (Gymnasium-Robotics mazes, Adroit) report success in info.
                    if let Ok(info) = out.get_item(4) {
                        for key in ["success", "is_success"] {
                            if let Ok(Some(v)) =
                                info.call_method1("get", (key,)).and_then(|v| v.extract::<Option<f64>>())
                            {
                                success[ep] = Some(success[ep].unwrap_or(false) || v > 0.5);
                            }
                        }
                    }
                    if term || trunc {
                        slots[i] = if next_episode < episodes {
                            next_episode += 1;
                            Some(reset(i, next_episode - 1)?)
                        } else {
                            None
                        };
                    } else {
                        slots[i].as_mut().unwrap().1 = to_vec(&o).map_err(|e| py_err(py, "observation", e))?;
                    }
                }
            }
            for env in &envs {
                let _ = env.call_method0("close");
            }
            self.successes =
                success.iter().any(Option::is_some).then(|| success.iter().map(|s| s.unwrap_or(false)).collect());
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
    code: Py<PyModule>,
    obs_dim: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
}

impl GymOnlineEnv {
    /// `gymnasium.make(env_id)` (a `SEABO-*` id with `expert`'s transitions and config).
    pub fn new(env_id: &str, expert: Option<&OnlineExpert>) -> Result<Self> {
        Python::attach(|py| -> Result<Self> {
            let m = env_code(py)?;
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
            Ok(Self { env: env.unbind(), code: m.unbind(), obs_dim, action_low, action_high })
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
            let f = self.code.bind(py).getattr("reset").map_err(|e| py_err(py, "env.reset", e))?;
            f.call1((self.env.bind(py), seed)).and_then(|r| r.extract()).map_err(|e| py_err(py, "env.reset", e))
        })
    }
    fn step(&mut self, action: &[f64]) -> Result<crate::eval::EnvStep> {
        let act = to_env_action(action, &self.action_low, &self.action_high);
        Python::attach(|py| {
            let f = self.code.bind(py).getattr("step").map_err(|e| py_err(py, "env.step", e))?;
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

const PLOT_CODE: &str = r#"
import json
def plot(metrics, png, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    steps, ys, sd, label = [], [], [], "return"
    with open(metrics) as f:
        for line in f:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            if r.get("kind") != "eval":
                continue
            steps.append(r["step"])
            if r.get("normalized_mean") is not None:
                label = "normalized score"
                ys.append(r["normalized_mean"]); sd.append(r["normalized_std"])
            else:
                ys.append(r["return_mean"]); sd.append(r["return_std"])
    if not steps:
        return False
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, ys, marker="o")
    ax.fill_between(steps, [y - s for y, s in zip(ys, sd)], [y + s for y, s in zip(ys, sd)], alpha=0.2)
    ax.set_xlabel("gradient steps"); ax.set_ylabel(label); ax.set_title(title); ax.grid(alpha=0.3)
    fig.tight_layout(); fig.savefig(png, dpi=100); plt.close(fig)
    return True
"#;

/// Draws the evaluation curve of `metrics.jsonl` in `run_dir` into `learning_curve.png` with
/// matplotlib; returns the PNG's path, or `None` when the run has no evaluations.
pub fn plot_learning_curve(run_dir: &Path, title: &str) -> Result<Option<PathBuf>> {
    let metrics = run_dir.join(crate::train::METRICS_FILE);
    let png = run_dir.join(crate::eval::LEARNING_CURVE_FILE);
    Python::attach(|py| -> Result<Option<PathBuf>> {
        let code = CString::new(PLOT_CODE).expect("no NUL");
        let m =
            PyModule::from_code(py, &code, c"seabo_plot.py", c"seabo_plot").map_err(|e| py_err(py, "plot code", e))?;
        let drew: bool = m
            .getattr("plot")
            .and_then(|f| f.call1((metrics.to_string_lossy().into_owned(), png.to_string_lossy().into_owned(), title)))
            .and_then(|r| r.extract())
            .map_err(|e| py_err(py, "plotting the learning curve (is matplotlib installed?)", e))?;
        Ok(drew.then_some(png))
    })
}

const LOGGER_CODE: &str = r#"
import hashlib, json, os

class Logger:
    def __init__(self, run_dir, tensorboard, wandb_project, name, config):
        self.tb = self.run = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError as e:
                raise RuntimeError("--tensorboard needs the tensorboardX package: pip install 'seabo[logging]'") from e
            self.tb = SummaryWriter(logdir=os.path.join(run_dir, "tensorboard"))
        if wandb_project:
            try:
                import wandb
            except ImportError as e:
                raise RuntimeError("--wandb needs the wandb package: pip install 'seabo[logging]'") from e
            # the id names the run directory: a resumed run continues its W&B run, and two
            # directories (a sweep's runs/A/iql/seed0 and runs/B/iql/seed0) never share one
            run_id = hashlib.sha256(os.path.abspath(run_dir).encode()).hexdigest()[:16]
            self.run = wandb.init(project=wandb_project, name=name, dir=run_dir, config=json.loads(config),
                                  resume="allow", id=run_id)

    def log(self, group, step, values):
        if self.tb is not None:
            for k, v in values:
                self.tb.add_scalar(f"{group}/{k}", v, step)
        if self.run is not None:
            self.run.log({f"{group}/{k}": v for k, v in values}, step=step)

    def close(self):
        if self.tb is not None:
            self.tb.close()
        if self.run is not None:
            self.run.finish()
"#;

/// TensorBoard (tensorboardX's `SummaryWriter`) and Weights & Biases logging through Python.
pub struct PyLogger {
    inner: Py<PyAny>,
}

impl PyLogger {
    /// Opens the writers: TensorBoard event files in `run_dir/tensorboard`, a W&B run in
    /// `project` named `name` with `config` (JSON), its id derived from the run directory.
    pub fn new(run_dir: &Path, tensorboard: bool, wandb: Option<&str>, name: &str, config: &str) -> Result<Self> {
        Python::attach(|py| {
            let code = CString::new(LOGGER_CODE).expect("no NUL");
            let m = PyModule::from_code(py, &code, c"seabo_logger.py", c"seabo_logger")
                .map_err(|e| py_err(py, "logger code", e))?;
            let inner = m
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
