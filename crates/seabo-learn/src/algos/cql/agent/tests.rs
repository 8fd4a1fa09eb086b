use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::nets::deep_mlp::{forward, Acts};
use crate::nets::host::Mat;
use crate::nets::testing::{assert_close, burn_backends, random_batch, straight_and_resumed};

fn config(backend: GradientBackend) -> CqlConfig {
    CqlConfig { hidden_size: 16, actor_layers: 2, critic_layers: 2, n_actions: 3, backend, ..CqlConfig::default() }
}

/// Moves every trained value and the targets away from their initial values, so that the
/// tests see targets apart from the critics, log-std scalars apart from 1 and -1, and duals
/// apart from 0 and 1.
fn perturb(agent: &mut CqlAgent, rng: &mut ChaCha8Rng, size: f32) {
    let st = &mut agent.state;
    let nets = st.trained.critics.iter_mut().chain(st.targets.iter_mut()).chain([&mut st.trained.actor.net]);
    for x in nets.flat_map(|n| n.t.iter_mut().flatten()) {
        *x += rng.random_range(-size..size);
    }
    for x in st.trained.actor.scalars.iter_mut().chain(st.trained.duals.iter_mut()) {
        *x += rng.random_range(-0.3..0.3);
    }
}

fn assert_stats(what: &str, got: &Stats, want: &Stats) {
    for ((name, g), (other, w)) in got.iter().zip(want) {
        assert_eq!(name, other);
        assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what} {name}: fused {g} vs burn {w}");
    }
}

/// The hand-written gradients of every trained value equal burn's autodiff of CORL's losses,
/// in each variant of the penalty and the target.
#[test]
fn fused_gradients_match_burn_autodiff() {
    let variants = [
        CqlConfig::default(),
        CqlConfig { importance_sample: false, lagrange: true, target_action_gap: 0.8, ..CqlConfig::default() },
        CqlConfig { max_target_backup: true, backup_entropy: true, clip_diff_min: Some(-0.05), ..CqlConfig::default() },
        CqlConfig { auto_entropy: false, temperature: 0.5, clip_diff_max: Some(0.1), ..CqlConfig::default() },
    ];
    for backend in burn_backends() {
        let dev = backend.device().unwrap();
        for (v, variant) in variants.iter().enumerate() {
            let cfg = CqlConfig { hidden_size: 16, actor_layers: 2, critic_layers: 3, n_actions: 3, ..variant.clone() };
            let mut rng = ChaCha8Rng::seed_from_u64(9 + v as u64);
            let mut agent = CqlAgent::new(cfg.clone(), 5, 2, 3).unwrap();
            perturb(&mut agent, &mut rng, 0.2);
            for size in [1, 19] {
                let batch = random_batch(&mut rng, size, 5, 2);
                let draws = Draws::sample(&cfg, 11, size as u64, size, 2);
                let what = format!("{backend:?} variant {v} batch {size}");
                let (want, want_stats) = reference::gradients(&cfg, &dev, &agent.state, &batch, &draws).unwrap();
                let got_stats = fused::gradients(&cfg, &agent.state, &batch, &draws, &mut agent.ws);
                let got = &agent.ws.grads;
                for (k, (g, w)) in got.critics.iter().zip(&want.critics).enumerate() {
                    for (i, (g, w)) in g.t.iter().zip(&w.t).enumerate() {
                        assert_close(&format!("{what} critic {k} gradient {i}"), g, w);
                    }
                }
                for (i, (g, w)) in got.actor.net.t.iter().zip(&want.actor.net.t).enumerate() {
                    assert_close(&format!("{what} actor gradient {i}"), g, w);
                }
                assert_close(&format!("{what} log-std scalars"), &got.actor.scalars, &want.actor.scalars);
                for (k, (g, w)) in got.duals.iter().zip(&want.duals).enumerate() {
                    assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what} dual {k}: {g} vs {w}");
                }
                assert_stats(&what, &got_stats, &want_stats);
            }
        }
    }
}

/// Export, import into a fresh learner and continue: the same state as never stopping; a
/// learner of other widths refuses the state.
#[test]
fn export_import_resumes_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..5).map(|_| random_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = CqlConfig { lagrange: true, ..config(GradientBackend::Fused) };
    let new = || CqlAgent::new(cfg.clone(), 5, 2, 3).unwrap();
    let (straight, resumed) = straight_and_resumed(new, &batches, 2);
    assert_eq!(resumed.export(), straight.export());
    let names: Vec<_> = straight.export().into_iter().map(|a| a.name).collect();
    for name in ["actor.log_std_offset", "adam_v.log_alpha_prime", "target_q2.2.bias", "adam_m.actor.2.weight"] {
        assert!(names.iter().any(|n| n == name), "{name} not in {names:?}");
    }
    let mut wrong = CqlAgent::new(CqlConfig { hidden_size: 8, ..cfg.clone() }, 5, 2, 3).unwrap();
    let e = wrong.import(&straight.export(), 5).unwrap_err().to_string();
    assert!(e.contains("shape"), "{e}");
}

/// A short run gives the same state with either backend, and every trained value moves.
#[test]
fn backends_train_alike() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..6).map(|_| random_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = |backend| CqlConfig { lagrange: true, ..config(backend) };
    let start = CqlAgent::new(cfg(GradientBackend::Fused), 5, 2, 3).unwrap().export();
    let mut runs = [GradientBackend::Fused, GradientBackend::Burn].map(|b| CqlAgent::new(cfg(b), 5, 2, 3).unwrap());
    for r in runs.iter_mut() {
        for b in &batches {
            r.update(b).unwrap();
        }
    }
    let [fused, burn] = &runs;
    for ((f, b), s) in fused.export().iter().zip(burn.export()).zip(&start) {
        assert_eq!(f.name, b.name);
        assert!(f.values.iter().zip(&s.values).any(|(x, y)| x != y), "{} never moved", f.name);
        for (x, y) in f.values.iter().zip(&b.values) {
            assert!((x - y).abs() <= 1e-3 * (1.0 + y.abs()), "{}: fused {x} vs burn {y}", f.name);
        }
    }
}

/// CORL's defaults, the draws' shapes, and acting with the mean's `tanh`.
#[test]
fn defaults_draws_and_acting() {
    let c = CqlConfig::default();
    assert_eq!((c.hidden_size, c.actor_layers, c.critic_layers, c.batch_size, c.n_actions), (256, 3, 3, 256, 10));
    assert_eq!((c.actor_lr, c.critic_lr, c.cql_alpha, c.tau, c.discount), (3e-5, 3e-4, 10.0, 5e-3, 0.99));
    assert_eq!((c.reward_scale, c.reward_bias, c.target_entropy(3)), (5.0, -1.0, -3.0));
    let d = Draws::sample(&CqlConfig { max_target_backup: true, ..c.clone() }, 1, 7, 4, 3);
    assert_eq!([d.pi.len(), d.next.len(), d.random.len(), d.current.len()], [12, 120, 120, 120]);
    assert!(d.random.iter().all(|x| (-1.0..1.0).contains(x)));
    assert_ne!(
        d,
        Draws::sample(&CqlConfig { max_target_backup: true, ..c.clone() }, 1, 8, 4, 3),
        "each step draws anew"
    );
    let e = d.check(&c, 4, 3).unwrap_err().to_string();
    assert!(e.contains("next") && e.contains("12"), "{e}");

    let agent = CqlAgent::new(config(GradientBackend::Fused), 5, 2, 3).unwrap();
    let obs = [0.1, -0.2, 0.3, 0.0, 1.0, -1.0, 0.5, 0.5, 0.2, 0.1];
    let acts = agent.act(&obs).unwrap();
    let x: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
    let mut f = Acts::default();
    forward(&agent.state.trained.actor.net, Mat::row_major(&x, 2, 5), &mut f);
    assert_eq!(
        acts,
        vec![f.out[0].tanh() as f64, f.out[1].tanh() as f64, f.out[4].tanh() as f64, f.out[5].tanh() as f64]
    );
    assert!(CqlConfig { temperature: 0.0, ..c }.validate().unwrap_err().to_string().contains("temperature"));
}

/// The AntMaze and Adroit presets set CORL's CQL values; true rewards get the locomotion
/// scaling by default and none on AntMaze, where the learner's own scale and bias apply.
#[test]
fn the_presets_set_corls_values() {
    use crate::config::{Algo, TrainConfig};
    use crate::dataset::RewardScaling;
    use crate::presets::apply;
    let c = apply("antmaze", &TrainConfig::default()).unwrap();
    let q = &c.cql;
    assert!(q.lagrange && q.max_target_backup && !q.normalize_states);
    assert_eq!((q.cql_alpha, q.target_action_gap, q.clip_diff_min, q.critic_layers), (5.0, 0.8, Some(-200.0), 5));
    assert_eq!((q.actor_lr, q.reward_scale, q.reward_bias), (1e-4, 10.0, -5.0));
    assert_eq!(TrainConfig { algo: Algo::Cql, ..c }.reward_scaling(None), RewardScaling::None);
    let a = apply("adroit", &TrainConfig::default()).unwrap().cql.clone();
    assert_eq!((a.cql_alpha, a.actor_lr, a.reward_scale, a.reward_bias), (1.0, 1e-4, 1.0, 0.0));
    let default = TrainConfig { algo: Algo::Cql, ..TrainConfig::default() };
    assert_eq!(default.reward_scaling(None), RewardScaling::Locomotion);
    assert_eq!(default.reward_scaling(Some("seabo")), RewardScaling::None);
}

/// The Kitchen preset leaves CQL's rewards as they are, as CORL without `normalize_reward`.
#[test]
fn the_kitchen_preset_leaves_cqls_rewards() {
    let c = crate::presets::apply("kitchen", &crate::config::TrainConfig::default()).unwrap();
    assert_eq!((c.cql.reward_scale, c.cql.reward_bias, c.cql.cql_alpha), (1.0, 0.0, 10.0));
}
