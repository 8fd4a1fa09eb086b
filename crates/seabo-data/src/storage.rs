//! One storage interface, one implementation per Minari storage format, and a lookup, as
//! Minari has them (`minari/dataset/minari_storage.py`: the `MinariStorage` base class;
//! `minari/dataset/_storages/__init__.py`: `get_minari_storage(data_format)` over a registry
//! of `hdf5`, `arrow` and `parquet`). Everything that reads or writes a Minari `data/` folder
//! goes through [`storage`], one episode at a time ([`EpisodeReader`], [`EpisodeWriter`]), so
//! that datasets stream through in chunks ([`crate::stream`]); `annotate`, `convert` and
//! [`crate::load::write_dataset`] share the one writer ([`crate::stream::DatasetWriter`]).

use std::path::Path;

use crate::error::{DataError, Result};
use crate::minari_arrow::{ArrowReader, ArrowWriter, FileKind};
use crate::minari_hdf5;
use crate::model::{BoxSpace, Episode, Format};
use crate::space::Space;

/// Reads one dataset's episodes one at a time, in any order (the file kept open between
/// them where the format has one file).
pub trait EpisodeReader {
    /// Reads episode `id` whole (as Minari's `get_episodes`), observations flattened in the
    /// observation space's flatten order.
    fn read(&mut self, id: usize) -> Result<Episode>;

    /// Episode `id`'s rewards alone; formats that store them apart read nothing else.
    fn read_rewards(&mut self, id: usize) -> Result<Vec<f64>> {
        self.read(id).map(|e| e.rewards)
    }
}

/// Writes a new dataset's episodes one at a time, with each episode's metadata (Minari's
/// `update_episodes`), renumbered from 0 in the order given. The infos must be storable in
/// the format ([`crate::model::check_infos_storable`]). Until [`EpisodeWriter::finish`] the
/// folder is incomplete: writers write into a staging folder ([`crate::atomic::Staging`]).
pub trait EpisodeWriter {
    /// Appends one episode.
    fn write(&mut self, episode: &Episode) -> Result<()>;
    /// Completes the files.
    fn finish(self: Box<Self>) -> Result<()>;
}

/// The episode data of a Minari `data/` folder in one storage format (the dataset-level
/// `metadata.json` is common to all formats and written by [`crate::load::finish_metadata`]).
pub trait Storage: Sync {
    /// The `data_format` this storage reads and writes (Minari's `MinariStorage.FORMAT`).
    fn format(&self) -> Format;

    /// Number of episodes the files hold, when the format can tell without reading them all
    /// (checked against `total_episodes`); `None` when it cannot.
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>>;

    /// A reader of the episodes in `data_dir`.
    fn reader(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeReader>>;

    /// A writer of episodes into the empty folder `data_dir`.
    fn writer(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeWriter>>;

    /// If this format can: a writer into `data_dir` of a copy of the same-format dataset at
    /// `src_data_dir` in which each episode written replaces only the rewards of the source
    /// episode at its position, every other byte kept (`Ok(None)` otherwise: then the caller
    /// writes with [`Storage::writer`]).
    fn rewards_writer(&self, _src_data_dir: &Path, _data_dir: &Path) -> Result<Option<Box<dyn EpisodeWriter>>> {
        Ok(None)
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
    fn reader(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeReader>> {
        Ok(Box::new(minari_hdf5::Hdf5Reader::open(data_dir, obs, act)?))
    }
    fn writer(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeWriter>> {
        Ok(Box::new(minari_hdf5::Hdf5Writer::create(data_dir, obs, act)?))
    }
    fn rewards_writer(&self, src_data_dir: &Path, data_dir: &Path) -> Result<Option<Box<dyn EpisodeWriter>>> {
        Ok(Some(Box::new(minari_hdf5::Hdf5RewardsWriter::copy(src_data_dir, data_dir)?)))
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
    fn reader(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeReader>> {
        Ok(Box::new(ArrowReader::new(data_dir, obs, act, FileKind::Ipc)))
    }
    fn writer(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeWriter>> {
        Ok(Box::new(ArrowWriter::new(data_dir, obs, act, FileKind::Ipc)))
    }
}

impl Storage for ParquetStorage {
    fn format(&self) -> Format {
        Format::Parquet
    }
    fn count_episodes(&self, data_dir: &Path) -> Result<Option<usize>> {
        count_episode_folders(data_dir)
    }
    fn reader(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeReader>> {
        Ok(Box::new(ArrowReader::new(data_dir, obs, act, FileKind::Parquet)))
    }
    fn writer(&self, data_dir: &Path, obs: &Space, act: &BoxSpace) -> Result<Box<dyn EpisodeWriter>> {
        Ok(Box::new(ArrowWriter::new(data_dir, obs, act, FileKind::Parquet)))
    }
}

/// The storage of a format (Minari's `get_minari_storage`; [`Format`]'s `FromStr` reads the
/// `data_format` name).
pub fn storage(format: Format) -> &'static dyn Storage {
    match format {
        Format::Arrow => &ArrowStorage,
        Format::Hdf5 => &Hdf5Storage,
        Format::Parquet => &ParquetStorage,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_has_its_storage() {
        for f in [Format::Hdf5, Format::Arrow, Format::Parquet] {
            assert_eq!(storage(f).format(), f);
            assert_eq!(f.name().parse::<Format>().unwrap(), f);
        }
        assert!("zarr".parse::<Format>().unwrap_err().to_string().contains("parquet"));
    }
}
