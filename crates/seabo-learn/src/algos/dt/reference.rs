//! The Decision Transformer's gradients by burn's autodiff: the reference the hand-written
//! ones are checked against, and the `burn`, `wgpu` and `cuda` backends. The model is written
//! as the authors' PyTorch modules compute it (see [`super::gpt`]): the tokens' embeddings,
//! `embed_ln`, the blocks' LayerNorms, causal attention (future scores replaced by -1e4, padded
//! keys' lowered by 1e4), MLPs and residual dropout, `ln_f` and the `tanh` action head.

use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::config::Activation;
use super::gpt::{Dims, Gpt, Masks, Rates, Windows};
use crate::error::Result;
use crate::nets::burn::{grads_into, internal};

/// Layer `i`'s keep-mask of a site (`None`: no dropout there).
fn site(v: Option<&Vec<Vec<f32>>>, i: usize) -> Option<&Vec<f32>> {
    v.and_then(|v| v.get(i)).filter(|m| !m.is_empty())
}

/// The masked action loss of `x` and the gradients of every tensor of `p` (dropout by
/// `masks`, 0/1 keep-masks of every site of a non-zero rate, `None` for none).
pub(crate) fn gradients(
    dims: &Dims,
    dev: &Device,
    p: &Gpt,
    x: &Windows<'_>,
    masks: Option<&Masks>,
    rates: Rates,
) -> Result<(Gpt, f64)> {
    let (b, k, e, heads) = (x.b, x.k, dims.embed, dims.heads);
    let (n, steps, hd) = (3 * k, b * k, e / heads);
    let shapes = dims.tensors();
    let tracked: Vec<Tensor<2>> =
        p.t.iter()
            .zip(&shapes)
            .map(|(v, (_, s))| {
                let shape = if s.len() == 2 { [s[0], s[1]] } else { [1, s[0]] };
                Tensor::<2>::from_data(TensorData::new(v.clone(), shape), dev).autodiff().require_grad()
            })
            .collect();
    let t = |i: usize| tracked[i].clone();
    let constant = |v: Vec<f32>, shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, shape), dev).autodiff();
    let mat = |v: &[f32], rows: usize, cols: usize| {
        Tensor::<2>::from_data(TensorData::new(v.to_vec(), [rows, cols]), dev).autodiff()
    };
    let linear = |h: Tensor<2>, w: usize| h.matmul(t(w).transpose()) + t(w + 1);
    let layer_norm3 = |h: Tensor<3>, w: usize, eps: f64| {
        let mean = h.clone().mean_dim(2);
        let c = h - mean;
        let var = (c.clone() * c.clone()).mean_dim(2);
        let g = t(w).reshape([1, 1, e]);
        let beta = t(w + 1).reshape([1, 1, e]);
        c / var.add_scalar(eps).sqrt() * g + beta
    };
    let dropped = |h: Tensor<3>, mask: Option<&Vec<f32>>, p: f64| match mask {
        Some(m) if p > 0.0 && !m.is_empty() => h * constant(m.clone(), [b, n, e]).mul_scalar(1.0 / (1.0 - p)),
        _ => h,
    };

    // the tokens
    let ts: Vec<i64> = x.timesteps.iter().map(|&v| i64::from(v)).collect();
    let index = Tensor::<1, Int>::from_data(TensorData::new(ts, [steps]), dev).autodiff();
    let time = t(0).select(0, index);
    let r = mat(x.returns_to_go, steps, 1).matmul(t(1).transpose()) + t(2) + time.clone();
    let s = linear(mat(x.states, steps, dims.obs), 3) + time.clone();
    let a = linear(mat(x.actions, steps, dims.act), 5) + time;
    let tokens: Tensor<3> = Tensor::stack(vec![r, s, a], 1);
    let mut h = layer_norm3(tokens.reshape([b, n, e]), 7, 1e-5);
    h = dropped(h, masks.map(|m| &m.embd), rates.embd);

    // the attention's additive constants and the causal keep-mask, [b, n, n]
    let (mut keep, mut add) = (vec![0.0f32; b * n * n], vec![0.0f32; b * n * n]);
    for w in 0..b {
        for qi in 0..n {
            for kj in 0..n {
                let i = (w * n + qi) * n + kj;
                keep[i] = if kj <= qi { 1.0 } else { 0.0 };
                add[i] = if kj <= qi { 0.0 } else { -1e4 } + if x.mask[w * k + kj / 3] > 0.0 { 0.0 } else { -1e4 };
            }
        }
    }
    let (keep, add) = (constant(keep, [b, n, n]), constant(add, [b, n, n]));
    let eps = dims.ln_eps as f64;
    for i in 0..dims.layers {
        let base = 9 + 12 * i;
        let ln1 = layer_norm3(h.clone(), base, eps);
        let qkv = linear(ln1.reshape([b * n, e]), base + 2).reshape([b, n, 3 * e]);
        let mut outs = Vec::with_capacity(heads);
        for hh in 0..heads {
            let q = qkv.clone().narrow(2, hh * hd, hd);
            let kk = qkv.clone().narrow(2, e + hh * hd, hd);
            let v = qkv.clone().narrow(2, 2 * e + hh * hd, hd);
            let scores = q.matmul(kk.swap_dims(1, 2)).div_scalar((hd as f64).sqrt());
            let mut w = softmax(scores * keep.clone() + add.clone(), 2);
            if let (Some(m), true) = (site(masks.map(|m| &m.attn), i), rates.block > 0.0) {
                let per = n * n;
                let head: Vec<f32> =
                    (0..b).flat_map(|wi| m[(wi * heads + hh) * per..(wi * heads + hh + 1) * per].to_vec()).collect();
                w = w * constant(head, [b, n, n]).mul_scalar(1.0 / (1.0 - rates.block));
            }
            outs.push(w.matmul(v));
        }
        let att = Tensor::cat(outs, 2);
        let y = linear(att.reshape([b * n, e]), base + 4).reshape([b, n, e]);
        let y = dropped(y, site(masks.map(|m| &m.attn_resid), i), rates.block);
        h = h + y;
        let ln2 = layer_norm3(h.clone(), base + 6, eps);
        let pre = linear(ln2.reshape([b * n, e]), base + 8);
        let f = match dims.activation {
            Activation::Relu => relu(pre),
            Activation::GeluNew => {
                let c = (2.0 / std::f64::consts::PI).sqrt();
                let inner = (pre.clone() + pre.clone().powi_scalar(3).mul_scalar(0.044715)).mul_scalar(c);
                pre.mul_scalar(0.5) * inner.tanh().add_scalar(1.0)
            }
        };
        let y = linear(f, base + 10).reshape([b, n, e]);
        let y = dropped(y, site(masks.map(|m| &m.mlp_resid), i), rates.block);
        h = h + y;
    }
    let head = 9 + 12 * dims.layers;
    let hf = layer_norm3(h, head, eps);
    let hs = hf.reshape([steps, 3, e]).narrow(1, 1, 1).reshape([steps, e]);
    let pred = linear(hs, head + 2).tanh();
    let diff = pred - mat(x.actions, steps, dims.act);
    let count = x.mask.iter().sum::<f32>() * dims.act as f32;
    let loss = (diff.clone() * diff * mat(x.mask, steps, 1)).sum().div_scalar(f64::from(count.max(1.0)));
    let value =
        loss.clone().detach().inner().into_data().try_to_vec::<f32>().map_err(|e| internal(format!("{e:?}")))?[0];
    let mut grads = loss.backward();
    let mut g = Gpt::zeros(dims);
    grads_into(&tracked, &mut grads, &mut g.t)?;
    Ok((g, f64::from(value)))
}
