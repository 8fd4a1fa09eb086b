use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::windows::{EpisodeWindows, WindowSpec};

const O: usize = 3;
const A: usize = 2;

fn small() -> DtConfig {
    DtConfig {
        context_len: 4,
        batch_size: 10,
        embed_dim: 8,
        n_layer: 2,
        n_head: 2,
        max_ep_len: 30,
        ..DtConfig::default()
    }
}

/// Episodes of 9, 3 and 14 steps of random normalised states, actions and rewards, and the
/// sampler of their windows.
struct Data {
    obs: Vec<f32>,
    act: Vec<f32>,
    windows: EpisodeWindows,
}

fn data(seed: u64) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 26;
    let obs = (0..n * O).map(|_| rng.random_range(-2.0..2.0)).collect();
    let act = (0..n * A).map(|_| rng.random_range(-0.9..0.9)).collect();
    let rewards: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..2.0)).collect();
    let spec = WindowSpec { len: 4, top_fraction: 1.0 };
    Data { obs, act, windows: EpisodeWindows::new(spec, vec![(0, 9), (9, 12), (12, 26)], &rewards) }
}

fn batch(d: &Data, rng: &mut ChaCha8Rng, size: usize) -> Batch {
    let mut b = Batch::default();
    d.windows.sample(rng, size, (&d.obs, O), (&d.act, A), &mut b);
    b
}

fn agent(cfg: DtConfig) -> DtAgent {
    DtAgent::new(cfg, O, A, 5).unwrap()
}

#[test]
fn a_resumed_run_takes_the_updates_of_an_uninterrupted_one() {
    let d = data(1);
    let cfg = DtConfig { warmup_steps: 3, ..small() };
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let batches: Vec<Batch> = (0..3).map(|_| batch(&d, &mut rng, 10)).collect();
    let mut whole = agent(cfg.clone());
    let stats: Vec<Stats> = batches.iter().map(|b| whole.update(b).unwrap()).collect();
    let mut first = agent(cfg.clone());
    first.update(&batches[0]).unwrap();
    first.update(&batches[1]).unwrap();
    let mut resumed = DtAgent::new(cfg, O, A, 5).unwrap();
    resumed.import(&first.export(), 2).unwrap();
    assert_eq!(resumed.update(&batches[2]).unwrap(), stats[2]);
    assert!(resumed.export() == whole.export(), "the same tensors after three updates");
    let lrs: Vec<f64> = stats.iter().map(|s| s[2].1).collect();
    assert_eq!(lrs, vec![1e-4 / 3.0, 2e-4 / 3.0, 1e-4], "the warmup");
    assert!(stats.iter().all(|s| s[0].1 > 0.0 && s[0].1 == s[1].1 && s[3].1 > 0.0), "{stats:?}");
}

#[test]
fn the_numbers_do_not_depend_on_the_thread_count() {
    let d = data(3);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let b = batch(&d, &mut rng, 19); // three blocks, the last short
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut a = agent(small());
            let stats = a.update(&b).unwrap();
            (stats, a.export())
        })
    };
    assert!(run(1) == run(3));
}

#[test]
fn padding_is_invisible_to_the_loss_and_the_gradients() {
    let d = data(5);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let b = loop {
        let b = batch(&d, &mut rng, 6);
        if b.mask.iter().any(|&m| m == 0.0) {
            break b;
        }
    };
    let mut other = b.clone();
    for (j, &m) in b.mask.iter().enumerate() {
        if m == 0.0 {
            other.observations[j * O..(j + 1) * O].fill(-10.0);
            other.actions[j * A..(j + 1) * A].fill(-10.0);
            other.returns_to_go[j] = 7.0;
            other.timesteps[j] = 3;
        }
    }
    let cfg = DtConfig { dropout: 0.0, embd_dropout: 0.0, ..small() };
    let (mut x, mut y) = (agent(cfg.clone()), agent(cfg));
    assert_eq!(x.update(&b).unwrap(), y.update(&other).unwrap());
    assert!(x.export() == y.export());
}

#[test]
fn dropout_changes_the_update_and_given_masks_reproduce_the_drawn_ones() {
    let d = data(7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let b = batch(&d, &mut rng, 10);
    let mut on = agent(small());
    let mut off = agent(DtConfig { dropout: 0.0, embd_dropout: 0.0, ..small() });
    let (s_on, s_off) = (on.update(&b).unwrap(), off.update(&b).unwrap());
    assert_ne!(s_on[0], s_off[0], "dropout changes the loss");
    // update 1's masks, drawn as the update draws them, then given: the same update
    let given = agent(small());
    let rates = given.rates();
    let mut masks = Masks::default();
    masks.fill(&given.dims, Dropout::Drawn { rates, seed: 5, step: 1 }, 0, 10, 4);
    let mut given = given;
    assert_eq!(given.update_with(&b, Some(&masks)).unwrap(), s_on);
    assert!(given.export() == on.export());
    let kept = masks.mlp_resid[0].iter().sum::<f32>() / masks.mlp_resid[0].len() as f32;
    assert!((kept - 0.9).abs() < 0.02, "about 1 - p kept: {kept}");
    let mut bad = masks.clone();
    bad.attn_resid[1].pop();
    let e = agent(small()).update_with(&b, Some(&bad)).unwrap_err().to_string();
    assert!(e.contains("blocks.1.attn_resid") && e.contains("expected 960"), "{e}");
}

#[test]
fn the_episode_policy_keeps_one_history_per_episode() {
    let mut a = agent(small());
    a.see_episodes(&[(3.0, 9), (12.0, 5), (1.0, 12)]);
    assert_eq!(a.condition(), (12.0, 5), "the best episode's return and length");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let obs: Vec<Vec<f64>> = (0..12).map(|_| (0..2 * O).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    // two episodes side by side, in both slot orders: each row's actions follow its own history
    let run = |swap: bool| {
        let mut p = a.episode_policy().unwrap();
        let mut out = Vec::new();
        for (t, o) in obs.iter().enumerate() {
            let (first, second) = o.split_at(O);
            let rows: Vec<f64> = if swap { [second, first].concat() } else { o.clone() };
            let ids = if swap { [4, 3] } else { [3, 4] };
            let r = if t == 0 { [0.0, 0.0] } else { [0.5, 1.5] };
            let acts = p.act(&PolicyInput { observations: &rows, episodes: &ids, rewards: &r }).unwrap();
            let (x, y) = acts.split_at(A);
            out.push(if swap { [y, x].concat() } else { acts.clone() });
        }
        out
    };
    let (plain, swapped) = (run(false), run(true));
    for (p, s) in plain.iter().zip(&swapped) {
        assert!(p.iter().zip(s).all(|(x, y)| (x - y).abs() < 1e-5), "{p:?} vs {s:?}");
    }
    assert!(plain[0].iter().all(|x| x.abs() <= 1.0));
    // the first step is `act` on the observation alone
    let first = a.act(&obs[0][..O]).unwrap();
    assert!(first.iter().zip(&plain[0][..A]).all(|(x, y)| (x - y).abs() < 1e-5));
    // the history conditions the action: the same observation after other rewards differs
    assert!(plain[11] != a.act(&obs[11][..O]).unwrap());
    let mut fixed = agent(DtConfig { target_return: Some(2.5), ..small() });
    fixed.see_episodes(&[(12.0, 5)]);
    assert_eq!(fixed.condition().0, 2.5, "a set target return stays");
}

#[test]
fn bad_configs_and_batches_are_named() {
    let e = DtAgent::new(DtConfig { embed_dim: 10, n_head: 4, ..small() }, O, A, 0).err().unwrap().to_string();
    assert!(e.contains("embed_dim (10) must be a multiple of n_head (4)"), "{e}");
    let e = DtAgent::new(DtConfig { dropout: 1.0, ..small() }, O, A, 0).err().unwrap().to_string();
    assert!(e.contains("dt: dropout"), "{e}");
    let rows = Batch { size: 4, observations: vec![0.0; 4 * O], actions: vec![0.0; 4 * A], ..Batch::default() };
    let e = agent(small()).update(&rows).unwrap_err().to_string();
    assert!(e.contains("windows of 4 steps") && e.contains("got windows of 0 steps"), "{e}");
}

#[test]
fn a_checkpoint_names_the_authors_tensors() {
    let a = agent(small());
    let names: Vec<String> = a.export().into_iter().map(|t| t.name).collect();
    for n in ["embed_timestep.weight", "blocks.1.attn.c_attn.weight", "ln_f.bias", "adam_v.predict_action.weight"] {
        assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
    }
    let shape = |n: &str| a.export().into_iter().find(|t| t.name == n).unwrap().shape;
    assert_eq!(shape("embed_timestep.weight"), vec![30, 8]);
    assert_eq!(shape("blocks.0.mlp.c_fc.weight"), vec![32, 8]);
    assert_eq!(shape("condition"), vec![2]);
    let mut b = agent(small());
    let mut arrays = a.export();
    arrays.retain(|t| t.name != "ln_f.weight");
    let e = b.import(&arrays, 3).unwrap_err().to_string();
    assert!(e.contains("ln_f.weight"), "{e}");
}

/// The hand-written gradients equal burn's autodiff of the same model, loss and dropout masks:
/// two heads, padded windows, every dropout site on; with ReLU and with GPT2's GELU.
#[cfg(feature = "burn-reference")]
#[test]
fn fused_gradients_equal_burns_autodiff() {
    use crate::nets::testing::assert_close;
    let d = data(11);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let b = loop {
        let b = batch(&d, &mut rng, 11);
        if b.mask.iter().filter(|&&m| m == 0.0).count() >= 3 {
            break b;
        }
    };
    for activation in [super::super::Activation::Relu, super::super::Activation::GeluNew] {
        let a = agent(DtConfig { activation, dropout: 0.2, embd_dropout: 0.1, ..small() });
        let rtg: Vec<f32> = b.returns_to_go.iter().map(|r| r / 1000.0).collect();
        let x = Windows {
            b: 11,
            k: 4,
            states: &b.observations,
            actions: &b.actions,
            returns_to_go: &rtg,
            timesteps: &b.timesteps,
            mask: &b.mask,
        };
        let rates = a.rates();
        let mut masks = Masks::default();
        masks.fill(&a.dims, Dropout::Drawn { rates, seed: 1, step: 1 }, 0, 11, 4);
        let mut fused = Gpt::zeros(&a.dims);
        let loss =
            Workspace::default().gradients(&a.gpt, &a.dims, &x, Dropout::Given { rates, masks: &masks }, &mut fused);
        let (burn, burn_loss) =
            crate::algos::dt::reference::gradients(&a.dims, &a.device, &a.gpt, &x, Some(&masks), rates).unwrap();
        assert!((loss - burn_loss).abs() <= 1e-5 * burn_loss.abs().max(1.0), "{loss} vs {burn_loss}");
        for ((name, _), (f, g)) in a.dims.tensors().iter().zip(fused.t.iter().zip(&burn.t)) {
            assert_close(&format!("{activation:?} {name}"), f, g);
        }
        assert!(fused.t.iter().all(|t| t.iter().any(|&v| v != 0.0)), "every tensor has a gradient");
    }
}
