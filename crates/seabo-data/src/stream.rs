//! Datasets streamed through in chunks of bounded size: [`DatasetReader`] hands out a
//! dataset's episodes in id order, a chunk of about [`CHUNK_BYTES`] at a time, and
//! [`DatasetWriter`] writes a new Minari dataset chunk by chunk into a staging folder next to
//! the target, renamed into place only when complete ([`crate::atomic::Staging`]). `annotate`
//! and `convert` hold one chunk at a time, so their memory does not grow with the dataset; a
//! dataset in memory is labelled in the same chunks ([`crate::relabel`]).

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::atomic::{check_cancel, Staging};
use crate::d4rl::{self, D4rlOptions};
use crate::error::{DataError, IoContext, Result};
use crate::model::{check_infos_storable, Dataset, Episode, Format};
use crate::progress::Progress;
use crate::registry::storage;
use crate::space::{BoxSpace, Space};
use crate::storage::{EpisodeReader, EpisodeWriter};
use crate::store::{ensure_namespaces, finish_metadata, header, target_dir, Source};

/// Default size of a chunk: the bytes of episodes ([`Episode::bytes`]) read, annotated and
/// written at a time. Large enough that per-chunk costs vanish (the files stay open between
/// chunks, the reward search runs in batches of its own), small enough that a chunk, its
/// search keys and the writer's buffers stay far below a gigabyte on any machine. A chunk
/// ends after the episode that reaches the budget, so an episode longer than the budget is
/// a chunk of its own (one episode must fit in memory).
pub const CHUNK_BYTES: usize = 64 << 20;

/// A dataset opened for reading: its id, metadata and spaces at once, its episodes on
/// demand: by id ([`DatasetReader::read`]) or in id order a chunk at a time
/// ([`DatasetReader::next_chunk`]).
pub struct DatasetReader {
    header: Dataset,
    total_episodes: usize,
    episodes: Episodes,
    next: usize,
}

enum Episodes {
    /// A Minari dataset's files, read when asked.
    Stored(Box<dyn EpisodeReader>),
    /// A D4RL file's episodes: one set of flat arrays, split into episodes as it is read whole.
    InMemory(Vec<Episode>),
}

impl DatasetReader {
    /// Opens a resolved source. A Minari dataset's `metadata.json` is read and its episode
    /// count checked against the files; a D4RL file is read whole.
    pub fn open(source: &Source, d4rl_opts: &D4rlOptions) -> Result<Self> {
        match source {
            Source::D4rl { file } => {
                let mut ds = d4rl::read(file, d4rl_opts)?;
                let episodes = std::mem::take(&mut ds.episodes);
                Ok(Self { header: ds, total_episodes: episodes.len(), episodes: Episodes::InMemory(episodes), next: 0 })
            }
            Source::Minari { data_dir, id, format } => {
                let h = header(data_dir)?;
                let st = storage(*format);
                if let Some(found) = st.count_episodes(data_dir)? {
                    if found != h.total_episodes {
                        return Err(DataError::Corrupt {
                            path: data_dir.clone(),
                            format: "Minari",
                            detail: format!(
                                "metadata.json says {} episodes but the {} files hold {found}",
                                h.total_episodes,
                                format.name()
                            ),
                        });
                    }
                }
                let reader = st.reader(data_dir, &h.observation_space, &h.action_space)?;
                let header = Dataset {
                    id: id.clone(),
                    metadata: h.metadata,
                    observation_space: h.observation_space,
                    action_space: h.action_space,
                    episodes: Vec::new(),
                };
                Ok(Self { header, total_episodes: h.total_episodes, episodes: Episodes::Stored(reader), next: 0 })
            }
        }
    }

    /// The dataset's id, metadata and spaces; its `episodes` are empty (they are read here).
    pub fn header(&self) -> &Dataset {
        &self.header
    }

    /// Number of episodes.
    pub fn total_episodes(&self) -> usize {
        self.total_episodes
    }

    /// Number of steps: a D4RL file's counted, a Minari dataset's from its metadata's
    /// `total_steps`.
    pub fn total_steps(&self) -> Result<usize> {
        match &self.episodes {
            Episodes::InMemory(v) => Ok(v.iter().map(Episode::steps).sum()),
            Episodes::Stored(_) => self
                .header
                .metadata
                .get("total_steps")
                .and_then(serde_json::Value::as_u64)
                .map(|n| n as usize)
                .ok_or_else(|| DataError::Unsupported {
                    what: format!("dataset {}", self.header.id),
                    detail: "its metadata.json has no total_steps, which the expert's share of the data needs".into(),
                }),
        }
    }

    /// Reads episode `id` whole, checked against the spaces' widths.
    pub fn read(&mut self, id: usize) -> Result<Episode> {
        let e = match &mut self.episodes {
            Episodes::Stored(r) => r.read(id)?,
            Episodes::InMemory(v) => v.get(id).cloned().ok_or_else(|| self.no_episode(id))?,
        };
        e.check(self.header.obs_dim(), self.header.action_dim()).map_err(|e| {
            DataError::Invalid(format!(
                "dataset {}: {e} (its metadata.json's spaces disagree with its data)",
                self.header.id
            ))
        })?;
        Ok(e)
    }

    fn no_episode(&self, id: usize) -> DataError {
        DataError::Invalid(format!(
            "episode {id} does not exist: {} has {} episodes",
            self.header.id, self.total_episodes
        ))
    }

    /// The return (sum of the rewards) of every episode, reading only the rewards where the
    /// format stores them apart.
    pub fn returns(&mut self, progress: &Progress) -> Result<Vec<f64>> {
        let bar = progress.bar(self.total_episodes as u64, "reading returns");
        let mut out = Vec::with_capacity(self.total_episodes);
        for id in 0..self.total_episodes {
            check_cancel()?;
            let r: f64 = match &mut self.episodes {
                Episodes::Stored(r) => r.read_rewards(id)?.iter().sum(),
                Episodes::InMemory(v) => v[id].ret(),
            };
            out.push(r);
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(out)
    }

    /// The next episodes in id order, as many as reach `budget` bytes ([`Episode::bytes`]),
    /// at least one; `None` after the last.
    pub fn next_chunk(&mut self, budget: usize) -> Result<Option<Vec<Episode>>> {
        let mut chunk = Vec::new();
        let mut bytes = 0;
        while self.next < self.total_episodes && !chunk_closed(chunk.len(), bytes, budget) {
            check_cancel()?;
            let e = self.read(self.next)?;
            bytes += e.bytes();
            chunk.push(e);
            self.next += 1;
        }
        Ok((!chunk.is_empty()).then_some(chunk))
    }

    /// Reads every episode into one [`Dataset`].
    pub fn into_dataset(mut self, progress: &Progress) -> Result<Dataset> {
        if let Episodes::InMemory(v) = &mut self.episodes {
            let episodes = std::mem::take(v);
            return Ok(Dataset { episodes, ..self.header });
        }
        let bar = progress.bar(self.total_episodes as u64, "reading episodes");
        let mut episodes = Vec::with_capacity(self.total_episodes);
        for id in 0..self.total_episodes {
            check_cancel()?;
            episodes.push(self.read(id)?);
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(Dataset { episodes, ..self.header })
    }
}

/// Whether a chunk of `episodes` episodes and `bytes` bytes is complete under `budget`: once
/// it holds an episode and reaches the budget.
fn chunk_closed(episodes: usize, bytes: usize, budget: usize) -> bool {
    episodes > 0 && bytes >= budget
}

/// How many of `episodes`, from the first, form a chunk of `budget` bytes, as
/// [`DatasetReader::next_chunk`] reads them.
pub(crate) fn chunk_len(episodes: &[Episode], budget: usize) -> usize {
    let (mut n, mut bytes) = (0, 0);
    while n < episodes.len() && !chunk_closed(n, bytes, budget) {
        bytes += episodes[n].bytes();
        n += 1;
    }
    n
}

/// How a [`DatasetWriter`] writes (and so [`crate::load::write_dataset`]).
#[derive(Debug, Clone, Default)]
pub struct WriteOptions {
    /// Replace an existing dataset of that id.
    pub force: bool,
    /// A same-format source `data/` folder whose episodes equal the dataset's but for the
    /// rewards: the storage may copy it and rewrite only the rewards (HDF5 does), keeping every
    /// other byte; otherwise the dataset is written from memory.
    pub copy_from: Option<PathBuf>,
}

/// A new Minari dataset being written chunk by chunk into a staging folder next to its
/// target; dropped before [`DatasetWriter::finish`], it leaves nothing behind.
pub struct DatasetWriter {
    staging: Staging,
    data_dir: PathBuf,
    root: PathBuf,
    out_id: String,
    format: Format,
    episodes: Box<dyn EpisodeWriter>,
    copying: bool,
    written: usize,
    steps: usize,
}

impl DatasetWriter {
    /// Starts the dataset `out_id` under `root` in `format`: checks the id and, unless
    /// `opts.force`, that it does not exist yet, and creates the staging folder. With
    /// `opts.copy_from`, a storage that can copies that source and rewrites only its rewards.
    pub fn create(
        root: &Path,
        out_id: &str,
        format: Format,
        opts: &WriteOptions,
        obs: &Space,
        act: &BoxSpace,
    ) -> Result<Self> {
        let target = target_dir(root, out_id)?;
        let staging = Staging::new(&target, out_id, opts.force)?;
        let data_dir = staging.path().join("data");
        std::fs::create_dir(&data_dir).io("cannot create", &data_dir)?;
        let st = storage(format);
        let copy = match &opts.copy_from {
            Some(src) => st.rewards_writer(src, &data_dir)?,
            None => None,
        };
        let copying = copy.is_some();
        let episodes = match copy {
            Some(w) => w,
            None => st.writer(&data_dir, obs, act)?,
        };
        Ok(Self {
            staging,
            data_dir,
            root: root.to_path_buf(),
            out_id: out_id.to_string(),
            format,
            episodes,
            copying,
            written: 0,
            steps: 0,
        })
    }

    /// The staging folder: the dataset is its `data/` subfolder; scratch files beside it go
    /// with it when the writer is dropped, and must be removed before [`DatasetWriter::finish`].
    pub fn staging_dir(&self) -> &Path {
        self.staging.path()
    }

    /// Appends `episodes`, after checking that their infos can be stored in the format (a
    /// copy keeps the source's bytes: nothing to check).
    pub fn write(&mut self, episodes: &[Episode]) -> Result<()> {
        if !self.copying {
            check_infos_storable(episodes, self.format)?;
        }
        for e in episodes {
            check_cancel()?;
            self.episodes.write(e)?;
            self.written += 1;
            self.steps += e.steps();
        }
        Ok(())
    }

    /// Episodes written so far.
    pub fn episodes(&self) -> usize {
        self.written
    }

    /// Steps written so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Completes the dataset: closes its files, writes `metadata` (completed by
    /// [`finish_metadata`]), renames it into place and creates the namespace files (after the
    /// rename, so that a failed or interrupted write leaves none behind).
    pub fn finish(self, metadata: Map<String, Value>) -> Result<PathBuf> {
        self.episodes.finish()?;
        finish_metadata(&self.data_dir, metadata, &self.out_id, self.format, self.written, self.steps)?;
        let path = self.staging.commit()?;
        ensure_namespaces(&self.root, &self.out_id)?;
        Ok(path)
    }
}
