//! PWIL (Dadashi et al., ICLR 2021, "Primal Wasserstein Imitation Learning"): each step of an
//! episode takes `1 / horizon` of mass from the nearest expert atoms that still hold mass;
//! its reward is `alpha * exp(-sigma * cost)` with `sigma = beta * horizon / sqrt(obs_dim +
//! action_dim)` and `cost` the mass-weighted distance it moved.
//!
//! As the authors' rewarder (google-research `pwil/rewarder.py`): atoms are `(s, a)` (or `s`
//! alone), standardised by the expert atoms' mean and (population) standard deviation (a
//! column of zero spread is left unscaled, as scikit-learn's `StandardScaler`); the expert
//! episodes are subsampled every `subsampling` steps from `subsample_offset` (the authors draw
//! the offset at random; here it is a setting); every expert atom starts with mass `1 / N`,
//! and a step takes `1 / horizon - 1e-6`. Each step measures its distance to every atom that
//! still holds mass, as the reference does: the expert is a few dozen atoms after
//! subsampling, and the greedy matching needs the nearest *live* atom, possibly several, so a
//! k-d tree would have to be rebuilt or masked at every step for no gain.
//!
//! [`PwilRewarder`] is the online form (one episode, one step at a time: `reset` then
//! `reward`), and [`PwilLabeller`] the offline one (each episode from a fresh reset).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{atoms, check_finite, Episodes, Labeller, LabellerKind};
use crate::error::{Result, SeaboError};
use crate::KeyMode;

/// PWIL's hyper-parameters, with its authors' defaults (`pwil/rewarder.py`,
/// `pwil/imitation_loop.py`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PwilConfig {
    /// Reward scale, > 0. Default 5.
    pub alpha: f64,
    /// Kernel size, >= 0 (multiplied by `horizon / sqrt(obs_dim + action_dim)`). Default 5.
    pub beta: f64,
    /// The task's length in steps: each step takes `1 / horizon` of the expert's mass; a
    /// longer episode is an error. Default 1000.
    pub horizon: usize,
    /// Keep every `subsampling`-th expert step. Default 20.
    pub subsampling: usize,
    /// The first expert step kept (`< subsampling`). Default 0.
    pub subsample_offset: usize,
    /// Atoms are observations alone, not observations with actions. Default false.
    pub observation_only: bool,
}

impl Default for PwilConfig {
    fn default() -> Self {
        Self { alpha: 5.0, beta: 5.0, horizon: 1000, subsampling: 20, subsample_offset: 0, observation_only: false }
    }
}

impl PwilConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SeaboError::InvalidConfig(m));
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return bad(format!("pwil.alpha must be a finite number > 0, got {}", self.alpha));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return bad(format!("pwil.beta must be a finite number >= 0, got {}", self.beta));
        }
        if self.horizon == 0 || self.subsampling == 0 {
            return bad("pwil.horizon and pwil.subsampling must be at least 1".into());
        }
        if self.subsample_offset >= self.subsampling {
            return bad(format!(
                "pwil.subsample_offset must be below pwil.subsampling ({}), got {}",
                self.subsampling, self.subsample_offset
            ));
        }
        Ok(())
    }

    fn mode(&self) -> KeyMode {
        if self.observation_only {
            KeyMode::Ss
        } else {
            KeyMode::Sa
        }
    }
}

/// PWIL in the registry.
impl LabellerKind for PwilConfig {
    const NAME: &'static str = "pwil";
    const DISPLAY_NAME: &'static str = "PWIL";
    const SUMMARY: &'static str = "greedy Wasserstein matching, Dadashi et al. 2021";

    fn check(&self) -> Result<()> {
        self.validate()
    }

    fn key_mode(&self) -> KeyMode {
        if self.observation_only {
            KeyMode::Ss
        } else {
            KeyMode::Sa
        }
    }

    fn fit(&self, expert: &Episodes<'_>) -> Result<Box<dyn Labeller>> {
        Ok(Box::new(PwilLabeller::new(expert, self.clone())?))
    }
}

/// The expert side of PWIL: standardised atoms and the standardisation.
#[derive(Debug, Clone)]
struct Expert {
    atoms: Vec<f64>,
    mean: Vec<f64>,
    scale: Vec<f64>,
    width: usize,
    obs_dim: usize,
    action_dim: usize,
    sigma: f64,
}

impl Expert {
    fn new(expert: &Episodes<'_>, c: &PwilConfig) -> Result<Self> {
        c.validate()?;
        expert.check(c.mode())?;
        let mut raw = Vec::new();
        let mut width = 0;
        for t in expert.iter() {
            let (rows, w) = atoms(&t, !c.observation_only)?;
            width = w;
            raw.extend(rows.chunks_exact(w).skip(c.subsample_offset).step_by(c.subsampling).flatten());
        }
        if raw.is_empty() {
            return Err(SeaboError::EmptyExpert);
        }
        check_finite(&raw, width, "expert atoms")?;
        let n = (raw.len() / width) as f64;
        let mut mean = vec![0.0; width];
        raw.chunks_exact(width).for_each(|r| mean.iter_mut().zip(r).for_each(|(m, x)| *m += x / n));
        let mut var = vec![0.0; width];
        raw.chunks_exact(width)
            .for_each(|r| var.iter_mut().zip(r).zip(&mean).for_each(|((v, x), m)| *v += (x - m) * (x - m) / n));
        let scale: Vec<f64> =
            var.iter().map(|v| v.sqrt()).map(|s| if s < 10.0 * f64::EPSILON { 1.0 } else { s }).collect();
        let mut atoms = raw;
        atoms
            .chunks_exact_mut(width)
            .for_each(|r| r.iter_mut().enumerate().for_each(|(i, x)| *x = (*x - mean[i]) / scale[i]));
        let t = &expert.transitions;
        let sigma = c.beta * c.horizon as f64 / ((t.obs_dim + t.action_dim) as f64).sqrt();
        Ok(Self { atoms, mean, scale, width, obs_dim: t.obs_dim, action_dim: t.action_dim, sigma })
    }

    fn len(&self) -> usize {
        self.atoms.len() / self.width
    }
}

/// PWIL's rewarder for one episode at a time: [`reset`](Self::reset) at each episode's start,
/// then [`reward`](Self::reward) for each step in order.
#[derive(Debug, Clone)]
pub struct PwilRewarder {
    expert: std::sync::Arc<Expert>,
    config: PwilConfig,
    /// The mass each expert atom still holds (0: used up).
    mass: Vec<f64>,
    /// Steps rewarded since the reset.
    steps: usize,
    scratch: Vec<f64>,
}

impl PwilRewarder {
    /// The rewarder against the episodes of `expert`, reset.
    pub fn new(expert: &Episodes<'_>, config: PwilConfig) -> Result<Self> {
        let expert = std::sync::Arc::new(Expert::new(expert, &config)?);
        let mut r = Self { mass: Vec::new(), steps: 0, scratch: vec![0.0; expert.width], expert, config };
        r.reset();
        Ok(r)
    }

    /// Every expert atom back at mass `1 / N`: the start of an episode.
    pub fn reset(&mut self) {
        let n = self.expert.len();
        self.mass = vec![1.0 / n as f64; n];
        self.steps = 0;
    }

    /// The width of an observation this rewarder takes.
    pub fn obs_dim(&self) -> usize {
        self.expert.obs_dim
    }

    /// The width of an action this rewarder takes (0 when observations alone are matched).
    pub fn action_dim(&self) -> usize {
        if self.config.observation_only {
            0
        } else {
            self.expert.action_dim
        }
    }

    /// The reward of the next step, taken at `observation` with `action` (ignored when
    /// observations alone are matched); moves that step's mass.
    pub fn reward(&mut self, observation: &[f64], action: &[f64]) -> Result<f64> {
        let e = &*self.expert;
        if self.steps >= self.config.horizon {
            return Err(SeaboError::InvalidConfig(format!(
                "PWIL's horizon is {} steps and this episode is longer: raise pwil.horizon, or reset at each episode's start",
                self.config.horizon
            )));
        }
        let action: &[f64] = if self.config.observation_only { &[] } else { action };
        if observation.len() + action.len() != e.width {
            return Err(SeaboError::WidthMismatch {
                what: "observation and action",
                expected: e.width,
                found: observation.len() + action.len(),
            });
        }
        for (i, x) in observation.iter().chain(action).enumerate() {
            if !x.is_finite() {
                return Err(SeaboError::NonFinite {
                    what: "observation and action",
                    row: self.steps,
                    col: i,
                    value: *x,
                });
            }
            self.scratch[i] = (x - e.mean[i]) / e.scale[i];
        }
        let norms: Vec<f64> = e
            .atoms
            .chunks_exact(e.width)
            .map(|a| a.iter().zip(&self.scratch).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt())
            .collect();
        let mut weight = 1.0 / self.config.horizon as f64 - 1e-6;
        let mut cost = 0.0;
        while weight > 0.0 {
            // the nearest atom that still holds mass (the first among ties, as numpy's argmin)
            let mut best = usize::MAX;
            for (j, &d) in norms.iter().enumerate() {
                if self.mass[j] > 0.0 && (best == usize::MAX || d < norms[best]) {
                    best = j;
                }
            }
            if best == usize::MAX {
                break; // the expert's mass is spent (only past the horizon)
            }
            let m = self.mass[best];
            if weight >= m {
                weight -= m;
                cost += m * norms[best];
                self.mass[best] = 0.0;
            } else {
                cost += weight * norms[best];
                self.mass[best] -= weight;
                weight = 0.0;
            }
        }
        self.steps += 1;
        Ok(self.config.alpha * (-e.sigma * cost).exp())
    }
}

/// PWIL offline: every episode rewarded from a fresh [`PwilRewarder::reset`].
pub struct PwilLabeller {
    rewarder: PwilRewarder,
}

impl PwilLabeller {
    /// PWIL against the episodes of `expert`.
    pub fn new(expert: &Episodes<'_>, config: PwilConfig) -> Result<Self> {
        Ok(Self { rewarder: PwilRewarder::new(expert, config)? })
    }
}

impl Labeller for PwilLabeller {
    fn label(&self, episodes: &Episodes<'_>) -> Result<Vec<f64>> {
        let c = &self.rewarder.config;
        episodes.check(c.mode())?;
        for (e, &n) in episodes.lengths.iter().enumerate() {
            if n > c.horizon {
                return Err(SeaboError::InvalidConfig(format!(
                    "episode {e} of this batch has {n} steps, more than PWIL's horizon of {}: raise pwil.horizon",
                    c.horizon
                )));
            }
        }
        let parts: Vec<_> = episodes.iter().collect();
        let rewards: Vec<Result<Vec<f64>>> = parts
            .par_iter()
            .map(|t| {
                let mut r = self.rewarder.clone();
                r.reset();
                let (o, a) = (t.obs_dim, t.action_dim);
                let n = t.observations.len() / o.max(1);
                (0..n)
                    .map(|i| {
                        let act = if c.observation_only { &[][..] } else { &t.actions[i * a..(i + 1) * a] };
                        r.reward(&t.observations[i * o..(i + 1) * o], act)
                    })
                    .collect()
            })
            .collect();
        let mut out = Vec::with_capacity(episodes.lengths.iter().sum());
        for r in rewards {
            out.extend(r?);
        }
        Ok(out)
    }
}
