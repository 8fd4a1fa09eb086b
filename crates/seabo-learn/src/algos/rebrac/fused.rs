//! ReBRAC's gradients on host buffers, for the CPU: every derivative written out by hand
//! (LayerNorm's included), no autodiff graph, buffers reused across updates.
//!
//! Critic step: the target actor's forward on `s'` in chunks of [`CHUNK_ROWS`] rows in
//! parallel (writing `[s', a']` and the critic penalty); then the two critics side by side
//! (one thread each: the target's forward on `[s', a']`, the online one's on `[s, a]`), and,
//! after `y` couples them, their backward passes, each into its own gradient.
//! Actor step: in chunks of rows in parallel, the actor and both critics on `[s, π(s)]`; one
//! synchronisation for `λ = 1 / mean |min Q|`; then, again by chunks, back through the critic
//! that gave each row's minimum to its action input (no critic parameter gradients) and back
//! through the actor, each chunk into its own gradient, summed in chunk order. Chunks have a
//! fixed size, so the results do not depend on the thread count.
//!
//! The math is [`super::agent`]'s losses; the tests check these gradients against burn's
//! autodiff ([`super::reference`]).

use rayon::prelude::*;

use super::config::RebracConfig;
use crate::algos::actor_critic::{side_by_side_critics, twin_td_errors, ACTOR, Q1, Q2};
use crate::nets::deep_mlp::{backward, forward, Acts, DeepMlp, Scratch};
use crate::nets::host::{flush_subnormals, Batch, Mat};
use crate::nets::network::Network;
use crate::nets::passes::{add_into_tensors, side_by_side};

/// Rows per parallel chunk.
pub(crate) const CHUNK_ROWS: usize = 256;

/// Buffers of the critic and actor steps.
pub(crate) struct Workspace {
    /// The target actor's forward, per chunk.
    target_actor: Vec<Acts>,
    /// `[s, a]` and `[s', a']` rows of the whole batch.
    xa: Vec<f32>,
    xn: Vec<f32>,
    /// `Σ (a' - a_next)²` per row.
    next_penalty: Vec<f32>,
    critics: [CriticBuffers; 2],
    /// The critics' parameter gradients.
    pub critic_grads: [DeepMlp; 2],
    chunks: Vec<ActorChunk>,
    /// The actor's summed gradient.
    pub actor_grads: DeepMlp,
    /// The actor gradients of chunks after the first.
    more_grads: Vec<DeepMlp>,
}

impl Workspace {
    pub fn new(actor: &DeepMlp, critic: &DeepMlp) -> Self {
        Self {
            target_actor: Vec::new(),
            xa: Vec::new(),
            xn: Vec::new(),
            next_penalty: Vec::new(),
            critics: Default::default(),
            critic_grads: [critic.zeros_like(), critic.zeros_like()],
            chunks: Vec::new(),
            actor_grads: actor.zeros_like(),
            more_grads: Vec::new(),
        }
    }
}

/// Buffers of one critic in the critic step.
#[derive(Default)]
struct CriticBuffers {
    target: Acts,
    online: Acts,
    /// The loss's gradient with respect to its output.
    dq: Vec<f32>,
    scratch: Scratch,
}

/// Buffers of one chunk of rows in the actor step.
#[derive(Default)]
struct ActorChunk {
    pi: Acts,
    pi_tanh: Vec<f32>,
    /// `[s, π(s)]` rows.
    x: Vec<f32>,
    /// Each critic's forward on `x`.
    q: [Acts; 2],
    /// A critic's output gradient, and the action input's gradient through it.
    dq: Vec<f32>,
    dx: Vec<f32>,
    /// The loss's gradient with respect to the actor's output (before `tanh`).
    dout: Vec<f32>,
    scratch: Scratch,
}

fn chunk_range(c: usize, b: usize) -> (usize, usize) {
    (c * CHUNK_ROWS, (c * CHUNK_ROWS + CHUNK_ROWS).min(b))
}

/// The critics' gradients at `nets` (into `ws.critic_grads`) and `[critic loss, mean min Q]`;
/// `noise` is the clipped smoothing noise (`b x A`).
pub(crate) fn critic_gradients(
    cfg: &RebracConfig,
    nets: &[DeepMlp; 3],
    targets: &[DeepMlp; 3],
    batch: &Batch,
    noise: &[f32],
    ws: &mut Workspace,
) -> [f64; 2] {
    let (b, o, a) = (batch.size, nets[ACTOR].input, nets[ACTOR].output);
    let w = o + a;
    ws.target_actor.resize_with(b.div_ceil(CHUNK_ROWS), Acts::default);
    ws.xa.resize(b * w, 0.0);
    ws.xn.resize(b * w, 0.0);
    ws.next_penalty.resize(b, 0.0);

    // `a' = clamp(π'(s') + noise, -1, 1)` into `[s', a']`, its penalty, and `[s, a]`.
    let ta = &targets[ACTOR];
    ws.target_actor
        .par_iter_mut()
        .zip(ws.xn.par_chunks_mut(CHUNK_ROWS * w))
        .zip(ws.xa.par_chunks_mut(CHUNK_ROWS * w))
        .zip(ws.next_penalty.par_chunks_mut(CHUNK_ROWS))
        .enumerate()
        .for_each(|(c, (((at, xn), xa), pen))| {
            let (r0, r1) = chunk_range(c, b);
            let m = r1 - r0;
            flush_subnormals(|| {
                let s2 = &batch.next_observations[r0 * o..r1 * o];
                forward(ta, Mat::row_major(s2, m, o), at);
                let (s, act, noise) = (&batch.observations[r0 * o..], &batch.actions[r0 * a..], &noise[r0 * a..]);
                let next_act = &batch.next_actions[r0 * a..];
                for r in 0..m {
                    let row = &mut xn[r * w..(r + 1) * w];
                    row[..o].copy_from_slice(&s2[r * o..(r + 1) * o]);
                    let mut p = 0f32;
                    for j in 0..a {
                        let na = (at.out[r * a + j].tanh() + noise[r * a + j]).clamp(-1.0, 1.0);
                        row[o + j] = na;
                        let e = na - next_act[r * a + j];
                        p += e * e;
                    }
                    pen[r] = p;
                    let row = &mut xa[r * w..(r + 1) * w];
                    row[..o].copy_from_slice(&s[r * o..(r + 1) * o]);
                    row[o..].copy_from_slice(&act[r * a..(r + 1) * a]);
                }
            })
        });

    let xn = Mat::row_major(&ws.xn, b, w);
    let xa = Mat::row_major(&ws.xa, b, w);
    let [c1, c2] = &mut ws.critics;
    side_by_side_critics(&mut *c1, &mut *c2, |k, c: &mut CriticBuffers| {
        forward(&targets[k], xn, &mut c.target);
        forward(&nets[k], xa, &mut c.online);
    });

    let (gamma, beta) = (cfg.discount as f32, cfg.critic_bc_coef as f32);
    let (t1, t2, pen) = (&c1.target.out, &c2.target.out, &ws.next_penalty);
    let y = |r: usize| batch.rewards[r] + batch.not_done[r] * (gamma * (t1[r].min(t2[r]) - beta * pen[r]));
    let stats = twin_td_errors(b, [&c1.online.out, &c2.online.out], [&mut c1.dq, &mut c2.dq], y, f32::min);

    let [g1, g2] = &mut ws.critic_grads;
    side_by_side_critics((c1, g1), (c2, g2), |k, (c, g): (&mut CriticBuffers, &mut DeepMlp)| {
        backward(&nets[k], xa, &c.online, &c.dq, Some(g), None, &mut c.scratch)
    });
    stats
}

/// The actor's gradient at `nets` (into `ws.actor_grads`) and `[actor loss, mean BC penalty,
/// λ]`: the loss `mean(β Σ (π(s) - a)² - λ min(Q1, Q2)(s, π(s)))`, `λ = 1 / mean |min Q|`
/// (detached) with `normalize_q`, else 1.
pub(crate) fn actor_gradients(cfg: &RebracConfig, nets: &[DeepMlp; 3], batch: &Batch, ws: &mut Workspace) -> [f64; 3] {
    let actor = &nets[ACTOR];
    let (b, o, a) = (batch.size, actor.input, actor.output);
    let n = b.div_ceil(CHUNK_ROWS);
    ws.chunks.resize_with(n, ActorChunk::default);
    ws.more_grads.resize_with(n - 1, || actor.zeros_like());

    ws.chunks.par_iter_mut().enumerate().for_each(|(c, ch)| {
        let (r0, r1) = chunk_range(c, b);
        let m = r1 - r0;
        let s = &batch.observations[r0 * o..r1 * o];
        flush_subnormals(|| {
            forward(actor, Mat::row_major(s, m, o), &mut ch.pi);
            ch.pi_tanh.clear();
            ch.pi_tanh.extend(ch.pi.out.iter().map(|v| v.tanh()));
            side_by_side(&mut ch.x, s, o, &ch.pi_tanh, a, m);
            let x = Mat::row_major(&ch.x, m, o + a);
            let [q1, q2] = &mut ch.q;
            forward(&nets[Q1], x, q1);
            forward(&nets[Q2], x, q2);
        });
    });
    let (mut q_sum, mut q_abs) = (0f64, 0f64);
    for ch in &ws.chunks {
        for (&q1, &q2) in ch.q[0].out.iter().zip(&ch.q[1].out) {
            let q = q1.min(q2) as f64;
            q_sum += q;
            q_abs += q.abs();
        }
    }
    let lambda = if cfg.normalize_q { 1.0 / (q_abs / b as f64) } else { 1.0 };

    let dq = (-lambda / b as f64) as f32;
    let beta = cfg.actor_bc_coef as f32;
    let bc_scale = 2.0 * beta / b as f32;
    let grads = std::iter::once(&mut ws.actor_grads).chain(ws.more_grads.iter_mut()).collect::<Vec<_>>();
    let penalty_sum: f64 = ws
        .chunks
        .par_iter_mut()
        .zip(grads)
        .enumerate()
        .map(|(c, (ch, g))| {
            let (r0, r1) = chunk_range(c, b);
            let m = r1 - r0;
            flush_subnormals(|| {
                ch.dout.clear();
                ch.dout.resize(m * a, 0.0);
                ch.dx.resize(m * a, 0.0);
                let x = Mat::row_major(&ch.x, m, o + a);
                for k in 0..2 {
                    // The rows whose minimum critic `k` gave (Q1 on ties, as `min`'s first
                    // argument).
                    let (qk, qo) = (&ch.q[k].out, &ch.q[1 - k].out);
                    ch.dq.clear();
                    ch.dq.extend(qk.iter().zip(qo).map(|(&q, &other)| {
                        let chosen = if k == 0 { q <= other } else { q < other };
                        if chosen {
                            dq
                        } else {
                            0.0
                        }
                    }));
                    backward(&nets[Q1 + k], x, &ch.q[k], &ch.dq, None, Some((&mut ch.dx, o)), &mut ch.scratch);
                    ch.dout.iter_mut().zip(&ch.dx).for_each(|(d, x)| *d += x);
                }
                let act = &batch.actions[r0 * a..r1 * a];
                let mut pen = 0f64;
                for ((d, &pi), &x) in ch.dout.iter_mut().zip(&ch.pi_tanh).zip(act) {
                    let e = pi - x;
                    pen += (e * e) as f64;
                    *d = (*d + bc_scale * e) * (1.0 - pi * pi);
                }
                let s = Mat::row_major(&batch.observations[r0 * o..r1 * o], m, o);
                backward(actor, s, &ch.pi, &ch.dout, Some(g), None, &mut ch.scratch);
                pen
            })
        })
        .sum();
    for more in &ws.more_grads {
        add_into_tensors(&mut ws.actor_grads.t, &more.t);
    }
    let penalty = penalty_sum / b as f64;
    [beta as f64 * penalty - lambda * q_sum / b as f64, penalty, lambda]
}
