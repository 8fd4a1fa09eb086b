//! Loading whole datasets, whatever their format, and writing them as Minari datasets.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::atomic::Staging;
use crate::d4rl::{self, D4rlOptions};
use crate::error::{DataError, Result};
use crate::model::{BoxSpace, Dataset, Format};
use crate::progress::Progress;
use crate::store::{self, folder_size_mb, write_json_file, Source};
use crate::{minari_arrow, minari_hdf5};

/// The spaces and size of a Minari dataset, read from its `metadata.json` alone.
#[derive(Debug, Clone)]
pub struct Header {
    /// The raw metadata.
    pub metadata: Map<String, Value>,
    /// Observation space.
    pub observation_space: BoxSpace,
    /// Action space.
    pub action_space: BoxSpace,
    /// Number of episodes.
    pub total_episodes: usize,
}

/// Reads and checks the header of a Minari `data/` folder.
pub fn header(data_dir: &Path) -> Result<Header> {
    let metadata = store::read_metadata(data_dir)?;
    let space = |key: &str, what: &str| -> Result<BoxSpace> {
        let s = metadata.get(key).and_then(Value::as_str).ok_or_else(|| DataError::Unsupported {
            what: format!("dataset at {}", data_dir.display()),
            detail: format!("metadata.json has no {key}; datasets that only name an env_spec are not supported"),
        })?;
        BoxSpace::parse(s, what)
    };
    let observation_space = space("observation_space", "observation space")?;
    let action_space = space("action_space", "action space")?;
    let total_episodes = metadata.get("total_episodes").and_then(Value::as_u64).ok_or_else(|| DataError::Corrupt {
        path: data_dir.join("metadata.json"),
        format: "Minari",
        detail: "no total_episodes".into(),
    })? as usize;
    Ok(Header { metadata, observation_space, action_space, total_episodes })
}

/// Reads a whole dataset from a resolved source.
pub fn load_source(source: &Source, d4rl_opts: &D4rlOptions, progress: &Progress) -> Result<Dataset> {
    match source {
        Source::D4rl { file } => d4rl::read(file, d4rl_opts),
        Source::Minari { data_dir, id, format } => {
            let h = header(data_dir)?;
            let ids: Vec<usize> = (0..h.total_episodes).collect();
            let episodes = match format {
                Format::Hdf5 => {
                    let path = data_dir.join(minari_hdf5::MAIN_FILE);
                    let file = minari_hdf5::open(&path)?;
                    let found = minari_hdf5::count_episodes(&file, &path)?;
                    if found != h.total_episodes {
                        return Err(DataError::Corrupt {
                            path,
                            format: "Minari hdf5",
                            detail: format!("metadata.json says {} episodes but the file holds {found}", h.total_episodes),
                        });
                    }
                    drop(file);
                    minari_hdf5::read_episodes(data_dir, &ids, &h.observation_space, &h.action_space, progress)?
                }
                Format::Arrow => minari_arrow::read_episodes(data_dir, &ids, &h.observation_space, &h.action_space, progress)?,
            };
            for e in &episodes {
                e.check(h.observation_space.dim(), h.action_space.dim())?;
            }
            Ok(Dataset { id: id.clone(), metadata: h.metadata, observation_space: h.observation_space, action_space: h.action_space, episodes })
        }
    }
}

/// Resolves (see [`store::resolve`]) and reads a whole dataset.
pub fn load(arg: &str, d4rl_opts: &D4rlOptions, progress: &Progress) -> Result<Dataset> {
    load_source(&store::resolve(arg)?, d4rl_opts, progress)
}

/// Where a new dataset goes: `root/<id>`; checks the id.
pub fn target_dir(root: &Path, out_id: &str) -> Result<PathBuf> {
    if !store::check_id(out_id)? {
        return Err(DataError::BadId(format!("{out_id} (a version suffix such as -v0 is required)")));
    }
    Ok(root.join(out_id))
}

/// Creates `namespace_metadata.json` (`{}`) in each namespace folder of `out_id` that lacks one, as Minari does.
pub fn ensure_namespaces(root: &Path, out_id: &str) -> Result<()> {
    let parts: Vec<&str> = out_id.split('/').collect();
    let mut dir = root.to_path_buf();
    for p in &parts[..parts.len().saturating_sub(1)] {
        dir = dir.join(p);
        std::fs::create_dir_all(&dir).map_err(|source| DataError::Io { action: "cannot create", path: dir.clone(), source })?;
        let f = dir.join("namespace_metadata.json");
        if !f.exists() {
            std::fs::write(&f, "{}").map_err(|source| DataError::Io { action: "cannot write", path: f.clone(), source })?;
        }
    }
    Ok(())
}

/// Finishes the `metadata.json` of a dataset written into `data_dir`: id, format, counts, size.
pub fn finish_metadata(data_dir: &Path, mut metadata: Map<String, Value>, out_id: &str, format: Format, episodes: usize, steps: usize) -> Result<()> {
    metadata.insert("dataset_id".into(), Value::from(out_id));
    metadata.insert("data_format".into(), Value::from(format.name()));
    metadata.insert("total_episodes".into(), Value::from(episodes));
    metadata.insert("total_steps".into(), Value::from(steps));
    metadata.insert("dataset_size".into(), Value::from(0.0));
    let size = folder_size_mb(data_dir);
    metadata.insert("dataset_size".into(), serde_json::Number::from_f64(size).map(Value::Number).unwrap_or(Value::Null));
    write_json_file(&data_dir.join("metadata.json"), &Value::Object(metadata))
}

/// Writes `ds` as a new Minari dataset `out_id` under `root` in `format`, atomically.
pub fn write_dataset(ds: &Dataset, root: &Path, out_id: &str, format: Format, force: bool, extra: Map<String, Value>, progress: &Progress) -> Result<PathBuf> {
    let target = target_dir(root, out_id)?;
    let staging = Staging::new(&target, out_id, force)?;
    let data_dir = staging.path().join("data");
    std::fs::create_dir(&data_dir).map_err(|source| DataError::Io { action: "cannot create", path: data_dir.clone(), source })?;
    match format {
        Format::Hdf5 => minari_hdf5::write_episodes(&data_dir, &ds.episodes, &ds.observation_space, &ds.action_space, progress)?,
        Format::Arrow => minari_arrow::write_episodes(&data_dir, &ds.episodes, &ds.observation_space, &ds.action_space, progress)?,
    }
    let mut metadata = ds.metadata.clone();
    metadata.extend(extra);
    finish_metadata(&data_dir, metadata, out_id, format, ds.episodes.len(), ds.total_steps())?;
    ensure_namespaces(root, out_id)?;
    staging.commit()
}
