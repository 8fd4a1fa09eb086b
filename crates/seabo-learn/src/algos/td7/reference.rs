//! TD7's gradients by burn's autodiff: the reference the fused gradients are checked against,
//! and the `burn`, `wgpu` and `cuda` backends. Each loss is written as the authors' `TD7.py`
//! writes it, on the whole batch.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Gradients, Tensor, TensorData};

use super::config::Td7Config;
use super::fused::{CriticStep, L1_EPS};
use super::state::{Layers, State, Trained, ZSA};
use crate::error::Result;
use crate::nets::burn::{grads_into, matrix, to_host};
use crate::nets::host::Batch;

/// A network's tensors on `dev` (`[w₀ [in, out], b₀ [1, out], w₁, ...]`), tracked for its
/// gradients with `track`.
fn tensors(net: &Layers, dev: &Device, track: bool) -> Vec<Tensor<2>> {
    let mut out = Vec::new();
    for l in &net.0 {
        out.push(Tensor::from_data(TensorData::new(l.w.clone(), [l.input, l.output]), dev));
        out.push(Tensor::from_data(TensorData::new(l.b.clone(), [1, l.output]), dev));
    }
    out.into_iter().map(|t| if track { t.autodiff().require_grad() } else { t.autodiff() }).collect()
}

/// The gradients of `tracked` (made from `like` by [`tensors`]) out of `grads`.
fn gradients(tracked: &[Tensor<2>], grads: &mut Gradients, like: &Layers) -> Result<Layers> {
    let mut flat = vec![Vec::new(); tracked.len()];
    grads_into(tracked, grads, &mut flat)?;
    let mut g = like.zeros_like();
    for (l, wb) in g.0.iter_mut().zip(flat.chunks_exact(2)) {
        (l.w, l.b) = (wb[0].clone(), wb[1].clone());
    }
    Ok(g)
}

/// Layer `i` of the network `p` on `x`.
fn dense(p: &[Tensor<2>], i: usize, x: Tensor<2>) -> Tensor<2> {
    x.matmul(p[2 * i].clone()) + p[2 * i + 1].clone()
}

fn elu(x: Tensor<2>) -> Tensor<2> {
    let negative = x.clone().lower_equal_elem(0.0);
    x.clone().mask_where(negative, x.exp().sub_scalar(1.0))
}

/// The authors' `AvgL1Norm`.
fn avg_l1_norm(x: Tensor<2>) -> Tensor<2> {
    let m = x.clone().abs().mean_dim(1).clamp_min(L1_EPS);
    x / m
}

/// `z_s` of the encoder `e`.
fn zs(e: &[Tensor<2>], s: Tensor<2>) -> Tensor<2> {
    avg_l1_norm(dense(e, 2, elu(dense(e, 1, elu(dense(e, 0, s))))))
}

/// `z_sa` of the encoder `e`.
fn zsa(e: &[Tensor<2>], zs: Tensor<2>, a: Tensor<2>) -> Tensor<2> {
    let x = Tensor::cat(vec![zs, a], 1);
    dense(e, ZSA + 2, elu(dense(e, ZSA + 1, elu(dense(e, ZSA, x)))))
}

/// `π(s, z_s)`.
fn actor(p: &[Tensor<2>], s: Tensor<2>, zs: Tensor<2>) -> Tensor<2> {
    let x = Tensor::cat(vec![avg_l1_norm(dense(p, 0, s)), zs], 1);
    dense(p, 3, relu(dense(p, 2, relu(dense(p, 1, x))))).tanh()
}

/// `Q(s, a, z_sa, z_s)`.
fn critic(p: &[Tensor<2>], s: Tensor<2>, a: Tensor<2>, zsa: Tensor<2>, zs: Tensor<2>) -> Tensor<2> {
    let x = Tensor::cat(vec![avg_l1_norm(dense(p, 0, Tensor::cat(vec![s, a], 1))), zsa, zs], 1);
    dense(p, 3, elu(dense(p, 2, elu(dense(p, 1, x)))))
}

/// LAP's Huber loss of the absolute TD errors `x`: `x²/2` below `min_priority`, else
/// `min_priority · x`.
fn lap_huber(x: Tensor<2>, min_priority: f64) -> Tensor<2> {
    let below = x.clone().lower_elem(min_priority);
    x.clone().mul_scalar(min_priority).mask_where(below, (x.clone() * x).mul_scalar(0.5))
}

/// The encoder's and the critics' gradients of one update (see [`super::fused::critic_gradients`]),
/// the critic step's report and each row's new priority.
pub(crate) fn critic_gradients(
    cfg: &Td7Config,
    dev: &Device,
    st: &State,
    batch: &Batch,
    noise: &[f32],
) -> Result<(Trained, CriticStep, Vec<f32>)> {
    let (b, o, a) = (batch.size, st.nets.actor.0[0].input, st.nets.actor.0[3].output);
    let m = |v: &[f32], w: usize| matrix(v, b, w, dev).autodiff();
    let (s, s2, act) = (m(&batch.observations, o), m(&batch.next_observations, o), m(&batch.actions, a));

    // The targets.
    let fet = tensors(&st.fixed_encoder_target, dev, false);
    let target_zs = zs(&fet, s2.clone());
    let next_a =
        (actor(&tensors(&st.target_actor, dev, false), s2.clone(), target_zs.clone()) + m(noise, a)).clamp(-1.0, 1.0);
    let target_zsa = zsa(&fet, target_zs.clone(), next_a.clone());
    let [t1, t2] = st
        .target_q
        .each_ref()
        .map(|q| critic(&tensors(q, dev, false), s2.clone(), next_a.clone(), target_zsa.clone(), target_zs.clone()));
    let (lo, hi) = (st.clip.min_target, st.clip.max_target);
    let y = m(&batch.rewards, 1) + m(&batch.not_done, 1) * t1.min_pair(t2).clamp(lo, hi).mul_scalar(cfg.discount);

    // The critics.
    let fe = tensors(&st.fixed_encoder, dev, false);
    let fixed_zs = zs(&fe, s.clone());
    let fixed_zsa = zsa(&fe, fixed_zs.clone(), act.clone());
    let qt = st.nets.q.each_ref().map(|q| tensors(q, dev, true));
    let [q1, q2] = qt.each_ref().map(|p| critic(p, s.clone(), act.clone(), fixed_zsa.clone(), fixed_zs.clone()));
    let (td1, td2) = ((q1.clone() - y.clone()).abs(), (q2.clone() - y.clone()).abs());
    let mp = cfg.min_priority;
    let critic_loss = (lap_huber(td1.clone(), mp) + lap_huber(td2.clone(), mp)).mean();
    let priorities = td1.max_pair(td2).clamp_min(mp).powf_scalar(cfg.lap_alpha);

    // The encoder.
    let et = tensors(&st.nets.encoder, dev, true);
    let next_zs = zs(&tensors(&st.nets.encoder, dev, false), s2);
    let pred = zsa(&et, zs(&et, s), act);
    let diff = pred - next_zs;
    let encoder_loss = (diff.clone() * diff).mean();

    let stats = to_host(Tensor::cat(
        vec![
            encoder_loss.clone().detach().inner(),
            critic_loss.clone().detach().inner(),
            (q1 + q2).detach().inner().mean().div_scalar(2.0),
            priorities.clone().detach().inner().mean(),
            y.clone().detach().inner().max(),
            y.detach().inner().min(),
        ],
        0,
    ))?;
    let mut grads = (critic_loss + encoder_loss).backward();
    let [g1, g2] = [0, 1].map(|k| gradients(&qt[k], &mut grads, &st.nets.q[k]));
    let g = Trained {
        encoder: gradients(&et, &mut grads, &st.nets.encoder)?,
        actor: st.nets.actor.zeros_like(),
        q: [g1?, g2?],
    };
    let priorities = to_host(priorities.detach().inner().reshape([b]))?;
    let step = CriticStep { stats: std::array::from_fn(|i| stats[i] as f64), y_range: (stats[4], stats[5]) };
    Ok((g, step, priorities))
}

/// The actor's gradient at `st` (its critics updated) and `[actor loss, bc loss, λ]`.
pub(crate) fn actor_gradients(cfg: &Td7Config, dev: &Device, st: &State, batch: &Batch) -> Result<(Layers, [f64; 3])> {
    let (b, o, a) = (batch.size, st.nets.actor.0[0].input, st.nets.actor.0[3].output);
    let m = |v: &[f32], w: usize| matrix(v, b, w, dev).autodiff();
    let s = m(&batch.observations, o);
    let fe = tensors(&st.fixed_encoder, dev, false);
    let fixed_zs = zs(&fe, s.clone());
    let at = tensors(&st.nets.actor, dev, true);
    let pi = actor(&at, s.clone(), fixed_zs.clone());
    let pi_zsa = zsa(&fe, fixed_zs.clone(), pi.clone());
    let q = Tensor::cat(
        st.nets
            .q
            .iter()
            .map(|q| critic(&tensors(q, dev, false), s.clone(), pi.clone(), pi_zsa.clone(), fixed_zs.clone()))
            .collect(),
        1,
    );
    let lambda = q.clone().abs().mean().detach().mul_scalar(cfg.lmbda);
    let diff = pi - m(&batch.actions, a);
    let bc = (diff.clone() * diff).mean();
    let loss = q.mean().neg() + lambda.clone() * bc.clone();
    let stats = to_host(Tensor::cat(vec![loss.clone().detach().inner(), bc.detach().inner(), lambda.inner()], 0))?;
    let mut grads = loss.backward();
    let g = gradients(&at, &mut grads, &st.nets.actor)?;
    Ok((g, std::array::from_fn(|i| stats[i] as f64)))
}
