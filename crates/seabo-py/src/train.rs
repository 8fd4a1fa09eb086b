//! `seabo.train(...)`, `seabo.evaluate(...)`, `seabo.finetune(...)` and the run options: the seabo-learn run pipeline
//! called with a run spec built from Python keywords (no command line in between),
//! evaluating in the host interpreter's Gymnasium.

use std::path::PathBuf;

use pyo3::exceptions::{PyFileExistsError, PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use seabo_learn::config::FinetuneConfig;
use seabo_learn::finetune::{run_finetune, FinetuneRequest};
use seabo_learn::overlay::{self, Setting};
use seabo_learn::run::{DatasetRef, RunHooks, RunSpec};
use seabo_learn::LearnError;

use crate::py_json;

fn learn_error(e: LearnError) -> PyErr {
    let msg = seabo_data::error::chain(&e);
    match e {
        e if e.is_interrupted() => PyKeyboardInterrupt::new_err(msg),
        // a bad SEABO option (beta=-1) is a bad option like any other
        LearnError::Config(_) | LearnError::Seabo(_) => PyValueError::new_err(msg),
        LearnError::RunExists(_) => PyFileExistsError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

/// The run spec of `seabo.train`'s keywords: the spec's own fields by name, every other
/// keyword a run option ([`seabo_learn::overlay::options`]), and `set={path: value}` for any
/// config path.
fn spec_of(
    dataset: String,
    out: PathBuf,
    expert: Option<String>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<RunSpec> {
    let mut spec = RunSpec {
        dataset: DatasetRef { source: dataset, env_id: None, max_episode_steps: None },
        run_dir: out,
        expert,
        ..RunSpec::default()
    };
    let Some(options) = options else { return Ok(spec) };
    for (k, v) in options.iter() {
        let key: String = k.extract()?;
        if v.is_none() {
            continue;
        }
        match key.as_str() {
            "expert_episodes" => spec.expert_episodes = Some(v.extract()?),
            "expert_ids" => spec.expert_ids = Some(v.extract()?),
            "expert_rule" => {
                let rule: String = v.extract()?;
                spec.expert_rule = Some(rule.parse().map_err(PyValueError::new_err)?);
            }
            "env_id" => spec.dataset.env_id = Some(v.extract()?),
            "max_episode_steps" => spec.dataset.max_episode_steps = Some(v.extract()?),
            "preset" => spec.preset = Some(v.extract()?),
            "config" => spec.config_file = Some(v.extract()?),
            "no_eval" => spec.no_eval = v.extract()?,
            "set" => {
                let d =
                    v.cast::<PyDict>().map_err(|_| PyValueError::new_err("set= takes a dict {config path: value}"))?;
                for (p, pv) in d.iter() {
                    spec.settings.push(Setting { key: p.extract()?, value: py_json(&pv)? });
                }
            }
            name => {
                if overlay::option(name).is_none() {
                    return Err(PyValueError::new_err(format!(
                        "seabo.train() got an unknown keyword `{name}`; run options: {}; also: expert_episodes, \
                         expert_ids, expert_rule, env_id, max_episode_steps, preset, config, no_eval, set",
                        overlay::options().iter().map(|o| o.name).collect::<Vec<_>>().join(", ")
                    )));
                }
                spec.settings.push(Setting { key: name.to_string(), value: py_json(&v)? });
            }
        }
    }
    Ok(spec)
}

/// Trains (or with `resume`, continues) a run; returns its report as JSON. Bad options
/// raise `ValueError`, Ctrl-C `KeyboardInterrupt` (the run keeps a checkpoint to resume),
/// anything else `RuntimeError`.
#[pyfunction]
#[pyo3(signature = (dataset=None, out=None, expert=None, resume=None, quiet=false, options=None))]
fn _train(
    py: Python<'_>,
    dataset: Option<String>,
    out: Option<PathBuf>,
    expert: Option<String>,
    resume: Option<PathBuf>,
    quiet: bool,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    let (req, resuming) = match resume {
        Some(dir) => {
            if dataset.is_some() || out.is_some() || expert.is_some() || options.is_some_and(|o| !o.is_empty()) {
                return Err(PyValueError::new_err(
                    "resume= continues a run as it was started: pass no other arguments",
                ));
            }
            (seabo_learn::run::resume_request(&dir).map_err(learn_error)?, true)
        }
        None => {
            let (Some(dataset), Some(out)) = (dataset, out) else {
                return Err(PyValueError::new_err("seabo.train() needs a dataset and out= (or resume=RUN_DIR)"));
            };
            (spec_of(dataset, out, expert, options)?.resolve().map_err(learn_error)?, false)
        }
    };
    let hooks = RunHooks::interruptible(!quiet);
    // Ctrl-C stops the run the Python way (see `datasets::interruptible`).
    let report = crate::datasets::interruptible(py, || {
        seabo_data::atomic::reset_cancel();
        seabo_learn::run(&req, resuming, &hooks)
    })?
    .map_err(|e| match e.is_interrupted() {
        true => PyKeyboardInterrupt::new_err(format!(
            "training stopped with a checkpoint; continue with seabo.train(resume={:?})",
            req.run_dir.display().to_string()
        )),
        false => learn_error(e),
    })?;
    serde_json::to_string(&report).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Evaluates a run's checkpoint in its dataset's environment; returns the record as JSON.
#[pyfunction]
#[pyo3(signature = (run_dir, episodes=10, seed=0, obs_noise=0.0, env_id=None))]
fn _evaluate(
    py: Python<'_>,
    run_dir: PathBuf,
    episodes: usize,
    seed: u64,
    obs_noise: f64,
    env_id: Option<String>,
) -> PyResult<String> {
    let rec = crate::datasets::interruptible(py, || {
        seabo_data::atomic::reset_cancel();
        seabo_learn::run::evaluate(&run_dir, episodes, seed, obs_noise, None, env_id.as_deref())
    })?
    .map_err(learn_error)?;
    serde_json::to_string(&rec).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Fine-tunes a trained run online (`seabo finetune`): keywords are the fields of
/// [`FinetuneConfig`] (their defaults where absent); returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (run_dir, env=None, out=None, resume=false, no_eval=false, quiet=false, config=None))]
#[allow(clippy::too_many_arguments)]
fn _finetune(
    py: Python<'_>,
    run_dir: PathBuf,
    env: Option<String>,
    out: Option<PathBuf>,
    resume: bool,
    no_eval: bool,
    quiet: bool,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    let config: FinetuneConfig = match config {
        Some(c) => serde_json::from_value(py_json(c.as_any())?)
            .map_err(|e| PyValueError::new_err(format!("finetune options: {e}")))?,
        None => FinetuneConfig::default(),
    };
    let req = FinetuneRequest { run_dir: run_dir.clone(), out_dir: out, env_id: env, config, evaluate: !no_eval };
    let hooks = RunHooks::interruptible(!quiet);
    let report = crate::datasets::interruptible(py, || {
        seabo_data::atomic::reset_cancel();
        run_finetune(&req, resume, &hooks)
    })?
    .map_err(|e| match e.is_interrupted() {
        true => PyKeyboardInterrupt::new_err(format!(
            "fine-tuning stopped with a checkpoint; continue with seabo.finetune({:?}, resume=True)",
            run_dir.display().to_string()
        )),
        false => learn_error(e),
    })?;
    serde_json::to_string(&report).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The defaults of `seabo.finetune`'s options as JSON.
#[pyfunction]
fn _finetune_defaults() -> String {
    serde_json::to_string(&FinetuneConfig::default()).expect("the config serialises")
}

/// The option schema as JSON: one object per run option, in `--help`'s order, with its
/// `name`, `flag`, `paths`, `type` (`count`, `optional_count`, `number`, `text`, `choice`,
/// `text_or_list`, `switch`, `negated_switch`), `choices`, `owners` (the learners or the
/// labeller it belongs to; empty: every run), `labelling` (whether `seabo annotate` takes it
/// too), `help` (with its default) and `default` (as `--help` shows it).
#[pyfunction]
fn _option_schema() -> String {
    use seabo_learn::overlay::OptionKind;
    let labelling: Vec<&str> = overlay::labelling_options().map(|o| o.name).collect();
    let rows: Vec<serde_json::Value> = overlay::options()
        .iter()
        .map(|o| {
            let ty = match o.kind {
                OptionKind::Value(t) => t.name(),
                OptionKind::Switch => "switch",
                OptionKind::NegatedSwitch => "negated_switch",
            };
            serde_json::json!({
                "name": o.name,
                "flag": format!("--{}", o.name.replace('_', "-")),
                "paths": o.paths,
                "type": ty,
                "choices": o.value_type().map(|t| t.choices()).unwrap_or_default(),
                "owners": overlay::owners(o),
                "labelling": labelling.contains(&o.name),
                "help": overlay::help_text(o),
                "default": overlay::default_text(o),
            })
        })
        .collect();
    serde_json::to_string(&rows).expect("the schema serialises")
}

/// The labellers' registry as JSON: `{name: {display_name, summary, offline_only,
/// like_dataset_rewards, trained}}`, the kernel's first.
#[pyfunction]
fn _labellers() -> String {
    let rows: serde_json::Map<String, serde_json::Value> = seabo_learn::labellers::RunLabeller::NAMES
        .iter()
        .map(|n| {
            let a = seabo_learn::labellers::RunLabeller::about(n);
            let row = serde_json::json!({
                "display_name": a.display_name,
                "summary": a.summary,
                "offline_only": a.offline_only,
                "like_dataset_rewards": a.like_dataset_rewards,
                "trained": !seabo_core::LabellerConfig::NAMES.contains(n),
            });
            (n.to_string(), row)
        })
        .collect();
    serde_json::to_string(&rows).expect("the registry serialises")
}

/// `TrainConfig::default()` as JSON (every default of a run, read from the struct).
#[pyfunction]
fn _train_defaults() -> String {
    serde_json::to_string(&seabo_learn::TrainConfig::default()).expect("TrainConfig serialises")
}

/// This process's [`seabo_learn::machine::MachineInfo`] as JSON (CPU, SIMD path, threads,
/// package versions): what `run.json` records under `machines`.
#[pyfunction]
fn _machine_info() -> String {
    serde_json::to_string(&seabo_learn::machine::MachineInfo::detect()).expect("MachineInfo serialises")
}

/// The names the Rust run pipeline gives a run directory's files (`run`, `metrics`,
/// `checkpoint`, `old_checkpoint`, `learning_curve`) and the checkpoint's metadata key
/// (`checkpoint_metadata_key`): what `seabo.runfiles` reads them from.
#[pyfunction]
fn _run_files() -> std::collections::BTreeMap<&'static str, &'static str> {
    use seabo_learn::{checkpoint, run, train};
    std::collections::BTreeMap::from([
        ("run", run::RUN_FILE),
        ("metrics", train::METRICS_FILE),
        ("checkpoint", checkpoint::CHECKPOINT_FILE),
        ("old_checkpoint", checkpoint::OLD_CHECKPOINT_FILE),
        ("learning_curve", run::LEARNING_CURVE_FILE),
        ("checkpoint_metadata_key", checkpoint::METADATA_KEY),
    ])
}

/// Adds the training functions to `seabo._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_train, m)?)?;
    m.add_function(wrap_pyfunction!(_evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(_finetune, m)?)?;
    m.add_function(wrap_pyfunction!(_finetune_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(_option_schema, m)?)?;
    m.add_function(wrap_pyfunction!(_labellers, m)?)?;
    m.add_function(wrap_pyfunction!(_machine_info, m)?)?;
    m.add_function(wrap_pyfunction!(_run_files, m)?)?;
    m.add_function(wrap_pyfunction!(_train_defaults, m)?)
}
