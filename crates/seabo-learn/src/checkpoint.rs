//! Checkpoints as [safetensors](https://huggingface.co/docs/safetensors): every tensor of the
//! learner state named by network and layer (`actor.0.weight`, `target_q1.2.bias`,
//! `adam_m.q1.0.weight`, ...; weights in PyTorch's `nn.Linear` layout, `out x in`, `f32`), and
//! the run header (config, step, normalisation, sampler position) as JSON under the metadata
//! key `seabo`. A run that samples by priority (TD7) also stores its sampler's priorities,
//! `sampler.priorities` ([`crate::train::PRIORITIES_ARRAY`]), and a fine-tuning its online
//! transitions, `replay.*`. numpy (`safetensors.numpy.load_file`), PyTorch and JAX read it as it is.
//! Written to a temporary file and renamed, so a killed run never leaves a half-written one.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{io_err, LearnError, Result};
use crate::learner::Learner;
use crate::nets::host::{NamedArray, ObsNorm};

/// The checkpoint's file name inside a run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// The file name of the format before safetensors (refused with a clear error).
pub const OLD_CHECKPOINT_FILE: &str = "checkpoint.iql";
/// The metadata key holding the header.
pub const METADATA_KEY: &str = "seabo";
/// The header's format tag.
pub const FORMAT: &str = "seabo-checkpoint/2";

/// Everything in a checkpoint besides the tensors.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CheckpointHeader {
    /// [`FORMAT`].
    pub format: String,
    /// The seabo version that wrote it.
    pub seabo_version: String,
    /// The run's configuration (its `algo` says which learner the tensors belong to).
    pub config: TrainConfig,
    /// Gradient steps taken.
    pub step: u64,
    /// Observation width (flattened).
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Gymnasium id of the environment.
    pub env_id: String,
    /// Reference returns for normalised scores.
    pub ref_min_score: Option<f64>,
    /// Reference returns for normalised scores.
    pub ref_max_score: Option<f64>,
    /// Observation normalisation `(obs - mean) / std`, if any.
    pub obs_mean: Option<Vec<f64>>,
    /// Observation normalisation `(obs - mean) / std`, if any.
    pub obs_std: Option<Vec<f64>>,
    /// Word position of the minibatch sampler's ChaCha stream.
    pub sampler_word_pos: u128,
    /// Summary of the training data (size, widths, hash of every value), checked on resume.
    pub data_fingerprint: String,
    /// Sums of the update statistics of the unfinished logging window, and its length.
    pub log_window: (BTreeMap<String, f64>, u64),
    /// The state of online fine-tuning, in a fine-tuning checkpoint (whose arrays also hold
    /// the online transitions, `replay.*`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub online: Option<OnlineState>,
}

/// What a fine-tuning checkpoint holds besides the learner and the online transitions.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OnlineState {
    /// Its configuration.
    pub config: crate::config::FinetuneConfig,
    /// The online phase the learner's update follows.
    pub phase: crate::learner::OnlinePhase,
    /// The offline data's reward scaling, applied to each online reward.
    pub reward_map: crate::dataset::RewardMap,
    /// Online steps taken.
    pub online_step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Position of the exploration noise's stream.
    pub explore_word_pos: u128,
}

impl CheckpointHeader {
    /// The observation normalisation, checked against `obs_dim` (a header with a mean but no
    /// standard deviation, or the reverse, is refused rather than read as "none").
    pub fn obs_norm(&self) -> Result<ObsNorm> {
        match (&self.obs_mean, &self.obs_std) {
            (None, None) => Ok(ObsNorm::default()),
            (Some(m), Some(s)) => ObsNorm::new(m.clone(), s.clone(), self.obs_dim),
            _ => Err(LearnError::Config("the header has only one of obs_mean and obs_std".into())),
        }
    }
}

/// A checkpoint read back.
pub struct Checkpoint {
    /// The header.
    pub header: CheckpointHeader,
    /// The tensors, sorted by name.
    pub arrays: Vec<NamedArray>,
}

impl Checkpoint {
    /// Rebuilds the learner stored in this checkpoint.
    pub fn learner(&self) -> Result<Box<dyn Learner>> {
        let h = &self.header;
        let mut learner = crate::config::new_learner(&h.config, h.obs_dim, h.action_dim)?;
        let norm = h.obs_norm().map_err(|e| LearnError::Format(format!("the checkpoint's header: {e}")))?;
        learner.set_obs_norm(norm);
        learner.import(&self.arrays, h.step)?;
        Ok(learner)
    }
}

/// Writes `arrays` with `header` to `path` atomically.
pub fn save(path: &Path, header: &CheckpointHeader, arrays: &[NamedArray]) -> Result<()> {
    let json = serde_json::to_string(header).map_err(|e| LearnError::Format(e.to_string()))?;
    let bytes: Vec<Vec<u8>> = arrays.iter().map(|a| a.values.iter().flat_map(|v| v.to_le_bytes()).collect()).collect();
    let views = arrays
        .iter()
        .zip(&bytes)
        .map(|(a, b)| {
            TensorView::new(Dtype::F32, a.shape.clone(), b)
                .map(|v| (a.name.clone(), v))
                .map_err(|e| LearnError::Format(format!("tensor `{}`: {e}", a.name)))
        })
        .collect::<Result<Vec<_>>>()?;
    let meta = HashMap::from([(METADATA_KEY.to_string(), json)]);
    let tmp = tmp_path(path);
    let write = || -> std::io::Result<()> {
        let data = safetensors::serialize(views, Some(meta)).map_err(std::io::Error::other)?;
        let f = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut &f, &data)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        LearnError::Io { context: format!("writing checkpoint {}", path.display()), source: e }
    })
}

fn tmp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// The checkpoint of a run directory, or a clear error for a run of the old format.
pub fn path_in(run_dir: &Path) -> Result<PathBuf> {
    let p = run_dir.join(CHECKPOINT_FILE);
    if !p.exists() && run_dir.join(OLD_CHECKPOINT_FILE).exists() {
        return Err(LearnError::Checkpoint {
            path: run_dir.join(OLD_CHECKPOINT_FILE),
            reason: "this checkpoint is in the old checkpoint.iql format (seabo's before safetensors \
                     checkpoints), which this version does not read: train the run again"
                .into(),
        });
    }
    Ok(p)
}

/// Reads a checkpoint written by [`save`].
pub fn load(path: &Path) -> Result<Checkpoint> {
    let bad = |reason: String| LearnError::Checkpoint { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(io_err(format!("opening checkpoint {}", path.display())))?;
    if bytes.starts_with(b"SEABO-IQL/1\n") {
        return Err(bad("a checkpoint in the old checkpoint.iql format (seabo's before safetensors checkpoints), which this version does not read: train the run again".into()));
    }
    let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file ({e})")))?;
    let json = meta.metadata().as_ref().and_then(|m| m.get(METADATA_KEY)).ok_or_else(|| {
        bad(format!("a safetensors file without seabo's `{METADATA_KEY}` metadata: not a seabo checkpoint"))
    })?;
    let header: CheckpointHeader = serde_json::from_str(json).map_err(|e| bad(format!("header: {e}")))?;
    if header.format != FORMAT {
        return Err(bad(format!("format `{}`, this version reads `{FORMAT}`", header.format)));
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut arrays = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(format!("tensor `{name}` is {:?}, not f32", view.dtype())));
        }
        let values = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        arrays.push(NamedArray { name, shape: view.shape().to_vec(), values });
    }
    arrays.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(Checkpoint { header, arrays })
}
