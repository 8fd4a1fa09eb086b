//! Helpers of the learners' unit tests.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::backend::GradientBackend;
use crate::learner::Learner;
use crate::nets::host::Batch;

/// A batch of `size` random rows (every fifth one terminal).
pub(crate) fn random_batch(rng: &mut ChaCha8Rng, size: usize, o: usize, a: usize) -> Batch {
    let mut g = |n: usize, lo: f32, hi: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(lo..hi)).collect() };
    Batch {
        size,
        observations: g(size * o, -2.0, 2.0),
        actions: g(size * a, -1.0, 1.0),
        rewards: g(size, -1.0, 3.0),
        next_observations: g(size * o, -2.0, 2.0),
        not_done: (0..size).map(|i| if i % 5 == 0 { 0.0 } else { 1.0 }).collect(),
        ..Batch::default()
    }
}

/// `a` equals `b` to 1e-4 of `b`'s largest magnitude.
pub(crate) fn assert_close(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    assert!(b.iter().any(|&x| x != 0.0), "{what}: burn's gradient is all zero");
    let scale = b.iter().fold(1e-3f32, |m, x| m.max(x.abs()));
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= 1e-4 * scale, "{what}[{i}]: fused {x} vs burn {y} (scale {scale})");
    }
}

/// burn's backends compiled into this build: the CPU one, and each GPU one whose cargo
/// feature is on.
pub(crate) fn burn_backends() -> Vec<GradientBackend> {
    let mut v = vec![GradientBackend::Burn];
    if cfg!(feature = "wgpu") {
        v.push(GradientBackend::Wgpu);
    }
    if cfg!(feature = "cuda") {
        v.push(GradientBackend::Cuda);
    }
    v
}

/// Two learners from `new`: one trained on every batch without a stop, and one trained on the
/// first `stop` batches, exported, imported into a fresh learner and trained on the rest (what
/// a resumed run does).
pub(crate) fn straight_and_resumed<L: Learner>(new: impl Fn() -> L, batches: &[Batch], stop: usize) -> (L, L) {
    let mut straight = new();
    for b in batches {
        straight.update(b).unwrap();
    }
    let mut first = new();
    for b in &batches[..stop] {
        first.update(b).unwrap();
    }
    let mut resumed = new();
    resumed.import(&first.export(), first.step()).unwrap();
    for b in &batches[stop..] {
        resumed.update(b).unwrap();
    }
    (straight, resumed)
}
