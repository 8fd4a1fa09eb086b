//! TD7 (Fujimoto et al., 2023, *For SALE: State-Action Representation Learning for Deep
//! Reinforcement Learning*) in its offline form, as its authors' `TD7.py` (`sfujim/TD7`) trains
//! it with `--offline`: TD3 with SALE embeddings, LAP, a behaviour cloning term and value
//! clipping (policy checkpoints are off offline, as in the authors' `main.py`).
//!
//! The networks: an encoder with a state part `z_s = AvgL1Norm(f(s))` and a state-action part
//! `z_sa = g([z_s, a])` (ELU, 3 layers each), an actor `π(s) = tanh(...)` whose second layer
//! reads `[AvgL1Norm(l₀(s)), z_s]` (ReLU), twin critics whose second layer reads
//! `[AvgL1Norm(l₀([s, a])), z_sa, z_s]` (ELU), `AvgL1Norm(x) = x / max(mean |x|, 1e-8)`. The
//! update reads two older copies of the encoder, the fixed one (`z` of the critics and the
//! actor) and its target (`z` of the critics' targets), and the target actor and critics.
//!
//! One update, step `t` (from 1), as the authors' `train`:
//! 1. encoder: `mean (z_sa(z_s(s), a) - z_s(s'))²` (the target `z_s(s')` held fixed), Adam;
//! 2. critics: `a' = clamp(π'(s') + clamp(σ ε, -c, c), -1, 1)`, `y = r + γ (1 - d)
//!    clamp(min Q'(s', a'), min_target, max_target)` (`Q'` and `π'` read the fixed encoder's
//!    target); the loss `mean_rows Σ_k huber(|Q_k(s, a) - y|)` with LAP's `huber(x) = x²/2`
//!    below `min_priority`, `min_priority · x` above; Adam; each row's priority `max(max_k |Q_k
//!    - y|, min_priority)^α` for the sampler ([`Learner::priorities`]);
//! 3. every `policy_freq`-th step, at the critics just updated: the actor's loss `-mean Q(s,
//!    π(s)) + λ · mean |Q| · mean (π(s) - a)²` over both critics' values (`mean |Q|` held
//!    fixed), Adam at its own step count `t / policy_freq`;
//! 4. every `target_update_rate`-th step: the targets become copies, the fixed encoder's
//!    target the fixed encoder, the fixed encoder the trained one, and the value clip the
//!    range of the targets `y` seen so far.
//!
//! The smoothing noise `ε` of step `t` is keyed by `(seed, t)`, so a resumed run draws what an
//! uninterrupted one does. The gradients come from [`super::fused`] (hand-written, CPU) or
//! [`super::reference`] (burn's autodiff).

use super::config::Td7Config;
use super::fused::{self, actor_forward, zs_forward, ActorPass, ZsPass};
#[cfg(feature = "burn-reference")]
use super::reference;
use super::state::{named_stats, State, Trained};
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{check_losses, Learner, LearnerCore, Stats};
use crate::nets::adam::AdamRule;
use crate::nets::host::{flush_subnormals, Batch, Mat, NamedArray};
use crate::nets::input::{act_input, check_batch};
use crate::nets::noise::target_noise;

/// TD7 learner state: the networks, their copies and Adam moments, the value clip, the step
/// count, the last batch's priorities and the fused path's buffers.
pub struct Td7Agent {
    pub(crate) cfg: Td7Config,
    pub(crate) core: LearnerCore,
    /// The seed of the initialisation and of every update's smoothing noise.
    pub(crate) seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    pub(crate) device: Device,
    pub(crate) state: State,
    pub(crate) ws: fused::Workspace,
    /// The gradients of burn's autodiff (empty on the fused path, which keeps its own).
    reference_grads: Option<Trained>,
    /// The new priorities of the last batch's rows.
    priorities: Vec<f32>,
    /// `[actor loss, bc loss, λ]` of the latest actor update (not part of the state: zeros
    /// until the first actor update after a start or a resume).
    last_actor: [f64; 3],
}

impl Td7Agent {
    /// A freshly initialised learner (PyTorch's default `Linear` initialisation from `seed`;
    /// every copy equal to its network). `seed` also keys the smoothing noise, so a resumed
    /// run must be built with the seed of the original before [`Learner::import`].
    pub fn new(cfg: Td7Config, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x7d7_5a1e_0000_0001)?;
        let nets = Trained::init(&mut rng, obs_dim, action_dim, cfg.hidden_size, cfg.zs_dim);
        Ok(Self {
            state: State::new(nets),
            ws: fused::Workspace::default(),
            reference_grads: None,
            priorities: Vec::new(),
            last_actor: [0.0; 3],
            cfg,
            core,
            seed,
            device,
        })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &Td7Config {
        &self.cfg
    }

    /// One update on `batch` with the clipped smoothing noise `noise` (`b x A`, instead of
    /// step `t`'s own): what [`Learner::update`] does after drawing it.
    pub fn update_with(&mut self, batch: &Batch, noise: &[f32]) -> Result<Stats> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        check_batch(batch, o, a)?;
        if noise.len() != batch.size * a {
            return Err(LearnError::Config(format!(
                "TD7's smoothing noise has {} values, the batch of {} rows needs {}",
                noise.len(),
                batch.size,
                batch.size * a
            )));
        }
        let t = self.core.step + 1;
        let c = self.cfg.clone();
        let rule = AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: 0.0 };
        let critic = flush_subnormals(|| self.critic_gradients(batch, noise))?;
        let g = self.reference_grads.as_ref().unwrap_or_else(|| self.ws.grads());
        self.state.step_critics(g, rule, (c.encoder_lr, c.critic_lr), t);
        let clip = &mut self.state.clip;
        (clip.max, clip.min) = (clip.max.max(critic.y_range.0), clip.min.min(critic.y_range.1));
        if t % c.policy_freq == 0 {
            self.last_actor = flush_subnormals(|| self.actor_gradients(batch))?;
            let g = self.reference_grads.as_ref().unwrap_or_else(|| self.ws.grads());
            self.state.step_actor(g, rule, c.actor_lr, t / c.policy_freq);
        }
        if t % c.target_update_rate == 0 {
            self.state.update_targets();
        }
        self.core.step = t;
        let [e, q, qm, p] = critic.stats;
        let [al, bc, l] = self.last_actor;
        let stats = named_stats([e, q, qm, p, al, bc, l]);
        check_losses(&stats, t, "check the learning rates and the rewards' scale")?;
        Ok(stats)
    }

    /// The encoder's and the critics' gradients of step `t` and its [`fused::CriticStep`].
    fn critic_gradients(&mut self, batch: &Batch, noise: &[f32]) -> Result<fused::CriticStep> {
        match self.cfg.backend {
            GradientBackend::Fused => {
                self.reference_grads = None;
                Ok(fused::critic_gradients(&self.cfg, &self.state, batch, noise, &mut self.priorities, &mut self.ws))
            }
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, step, priorities) =
                    reference::critic_gradients(&self.cfg, &self.device, &self.state, batch, noise)?;
                self.reference_grads = Some(g);
                self.priorities = priorities;
                Ok(step)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }

    /// The actor's gradient (at the updated critics) and `[actor loss, bc loss, λ]`.
    fn actor_gradients(&mut self, batch: &Batch) -> Result<[f64; 3]> {
        match self.cfg.backend {
            GradientBackend::Fused => Ok(fused::actor_gradients(&self.cfg, &self.state, batch, &mut self.ws)),
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, stats) = reference::actor_gradients(&self.cfg, &self.device, &self.state, batch)?;
                self.reference_grads.as_mut().expect("the critic step's gradients").actor = g;
                Ok(stats)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }
}

impl Learner for Td7Agent {
    /// One step (see the module doc), with step `t`'s own smoothing noise. Statistics:
    /// [`super::state::STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let c = &self.cfg;
        let noise = target_noise(
            self.seed,
            self.core.step + 1,
            batch.size * self.core.action_dim,
            c.policy_noise,
            c.noise_clip,
        );
        self.update_with(batch, &noise)
    }

    /// `π(s)` at the fixed encoder's `z_s` (the authors' `select_action`).
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let o = self.core.obs_dim;
        let x = act_input(&self.core.obs_norm, observations, o)?;
        let s = Mat::row_major(&x, x.len() / o, o);
        let (mut zs, mut pi) = (ZsPass::default(), ActorPass::default());
        zs_forward(&self.state.fixed_encoder, s, &mut zs);
        actor_forward(&self.state.nets.actor, s, &zs.z, &mut pi);
        Ok(pi.out.into_iter().map(f64::from).collect())
    }

    /// `encoder.*`, `actor.*`, `q1.*`, `q2.*`, `fixed_encoder.*`, `fixed_encoder_target.*`,
    /// `target_actor.*`, `target_q1.*`, `target_q2.*`, `adam_m.*` and `adam_v.*` of the four
    /// trained networks, and `value_clip` (`[max, min, max_target, min_target]`).
    fn export(&self) -> Vec<NamedArray> {
        self.state.export()
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        self.state = self.state.import(arrays)?;
        self.core.step = step;
        self.last_actor = [0.0; 3];
        Ok(())
    }

    fn core(&self) -> &LearnerCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut LearnerCore {
        &mut self.core
    }

    /// LAP's priorities of the last batch's rows, when sampling by them.
    fn priorities(&self) -> Option<&[f32]> {
        (self.cfg.prioritized && !self.priorities.is_empty()).then_some(self.priorities.as_slice())
    }
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests;
