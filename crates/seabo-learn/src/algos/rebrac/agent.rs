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
//! The state, the update's skeleton (the smoothing noise of step `t` from the same `(seed,
//! t)`-keyed stream as TD3+BC's, Adam and Polyak), checkpoints and acting are the shared
//! actor-critic base's ([`crate::algos::actor_critic`]); the gradients come from
//! [`super::fused`] (hand-written, CPU) or [`super::reference`] (burn's autodiff).

use rand_chacha::ChaCha8Rng;

use super::config::RebracConfig;
use super::fused;
#[cfg(feature = "burn-reference")]
use super::reference;
use crate::algos::actor_critic::{ActorCritic, ActorSchedule, Hyper, Td3Style};
use crate::error::{LearnError, Result};
use crate::learner::LearnerCore;
use crate::nets::adam::{AdamRule, Polyak};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::Batch;

/// ReBRAC learner state: the shared actor-critic state (actor, two critics, their targets,
/// Adam moments and the step count) and the fused path's buffers.
pub struct RebracAgent {
    pub(crate) cfg: RebracConfig,
    pub(crate) base: ActorCritic<DeepMlp>,
    pub(crate) ws: fused::Workspace,
}

impl RebracAgent {
    /// A freshly initialised learner (CORL's initialisation from `seed`; the targets are
    /// copies). `seed` also keys the target policy noise, so a resumed run must be built with
    /// the seed of the original before [`crate::learner::Learner::import`].
    pub fn new(cfg: RebracConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x7eb7_ac00_0000_0003)?;
        let h = cfg.hidden_size;
        let actor = DeepMlp::init(&mut rng, [obs_dim, h, action_dim, cfg.actor_layers], cfg.actor_layernorm, 1e-3);
        let critic = |rng: &mut ChaCha8Rng| {
            DeepMlp::init(rng, [obs_dim + action_dim, h, 1, cfg.critic_layers], cfg.critic_layernorm, 3e-3)
        };
        let q1 = critic(&mut rng);
        let q2 = critic(&mut rng);
        let ws = fused::Workspace::new(&actor, &q1);
        Ok(Self { base: ActorCritic::new([actor, q1, q2], core, seed, device), ws, cfg })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &RebracConfig {
        &self.cfg
    }
}

impl Td3Style for RebracAgent {
    type Net = DeepMlp;
    /// `bc_penalty`: mean `Σ (π(s) - a)²`.
    const ACTOR_STATS: [&'static str; 3] = ["actor_loss", "bc_penalty", "lambda"];

    fn base(&self) -> &ActorCritic<DeepMlp> {
        &self.base
    }

    fn parts(&mut self) -> (&mut ActorCritic<DeepMlp>, &[DeepMlp; 2], &DeepMlp) {
        (&mut self.base, &self.ws.critic_grads, &self.ws.actor_grads)
    }

    /// The actor and the targets on the first step and every `policy_delay`-th after it, the
    /// actor's Adam at its own step count, its target towards the actor before the step.
    fn hyper(&self) -> Hyper {
        let c = &self.cfg;
        let rule = AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: c.tau };
        let schedule = ActorSchedule { delay: c.policy_delay, offset: 1, target: Polyak::Before };
        Hyper {
            noise: (c.policy_noise, c.noise_clip),
            lr: (c.critic_lr, c.actor_lr),
            rule,
            schedule,
            backend: c.backend,
        }
    }

    /// The batch must carry each row's next action (the critic target's penalty).
    fn check(&self, batch: &Batch) -> Result<()> {
        if batch.next_actions.len() != batch.actions.len() {
            return Err(LearnError::Dataset(format!(
                "ReBRAC needs the next action of each of the batch's {} rows, got {} values",
                batch.size,
                batch.next_actions.len()
            )));
        }
        Ok(())
    }

    fn fused_critic(&mut self, batch: &Batch, noise: &[f32]) -> [f64; 2] {
        fused::critic_gradients(&self.cfg, &self.base.nets, &self.base.targets, batch, noise, &mut self.ws)
    }

    #[cfg(feature = "burn-reference")]
    fn burn_critic(&self, batch: &Batch, noise: &[f32]) -> Result<([DeepMlp; 2], [f64; 2])> {
        let (nets, targets) = (&self.base.nets, &self.base.targets);
        reference::critic_gradients(&self.cfg, &self.base.device, nets, targets, batch, noise)
    }

    fn fused_actor(&mut self, batch: &Batch) -> [f64; 3] {
        fused::actor_gradients(&self.cfg, &self.base.nets, batch, &mut self.ws)
    }

    #[cfg(feature = "burn-reference")]
    fn burn_actor(&self, batch: &Batch) -> Result<(DeepMlp, [f64; 3])> {
        reference::actor_gradients(&self.cfg, &self.base.device, &self.base.nets, batch)
    }
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests;
