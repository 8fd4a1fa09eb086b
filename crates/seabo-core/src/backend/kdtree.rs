//! The `kiddo` KD-tree backend.
//!
//! kiddo fixes the dimension at compile time. Keys of any runtime width are padded with zeros
//! to the next supported width (padding changes no distance), and one generic implementation
//! is instantiated for each supported width.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, Manhattan, SquaredEuclidean};

use super::{finish, Prepared, Search, Space};
use crate::config::Metric;
use crate::error::{Result, SeaboError};

/// The widest key the KD-tree backend accepts; wider keys use the brute-force backend.
pub const MAX_KDTREE_WIDTH: usize = 64;

struct KdTree<const K: usize> {
    tree: ImmutableKdTree<f64, K>,
    metric: Metric,
}

fn pad<const K: usize>(row: &[f64]) -> [f64; K] {
    let mut p = [0.0; K];
    p[..row.len()].copy_from_slice(row);
    p
}

impl<const K: usize> KdTree<K> {
    fn new(expert: &Prepared<'_>) -> Result<Self> {
        let entries: Vec<[f64; K]> = (0..expert.len()).map(|i| pad(expert.row(i))).collect();
        let tree = ImmutableKdTree::<f64, K>::new_from_slice(&entries).map_err(|e| SeaboError::BackendUnavailable {
            backend: "kdtree",
            reason: format!("kiddo could not build the tree: {e:?}"),
        })?;
        Ok(Self { tree, metric: expert.metric })
    }
}

impl<const K: usize> Search for KdTree<K> {
    fn kth(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        let space = queries.space();
        let n = NonZero::new(k).expect("k >= 1 is validated by the config");
        for (i, o) in out.iter_mut().enumerate() {
            let q = pad::<K>(queries.row(i));
            let query = self.tree.query(&q);
            let raw = match (space, k) {
                (Space::SquaredL2, 1) => query.nearest_one::<SquaredEuclidean<f64>>().execute().distance,
                (Space::L1, 1) => query.nearest_one::<Manhattan<f64>>().execute().distance,
                (Space::SquaredL2, _) => kth_of(query.nearest_n::<SquaredEuclidean<f64>>(n).execute(), k),
                (Space::L1, _) => kth_of(query.nearest_n::<Manhattan<f64>>(n).execute(), k),
            };
            *o = finish(self.metric, raw);
        }
    }
}

/// The largest of the k nearest distances, i.e. the k-th nearest; +inf when kiddo found fewer
/// than `k` (it leaves out keys whose squared distance overflows to inf).
fn kth_of<P, T>(items: Vec<kiddo::QueryResultItem<P, T, f64>>, k: usize) -> f64 {
    if items.len() < k {
        return f64::INFINITY;
    }
    items.into_iter().map(|it| it.distance).fold(0.0, f64::max)
}

macro_rules! by_width {
    ($expert:expr, $($k:literal),+) => {
        match $expert.width {
            $(w if w <= $k => Ok(Box::new(KdTree::<$k>::new($expert)?) as Box<dyn Search>),)+
            w => Err(SeaboError::BackendUnavailable {
                backend: "kdtree",
                reason: format!("keys are {w} wide but the KD-tree supports at most {MAX_KDTREE_WIDTH}; use backend \"brute\""),
            }),
        }
    };
}

/// Builds a KD-tree over the expert keys, padded to the next supported width.
pub(crate) fn build(expert: &Prepared<'_>) -> Result<Box<dyn Search>> {
    by_width!(expert, 2, 4, 8, 12, 16, 20, 24, 28, 32, 40, 48, 56, 64)
}
