//! OTR (Luo et al., ICLR 2023, "Optimal Transport for Offline Imitation Learning"): entropic
//! optimal transport between each unlabeled episode and each expert episode, the reward of a
//! step its share of the transport cost, squashed.
//!
//! The setting is OTR's own (`otr/agents/otil/rewarder.py`, `otr/train_offline.py` of
//! ethanluoyc/optimal_transport_reward): both episodes padded to `horizon` (1000) atoms of
//! weight `1 / horizon`, padding at weight 0; cosine cost `1 - x.y / (|x| |y| + 1e-8)` on the
//! observations (or observations with actions, the SEABO paper's Table 2 variant); Sinkhorn
//! with `epsilon` 0.01, at most 100 iterations, threshold 1e-9. The cost of step `i` is
//! `sum_j P_ij C_ij` and its reward `alpha * exp(-beta * horizon / obs_dim * cost)`
//! (alpha 5, beta 5, `obs_dim` the observation width, as OTR divides by it even with actions).
//! Against several expert episodes, the rewards of the `top_k` experts of highest total
//! reward are averaged (OTR's `aggregate_top_k`, k = 1).
//!
//! **The iteration scheme is ott-jax's** (0.6, `Sinkhorn` with its defaults, `lse_mode`):
//! potentials start at 0, each iteration updates the expert side `g` from `f`, then the
//! episode side `f` from the new `g`, and every 10th iteration the error
//! `sum_j |sum_i P_ij - b_j|` is checked against the threshold. It matters: a padded episode
//! of `n < horizon` steps carries mass `n / horizon` and the expert `m / horizon`, so the
//! problem is unbalanced and Sinkhorn does not converge (its error stays at least
//! `|n - m| / horizon`); the rewards are those of the potentials after exactly
//! `max_iterations` updates, and any other scheme gives other rewards. Here the same updates
//! run in the kernel (scaling) form, `v = b / K^T u` then `u = a / K v` with `K = exp(-C /
//! epsilon)`, which is exact in f64 because `C / epsilon <= 200`; `u` is rescaled before each
//! update (the coupling does not change) so nothing overflows. The error is only computed when
//! the two masses allow convergence. Rewards equal ott-jax's in float64 to 1e-6
//! (`tests/test_labellers.py`); OTR itself ran ott-jax 0.2.11 in float32.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{atoms, check_finite, Episodes, Labeller, LabellerKind};
use crate::error::{Result, SeaboError};
use crate::options::OptionSpec;
use crate::KeyMode;

/// OTR's hyper-parameters, with its authors' defaults (`otr/configs/otr_iql_mujoco.py`,
/// `otr/agents/otil/rewarder.py`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OtrConfig {
    /// Reward scale, > 0. Default 5.
    pub alpha: f64,
    /// Squashing strength, >= 0 (multiplied by `horizon / obs_dim`). Default 5.
    pub beta: f64,
    /// Entropic regularisation of Sinkhorn, > 0. Default 0.01.
    pub epsilon: f64,
    /// Sinkhorn iterations at most, >= 1. Default 100.
    pub max_iterations: usize,
    /// Sinkhorn stops early when the marginal error falls below this. Default 1e-9.
    pub threshold: f64,
    /// Episodes are padded to this many atoms (OTR's `episode_length`); a longer episode is
    /// an error. Default 1000.
    pub horizon: usize,
    /// Atoms are observations with actions (the SEABO paper's Table 2), not observations
    /// alone (OTR's own). Default false.
    pub use_actions: bool,
    /// Against several expert episodes: average the rewards of this many, those of highest
    /// total reward. Default 1.
    pub top_k: usize,
}

impl Default for OtrConfig {
    fn default() -> Self {
        Self {
            alpha: 5.0,
            beta: 5.0,
            epsilon: 0.01,
            max_iterations: 100,
            threshold: 1e-9,
            horizon: 1000,
            use_actions: false,
            top_k: 1,
        }
    }
}

impl OtrConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SeaboError::InvalidConfig(m));
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return bad(format!("otr.alpha must be a finite number > 0, got {}", self.alpha));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return bad(format!("otr.beta must be a finite number >= 0, got {}", self.beta));
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return bad(format!("otr.epsilon must be a finite number > 0, got {}", self.epsilon));
        }
        if !(self.threshold.is_finite() && self.threshold >= 0.0) {
            return bad(format!("otr.threshold must be a finite number >= 0, got {}", self.threshold));
        }
        if self.max_iterations == 0 || self.horizon == 0 || self.top_k == 0 {
            return bad("otr.max_iterations, otr.horizon and otr.top_k must be at least 1".into());
        }
        Ok(())
    }
}

/// One expert episode's atoms and their norms.
struct Atoms {
    rows: Vec<f64>,
    norms: Vec<f64>,
}

impl Atoms {
    fn new(rows: Vec<f64>, width: usize) -> Self {
        let norms = rows.chunks_exact(width).map(|r| r.iter().map(|v| v * v).sum::<f64>().sqrt()).collect();
        Self { rows, norms }
    }
    fn len(&self) -> usize {
        self.norms.len()
    }
}

/// OTR in the registry.
impl LabellerKind for OtrConfig {
    const NAME: &'static str = "otr";
    const DISPLAY_NAME: &'static str = "OTR";
    const SUMMARY: &'static str = "optimal transport per episode, Luo et al. 2023";
    const OPTIONS: &'static [OptionSpec] = &[OptionSpec::switch(
        "otr_use_actions",
        &["otr.use_actions"],
        "atoms are observations with actions (the SEABO paper's Table 2), not observations alone (OTR's own)",
    )];
    const OFFLINE_ONLY: Option<&'static str> = Some(
        "it solves optimal transport between a whole episode and the expert's, so a step's reward exists only \
         once its episode has ended",
    );
    const LIKE_DATASET_REWARDS: bool = true;

    fn check(&self) -> Result<()> {
        self.validate()
    }

    fn key_mode(&self) -> KeyMode {
        if self.use_actions {
            KeyMode::Sa
        } else {
            KeyMode::Ss
        }
    }

    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
        Ok(Box::new(OtrLabeller::new(expert, self.clone())?))
    }
}

/// OTR fit to expert episodes.
pub struct OtrLabeller {
    config: OtrConfig,
    experts: Vec<Atoms>,
    width: usize,
    obs_dim: usize,
}

impl OtrLabeller {
    /// OTR against the episodes of `expert` (each at most `horizon` steps).
    pub fn new(expert: &Episodes<'_>, config: OtrConfig) -> Result<Self> {
        config.validate()?;
        let mode = if config.use_actions { KeyMode::Sa } else { KeyMode::Ss };
        expert.check(mode)?;
        if expert.lengths.iter().all(|&n| n == 0) {
            return Err(SeaboError::EmptyExpert);
        }
        let mut experts = Vec::new();
        let mut width = 0;
        for (e, t) in expert.iter().enumerate() {
            if t.observations.is_empty() {
                continue;
            }
            let (rows, w) = atoms(&t, config.use_actions)?;
            check_finite(&rows, w, "expert atoms")?;
            check_horizon(expert.lengths[e], &config, &format!("expert episode {e}"))?;
            width = w;
            experts.push(Atoms::new(rows, w));
        }
        let obs_dim = expert.transitions.obs_dim;
        Ok(Self { config, experts, width, obs_dim })
    }

    /// The rewards of one episode (atoms `rows` of this labeller's width).
    fn episode(&self, rows: &[f64]) -> Vec<f64> {
        let n = rows.len() / self.width;
        let x = Atoms::new(rows.to_vec(), self.width);
        let c = &self.config;
        let scale = c.beta * c.horizon as f64 / self.obs_dim as f64;
        let per_expert: Vec<Vec<f64>> = self
            .experts
            .iter()
            .map(|y| {
                sinkhorn_costs(&x, y, self.width, c).into_iter().map(|cost| c.alpha * (-scale * cost).exp()).collect()
            })
            .collect();
        if per_expert.len() == 1 {
            return per_expert.into_iter().next().unwrap_or_default();
        }
        // jax.lax.top_k: the largest totals, the lower index first among ties
        let mut order: Vec<usize> = (0..per_expert.len()).collect();
        let totals: Vec<f64> = per_expert.iter().map(|r| r.iter().sum()).collect();
        order.sort_by(|&i, &j| totals[j].total_cmp(&totals[i]).then(i.cmp(&j)));
        let k = c.top_k.min(order.len());
        (0..n).map(|s| order[..k].iter().map(|&e| per_expert[e][s]).sum::<f64>() / k as f64).collect()
    }
}

fn check_horizon(steps: usize, c: &OtrConfig, what: &str) -> Result<()> {
    if steps > c.horizon {
        return Err(SeaboError::InvalidConfig(format!(
            "{what} has {steps} steps, more than OTR's horizon of {} atoms: raise otr.horizon (OTR pads every episode to it)",
            c.horizon
        )));
    }
    Ok(())
}

impl Labeller for OtrLabeller {
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>> {
        let mode = if self.config.use_actions { KeyMode::Sa } else { KeyMode::Ss };
        episodes.check(mode)?;
        if episodes.transitions.obs_dim != self.obs_dim {
            return Err(SeaboError::WidthMismatch {
                what: "observations",
                expected: self.obs_dim,
                found: episodes.transitions.obs_dim,
            });
        }
        let parts: Vec<_> = episodes.iter().collect();
        for (e, &n) in episodes.lengths.iter().enumerate() {
            check_horizon(n, &self.config, &format!("episode {e} of this batch"))?;
        }
        let rewards: Vec<Result<Vec<f64>>> = parts
            .par_iter()
            .map(|t| {
                let (rows, w) = atoms(t, self.config.use_actions)?;
                if w != self.width {
                    return Err(SeaboError::WidthMismatch { what: "atoms", expected: self.width, found: w });
                }
                check_finite(&rows, w, "episode atoms")?;
                Ok(if rows.is_empty() { Vec::new() } else { self.episode(&rows) })
            })
            .collect();
        let mut out = Vec::with_capacity(episodes.lengths.iter().sum());
        for r in rewards {
            out.extend(r?);
        }
        Ok(out)
    }
}

/// `sum_i a_i b_i` in eight independent sums (so that it vectorises).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// ott-jax's Sinkhorn iterations in the scaling form, leaving in `v` the expert-side scaling
/// of the last `g` update (all the costs need: the last `f` update gives `u_i = a_i / (K v)_i`).
///
/// Only `colsum = K^T u` is carried between iterations: each pass over the rows of `K`
/// computes a row's `u_i = a_i / (K v)_i` (the `f` update) and at once adds `u_i K_i` into the
/// next `K^T u` (the next `g` update's sum), so `K` is read once per iteration, each row while
/// it is in cache. `K^T u` is rescaled to a maximum of 1 after each pass (the coupling does not
/// change: `v` takes the inverse factor). Compiled for AVX2 too, chosen at run time.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn iterate(kernel: &[f64], n: usize, m: usize, w: f64, c: &OtrConfig, v: &mut [f64]) {
    // The error sum_j |sum_i P_ij - b_j| is at least the mass difference |n - m| / horizon.
    let may_converge = (n as f64 - m as f64).abs() * w < c.threshold;
    // the first g update sees f = 0, u = 1
    let mut col = vec![0.0; m];
    let mut next = vec![0.0; m];
    for row in kernel.chunks_exact(m) {
        col.iter_mut().zip(row).for_each(|(s, k)| *s += k);
    }
    for it in 0..c.max_iterations {
        if may_converge && it > 0 && it % 10 == 0 {
            // the error after iteration it - 1 (ott-jax checks every 10th): stop if converged
            let err: f64 = col.iter().zip(v.iter()).map(|(s, vj)| (s * vj - w).abs()).sum();
            if err < c.threshold {
                return;
            }
        }
        // g update: v = b / K^T u
        v.iter_mut().zip(&col).for_each(|(vj, s)| *vj = w / s);
        if it + 1 == c.max_iterations {
            return; // the last f update is implicit in the costs
        }
        // f update, u = a / K v, fused with the next g update's K^T u
        next.iter_mut().for_each(|s| *s = 0.0);
        for row in kernel.chunks_exact(m) {
            let ui = w / dot(row, v);
            next.iter_mut().zip(row).for_each(|(s, k)| *s += ui * k);
        }
        let top = next.iter().cloned().fold(0.0_f64, f64::max);
        col.iter_mut().zip(&next).for_each(|(s, x)| *s = x / top);
    }
}

/// ott-jax's cosine cost (`costs.Cosine`, ridge 1e-8).
fn cosine(x: &[f64], nx: f64, y: &[f64], ny: f64) -> f64 {
    let dot: f64 = x.iter().zip(y).map(|(a, b)| a * b).sum();
    1.0 - dot / (nx * ny + 1e-8)
}

/// The transport cost `sum_j P_ij C_ij` of each atom of `x` against `y`, after ott-jax's
/// Sinkhorn iterations (see the module doc), in the scaling form.
fn sinkhorn_costs(x: &Atoms, y: &Atoms, width: usize, c: &OtrConfig) -> Vec<f64> {
    let (n, m) = (x.len(), y.len());
    let w = 1.0 / c.horizon as f64; // every real atom's weight, a_i = b_j = 1 / horizon
    let mut cost = vec![0.0; n * m];
    let mut kernel = vec![0.0; n * m];
    for i in 0..n {
        let xi = &x.rows[i * width..(i + 1) * width];
        for j in 0..m {
            let cij = cosine(xi, x.norms[i], &y.rows[j * width..(j + 1) * width], y.norms[j]);
            cost[i * m + j] = cij;
            kernel[i * m + j] = (-cij / c.epsilon).exp();
        }
    }
    let mut v = vec![0.0; m];
    iterate(&kernel, n, m, w, c, &mut v);
    // cost_i = sum_j u_i K_ij v_j C_ij, with u_i = a_i / sum_j K_ij v_j
    (0..n)
        .map(|i| {
            let (k, cst) = (&kernel[i * m..(i + 1) * m], &cost[i * m..(i + 1) * m]);
            let (mut num, mut den) = (0.0, 0.0);
            for j in 0..m {
                let p = k[j] * v[j];
                num += p * cst[j];
                den += p;
            }
            w * num / den
        })
        .collect()
}
