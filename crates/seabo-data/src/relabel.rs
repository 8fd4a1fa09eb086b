//! One relabel pipeline: a [`PreparedLabelling`] holds everything a labelling needs once
//! prepared (the chosen expert episodes, the fitted labeller, the key's observation columns,
//! and the episodes the labelling adds to the data: UDS's copies of the expert) and labels a
//! chunk of episodes at a time. `annotate` streams a dataset through it chunk by chunk;
//! training and `seabo info` label a dataset held in memory with it, in the same chunks.
//!
//! The labeller is a kernel one ([`LabellerConfig`]: SEABO, OTR, PWIL, UDS), fit to the expert
//! alone, or a trained one ([`LabellerTrainer`]: ORIL, which seabo-learn implements), trained
//! on the expert and the whole dataset before it labels.

use std::borrow::Cow;
use std::sync::Arc;

use seabo_core::{Episodes, KeyMode, Labeller, LabellerConfig, Transitions};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::{Map, Value};

use crate::atomic::check_cancel;
use crate::d4rl::D4rlOptions;
use crate::error::{DataError, Result};
use crate::expert::{self, ExpertSpec};
use crate::model::{transitions_of, Dataset, Episode};
use crate::progress::Progress;
use crate::space::{KeyColumns, KeyLeaves, Leaf};
use crate::store;
use crate::stream::{DatasetReader, CHUNK_BYTES};

/// A labeller that learns from the data it labels as well as from the expert (ORIL), built
/// outside this crate: it is trained once on the expert's transitions and the whole dataset's,
/// and then labels chunks of episodes like any kernel labeller.
pub trait LabellerTrainer: std::fmt::Debug + Send + Sync {
    /// Its name, as the command line spells it (`"oril"`).
    fn name(&self) -> &'static str;
    /// Its name in titles and descriptions (`"ORIL"`).
    fn display_name(&self) -> &'static str;
    /// Its settings (without the name), as provenance and reports record them.
    fn fields(&self) -> Value;
    /// Which parts of a transition it reads (for checking the expert's widths).
    fn key_mode(&self) -> KeyMode;
    /// The labeller trained on `expert` (the chosen expert episodes) against `data` (every
    /// episode of the dataset to label), both with observations cut to the key's columns.
    fn train(&self, expert: &Episodes<'_>, data: &Episodes<'_>, progress: &Progress) -> Result<Box<dyn Labeller>>;
}

/// The labeller of a labelling: a kernel one with its config, or a trained one.
#[derive(Debug, Clone)]
pub enum LabellerSpec {
    /// SEABO, OTR, PWIL or UDS ([`seabo_core::labeller`]), fit to the expert alone.
    Kernel(LabellerConfig),
    /// A labeller trained on the expert and the data (ORIL).
    Trained(Arc<dyn LabellerTrainer>),
}

impl Default for LabellerSpec {
    fn default() -> Self {
        Self::Kernel(LabellerConfig::default())
    }
}

impl From<LabellerConfig> for LabellerSpec {
    fn from(c: LabellerConfig) -> Self {
        Self::Kernel(c)
    }
}

impl LabellerSpec {
    /// The labeller's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Kernel(c) => c.name(),
            Self::Trained(t) => t.name(),
        }
    }

    /// The name in titles and descriptions.
    pub fn display_name(&self) -> &'static str {
        match self {
            Self::Kernel(c) => c.display_name(),
            Self::Trained(t) => t.display_name(),
        }
    }

    /// Which parts of a transition the labeller reads.
    pub fn key_mode(&self) -> KeyMode {
        match self {
            Self::Kernel(c) => c.key_mode(),
            Self::Trained(t) => t.key_mode(),
        }
    }

    /// Checks a kernel labeller's hyper-parameters (a trained one checks its own where it is
    /// built).
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Kernel(c) => Ok(c.validate()?),
            Self::Trained(_) => Ok(()),
        }
    }

    /// Its settings, without the name (the `config` of the provenance).
    pub fn fields(&self) -> Value {
        match self {
            Self::Kernel(c) => {
                let mut v = serde_json::to_value(c).expect("a labeller config serialises");
                if let Some(m) = v.as_object_mut() {
                    m.remove("name");
                }
                v
            }
            Self::Trained(t) => t.fields(),
        }
    }
}

/// As JSON: `{"name": "otr", ...its fields}`.
impl Serialize for LabellerSpec {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Self::Kernel(c) => c.serialize(s),
            Self::Trained(t) => {
                let mut m = Map::new();
                m.insert("name".into(), Value::from(t.name()));
                if let Value::Object(fields) = t.fields() {
                    m.extend(fields);
                }
                m.serialize(s)
            }
        }
    }
}

/// The chosen expert, as recorded in a labelled dataset's metadata and a run's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpertInfo {
    /// The expert dataset's id (the source's own id for `--expert self`).
    pub dataset_id: String,
    /// Whether the expert episodes come from the labelled dataset itself.
    pub from_self: bool,
    /// The episode ids used.
    pub episode_ids: Vec<usize>,
    /// Their returns (true rewards).
    pub episode_returns: Vec<f64>,
    /// Number of expert transitions.
    pub transitions: usize,
}

/// The episodes a labelling reads: a dataset held in memory, or one streamed from its files.
pub enum LabelSource<'a> {
    /// A whole dataset (training, `seabo info`).
    Loaded(&'a Dataset),
    /// A dataset opened for reading (`annotate`); only its chosen expert episodes and, for a
    /// trained labeller, every episode's key transitions are read here.
    Streamed(&'a mut DatasetReader),
}

impl LabelSource<'_> {
    /// The dataset's id and spaces (a streamed one's episodes are empty).
    fn header(&self) -> &Dataset {
        match self {
            Self::Loaded(ds) => ds,
            Self::Streamed(r) => r.header(),
        }
    }

    fn total_episodes(&self) -> usize {
        match self {
            Self::Loaded(ds) => ds.episodes.len(),
            Self::Streamed(r) => r.total_episodes(),
        }
    }

    fn total_steps(&self) -> Result<usize> {
        match self {
            Self::Loaded(ds) => Ok(ds.total_steps()),
            Self::Streamed(r) => r.total_steps(),
        }
    }

    /// Every episode's return (a streamed dataset's read from its rewards alone where the
    /// format stores them apart).
    fn returns(&mut self, progress: &Progress) -> Result<Vec<f64>> {
        match self {
            Self::Loaded(ds) => Ok(ds.episodes.iter().map(Episode::ret).collect()),
            Self::Streamed(r) => r.returns(progress),
        }
    }

    /// Episode `id`, whose range the caller has checked.
    fn episode(&mut self, id: usize) -> Result<Cow<'_, Episode>> {
        match self {
            Self::Loaded(ds) => Ok(Cow::Borrowed(&ds.episodes[id])),
            Self::Streamed(r) => r.read(id).map(Cow::Owned),
        }
    }

    /// Every episode's score under `select`: its return, or where it starts
    /// ([`expert::near_origin_score`]) when the selection needs that.
    fn scores(&mut self, select: &expert::ExpertSelect, progress: &Progress) -> Result<Vec<f64>> {
        if !select.needs_starts() {
            return self.returns(progress);
        }
        let bar = progress.bar(self.total_episodes() as u64, "reading episode starts");
        let space = self.header().observation_space.clone();
        let mut scores = Vec::with_capacity(self.total_episodes());
        for i in 0..self.total_episodes() {
            check_cancel()?;
            let e = self.episode(i)?;
            scores.push(expert::near_origin_score(&e, &space));
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(scores)
    }
}

/// What a labelling of a whole dataset in memory gives ([`PreparedLabelling::label_dataset`]).
#[derive(Debug, Clone)]
pub struct DatasetLabels {
    /// Every step's reward, in order, the added episodes' (UDS) last.
    pub rewards: Vec<f64>,
    /// The expert chosen.
    pub expert: ExpertInfo,
    /// The observation leaves of the key (`[""]` for a Box space).
    pub key_leaves: Vec<String>,
    /// The chosen expert episodes' transitions `(s, a, s')`, their observations whole.
    pub expert_transitions: (Vec<f64>, Vec<f64>, Vec<f64>),
}

/// A labelling, prepared: the chosen expert, the labeller fitted (or trained) to it, the key's
/// observation columns and the episodes it adds to the data; labels chunks of episodes of the
/// dataset it was prepared on.
pub struct PreparedLabelling {
    labeller: Box<dyn Labeller>,
    expert: Vec<Episode>,
    info: ExpertInfo,
    cols: KeyColumns,
    added: Vec<Episode>,
    obs_dim: usize,
    action_dim: usize,
}

impl PreparedLabelling {
    /// Prepares the labelling of `source` by `labeller` against `expert` (another dataset, or
    /// `source`'s own episodes), with the observation leaves `key_leaves` in the key: resolves
    /// the key's columns, chooses the expert ([`choose_expert`]), checks that it comes from
    /// `source`'s environment and fits the labeller to it (a trained one on `source`'s episodes
    /// too). A labeller that adds the expert's transitions to the data (UDS) has them ready as
    /// new episodes after `source`'s ([`PreparedLabelling::take_added`]).
    pub fn prepare(
        mut source: LabelSource<'_>,
        expert: &ExpertSpec,
        labeller: &LabellerSpec,
        key_leaves: &KeyLeaves,
        d4rl: &D4rlOptions,
        progress: &Progress,
    ) -> Result<Self> {
        let cols = key_leaves.resolve(&source.header().observation_space)?;
        let (expert_ds, info) = choose_expert(&mut source, expert, d4rl, progress)?;
        check_expert(source.header(), &expert_ds, labeller.key_mode())?;
        let keys = KeyTransitions::of(expert_ds.episodes.iter(), expert_ds.obs_dim(), &cols);
        let fitted = match labeller {
            LabellerSpec::Kernel(c) => c.fit(&keys.episodes(&cols, &expert_ds))?,
            LabellerSpec::Trained(t) => {
                let data = data_keys(&mut source, &cols, progress)?;
                t.train(&keys.episodes(&cols, &expert_ds), &data.episodes(&cols, source.header()), progress)?
            }
        };
        let added = match fitted.expert_reward() {
            Some(r) => {
                let expert_steps = expert_ds.total_steps();
                let copies = fitted.expert_copies(source.total_steps()?, expert_steps);
                expert_copies(&expert_ds.episodes, r, copies, source.total_episodes())
            }
            None => Vec::new(),
        };
        let header = source.header();
        Ok(Self {
            labeller: fitted,
            expert: expert_ds.episodes,
            info,
            cols,
            added,
            obs_dim: header.obs_dim(),
            action_dim: header.action_dim(),
        })
    }

    /// The expert chosen.
    pub fn expert(&self) -> &ExpertInfo {
        &self.info
    }

    /// The key's observation columns.
    pub fn key_columns(&self) -> &KeyColumns {
        &self.cols
    }

    /// The episodes the labelling adds after the dataset's (UDS: the expert's, at its reward,
    /// ids from the dataset's episode count on), already labelled; empty for other labellers.
    /// Handed out once.
    pub fn take_added(&mut self) -> Vec<Episode> {
        std::mem::take(&mut self.added)
    }

    /// The rewards of `chunk` (consecutive episodes of the dataset), one vector per episode.
    pub fn label(&self, chunk: &[Episode]) -> Result<Vec<Vec<f64>>> {
        self.rewards_of(chunk, &mut |_| ())
    }

    /// The rewards of every one of `episodes`, in the chunks `annotate` reads
    /// ([`CHUNK_BYTES`] of episodes at a time, [`DatasetReader::next_chunk`]), behind a
    /// progress bar.
    pub fn label_all(&self, episodes: &[Episode], progress: &Progress) -> Result<Vec<Vec<f64>>> {
        let bar = progress.bar(episodes.iter().map(Episode::steps).sum::<usize>() as u64, "computing rewards");
        let mut out = Vec::with_capacity(episodes.len());
        let mut start = 0;
        while start < episodes.len() {
            let end = start + crate::stream::chunk_len(&episodes[start..], CHUNK_BYTES);
            out.extend(self.rewards_of(&episodes[start..end], &mut |n| bar.inc(n as u64))?);
            start = end;
        }
        bar.finish_and_clear();
        Ok(out)
    }

    /// Labels every episode of `ds` (the dataset it was prepared on) and appends the added
    /// episodes (UDS) to it.
    pub fn label_dataset(mut self, ds: &mut Dataset, progress: &Progress) -> Result<DatasetLabels> {
        let mut rewards = self.label_all(&ds.episodes, progress)?.concat();
        let added = self.take_added();
        rewards.extend(added.iter().flat_map(|e| e.rewards.iter().copied()));
        ds.episodes.extend(added);
        let expert_transitions = transitions_of(self.expert.iter(), self.obs_dim);
        Ok(DatasetLabels { rewards, expert: self.info, key_leaves: self.cols.leaves, expert_transitions })
    }

    /// The rewards of `episodes` in batches of about 64k transitions (`done` is told each
    /// batch's steps).
    fn rewards_of(&self, episodes: &[Episode], done: &mut dyn FnMut(usize)) -> Result<Vec<Vec<f64>>> {
        const BATCH: usize = 1 << 16;
        let mut out: Vec<Vec<f64>> = Vec::with_capacity(episodes.len());
        let mut start = 0;
        while start < episodes.len() {
            check_cancel()?;
            let mut end = start;
            let mut steps = 0;
            while end < episodes.len() && (steps == 0 || steps + episodes[end].steps() <= BATCH) {
                steps += episodes[end].steps();
                end += 1;
            }
            let keys = KeyTransitions::of(episodes[start..end].iter(), self.obs_dim, &self.cols);
            let t = keys.transitions(self.cols.width(self.obs_dim), self.action_dim);
            let r = if steps == 0 { Vec::new() } else { self.labeller.label(&Episodes::one(t, &keys.lengths))? };
            let mut off = 0;
            for e in &episodes[start..end] {
                out.push(r[off..off + e.steps()].to_vec());
                off += e.steps();
            }
            done(steps);
            start = end;
        }
        Ok(out)
    }
}

/// The expert of `spec` (another dataset, or `source`'s own episodes), chosen as a labelling
/// chooses it and checked against `source`'s spaces, with no labeller: the demonstrations of a
/// learner that imitates them (DemoDICE).
pub fn choose_demonstrations(
    source: &Dataset,
    spec: &ExpertSpec,
    d4rl: &D4rlOptions,
    progress: &Progress,
) -> Result<(Vec<Episode>, ExpertInfo)> {
    let (expert, info) = choose_expert(&mut LabelSource::Loaded(source), spec, d4rl, progress)?;
    check_expert(source, &expert, KeyMode::Sas)?;
    Ok((expert.episodes, info))
}

/// Chooses the expert of `spec`: its episodes, read whole (an expert is small: one or a few
/// episodes), in a dataset with the id and spaces they come from, and what the metadata
/// records of them. The expert dataset (another one, opened here, or `source` itself for
/// `--expert self`) has its scores read first (returns, or starts), then only its chosen
/// episodes: a large expert dataset is never held whole.
fn choose_expert(
    source: &mut LabelSource<'_>,
    spec: &ExpertSpec,
    d4rl: &D4rlOptions,
    progress: &Progress,
) -> Result<(Dataset, ExpertInfo)> {
    let from_self = spec.dataset.is_none();
    let pick = |from: &mut LabelSource<'_>| -> Result<(Dataset, ExpertInfo)> {
        let scores = from.scores(&spec.select, progress)?;
        let ids = expert::select_by_scores(&from.header().id, &scores, &spec.select)?;
        let episodes: Vec<Episode> = ids.iter().map(|&i| Ok(from.episode(i)?.into_owned())).collect::<Result<_>>()?;
        let h = from.header();
        let ds = Dataset {
            id: h.id.clone(),
            metadata: h.metadata.clone(),
            observation_space: h.observation_space.clone(),
            action_space: h.action_space.clone(),
            episodes,
        };
        let info = expert_info(&ds.id, from_self, ds.episodes.iter());
        Ok((ds, info))
    };
    match &spec.dataset {
        Some(arg) => pick(&mut LabelSource::Streamed(&mut DatasetReader::open(&store::resolve(arg)?, d4rl)?)),
        None => pick(source),
    }
}

/// What the metadata records of the expert `episodes` (in the order used) of dataset `id`.
fn expert_info<'a>(id: &str, from_self: bool, episodes: impl Iterator<Item = &'a Episode>) -> ExpertInfo {
    let (mut episode_ids, mut episode_returns, mut transitions) = (Vec::new(), Vec::new(), 0);
    for e in episodes {
        episode_ids.push(e.id);
        episode_returns.push(e.ret());
        transitions += e.steps();
    }
    ExpertInfo { dataset_id: id.to_string(), from_self, episode_ids, episode_returns, transitions }
}

/// The expert's episodes, `copies` times, as new episodes of the labelled data (UDS, SQIL):
/// ids from `first_id` on, every reward `reward`.
fn expert_copies(episodes: &[Episode], reward: f64, copies: usize, first_id: usize) -> Vec<Episode> {
    std::iter::repeat_n(episodes, copies)
        .flatten()
        .enumerate()
        .map(|(k, e)| {
            let mut e = e.clone();
            e.id = first_id + k;
            e.rewards = vec![reward; e.steps()];
            e.metadata.insert("id".into(), Value::from(e.id));
            e
        })
        .collect()
}

/// Transitions of consecutive episodes with observations cut to the key's columns.
struct KeyTransitions {
    s: Vec<f64>,
    a: Vec<f64>,
    s2: Vec<f64>,
    lengths: Vec<usize>,
}

impl KeyTransitions {
    fn of<'a>(episodes: impl Iterator<Item = &'a Episode> + Clone, obs_dim: usize, cols: &KeyColumns) -> Self {
        let lengths = episodes.clone().map(Episode::steps).collect();
        let (s, a, s2) = transitions_of(episodes, obs_dim);
        match cols.columns {
            None => Self { s, a, s2, lengths },
            Some(_) => Self { s: cols.project(&s, obs_dim), a, s2: cols.project(&s2, obs_dim), lengths },
        }
    }

    /// Appends `other`'s transitions after these.
    fn extend(&mut self, other: Self) {
        self.s.extend(other.s);
        self.a.extend(other.a);
        self.s2.extend(other.s2);
        self.lengths.extend(other.lengths);
    }

    fn transitions(&self, obs_dim: usize, action_dim: usize) -> Transitions<'_> {
        Transitions { observations: &self.s, actions: &self.a, next_observations: &self.s2, obs_dim, action_dim }
    }

    /// As the episodes of a dataset of `ds`'s widths.
    fn episodes(&self, cols: &KeyColumns, ds: &Dataset) -> Episodes<'_> {
        Episodes::one(self.transitions(cols.width(ds.obs_dim()), ds.action_dim()), &self.lengths)
    }
}

/// The key transitions of every episode of `source` (what a trained labeller learns from).
fn data_keys(source: &mut LabelSource<'_>, cols: &KeyColumns, progress: &Progress) -> Result<KeyTransitions> {
    let obs_dim = source.header().obs_dim();
    let mut keys = KeyTransitions::of(std::iter::empty(), obs_dim, cols);
    let bar = progress.bar(source.total_episodes() as u64, "reading the data");
    for id in 0..source.total_episodes() {
        check_cancel()?;
        keys.extend(KeyTransitions::of(std::iter::once(&*source.episode(id)?), obs_dim, cols));
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(keys)
}

fn layout(ds: &Dataset) -> Vec<(String, usize)> {
    ds.observation_space.leaves().iter().map(|l: &Leaf| (l.name(), l.dim)).collect()
}

/// Checks that the expert `expert_ds` comes from `source`'s environment: the same observation
/// layout, and the same action width unless `mode` ignores actions.
fn check_expert(source: &Dataset, expert_ds: &Dataset, mode: KeyMode) -> Result<()> {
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
    if mode != KeyMode::Ss && expert_ds.action_dim() != source.action_dim() {
        return Err(DataError::Incompatible(format!(
            "the expert {} has actions of width {} but the dataset {} has {} (use --mode ss to ignore actions)",
            expert_ds.id,
            expert_ds.action_dim(),
            source.id,
            source.action_dim()
        )));
    }
    Ok(())
}
