//! CQL's state and the parts both gradient paths share: the trained values (the actor with its
//! log-std scalars, the critics, the duals `log α` and `log α'`), the state a checkpoint holds
//! with its Adam step, the random draws of one update and the names of its statistics.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::CqlConfig;
use crate::error::{LearnError, Result};
use crate::learner::Stats;
use crate::nets::adam::{adam_polyak_tensors, AdamJob, AdamRule, Params, Polyak, TensorJob};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::{adam_fused, NamedArray};
use crate::nets::mlp::find;
use crate::nets::network::{export_groups, import_group, Network};
use crate::nets::noise::standard_normals;

/// CORL's bound of the Lagrange multiplier `α'`.
pub(crate) const ALPHA_PRIME_MAX: f32 = 1e6;

/// The actor: its network (output `2A`: the mean, then the raw log standard deviation) and the
/// trained scalars `[log_std_multiplier, log_std_offset]`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Actor {
    pub net: DeepMlp,
    pub scalars: Vec<f32>,
}

impl Actor {
    pub fn zeros_like(&self) -> Self {
        Self { net: self.net.zeros_like(), scalars: vec![0.0; 2] }
    }

    /// The scalars as an array.
    pub fn scalars(&self) -> [f32; 2] {
        [self.scalars[0], self.scalars[1]]
    }

    fn export(&self, name: &str, out: &mut Vec<NamedArray>) {
        self.net.export(name, out);
        for (k, s) in ["log_std_multiplier", "log_std_offset"].iter().zip(&self.scalars) {
            out.push(NamedArray { name: format!("{name}.{k}"), shape: vec![1], values: vec![*s] });
        }
    }

    fn import(&self, name: &str, arrays: &[NamedArray]) -> Result<Self> {
        let net = self.net.import(name, arrays)?;
        let mut scalars = Vec::new();
        for k in ["log_std_multiplier", "log_std_offset"] {
            scalars.extend_from_slice(find(arrays, &format!("{name}.{k}"), &[1])?);
        }
        Ok(Self { net, scalars })
    }
}

impl Params for Actor {
    fn tensors(&self) -> Vec<&[f32]> {
        let mut t = self.net.tensors();
        t.push(&self.scalars);
        t
    }
    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        let mut t = self.net.tensors_mut();
        t.push(&mut self.scalars);
        t
    }
}

/// Index of `log α` and of `log α'` in [`Trained::duals`].
pub(crate) const LOG_ALPHA: usize = 0;
pub(crate) const LOG_ALPHA_PRIME: usize = 1;
/// Names of the duals in exported tensors.
const DUALS: [&str; 2] = ["log_alpha", "log_alpha_prime"];

/// Everything an update trains, or its gradients, or an Adam moment of it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Trained {
    pub actor: Actor,
    pub critics: [DeepMlp; 2],
    /// `[log α, log α']`.
    pub duals: [f32; 2],
}

impl Trained {
    pub fn zeros_like(&self) -> Self {
        Self {
            actor: self.actor.zeros_like(),
            critics: [self.critics[0].zeros_like(), self.critics[1].zeros_like()],
            duals: [0.0; 2],
        }
    }

    fn export(&self, prefix: &str, out: &mut Vec<NamedArray>) {
        self.actor.export(&format!("{prefix}actor"), out);
        out.extend(export_groups(&[(prefix, &self.critics[..])], &CRITICS));
        for (name, v) in DUALS.iter().zip(self.duals) {
            out.push(NamedArray { name: format!("{prefix}{name}"), shape: vec![1], values: vec![v] });
        }
    }

    fn import(&self, prefix: &str, arrays: &[NamedArray]) -> Result<Self> {
        let actor = self.actor.import(&format!("{prefix}actor"), arrays)?;
        let critics = import_group(prefix, &self.critics, CRITICS, arrays)?;
        let mut duals = [0.0; 2];
        for (d, name) in duals.iter_mut().zip(DUALS) {
            *d = find(arrays, &format!("{prefix}{name}"), &[1])?[0];
        }
        Ok(Self { actor, critics, duals })
    }
}

/// Names of the critics in exported tensors.
const CRITICS: [&str; 2] = ["q1", "q2"];

/// An update's statistics, CORL's `log_dict` values, in the order [`named_stats`] takes them.
pub(crate) const STATS: [&str; 12] = [
    "policy_loss",
    "log_pi",
    "alpha",
    "alpha_loss",
    "qf1_loss",
    "qf2_loss",
    "cql_qf1_diff",
    "cql_qf2_diff",
    "alpha_prime",
    "alpha_prime_loss",
    "average_qf1",
    "average_target_q",
];

/// The statistics `values`, named ([`STATS`]).
pub(crate) fn named_stats(values: [f64; 12]) -> Stats {
    STATS.into_iter().zip(values).collect()
}

/// The random numbers of one update, standard normals unless said (`B` rows, `N =
/// n_actions`, `A` action values per row; sample `i` of row `r` is row `r·N + i`).
#[derive(Clone, Debug, PartialEq)]
pub struct Draws {
    /// `B x A`: the policy's action at `s` (policy and temperature losses).
    pub pi: Vec<f32>,
    /// `B x A` (`B·N x A` with `max_target_backup`): the next action of the TD target.
    pub next: Vec<f32>,
    /// `B·N x A` uniform in `[-1, 1)`: the penalty's random actions.
    pub random: Vec<f32>,
    /// `B·N x A`: the penalty's policy actions at `s`.
    pub current: Vec<f32>,
    /// `B·N x A`: the penalty's policy actions at `s'`.
    pub next_repeat: Vec<f32>,
}

impl Draws {
    /// Step `step`'s draws for a batch of `b` rows of `a`-wide actions (a ChaCha8 stream keyed
    /// by `(seed, step)`).
    pub fn sample(cfg: &CqlConfig, seed: u64, step: u64, b: usize, a: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc91_d4a5_0000_0005);
        rng.set_stream(step);
        let n = cfg.n_actions;
        let mut normals =
            |len: usize| -> Vec<f32> { standard_normals(&mut rng, len).into_iter().map(|z| z as f32).collect() };
        let pi = normals(b * a);
        let next = normals(b * a * if cfg.max_target_backup { n } else { 1 });
        let current = normals(b * n * a);
        let next_repeat = normals(b * n * a);
        let random = (0..b * n * a).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Self { pi, next, random, current, next_repeat }
    }

    /// Checks the widths against a batch of `b` rows, `a`-wide actions under `cfg`.
    pub fn check(&self, cfg: &CqlConfig, b: usize, a: usize) -> Result<()> {
        let n = cfg.n_actions;
        let next = b * a * if cfg.max_target_backup { n } else { 1 };
        let want = [("pi", self.pi.len(), b * a), ("next", self.next.len(), next)];
        let more = [("random", &self.random), ("current", &self.current), ("next_repeat", &self.next_repeat)];
        for (name, got, want) in want.into_iter().chain(more.map(|(name, v)| (name, v.len(), b * n * a))) {
            if got != want {
                return Err(LearnError::Config(format!("draws `{name}` has {got} values, the batch needs {want}")));
            }
        }
        Ok(())
    }
}

/// What a checkpoint holds besides the step: the trained values, the target critics and the
/// Adam moments.
pub(crate) struct State {
    pub trained: Trained,
    pub targets: [DeepMlp; 2],
    adam_m: Trained,
    adam_v: Trained,
}

impl State {
    /// The state of a fresh learner: `trained`, its critics copied as the targets, zero moments.
    pub fn new(trained: Trained) -> Self {
        Self { targets: trained.critics.clone(), adam_m: trained.zeros_like(), adam_v: trained.zeros_like(), trained }
    }

    /// Adam steps of every trained value on `g` (the duals only when tuned), then the target
    /// critics' Polyak step when `t` is one of its steps.
    pub fn step(&mut self, g: &Trained, c: &CqlConfig, t: u64) {
        let rule = AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: c.tau };
        let (p, m, v) = (&mut self.trained, &mut self.adam_m, &mut self.adam_v);
        let duals = [(LOG_ALPHA, c.auto_entropy, c.actor_lr), (LOG_ALPHA_PRIME, c.lagrange, c.critic_lr)];
        for (k, on, lr) in duals {
            if on {
                let (p, m, v) = (&mut p.duals[k..=k], &mut m.duals[k..=k], &mut v.duals[k..=k]);
                adam_fused(p, &g.duals[k..=k], m, v, &[lr], 1, t, rule.beta1, rule.beta2, rule.eps);
            }
        }
        let polyak = (t % c.target_update_period == 0).then_some(Polyak::After);
        let actor = AdamJob {
            p: &mut p.actor,
            g: &g.actor,
            m: &mut m.actor,
            v: &mut v.actor,
            target: None,
            lr: c.actor_lr,
            step: t,
        };
        let mut jobs = vec![TensorJob::from(actor)];
        let ([p1, p2], [m1, m2], [v1, v2]) = (&mut p.critics, &mut m.critics, &mut v.critics);
        let ([g1, g2], [t1, t2]) = (&g.critics, &mut self.targets);
        for (p, g, m, v, target) in [(p1, g1, m1, v1, t1), (p2, g2, m2, v2, t2)] {
            let target = polyak.map(|o| (target, o));
            jobs.push(TensorJob::from(AdamJob { p, g, m, v, target, lr: c.critic_lr, step: t }));
        }
        adam_polyak_tensors(jobs, rule);
    }

    pub fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.trained.export("", &mut out);
        out.extend(export_groups(&[("target_", &self.targets[..])], &CRITICS));
        self.adam_m.export("adam_m.", &mut out);
        self.adam_v.export("adam_v.", &mut out);
        out
    }

    pub fn import(&self, arrays: &[NamedArray]) -> Result<Self> {
        Ok(Self {
            trained: self.trained.import("", arrays)?,
            targets: import_group("target_", &self.targets, CRITICS, arrays)?,
            adam_m: self.adam_m.import("adam_m.", arrays)?,
            adam_v: self.adam_v.import("adam_v.", arrays)?,
        })
    }
}
