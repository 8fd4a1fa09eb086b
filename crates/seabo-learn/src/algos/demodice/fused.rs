//! DemoDICE's gradients on host buffers, for the CPU: every derivative written out by hand,
//! the gradient penalties' second derivatives included, no autodiff graph.
//!
//! A ReLU network's gradient with respect to its input is linear in each weight once the ReLU
//! masks of the forward pass are fixed (they are piecewise constant): for
//! `f(x) = w₂ᵀ relu(W₁ᵀ relu(W₀ᵀ x + b₀) + b₁)`, `∇ₓf = W₀ (m₀ ⊙ W₁ (m₁ ⊙ w₂))`, with `mₗ` the
//! masks of hidden layer `l`. A penalty on it back-propagates through those products to the
//! weights (the biases only reach it through the masks, which have no gradient), and, for the
//! cost, whose penalised output is `g(c(x)) = log(1 / (σ(c) + ε₂) - 1 + ε₂)`, through `g'(c)`
//! to the network's output as well.
//!
//! Each network runs once on one matrix of every row its losses need: the cost on the expert's
//! `(s, a)` (LobsDICE: `(s, s')`), the data's and the `2B` mixed inputs; the value on the initial states, the data's
//! `s'` and `s`, the mixed states and the expert's states (its backward on the rows with an
//! output gradient alone). The cost's and the actor's passes run on one thread, the value's on
//! the other: about as much work each.
//!
//! The math is [`super::agent`]'s losses; the tests check these gradients against burn's
//! autodiff ([`super::reference`]).

use seabo_core::KeyMode;

use super::config::DemodiceConfig;
use super::state::{named_stats, Draws, State, Trained, EPS, EPS2, LOG_STD_RANGE, MEAN_RANGE};
use crate::learner::Stats;
use crate::nets::deep_mlp::{backward, forward, Acts, DeepMlp, Scratch};
use crate::nets::host::{flush_subnormals, matmul, Batch, Mat};

/// One network's buffers: its input rows, activations, output gradient and scratch, and the
/// input gradients of its penalised rows.
#[derive(Default)]
struct NetBuffers {
    x: Vec<f32>,
    acts: Acts,
    dout: Vec<f32>,
    scratch: Scratch,
    grad: InputGradient,
}

/// Buffers of one update.
pub(crate) struct Workspace {
    cost: NetBuffers,
    nu: NetBuffers,
    actor: NetBuffers,
    /// The gradients of every trained value.
    pub grads: Trained,
}

impl Workspace {
    pub fn new(like: &Trained) -> Self {
        Self {
            cost: NetBuffers::default(),
            nu: NetBuffers::default(),
            actor: NetBuffers::default(),
            grads: like.zeros_like(),
        }
    }
}

/// `log(1 / (σ(c) + ε₂) - 1 + ε₂)` (`-log(D / (1 - D))` for the discriminator `D = σ(c)`, kept
/// finite) and its first two derivatives in `c`.
pub(crate) fn cost_transform(c: f64) -> (f64, f64, f64) {
    let s = 1.0 / (1.0 + (-c).exp());
    let ds = s * (1.0 - s);
    let a = s + EPS2;
    let h = 1.0 / a - 1.0 + EPS2;
    // g' = -N / D with N = σ(1 - σ), D = h a²; both differentiated in c.
    let (n, d) = (ds, h * a * a);
    let dn = (1.0 - 2.0 * s) * ds;
    let dd = ds * (2.0 * h * a - 1.0);
    (h.ln(), -n / d, -(dn * d - n * dd) / (d * d))
}

/// `log(1 + exp(x))`, without overflow.
fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// The input gradient `∇ₓf` of a two-hidden-layer network of one output at rows `rows` of a
/// forward pass, and the intermediate products its backward needs.
#[derive(Default)]
struct InputGradient {
    /// `m₁ ⊙ w₂` per row (`R x h`).
    d2: Vec<f32>,
    /// `m₀ ⊙ (d₂ W₁ᵀ)` per row (`R x h`).
    d1: Vec<f32>,
    /// `d₁ W₀ᵀ` per row (`R x input`): the input gradient.
    v: Vec<f32>,
    /// Scratch of the backward.
    t1: Vec<f32>,
    t2: Vec<f32>,
}

impl InputGradient {
    /// The input gradients of rows `rows` of the forward `acts` of `net`.
    fn compute(&mut self, net: &DeepMlp, acts: &Acts, rows: std::ops::Range<usize>) {
        let (h, i, r) = (net.hidden, net.input, rows.len());
        let (m0, m1) = (&acts.h[0][rows.start * h..rows.end * h], &acts.h[1][rows.start * h..rows.end * h]);
        let w2 = net.w(2);
        self.d2.resize(r * h, 0.0);
        for (d, m) in self.d2.chunks_exact_mut(h).zip(m1.chunks_exact(h)) {
            for ((d, &m), &w) in d.iter_mut().zip(m).zip(w2) {
                *d = if m > 0.0 { w } else { 0.0 };
            }
        }
        self.d1.resize(r * h, 0.0);
        matmul(&mut self.d1, h, Mat::row_major(&self.d2, r, h), Mat::row_major(net.w(1), h, h).t(), false);
        self.d1.iter_mut().zip(m0).for_each(|(d, &m)| *d = if m > 0.0 { *d } else { 0.0 });
        self.v.resize(r * i, 0.0);
        matmul(&mut self.v, i, Mat::row_major(&self.d1, r, h), Mat::row_major(net.w(0), i, h).t(), false);
    }

    /// Adds to `g` the weight gradients of a loss whose gradient with respect to the input
    /// gradients [`InputGradient::compute`] made is `dv` (`R x input`).
    fn backward(&mut self, net: &DeepMlp, acts: &Acts, rows: std::ops::Range<usize>, dv: &[f32], g: &mut DeepMlp) {
        let (h, i, r) = (net.hidden, net.input, rows.len());
        let (m0, m1) = (&acts.h[0][rows.start * h..rows.end * h], &acts.h[1][rows.start * h..rows.end * h]);
        let dv = Mat::row_major(dv, r, i);
        // v = d₁ W₀ᵀ
        matmul(g.layer_mut(0).w, h, dv.t(), Mat::row_major(&self.d1, r, h), true);
        self.t1.resize(r * h, 0.0);
        matmul(&mut self.t1, h, dv, Mat::row_major(net.w(0), i, h), false);
        // d₁ = m₀ ⊙ (d₂ W₁ᵀ)
        self.t1.iter_mut().zip(m0).for_each(|(d, &m)| *d = if m > 0.0 { *d } else { 0.0 });
        let dy = Mat::row_major(&self.t1, r, h);
        matmul(g.layer_mut(1).w, h, dy.t(), Mat::row_major(&self.d2, r, h), true);
        self.t2.resize(r * h, 0.0);
        matmul(&mut self.t2, h, dy, Mat::row_major(net.w(1), h, h), false);
        // d₂ = m₁ ⊙ w₂
        let g2 = g.layer_mut(2).w;
        for (d, m) in self.t2.chunks_exact(h).zip(m1.chunks_exact(h)) {
            for ((g, &d), &m) in g2.iter_mut().zip(d).zip(m) {
                if m > 0.0 {
                    *g += d;
                }
            }
        }
    }
}

/// Row `i` of `x` (`width` values each).
fn row(x: &[f32], width: usize, i: usize) -> &[f32] {
    &x[i * width..(i + 1) * width]
}

/// The cost's inputs, as pairs of arrays of rows, the expert's then the data's: `(s, a)`, or
/// `(s, s')` with `cost_key = ss`.
pub(crate) fn cost_inputs<'a>(cfg: &DemodiceConfig, batch: &'a Batch) -> [(&'a [f32], &'a [f32]); 2] {
    if cfg.cost_key == KeyMode::Ss {
        [(&batch.expert_observations, &batch.expert_next_observations), (&batch.observations, &batch.next_observations)]
    } else {
        [(&batch.expert_observations, &batch.expert_actions), (&batch.observations, &batch.actions)]
    }
}

/// `[s, x]` rows of states `s` and second parts `x` (actions or next states).
fn push_pairs(dst: &mut Vec<f32>, s: &[f32], a: &[f32], o: usize, w: usize, rows: usize) {
    for i in 0..rows {
        dst.extend_from_slice(row(s, o, i));
        dst.extend_from_slice(row(a, w - o, i));
    }
}

/// Row by row `m x + (1 - m) y` for rows `x` and `y` (`width` values each) and weights `m`.
fn push_mixed(dst: &mut Vec<f32>, x: &[f32], y: &[f32], mix: &[f32], width: usize) {
    for ((x, y), &m) in x.chunks_exact(width).zip(y.chunks_exact(width)).zip(mix) {
        dst.extend(x.iter().zip(y).map(|(x, y)| m * x + (1.0 - m) * y));
    }
}

/// The cost's rows: the expert's `(s, a)` (or `(s, s')`, `cost_key`), the data's, then the
/// `2B` mixed inputs; its forward on them. Returns the data's transformed costs `g(c(·))`.
fn cost_forward(cfg: &DemodiceConfig, net: &DeepMlp, batch: &Batch, d: &Draws, buf: &mut NetBuffers) -> Vec<f64> {
    let (b, o) = (batch.size, batch.observations.len() / batch.size);
    let w = net.input;
    let [(expert_s, expert_second), (data_s, data_second)] = cost_inputs(cfg, batch);
    buf.x.clear();
    push_pairs(&mut buf.x, expert_s, expert_second, o, w, b);
    push_pairs(&mut buf.x, data_s, data_second, o, w, b);
    let (expert_rows, union_rows) = buf.x.split_at(b * w);
    let (expert_rows, union_rows) = (expert_rows.to_vec(), union_rows.to_vec());
    push_mixed(&mut buf.x, &expert_rows, &union_rows, &d.mix, w);
    let shuffled: Vec<f32> = d.shuffle.iter().flat_map(|&i| row(&union_rows, w, i).iter().copied()).collect();
    push_mixed(&mut buf.x, &shuffled, &union_rows, &d.mix, w);
    forward(net, Mat::row_major(&buf.x, 4 * b, w), &mut buf.acts);
    (0..b).map(|i| cost_transform(buf.acts.out[b + i] as f64).0).collect()
}

/// After [`cost_forward`]: the cost's loss `mean softplus(-c(expert)) + mean softplus(c(data))
/// + λ P` and its gradients into `g`, with `P = mean (‖∇ g(c(x̃)) + ε‖ - 1)²` over the mixed
/// inputs; returns the loss and `P`.
fn cost_backward(cfg: &DemodiceConfig, net: &DeepMlp, b: usize, buf: &mut NetBuffers, g: &mut DeepMlp) -> (f64, f64) {
    let w = net.input;
    let logits = &buf.acts.out;
    let (bf, lambda) = (b as f64, cfg.cost_grad_penalty);
    buf.dout.resize(4 * b, 0.0);
    let mut loss = 0.0;
    for i in 0..b {
        let (e, u) = (logits[i] as f64, logits[b + i] as f64);
        loss += (softplus(-e) + softplus(u)) / bf;
        buf.dout[i] = (-1.0 / (1.0 + e.exp()) / bf) as f32;
        buf.dout[b + i] = (1.0 / (1.0 + (-u).exp()) / bf) as f32;
    }
    // The penalty on the 2B mixed rows.
    let mixed = 2 * b..4 * b;
    let rows = mixed.len() as f64;
    buf.grad.compute(net, &buf.acts, mixed.clone());
    let mut dv = vec![0f32; mixed.len() * w];
    let mut penalty = 0.0;
    for k in 0..mixed.len() {
        let (_, g1, g2) = cost_transform(logits[2 * b + k] as f64);
        let v = row(&buf.grad.v, w, k);
        let q: Vec<f64> = v.iter().map(|&v| g1 * v as f64 + EPS as f64).collect();
        let n = q.iter().map(|q| q * q).sum::<f64>().sqrt();
        penalty += (n - 1.0) * (n - 1.0) / rows;
        let scale = if n > 0.0 { 2.0 * (n - 1.0) / (n * rows) } else { 0.0 };
        let dq_v: f64 = q.iter().zip(v).map(|(q, &v)| scale * q * v as f64).sum();
        buf.dout[2 * b + k] = (lambda * g2 * dq_v) as f32;
        for (dst, q) in dv[k * w..(k + 1) * w].iter_mut().zip(&q) {
            *dst = (lambda * g1 * scale * q) as f32;
        }
    }
    let x = Mat::row_major(&buf.x, 4 * b, w);
    backward(net, x, &buf.acts, &buf.dout, Some(g), None, &mut buf.scratch);
    buf.grad.backward(net, &buf.acts, mixed, &dv, g);
    g.layer_mut(2).b.fill(0.0);
    (loss + lambda * penalty, penalty)
}

/// The value's rows: the initial states, the data's `s'` and `s`, the states and next states
/// mixed between the expert's and the data's, then the expert's states (for a statistic): the
/// losses' rows are the first `3B`, the penalty's the `3B` from the data's `s` on.
fn nu_forward(net: &DeepMlp, batch: &Batch, d: &Draws, buf: &mut NetBuffers) {
    let (b, o) = (batch.size, net.input);
    buf.x.clear();
    for part in [&batch.initial_observations, &batch.next_observations, &batch.observations] {
        buf.x.extend_from_slice(part);
    }
    push_mixed(&mut buf.x, &batch.expert_observations, &batch.observations, &d.nu_mix, o);
    push_mixed(&mut buf.x, &batch.expert_next_observations, &batch.next_observations, &d.nu_mix, o);
    buf.x.extend_from_slice(&batch.expert_observations);
    forward(net, Mat::row_major(&buf.x, 6 * b, o), &mut buf.acts);
}

/// Row ranges of the value's forward ([`nu_forward`]) for a batch of `b` rows: the initial
/// states, the data's `s'`, its `s`, the penalty's rows and the expert's states.
fn nu_rows(b: usize) -> [std::ops::Range<usize>; 5] {
    [0..b, b..2 * b, 2 * b..3 * b, 2 * b..5 * b, 5 * b..6 * b]
}

/// The value's loss `(1 + α) logsumexp(A / (1 + α)) + (1 - γ) mean ν(s₀) + λ mean ‖∇ν + ε‖²`
/// and its gradients into `g`, given the advantages' softmax `p`; returns the penalty.
fn nu_backward(cfg: &DemodiceConfig, net: &DeepMlp, b: usize, p: &[f64], buf: &mut NetBuffers, g: &mut DeepMlp) -> f64 {
    let o = net.input;
    let [init, next, now, penalised, _] = nu_rows(b);
    let (gamma, lambda) = (cfg.discount, cfg.nu_grad_penalty);
    buf.dout.resize(3 * b, 0.0);
    buf.dout[init].fill(((1.0 - gamma) / b as f64) as f32);
    for i in 0..b {
        buf.dout[next.start + i] = (gamma * p[i]) as f32;
        buf.dout[now.start + i] = -p[i] as f32;
    }
    buf.grad.compute(net, &buf.acts, penalised.clone());
    let rows = penalised.len() as f64;
    let mut penalty = 0.0;
    let dv: Vec<f32> = buf
        .grad
        .v
        .iter()
        .map(|&v| {
            let q = v as f64 + EPS as f64;
            penalty += q * q / rows;
            (lambda * 2.0 * q / rows) as f32
        })
        .collect();
    // the losses' rows only: the others' output gradients are 0
    let x = Mat::row_major(&buf.x, 3 * b, o);
    backward(net, x, &buf.acts, &buf.dout, Some(g), None, &mut buf.scratch);
    buf.grad.backward(net, &buf.acts, penalised, &dv, g);
    g.layer_mut(2).b.fill(0.0);
    penalty
}

/// The actor's forward on the data's states.
fn actor_forward(net: &DeepMlp, batch: &Batch, buf: &mut NetBuffers) {
    forward(net, Mat::row_major(&batch.observations, batch.size, net.input), &mut buf.acts);
}

/// After [`actor_forward`]: the weighted log-likelihood loss `-mean(w log π(a|s))` with the
/// weights `w`, and its gradients into `g`.
fn actor_backward(net: &DeepMlp, batch: &Batch, w: &[f64], buf: &mut NetBuffers, g: &mut DeepMlp) -> f64 {
    let (b, o, a) = (batch.size, net.input, net.output / 2);
    buf.dout.resize(b * 2 * a, 0.0);
    let half_log_tau = 0.5 * std::f64::consts::TAU.ln();
    let mut loss = 0.0;
    for i in 0..b {
        let out = row(&buf.acts.out, 2 * a, i);
        let d = &mut buf.dout[i * 2 * a..(i + 1) * 2 * a];
        let mut log_p = 0.0;
        for j in 0..a {
            let (mu_raw, ls_raw) = (out[j], out[a + j]);
            let mu = mu_raw.clamp(MEAN_RANGE.0, MEAN_RANGE.1) as f64;
            let ls = ls_raw.clamp(LOG_STD_RANGE.0, LOG_STD_RANGE.1) as f64;
            let raw = batch.actions[i * a + j];
            let u = (raw.clamp(-1.0 + EPS, 1.0 - EPS) as f64).atanh();
            let var = (2.0 * ls).exp();
            let z2 = (u - mu) * (u - mu) / var;
            log_p += -0.5 * z2 - ls - half_log_tau - (1.0 - (raw * raw) as f64 + EPS as f64).ln();
            let k = -w[i] / b as f64;
            let inside = |x: f32, (lo, hi): (f32, f32)| lo <= x && x <= hi;
            d[j] = if inside(mu_raw, MEAN_RANGE) { (k * (u - mu) / var) as f32 } else { 0.0 };
            d[a + j] = if inside(ls_raw, LOG_STD_RANGE) { (k * (z2 - 1.0)) as f32 } else { 0.0 };
        }
        loss -= w[i] * log_p / b as f64;
    }
    let x = Mat::row_major(&batch.observations, b, o);
    backward(net, x, &buf.acts, &buf.dout, Some(g), None, &mut buf.scratch);
    loss
}

/// The gradients of the three losses at the state the step starts from into `ws.grads`, and
/// the step's statistics.
pub(crate) fn gradients(cfg: &DemodiceConfig, st: &State, batch: &Batch, d: &Draws, ws: &mut Workspace) -> Stats {
    let p = &st.trained;
    let b = batch.size;
    let Workspace { cost, nu, actor, grads } = ws;
    // The forward passes, the cost's and the actor's on one thread, the value's on the other.
    let (union_cost, ()) = rayon::join(
        || {
            flush_subnormals(|| {
                actor_forward(&p.actor, batch, actor);
                cost_forward(cfg, &p.cost, batch, d, cost)
            })
        },
        || flush_subnormals(|| nu_forward(&p.nu, batch, d, nu)),
    );
    let values = &nu.acts.out;
    let [init, next, now, _, expert] = nu_rows(b);
    let mean = |r: std::ops::Range<usize>| values[r].iter().map(|&v| v as f64).sum::<f64>() / b as f64;
    let adv: Vec<f64> = (0..b)
        .map(|i| -union_cost[i] + cfg.discount * values[next.start + i] as f64 - values[now.start + i] as f64)
        .collect();
    let k = 1.0 + cfg.alpha;
    let top = adv.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x / k));
    let lse = top + adv.iter().map(|&x| (x / k - top).exp()).sum::<f64>().ln();
    let softmax: Vec<f64> = adv.iter().map(|&x| (x / k - lse).exp()).collect();
    let weights: Vec<f64> = softmax.iter().map(|s| s * b as f64).collect();
    let (init_nu, expert_nu, union_nu) = (mean(init), mean(expert), mean(now));
    let union_adv = adv.iter().sum::<f64>() / b as f64;
    // The backward passes, the cost's and the actor's on one thread, the value's on the other.
    let (((cost_loss, cost_penalty), actor_loss), nu_penalty) = rayon::join(
        || {
            flush_subnormals(|| {
                let actor_loss = actor_backward(&p.actor, batch, &weights, actor, &mut grads.actor);
                (cost_backward(cfg, &p.cost, b, cost, &mut grads.cost), actor_loss)
            })
        },
        || flush_subnormals(|| nu_backward(cfg, &p.nu, b, &softmax, nu, &mut grads.nu)),
    );
    let nu_loss = k * lse + (1.0 - cfg.discount) * init_nu + cfg.nu_grad_penalty * nu_penalty;
    named_stats([cost_loss, nu_loss, actor_loss, cost_penalty, nu_penalty, expert_nu, union_nu, init_nu, union_adv])
}
