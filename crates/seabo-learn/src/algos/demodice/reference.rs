//! DemoDICE's gradients by burn's autodiff: the reference the fused gradients are checked
//! against, and the `burn`, `wgpu` and `cuda` backends. Each loss is written as the authors'
//! `demodice.py` writes it, the gradient penalties' input gradients as the products of the
//! weights and the ReLU masks (the masks, piecewise constant, read from the forward pass), so
//! that one backward pass gives their second derivatives.

use burn::tensor::activation::{sigmoid, softplus};
use burn::tensor::{Device, Tensor};

use super::config::DemodiceConfig;
use super::fused::cost_inputs;
use super::state::{named_stats, Draws, State, Trained, EPS, EPS2, LOG_STD_RANGE, MEAN_RANGE};
use crate::error::Result;
use crate::learner::Stats;
use crate::nets::burn::{deep_apply, deep_gradients, deep_tensors, matrix, to_host};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::Batch;

/// The first value of a tensor of one value.
fn value(t: Tensor<1>) -> Result<f64> {
    Ok(to_host(t)?[0] as f64)
}

/// `1(x > 0)` of a tensor's values, as a constant tensor of its shape.
fn positive(x: Tensor<2>, dev: &Device) -> Result<Tensor<2>> {
    let [rows, cols] = x.dims();
    let v = to_host(x.detach().inner().reshape([rows * cols]))?;
    Ok(matrix(&v.iter().map(|&v| if v > 0.0 { 1.0 } else { 0.0 }).collect::<Vec<_>>(), rows, cols, dev).autodiff())
}

/// The network `p` (two hidden layers, one output) on `x`, and its gradient with respect to
/// `x` per row: `((m₁ ⊙ w₂ᵀ) W₁ᵀ ⊙ m₀) W₀ᵀ`.
fn with_input_gradient(like: &DeepMlp, p: &[Tensor<2>], x: Tensor<2>, dev: &Device) -> Result<(Tensor<2>, Tensor<2>)> {
    let h0 = (x.clone().matmul(p[0].clone()) + p[1].clone()).clamp_min(0.0);
    let h1 = (h0.clone().matmul(p[2].clone()) + p[3].clone()).clamp_min(0.0);
    let out = h1.clone().matmul(p[4].clone()) + p[5].clone();
    debug_assert_eq!(like.depth, 2);
    let d1 = positive(h1, dev)? * p[4].clone().transpose();
    let d0 = d1.matmul(p[2].clone().transpose()) * positive(h0, dev)?;
    Ok((out, d0.matmul(p[0].clone().transpose())))
}

/// Rows `x` mixed with rows `y` by the per-row weights `m` (`m x + (1 - m) y`).
fn mixed(x: Tensor<2>, y: Tensor<2>, m: &[f32], dev: &Device) -> Tensor<2> {
    let cols = x.dims()[1];
    let m = matrix(m, m.len(), 1, dev).repeat_dim(1, cols);
    x * m.clone() + y * m.neg().add_scalar(1.0)
}

/// The gradients of the three networks and the statistics of one update (see
/// [`super::fused::gradients`]).
pub(crate) fn gradients(
    cfg: &DemodiceConfig,
    dev: &Device,
    st: &State,
    batch: &Batch,
    d: &Draws,
) -> Result<(Trained, Stats)> {
    let p = &st.trained;
    let (b, o) = (batch.size, p.nu.input);
    let a = p.actor.output / 2;
    let m = |v: &[f32], w: usize| matrix(v, b, w, dev);
    let track = |t: Tensor<2>| t.autodiff().require_grad();
    let mut g = p.zeros_like();

    // The cost: the discriminator's loss and the penalty at the mixed inputs.
    let w = p.cost.input;
    let pairs = |(s, x): (&[f32], &[f32])| Tensor::cat(vec![m(s, o), m(x, w - o)], 1);
    let [expert_in, data_in] = cost_inputs(cfg, batch);
    let (x_expert, x_data) = (pairs(expert_in), pairs(data_in));
    let shuffled: Vec<f32> = d
        .shuffle
        .iter()
        .flat_map(|&i| {
            let (s, x) = (&data_in.0[i * o..(i + 1) * o], &data_in.1[i * (w - o)..(i + 1) * (w - o)]);
            s.iter().chain(x).copied().collect::<Vec<_>>()
        })
        .collect();
    let x_mixed = Tensor::cat(
        vec![
            mixed(x_expert.clone(), x_data.clone(), &d.mix, dev),
            mixed(matrix(&shuffled, b, w, dev), x_data.clone(), &d.mix, dev),
        ],
        0,
    );
    let ct: Vec<_> = deep_tensors(&p.cost, dev).into_iter().map(track).collect();
    let e = deep_apply(&p.cost, &ct, x_expert.autodiff());
    let u = deep_apply(&p.cost, &ct, x_data.autodiff());
    let discriminator = softplus(e.neg(), 1.0).mean() + softplus(u.clone(), 1.0).mean();
    let (c_mixed, v) = with_input_gradient(&p.cost, &ct, x_mixed.autodiff(), dev)?;
    // g(c) = log h, h = 1 / (σ(c) + ε₂) - 1 + ε₂; g'(c) = -σ(1 - σ) / (h (σ + ε₂)²)
    let s = sigmoid(c_mixed);
    let sa = s.clone().add_scalar(EPS2);
    let h = sa.clone().recip().add_scalar(EPS2 - 1.0);
    let g1 = (s.clone() * s.neg().add_scalar(1.0)).neg() / (h * sa.clone() * sa);
    let q = (v * g1.repeat_dim(1, w)).add_scalar(EPS);
    let norm = (q.clone() * q).sum_dim(1).sqrt();
    let cost_penalty = (norm.clone().sub_scalar(1.0) * norm.sub_scalar(1.0)).mean();
    let cost_loss = discriminator + cost_penalty.clone().mul_scalar(cfg.cost_grad_penalty);
    let (cost_loss_value, cost_penalty_value) =
        (value(cost_loss.clone().detach().inner())?, value(cost_penalty.detach().inner())?);
    let mut grads = cost_loss.backward();
    g.cost = deep_gradients(&ct, &mut grads, &p.cost)?;
    g.cost.layer_mut(2).b.fill(0.0);
    let union_cost = {
        let s = sigmoid(u.detach().inner());
        s.add_scalar(EPS2).recip().add_scalar(EPS2 - 1.0).log()
    };

    // The value: the advantages' log-sum-exp, the initial states' term and the penalty.
    let nt: Vec<_> = deep_tensors(&p.nu, dev).into_iter().map(track).collect();
    let nu = |x: Tensor<2>| deep_apply(&p.nu, &nt, x.autodiff());
    let (s_data, s_next) = (m(&batch.observations, o), m(&batch.next_observations, o));
    let (s_expert, s_expert_next) = (m(&batch.expert_observations, o), m(&batch.expert_next_observations, o));
    let nu_init = nu(m(&batch.initial_observations, o));
    let nu_expert = nu(s_expert.clone());
    let nu_data = nu(s_data.clone());
    let adv = union_cost.autodiff().neg() + nu(s_next.clone()).mul_scalar(cfg.discount) - nu_data.clone();
    let k = 1.0 + cfg.alpha;
    let z = adv.clone().div_scalar(k);
    let top = z.clone().detach().max_dim(0);
    let lse = (z.clone() - top.clone()).exp().sum_dim(0).log() + top;
    let x_pen = Tensor::cat(
        vec![
            s_data.clone(),
            mixed(s_expert, s_data.clone(), &d.nu_mix, dev),
            mixed(s_expert_next, s_next, &d.nu_mix, dev),
        ],
        0,
    );
    let (_, v) = with_input_gradient(&p.nu, &nt, x_pen.autodiff(), dev)?;
    let v = v.add_scalar(EPS);
    let nu_penalty = (v.clone() * v).sum_dim(1).mean();
    let nu_loss = lse.clone().mul_scalar(k).mean()
        + nu_init.clone().mean().mul_scalar(1.0 - cfg.discount)
        + nu_penalty.clone().mul_scalar(cfg.nu_grad_penalty);
    let weights = (z - lse).exp().mul_scalar(b as f64).detach();
    let stats_nu = to_host(Tensor::cat(
        vec![
            nu_loss.clone().detach().inner(),
            nu_penalty.detach().inner(),
            nu_expert.detach().inner().mean(),
            nu_data.detach().inner().mean(),
            nu_init.detach().inner().mean(),
            adv.detach().inner().mean(),
        ],
        0,
    ))?;
    let mut grads = nu_loss.backward();
    g.nu = deep_gradients(&nt, &mut grads, &p.nu)?;
    g.nu.layer_mut(2).b.fill(0.0);

    // The actor: weighted log-likelihood of the data's actions.
    let at: Vec<_> = deep_tensors(&p.actor, dev).into_iter().map(track).collect();
    let out = deep_apply(&p.actor, &at, s_data.autodiff());
    let mean = out.clone().narrow(1, 0, a).clamp(MEAN_RANGE.0, MEAN_RANGE.1);
    let log_std = out.narrow(1, a, a).clamp(LOG_STD_RANGE.0, LOG_STD_RANGE.1);
    let pre_tanh: Vec<f32> = batch.actions.iter().map(|&x| x.clamp(-1.0 + EPS, 1.0 - EPS).atanh()).collect();
    let log_det: Vec<f32> = batch.actions.iter().map(|&x| (1.0 - x * x + EPS).ln()).collect();
    let diff = m(&pre_tanh, a).autodiff() - mean;
    let normal = (diff.clone() * diff).neg() / log_std.clone().mul_scalar(2.0).exp().mul_scalar(2.0)
        - log_std
        - 0.5 * std::f32::consts::TAU.ln();
    let log_p = (normal - m(&log_det, a).autodiff()).sum_dim(1);
    let actor_loss = (log_p * weights).mean().neg();
    let actor_loss_value = value(actor_loss.clone().detach().inner())?;
    let mut grads = actor_loss.backward();
    g.actor = deep_gradients(&at, &mut grads, &p.actor)?;

    let [nu_loss, nu_penalty, expert_nu, union_nu, init_nu, union_adv] = std::array::from_fn(|i| stats_nu[i] as f64);
    let stats = named_stats([
        cost_loss_value,
        nu_loss,
        actor_loss_value,
        cost_penalty_value,
        nu_penalty,
        expert_nu,
        union_nu,
        init_nu,
        union_adv,
    ]);
    Ok((g, stats))
}
