//! Building blocks shared by every learner, below them all (they import no learner): host
//! matrices and MLP passes ([`host`], and the fused bias-ReLU passes of `passes`), one MLP
//! with its PyTorch-layout export (`mlp`), the deeper ReLU MLP of ReBRAC and CQL with optional
//! LayerNorm (`deep_mlp`), a network kind's export, import and acting
//! (`network`), Adam and Polyak (`adam`), the target policy
//! smoothing noise (`noise`), the deterministic `tanh` actor's gradient (`actor`), burn helpers
//! (`burn`), and the checks and normalisation of a learner's inputs (`input`).

pub(crate) mod actor;
pub(crate) mod adam;
#[cfg(feature = "burn-reference")]
pub(crate) mod burn;
pub(crate) mod deep_mlp;
pub mod host;
pub(crate) mod input;
pub(crate) mod mlp;
pub(crate) mod network;
pub(crate) mod noise;
pub(crate) mod passes;
#[cfg(test)]
pub(crate) mod testing;

pub use host::{adam_fused, cosine_lr, Batch, NamedArray, ObsNorm};
