//! Conservative Q-Learning (Kumar et al., 2020, *Conservative Q-Learning for Offline
//! Reinforcement Learning*), CQL(H) on SAC, as CORL's `algorithms/offline/cql.py` runs it (after
//! the CQL authors' `young-geng/CQL`).
//!
//! One update, step `t` (from 1), every forward pass at the parameters the step starts from:
//! 1. actor: `a, log π(a|s)` from the `tanh`-Gaussian policy ([`super::policy`]); the entropy
//!    temperature `α = m · exp(log α)` and its loss `-mean(log α · (log π + H̄))`; the policy
//!    loss `mean(α log π - min(Q1, Q2)(s, a))`;
//! 2. critics: the TD target `y = r + γ (1 - d) min(Q1', Q2')(s', a')` (the best of
//!    `n_actions` next actions with `max_target_backup`; `- α log π(a'|s')` with
//!    `backup_entropy`), and per critic `mean (Q(s, a) - y)²` plus the conservative penalty
//!    `w · mean clamp(T logsumexp(Q(s, aᵢ) / T) - Q(s, a))` over `n_actions` uniform actions,
//!    `n_actions` policy actions at `s` and as many at `s'` (each Q less its sample's log
//!    density with `importance_sample`), `w = cql_alpha`, or `α' cql_alpha` with `lagrange`,
//!    whose `α' = exp(log α')` descends `-(w (diff₁ - gap) + w (diff₂ - gap)) / 2`;
//! 3. Adam steps of `log α`, `log α'`, the actor (its log-std scalars included) and the
//!    critics, then, every `target_update_period` steps, the target critics' Polyak step.
//!
//! The random numbers of step `t` ([`Draws`]) come from a ChaCha8 stream keyed by `(seed, t)`,
//! so a resumed run draws what an uninterrupted one does. The gradients come from
//! [`super::fused`] (hand-written, CPU) or [`super::reference`] (burn's autodiff).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::CqlConfig;
use super::fused;
#[cfg(feature = "burn-reference")]
use super::reference;
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{Learner, LearnerCore, Stats};
use crate::nets::adam::{adam_polyak_tensors, AdamJob, AdamRule, Params, Polyak, TensorJob};
use crate::nets::deep_mlp::{forward, Acts, DeepMlp};
use crate::nets::host::{adam_fused, flush_subnormals, Batch, Mat, NamedArray};
use crate::nets::input::{act_input, check_batch};
use crate::nets::mlp::find;
use crate::nets::network::{export_groups, import_group, Network};
use crate::nets::noise::standard_normals;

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

/// CQL learner state: the trained values, the target critics, Adam moments, the step count and
/// the fused path's buffers.
pub struct CqlAgent {
    pub(crate) cfg: CqlConfig,
    pub(crate) core: LearnerCore,
    /// The seed of the initialisation and of every update's draws.
    pub(crate) seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    pub(crate) device: Device,
    pub(crate) state: State,
    pub(crate) ws: fused::Workspace,
}

/// What a checkpoint holds besides the step: the trained values, the target critics and the
/// Adam moments.
pub(crate) struct State {
    pub trained: Trained,
    pub targets: [DeepMlp; 2],
    adam_m: Trained,
    adam_v: Trained,
}

impl CqlAgent {
    /// A freshly initialised learner (CORL's initialisation from `seed`; the targets are
    /// copies). `seed` also keys every update's draws, so a resumed run must be built with the
    /// seed of the original before [`Learner::import`].
    pub fn new(cfg: CqlConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0xc91_0000_0000_0004)?;
        let (h, o, a) = (cfg.hidden_size, obs_dim, action_dim);
        let net = super::init::actor(&mut rng, [o, h, 2 * a, cfg.actor_layers]);
        let actor = Actor { net, scalars: vec![cfg.log_std_multiplier as f32, cfg.log_std_offset as f32] };
        let critics = [0, 1].map(|_| super::init::critic(&mut rng, [o + a, h, 1, cfg.critic_layers]));
        // CORL's `Scalar(0.0)` and `Scalar(1.0)`.
        let trained = Trained { actor, critics, duals: [0.0, 1.0] };
        let ws = fused::Workspace::new(&trained);
        let state = State {
            targets: trained.critics.clone(),
            adam_m: trained.zeros_like(),
            adam_v: trained.zeros_like(),
            trained,
        };
        Ok(Self { state, ws, cfg, core, seed, device })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &CqlConfig {
        &self.cfg
    }

    /// One update on `batch` with the given draws (instead of step `t`'s own): what
    /// [`Learner::update`] does after drawing them.
    pub fn update_with(&mut self, batch: &Batch, draws: &Draws) -> Result<Stats> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        check_batch(batch, o, a)?;
        draws.check(&self.cfg, batch.size, a)?;
        let t = self.core.step + 1;
        let stats = flush_subnormals(|| self.gradients(batch, draws))?;
        self.state.step(&self.ws.grads, &self.cfg, t);
        self.core.step = t;
        let loss = stats.iter().filter(|(k, _)| k.ends_with("_loss")).map(|(_, v)| v).sum::<f64>();
        if !loss.is_finite() {
            return Err(LearnError::Dataset(format!(
                "training diverged at step {t}: {stats:?} (check the reward scale and learning rates)"
            )));
        }
        Ok(stats)
    }

    /// Step `t`'s gradients into `self.ws.grads`, and its statistics.
    fn gradients(&mut self, batch: &Batch, draws: &Draws) -> Result<Stats> {
        match self.cfg.backend {
            GradientBackend::Fused => Ok(fused::gradients(&self.cfg, &self.state, batch, draws, &mut self.ws)),
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, stats) = reference::gradients(&self.cfg, &self.device, &self.state, batch, draws)?;
                self.ws.grads = g;
                Ok(stats)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }
}

impl State {
    /// Adam steps of every trained value on `g` (the duals only when tuned), then the target
    /// critics' Polyak step when `t` is one of its steps.
    fn step(&mut self, g: &Trained, c: &CqlConfig, t: u64) {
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

    fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.trained.export("", &mut out);
        out.extend(export_groups(&[("target_", &self.targets[..])], &CRITICS));
        self.adam_m.export("adam_m.", &mut out);
        self.adam_v.export("adam_v.", &mut out);
        out
    }

    fn import(&self, arrays: &[NamedArray]) -> Result<Self> {
        Ok(Self {
            trained: self.trained.import("", arrays)?,
            targets: import_group("target_", &self.targets, CRITICS, arrays)?,
            adam_m: self.adam_m.import("adam_m.", arrays)?,
            adam_v: self.adam_v.import("adam_v.", arrays)?,
        })
    }
}

impl Learner for CqlAgent {
    /// One step (see the module doc), with step `t`'s own [`Draws`]. Statistics: [`STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let draws = Draws::sample(&self.cfg, self.seed, self.core.step + 1, batch.size, self.core.action_dim);
        self.update_with(batch, &draws)
    }

    /// `tanh` of the policy's mean.
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        let x = act_input(&self.core.obs_norm, observations, o)?;
        let mut acts = Acts::default();
        forward(&self.state.trained.actor.net, Mat::row_major(&x, x.len() / o, o), &mut acts);
        Ok(acts.out.chunks_exact(2 * a).flat_map(|row| row[..a].iter().map(|m| m.tanh() as f64)).collect())
    }

    /// `actor.*` (its log-std scalars `actor.log_std_multiplier`, `actor.log_std_offset`
    /// included), `q1.*`, `q2.*`, `log_alpha`, `log_alpha_prime`, `target_q1.*`, `target_q2.*`,
    /// and `adam_m.*`, `adam_v.*` of each trained value.
    fn export(&self) -> Vec<NamedArray> {
        self.state.export()
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        self.state = self.state.import(arrays)?;
        self.core.step = step;
        Ok(())
    }

    fn core(&self) -> &LearnerCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut LearnerCore {
        &mut self.core
    }
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests;
