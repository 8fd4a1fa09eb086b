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

pub use backend::MAX_KDTREE_WIDTH;
pub use config::{KeyMode, Metric, SeaboConfig, SearchBackend};
pub use error::{Result, SeaboError};
pub use index::ExpertIndex;
pub use keys::{build_keys, key_width, Transitions};
