//! TD3+BC's gradients on host buffers, for the CPU: every derivative written out by hand (each
//! matmul one direct call into `gemm`, the elementwise work of a layer in one pass), no
//! autodiff graph, buffers reused across updates.
//!
//! Critic step: the target actor's forward on `s'` runs in chunks of [`CHUNK_ROWS`] rows in
//! parallel and writes `[s', a']`; then the two critics run side by side on the whole batch
//! (one thread each: the target critic's forward on `[s', a']` and the online one's on
//! `[s, a]`), and, after `y = r + γ (1 - d) min(Q1', Q2')` couples them, their backward
//! passes, each straight into its own gradient. A matmul over the whole batch packs each weight
//! once and runs longer microkernels than two over half of it, and no gradients are summed.
//! Actor step: a chain (actor, Q1 on `[s, π(s)]`, back through Q1 to its action input, back
//! through the actor) in chunks of rows that run in parallel, each into its own gradient
//! buffers, summed at the end, with one synchronisation for `λ` (a mean over the whole batch).
//! The online critic's parameter gradients of the actor loss, which the authors' code computes
//! and throws away, are never computed. Chunks have a fixed size, so the results do not depend
//! on the thread count.
//!
//! The math is [`super`]'s losses; the tests check these gradients against burn's autodiff.

use rayon::prelude::*;

use super::{Mlp, Td3BcConfig, ACTOR, Q1, Q2};
use crate::nets::{col_sums, flush_subnormals, matmul, Acts, Batch, Mat};

/// Rows per parallel chunk of the actor's batch and of the target actor's forward.
pub(crate) const CHUNK_ROWS: usize = 128;

/// Buffers of the critic and actor steps.
pub(crate) struct Workspace {
    /// Rows per parallel chunk of the target actor's forward.
    pub chunk_rows: usize,
    /// The target actor's forward, per chunk.
    target_actor: Vec<Acts>,
    /// `[s, a]` and `[s', a']` rows of the whole batch.
    xa: Vec<f32>,
    xn: Vec<f32>,
    /// Buffers of Q1 and Q2.
    critics: [CriticBuffers; 2],
    /// The critics' parameter gradients.
    pub critic_grads: [Mlp; 2],
    pub actor: ActorWorkspace,
}

impl Workspace {
    pub fn new(actor: &Mlp, critic: &Mlp) -> Self {
        Self {
            chunk_rows: CHUNK_ROWS,
            target_actor: Vec::new(),
            xa: Vec::new(),
            xn: Vec::new(),
            critics: Default::default(),
            critic_grads: [critic.zeros_like(), critic.zeros_like()],
            actor: ActorWorkspace::new(actor),
        }
    }
}

/// Buffers of one critic in the critic step.
#[derive(Default)]
struct CriticBuffers {
    /// Its target's forward on `[s', a']`.
    target: Acts,
    /// Its forward on `[s, a]`.
    online: Acts,
    /// The loss's gradient with respect to its output.
    dq: Vec<f32>,
    scratch: Scratch,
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

/// Scratch of one backward pass.
#[derive(Default)]
struct Scratch {
    /// The output layer's weights transposed (`out x hidden`).
    w2t: Vec<f32>,
    /// A hidden layer's output gradient before its ReLU's backward.
    raw: Vec<f32>,
    /// After it: the gradient of its pre-activation.
    dz: Vec<f32>,
}

/// The elementwise passes below are compiled for AVX2 too, chosen at run time (the same
/// operations in the same order, so the same results).
macro_rules! simd {
    ($f:item) => {
        #[multiversion::multiversion(targets("x86_64+avx2+fma"))]
        $f
    };
}

simd! {
/// `x = max(x + bias, 0)` row by row.
fn bias_relu(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0));
    }
}
}

/// `x += bias` row by row.
fn add_bias(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
    }
}

/// `v` where `h > 0`, else `+0` (a select as a bit mask: the sign of `h` is a coin flip that a
/// branch predictor cannot learn, and a select of a computed value is often compiled to one).
#[inline(always)]
fn where_positive(h: f32, v: f32) -> f32 {
    f32::from_bits(v.to_bits() & u32::from(h > 0.0).wrapping_neg())
}

// The ReLU backward passes write into a buffer other than their input: in place, the
// compiler turns "keep or zero" into a masked store, microcoded on some CPUs (AMD Zen 1).

simd! {
/// `dst = g ⊙ 1(h > 0)` (the ReLU's backward) and `sums` = the column sums of `dst` (the bias
/// gradient), in one pass.
fn relu_backward_col_sums(dst: &mut [f32], g: &[f32], h: &[f32], sums: &mut [f32]) {
    sums.fill(0.0);
    let w = sums.len();
    for ((d, g), h) in dst.chunks_exact_mut(w).zip(g.chunks_exact(w)).zip(h.chunks_exact(w)) {
        for (((d, &g), &h), s) in d.iter_mut().zip(g).zip(h).zip(sums.iter_mut()) {
            *d = where_positive(h, g);
            *s += *d;
        }
    }
}
}

simd! {
/// `dst = g ⊙ 1(h > 0)`.
fn relu_backward(dst: &mut [f32], g: &[f32], h: &[f32]) {
    dst.iter_mut().zip(g).zip(h).for_each(|((d, &g), &h)| *d = where_positive(h, g));
}
}

simd! {
/// `dz = dout · wᵀ` for a narrow `dout` (`rows x out`): `wt` is `wᵀ` (`out x h`), `dz` rows of
/// `h`; the sum over the output columns in their order.
fn narrow_matmul(dz: &mut [f32], dout: &[f32], wt: &[f32], out: usize) {
    let h = wt.len() / out;
    for (z, d) in dz.chunks_exact_mut(h).zip(dout.chunks_exact(out)) {
        z.iter_mut().zip(&wt[..h]).for_each(|(z, w)| *z = d[0] * w);
        for c in 1..out {
            let d = d[c];
            z.iter_mut().zip(&wt[c * h..(c + 1) * h]).for_each(|(z, w)| *z += d * w);
        }
    }
}
}

simd! {
/// `dz = (dq · w) ⊙ 1(h > 0)` row by row: the backward of a one-output layer whose output
/// gradient is the same `dq` in every row.
fn constant_output_backward(dz: &mut [f32], h: &[f32], w: &[f32], dq: f32) {
    for (z, h) in dz.chunks_exact_mut(w.len()).zip(h.chunks_exact(w.len())) {
        for ((z, &h), &w) in z.iter_mut().zip(h).zip(w) {
            *z = where_positive(h, dq * w);
        }
    }
}
}

/// Forward of `net` on `x` (`rows x net.input`), keeping its activations: the same math as
/// [`crate::nets::forward`], each layer one matmul and one pass for its bias (and ReLU).
fn forward(net: &Mlp, x: Mat, acts: &mut Acts) {
    let (b, h, out) = (x.rows, net.hidden, net.output);
    debug_assert_eq!(x.cols, net.input);
    acts.h1.resize(b * h, 0.0);
    matmul(&mut acts.h1, h, x, Mat::row_major(&net.t[0], net.input, h), false);
    bias_relu(&mut acts.h1, &net.t[1]);
    acts.h2.resize(b * h, 0.0);
    matmul(&mut acts.h2, h, Mat::row_major(&acts.h1, b, h), Mat::row_major(&net.t[2], h, h), false);
    bias_relu(&mut acts.h2, &net.t[3]);
    acts.out.resize(b * out, 0.0);
    matmul(&mut acts.out, out, Mat::row_major(&acts.h2, b, h), Mat::row_major(&net.t[4], h, out), false);
    add_bias(&mut acts.out, &net.t[5]);
}

/// Backward of `net` from `dout` (`rows x net.output`, the loss's gradient with respect to the
/// output) at the activations `acts` of its forward on `x`, the parameter gradients into `g`:
/// the same math as [`crate::nets::backward_dropout`], with the narrow output layer's backward, each
/// ReLU's and each bias gradient in one pass per layer.
fn backward(net: &Mlp, x: Mat, acts: &Acts, dout: &[f32], g: &mut Mlp, s: &mut Scratch) {
    let (b, h, out) = (x.rows, net.hidden, net.output);
    let [g_w0, g_b0, g_w1, g_b1, g_w2, g_b2] = g.view_mut();
    let h1 = Mat::row_major(&acts.h1, b, h);
    matmul(g_w2, out, Mat::row_major(&acts.h2, b, h).t(), Mat::row_major(dout, b, out), false);
    col_sums(dout, g_b2);

    // dz2 = (dout · w2ᵀ) ⊙ 1(h2 > 0), against w2ᵀ (`out x h`, a few rows).
    s.w2t.resize(out * h, 0.0);
    for (j, w) in net.t[4].chunks_exact(out).enumerate() {
        for (c, &w) in w.iter().enumerate() {
            s.w2t[c * h + j] = w;
        }
    }
    s.raw.resize(b * h, 0.0);
    narrow_matmul(&mut s.raw, dout, &s.w2t, out);
    s.dz.resize(b * h, 0.0);
    relu_backward_col_sums(&mut s.dz, &s.raw, &acts.h2, g_b1);
    let dz2 = Mat::row_major(&s.dz, b, h);
    matmul(g_w1, h, h1.t(), dz2, false);

    // dz1 = (dz2 · w1ᵀ) ⊙ 1(h1 > 0), into dz2's buffer.
    matmul(&mut s.raw, h, dz2, Mat::row_major(&net.t[2], h, h).t(), false);
    relu_backward_col_sums(&mut s.dz, &s.raw, &acts.h1, g_b0);
    matmul(g_w0, h, x.t(), Mat::row_major(&s.dz, b, h), false);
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
/// `noise` is the clipped smoothing noise (`b x A`).
pub(crate) fn critic_gradients(
    cfg: &Td3BcConfig,
    nets: &[Mlp; 3],
    targets: &[Mlp; 3],
    batch: &Batch,
    noise: &[f32],
    ws: &mut Workspace,
) -> [f64; 2] {
    let (b, o, a) = (batch.size, nets[ACTOR].input, nets[ACTOR].output);
    let w = o + a;
    let rows = ws.chunk_rows.max(1);
    ws.target_actor.resize_with(b.div_ceil(rows), Acts::default);
    ws.xa.resize(b * w, 0.0);
    ws.xn.resize(b * w, 0.0);

    // `a' = clamp(π'(s') + noise, -1, 1)` into `[s', a']`, and `[s, a]`, by chunks of rows.
    let ta = &targets[ACTOR];
    ws.target_actor
        .par_iter_mut()
        .zip(ws.xn.par_chunks_mut(rows * w))
        .zip(ws.xa.par_chunks_mut(rows * w))
        .enumerate()
        .for_each(|(c, ((at, xn), xa))| {
            let (r0, r1) = (c * rows, (c * rows + rows).min(b));
            let m = r1 - r0;
            flush_subnormals(|| {
                let s2 = &batch.next_observations[r0 * o..r1 * o];
                forward(ta, Mat::row_major(s2, m, o), at);
                let (s, act, noise) = (&batch.observations[r0 * o..], &batch.actions[r0 * a..], &noise[r0 * a..]);
                for r in 0..m {
                    let row = &mut xn[r * w..(r + 1) * w];
                    row[..o].copy_from_slice(&s2[r * o..(r + 1) * o]);
                    for j in 0..a {
                        row[o + j] = (at.out[r * a + j].tanh() + noise[r * a + j]).clamp(-1.0, 1.0);
                    }
                    let row = &mut xa[r * w..(r + 1) * w];
                    row[..o].copy_from_slice(&s[r * o..(r + 1) * o]);
                    row[o..].copy_from_slice(&act[r * a..(r + 1) * a]);
                }
            })
        });

    // Each critic's target on `[s', a']` and itself on `[s, a]`, one thread per critic.
    let xn = Mat::row_major(&ws.xn, b, w);
    let xa = Mat::row_major(&ws.xa, b, w);
    let [c1, c2] = &mut ws.critics;
    let forwards = |k: usize, c: &mut CriticBuffers| {
        flush_subnormals(|| {
            forward(&targets[k], xn, &mut c.target);
            forward(&nets[k], xa, &mut c.online);
        })
    };
    rayon::join(|| forwards(Q1, c1), || forwards(Q2, c2));

    let gamma = cfg.discount as f32;
    let inv_b = 1.0 / b as f32;
    let (mut loss, mut q_sum) = (0f64, 0f64);
    c1.dq.resize(b, 0.0);
    c2.dq.resize(b, 0.0);
    for r in 0..b {
        let y = batch.rewards[r] + batch.not_done[r] * (gamma * c1.target.out[r].min(c2.target.out[r]));
        let (d1, d2) = (c1.online.out[r] - y, c2.online.out[r] - y);
        loss += (d1 * d1 + d2 * d2) as f64;
        q_sum += c1.online.out[r] as f64;
        c1.dq[r] = 2.0 * d1 * inv_b;
        c2.dq[r] = 2.0 * d2 * inv_b;
    }

    let [g1, g2] = &mut ws.critic_grads;
    let backwards = |k: usize, c: &mut CriticBuffers, g: &mut Mlp| {
        flush_subnormals(|| backward(&nets[k], xa, &c.online, &c.dq, g, &mut c.scratch))
    };
    rayon::join(|| backwards(Q1, c1, g1), || backwards(Q2, c2, g2));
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
            forward(actor, Mat::row_major(s, m, o), &mut ch.pi);
            ch.pi_tanh.clear();
            ch.pi_tanh.extend(ch.pi.out.iter().map(|v| v.tanh()));
            if let Some((q1, _)) = critic {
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
    [-lambda * q_sum / b as f64 + bc_loss, bc_loss, lambda]
}
