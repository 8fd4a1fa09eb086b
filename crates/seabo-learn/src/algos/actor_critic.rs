//! The base of the TD3-style actor-critic learners (TD3+BC, ReBRAC, and those to come), as
//! d3rlpy's `DDPGBaseImpl` is under its `TD3PlusBCImpl`: the state ([`ActorCritic`]: a
//! deterministic `tanh` actor, twin critics, the targets of all three, their Adam moments and
//! the step count), the update's skeleton, checkpoint export and import, acting and the
//! accessors. A learner implements [`Td3Style`]: its network kind, hyper-parameters and the
//! gradients of its losses (fused on the CPU, or by burn's autodiff); everything else is here,
//! through the one [`Learner`] implementation below.
//!
//! One update, step `t` (from 1):
//! 1. the critics' gradients with the target policy smoothing noise of step `t` (a ChaCha8
//!    stream keyed by `(seed, t)`, so a resumed run draws what an uninterrupted one does), and
//!    their Adam step (step `t`);
//! 2. on the actor's steps ([`ActorSchedule`]), with the critics just updated: the actor's
//!    gradient and its Adam step (its own step count), then the Polyak updates of the critic
//!    targets (towards the updated critics) and of the actor target (towards the actor after
//!    or before its step).

#[cfg(feature = "burn-reference")]
use burn::tensor::Tensor;

use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{no_online_form, Exploration, Learner, LearnerCore, OnlinePhase, Stats};
use crate::nets::adam::{adam_polyak, AdamJob, AdamRule, Polyak};
use crate::nets::host::{flush_subnormals, Batch, NamedArray};
use crate::nets::input::check_batch;
use crate::nets::network::{act, export_groups, import_group, Network};
use crate::nets::noise::target_noise;

/// Index of each network in the state's arrays.
pub(crate) const ACTOR: usize = 0;
pub(crate) const Q1: usize = 1;
pub(crate) const Q2: usize = 2;
/// Names of the networks in exported tensors.
pub(crate) const NAMES: [&str; 3] = ["actor", "q1", "q2"];

/// The twin critics' loss `mean (q1 - y)² + mean (q2 - y)²` (burn's autodiff reference).
#[cfg(feature = "burn-reference")]
pub fn twin_critic_loss(q1: Tensor<2>, q2: Tensor<2>, y: Tensor<2>) -> Tensor<1> {
    let d1 = q1 - y.clone();
    let d2 = q2 - y;
    (d1.clone() * d1).mean() + (d2.clone() * d2).mean()
}

/// Runs `f` for Q1 on `first` and for Q2 on `second` side by side (one thread each), with
/// subnormals flushed: the fused critic steps' forward and backward passes.
pub(crate) fn side_by_side_critics<A: Send>(first: A, second: A, f: impl Fn(usize, A) + Sync) {
    rayon::join(|| flush_subnormals(|| f(Q1, first)), || flush_subnormals(|| f(Q2, second)));
}

/// The twin critics' squared errors against the TD targets `y(r)` of the `b` rows of their
/// outputs `q`: `[mean (q1 - y)² + mean (q2 - y)², mean stat(q1, q2)]` (summed in `f64` in row
/// order), and the loss's gradients with respect to the outputs into `dq`.
pub(crate) fn twin_td_errors(
    b: usize,
    q: [&[f32]; 2],
    dq: [&mut Vec<f32>; 2],
    y: impl Fn(usize) -> f32,
    stat: impl Fn(f32, f32) -> f32,
) -> [f64; 2] {
    let inv_b = 1.0 / b as f32;
    let (mut loss, mut q_sum) = (0f64, 0f64);
    let [dq1, dq2] = dq;
    dq1.resize(b, 0.0);
    dq2.resize(b, 0.0);
    for r in 0..b {
        let y = y(r);
        let (q1, q2) = (q[0][r], q[1][r]);
        let (d1, d2) = (q1 - y, q2 - y);
        loss += (d1 * d1 + d2 * d2) as f64;
        q_sum += stat(q1, q2) as f64;
        dq1[r] = 2.0 * d1 * inv_b;
        dq2[r] = 2.0 * d2 * inv_b;
    }
    [loss / b as f64, q_sum / b as f64]
}

/// When the actor and the targets take their steps: on the steps `t` with
/// `(t - offset) % delay == 0`, the actor's Adam step count then `(t - offset) / delay + offset`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ActorSchedule {
    /// Critic updates per actor update.
    pub delay: u64,
    /// 0: the `delay`-th step first (TD3+BC's `total_it % policy_freq`); 1: the first step
    /// (CORL's `i % policy_freq` with `i = t - 1`).
    pub offset: u64,
    /// The actor target's Polyak step: towards the actor after its Adam step, or before it.
    pub target: Polyak,
}

impl ActorSchedule {
    /// The actor's Adam step count at update `t`, if it takes a step then.
    fn actor_step(self, t: u64) -> Option<u64> {
        let n = t - self.offset;
        (n % self.delay == 0).then_some(n / self.delay + self.offset)
    }
}

/// What the update's skeleton reads of a learner's hyper-parameters.
#[derive(Clone, Copy)]
pub(crate) struct Hyper {
    /// Standard deviation and bound of the target policy smoothing noise.
    pub noise: (f64, f64),
    /// Adam learning rates of the critics and of the actor.
    pub lr: (f64, f64),
    /// Adam's hyper-parameters and the Polyak rate.
    pub rule: AdamRule,
    /// The actor's and the targets' steps.
    pub schedule: ActorSchedule,
    /// Where the gradients come from.
    pub backend: GradientBackend,
}

/// The state every TD3-style learner shares.
pub(crate) struct ActorCritic<N> {
    /// Widths, steps taken, observation normalisation.
    pub core: LearnerCore,
    /// The seed of the initialisation and of the target policy noise.
    pub seed: u64,
    /// burn's device, for the burn gradients.
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    pub device: Device,
    /// Actor, Q1, Q2.
    pub nets: [N; 3],
    pub targets: [N; 3],
    adam_m: [N; 3],
    adam_v: [N; 3],
    /// The burn path's gradients (the fused path's are the learner's own).
    pub critic_grads: [N; 2],
    pub actor_grads: N,
    /// The actor statistics of the latest actor update (zeros before the first).
    last_actor: [f64; 3],
}

impl<N: Network> ActorCritic<N> {
    /// A fresh state: `nets` (actor, Q1, Q2) with their copies as targets, zero Adam moments,
    /// for a learner of `core`'s widths seeded with `seed`.
    pub fn new(nets: [N; 3], core: LearnerCore, seed: u64, device: Device) -> Self {
        let zeros = || [0, 1, 2].map(|k| nets[k].zeros_like());
        Self {
            core,
            seed,
            device,
            targets: nets.clone(),
            adam_m: zeros(),
            adam_v: zeros(),
            critic_grads: [nets[Q1].zeros_like(), nets[Q2].zeros_like()],
            actor_grads: nets[ACTOR].zeros_like(),
            nets,
            last_actor: [0.0; 3],
        }
    }

    /// The critics' Adam step `t` on `fused` gradients (else the burn path's), and with
    /// `polyak` their targets' Polyak step after it.
    fn step_critics(&mut self, fused: Option<&[N; 2]>, h: &Hyper, t: u64, polyak: bool) {
        let [_, n1, n2] = &mut self.nets;
        let [_, t1, t2] = &mut self.targets;
        let [_, m1, m2] = &mut self.adam_m;
        let [_, v1, v2] = &mut self.adam_v;
        let [g1, g2] = fused.unwrap_or(&self.critic_grads);
        let (lr, after) = (h.lr.0, |t| polyak.then_some((t, Polyak::After)));
        let jobs = vec![
            AdamJob { p: n1, g: g1, m: m1, v: v1, target: after(t1), lr, step: t },
            AdamJob { p: n2, g: g2, m: m2, v: v2, target: after(t2), lr, step: t },
        ];
        adam_polyak(jobs, h.rule);
    }

    /// The actor's Adam step `step` on its `fused` gradient (else the burn path's), with its
    /// target's Polyak step.
    fn step_actor(&mut self, fused: Option<&N>, h: &Hyper, step: u64) {
        let job = AdamJob {
            p: &mut self.nets[ACTOR],
            g: fused.unwrap_or(&self.actor_grads),
            m: &mut self.adam_m[ACTOR],
            v: &mut self.adam_v[ACTOR],
            target: Some((&mut self.targets[ACTOR], h.schedule.target)),
            lr: h.lr.1,
            step,
        };
        adam_polyak(vec![job], h.rule);
    }

    /// `actor`, `q1`, `q2`, `target_*` of each, `adam_m.*` and `adam_v.*` of each online network.
    fn export(&self) -> Vec<NamedArray> {
        let groups =
            [("", &self.nets), ("target_", &self.targets), ("adam_m.", &self.adam_m), ("adam_v.", &self.adam_v)];
        export_groups(&groups.map(|(p, g)| (p, g.as_slice())), &NAMES)
    }

    /// Replaces the state by `arrays` (as [`ActorCritic::export`] writes them) at `step`.
    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let nets = import_group("", &self.nets, NAMES, arrays)?;
        let targets = import_group("target_", &self.targets, NAMES, arrays)?;
        let m = import_group("adam_m.", &self.adam_m, NAMES, arrays)?;
        let v = import_group("adam_v.", &self.adam_v, NAMES, arrays)?;
        (self.nets, self.targets, self.adam_m, self.adam_v) = (nets, targets, m, v);
        self.core.step = step;
        // The latest actor statistics are not part of the state; they return at the next
        // actor update.
        self.last_actor = [0.0; 3];
        Ok(())
    }
}

/// What a TD3-style learner adds to the base: its networks' kind, its hyper-parameters and
/// its losses' gradients, and its online form.
pub(crate) trait Td3Style: Send {
    /// The network kind of the actor and the critics.
    type Net: Network;
    /// Names of the actor statistics: `[actor loss, behaviour cloning term, λ]`.
    const ACTOR_STATS: [&'static str; 3];
    /// The shared state.
    fn base(&self) -> &ActorCritic<Self::Net>;
    /// The shared state to change, and the fused path's gradients (the critics', the actor's).
    fn parts(&mut self) -> (&mut ActorCritic<Self::Net>, &[Self::Net; 2], &Self::Net);
    /// The hyper-parameters of the update's skeleton.
    fn hyper(&self) -> Hyper;
    /// Checks `batch` beyond its widths.
    fn check(&self, batch: &Batch) -> Result<()> {
        let _ = batch;
        Ok(())
    }
    /// The fused critic gradients at the current networks (into the learner's own buffers) and
    /// `[critic loss, mean Q]`; `noise` is the clipped smoothing noise (`b x A`).
    fn fused_critic(&mut self, batch: &Batch, noise: &[f32]) -> [f64; 2];
    /// The same by burn's autodiff: the gradients of Q1 and Q2, and the statistics.
    #[cfg(feature = "burn-reference")]
    fn burn_critic(&self, batch: &Batch, noise: &[f32]) -> Result<([Self::Net; 2], [f64; 2])>;
    /// The fused actor gradient at the current networks and the actor statistics.
    fn fused_actor(&mut self, batch: &Batch) -> [f64; 3];
    /// The same by burn's autodiff.
    #[cfg(feature = "burn-reference")]
    fn burn_actor(&self, batch: &Batch) -> Result<(Self::Net, [f64; 3])>;
    /// The online phase its losses read while fine-tuning; `None`: it has no online form.
    fn online_phase(&mut self) -> Option<&mut Option<OnlinePhase>> {
        None
    }
    /// How it explores online ([`Learner::exploration`]); `None`: not at all.
    fn online_exploration(&self) -> Option<Exploration> {
        None
    }
}

/// The critics' gradients of `t`'s batch into the learner's buffers (fused) or the base's, and
/// `[critic loss, mean Q]`.
fn critic_gradients<T: Td3Style>(learner: &mut T, h: &Hyper, batch: &Batch, t: u64) -> Result<[f64; 2]> {
    let base = learner.base();
    let noise = target_noise(base.seed, t, batch.size * base.core.action_dim, h.noise.0, h.noise.1);
    flush_subnormals(|| match h.backend {
        GradientBackend::Fused => Ok(learner.fused_critic(batch, &noise)),
        #[cfg(feature = "burn-reference")]
        _ => {
            let (g, stats) = learner.burn_critic(batch, &noise)?;
            learner.parts().0.critic_grads = g;
            Ok(stats)
        }
        #[cfg(not(feature = "burn-reference"))]
        other => Err(other.unavailable()),
    })
}

/// The actor's gradient into the learner's buffers (fused) or the base's, and its statistics.
fn actor_gradients<T: Td3Style>(learner: &mut T, h: &Hyper, batch: &Batch) -> Result<[f64; 3]> {
    flush_subnormals(|| match h.backend {
        GradientBackend::Fused => Ok(learner.fused_actor(batch)),
        #[cfg(feature = "burn-reference")]
        _ => {
            let (g, stats) = learner.burn_actor(batch)?;
            learner.parts().0.actor_grads = g;
            Ok(stats)
        }
        #[cfg(not(feature = "burn-reference"))]
        other => Err(other.unavailable()),
    })
}

impl<T: Td3Style> Learner for T {
    /// One step (see the module doc). Statistics: `critic_loss`, `q_mean` (before the step),
    /// and of the latest actor update: [`Td3Style::ACTOR_STATS`].
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let core = &self.base().core;
        check_batch(batch, core.obs_dim, core.action_dim)?;
        self.check(batch)?;
        let (h, t) = (self.hyper(), core.step + 1);
        let fused = h.backend == GradientBackend::Fused;
        let [critic_loss, q_mean] = critic_gradients(self, &h, batch, t)?;
        let actor_step = h.schedule.actor_step(t);
        let (base, critic_grads, _) = self.parts();
        base.step_critics(fused.then_some(critic_grads), &h, t, actor_step.is_some());
        if let Some(step) = actor_step {
            let stats = actor_gradients(self, &h, batch)?;
            let (base, _, actor_grads) = self.parts();
            base.last_actor = stats;
            base.step_actor(fused.then_some(actor_grads), &h, step);
        }
        let base = self.parts().0;
        base.core.step = t;
        let [actor_loss, bc, lambda] = base.last_actor;
        if !critic_loss.is_finite() || !actor_loss.is_finite() {
            return Err(LearnError::Dataset(format!(
                "training diverged at step {t}: critic loss {critic_loss}, actor loss {actor_loss} \
                 (check the reward scale and learning rates)"
            )));
        }
        let [a, b, l] = T::ACTOR_STATS;
        Ok(vec![("critic_loss", critic_loss), ("q_mean", q_mean), (a, actor_loss), (b, bc), (l, lambda)])
    }

    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let base = self.base();
        act(&base.nets[ACTOR], &base.core, observations)
    }

    /// `actor`, `q1`, `q2`, `target_*` of each, `adam_m.*` and `adam_v.*` of each online
    /// network.
    fn export(&self) -> Vec<NamedArray> {
        self.base().export()
    }

    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        self.parts().0.import(arrays, step)
    }

    fn core(&self) -> &LearnerCore {
        &self.base().core
    }

    fn core_mut(&mut self) -> &mut LearnerCore {
        let (base, _, _) = self.parts();
        &mut base.core
    }

    fn go_online(&mut self, phase: &OnlinePhase) -> Result<()> {
        *self.online_phase().ok_or_else(no_online_form)? = Some(*phase);
        Ok(())
    }

    fn exploration(&self) -> Exploration {
        self.online_exploration().unwrap_or_else(|| Exploration::none(self.base().core.action_dim))
    }
}
