//! burn helpers of the reference gradients: an [`Mlp`]'s or a [`DeepMlp`]'s tensors, its
//! forward pass, its gradients back to the host.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Gradients, Tensor, TensorData};

use crate::error::{LearnError, Result};
use crate::nets::deep_mlp::{DeepMlp, LN_EPS};
use crate::nets::mlp::Mlp;
use crate::nets::network::Network;

/// A network's tensors on `dev`: `[w0 [in, h], b0 [1, h], w1, b1, w2 [h, out], b2 [1, out]]`.
pub(crate) fn burn_net(m: &Mlp, dev: &Device) -> [Tensor<2>; 6] {
    let shapes =
        [[m.input, m.hidden], [1, m.hidden], [m.hidden, m.hidden], [1, m.hidden], [m.hidden, m.output], [1, m.output]];
    std::array::from_fn(|i| Tensor::from_data(TensorData::new(m.t[i].clone(), shapes[i]), dev))
}

/// The MLP of [`burn_net`]'s tensors on `x`.
pub(crate) fn burn_mlp(p: &[Tensor<2>; 6], x: Tensor<2>) -> Tensor<2> {
    let h = relu(x.matmul(p[0].clone()) + p[1].clone());
    let h = relu(h.matmul(p[2].clone()) + p[3].clone());
    h.matmul(p[4].clone()) + p[5].clone()
}

/// An internal error (a bug), as a [`LearnError`].
pub(crate) fn internal(what: String) -> LearnError {
    LearnError::Config(format!("internal: {what}"))
}

/// The gradients of `tracked` (made from `like` by [`burn_net`]) out of `grads`.
pub(crate) fn burn_grads(tracked: &[Tensor<2>; 6], grads: &mut Gradients, like: &Mlp) -> Result<Mlp> {
    let mut g = like.zeros_like();
    grads_into(tracked, grads, &mut g.t)?;
    Ok(g)
}

/// The gradient of each tensor of `tracked` out of `grads`, into the matching tensor of `out`
/// (a network stored as a list of tensors, in the same order).
pub(crate) fn grads_into(tracked: &[Tensor<2>], grads: &mut Gradients, out: &mut [Vec<f32>]) -> Result<()> {
    for (i, (p, dst)) in tracked.iter().zip(out).enumerate() {
        let t = p.grad_remove(grads).ok_or_else(|| internal(format!("no gradient for tensor {i}")))?;
        *dst = t.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("gradient {i}: {e:?}")))?;
    }
    Ok(())
}

/// A 1-d tensor's values on the host.
pub(crate) fn to_host(t: Tensor<1>) -> Result<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("reading statistics: {e:?}")))
}

/// `v` as a `rows x cols` tensor on `dev`.
pub(crate) fn matrix(v: &[f32], rows: usize, cols: usize, dev: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), dev)
}

/// A [`DeepMlp`]'s tensors on `dev`, in the order of [`DeepMlp::t`], each 2-d (`[1, n]` for
/// vectors).
pub(crate) fn deep_tensors(m: &DeepMlp, dev: &Device) -> Vec<Tensor<2>> {
    m.t.iter().zip(m.shapes()).map(|(v, shape)| Tensor::from_data(TensorData::new(v.clone(), shape), dev)).collect()
}

/// The network of [`deep_tensors`] `p` (shaped as `like`) on `x`.
pub(crate) fn deep_apply(like: &DeepMlp, p: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
    let per = if like.layernorm { 4 } else { 2 };
    let mut h = x;
    for l in 0..like.depth {
        let t = &p[l * per..];
        h = relu(h.matmul(t[0].clone()) + t[1].clone());
        if like.layernorm {
            let mean = h.clone().mean_dim(1);
            let c = h - mean;
            let var = (c.clone() * c.clone()).mean_dim(1);
            h = c / var.add_scalar(LN_EPS).sqrt() * t[2].clone() + t[3].clone();
        }
    }
    let t = &p[like.depth * per..];
    h.matmul(t[0].clone()) + t[1].clone()
}

/// The gradients of `tracked` (made from `like` by [`deep_tensors`]) out of `grads`.
pub(crate) fn deep_gradients(tracked: &[Tensor<2>], grads: &mut Gradients, like: &DeepMlp) -> Result<DeepMlp> {
    let mut g = like.zeros_like();
    grads_into(tracked, grads, &mut g.t)?;
    Ok(g)
}
