//! A network kind as the learners' shared parts see it ([`Network`]: TD3+BC's and BC's
//! [`Mlp`], ReBRAC's deeper LayerNorm MLP), and the export, import and acting that every
//! learner built of such networks shares.

use crate::error::Result;
use crate::learner::LearnerCore;
use crate::nets::adam::Params;
use crate::nets::host::NamedArray;
use crate::nets::input::act_input;
use crate::nets::mlp::Mlp;

/// A network whose parameters, gradients and Adam moments are values of one type.
pub(crate) trait Network: Params + Clone + Send + Sync + Sized {
    /// Zeros of this network's shape.
    fn zeros_like(&self) -> Self;
    /// Appends its tensors as `NAME.L.KIND` (weights in PyTorch's layout, `out x in`).
    fn export(&self, name: &str, out: &mut Vec<NamedArray>);
    /// A network of this one's shape read from `arrays` (as written by [`Network::export`]).
    fn import(&self, name: &str, arrays: &[NamedArray]) -> Result<Self>;
    /// `tanh` of its output for normalised observations `x` (`rows x input`).
    fn act(&self, x: &[f32]) -> Vec<f32>;
}

impl Network for Mlp {
    fn zeros_like(&self) -> Self {
        Mlp::zeros_like(self)
    }
    fn export(&self, name: &str, out: &mut Vec<NamedArray>) {
        Mlp::export(self, name, out)
    }
    fn import(&self, name: &str, arrays: &[NamedArray]) -> Result<Self> {
        Mlp::import(self, name, arrays)
    }
    fn act(&self, x: &[f32]) -> Vec<f32> {
        Mlp::act(self, x)
    }
}

/// Every network of `groups` (`(prefix, networks)`, the `k`-th network of a group named
/// `{prefix}{names[k]}`), in order: the learner's tensors for a checkpoint.
pub(crate) fn export_groups<N: Network>(groups: &[(&str, &[N])], names: &[&str]) -> Vec<NamedArray> {
    let mut out = Vec::new();
    for (prefix, group) in groups {
        for (net, name) in group.iter().zip(names) {
            net.export(&format!("{prefix}{name}"), &mut out);
        }
    }
    out
}

/// The networks of `group` read from `arrays` as `{prefix}{names[k]}`, each of its shape there.
pub(crate) fn import_group<N: Network, const K: usize>(
    prefix: &str,
    group: &[N; K],
    names: [&str; K],
    arrays: &[NamedArray],
) -> Result<[N; K]> {
    let read: [Result<N>; K] = std::array::from_fn(|k| group[k].import(&format!("{prefix}{}", names[k]), arrays));
    let mut nets = Vec::with_capacity(K);
    for net in read {
        nets.push(net?);
    }
    Ok(nets.try_into().unwrap_or_else(|_| unreachable!("K networks read")))
}

/// The deterministic actions of `actor` in `[-1, 1]` for raw observations (row-major), after
/// `core`'s width check and normalisation.
pub(crate) fn act<N: Network>(actor: &N, core: &LearnerCore, observations: &[f64]) -> Result<Vec<f64>> {
    let x = act_input(&core.obs_norm, observations, core.obs_dim)?;
    Ok(actor.act(&x).into_iter().map(f64::from).collect())
}
