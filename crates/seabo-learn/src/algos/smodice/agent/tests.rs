use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::algos::smodice::config::Divergence;
use crate::nets::testing::{assert_close, burn_backends, random_batch, straight_and_resumed};

fn config(backend: GradientBackend) -> SmodiceConfig {
    SmodiceConfig { hidden_size: 16, disc_hidden_size: 8, backend, ..SmodiceConfig::default() }
}

/// A random batch with initial states of its size.
fn smodice_batch(rng: &mut ChaCha8Rng, size: usize, o: usize, a: usize) -> Batch {
    let mut b = random_batch(rng, size, o, a);
    b.initial_observations = (0..size * o).map(|_| rng.random_range(-2.0..2.0)).collect();
    b
}

fn rows(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// Moves every weight and bias away from its initial value (the value's output too, so the
/// residuals differ from row to row).
fn perturb(agent: &mut SmodiceAgent, rng: &mut ChaCha8Rng, size: f32) {
    let t = &mut agent.state.trained;
    for net in [&mut t.value, &mut t.actor, &mut agent.state.disc] {
        for x in net.t.iter_mut().flatten() {
            *x += rng.random_range(-size..size);
        }
    }
    t.log_ent_coeff[0] = -0.7;
}

fn assert_stats(what: &str, got: &Stats, want: &Stats) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for ((name, g), (other, w)) in got.iter().zip(want) {
        assert_eq!(name, other);
        assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what} {name}: fused {g} vs burn {w}");
    }
}

/// The hand-written gradients of the value (its weight decay included), the actor (both its
/// terms, the clips) and the entropy coefficient equal burn's autodiff of the authors'
/// losses, for both divergences and without the entropy constraint.
#[test]
fn fused_update_gradients_match_burn_autodiff() {
    let d = SmodiceConfig::default();
    let variants = [
        d.clone(),
        SmodiceConfig { divergence: Divergence::Chi, discount: 0.5, v_l2_reg: 0.1, ..d.clone() },
        SmodiceConfig { entropy_constraint: false, target_entropy: Some(1.5), ..d.clone() },
        // the clips bite: means beyond ±0.3, log-stds beyond [-0.5, 0.2]
        SmodiceConfig { mean_clip: 0.3, log_std_min: -0.5, log_std_max: 0.2, ..d.clone() },
    ];
    for backend in burn_backends() {
        let dev = backend.device().unwrap();
        for (v, variant) in variants.iter().enumerate() {
            let cfg = SmodiceConfig { hidden_size: 16, disc_hidden_size: 8, ..variant.clone() };
            let mut rng = ChaCha8Rng::seed_from_u64(9 + v as u64);
            let mut agent = SmodiceAgent::new(cfg.clone(), 5, 2, 3).unwrap();
            perturb(&mut agent, &mut rng, 0.2);
            for size in [1, 19] {
                let mut batch = smodice_batch(&mut rng, size, 5, 2);
                batch.actions[0] = 1.0; // at the edge: clipped before the atanh
                let draws = Draws::sample(11, size as u64, size, 2);
                let what = format!("{backend:?} variant {v} batch {size}");
                let target = cfg.target_entropy_for(2);
                let (want, want_stats) =
                    reference::gradients(&cfg, &dev, &agent.state, &batch, &draws, target).unwrap();
                let got_stats = fused::gradients(&cfg, &agent.state, &batch, &draws, target, &mut agent.ws);
                let got = &agent.ws.grads;
                for (name, g, w) in [("value", &got.value, &want.value), ("actor", &got.actor, &want.actor)] {
                    for (i, (g, w)) in g.t.iter().zip(&w.t).enumerate() {
                        assert_close(&format!("{what} {name} gradient {i}"), g, w);
                    }
                }
                if cfg.entropy_constraint {
                    assert_close(&format!("{what} log_ent_coeff"), &got.log_ent_coeff, &want.log_ent_coeff);
                } else {
                    assert_eq!((got.log_ent_coeff[0], want.log_ent_coeff[0]), (0.0, 0.0));
                }
                assert_stats(&what, &got_stats, &want_stats);
            }
        }
    }
}

/// The discriminator's hand-written gradients, the penalty's second derivatives through the
/// `tanh` layers included, equal burn's autodiff; the first layer gets none.
#[test]
fn fused_discriminator_gradients_match_burn_autodiff() {
    for backend in burn_backends() {
        let dev = backend.device().unwrap();
        for (k, (n, penalty)) in [(1, 10.0), (13, 10.0), (13, 0.0), (6, 1.0)].into_iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(20 + k as u64);
            let mut agent = SmodiceAgent::new(config(GradientBackend::Fused), 4, 2, k as u64).unwrap();
            perturb(&mut agent, &mut rng, 0.3);
            let (expert, data) = (rows(&mut rng, n * 4, -1.5, 2.0), rows(&mut rng, n * 4, -2.0, 1.5));
            let mix = rows(&mut rng, n, 0.0, 1.0);
            let (want, want_stats) =
                reference::disc_gradients(&dev, &agent.state.disc, &expert, &data, &mix, penalty).unwrap();
            let mut ws = DiscWorkspace::default();
            let got_stats =
                disc::gradients(&agent.state.disc, &expert, &data, &mix, penalty, &mut ws, &mut agent.disc_grads);
            let what = format!("{backend:?} rows {n} penalty {penalty}");
            for (i, (g, w)) in agent.disc_grads.t.iter().zip(&want.t).enumerate() {
                if i < 2 {
                    assert!(g.iter().chain(w).all(|&x| x == 0.0), "{what}: the first layer is not trained");
                    continue;
                }
                assert_close(&format!("{what} gradient {i}"), g, w);
            }
            assert_stats(&what, &got_stats, &want_stats);
            assert!(got_stats[1].1 > 0.0, "{what}: {got_stats:?}");
        }
    }
}

/// The gradient penalty reaches the trained layers: a heavy weight on it changes both.
#[test]
fn the_penalty_reaches_the_weights() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (expert, data, mix) =
        (rows(&mut rng, 40, -1.0, 1.0), rows(&mut rng, 40, -1.0, 1.0), rows(&mut rng, 10, 0.0, 1.0));
    let agent = SmodiceAgent::new(config(GradientBackend::Fused), 4, 2, 5).unwrap();
    let grads = |penalty: f64| {
        let mut g = agent.state.disc.zeros_like();
        disc::gradients(&agent.state.disc, &expert, &data, &mix, penalty, &mut DiscWorkspace::default(), &mut g);
        g
    };
    let (plain, penalised) = (grads(0.0), grads(100.0));
    for l in [2, 3, 4] {
        assert_ne!(plain.t[l], penalised.t[l], "tensor {l}");
    }
    assert_eq!(plain.t[5], penalised.t[5], "the output bias is not in the input gradient");
}

/// Pre-training draws its minibatches, tells expert states from data states, leaves the
/// first layer as it was and the rest of the learner untouched, and reports its statistics;
/// the same seed and draws train the same discriminator.
#[test]
fn pretraining_trains_the_discriminator_alone() {
    let (o, a) = (3, 2);
    let cfg = SmodiceConfig { disc_steps: 300, disc_batch_size: 32, disc_lr: 3e-3, ..config(GradientBackend::Fused) };
    let run = || {
        let mut agent = SmodiceAgent::new(cfg.clone(), o, a, 7).unwrap();
        let before = agent.export();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut asked = Vec::new();
        let stats = agent
            .pretrain(&mut |n, batch| {
                asked.push(n);
                // expert states around +1, data states around -1
                batch.expert_observations = rows(&mut rng, n * o, 0.5, 1.5);
                batch.observations = rows(&mut rng, n * o, -1.5, -0.5);
            })
            .unwrap();
        assert_eq!((asked.len(), asked[0]), (300, 32));
        (agent, before, stats)
    };
    let (agent, before, stats) = run();
    assert_eq!(stats.iter().map(|s| s.0).collect::<Vec<_>>(), DISC_STATS);
    let r = agent.rewards(&[1.0, 1.0, 1.0, -1.0, -1.0, -1.0]);
    assert!(r[0] > 0.5 && r[1] < -0.5, "expert reward {} against data {}", r[0], r[1]);
    for (x, y) in agent.export().iter().zip(&before) {
        let trained = x.name.starts_with("disc.1") || x.name.starts_with("disc.2");
        assert_eq!(x.values != y.values, trained, "{}: changed {}", x.name, !trained);
    }
    assert_eq!(agent.export(), run().0.export(), "the same seed and draws");
}

/// Export, import into a fresh learner and continue: the same state as never stopping; a
/// learner of other widths refuses the state.
#[test]
fn export_import_resumes_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..5).map(|_| smodice_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = config(GradientBackend::Fused);
    let new = || {
        let mut agent = SmodiceAgent::new(cfg.clone(), 5, 2, 3).unwrap();
        perturb(&mut agent, &mut ChaCha8Rng::seed_from_u64(8), 0.1); // a discriminator that is not the initial one
        agent
    };
    let (straight, resumed) = straight_and_resumed(new, &batches, 2);
    assert_eq!(resumed.export(), straight.export());
    let names: Vec<_> = straight.export().into_iter().map(|a| a.name).collect();
    for name in [
        "value.0.weight",
        "actor.2.bias",
        "log_ent_coeff",
        "adam_m.value.1.weight",
        "adam_v.log_ent_coeff",
        "disc.0.weight",
    ] {
        assert!(names.iter().any(|n| n == name), "{name} not in {names:?}");
    }
    assert!(!names.iter().any(|n| n.starts_with("adam_m.disc")), "the discriminator's moments are not kept");
    let mut wrong = SmodiceAgent::new(SmodiceConfig { disc_hidden_size: 4, ..cfg.clone() }, 5, 2, 3).unwrap();
    let e = wrong.import(&straight.export(), 5).unwrap_err().to_string();
    assert!(e.contains("disc") && e.contains("shape"), "{e}");
}

/// A short run gives the same state with either backend, every trained tensor moving, and
/// the discriminator fixed.
#[test]
fn backends_train_alike() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..6).map(|_| smodice_batch(&mut rng, 16, 5, 2)).collect();
    let start = SmodiceAgent::new(config(GradientBackend::Fused), 5, 2, 3).unwrap().export();
    let mut runs =
        [GradientBackend::Fused, GradientBackend::Burn].map(|b| SmodiceAgent::new(config(b), 5, 2, 3).unwrap());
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
        let fixed = f.name.starts_with("disc.");
        assert_eq!(f.values == s.values, fixed, "{}: moved {}", f.name, !fixed);
    }
}

/// The defaults are the authors' (`configs/oil_observations_default.py`), the initialisation
/// Xavier's, bad fields and batches are refused by name, and acting is the `tanh` of the
/// clipped mean.
#[test]
fn defaults_initialisation_refusals_and_acting() {
    let d = SmodiceConfig::default();
    assert_eq!((d.hidden_size, d.batch_size, d.lr, d.discount, d.v_l2_reg), (256, 512, 3e-4, 0.99, 1e-4));
    assert_eq!((d.mean_clip, d.log_std_min, d.log_std_max, d.divergence), (7.24, -5.0, 2.0, Divergence::Kl));
    assert_eq!((d.disc_hidden_size, d.disc_batch_size, d.disc_grad_penalty, d.disc_lr), (256, 256, 10.0, 3e-4));
    assert!(d.entropy_constraint && d.target_entropy.is_none() && d.target_entropy_for(3) == -3.0);
    let agent = SmodiceAgent::new(d.clone(), 11, 3, 0).unwrap();
    let w = agent.state.trained.value.w(1);
    let bound = (6.0f32 / 512.0).sqrt();
    assert!(w.iter().all(|x| x.abs() <= bound) && w.iter().any(|x| x.abs() > 0.9 * bound), "Xavier-uniform");
    let head = agent.state.trained.actor.w(2);
    assert!(head.iter().any(|x| x.abs() > (6.0f32 / 259.0).sqrt() * 0.9), "each head with its own fan-out");
    assert!(agent.state.trained.actor.b(0).iter().all(|&b| b == 0.0));
    let disc = agent.state.disc.w(1);
    assert!(disc.iter().all(|x| x.abs() <= 1.0 / 16.0) && agent.state.disc.b(1).iter().any(|&b| b != 0.0));

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut agent = SmodiceAgent::new(config(GradientBackend::Fused), 4, 2, 0).unwrap();
    let e = agent.update(&random_batch(&mut rng, 8, 4, 2)).unwrap_err().to_string();
    assert!(e.contains("initial_observations"), "{e}");
    let e = agent.disc_step_with(&[0.0; 8], &[0.0; 7], &[0.5; 2]).unwrap_err().to_string();
    assert!(e.contains("discriminator") && e.contains("got 8 and 7"), "{e}");
    for (bad, field) in [
        (SmodiceConfig { discount: 1.0, ..d.clone() }, "discount"),
        (SmodiceConfig { log_std_min: 3.0, ..d.clone() }, "log_std_min"),
        (SmodiceConfig { disc_batch_size: 0, ..d.clone() }, "disc_batch_size"),
        (SmodiceConfig { target_entropy: Some(f64::NAN), ..d.clone() }, "target_entropy"),
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("smodice") && e.contains(field), "{e}");
    }

    let actor = &mut agent.state.trained.actor;
    actor.layer_mut(2).b[0] = 50.0; // a mean far past the clip
    let a = agent.act(&[0.0; 8]).unwrap();
    assert_eq!(a.len(), 4);
    assert!((a[0] - 7.24f64.tanh()).abs() < 1e-6, "{a:?}");
    assert!(a.iter().all(|x| x.abs() <= 1.0));
}

/// The rewards the trainer stores are the discriminator's logits at every row, the same in
/// blocks as in one pass.
#[test]
fn its_own_rewards_are_the_discriminators_logits_at_every_row() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut agent = SmodiceAgent::new(config(GradientBackend::Fused), 3, 2, 1).unwrap();
    perturb(&mut agent, &mut rng, 0.5);
    let x = rows(&mut rng, (REWARD_BLOCK + 904) * 3, -2.0, 2.0);
    let own = agent.own_rewards(&x).unwrap();
    let one_pass = disc::rewards(&agent.state.disc, &x, &mut TanhActs::default());
    assert_eq!((own.len(), &own), (REWARD_BLOCK + 904, &one_pass));
    assert!(own.iter().any(|&r| r > 0.0) && own.iter().any(|&r| r < 0.0), "{:?}", &own[..4]);
}
