//! The run pipeline on the shared Hopper data (skipped when ../shared/minari is absent): a
//! run spec resolves once into a request, SEABO rewards come from one index, `run.json`
//! records the run and resume reads it back.

use std::path::{Path, PathBuf};

use seabo_core::LabellerConfig;
use seabo_learn::labellers::RunLabeller;
use seabo_learn::overlay::{parse_value, Setting};
use seabo_learn::run::{self, DatasetRef, RunHooks, RunRecord, RunSpec, RunStatus};
use seabo_learn::{LearnerData, RewardScaling, Rewards};

fn shared(id: &str) -> Option<String> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/minari").join(id);
    p.exists().then(|| p.to_string_lossy().into_owned())
}

fn tempdir(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("seabo-learn-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn settings(pairs: &[(&str, &str)]) -> Vec<Setting> {
    pairs.iter().map(|(k, v)| Setting { key: k.to_string(), value: parse_value(v) }).collect()
}

fn quiet() -> RunHooks {
    RunHooks { progress: false, ..RunHooks::default() }
}

#[test]
fn seabo_run_records_itself_and_resumes_to_the_same_end() {
    let (Some(medium), Some(expert)) = (shared("seabo-bench/hopper/medium-v0"), shared("seabo-bench/hopper/expert-v0"))
    else {
        eprintln!("skipped: no ../shared/minari");
        return;
    };
    let tmp = tempdir("seabo");
    let spec = |dir: &str| RunSpec {
        dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
        run_dir: tmp.join(dir),
        expert: Some(expert.clone()),
        settings: settings(&[
            ("steps", "30"),
            ("hidden_size", "16"),
            ("batch_size", "32"),
            ("log_every", "10"),
            ("checkpoint_every", "10"),
            ("beta", "1.5"),
        ]),
        no_eval: true,
        ..RunSpec::default()
    };
    let req = spec("a").resolve().unwrap();
    let Rewards::Expert { labeller: RunLabeller::Kernel(LabellerConfig::Seabo(config)), .. } = &req.rewards else {
        panic!("an expert gives SEABO rewards: {:?}", req.rewards)
    };
    assert_eq!(config.beta, 1.5);
    assert_eq!(req.config.reward_scaling(Some("seabo")), RewardScaling::None);
    let a = run::run(&req, false, &quiet()).unwrap();
    assert_eq!(a.steps, 30);
    assert!(a.summary.label.starts_with("IQL + SEABO (best episode of"), "{}", a.summary.label);
    let rec = RunRecord::load(&tmp.join("a")).unwrap();
    assert_eq!((rec.status, rec.step), (RunStatus::Finished, 30));
    assert_eq!(rec.request, req);
    let info = rec.expert.unwrap();
    assert_eq!((info.episode_ids.len(), info.transitions), (1, 1000), "the expert's best episode");

    // Killed after 17 steps (last checkpoint at 10), then resumed from run.json alone.
    let req_b = spec("b").resolve().unwrap();
    run::run(&req_b, false, &RunHooks { stop_after: Some(17), ..quiet() }).unwrap();
    assert_eq!(RunRecord::load(&tmp.join("b")).unwrap().status, RunStatus::Running);
    let b = run::resume(&tmp.join("b"), &quiet()).unwrap();
    assert_eq!(b.steps, 30);
    let read = |d: &str| std::fs::read_to_string(tmp.join(d).join("metrics.jsonl")).unwrap();
    assert_eq!(read("a"), read("b"), "a resumed run logs what an uninterrupted one does");
    let ckpt = |d: &str| seabo_learn::checkpoint::load(&tmp.join(d).join("checkpoint.safetensors")).unwrap().arrays;
    assert!(ckpt("a") == ckpt("b"), "and ends with the same parameters");
    let e = run::run(&req, false, &quiet()).unwrap_err().to_string();
    assert!(e.contains("already holds a run"), "{e}");
}

#[test]
fn specs_are_checked_before_anything_is_written() {
    let Some(medium) = shared("seabo-bench/hopper/medium-v0") else { return };
    let tmp = tempdir("bad");
    let base = RunSpec {
        dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
        run_dir: tmp.join("x"),
        no_eval: true,
        ..RunSpec::default()
    };
    let err = |s: RunSpec| s.resolve().unwrap_err().to_string();
    let e = err(RunSpec { settings: settings(&[("algo", "bc")]), expert: Some("self".into()), ..base.clone() });
    assert!(e.contains("algo bc trains on no rewards"), "{e}");
    let e = err(RunSpec { expert_episodes: Some(3), ..base.clone() });
    assert!(e.contains("need an expert"), "{e}");
    let e = err(RunSpec { settings: settings(&[("temperatur", "1")]), ..base.clone() });
    assert!(e.contains("`temperatur`"), "{e}");
    let e = err(RunSpec { preset: Some("franka".into()), ..base.clone() });
    assert!(e.contains("unknown preset `franka`"), "{e}");
    assert!(!tmp.join("x").exists());
    // BC resolves to no rewards; the dataset's rewards get IQL's locomotion scaling by default.
    let bc = RunSpec { settings: settings(&[("algo", "bc")]), ..base.clone() }.resolve().unwrap();
    assert_eq!(bc.rewards, Rewards::None);
    assert_eq!(bc.label(), "BC");
    let iql = base.resolve().unwrap();
    assert_eq!(iql.config.reward_scaling(None), RewardScaling::Locomotion);
    let anymaze = RunSpec { preset: Some("antmaze".into()), settings: settings(&[("expectile", "0.8")]), ..base }
        .resolve()
        .unwrap();
    assert_eq!(
        (anymaze.config.iql.expectile, anymaze.config.iql.temperature),
        (0.8, 10.0),
        "flags win over the preset"
    );
}

#[test]
fn td3bc_and_bc_run_through_the_same_pipeline() {
    let (Some(medium), Some(expert)) = (shared("seabo-bench/hopper/medium-v0"), shared("seabo-bench/hopper/expert-v0"))
    else {
        return;
    };
    let tmp = tempdir("td3bc");
    let spec = |dir: &str, algo: &str, expert: Option<String>| RunSpec {
        dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
        run_dir: tmp.join(dir),
        expert,
        settings: settings(&[
            ("algo", algo),
            ("steps", "20"),
            ("hidden_size", "16"),
            ("batch_size", "32"),
            ("log_every", "10"),
        ]),
        no_eval: true,
        ..RunSpec::default()
    };
    let t = run::run(&spec("t", "td3bc", Some(expert)).resolve().unwrap(), false, &quiet()).unwrap();
    assert!(t.summary.label.starts_with("TD3+BC + SEABO"), "{}", t.summary.label);
    let c = seabo_learn::checkpoint::load(&tmp.join("t/checkpoint.safetensors")).unwrap();
    assert!(c.header.obs_mean.is_some(), "TD3+BC normalises states by default");
    assert!(c.arrays.iter().any(|a| a.name == "critic1.0.weight" || a.name == "q1.0.weight"));
    let metrics = std::fs::read_to_string(tmp.join("t/metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 2);
    let b = run::run(&spec("b", "bc", None).resolve().unwrap(), false, &quiet()).unwrap();
    assert_eq!((b.summary.label.as_str(), b.steps), ("BC", 20));
    // An option of another learner is refused rather than ignored.
    let mut s = spec("x", "bc", None);
    s.settings.extend(settings(&[("expectile", "0.8")]));
    let e = s.resolve().unwrap_err().to_string();
    assert!(e.contains("expectile") && e.contains("bc"), "{e}");
}

/// `--algo bc --top-fraction 0.1` (the paper's 10%-BC) trains on exactly the 10% of episodes
/// of highest return, picked here from the dataset's own returns.
#[test]
fn top_fraction_bc_sees_exactly_the_best_episodes() {
    let Some(medium) = shared("seabo-bench/hopper/medium-v0") else { return };
    let spec = |fraction: &str| RunSpec {
        dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
        run_dir: tempdir("top"),
        settings: settings(&[("algo", "bc"), ("top_fraction", fraction)]),
        no_eval: true,
        ..RunSpec::default()
    };
    let req = spec("0.1").resolve().unwrap();
    assert_eq!(req.config.bc.top_fraction, 0.1);
    let loaded = run::load_data(&req, &seabo_data::Progress::hidden()).unwrap();

    let ds = seabo_data::load(&medium, &seabo_data::D4rlOptions::default(), &seabo_data::Progress::hidden()).unwrap();
    let mut order: Vec<(f64, usize)> = ds.episodes.iter().map(|e| (e.rewards.iter().sum(), e.id)).collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let n = (ds.episodes.len() as f64 * 0.1).ceil() as usize;
    let mut chosen: Vec<usize> = order[..n].iter().map(|&(_, id)| id).collect();
    chosen.sort_unstable();
    let want_rewards: Vec<f64> = chosen.iter().flat_map(|&i| ds.episodes[i].rewards.clone()).collect();
    assert_eq!(loaded.data.rewards, want_rewards, "the transitions of the chosen episodes, in dataset order");
    let all = run::load_data(&spec("1").resolve().unwrap(), &seabo_data::Progress::hidden()).unwrap();
    assert_eq!(all.data.len(), ds.episodes.iter().map(|e| e.rewards.len()).sum::<usize>());
    for bad in ["0", "1.5", "-0.1"] {
        let e = spec(bad).resolve().unwrap_err().to_string();
        assert!(e.contains("top_fraction must be in (0, 1]"), "{e}");
    }
}

/// Every registered learner (`Algo::NAMES`) round-trips its checkpoint: a run killed after 17
/// steps (last checkpoint at 10) and resumed logs and ends exactly as an uninterrupted one.
#[test]
fn every_learner_resumes_bit_identically_from_its_checkpoint() {
    let Some(medium) = shared("seabo-bench/hopper/medium-v0") else { return };
    let tmp = tempdir("every");
    for algo in seabo_learn::Algo::NAMES {
        // a learner of demonstrations imitates the dataset's own best episode
        let demonstrations = seabo_learn::Algo::named(algo).unwrap().entry().data == LearnerData::Demonstrations;
        let mut flags =
            vec![("algo", algo), ("steps", "30"), ("hidden_size", "16"), ("batch_size", "32"), ("log_every", "1")];
        flags.push(("checkpoint_every", "10"));
        if algo == "smodice" {
            // a short pretraining: its result is in the checkpoint all the same
            flags.extend([("smodice.disc_steps", "40"), ("smodice.disc_hidden_size", "16")]);
        }
        if algo == "dt" {
            // windows of 4 steps through one block: the dropout masks of every step are keyed by it
            flags.extend([("dt.context_len", "4"), ("dt.n_layer", "1")]);
        }
        let spec = |dir: &str| RunSpec {
            dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
            run_dir: tmp.join(algo).join(dir),
            expert: demonstrations.then(|| "self".to_string()),
            settings: settings(&flags),
            no_eval: true,
            ..RunSpec::default()
        };
        run::run(&spec("straight").resolve().unwrap(), false, &quiet()).unwrap();
        run::run(&spec("killed").resolve().unwrap(), false, &RunHooks { stop_after: Some(17), ..quiet() }).unwrap();
        assert_eq!(run::resume(&tmp.join(algo).join("killed"), &quiet()).unwrap().steps, 30, "{algo}");
        // TD3+BC and TD7 log their latest actor statistics (they change every policy_delay
        // steps); they are not part of the state, so the first step after a resume (11) logs
        // zeros instead
        let read = |d: &str| -> Vec<serde_json::Value> {
            let text = std::fs::read_to_string(tmp.join(algo).join(d).join("metrics.jsonl")).unwrap();
            let mut rows: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
            if algo == "td3bc" || algo == "td7" {
                for key in ["actor_loss", "bc_loss", "lambda"] {
                    rows[10].as_object_mut().unwrap().remove(key);
                }
            }
            rows
        };
        assert_eq!(read("straight"), read("killed"), "{algo}: a resumed run logs every loss as an uninterrupted one");
        let ckpt = |d: &str| {
            seabo_learn::checkpoint::load(&tmp.join(algo).join(d).join("checkpoint.safetensors")).unwrap().arrays
        };
        assert!(ckpt("straight") == ckpt("killed"), "{algo}: and ends with the same parameters");
    }
}

/// DemoDICE's run: it needs an expert and no labeller, adds the expert's episode to the data
/// (or finds it there with `self`), marks its rows, trains on them and resumes to the same end.
#[test]
fn demonstrations_are_marked_in_the_data_and_train_demodice() {
    let (Some(medium), Some(expert)) = (shared("seabo-bench/hopper/medium-v0"), shared("seabo-bench/hopper/expert-v0"))
    else {
        return;
    };
    let tmp = tempdir("demodice");
    let spec = |dir: &str, expert: Option<&str>| RunSpec {
        dataset: DatasetRef { source: medium.clone(), ..DatasetRef::default() },
        run_dir: tmp.join(dir),
        expert: expert.map(str::to_string),
        settings: settings(&[
            ("algo", "demodice"),
            ("steps", "20"),
            ("hidden_size", "16"),
            ("batch_size", "32"),
            ("log_every", "10"),
            ("checkpoint_every", "10"),
        ]),
        no_eval: true,
        ..RunSpec::default()
    };
    let e = spec("x", None).resolve().unwrap_err().to_string();
    assert!(e.contains("algo demodice imitates an expert's demonstrations: give an expert"), "{e}");
    let mut with_labeller = spec("x", Some(&expert));
    with_labeller.settings.extend(settings(&[("labeller", "otr")]));
    let e = with_labeller.resolve().unwrap_err().to_string();
    assert!(e.contains("leave out the labeller otr"), "{e}");

    let req = spec("a", Some(&expert)).resolve().unwrap();
    assert!(matches!(req.rewards, Rewards::Demonstrations { .. }), "{:?}", req.rewards);
    assert!(req.label().starts_with("DemoDICE (best episode of"), "{}", req.label());
    let progress = seabo_data::Progress::hidden();
    let loaded = run::load_data(&req, &progress).unwrap();
    let n = loaded.data.len();
    assert_eq!(loaded.data.demonstrations, vec![n - 1000..n], "the expert's episode, added last");
    assert!(loaded.rewards.iter().all(|&r| r == 0.0), "no rewards");
    let (s, _, _) = loaded.expert_transitions.as_ref().unwrap();
    assert_eq!(&loaded.data.observations[(n - 1000) * 11..], &s[..], "its transitions");
    let from_self = run::load_data(&spec("s", Some("self")).resolve().unwrap(), &progress).unwrap();
    let info = from_self.expert.as_ref().unwrap();
    assert_eq!(from_self.data.len(), n - 1000, "nothing added");
    let [rows] = &from_self.data.demonstrations[..] else { panic!("{:?}", from_self.data.demonstrations) };
    assert_eq!(rows.len(), info.transitions);

    let a = run::run(&req, false, &quiet()).unwrap();
    assert_eq!(a.steps, 20);
    let req_b = spec("b", Some(&expert)).resolve().unwrap();
    run::run(&req_b, false, &RunHooks { stop_after: Some(13), ..quiet() }).unwrap();
    run::resume(&tmp.join("b"), &quiet()).unwrap();
    let read = |d: &str| std::fs::read_to_string(tmp.join(d).join("metrics.jsonl")).unwrap();
    assert_eq!(read("a"), read("b"), "a resumed run logs what an uninterrupted one does");
    assert!(read("a").contains("\"nu_grad_penalty\""), "{}", read("a"));
}
