//! ReBRAC's gradients by burn's autodiff: the reference the fused gradients are checked
//! against, and the `burn`, `wgpu` and `cuda` backends.

use burn::tensor::{Device, Tensor};

use super::config::RebracConfig;
use crate::algos::actor_critic::{ACTOR, Q1, Q2};
use crate::error::Result;
use crate::nets::burn::{deep_apply, deep_gradients, deep_tensors, matrix, to_host};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::Batch;

/// Ensemble critic loss `Σ_k mean (q_k - y)²` (TD3+BC's twin-critic loss).
pub use crate::algos::actor_critic::twin_critic_loss as critic_loss;

/// The critics' gradients and `[critic loss, mean min Q]` by burn's autodiff (see
/// [`super::fused::critic_gradients`]).
pub(crate) fn critic_gradients(
    cfg: &RebracConfig,
    dev: &Device,
    nets: &[DeepMlp; 3],
    targets: &[DeepMlp; 3],
    batch: &Batch,
    noise: &[f32],
) -> Result<([DeepMlp; 2], [f64; 2])> {
    let (b, o, a) = (batch.size, nets[ACTOR].input, nets[ACTOR].output);
    let s = matrix(&batch.observations, b, o, dev);
    let s2 = matrix(&batch.next_observations, b, o, dev);
    let actions = matrix(&batch.actions, b, a, dev);
    let col = |v: &[f32]| matrix(v, b, 1, dev);
    // The target, without autodiff.
    let next_pi = deep_apply(&targets[ACTOR], &deep_tensors(&targets[ACTOR], dev), s2.clone()).tanh();
    let next_a = (next_pi + matrix(noise, b, a, dev)).clamp(-1.0, 1.0);
    let e = next_a.clone() - matrix(&batch.next_actions, b, a, dev);
    let penalty = (e.clone() * e).sum_dim(1);
    let xn = Tensor::cat(vec![s2, next_a], 1);
    let tq1 = deep_apply(&targets[Q1], &deep_tensors(&targets[Q1], dev), xn.clone());
    let tq2 = deep_apply(&targets[Q2], &deep_tensors(&targets[Q2], dev), xn);
    let next_q = tq1.min_pair(tq2) - penalty.mul_scalar(cfg.critic_bc_coef);
    let y = col(&batch.rewards) + col(&batch.not_done) * next_q.mul_scalar(cfg.discount);

    let x = Tensor::cat(vec![s, actions], 1);
    let track = |m: &DeepMlp| deep_tensors(m, dev).into_iter().map(|p| p.autodiff().require_grad()).collect::<Vec<_>>();
    let (p1, p2) = (track(&nets[Q1]), track(&nets[Q2]));
    let q1 = deep_apply(&nets[Q1], &p1, x.clone());
    let q2 = deep_apply(&nets[Q2], &p2, x);
    let q_min = q1.clone().detach().inner().min_pair(q2.clone().detach().inner()).mean();
    let loss = critic_loss(q1, q2, y);
    let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), q_min], 0))?;
    let mut grads = loss.backward();
    let g1 = deep_gradients(&p1, &mut grads, &nets[Q1])?;
    let g2 = deep_gradients(&p2, &mut grads, &nets[Q2])?;
    Ok(([g1, g2], [stats[0] as f64, stats[1] as f64]))
}

/// ReBRAC's actor loss `mean(β Σ (π - a)² - λ q)` for `q = min(Q1, Q2)(s, π)`, with `λ = 1 /
/// mean |q|` detached (`normalize_q`) or 1; returns `(loss, mean penalty, λ)`.
pub fn actor_loss(q: Tensor<2>, pi: Tensor<2>, actions: Tensor<2>, beta: f64, normalize_q: bool) -> [Tensor<1>; 3] {
    let lambda =
        if normalize_q { q.clone().detach().inner().abs().mean().recip() } else { Tensor::ones([1], &q.device()) };
    let e = pi - actions;
    let penalty = (e.clone() * e).sum_dim(1);
    let mean_penalty = penalty.clone().detach().inner().mean();
    // mean(β p - λ q) = β mean p - λ mean q, λ a constant.
    let loss = penalty.mean().mul_scalar(beta) - q.mean() * lambda.clone();
    [loss, mean_penalty, lambda]
}

/// The actor's gradient and `[actor loss, mean penalty, λ]` by burn's autodiff (see
/// [`super::fused::actor_gradients`]).
pub(crate) fn actor_gradients(
    cfg: &RebracConfig,
    dev: &Device,
    nets: &[DeepMlp; 3],
    batch: &Batch,
) -> Result<(DeepMlp, [f64; 3])> {
    let actor = &nets[ACTOR];
    let (b, o, a) = (batch.size, actor.input, actor.output);
    let s = matrix(&batch.observations, b, o, dev);
    let actions = matrix(&batch.actions, b, a, dev);
    let tracked: Vec<_> = deep_tensors(actor, dev).into_iter().map(|p| p.autodiff().require_grad()).collect();
    let pi = deep_apply(actor, &tracked, s.clone()).tanh();
    let x = Tensor::cat(vec![s.autodiff(), pi.clone()], 1);
    let q1 = deep_apply(&nets[Q1], &deep_tensors(&nets[Q1], dev), x.clone());
    let q2 = deep_apply(&nets[Q2], &deep_tensors(&nets[Q2], dev), x);
    let [loss, penalty, lambda] = actor_loss(q1.min_pair(q2), pi, actions, cfg.actor_bc_coef, cfg.normalize_q);
    let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), penalty, lambda], 0))?;
    let mut grads = loss.backward();
    let g = deep_gradients(&tracked, &mut grads, actor)?;
    Ok((g, std::array::from_fn(|i| stats[i] as f64)))
}
