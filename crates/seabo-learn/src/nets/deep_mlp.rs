//! The deeper networks of ReBRAC and CQL: ReLU MLPs of `depth` hidden layers, each optionally
//! followed by LayerNorm (flax's `nn.LayerNorm`: over the features, ε = 1e-6, a learned scale
//! and shift), with ReBRAC's initialisation (CQL sets its own), their PyTorch-layout export,
//! their host passes (each matmul one `gemm` call; the bias and ReLU in one pass, the
//! LayerNorm in one more), and the deterministic actions of a Gaussian actor built of one.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::learner::LearnerCore;
use crate::nets::adam::Params;
use crate::nets::host::{col_sums, matmul, Mat, NamedArray};
use crate::nets::input::act_input;
use crate::nets::mlp::find;
use crate::nets::network::Network;
use crate::nets::passes::{bias_relu, narrow_matmul, where_positive};

/// flax's `nn.LayerNorm` ε.
pub(crate) const LN_EPS: f32 = 1e-6;

/// An MLP `input → hidden (ReLU, LayerNorm?) × depth → output`, row-major weights
/// (`in x out`). Also used for its gradients and Adam moments.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct DeepMlp {
    pub input: usize,
    pub hidden: usize,
    pub output: usize,
    pub depth: usize,
    pub layernorm: bool,
    /// Per hidden layer `[w, b]` (with LayerNorm `[w, b, scale, shift]`), then the output
    /// layer's `[w, b]`.
    pub t: Vec<Vec<f32>>,
}

/// One layer's tensors, mutable.
pub(crate) struct LayerMut<'a> {
    pub w: &'a mut [f32],
    pub b: &'a mut [f32],
    /// LayerNorm's scale and shift (hidden layers with LayerNorm).
    pub norm: Option<(&'a mut [f32], &'a mut [f32])>,
}

impl DeepMlp {
    pub fn zeros(input: usize, hidden: usize, output: usize, depth: usize, layernorm: bool) -> Self {
        let mut t = Vec::new();
        for l in 0..depth {
            t.push(vec![0.0; if l == 0 { input } else { hidden } * hidden]);
            t.push(vec![0.0; hidden]);
            if layernorm {
                t.push(vec![0.0; hidden]);
                t.push(vec![0.0; hidden]);
            }
        }
        t.push(vec![0.0; hidden * output]);
        t.push(vec![0.0; output]);
        Self { input, hidden, output, depth, layernorm, t }
    }

    /// CORL's initialisation (after EDAC's): hidden weights uniform in `±1/sqrt(fan_in)`
    /// (PyTorch's), hidden biases 0.1, LayerNorm scale 1 and shift 0, the output layer's weights
    /// and biases uniform in `±out_bound` (1e-3 for the actor, 3e-3 for the critics).
    pub fn init(rng: &mut ChaCha8Rng, dims: [usize; 4], layernorm: bool, out_bound: f64) -> Self {
        let [input, hidden, output, depth] = dims;
        let mut m = Self::zeros(input, hidden, output, depth, layernorm);
        for l in 0..=depth {
            let bound = if l < depth { 1.0 / (m.fan_in(l) as f64).sqrt() } else { out_bound };
            let layer = m.layer_mut(l);
            layer.w.iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
            if l < depth {
                layer.b.fill(0.1);
            } else {
                layer.b.iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
            }
            if let Some((scale, _)) = layer.norm {
                scale.fill(1.0);
            }
        }
        m
    }

    /// Tensors per hidden layer.
    fn per_layer(&self) -> usize {
        if self.layernorm {
            4
        } else {
            2
        }
    }

    /// Index in `t` of layer `l`'s weights (`l == depth`: the output layer).
    fn at(&self, l: usize) -> usize {
        l * self.per_layer()
    }

    /// Layer `l`'s input width.
    pub fn fan_in(&self, l: usize) -> usize {
        if l == 0 {
            self.input
        } else {
            self.hidden
        }
    }

    /// Layer `l`'s output width.
    pub fn fan_out(&self, l: usize) -> usize {
        if l == self.depth {
            self.output
        } else {
            self.hidden
        }
    }

    /// The shape of each tensor of `t`, 2-d (vectors `[1, n]`).
    #[cfg(feature = "burn-reference")]
    pub fn shapes(&self) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        for l in 0..=self.depth {
            let (i, o) = (self.fan_in(l), self.fan_out(l));
            out.extend([[i, o], [1, o]]);
            if self.norm(l).is_some() {
                out.extend([[1, o], [1, o]]);
            }
        }
        out
    }

    /// Layer `l`'s weights (`fan_in x fan_out`, row-major).
    pub fn w(&self, l: usize) -> &[f32] {
        &self.t[self.at(l)]
    }

    pub fn b(&self, l: usize) -> &[f32] {
        &self.t[self.at(l) + 1]
    }

    /// Hidden layer `l`'s LayerNorm scale and shift.
    pub fn norm(&self, l: usize) -> Option<(&[f32], &[f32])> {
        (self.layernorm && l < self.depth).then(|| (&self.t[self.at(l) + 2][..], &self.t[self.at(l) + 3][..]))
    }

    pub fn layer_mut(&mut self, l: usize) -> LayerMut<'_> {
        let (at, ln) = (self.at(l), self.layernorm && l < self.depth);
        let (wb, rest) = self.t[at..].split_at_mut(2);
        let [w, b] = wb else { unreachable!("a layer has a weight and a bias") };
        let norm = match rest {
            [scale, shift, ..] if ln => Some((&mut scale[..], &mut shift[..])),
            _ => None,
        };
        LayerMut { w, b, norm }
    }
}

impl Network for DeepMlp {
    fn zeros_like(&self) -> Self {
        Self::zeros(self.input, self.hidden, self.output, self.depth, self.layernorm)
    }

    /// Appends `NAME.L.weight` (PyTorch layout, `out x in`) and `NAME.L.bias` of each linear
    /// layer `L` (`0..=depth`, the last the output layer) and, with LayerNorm,
    /// `NAME.L.norm.weight` and `NAME.L.norm.bias` after hidden layer `L`.
    fn export(&self, name: &str, out: &mut Vec<NamedArray>) {
        for l in 0..=self.depth {
            let (i, o) = (self.fan_in(l), self.fan_out(l));
            let w = self.w(l);
            let mut values = vec![0f32; i * o];
            for r in 0..o {
                for c in 0..i {
                    values[r * i + c] = w[c * o + r];
                }
            }
            out.push(NamedArray { name: format!("{name}.{l}.weight"), shape: vec![o, i], values });
            out.push(NamedArray { name: format!("{name}.{l}.bias"), shape: vec![o], values: self.b(l).to_vec() });
            if let Some((scale, shift)) = self.norm(l) {
                out.push(NamedArray {
                    name: format!("{name}.{l}.norm.weight"),
                    shape: vec![o],
                    values: scale.to_vec(),
                });
                out.push(NamedArray { name: format!("{name}.{l}.norm.bias"), shape: vec![o], values: shift.to_vec() });
            }
        }
    }

    /// A network of this one's shape read from `arrays` (as written by [`Network::export`]).
    fn import(&self, name: &str, arrays: &[NamedArray]) -> Result<Self> {
        let mut m = self.zeros_like();
        for l in 0..=self.depth {
            let (i, o) = (self.fan_in(l), self.fan_out(l));
            let w = find(arrays, &format!("{name}.{l}.weight"), &[o, i])?;
            let b = find(arrays, &format!("{name}.{l}.bias"), &[o])?;
            let layer = m.layer_mut(l);
            for r in 0..o {
                for c in 0..i {
                    layer.w[c * o + r] = w[r * i + c];
                }
            }
            layer.b.copy_from_slice(b);
            if let Some((scale, shift)) = layer.norm {
                scale.copy_from_slice(find(arrays, &format!("{name}.{l}.norm.weight"), &[o])?);
                shift.copy_from_slice(find(arrays, &format!("{name}.{l}.norm.bias"), &[o])?);
            }
        }
        Ok(m)
    }

    /// `tanh` of the network's output for normalised observations `x` (`rows x input`).
    fn act(&self, x: &[f32]) -> Vec<f32> {
        let mut acts = Acts::default();
        forward(self, Mat::row_major(x, x.len() / self.input, self.input), &mut acts);
        acts.out.iter().map(|v| v.tanh()).collect()
    }
}

impl Params for DeepMlp {
    fn tensors(&self) -> Vec<&[f32]> {
        self.t.iter().map(|t| t.as_slice()).collect()
    }
    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.t.iter_mut().map(|t| t.as_mut_slice()).collect()
    }
}

/// Activations of one forward pass.
#[derive(Default)]
pub(crate) struct Acts {
    /// Per hidden layer: its ReLU's output.
    pub h: Vec<Vec<f32>>,
    /// Per hidden layer with LayerNorm: the layer's output `x̂ · scale + shift`, where
    /// `x̂ = (h - mean) · rstd`, and per row `mean` and `rstd = 1 / sqrt(var + ε)` (the
    /// backward recomputes `x̂` from them rather than reading it back).
    pub y: Vec<Vec<f32>>,
    pub mean: Vec<Vec<f32>>,
    pub rstd: Vec<Vec<f32>>,
    /// The output layer's output.
    pub out: Vec<f32>,
}

impl Acts {
    /// Hidden layer `l`'s output (the next layer's input).
    fn layer_out(&self, l: usize, layernorm: bool) -> &[f32] {
        if layernorm {
            &self.y[l]
        } else {
            &self.h[l]
        }
    }
}

/// Partial sums per SIMD lane (two 8-lane registers), so a row's reductions vectorise instead
/// of running as one chain of dependent adds.
const LANES: usize = 16;

/// `Σ_j f(xs[0][j], xs[1][j], ...)` over slices of one length, summed in [`LANES`] partial sums.
#[inline(always)]
fn lane_sum<const N: usize>(xs: [&[f32]; N], f: impl Fn([f32; N]) -> f32) -> f32 {
    let n = xs[0].len();
    let full = n - n % LANES;
    let mut acc = [0f32; LANES];
    for i in (0..full).step_by(LANES) {
        let chunks: [&[f32; LANES]; N] = xs.map(|x| x[i..i + LANES].try_into().expect("a full chunk"));
        for (k, a) in acc.iter_mut().enumerate() {
            *a += f(chunks.map(|c| c[k]));
        }
    }
    acc.iter().sum::<f32>() + (full..n).map(|j| f(xs.map(|x| x[j]))).sum::<f32>()
}

/// The ReLU of `z + bias` in place (`z` becomes the ReLU's output `h`) and the LayerNorm of
/// each of its rows (rows of `scale.len()`), in one sweep over each row while it is in cache,
/// keeping what the backward needs.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn bias_relu_layer_norm(
    z: &mut [f32],
    bias: &[f32],
    norm: (&[f32], &[f32]),
    y: &mut [f32],
    stats: (&mut [f32], &mut [f32]),
) {
    let ((scale, shift), (means, rstds)) = (norm, stats);
    let w = scale.len();
    let rows = z.chunks_exact_mut(w).zip(y.chunks_exact_mut(w)).zip(means.iter_mut().zip(rstds));
    for ((h, y), (mean_out, rstd_out)) in rows {
        h.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0));
        let h = &*h;
        let mean = lane_sum([h], |[h]| h) / w as f32;
        let var = lane_sum([h], |[h]| (h - mean) * (h - mean)) / w as f32;
        let r = 1.0 / (var + LN_EPS).sqrt();
        (*mean_out, *rstd_out) = (mean, r);
        for (((y, &h), &s), &t) in y.iter_mut().zip(h).zip(scale).zip(shift) {
            *y = (h - mean) * r * s + t;
        }
    }
}

/// Forward of `net` on `x` (`rows x net.input`), keeping its activations.
pub(crate) fn forward(net: &DeepMlp, x: Mat, acts: &mut Acts) {
    let (b, h, depth, ln) = (x.rows, net.hidden, net.depth, net.layernorm);
    debug_assert_eq!(x.cols, net.input);
    for v in [&mut acts.h, &mut acts.y, &mut acts.mean, &mut acts.rstd] {
        v.resize_with(depth, Vec::new);
    }
    for l in 0..depth {
        let mut out = std::mem::take(&mut acts.h[l]);
        out.resize(b * h, 0.0);
        let input = if l == 0 { x } else { Mat::row_major(acts.layer_out(l - 1, ln), b, h) };
        matmul(&mut out, h, input, Mat::row_major(net.w(l), net.fan_in(l), h), false);
        match net.norm(l) {
            Some(norm) => {
                acts.y[l].resize(b * h, 0.0);
                acts.mean[l].resize(b, 0.0);
                acts.rstd[l].resize(b, 0.0);
                let stats = (&mut acts.mean[l][..], &mut acts.rstd[l][..]);
                bias_relu_layer_norm(&mut out, net.b(l), norm, &mut acts.y[l], stats);
            }
            None => bias_relu(&mut out, net.b(l)),
        }
        acts.h[l] = out;
    }
    let o = net.output;
    acts.out.resize(b * o, 0.0);
    let last = if ln { &acts.y[depth - 1] } else { &acts.h[depth - 1] };
    narrow_output(&mut acts.out, last, &transposed(net.w(depth), h, o), net.b(depth));
}

/// `w` (`rows x cols`, row-major) transposed.
fn transposed(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; rows * cols];
    for (i, row) in w.chunks_exact(cols).enumerate() {
        for (j, &v) in row.iter().enumerate() {
            t[j * rows + i] = v;
        }
    }
    t
}

/// `out = x · w + b` for a narrow output (the actions, or one Q value): one dot product per
/// output, against `wt = wᵀ` (`out x h`), where a matmul call would be a matrix-vector product.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn narrow_output(out: &mut [f32], x: &[f32], wt: &[f32], b: &[f32]) {
    let (o, h) = (b.len(), wt.len() / b.len());
    for (dst, row) in out.chunks_exact_mut(o).zip(x.chunks_exact(h)) {
        for c in 0..o {
            // Eight partial sums, so the loop vectorises.
            let mut acc = [0f32; 8];
            let w = &wt[c * h..(c + 1) * h];
            for (xs, ws) in row.chunks_exact(8).zip(w.chunks_exact(8)) {
                for k in 0..8 {
                    acc[k] += xs[k] * ws[k];
                }
            }
            let tail: f32 =
                row.chunks_exact(8).remainder().iter().zip(w.chunks_exact(8).remainder()).map(|(x, w)| x * w).sum();
            dst[c] = acc.iter().sum::<f32>() + tail + b[c];
        }
    }
}

/// Scratch of one backward pass.
#[derive(Default)]
pub(crate) struct Scratch {
    /// The gradient of a hidden layer's output, and of its pre-activation.
    dy: Vec<f32>,
    dz: Vec<f32>,
    /// Column sums of LayerNorm's backward when no parameter gradients are kept.
    sums: [Vec<f32>; 3],
}

/// The backward of LayerNorm and the ReLU under it, row by row: from `dy` (the layer output's
/// gradient) to `dz` (the pre-activation's), and the column sums `g_scale = Σ dy ⊙ x̂`,
/// `g_shift = Σ dy`, `g_bias = Σ dz`, with `x̂ = (h - mean) · rstd` recomputed as the forward
/// computed it.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn layer_norm_relu_backward(
    dz: &mut [f32],
    dy: &[f32],
    h: &[f32],
    stats: (&[f32], &[f32]),
    scale: &[f32],
    sums: [&mut [f32]; 3],
) {
    let [g_scale, g_shift, g_bias] = sums;
    let w = scale.len();
    for s in [&mut *g_scale, &mut *g_shift, &mut *g_bias] {
        s.fill(0.0);
    }
    let rows = dz.chunks_exact_mut(w).zip(dy.chunks_exact(w)).zip(h.chunks_exact(w));
    for (((dz, dy), h), (&mean, &r)) in rows.zip(stats.0.iter().zip(stats.1)) {
        for (((gs, gt), &d), &h) in g_scale.iter_mut().zip(g_shift.iter_mut()).zip(dy).zip(h) {
            *gs += d * ((h - mean) * r);
            *gt += d;
        }
        let m1 = lane_sum([dy, scale], |[d, s]| d * s) / w as f32;
        let m2 = lane_sum([dy, scale, h], |[d, s, h]| d * s * ((h - mean) * r)) / w as f32;
        let cols = dz.iter_mut().zip(g_bias.iter_mut()).zip(dy).zip(h).zip(scale);
        for ((((z, gb), &d), &h), &s) in cols {
            let dh = r * (d * s - m1 - ((h - mean) * r) * m2);
            *z = where_positive(h, dh);
            *gb += *z;
        }
    }
}

/// `dz = dy ⊙ 1(h > 0)` and `g_bias = Σ dz`.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn relu_backward_sums(dz: &mut [f32], dy: &[f32], h: &[f32], g_bias: &mut [f32]) {
    g_bias.fill(0.0);
    let w = g_bias.len();
    for ((dz, dy), h) in dz.chunks_exact_mut(w).zip(dy.chunks_exact(w)).zip(h.chunks_exact(w)) {
        for (((z, &d), &h), s) in dz.iter_mut().zip(dy).zip(h).zip(g_bias.iter_mut()) {
            *z = where_positive(h, d);
            *s += *z;
        }
    }
}

/// Backward of `net` from `dout` (`rows x net.output`) at the activations `acts` of its forward
/// on `x`: the parameter gradients into `g` (`None`: not computed), and, with `dx = Some((dst,
/// c))`, the gradient of the input's columns `c..` into `dst` (`rows x (input - c)`).
pub(crate) fn backward(
    net: &DeepMlp,
    x: Mat,
    acts: &Acts,
    dout: &[f32],
    mut g: Option<&mut DeepMlp>,
    dx: Option<(&mut [f32], usize)>,
    s: &mut Scratch,
) {
    let (b, h, o, depth, ln) = (x.rows, net.hidden, net.output, net.depth, net.layernorm);
    if let Some(g) = g.as_deref_mut() {
        let last = g.layer_mut(depth);
        matmul(last.w, o, Mat::row_major(acts.layer_out(depth - 1, ln), b, h).t(), Mat::row_major(dout, b, o), false);
        col_sums(dout, last.b);
    }
    s.dy.resize(b * h, 0.0);
    narrow_matmul(&mut s.dy, dout, &transposed(net.w(depth), h, o), o);
    s.dz.resize(b * h, 0.0);
    for v in &mut s.sums {
        v.resize(h, 0.0);
    }
    for l in (0..depth).rev() {
        let [s0, s1, s2] = &mut s.sums;
        let layer = g.as_deref_mut().map(|g| g.layer_mut(l));
        let (g_w, g_b, g_norm) = match layer {
            Some(LayerMut { w, b, norm }) => (Some(w), b, norm),
            None => (None, &mut s2[..], None),
        };
        match net.norm(l) {
            Some((scale, _)) => {
                let (g_scale, g_shift) = match g_norm {
                    Some((a, c)) => (a, c),
                    None => (&mut s0[..], &mut s1[..]),
                };
                let sums = [g_scale, g_shift, g_b];
                let stats = (&acts.mean[l][..], &acts.rstd[l][..]);
                layer_norm_relu_backward(&mut s.dz, &s.dy, &acts.h[l], stats, scale, sums);
            }
            None => relu_backward_sums(&mut s.dz, &s.dy, &acts.h[l], g_b),
        }
        let input = if l == 0 { x } else { Mat::row_major(acts.layer_out(l - 1, ln), b, h) };
        let dz = Mat::row_major(&s.dz, b, h);
        if let Some(g_w) = g_w {
            matmul(g_w, h, input.t(), dz, false);
        }
        if l > 0 {
            matmul(&mut s.dy, h, dz, Mat::row_major(net.w(l), h, h).t(), false);
        } else if let Some((dst, c)) = dx {
            // Rows `c..` of `w0` (`input x h`) are the weights of the input's columns `c..`.
            let rows = net.input - c;
            let w0 = Mat { data: &net.w(0)[c * h..], rows, cols: h, rs: h, cs: 1 };
            matmul(dst, rows, dz, w0.t(), false);
            return;
        }
    }
}

/// The deterministic actions of a Gaussian actor (`actor`'s output: `action_dim` means, then
/// as many log standard deviations) for raw observations: `tanh` of each mean clipped to
/// `[-mean_clip, mean_clip]` (infinite: no clip), after `core`'s width check and normalisation.
pub(crate) fn act_gaussian_mean(
    actor: &DeepMlp,
    core: &LearnerCore,
    observations: &[f64],
    mean_clip: f32,
) -> Result<Vec<f64>> {
    let (o, a) = (core.obs_dim, core.action_dim);
    let x = act_input(&core.obs_norm, observations, o)?;
    let mut acts = Acts::default();
    forward(actor, Mat::row_major(&x, x.len() / o, o), &mut acts);
    let mean = |m: f32| m.clamp(-mean_clip, mean_clip).tanh() as f64;
    Ok(acts.out.chunks_exact(2 * a).flat_map(|row| row[..a].iter().map(|&m| mean(m))).collect())
}
