//! SMODICE's state and the parts both gradient paths share: the trained networks, the state a
//! checkpoint holds with its Adam moments, the discriminator's optimiser, the random draws and
//! the names of the statistics.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::SmodiceConfig;
use crate::error::{LearnError, Result};
use crate::nets::adam::{adam_polyak_tensors, AdamJob, AdamRule, TensorJob};
use crate::nets::deep_mlp::DeepMlp;
use crate::nets::host::NamedArray;
use crate::nets::mlp::find;
use crate::nets::network::Network;
use crate::nets::noise::standard_normals;

/// The margin of the data actions' `atanh` and the constant inside `log(1 - a² + ε)` (the
/// authors' `TanhNormalPolicy` `eps`).
pub(crate) const EPS: f32 = 1e-6;

/// Everything an update trains, or its gradients, or an Adam moment of it: the value `V(s)`,
/// the actor (output `2A`: the mean, then the log standard deviation: the authors' two heads as
/// one layer) and the entropy coefficient's logarithm.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Trained {
    pub value: DeepMlp,
    pub actor: DeepMlp,
    pub log_ent_coeff: Vec<f32>,
}

/// The tensor name of the entropy coefficient's logarithm.
const LOG_ENT_COEFF: &str = "log_ent_coeff";

impl Trained {
    /// Fresh networks for `o`-wide states and `a`-wide actions: Xavier-uniform weights (each
    /// actor head with its own fan-out `a`), zero biases, `log α = 0`.
    pub fn init(rng: &mut ChaCha8Rng, o: usize, a: usize, h: usize) -> Self {
        let mut net = |output: usize, head: usize| {
            let mut m = DeepMlp::zeros(o, h, output, 2, false);
            for l in 0..=2 {
                let fan_out = if l == 2 { head } else { h };
                let bound = (6.0 / (m.fan_in(l) + fan_out) as f64).sqrt();
                m.layer_mut(l).w.iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
            }
            m
        };
        Self { value: net(1, 1), actor: net(2 * a, a), log_ent_coeff: vec![0.0] }
    }

    pub fn zeros_like(&self) -> Self {
        Self { value: self.value.zeros_like(), actor: self.actor.zeros_like(), log_ent_coeff: vec![0.0] }
    }

    fn export(&self, prefix: &str, out: &mut Vec<NamedArray>) {
        self.value.export(&format!("{prefix}value"), out);
        self.actor.export(&format!("{prefix}actor"), out);
        out.push(NamedArray {
            name: format!("{prefix}{LOG_ENT_COEFF}"),
            shape: vec![1],
            values: self.log_ent_coeff.clone(),
        });
    }

    fn import(&self, prefix: &str, arrays: &[NamedArray]) -> Result<Self> {
        Ok(Self {
            value: self.value.import(&format!("{prefix}value"), arrays)?,
            actor: self.actor.import(&format!("{prefix}actor"), arrays)?,
            log_ent_coeff: find(arrays, &format!("{prefix}{LOG_ENT_COEFF}"), &[1])?.to_vec(),
        })
    }

    /// Each tensor, in a fixed order (for Adam).
    fn tensors(&self) -> Vec<&[f32]> {
        let mut out: Vec<&[f32]> = self.value.t.iter().map(|t| t.as_slice()).collect();
        out.extend(self.actor.t.iter().map(|t| t.as_slice()));
        out.push(&self.log_ent_coeff);
        out
    }

    /// [`Trained::tensors`], to change.
    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        let mut out: Vec<&mut [f32]> = self.value.t.iter_mut().map(|t| t.as_mut_slice()).collect();
        out.extend(self.actor.t.iter_mut().map(|t| t.as_mut_slice()));
        out.push(&mut self.log_ent_coeff);
        out
    }
}

/// The discriminator `D(s)`: `tanh` layers `o → H → H`, one logit (PyTorch's default
/// initialisation: weights and biases uniform in `±1/sqrt(fan_in)`).
pub(crate) fn init_discriminator(rng: &mut ChaCha8Rng, o: usize, h: usize) -> DeepMlp {
    let mut m = DeepMlp::zeros(o, h, 1, 2, false);
    for l in 0..=2 {
        let bound = 1.0 / (m.fan_in(l) as f64).sqrt();
        let layer = m.layer_mut(l);
        for x in layer.w.iter_mut().chain(layer.b.iter_mut()) {
            *x = rng.random_range(-bound..bound) as f32;
        }
    }
    m
}

/// An update's statistics, the authors' `train_step` values and the batch's mean reward, in
/// the order [`named_stats`] takes them; the last two only with the entropy constraint.
pub(crate) const STATS: [&str; 9] = [
    "v_loss",
    "v_loss0",
    "v_loss1",
    "policy_loss",
    "negative_entropy_loss",
    "w_e",
    "reward_mean",
    "ent_coeff",
    "ent_coeff_loss",
];

/// The statistics `values`, named ([`STATS`]); without the entropy constraint, not its two.
pub(crate) fn named_stats(values: [f64; 9], entropy_constraint: bool) -> crate::learner::Stats {
    let n = if entropy_constraint { 9 } else { 7 };
    STATS.into_iter().zip(values).take(n).collect()
}

/// A discriminator step's statistics: its whole loss and its gradient penalty (unweighted).
pub(crate) const DISC_STATS: [&str; 2] = ["disc_loss", "disc_grad_penalty"];

/// The random numbers of one update of a batch of `B` rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Draws {
    /// `B x A` standard normals: the actor's reparameterised sample `mean + std · noise`.
    pub noise: Vec<f32>,
}

impl Draws {
    /// Step `step`'s draws for `b` rows of `a`-wide actions (a ChaCha8 stream keyed by
    /// `(seed, step)`).
    pub fn sample(seed: u64, step: u64, b: usize, a: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5d1c_e000_0000_0001);
        rng.set_stream(step);
        Self { noise: standard_normals(&mut rng, b * a).into_iter().map(|z| z as f32).collect() }
    }

    /// Checks the draws against a batch of `b` rows of `a`-wide actions.
    pub fn check(&self, b: usize, a: usize) -> Result<()> {
        if self.noise.len() != b * a {
            return Err(LearnError::Config(format!(
                "draws `noise` has {} values, the batch needs {}",
                self.noise.len(),
                b * a
            )));
        }
        Ok(())
    }

    /// Discriminator step `step`'s `n` mixing uniforms in `[0, 1)` (another stream).
    pub fn disc_mix(seed: u64, step: u64, n: usize) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5d1c_e000_0000_0002);
        rng.set_stream(step);
        (0..n).map(|_| rng.random::<f32>()).collect()
    }
}

/// What a checkpoint holds besides the step: the trained networks, their Adam moments and the
/// (trained, then fixed) discriminator.
pub(crate) struct State {
    pub trained: Trained,
    adam_m: Trained,
    adam_v: Trained,
    pub disc: DeepMlp,
}

/// The Adam rule of `c`.
pub(crate) fn adam_rule(c: &SmodiceConfig) -> AdamRule {
    AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: 0.0 }
}

impl State {
    /// The state of a fresh learner: `trained`, zero moments, the discriminator `disc`.
    pub fn new(trained: Trained, disc: DeepMlp) -> Self {
        Self { adam_m: trained.zeros_like(), adam_v: trained.zeros_like(), trained, disc }
    }

    /// Adam step `t` of the three parts on `g` (the value's weight decay already in it).
    pub fn step(&mut self, g: &Trained, c: &SmodiceConfig, t: u64) {
        let (p, m, v) = (self.trained.tensors_mut(), self.adam_m.tensors_mut(), self.adam_v.tensors_mut());
        let tensors = p.into_iter().zip(g.tensors()).zip(m).zip(v).map(|(((p, g), m), v)| (p, g, m, v, None)).collect();
        let job = TensorJob { tensors, order: crate::nets::adam::Polyak::After, lr: c.lr, step: t };
        adam_polyak_tensors(vec![job], adam_rule(c));
    }

    pub fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.trained.export("", &mut out);
        self.adam_m.export("adam_m.", &mut out);
        self.adam_v.export("adam_v.", &mut out);
        self.disc.export("disc", &mut out);
        out
    }

    pub fn import(&self, arrays: &[NamedArray]) -> Result<Self> {
        Ok(Self {
            trained: self.trained.import("", arrays)?,
            adam_m: self.adam_m.import("adam_m.", arrays)?,
            adam_v: self.adam_v.import("adam_v.", arrays)?,
            disc: self.disc.import("disc", arrays)?,
        })
    }
}

/// The discriminator's Adam state while it trains (not in checkpoints: its training runs at
/// once, before the first update).
pub(crate) struct DiscOptimizer {
    m: DeepMlp,
    v: DeepMlp,
    /// Steps taken.
    pub step: u64,
}

impl DiscOptimizer {
    pub fn new(like: &DeepMlp) -> Self {
        Self { m: like.zeros_like(), v: like.zeros_like(), step: 0 }
    }

    /// One Adam step of `disc` on `g` (whose first layer is zero: the authors' optimiser holds
    /// the layers after it, so that layer keeps its initial values exactly).
    pub fn step(&mut self, disc: &mut DeepMlp, g: &DeepMlp, c: &SmodiceConfig) {
        self.step += 1;
        let job = AdamJob { p: disc, g, m: &mut self.m, v: &mut self.v, target: None, lr: c.disc_lr, step: self.step };
        adam_polyak_tensors(vec![TensorJob::from(job)], adam_rule(c));
    }
}
