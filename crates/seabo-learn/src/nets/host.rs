//! Building blocks shared by every learner: the minibatch, named host tensors for
//! checkpoints, and the two-hidden-layer ReLU MLP's forward and backward passes on host
//! buffers, every matmul one direct call into `gemm` (the microkernels burn's `flex` backend
//! runs too). A leaf module: it imports no learner.

use crate::error::{LearnError, Result};

/// One minibatch, row-major `f32`, observations already normalised.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Rows in the batch.
    pub size: usize,
    /// `size x obs_dim`.
    pub observations: Vec<f32>,
    /// `size x action_dim`.
    pub actions: Vec<f32>,
    /// `size` rewards (already scaled).
    pub rewards: Vec<f32>,
    /// `size x obs_dim`.
    pub next_observations: Vec<f32>,
    /// `size` values `1 - termination`.
    pub not_done: Vec<f32>,
    /// `size x action_dim`: the dataset's action at each row's next observation (the same
    /// episode's next step; an episode's last step repeats its own). Filled only for a learner
    /// that asks ([`crate::learner::LearnerConfig::needs_next_actions`], ReBRAC), else empty.
    pub next_actions: Vec<f32>,
    /// The expert's demonstrations, for a learner that imitates them
    /// ([`crate::learner::BatchParts::demonstrations`], DemoDICE), else empty: `size` expert
    /// transitions (`size x obs_dim`, `size x action_dim`, `size x obs_dim`), drawn uniformly.
    pub expert_observations: Vec<f32>,
    /// See [`Batch::expert_observations`].
    pub expert_actions: Vec<f32>,
    /// See [`Batch::expert_observations`].
    pub expert_next_observations: Vec<f32>,
    /// With the demonstrations: `size x obs_dim` first states of episodes of the data (the
    /// expert's included), drawn uniformly; else empty.
    pub initial_observations: Vec<f32>,
    /// For a learner of windows ([`crate::learner::LearnerConfig::windows`], the Decision
    /// Transformer): the steps per window, else 0. Its batch is `size` windows of `window`
    /// steps, left-padded: `observations` and `actions` hold `size · window` rows (zeros on
    /// the padding), and the rewards, next observations and flags none.
    pub window: usize,
    /// With windows: each step's undiscounted return-to-go in its episode (`size · window`).
    pub returns_to_go: Vec<f32>,
    /// With windows: each step's index in its episode.
    pub timesteps: Vec<u32>,
    /// With windows: 1 on real steps, 0 on the padding.
    pub mask: Vec<f32>,
}

/// A named host copy of one tensor, for checkpoints.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedArray {
    /// Name, e.g. `params.2`.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub values: Vec<f32>,
}

/// Observation normalisation `(obs - mean) / std`, applied to training batches and to the
/// observations a policy acts on.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ObsNorm {
    /// Per-column means and standard deviations, or `None` for no normalisation.
    pub stats: Option<(Vec<f64>, Vec<f64>)>,
}

impl ObsNorm {
    /// Checks the widths against `obs_dim`.
    pub fn new(mean: Vec<f64>, std: Vec<f64>, obs_dim: usize) -> Result<Self> {
        if mean.len() != obs_dim || std.len() != obs_dim {
            return Err(LearnError::Config(format!(
                "normalisation has {} means and {} stds for observations of width {obs_dim}",
                mean.len(),
                std.len()
            )));
        }
        Ok(Self { stats: Some((mean, std)) })
    }

    /// Normalises raw observations (row-major, rows of `obs_dim`) into `f32`.
    pub fn apply(&self, obs: &[f64], obs_dim: usize) -> Vec<f32> {
        match &self.stats {
            Some((m, s)) => obs
                .chunks(obs_dim)
                .flat_map(|row| row.iter().zip(m).zip(s).map(|((x, m), s)| ((x - m) / s) as f32))
                .collect(),
            None => obs.iter().map(|&x| x as f32).collect(),
        }
    }
}

/// Widths of a two-hidden-layer MLP `[w0 (input x hidden), b0, w1 (hidden x hidden), b1,
/// w2 (hidden x output), b2]`, row-major; `input` and `output` are the row strides of `w0`
/// and `w2` (a stacked network may use fewer of them).
#[derive(Clone, Copy, Debug)]
pub(crate) struct MlpDims {
    pub input: usize,
    pub hidden: usize,
    pub output: usize,
}

/// Runs `f` with subnormal floats flushed to zero (x86 MXCSR FTZ and DAZ) on this thread, then
/// restores the previous mode. Adam's moments of parameters whose gradients fade decay through
/// the subnormal range, where every x86 operation takes a slow microcode path: without this, a
/// Hopper run spent a third of its time in Adam by 30k steps. Elsewhere a no-op.
pub(crate) fn flush_subnormals<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    #[allow(deprecated)] // `_mm_getcsr`/`_mm_setcsr` are deprecated in favour of inline asm
    {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        /// Flush-to-zero (bit 15) and denormals-are-zero (bit 6).
        const FTZ_DAZ: u32 = 0x8040;
        struct Restore(u32);
        impl Drop for Restore {
            fn drop(&mut self) {
                // SAFETY: writes back the MXCSR value read below.
                unsafe { _mm_setcsr(self.0) }
            }
        }
        // SAFETY: SSE is part of x86_64; only the FTZ/DAZ bits change, and `Restore` puts
        // the old value back, also when `f` panics.
        let _restore = unsafe {
            let old = _mm_getcsr();
            _mm_setcsr(old | FTZ_DAZ);
            Restore(old)
        };
        f()
    }
    #[cfg(not(target_arch = "x86_64"))]
    f()
}

/// A read-only strided matrix: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, rs: cols, cs: 1 }
    }
    /// The transpose (a view).
    pub fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs, ..self }
    }
    /// The first `n` rows.
    pub fn top(self, n: usize) -> Self {
        Self { rows: n, ..self }
    }
    /// The first `n` columns.
    pub fn left(self, n: usize) -> Self {
        Self { cols: n, ..self }
    }
    fn assert_in_bounds(&self) {
        if self.rows > 0 && self.cols > 0 {
            assert!((self.rows - 1) * self.rs + (self.cols - 1) * self.cs < self.data.len());
        }
    }
}

/// `dst = lhs · rhs`, or `dst += lhs · rhs` with `accumulate`; `dst` is row-major with row
/// stride `dst_rs` (its columns past `rhs.cols` are left alone).
pub(crate) fn matmul(dst: &mut [f32], dst_rs: usize, lhs: Mat, rhs: Mat, accumulate: bool) {
    assert_eq!(lhs.cols, rhs.rows, "matmul: inner dimensions differ");
    let (m, n, k) = (lhs.rows, rhs.cols, lhs.cols);
    if m == 0 || n == 0 {
        return;
    }
    lhs.assert_in_bounds();
    rhs.assert_in_bounds();
    assert!(n <= dst_rs && (m - 1) * dst_rs + n <= dst.len(), "matmul: destination too small");
    // SAFETY: the asserts above keep every index of the three strided matrices inside its
    // slice, and `dst` is borrowed mutably, so it aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Activations of one forward pass (ReLU outputs of both hidden layers, and the output).
#[derive(Default)]
pub(crate) struct Acts {
    pub h1: Vec<f32>,
    pub h2: Vec<f32>,
    pub out: Vec<f32>,
}

pub(crate) fn fill_rows(dst: &mut Vec<f32>, rows: usize, bias: &[f32]) {
    dst.resize(rows * bias.len(), 0.0);
    dst.chunks_exact_mut(bias.len()).for_each(|r| r.copy_from_slice(bias));
}

pub(crate) fn relu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// Inverted dropout on both hidden layers of one forward pass: every entry of `h1` and `h2`
/// (`rows x hidden`, row-major) is 0 (dropped) or `1 / (1 - rate)` (kept), and multiplies the
/// ReLU output it sits on.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Dropout {
    /// The value of a kept entry, `1 / (1 - rate)`.
    pub scale: f32,
    /// Mask of the first hidden layer.
    pub h1: Vec<f32>,
    /// Mask of the second hidden layer.
    pub h2: Vec<f32>,
}

impl Dropout {
    /// Masks of `rows x hidden` from `rng`: each entry dropped with probability `rate`.
    pub fn draw(rate: f64, rows: usize, hidden: usize, rng: &mut impl rand::RngCore) -> Self {
        // Kept when a uniform u32 is at least `rate * 2^32`.
        let threshold = (rate * 4_294_967_296.0).round() as u64;
        let scale = (1.0 / (1.0 - rate)) as f32;
        let mut mask = || -> Vec<f32> {
            (0..rows * hidden).map(|_| if u64::from(rng.next_u32()) >= threshold { scale } else { 0.0 }).collect()
        };
        let h1 = mask();
        Self { scale, h1, h2: mask() }
    }
}

/// Forward of one network on `x` (`rows x input_of(k)`), keeping its activations.
pub(crate) fn forward(d: MlpDims, p: [&[f32]; 6], x: Mat, out_cols: usize, acts: &mut Acts) {
    forward_dropout(d, p, x, out_cols, acts, None)
}

/// [`forward`] with `dropout` on the hidden activations (which `acts` keep after the mask).
pub(crate) fn forward_dropout(
    d: MlpDims,
    p: [&[f32]; 6],
    x: Mat,
    out_cols: usize,
    acts: &mut Acts,
    dropout: Option<&Dropout>,
) {
    let (b, h) = (x.rows, d.hidden);
    let apply = |acts: &mut [f32], mask: Option<&Vec<f32>>| {
        if let Some(m) = mask {
            assert_eq!(m.len(), acts.len(), "dropout mask of the wrong size");
            acts.iter_mut().zip(m).for_each(|(a, m)| *a *= m);
        }
    };
    fill_rows(&mut acts.h1, b, p[1]);
    matmul(&mut acts.h1, h, x, Mat::row_major(p[0], d.input, h).top(x.cols), true);
    relu(&mut acts.h1);
    apply(&mut acts.h1, dropout.map(|m| &m.h1));
    fill_rows(&mut acts.h2, b, p[3]);
    matmul(&mut acts.h2, h, Mat::row_major(&acts.h1, b, h), Mat::row_major(p[2], h, h), true);
    relu(&mut acts.h2);
    apply(&mut acts.h2, dropout.map(|m| &m.h2));
    fill_rows(&mut acts.out, b, &p[5][..out_cols]);
    let w2 = Mat::row_major(p[4], h, d.output).left(out_cols);
    matmul(&mut acts.out, out_cols, Mat::row_major(&acts.h2, b, h), w2, true);
}

/// Column sums of row-major `x` with rows of `dst.len()` values, into `dst`.
pub(crate) fn col_sums(x: &[f32], dst: &mut [f32]) {
    dst.fill(0.0);
    for row in x.chunks_exact(dst.len()) {
        dst.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
}

/// `g ⊙ scale · 1(h > 0)`: the backward of a ReLU and an inverted-dropout mask whose kept
/// entries are `scale`, from the masked activations `h` (positive exactly where both pass).
fn relu_backward_scaled(g: &mut [f32], h: &[f32], scale: f32) {
    // A select, not a branch: the sign of `h` is a coin flip the predictor cannot learn.
    g.iter_mut().zip(h).for_each(|(g, &h)| *g = if h > 0.0 { *g * scale } else { 0.0 });
}

/// Scratch of one backward pass.
#[derive(Default)]
pub(crate) struct Scratch {
    dz2: Vec<f32>,
    dz1: Vec<f32>,
}

/// Backward of one network from `dout` (`rows x out_cols`, the loss's gradient with respect to
/// the output) through a [`forward_dropout`] pass with the same `dropout` (`None`: none),
/// writing the parameter gradients into `g` (same layout as the parameters; the padding that
/// does not reach the output is never written).
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_dropout(
    d: MlpDims,
    p: [&[f32]; 6],
    x: Mat,
    acts: &Acts,
    dout: &[f32],
    out_cols: usize,
    g: [&mut [f32]; 6],
    s: &mut Scratch,
    dropout: Option<&Dropout>,
) {
    let (b, h) = (x.rows, d.hidden);
    let scale = dropout.map_or(1.0, |m| m.scale);
    let [g_w0, g_b0, g_w1, g_b1, g_w2, g_b2] = g;
    let dout = Mat::row_major(dout, b, out_cols);
    let h1 = Mat::row_major(&acts.h1, b, h);
    let h2 = Mat::row_major(&acts.h2, b, h);
    matmul(g_w2, d.output, h2.t(), dout, false);
    col_sums(dout.data, &mut g_b2[..out_cols]);

    s.dz2.resize(b * h, 0.0);
    matmul(&mut s.dz2, h, dout, Mat::row_major(p[4], h, d.output).left(out_cols).t(), false);
    relu_backward_scaled(&mut s.dz2, &acts.h2, scale);
    let dz2 = Mat::row_major(&s.dz2, b, h);
    matmul(g_w1, h, h1.t(), dz2, false);
    col_sums(&s.dz2, g_b1);

    s.dz1.resize(b * h, 0.0);
    matmul(&mut s.dz1, h, dz2, Mat::row_major(p[2], h, h).t(), false);
    relu_backward_scaled(&mut s.dz1, &acts.h1, scale);
    matmul(g_w0, h, x.t(), Mat::row_major(&s.dz1, b, h), false);
    col_sums(&s.dz1, g_b0);
}

/// Adam in one fused pass over host memory, PyTorch's rule (the same as [`crate::algos::iql::losses::adam_step`]): `p`, `m`, `v`
/// updated in place from the gradient `g`; element `i` uses learning rate `lrs[i / block]`.
#[allow(clippy::too_many_arguments)]
#[inline] // so that callers compiled for AVX2 get an AVX2 copy
pub fn adam_fused(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    lrs: &[f64],
    block: usize,
    step: u64,
    beta1: f64,
    beta2: f64,
    eps: f64,
) {
    assert!(p.len() == g.len() && p.len() == m.len() && p.len() == v.len());
    assert!(lrs.len() * block == p.len(), "one learning rate per block of {block}");
    let bc1 = 1.0 - beta1.powi(step as i32);
    let bc2 = 1.0 - beta2.powi(step as i32);
    let (b1, b2) = (beta1 as f32, beta2 as f32);
    let (c1, c2) = ((1.0 - beta1) as f32, (1.0 - beta2) as f32);
    let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
    let eps = eps as f32;
    for (k, &lr) in lrs.iter().enumerate() {
        let r = k * block..(k + 1) * block;
        let step_size = (lr / bc1) as f32;
        let (p, g, m, v) = (&mut p[r.clone()], &g[r.clone()], &mut m[r.clone()], &mut v[r]);
        for i in 0..block {
            let gi = g[i];
            let mi = m[i] * b1 + gi * c1;
            let vi = v[i] * b2 + (gi * gi) * c2;
            m[i] = mi;
            v[i] = vi;
            p[i] -= (mi / (vi.sqrt() * inv_sqrt_bc2 + eps)) * step_size;
        }
    }
}

/// Actor learning rate at `step` of `total` under cosine annealing to 0 (PyTorch's
/// `CosineAnnealingLR` with `T_max = total`).
pub fn cosine_lr(base: f64, step: u64, total: u64) -> f64 {
    let t = (step.min(total)) as f64 / total.max(1) as f64;
    base * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    #[test]
    fn subnormals_flush_inside_only() {
        let half_min = || black_box(f32::MIN_POSITIVE) * black_box(0.5);
        assert!(half_min() > 0.0, "subnormal results exist by default");
        #[cfg(target_arch = "x86_64")]
        assert_eq!(flush_subnormals(half_min), 0.0);
        assert!(half_min() > 0.0, "the mode is restored");
    }
}
