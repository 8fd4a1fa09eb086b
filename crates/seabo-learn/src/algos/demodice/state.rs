//! DemoDICE's state and the parts both gradient paths share: the trained networks, the state a
//! checkpoint holds with its Adam moments, the random draws of one update and the names of its
//! statistics.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seabo_core::KeyMode;

use super::config::DemodiceConfig;
use crate::error::{LearnError, Result};
use crate::learner::Stats;
use crate::nets::adam::{adam_polyak_tensors, AdamJob, AdamRule, TensorJob};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::NamedArray;
use crate::nets::network::Network;
use crate::nets::noise::standard_normals;

/// The authors' `EPS` (float32's machine epsilon): added to every input-gradient value before
/// its norm, and the margin of the actions' `atanh`.
pub(crate) const EPS: f32 = f32::EPSILON;
/// The authors' `EPS2`, inside the cost's `log(1 / (D + EPS2) - 1 + EPS2)`.
pub(crate) const EPS2: f64 = 1e-3;
/// The actor's clip of the mean and of the log standard deviation (the authors' `TanhActor`).
pub(crate) const MEAN_RANGE: (f32, f32) = (-7.0, 7.0);
pub(crate) const LOG_STD_RANGE: (f32, f32) = (-5.0, 2.0);

/// Everything an update trains, or its gradients, or an Adam moment of it: the cost `c(s, a)`,
/// the value `ν(s)` (output biases held at 0: the authors' layers have none) and the actor
/// (output `2A`: the mean, then the log standard deviation).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Trained {
    pub cost: DeepMlp,
    pub nu: DeepMlp,
    pub actor: DeepMlp,
}

/// Names of the networks in exported tensors.
const NETS: [&str; 3] = ["cost", "nu", "actor"];

impl Trained {
    /// Fresh networks for `o`-wide states and `a`-wide actions, the cost on `(s, a)` or on
    /// `(s, s')` (`cost_key`) (Keras's `he_normal` weights, zero biases).
    pub fn init(rng: &mut ChaCha8Rng, o: usize, a: usize, h: usize, cost_key: KeyMode) -> Self {
        let mut net = |input: usize, output: usize| {
            let mut m = DeepMlp::zeros(input, h, output, 2, false);
            for l in 0..=2 {
                let std = (2.0 / m.fan_in(l) as f64).sqrt() / 0.879_625_661_034_239_8;
                let w = m.layer_mut(l).w;
                let normals = truncated_normals(rng, w.len());
                w.iter_mut().zip(normals).for_each(|(x, z)| *x = (std * z) as f32);
            }
            m
        };
        let cost_input = if cost_key == KeyMode::Ss { 2 * o } else { o + a };
        Self { cost: net(cost_input, 1), nu: net(o, 1), actor: net(o, 2 * a) }
    }

    pub fn zeros_like(&self) -> Self {
        Self { cost: self.cost.zeros_like(), nu: self.nu.zeros_like(), actor: self.actor.zeros_like() }
    }

    fn export(&self, prefix: &str, out: &mut Vec<NamedArray>) {
        for (net, name) in [&self.cost, &self.nu, &self.actor].into_iter().zip(NETS) {
            net.export(&format!("{prefix}{name}"), out);
        }
    }

    fn import(&self, prefix: &str, arrays: &[NamedArray]) -> Result<Self> {
        let read = |net: &DeepMlp, name: &str| net.import(&format!("{prefix}{name}"), arrays);
        let t = Self { cost: read(&self.cost, "cost")?, nu: read(&self.nu, "nu")?, actor: read(&self.actor, "actor")? };
        for (net, name) in [(&t.cost, "cost"), (&t.nu, "nu")] {
            if net.b(2).iter().any(|&b| b != 0.0) {
                return Err(LearnError::Format(format!("`{prefix}{name}.2.bias` must be 0: the layer has no bias")));
            }
        }
        Ok(t)
    }
}

/// `n` standard normals truncated at two standard deviations (redrawn outside), Keras's
/// `TruncatedNormal` before its scaling.
fn truncated_normals(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        out.extend(standard_normals(rng, n - out.len()).into_iter().filter(|z| z.abs() <= 2.0));
    }
    out
}

/// An update's statistics, the authors' `info_dict` values and the two penalties, in the
/// order [`named_stats`] takes them.
pub(crate) const STATS: [&str; 9] = [
    "cost_loss",
    "nu_loss",
    "actor_loss",
    "cost_grad_penalty",
    "nu_grad_penalty",
    "expert_nu",
    "union_nu",
    "init_nu",
    "union_adv",
];

/// The statistics `values`, named ([`STATS`]).
pub(crate) fn named_stats(values: [f64; 9]) -> Stats {
    STATS.into_iter().zip(values).collect()
}

/// The random numbers of one update of a batch of `B` rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Draws {
    /// `B` uniforms in `[0, 1)`: row `i`'s weight of the expert's input in the cost's first
    /// mixed inputs, and of the shuffled data's in its second.
    pub mix: Vec<f32>,
    /// A permutation of the `B` data rows (the second mixed inputs' partners).
    pub shuffle: Vec<usize>,
    /// `B` uniforms in `[0, 1)`: the expert's weight in the value's mixed states.
    pub nu_mix: Vec<f32>,
}

impl Draws {
    /// Step `step`'s draws for a batch of `b` rows (a ChaCha8 stream keyed by `(seed, step)`).
    pub fn sample(seed: u64, step: u64, b: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd1ce_0000_0000_0006);
        rng.set_stream(step);
        let mix = (0..b).map(|_| rng.random::<f32>()).collect();
        let mut shuffle: Vec<usize> = (0..b).collect();
        shuffle.shuffle(&mut rng);
        let nu_mix = (0..b).map(|_| rng.random::<f32>()).collect();
        Self { mix, shuffle, nu_mix }
    }

    /// Checks the draws against a batch of `b` rows.
    pub fn check(&self, b: usize) -> Result<()> {
        for (name, got) in [("mix", self.mix.len()), ("shuffle", self.shuffle.len()), ("nu_mix", self.nu_mix.len())] {
            if got != b {
                return Err(LearnError::Config(format!("draws `{name}` has {got} values, the batch needs {b}")));
            }
        }
        let mut seen = vec![false; b];
        for &i in &self.shuffle {
            if i >= b || std::mem::replace(&mut seen[i], true) {
                return Err(LearnError::Config(format!("draws `shuffle` is not a permutation of 0..{b}")));
            }
        }
        Ok(())
    }
}

/// What a checkpoint holds besides the step: the trained networks and their Adam moments.
pub(crate) struct State {
    pub trained: Trained,
    adam_m: Trained,
    adam_v: Trained,
}

impl State {
    /// The state of a fresh learner: `trained`, zero moments.
    pub fn new(trained: Trained) -> Self {
        Self { adam_m: trained.zeros_like(), adam_v: trained.zeros_like(), trained }
    }

    /// Adam steps of the three networks on `g` (cost and value at `critic_lr`, the actor at
    /// `actor_lr`), all from the gradients of the step's start.
    pub fn step(&mut self, g: &Trained, c: &DemodiceConfig, t: u64) {
        let rule = AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: 0.0 };
        let (p, m, v) = (&mut self.trained, &mut self.adam_m, &mut self.adam_v);
        let jobs = [
            (&mut p.cost, &g.cost, &mut m.cost, &mut v.cost, c.critic_lr),
            (&mut p.nu, &g.nu, &mut m.nu, &mut v.nu, c.critic_lr),
            (&mut p.actor, &g.actor, &mut m.actor, &mut v.actor, c.actor_lr),
        ];
        let jobs =
            jobs.into_iter().map(|(p, g, m, v, lr)| TensorJob::from(AdamJob { p, g, m, v, target: None, lr, step: t }));
        adam_polyak_tensors(jobs.collect(), rule);
    }

    pub fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.trained.export("", &mut out);
        self.adam_m.export("adam_m.", &mut out);
        self.adam_v.export("adam_v.", &mut out);
        out
    }

    pub fn import(&self, arrays: &[NamedArray]) -> Result<Self> {
        Ok(Self {
            trained: self.trained.import("", arrays)?,
            adam_m: self.adam_m.import("adam_m.", arrays)?,
            adam_v: self.adam_v.import("adam_v.", arrays)?,
        })
    }
}
