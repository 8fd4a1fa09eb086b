//! SMODICE (Ma et al., 2022), as its authors' `smodice_pytorch.py` and
//! `run_oil_observations.py` (`JasonMa2016/SMODICE`) train it from observations: from the data
//! `D` (the union of the dataset and the expert's episodes), the expert's states `E` and the
//! data's initial states `s₀`.
//!
//! **Before the first update** ([`Learner::pretrain`]), `disc_steps` steps train a state
//! discriminator `D(s)` of expert states (label 1) against data states (label 0):
//! `mean softplus(-D(E)) + mean softplus(D(X)) + λ mean (‖∇ₓD(x̃)‖ - 1)²` at `x̃ = m E +
//! (1 - m) X`, one uniform `m` per row, minibatches of `disc_batch_size` rows of each. Its
//! first layer stays at its initial values: the authors' optimiser holds the layers after it.
//! Then it is fixed, and the reward of a row is its logit `log D(s) / (1 - D(s))`, which the
//! trainer computes once for every row ([`Learner::own_rewards`]) and the batches carry.
//!
//! **One update**, step `t` (from 1), every forward pass at the parameters the step starts
//! from, a minibatch of `B` rows and `B` initial states:
//! 1. value: the residual `e = r + γ (1 - done) V(s') - V(s)`, the loss `(1 - γ) mean V(s₀) +
//!    log mean exp(e)` (χ²: `mean (e²/2 + e)`), Adam with the weight decay `v_l2_reg`;
//! 2. actor: weighted behaviour cloning `-mean(w log π(a|s))`, `w = exp(e)` (χ²:
//!    `relu(e + 1)`) held fixed, plus `α mean log π(ã|s)` at the reparameterised sample `ã =
//!    tanh(μ + σ ξ)`, `α = exp(log α)`;
//! 3. entropy coefficient: the loss `-log α · (mean log π(ã|s) + target_entropy)`;
//! 4. Adam steps of the three, at `lr`.
//!
//! The random numbers of step `t` ([`Draws`]) and of discriminator step `k` come from ChaCha8
//! streams keyed by `(seed, t)` and `(seed, k)`, so a resumed run draws what an uninterrupted
//! one does. The gradients come from [`super::fused`] (hand-written, CPU) or
//! [`super::reference`] (burn's autodiff).

use super::config::SmodiceConfig;
use super::disc::{self, DiscWorkspace, TanhActs};
use super::fused;
#[cfg(feature = "burn-reference")]
use super::reference;
use super::state::{init_discriminator, DiscOptimizer, Draws, State, Trained, DISC_STATS};
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{check_losses, Learner, LearnerCore, Stats};
use crate::nets::deep_mlp::act_gaussian_mean;
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::{flush_subnormals, Batch, NamedArray};
use crate::nets::input::check_batch;
use crate::nets::network::Network;

/// The discriminator statistics [`Learner::pretrain`] reports: their means over the last
/// steps, at most this many.
const PRETRAIN_WINDOW: usize = 100;

/// Rows per block of [`SmodiceAgent::rewards`] (its activations: two `tanh` layers of them).
const REWARD_BLOCK: usize = 4096;

/// SMODICE learner state: the value, actor and entropy coefficient with their Adam moments,
/// the discriminator, the step count and the fused path's buffers.
pub struct SmodiceAgent {
    pub(crate) cfg: SmodiceConfig,
    pub(crate) core: LearnerCore,
    /// The seed of the initialisation and of every update's draws.
    pub(crate) seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    pub(crate) device: Device,
    pub(crate) state: State,
    pub(crate) ws: fused::Workspace,
    /// The discriminator's optimiser while it trains.
    disc_opt: Option<DiscOptimizer>,
    disc_ws: DiscWorkspace,
    pub(crate) disc_grads: DeepMlp,
}

impl SmodiceAgent {
    /// A freshly initialised learner (from `seed`). `seed` also keys every update's draws, so
    /// a resumed run must be built with the seed of the original before [`Learner::import`].
    pub fn new(cfg: SmodiceConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x5d1c_e000_0000_0003)?;
        let trained = Trained::init(&mut rng, obs_dim, action_dim, cfg.hidden_size);
        let disc = init_discriminator(&mut rng, obs_dim, cfg.disc_hidden_size);
        let ws = fused::Workspace::new(&trained);
        let disc_grads = disc.zeros_like();
        Ok(Self {
            state: State::new(trained, disc),
            ws,
            cfg,
            core,
            seed,
            device,
            disc_opt: None,
            disc_ws: DiscWorkspace::default(),
            disc_grads,
        })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &SmodiceConfig {
        &self.cfg
    }

    /// One update on `batch` with the given draws (instead of step `t`'s own): what
    /// [`Learner::update`] does after drawing them.
    pub fn update_with(&mut self, batch: &Batch, draws: &Draws) -> Result<Stats> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        check_batch(batch, o, a)?;
        let b = batch.size;
        if batch.initial_observations.len() != b * o {
            return Err(LearnError::Dataset(format!(
                "SMODICE's batch of {b} rows needs {} values of `initial_observations`, got {}",
                b * o,
                batch.initial_observations.len()
            )));
        }
        draws.check(b, a)?;
        let t = self.core.step + 1;
        let stats = flush_subnormals(|| self.gradients(batch, draws))?;
        self.state.step(&self.ws.grads, &self.cfg, t);
        self.core.step = t;
        check_losses(&stats, t, "check the learning rate and the discriminator's rewards")?;
        Ok(stats)
    }

    /// Step `t`'s gradients into `self.ws.grads`, and its statistics.
    fn gradients(&mut self, batch: &Batch, draws: &Draws) -> Result<Stats> {
        let target = self.cfg.target_entropy_for(self.core.action_dim);
        match self.cfg.backend {
            GradientBackend::Fused => Ok(fused::gradients(&self.cfg, &self.state, batch, draws, target, &mut self.ws)),
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, stats) = reference::gradients(&self.cfg, &self.device, &self.state, batch, draws, target)?;
                self.ws.grads = g;
                Ok(stats)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }

    /// One discriminator step on the expert's states `expert` against the data's `data` (both
    /// `n x obs_dim`, normalised) with the mixing weights `mix` (`n` values in `[0, 1]`): the
    /// first step starts a fresh optimiser, the next ones continue it. Its statistics
    /// (`disc_loss`, `disc_grad_penalty`).
    pub fn disc_step_with(&mut self, expert: &[f32], data: &[f32], mix: &[f32]) -> Result<Stats> {
        let (o, n) = (self.core.obs_dim, mix.len());
        if n == 0 || expert.len() != n * o || data.len() != n * o {
            return Err(LearnError::Dataset(format!(
                "a discriminator step of {n} mixing weights needs {} expert and data state values, got {} and {}",
                n * o,
                expert.len(),
                data.len()
            )));
        }
        let stats = flush_subnormals(|| self.disc_gradients(expert, data, mix))?;
        if let Some(bad) = stats.iter().find(|(_, v)| !v.is_finite()) {
            return Err(LearnError::Dataset(format!(
                "the discriminator diverged: {} = {} (check disc_lr and the states' scale)",
                bad.0, bad.1
            )));
        }
        let opt = self.disc_opt.get_or_insert_with(|| DiscOptimizer::new(&self.state.disc));
        opt.step(&mut self.state.disc, &self.disc_grads, &self.cfg);
        Ok(stats)
    }

    fn disc_gradients(&mut self, expert: &[f32], data: &[f32], mix: &[f32]) -> Result<Stats> {
        let penalty = self.cfg.disc_grad_penalty;
        match self.cfg.backend {
            GradientBackend::Fused => Ok(disc::gradients(
                &self.state.disc,
                expert,
                data,
                mix,
                penalty,
                &mut self.disc_ws,
                &mut self.disc_grads,
            )),
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, stats) = reference::disc_gradients(&self.device, &self.state.disc, expert, data, mix, penalty)?;
                self.disc_grads = g;
                Ok(stats)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }

    /// The discriminator's rewards (logits) at normalised states `x` (`n x obs_dim`), in
    /// parallel blocks of rows.
    pub fn rewards(&self, x: &[f32]) -> Vec<f32> {
        use rayon::prelude::*;
        let block = REWARD_BLOCK * self.core.obs_dim;
        let blocks: Vec<Vec<f32>> = x
            .par_chunks(block.max(1))
            .map(|rows| flush_subnormals(|| disc::rewards(&self.state.disc, rows, &mut TanhActs::default())))
            .collect();
        blocks.concat()
    }
}

impl Learner for SmodiceAgent {
    /// One step (see the module doc), with step `t`'s own [`Draws`]. Statistics:
    /// [`super::state::STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let draws = Draws::sample(self.seed, self.core.step + 1, batch.size, self.core.action_dim);
        self.update_with(batch, &draws)
    }

    /// The discriminator's training: `disc_steps` steps, each on `disc_batch_size` rows of the
    /// data and as many of the expert's states (drawn uniformly by `draw`), step `k`'s mixing
    /// weights from its own stream. Statistics: their means over the last 100 steps.
    fn pretrain(&mut self, draw: &mut dyn FnMut(usize, &mut Batch)) -> Result<Stats> {
        let (n, steps) = (self.cfg.disc_batch_size, self.cfg.disc_steps);
        let mut batch = Batch::default();
        let mut last: std::collections::VecDeque<Stats> = std::collections::VecDeque::new();
        self.disc_opt = None;
        for k in 1..=steps {
            draw(n, &mut batch);
            let mix = Draws::disc_mix(self.seed, k, n);
            let stats = self.disc_step_with(&batch.expert_observations, &batch.observations, &mix)?;
            if last.len() == PRETRAIN_WINDOW {
                last.pop_front();
            }
            last.push_back(stats);
        }
        self.disc_opt = None;
        let count = last.len().max(1) as f64;
        Ok(DISC_STATS
            .iter()
            .enumerate()
            .map(|(i, &name)| (name, last.iter().map(|s| s[i].1).sum::<f64>() / count))
            .collect())
    }

    /// The discriminator's logits at the data's normalised states.
    fn own_rewards(&self, observations: &[f32]) -> Option<Vec<f32>> {
        Some(self.rewards(observations))
    }

    /// `tanh` of the policy's (clipped) mean.
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        act_gaussian_mean(&self.state.trained.actor, &self.core, observations, self.cfg.mean_clip as f32)
    }

    /// `value.*`, `actor.*` (output: the mean, then the log standard deviation),
    /// `log_ent_coeff`, `adam_m.*` and `adam_v.*` of each, and `disc.*`.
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
