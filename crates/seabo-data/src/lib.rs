//! # seabo-data
//!
//! Offline RL datasets for SEABO: read Minari datasets in all three storage formats (`hdf5`,
//! `arrow`, `parquet`, behind one [`storage::Storage`] interface and a [`registry`]) and D4RL
//! HDF5 files, choose expert episodes, label rewards through one relabel pipeline
//! ([`relabel`]: the [`seabo_core`] labellers, or a trained one plugged in through
//! [`LabellerTrainer`]), and write new Minari datasets that Minari's own loader opens,
//! atomically (a hidden temporary folder next to the target, renamed when complete).
//! `annotate` and `convert` stream datasets through in chunks of bounded size ([`stream`]).
//!
//! Observations may be a float Box or a Dict / Tuple space (nested) of float Boxes
//! ([`space::Space`]); episodes hold them flattened in `gymnasium.spaces.flatten` order, and
//! [`space::KeyLeaves`] picks the leaves of SEABO's key. Actions are a float Box. Other spaces
//! give [`DataError::Unsupported`].

pub mod annotate;
pub mod atomic;
pub mod d4rl;
pub mod env;
pub mod error;
pub mod expert;
pub mod json;
pub mod load;
pub mod minari_arrow;
pub mod minari_hdf5;
pub mod model;
pub mod progress;
pub mod registry;
pub mod relabel;
pub mod space;
pub mod stats;
pub mod storage;
pub mod store;
pub mod stream;

pub use annotate::{
    annotate, annotate_in_chunks, convert, convert_in_chunks, AnnotateOptions, AnnotateReport, ConvertOptions,
    ConvertReport,
};
pub use d4rl::D4rlOptions;
pub use env::{env_id_of, recorded_env_spec};
pub use error::{DataError, Result};
pub use expert::{ExpertRule, ExpertSelect, ExpertSpec};
pub use load::{load, load_source, write_dataset};
pub use model::{transitions_of, Dataset, Episode, ForeignInfo, Format, InfoData, InfoNode};
pub use progress::Progress;
pub use registry::storage;
pub use relabel::{
    choose_demonstrations, DatasetLabels, ExpertInfo, LabelSource, LabellerSpec, LabellerTrainer, PreparedLabelling,
};
pub use space::{BoxSpace, DType, KeyColumns, KeyLeaves, Leaf, Space, SpaceNode};
pub use storage::Storage;
pub use store::{datasets_root, resolve, Source};
pub use stream::{DatasetReader, DatasetWriter, WriteOptions, CHUNK_BYTES};
