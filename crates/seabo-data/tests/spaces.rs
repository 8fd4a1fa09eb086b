//! Dict / Tuple observations in every storage format, the key's leaves, and Minari's rules
//! (ids, empty datasets, minari_version) on small synthetic datasets.

use std::path::{Path, PathBuf};

use seabo_core::{ExpertIndex, SeaboConfig, Transitions};
use seabo_data::model::transitions_of;
use seabo_data::{annotate, D4rlOptions, DataError, Dataset, Format, KeyLeaves, Progress, WriteOptions};

mod common;
use common::{annotate_options as opts, synthetic, synthetic_dict};

const FORMATS: [Format; 3] = [Format::Hdf5, Format::Arrow, Format::Parquet];

fn write(ds: &Dataset, root: &Path, id: &str, format: Format) -> PathBuf {
    seabo_data::write_dataset(ds, root, id, format, &WriteOptions::default(), &Progress::hidden()).unwrap()
}

fn load(root: &Path, id: &str) -> Dataset {
    seabo_data::load(root.join(id).to_str().unwrap(), &D4rlOptions::default(), &Progress::hidden()).unwrap()
}

#[test]
fn dict_observations_round_trip_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synthetic_dict("tt/d-v0", &[4, 7], 2, 11);
    let names: Vec<String> = ds.observation_space.leaves().iter().map(|l| l.name()).collect();
    assert_eq!(names, ["achieved_goal", "desired_goal", "extra/0", "extra/1/z", "observation"]);
    for fmt in FORMATS {
        let id = format!("tt/d-{}-v0", fmt.name());
        write(&ds, dir.path(), &id, fmt);
        let back = load(dir.path(), &id);
        assert_eq!(back.observation_space.node, ds.observation_space.node, "{fmt}");
        assert_eq!(back.obs_dim(), 13);
        for (x, y) in ds.episodes.iter().zip(&back.episodes) {
            assert_eq!(x.observations, y.observations, "{fmt} episode {}", x.id);
            assert_eq!(x.actions, y.actions);
            assert_eq!(x.rewards, y.rewards);
        }
        // and through another format again
        let id2 = format!("tt/d-{}-again-v0", fmt.name());
        let next = FORMATS[(FORMATS.iter().position(|f| *f == fmt).unwrap() + 1) % 3];
        let opts = seabo_data::ConvertOptions {
            dataset: dir.path().join(&id).to_string_lossy().into(),
            out_id: id2.clone(),
            format: next,
            force: false,
            root: Some(dir.path().to_path_buf()),
            d4rl: D4rlOptions::default(),
        };
        seabo_data::convert(&opts, &Progress::hidden()).unwrap();
        let again = load(dir.path(), &id2);
        assert_eq!(again.metadata["data_format"], next.name());
        assert_eq!(again.episodes[1].observations, ds.episodes[1].observations);
    }
    // the HDF5 layout is Minari's: a group per Dict/Tuple, Tuple entries named _index_i
    let f = hdf5::File::open(dir.path().join("tt/d-hdf5-v0/data/main_data.hdf5")).unwrap();
    let z = f.dataset("episode_0/observations/extra/_index_1/z").unwrap();
    assert_eq!(z.shape(), vec![5, 1]);
    let m = f.dataset("episode_0/observations/extra/_index_0").unwrap();
    assert_eq!(m.shape(), vec![5, 2, 2]);
    // a Parquet file per episode, as Minari's ParquetStorage writes
    assert!(dir.path().join("tt/d-parquet-v0/data/1/part-0.parquet").is_file());
}

#[test]
fn the_key_leaves_out_the_desired_goal_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let src = synthetic_dict("tt/src-v0", &[20, 30], 2, 3);
    let expert = synthetic_dict("tt/exp-v0", &[10, 12], 2, 99);
    write(&src, dir.path(), "tt/src-v0", Format::Parquet);
    write(&expert, dir.path(), "tt/exp-v0", Format::Hdf5);
    let keep: Vec<usize> = (0..2).chain(4..13).collect();
    for (choice, cols) in [
        (KeyLeaves::Auto, keep),
        (KeyLeaves::All, (0..13).collect()),
        ("observation,extra/1".parse().unwrap(), vec![8, 9, 10, 11, 12]),
    ] {
        let mut o = opts(dir.path(), "tt/src-v0", Some("tt/exp-v0"), "tt/out-v0");
        o.key_leaves = choice.clone();
        o.force = true;
        let report = annotate(&o, &Progress::hidden()).unwrap();
        let pick = |v: &[f64]| -> Vec<f64> {
            v.chunks_exact(13).flat_map(|r| cols.iter().map(|&c| r[c]).collect::<Vec<_>>()).collect()
        };
        let (s, a, s2) = transitions_of(std::iter::once(&expert.episodes[1]), 13);
        let (s, s2) = (pick(&s), pick(&s2));
        let t =
            Transitions { observations: &s, actions: &a, next_observations: &s2, obs_dim: cols.len(), action_dim: 2 };
        let index = ExpertIndex::from_transitions(&t, SeaboConfig::default()).unwrap();
        let (qs, qa, qs2) = src.all_transitions();
        let (qs, qs2) = (pick(&qs), pick(&qs2));
        let q = Transitions {
            observations: &qs,
            actions: &qa,
            next_observations: &qs2,
            obs_dim: cols.len(),
            action_dim: 2,
        };
        let want = index.rewards_for_transitions(&q).unwrap();
        let got = load(dir.path(), "tt/out-v0");
        let flat: Vec<f64> = got.episodes.iter().flat_map(|e| e.rewards.clone()).collect();
        assert_eq!(flat, want, "{choice}");
        assert_eq!(got.metadata["seabo"]["key_observation_leaves"], serde_json::json!(report.key_leaves));
        assert_eq!(got.metadata["data_format"], "parquet");
        assert_eq!(got.episodes[0].observations, src.episodes[0].observations);
    }
    let mut o = opts(dir.path(), "tt/src-v0", Some("tt/exp-v0"), "tt/bad-v0");
    o.key_leaves = "goal".parse().unwrap();
    let e = annotate(&o, &Progress::hidden()).unwrap_err().to_string();
    assert!(e.contains("\"goal\"") && e.contains("\"desired_goal\""), "{e}");
    assert!(!dir.path().join("tt/bad-v0").exists());
}

#[test]
fn non_box_leaves_and_mismatched_experts_are_named() {
    let bad = r#"{"type": "Dict", "subspaces": {"pos": {"type": "Box", "dtype": "float64", "shape": [2]}, "mode": {"type": "Discrete", "dtype": "int64", "start": 0, "n": 3}}}"#;
    let e = seabo_data::Space::parse(bad, "observation space").unwrap_err();
    assert!(matches!(e, DataError::Unsupported { .. }));
    assert!(e.to_string().contains("\"mode\"") && e.to_string().contains("Discrete"), "{e}");
    // an expert with Box observations of the same width is another environment
    let dir = tempfile::tempdir().unwrap();
    write(&synthetic_dict("tt/src-v0", &[5], 2, 1), dir.path(), "tt/src-v0", Format::Hdf5);
    write(&synthetic("tt/flat-v0", &[5], 13, 2, 1), dir.path(), "tt/flat-v0", Format::Hdf5);
    let mut o = opts(dir.path(), "tt/src-v0", Some("tt/flat-v0"), "tt/o-v0");
    o.key_leaves = KeyLeaves::All;
    let e = annotate(&o, &Progress::hidden()).unwrap_err().to_string();
    assert!(e.contains("Dict(") && e.contains("Box[13]"), "{e}");
}

#[test]
fn minari_rules_ids_empty_datasets_and_versions() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let ds = synthetic("tt/src-v0", &[5, 5], 3, 2, 1);
    for bad in ["tt/x.y-v0", "a/x-v0", "tt/x-v0.1"] {
        let e = seabo_data::write_dataset(&ds, root, bad, Format::Hdf5, &WriteOptions::default(), &Progress::hidden())
            .unwrap_err();
        assert!(matches!(e, DataError::BadId(_)), "{bad}: {e}");
    }
    // no episodes: an error, and nothing written
    let mut empty = ds.clone();
    empty.episodes.clear();
    empty.metadata.insert("total_episodes".into(), 0.into());
    for fmt in FORMATS {
        let id = format!("tt/empty-{}-v0", fmt.name());
        write(&empty, root, &id, fmt);
        let e = annotate(&opts(root, &id, None, "tt/o-v0"), &Progress::hidden()).unwrap_err().to_string();
        assert!(e.contains("no episodes") && e.contains("nothing to annotate"), "{e}");
        assert!(!root.join("tt/o-v0").exists());
    }
    // the version written is one Minari accepts, whatever the source said
    let mut old = ds.clone();
    old.metadata.insert("minari_version".into(), "0.3.1".into());
    write(&old, root, "tt/old-v0", Format::Arrow);
    let back = load(root, "tt/old-v0");
    let v = back.metadata["minari_version"].as_str().unwrap().to_string();
    assert!(seabo_data::store::MINARI_ACCEPTED.contains(&v.as_str()), "{v}");
    seabo_data::store::set_installed_minari_version(Some("0.5.3".into()));
    write(&old, root, "tt/old2-v0", Format::Arrow);
    seabo_data::store::set_installed_minari_version(None);
    assert_eq!(load(root, "tt/old2-v0").metadata["minari_version"], "0.5.3");
}
