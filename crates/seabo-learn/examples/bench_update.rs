//! Times gradient steps of one learner at Hopper shapes (obs 11, action 3); prints one JSON
//! line. `cargo run --release -p seabo-learn --example bench_update -- [learner] [steps]
//! [batch] [backend] [actor] [rows]` (`learner`: a registered learner's name; `batch`: the
//! learner's default when left out; `backend`: fused or burn; `actor`, for IQL: deterministic or
//! gaussian; `rows`: draw every batch from a dataset of this many random rows, as `seabo train`
//! samples its minibatches, instead of cycling through 16 batches held in cache). For TD3+BC and
//! ReBRAC give an even number of steps: half of them update the actor too (policy delay 2).
//! Threads: `RAYON_NUM_THREADS`.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use seabo_learn::{new_learner, Algo, Batch, LearnerData, TrainConfig};

/// The allocator the `seabo` binary and the Python extension use.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    let algo: Algo = arg(1).unwrap_or("iql").parse().expect("learner");
    let steps: usize = arg(2).map(|s| s.parse().expect("steps")).unwrap_or(300);
    let (backend, name) = match arg(4) {
        Some("burn") => ("burn", "seabo-learn (burn autodiff)"),
        _ => ("fused", "seabo-learn (fused)"),
    };
    // The learner's defaults, through the registry, with the batch size, backend and actor set.
    let table = Algo::table_of(arg(1).unwrap_or("iql"));
    let mut doc = serde_json::to_value(TrainConfig { algo, ..TrainConfig::default() }).unwrap();
    if let Some(b) = arg(3) {
        doc[table]["batch_size"] = b.parse::<usize>().expect("batch").into();
    }
    if doc[table].get("backend").is_some() {
        doc[table]["backend"] = backend.into();
    }
    if algo == Algo::Iql && arg(5) == Some("gaussian") {
        doc["iql"]["actor"] = "gaussian".into();
    }
    let cfg: TrainConfig = serde_json::from_value(doc).unwrap();
    let batch_size = cfg.batch_size();
    let (o, a) = (11, 3);
    let mut agent = new_learner(&cfg, o, a).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let rows: usize = arg(6).map(|s| s.parse().expect("rows")).unwrap_or(0);
    let mut data = random_rows(&mut rng, if rows > 0 { rows } else { 16 * batch_size }, o, a);
    data.demonstrations = algo.entry().data == LearnerData::Demonstrations;
    let window = cfg.learner().windows().map_or(0, |w| w.len);
    let fixed: Vec<Batch> = (0..16)
        .map(|k| {
            let mut b = Batch::default();
            if window > 0 {
                data.windows(&mut rng, batch_size, window, &mut b);
            } else {
                data.gather(k * batch_size..(k + 1) * batch_size, &mut b);
            }
            b
        })
        .collect();
    // Each update on one of rayon's threads, as `seabo train` runs it; with `rows`, its batch
    // sampled there first, as `seabo train` samples it.
    let mut sampled = Batch::default();
    let mut update = |i: usize| {
        rayon::scope(|_| {
            let batch = if rows > 0 && window == 0 {
                data.sample(&mut rng, batch_size, &mut sampled);
                &sampled
            } else {
                &fixed[i % 16]
            };
            agent.update(batch).unwrap()
        })
    };
    for i in 0..30 {
        update(i);
    }
    let t = Instant::now();
    for i in 0..steps {
        update(i);
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "{{\"impl\": \"{name}\", \"steps\": {steps}, \"batch\": {batch_size}, \"threads\": {}, \"steps_per_s\": {:.2}, \"ms_per_step\": {:.3}}}",
        rayon_threads(),
        steps as f64 / s,
        1000.0 * s / steps as f64
    );
}

/// A dataset of random rows: observations and next observations in [-1, 1], actions and next
/// actions in [-1, 1], rewards in [0, 1], no terminals; for a learner of demonstrations, rows
/// half the dataset away stand for the expert's and for the initial states.
struct Rows {
    demonstrations: bool,
    n: usize,
    o: usize,
    a: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    next_actions: Vec<f32>,
    rewards: Vec<f32>,
}

fn random_rows(rng: &mut rand_chacha::ChaCha8Rng, n: usize, o: usize, a: usize) -> Rows {
    let mut g = |len: usize, lo: f32, hi: f32| -> Vec<f32> { (0..len).map(|_| rng.random_range(lo..hi)).collect() };
    Rows {
        demonstrations: false,
        n,
        o,
        a,
        obs: g(n * o, -1.0, 1.0),
        actions: g(n * a, -1.0, 1.0),
        rewards: g(n, 0.0, 1.0),
        next_obs: g(n * o, -1.0, 1.0),
        next_actions: g(n * a, -1.0, 1.0),
    }
}

impl Rows {
    /// The rows `rows` (indices) into `out`, its buffers reused.
    fn gather(&self, rows: impl Iterator<Item = usize> + Clone, out: &mut Batch) {
        let pick = |dst: &mut Vec<f32>, src: &[f32], w: usize| {
            dst.clear();
            dst.extend(rows.clone().flat_map(|i| src[i * w..(i + 1) * w].iter().copied()));
        };
        pick(&mut out.observations, &self.obs, self.o);
        pick(&mut out.next_observations, &self.next_obs, self.o);
        pick(&mut out.actions, &self.actions, self.a);
        pick(&mut out.next_actions, &self.next_actions, self.a);
        pick(&mut out.rewards, &self.rewards, 1);
        out.size = out.rewards.len();
        if self.demonstrations {
            let far = rows.clone().map(|i| (i + self.n / 2) % self.n);
            let pick = |dst: &mut Vec<f32>, src: &[f32], w: usize| {
                dst.clear();
                dst.extend(far.clone().flat_map(|i| src[i * w..(i + 1) * w].iter().copied()));
            };
            pick(&mut out.expert_observations, &self.obs, self.o);
            pick(&mut out.expert_actions, &self.actions, self.a);
            pick(&mut out.expert_next_observations, &self.next_obs, self.o);
            pick(&mut out.initial_observations, &self.next_obs, self.o);
        }
        out.not_done.clear();
        out.not_done.resize(out.size, 1.0);
    }

    /// `size` full windows of `k` consecutive rows (a learner of sequences' batch): returns-to-go
    /// in [0, 3), timesteps from a start in [0, 980).
    fn windows(&self, rng: &mut rand_chacha::ChaCha8Rng, size: usize, k: usize, out: &mut Batch) {
        let starts: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.n - k)).collect();
        self.gather(starts.iter().flat_map(|&s| s..s + k).collect::<Vec<_>>().into_iter(), out);
        out.size = size;
        out.window = k;
        out.returns_to_go = (0..size * k).map(|_| rng.random_range(0.0..3.0)).collect();
        out.timesteps = (0..size)
            .flat_map(|_| {
                let t0 = rng.random_range(0..980u32);
                t0..t0 + k as u32
            })
            .collect();
        out.mask = vec![1.0; size * k];
    }

    /// `size` rows drawn uniformly with replacement.
    fn sample(&self, rng: &mut rand_chacha::ChaCha8Rng, size: usize, out: &mut Batch) {
        let idx: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.n)).collect();
        self.gather(idx.into_iter(), out);
    }
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}
