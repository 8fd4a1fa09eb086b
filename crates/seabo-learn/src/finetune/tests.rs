use std::sync::atomic::{AtomicU64, Ordering};

use super::*;
use crate::config::Algo;
use crate::eval::EnvStep;

/// A point on a line pushed by the action: reward `-|x - 1|`, terminal past `|x| > 2`, cut
/// after 15 steps; the reset position comes from the seed.
struct Line {
    x: f64,
    t: u32,
    obs_dim: usize,
}

impl Line {
    fn new() -> Self {
        Self { x: 0.0, t: 0, obs_dim: 2 }
    }
    fn obs(&self) -> Vec<f64> {
        let mut o = vec![self.x, self.t as f64 / 15.0];
        o.resize(self.obs_dim, 0.0);
        o
    }
}

impl OnlineEnv for Line {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (self.x, self.t) = (rng.random_range(-0.5..0.5), 0);
        Ok(self.obs())
    }
    fn step(&mut self, action: &[f64]) -> Result<EnvStep> {
        self.x += 0.3 * action[0];
        self.t += 1;
        Ok(EnvStep {
            observation: self.obs(),
            reward: -(self.x - 1.0).abs(),
            true_reward: Some(self.x),
            terminated: self.x.abs() > 2.0,
            truncated: self.t >= 15,
        })
    }
}

/// 8 episodes of the line env under random actions.
fn offline_data() -> OfflineDataset {
    let mut env = Line::new();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut d = OfflineDataset { env_id: "Line-v0".into(), obs_dim: 2, action_dim: 1, ..OfflineDataset::default() };
    for ep in 0..8 {
        let mut o = env.reset(100 + ep).unwrap();
        loop {
            let a = rng.random_range(-1.0..1.0);
            let st = env.step(&[a]).unwrap();
            d.observations.extend_from_slice(&o);
            d.actions.push(a);
            d.rewards.push(st.reward);
            d.next_observations.extend_from_slice(&st.observation);
            d.terminations.push(st.terminated);
            d.truncations.push(st.truncated);
            if st.terminated || st.truncated {
                break;
            }
            o = st.observation;
        }
    }
    d
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seabo-finetune-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A trained offline run of `algo` (40 steps) and its data.
fn offline_run(algo: Algo, name: &str) -> (OfflineDataset, Vec<f64>, Checkpoint) {
    let data = offline_data();
    let rewards = data.rewards.clone();
    let mut cfg = TrainConfig { algo, steps: 40, log_every: 10, checkpoint_every: 40, ..TrainConfig::default() };
    cfg.iql.batch_size = 16;
    cfg.iql.hidden_size = 16;
    cfg.td3bc.batch_size = 16;
    cfg.td3bc.hidden_size = 16;
    cfg.td3bc.normalize_states = false;
    cfg.bc.batch_size = 16;
    cfg.bc.hidden_size = 16;
    let dir = tempdir(&format!("offline-{name}"));
    let quiet = TrainOptions { progress: false, ..TrainOptions::default() };
    train::train(&data, &rewards, cfg, &dir, None, None, &quiet).unwrap();
    let c = checkpoint::load(&dir.join(checkpoint::CHECKPOINT_FILE)).unwrap();
    (data, rewards, c)
}

fn config() -> FinetuneConfig {
    FinetuneConfig {
        steps: 70,
        checkpoint_every: 10,
        log_every: 5,
        eval_every: 0,
        seed: 3,
        ..FinetuneConfig::default()
    }
}

fn quiet() -> TrainOptions {
    TrainOptions { progress: false, ..TrainOptions::default() }
}

fn read(dir: &Path) -> (Vec<NamedArray>, u64, String) {
    let c = checkpoint::load(&dir.join(checkpoint::CHECKPOINT_FILE)).unwrap();
    let metrics = std::fs::read_to_string(dir.join(train::METRICS_FILE)).unwrap();
    (c.arrays, c.header.online.unwrap().online_step, metrics)
}

#[test]
fn fine_tuning_resumes_bit_identically_after_a_kill_and_after_ctrl_c() {
    static POLLS: AtomicU64 = AtomicU64::new(0);
    for (algo, bc_decay) in [(Algo::Iql, false), (Algo::Td3bc, true)] {
        let name = format!("{algo:?}");
        let (data, rewards, c) = offline_run(algo, &name);
        let start = OfflineStart {
            data: &data,
            rewards: &rewards,
            reward_map: RewardMap::of(&rewards, &data, crate::config::RewardScaling::None).unwrap(),
            checkpoint: &c,
        };
        let cfg = FinetuneConfig { bc_decay, ..config() };

        let whole = tempdir(&format!("{name}-whole"));
        let s = finetune(&start, cfg.clone(), &whole, &mut Line::new(), None, &quiet()).unwrap();
        assert_eq!(s.online_steps, 70);
        assert!(s.episodes >= 4, "{} episodes", s.episodes);

        // killed after 37 steps (no checkpoint at the kill), then resumed
        let killed = tempdir(&format!("{name}-killed"));
        let kill = TrainOptions { stop_after: Some(37), ..quiet() };
        finetune(&start, cfg.clone(), &killed, &mut Line::new(), None, &kill).unwrap();
        let (_, at, _) = read(&killed);
        assert!(at > 0 && at < 37, "the last checkpoint is at an episode end before the kill: {at}");
        let resume = TrainOptions { resume: true, ..quiet() };
        finetune(&start, FinetuneConfig::default(), &killed, &mut Line::new(), None, &resume).unwrap();

        // Ctrl-C after 29 steps: the checkpoint of the last episode end, then resumed
        let stopped = tempdir(&format!("{name}-ctrl-c"));
        POLLS.store(0, Ordering::SeqCst);
        let ctrl_c = TrainOptions { should_stop: Some(|| POLLS.fetch_add(1, Ordering::SeqCst) + 1 >= 29), ..quiet() };
        let e = finetune(&start, cfg.clone(), &stopped, &mut Line::new(), None, &ctrl_c).unwrap_err();
        assert!(e.is_interrupted(), "{e}");
        let (_, at, _) = read(&stopped);
        assert!(at <= 29, "{at}");
        finetune(&start, cfg.clone(), &stopped, &mut Line::new(), None, &resume).unwrap();

        let want = read(&whole);
        for dir in [&killed, &stopped] {
            let got = read(dir);
            assert_eq!(got.1, 70);
            assert_eq!(got.0.len(), want.0.len());
            for (g, w) in got.0.iter().zip(&want.0) {
                assert_eq!(g.name, w.name);
                assert!(g.values.iter().zip(&w.values).all(|(a, b)| a.to_bits() == b.to_bits()), "{name} {}", g.name);
            }
            // TD3+BC's latest actor statistics are not part of its state (they return at its next
            // actor update), so train lines are compared without them
            let lines = |m: &str| -> Vec<serde_json::Value> {
                m.lines()
                    .map(|l| {
                        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                        for k in ["actor_loss", "bc_loss", "lambda"] {
                            v.as_object_mut().unwrap().remove(k);
                        }
                        v
                    })
                    .collect()
            };
            assert_eq!(
                lines(&got.2),
                lines(&want.2),
                "{name}: the metrics of a resumed fine-tuning are those of one never stopped"
            );
            assert!(got.2.lines().filter(|l| l.contains("\"episode\"")).count() >= 4);
        }
        // the learner moved online
        let before = c.arrays.iter().find(|a| a.name == "actor.0.weight").unwrap();
        let after = want.0.iter().find(|a| a.name == "actor.0.weight").unwrap();
        assert_ne!(before.values, after.values);
    }
}

#[test]
fn the_buffer_holds_the_offline_data_then_the_online_transitions_in_order() {
    let (data, rewards, c) = offline_run(Algo::Td3bc, "order");
    let map = RewardMap { scaling: crate::config::RewardScaling::Antmaze, spread: 1.0 };
    let start = OfflineStart { data: &data, rewards: &rewards, reward_map: map, checkpoint: &c };
    let dir = tempdir("order");
    finetune(&start, config(), &dir, &mut Line::new(), None, &quiet()).unwrap();
    let ck = checkpoint::load(&dir.join(checkpoint::CHECKPOINT_FILE)).unwrap();
    let get = |n: &str| ck.arrays.iter().find(|a| a.name == format!("replay.{n}")).unwrap().values.clone();
    let (obs, act, rew, next, nd) =
        (get("observations"), get("actions"), get("rewards"), get("next_observations"), get("not_done"));
    assert_eq!(rew.len(), 70, "one online transition per online step");

    // Replaying the env with the stored actions gives the stored transitions, in order.
    let mut env = Line::new();
    let mut episode = 0;
    let mut o = env.reset(episode_seed(3, 0)).unwrap();
    for i in 0..70 {
        assert_eq!(&obs[2 * i..2 * i + 2], &o.iter().map(|&x| x as f32).collect::<Vec<_>>()[..], "row {i}");
        let st = env.step(&[act[i] as f64]).unwrap();
        assert_eq!(rew[i], (st.reward - 1.0) as f32, "row {i}: the offline data's scaling (r - 1) applies");
        assert_eq!(&next[2 * i..2 * i + 2], &st.observation.iter().map(|&x| x as f32).collect::<Vec<_>>()[..]);
        assert_eq!(nd[i], if st.terminated { 0.0 } else { 1.0 });
        o = if st.terminated || st.truncated {
            episode += 1;
            env.reset(episode_seed(3, episode)).unwrap()
        } else {
            st.observation
        };
    }
    // In memory: the offline data first, then the online transitions.
    let mut buffer = TrainData::new(&data, &rewards, &c.header.obs_norm().unwrap(), &BatchNeeds::default());
    let offline_len = buffer.len();
    buffer.import_appended(&ck.arrays, REPLAY_PREFIX).unwrap();
    assert_eq!(buffer.len(), offline_len + 70);
    let tail = buffer.export_range(offline_len..offline_len + 70, REPLAY_PREFIX);
    assert_eq!(tail[0].values, obs);
    let head = buffer.export_range(0..offline_len, REPLAY_PREFIX);
    let want: Vec<f32> = data.observations.iter().map(|&x| x as f32).collect();
    assert_eq!(head[0].values, want);

    // A resume whose data now gives another reward scaling is refused, the checkpoint kept.
    let before = std::fs::read(dir.join(checkpoint::CHECKPOINT_FILE)).unwrap();
    let other = OfflineStart { reward_map: RewardMap { spread: 2.0, ..map }, ..start };
    let resume = TrainOptions { resume: true, ..quiet() };
    let e = finetune(&other, config(), &dir, &mut Line::new(), None, &resume).unwrap_err();
    assert!(e.to_string().contains("scaled its online rewards"), "{e}");
    assert_eq!(std::fs::read(dir.join(checkpoint::CHECKPOINT_FILE)).unwrap(), before);
}

#[test]
fn other_spaces_and_learners_without_an_online_form_are_refused_before_anything_is_written() {
    let (data, rewards, c) = offline_run(Algo::Td3bc, "spaces");
    let map = RewardMap::of(&rewards, &data, crate::config::RewardScaling::None).unwrap();
    let start = OfflineStart { data: &data, rewards: &rewards, reward_map: map, checkpoint: &c };
    let dir = tempdir("spaces");
    let mut wide = Line { obs_dim: 3, ..Line::new() };
    let e = finetune(&start, config(), &dir, &mut wide, None, &quiet()).unwrap_err();
    assert!(e.to_string().contains("3 observation"), "{e}");
    assert!(!dir.exists(), "nothing written");

    let (_, _, bc) = offline_run(Algo::Bc, "bc");
    let e = check_offline(&bc, &config()).unwrap_err();
    assert!(e.to_string().contains("BC has no online fine-tuning"), "{e}");
    let e = check_offline(&c, &FinetuneConfig { steps: 0, ..config() }).unwrap_err();
    assert!(e.to_string().contains("steps"), "{e}");
}

#[test]
fn the_bc_weight_is_kept_or_decays_linearly_over_the_online_steps() {
    let keep = OnlinePhase { start_step: 100, steps: 50, bc_decay: false };
    let decay = OnlinePhase { bc_decay: true, ..keep };
    assert_eq!(keep.bc_weight(125), 1.0);
    assert_eq!(decay.bc_weight(100), 1.0);
    assert_eq!(decay.bc_weight(125), 0.5);
    assert_eq!(decay.bc_weight(150), 0.0);
    assert_eq!(decay.bc_weight(400), 0.0);
}
