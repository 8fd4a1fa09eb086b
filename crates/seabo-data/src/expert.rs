//! Choosing the expert episodes SEABO searches against.

use crate::error::{DataError, Result};
use crate::model::Dataset;

/// Which episodes form the expert (serialized as `{"best": n}` or `{"ids": [...]}`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExpertSelect {
    /// The `n` best-return episodes (ties: lower id first).
    Best(usize),
    /// These episode ids, in this order.
    Ids(Vec<usize>),
}

impl Default for ExpertSelect {
    fn default() -> Self {
        ExpertSelect::Best(1)
    }
}

impl ExpertSelect {
    /// The selection of the `--expert-ids` / `--expert-episodes` flags (and their keywords):
    /// the ids when given, else the best `n` (default 1).
    pub fn from_flags(ids: Option<Vec<usize>>, n: Option<usize>) -> Self {
        match ids {
            Some(ids) => ExpertSelect::Ids(ids),
            None => ExpertSelect::Best(n.unwrap_or(1)),
        }
    }
}

/// Where the expert comes from and which of its episodes are used.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertSpec {
    /// Another dataset (id or path), or `None` for the annotated dataset itself (`--expert self`).
    pub dataset: Option<String>,
    /// Which episodes.
    pub select: ExpertSelect,
}

/// Ids of the `n` best-return episodes, best first.
pub fn best_episodes(ds: &Dataset, n: usize) -> Result<Vec<usize>> {
    best_by_returns(&ds.id, &returns(ds), n)
}

/// Resolves a selection to episode ids, checking they exist.
pub fn select(ds: &Dataset, sel: &ExpertSelect) -> Result<Vec<usize>> {
    select_by_returns(&ds.id, &returns(ds), sel)
}

fn returns(ds: &Dataset) -> Vec<f64> {
    ds.episodes.iter().map(|e| e.ret()).collect()
}

/// [`best_episodes`] of the dataset `id` whose episode `i` has return `returns[i]`.
fn best_by_returns(id: &str, returns: &[f64], n: usize) -> Result<Vec<usize>> {
    if n == 0 {
        return Err(DataError::Invalid("the number of expert episodes must be at least 1".into()));
    }
    if n > returns.len() {
        return Err(DataError::Invalid(format!(
            "asked for the best {n} episodes of {id} but it has only {}",
            returns.len()
        )));
    }
    let mut order: Vec<(f64, usize)> = returns.iter().copied().zip(0..).collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    Ok(order.into_iter().take(n).map(|(_, id)| id).collect())
}

/// [`select`] from the dataset `id` whose episode `i` has return `returns[i]` (a streamed
/// dataset's, read without its other arrays).
pub fn select_by_returns(id: &str, returns: &[f64], sel: &ExpertSelect) -> Result<Vec<usize>> {
    match sel {
        ExpertSelect::Best(n) => best_by_returns(id, returns, *n),
        ExpertSelect::Ids(ids) => {
            if ids.is_empty() {
                return Err(DataError::Invalid("the list of expert episode ids is empty".into()));
            }
            for &i in ids {
                if i >= returns.len() {
                    return Err(DataError::Invalid(format!(
                        "expert episode {i} does not exist: {id} has episodes 0..{}",
                        returns.len().saturating_sub(1)
                    )));
                }
            }
            Ok(ids.clone())
        }
    }
}
