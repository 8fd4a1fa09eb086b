//! CQL's gradients by burn's autodiff: the reference the fused gradients are checked against,
//! and the `burn`, `wgpu` and `cuda` backends. Each loss is written as CORL writes it, and each
//! backward pass reaches only the values CORL's optimiser of that loss steps.

use burn::tensor::activation::softplus;
use burn::tensor::{Device, Tensor};

use super::config::CqlConfig;
use super::policy::{LOG_STD_MAX, LOG_STD_MIN};
use super::state::{named_stats, Draws, State, Trained, ALPHA_PRIME_MAX, LOG_ALPHA, LOG_ALPHA_PRIME};
use crate::error::Result;
use crate::learner::Stats;
use crate::nets::burn::{deep_apply, deep_gradients, deep_tensors, grads_into, matrix, to_host};
use crate::nets::host::Batch;

/// A `1 x 1` tensor of `v`.
fn scalar(v: f32, dev: &Device) -> Tensor<2> {
    matrix(&[v], 1, 1, dev)
}

/// Every row of `x` repeated `k` times in place (PyTorch's `repeat_interleave` on rows).
fn repeat_rows(x: Tensor<2>, k: usize) -> Tensor<2> {
    let [rows, cols] = x.dims();
    x.unsqueeze_dim::<3>(1).repeat_dim(1, k).reshape([rows * k, cols])
}

/// `k` samples per row of the actor's output `out` with the normals `eps`, and their log
/// densities (`rows·k x 1`): CORL's `ReparameterizedTanhGaussian`, with
/// `log σ = clamp(m ρ + c, -20, 2)`.
fn sample(out: Tensor<2>, m: Tensor<2>, c: Tensor<2>, eps: Tensor<2>, k: usize) -> (Tensor<2>, Tensor<2>) {
    let a = out.dims()[1] / 2;
    let out = repeat_rows(out, k);
    let mean = out.clone().narrow(1, 0, a);
    let log_std = (out.narrow(1, a, a) * m + c).clamp(LOG_STD_MIN, LOG_STD_MAX);
    let std = log_std.clone().exp();
    let x = mean.clone() + std.clone() * eps;
    let d = x.clone() - mean;
    let normal =
        (d.clone() * d).neg() / (std.clone() * std).mul_scalar(2.0) - log_std - 0.5 * std::f32::consts::TAU.ln();
    let log_det = (x.clone().neg().add_scalar(std::f32::consts::LN_2) - softplus(x.clone().mul_scalar(-2.0), 1.0))
        .mul_scalar(2.0);
    (x.tanh(), (normal - log_det).sum_dim(1))
}

/// The gradients of every trained value and the statistics of one update (see
/// [`super::fused::gradients`]).
pub(crate) fn gradients(
    cfg: &CqlConfig,
    dev: &Device,
    st: &State,
    batch: &Batch,
    d: &Draws,
) -> Result<(Trained, Stats)> {
    let p = &st.trained;
    let (b, o, n) = (batch.size, p.actor.net.input, cfg.n_actions);
    let a = p.actor.net.output / 2;
    let s = matrix(&batch.observations, b, o, dev);
    let s2 = matrix(&batch.next_observations, b, o, dev);
    let mut g = p.zeros_like();

    // The temperature and the policy loss, with the actor tracked.
    let alpha_value = if cfg.auto_entropy { p.duals[LOG_ALPHA].exp() } else { 1.0 } * cfg.alpha_multiplier as f32;
    let track = |t: Tensor<2>| t.autodiff().require_grad();
    let actor_t: Vec<_> = deep_tensors(&p.actor.net, dev).into_iter().map(track).collect();
    let [m, c] = p.actor.scalars().map(|v| track(scalar(v, dev)));
    let out = deep_apply(&p.actor.net, &actor_t, s.clone().autodiff());
    let (pi, log_pi) = sample(out, m.clone(), c.clone(), matrix(&d.pi, b, a, dev).autodiff(), 1);
    let critic = |k: usize| deep_tensors(&p.critics[k], dev);
    let x = Tensor::cat(vec![s.clone().autodiff(), pi], 1);
    let q_pi = deep_apply(&p.critics[0], &critic(0), x.clone()).min_pair(deep_apply(&p.critics[1], &critic(1), x));
    let policy_loss = (log_pi.clone().mul_scalar(alpha_value) - q_pi).mean();
    let log_pi_mean = log_pi.clone().detach().inner().mean();
    let policy_stat = to_host(policy_loss.clone().detach().inner())?[0] as f64;
    let mut grads = policy_loss.backward();
    grads_into(&actor_t, &mut grads, &mut g.actor.net.t)?;
    let mut scalars = vec![Vec::new(), Vec::new()];
    grads_into(&[m, c], &mut grads, &mut scalars)?;
    g.actor.scalars = scalars.concat();
    let log_pi = to_host(log_pi_mean)?[0];

    // The temperature's loss `-mean(log α (log π + H̄))`.
    let entropy_target = cfg.target_entropy(a) as f32;
    let log_alpha = p.duals[LOG_ALPHA];
    let alpha_loss = if cfg.auto_entropy {
        let t = track(scalar(log_alpha, dev));
        let loss = (t.clone() * scalar(log_pi + entropy_target, dev).autodiff()).neg().mean();
        let value = to_host(loss.clone().detach().inner())?[0] as f64;
        let mut grads = loss.backward();
        let mut out = vec![Vec::new()];
        grads_into(&[t], &mut grads, &mut out)?;
        g.duals[LOG_ALPHA] = out[0][0];
        value
    } else {
        0.0
    };

    // The critics' losses, the samples without gradients.
    let (mc, cc) = (scalar(p.actor.scalars()[0], dev), scalar(p.actor.scalars()[1], dev));
    let actor_c = deep_tensors(&p.actor.net, dev);
    let out_s = deep_apply(&p.actor.net, &actor_c, s.clone());
    let out_s2 = deep_apply(&p.actor.net, &actor_c, s2.clone());
    let k_next = if cfg.max_target_backup { n } else { 1 };
    let (next_a, next_lp) = sample(out_s2.clone(), mc.clone(), cc.clone(), matrix(&d.next, b * k_next, a, dev), k_next);
    let target = |k: usize, x: Tensor<2>| deep_apply(&st.targets[k], &deep_tensors(&st.targets[k], dev), x);
    let xt = Tensor::cat(vec![repeat_rows(s2.clone(), k_next), next_a], 1);
    let tq = target(0, xt.clone()).min_pair(target(1, xt)).reshape([b, k_next]);
    let best = tq.clone().argmax(1);
    let mut target_q = tq.gather(1, best.clone());
    if cfg.backup_entropy {
        target_q = target_q - next_lp.reshape([b, k_next]).gather(1, best).mul_scalar(alpha_value);
    }
    let rewards = matrix(&batch.rewards, b, 1, dev).mul_scalar(cfg.reward_scale).add_scalar(cfg.reward_bias);
    let y = rewards + matrix(&batch.not_done, b, 1, dev) * target_q.clone().mul_scalar(cfg.discount);
    let average_target_q = to_host(target_q.mean())?[0] as f64;

    let (cur_a, cur_lp) = sample(out_s, mc.clone(), cc.clone(), matrix(&d.current, b * n, a, dev), n);
    let (nxt_a, nxt_lp) = sample(out_s2, mc, cc, matrix(&d.next_repeat, b * n, a, dev), n);
    let s_rep = repeat_rows(s.clone(), n);
    let inputs = [matrix(&d.random, b * n, a, dev), nxt_a, cur_a].map(|acts| Tensor::cat(vec![s_rep.clone(), acts], 1));
    let x_data = Tensor::cat(vec![s, matrix(&batch.actions, b, a, dev)], 1);
    let alpha_prime = p.duals[LOG_ALPHA_PRIME].exp().clamp(0.0, ALPHA_PRIME_MAX);
    let weight = cfg.cql_alpha * if cfg.lagrange { alpha_prime as f64 } else { 1.0 };
    let random_density = 0.5f64.powi(a as i32).ln();
    let mut stats = [[0f64; 3]; 2];
    let mut loss = None;
    let mut tracked = Vec::new();
    for k in 0..2 {
        let t: Vec<_> = deep_tensors(&p.critics[k], dev).into_iter().map(track).collect();
        let q = |x: Tensor<2>| deep_apply(&p.critics[k], &t, x.autodiff());
        let q_data = q(x_data.clone());
        let [q_rand, q_next, q_cur] = inputs.clone().map(|x| q(x).reshape([b, n]));
        let terms = if cfg.importance_sample {
            vec![
                q_rand.sub_scalar(random_density),
                q_next - nxt_lp.clone().reshape([b, n]).autodiff(),
                q_cur - cur_lp.clone().reshape([b, n]).autodiff(),
            ]
        } else {
            vec![q_rand, q_data.clone(), q_next, q_cur]
        };
        let cat = Tensor::cat(terms, 1).div_scalar(cfg.temperature);
        let max = cat.clone().detach().max_dim(1);
        let lse = ((cat - max.clone()).exp().sum_dim(1).log() + max).mul_scalar(cfg.temperature);
        let mut diff = lse - q_data.clone();
        if let Some(lo) = cfg.clip_diff_min {
            diff = diff.clamp_min(lo);
        }
        if let Some(hi) = cfg.clip_diff_max {
            diff = diff.clamp_max(hi);
        }
        let diff = diff.mean();
        let e = q_data.clone() - y.clone().autodiff();
        let mse = (e.clone() * e).mean();
        let values = to_host(Tensor::cat(
            vec![mse.clone().detach().inner(), diff.clone().detach().inner(), q_data.detach().inner().mean()],
            0,
        ))?;
        stats[k] = [values[0] as f64, values[1] as f64, values[2] as f64];
        let critic_loss = mse + diff.mul_scalar(weight);
        loss = Some(match loss {
            None => critic_loss,
            Some(l) => l + critic_loss,
        });
        tracked.push(t);
    }
    let mut grads = loss.expect("two critics").backward();
    for (k, t) in tracked.iter().enumerate() {
        g.critics[k] = deep_gradients(t, &mut grads, &p.critics[k])?;
    }

    // The Lagrange multiplier's loss `-(α' w (diff₁ - gap) + α' w (diff₂ - gap)) / 2`.
    let [[qf1, diff1, q1_mean], [qf2, diff2, _]] = stats;
    let gap = cfg.target_action_gap;
    let (alpha_prime_stat, alpha_prime_loss) = if cfg.lagrange {
        let t = track(scalar(p.duals[LOG_ALPHA_PRIME], dev));
        let ap = t.clone().exp().clamp(0.0, ALPHA_PRIME_MAX);
        let gaps = (diff1 - gap + diff2 - gap) * cfg.cql_alpha;
        let loss = (ap * scalar(gaps as f32, dev).autodiff()).mul_scalar(-0.5).mean();
        let value = to_host(loss.clone().detach().inner())?[0] as f64;
        let mut grads = loss.backward();
        let mut out = vec![Vec::new()];
        grads_into(&[t], &mut grads, &mut out)?;
        g.duals[LOG_ALPHA_PRIME] = out[0][0];
        (alpha_prime as f64, value)
    } else {
        (0.0, 0.0)
    };
    let stats = named_stats([
        policy_stat,
        log_pi as f64,
        alpha_value as f64,
        alpha_loss,
        qf1,
        qf2,
        diff1,
        diff2,
        alpha_prime_stat,
        alpha_prime_loss,
        q1_mean,
        average_target_q,
    ]);
    Ok((g, stats))
}
