//! # seabo-core
//!
//! The SEABO reward kernel (Lyu et al., ICLR 2024, "A Simple Search-Based Method for Offline
//! Imitation Learning"): every unlabeled transition gets the reward
//! `alpha * exp(-beta * d / |A|) - bias * alpha`, where `d` is the distance from its key
//! `(s, a, s')` to the `k`-th nearest key of the expert's transitions.
//!
//! No I/O: build an [`ExpertIndex`] from expert keys or [`Transitions`], then query it with
//! batches of any size (rayon-parallel, the index is reused across batches).
//!
//! ```
//! use seabo_core::{ExpertIndex, SeaboConfig, Transitions};
//! let expert = Transitions { observations: &[0.0, 0.0], actions: &[0.5, 0.0, 0.0],
//!     next_observations: &[1.0, 0.0], obs_dim: 2, action_dim: 3 };
//! let index = ExpertIndex::from_transitions(&expert, SeaboConfig::default()).unwrap();
//! let r = index.rewards_for_transitions(&expert).unwrap();
//! assert_eq!(r, vec![1.0]);
//! ```

mod backend;
pub mod config;
pub mod error;
mod index;
pub mod keys;
pub mod labeller;
pub mod options;

pub use backend::MAX_KDTREE_WIDTH;
pub use config::{KeyMode, Metric, SeaboConfig, SearchBackend};
pub use error::{Result, SeaboError};
pub use index::ExpertIndex;
pub use keys::{build_keys, key_width, Transitions};
pub use labeller::{Episodes, Labeller, LabellerAbout, LabellerConfig, LabellerKind};
pub use options::{OptionKind, OptionSpec, ValueType};

/// The widest instruction set the kernels dispatch to at run time on this CPU: `"avx512"`
/// (AVX-512 F/VL/BW with AVX2 and FMA: the brute-force screens and the GEMM microkernels),
/// `"avx2"` (AVX2, FMA and POPCNT: those and the `pca` screen), or `"portable"`. Results are
/// the same on every path up to float rounding; recorded with runs so that machines can be
/// told apart.
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512vl") && has!("avx512bw") {
            return "avx512";
        }
        if avx2 && has!("popcnt") {
            return "avx2";
        }
    }
    "portable"
}
