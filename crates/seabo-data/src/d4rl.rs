//! D4RL HDF5 files: flat `observations`, `actions`, `rewards`, `terminals`, `timeouts`
//! (optional `next_observations`), split into episodes without ever pairing two episodes.

use std::path::Path;

use serde_json::{Map, Value};

use crate::error::{DataError, H5Context, Result};
use crate::minari_hdf5::open;
use crate::model::{Dataset, Episode};
use crate::space::{BoxSpace, DType, Space};
use crate::store::minari_version_to_write;

/// What a D4RL file does not say and a Minari dataset needs.
#[derive(Debug, Clone, Default)]
pub struct D4rlOptions {
    /// Gymnasium id (e.g. `Hopper-v5`) for the `env_spec` and reference scores of known MuJoCo tasks.
    pub env_id: Option<String>,
    /// Split episodes after this many steps when the file has no `timeouts` (as D4RL does from
    /// the env's `max_episode_steps`); defaults to the known env's limit.
    pub max_episode_steps: Option<usize>,
}

/// A known Gymnasium MuJoCo task: entry point, step limit, reward threshold, D4RL reference scores.
struct KnownEnv {
    name: &'static str,
    module: &'static str,
    max_steps: usize,
    threshold: Option<f64>,
    d4rl_ref: Option<(f64, f64)>,
}

const KNOWN: &[KnownEnv] = &[
    KnownEnv {
        name: "Hopper",
        module: "hopper",
        max_steps: 1000,
        threshold: Some(3800.0),
        d4rl_ref: Some((-20.272305, 3234.3)),
    },
    KnownEnv {
        name: "HalfCheetah",
        module: "half_cheetah",
        max_steps: 1000,
        threshold: Some(4800.0),
        d4rl_ref: Some((-280.178953, 12135.0)),
    },
    KnownEnv {
        name: "Walker2d",
        module: "walker2d",
        max_steps: 1000,
        threshold: None,
        d4rl_ref: Some((1.629008, 4592.3)),
    },
    KnownEnv { name: "Ant", module: "ant", max_steps: 1000, threshold: Some(6000.0), d4rl_ref: Some((-325.6, 3879.7)) },
];

fn known(env_id: &str) -> Option<(&'static KnownEnv, &str)> {
    let (name, v) = env_id.rsplit_once("-v")?;
    KNOWN.iter().find(|k| k.name == name).map(|k| (k, v))
}

/// The Gymnasium `EnvSpec` JSON of a known MuJoCo id (as `EnvSpec.to_json` writes it), if known.
pub fn env_spec_json(env_id: &str) -> Option<String> {
    let (k, v) = known(env_id)?;
    let threshold = k.threshold.map(|t| format!("{t:.1}")).unwrap_or_else(|| "null".into());
    Some(format!(
        "{{\"id\": \"{env_id}\", \"entry_point\": \"gymnasium.envs.mujoco.{}_v{v}:{}Env\", \"reward_threshold\": {threshold}, \"nondeterministic\": false, \"max_episode_steps\": {}, \"order_enforce\": true, \"disable_env_checker\": false, \"kwargs\": {{}}, \"additional_wrappers\": [], \"vector_entry_point\": null}}",
        k.module, k.name, k.max_steps
    ))
}

fn corrupt(path: &Path, detail: impl Into<String>) -> DataError {
    DataError::Corrupt { path: path.to_path_buf(), format: "D4RL", detail: detail.into() }
}

fn read_2d(file: &hdf5::File, path: &Path, name: &str) -> Result<(Vec<f64>, usize, usize, DType)> {
    let ds = file.dataset(name).map_err(|_| corrupt(path, format!("no {name:?} array at the top level")))?;
    let shape = ds.shape();
    if shape.len() != 2 {
        return Err(corrupt(path, format!("{name} has shape {shape:?}, expected (N, dim)")));
    }
    let dtype = match ds.dtype().and_then(|t| t.to_descriptor()).h5(path)? {
        hdf5::types::TypeDescriptor::Float(hdf5::types::FloatSize::U8) => DType::F64,
        hdf5::types::TypeDescriptor::Float(_) => DType::F32,
        other => {
            return Err(DataError::Unsupported {
                what: format!("{name} in {}", path.display()),
                detail: format!("type {other:?}: only float arrays"),
            })
        }
    };
    Ok((ds.read_raw::<f64>().h5(path)?, shape[0], shape[1], dtype))
}

fn read_1d_flags(file: &hdf5::File, path: &Path, name: &str, n: usize) -> Result<Option<Vec<bool>>> {
    let Ok(ds) = file.dataset(name) else { return Ok(None) };
    let shape = ds.shape();
    if shape.iter().product::<usize>() != n || shape.first() != Some(&n) {
        return Err(corrupt(path, format!("{name} has shape {shape:?}, expected ({n},)")));
    }
    let v = match ds.dtype().and_then(|t| t.to_descriptor()) {
        Ok(hdf5::types::TypeDescriptor::Boolean) => ds.read_raw::<bool>().h5(path)?,
        _ => ds.read_raw::<f64>().h5(path)?.into_iter().map(|x| x != 0.0).collect(),
    };
    Ok(Some(v))
}

/// Reads a D4RL file into episodes.
///
/// With `next_observations`, every row is a transition and episodes end after a terminal, a
/// timeout or the last row. Without it, as D4RL's `qlearning_dataset`: the next observation of
/// row `i` is row `i + 1`; a timeout row (whose successor is the next episode's first
/// observation) and the last row are dropped, and the episode ends truncated on the row before;
/// a terminal row's true next observation is unknown, so it repeats the row's own observation
/// (learners mask it out: no bootstrapping after a terminal).
pub fn read(path: &Path, opts: &D4rlOptions) -> Result<Dataset> {
    let a = read_arrays(path)?;
    let max_steps = opts.max_episode_steps.or_else(|| opts.env_id.as_deref().and_then(known).map(|(k, _)| k.max_steps));
    if a.timeouts.is_none() && max_steps.is_none() {
        // ending episodes at terminals alone would join every time-limited episode to the next
        return Err(DataError::Invalid(format!(
            "{}: the D4RL file has no \"timeouts\" array, so the episodes its time limit cut cannot be \
             told apart: pass --max-episode-steps N (1000 for MuJoCo locomotion) or the --env-id of a \
             known environment (e.g. Hopper-v5)",
            path.display()
        )));
    }
    let episodes = episodes_of(&a, max_steps);
    if episodes.is_empty() {
        return Err(corrupt(path, "no complete transition in the file"));
    }
    let observation_space = Space::unbounded(a.obs_dim, a.obs_dtype);
    let action_space = action_space_of(&a.act, a.act_dim, a.act_dtype);
    let metadata = metadata_of(path, opts, &episodes, &observation_space, &action_space);
    Ok(Dataset { id: path.display().to_string(), metadata, observation_space, action_space, episodes })
}

/// The arrays of a D4RL file, checked against each other.
struct Arrays {
    obs: Vec<f64>,
    n: usize,
    obs_dim: usize,
    obs_dtype: DType,
    act: Vec<f64>,
    act_dim: usize,
    act_dtype: DType,
    rewards: Vec<f64>,
    terminals: Vec<bool>,
    timeouts: Option<Vec<bool>>,
    next: Option<Vec<f64>>,
}

fn read_arrays(path: &Path) -> Result<Arrays> {
    let file = open(path)?;
    let (obs, n, obs_dim, obs_dtype) = read_2d(&file, path, "observations")?;
    let (act, n_act, act_dim, act_dtype) = read_2d(&file, path, "actions")?;
    if n_act != n {
        return Err(corrupt(path, format!("{n} observations but {n_act} actions")));
    }
    let rewards_ds = file.dataset("rewards").map_err(|_| corrupt(path, "no \"rewards\" array at the top level"))?;
    let rewards: Vec<f64> = rewards_ds.read_raw::<f64>().h5(path)?;
    if rewards.len() != n {
        return Err(corrupt(path, format!("{n} observations but {} rewards", rewards.len())));
    }
    let terminals =
        read_1d_flags(&file, path, "terminals", n)?.ok_or_else(|| corrupt(path, "no \"terminals\" array"))?;
    let timeouts = read_1d_flags(&file, path, "timeouts", n)?;
    let next = match file.dataset("next_observations") {
        Ok(_) => {
            let (v, nn, d, _) = read_2d(&file, path, "next_observations")?;
            if nn != n || d != obs_dim {
                return Err(corrupt(
                    path,
                    format!("next_observations has shape ({nn}, {d}), expected ({n}, {obs_dim})"),
                ));
            }
            Some(v)
        }
        Err(_) => None,
    };
    if n == 0 {
        return Err(corrupt(path, "the file holds no rows"));
    }
    Ok(Arrays { obs, n, obs_dim, obs_dtype, act, act_dim, act_dtype, rewards, terminals, timeouts, next })
}

/// The episodes of the file's rows (see [`read`]); an episode ends at a timeout (the file's, or
/// after `max_steps` steps when it has none).
fn episodes_of(a: &Arrays, max_steps: Option<usize>) -> Vec<Episode> {
    let (n, obs_dim, act_dim) = (a.n, a.obs_dim, a.act_dim);
    let timeout_at = |i: usize, step: usize| -> bool {
        match &a.timeouts {
            Some(t) => t[i],
            None => max_steps.is_some_and(|m| step + 1 >= m),
        }
    };
    let row = |v: &[f64], i: usize, d: usize| v[i * d..(i + 1) * d].to_vec();
    let mut episodes = Vec::new();
    let mut cur = Episode::default();
    let mut step = 0usize;
    let finish = |cur: &mut Episode, episodes: &mut Vec<Episode>, last_obs: Vec<f64>| {
        if cur.rewards.is_empty() {
            cur.observations.clear();
            return;
        }
        cur.observations.extend(last_obs);
        let mut e = std::mem::take(cur);
        e.id = episodes.len();
        e.metadata.insert("id".into(), Value::from(e.id));
        e.metadata.insert("total_steps".into(), Value::from(e.rewards.len()));
        episodes.push(e);
    };
    for i in 0..n {
        let term = a.terminals[i];
        let tout = timeout_at(i, step);
        match &a.next {
            Some(nx) => {
                cur.observations.extend(row(&a.obs, i, obs_dim));
                cur.actions.extend(row(&a.act, i, act_dim));
                cur.rewards.push(a.rewards[i]);
                cur.terminations.push(term);
                cur.truncations.push(!term && (tout || i + 1 == n));
                step += 1;
                if term || tout || i + 1 == n {
                    finish(&mut cur, &mut episodes, row(nx, i, obs_dim));
                    step = 0;
                }
            }
            None => {
                if tout || i + 1 == n {
                    // this row's successor belongs to another episode (or does not exist): drop it
                    if let Some(t) = cur.truncations.last_mut() {
                        *t = true;
                    }
                    finish(&mut cur, &mut episodes, row(&a.obs, i, obs_dim));
                    step = 0;
                    continue;
                }
                cur.observations.extend(row(&a.obs, i, obs_dim));
                cur.actions.extend(row(&a.act, i, act_dim));
                cur.rewards.push(a.rewards[i]);
                cur.terminations.push(term);
                cur.truncations.push(false);
                step += 1;
                if term {
                    finish(&mut cur, &mut episodes, row(&a.obs, i, obs_dim));
                    step = 0;
                }
            }
        }
    }
    episodes
}

/// `[-1, 1]` bounds when every action lies in them, else an unbounded Box.
fn action_space_of(act: &[f64], act_dim: usize, act_dtype: DType) -> BoxSpace {
    if act.iter().all(|x| (-1.0..=1.0).contains(x)) {
        let ones = vec!["1.0"; act_dim].join(", ");
        let minus = vec!["-1.0"; act_dim].join(", ");
        BoxSpace {
            shape: vec![act_dim],
            dtype: act_dtype,
            serialized: format!("{{\"type\": \"Box\", \"dtype\": \"{}\", \"shape\": [{act_dim}], \"low\": [{minus}], \"high\": [{ones}]}}", act_dtype.name()),
        }
    } else {
        BoxSpace::unbounded(act_dim, act_dtype)
    }
}

/// The Minari metadata of the converted dataset (with the env spec and D4RL reference scores of
/// a known `--env-id`).
fn metadata_of(
    path: &Path,
    opts: &D4rlOptions,
    episodes: &[Episode],
    obs: &Space,
    act: &BoxSpace,
) -> Map<String, Value> {
    let total_steps: usize = episodes.iter().map(Episode::steps).sum();
    let mut metadata = Map::new();
    metadata.insert("total_episodes".into(), Value::from(episodes.len()));
    metadata.insert("total_steps".into(), Value::from(total_steps));
    metadata.insert("data_format".into(), Value::from("hdf5"));
    metadata.insert("jpeg_encoding".into(), Value::from(true));
    metadata.insert("observation_space".into(), Value::from(obs.serialized.clone()));
    metadata.insert("action_space".into(), Value::from(act.serialized.clone()));
    if let Some(id) = &opts.env_id {
        if let Some(spec) = env_spec_json(id) {
            metadata.insert("env_spec".into(), Value::from(spec));
        }
    }
    let file_name = path.file_name().unwrap_or_default().to_string_lossy().to_string();
    metadata.insert("dataset_id".into(), Value::from(file_name.clone()));
    metadata.insert("algorithm_name".into(), Value::from("D4RL"));
    metadata.insert("description".into(), Value::from(format!("Converted by seabo from the D4RL file {file_name}.")));
    metadata.insert("minari_version".into(), Value::from(minari_version_to_write(None)));
    if let Some((k, _)) = opts.env_id.as_deref().and_then(known) {
        if let Some((lo, hi)) = k.d4rl_ref {
            metadata.insert("ref_min_score".into(), Value::from(lo));
            metadata.insert("ref_max_score".into(), Value::from(hi));
        }
    }
    metadata
}
