//! SMODICE's gradients by burn's autodiff: the reference the fused gradients are checked
//! against, and the `burn`, `wgpu` and `cuda` backends. Each loss is written as the authors'
//! `smodice_pytorch.py` and `discriminator_pytorch.py` write it; the discriminator's gradient
//! penalty takes its input gradient as the product `W₀ (s₀ ⊙ W₁ (s₁ ⊙ w₂))` of tensors of the
//! forward pass, so that one backward pass gives its second derivatives.

use burn::tensor::activation::softplus;
use burn::tensor::{Device, Tensor};

use super::config::{Divergence, SmodiceConfig};
use super::state::{named_stats, Draws, State, Trained, DISC_STATS, EPS};
use crate::error::Result;
use crate::learner::Stats;
use crate::nets::burn::{deep_apply, deep_gradients, deep_tensors, matrix, to_host};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::Batch;

/// The values of a tensor.
fn values(t: Tensor<1>) -> Result<Vec<f64>> {
    Ok(to_host(t)?.into_iter().map(|v| v as f64).collect())
}

/// The gradients of the value, the actor and the entropy coefficient and the statistics of
/// one update (see [`super::fused::gradients`]).
pub(crate) fn gradients(
    cfg: &SmodiceConfig,
    dev: &Device,
    st: &State,
    batch: &Batch,
    d: &Draws,
    target_entropy: f64,
) -> Result<(Trained, Stats)> {
    let p = &st.trained;
    let (b, o, a) = (batch.size, p.value.input, p.actor.output / 2);
    let m = |v: &[f32], w: usize| matrix(v, b, w, dev);
    let track = |t: Tensor<2>| t.autodiff().require_grad();
    let mut g = p.zeros_like();

    // The rewards: the batch's (the fixed discriminator's logits, labelled by the trainer).
    let reward = m(&batch.rewards, 1);

    // The value.
    let vt: Vec<_> = deep_tensors(&p.value, dev).into_iter().map(track).collect();
    let v = |x: &[f32]| deep_apply(&p.value, &vt, m(x, o).autodiff());
    let (v_init, v_next, v_now) = (v(&batch.initial_observations), v(&batch.next_observations), v(&batch.observations));
    let e = reward.clone().autodiff() + (m(&batch.not_done, 1).autodiff() * v_next).mul_scalar(cfg.discount) - v_now;
    let v_loss0 = v_init.mean().mul_scalar(1.0 - cfg.discount);
    let (v_loss1, w) = match cfg.divergence {
        Divergence::Kl => {
            let top = e.clone().detach().max_dim(0);
            let lse = (e.clone() - top.clone()).exp().mean_dim(0).log() + top;
            (lse.reshape([1]), e.clone().detach().exp())
        }
        Divergence::Chi => {
            let f = (e.clone() * e.clone()).mul_scalar(0.5) + e.clone();
            (f.mean(), e.clone().detach().add_scalar(1.0).clamp_min(0.0))
        }
    };
    let v_loss = v_loss0.clone() + v_loss1.clone();
    let stats_v = values(Tensor::cat(
        vec![
            v_loss.clone().detach().inner(),
            v_loss0.detach().inner(),
            v_loss1.detach().inner(),
            w.clone().detach().inner().mean(),
        ],
        0,
    ))?;
    let mut grads = v_loss.backward();
    g.value = deep_gradients(&vt, &mut grads, &p.value)?;
    let decay = cfg.v_l2_reg as f32;
    for (g, p) in g.value.t.iter_mut().zip(&p.value.t) {
        g.iter_mut().zip(p).for_each(|(g, p)| *g += decay * p);
    }

    // The actor: weighted log-likelihood of the data's actions, and the entropy term.
    let at: Vec<_> = deep_tensors(&p.actor, dev).into_iter().map(track).collect();
    let out = deep_apply(&p.actor, &at, m(&batch.observations, o).autodiff());
    let mc = cfg.mean_clip;
    let mean = out.clone().narrow(1, 0, a).clamp(-mc, mc);
    let log_std = out.narrow(1, a, a).clamp(cfg.log_std_min, cfg.log_std_max);
    let std = log_std.clone().exp();
    let log_normal = |x: Tensor<2>| {
        let z = (x - mean.clone()) / std.clone();
        (z.clone() * z).mul_scalar(-0.5) - log_std.clone() - 0.5 * std::f32::consts::TAU.ln()
    };
    let pre_tanh: Vec<f32> = batch.actions.iter().map(|&x| x.clamp(-1.0 + EPS, 1.0 - EPS).atanh()).collect();
    let log_det: Vec<f32> = batch.actions.iter().map(|&x| (1.0 - x * x + EPS).ln()).collect();
    let log_p = (log_normal(m(&pre_tanh, a).autodiff()) - m(&log_det, a).autodiff()).sum_dim(1);
    let sampled = mean.clone() + std.clone() * m(&d.noise, a).autodiff();
    let t = sampled.clone().tanh();
    let log_q = (log_normal(sampled) - (t.clone() * t).neg().add_scalar(1.0).add_scalar(EPS).log()).sum_dim(1);
    let weighted = (log_p * w).mean().neg();
    let log_alpha = p.log_ent_coeff[0] as f64;
    let policy_loss =
        if cfg.entropy_constraint { weighted + log_q.clone().mean().mul_scalar(log_alpha.exp()) } else { weighted };
    let stats_pi = values(Tensor::cat(vec![policy_loss.clone().detach().inner(), log_q.detach().inner().mean()], 0))?;
    let mut grads = policy_loss.backward();
    g.actor = deep_gradients(&at, &mut grads, &p.actor)?;

    let [v_loss, v_loss0, v_loss1, w_e] = std::array::from_fn(|i| stats_v[i]);
    let [policy_loss, sampled_log_prob] = [stats_pi[0], stats_pi[1]];
    let ent_target = sampled_log_prob + target_entropy;
    g.log_ent_coeff[0] = if cfg.entropy_constraint { -ent_target as f32 } else { 0.0 };
    let reward_mean = values(reward.mean())?[0];
    let stats = named_stats(
        [
            v_loss,
            v_loss0,
            v_loss1,
            policy_loss,
            sampled_log_prob,
            w_e,
            reward_mean,
            log_alpha.exp(),
            -log_alpha * ent_target,
        ],
        cfg.entropy_constraint,
    );
    Ok((g, stats))
}

/// The `tanh` discriminator of [`deep_tensors`] `p` on `x`: its two hidden layers' outputs and
/// its logits.
fn tanh_net(p: &[Tensor<2>], x: Tensor<2>) -> (Tensor<2>, Tensor<2>, Tensor<2>) {
    let h0 = (x.matmul(p[0].clone()) + p[1].clone()).tanh();
    let h1 = (h0.clone().matmul(p[2].clone()) + p[3].clone()).tanh();
    let out = h1.clone().matmul(p[4].clone()) + p[5].clone();
    (h0, h1, out)
}

/// The gradients of one discriminator step (its first layer's left at 0: it is not trained)
/// and its statistics (see [`super::disc::gradients`]).
pub(crate) fn disc_gradients(
    dev: &Device,
    net: &DeepMlp,
    expert: &[f32],
    data: &[f32],
    mix: &[f32],
    penalty: f64,
) -> Result<(DeepMlp, Stats)> {
    let (n, o) = (mix.len(), net.input);
    let pt: Vec<_> = deep_tensors(net, dev).into_iter().map(|t| t.autodiff().require_grad()).collect();
    let (xe, xd) = (matrix(expert, n, o, dev), matrix(data, n, o, dev));
    let mw = matrix(mix, n, 1, dev).repeat_dim(1, o);
    let xm = xe.clone() * mw.clone() + xd.clone() * mw.neg().add_scalar(1.0);
    let (_, _, de) = tanh_net(&pt, xe.autodiff());
    let (_, _, dd) = tanh_net(&pt, xd.autodiff());
    let bce = softplus(de.neg(), 1.0).mean() + softplus(dd, 1.0).mean();
    let (h0, h1, _) = tanh_net(&pt, xm.autodiff());
    let s = |h: Tensor<2>| (h.clone() * h).neg().add_scalar(1.0);
    let v = s(h1) * pt[4].clone().transpose();
    let q = v.matmul(pt[2].clone().transpose()) * s(h0);
    let grad = q.matmul(pt[0].clone().transpose());
    let norm = (grad.clone() * grad).sum_dim(1).sqrt();
    let gp = (norm.clone().sub_scalar(1.0) * norm.sub_scalar(1.0)).mean();
    let loss = bce + gp.clone().mul_scalar(penalty);
    let stats = values(Tensor::cat(vec![loss.clone().detach().inner(), gp.detach().inner()], 0))?;
    let mut grads = loss.backward();
    let mut g = deep_gradients(&pt, &mut grads, net)?;
    g.t[0].fill(0.0);
    g.t[1].fill(0.0);
    Ok((g, DISC_STATS.into_iter().zip(stats).collect()))
}
