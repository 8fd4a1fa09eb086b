//! The fast host passes of a two-hidden-layer ReLU [`Mlp`] (TD3+BC's critics and the `tanh`
//! actor of TD3+BC and BC): each matmul one direct call into `gemm`, the bias, the ReLU and
//! their backward fused into one elementwise pass per layer.

use crate::nets::host::{col_sums, matmul, Acts, Mat};
use crate::nets::mlp::Mlp;

/// Scratch of one backward pass.
#[derive(Default)]
pub(crate) struct Scratch {
    /// The output layer's weights transposed (`out x hidden`).
    pub w2t: Vec<f32>,
    /// A hidden layer's output gradient before its ReLU's backward.
    pub raw: Vec<f32>,
    /// After it: the gradient of its pre-activation.
    pub dz: Vec<f32>,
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
pub(crate) fn bias_relu(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0));
    }
}
}

/// `x += bias` row by row.
pub(crate) fn add_bias(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
    }
}

/// `v` where `h > 0`, else `+0` (a select as a bit mask: the sign of `h` is a coin flip that a
/// branch predictor cannot learn, and a select of a computed value is often compiled to one).
#[inline(always)]
pub(crate) fn where_positive(h: f32, v: f32) -> f32 {
    f32::from_bits(v.to_bits() & u32::from(h > 0.0).wrapping_neg())
}

// The ReLU backward passes write into a buffer other than their input: in place, the
// compiler turns "keep or zero" into a masked store, microcoded on some CPUs (AMD Zen 1).

simd! {
/// `dst = g ⊙ 1(h > 0)` (the ReLU's backward) and `sums` = the column sums of `dst` (the bias
/// gradient), in one pass.
pub(crate) fn relu_backward_col_sums(dst: &mut [f32], g: &[f32], h: &[f32], sums: &mut [f32]) {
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
pub(crate) fn relu_backward(dst: &mut [f32], g: &[f32], h: &[f32]) {
    dst.iter_mut().zip(g).zip(h).for_each(|((d, &g), &h)| *d = where_positive(h, g));
}
}

simd! {
/// `dz = dout · wᵀ` for a narrow `dout` (`rows x out`): `wt` is `wᵀ` (`out x h`), `dz` rows of
/// `h`; the sum over the output columns in their order.
pub(crate) fn narrow_matmul(dz: &mut [f32], dout: &[f32], wt: &[f32], out: usize) {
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
pub(crate) fn constant_output_backward(dz: &mut [f32], h: &[f32], w: &[f32], dq: f32) {
    for (z, h) in dz.chunks_exact_mut(w.len()).zip(h.chunks_exact(w.len())) {
        for ((z, &h), &w) in z.iter_mut().zip(h).zip(w) {
            *z = where_positive(h, dq * w);
        }
    }
}
}

/// Forward of `net` on `x` (`rows x net.input`), keeping its activations: the same math as
/// [`crate::nets::host::forward`], each layer one matmul and one pass for its bias (and ReLU).
pub(crate) fn forward(net: &Mlp, x: Mat, acts: &mut Acts) {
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
/// the same math as [`crate::nets::host::backward_dropout`], with the narrow output layer's backward, each
/// ReLU's and each bias gradient in one pass per layer.
pub(crate) fn backward(net: &Mlp, x: Mat, acts: &Acts, dout: &[f32], g: &mut Mlp, s: &mut Scratch) {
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

/// `exp(x) - 1` for `x <= 0`, within 2 ulp of it, in operations that vectorise (the C
/// library's `expm1f` is a call per value, and took a quarter of an update): `x = n ln 2 + r`
/// with `|r| <= ln 2 / 2`, `exp(r) - 1` by its Taylor series to `r⁷` (remainder below 2e-8 of
/// it), then `2ⁿ (exp(r) - 1) + (2ⁿ - 1)`, exact in `r` where `n = 0` (small `|x|`).
#[inline(always)]
pub(crate) fn exp_m1_negative(x: f32) -> f32 {
    // below -30, exp(x) - 1 rounds to -1 in f32
    let x = x.max(-30.0);
    // n = round(x / ln 2) by the float shift trick; 2^n from its exponent bits (n >= -44)
    const SHIFT: f32 = 12_582_912.0; // 1.5 * 2^23
    let n = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    let r = (x - n * 0.693_145_75) - n * 1.428_606_8e-6;
    let q = r
        * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let scale = f32::from_bits(((n as i32 + 127) << 23) as u32);
    scale * q + (scale - 1.0)
}

/// `tanh x` within 3 ulp of the C library's, in operations that vectorise:
/// `-sign(x) e / (2 + e)` with `e = exp(-2|x|) - 1` ([`exp_m1_negative`]).
#[inline(always)]
pub(crate) fn tanh_vectorised(x: f32) -> f32 {
    let e = exp_m1_negative(-2.0 * x.abs());
    (-e / (2.0 + e)).copysign(x)
}

simd! {
/// `x = tanh(x + bias)` row by row.
pub(crate) fn bias_tanh(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v = tanh_vectorised(*v + b));
    }
}
}

/// `[x, y]` row by row into `dst`.
pub(crate) fn side_by_side(dst: &mut Vec<f32>, x: &[f32], xw: usize, y: &[f32], yw: usize, rows: usize) {
    dst.clear();
    dst.reserve(rows * (xw + yw));
    for r in 0..rows {
        dst.extend_from_slice(&x[r * xw..(r + 1) * xw]);
        dst.extend_from_slice(&y[r * yw..(r + 1) * yw]);
    }
}

/// `g += x`, tensor by tensor.
pub(crate) fn add_into(g: &mut Mlp, x: &Mlp) {
    add_into_tensors(&mut g.t, &x.t);
}

/// `g += x`, tensor by tensor, for networks stored as lists of tensors.
pub(crate) fn add_into_tensors(g: &mut [Vec<f32>], x: &[Vec<f32>]) {
    for (g, x) in g.iter_mut().zip(x) {
        g.iter_mut().zip(x).for_each(|(g, x)| *g += x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units of the last place of `want`.
    fn ulps(got: f32, want: f32) -> f32 {
        let ulp = f32::from_bits(want.abs().to_bits() + 1) - want.abs();
        (got - want).abs() / ulp
    }

    /// The vectorised `exp(x) - 1` is within 2 ulp of the C library's over its range, near 0
    /// included, and -1 far below it.
    #[test]
    fn the_vectorised_exponential_is_the_libraries_to_two_ulp() {
        let (mut x, mut worst) = (-1e-30f32, 0f32);
        while x > -40.0 {
            worst = worst.max(ulps(exp_m1_negative(x), x.exp_m1()));
            x *= 1.0007;
        }
        assert!(worst <= 2.0, "{worst} ulp");
        assert_eq!(exp_m1_negative(0.0), 0.0);
        assert_eq!(exp_m1_negative(-100.0), -1.0);
    }

    /// The vectorised `tanh` is within 3 ulp of the C library's on both sides of 0, odd, 0 at
    /// 0 and ±1 far out.
    #[test]
    fn the_vectorised_tanh_is_the_libraries_to_three_ulp() {
        let (mut x, mut worst) = (1e-30f32, 0f32);
        while x < 40.0 {
            for v in [x, -x] {
                worst = worst.max(ulps(tanh_vectorised(v), v.tanh()));
            }
            x *= 1.0007;
        }
        assert!(worst <= 3.0, "{worst} ulp");
        assert_eq!((tanh_vectorised(0.0), tanh_vectorised(100.0), tanh_vectorised(-100.0)), (0.0, 1.0, -1.0));
        let mut x = vec![0.3, -0.2, 5.0, -5.0];
        bias_tanh(&mut x, &[0.1, 0.2]);
        assert_eq!(x, [0.3f32 + 0.1, -0.2f32 + 0.2, 5.0f32 + 0.1, -5.0f32 + 0.2].map(tanh_vectorised));
    }
}
