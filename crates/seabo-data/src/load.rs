//! Loading whole datasets, whatever their format, and writing them as Minari datasets (on
//! top of the chunked reader and writer of [`crate::stream`]).

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::d4rl::D4rlOptions;
use crate::error::{DataError, Result};
use crate::model::{check_infos_storable, BoxSpace, Dataset, Format};
use crate::progress::Progress;
use crate::space::Space;
use crate::store::{self, folder_size_mb, write_json_file, Source};
use crate::stream::DatasetReader;
use crate::stream::DatasetWriter;

/// The spaces and size of a Minari dataset, read from its `metadata.json` alone.
#[derive(Debug, Clone)]
pub struct Header {
    /// The raw metadata.
    pub metadata: Map<String, Value>,
    /// Observation space.
    pub observation_space: Space,
    /// Action space.
    pub action_space: BoxSpace,
    /// Number of episodes.
    pub total_episodes: usize,
}

/// Reads and checks the header of a Minari `data/` folder.
pub fn header(data_dir: &Path) -> Result<Header> {
    let metadata = store::read_metadata(data_dir)?;
    let space = |key: &str| -> Result<&str> {
        metadata.get(key).and_then(Value::as_str).ok_or_else(|| DataError::Unsupported {
            what: format!("dataset at {}", data_dir.display()),
            detail: format!("metadata.json has no {key}; datasets that only name an env_spec are not supported"),
        })
    };
    let observation_space = Space::parse(space("observation_space")?, "observation space")?;
    let action_space = BoxSpace::parse(space("action_space")?, "action space")?;
    let total_episodes = metadata.get("total_episodes").and_then(Value::as_u64).ok_or_else(|| DataError::Corrupt {
        path: data_dir.join("metadata.json"),
        format: "Minari",
        detail: "no total_episodes".into(),
    })? as usize;
    Ok(Header { metadata, observation_space, action_space, total_episodes })
}

/// Reads a whole dataset from a resolved source.
pub fn load_source(source: &Source, d4rl_opts: &D4rlOptions, progress: &Progress) -> Result<Dataset> {
    DatasetReader::open(source, d4rl_opts)?.into_dataset(progress)
}

/// Resolves (see [`store::resolve`]) and reads a whole dataset.
pub fn load(arg: &str, d4rl_opts: &D4rlOptions, progress: &Progress) -> Result<Dataset> {
    load_source(&store::resolve(arg)?, d4rl_opts, progress)
}

/// Where a new dataset goes: `root/<id>`; checks the id.
pub fn target_dir(root: &Path, out_id: &str) -> Result<PathBuf> {
    if !store::check_id(out_id)? {
        return Err(DataError::MissingVersion(out_id.to_string()));
    }
    Ok(root.join(out_id))
}

/// Creates `namespace_metadata.json` (`{}`) in each namespace folder of `out_id` that lacks one, as Minari does.
pub fn ensure_namespaces(root: &Path, out_id: &str) -> Result<()> {
    let parts: Vec<&str> = out_id.split('/').collect();
    let mut dir = root.to_path_buf();
    for p in &parts[..parts.len().saturating_sub(1)] {
        dir = dir.join(p);
        std::fs::create_dir_all(&dir).map_err(|source| DataError::Io {
            action: "cannot create",
            path: dir.clone(),
            source,
        })?;
        let f = dir.join("namespace_metadata.json");
        if !f.exists() {
            std::fs::write(&f, "{}").map_err(|source| DataError::Io {
                action: "cannot write",
                path: f.clone(),
                source,
            })?;
        }
    }
    Ok(())
}

/// Finishes the `metadata.json` of a dataset written into `data_dir`: id, format, counts, a
/// `minari_version` the installed Minari accepts ([`store::minari_version_to_write`]), size.
pub fn finish_metadata(
    data_dir: &Path,
    mut metadata: Map<String, Value>,
    out_id: &str,
    format: Format,
    episodes: usize,
    steps: usize,
) -> Result<()> {
    metadata.insert("dataset_id".into(), Value::from(out_id));
    metadata.insert("data_format".into(), Value::from(format.name()));
    metadata.insert("total_episodes".into(), Value::from(episodes));
    metadata.insert("total_steps".into(), Value::from(steps));
    let version = store::minari_version_to_write(metadata.get("minari_version").and_then(Value::as_str));
    metadata.insert("minari_version".into(), Value::from(version));
    metadata.insert("dataset_size".into(), Value::from(0.0));
    let size = folder_size_mb(data_dir);
    metadata
        .insert("dataset_size".into(), serde_json::Number::from_f64(size).map(Value::Number).unwrap_or(Value::Null));
    write_json_file(&data_dir.join("metadata.json"), &Value::Object(metadata))
}

/// How [`write_dataset`] writes.
#[derive(Debug, Clone, Default)]
pub struct WriteOptions {
    /// Replace an existing dataset of that id.
    pub force: bool,
    /// A same-format source `data/` folder whose episodes equal the dataset's but for the
    /// rewards: the storage may copy it and rewrite only the rewards (HDF5 does), keeping every
    /// other byte; otherwise the dataset is written from memory.
    pub copy_from: Option<PathBuf>,
}

/// Writes the whole dataset `ds` (episodes and `ds.metadata`, which the caller has
/// completed) as a new Minari dataset `out_id` under `root` in `format`, with the writer of
/// `annotate` and `convert` ([`DatasetWriter`]): every check that can fail runs before
/// anything is written, the data goes to a hidden folder next to the target, and only a
/// complete dataset is renamed into place.
pub fn write_dataset(
    ds: &Dataset,
    root: &Path,
    out_id: &str,
    format: Format,
    opts: &WriteOptions,
    progress: &Progress,
) -> Result<PathBuf> {
    target_dir(root, out_id)?;
    check_infos_storable(&ds.episodes, format)?;
    let mut out = DatasetWriter::create(root, out_id, format, opts, &ds.observation_space, &ds.action_space)?;
    let bar = progress.bar(ds.episodes.len() as u64, "writing episodes");
    for e in &ds.episodes {
        out.write(std::slice::from_ref(e))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    out.finish(ds.metadata.clone())
}
