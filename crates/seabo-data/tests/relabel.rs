//! The relabel pipeline: a trained labeller plugged in through `LabellerTrainer` is trained on
//! the chosen expert and every episode of the data, and `annotate` writes its rewards as it
//! writes a kernel labeller's; UDS's added episodes are the same whether a dataset is
//! streamed or labelled in memory.

use std::path::Path;
use std::sync::Arc;

use seabo_core::labeller::{SqilConfig, UdsConfig};
use seabo_core::{Episodes, KeyMode, Labeller, LabellerConfig};
use seabo_data::{
    annotate_in_chunks, D4rlOptions, Dataset, Format, LabelSource, LabellerSpec, LabellerTrainer, PreparedLabelling,
    Progress, WriteOptions,
};
use serde_json::{json, Value};

mod common;
use common::{annotate_options as opts, synthetic};

fn write(ds: &Dataset, root: &Path, id: &str, format: Format) {
    seabo_data::write_dataset(ds, root, id, format, &WriteOptions::default(), &Progress::hidden()).unwrap();
}

fn load(root: &Path, id: &str) -> Dataset {
    seabo_data::load(root.join(id).to_str().unwrap(), &D4rlOptions::default(), &Progress::hidden()).unwrap()
}

/// The mean of the first observation column of `t`'s rows.
fn mean_s0(e: &Episodes<'_>) -> f64 {
    let t = &e.transitions;
    let rows: Vec<f64> = t.observations.chunks_exact(t.obs_dim).map(|r| r[0]).collect();
    rows.iter().sum::<f64>() / rows.len() as f64
}

/// A trained labeller for the test: the reward of a step is its first observation value plus
/// the mean of that column over the expert and over the whole data it was trained on, plus
/// `shift`; so a reward tells whether the trainer saw the right expert and every episode.
#[derive(Debug)]
struct Centred {
    shift: f64,
}

struct CentredLabeller {
    offset: f64,
}

impl Labeller for CentredLabeller {
    fn label(&self, episodes: &Episodes<'_>) -> seabo_core::Result<Vec<f64>> {
        let t = &episodes.transitions;
        Ok(t.observations.chunks_exact(t.obs_dim).map(|r| r[0] + self.offset).collect())
    }
}

impl LabellerTrainer for Centred {
    fn name(&self) -> &'static str {
        "centred"
    }
    fn display_name(&self) -> &'static str {
        "Centred"
    }
    fn fields(&self) -> Value {
        json!({ "shift": self.shift })
    }
    fn key_mode(&self) -> KeyMode {
        KeyMode::Sa
    }
    fn train(
        &self,
        expert: &Episodes<'_>,
        data: &Episodes<'_>,
        _progress: &Progress,
    ) -> seabo_data::Result<Box<dyn Labeller>> {
        Ok(Box::new(CentredLabeller { offset: mean_s0(expert) + mean_s0(data) + self.shift }))
    }
}

/// The mean of the first observation column over the steps of `episodes`.
fn steps_mean_s0<'a>(episodes: impl Iterator<Item = &'a seabo_data::Episode>, od: usize) -> f64 {
    let rows: Vec<f64> = episodes.flat_map(|e| (0..e.steps()).map(move |i| e.observations[i * od])).collect();
    rows.iter().sum::<f64>() / rows.len() as f64
}

#[test]
fn a_trained_labeller_learns_from_the_expert_and_every_episode_and_annotate_writes_its_rewards() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let src = synthetic("tt/src-v0", &[20, 1, 7, 300, 3, 45], 4, 2, 3);
    let exp = synthetic("tt/exp-v0", &[10, 12, 9], 4, 2, 99);
    write(&src, root, "tt/src-v0", Format::Arrow);
    write(&exp, root, "tt/exp-v0", Format::Hdf5);
    let mut o = opts(root, "tt/src-v0", Some("tt/exp-v0"), "tt/centred-v0");
    o.labeller = LabellerSpec::Trained(Arc::new(Centred { shift: 0.25 }));
    // one episode a chunk: the trainer still sees every episode before the first is labelled
    let rep = annotate_in_chunks(&o, 1, &Progress::hidden()).unwrap();
    let best = exp.episodes.iter().max_by(|a, b| a.ret().total_cmp(&b.ret())).unwrap();
    assert_eq!(rep.expert.episode_ids, [best.id]);
    let offset = steps_mean_s0(std::iter::once(best), 4) + steps_mean_s0(src.episodes.iter(), 4) + 0.25;
    let got = load(root, "tt/centred-v0");
    assert_eq!(got.episodes.len(), src.episodes.len());
    for (g, s) in got.episodes.iter().zip(&src.episodes) {
        let want: Vec<f64> = (0..s.steps()).map(|i| s.observations[i * 4] + offset).collect();
        assert_eq!(g.rewards, want, "episode {}", s.id);
        assert_eq!(g.observations, s.observations);
    }
    // labelled in memory (training, `seabo info`): the same rewards
    let whole = load(root, "tt/src-v0");
    let p = Progress::hidden();
    let prepared =
        PreparedLabelling::prepare(LabelSource::Loaded(&whole), &o.expert, &o.labeller, &o.key_leaves, &o.d4rl, &p)
            .unwrap();
    let in_memory = prepared.label_all(&whole.episodes, &p).unwrap();
    assert_eq!(in_memory, got.episodes.iter().map(|e| e.rewards.clone()).collect::<Vec<_>>());
    // recorded like any labeller
    let prov = &got.metadata["seabo"];
    assert_eq!((&prov["labeller"], &prov["config"]), (&json!("centred"), &json!({ "shift": 0.25 })));
    assert!(got.metadata["description"].as_str().unwrap().contains("relabelled by Centred"));
    let report = serde_json::to_value(&rep).unwrap();
    assert_eq!(report["config"], json!({ "name": "centred", "shift": 0.25 }));
}

/// `o` annotated one episode at a time (streamed), and its source labelled whole in memory:
/// the report, the written dataset, the source with the added episodes, and its labels.
fn streamed_and_in_memory(
    o: &seabo_data::AnnotateOptions,
    root: &Path,
) -> (seabo_data::AnnotateReport, Dataset, Dataset, seabo_data::DatasetLabels) {
    let rep = annotate_in_chunks(o, 1, &Progress::hidden()).unwrap();
    let written = load(root, &o.out_id);
    let mut whole = load(root, &o.dataset);
    let p = Progress::hidden();
    let prepared =
        PreparedLabelling::prepare(LabelSource::Loaded(&whole), &o.expert, &o.labeller, &o.key_leaves, &o.d4rl, &p)
            .unwrap();
    let labels = prepared.label_dataset(&mut whole, &p).unwrap();
    (rep, written, whole, labels)
}

#[test]
fn uds_adds_the_same_expert_episodes_in_memory_as_annotate_writes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let src = synthetic("tt/src-v0", &[20, 1, 7, 30, 3], 3, 2, 8);
    write(&src, root, "tt/src-v0", Format::Hdf5);
    let mut o = opts(root, "tt/src-v0", None, "tt/uds-v0");
    o.expert.select = seabo_data::ExpertSelect::Best(2);
    o.labeller = LabellerConfig::Uds(UdsConfig { unlabeled_reward: -1.0, expert_reward: 2.0 }).into();
    let (rep, written, whole, labels) = streamed_and_in_memory(&o, root);
    assert_eq!(labels.expert, rep.expert);
    assert_eq!(whole.episodes.len(), src.episodes.len() + 2);
    assert_eq!(written.episodes.len(), whole.episodes.len());
    let flat: Vec<f64> = written.episodes.iter().flat_map(|e| e.rewards.iter().copied()).collect();
    assert_eq!(labels.rewards, flat, "the data at -1, then the expert's two episodes at 2");
    for (k, &id) in rep.expert.episode_ids.iter().enumerate() {
        let (added, copy) = (&whole.episodes[src.episodes.len() + k], &written.episodes[src.episodes.len() + k]);
        assert_eq!(added.id, src.episodes.len() + k);
        assert_eq!((&added.observations, &added.actions), (&src.episodes[id].observations, &src.episodes[id].actions));
        assert_eq!((&added.observations, &added.rewards), (&copy.observations, &copy.rewards));
        assert!(added.rewards.iter().all(|&r| r == 2.0));
    }
    assert_eq!(rep.expert_steps_added, rep.expert.transitions);
    let (s, _, _) = &labels.expert_transitions;
    assert_eq!(s.len(), rep.expert.transitions * 3, "the expert's observations whole");
}

/// SQIL adds the expert's episodes until they are its share of the data's steps, the same
/// streamed (annotate, which reads the step count from metadata.json) as in memory.
#[test]
fn sqil_copies_the_expert_to_its_share_streamed_and_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let src = synthetic("tt/src-v0", &[20, 1, 7, 30, 3], 3, 2, 8);
    write(&src, root, "tt/src-v0", Format::Hdf5);
    let mut o = opts(root, "tt/src-v0", None, "tt/sqil-v0");
    o.expert.select = seabo_data::ExpertSelect::Best(1); // the 30-step episode
    o.labeller = LabellerConfig::Sqil(SqilConfig { expert_share: 0.6, ..Default::default() }).into();
    let (rep, written, whole, labels) = streamed_and_in_memory(&o, root);
    // 61 data steps at a 0.6 share: 0.6 / 0.4 * 61 / 30 = 3.05, so 3 copies (90 of 151 steps)
    assert_eq!(rep.expert_steps_added, 90);
    assert_eq!(whole.episodes.len(), src.episodes.len() + 3);
    let flat: Vec<f64> = written.episodes.iter().flat_map(|e| e.rewards.iter().copied()).collect();
    assert_eq!(labels.rewards, flat);
    assert_eq!(flat.iter().filter(|&&r| r == 1.0).count(), 90);
    assert_eq!(flat.iter().filter(|&&r| r == 0.0).count(), 61);
    let ids: Vec<usize> = written.episodes.iter().map(|e| e.id).collect();
    assert_eq!(ids, (0..8).collect::<Vec<_>>(), "the copies take the next ids");
}
