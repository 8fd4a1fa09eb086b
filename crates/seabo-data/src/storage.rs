//! One storage interface, one implementation per Minari storage format, and a registry, as
//! Minari has them (`minari/dataset/minari_storage.py`: the `MinariStorage` base class;
//! `minari/dataset/_storages/__init__.py`: `get_minari_storage(data_format)` over a registry
//! of `hdf5`, `arrow` and `parquet`). Everything that reads or writes a Minari `data/` folder
//! goes through [`storage`]; `annotate` and `convert` share the one writer
//! ([`crate::load::write_dataset`]).

use std::path::Path;

use crate::error::{DataError, Result};
use crate::minari_arrow::{self, FileKind};
use crate::minari_hdf5;
use crate::model::{BoxSpace, Episode, Format};
use crate::progress::Progress;
use crate::space::Space;

/// The episode data of a Minari `data/` folder in one storage format (the dataset-level
/// `metadata.json` is common to all formats and written by [`crate::load::finish_metadata`]).
pub trait Storage: Sync {
    /// The `data_format` this storage reads and writes (Minari's `MinariStorage.FORMAT`).
    fn format(&self) -> Format;

    /// Number of episodes the files hold, when the format can tell without reading them all
    /// (checked against `total_episodes`); `None` when it cannot.
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>>;

    /// Reads episodes `ids` whole (Minari's `get_episodes`), observations flattened in `obs`'s
    /// flatten order.
    fn read_episodes(
        &self,
        data_dir: &Path,
        ids: &[usize],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<Vec<Episode>>;

    /// Writes `episodes` (ids renumbered from 0) into the empty folder `data_dir`, with each
    /// episode's metadata (Minari's `update_episodes`); every check that can fail runs before
    /// the first byte is written.
    fn write_episodes(
        &self,
        data_dir: &Path,
        episodes: &[Episode],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<()>;

    /// Writes a copy of the same-format dataset at `src_data_dir` into `data_dir` with only the
    /// rewards replaced, keeping every other byte, if this format can (`Ok(false)` otherwise,
    /// and then the caller writes from memory).
    fn copy_with_rewards(
        &self,
        _src_data_dir: &Path,
        _data_dir: &Path,
        _rewards: &[Vec<f64>],
        _progress: &Progress,
    ) -> Result<bool> {
        Ok(false)
    }
}

/// Minari's `hdf5` storage: `data/main_data.hdf5`.
pub struct Hdf5Storage;

impl Storage for Hdf5Storage {
    fn format(&self) -> Format {
        Format::Hdf5
    }
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>> {
        let path = data_dir.join(minari_hdf5::MAIN_FILE);
        let file = minari_hdf5::open(&path)?;
        minari_hdf5::count_episodes(&file, &path).map(Some)
    }
    fn read_episodes(
        &self,
        data_dir: &Path,
        ids: &[usize],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<Vec<Episode>> {
        minari_hdf5::read_episodes(data_dir, ids, obs, act, progress)
    }
    fn write_episodes(
        &self,
        data_dir: &Path,
        episodes: &[Episode],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<()> {
        minari_hdf5::write_episodes(data_dir, episodes, obs, act, progress)
    }
    fn copy_with_rewards(
        &self,
        src_data_dir: &Path,
        data_dir: &Path,
        rewards: &[Vec<f64>],
        progress: &Progress,
    ) -> Result<bool> {
        minari_hdf5::copy_with_rewards(src_data_dir, data_dir, rewards, progress).map(|()| true)
    }
}

/// Minari's `arrow` storage: `data/<episode>/part-0.arrow` (Arrow IPC).
pub struct ArrowStorage;
/// Minari's `parquet` storage (`ParquetStorage(ArrowStorage)`): the same tables as Parquet files.
pub struct ParquetStorage;

fn count_episode_folders(data_dir: &Path) -> Result<Option<usize>> {
    let rd = std::fs::read_dir(data_dir).map_err(|source| DataError::Io {
        action: "cannot read",
        path: data_dir.to_path_buf(),
        source,
    })?;
    Ok(Some(
        rd.flatten().filter(|e| e.path().is_dir() && e.file_name().to_string_lossy().parse::<usize>().is_ok()).count(),
    ))
}

impl Storage for ArrowStorage {
    fn format(&self) -> Format {
        Format::Arrow
    }
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>> {
        count_episode_folders(data_dir)
    }
    fn read_episodes(
        &self,
        data_dir: &Path,
        ids: &[usize],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<Vec<Episode>> {
        minari_arrow::read_episodes(data_dir, ids, obs, act, FileKind::Ipc, progress)
    }
    fn write_episodes(
        &self,
        data_dir: &Path,
        episodes: &[Episode],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<()> {
        minari_arrow::write_episodes(data_dir, episodes, obs, act, FileKind::Ipc, progress)
    }
}

impl Storage for ParquetStorage {
    fn format(&self) -> Format {
        Format::Parquet
    }
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>> {
        count_episode_folders(data_dir)
    }
    fn read_episodes(
        &self,
        data_dir: &Path,
        ids: &[usize],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<Vec<Episode>> {
        minari_arrow::read_episodes(data_dir, ids, obs, act, FileKind::Parquet, progress)
    }
    fn write_episodes(
        &self,
        data_dir: &Path,
        episodes: &[Episode],
        obs: &Space,
        act: &BoxSpace,
        progress: &Progress,
    ) -> Result<()> {
        minari_arrow::write_episodes(data_dir, episodes, obs, act, FileKind::Parquet, progress)
    }
}

/// The registry: `data_format` name -> storage, in Minari's order.
static REGISTRY: [(&str, &dyn Storage); 3] =
    [("arrow", &ArrowStorage), ("hdf5", &Hdf5Storage), ("parquet", &ParquetStorage)];

/// The storage of a format (Minari's `get_minari_storage`).
pub fn storage(format: Format) -> &'static dyn Storage {
    let s =
        REGISTRY.iter().find(|(name, _)| *name == format.name()).map(|(_, s)| *s).expect("every Format has a storage");
    debug_assert_eq!(s.format(), format, "storage type mismatch");
    s
}

/// The storage of a `data_format` name; an unknown name lists the known ones.
pub fn storage_named(name: &str) -> Result<&'static dyn Storage> {
    REGISTRY.iter().find(|(n, _)| *n == name).map(|(_, s)| *s).ok_or_else(|| DataError::Unsupported {
        what: "storage format".into(),
        detail: format!("{name:?}: no storage implemented for it; available formats: {:?}", storage_keys()),
    })
}

/// The format names there are storages for (Minari's `get_storage_keys`).
pub fn storage_keys() -> Vec<&'static str> {
    REGISTRY.iter().map(|(n, _)| *n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_has_its_storage() {
        for f in [Format::Hdf5, Format::Arrow, Format::Parquet] {
            assert_eq!(storage(f).format(), f);
            assert_eq!(storage_named(f.name()).unwrap().format(), f);
        }
        assert_eq!(storage_keys(), ["arrow", "hdf5", "parquet"]);
        assert!(storage_named("zarr").err().unwrap().to_string().contains("parquet"));
    }
}
