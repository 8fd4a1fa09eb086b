//! The Decision Transformer's GPT on host buffers: its tensors (named as the authors' PyTorch
//! modules), the forward pass over a batch of windows and its backward pass, every matmul one
//! `gemm` call. The batch is cut into fixed blocks of windows ([`BLOCK`]) that run in parallel,
//! each with its own activations and gradients, summed in block order: the numbers do not
//! depend on the number of threads.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::config::Activation;
use crate::error::{LearnError, Result};
use crate::nets::host::{matmul, Mat, NamedArray};
use crate::nets::mlp::find;
use crate::nets::noise::standard_normals;

/// Windows per parallel block.
pub(crate) const BLOCK: usize = 8;

/// The score that replaces a future key's (GPT2's `masked_bias`) and the one added to a padded
/// key's (GPT2Model's extended attention mask).
const MASKED: f32 = -1e4;

/// The tensors of one block, after the embeddings (`9 + 12 i + k`).
const PER_BLOCK: usize = 12;
const FIRST_BLOCK: usize = 9;

/// The model's widths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Dims {
    pub obs: usize,
    pub act: usize,
    pub embed: usize,
    pub heads: usize,
    pub layers: usize,
    pub max_ep_len: usize,
    pub activation: Activation,
    pub ln_eps: f32,
}

impl Dims {
    /// Every tensor's name and shape, in the order of [`Gpt::t`] (PyTorch's
    /// `named_parameters()` order of the authors' model).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>)> {
        let (e, s, a) = (self.embed, self.obs, self.act);
        let mut out: Vec<(String, Vec<usize>)> = vec![
            ("embed_timestep.weight".into(), vec![self.max_ep_len, e]),
            ("embed_return.weight".into(), vec![e, 1]),
            ("embed_return.bias".into(), vec![e]),
            ("embed_state.weight".into(), vec![e, s]),
            ("embed_state.bias".into(), vec![e]),
            ("embed_action.weight".into(), vec![e, a]),
            ("embed_action.bias".into(), vec![e]),
            ("embed_ln.weight".into(), vec![e]),
            ("embed_ln.bias".into(), vec![e]),
        ];
        for i in 0..self.layers {
            let p = format!("blocks.{i}");
            out.extend([
                (format!("{p}.ln_1.weight"), vec![e]),
                (format!("{p}.ln_1.bias"), vec![e]),
                (format!("{p}.attn.c_attn.weight"), vec![3 * e, e]),
                (format!("{p}.attn.c_attn.bias"), vec![3 * e]),
                (format!("{p}.attn.c_proj.weight"), vec![e, e]),
                (format!("{p}.attn.c_proj.bias"), vec![e]),
                (format!("{p}.ln_2.weight"), vec![e]),
                (format!("{p}.ln_2.bias"), vec![e]),
                (format!("{p}.mlp.c_fc.weight"), vec![4 * e, e]),
                (format!("{p}.mlp.c_fc.bias"), vec![4 * e]),
                (format!("{p}.mlp.c_proj.weight"), vec![e, 4 * e]),
                (format!("{p}.mlp.c_proj.bias"), vec![e]),
            ]);
        }
        out.extend([
            ("ln_f.weight".into(), vec![e]),
            ("ln_f.bias".into(), vec![e]),
            ("predict_action.weight".into(), vec![a, e]),
            ("predict_action.bias".into(), vec![a]),
        ]);
        out
    }

    fn head_dim(&self) -> usize {
        self.embed / self.heads
    }

    /// Index of tensor `k` of block `i`.
    fn block(&self, i: usize, k: usize) -> usize {
        FIRST_BLOCK + PER_BLOCK * i + k
    }

    /// Index of the first tensor after the blocks (`ln_f.weight`).
    fn head(&self) -> usize {
        FIRST_BLOCK + PER_BLOCK * self.layers
    }
}

/// The GPT's tensors (or their gradients, or an Adam moment of them), row-major, weights in
/// PyTorch's `[out, in]` layout.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Gpt {
    pub t: Vec<Vec<f32>>,
}

impl Gpt {
    /// Zeros of `dims`' shapes.
    pub fn zeros(dims: &Dims) -> Self {
        Self { t: dims.tensors().iter().map(|(_, s)| vec![0.0; s.iter().product()]).collect() }
    }

    /// The authors' initialisation: PyTorch's defaults for the embeddings and the action head
    /// (`nn.Embedding` N(0, 1); `nn.Linear` weights and biases U(±1/√fan_in); `embed_ln` 1 and
    /// 0), HF GPT2's `_init_weights` for the transformer (weights N(0, `init_std`²), biases 0,
    /// LayerNorms 1 and 0).
    pub fn init(dims: &Dims, init_std: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut g = Self::zeros(dims);
        let names = dims.tensors();
        for (i, (name, shape)) in names.iter().enumerate() {
            let t = &mut g.t[i];
            let layer_norm = name.contains("ln");
            if name == "embed_timestep.weight" {
                let z = standard_normals(rng, t.len());
                t.iter_mut().zip(z).for_each(|(x, z)| *x = z as f32);
            } else if name.starts_with("embed_") || name.starts_with("predict_") {
                if layer_norm {
                    if name.ends_with("weight") {
                        t.fill(1.0);
                    }
                    continue;
                }
                let fan_in = match name.strip_suffix(".bias") {
                    Some(w) => names.iter().find(|(n, _)| *n == format!("{w}.weight")).map_or(1, |(_, s)| s[1]),
                    None => shape[1],
                };
                let bound = 1.0 / (fan_in as f64).sqrt();
                t.iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
            } else if layer_norm {
                if name.ends_with("weight") {
                    t.fill(1.0);
                }
            } else if name.ends_with("weight") {
                let z = standard_normals(rng, t.len());
                t.iter_mut().zip(z).for_each(|(x, z)| *x = (init_std * z) as f32);
            }
        }
        g
    }

    /// Every tensor under its name, `prefix` before it.
    pub fn export(&self, dims: &Dims, prefix: &str, out: &mut Vec<NamedArray>) {
        for ((name, shape), t) in dims.tensors().into_iter().zip(&self.t) {
            out.push(NamedArray { name: format!("{prefix}{name}"), shape, values: t.clone() });
        }
    }

    /// The tensors [`Gpt::export`] wrote under `prefix`.
    pub fn import(dims: &Dims, prefix: &str, arrays: &[NamedArray]) -> Result<Self> {
        let t = dims
            .tensors()
            .iter()
            .map(|(name, shape)| find(arrays, &format!("{prefix}{name}"), shape).map(<[f32]>::to_vec))
            .collect::<Result<_>>()?;
        Ok(Self { t })
    }
}

/// A batch of windows as the GPT reads them: `b` windows of `k` steps, row-major.
pub(crate) struct Windows<'a> {
    pub b: usize,
    pub k: usize,
    /// `b k x obs` normalised states (padding included).
    pub states: &'a [f32],
    /// `b k x act` actions (padding included).
    pub actions: &'a [f32],
    /// `b k` returns-to-go over `scale`.
    pub returns_to_go: &'a [f32],
    /// `b k` timesteps, each below `max_ep_len`.
    pub timesteps: &'a [u32],
    /// `b k`: 1 on real steps, 0 on padding.
    pub mask: &'a [f32],
}

/// The dropout of one update: the rates of its sites and how their keep-masks come.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Dropout<'a> {
    /// None (acting).
    Off,
    /// Drawn for window `w` of update `step` from a ChaCha8 stream keyed by `(seed, step)` at
    /// stream `w`: the masks do not depend on how the batch is split.
    Drawn { rates: Rates, seed: u64, step: u64 },
    /// Given (0 or 1 per entry; the comparison with PyTorch).
    Given { rates: Rates, masks: &'a Masks },
}

impl Dropout<'_> {
    /// The rates (0 for [`Dropout::Off`]).
    pub fn rates(self) -> Rates {
        match self {
            Dropout::Off => Rates { embd: 0.0, block: 0.0 },
            Dropout::Drawn { rates, .. } | Dropout::Given { rates, .. } => rates,
        }
    }
}

/// The two dropout rates: of the embeddings (`embd`) and of the blocks (attention weights and
/// both residual branches).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rates {
    pub embd: f64,
    pub block: f64,
}

/// Keep-masks (1 keep, 0 drop) of every site of a batch, each `[b, ...]` row-major: `embd`
/// `[b, 3k, E]`; per layer `attn` `[b, H, 3k, 3k]`, `attn_resid` and `mlp_resid` `[b, 3k, E]`.
/// A site of rate 0 holds none.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Masks {
    /// The embeddings' (after `embed_ln`).
    pub embd: Vec<f32>,
    /// Each block's attention weights'.
    pub attn: Vec<Vec<f32>>,
    /// Each block's attention branch's.
    pub attn_resid: Vec<Vec<f32>>,
    /// Each block's MLP branch's.
    pub mlp_resid: Vec<Vec<f32>>,
}

impl Masks {
    /// Checks each site's size for `b` windows of `k` steps.
    pub(crate) fn check(&self, dims: &Dims, rates: Rates, b: usize, k: usize) -> Result<()> {
        let (n, e, h, l) = (3 * k, dims.embed, dims.heads, dims.layers);
        let want = |p: f64, size: usize| if p > 0.0 { size } else { 0 };
        let mut sites = vec![("embd".to_string(), self.embd.len(), want(rates.embd, b * n * e))];
        for (name, v, size) in [
            ("attn", &self.attn, b * h * n * n),
            ("attn_resid", &self.attn_resid, b * n * e),
            ("mlp_resid", &self.mlp_resid, b * n * e),
        ] {
            if rates.block > 0.0 && v.len() != l {
                return Err(LearnError::Dataset(format!(
                    "dropout masks: {} layers of `{name}`, the model {l}",
                    v.len()
                )));
            }
            for (i, m) in v.iter().enumerate() {
                sites.push((format!("blocks.{i}.{name}"), m.len(), want(rates.block, size)));
            }
        }
        match sites.into_iter().find(|(_, got, want)| got != want) {
            Some((name, got, want)) => {
                Err(LearnError::Dataset(format!("dropout mask `{name}` has {got} values, expected {want}")))
            }
            None => Ok(()),
        }
    }
}

/// Activations of one block of windows (reused between updates).
#[derive(Default)]
struct Acts {
    /// Embedding sums before `embed_ln`, then its normalised values and reciprocal std.
    x0: Vec<f32>,
    emb_hat: Vec<f32>,
    emb_rstd: Vec<f32>,
    /// The states' and actions' embeddings (`rows/3 x E`, scratch).
    s_emb: Vec<f32>,
    a_emb: Vec<f32>,
    layers: Vec<LayerActs>,
    /// After the last block (its state tokens' rows), then `ln_f`'s normalised values,
    /// reciprocal std and output.
    x_last: Vec<f32>,
    f_hat: Vec<f32>,
    f_rstd: Vec<f32>,
    hf: Vec<f32>,
    /// The predicted actions.
    pred: Vec<f32>,
    masks: Masks,
    /// The state tokens' rows of the last block's residual input and of its two residual
    /// dropout masks (scratch).
    sel: Vec<f32>,
    sel_mask: [Vec<f32>; 2],
}

#[derive(Default)]
struct LayerActs {
    /// The block's input (the residual stream).
    x_in: Vec<f32>,
    ln1_hat: Vec<f32>,
    ln1_rstd: Vec<f32>,
    h1: Vec<f32>,
    qkv: Vec<f32>,
    /// Softmax weights `[w, H, N, N]` before dropout.
    p: Vec<f32>,
    /// After dropout (what multiplies the values).
    pd: Vec<f32>,
    /// The heads' outputs before `c_proj`, and (in the last block) their state tokens' rows.
    att: Vec<f32>,
    att_sel: Vec<f32>,
    x_mid: Vec<f32>,
    ln2_hat: Vec<f32>,
    ln2_rstd: Vec<f32>,
    h2: Vec<f32>,
    /// `c_fc`'s output before and after the activation.
    pre: Vec<f32>,
    f: Vec<f32>,
}

/// Scratch of one block's backward pass.
#[derive(Default)]
struct Grads {
    g: Option<Gpt>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    dh: Vec<f32>,
    dwide: Vec<f32>,
    dqkv: Vec<f32>,
    datt: Vec<f32>,
    ds: Vec<f32>,
    dpd: Vec<f32>,
    dhs: Vec<f32>,
    dz: Vec<f32>,
}

/// One block of windows' buffers.
#[derive(Default)]
pub(crate) struct BlockWs {
    acts: Acts,
    grads: Grads,
}

/// The buffers of a batch's blocks, reused between updates.
#[derive(Default)]
pub(crate) struct Workspace {
    blocks: Vec<BlockWs>,
}

/// `y = x Wᵀ + b` for `rows` rows (`w`: `[out, inp]`).
fn linear(y: &mut Vec<f32>, x: &[f32], rows: usize, w: &[f32], b: &[f32], inp: usize) {
    let out = b.len();
    y.resize(rows * out, 0.0);
    y.chunks_exact_mut(out).for_each(|r| r.copy_from_slice(b));
    matmul(y, out, Mat::row_major(x, rows, inp), Mat::row_major(w, out, inp).t(), true);
}

/// The backward of [`linear`]: `dw += dyᵀ x`, `db += Σ dy`, and `dx = dy W` (or `+=` with
/// `accumulate`) when asked.
#[allow(clippy::too_many_arguments)]
fn linear_backward(
    dy: &[f32],
    x: &[f32],
    rows: usize,
    w: &[f32],
    inp: usize,
    dw: &mut [f32],
    db: &mut [f32],
    dx: Option<(&mut Vec<f32>, bool)>,
) {
    let out = db.len();
    matmul(dw, inp, Mat::row_major(dy, rows, out).t(), Mat::row_major(x, rows, inp), true);
    for r in dy.chunks_exact(out) {
        db.iter_mut().zip(r).for_each(|(s, v)| *s += v);
    }
    if let Some((dx, accumulate)) = dx {
        if !accumulate {
            dx.clear();
            dx.resize(rows * inp, 0.0);
        }
        matmul(dx, inp, Mat::row_major(dy, rows, out), Mat::row_major(w, out, inp), accumulate);
    }
}

/// LayerNorm of rows of `x` (biased variance), keeping the normalised values and reciprocal
/// standard deviations.
fn layer_norm(x: &[f32], g: &[f32], b: &[f32], eps: f32, hat: &mut Vec<f32>, rstd: &mut Vec<f32>, y: &mut Vec<f32>) {
    let e = g.len();
    let rows = x.len() / e;
    hat.resize(x.len(), 0.0);
    rstd.resize(rows, 0.0);
    y.resize(x.len(), 0.0);
    for (((xr, hr), yr), rs) in
        x.chunks_exact(e).zip(hat.chunks_exact_mut(e)).zip(y.chunks_exact_mut(e)).zip(rstd.iter_mut())
    {
        let mean = xr.iter().sum::<f32>() / e as f32;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / e as f32;
        let r = 1.0 / (var + eps).sqrt();
        *rs = r;
        for j in 0..e {
            let h = (xr[j] - mean) * r;
            hr[j] = h;
            yr[j] = h * g[j] + b[j];
        }
    }
}

/// The backward of [`layer_norm`]: `dg += Σ dy x̂`, `db += Σ dy`, and `dx += r (dx̂ - mean dx̂ -
/// x̂ mean(dx̂ x̂))` with `dx̂ = dy g`.
fn layer_norm_backward(
    dy: &[f32],
    hat: &[f32],
    rstd: &[f32],
    g: &[f32],
    dg: &mut [f32],
    db: &mut [f32],
    dx: &mut [f32],
) {
    let e = g.len();
    for (((dyr, hr), &r), dxr) in dy.chunks_exact(e).zip(hat.chunks_exact(e)).zip(rstd).zip(dx.chunks_exact_mut(e)) {
        let (mut m1, mut m2) = (0.0f32, 0.0f32);
        for j in 0..e {
            let dh = dyr[j] * g[j];
            m1 += dh;
            m2 += dh * hr[j];
            dg[j] += dyr[j] * hr[j];
            db[j] += dyr[j];
        }
        let (m1, m2) = (m1 / e as f32, m2 / e as f32);
        for j in 0..e {
            dxr[j] += r * (dyr[j] * g[j] - m1 - hr[j] * m2);
        }
    }
}

const GELU_C: f32 = 0.797_884_6; // sqrt(2 / pi)

fn activate(kind: Activation, pre: &[f32], out: &mut Vec<f32>) {
    out.resize(pre.len(), 0.0);
    match kind {
        Activation::Relu => out.iter_mut().zip(pre).for_each(|(o, &x)| *o = x.max(0.0)),
        Activation::GeluNew => out.iter_mut().zip(pre).for_each(|(o, &x)| {
            *o = 0.5 * x * (1.0 + (GELU_C * (x + 0.044715 * x * x * x)).tanh());
        }),
    }
}

fn activate_backward(kind: Activation, pre: &[f32], d: &mut [f32]) {
    match kind {
        Activation::Relu => d.iter_mut().zip(pre).for_each(|(d, &x)| *d = if x > 0.0 { *d } else { 0.0 }),
        Activation::GeluNew => d.iter_mut().zip(pre).for_each(|(d, &x)| {
            let t = (GELU_C * (x + 0.044715 * x * x * x)).tanh();
            *d *= 0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * GELU_C * (1.0 + 3.0 * 0.044715 * x * x);
        }),
    }
}

/// Keep-masks at rate `p` (1 keep, 0 drop) into `dst`, 16 random bits each (the low then the
/// high half of each of `rng`'s words): kept when they are at least `p · 2¹⁶`; `bytes` is
/// scratch.
fn draw_keep(rng: &mut ChaCha8Rng, p: f64, dst: &mut [f32], bytes: &mut Vec<u8>) {
    let threshold = (p * 65536.0).round() as u32;
    bytes.resize(4 * dst.len().div_ceil(2), 0);
    rng.fill_bytes(bytes);
    for (d, c) in dst.iter_mut().zip(bytes.chunks_exact(2)) {
        *d = if u32::from(u16::from_le_bytes([c[0], c[1]])) >= threshold { 1.0 } else { 0.0 };
    }
}

impl Masks {
    /// The masks of windows `w0..w0 + nb`: drawn (window `w` from stream `w` of `(seed,
    /// step)`, its sites in the order embd, then per layer attn, attn_resid, mlp_resid) or
    /// copied from `given`.
    pub(crate) fn fill(&mut self, dims: &Dims, dropout: Dropout<'_>, w0: usize, nb: usize, k: usize) {
        let (n, e, h, l) = (3 * k, dims.embed, dims.heads, dims.layers);
        let (tok, att) = (n * e, h * n * n);
        let rates = dropout.rates();
        let size = |p: f64, per: usize| if p > 0.0 { nb * per } else { 0 };
        self.embd.resize(size(rates.embd, tok), 0.0);
        for v in [&mut self.attn, &mut self.attn_resid, &mut self.mlp_resid] {
            v.resize_with(l, Vec::new);
        }
        for i in 0..l {
            self.attn[i].resize(size(rates.block, att), 0.0);
            self.attn_resid[i].resize(size(rates.block, tok), 0.0);
            self.mlp_resid[i].resize(size(rates.block, tok), 0.0);
        }
        match dropout {
            Dropout::Off => {}
            Dropout::Given { masks, .. } => {
                let copy = |dst: &mut Vec<f32>, src: &[f32], per: usize| {
                    if !dst.is_empty() {
                        dst.copy_from_slice(&src[w0 * per..(w0 + nb) * per]);
                    }
                };
                copy(&mut self.embd, &masks.embd, tok);
                for i in 0..l {
                    if rates.block > 0.0 {
                        copy(&mut self.attn[i], &masks.attn[i], att);
                        copy(&mut self.attn_resid[i], &masks.attn_resid[i], tok);
                        copy(&mut self.mlp_resid[i], &masks.mlp_resid[i], tok);
                    }
                }
            }
            Dropout::Drawn { rates, seed, step } => {
                let mut bytes = Vec::new();
                for w in 0..nb {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd7_0000_0000_0005 ^ step.rotate_left(32));
                    rng.set_stream((w0 + w) as u64);
                    let mut put = |dst: &mut Vec<f32>, p: f64, per: usize, rng: &mut ChaCha8Rng| {
                        if p > 0.0 {
                            draw_keep(rng, p, &mut dst[w * per..(w + 1) * per], &mut bytes);
                        }
                    };
                    put(&mut self.embd, rates.embd, tok, &mut rng);
                    for i in 0..l {
                        put(&mut self.attn[i], rates.block, att, &mut rng);
                        put(&mut self.attn_resid[i], rates.block, tok, &mut rng);
                        put(&mut self.mlp_resid[i], rates.block, tok, &mut rng);
                    }
                }
            }
        }
    }
}

/// The state tokens' rows (`3 j + 1` of each step `j`) of `src` (rows of `e`; empty for an
/// empty `src`) into `out`.
fn state_rows(src: &[f32], e: usize, steps: usize, out: &mut Vec<f32>) {
    out.clear();
    if !src.is_empty() {
        (0..steps).for_each(|j| out.extend_from_slice(&src[(3 * j + 1) * e..(3 * j + 2) * e]));
    }
}

/// `src`'s rows (one per step) at the state tokens' rows of `3 steps` zero rows, into `out`.
fn scatter_state_rows(src: &[f32], e: usize, steps: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(3 * steps * e, 0.0);
    for j in 0..steps {
        out[(3 * j + 1) * e..(3 * j + 2) * e].copy_from_slice(&src[j * e..(j + 1) * e]);
    }
}

/// `x ⊙ mask / (1 - p)` in place (nothing for an empty mask).
fn drop_in_place(x: &mut [f32], mask: &[f32], p: f64) {
    if !mask.is_empty() {
        let s = (1.0 / (1.0 - p)) as f32;
        x.iter_mut().zip(mask).for_each(|(x, m)| *x *= m * s);
    }
}

/// The forward pass of windows `w0..w0 + nb` of `x` into `acts` (the predicted actions in
/// `acts.pred`, `nb k x act`).
fn forward(p: &Gpt, dims: &Dims, x: &Windows<'_>, w0: usize, nb: usize, dropout: Dropout<'_>, acts: &mut Acts) {
    let (k, e, s_dim, a_dim) = (x.k, dims.embed, dims.obs, dims.act);
    let (n, steps) = (3 * k, nb * k);
    let rows = nb * n;
    let rates = dropout.rates();
    acts.masks.fill(dims, dropout, w0, nb, k);
    let (st0, st1) = (w0 * k, (w0 + nb) * k);
    // embeddings
    linear(&mut acts.s_emb, &x.states[st0 * s_dim..st1 * s_dim], steps, &p.t[3], &p.t[4], s_dim);
    linear(&mut acts.a_emb, &x.actions[st0 * a_dim..st1 * a_dim], steps, &p.t[5], &p.t[6], a_dim);
    acts.x0.resize(rows * e, 0.0);
    for j in 0..steps {
        let ts = x.timesteps[st0 + j] as usize;
        let time = &p.t[0][ts * e..(ts + 1) * e];
        let rtg = x.returns_to_go[st0 + j];
        let base = j * 3 * e;
        let (r, rest) = acts.x0[base..base + 3 * e].split_at_mut(e);
        let (s, a) = rest.split_at_mut(e);
        for c in 0..e {
            r[c] = (rtg * p.t[1][c] + p.t[2][c]) + time[c];
            s[c] = acts.s_emb[j * e + c] + time[c];
            a[c] = acts.a_emb[j * e + c] + time[c];
        }
    }
    let mut h = std::mem::take(&mut acts.x_last);
    layer_norm(&acts.x0, &p.t[7], &p.t[8], 1e-5, &mut acts.emb_hat, &mut acts.emb_rstd, &mut h);
    drop_in_place(&mut h, &acts.masks.embd, rates.embd);
    acts.layers.resize_with(dims.layers, LayerActs::default);
    let (hd, heads) = (dims.head_dim(), dims.heads);
    let inv_sqrt = 1.0 / (hd as f32).sqrt();
    for (i, la) in acts.layers.iter_mut().enumerate() {
        let t = |kk: usize| &p.t[dims.block(i, kk)];
        la.x_in.clone_from(&h);
        layer_norm(&la.x_in, t(0), t(1), dims.ln_eps, &mut la.ln1_hat, &mut la.ln1_rstd, &mut la.h1);
        linear(&mut la.qkv, &la.h1, rows, t(2), t(3), e);
        la.p.resize(nb * heads * n * n, 0.0);
        la.att.resize(rows * e, 0.0);
        for w in 0..nb {
            let mask = &x.mask[(w0 + w) * k..(w0 + w + 1) * k];
            let qkv = &la.qkv[w * n * 3 * e..(w + 1) * n * 3 * e];
            for hh in 0..heads {
                let view = |off: usize| Mat { data: &qkv[off + hh * hd..], rows: n, cols: hd, rs: 3 * e, cs: 1 };
                let pw = &mut la.p[(w * heads + hh) * n * n..(w * heads + hh + 1) * n * n];
                matmul(pw, n, view(0), view(e).t(), false);
                for (qi, row) in pw.chunks_exact_mut(n).enumerate() {
                    let mut max = f32::NEG_INFINITY;
                    for (kj, v) in row.iter_mut().enumerate() {
                        let score = if kj > qi { MASKED } else { *v * inv_sqrt };
                        *v = if mask[kj / 3] > 0.0 { score } else { score + MASKED };
                        max = max.max(*v);
                    }
                    let mut sum = 0.0;
                    for v in row.iter_mut() {
                        *v = (*v - max).exp();
                        sum += *v;
                    }
                    row.iter_mut().for_each(|v| *v /= sum);
                }
            }
        }
        la.pd.clone_from(&la.p);
        if !acts.masks.attn[i].is_empty() {
            drop_in_place(&mut la.pd, &acts.masks.attn[i], rates.block);
        }
        for w in 0..nb {
            let qkv = &la.qkv[w * n * 3 * e..(w + 1) * n * 3 * e];
            for hh in 0..heads {
                let v = Mat { data: &qkv[2 * e + hh * hd..], rows: n, cols: hd, rs: 3 * e, cs: 1 };
                let pw = Mat::row_major(&la.pd[(w * heads + hh) * n * n..(w * heads + hh + 1) * n * n], n, n);
                matmul(&mut la.att[w * n * e + hh * hd..], e, pw, v, false);
            }
        }
        // The last block's outputs are read at the state tokens alone (the action head's input):
        // from its attention output on, it runs on those rows.
        let last = i + 1 == dims.layers;
        let rr = if last { steps } else { rows };
        let (att, x_res, resid_mask, mlp_mask) = if last {
            state_rows(&la.att, e, steps, &mut la.att_sel);
            state_rows(&la.x_in, e, steps, &mut acts.sel);
            state_rows(&acts.masks.attn_resid[i], e, steps, &mut acts.sel_mask[0]);
            state_rows(&acts.masks.mlp_resid[i], e, steps, &mut acts.sel_mask[1]);
            (&la.att_sel, &acts.sel, &acts.sel_mask[0], &acts.sel_mask[1])
        } else {
            (&la.att, &la.x_in, &acts.masks.attn_resid[i], &acts.masks.mlp_resid[i])
        };
        let mut y = std::mem::take(&mut la.x_mid);
        linear(&mut y, att, rr, t(4), t(5), e);
        drop_in_place(&mut y, resid_mask, rates.block);
        y.iter_mut().zip(x_res).for_each(|(y, x)| *y += x);
        la.x_mid = y;
        layer_norm(&la.x_mid, t(6), t(7), dims.ln_eps, &mut la.ln2_hat, &mut la.ln2_rstd, &mut la.h2);
        linear(&mut la.pre, &la.h2, rr, t(8), t(9), e);
        activate(dims.activation, &la.pre, &mut la.f);
        linear(&mut h, &la.f, rr, t(10), t(11), 4 * e);
        drop_in_place(&mut h, mlp_mask, rates.block);
        h.iter_mut().zip(&la.x_mid).for_each(|(y, x)| *y += x);
    }
    acts.x_last = h;
    let hi = dims.head();
    layer_norm(&acts.x_last, &p.t[hi], &p.t[hi + 1], dims.ln_eps, &mut acts.f_hat, &mut acts.f_rstd, &mut acts.hf);
    linear(&mut acts.pred, &acts.hf, steps, &p.t[hi + 2], &p.t[hi + 3], e);
    acts.pred.iter_mut().for_each(|v| *v = v.tanh());
}

/// The backward pass of windows `w0..w0 + nb` from the loss `Σ mask (pred - a)² / count`,
/// after [`forward`] into `acts`: their gradients into `gr.g` (zeroed first); their share of
/// the loss.
#[allow(clippy::too_many_arguments)]
fn backward(
    p: &Gpt,
    dims: &Dims,
    x: &Windows<'_>,
    w0: usize,
    nb: usize,
    count: f32,
    rates: Rates,
    acts: &Acts,
    gr: &mut Grads,
) -> f64 {
    let (k, e, s_dim, a_dim) = (x.k, dims.embed, dims.obs, dims.act);
    let (n, steps) = (3 * k, nb * k);
    let rows = nb * n;
    let (st0, st1) = (w0 * k, (w0 + nb) * k);
    let g = gr.g.get_or_insert_with(|| Gpt::zeros(dims));
    g.t.iter_mut().for_each(|t| t.fill(0.0));
    let hi = dims.head();
    // the loss and its gradient at the action head's pre-activation
    let target = &x.actions[st0 * a_dim..st1 * a_dim];
    let mask = &x.mask[st0..st1];
    gr.dz.resize(steps * a_dim, 0.0);
    let mut loss = 0.0f64;
    for j in 0..steps {
        for c in 0..a_dim {
            let i = j * a_dim + c;
            let diff = acts.pred[i] - target[i];
            loss += f64::from(mask[j] * diff * diff);
            gr.dz[i] = mask[j] * 2.0 * diff / count * (1.0 - acts.pred[i] * acts.pred[i]);
        }
    }
    let (gw, rest) = g.t.split_at_mut(hi + 2);
    let (pw, pb) = rest.split_at_mut(1);
    linear_backward(&gr.dz, &acts.hf, steps, &p.t[hi + 2], e, &mut pw[0], &mut pb[0], Some((&mut gr.dhs, false)));
    // the last block's rows from its attention output on are the state tokens' (see forward)
    gr.dx.clear();
    gr.dx.resize(steps * e, 0.0);
    {
        let (lw, lb) = gw[hi..hi + 2].split_at_mut(1);
        layer_norm_backward(&gr.dhs, &acts.f_hat, &acts.f_rstd, &p.t[hi], &mut lw[0], &mut lb[0], &mut gr.dx);
    }
    let (hd, heads) = (dims.head_dim(), dims.heads);
    let inv_sqrt = 1.0 / (hd as f32).sqrt();
    for i in (0..dims.layers).rev() {
        let la = &acts.layers[i];
        let t = |kk: usize| &p.t[dims.block(i, kk)];
        let b0 = dims.block(i, 0);
        let gb = &mut gw[b0..b0 + PER_BLOCK];
        let last = i + 1 == dims.layers;
        let rr = if last { steps } else { rows };
        let (resid_mask, mlp_mask) = if last {
            (&acts.sel_mask[0], &acts.sel_mask[1]) // the forward pass's, of the last block
        } else {
            (&acts.masks.attn_resid[i], &acts.masks.mlp_resid[i])
        };
        // MLP branch: dx is the gradient of the block's output
        gr.dy.clone_from(&gr.dx);
        drop_in_place(&mut gr.dy, mlp_mask, rates.block);
        {
            let (a, b) = gb.split_at_mut(11);
            linear_backward(&gr.dy, &la.f, rr, t(10), 4 * e, &mut a[10], &mut b[0], Some((&mut gr.dwide, false)));
        }
        activate_backward(dims.activation, &la.pre, &mut gr.dwide);
        {
            let (a, b) = gb.split_at_mut(9);
            linear_backward(&gr.dwide, &la.h2, rr, t(8), e, &mut a[8], &mut b[0], Some((&mut gr.dh, false)));
        }
        {
            let (a, b) = gb.split_at_mut(7);
            layer_norm_backward(&gr.dh, &la.ln2_hat, &la.ln2_rstd, t(6), &mut a[6], &mut b[0], &mut gr.dx);
        }
        // attention branch: dx is now the gradient of x_mid
        gr.dy.clone_from(&gr.dx);
        drop_in_place(&mut gr.dy, resid_mask, rates.block);
        {
            let att = if last { &la.att_sel } else { &la.att };
            let (a, b) = gb.split_at_mut(5);
            linear_backward(&gr.dy, att, rr, t(4), e, &mut a[4], &mut b[0], Some((&mut gr.datt, false)));
        }
        if last {
            // back to every token's row: the others' gradients are 0
            scatter_state_rows(&gr.datt, e, steps, &mut gr.dh);
            std::mem::swap(&mut gr.datt, &mut gr.dh);
            scatter_state_rows(&gr.dx, e, steps, &mut gr.dh);
            std::mem::swap(&mut gr.dx, &mut gr.dh);
        }
        gr.dqkv.clear();
        gr.dqkv.resize(rows * 3 * e, 0.0);
        gr.ds.resize(n * n, 0.0);
        gr.dpd.resize(n * n, 0.0);
        let attn_mask = &acts.masks.attn[i];
        let keep_scale = (1.0 / (1.0 - rates.block)) as f32;
        for w in 0..nb {
            let qkv = &la.qkv[w * n * 3 * e..(w + 1) * n * 3 * e];
            let dqkv = &mut gr.dqkv[w * n * 3 * e..(w + 1) * n * 3 * e];
            for hh in 0..heads {
                let off = (w * heads + hh) * n * n;
                let view = |o: usize| Mat { data: &qkv[o + hh * hd..], rows: n, cols: hd, rs: 3 * e, cs: 1 };
                let d_o = Mat { data: &gr.datt[w * n * e + hh * hd..], rows: n, cols: hd, rs: e, cs: 1 };
                // dPd = dO Vᵀ; dV = Pdᵀ dO
                matmul(&mut gr.dpd, n, d_o, view(2 * e).t(), false);
                let pd = Mat::row_major(&la.pd[off..off + n * n], n, n);
                matmul(&mut dqkv[2 * e + hh * hd..], 3 * e, pd.t(), d_o, false);
                // dS = P ⊙ (dP - Σ dP ⊙ P), zero where the score was replaced, over √d
                let pw = &la.p[off..off + n * n];
                for qi in 0..n {
                    let r = qi * n..(qi + 1) * n;
                    let (dp, prow, ds) = (&mut gr.dpd[r.clone()], &pw[r.clone()], &mut gr.ds[r.clone()]);
                    if !attn_mask.is_empty() {
                        let m = &attn_mask[off + qi * n..off + (qi + 1) * n];
                        dp.iter_mut().zip(m).for_each(|(d, m)| *d *= m * keep_scale);
                    }
                    let dot: f32 = dp.iter().zip(prow).map(|(d, p)| d * p).sum();
                    for kj in 0..n {
                        ds[kj] = if kj > qi { 0.0 } else { prow[kj] * (dp[kj] - dot) * inv_sqrt };
                    }
                }
                let ds = Mat::row_major(&gr.ds, n, n);
                matmul(&mut dqkv[hh * hd..], 3 * e, ds, view(e), false);
                matmul(&mut dqkv[e + hh * hd..], 3 * e, ds.t(), view(0), false);
            }
        }
        {
            let (a, b) = gb.split_at_mut(3);
            linear_backward(&gr.dqkv, &la.h1, rows, t(2), e, &mut a[2], &mut b[0], Some((&mut gr.dh, false)));
        }
        {
            let (a, b) = gb.split_at_mut(1);
            layer_norm_backward(&gr.dh, &la.ln1_hat, &la.ln1_rstd, t(0), &mut a[0], &mut b[0], &mut gr.dx);
        }
    }
    // embeddings: dx is the gradient of the embedding dropout's output
    drop_in_place(&mut gr.dx, &acts.masks.embd, rates.embd);
    gr.dy.clear();
    gr.dy.resize(rows * e, 0.0);
    {
        let (a, b) = gw[7..9].split_at_mut(1);
        layer_norm_backward(&gr.dx, &acts.emb_hat, &acts.emb_rstd, &p.t[7], &mut a[0], &mut b[0], &mut gr.dy);
    }
    gr.dhs.resize(steps * e, 0.0);
    gr.dh.resize(steps * e, 0.0);
    for j in 0..steps {
        let ts = x.timesteps[st0 + j] as usize;
        let rtg = x.returns_to_go[st0 + j];
        let tok = &gr.dy[3 * j * e..(3 * j + 3) * e];
        let (dr, rest) = tok.split_at(e);
        let (ds, da) = rest.split_at(e);
        gr.dhs[j * e..(j + 1) * e].copy_from_slice(ds);
        gr.dh[j * e..(j + 1) * e].copy_from_slice(da);
        for c in 0..e {
            gw[0][ts * e + c] += dr[c] + ds[c] + da[c];
            gw[1][c] += dr[c] * rtg;
            gw[2][c] += dr[c];
        }
    }
    {
        let (a, b) = gw[3..5].split_at_mut(1);
        linear_backward(
            &gr.dhs,
            &x.states[st0 * s_dim..st1 * s_dim],
            steps,
            &p.t[3],
            s_dim,
            &mut a[0],
            &mut b[0],
            None,
        );
    }
    {
        let (a, b) = gw[5..7].split_at_mut(1);
        linear_backward(
            &gr.dh,
            &x.actions[st0 * a_dim..st1 * a_dim],
            steps,
            &p.t[5],
            a_dim,
            &mut a[0],
            &mut b[0],
            None,
        );
    }
    loss
}

impl Workspace {
    fn blocks(&mut self, b: usize) -> &mut [BlockWs] {
        let count = b.div_ceil(BLOCK);
        self.blocks.resize_with(count, BlockWs::default);
        &mut self.blocks[..count]
    }

    /// The gradients of the masked action loss on `x` under `dropout` into `grads`, and the
    /// loss (`mean (pred - a)²` over the real steps and action dimensions).
    pub fn gradients(&mut self, p: &Gpt, dims: &Dims, x: &Windows<'_>, dropout: Dropout<'_>, grads: &mut Gpt) -> f64 {
        let count = x.mask.iter().sum::<f32>() * dims.act as f32;
        let rates = dropout.rates();
        let b = x.b;
        let losses: Vec<f64> = self
            .blocks(b)
            .par_iter_mut()
            .enumerate()
            .map(|(i, ws)| {
                let (w0, nb) = (i * BLOCK, BLOCK.min(b - i * BLOCK));
                crate::nets::host::flush_subnormals(|| {
                    forward(p, dims, x, w0, nb, dropout, &mut ws.acts);
                    backward(p, dims, x, w0, nb, count.max(1.0), rates, &ws.acts, &mut ws.grads)
                })
            })
            .collect();
        let blocks = &self.blocks[..b.div_ceil(BLOCK)];
        grads.t.par_iter_mut().enumerate().for_each(|(ti, dst)| {
            dst.copy_from_slice(&blocks[0].grads.g.as_ref().expect("a block's gradients").t[ti]);
            for ws in &blocks[1..] {
                let src = &ws.grads.g.as_ref().expect("a block's gradients").t[ti];
                dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
            }
        });
        losses.iter().sum::<f64>() / f64::from(count.max(1.0))
    }

    /// The predicted action of each window's last step (no dropout): `b x act`.
    pub fn last_actions(&mut self, p: &Gpt, dims: &Dims, x: &Windows<'_>) -> Vec<f32> {
        let (b, k, a) = (x.b, x.k, dims.act);
        let preds: Vec<Vec<f32>> = self
            .blocks(b)
            .par_iter_mut()
            .enumerate()
            .map(|(i, ws)| {
                let (w0, nb) = (i * BLOCK, BLOCK.min(b - i * BLOCK));
                forward(p, dims, x, w0, nb, Dropout::Off, &mut ws.acts);
                (0..nb).flat_map(|w| ws.acts.pred[((w + 1) * k - 1) * a..(w + 1) * k * a].to_vec()).collect()
            })
            .collect();
        preds.concat()
    }
}
