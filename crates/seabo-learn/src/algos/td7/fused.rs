//! TD7's gradients on host buffers, for the CPU: every derivative written out by hand (each
//! matmul one direct call into `gemm`), no autodiff graph, buffers reused across updates.
//!
//! Every part of TD7's losses is a function of one row, but for two means (the critic's and
//! the encoder's `1/B`, known in advance, and the actor's `λ`, one synchronisation), so the
//! batch runs in chunks of [`CHUNK_ROWS`] rows in parallel, each chunk the whole chain of its
//! rows (the targets, the fixed encoder, both critics, the encoder's loss; then the actor's
//! chain through the updated critics) into its own gradients, summed in chunk order at the
//! end. Chunks have a fixed size, so the results do not depend on the thread count.
//! Gradients nothing trains are never computed: the critics' parameter gradients of the actor
//! loss (which the authors' code computes and discards), input gradients of detached inputs,
//! the first layers' input gradients.
//!
//! The math is [`super::agent`]'s; the tests check these gradients against burn's autodiff.

use std::ops::Range;

use rayon::prelude::*;

use super::config::Td7Config;
use super::state::{Layers, Linear, State, Trained, ValueClip, ZSA};
use crate::nets::host::{col_sums, fill_rows, flush_subnormals, matmul, relu, Batch, Mat};
use crate::nets::passes::{exp_m1_negative, relu_backward};

/// Rows per parallel chunk.
pub(crate) const CHUNK_ROWS: usize = 128;
/// `AvgL1Norm`'s floor of the mean absolute value (the authors' `eps`).
pub(crate) const L1_EPS: f32 = 1e-8;

fn rm(v: &[f32], rows: usize, cols: usize) -> Mat<'_> {
    Mat::row_major(v, rows, cols)
}

/// `y = x w + b`.
fn dense(l: &Linear, x: Mat, y: &mut Vec<f32>) {
    debug_assert_eq!(x.cols, l.input);
    fill_rows(y, x.rows, &l.b);
    matmul(y, l.output, x, rm(&l.w, l.input, l.output), true);
}

/// Backward of [`dense`] from `dy`: the weight and bias gradients into `g` (when given), and
/// the gradient of the input columns `cols` into `dx` (when given, `rows x cols.len()`).
fn dense_back(l: &Linear, x: Mat, dy: &[f32], g: Option<&mut Linear>, dx: Option<(&mut Vec<f32>, Range<usize>)>) {
    let dy_m = rm(dy, x.rows, l.output);
    if let Some(g) = g {
        matmul(&mut g.w, l.output, x.t(), dy_m, false);
        col_sums(dy, &mut g.b);
    }
    if let Some((dx, cols)) = dx {
        let w = cols.len();
        dx.resize(x.rows * w, 0.0);
        let wt = rm(&l.w[cols.start * l.output..cols.end * l.output], w, l.output).t();
        matmul(dx, w, dy_m, wt, false);
    }
}

/// ELU (α = 1) in place, `exp(x) - 1` below 0 by [`exp_m1_negative`] (compiled for AVX2 too,
/// chosen at run time: the same operations in the same order, so the same results).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub(crate) fn elu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = if *v > 0.0 { *v } else { exp_m1_negative(*v) });
}

/// `dst = g ⊙ elu'`, from the ELU's outputs `y` (its derivative is 1 where `y > 0`, else
/// `exp(x) = y + 1`).
fn elu_backward(dst: &mut Vec<f32>, g: &[f32], y: &[f32]) {
    dst.resize(g.len(), 0.0);
    dst.iter_mut().zip(g).zip(y).for_each(|((d, &g), &y)| *d = if y > 0.0 { g } else { g * (y + 1.0) });
}

/// `dst = g ⊙ 1(h > 0)`, sized.
fn relu_back(dst: &mut Vec<f32>, g: &[f32], h: &[f32]) {
    dst.resize(g.len(), 0.0);
    relu_backward(dst, g, h);
}

/// The authors' `AvgL1Norm`, `x / max(mean |x|, ε)` per row of `w` values, in place; each
/// row's mean absolute value (before the floor) into `mean`.
pub(crate) fn avg_l1_norm(x: &mut [f32], w: usize, mean: &mut Vec<f32>) {
    mean.clear();
    for row in x.chunks_exact_mut(w) {
        let m = row.iter().map(|v| v.abs()).sum::<f32>() / w as f32;
        let d = m.max(L1_EPS);
        row.iter_mut().for_each(|v| *v /= d);
        mean.push(m);
    }
}

/// The sign as torch's `abs` differentiates: 0 at 0.
fn sign(y: f32) -> f32 {
    if y > 0.0 {
        1.0
    } else if y < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Backward of [`avg_l1_norm`] from its outputs `y` and means: `dx = (g - sign(y) · mean(g ⊙
/// y)) / m`, or `g / ε` in a row held at the floor; `g`'s rows are `stride` apart.
fn avg_l1_backward(dx: &mut Vec<f32>, g: &[f32], stride: usize, y: &[f32], mean: &[f32], w: usize) {
    dx.resize(y.len(), 0.0);
    for (r, ((dx, y), &m)) in dx.chunks_exact_mut(w).zip(y.chunks_exact(w)).zip(mean).enumerate() {
        let g = &g[r * stride..r * stride + w];
        let d = m.max(L1_EPS);
        let through = if m >= L1_EPS { g.iter().zip(y).map(|(g, y)| g * y).sum::<f32>() / w as f32 } else { 0.0 };
        dx.iter_mut().zip(g).zip(y).for_each(|((dx, &g), &y)| *dx = (g - sign(y) * through) / d);
    }
}

/// The rows of `parts` (`(values, width)`, `rows` rows each) side by side into `dst`.
fn concat(dst: &mut Vec<f32>, parts: &[(&[f32], usize)], rows: usize) {
    let w: usize = parts.iter().map(|p| p.1).sum();
    dst.resize(rows * w, 0.0);
    for (r, row) in dst.chunks_exact_mut(w).enumerate() {
        let mut at = 0;
        for &(v, pw) in parts {
            row[at..at + pw].copy_from_slice(&v[r * pw..(r + 1) * pw]);
            at += pw;
        }
    }
}

/// Each of `K` layers' gradient buffer, or none.
fn layers_mut<const K: usize>(g: Option<&mut [Linear]>) -> [Option<&mut Linear>; K] {
    match g {
        Some(g) => {
            let mut it = g.iter_mut();
            std::array::from_fn(|_| it.next())
        }
        None => std::array::from_fn(|_| None),
    }
}

/// Scratch of the backward passes.
#[derive(Default)]
pub(crate) struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

/// The state encoder's forward: its hidden ELU outputs and `z_s`, with each row's mean
/// absolute value before the normalisation.
#[derive(Default)]
pub(crate) struct ZsPass {
    h1: Vec<f32>,
    h2: Vec<f32>,
    pub z: Vec<f32>,
    mean: Vec<f32>,
}

/// `z_s = AvgL1Norm(f(s))` of the encoder `enc`.
pub(crate) fn zs_forward(enc: &Layers, s: Mat, p: &mut ZsPass) {
    let (l, rows) = (&enc.0, s.rows);
    dense(&l[0], s, &mut p.h1);
    elu(&mut p.h1);
    dense(&l[1], rm(&p.h1, rows, l[1].input), &mut p.h2);
    elu(&mut p.h2);
    dense(&l[2], rm(&p.h2, rows, l[2].input), &mut p.z);
    avg_l1_norm(&mut p.z, l[2].output, &mut p.mean);
}

/// The state-action encoder's forward: its input `[z_s, a]`, hidden ELU outputs and `z_sa`.
#[derive(Default)]
struct ZsaPass {
    x: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    out: Vec<f32>,
}

/// `z_sa = g([z_s, a])` of the encoder `enc` for `rows` rows.
fn zsa_forward(enc: &Layers, zs: &[f32], a: &[f32], rows: usize, p: &mut ZsaPass) {
    let l = &enc.0[ZSA..];
    let z = enc.0[2].output;
    concat(&mut p.x, &[(zs, z), (a, l[0].input - z)], rows);
    dense(&l[0], rm(&p.x, rows, l[0].input), &mut p.h1);
    elu(&mut p.h1);
    dense(&l[1], rm(&p.h1, rows, l[1].input), &mut p.h2);
    elu(&mut p.h2);
    dense(&l[2], rm(&p.h2, rows, l[2].input), &mut p.out);
}

/// The actor's forward: `AvgL1Norm` of its first layer, the input `[that, z_s]` of the second,
/// the ReLU outputs, and `π(s) = tanh(...)`.
#[derive(Default)]
pub(crate) struct ActorPass {
    h0: Vec<f32>,
    mean0: Vec<f32>,
    x1: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    pub out: Vec<f32>,
}

/// `π(s, z_s)`.
pub(crate) fn actor_forward(actor: &Layers, s: Mat, zs: &[f32], p: &mut ActorPass) {
    let (l, rows) = (&actor.0, s.rows);
    let h = l[0].output;
    dense(&l[0], s, &mut p.h0);
    avg_l1_norm(&mut p.h0, h, &mut p.mean0);
    concat(&mut p.x1, &[(p.h0.as_slice(), h), (zs, l[1].input - h)], rows);
    dense(&l[1], rm(&p.x1, rows, l[1].input), &mut p.h1);
    relu(&mut p.h1);
    dense(&l[2], rm(&p.h1, rows, l[2].input), &mut p.h2);
    relu(&mut p.h2);
    dense(&l[3], rm(&p.h2, rows, l[3].input), &mut p.out);
    p.out.iter_mut().for_each(|v| *v = v.tanh());
}

/// One critic's forward: `AvgL1Norm` of its first layer on `[s, a]`, the input `[that, z_sa,
/// z_s]` of the second, the ELU outputs, and `Q`.
#[derive(Default)]
struct CriticPass {
    h0: Vec<f32>,
    mean0: Vec<f32>,
    x1: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    out: Vec<f32>,
}

/// `Q(s, a, z_sa, z_s)` of critic `q`, `sa` the rows `[s, a]`.
fn critic_forward(q: &Layers, sa: Mat, zsa: &[f32], zs: &[f32], p: &mut CriticPass) {
    let (l, rows) = (&q.0, sa.rows);
    let (h, z) = (l[0].output, (l[1].input - l[0].output) / 2);
    dense(&l[0], sa, &mut p.h0);
    avg_l1_norm(&mut p.h0, h, &mut p.mean0);
    concat(&mut p.x1, &[(p.h0.as_slice(), h), (zsa, z), (zs, z)], rows);
    dense(&l[1], rm(&p.x1, rows, l[1].input), &mut p.h1);
    elu(&mut p.h1);
    dense(&l[2], rm(&p.h1, rows, l[2].input), &mut p.h2);
    elu(&mut p.h2);
    dense(&l[3], rm(&p.h2, rows, l[3].input), &mut p.out);
}

/// Backward of [`critic_forward`] from `dq`: the parameter gradients into `g` (when given), and
/// (when given) the gradients of `sa`'s last `a_dim` columns (the action) and of `z_sa`.
#[allow(clippy::too_many_arguments)]
fn critic_backward(
    q: &Layers,
    sa: Mat,
    a_dim: usize,
    p: &CriticPass,
    dq: &[f32],
    g: Option<&mut Layers>,
    inputs: Option<(&mut Vec<f32>, &mut Vec<f32>)>,
    s: &mut Scratch,
) {
    let (l, rows) = (&q.0, sa.rows);
    let (h, z) = (l[0].output, (l[1].input - l[0].output) / 2);
    let [g0, g1, g2, g3] = layers_mut(g.map(|g| g.0.as_mut_slice()));
    dense_back(&l[3], rm(&p.h2, rows, h), dq, g3, Some((&mut s.a, 0..h)));
    elu_backward(&mut s.b, &s.a, &p.h2);
    dense_back(&l[2], rm(&p.h1, rows, h), &s.b, g2, Some((&mut s.a, 0..h)));
    elu_backward(&mut s.b, &s.a, &p.h1);
    let cols = if inputs.is_some() { h + z } else { h };
    dense_back(&l[1], rm(&p.x1, rows, l[1].input), &s.b, g1, Some((&mut s.a, 0..cols)));
    avg_l1_backward(&mut s.c, &s.a, cols, &p.h0, &p.mean0, h);
    match inputs {
        Some((da, dzsa)) => {
            dzsa.resize(rows * z, 0.0);
            for (d, row) in dzsa.chunks_exact_mut(z).zip(s.a.chunks_exact(cols)) {
                d.copy_from_slice(&row[h..h + z]);
            }
            dense_back(&l[0], sa, &s.c, g0, Some((da, sa.cols - a_dim..sa.cols)));
        }
        None => dense_back(&l[0], sa, &s.c, g0, None),
    }
}

/// Backward of the encoder's loss from `dpred` (its gradient at `z_sa`) through the
/// state-action encoder's pass `zsa` and the state encoder's `zs` on `s`, into `g`.
fn encoder_backward(enc: &Layers, s: Mat, zs: &ZsPass, zsa: &ZsaPass, dpred: &[f32], g: &mut Layers, sc: &mut Scratch) {
    let (l, rows) = (&enc.0, s.rows);
    let (h, z) = (l[0].output, l[2].output);
    let [g0, g1, g2, g3, g4, g5] = layers_mut(Some(g.0.as_mut_slice()));
    dense_back(&l[5], rm(&zsa.h2, rows, h), dpred, g5, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &zsa.h2);
    dense_back(&l[4], rm(&zsa.h1, rows, h), &sc.b, g4, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &zsa.h1);
    dense_back(&l[3], rm(&zsa.x, rows, l[3].input), &sc.b, g3, Some((&mut sc.a, 0..z)));
    avg_l1_backward(&mut sc.c, &sc.a, z, &zs.z, &zs.mean, z);
    dense_back(&l[2], rm(&zs.h2, rows, h), &sc.c, g2, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &zs.h2);
    dense_back(&l[1], rm(&zs.h1, rows, h), &sc.b, g1, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &zs.h1);
    dense_back(&l[0], s, &sc.b, g0, None);
}

/// The gradient of the action columns of the state-action encoder's input from `dout` (its
/// gradient at `z_sa`), into `da`.
fn zsa_action_backward(enc: &Layers, p: &ZsaPass, dout: &[f32], da: &mut Vec<f32>, sc: &mut Scratch) {
    let l = &enc.0[ZSA..];
    let (h, z) = (l[0].output, enc.0[2].output);
    let rows = p.h1.len() / h;
    dense_back(&l[2], rm(&p.h2, rows, h), dout, None, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &p.h2);
    dense_back(&l[1], rm(&p.h1, rows, h), &sc.b, None, Some((&mut sc.a, 0..h)));
    elu_backward(&mut sc.b, &sc.a, &p.h1);
    dense_back(&l[0], rm(&p.x, rows, l[0].input), &sc.b, None, Some((da, z..l[0].input)));
}

/// Backward of [`actor_forward`] on `s` from `dpi` (the loss's gradient at `π(s)`), into `g`.
fn actor_backward(actor: &Layers, s: Mat, p: &ActorPass, dpi: &[f32], g: &mut Layers, sc: &mut Scratch) {
    let (l, rows) = (&actor.0, s.rows);
    let h = l[0].output;
    let [g0, g1, g2, g3] = layers_mut(Some(g.0.as_mut_slice()));
    sc.c.clear();
    sc.c.extend(dpi.iter().zip(&p.out).map(|(d, pi)| d * (1.0 - pi * pi)));
    dense_back(&l[3], rm(&p.h2, rows, h), &sc.c, g3, Some((&mut sc.a, 0..h)));
    relu_back(&mut sc.b, &sc.a, &p.h2);
    dense_back(&l[2], rm(&p.h1, rows, h), &sc.b, g2, Some((&mut sc.a, 0..h)));
    relu_back(&mut sc.b, &sc.a, &p.h1);
    dense_back(&l[1], rm(&p.x1, rows, l[1].input), &sc.b, g1, Some((&mut sc.a, 0..h)));
    avg_l1_backward(&mut sc.c, &sc.a, h, &p.h0, &p.mean0, h);
    dense_back(&l[0], s, &sc.c, g0, None);
}

/// The critic step's sums over a chunk's rows, in `f64`, and the range of its targets.
#[derive(Clone, Copy, Debug)]
struct CriticSums {
    encoder_loss: f64,
    critic_loss: f64,
    q: f64,
    priority: f64,
    y_max: f32,
    y_min: f32,
}

/// One chunk of rows: every pass of its rows, and its gradients.
#[derive(Default)]
struct Chunk {
    // the critic's targets
    target_zs: ZsPass,
    target_pi: ActorPass,
    next_sa: Vec<f32>,
    target_zsa: ZsaPass,
    target_q: [CriticPass; 2],
    // the critics at the fixed encoder's embeddings
    fixed_zs: ZsPass,
    fixed_zsa: ZsaPass,
    sa: Vec<f32>,
    q: [CriticPass; 2],
    dq: Vec<f32>,
    // the encoder's loss
    next_zs: ZsPass,
    zs: ZsPass,
    zsa: ZsaPass,
    dpred: Vec<f32>,
    // the actor's chain
    pi: ActorPass,
    pi_sa: Vec<f32>,
    pi_zsa: ZsaPass,
    pi_q: [CriticPass; 2],
    d_action: [Vec<f32>; 2],
    d_zsa: [Vec<f32>; 2],
    d_pi: Vec<f32>,
    /// The actor loss's gradient at each critic's output (`-1 / 2B`, every row).
    d_q: Vec<f32>,
    scratch: Scratch,
    grads: Option<Trained>,
}

/// Buffers of the fused update, reused across updates.
pub(crate) struct Workspace {
    /// Rows per parallel chunk.
    pub chunk_rows: usize,
    chunks: Vec<Chunk>,
}

impl Default for Workspace {
    fn default() -> Self {
        Self { chunk_rows: CHUNK_ROWS, chunks: Vec::new() }
    }
}

impl Workspace {
    /// The gradients of the last update (the sum over its chunks).
    pub fn grads(&self) -> &Trained {
        self.chunks[0].grads.as_ref().expect("gradients after an update")
    }

    /// `chunks` chunks, each with gradient buffers shaped as `like`.
    fn prepare(&mut self, chunks: usize, like: &Trained) {
        self.chunks.resize_with(chunks, Chunk::default);
        for c in &mut self.chunks {
            c.grads.get_or_insert_with(|| like.zeros_like());
        }
    }

    /// Sums the chunks' gradients of the actor (`actor`) or of the encoder and the critics
    /// into the first chunk's.
    fn sum_grads(&mut self, actor: bool) {
        fn nets(g: &mut Option<Trained>, actor: bool) -> Vec<&mut Layers> {
            let g = g.as_mut().expect("gradients");
            match actor {
                true => vec![&mut g.actor],
                false => {
                    let [q1, q2] = &mut g.q;
                    vec![&mut g.encoder, q1, q2]
                }
            }
        }
        let (first, rest) = self.chunks.split_first_mut().expect("one chunk at least");
        let mut total = nets(&mut first.grads, actor);
        for c in rest {
            for (t, g) in total.iter_mut().zip(nets(&mut c.grads, actor)) {
                t.add(g);
            }
        }
    }
}

/// What the critic step of [`critic_gradients`] reports.
pub(crate) struct CriticStep {
    /// `[encoder loss, critic loss, mean Q, mean priority]`.
    pub stats: [f64; 4],
    /// The largest and smallest target of the batch.
    pub y_range: (f32, f32),
}

/// The encoder's and the critics' gradients at `st` (into the workspace) for `batch` with the
/// clipped smoothing noise `noise` (`b x A`), and each row's new priority into `priorities`.
pub(crate) fn critic_gradients(
    cfg: &Td7Config,
    st: &State,
    batch: &Batch,
    noise: &[f32],
    priorities: &mut Vec<f32>,
    ws: &mut Workspace,
) -> CriticStep {
    let (b, o) = (batch.size, st.nets.actor.0[0].input);
    let a = st.nets.actor.0[3].output;
    let rows = ws.chunk_rows.max(1);
    ws.prepare(b.div_ceil(rows), &st.nets);
    priorities.resize(b, 0.0);
    let gamma = cfg.discount as f32;
    let (mp, alpha) = (cfg.min_priority as f32, cfg.lap_alpha as f32);
    let ValueClip { min_target, max_target, .. } = st.clip;
    let (inv_b, inv_bz) = (1.0 / b as f32, 1.0 / (b * st.nets.encoder.0[2].output) as f32);
    let sums: Vec<CriticSums> = ws
        .chunks
        .par_iter_mut()
        .zip(priorities.par_chunks_mut(rows))
        .enumerate()
        .map(|(c, (ch, prio))| {
            let (r0, r1) = (c * rows, (c * rows + rows).min(b));
            let m = r1 - r0;
            let s = rm(&batch.observations[r0 * o..r1 * o], m, o);
            let s2 = rm(&batch.next_observations[r0 * o..r1 * o], m, o);
            let act = &batch.actions[r0 * a..r1 * a];
            flush_subnormals(|| {
                let z = st.nets.encoder.0[2].output;
                // y = r + γ (1 - d) clamp(min Q'(s', a'), ...), a' = clamp(π'(s') + noise, -1, 1)
                zs_forward(&st.fixed_encoder_target, s2, &mut ch.target_zs);
                actor_forward(&st.target_actor, s2, &ch.target_zs.z, &mut ch.target_pi);
                let next_a = &mut ch.target_pi.out;
                next_a.iter_mut().zip(&noise[r0 * a..r1 * a]).for_each(|(x, e)| *x = (*x + e).clamp(-1.0, 1.0));
                zsa_forward(&st.fixed_encoder_target, &ch.target_zs.z, next_a, m, &mut ch.target_zsa);
                concat(&mut ch.next_sa, &[(s2.data, o), (next_a.as_slice(), a)], m);
                for (k, tq) in ch.target_q.iter_mut().enumerate() {
                    critic_forward(&st.target_q[k], rm(&ch.next_sa, m, o + a), &ch.target_zsa.out, &ch.target_zs.z, tq);
                }
                // the critics at the fixed encoder's embeddings of (s, a)
                zs_forward(&st.fixed_encoder, s, &mut ch.fixed_zs);
                zsa_forward(&st.fixed_encoder, &ch.fixed_zs.z, act, m, &mut ch.fixed_zsa);
                concat(&mut ch.sa, &[(s.data, o), (act, a)], m);
                for (k, q) in ch.q.iter_mut().enumerate() {
                    critic_forward(&st.nets.q[k], rm(&ch.sa, m, o + a), &ch.fixed_zsa.out, &ch.fixed_zs.z, q);
                }
                let mut sums = CriticSums {
                    encoder_loss: 0.0,
                    critic_loss: 0.0,
                    q: 0.0,
                    priority: 0.0,
                    y_max: f32::NEG_INFINITY,
                    y_min: f32::INFINITY,
                };
                ch.dq.resize(2 * m, 0.0);
                let [t1, t2] = [&ch.target_q[0].out, &ch.target_q[1].out];
                for r in 0..m {
                    let next = t1[r].min(t2[r]).clamp(min_target, max_target);
                    let y = batch.rewards[r0 + r] + batch.not_done[r0 + r] * gamma * next;
                    sums.y_max = sums.y_max.max(y);
                    sums.y_min = sums.y_min.min(y);
                    let mut worst = 0f32;
                    for k in 0..2 {
                        let q = ch.q[k].out[r];
                        let td = (q - y).abs();
                        worst = worst.max(td);
                        let (loss, slope) = if td < mp { (0.5 * td * td, td) } else { (mp * td, mp) };
                        sums.critic_loss += loss as f64;
                        sums.q += q as f64;
                        ch.dq[k * m + r] = inv_b * slope * sign(q - y);
                    }
                    prio[r] = worst.max(mp).powf(alpha);
                    sums.priority += prio[r] as f64;
                }
                let g = ch.grads.as_mut().expect("gradients");
                for (k, gq) in g.q.iter_mut().enumerate() {
                    let sa = rm(&ch.sa, m, o + a);
                    let dq = &ch.dq[k * m..(k + 1) * m];
                    critic_backward(&st.nets.q[k], sa, a, &ch.q[k], dq, Some(gq), None, &mut ch.scratch);
                }
                // the encoder: mean (z_sa(z_s(s), a) - z_s(s'))²
                zs_forward(&st.nets.encoder, s2, &mut ch.next_zs);
                zs_forward(&st.nets.encoder, s, &mut ch.zs);
                zsa_forward(&st.nets.encoder, &ch.zs.z, act, m, &mut ch.zsa);
                ch.dpred.resize(m * z, 0.0);
                for ((d, &p), &t) in ch.dpred.iter_mut().zip(&ch.zsa.out).zip(&ch.next_zs.z) {
                    let e = p - t;
                    sums.encoder_loss += (e * e) as f64;
                    *d = 2.0 * inv_bz * e;
                }
                encoder_backward(&st.nets.encoder, s, &ch.zs, &ch.zsa, &ch.dpred, &mut g.encoder, &mut ch.scratch);
                sums
            })
        })
        .collect();
    ws.sum_grads(false);
    let total = |f: fn(&CriticSums) -> f64| sums.iter().map(f).sum::<f64>();
    let (bz, b2) = ((b * st.nets.encoder.0[2].output) as f64, (2 * b) as f64);
    let y_max = sums.iter().map(|s| s.y_max).fold(f32::NEG_INFINITY, f32::max);
    let y_min = sums.iter().map(|s| s.y_min).fold(f32::INFINITY, f32::min);
    CriticStep {
        stats: [
            total(|s| s.encoder_loss) / bz,
            total(|s| s.critic_loss) / b as f64,
            total(|s| s.q) / b2,
            total(|s| s.priority) / b as f64,
        ],
        y_range: (y_max, y_min),
    }
}

/// The actor's gradient at `st` (its critics already updated) into the workspace, from the
/// fixed encoder's `z_s` of the critic step just run on the same `batch`; `[actor loss, bc
/// loss, λ]`.
pub(crate) fn actor_gradients(cfg: &Td7Config, st: &State, batch: &Batch, ws: &mut Workspace) -> [f64; 3] {
    let (b, o) = (batch.size, st.nets.actor.0[0].input);
    let a = st.nets.actor.0[3].output;
    let rows = ws.chunk_rows.max(1);
    let chunk = |c: usize| (c * rows, (c * rows + rows).min(b));
    // forward, to the critics' values; the sums of Q and |Q| per chunk
    let q_sums: Vec<(f64, f64)> = ws
        .chunks
        .par_iter_mut()
        .enumerate()
        .map(|(c, ch)| {
            let (r0, r1) = chunk(c);
            let m = r1 - r0;
            let s = rm(&batch.observations[r0 * o..r1 * o], m, o);
            flush_subnormals(|| {
                actor_forward(&st.nets.actor, s, &ch.fixed_zs.z, &mut ch.pi);
                zsa_forward(&st.fixed_encoder, &ch.fixed_zs.z, &ch.pi.out, m, &mut ch.pi_zsa);
                concat(&mut ch.pi_sa, &[(s.data, o), (ch.pi.out.as_slice(), a)], m);
                let mut sums = (0f64, 0f64);
                for (k, q) in ch.pi_q.iter_mut().enumerate() {
                    critic_forward(&st.nets.q[k], rm(&ch.pi_sa, m, o + a), &ch.pi_zsa.out, &ch.fixed_zs.z, q);
                    sums.0 += q.out.iter().map(|&v| v as f64).sum::<f64>();
                    sums.1 += q.out.iter().map(|&v| v.abs() as f64).sum::<f64>();
                }
                sums
            })
        })
        .collect();
    let b2 = (2 * b) as f64;
    let lambda = cfg.lmbda * q_sums.iter().map(|s| s.1).sum::<f64>() / b2;
    let q_mean = q_sums.iter().map(|s| s.0).sum::<f64>() / b2;
    let (dq, bc_scale) = (-1.0 / b2 as f32, (2.0 * lambda / (b * a) as f64) as f32);
    // backward: through both critics and the fixed state-action encoder to the action, then
    // through the actor
    let bc_sums: Vec<f64> = ws
        .chunks
        .par_iter_mut()
        .enumerate()
        .map(|(c, ch)| {
            let (r0, r1) = chunk(c);
            let m = r1 - r0;
            let s = rm(&batch.observations[r0 * o..r1 * o], m, o);
            flush_subnormals(|| {
                ch.d_q.clear();
                ch.d_q.resize(m, dq);
                for k in 0..2 {
                    let (da, dz) = (&mut ch.d_action[k], &mut ch.d_zsa[k]);
                    let sa = rm(&ch.pi_sa, m, o + a);
                    critic_backward(&st.nets.q[k], sa, a, &ch.pi_q[k], &ch.d_q, None, Some((da, dz)), &mut ch.scratch);
                }
                let [z1, z2] = &mut ch.d_zsa;
                z1.iter_mut().zip(z2.iter()).for_each(|(x, y)| *x += y);
                zsa_action_backward(&st.fixed_encoder, &ch.pi_zsa, z1, &mut ch.d_pi, &mut ch.scratch);
                let mut bc = 0f64;
                let target = &batch.actions[r0 * a..r1 * a];
                let [a1, a2] = &ch.d_action;
                for (j, d) in ch.d_pi.iter_mut().enumerate() {
                    let e = ch.pi.out[j] - target[j];
                    bc += (e * e) as f64;
                    *d += a1[j] + a2[j] + bc_scale * e;
                }
                let g = ch.grads.as_mut().expect("gradients");
                actor_backward(&st.nets.actor, s, &ch.pi, &ch.d_pi, &mut g.actor, &mut ch.scratch);
                bc
            })
        })
        .collect();
    ws.sum_grads(true);
    let bc = bc_sums.iter().sum::<f64>() / (b * a) as f64;
    [-q_mean + lambda * bc, bc, lambda]
}
