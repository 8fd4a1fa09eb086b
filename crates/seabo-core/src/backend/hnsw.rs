//! The approximate `hnsw` backend: a Hierarchical Navigable Small World graph (Malkov &
//! Yashunin) over the expert keys, for experts too large for exact search (a whole expert
//! dataset, 1M transitions). Opt-in by name only; `auto` never picks it.
//!
//! The graph is the `hnsw_rs` crate's. Candidates compared before choosing it:
//! - `hnsw_rs` (jean-pierreBoth/hnswlib-rs): pure Rust, released regularly (0.3.x), parallel
//!   insertion on rayon (the pool seabo already uses), M / efConstruction / efSearch all set at
//!   run time, L1 and L2 distances built in, and its dependencies were already in seabo's lock
//!   file except three small ones. Chosen.
//! - `usearch` (unum-cloud): fast and very actively released, but a C++ core built through
//!   `cxx` plus a C SIMD library: a C++ toolchain in every build (wheels included), and build
//!   time on top of the Rust workspace.
//! - `instant-distance`: pure Rust and minimal, but its last release is from 2023 and M is fixed
//!   at compile time (32), so it cannot be matched to faiss `IndexHNSWFlat(d, M)`.
//!
//! The graph searches in f32 and returns `max(ef_search, k)` candidates; their distances are then
//! recomputed exactly in f64 on the prepared keys, and the k-th smallest of those is the answer.
//! So each reported distance is the exact distance to a real expert key: never below the true
//! k-th nearest distance, equal to it whenever the graph found the true neighbours (recall).

use hnsw_rs::anndists::dist::{DistL1, DistL2};
use hnsw_rs::hnsw::Hnsw as Graph;

use super::kth::KSmallest;
use super::{exact, finish, Prepared, Search, Space};
use crate::config::Metric;
use crate::error::{Result, SeaboError};

/// Graph parameters (the config's `hnsw_*` fields).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Params {
    pub(crate) m: usize,
    pub(crate) ef_construction: usize,
    pub(crate) ef_search: usize,
}

enum Index {
    L2(Graph<'static, f32, DistL2>),
    L1(Graph<'static, f32, DistL1>),
}

pub(crate) struct Hnsw {
    index: Index,
    expert: Prepared<'static>,
    metric: Metric,
    ef_search: usize,
}

/// Layers of the graph (hnsw_rs caps it at 16; 1M keys with M = 16 reach about 5).
const MAX_LAYER: usize = 16;

/// `x` in f32, finite: a value past f32::MAX would become inf, and inf - inf a NaN distance,
/// on which hnsw_rs panics.
fn to_f32(x: f64) -> f32 {
    (x as f32).clamp(-f32::MAX, f32::MAX)
}

impl Hnsw {
    pub(crate) fn new(expert: Prepared<'static>, params: Params) -> Result<Self> {
        if !(2..=256).contains(&params.m) {
            return Err(SeaboError::InvalidConfig(format!("hnsw_m must be between 2 and 256, got {}", params.m)));
        }
        let len = expert.len();
        let rows32: Vec<Vec<f32>> = (0..len).map(|i| expert.row(i).iter().map(|&x| to_f32(x)).collect()).collect();
        let data: Vec<(&[f32], usize)> = rows32.iter().enumerate().map(|(i, r)| (r.as_slice(), i)).collect();
        let ef_c = params.ef_construction.max(1);
        let index = match expert.space() {
            Space::SquaredL2 => {
                let mut g = Graph::new(params.m, len, MAX_LAYER, ef_c, DistL2 {});
                g.parallel_insert_slice(&data);
                g.set_searching_mode(true);
                Index::L2(g)
            }
            Space::L1 => {
                let mut g = Graph::new(params.m, len, MAX_LAYER, ef_c, DistL1 {});
                g.parallel_insert_slice(&data);
                g.set_searching_mode(true);
                Index::L1(g)
            }
        };
        let metric = expert.metric;
        Ok(Self { index, expert, metric, ef_search: params.ef_search.max(1) })
    }
}

impl Search for Hnsw {
    fn kth(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        let space = queries.space();
        let want = self.ef_search.max(k);
        let mut q32 = Vec::with_capacity(queries.width);
        let mut best = KSmallest::new(k);
        for (i, o) in out.iter_mut().enumerate() {
            let q = queries.row(i);
            q32.clear();
            q32.extend(q.iter().map(|&x| to_f32(x)));
            let found = match &self.index {
                Index::L2(g) => g.search(&q32, want, want),
                Index::L1(g) => g.search(&q32, want, want),
            };
            best.clear();
            for n in &found {
                best.push(exact(space, q, self.expert.row(n.d_id)));
            }
            if found.len() < k {
                // the graph returned fewer candidates than k (tiny experts): scan them all
                best.clear();
                (0..self.expert.len()).for_each(|j| best.push(exact(space, q, self.expert.row(j))));
            }
            *o = finish(self.metric, best.bound());
        }
    }
}
