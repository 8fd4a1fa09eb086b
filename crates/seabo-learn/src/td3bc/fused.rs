//! TD3+BC's gradients on host buffers, for the CPU: every derivative written out by hand on the
//! shared MLP passes of [`crate::nets`] (each matmul one direct call into `gemm`), no autodiff
//! graph, buffers reused across updates.
//!
//! Both steps split the batch into chunks of [`CHUNK_ROWS`] rows that run in parallel, each
//! into its own gradient buffers, summed at the end (a fixed chunk size, so the results do not
//! depend on the thread count). Critic step, per chunk: the target actor's forward on `s'`, the
//! two target critics on `[s', a']`, the two online critics on `[s, a]`, then both critics'
//! backward passes; no row depends on another. Actor step: a chain (actor, Q1 on `[s, π(s)]`,
//! back through Q1 to its action input, back through the actor) with one synchronisation for
//! `λ` (a mean over the whole batch). The online critic's parameter
//! gradients of the actor loss, which the authors' code computes and throws away, are never
//! computed.
//!
//! The math is [`super`]'s losses; the tests check these gradients against burn's autodiff.

use rayon::prelude::*;

use super::{Mlp, Td3BcConfig, ACTOR, Q1, Q2};
use crate::nets::{backward, flush_subnormals, forward, matmul, relu_backward, Acts, Batch, Mat, Scratch};

/// Rows per parallel chunk of the actor's batch.
pub(crate) const CHUNK_ROWS: usize = 128;

/// Buffers of the critic and actor steps.
pub(crate) struct Workspace {
    /// Rows per parallel chunk of the critics' batch.
    pub chunk_rows: usize,
    chunks: Vec<CriticChunk>,
    /// The critics' parameter gradients (summed over the chunks).
    pub critic_grads: [Mlp; 2],
    /// The gradients of chunks after the first (the first writes into `critic_grads`).
    more_grads: Vec<[Mlp; 2]>,
    pub actor: ActorWorkspace,
}

impl Workspace {
    pub fn new(actor: &Mlp, critic: &Mlp) -> Self {
        Self {
            chunk_rows: CHUNK_ROWS,
            chunks: Vec::new(),
            critic_grads: [critic.zeros_like(), critic.zeros_like()],
            more_grads: Vec::new(),
            actor: ActorWorkspace::new(actor),
        }
    }
}

/// Buffers of one chunk of the critic step.
#[derive(Default)]
struct CriticChunk {
    /// `[s, a]` rows.
    xa: Vec<f32>,
    /// `[s', a']` rows.
    xn: Vec<f32>,
    /// Target actor on `s'`, target Q1 and Q2 on `[s', a']`, Q1 and Q2 on `[s, a]`.
    acts: [Acts; 5],
    /// The loss's gradient with respect to each critic's output.
    dq: [Vec<f32>; 2],
    scratch: [Scratch; 2],
}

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

/// `[x, y]` row by row into `dst`.
fn side_by_side(dst: &mut Vec<f32>, x: &[f32], xw: usize, y: &[f32], yw: usize, rows: usize) {
    dst.clear();
    dst.reserve(rows * (xw + yw));
    for r in 0..rows {
        dst.extend_from_slice(&x[r * xw..(r + 1) * xw]);
        dst.extend_from_slice(&y[r * yw..(r + 1) * yw]);
    }
}

/// The critics' gradients at `nets` (into `ws.critic_grads`) and `[critic loss, mean Q1(s, a)]`;
/// `noise` is the clipped smoothing noise (`b x A`). The critic loss has no term coupling rows,
/// so each chunk of rows runs its whole forward and backward alone.
pub(crate) fn critic_gradients(
    cfg: &Td3BcConfig,
    nets: &[Mlp; 3],
    targets: &[Mlp; 3],
    batch: &Batch,
    noise: &[f32],
    ws: &mut Workspace,
) -> [f64; 2] {
    let (b, o, a) = (batch.size, nets[ACTOR].input, nets[ACTOR].output);
    let rows = ws.chunk_rows.max(1);
    let n = b.div_ceil(rows);
    ws.chunks.resize_with(n, CriticChunk::default);
    ws.more_grads.resize_with(n - 1, || [nets[Q1].zeros_like(), nets[Q2].zeros_like()]);
    let grads = std::iter::once(&mut ws.critic_grads).chain(ws.more_grads.iter_mut()).collect::<Vec<_>>();
    let gamma = cfg.discount as f32;
    let inv_b = 1.0 / b as f32;
    let w = o + a;
    let sums: Vec<(f64, f64)> = ws
        .chunks
        .par_iter_mut()
        .zip(grads)
        .enumerate()
        .map(|(c, (ch, [g1, g2]))| {
            let (r0, r1) = (c * rows, (c * rows + rows).min(b));
            let m = r1 - r0;
            flush_subnormals(|| {
                let s2 = &batch.next_observations[r0 * o..r1 * o];
                side_by_side(&mut ch.xa, &batch.observations[r0 * o..r1 * o], o, &batch.actions[r0 * a..r1 * a], a, m);
                let [at, t1, t2, c1, c2] = &mut ch.acts;
                let ta = &targets[ACTOR];
                forward(ta.dims(), ta.view(), Mat::row_major(s2, m, o), a, at);
                ch.xn.resize(m * w, 0.0);
                let noise = &noise[r0 * a..r1 * a];
                for r in 0..m {
                    let row = &mut ch.xn[r * w..(r + 1) * w];
                    row[..o].copy_from_slice(&s2[r * o..(r + 1) * o]);
                    for j in 0..a {
                        row[o + j] = (at.out[r * a + j].tanh() + noise[r * a + j]).clamp(-1.0, 1.0);
                    }
                }
                let xn = Mat::row_major(&ch.xn, m, w);
                let xa = Mat::row_major(&ch.xa, m, w);
                for (net, x, acts) in [
                    (&targets[Q1], xn, &mut *t1),
                    (&targets[Q2], xn, &mut *t2),
                    (&nets[Q1], xa, &mut *c1),
                    (&nets[Q2], xa, &mut *c2),
                ] {
                    forward(net.dims(), net.view(), x, 1, acts);
                }
                let [dq1, dq2] = &mut ch.dq;
                dq1.resize(m, 0.0);
                dq2.resize(m, 0.0);
                let (mut loss, mut q_sum) = (0f64, 0f64);
                for r in 0..m {
                    let y = batch.rewards[r0 + r] + batch.not_done[r0 + r] * (gamma * t1.out[r].min(t2.out[r]));
                    let (d1, d2) = (c1.out[r] - y, c2.out[r] - y);
                    loss += (d1 * d1 + d2 * d2) as f64;
                    q_sum += c1.out[r] as f64;
                    dq1[r] = 2.0 * d1 * inv_b;
                    dq2[r] = 2.0 * d2 * inv_b;
                }
                let [s1, s2] = &mut ch.scratch;
                backward(nets[Q1].dims(), nets[Q1].view(), xa, c1, dq1, 1, g1.view_mut(), s1);
                backward(nets[Q2].dims(), nets[Q2].view(), xa, c2, dq2, 1, g2.view_mut(), s2);
                (loss, q_sum)
            })
        })
        .collect();
    for more in &ws.more_grads {
        for (g, x) in ws.critic_grads.iter_mut().zip(more) {
            add_into(g, x);
        }
    }
    let (loss, q_sum) = sums.iter().fold((0.0, 0.0), |(l, q), (a, b)| (l + a, q + b));
    [loss / b as f64, q_sum / b as f64]
}

/// `g += x`, tensor by tensor.
fn add_into(g: &mut Mlp, x: &Mlp) {
    for (g, x) in g.t.iter_mut().zip(&x.t) {
        g.iter_mut().zip(x).for_each(|(g, x)| *g += x);
    }
}

/// The actor's gradient at `actor` (into `ws.grads`) and `[actor loss, bc loss, λ]`: TD3+BC's
/// loss `-λ mean Q1(s, π(s)) + mean (π(s) - a)²` with `critic = Some((Q1, α))`, behaviour
/// cloning's `mean (π(s) - a)²` (and `λ = 0`) with `None`.
pub(crate) fn actor_gradients(
    actor: &Mlp,
    critic: Option<(&Mlp, f64)>,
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
            forward(actor.dims(), actor.view(), Mat::row_major(s, m, o), a, &mut ch.pi);
            ch.pi_tanh.clear();
            ch.pi_tanh.extend(ch.pi.out.iter().map(|v| v.tanh()));
            if let Some((q1, _)) = critic {
                side_by_side(&mut ch.x, s, o, &ch.pi_tanh, a, m);
                forward(q1.dims(), q1.view(), Mat::row_major(&ch.x, m, o + a), 1, &mut ch.q);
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
        Some((_, alpha)) => alpha / (q_abs / b as f64),
        None => 0.0,
    };

    // Backward passes, each chunk into its own gradient.
    let dq = (-lambda / b as f64) as f32;
    let bc_scale = 2.0 / (b * a) as f32;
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
                if let Some((q1, _)) = critic {
                    // Back through Q1 to the action columns of its input; no parameter gradients.
                    let h = q1.hidden;
                    ch.dz2.resize(m * h, 0.0);
                    let w2 = &q1.t[4];
                    for (row, h2) in ch.dz2.chunks_exact_mut(h).zip(ch.q.h2.chunks_exact(h)) {
                        for j in 0..h {
                            row[j] = if h2[j] > 0.0 { dq * w2[j] } else { 0.0 };
                        }
                    }
                    ch.dz1.resize(m * h, 0.0);
                    let dz2 = Mat::row_major(&ch.dz2, m, h);
                    matmul(&mut ch.dz1, h, dz2, Mat::row_major(&q1.t[2], h, h).t(), false);
                    relu_backward(&mut ch.dz1, &ch.q.h1);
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
                backward(actor.dims(), actor.view(), s, &ch.pi, &ch.dout, a, g.view_mut(), &mut ch.scratch);
                bc
            })
        })
        .sum();
    for more in &ws.more_grads {
        add_into(&mut ws.grads, more);
    }
    let bc_loss = bc_sum / (b * a) as f64;
    [-lambda * q_sum / b as f64 + bc_loss, bc_loss, lambda]
}
