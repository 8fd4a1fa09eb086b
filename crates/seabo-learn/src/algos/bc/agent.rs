//! Behaviour cloning: TD3+BC's actor (`tanh` of a 256-256 ReLU MLP) trained on the mean squared
//! error to the dataset's actions alone, `mean (π(s) - a)²`, with Adam; no critic, no rewards.
//! The gradients come from the fused CPU kernels of [`crate::nets::actor`] or from burn's autodiff
//! ([`GradientBackend`]); the tests check both against each other.

use super::config::BcConfig;
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{Learner, LearnerCore, Stats};
#[cfg(feature = "burn-reference")]
use crate::nets::actor::burn_actor_gradients;
use crate::nets::actor::{actor_gradients, ActorWorkspace};
use crate::nets::adam::{adam_polyak, AdamJob, AdamRule};
use crate::nets::host::{flush_subnormals, Batch, NamedArray};
use crate::nets::input::check_batch;
use crate::nets::mlp::Mlp;
use crate::nets::network::{act, export_groups, import_group};

/// The actor's name in exported tensors.
const NAMES: [&str; 1] = ["actor"];

/// Behaviour cloning learner state: the actor, its Adam moments and the step count.
pub struct BcAgent {
    cfg: BcConfig,
    core: LearnerCore,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    device: Device,
    actor: [Mlp; 1],
    adam_m: [Mlp; 1],
    adam_v: [Mlp; 1],
    ws: ActorWorkspace,
    /// The burn path's gradient.
    grads: Mlp,
}

impl BcAgent {
    /// A freshly initialised actor (PyTorch's default `Linear` initialisation from `seed`;
    /// the same actor as `Td3BcAgent::new` with that seed).
    pub fn new(cfg: BcConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x7d3b_c1a1_71a1_0002)?;
        let actor = Mlp::init(&mut rng, obs_dim, cfg.hidden_size, action_dim);
        Ok(Self {
            core,
            device,
            adam_m: [actor.zeros_like()],
            adam_v: [actor.zeros_like()],
            grads: actor.zeros_like(),
            ws: ActorWorkspace::new(&actor),
            actor: [actor],
            cfg,
        })
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &BcConfig {
        &self.cfg
    }

    /// The gradient into `self.ws.grads` (fused) or `self.grads` (burn), and the loss.
    fn gradients(&mut self, batch: &Batch) -> Result<f64> {
        let [actor] = &self.actor;
        match self.cfg.backend {
            GradientBackend::Fused => Ok(actor_gradients(actor, None, batch, &mut self.ws)[0]),
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
            #[cfg(feature = "burn-reference")]
            _ => {
                let (g, s) = burn_actor_gradients(&self.device, actor, None, batch)?;
                self.grads = g;
                Ok(s[0])
            }
        }
    }
}

impl Learner for BcAgent {
    /// One Adam step on the BC loss. Statistics: `actor_loss` (the mean squared error).
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        check_batch(batch, self.core.obs_dim, self.core.action_dim)?;
        let loss = flush_subnormals(|| self.gradients(batch))?;
        self.core.step += 1;
        let g = if self.cfg.backend == GradientBackend::Fused { &self.ws.grads } else { &self.grads };
        let ([p], [m], [v]) = (&mut self.actor, &mut self.adam_m, &mut self.adam_v);
        let job = AdamJob { p, g, m, v, target: None, lr: self.cfg.lr, step: self.core.step };
        let c = &self.cfg;
        adam_polyak(vec![job], AdamRule { beta1: c.adam_beta1, beta2: c.adam_beta2, eps: c.adam_eps, tau: 0.0 });
        if !loss.is_finite() {
            return Err(LearnError::Dataset(format!("training diverged at step {}: loss {loss}", self.core.step)));
        }
        Ok(vec![("actor_loss", loss)])
    }

    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        act(&self.actor[0], &self.core, observations)
    }

    /// `actor.L.weight` / `actor.L.bias` (layers `0..3`, weights `out x in`) and their
    /// `adam_m.` / `adam_v.` moments.
    fn export(&self) -> Vec<NamedArray> {
        export_groups(&[("", &self.actor[..]), ("adam_m.", &self.adam_m[..]), ("adam_v.", &self.adam_v[..])], &NAMES)
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let actor = import_group("", &self.actor, NAMES, arrays)?;
        let m = import_group("adam_m.", &self.adam_m, NAMES, arrays)?;
        let v = import_group("adam_v.", &self.adam_v, NAMES, arrays)?;
        (self.actor, self.adam_m, self.adam_v) = (actor, m, v);
        self.core.step = step;
        Ok(())
    }

    fn core(&self) -> &LearnerCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut LearnerCore {
        &mut self.core
    }
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::nets::testing::{assert_close, burn_backends, random_batch};

    fn agent(backend: GradientBackend) -> BcAgent {
        BcAgent::new(BcConfig { hidden_size: 24, backend, ..BcConfig::default() }, 5, 2, 3).unwrap()
    }

    #[test]
    fn fused_gradients_match_burn_autodiff() {
        for backend in burn_backends() {
            let burn = agent(backend);
            let mut fused = agent(GradientBackend::Fused);
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            for size in [1, 17, 64] {
                for chunk_rows in [crate::nets::actor::CHUNK_ROWS, 7] {
                    fused.ws.chunk_rows = chunk_rows;
                    let batch = random_batch(&mut rng, size, 5, 2);
                    let (want, want_loss) = burn_actor_gradients(&burn.device, &burn.actor[0], None, &batch).unwrap();
                    let got_loss = fused.gradients(&batch).unwrap();
                    let what = format!("{backend:?} batch {size} chunks of {chunk_rows}");
                    for (i, (g, w)) in fused.ws.grads.t.iter().zip(&want.t).enumerate() {
                        assert_close(&format!("{what} gradient {i}"), g, w);
                    }
                    assert!((got_loss - want_loss[0]).abs() <= 1e-5 * (1.0 + want_loss[0].abs()), "{what}: loss");
                }
            }
        }
    }

    #[test]
    fn backends_train_alike_and_resume() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let batches: Vec<Batch> = (0..20).map(|_| random_batch(&mut rng, 32, 5, 2)).collect();
        let mut fused = agent(GradientBackend::Fused);
        let mut burn = agent(GradientBackend::Burn);
        let start = fused.export();
        for b in &batches {
            fused.update(b).unwrap();
            burn.update(b).unwrap();
        }
        let (f, w) = (fused.export(), burn.export());
        assert_ne!(f[0].values, start[0].values, "the actor moved");
        for (x, y) in f.iter().zip(&w) {
            assert_eq!(x.name, y.name);
            assert!(x.values.iter().zip(&y.values).all(|(a, b)| (a - b).abs() < 1e-4), "{}", x.name);
        }
        // Stop at step 10, resume in a fresh agent: the same parameters bit for bit.
        let mut first = agent(GradientBackend::Fused);
        batches[..10].iter().for_each(|b| drop(first.update(b).unwrap()));
        let mut resumed = agent(GradientBackend::Fused);
        resumed.import(&first.export(), first.step()).unwrap();
        batches[10..].iter().for_each(|b| drop(resumed.update(b).unwrap()));
        assert_eq!(resumed.export(), f);
        assert_eq!(resumed.step(), 20);
    }

    #[test]
    fn config_defaults_and_validation() {
        let c = BcConfig::default();
        assert_eq!((c.hidden_size, c.batch_size, c.lr, c.normalize_states), (256, 256, 3e-4, true));
        let e = BcConfig { lr: -1.0, ..c.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("lr"), "{e}");
        let e = toml::from_str::<BcConfig>("lrr = 1").unwrap_err().to_string();
        assert!(e.contains("lrr"), "{e}");
    }
}
