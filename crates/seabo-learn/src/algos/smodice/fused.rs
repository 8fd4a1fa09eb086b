//! SMODICE's update gradients on host buffers, every derivative written out by hand.
//!
//! The rewards are the batch's: the trainer labels every row once with the fixed
//! discriminator's logits ([`crate::learner::Learner::own_rewards`]), the numbers the authors'
//! loop recomputes for every minibatch. The work splits in two halves of about equal cost, one
//! per thread: the value on the initial states and the data's `s'` (`2B` rows) on one, the
//! actor and the value on the data's `s` (`B` rows) on the other; the value's two parameter
//! gradients are summed.
//!
//! The actor's loss at one row and action dimension, with `μ`, `ℓ` the clipped mean and log
//! standard deviation, `σ = exp ℓ`:
//! - the data action `a`, `u = atanh(clip(a, ±(1 - ε)))`, `z = (u - μ)/σ`: the weighted
//!   `-w log π(a|s)` has `∂/∂μ = -w z/σ`, `∂/∂ℓ = -w (z² - 1)`;
//! - the sampled `ã = tanh(ũ)`, `ũ = μ + σ ξ`: `α log π(ã|s) = α (-ξ²/2 - ℓ - log √2π -
//!   log(1 - ã² + ε))` has `∂/∂μ = α k`, `∂/∂ℓ = α (k σ ξ - 1)`, `k = 2 ã (1 - ã²) / (1 - ã² + ε)`
//!   (the Gaussian's own term is constant along the reparameterisation).
//!
//! The clips pass the gradient inside their range (ends included) and block it outside.
//!
//! The math is [`super::agent`]'s losses; the tests check these gradients against burn's
//! autodiff ([`super::reference`]).

use super::config::{Divergence, SmodiceConfig};
use super::state::{named_stats, Draws, State, Trained, EPS};
use crate::learner::Stats;
use crate::nets::deep_mlp::{backward, forward, Acts, DeepMlp, Scratch};
use crate::nets::host::{flush_subnormals, Batch, Mat};
use crate::nets::network::Network;

/// One network's buffers: its input rows, activations, output gradient and scratch.
#[derive(Default)]
struct NetBuffers {
    x: Vec<f32>,
    acts: Acts,
    dout: Vec<f32>,
    scratch: Scratch,
}

/// Buffers of one update.
pub(crate) struct Workspace {
    /// The value on the initial states and the data's `s'`.
    value_ahead: NetBuffers,
    /// The value on the data's `s`.
    value_now: NetBuffers,
    actor: NetBuffers,
    /// The value's parameter gradient from its rows on `s` (added to `grads.value`).
    value_now_grads: DeepMlp,
    /// The gradients of every trained value.
    pub grads: Trained,
}

impl Workspace {
    pub fn new(like: &Trained) -> Self {
        Self {
            value_ahead: NetBuffers::default(),
            value_now: NetBuffers::default(),
            actor: NetBuffers::default(),
            value_now_grads: like.value.zeros_like(),
            grads: like.zeros_like(),
        }
    }
}

/// The value's loss terms given the residuals `e`: `v_loss1` (`log mean exp e`, or χ²'s
/// `mean (e²/2 + e)`), its gradient with respect to each `e`, and the actor's weights
/// (`exp e`, or `relu(e + 1)`).
pub(crate) fn divergence_terms(f: Divergence, e: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
    let b = e.len() as f64;
    match f {
        Divergence::Kl => {
            let top = e.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x));
            let sum: f64 = e.iter().map(|&x| (x - top).exp()).sum();
            let de = e.iter().map(|&x| (x - top).exp() / sum).collect();
            (top + (sum / b).ln(), de, e.iter().map(|&x| x.exp()).collect())
        }
        Divergence::Chi => {
            let loss = e.iter().map(|&x| 0.5 * x * x + x).sum::<f64>() / b;
            (loss, e.iter().map(|&x| (x + 1.0) / b).collect(), e.iter().map(|&x| (x + 1.0).max(0.0)).collect())
        }
    }
}

/// The value's forward on the rows of `parts`, one after the other.
fn value_forward(net: &DeepMlp, parts: &[&[f32]], buf: &mut NetBuffers) {
    buf.x.clear();
    parts.iter().for_each(|p| buf.x.extend_from_slice(p));
    forward(net, Mat::row_major(&buf.x, buf.x.len() / net.input, net.input), &mut buf.acts);
}

/// After [`value_forward`]: the parameter gradients into `g` for the output gradients `dout`
/// of its rows.
fn value_backward(net: &DeepMlp, dout: Vec<f32>, buf: &mut NetBuffers, g: &mut DeepMlp) {
    buf.dout = dout;
    let x = Mat::row_major(&buf.x, buf.dout.len(), net.input);
    backward(net, x, &buf.acts, &buf.dout, Some(g), None, &mut buf.scratch);
}

/// The actor's terms of one update.
pub(crate) struct ActorTerms {
    /// `-mean(w log π(a|s)) + α mean log π(ã|s)` (without the constraint, no second term).
    pub loss: f64,
    /// `mean log π(ã|s)`.
    pub sampled_log_prob: f64,
}

/// After the actor's forward on the data's states: its loss with the weights `w` and the
/// entropy coefficient `alpha` (`None`: no entropy term), and its gradients into `g`.
fn actor_backward(
    cfg: &SmodiceConfig,
    net: &DeepMlp,
    batch: &Batch,
    w: &[f64],
    alpha: Option<f64>,
    noise: &[f32],
    buf: &mut NetBuffers,
    g: &mut DeepMlp,
) -> ActorTerms {
    let (b, a) = (batch.size, net.output / 2);
    let (mc, lo, hi) = (cfg.mean_clip as f32, cfg.log_std_min as f32, cfg.log_std_max as f32);
    buf.dout.resize(b * 2 * a, 0.0);
    let half_log_tau = 0.5 * std::f64::consts::TAU.ln();
    let eps = EPS as f64;
    let (mut weighted, mut sampled) = (0.0, 0.0);
    let inv_b = 1.0 / b as f64;
    for i in 0..b {
        let out = &buf.acts.out[i * 2 * a..(i + 1) * 2 * a];
        let d = &mut buf.dout[i * 2 * a..(i + 1) * 2 * a];
        let (mut log_p, mut log_q) = (0.0, 0.0);
        for j in 0..a {
            let (mu_raw, ls_raw) = (out[j], out[a + j]);
            let (mu, ls) = (mu_raw.clamp(-mc, mc) as f64, ls_raw.clamp(lo, hi) as f64);
            let sigma = ls.exp();
            // the data's action
            let raw = batch.actions[i * a + j];
            let u = (raw.clamp(-1.0 + EPS, 1.0 - EPS) as f64).atanh();
            let z = (u - mu) / sigma;
            log_p += -0.5 * z * z - ls - half_log_tau - (1.0 - (raw * raw) as f64 + eps).ln();
            let mut d_mu = -w[i] * inv_b * z / sigma;
            let mut d_ls = -w[i] * inv_b * (z * z - 1.0);
            // the sampled action
            let xi = noise[i * a + j] as f64;
            let t = (mu + sigma * xi).tanh();
            let s = 1.0 - t * t;
            log_q += -0.5 * xi * xi - ls - half_log_tau - (s + eps).ln();
            if let Some(alpha) = alpha {
                let k = 2.0 * t * s / (s + eps);
                d_mu += alpha * inv_b * k;
                d_ls += alpha * inv_b * (k * sigma * xi - 1.0);
            }
            let inside = |x: f32, lo: f32, hi: f32| lo <= x && x <= hi;
            d[j] = if inside(mu_raw, -mc, mc) { d_mu as f32 } else { 0.0 };
            d[a + j] = if inside(ls_raw, lo, hi) { d_ls as f32 } else { 0.0 };
        }
        weighted += w[i] * log_p * inv_b;
        sampled += log_q * inv_b;
    }
    backward(
        net,
        Mat::row_major(&batch.observations, b, net.input),
        &buf.acts,
        &buf.dout,
        Some(g),
        None,
        &mut buf.scratch,
    );
    ActorTerms { loss: -weighted + alpha.map_or(0.0, |al| al * sampled), sampled_log_prob: sampled }
}

/// The gradients of the three parts at the state the step starts from into `ws.grads`, and
/// the step's statistics; `target_entropy` is the entropy target for the actions' width.
pub(crate) fn gradients(
    cfg: &SmodiceConfig,
    st: &State,
    batch: &Batch,
    d: &Draws,
    target_entropy: f64,
    ws: &mut Workspace,
) -> Stats {
    let p = &st.trained;
    let b = batch.size;
    let Workspace { value_ahead, value_now, actor, value_now_grads, grads } = ws;
    let (obs, rewards) = (&batch.observations, &batch.rewards);
    rayon::join(
        || {
            flush_subnormals(|| {
                value_forward(&p.value, &[&batch.initial_observations, &batch.next_observations], value_ahead)
            })
        },
        || {
            flush_subnormals(|| {
                forward(&p.actor, Mat::row_major(obs, b, p.actor.input), &mut actor.acts);
                value_forward(&p.value, &[obs], value_now);
            })
        },
    );
    let (init, next, now) = (&value_ahead.acts.out[..b], &value_ahead.acts.out[b..], &value_now.acts.out);
    let e: Vec<f64> = (0..b)
        .map(|i| rewards[i] as f64 + batch.not_done[i] as f64 * cfg.discount * next[i] as f64 - now[i] as f64)
        .collect();
    let (v_loss1, de, weights) = divergence_terms(cfg.divergence, &e);
    let v_loss0 = (1.0 - cfg.discount) * init.iter().map(|&x| x as f64).sum::<f64>() / b as f64;
    let log_alpha = p.log_ent_coeff[0] as f64;
    let alpha = cfg.entropy_constraint.then(|| log_alpha.exp());
    // the value's output gradients: (1 - γ)/B at s₀, γ (1 - done) ∂/∂e at s', -∂/∂e at s
    let gamma = cfg.discount;
    let mut d_ahead = vec![((1.0 - gamma) / b as f64) as f32; b];
    d_ahead.extend((0..b).map(|i| (gamma * batch.not_done[i] as f64 * de[i]) as f32));
    let d_now: Vec<f32> = de.iter().map(|&d| -d as f32).collect();
    let (terms, ()) = rayon::join(
        || {
            flush_subnormals(|| {
                value_backward(&p.value, d_now, value_now, value_now_grads);
                actor_backward(cfg, &p.actor, batch, &weights, alpha, &d.noise, actor, &mut grads.actor)
            })
        },
        || flush_subnormals(|| value_backward(&p.value, d_ahead, value_ahead, &mut grads.value)),
    );
    // the two halves' value gradients, plus the weight decay `v_l2_reg · p`
    let wd = cfg.v_l2_reg as f32;
    for ((g, h), w) in grads.value.t.iter_mut().zip(&value_now_grads.t).zip(&p.value.t) {
        g.iter_mut().zip(h).zip(w).for_each(|((g, h), w)| *g += h + wd * w);
    }
    // ent_coeff_loss = -log α · (mean log π(ã|s) + target), its gradient in log α
    let ent_target = terms.sampled_log_prob + target_entropy;
    grads.log_ent_coeff[0] = if cfg.entropy_constraint { -ent_target as f32 } else { 0.0 };
    let mean = |x: &[f64]| x.iter().sum::<f64>() / b as f64;
    let reward_mean = rewards.iter().map(|&r| r as f64).sum::<f64>() / b as f64;
    named_stats(
        [
            v_loss0 + v_loss1,
            v_loss0,
            v_loss1,
            terms.loss,
            terms.sampled_log_prob,
            mean(&weights),
            reward_mean,
            log_alpha.exp(),
            -log_alpha * ent_target,
        ],
        cfg.entropy_constraint,
    )
}
