//! TD3+BC (Fujimoto & Gu, 2021, *A Minimalist Approach to Offline Reinforcement Learning*) as
//! its authors ran it (`sfujim/TD3_BC`, `TD3_BC.py`): a deterministic `tanh` actor and twin
//! critics (256-256 ReLU MLPs), target policy smoothing, delayed actor and target updates, and
//! the actor loss `-λ · mean Q1(s, π(s)) + mean (π(s) - a)²` with `λ = α / mean |Q1(s, π(s))|`
//! (detached).
//!
//! One update, step `t` (counted from 1, as the authors' `total_it`):
//! 1. critics: `a' = clamp(π_target(s') + clamp(σ ε, -c, c), -1, 1)`,
//!    `y = r + γ (1 - d) min(Q1_target, Q2_target)(s', a')`, loss
//!    `mean (Q1(s, a) - y)² + mean (Q2(s, a) - y)²`, Adam (step `t`);
//! 2. every `policy_delay`-th step, with the critics just updated: the actor loss above, Adam
//!    (its own step count `t / policy_delay`), then the Polyak update of all three targets.
//!
//! The state, the update's skeleton (the smoothing noise `ε` of step `t` keyed by `(seed, t)`,
//! Adam and Polyak), checkpoints and acting are the shared actor-critic base's
//! ([`crate::algos::actor_critic`]); this module supplies the losses' gradients, from one of two
//! implementations ([`crate::backend::GradientBackend`]): the hand-written CPU kernels of [`super::fused`]
//! (critics in parallel, the actor's batch split into row chunks), or burn's autodiff (on its
//! `flex` CPU backend, or a GPU with a cargo feature). The tests check both gradients element
//! by element.

#[cfg(feature = "burn-reference")]
use burn::tensor::Tensor;

use super::config::Td3BcConfig;
use super::fused;
#[cfg(feature = "burn-reference")]
use crate::algos::actor_critic::{twin_critic_loss, Q2};
use crate::algos::actor_critic::{ActorCritic, ActorSchedule, Hyper, Td3Style, ACTOR, Q1};
use crate::error::Result;
use crate::learner::{Exploration, LearnerCore, OnlinePhase};
#[cfg(feature = "burn-reference")]
use crate::nets::actor::burn_actor_gradients;
use crate::nets::actor::{actor_gradients, Td3Term};
use crate::nets::adam::{AdamRule, Polyak};
#[cfg(feature = "burn-reference")]
use crate::nets::burn::{burn_grads, burn_mlp, burn_net, matrix, to_host};
use crate::nets::host::Batch;
use crate::nets::mlp::Mlp;

/// TD3+BC learner state: the shared actor-critic state (actor, twin critics, their targets,
/// Adam moments and the step count), the fused path's buffers and the online phase.
pub struct Td3BcAgent {
    pub(crate) cfg: Td3BcConfig,
    pub(crate) base: ActorCritic<Mlp>,
    pub(crate) ws: fused::Workspace,
    /// The online phase of fine-tuning, once it has begun.
    pub(crate) online: Option<OnlinePhase>,
}

impl Td3BcAgent {
    /// A freshly initialised learner (PyTorch's default `Linear` initialisation from `seed`;
    /// the targets are copies). `seed` also keys the target policy noise, so a resumed run must
    /// be built with the seed of the original before [`crate::learner::Learner::import`].
    pub fn new(cfg: Td3BcConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x7d3b_c1a1_71a1_0002)?;
        let h = cfg.hidden_size;
        let actor = Mlp::init(&mut rng, obs_dim, h, action_dim);
        let q1 = Mlp::init(&mut rng, obs_dim + action_dim, h, 1);
        let q2 = Mlp::init(&mut rng, obs_dim + action_dim, h, 1);
        let ws = fused::Workspace::new(&actor, &q1);
        Ok(Self { base: ActorCritic::new([actor, q1, q2], core, seed, device), ws, online: None, cfg })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &Td3BcConfig {
        &self.cfg
    }

    /// The seed of the initialisation and of the target policy noise.
    pub fn seed(&self) -> u64 {
        self.base.seed
    }
}

/// TD3+BC's critic term of the actor loss at `base`'s Q1, with the behaviour cloning weight of
/// the update being computed (step `base.core.step + 1`) in the online phase `online`.
fn td3_term<'a>(cfg: &Td3BcConfig, base: &'a ActorCritic<Mlp>, online: Option<OnlinePhase>) -> Td3Term<'a> {
    let bc_weight = online.map_or(1.0, |p| p.bc_weight(base.core.step));
    Td3Term { q1: &base.nets[Q1], alpha: cfg.alpha, bc_weight }
}

impl Td3Style for Td3BcAgent {
    type Net = Mlp;
    const ACTOR_STATS: [&'static str; 3] = ["actor_loss", "bc_loss", "lambda"];

    fn base(&self) -> &ActorCritic<Mlp> {
        &self.base
    }

    fn parts(&mut self) -> (&mut ActorCritic<Mlp>, &[Mlp; 2], &Mlp) {
        (&mut self.base, &self.ws.critic_grads, &self.ws.actor.grads)
    }

    /// The actor and the targets every `policy_delay`-th step (the authors' `total_it %
    /// policy_freq == 0`), the actor's Adam at its own step count `t / policy_delay`, the
    /// targets towards the updated networks.
    fn hyper(&self) -> Hyper {
        let c = &self.cfg;
        let rule = AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: c.tau };
        let schedule = ActorSchedule { delay: c.policy_delay, offset: 0, target: Polyak::After };
        Hyper {
            noise: (c.policy_noise, c.noise_clip),
            lr: (c.critic_lr, c.actor_lr),
            rule,
            schedule,
            backend: c.backend,
        }
    }

    fn fused_critic(&mut self, batch: &Batch, noise: &[f32]) -> [f64; 2] {
        fused::critic_gradients(&self.cfg, &self.base.nets, &self.base.targets, batch, noise, &mut self.ws)
    }

    /// [`Td3Style::fused_critic`] by burn's autodiff.
    #[cfg(feature = "burn-reference")]
    fn burn_critic(&self, batch: &Batch, noise: &[f32]) -> Result<([Mlp; 2], [f64; 2])> {
        let (b, o, a) = (batch.size, self.base.core.obs_dim, self.base.core.action_dim);
        let (dev, nets, targets) = (&self.base.device, &self.base.nets, &self.base.targets);
        let s = matrix(&batch.observations, b, o, dev);
        let s2 = matrix(&batch.next_observations, b, o, dev);
        let actions = matrix(&batch.actions, b, a, dev);
        let col = |v: &[f32]| matrix(v, b, 1, dev);
        // The target, without autodiff.
        let next_pi = burn_mlp(&burn_net(&targets[ACTOR], dev), s2.clone()).tanh();
        let next_a = (next_pi + matrix(noise, b, a, dev)).clamp(-1.0, 1.0);
        let xn = Tensor::cat(vec![s2, next_a], 1);
        let tq1 = burn_mlp(&burn_net(&targets[Q1], dev), xn.clone());
        let tq2 = burn_mlp(&burn_net(&targets[Q2], dev), xn);
        let y = col(&batch.rewards) + col(&batch.not_done) * tq1.min_pair(tq2).mul_scalar(self.cfg.discount);

        let x = Tensor::cat(vec![s, actions], 1);
        let p1 = burn_net(&nets[Q1], dev).map(|p| p.autodiff().require_grad());
        let p2 = burn_net(&nets[Q2], dev).map(|p| p.autodiff().require_grad());
        let q1 = burn_mlp(&p1, x.clone());
        let q2 = burn_mlp(&p2, x);
        let loss = twin_critic_loss(q1.clone(), q2, y);
        let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), q1.detach().inner().mean()], 0))?;
        let mut grads = loss.backward();
        let g1 = burn_grads(&p1, &mut grads, &nets[Q1])?;
        let g2 = burn_grads(&p2, &mut grads, &nets[Q2])?;
        Ok(([g1, g2], [stats[0] as f64, stats[1] as f64]))
    }

    /// The actor's gradient at the current critic and `[actor loss, bc loss, λ]`.
    fn fused_actor(&mut self, batch: &Batch) -> [f64; 3] {
        let critic = td3_term(&self.cfg, &self.base, self.online);
        actor_gradients(&self.base.nets[ACTOR], Some(critic), batch, &mut self.ws.actor)
    }

    #[cfg(feature = "burn-reference")]
    fn burn_actor(&self, batch: &Batch) -> Result<(Mlp, [f64; 3])> {
        let critic = td3_term(&self.cfg, &self.base, self.online);
        burn_actor_gradients(&self.base.device, &self.base.nets[ACTOR], Some(critic), batch)
    }

    /// The same update online; the behaviour cloning term's weight kept at 1 (d3rlpy's
    /// `fit_online` of `TD3PlusBC`) or, with `phase.bc_decay`, decayed linearly to 0 over the
    /// online steps (Beeson & Montana, 2022, *Improving TD3-BC: Relaxed Policy Constraint for
    /// Offline Learning and Stable Online Fine-Tuning*, which lower the BC term's influence
    /// once training has begun).
    fn online_phase(&mut self) -> Option<&mut Option<OnlinePhase>> {
        Some(&mut self.online)
    }

    /// TD3's exploration (`sfujim/TD3`, `main.py`): Gaussian noise of std 0.1 (`expl_noise`)
    /// times the action range, unclipped.
    fn online_exploration(&self) -> Option<Exploration> {
        Some(Exploration { std: vec![0.1; self.base.core.action_dim], clip: f64::INFINITY })
    }
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests;
