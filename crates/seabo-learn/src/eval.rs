//! The evaluation interface: anything that can run a batched policy for some episodes.

use crate::error::Result;

/// A batched policy: `n x obs_dim` raw observations in, `n x action_dim` actions out.
pub type Policy<'a> = dyn Fn(&[f64]) -> Result<Vec<f64>> + 'a;

/// Runs a policy in an environment and reports the undiscounted return of each episode.
pub trait Evaluator {
    /// Runs `episodes` episodes, seeded from `seed`, possibly several in lockstep (the
    /// policy then gets one row per running episode).
    fn evaluate(&mut self, policy: &Policy<'_>, episodes: usize, seed: u64) -> Result<Vec<f64>>;

    /// Whether each episode of the last [`Evaluator::evaluate`] reached its goal, for
    /// goal-reaching tasks (an env reporting `info["success"]` or `info["is_success"]`);
    /// `None` when the environment reports no success.
    fn successes(&self) -> Option<Vec<bool>> {
        None
    }
}

/// Mean and (population) standard deviation of `xs`; the standard deviation is 0 for one
/// value, and the mean NaN for none.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, 0.0);
    }
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
    (m, v.sqrt())
}
