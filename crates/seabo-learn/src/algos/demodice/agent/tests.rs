use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::nets::testing::{assert_close, burn_backends, random_batch, straight_and_resumed};

fn config(backend: GradientBackend) -> DemodiceConfig {
    DemodiceConfig { hidden_size: 16, backend, ..DemodiceConfig::default() }
}

/// A random batch with the expert's rows and initial states of its size.
fn demo_batch(rng: &mut ChaCha8Rng, size: usize, o: usize, a: usize) -> Batch {
    let mut b = random_batch(rng, size, o, a);
    let mut g = |n: usize, lo: f32, hi: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(lo..hi)).collect() };
    b.expert_observations = g(size * o, -2.0, 2.0);
    b.expert_actions = g(size * a, -1.0, 1.0);
    b.expert_next_observations = g(size * o, -2.0, 2.0);
    b.initial_observations = g(size * o, -2.0, 2.0);
    b
}

/// Moves every weight and the actor's biases away from their initial values (the cost's and
/// the value's output biases stay 0, as they always are).
fn perturb(agent: &mut DemodiceAgent, rng: &mut ChaCha8Rng, size: f32) {
    let t = &mut agent.state.trained;
    for net in [&mut t.cost, &mut t.nu, &mut t.actor] {
        let keep_bias = net.output == 1;
        for l in 0..=2 {
            let layer = net.layer_mut(l);
            layer.w.iter_mut().for_each(|x| *x += rng.random_range(-size..size));
            if !(keep_bias && l == 2) {
                layer.b.iter_mut().for_each(|x| *x += rng.random_range(-size..size));
            }
        }
    }
}

fn assert_stats(what: &str, got: &Stats, want: &Stats) {
    for ((name, g), (other, w)) in got.iter().zip(want) {
        assert_eq!(name, other);
        assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what} {name}: fused {g} vs burn {w}");
    }
}

/// The hand-written gradients of the three networks, the gradient penalties' second
/// derivatives included, equal burn's autodiff of the authors' losses.
#[test]
fn fused_gradients_match_burn_autodiff() {
    let variants = [
        DemodiceConfig::default(),
        DemodiceConfig { alpha: 0.0, cost_grad_penalty: 10.0, nu_grad_penalty: 1.0, ..DemodiceConfig::default() },
        DemodiceConfig { discount: 0.5, cost_grad_penalty: 0.0, nu_grad_penalty: 0.0, ..DemodiceConfig::default() },
        // LobsDICE's cost, on (s, s')
        DemodiceConfig { cost_key: seabo_core::KeyMode::Ss, ..DemodiceConfig::default() },
    ];
    for backend in burn_backends() {
        let dev = backend.device().unwrap();
        for (v, variant) in variants.iter().enumerate() {
            let cfg = DemodiceConfig { hidden_size: 16, ..variant.clone() };
            let mut rng = ChaCha8Rng::seed_from_u64(9 + v as u64);
            let mut agent = DemodiceAgent::new(cfg.clone(), 5, 2, 3).unwrap();
            perturb(&mut agent, &mut rng, 0.2);
            for size in [1, 19] {
                let batch = demo_batch(&mut rng, size, 5, 2);
                let draws = Draws::sample(11, size as u64, size);
                let what = format!("{backend:?} variant {v} batch {size}");
                let (want, want_stats) = reference::gradients(&cfg, &dev, &agent.state, &batch, &draws).unwrap();
                let got_stats = fused::gradients(&cfg, &agent.state, &batch, &draws, &mut agent.ws);
                let got = &agent.ws.grads;
                for (name, g, w) in
                    [("cost", &got.cost, &want.cost), ("nu", &got.nu, &want.nu), ("actor", &got.actor, &want.actor)]
                {
                    for (i, (g, w)) in g.t.iter().zip(&w.t).enumerate() {
                        if name != "actor" && i == 5 {
                            // the output bias, held at 0
                            assert!(g.iter().chain(w).all(|&x| x == 0.0), "{what} {name} output bias gradient");
                            continue;
                        }
                        assert_close(&format!("{what} {name} gradient {i}"), g, w);
                    }
                }
                assert_stats(&what, &got_stats, &want_stats);
            }
        }
    }
}

/// Every penalty reaches the weights: with a heavy weight on it, each network's gradient
/// changes against the same update without it.
#[test]
fn the_penalties_reach_the_weights() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let batch = demo_batch(&mut rng, 12, 4, 3);
    let draws = Draws::sample(1, 1, 12);
    let grads = |cost: f64, nu: f64| {
        let cfg = DemodiceConfig { cost_grad_penalty: cost, nu_grad_penalty: nu, ..config(GradientBackend::Fused) };
        let mut agent = DemodiceAgent::new(cfg.clone(), 4, 3, 5).unwrap();
        let stats = fused::gradients(&cfg, &agent.state, &batch, &draws, &mut agent.ws);
        (agent.ws.grads.clone(), stats)
    };
    let (plain, stats) = grads(0.0, 0.0);
    let (with_penalties, _) = grads(10.0, 10.0);
    let penalty = |name: &str| stats.iter().find(|(k, _)| *k == name).unwrap().1;
    assert!(penalty("cost_grad_penalty") > 0.0 && penalty("nu_grad_penalty") > 0.0, "{stats:?}");
    for l in [0, 2, 4] {
        assert_ne!(plain.cost.t[l], with_penalties.cost.t[l], "cost weights {l}");
        assert_ne!(plain.nu.t[l], with_penalties.nu.t[l], "value weights {l}");
    }
    assert_eq!(plain.actor, with_penalties.actor, "the actor's loss has no penalty");
}

/// Export, import into a fresh learner and continue: the same state as never stopping; a
/// learner of other widths refuses the state.
#[test]
fn export_import_resumes_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..5).map(|_| demo_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = config(GradientBackend::Fused);
    let new = || DemodiceAgent::new(cfg.clone(), 5, 2, 3).unwrap();
    let (straight, resumed) = straight_and_resumed(new, &batches, 2);
    assert_eq!(resumed.export(), straight.export());
    let names: Vec<_> = straight.export().into_iter().map(|a| a.name).collect();
    for name in ["cost.0.weight", "nu.2.weight", "actor.2.bias", "adam_m.cost.1.weight", "adam_v.actor.2.weight"] {
        assert!(names.iter().any(|n| n == name), "{name} not in {names:?}");
    }
    let mut wrong = DemodiceAgent::new(DemodiceConfig { hidden_size: 8, ..cfg.clone() }, 5, 2, 3).unwrap();
    let e = wrong.import(&straight.export(), 5).unwrap_err().to_string();
    assert!(e.contains("shape"), "{e}");
    let mut state = straight.export();
    state.iter_mut().find(|a| a.name == "nu.2.bias").unwrap().values[0] = 0.5;
    let e = new().import(&state, 5).unwrap_err().to_string();
    assert!(e.contains("nu.2.bias") && e.contains("no bias"), "{e}");
}

/// A short run gives the same state with either backend, and every trained tensor but the two
/// output biases moves.
#[test]
fn backends_train_alike() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..6).map(|_| demo_batch(&mut rng, 16, 5, 2)).collect();
    let start = DemodiceAgent::new(config(GradientBackend::Fused), 5, 2, 3).unwrap().export();
    let mut runs =
        [GradientBackend::Fused, GradientBackend::Burn].map(|b| DemodiceAgent::new(config(b), 5, 2, 3).unwrap());
    for r in runs.iter_mut() {
        for b in &batches {
            r.update(b).unwrap();
        }
    }
    let [fused, burn] = &runs;
    for ((f, b), s) in fused.export().iter().zip(burn.export()).zip(&start) {
        assert_eq!(f.name, b.name);
        let scale = b.values.iter().fold(1e-3f32, |m, x| m.max(x.abs()));
        for (x, y) in f.values.iter().zip(&b.values) {
            assert!((x - y).abs() <= 1e-3 * scale, "{}: fused {x} vs burn {y}", f.name);
        }
        let fixed = f.name.ends_with("cost.2.bias") || f.name.ends_with("nu.2.bias");
        assert_eq!(f.values == s.values, fixed, "{}: moved {}", f.name, !fixed);
    }
}

/// The defaults are the authors' (`config/default_config.py`), the initialisation is
/// `he_normal`'s, a batch without demonstrations is refused by name, and acting is the `tanh`
/// of the clipped mean.
#[test]
fn defaults_initialisation_refusals_and_acting() {
    let d = DemodiceConfig::default();
    let authors = (d.hidden_size, d.batch_size, d.critic_lr, d.actor_lr, d.discount, d.alpha);
    assert_eq!(authors, (256, 512, 3e-4, 3e-4, 0.99, 0.1));
    assert_eq!((d.cost_grad_penalty, d.nu_grad_penalty, d.adam_eps), (0.1, 1e-4, 1e-7));
    let agent = DemodiceAgent::new(DemodiceConfig { hidden_size: 256, ..d.clone() }, 11, 3, 0).unwrap();
    let w = agent.state.trained.nu.w(1);
    let std = (w.iter().map(|x| (x * x) as f64).sum::<f64>() / w.len() as f64).sqrt();
    let want = (2.0 / 256.0f64).sqrt();
    assert!((std / want - 1.0).abs() < 0.03, "he_normal std {std} vs {want}");
    let bound = 2.0 * want / 0.879_625_661_034_239_8;
    assert!(w.iter().all(|&x| (x as f64).abs() <= bound + 1e-6), "truncated at two standard deviations");
    assert!(agent.state.trained.actor.b(0).iter().all(|&b| b == 0.0));

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut agent = DemodiceAgent::new(config(GradientBackend::Fused), 4, 2, 0).unwrap();
    let e = agent.update(&random_batch(&mut rng, 8, 4, 2)).unwrap_err().to_string();
    assert!(e.contains("expert_observations"), "{e}");
    let e = DemodiceConfig { discount: 1.0, ..d.clone() }.validate_as("demodice").unwrap_err().to_string();
    assert!(e.contains("demodice") && e.contains("discount"), "{e}");

    let actor = &mut agent.state.trained.actor;
    actor.layer_mut(2).b[0] = 50.0; // a mean far past the clip
    let a = agent.act(&[0.0; 8]).unwrap();
    assert_eq!(a.len(), 4);
    assert!((a[0] - 7f64.tanh()).abs() < 1e-6, "{a:?}");
    assert!(a.iter().all(|x| x.abs() <= 1.0));
}
