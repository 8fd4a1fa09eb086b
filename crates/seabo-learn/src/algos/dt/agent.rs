//! The Decision Transformer (Chen et al., 2021) as its authors' gym code trains and evaluates
//! it (`kzl/decision-transformer`: `gym/experiment.py`, `decision_transformer/models/
//! decision_transformer.py`, `models/trajectory_gpt2.py`, `training/seq_trainer.py`,
//! `evaluation/evaluate_episodes.py`).
//!
//! **One update**, step `t` (from 1), on `B` windows of `K` steps (the trainer's
//! [`crate::windows`]): the returns-to-go over `scale`, the timesteps capped at `max_ep_len - 1`;
//! the GPT's actions at the state tokens; the loss `mean (â - a)²` over the real steps and
//! every action dimension; its gradients (hand-written, [`super::gpt`]) clipped to global norm
//! `grad_clip` (PyTorch's `clip_grad_norm_`: scaled by `grad_clip / (norm + 1e-6)` when that
//! is below 1); one AdamW step (decoupled decay `p ← p (1 - lr wd)` on every tensor, then
//! Adam) at `lr · min(t / warmup_steps, 1)`. The dropout masks of step `t` come from ChaCha8
//! streams keyed by `(seed, t)` and the window, so a resumed run draws what an uninterrupted
//! one does.
//!
//! **Acting** ([`Learner::episode_policy`]): each episode's history of normalised states,
//! actions, returns-to-go and timesteps, its last `K` steps left-padded (padding is invisible
//! to every real token: its attention weights underflow to 0); the return-to-go starts at the
//! target return over `scale` and falls after each step by the reward over `scale` (or by the
//! target's per-step share, [`ReturnsToGo::Schedule`]). [`Learner::act`] alone acts as at an
//! episode's first step.

use std::collections::HashMap;

use super::config::{DtConfig, ReturnsToGo};
use super::gpt::{Dims, Dropout, Gpt, Masks, Rates, Windows, Workspace};
#[cfg(feature = "burn-reference")]
use super::reference;
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::eval::{EpisodePolicy, PolicyInput};
use crate::learner::{check_losses, Learner, LearnerCore, Stats};
use crate::nets::host::{adam_fused, flush_subnormals, Batch, NamedArray};
use crate::nets::input::act_input;
use crate::nets::mlp::find;

/// The statistics of an update, in order.
pub const STATS: [&str; 4] = ["action_loss", "action_error", "learning_rate", "grad_norm"];

/// The name of the conditioning tensor: `[target return, its episode's length]`.
const CONDITION: &str = "condition";

/// Decision Transformer learner state: the GPT with its AdamW moments, the return it is
/// conditioned on, the step count and the gradient pass's buffers.
pub struct DtAgent {
    cfg: DtConfig,
    core: LearnerCore,
    dims: Dims,
    seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    device: Device,
    gpt: Gpt,
    adam_m: Gpt,
    adam_v: Gpt,
    grads: Gpt,
    /// The target return (raw, before `scale`) and the length of the episode it comes from.
    condition: [f32; 2],
    ws: Workspace,
}

impl DtAgent {
    /// A freshly initialised learner (from `seed`). `seed` also keys every update's dropout, so
    /// a resumed run must be built with the seed of the original before [`Learner::import`].
    pub fn new(cfg: DtConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) = LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0xd7_0000_0000_0001)?;
        let dims = Dims {
            obs: obs_dim,
            act: action_dim,
            embed: cfg.embed_dim,
            heads: cfg.n_head,
            layers: cfg.n_layer,
            max_ep_len: cfg.max_ep_len,
            activation: cfg.activation,
            ln_eps: cfg.layer_norm_eps as f32,
        };
        let gpt = Gpt::init(&dims, cfg.init_std, &mut rng);
        let zeros = Gpt::zeros(&dims);
        let condition = [cfg.target_return.unwrap_or(0.0) as f32, cfg.max_ep_len as f32];
        Ok(Self {
            adam_m: zeros.clone(),
            adam_v: zeros.clone(),
            grads: zeros,
            gpt,
            dims,
            cfg,
            core,
            seed,
            device,
            condition,
            ws: Workspace::default(),
        })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &DtConfig {
        &self.cfg
    }

    /// The target return and the length of its episode that evaluation conditions on.
    pub fn condition(&self) -> (f64, usize) {
        (f64::from(self.condition[0]), self.condition[1] as usize)
    }

    fn rates(&self) -> Rates {
        Rates { embd: self.cfg.embd_dropout, block: self.cfg.dropout }
    }

    /// One update on `batch` with the given dropout keep-masks (`None`: step `t`'s own): what
    /// [`Learner::update`] does.
    pub fn update_with(&mut self, batch: &Batch, masks: Option<&Masks>) -> Result<Stats> {
        let (k, b) = (self.cfg.context_len, batch.size);
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        let steps = b * k;
        if b == 0
            || batch.window != k
            || batch.observations.len() != steps * o
            || batch.actions.len() != steps * a
            || batch.returns_to_go.len() != steps
            || batch.timesteps.len() != steps
            || batch.mask.len() != steps
        {
            return Err(LearnError::Dataset(format!(
                "the Decision Transformer's batch must be {b} windows of {k} steps (observations {o}, actions \
                 {a} wide, with returns-to-go, timesteps and masks), got windows of {} steps with {} observation, \
                 {} action and {} mask values",
                batch.window,
                batch.observations.len(),
                batch.actions.len(),
                batch.mask.len()
            )));
        }
        let rates = self.rates();
        if let Some(m) = masks {
            m.check(&self.dims, rates, b, k)?;
        }
        let rtg: Vec<f32> = batch.returns_to_go.iter().map(|&r| (f64::from(r) / self.cfg.scale) as f32).collect();
        let last = (self.cfg.max_ep_len - 1) as u32;
        let timesteps: Vec<u32> = batch.timesteps.iter().map(|&t| t.min(last)).collect();
        let x = Windows {
            b,
            k,
            states: &batch.observations,
            actions: &batch.actions,
            returns_to_go: &rtg,
            timesteps: &timesteps,
            mask: &batch.mask,
        };
        let t = self.core.step + 1;
        let dropout = match masks {
            Some(masks) => Dropout::Given { rates, masks },
            None => Dropout::Drawn { rates, seed: self.seed, step: t },
        };
        let loss = self.gradients(&x, dropout)?;
        let grad_norm = self.clip_gradients();
        let lr = self.cfg.lr * (t as f64 / self.cfg.warmup_steps as f64).min(1.0);
        flush_subnormals(|| self.adamw(lr, t));
        self.core.step = t;
        let stats = vec![(STATS[0], loss), (STATS[1], loss), (STATS[2], lr), (STATS[3], grad_norm)];
        check_losses(&stats, t, "lower lr or grad_clip")?;
        Ok(stats)
    }

    /// The gradients of the action loss on `x` into `self.grads`, and the loss.
    fn gradients(&mut self, x: &Windows<'_>, dropout: Dropout<'_>) -> Result<f64> {
        match self.cfg.backend {
            GradientBackend::Fused => Ok(self.ws.gradients(&self.gpt, &self.dims, x, dropout, &mut self.grads)),
            #[cfg(feature = "burn-reference")]
            _ => {
                // burn's model takes the masks of the whole batch
                let mut drawn = Masks::default();
                let masks = match dropout {
                    Dropout::Off => None,
                    Dropout::Given { masks, .. } => Some(masks),
                    Dropout::Drawn { .. } => {
                        drawn.fill(&self.dims, dropout, 0, x.b, x.k);
                        Some(&drawn)
                    }
                };
                let rates = dropout.rates();
                let (g, loss) = reference::gradients(&self.dims, &self.device, &self.gpt, x, masks, rates)?;
                self.grads = g;
                Ok(loss)
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }

    /// Scales the gradients to global norm at most `grad_clip` as PyTorch's `clip_grad_norm_`;
    /// the norm before.
    fn clip_gradients(&mut self) -> f64 {
        let sq: f64 = self.grads.t.iter().flatten().map(|&g| f64::from(g) * f64::from(g)).sum();
        let norm = sq.sqrt();
        let coef = (self.cfg.grad_clip / (norm + 1e-6)).min(1.0) as f32;
        self.grads.t.iter_mut().flatten().for_each(|g| *g *= coef);
        norm
    }

    /// One AdamW step at rate `lr`, step `t`.
    fn adamw(&mut self, lr: f64, t: u64) {
        use rayon::prelude::*;
        let c = &self.cfg;
        let decay = (1.0 - lr * c.weight_decay) as f32;
        self.gpt
            .t
            .par_iter_mut()
            .zip(&self.grads.t)
            .zip(self.adam_m.t.par_iter_mut().zip(self.adam_v.t.par_iter_mut()))
            .for_each(|((p, g), (m, v))| {
                p.iter_mut().for_each(|x| *x *= decay);
                let n = p.len();
                adam_fused(p, g, m, v, &[lr], n, t, c.adam_beta1, c.adam_beta2, c.adam_eps);
            });
    }

    /// The actions of the last step of `b` histories (each `k` steps, left-padded with the
    /// mask 0): `b x act` in `[-1, 1]`.
    fn act_on(&self, ws: &mut Workspace, h: &Histories) -> Vec<f64> {
        let x = Windows {
            b: h.mask.len() / self.cfg.context_len,
            k: self.cfg.context_len,
            states: &h.states,
            actions: &h.actions,
            returns_to_go: &h.returns_to_go,
            timesteps: &h.timesteps,
            mask: &h.mask,
        };
        flush_subnormals(|| ws.last_actions(&self.gpt, &self.dims, &x)).into_iter().map(f64::from).collect()
    }
}

/// Windows of histories, as the GPT reads them (reused between steps).
#[derive(Default)]
struct Histories {
    states: Vec<f32>,
    actions: Vec<f32>,
    returns_to_go: Vec<f32>,
    timesteps: Vec<u32>,
    mask: Vec<f32>,
}

/// One episode's last steps: normalised states, actions, returns-to-go over `scale`, timesteps.
struct History {
    states: Vec<f32>,
    actions: Vec<f32>,
    returns_to_go: Vec<f32>,
    timesteps: Vec<u32>,
}

impl History {
    fn len(&self) -> usize {
        self.timesteps.len()
    }
}

/// The Decision Transformer's policy in running episodes (see the module doc).
struct DtPolicy<'a> {
    agent: &'a DtAgent,
    episodes: HashMap<usize, History>,
    ws: Workspace,
    windows: Histories,
}

impl EpisodePolicy for DtPolicy<'_> {
    fn act(&mut self, input: &PolicyInput<'_>) -> Result<Vec<f64>> {
        let agent = self.agent;
        let (o, a, k) = (agent.core.obs_dim, agent.core.action_dim, agent.cfg.context_len);
        let states = act_input(&agent.core.obs_norm, input.observations, o)?;
        let n = states.len() / o;
        if input.episodes.len() != n || input.rewards.len() != n {
            return Err(LearnError::Eval(format!(
                "{n} observation rows with {} episode indices and {} rewards",
                input.episodes.len(),
                input.rewards.len()
            )));
        }
        let scale = agent.cfg.scale;
        let (target, length) = agent.condition();
        let last = (agent.cfg.max_ep_len - 1) as u32;
        self.episodes.retain(|e, _| input.episodes.contains(e));
        let w = &mut self.windows;
        for v in [&mut w.states, &mut w.actions, &mut w.returns_to_go, &mut w.mask] {
            v.clear();
        }
        w.timesteps.clear();
        w.states.resize(n * k * o, 0.0);
        w.actions.resize(n * k * a, 0.0);
        w.returns_to_go.resize(n * k, 0.0);
        w.mask.resize(n * k, 0.0);
        w.timesteps.resize(n * k, 0);
        for (i, (&e, &r)) in input.episodes.iter().zip(input.rewards).enumerate() {
            let state = &states[i * o..(i + 1) * o];
            let h = self.episodes.entry(e).or_insert_with(|| History {
                states: Vec::new(),
                actions: Vec::new(),
                returns_to_go: Vec::new(),
                timesteps: Vec::new(),
            });
            let (rtg, t) = match (h.returns_to_go.last(), h.timesteps.last()) {
                (Some(&g), Some(&t)) => {
                    let fall = match agent.cfg.returns_to_go {
                        ReturnsToGo::EnvReward => r,
                        ReturnsToGo::Schedule => target / length.max(1) as f64,
                    };
                    ((f64::from(g) - fall / scale) as f32, (t + 1).min(last))
                }
                _ => ((target / scale) as f32, 0),
            };
            if h.len() == k {
                h.states.drain(..o);
                h.actions.drain(..a);
                h.returns_to_go.remove(0);
                h.timesteps.remove(0);
            }
            h.states.extend_from_slice(state);
            h.actions.extend(std::iter::repeat_n(0.0, a));
            h.returns_to_go.push(rtg);
            h.timesteps.push(t);
            let (len, pad) = (h.len(), k - h.len());
            let row = i * k + pad;
            w.states[row * o..(row + len) * o].copy_from_slice(&h.states);
            w.actions[row * a..(row + len) * a].copy_from_slice(&h.actions);
            w.returns_to_go[row..row + len].copy_from_slice(&h.returns_to_go);
            w.timesteps[row..row + len].copy_from_slice(&h.timesteps);
            w.mask[row..row + len].fill(1.0);
        }
        let actions = agent.act_on(&mut self.ws, &self.windows);
        for (i, e) in input.episodes.iter().enumerate() {
            let h = self.episodes.get_mut(e).expect("every running episode has a history");
            let at = h.actions.len() - a;
            h.actions[at..].iter_mut().zip(&actions[i * a..(i + 1) * a]).for_each(|(dst, &x)| *dst = x as f32);
        }
        Ok(actions)
    }
}

impl Learner for DtAgent {
    /// One step (see the module doc), with step `t`'s own dropout. Statistics: [`STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        self.update_with(batch, None)
    }

    /// The action at an episode's first step: each row alone, at timestep 0 and the target
    /// return.
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let n = observations.len() / self.core.obs_dim.max(1);
        let episodes: Vec<usize> = (0..n).collect();
        let rewards = vec![0.0; n];
        let mut policy = self.episode_policy().expect("the Decision Transformer has an episode policy");
        policy.act(&PolicyInput { observations, episodes: &episodes, rewards: &rewards })
    }

    /// Unless `target_return` is set: the best episode's return and length.
    fn see_episodes(&mut self, episodes: &[(f64, usize)]) {
        let best = episodes.iter().copied().max_by(|x, y| x.0.total_cmp(&y.0));
        if let (None, Some((ret, len))) = (self.cfg.target_return, best) {
            self.condition = [ret as f32, len as f32];
        }
    }

    fn episode_policy(&self) -> Option<Box<dyn EpisodePolicy + '_>> {
        Some(Box::new(DtPolicy {
            agent: self,
            episodes: HashMap::new(),
            ws: Workspace::default(),
            windows: Histories::default(),
        }))
    }

    /// The GPT's tensors (the authors' module names: `embed_timestep.weight`, `blocks.0.attn.
    /// c_attn.weight`, ..., `predict_action.bias`), `adam_m.*` and `adam_v.*` of each, and
    /// `condition` (`[target return, its episode's length]`).
    fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.gpt.export(&self.dims, "", &mut out);
        self.adam_m.export(&self.dims, "adam_m.", &mut out);
        self.adam_v.export(&self.dims, "adam_v.", &mut out);
        out.push(NamedArray { name: CONDITION.into(), shape: vec![2], values: self.condition.to_vec() });
        out
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let gpt = Gpt::import(&self.dims, "", arrays)?;
        let adam_m = Gpt::import(&self.dims, "adam_m.", arrays)?;
        let adam_v = Gpt::import(&self.dims, "adam_v.", arrays)?;
        let c = find(arrays, CONDITION, &[2])?;
        (self.gpt, self.adam_m, self.adam_v, self.condition) = (gpt, adam_m, adam_v, [c[0], c[1]]);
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
mod tests;
