//! [`ExpertIndex`]: built once from the expert's keys, queried batch after batch.

use rayon::prelude::*;

use crate::backend::{self, Prepared, Search};
use crate::config::{KeyMode, SeaboConfig, SearchBackend};
use crate::error::{Result, SeaboError};
use crate::keys::{append_keys, build_keys, key_source, key_width, Transitions};

/// The expert's keys behind a nearest-neighbour backend (exact unless `hnsw` is named), plus the squashing config.
///
/// ```
/// use seabo_core::{ExpertIndex, SeaboConfig};
/// // two expert keys of width 2, action dimension 1
/// let index = ExpertIndex::new(&[0.0, 0.0, 3.0, 4.0], 2, 1, SeaboConfig::default()).unwrap();
/// let r = index.rewards(&[3.0, 4.0, 0.0, 1.0]).unwrap();
/// assert!((r[0] - 1.0).abs() < 1e-12);                 // on an expert key: reward alpha
/// assert!((r[1] - (-0.5f64).exp()).abs() < 1e-12);     // distance 1: exp(-beta * 1 / |A|)
/// ```
pub struct ExpertIndex {
    config: SeaboConfig,
    width: usize,
    action_dim: usize,
    len: usize,
    search: Box<dyn Search>,
    backend: SearchBackend,
}

impl std::fmt::Debug for ExpertIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExpertIndex")
            .field("len", &self.len)
            .field("width", &self.width)
            .field("action_dim", &self.action_dim)
            .field("backend", &self.backend)
            .field("config", &self.config)
            .finish()
    }
}

/// Queries per rayon task: large enough to amortise scheduling, small enough to balance 2..64 cores.
/// A batch of at most this many queries runs on the calling thread (no hand-off to the pool).
const QUERY_CHUNK: usize = 2048;

/// The queries of a batch: a key matrix, or transitions whose keys are built per chunk.
#[derive(Clone, Copy)]
enum Queries<'a> {
    Keys(&'a [f64]),
    Transitions(Transitions<'a>),
}

impl ExpertIndex {
    /// Builds an index over `keys` (row-major, `width` columns). `action_dim` is `|A|` in the reward.
    ///
    /// Errors on an empty expert, `k` larger than the expert, non-finite values or an invalid config.
    pub fn new(keys: &[f64], width: usize, action_dim: usize, config: SeaboConfig) -> Result<Self> {
        config.validate()?;
        if width == 0 {
            return Err(SeaboError::Shape("expert keys have zero columns".into()));
        }
        if keys.len() % width != 0 {
            return Err(SeaboError::Shape(format!(
                "expert keys hold {} values, which is not a whole number of rows of width {width}",
                keys.len()
            )));
        }
        let len = keys.len() / width;
        if len == 0 {
            return Err(SeaboError::EmptyExpert);
        }
        if config.k > len {
            return Err(SeaboError::InvalidK { k: config.k, expert_len: len });
        }
        check_finite(keys, width, "expert keys")?;
        let prepared = Prepared::new(keys, width, config.metric, "expert keys")?;
        let (backend, search) = backend::build(&config, prepared)?;
        Ok(Self { config, width, action_dim, len, search, backend })
    }

    /// Builds the index from expert transitions, with keys laid out per `config.mode`.
    pub fn from_transitions(expert: &Transitions<'_>, config: SeaboConfig) -> Result<Self> {
        let keys = build_keys(config.mode, expert)?;
        let (mode, width) = (config.mode, key_width(config.mode, expert.obs_dim, expert.action_dim));
        Self::new(&keys, width, expert.action_dim, config).map_err(|e| e.about_transitions(mode, expert, true))
    }

    /// Distance from each query key (row-major, [`Self::width`] columns) to its `k`-th nearest expert key.
    pub fn distances(&self, queries: &[f64]) -> Result<Vec<f64>> {
        self.map_kth(Queries::Keys(queries), |d| d)
    }

    /// `f` of each query's k-th nearest distance. Chunks of queries are checked (their keys
    /// built, for transitions), searched and mapped in parallel: a serial check, key matrix or
    /// squash would cost a tenth of the search.
    fn map_kth(&self, queries: Queries<'_>, f: impl Fn(f64) -> f64 + Sync) -> Result<Vec<f64>> {
        let w = self.width;
        let n = match queries {
            Queries::Keys(keys) => self.check_shape(keys)?,
            Queries::Transitions(t) => self.check_transitions(&t)?,
        };
        let mut out = vec![0.0; n];
        let chunk = |(c, out): (usize, &mut [f64])| -> Result<()> {
            let start = c * QUERY_CHUNK;
            let mut built = Vec::new(); // the chunk's keys, for transitions
            let rows = match queries {
                Queries::Keys(keys) => &keys[start * w..(start + out.len()) * w],
                Queries::Transitions(t) => {
                    built.reserve_exact(out.len() * w);
                    append_keys(self.config.mode, &t, start..start + out.len(), &mut built);
                    &built[..]
                }
            };
            check_finite(rows, w, "query keys")
                .map_err(|e| match &queries {
                    Queries::Transitions(t) => e.about_transitions(self.config.mode, t, false),
                    Queries::Keys(_) => e,
                })
                .map_err(|e| e.offset_row(start))?;
            let prepared = Prepared::new(rows, w, self.config.metric, "query keys").map_err(|e| e.offset_row(start))?;
            self.search.kth(&prepared, self.config.k, out);
            out.iter_mut().for_each(|x| *x = f(*x));
            Ok(())
        };
        if n <= QUERY_CHUNK {
            chunk((0, &mut out))?;
        } else if out.par_chunks_mut(QUERY_CHUNK).enumerate().try_for_each(chunk).is_err() {
            // report the first bad row, as a serial pass would (parallel chunks fail in any order)
            out.chunks_mut(QUERY_CHUNK).enumerate().try_for_each(chunk)?;
        }
        Ok(out)
    }

    /// SEABO reward of each query key: `alpha * exp(-beta * d / |A|) - bias * alpha`.
    pub fn rewards(&self, queries: &[f64]) -> Result<Vec<f64>> {
        self.map_kth(Queries::Keys(queries), |d| self.config.squash(d, self.action_dim))
    }

    /// SEABO reward of one query key ([`Self::width`] values): the per-env-step path, which
    /// skips the batch machinery (and on the `pca` backend with k = 1 and AVX2 allocates
    /// nothing).
    pub fn reward_one(&self, key: &[f64]) -> Result<f64> {
        if key.len() != self.width {
            return Err(SeaboError::WidthMismatch { what: "query key", expected: self.width, found: key.len() });
        }
        check_finite(key, self.width, "query keys")?;
        let prepared = Prepared::new(key, self.width, self.config.metric, "query keys")?;
        let mut out = [0.0];
        self.search.kth(&prepared, self.config.k, &mut out);
        Ok(self.config.squash(out[0], self.action_dim))
    }

    /// SEABO reward of each transition, keys built per `config.mode`.
    pub fn rewards_for_transitions(&self, t: &Transitions<'_>) -> Result<Vec<f64>> {
        self.map_kth(Queries::Transitions(*t), |d| self.config.squash(d, self.action_dim))
    }

    /// [`Self::distances`] of transitions' keys, built chunk by chunk (no key matrix).
    pub fn distances_for_transitions(&self, t: &Transitions<'_>) -> Result<Vec<f64>> {
        self.map_kth(Queries::Transitions(*t), |d| d)
    }

    /// The number of query transitions, after checking their widths against the expert's.
    fn check_transitions(&self, t: &Transitions<'_>) -> Result<usize> {
        let width = key_width(self.config.mode, t.obs_dim, t.action_dim);
        if width != self.width {
            return Err(SeaboError::WidthMismatch {
                what: "query transitions' keys",
                expected: self.width,
                found: width,
            });
        }
        if t.action_dim != self.action_dim && self.config.mode != KeyMode::Ss {
            return Err(SeaboError::Shape(format!(
                "the expert's actions have {} columns but the queries' have {}",
                self.action_dim, t.action_dim
            )));
        }
        t.len(self.config.mode)
    }

    /// The config the index was built with.
    pub fn config(&self) -> &SeaboConfig {
        &self.config
    }
    /// Key width.
    pub fn width(&self) -> usize {
        self.width
    }
    /// `|A|`, the action dimension used by the squashing.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    /// Number of expert keys.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Always false: an index is never empty.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// The backend actually in use (never [`SearchBackend::Auto`]).
    pub fn backend(&self) -> SearchBackend {
        self.backend
    }

    fn check_shape(&self, queries: &[f64]) -> Result<usize> {
        if queries.len() % self.width != 0 {
            return Err(SeaboError::Shape(format!(
                "query keys hold {} values, which is not a whole number of rows of width {} (the expert's key width)",
                queries.len(),
                self.width
            )));
        }
        Ok(queries.len() / self.width)
    }
}

/// Errors on the first NaN or infinity, naming its position.
pub(crate) fn check_finite(data: &[f64], width: usize, what: &'static str) -> Result<()> {
    // a fold without early exit, per block, so that it vectorises
    if data.chunks(1024).all(|block| block.iter().fold(true, |ok, x| ok & x.is_finite())) {
        return Ok(());
    }
    let i = data.iter().position(|x| !x.is_finite()).expect("a non-finite value exists");
    Err(SeaboError::NonFinite { what, row: i / width, col: i % width, value: data[i] })
}

impl SeaboError {
    /// A non-finite value of a key built from `t`, restated about the array the caller passed
    /// (and its column) rather than a column of the key; other errors as they are.
    pub fn about_transitions(self, mode: KeyMode, t: &Transitions<'_>, expert: bool) -> Self {
        match self {
            SeaboError::NonFinite { row, col, value, .. } => {
                let (what, col) = key_source(mode, t, col, expert);
                SeaboError::NonFinite { what, row, col, value }
            }
            e => e,
        }
    }

    fn offset_row(self, start: usize) -> Self {
        match self {
            SeaboError::ZeroNorm { what, row } => SeaboError::ZeroNorm { what, row: row + start },
            SeaboError::NonFinite { what, row, col, value } => {
                SeaboError::NonFinite { what, row: row + start, col, value }
            }
            e => e,
        }
    }
}
