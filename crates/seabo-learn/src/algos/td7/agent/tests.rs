use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::algos::td7::fused::CHUNK_ROWS;
use crate::algos::td7::state::{Layers, ValueClip};
use crate::nets::testing::{assert_close, burn_backends, random_batch, straight_and_resumed};

fn config(backend: GradientBackend) -> Td7Config {
    Td7Config { hidden_size: 16, zs_dim: 8, backend, ..Td7Config::default() }
}

fn perturb_net(net: &mut Layers, rng: &mut ChaCha8Rng, size: f32) {
    for l in &mut net.0 {
        l.w.iter_mut().chain(l.b.iter_mut()).for_each(|x| *x += rng.random_range(-size..size));
    }
}

/// Moves every network and every copy of one apart, so that no two are equal.
fn perturb(agent: &mut Td7Agent, rng: &mut ChaCha8Rng) {
    let st = &mut agent.state;
    let [q1, q2] = &mut st.nets.q;
    let [t1, t2] = &mut st.target_q;
    for net in [&mut st.nets.encoder, &mut st.nets.actor, q1, q2, &mut st.fixed_encoder, &mut st.fixed_encoder_target]
        .into_iter()
        .chain([&mut st.target_actor, t1, t2])
    {
        perturb_net(net, rng, 0.2);
    }
}

fn assert_net(what: &str, got: &Layers, want: &Layers) {
    for (i, (g, w)) in got.0.iter().zip(&want.0).enumerate() {
        assert_close(&format!("{what} layer {i} weight"), &g.w, &w.w);
        assert_close(&format!("{what} layer {i} bias"), &g.b, &w.b);
    }
}

fn assert_values(what: &str, got: &[f64], want: &[f64]) {
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what} {i}: fused {g} vs burn {w}");
    }
}

/// The hand-written gradients of the encoder, the critics and the actor, the critic step's
/// statistics and the priorities equal burn's autodiff of the authors' losses, in one chunk
/// and in several, with the value clip active and both branches of LAP's Huber loss.
#[test]
fn fused_gradients_match_burn_autodiff() {
    let variants = [
        (Td7Config::default(), ValueClip::default()),
        (
            Td7Config { min_priority: 0.5, lap_alpha: 1.0, lmbda: 2.5, discount: 0.5, ..Td7Config::default() },
            ValueClip { max: 0.0, min: 0.0, max_target: 0.3, min_target: -0.4 },
        ),
    ];
    for backend in burn_backends() {
        let dev = backend.device().unwrap();
        for (v, (variant, clip)) in variants.iter().enumerate() {
            let cfg = Td7Config { hidden_size: 16, zs_dim: 8, ..variant.clone() };
            let mut rng = ChaCha8Rng::seed_from_u64(9 + v as u64);
            let mut agent = Td7Agent::new(cfg.clone(), 5, 2, 3).unwrap();
            perturb(&mut agent, &mut rng);
            agent.state.clip = *clip;
            for (size, chunk_rows) in [(1, CHUNK_ROWS), (19, CHUNK_ROWS), (19, 7)] {
                agent.ws.chunk_rows = chunk_rows;
                let mut batch = random_batch(&mut rng, size, 5, 2);
                batch.rewards.iter_mut().for_each(|r| *r *= 0.2);
                let noise: Vec<f32> = (0..size * 2).map(|_| rng.random_range(-0.5..0.5)).collect();
                let what = format!("{backend:?} variant {v} batch {size} chunks of {chunk_rows}");
                let (want, want_step, want_priorities) =
                    reference::critic_gradients(&cfg, &dev, &agent.state, &batch, &noise).unwrap();
                let mut priorities = Vec::new();
                let got_step =
                    fused::critic_gradients(&cfg, &agent.state, &batch, &noise, &mut priorities, &mut agent.ws);
                let got = agent.ws.grads().clone();
                assert_net(&format!("{what} encoder"), &got.encoder, &want.encoder);
                assert_net(&format!("{what} q1"), &got.q[0], &want.q[0]);
                assert_net(&format!("{what} q2"), &got.q[1], &want.q[1]);
                assert_values(&format!("{what} critic stats"), &got_step.stats, &want_step.stats);
                let range = |r: (f32, f32)| [r.0 as f64, r.1 as f64];
                assert_values(&format!("{what} target range"), &range(got_step.y_range), &range(want_step.y_range));
                let (p, wp): (Vec<f64>, Vec<f64>) =
                    priorities.iter().zip(&want_priorities).map(|(&a, &b)| (a as f64, b as f64)).unzip();
                assert_values(&format!("{what} priorities"), &p, &wp);
                assert!(priorities.iter().all(|&p| p >= (cfg.min_priority as f32).powf(cfg.lap_alpha as f32) - 1e-6));

                let (want_actor, want_stats) = reference::actor_gradients(&cfg, &dev, &agent.state, &batch).unwrap();
                let got_stats = fused::actor_gradients(&cfg, &agent.state, &batch, &mut agent.ws);
                assert_net(&format!("{what} actor"), &agent.ws.grads().actor, &want_actor);
                assert_values(&format!("{what} actor stats"), &got_stats, &want_stats);
            }
        }
    }
}

/// The value clip starts at `[0, 0]` (so the first targets are the rewards), tracks the
/// targets' range, and becomes that range at the target update, when the targets and fixed
/// encoders also become their copies.
#[test]
fn value_clip_and_target_updates_follow_the_authors() {
    let cfg = Td7Config { target_update_rate: 3, ..config(GradientBackend::Fused) };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut agent = Td7Agent::new(cfg, 4, 2, 1).unwrap();
    perturb(&mut agent, &mut rng);
    let batches: Vec<Batch> = (0..3).map(|_| random_batch(&mut rng, 9, 4, 2)).collect();
    let rewards = |bs: &[Batch]| bs.iter().flat_map(|b| b.rewards.clone()).collect::<Vec<f32>>();
    let range = |r: Vec<f32>| (r.iter().copied().fold(f32::MIN, f32::max), r.iter().copied().fold(f32::MAX, f32::min));
    for b in &batches[..2] {
        agent.update(b).unwrap();
    }
    // clamped to [0, 0], every target is its reward
    let (hi, lo) = range(rewards(&batches[..2]));
    assert_eq!(agent.state.clip, ValueClip { max: hi, min: lo, max_target: 0.0, min_target: 0.0 });
    let before = agent.state.clone();
    agent.update(&batches[2]).unwrap();
    let (hi, lo) = range(rewards(&batches));
    let st = &agent.state;
    assert_eq!(st.clip, ValueClip { max: hi, min: lo, max_target: hi, min_target: lo });
    assert_eq!(st.target_actor, st.nets.actor);
    assert_eq!(st.target_q, st.nets.q);
    assert_eq!(st.fixed_encoder, st.nets.encoder);
    assert_eq!(st.fixed_encoder_target, before.fixed_encoder);
    assert_ne!(st.fixed_encoder_target, st.fixed_encoder);
}

/// Export, import into a fresh learner and continue across a target update: the same state as
/// never stopping; a learner of other widths refuses the state.
#[test]
fn export_import_resumes_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..7).map(|_| random_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = Td7Config { target_update_rate: 4, ..config(GradientBackend::Fused) };
    let new = || Td7Agent::new(cfg.clone(), 5, 2, 3).unwrap();
    let (straight, resumed) = straight_and_resumed(new, &batches, 3);
    assert_eq!(resumed.export(), straight.export());
    assert_eq!(resumed.priorities(), straight.priorities());
    let names: Vec<_> = straight.export().into_iter().map(|a| a.name).collect();
    for name in [
        "encoder.zs.0.weight",
        "encoder.zsa.2.bias",
        "fixed_encoder_target.zs.1.weight",
        "actor.3.weight",
        "q2.1.weight",
        "target_q1.0.bias",
        "adam_v.encoder.zsa.0.weight",
        "value_clip",
    ] {
        assert!(names.iter().any(|n| n == name), "{name} not in {names:?}");
    }
    let mut state = straight.export();
    state.iter_mut().find(|a| a.name == "value_clip").unwrap().values[2..].copy_from_slice(&[-1.0, 1.0]);
    let e = new().import(&state, 7).unwrap_err().to_string();
    assert!(e.contains("value_clip") && e.contains("min_target <= max_target"), "{e}");
    let mut wrong = Td7Agent::new(Td7Config { zs_dim: 4, ..cfg.clone() }, 5, 2, 3).unwrap();
    let e = wrong.import(&straight.export(), 5).unwrap_err().to_string();
    assert!(e.contains("shape"), "{e}");
}

/// A short run gives the same state with either backend, and every trained tensor moves.
#[test]
fn backends_train_alike() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let batches: Vec<Batch> = (0..6).map(|_| random_batch(&mut rng, 16, 5, 2)).collect();
    let cfg = |b| Td7Config { target_update_rate: 3, ..config(b) };
    let start = Td7Agent::new(cfg(GradientBackend::Fused), 5, 2, 3).unwrap().export();
    let mut runs = [GradientBackend::Fused, GradientBackend::Burn].map(|b| Td7Agent::new(cfg(b), 5, 2, 3).unwrap());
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
        assert_ne!(f.values, s.values, "{} did not move", f.name);
    }
    let (p, q) = (fused.priorities().unwrap(), burn.priorities().unwrap());
    assert!(p.iter().zip(q).all(|(a, b)| (a - b).abs() <= 1e-3 * b.abs()), "{p:?} vs {q:?}");
}

/// The defaults are the authors' offline ones, bad settings and noise are refused by name,
/// priorities are reported only when sampling by them, and acting reads the fixed encoder.
#[test]
fn defaults_refusals_priorities_and_acting() {
    let d = Td7Config::default();
    assert_eq!((d.hidden_size, d.zs_dim, d.batch_size, d.target_update_rate, d.policy_freq), (256, 256, 256, 250, 2));
    assert_eq!(
        (d.discount, d.policy_noise, d.noise_clip, d.lap_alpha, d.min_priority, d.lmbda),
        (0.99, 0.2, 0.5, 0.4, 1.0, 0.1)
    );
    assert_eq!((d.encoder_lr, d.critic_lr, d.actor_lr, d.adam_eps), (3e-4, 3e-4, 3e-4, 1e-8));
    assert!(d.prioritized && !d.normalize_states);
    let e = Td7Config { min_priority: 0.0, ..d.clone() }.validate().unwrap_err().to_string();
    assert!(e.contains("td7") && e.contains("min_priority"), "{e}");

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut agent = Td7Agent::new(config(GradientBackend::Fused), 4, 2, 0).unwrap();
    let batch = random_batch(&mut rng, 8, 4, 2);
    let e = agent.update_with(&batch, &[0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("noise") && e.contains("16"), "{e}");
    assert_eq!(agent.priorities(), None, "no update yet");
    agent.update(&batch).unwrap();
    assert_eq!(agent.priorities().map(<[f32]>::len), Some(8));
    let mut uniform =
        Td7Agent::new(Td7Config { prioritized: false, ..config(GradientBackend::Fused) }, 4, 2, 0).unwrap();
    uniform.update(&batch).unwrap();
    assert_eq!(uniform.priorities(), None);

    // acting: π at the fixed encoder's z_s, which differs from the trained encoder's
    perturb(&mut agent, &mut rng);
    let obs: Vec<f64> = (0..12).map(|_| rng.random_range(-1.0..1.0)).collect();
    let x: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
    let s = Mat::row_major(&x, 3, 4);
    let act_with = |enc: &Layers| {
        let (mut zs, mut pi) = (ZsPass::default(), ActorPass::default());
        zs_forward(enc, s, &mut zs);
        actor_forward(&agent.state.nets.actor, s, &zs.z, &mut pi);
        pi.out.iter().map(|&v| v as f64).collect::<Vec<_>>()
    };
    let a = agent.act(&obs).unwrap();
    assert_eq!(a, act_with(&agent.state.fixed_encoder));
    assert_ne!(a, act_with(&agent.state.nets.encoder));
    assert!(a.iter().all(|v| v.abs() <= 1.0));
}
