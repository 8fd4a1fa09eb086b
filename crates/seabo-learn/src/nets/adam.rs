//! Adam (PyTorch's rule) and the Polyak update of target networks, in one parallel pass over
//! the tensors of networks ([`Params`]: the [`Mlp`] of TD3+BC and BC, ReBRAC's deeper one; or
//! [`TensorJob`]s: IQL's stacked networks), for every learner.

use rayon::prelude::*;

use crate::nets::host::{adam_fused, flush_subnormals};
use crate::nets::mlp::Mlp;

/// Checks Adam's hyper-parameters, naming the first one out of range.
pub(crate) fn check_adam(beta1: f64, beta2: f64, eps: f64) -> std::result::Result<(), String> {
    if !(0.0..1.0).contains(&beta1) {
        return Err(format!("adam_beta1 must be in [0, 1), got {beta1}"));
    }
    if !(0.0..1.0).contains(&beta2) {
        return Err(format!("adam_beta2 must be in [0, 1), got {beta2}"));
    }
    if !(eps > 0.0 && eps.is_finite()) {
        return Err(format!("adam_eps must be finite and > 0, got {eps}"));
    }
    Ok(())
}

/// A network's parameter tensors, in a fixed order (its gradients and Adam moments are
/// networks of the same shape).
pub(crate) trait Params {
    fn tensors(&self) -> Vec<&[f32]>;
    fn tensors_mut(&mut self) -> Vec<&mut [f32]>;
}

impl Params for Mlp {
    fn tensors(&self) -> Vec<&[f32]> {
        self.view().to_vec()
    }
    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.view_mut().into_iter().collect()
    }
}

/// When a target network takes its Polyak step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Polyak {
    /// Towards the parameters after this Adam step (TD3+BC's order).
    After,
    /// Towards the parameters before it (ReBRAC's actor target: `optax.incremental_update` of
    /// the pre-update parameters).
    Before,
}

/// One network's Adam step and, with `target`, the Polyak update of its target.
pub(crate) struct AdamJob<'a, N: Params> {
    pub p: &'a mut N,
    pub g: &'a N,
    pub m: &'a mut N,
    pub v: &'a mut N,
    pub target: Option<(&'a mut N, Polyak)>,
    pub lr: f64,
    /// The optimiser's step count (from 1).
    pub step: u64,
}

/// Adam hyper-parameters and the Polyak rate.
#[derive(Clone, Copy)]
pub(crate) struct AdamRule {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub tau: f64,
}

/// One network's Adam step as its tensors: per tensor the parameters, the gradient, the two
/// moments and the target's tensor (if it has one), for networks that are not one [`Params`]
/// value (IQL's, blocks of stacked tensors).
pub(crate) struct TensorJob<'a> {
    pub tensors: Vec<(&'a mut [f32], &'a [f32], &'a mut [f32], &'a mut [f32], Option<&'a mut [f32]>)>,
    pub order: Polyak,
    pub lr: f64,
    /// The optimiser's step count (from 1).
    pub step: u64,
}

impl<'a, N: Params> From<AdamJob<'a, N>> for TensorJob<'a> {
    fn from(job: AdamJob<'a, N>) -> Self {
        let AdamJob { p, g, m, v, target, lr, step } = job;
        let order = target.as_ref().map_or(Polyak::After, |t| t.1);
        let mut targets = target.map(|t| t.0.tensors_mut().into_iter());
        let tensors = p.tensors_mut().into_iter().zip(g.tensors()).zip(m.tensors_mut()).zip(v.tensors_mut());
        let tensors = tensors.map(|(((p, g), m), v)| (p, g, m, v, targets.as_mut().and_then(|t| t.next()))).collect();
        Self { tensors, order, lr, step }
    }
}

/// Runs `jobs` in one parallel pass over pieces of every tensor.
pub(crate) fn adam_polyak<N: Params>(jobs: Vec<AdamJob<N>>, rule: AdamRule) {
    adam_polyak_tensors(jobs.into_iter().map(TensorJob::from).collect(), rule)
}

/// [`adam_polyak`] of jobs given as tensors.
pub(crate) fn adam_polyak_tensors(jobs: Vec<TensorJob>, rule: AdamRule) {
    /// Elements per parallel task.
    const PIECE: usize = 1 << 14;
    let mut pieces = Vec::new();
    for TensorJob { tensors, order, lr, step } in jobs {
        for (p, g, m, v, target) in tensors {
            let mut t = target.map(|t| t.chunks_mut(PIECE));
            let split = p.chunks_mut(PIECE).zip(g.chunks(PIECE)).zip(m.chunks_mut(PIECE)).zip(v.chunks_mut(PIECE));
            for (((p, g), m), v) in split {
                pieces.push((p, g, m, v, t.as_mut().and_then(|t| t.next()), lr, step, order));
            }
        }
    }
    pieces.into_par_iter().for_each(|(p, g, m, v, target, lr, step, order)| {
        flush_subnormals(|| adam_piece(p, g, m, v, target.map(|t| (t, order)), lr, step, rule));
    });
}

/// One piece of [`adam_polyak`] (compiled for AVX2 too, chosen at run time; the same
/// operations in the same order, so the same results).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn adam_piece(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    target: Option<(&mut [f32], Polyak)>,
    lr: f64,
    step: u64,
    rule: AdamRule,
) {
    let tau = rule.tau as f32;
    let polyak = |t: &mut [f32], p: &[f32]| t.iter_mut().zip(p).for_each(|(t, p)| *t = *t * (1.0 - tau) + *p * tau);
    match target {
        Some((t, Polyak::Before)) => {
            polyak(t, p);
            adam_fused(p, g, m, v, &[lr], p.len(), step, rule.beta1, rule.beta2, rule.eps);
        }
        target => {
            adam_fused(p, g, m, v, &[lr], p.len(), step, rule.beta1, rule.beta2, rule.eps);
            if let Some((t, _)) = target {
                polyak(t, p);
            }
        }
    }
}
