//! The gradient of the deterministic `tanh` actor that TD3+BC and behaviour cloning train, with
//! TD3+BC's loss `-λ mean Q1(s, π(s)) + mean (π(s) - a)²` or behaviour cloning's `mean (π(s) -
//! a)²`: fused on the host (the batch in row chunks that run in parallel, each into its own
//! gradient, summed at the end; one synchronisation for `λ`), and by burn's autodiff (the
//! reference). Chunks have a fixed size, so the results do not depend on the thread count.

#[cfg(feature = "burn-reference")]
use burn::tensor::{Device, Tensor};
use rayon::prelude::*;

#[cfg(feature = "burn-reference")]
use crate::error::Result;
#[cfg(feature = "burn-reference")]
use crate::nets::burn::{burn_grads, burn_mlp, burn_net, matrix, to_host};
use crate::nets::host::{flush_subnormals, matmul, Acts, Batch, Mat};
use crate::nets::mlp::Mlp;
use crate::nets::passes::{
    add_into, backward, constant_output_backward, forward, relu_backward, side_by_side, Scratch,
};

/// Rows per parallel chunk of the actor's batch and of TD3+BC's target actor's forward.
pub(crate) const CHUNK_ROWS: usize = 128;

/// Buffers of the actor step (TD3+BC's, or behaviour cloning's).
pub(crate) struct ActorWorkspace {
    /// Rows per parallel chunk.
    pub chunk_rows: usize,
    chunks: Vec<Chunk>,
    /// The summed gradient.
    pub grads: Mlp,
    /// The gradients of chunks after the first (the first writes into `grads`).
    more_grads: Vec<Mlp>,
}

impl ActorWorkspace {
    pub fn new(actor: &Mlp) -> Self {
        Self { chunk_rows: CHUNK_ROWS, chunks: Vec::new(), grads: actor.zeros_like(), more_grads: Vec::new() }
    }
}

#[derive(Default)]
/// Buffers of one chunk of rows.
struct Chunk {
    /// The actor's forward.
    pi: Acts,
    /// `tanh` of its output.
    pi_tanh: Vec<f32>,
    /// `[s, π(s)]` rows.
    x: Vec<f32>,
    /// Q1's forward on `x`.
    q: Acts,
    dz2: Vec<f32>,
    dz1: Vec<f32>,
    /// The loss's gradient with respect to the actor's output (before `tanh`).
    dout: Vec<f32>,
    scratch: Scratch,
}

/// TD3+BC's critic term of the actor loss: `Q1`, `α`, and the weight `w` of the behaviour
/// cloning term beside it (1 offline; less while fine-tuning decays it).
#[derive(Clone, Copy)]
pub(crate) struct Td3Term<'a> {
    pub q1: &'a Mlp,
    pub alpha: f64,
    pub bc_weight: f64,
}

/// The actor's gradient at `actor` (into `ws.grads`) and `[actor loss, bc loss, λ]`: TD3+BC's
/// loss `-λ mean Q1(s, π(s)) + w mean (π(s) - a)²` with `critic = Some(Td3Term { Q1, α, w })`,
/// behaviour cloning's `mean (π(s) - a)²` (and `λ = 0`) with `None`. The bc loss reported is
/// unweighted.
pub(crate) fn actor_gradients(
    actor: &Mlp,
    critic: Option<Td3Term<'_>>,
    batch: &Batch,
    ws: &mut ActorWorkspace,
) -> [f64; 3] {
    let (b, o, a) = (batch.size, actor.input, actor.output);
    let rows = ws.chunk_rows.max(1);
    let n = b.div_ceil(rows);
    ws.chunks.resize_with(n, Chunk::default);
    ws.more_grads.resize_with(n - 1, || actor.zeros_like());
    let range = |c: usize| (c * rows, (c * rows + rows).min(b));

    // Forward passes.
    ws.chunks.par_iter_mut().enumerate().for_each(|(c, ch)| {
        let (r0, r1) = range(c);
        let m = r1 - r0;
        let s = &batch.observations[r0 * o..r1 * o];
        flush_subnormals(|| {
            forward(actor, Mat::row_major(s, m, o), &mut ch.pi);
            ch.pi_tanh.clear();
            ch.pi_tanh.extend(ch.pi.out.iter().map(|v| v.tanh()));
            if let Some(Td3Term { q1, .. }) = critic {
                side_by_side(&mut ch.x, s, o, &ch.pi_tanh, a, m);
                forward(q1, Mat::row_major(&ch.x, m, o + a), &mut ch.q);
            }
        });
    });
    let (mut q_sum, mut q_abs) = (0f64, 0f64);
    if critic.is_some() {
        for q in ws.chunks.iter().flat_map(|ch| &ch.q.out) {
            q_sum += *q as f64;
            q_abs += q.abs() as f64;
        }
    }
    let lambda = match critic {
        Some(c) => c.alpha / (q_abs / b as f64),
        None => 0.0,
    };
    let w = critic.map_or(1.0, |c| c.bc_weight);

    // Backward passes, each chunk into its own gradient.
    let dq = (-lambda / b as f64) as f32;
    let bc_scale = (w * 2.0 / (b * a) as f64) as f32;
    let grads = std::iter::once(&mut ws.grads).chain(ws.more_grads.iter_mut()).collect::<Vec<_>>();
    let bc_sum: f64 = ws
        .chunks
        .par_iter_mut()
        .zip(grads)
        .enumerate()
        .map(|(c, (ch, g))| {
            let (r0, r1) = range(c);
            let m = r1 - r0;
            flush_subnormals(|| {
                ch.dout.clear();
                ch.dout.resize(m * a, 0.0);
                if let Some(Td3Term { q1, .. }) = critic {
                    // Back through Q1 to the action columns of its input; no parameter gradients.
                    let h = q1.hidden;
                    ch.dz2.resize(m * h, 0.0);
                    constant_output_backward(&mut ch.dz2, &ch.q.h2, &q1.t[4][..h], dq);
                    let dz2 = Mat::row_major(&ch.dz2, m, h);
                    let raw = &mut ch.scratch.raw;
                    raw.resize(m * h, 0.0);
                    matmul(raw, h, dz2, Mat::row_major(&q1.t[2], h, h).t(), false);
                    ch.dz1.resize(m * h, 0.0);
                    relu_backward(&mut ch.dz1, raw, &ch.q.h1);
                    // Rows `o..o + A` of `w0` (`(o + A) x h`) are the action inputs' weights.
                    let w0_a = Mat { data: &q1.t[0][o * h..], rows: a, cols: h, rs: h, cs: 1 };
                    matmul(&mut ch.dout, a, Mat::row_major(&ch.dz1, m, h), w0_a.t(), false);
                }
                let act = &batch.actions[r0 * a..r1 * a];
                let mut bc = 0f64;
                for ((d, &pi), &x) in ch.dout.iter_mut().zip(&ch.pi_tanh).zip(act) {
                    let e = pi - x;
                    bc += (e * e) as f64;
                    *d = (*d + bc_scale * e) * (1.0 - pi * pi);
                }
                let s = Mat::row_major(&batch.observations[r0 * o..r1 * o], m, o);
                backward(actor, s, &ch.pi, &ch.dout, g, &mut ch.scratch);
                bc
            })
        })
        .sum();
    for more in &ws.more_grads {
        add_into(&mut ws.grads, more);
    }
    let bc_loss = bc_sum / (b * a) as f64;
    [-lambda * q_sum / b as f64 + w * bc_loss, bc_loss, lambda]
}

/// Behaviour cloning loss `mean (π - a)²` over every element (PyTorch's `F.mse_loss`).
#[cfg(feature = "burn-reference")]
pub fn bc_loss(pi: Tensor<2>, actions: Tensor<2>) -> Tensor<1> {
    let d = pi - actions;
    (d.clone() * d).mean()
}

/// TD3+BC's actor loss `-λ mean(q) + w mean (π - a)²` with `λ = α / mean |q|` detached and
/// `w` the behaviour cloning weight; returns `(loss, λ)`.
#[cfg(feature = "burn-reference")]
pub fn td3bc_actor_loss(
    q: Tensor<2>,
    pi: Tensor<2>,
    actions: Tensor<2>,
    alpha: f64,
    bc_weight: f64,
) -> (Tensor<1>, Tensor<1>) {
    let lambda = q.clone().detach().inner().abs().mean().recip().mul_scalar(alpha);
    let loss = (q.mean() * lambda.clone()).neg() + bc_loss(pi, actions).mul_scalar(bc_weight);
    (loss, lambda)
}

/// The actor's gradient by burn's autodiff at `actor`: TD3+BC's loss with `critic =
/// Some(Td3Term)`, behaviour cloning's alone with `None`. Returns the gradient and `[loss, bc loss, λ]`.
#[cfg(feature = "burn-reference")]
pub(crate) fn burn_actor_gradients(
    dev: &Device,
    actor: &Mlp,
    critic: Option<Td3Term<'_>>,
    batch: &Batch,
) -> Result<(Mlp, [f64; 3])> {
    let (b, o, a) = (batch.size, actor.input, actor.output);
    let s = matrix(&batch.observations, b, o, dev);
    let actions = matrix(&batch.actions, b, a, dev);
    let tracked = burn_net(actor, dev).map(|p| p.autodiff().require_grad());
    let pi = burn_mlp(&tracked, s.clone()).tanh();
    let (loss, bc, lambda) = match critic {
        Some(Td3Term { q1, alpha, bc_weight }) => {
            let q1 = burn_net(q1, dev);
            let x = Tensor::cat(vec![s.autodiff(), pi.clone()], 1);
            let q = burn_mlp(&q1, x);
            let (loss, lambda) = td3bc_actor_loss(q, pi.clone(), actions.clone(), alpha, bc_weight);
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
