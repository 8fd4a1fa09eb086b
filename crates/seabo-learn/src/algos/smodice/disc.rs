//! SMODICE's state discriminator on host buffers: its forward pass (the rewards), and the
//! hand-written gradients of one training step, the gradient penalty's second derivatives
//! through the `tanh` layers included.
//!
//! For `D(x) = w₂ᵀ h₁ + b₂`, `h₁ = tanh(W₁ᵀ h₀ + b₁)`, `h₀ = tanh(W₀ᵀ x + b₀)`, the input
//! gradient is `∇ₓD = W₀ (s₀ ⊙ W₁ (s₁ ⊙ w₂))` with `sₗ = 1 - hₗ²`. The penalty
//! `λ mean (‖∇ₓD‖ - 1)²` back-propagates through those products to `W₁` and `w₂`, and through
//! `s₁` (whose derivative is `-2 h₁ s₁`) to `W₁` and `b₁` again. The first layer is not
//! trained (the authors' optimiser holds the layers after it), so its gradients are not
//! computed, and neither are `h₀`'s (it depends on nothing trained).

use super::state::DISC_STATS;
use crate::learner::Stats;
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::{col_sums, matmul, Mat};
use crate::nets::passes::bias_tanh;

/// Activations of one forward pass of the discriminator.
#[derive(Default)]
pub(crate) struct TanhActs {
    pub h0: Vec<f32>,
    pub h1: Vec<f32>,
    pub out: Vec<f32>,
}

/// `x W + b` then `tanh` (vectorised, within 3 ulp of the C library's), into `dst` (`rows x W's columns`).
fn tanh_layer(dst: &mut Vec<f32>, x: Mat, w: &[f32], b: &[f32]) {
    let n = b.len();
    dst.resize(x.rows * n, 0.0);
    matmul(dst, n, x, Mat::row_major(w, x.cols, n), false);
    bias_tanh(dst, b);
}

/// The discriminator's logits at `x` (`rows x input`), its activations kept in `acts`.
pub(crate) fn forward(net: &DeepMlp, x: Mat, acts: &mut TanhActs) {
    let h = net.hidden;
    tanh_layer(&mut acts.h0, x, net.w(0), net.b(0));
    tanh_layer(&mut acts.h1, Mat::row_major(&acts.h0, x.rows, h), net.w(1), net.b(1));
    let (w2, b2) = (net.w(2), net.b(2)[0]);
    acts.out.clear();
    acts.out.extend(acts.h1.chunks_exact(h).map(|row| row.iter().zip(w2).map(|(h, w)| h * w).sum::<f32>() + b2));
}

/// The reward of each row of `x`: the discriminator's logit `log D / (1 - D)`.
pub(crate) fn rewards(net: &DeepMlp, x: &[f32], acts: &mut TanhActs) -> Vec<f32> {
    forward(net, Mat::row_major(x, x.len() / net.input, net.input), acts);
    acts.out.clone()
}

/// `log(1 + exp(x))`, stable.
fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Buffers of a discriminator step.
#[derive(Default)]
pub(crate) struct DiscWorkspace {
    x: Vec<f32>,
    acts: TanhActs,
    /// Per row: the gradient of the loss with respect to the second layer's pre-activation.
    da1: Vec<f32>,
    v: Vec<f32>,
    q: Vec<f32>,
    g: Vec<f32>,
}

/// The gradients of one discriminator step into `g` (zero first layer) and its statistics
/// ([`DISC_STATS`]): expert rows `expert` (label 1) against data rows `data` (label 0), both
/// `n x input`, `mean softplus(-D(E)) + mean softplus(D(X))` plus `penalty` times
/// `mean (‖∇D(x̃)‖ - 1)²` at `x̃ = m E + (1 - m) X` (one `m` per row, `mix`).
pub(crate) fn gradients(
    net: &DeepMlp,
    expert: &[f32],
    data: &[f32],
    mix: &[f32],
    penalty: f64,
    ws: &mut DiscWorkspace,
    g: &mut DeepMlp,
) -> Stats {
    let (o, h, n) = (net.input, net.hidden, mix.len());
    // One forward over the expert's rows, the data's and the mixed ones.
    ws.x.clear();
    ws.x.extend_from_slice(expert);
    ws.x.extend_from_slice(data);
    for ((e, d), &m) in expert.chunks_exact(o).zip(data.chunks_exact(o)).zip(mix) {
        ws.x.extend(e.iter().zip(d).map(|(e, d)| m * e + (1.0 - m) * d));
    }
    forward(net, Mat::row_major(&ws.x, 3 * n, o), &mut ws.acts);
    let (h0, h1, out) = (&ws.acts.h0, &ws.acts.h1, &ws.acts.out);
    let (w0, w1, w2) = (net.w(0), net.w(1), net.w(2));
    let mixed = 2 * n..3 * n;

    // The input gradients at the mixed rows: v = s₁ ⊙ w₂, q = W₁ v, p = s₀ ⊙ q, ∇ = W₀ p.
    ws.v.resize(n * h, 0.0);
    for (v, h1) in ws.v.chunks_exact_mut(h).zip(h1[mixed.start * h..].chunks_exact(h)) {
        v.iter_mut().zip(h1).zip(w2).for_each(|((v, h), w)| *v = (1.0 - h * h) * w);
    }
    ws.q.resize(n * h, 0.0);
    matmul(&mut ws.q, h, Mat::row_major(&ws.v, n, h), Mat::row_major(w1, h, h).t(), false);
    // q becomes p = s₀ ⊙ q in place (q itself is not needed again)
    for (q, h0) in ws.q.chunks_exact_mut(h).zip(h0[mixed.start * h..].chunks_exact(h)) {
        q.iter_mut().zip(h0).for_each(|(q, h)| *q *= 1.0 - h * h);
    }
    ws.g.resize(n * o, 0.0);
    matmul(&mut ws.g, o, Mat::row_major(&ws.q, n, h), Mat::row_major(w0, o, h).t(), false);
    let mut gp = 0.0;
    for row in ws.g.chunks_exact_mut(o) {
        let norm = row.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>().sqrt();
        gp += (norm - 1.0) * (norm - 1.0) / n as f64;
        // ∂/∂∇ of penalty · mean (‖∇‖ - 1)²
        let k = if norm > 0.0 { 2.0 * penalty * (norm - 1.0) / (norm * n as f64) } else { 0.0 };
        row.iter_mut().for_each(|x| *x = (*x as f64 * k) as f32);
    }
    // p̄ = ∇̄ W₀ᵀ (into q), then q̄ = s₀ ⊙ p̄
    matmul(&mut ws.q, h, Mat::row_major(&ws.g, n, o), Mat::row_major(w0, o, h), false);
    for (q, h0) in ws.q.chunks_exact_mut(h).zip(h0[mixed.start * h..].chunks_exact(h)) {
        q.iter_mut().zip(h0).for_each(|(q, h)| *q *= 1.0 - h * h);
    }
    // From q = W₁ v: W̄₁ += q̄ vᵀ (in W₁'s `in x out` layout: q̄ᵀ-rows by v), v̄ = q̄ W₁ (into g's
    // place, reused as `n x h`).
    g.t.iter_mut().for_each(|t| t.fill(0.0));
    matmul(g.layer_mut(1).w, h, Mat::row_major(&ws.q, n, h).t(), Mat::row_major(&ws.v, n, h), false);
    let mut dv = std::mem::take(&mut ws.v);
    matmul(&mut dv, h, Mat::row_major(&ws.q, n, h), Mat::row_major(w1, h, h), false);

    // The classification loss and the gradient at each row's second pre-activation.
    let mut loss = 0.0;
    let mut dout = vec![0.0f32; 3 * n];
    for i in 0..n {
        let (e, x) = (out[i] as f64, out[n + i] as f64);
        loss += (softplus(-e) + softplus(x)) / n as f64;
        dout[i] = (-sigmoid(-e) / n as f64) as f32;
        dout[n + i] = (sigmoid(x) / n as f64) as f32;
    }
    ws.da1.resize(3 * n * h, 0.0);
    {
        let grads = g.layer_mut(2).w;
        for (r, (da, h1)) in ws.da1.chunks_exact_mut(h).zip(h1.chunks_exact(h)).enumerate() {
            if r < 2 * n {
                // the classification rows: h̄₁ = dout w₂
                let d = dout[r];
                for ((da, &hv), (&w, gw)) in da.iter_mut().zip(h1).zip(w2.iter().zip(grads.iter_mut())) {
                    *da = (1.0 - hv * hv) * d * w;
                    *gw += hv * d;
                }
            } else {
                // the mixed rows: v = s₁ ⊙ w₂ gives w̄₂ += s₁ ⊙ v̄ and s̄₁ = w₂ ⊙ v̄, h̄₁ = -2 h₁ s̄₁
                let dv = &dv[(r - 2 * n) * h..(r - 2 * n + 1) * h];
                for (((da, &hv), (&w, gw)), &dv) in da.iter_mut().zip(h1).zip(w2.iter().zip(grads.iter_mut())).zip(dv) {
                    let s = 1.0 - hv * hv;
                    *gw += s * dv;
                    *da = s * (-2.0 * hv * w * dv);
                }
            }
        }
    }
    g.layer_mut(2).b[0] = dout.iter().sum();
    // a₁ = W₁ᵀ h₀ + b₁: W̄₁ += h₀ᵀ ā₁, b̄₁ = Σ ā₁
    matmul(g.layer_mut(1).w, h, Mat::row_major(h0, 3 * n, h).t(), Mat::row_major(&ws.da1, 3 * n, h), true);
    col_sums(&ws.da1, g.layer_mut(1).b);
    ws.v = dv;
    DISC_STATS.into_iter().zip([loss + penalty * gp, gp]).collect()
}
