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

use super::config::CqlConfig;
use super::fused;
#[cfg(feature = "burn-reference")]
use super::reference;
use super::state::{Actor, Draws, State, Trained};
use crate::backend::{Device, GradientBackend};
use crate::error::Result;
use crate::learner::{check_losses, Learner, LearnerCore, Stats};
use crate::nets::deep_mlp::act_gaussian_mean;
use crate::nets::host::{flush_subnormals, Batch, NamedArray};
use crate::nets::input::check_batch;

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
        Ok(Self { state: State::new(trained), ws, cfg, core, seed, device })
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
        check_losses(&stats, t, "check the reward scale and learning rates")?;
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

impl Learner for CqlAgent {
    /// One step (see the module doc), with step `t`'s own [`Draws`]. Statistics: [`super::state::STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let draws = Draws::sample(&self.cfg, self.seed, self.core.step + 1, batch.size, self.core.action_dim);
        self.update_with(batch, &draws)
    }

    /// `tanh` of the policy's mean.
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        act_gaussian_mean(&self.state.trained.actor.net, &self.core, observations, f32::INFINITY)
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
