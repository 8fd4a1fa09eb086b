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
//! The smoothing noise `ε` of step `t` comes from a ChaCha8 stream keyed by `(seed, t)`, so a
//! resumed run draws the same noise as an uninterrupted one without saving any RNG state.
//!
//! The gradients come from one of two implementations ([`GradientBackend`]): the hand-written
//! CPU kernels of [`fused`] (critics in parallel, the actor's batch split into row chunks), or
//! burn's autodiff (on its `flex` CPU backend, or a GPU with a cargo feature). Adam and Polyak
//! are shared host code. The tests check both gradients element by element.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::GradientBackend;
use crate::dataset::OfflineDataset;
use crate::error::{LearnError, Result};
use crate::learner::{Learner, Stats};
use crate::nets::{adam_fused, flush_subnormals, forward, Acts, Batch, Mat, MlpDims, NamedArray, ObsNorm};

pub(crate) mod fused;

/// TD3+BC hyper-parameters, defaults as in the TD3+BC authors' code (`sfujim/TD3_BC`,
/// `main.py` arguments and `TD3_BC.py`), which the SEABO authors ran unchanged.
///
/// **SEABO rewards.** The SEABO authors' TD3+BC (`dmksjfl/SEABO`, `TD3_BC/main.py` lines
/// 154-156: `reward = rewarder(kd_tree, key, ...)`, `replay_buffer.reward = reward`) trains on
/// the raw SEABO rewards `scale · exp(-β d / |A|)` with `scale = 1` (line 80): no reward
/// scaling or normalisation, for SEABO rewards and (in the TD3+BC original) for dataset rewards
/// alike. The search keys are built from the raw states; the states are normalised afterwards
/// (lines 158-159). Their `TD3_BC/TD3_BC.py` is identical to the original, and every
/// hyper-parameter of `main.py` (lines 66-76) is the original's.
///
/// **State normalisation** is done by the trainer, not here: `(s - mean) / (std + 1e-3)` over
/// the dataset's states (population std; `utils.py` `normalize_states`, `eps = 1e-3`), applied
/// to `s` and `s'` of every batch and to the observations the policy acts on
/// ([`Td3BcConfig::obs_norm`] computes it; [`Learner::act`] applies it).
///
/// The actor's output is `tanh`, `max_action = 1`: actions live in `[-1, 1]`, which the
/// evaluator maps to the environment's bounds (Hopper's are `[-1, 1]`). The run length (the
/// authors' 1M steps) is the trainer's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3BcConfig {
    /// Width of both hidden layers of the actor and of each critic.
    pub hidden_size: usize,
    /// Discount factor γ.
    pub discount: f64,
    /// Polyak rate τ of the three target networks.
    pub tau: f64,
    /// α of `λ = α / mean |Q|`, the weight of the Q term against behaviour cloning.
    pub alpha: f64,
    /// Standard deviation σ of the target policy smoothing noise (times `max_action = 1`).
    pub policy_noise: f64,
    /// The smoothing noise is clipped to `[-noise_clip, noise_clip]`.
    pub noise_clip: f64,
    /// The actor and the targets are updated every this many critic updates.
    pub policy_delay: u64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam learning rate of the actor.
    pub actor_lr: f64,
    /// Adam learning rate of the twin critics.
    pub critic_lr: f64,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Normalise states with the dataset's mean and standard deviation (done by the trainer).
    pub normalize_states: bool,
    /// Added to the standard deviation of the state normalisation.
    pub state_std_eps: f64,
    /// Implementation of the gradients.
    pub backend: GradientBackend,
}

impl Default for Td3BcConfig {
    fn default() -> Self {
        Self {
            hidden_size: 256,
            discount: 0.99,
            tau: 0.005,
            alpha: 2.5,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            normalize_states: true,
            state_std_eps: 1e-3,
            backend: GradientBackend::Fused,
        }
    }
}

impl Td3BcConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(LearnError::Config(format!("td3bc: {m}")));
        if self.hidden_size == 0 {
            return bad("hidden_size must be at least 1".into());
        }
        for (name, x) in [("discount", self.discount), ("tau", self.tau)] {
            if !(0.0..=1.0).contains(&x) {
                return bad(format!("{name} must be in [0, 1], got {x}"));
            }
        }
        for (name, x) in [
            ("alpha", self.alpha),
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("state_std_eps", self.state_std_eps),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {x}"));
            }
        }
        if self.policy_delay == 0 {
            return bad("policy_delay must be at least 1".into());
        }
        if self.batch_size == 0 {
            return bad("batch_size must be at least 1".into());
        }
        check_adam(self.adam_beta1, self.adam_beta2, self.adam_eps).or_else(|m| bad(m))?;
        // A GPU backend missing from this build fails here, before a run writes anything.
        self.backend.device()?;
        Ok(())
    }

    /// The state normalisation of the authors' code for `dataset` (`(s - mean) / (std + eps)`,
    /// population std), or none when `normalize_states` is off.
    pub fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        state_norm(dataset, self.normalize_states, self.state_std_eps)
    }
}

pub(crate) fn check_adam(beta1: f64, beta2: f64, eps: f64) -> std::result::Result<(), String> {
    if !(0.0..1.0).contains(&beta1) {
        return Err(format!("adam_beta1 must be in [0, 1), got {beta1}"));
    }
    if !(0.0..1.0).contains(&beta2) {
        return Err(format!("adam_beta2 must be in [0, 1), got {beta2}"));
    }
    if !(eps > 0.0 && eps.is_finite()) {
        return Err(format!("adam_eps must be finite and > 0, got {eps}"));
    }
    Ok(())
}

/// `(s - mean) / (std + eps)` over the dataset's observations, as TD3+BC's `normalize_states`.
pub(crate) fn state_norm(dataset: &OfflineDataset, on: bool, eps: f64) -> Result<ObsNorm> {
    if !on {
        return Ok(ObsNorm::default());
    }
    let d = dataset.obs_dim;
    let n = dataset.observations.len() / d.max(1);
    if d == 0 || n == 0 {
        return Err(LearnError::Dataset("no observations to normalise".into()));
    }
    let mut mean = vec![0.0; d];
    for row in dataset.observations.chunks_exact(d) {
        mean.iter_mut().zip(row).for_each(|(m, x)| *m += x);
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut var = vec![0.0; d];
    for row in dataset.observations.chunks_exact(d) {
        var.iter_mut().zip(row).zip(&mean).for_each(|((v, x), m)| *v += (x - m) * (x - m));
    }
    let std = var.iter().map(|v| (v / n as f64).sqrt() + eps).collect();
    ObsNorm::new(mean, std, d)
}

/// Index of each network.
pub(crate) const ACTOR: usize = 0;
pub(crate) const Q1: usize = 1;
pub(crate) const Q2: usize = 2;
/// Names of the networks in exported tensors.
const NAMES: [&str; 3] = ["actor", "q1", "q2"];

/// One two-hidden-layer MLP in the layout of [`crate::nets::forward`]:
/// `[w0 (in x h), b0, w1 (h x h), b1, w2 (h x out), b2]`, row-major. Also used for its
/// gradients and Adam moments.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Mlp {
    pub input: usize,
    pub hidden: usize,
    pub output: usize,
    pub t: [Vec<f32>; 6],
}

impl Mlp {
    pub fn zeros(input: usize, hidden: usize, output: usize) -> Self {
        let sizes = [input * hidden, hidden, hidden * hidden, hidden, hidden * output, output];
        Self { input, hidden, output, t: sizes.map(|n| vec![0.0; n]) }
    }

    /// PyTorch's default `nn.Linear` initialisation: weights and biases uniform in
    /// `±1/sqrt(fan_in)`.
    pub fn init(rng: &mut ChaCha8Rng, input: usize, hidden: usize, output: usize) -> Self {
        let mut m = Self::zeros(input, hidden, output);
        for l in 0..3 {
            let (fan_in, _) = m.layer(l);
            let bound = 1.0 / (fan_in as f64).sqrt();
            for i in [2 * l, 2 * l + 1] {
                m.t[i].iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
            }
        }
        m
    }

    pub fn zeros_like(&self) -> Self {
        Self::zeros(self.input, self.hidden, self.output)
    }

    pub fn dims(&self) -> MlpDims {
        MlpDims { input: self.input, hidden: self.hidden, output: self.output }
    }

    pub fn view(&self) -> [&[f32]; 6] {
        std::array::from_fn(|i| self.t[i].as_slice())
    }

    pub fn view_mut(&mut self) -> [&mut [f32]; 6] {
        let [a, b, c, d, e, f] = &mut self.t;
        [a, b, c, d, e, f]
    }

    /// `(in, out)` of layer `l`.
    fn layer(&self, l: usize) -> (usize, usize) {
        [(self.input, self.hidden), (self.hidden, self.hidden), (self.hidden, self.output)][l]
    }

    /// Appends `NAME.L.weight` (PyTorch layout, `out x in`) and `NAME.L.bias` of each layer.
    pub fn export(&self, name: &str, out: &mut Vec<NamedArray>) {
        for l in 0..3 {
            let (i, o) = self.layer(l);
            let w = &self.t[2 * l];
            let mut values = vec![0f32; i * o];
            for r in 0..o {
                for c in 0..i {
                    values[r * i + c] = w[c * o + r];
                }
            }
            out.push(NamedArray { name: format!("{name}.{l}.weight"), shape: vec![o, i], values });
            out.push(NamedArray {
                name: format!("{name}.{l}.bias"),
                shape: vec![o],
                values: self.t[2 * l + 1].clone(),
            });
        }
    }

    /// A network of this one's widths read from `arrays` (as written by [`Mlp::export`]).
    pub fn import(&self, name: &str, arrays: &[NamedArray]) -> Result<Self> {
        let mut m = self.zeros_like();
        for l in 0..3 {
            let (i, o) = self.layer(l);
            let w = find(arrays, &format!("{name}.{l}.weight"), &[o, i])?;
            for r in 0..o {
                for c in 0..i {
                    m.t[2 * l][c * o + r] = w[r * i + c];
                }
            }
            m.t[2 * l + 1].copy_from_slice(find(arrays, &format!("{name}.{l}.bias"), &[o])?);
        }
        Ok(m)
    }

    /// `tanh` of the network's output for normalised observations `x` (`rows x input`).
    pub fn act(&self, x: &[f32]) -> Vec<f32> {
        let rows = x.len() / self.input;
        let mut acts = Acts::default();
        forward(self.dims(), self.view(), Mat::row_major(x, rows, self.input), self.output, &mut acts);
        acts.out.iter().map(|v| v.tanh()).collect()
    }
}

fn find<'a>(arrays: &'a [NamedArray], name: &str, shape: &[usize]) -> Result<&'a [f32]> {
    let a = arrays
        .iter()
        .find(|a| a.name == name)
        .ok_or_else(|| LearnError::Config(format!("state has no tensor `{name}`")))?;
    if a.shape != shape || a.values.len() != shape.iter().product::<usize>() {
        return Err(LearnError::Config(format!(
            "tensor `{name}` has shape {:?}, this learner needs {shape:?} (different widths or config?)",
            a.shape
        )));
    }
    Ok(&a.values)
}

/// One network's Adam step and, with `target`, the Polyak update of its target afterwards.
pub(crate) struct AdamJob<'a> {
    pub p: &'a mut Mlp,
    pub g: &'a Mlp,
    pub m: &'a mut Mlp,
    pub v: &'a mut Mlp,
    pub target: Option<&'a mut Mlp>,
    pub lr: f64,
    /// The optimiser's step count (from 1).
    pub step: u64,
}

/// Adam hyper-parameters and the Polyak rate.
#[derive(Clone, Copy)]
pub(crate) struct AdamRule {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub tau: f64,
}

/// Runs `jobs` in one parallel pass over pieces of every tensor.
pub(crate) fn adam_polyak(jobs: Vec<AdamJob>, rule: AdamRule) {
    /// Elements per parallel task.
    const PIECE: usize = 1 << 14;
    let mut pieces = Vec::new();
    for job in jobs {
        let AdamJob { p, g, m, v, target, lr, step } = job;
        let mut targets = target.map(|t| t.view_mut().into_iter());
        for (((p, g), m), v) in p.view_mut().into_iter().zip(g.view()).zip(m.view_mut()).zip(v.view_mut()) {
            let mut t = targets.as_mut().and_then(|t| t.next()).map(|t| t.chunks_mut(PIECE));
            let split = p.chunks_mut(PIECE).zip(g.chunks(PIECE)).zip(m.chunks_mut(PIECE)).zip(v.chunks_mut(PIECE));
            for (((p, g), m), v) in split {
                pieces.push((p, g, m, v, t.as_mut().and_then(|t| t.next()), lr, step));
            }
        }
    }
    pieces.into_par_iter().for_each(|(p, g, m, v, target, lr, step)| {
        flush_subnormals(|| adam_piece(p, g, m, v, target, lr, step, rule));
    });
}

/// One piece of [`adam_polyak`] (compiled for AVX2 too, chosen at run time; the same
/// operations in the same order, so the same results).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn adam_piece(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    target: Option<&mut [f32]>,
    lr: f64,
    step: u64,
    rule: AdamRule,
) {
    adam_fused(p, g, m, v, &[lr], p.len(), step, rule.beta1, rule.beta2, rule.eps);
    if let Some(t) = target {
        let tau = rule.tau as f32;
        t.iter_mut().zip(p.iter()).for_each(|(t, p)| *t = *t * (1.0 - tau) + *p * tau);
    }
}

/// Checks a batch's array lengths.
pub(crate) fn check_batch(batch: &Batch, o: usize, a: usize) -> Result<()> {
    let b = batch.size;
    if b == 0
        || batch.observations.len() != b * o
        || batch.next_observations.len() != b * o
        || batch.actions.len() != b * a
        || batch.rewards.len() != b
        || batch.not_done.len() != b
    {
        return Err(LearnError::Dataset(format!(
            "batch of {b} rows has arrays of the wrong length for obs {o}, action {a}"
        )));
    }
    Ok(())
}

/// Normalised observations for [`Learner::act`], after checking their width.
pub(crate) fn act_input(norm: &ObsNorm, observations: &[f64], obs_dim: usize) -> Result<Vec<f32>> {
    if observations.is_empty() || observations.len() % obs_dim != 0 {
        return Err(LearnError::Eval(format!(
            "{} observation values are not rows of width {obs_dim}",
            observations.len()
        )));
    }
    Ok(norm.apply(observations, obs_dim))
}

/// The clipped target policy smoothing noise `clamp(σ ε, -c, c)` of update `step`, `n` values:
/// standard normals (Box-Muller) from a ChaCha8 stream keyed by `(seed, step)`.
pub(crate) fn target_noise(seed: u64, step: u64, n: usize, sigma: f64, clip: f64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7d3b_c0de_5eab_0001);
    rng.set_stream(step);
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        // u1 in (0, 1], so the log is finite.
        let u1 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        out.push(r * c);
        out.push(r * s);
    }
    out.truncate(n);
    out.into_iter().map(|z| (sigma * z).clamp(-clip, clip) as f32).collect()
}

/// A network's tensors on `dev`: `[w0 [in, h], b0 [1, h], w1, b1, w2 [h, out], b2 [1, out]]`.
pub(crate) fn burn_net(m: &Mlp, dev: &Device) -> [Tensor<2>; 6] {
    let shapes =
        [[m.input, m.hidden], [1, m.hidden], [m.hidden, m.hidden], [1, m.hidden], [m.hidden, m.output], [1, m.output]];
    std::array::from_fn(|i| Tensor::from_data(TensorData::new(m.t[i].clone(), shapes[i]), dev))
}

pub(crate) fn burn_mlp(p: &[Tensor<2>; 6], x: Tensor<2>) -> Tensor<2> {
    let h = relu(x.matmul(p[0].clone()) + p[1].clone());
    let h = relu(h.matmul(p[2].clone()) + p[3].clone());
    h.matmul(p[4].clone()) + p[5].clone()
}

pub(crate) fn internal(what: String) -> LearnError {
    LearnError::Config(format!("internal: {what}"))
}

/// The gradients of `tracked` (made from `like` by [`burn_net`]) out of `grads`.
pub(crate) fn burn_grads(tracked: &[Tensor<2>; 6], grads: &mut Gradients, like: &Mlp) -> Result<Mlp> {
    let mut g = like.zeros_like();
    for (i, p) in tracked.iter().enumerate() {
        let t = p.grad_remove(grads).ok_or_else(|| internal(format!("no gradient for tensor {i}")))?;
        g.t[i] = t.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("gradient {i}: {e:?}")))?;
    }
    Ok(g)
}

pub(crate) fn to_host(t: Tensor<1>) -> Result<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("reading statistics: {e:?}")))
}

fn matrix(v: &[f32], rows: usize, cols: usize, dev: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), dev)
}

/// Twin-critic loss `mean (q1 - y)² + mean (q2 - y)²`.
pub fn twin_critic_loss(q1: Tensor<2>, q2: Tensor<2>, y: Tensor<2>) -> Tensor<1> {
    let d1 = q1 - y.clone();
    let d2 = q2 - y;
    (d1.clone() * d1).mean() + (d2.clone() * d2).mean()
}

/// Behaviour cloning loss `mean (π - a)²` over every element (PyTorch's `F.mse_loss`).
pub fn bc_loss(pi: Tensor<2>, actions: Tensor<2>) -> Tensor<1> {
    let d = pi - actions;
    (d.clone() * d).mean()
}

/// TD3+BC's actor loss `-λ mean(q) + mean (π - a)²` with `λ = α / mean |q|` detached; returns
/// `(loss, λ)`.
pub fn td3bc_actor_loss(q: Tensor<2>, pi: Tensor<2>, actions: Tensor<2>, alpha: f64) -> (Tensor<1>, Tensor<1>) {
    let lambda = q.clone().detach().inner().abs().mean().recip().mul_scalar(alpha);
    let loss = (q.mean() * lambda.clone()).neg() + bc_loss(pi, actions);
    (loss, lambda)
}

/// The actor's gradient by burn's autodiff at `actor`: TD3+BC's loss with `critic = Some((Q1,
/// α))`, behaviour cloning's alone with `None`. Returns the gradient and `[loss, bc loss, λ]`.
pub(crate) fn burn_actor_gradients(
    dev: &Device,
    actor: &Mlp,
    critic: Option<(&Mlp, f64)>,
    batch: &Batch,
) -> Result<(Mlp, [f64; 3])> {
    let (b, o, a) = (batch.size, actor.input, actor.output);
    let s = matrix(&batch.observations, b, o, dev);
    let actions = matrix(&batch.actions, b, a, dev);
    let tracked = burn_net(actor, dev).map(|p| p.autodiff().require_grad());
    let pi = burn_mlp(&tracked, s.clone()).tanh();
    let (loss, bc, lambda) = match critic {
        Some((q1, alpha)) => {
            let q1 = burn_net(q1, dev);
            let x = Tensor::cat(vec![s.autodiff(), pi.clone()], 1);
            let q = burn_mlp(&q1, x);
            let (loss, lambda) = td3bc_actor_loss(q, pi.clone(), actions.clone(), alpha);
            (loss, bc_loss(pi, actions).detach().inner(), lambda)
        }
        None => {
            let loss = bc_loss(pi, actions);
            let bc = loss.clone().detach().inner();
            (loss, bc, Tensor::zeros([1], dev))
        }
    };
    let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), bc, lambda], 0))?;
    let mut grads = loss.backward();
    let g = burn_grads(&tracked, &mut grads, actor)?;
    Ok((g, std::array::from_fn(|i| stats[i] as f64)))
}

/// TD3+BC learner state: actor, twin critics, their targets, Adam moments and the step count.
pub struct Td3BcAgent {
    cfg: Td3BcConfig,
    obs_dim: usize,
    action_dim: usize,
    seed: u64,
    step: u64,
    device: Device,
    /// Actor, Q1, Q2.
    nets: [Mlp; 3],
    targets: [Mlp; 3],
    adam_m: [Mlp; 3],
    adam_v: [Mlp; 3],
    obs_norm: ObsNorm,
    /// `[actor loss, bc loss, λ]` of the latest actor update.
    last_actor: [f64; 3],
    ws: fused::Workspace,
    /// The burn path's gradients (the fused path keeps its own in `ws`).
    critic_grads: [Mlp; 2],
    actor_grads: Mlp,
}

impl Td3BcAgent {
    /// A freshly initialised learner (PyTorch's default `Linear` initialisation from `seed`;
    /// the targets are copies). `seed` also keys the target policy noise, so a resumed run must
    /// be built with the seed of the original before [`Learner::import`].
    pub fn new(cfg: Td3BcConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if obs_dim == 0 || action_dim == 0 {
            return Err(LearnError::Config(format!(
                "obs_dim and action_dim must be positive, got {obs_dim} and {action_dim}"
            )));
        }
        let device = cfg.backend.device()?;
        let h = cfg.hidden_size;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7d3b_c1a1_71a1_0002);
        let actor = Mlp::init(&mut rng, obs_dim, h, action_dim);
        let q1 = Mlp::init(&mut rng, obs_dim + action_dim, h, 1);
        let q2 = Mlp::init(&mut rng, obs_dim + action_dim, h, 1);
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
    pub fn config(&self) -> &Td3BcConfig {
        &self.cfg
    }

    /// The seed of the initialisation and of the target policy noise.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The critics' gradients into `self.ws` (fused) or `self.critic_grads` (burn), and
    /// `[critic loss, mean Q1(s, a)]`.
    fn critic_gradients(&mut self, batch: &Batch, noise: &[f32]) -> Result<[f64; 2]> {
        match self.cfg.backend {
            GradientBackend::Fused => {
                let (nets, targets) = (&self.nets, &self.targets);
                Ok(fused::critic_gradients(&self.cfg, nets, targets, batch, noise, &mut self.ws))
            }
            _ => {
                let (g, s) = self.burn_critic_gradients(batch, noise)?;
                self.critic_grads = g;
                Ok(s)
            }
        }
    }

    /// The actor's gradient (at the current critic) into `self.ws` or `self.actor_grads`, and
    /// `[actor loss, bc loss, λ]`.
    fn actor_gradients(&mut self, batch: &Batch) -> Result<[f64; 3]> {
        let critic = Some((&self.nets[Q1], self.cfg.alpha));
        match self.cfg.backend {
            GradientBackend::Fused => Ok(fused::actor_gradients(&self.nets[ACTOR], critic, batch, &mut self.ws.actor)),
            _ => {
                let (g, s) = burn_actor_gradients(&self.device, &self.nets[ACTOR], critic, batch)?;
                self.actor_grads = g;
                Ok(s)
            }
        }
    }

    /// [`Td3BcAgent::critic_gradients`] by burn's autodiff.
    fn burn_critic_gradients(&self, batch: &Batch, noise: &[f32]) -> Result<([Mlp; 2], [f64; 2])> {
        let (b, o, a) = (batch.size, self.obs_dim, self.action_dim);
        let dev = &self.device;
        let s = matrix(&batch.observations, b, o, dev);
        let s2 = matrix(&batch.next_observations, b, o, dev);
        let actions = matrix(&batch.actions, b, a, dev);
        let col = |v: &[f32]| matrix(v, b, 1, dev);
        // The target, without autodiff.
        let next_pi = burn_mlp(&burn_net(&self.targets[ACTOR], dev), s2.clone()).tanh();
        let next_a = (next_pi + matrix(noise, b, a, dev)).clamp(-1.0, 1.0);
        let xn = Tensor::cat(vec![s2, next_a], 1);
        let tq1 = burn_mlp(&burn_net(&self.targets[Q1], dev), xn.clone());
        let tq2 = burn_mlp(&burn_net(&self.targets[Q2], dev), xn);
        let y = col(&batch.rewards) + col(&batch.not_done) * tq1.min_pair(tq2).mul_scalar(self.cfg.discount);

        let x = Tensor::cat(vec![s, actions], 1);
        let p1 = burn_net(&self.nets[Q1], dev).map(|p| p.autodiff().require_grad());
        let p2 = burn_net(&self.nets[Q2], dev).map(|p| p.autodiff().require_grad());
        let q1 = burn_mlp(&p1, x.clone());
        let q2 = burn_mlp(&p2, x);
        let loss = twin_critic_loss(q1.clone(), q2, y);
        let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), q1.detach().inner().mean()], 0))?;
        let mut grads = loss.backward();
        let g1 = burn_grads(&p1, &mut grads, &self.nets[Q1])?;
        let g2 = burn_grads(&p2, &mut grads, &self.nets[Q2])?;
        Ok(([g1, g2], [stats[0] as f64, stats[1] as f64]))
    }

    fn rule(&self) -> AdamRule {
        AdamRule { beta1: self.cfg.adam_beta1, beta2: self.cfg.adam_beta2, eps: self.cfg.adam_eps, tau: self.cfg.tau }
    }
}

impl Learner for Td3BcAgent {
    /// One TD3+BC step (see the module doc). Statistics: `critic_loss`, `q_mean` (mean
    /// `Q1(s, a)` before the step), and of the latest actor update (every `policy_delay`
    /// steps; zeros before the first): `actor_loss`, `bc_loss`, `lambda`.
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        check_batch(batch, self.obs_dim, self.action_dim)?;
        let t = self.step + 1;
        let noise =
            target_noise(self.seed, t, batch.size * self.action_dim, self.cfg.policy_noise, self.cfg.noise_clip);
        let [critic_loss, q_mean] = flush_subnormals(|| self.critic_gradients(batch, &noise))?;
        let actor_step = t % self.cfg.policy_delay == 0;
        let rule = self.rule();
        let fused = self.cfg.backend == GradientBackend::Fused;
        {
            let [_, n1, n2] = &mut self.nets;
            let [_, t1, t2] = &mut self.targets;
            let [_, m1, m2] = &mut self.adam_m;
            let [_, v1, v2] = &mut self.adam_v;
            let [g1, g2] = if fused { &self.ws.critic_grads } else { &self.critic_grads };
            let lr = self.cfg.critic_lr;
            let jobs = vec![
                AdamJob { p: n1, g: g1, m: m1, v: v1, target: actor_step.then_some(t1), lr, step: t },
                AdamJob { p: n2, g: g2, m: m2, v: v2, target: actor_step.then_some(t2), lr, step: t },
            ];
            adam_polyak(jobs, rule);
        }
        if actor_step {
            self.last_actor = flush_subnormals(|| self.actor_gradients(batch))?;
            let g = if fused { &self.ws.actor.grads } else { &self.actor_grads };
            let job = AdamJob {
                p: &mut self.nets[ACTOR],
                g,
                m: &mut self.adam_m[ACTOR],
                v: &mut self.adam_v[ACTOR],
                target: Some(&mut self.targets[ACTOR]),
                lr: self.cfg.actor_lr,
                step: t / self.cfg.policy_delay,
            };
            adam_polyak(vec![job], rule);
        }
        self.step = t;
        let [actor_loss, bc_loss, lambda] = self.last_actor;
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
            ("bc_loss", bc_loss),
            ("lambda", lambda),
        ])
    }

    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let x = act_input(&self.obs_norm, observations, self.obs_dim)?;
        Ok(self.nets[ACTOR].act(&x).into_iter().map(f64::from).collect())
    }

    /// `actor`, `q1`, `q2`, `target_*` of each, `adam_m.*` and `adam_v.*` of each online
    /// network; layers `0..3`, weights `out x in`.
    fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        for (k, name) in NAMES.iter().enumerate() {
            self.nets[k].export(name, &mut out);
        }
        for (k, name) in NAMES.iter().enumerate() {
            self.targets[k].export(&format!("target_{name}"), &mut out);
        }
        for (prefix, group) in [("adam_m", &self.adam_m), ("adam_v", &self.adam_v)] {
            for (k, name) in NAMES.iter().enumerate() {
                group[k].export(&format!("{prefix}.{name}"), &mut out);
            }
        }
        out
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let read = |prefix: &str, group: &[Mlp; 3]| -> Result<[Mlp; 3]> {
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
pub(crate) mod tests;
