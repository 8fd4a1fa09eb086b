//! DemoDICE (Kim et al., 2022), as its authors' `demodice.py` (`geon-hyeong/imitation-dice`)
//! trains it: from the data `D` (the union of the imperfect data and the expert's), the
//! expert's demonstrations `E` and the data's initial states `s₀`, each minibatch `B` rows of
//! each.
//!
//! One update, step `t` (from 1), every forward pass at the parameters the step starts from:
//! 1. cost: a discriminator `c(s, a)` of expert (label 1) against data (label 0), its loss
//!    `mean softplus(-c(E)) + mean softplus(c(D))` plus `cost_grad_penalty ·
//!    mean (‖∇ₓ g(c(x̃)) + ε‖ - 1)²`, `g(c) = log(1 / (σ(c) + ε₂) - 1 + ε₂)`, at `2B` mixed
//!    inputs `x̃`: `u E + (1 - u) D` and `u D_π + (1 - u) D` (`D_π` the data rows shuffled, one
//!    uniform `u` per row for both);
//! 2. value: the advantage `A = -g(c(s, a)) + γ ν(s') - ν(s)` of each data row (the cost held
//!    fixed; no terminal mask, as the authors'), the loss `(1 + α) logsumexp(A / (1 + α)) +
//!    (1 - γ) mean ν(s₀)` plus `nu_grad_penalty · mean ‖∇ν + ε‖²` at the data's states and
//!    at states and next states mixed between the expert's and the data's;
//! 3. actor: weighted behaviour cloning `-mean(w log π(a|s))` on the data rows, `w =
//!    exp(A / (1 + α))` normalised to mean 1 and held fixed;
//! 4. Adam steps of the three networks.
//!
//! The random numbers of step `t` ([`Draws`]) come from a ChaCha8 stream keyed by `(seed, t)`,
//! so a resumed run draws what an uninterrupted one does. The gradients come from
//! [`super::fused`] (hand-written, CPU) or [`super::reference`] (burn's autodiff).

use seabo_core::KeyMode;

use super::config::DemodiceConfig;
use super::fused;
#[cfg(feature = "burn-reference")]
use super::reference;
use super::state::{Draws, State, Trained, MEAN_RANGE};
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{check_losses, Learner, LearnerCore, Stats};
use crate::nets::deep_mlp::act_gaussian_mean;
use crate::nets::host::{flush_subnormals, Batch, NamedArray};
use crate::nets::input::check_batch;

/// DemoDICE learner state: the three networks, their Adam moments, the step count and the
/// fused path's buffers.
pub struct DemodiceAgent {
    pub(crate) cfg: DemodiceConfig,
    pub(crate) core: LearnerCore,
    /// The seed of the initialisation and of every update's draws.
    pub(crate) seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    pub(crate) device: Device,
    pub(crate) state: State,
    pub(crate) ws: fused::Workspace,
}

impl DemodiceAgent {
    /// A freshly initialised learner (Keras's `he_normal` from `seed`). `seed` also keys every
    /// update's draws, so a resumed run must be built with the seed of the original before
    /// [`Learner::import`].
    pub fn new(cfg: DemodiceConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate_as("demodice")?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0xd1ce_0000_0000_0001)?;
        let trained = Trained::init(&mut rng, obs_dim, action_dim, cfg.hidden_size, cfg.cost_key);
        let ws = fused::Workspace::new(&trained);
        Ok(Self { state: State::new(trained), ws, cfg, core, seed, device })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &DemodiceConfig {
        &self.cfg
    }

    /// One update on `batch` with the given draws (instead of step `t`'s own): what
    /// [`Learner::update`] does after drawing them.
    pub fn update_with(&mut self, batch: &Batch, draws: &Draws) -> Result<Stats> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        check_batch(batch, o, a)?;
        check_demonstrations(batch, o, a, self.cfg.cost_key)?;
        draws.check(batch.size)?;
        let t = self.core.step + 1;
        let stats = flush_subnormals(|| self.gradients(batch, draws))?;
        self.state.step(&self.ws.grads, &self.cfg, t);
        self.core.step = t;
        check_losses(&stats, t, "check the learning rates and the penalties' weights")?;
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

/// Refuses a batch without the expert's rows (their actions only where the cost reads them)
/// and the initial states of its size.
fn check_demonstrations(batch: &Batch, o: usize, a: usize, key: KeyMode) -> Result<()> {
    let b = batch.size;
    let parts = [
        ("expert_observations", batch.expert_observations.len(), b * o),
        ("expert_next_observations", batch.expert_next_observations.len(), b * o),
        ("initial_observations", batch.initial_observations.len(), b * o),
    ];
    let actions = ("expert_actions", batch.expert_actions.len(), b * a);
    for (name, got, want) in parts.into_iter().chain((key == KeyMode::Sa).then_some(actions)) {
        if got != want {
            return Err(LearnError::Dataset(format!(
                "DemoDICE's batch of {b} rows needs {want} values of `{name}`, got {got} (a batch of demonstrations)"
            )));
        }
    }
    Ok(())
}

impl Learner for DemodiceAgent {
    /// One step (see the module doc), with step `t`'s own [`Draws`]. Statistics:
    /// [`super::state::STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let draws = Draws::sample(self.seed, self.core.step + 1, batch.size);
        self.update_with(batch, &draws)
    }

    /// `tanh` of the policy's (clipped) mean.
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        debug_assert_eq!(MEAN_RANGE.0, -MEAN_RANGE.1);
        act_gaussian_mean(&self.state.trained.actor, &self.core, observations, MEAN_RANGE.1)
    }

    /// `cost.*`, `nu.*` (their output biases `*.2.bias` held at 0), `actor.*` (output: the
    /// mean, then the log standard deviation), and `adam_m.*`, `adam_v.*` of each.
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
