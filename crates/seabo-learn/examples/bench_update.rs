//! Times gradient steps of one learner at Hopper shapes (obs 11, action 3); prints one JSON
//! line. `cargo run --release -p seabo-learn --example bench_update -- [learner] [steps]
//! [batch] [backend] [actor]` (`learner`: iql or td3bc; `backend`: fused or burn; `actor`, for
//! IQL: deterministic or gaussian). For TD3+BC give an even number of steps: half of them
//! update the actor too (policy delay 2). Threads: `RAYON_NUM_THREADS`.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use seabo_learn::td3bc::{Td3BcAgent, Td3BcConfig};
use seabo_learn::{ActorKind, Batch, GradientBackend, IqlAgent, IqlConfig, Learner};

/// The allocator the `seabo` binary and the Python extension use.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    let steps: usize = arg(2).map(|s| s.parse().expect("steps")).unwrap_or(300);
    let batch_size: usize = arg(3).map(|s| s.parse().expect("batch")).unwrap_or(256);
    let (backend, name) = match arg(4) {
        Some("burn") => (GradientBackend::Burn, "seabo-learn (burn autodiff)"),
        _ => (GradientBackend::Fused, "seabo-learn (fused)"),
    };
    let (o, a) = (11, 3);
    let mut agent: Box<dyn Learner> = match arg(1) {
        Some("td3bc") => {
            let cfg = Td3BcConfig { batch_size, backend, ..Td3BcConfig::default() };
            Box::new(Td3BcAgent::new(cfg, o, a, 0).unwrap())
        }
        _ => {
            let actor = if arg(5) == Some("gaussian") { ActorKind::Gaussian } else { ActorKind::Deterministic };
            let cfg = IqlConfig { batch_size, actor, backend, ..IqlConfig::default() };
            Box::new(IqlAgent::new(cfg, o, a, 1_000_000, 0).unwrap())
        }
    };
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
