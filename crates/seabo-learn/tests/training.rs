//! End-to-end behaviour of the trainer on tiny data: a known best action is learned, a
//! killed and resumed run ends where an uninterrupted one does, bad inputs are refused.

use rand::{Rng, SeedableRng};
use seabo_learn::{
    checkpoint, train, EvalConfig, Evaluator, IqlAgent, IqlConfig, Learner, OfflineDataset, Policy, PolicyInput,
    TrainConfig, TrainOptions,
};

/// One-step episodes: in every state, action +0.8 earns 1 and action -0.8 earns 0.
fn bandit(n: usize, seed: u64) -> OfflineDataset {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut d = OfflineDataset {
        env_id: "Bandit-v0".into(),
        obs_dim: 2,
        action_dim: 1,
        ref_min_score: Some(0.0),
        ref_max_score: Some(1.0),
        ..Default::default()
    };
    for i in 0..n {
        let s = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let good = i % 2 == 0;
        d.observations.extend_from_slice(&s);
        d.next_observations.extend_from_slice(&s);
        d.actions.push(if good { 0.8 } else { -0.8 });
        d.rewards.push(if good { 1.0 } else { 0.0 });
        d.terminations.push(true);
        d.truncations.push(false);
    }
    d
}

fn small(steps: u64, temperature: f64) -> TrainConfig {
    let mut cfg = TrainConfig {
        steps,
        seed: 3,
        eval: EvalConfig { every: 0, episodes: 1, ..EvalConfig::default() },
        checkpoint_every: 0,
        log_every: 50,
        ..TrainConfig::default()
    };
    cfg.iql = IqlConfig {
        hidden_size: 32,
        batch_size: 64,
        actor_lr: 3e-3,
        critic_lr: 3e-3,
        value_lr: 3e-3,
        temperature,
        ..IqlConfig::default()
    };
    cfg
}

fn quiet() -> TrainOptions {
    TrainOptions { progress: false, ..Default::default() }
}

fn ckpt(run: &std::path::Path) -> checkpoint::Checkpoint {
    checkpoint::load(&run.join(checkpoint::CHECKPOINT_FILE)).unwrap()
}

/// The IQL agent of a run's checkpoint.
fn iql_agent(run: &std::path::Path) -> IqlAgent {
    let c = ckpt(run);
    let mut agent =
        IqlAgent::new(c.header.config.iql.clone(), c.header.obs_dim, c.header.action_dim, c.header.config.steps, 0)
            .unwrap();
    agent.import(&c.arrays, c.header.step).unwrap();
    agent
}

fn mean_action(run: &std::path::Path, d: &OfflineDataset) -> f64 {
    let agent = ckpt(run).learner().unwrap();
    let a = agent.act(&d.observations[..200]).unwrap();
    a.iter().sum::<f64>() / a.len() as f64
}

#[test]
fn learns_the_rewarded_action_where_bc_averages() {
    let d = bandit(512, 1);
    let tmp = tempdir("learn");
    let iql = tmp.join("iql");
    train(&d, &d.rewards, small(600, 3.0), &iql, None, None, &quiet()).unwrap();
    let agent = iql_agent(&iql);
    let (v, q_good) = agent.values(&d.observations[..2], &[0.8]).unwrap();
    let (_, q_bad) = agent.values(&d.observations[..2], &[-0.8]).unwrap();
    assert!((q_good[0] - 1.0).abs() < 0.15, "Q(s, good) = {}", q_good[0]);
    assert!(q_bad[0].abs() < 0.15, "Q(s, bad) = {}", q_bad[0]);
    // The 0.7-expectile of {0, 1} in equal parts is 0.7.
    assert!((v[0] - 0.7).abs() < 0.15, "V(s) = {}", v[0]);
    let a_iql = mean_action(&iql, &d);
    assert!(a_iql > 0.5, "IQL actor should prefer +0.8, mean action {a_iql}");

    let bc = tmp.join("bc");
    train(&d, &d.rewards, small(600, 0.0), &bc, None, None, &quiet()).unwrap();
    let a_bc = mean_action(&bc, &d);
    assert!(a_bc.abs() < 0.3, "temperature 0 is behaviour cloning, mean action {a_bc}");
}

/// Also with the actor's dropout on: its masks come from the seed and the step, so the
/// resumed run draws the uninterrupted one's.
#[test]
fn killed_and_resumed_run_matches_an_uninterrupted_one() {
    let d = bandit(256, 2);
    let tmp = tempdir("resume");
    let mut finals = Vec::new();
    for dropout in [0.0, 0.2] {
        let mut cfg = small(40, 3.0);
        cfg.checkpoint_every = 10;
        cfg.log_every = 5;
        cfg.iql.hidden_size = 16;
        cfg.iql.batch_size = 16;
        cfg.iql.actor_dropout = dropout;
        let a = tmp.join(format!("a{dropout}"));
        train(&d, &d.rewards, cfg.clone(), &a, None, None, &quiet()).unwrap();

        let b = tmp.join(format!("b{dropout}"));
        let killed = TrainOptions { stop_after: Some(17), ..quiet() };
        train(&d, &d.rewards, cfg.clone(), &b, None, None, &killed).unwrap();
        assert_eq!(ckpt(&b).header.step, 10);
        // A fresh train into a used directory is refused.
        let e = train(&d, &d.rewards, cfg.clone(), &b, None, None, &quiet()).unwrap_err();
        assert!(e.to_string().contains("already holds a run"), "{e}");
        // Resuming with other data is refused.
        let other = bandit(256, 9);
        let resume = TrainOptions { resume: true, ..quiet() };
        let e = train(&other, &other.rewards, cfg.clone(), &b, None, None, &resume).unwrap_err();
        assert!(e.to_string().contains("other data"), "{e}");
        train(&d, &d.rewards, TrainConfig::default(), &b, None, None, &resume).unwrap();

        let ca = ckpt(&a);
        let cb = ckpt(&b);
        assert_eq!(ca.header.step, 40);
        assert_eq!(cb.header.config.iql.actor_dropout, dropout);
        assert_eq!(cb.header, ca.header);
        assert!(ca.arrays == cb.arrays, "dropout {dropout}: parameters differ after resume");
        let ma = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
        let mb = std::fs::read_to_string(b.join("metrics.jsonl")).unwrap();
        assert_eq!(ma, mb);
        assert_eq!(ma.lines().count(), 8);
        finals.push(ca.arrays);
    }
    assert!(finals[0] != finals[1], "dropout 0.2 trained the same parameters as no dropout");
}

#[test]
fn same_seed_same_parameters_other_seed_others() {
    let d = bandit(128, 4);
    let tmp = tempdir("seed");
    let mut cfg = small(5, 3.0);
    cfg.iql.hidden_size = 8;
    train(&d, &d.rewards, cfg.clone(), &tmp.join("x"), None, None, &quiet()).unwrap();
    train(&d, &d.rewards, cfg.clone(), &tmp.join("y"), None, None, &quiet()).unwrap();
    cfg.seed += 1;
    train(&d, &d.rewards, cfg, &tmp.join("z"), None, None, &quiet()).unwrap();
    let load = |n: &str| ckpt(&tmp.join(n)).arrays;
    assert!(load("x") == load("y"));
    assert!(load("x") != load("z"));
}

/// A fake environment: one step per episode, return = the action's first component.
struct OneStep;
impl Evaluator for OneStep {
    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, _seed: u64) -> seabo_learn::Result<Vec<f64>> {
        let obs = vec![0.1; 2 * episodes];
        let (ids, rewards): (Vec<usize>, Vec<f64>) = ((0..episodes).collect(), vec![0.0; episodes]);
        let input = PolicyInput { observations: &obs, episodes: &ids, rewards: &rewards };
        Ok(policy(&input)?.chunks(1).map(|a| a[0]).collect())
    }
}

#[test]
fn evaluations_are_logged_with_normalized_scores() {
    let d = bandit(128, 5);
    let tmp = tempdir("eval");
    let mut cfg = small(20, 3.0);
    cfg.eval.every = 10;
    cfg.eval.episodes = 3;
    let mut ev = OneStep;
    let s = train(&d, &d.rewards, cfg, &tmp.join("r"), Some(&mut ev), None, &quiet()).unwrap();
    let e = s.last_eval.unwrap();
    assert_eq!((e.step, e.episodes), (20, 3));
    assert!((e.normalized_mean.unwrap() - 100.0 * e.return_mean).abs() < 1e-9);
    assert_eq!(e.returns.len(), 3, "per-episode returns are recorded");
    assert!(e.normalized.iter().zip(&e.returns).all(|(n, r)| (n - 100.0 * r).abs() < 1e-9));
    let m = std::fs::read_to_string(tmp.join("r/metrics.jsonl")).unwrap();
    assert_eq!(m.lines().filter(|l| l.contains("\"kind\":\"eval\"")).count(), 2);
}

#[test]
fn bad_inputs_give_clear_errors() {
    let tmp = tempdir("bad");
    let d = bandit(64, 6);
    let mut broken = d.clone();
    broken.rewards.pop();
    let e =
        train(&broken, &broken.rewards, small(5, 3.0), &tmp.join("v"), None, None, &quiet()).unwrap_err().to_string();
    assert!(e.contains("invalid dataset"), "{e}");
    let e = train(&d, &d.rewards[1..], small(5, 3.0), &tmp.join("w"), None, None, &quiet()).unwrap_err().to_string();
    assert!(e.contains("63 rewards for 64 transitions"), "{e}");

    let e = checkpoint::load(&tmp.join("missing.safetensors")).err().unwrap().to_string();
    assert!(e.contains("missing.safetensors"), "{e}");
    std::fs::write(tmp.join("junk.safetensors"), b"hello").unwrap();
    let e = checkpoint::load(&tmp.join("junk.safetensors")).err().unwrap().to_string();
    assert!(e.contains("not a safetensors file"), "{e}");
    std::fs::write(tmp.join("old.iql"), b"SEABO-IQL/1\n....").unwrap();
    let e = checkpoint::load(&tmp.join("old.iql")).err().unwrap().to_string();
    assert!(e.contains("old checkpoint.iql format") && e.contains("train the run again"), "{e}");
    assert!(IqlAgent::new(IqlConfig::default(), 0, 3, 10, 0).is_err());
}

/// Checkpoint tensors are named by network and layer in PyTorch's layout, and export/import
/// round-trips the learner state exactly.
#[test]
fn checkpoint_tensors_are_named_by_network_and_layer() {
    let d = bandit(64, 8);
    let tmp = tempdir("names");
    let mut cfg = small(3, 3.0);
    cfg.iql.hidden_size = 8;
    train(&d, &d.rewards, cfg, &tmp.join("r"), None, None, &quiet()).unwrap();
    let c = ckpt(&tmp.join("r"));
    let shape = |n: &str| c.arrays.iter().find(|a| a.name == n).map(|a| a.shape.clone());
    assert_eq!(shape("actor.0.weight"), Some(vec![8, 2]), "actor sees s (width 2)");
    assert_eq!(shape("q1.0.weight"), Some(vec![8, 3]), "critics see (s, a)");
    assert_eq!(shape("actor.2.weight"), Some(vec![1, 8]));
    assert_eq!(shape("value.2.bias"), Some(vec![1]));
    assert_eq!(shape("target_q2.1.weight"), Some(vec![8, 8]));
    assert_eq!(shape("adam_v.value.0.weight"), Some(vec![8, 2]));
    assert!(shape("target_value.0.weight").is_none());
    let agent = iql_agent(&tmp.join("r"));
    let mut again = Learner::export(&agent);
    again.sort_by(|a, b| a.name.cmp(&b.name));
    assert!(again == c.arrays, "export after import gives the same tensors");
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("seabo-learn-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// A goal-reaching fake: episode i succeeds when i is even.
struct Goals(Option<Vec<bool>>);
impl Evaluator for Goals {
    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, _seed: u64) -> seabo_learn::Result<Vec<f64>> {
        let r = OneStep.evaluate(policy, episodes, 0)?;
        self.0 = Some((0..episodes).map(|i| i % 2 == 0).collect());
        Ok(r)
    }
    fn successes(&self) -> Option<Vec<bool>> {
        self.0.clone()
    }
}

#[test]
fn goal_reaching_evaluations_report_a_success_rate() {
    let d = bandit(64, 5);
    let tmp = tempdir("goals");
    let mut cfg = small(4, 3.0);
    cfg.eval.episodes = 4;
    let s = train(&d, &d.rewards, cfg.clone(), &tmp.join("g"), Some(&mut Goals(None)), None, &quiet()).unwrap();
    assert_eq!(s.last_eval.unwrap().success_rate, Some(0.5));
    let s = train(&d, &d.rewards, cfg, &tmp.join("n"), Some(&mut OneStep), None, &quiet()).unwrap();
    assert_eq!(s.last_eval.unwrap().success_rate, None, "no success reported, no rate");
}
