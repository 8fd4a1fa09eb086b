//! ReBRAC (Tarasov et al., 2023, *Revisiting the Minimalist Approach to Offline Reinforcement
//! Learning*) as CORL's `algorithms/offline/rebrac.py` (the authors' code) runs it: TD3+BC with
//! a deterministic `tanh` actor and two critics of 3 hidden layers of 256 units, LayerNorm
//! after each hidden ReLU of the critics, and behaviour-cloning penalties in both losses.
//!
//! One update, step `t` (from 1; CORL's `i % policy_freq == 0` with `i = t - 1`):
//! 1. critics: `a' = clamp(π_target(s') + clamp(σ ε, -c, c), -1, 1)`,
//!    `y = r + γ (1 - d) (min(Q1_target, Q2_target)(s', a') - β_critic Σ (a' - a_next)²)`
//!    with `a_next` the dataset's next action, loss `Σ_k mean (Q_k(s, a) - y)²`, Adam (step
//!    `t`);
//! 2. when `(t - 1) % policy_delay == 0`, with the critics just updated: the actor loss
//!    `mean(β_actor Σ (π(s) - a)² - λ min(Q1, Q2)(s, π(s)))` with `λ = 1 / mean |min Q|`
//!    (detached; `normalize_q`), Adam (its own step count); then the Polyak updates: the actor
//!    target towards the actor *before* this step (`optax.incremental_update(actor.params,
//!    ...)` reads the pre-update parameters), the critic targets towards the updated critics.
//!
//! The smoothing noise of step `t` comes from the same `(seed, t)`-keyed stream as TD3+BC's, so
//! a resumed run draws what an uninterrupted one does. Gradients come from [`super::fused`]
//! (hand-written, CPU) or [`super::reference`] (burn's autodiff); Adam and Polyak are shared
//! host code.

use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::RebracConfig;
use super::deep_mlp::DeepMlp;
use super::fused;
use super::nets::{ACTOR, NAMES, Q1, Q2};
use super::reference;
use crate::backend::GradientBackend;
use crate::error::{LearnError, Result};
use crate::learner::{Learner, Stats};
use crate::nets::adam::{adam_polyak, AdamJob, AdamRule, Polyak};
use crate::nets::host::{flush_subnormals, Batch, NamedArray, ObsNorm};
use crate::nets::input::{act_input, check_batch};
use crate::nets::noise::target_noise;

/// ReBRAC learner state: actor, two critics, their targets, Adam moments and the step count.
pub struct RebracAgent {
    cfg: RebracConfig,
    obs_dim: usize,
    action_dim: usize,
    seed: u64,
    step: u64,
    device: Device,
    /// Actor, Q1, Q2.
    pub(crate) nets: [DeepMlp; 3],
    pub(crate) targets: [DeepMlp; 3],
    adam_m: [DeepMlp; 3],
    adam_v: [DeepMlp; 3],
    obs_norm: ObsNorm,
    /// `[actor loss, bc penalty, λ]` of the latest actor update.
    last_actor: [f64; 3],
    ws: fused::Workspace,
    /// The burn path's gradients (the fused path keeps its own in `ws`).
    critic_grads: [DeepMlp; 2],
    actor_grads: DeepMlp,
}

impl RebracAgent {
    /// A freshly initialised learner (CORL's initialisation from `seed`; the targets are
    /// copies). `seed` also keys the target policy noise, so a resumed run must be built with
    /// the seed of the original before [`Learner::import`].
    pub fn new(cfg: RebracConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if obs_dim == 0 || action_dim == 0 {
            return Err(LearnError::Config(format!(
                "obs_dim and action_dim must be positive, got {obs_dim} and {action_dim}"
            )));
        }
        let device = cfg.backend.device()?;
        let h = cfg.hidden_size;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7eb7_ac00_0000_0003);
        let actor = DeepMlp::init(&mut rng, [obs_dim, h, action_dim, cfg.actor_layers], cfg.actor_layernorm, 1e-3);
        let critic = |rng: &mut ChaCha8Rng| {
            DeepMlp::init(rng, [obs_dim + action_dim, h, 1, cfg.critic_layers], cfg.critic_layernorm, 3e-3)
        };
        let q1 = critic(&mut rng);
        let q2 = critic(&mut rng);
        let nets = [actor, q1, q2];
        let zeros = || [0, 1, 2].map(|k| nets[k].zeros_like());
        Ok(Self {
            obs_dim,
            action_dim,
            seed,
            step: 0,
            device,
            targets: nets.clone(),
            adam_m: zeros(),
            adam_v: zeros(),
            critic_grads: [nets[Q1].zeros_like(), nets[Q2].zeros_like()],
            actor_grads: nets[ACTOR].zeros_like(),
            ws: fused::Workspace::new(&nets[ACTOR], &nets[Q1]),
            nets,
            obs_norm: ObsNorm::default(),
            last_actor: [0.0; 3],
            cfg,
        })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &RebracConfig {
        &self.cfg
    }

    /// The critics' gradients into `self.ws` (fused) or `self.critic_grads` (burn), and
    /// `[critic loss, mean min Q]`.
    fn critic_gradients(&mut self, batch: &Batch, noise: &[f32]) -> Result<[f64; 2]> {
        let (cfg, nets, targets) = (&self.cfg, &self.nets, &self.targets);
        match cfg.backend {
            GradientBackend::Fused => Ok(fused::critic_gradients(cfg, nets, targets, batch, noise, &mut self.ws)),
            _ => {
                let (g, s) = reference::critic_gradients(cfg, &self.device, nets, targets, batch, noise)?;
                self.critic_grads = g;
                Ok(s)
            }
        }
    }

    /// The actor's gradient (at the current critics) into `self.ws` or `self.actor_grads`, and
    /// `[actor loss, bc penalty, λ]`.
    fn actor_gradients(&mut self, batch: &Batch) -> Result<[f64; 3]> {
        match self.cfg.backend {
            GradientBackend::Fused => Ok(fused::actor_gradients(&self.cfg, &self.nets, batch, &mut self.ws)),
            _ => {
                let (g, s) = reference::actor_gradients(&self.cfg, &self.device, &self.nets, batch)?;
                self.actor_grads = g;
                Ok(s)
            }
        }
    }

    fn rule(&self) -> AdamRule {
        AdamRule { beta1: self.cfg.adam_beta1, beta2: self.cfg.adam_beta2, eps: self.cfg.adam_eps, tau: self.cfg.tau }
    }
}

impl Learner for RebracAgent {
    /// One ReBRAC step (see the module doc). Statistics: `critic_loss`, `q_mean` (mean
    /// `min Q(s, a)` before the step), and of the latest actor update: `actor_loss`,
    /// `bc_penalty` (mean `Σ (π(s) - a)²`), `lambda`.
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        check_batch(batch, self.obs_dim, self.action_dim)?;
        if batch.next_actions.len() != batch.actions.len() {
            return Err(LearnError::Dataset(format!(
                "ReBRAC needs the next action of each of the batch's {} rows, got {} values",
                batch.size,
                batch.next_actions.len()
            )));
        }
        let t = self.step + 1;
        let noise =
            target_noise(self.seed, t, batch.size * self.action_dim, self.cfg.policy_noise, self.cfg.noise_clip);
        let [critic_loss, q_mean] = flush_subnormals(|| self.critic_gradients(batch, &noise))?;
        let actor_step = (t - 1) % self.cfg.policy_delay == 0;
        let rule = self.rule();
        let fused = self.cfg.backend == GradientBackend::Fused;
        {
            let [_, n1, n2] = &mut self.nets;
            let [_, t1, t2] = &mut self.targets;
            let [_, m1, m2] = &mut self.adam_m;
            let [_, v1, v2] = &mut self.adam_v;
            let [g1, g2] = if fused { &self.ws.critic_grads } else { &self.critic_grads };
            let (lr, after) = (self.cfg.critic_lr, |t| actor_step.then_some((t, Polyak::After)));
            let jobs = vec![
                AdamJob { p: n1, g: g1, m: m1, v: v1, target: after(t1), lr, step: t },
                AdamJob { p: n2, g: g2, m: m2, v: v2, target: after(t2), lr, step: t },
            ];
            adam_polyak(jobs, rule);
        }
        if actor_step {
            self.last_actor = flush_subnormals(|| self.actor_gradients(batch))?;
            let g = if fused { &self.ws.actor_grads } else { &self.actor_grads };
            let job = AdamJob {
                p: &mut self.nets[ACTOR],
                g,
                m: &mut self.adam_m[ACTOR],
                v: &mut self.adam_v[ACTOR],
                target: Some((&mut self.targets[ACTOR], Polyak::Before)),
                lr: self.cfg.actor_lr,
                step: (t - 1) / self.cfg.policy_delay + 1,
            };
            adam_polyak(vec![job], rule);
        }
        self.step = t;
        let [actor_loss, bc_penalty, lambda] = self.last_actor;
        if !critic_loss.is_finite() || !actor_loss.is_finite() {
            return Err(LearnError::Dataset(format!(
                "training diverged at step {t}: critic loss {critic_loss}, actor loss {actor_loss} \
                 (check the reward scale and learning rates)"
            )));
        }
        Ok(vec![
            ("critic_loss", critic_loss),
            ("q_mean", q_mean),
            ("actor_loss", actor_loss),
            ("bc_penalty", bc_penalty),
            ("lambda", lambda),
        ])
    }

    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let x = act_input(&self.obs_norm, observations, self.obs_dim)?;
        Ok(self.nets[ACTOR].act(&x).into_iter().map(f64::from).collect())
    }

    /// `actor`, `q1`, `q2`, `target_*` of each, `adam_m.*` and `adam_v.*` of each online
    /// network (see [`DeepMlp::export`] for the layers' names).
    fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        for (prefix, group) in
            [("", &self.nets), ("target_", &self.targets), ("adam_m.", &self.adam_m), ("adam_v.", &self.adam_v)]
        {
            for (k, name) in NAMES.iter().enumerate() {
                group[k].export(&format!("{prefix}{name}"), &mut out);
            }
        }
        out
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let read = |prefix: &str, group: &[DeepMlp; 3]| -> Result<[DeepMlp; 3]> {
            let [a, b, c] = [0, 1, 2].map(|k| group[k].import(&format!("{prefix}{}", NAMES[k]), arrays));
            Ok([a?, b?, c?])
        };
        let nets = read("", &self.nets)?;
        let targets = read("target_", &self.targets)?;
        let m = read("adam_m.", &self.adam_m)?;
        let v = read("adam_v.", &self.adam_v)?;
        (self.nets, self.targets, self.adam_m, self.adam_v) = (nets, targets, m, v);
        self.step = step;
        // The latest actor statistics are not part of the state; they return at the next
        // actor update.
        self.last_actor = [0.0; 3];
        Ok(())
    }

    fn step(&self) -> u64 {
        self.step
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_dim(&self) -> usize {
        self.action_dim
    }
    fn obs_norm(&self) -> &ObsNorm {
        &self.obs_norm
    }
    fn set_obs_norm(&mut self, norm: ObsNorm) {
        self.obs_norm = norm;
    }
}

#[cfg(test)]
mod tests;
