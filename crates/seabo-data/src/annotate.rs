//! The annotate pipeline: dataset + expert -> SEABO rewards -> a new Minari dataset with
//! provenance, written atomically; and the reward computation on its own (for `info`).

use std::path::PathBuf;
use std::time::Instant;

use seabo_core::{ExpertIndex, KeyMode, SeaboConfig, Transitions};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::atomic::check_cancel;
use crate::d4rl::D4rlOptions;
use crate::error::{DataError, Result};
use crate::expert::{self, ExpertSpec};
use crate::load::{load_source, target_dir, write_dataset, WriteOptions};
use crate::model::{check_infos_storable, transitions_of, Dataset, Format};
use crate::progress::Progress;
use crate::space::{KeyColumns, KeyLeaves, Leaf};
use crate::stats::Stats;
use crate::store::{self, Source};

/// Everything `seabo annotate` needs.
#[derive(Debug, Clone)]
pub struct AnnotateOptions {
    /// The dataset to relabel: a Minari id or path, or a D4RL file.
    pub dataset: String,
    /// The expert.
    pub expert: ExpertSpec,
    /// The new dataset's id.
    pub out_id: String,
    /// Reward config.
    pub config: SeaboConfig,
    /// Storage format of the output (default: the source's; hdf5 for D4RL input).
    pub format: Option<Format>,
    /// Replace an existing output dataset.
    pub force: bool,
    /// Folder the output id lives under (default: [`store::datasets_root`]).
    pub root: Option<PathBuf>,
    /// How to read D4RL inputs (dataset and expert).
    pub d4rl: D4rlOptions,
    /// Which observation leaves enter the key (Dict / Tuple observations; see [`KeyLeaves`]).
    pub key_leaves: KeyLeaves,
}

/// The chosen expert, as recorded in the output's metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpertInfo {
    /// The expert dataset's id (the source's own id for `--expert self`).
    pub dataset_id: String,
    /// Whether the expert episodes come from the annotated dataset itself.
    pub from_self: bool,
    /// The episode ids used.
    pub episode_ids: Vec<usize>,
    /// Their returns (true rewards).
    pub episode_returns: Vec<f64>,
    /// Number of expert transitions.
    pub transitions: usize,
}

/// What `annotate` did.
#[derive(Debug, Clone, Serialize)]
pub struct AnnotateReport {
    /// The new dataset's id.
    pub out_id: String,
    /// Where it was written.
    pub path: PathBuf,
    /// Its storage format.
    pub format: String,
    /// The source's id (or path).
    pub source_id: String,
    /// The expert.
    pub expert: ExpertInfo,
    /// The config used.
    pub config: SeaboConfig,
    /// The observation leaves in the key (`[""]` for a Box space).
    pub key_leaves: Vec<String>,
    /// Episodes written.
    pub episodes: usize,
    /// Steps written.
    pub steps: usize,
    /// Statistics of the new per-step rewards.
    pub reward: Stats,
    /// Statistics of the new per-episode returns.
    pub episode_return: Stats,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Loads the expert dataset (or reuses `source` for `--expert self`) and picks its episodes.
pub fn choose_expert(
    source: &Dataset,
    spec: &ExpertSpec,
    d4rl: &D4rlOptions,
    progress: &Progress,
) -> Result<(Option<Dataset>, ExpertInfo)> {
    let other = match &spec.dataset {
        None => None,
        Some(arg) => Some(load_source(&store::resolve(arg)?, d4rl, progress)?),
    };
    let ds = other.as_ref().unwrap_or(source);
    let ids = expert::select(ds, &spec.select)?;
    let returns = ids.iter().map(|&i| ds.episodes[i].ret()).collect();
    let transitions = ids.iter().map(|&i| ds.episodes[i].steps()).sum();
    let info = ExpertInfo {
        dataset_id: ds.id.clone(),
        from_self: other.is_none(),
        episode_ids: ids,
        episode_returns: returns,
        transitions,
    };
    Ok((other, info))
}

fn layout(ds: &Dataset) -> Vec<(String, usize)> {
    ds.observation_space.leaves().iter().map(|l: &Leaf| (l.name(), l.dim)).collect()
}

/// The observation columns of `ds`'s key for `leaves` (see [`KeyLeaves`]).
pub fn key_columns(ds: &Dataset, leaves: &KeyLeaves) -> Result<KeyColumns> {
    leaves.resolve(&ds.observation_space)
}

/// The transitions of `episodes` with observations cut to the key's columns.
fn key_transitions<'a>(
    episodes: impl Iterator<Item = &'a crate::model::Episode>,
    obs_dim: usize,
    cols: &KeyColumns,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (s, a, s2) = transitions_of(episodes, obs_dim);
    if cols.columns.is_none() {
        return (s, a, s2);
    }
    (cols.project(&s, obs_dim), a, cols.project(&s2, obs_dim))
}

/// [`build_index_with`] the default key leaves ([`KeyLeaves::Auto`]; every column of a Box space).
pub fn build_index(
    source: &Dataset,
    expert_ds: &Dataset,
    expert: &ExpertInfo,
    config: &SeaboConfig,
) -> Result<ExpertIndex> {
    build_index_with(source, expert_ds, expert, config, &key_columns(source, &KeyLeaves::Auto)?)
}

/// [`episode_rewards_with`] the default key leaves (pairs with [`build_index`]).
pub fn episode_rewards(ds: &Dataset, index: &ExpertIndex, progress: &Progress) -> Result<Vec<Vec<f64>>> {
    episode_rewards_with(ds, index, &key_columns(ds, &KeyLeaves::Auto)?, progress)
}

/// Builds the SEABO index over the chosen expert episodes, checking widths against the dataset.
/// The keys use the observation columns `cols` of the dataset (see [`key_columns`]); the
/// rewards must then come from [`episode_rewards_with`] the same `cols`.
pub fn build_index_with(
    source: &Dataset,
    expert_ds: &Dataset,
    expert: &ExpertInfo,
    config: &SeaboConfig,
    cols: &KeyColumns,
) -> Result<ExpertIndex> {
    if expert_ds.obs_dim() != source.obs_dim() {
        return Err(DataError::Incompatible(format!(
            "the expert {} has observations of width {} but the dataset {} has {}: they must come from the same environment",
            expert_ds.id,
            expert_ds.obs_dim(),
            source.id,
            source.obs_dim()
        )));
    }
    if layout(expert_ds) != layout(source) {
        return Err(DataError::Incompatible(format!(
            "the expert {} has observations {} but the dataset {} has {}: they must come from the same environment",
            expert_ds.id,
            expert_ds.observation_space.describe(),
            source.id,
            source.observation_space.describe()
        )));
    }
    if config.mode != KeyMode::Ss && expert_ds.action_dim() != source.action_dim() {
        return Err(DataError::Incompatible(format!(
            "the expert {} has actions of width {} but the dataset {} has {} (use --mode ss to ignore actions)",
            expert_ds.id,
            expert_ds.action_dim(),
            source.id,
            source.action_dim()
        )));
    }
    let eps = expert.episode_ids.iter().map(|&i| &expert_ds.episodes[i]);
    let (s, a, s2) = key_transitions(eps, expert_ds.obs_dim(), cols);
    let w = cols.width(expert_ds.obs_dim());
    let t = Transitions {
        observations: &s,
        actions: &a,
        next_observations: &s2,
        obs_dim: w,
        action_dim: expert_ds.action_dim(),
    };
    Ok(ExpertIndex::from_transitions(&t, config.clone())?)
}

/// SEABO rewards of every episode of `ds`, in batches of about 64k transitions behind a
/// progress bar, the keys' observations cut to `cols`.
pub fn episode_rewards_with(
    ds: &Dataset,
    index: &ExpertIndex,
    cols: &KeyColumns,
    progress: &Progress,
) -> Result<Vec<Vec<f64>>> {
    const BATCH: usize = 1 << 16;
    let bar = progress.bar(ds.total_steps() as u64, "computing rewards");
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(ds.episodes.len());
    let mut start = 0;
    let w = cols.width(ds.obs_dim());
    while start < ds.episodes.len() {
        check_cancel()?;
        let mut end = start;
        let mut steps = 0;
        while end < ds.episodes.len() && (steps == 0 || steps + ds.episodes[end].steps() <= BATCH) {
            steps += ds.episodes[end].steps();
            end += 1;
        }
        let (s, a, s2) = key_transitions(ds.episodes[start..end].iter(), ds.obs_dim(), cols);
        let t = Transitions {
            observations: &s,
            actions: &a,
            next_observations: &s2,
            obs_dim: w,
            action_dim: ds.action_dim(),
        };
        let r = if steps == 0 { Vec::new() } else { index.rewards_for_transitions(&t)? };
        let mut off = 0;
        for e in &ds.episodes[start..end] {
            out.push(r[off..off + e.steps()].to_vec());
            off += e.steps();
        }
        bar.inc(steps as u64);
        start = end;
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The provenance block written under the `seabo` key of the new dataset's metadata.
pub fn provenance(source_id: &str, expert: &ExpertInfo, config: &SeaboConfig, key_leaves: &[String]) -> Value {
    serde_json::json!({
        "key_observation_leaves": key_leaves,
        "source_dataset_id": source_id,
        "expert_dataset_id": expert.dataset_id,
        "expert_from_self": expert.from_self,
        "expert_episode_ids": expert.episode_ids,
        "expert_episode_returns": expert.episode_returns,
        "expert_transitions": expert.transitions,
        "config": config,
        "seabo_version": env!("CARGO_PKG_VERSION"),
    })
}

/// Runs the whole pipeline. The source is only read; the output appears whole or not at all.
pub fn annotate(opts: &AnnotateOptions, progress: &Progress) -> Result<AnnotateReport> {
    let t0 = Instant::now();
    opts.config.validate()?;
    let root = opts.root.clone().unwrap_or_else(store::datasets_root);
    let target = target_dir(&root, &opts.out_id)?;
    if target.exists() && !opts.force {
        return Err(DataError::Exists { id: opts.out_id.clone(), path: target });
    }
    let source = store::resolve(&opts.dataset)?;
    if let Source::Minari { data_dir, .. } = &source {
        let canon = |p: &std::path::Path| p.canonicalize().ok();
        if target.exists() && canon(&target.join("data")) == canon(data_dir) {
            return Err(DataError::Invalid(format!(
                "the output {} is the source dataset itself: a dataset is never modified in place, choose another --out",
                opts.out_id
            )));
        }
    }
    let mut ds = load_source(&source, &opts.d4rl, progress)?;
    if ds.episodes.is_empty() || ds.total_steps() == 0 {
        return Err(DataError::Invalid(format!(
            "the dataset {} has no {}: there is nothing to annotate (nothing was written)",
            ds.id,
            if ds.episodes.is_empty() { "episodes" } else { "transitions" }
        )));
    }
    let (src_format, src_dir) = match &source {
        Source::Minari { data_dir, format, .. } => (Some(*format), Some(data_dir.clone())),
        Source::D4rl { .. } => (None, None),
    };
    let format = opts.format.or(src_format).unwrap_or(Format::Hdf5);
    check_infos_storable(&ds.episodes, format)?;
    let cols = key_columns(&ds, &opts.key_leaves)?;
    let (expert_ds, expert) = choose_expert(&ds, &opts.expert, &opts.d4rl, progress)?;
    let index = build_index_with(&ds, expert_ds.as_ref().unwrap_or(&ds), &expert, &opts.config, &cols)?;
    drop(expert_ds);
    let rewards = episode_rewards_with(&ds, &index, &cols, progress)?;
    drop(index);

    for (e, r) in ds.episodes.iter_mut().zip(&rewards) {
        e.rewards.clone_from(r);
    }
    let desc = ds.metadata.get("description").and_then(Value::as_str).unwrap_or("").to_string();
    let note = format!(
        "Rewards relabelled by SEABO against {} episode(s) of {}.",
        expert.episode_ids.len(),
        expert.dataset_id
    );
    ds.metadata
        .insert("description".into(), Value::from(if desc.is_empty() { note } else { format!("{desc} {note}") }));
    let prov = provenance(&ds.id, &expert, &opts.config, &cols.leaves);
    ds.metadata.insert("seabo".into(), prov);
    // one HDF5 file: copied, then only the rewards rewritten (every other byte stays); everything
    // else is written from memory: what was read is all there is (arrow infos of types seabo has
    // none for are held verbatim), so nothing is read twice
    let copy_from = if src_format == Some(format) { src_dir } else { None };
    let path =
        write_dataset(&ds, &root, &opts.out_id, format, &WriteOptions { force: opts.force, copy_from }, progress)?;
    let steps = ds.total_steps();

    let flat: Vec<f64> = rewards.iter().flatten().copied().collect();
    let returns: Vec<f64> = rewards.iter().map(|r| r.iter().sum()).collect();
    Ok(AnnotateReport {
        out_id: opts.out_id.clone(),
        path,
        format: format.name().into(),
        source_id: ds.id.clone(),
        expert,
        config: opts.config.clone(),
        key_leaves: cols.leaves.clone(),
        episodes: ds.episodes.len(),
        steps,
        reward: Stats::of(&flat),
        episode_return: Stats::of(&returns),
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Converts any readable dataset to a Minari dataset in `format` (rewards untouched), with the
/// same writer as [`annotate`].
pub fn convert(
    dataset: &str,
    out_id: &str,
    format: Format,
    force: bool,
    root: Option<PathBuf>,
    d4rl: &D4rlOptions,
    progress: &Progress,
) -> Result<(PathBuf, Dataset)> {
    let root = root.unwrap_or_else(store::datasets_root);
    let target = target_dir(&root, out_id)?;
    if target.exists() && !force {
        return Err(DataError::Exists { id: out_id.to_string(), path: target });
    }
    let source = store::resolve(dataset)?;
    let mut ds = load_source(&source, d4rl, progress)?;
    ds.metadata.insert("seabo_converted_from".into(), Value::from(ds.id.clone()));
    let path = write_dataset(&ds, &root, out_id, format, &WriteOptions { force, copy_from: None }, progress)?;
    Ok((path, ds))
}
