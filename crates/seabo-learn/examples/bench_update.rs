//! Times IQL gradient steps at Hopper shapes; prints one JSON line.
//! `cargo run --release -p seabo-learn --example bench_update -- [steps] [batch] [actor] [backend]`
//! (`actor`: deterministic or gaussian; `backend`: fused or burn).
//! Threads: `RAYON_NUM_THREADS`.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use seabo_learn::{ActorKind, Batch, GradientBackend, IqlAgent, IqlConfig};

/// The allocator the `seabo` binary and the Python extension use.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).map(|s| s.parse().expect("steps")).unwrap_or(300);
    let batch_size: usize = args.get(2).map(|s| s.parse().expect("batch")).unwrap_or(256);
    let actor = match args.get(3).map(String::as_str) {
        Some("gaussian") => ActorKind::Gaussian,
        _ => ActorKind::Deterministic,
    };
    let (backend, name) = match args.get(4).map(String::as_str) {
        Some("burn") => (GradientBackend::Burn, "seabo-learn (burn autodiff)"),
        _ => (GradientBackend::Fused, "seabo-learn (fused)"),
    };
    let (o, a) = (11, 3);
    let cfg = IqlConfig { batch_size, actor, backend, ..IqlConfig::default() };
    let mut agent = IqlAgent::new(cfg, o, a, 1_000_000, 0).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut batches = Vec::new();
    for _ in 0..16 {
        let mut g = |n: usize, lo: f32, hi: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(lo..hi)).collect() };
        batches.push(Batch {
            size: batch_size,
            observations: g(batch_size * o, -1.0, 1.0),
            actions: g(batch_size * a, -1.0, 1.0),
            rewards: g(batch_size, 0.0, 1.0),
            next_observations: g(batch_size * o, -1.0, 1.0),
            not_done: vec![1.0; batch_size],
        });
    }
    let warm = 30;
    for i in 0..warm {
        agent.update(&batches[i % 16]).unwrap();
    }
    let t = Instant::now();
    for i in 0..steps {
        agent.update(&batches[i % 16]).unwrap();
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "{{\"impl\": \"{name}\", \"steps\": {steps}, \"batch\": {batch_size}, \"threads\": {}, \"steps_per_s\": {:.2}, \"ms_per_step\": {:.3}}}",
        rayon_threads(),
        steps as f64 / s,
        1000.0 * s / steps as f64
    );
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}
