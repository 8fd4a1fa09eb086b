//! The IQL agent: twin critics, value network and actor stored as one stack of four MLPs in
//! host memory. The gradients of an update come from one of two implementations
//! ([`GradientBackend`]): the fused CPU kernels of [`super::fused`], or burn's autodiff (on its CPU
//! backend or, with a cargo feature, a GPU), where every
//! layer of the four networks is one batched matmul and one backward pass over the sum of the
//! (independent) losses gives each network its own gradient. Adam and the Polyak update of the
//! target critics are shared.

#[cfg(feature = "burn-reference")]
use burn::tensor::activation::relu;
#[cfg(feature = "burn-reference")]
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{ActorKind, IqlConfig};
use super::fused;
#[cfg(feature = "burn-reference")]
use super::losses::{awr_deterministic_loss, awr_gaussian_loss, awr_weights, critic_loss, expectile_loss};
use super::nets::{ACTOR, NETS, Q1, Q2, STACK, VALUE};
use crate::backend::{Device, GradientBackend};
use crate::error::{LearnError, Result};
use crate::learner::{Learner, LearnerCore, Stats};
use crate::nets::adam::{adam_polyak_tensors, AdamRule, Polyak, TensorJob};
use crate::nets::host::{cosine_lr, flush_subnormals, Batch, Dropout, NamedArray};
use crate::nets::input::{act_input, check_batch};
use crate::nets::mlp::find;

/// Losses and statistics of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UpdateStats {
    /// Twin-critic loss.
    pub critic_loss: f64,
    /// Expectile value loss.
    pub value_loss: f64,
    /// AWR actor loss.
    pub actor_loss: f64,
    /// Mean of `Q1(s, a)` over the batch.
    pub q_mean: f64,
    /// Mean of `V(s)` over the batch.
    pub v_mean: f64,
    /// Mean AWR weight.
    pub weight_mean: f64,
}

impl UpdateStats {
    /// Field-wise sum (for averaging over a logging window).
    pub fn add(&mut self, o: &UpdateStats) {
        self.critic_loss += o.critic_loss;
        self.value_loss += o.value_loss;
        self.actor_loss += o.actor_loss;
        self.q_mean += o.q_mean;
        self.v_mean += o.v_mean;
        self.weight_mean += o.weight_mean;
    }
    /// Field-wise division.
    pub fn scale(&mut self, f: f64) {
        self.critic_loss *= f;
        self.value_loss *= f;
        self.actor_loss *= f;
        self.q_mean *= f;
        self.v_mean *= f;
        self.weight_mean *= f;
    }
}

/// IQL learner state: parameters, target critics, Adam moments and the step counter.
pub struct IqlAgent {
    cfg: IqlConfig,
    core: LearnerCore,
    total_steps: u64,
    /// Seed of the initialisation and of the actor's dropout masks.
    seed: u64,
    #[cfg_attr(not(feature = "burn-reference"), allow(dead_code))] // read by burn's gradients alone
    device: Device,
    /// Shapes of `params`: `[w0, b0, w1, b1, w2, b2]` stacked over the four networks
    /// (`[4, in, out]`, `[4, 1, out]`), plus `log_std` `[1, 1, A]` for a Gaussian actor.
    shapes: Vec<[usize; 3]>,
    /// Parameters in host memory (the optimiser updates them in one fused pass).
    params: Vec<Vec<f32>>,
    /// Target critics: the `Q1, Q2` slices (a prefix) of the first six params.
    target: Vec<Vec<f32>>,
    adam_m: Vec<Vec<f32>>,
    adam_v: Vec<Vec<f32>>,
    /// Buffers of the fused backend.
    workspace: fused::Workspace,
}

impl IqlAgent {
    /// A freshly initialised agent (PyTorch's default `Linear` initialisation, seeded).
    /// `total_steps` is the length of the actor's cosine schedule. `seed` also keys the actor's
    /// dropout masks, so a resumed run must be built with the seed of the original before
    /// [`Learner::import`].
    pub fn new(cfg: IqlConfig, obs_dim: usize, action_dim: usize, total_steps: u64, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (core, device, mut rng) =
            LearnerCore::start(obs_dim, action_dim, cfg.backend, seed ^ 0x1a2b_3c4d_5e6f_7788)?;
        let h = cfg.hidden_size;
        let inp = obs_dim + action_dim;
        let out = action_dim;
        let mut params = Vec::new();
        let mut shapes = Vec::new();
        // (padded in, padded out) of each layer.
        let dims = [(inp, h), (h, h), (h, out)];
        for (layer, &(din, dout)) in dims.iter().enumerate() {
            let mut w = vec![0f32; STACK * din * dout];
            let mut b = vec![0f32; STACK * dout];
            for k in 0..STACK {
                let (real_in, real_out) = real_dims(obs_dim, action_dim, h, layer, k);
                let bound = 1.0 / (real_in as f64).sqrt();
                for i in 0..real_in {
                    for j in 0..real_out {
                        w[k * din * dout + i * dout + j] = rng.random_range(-bound..bound) as f32;
                    }
                }
                for j in 0..real_out {
                    b[k * dout + j] = rng.random_range(-bound..bound) as f32;
                }
            }
            params.push(w);
            shapes.push([STACK, din, dout]);
            params.push(b);
            shapes.push([STACK, 1, dout]);
        }
        if cfg.actor == ActorKind::Gaussian {
            params.push(vec![0.0; action_dim]);
            shapes.push([1, 1, action_dim]);
        }
        let target = params[..6].iter().map(|p| p[..p.len() / STACK * 2].to_vec()).collect();
        let adam_m = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let adam_v = params.iter().map(|p| vec![0.0; p.len()]).collect();
        Ok(Self {
            cfg,
            core,
            total_steps: total_steps.max(1),
            seed,
            device,
            shapes,
            params,
            target,
            adam_m,
            adam_v,
            workspace: fused::Workspace::default(),
        })
    }

    /// Normalises raw observations (row-major) into `f32`.
    pub fn normalize(&self, obs: &[f64]) -> Vec<f32> {
        self.core.obs_norm.apply(obs, self.core.obs_dim)
    }

    /// Hyper-parameters.
    pub fn config(&self) -> &IqlConfig {
        &self.cfg
    }
    /// Length of the cosine schedule.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }

    /// The actor's dropout masks for the update after `self.core.step` steps, `rows` batch rows
    /// (none when `actor_dropout` is 0). Drawn from a ChaCha8 stream keyed by the seed and the
    /// step, so they need no state of their own: a resumed run draws an uninterrupted one's.
    fn actor_dropout(&self, rows: usize) -> Option<Dropout> {
        (self.cfg.actor_dropout > 0.0).then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xd209_0a7c_7e11_0003);
            rng.set_stream(self.core.step);
            Dropout::draw(self.cfg.actor_dropout, rows, self.cfg.hidden_size, &mut rng)
        })
    }

    /// The first `slices` networks of stacked parameter `i`, as a tensor.
    #[cfg(feature = "burn-reference")]
    fn tensor(&self, i: usize, slices: usize) -> Tensor<3> {
        let [k, r, c] = self.shapes[i];
        let k = slices.min(k);
        let v = self.params[i][..k * r * c].to_vec();
        Tensor::from_data(TensorData::new(v, [k, r, c]), &self.device)
    }

    #[cfg(all(test, feature = "burn-reference"))]
    fn slice_tensors(&self, slice: usize, count: usize) -> Vec<Tensor<3>> {
        (0..6)
            .map(|i| {
                let [_, r, c] = self.shapes[i];
                let v = self.params[i][slice * r * c..(slice + count) * r * c].to_vec();
                Tensor::from_data(TensorData::new(v, [count, r, c]), &self.device)
            })
            .collect()
    }

    #[cfg(feature = "burn-reference")]
    fn input(&self, rows: usize, obs: &[f32], actions: Option<&[f32]>, copies: usize, with_action: usize) -> Tensor<3> {
        // `copies` slices of `[obs, action]` rows; the first `with_action` carry the action,
        // the others zeros in its place.
        let x: Vec<f32> =
            (0..copies).flat_map(|k| self.host_input(rows, obs, actions.filter(|_| k < with_action))).collect();
        let w = self.core.obs_dim + self.core.action_dim;
        Tensor::from_data(TensorData::new(x, [copies, rows, w]), &self.device)
    }

    /// One IQL gradient step on `batch`: value expectile regression toward the target
    /// critics, twin-critic regression toward `r + γ (1 - d) V(s')`, advantage-weighted
    /// regression of the actor, Adam on all, then the Polyak update of the target critics.
    /// The gradients come from [`GradientBackend`]'s implementation; the rest is shared.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        check_batch(batch, self.core.obs_dim, self.core.action_dim)?;
        let (grads, s) = flush_subnormals(|| self.gradients(batch))?;
        self.core.step += 1;
        self.apply(&grads);
        if self.cfg.backend == GradientBackend::Fused {
            self.workspace.grads = grads;
        }
        let stats = UpdateStats {
            critic_loss: s[0],
            value_loss: s[1],
            actor_loss: s[2],
            q_mean: s[3],
            v_mean: s[4],
            weight_mean: s[5],
        };
        if !stats.critic_loss.is_finite() || !stats.value_loss.is_finite() || !stats.actor_loss.is_finite() {
            return Err(LearnError::Dataset(format!(
                "training diverged at step {}: losses {stats:?} (check reward scale and learning rates)",
                self.core.step
            )));
        }
        Ok(stats)
    }

    /// The gradients of the summed losses (laid out as the parameters) and the statistics
    /// `[critic loss, value loss, actor loss, mean Q1, mean V, mean weight]`.
    fn gradients(&mut self, batch: &Batch) -> Result<(Vec<Vec<f32>>, [f64; 6])> {
        let dropout = self.actor_dropout(batch.size);
        match self.cfg.backend {
            GradientBackend::Fused => {
                let dims =
                    fused::Dims { obs: self.core.obs_dim, act: self.core.action_dim, hidden: self.cfg.hidden_size };
                let (p, t) = (&self.params, &self.target);
                let stats = fused::gradients(dims, &self.cfg, p, t, batch, dropout.as_ref(), &mut self.workspace);
                Ok((std::mem::take(&mut self.workspace.grads), stats))
            }
            #[cfg(feature = "burn-reference")]
            GradientBackend::Burn | GradientBackend::Wgpu | GradientBackend::Cuda => {
                self.burn_gradients(batch, dropout.as_ref())
            }
            #[cfg(not(feature = "burn-reference"))]
            other => Err(other.unavailable()),
        }
    }

    /// [`IqlAgent::gradients`] by burn's autodiff: one forward of the four stacked networks
    /// (`dropout` on the actor's hidden layers), one backward over the sum of their
    /// (independent) losses.
    #[cfg(feature = "burn-reference")]
    fn burn_gradients(&self, batch: &Batch, dropout: Option<&Dropout>) -> Result<(Vec<Vec<f32>>, [f64; 6])> {
        let b = batch.size;
        let a = self.core.action_dim;
        let dev = &self.device;
        let x = self.input(b, &batch.observations, Some(&batch.actions), STACK, 2);
        let xn = self.input(b, &batch.next_observations, None, 1, 0);
        let col = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [b, 1]), dev);
        let rewards = col(&batch.rewards);
        let not_done = col(&batch.not_done);
        let actions = Tensor::<2>::from_data(TensorData::new(batch.actions.clone(), [b, a]), dev);

        // Targets, without autodiff.
        let target: Vec<Tensor<3>> = (0..6)
            .map(|i| {
                let [_, r, c] = self.shapes[i];
                Tensor::from_data(TensorData::new(self.target[i].clone(), [2, r, c]), dev)
            })
            .collect();
        let tq = mlp(&target, x.clone().narrow(0, 0, 2));
        let tq1 = tq.clone().narrow(0, 0, 1).narrow(2, 0, 1).reshape([b, 1]);
        let tq2 = tq.narrow(0, 1, 1).narrow(2, 0, 1).reshape([b, 1]);
        let q_target = tq1.min_pair(tq2);
        let current: Vec<Tensor<3>> = (0..self.params.len()).map(|i| self.tensor(i, STACK)).collect();
        let vparams: Vec<Tensor<3>> = current[..6].iter().map(|p| p.clone().narrow(0, VALUE, 1)).collect();
        let v_next = mlp(&vparams, xn).narrow(2, 0, 1).reshape([b, 1]);
        let y = rewards + not_done * v_next.mul_scalar(self.cfg.discount);

        let tracked: Vec<Tensor<3>> = current.into_iter().map(|p| p.autodiff().require_grad()).collect();
        // The actor's masks in its slice of the stack, ones in the others'.
        let h = self.cfg.hidden_size;
        let masks = dropout.map(|m| {
            [&m.h1, &m.h2].map(|mask| {
                let mut v = vec![1f32; STACK * b * h];
                v[ACTOR * b * h..].copy_from_slice(mask);
                Tensor::<3>::from_data(TensorData::new(v, [STACK, b, h]), dev)
            })
        });
        let out = mlp_dropout(&tracked[..6], x, masks);
        let pick = |k: usize| out.clone().narrow(0, k, 1).narrow(2, 0, 1).reshape([b, 1]);
        let (q1, q2, v) = (pick(Q1), pick(Q2), pick(VALUE));
        let mean = out.narrow(0, ACTOR, 1).reshape([b, a]).tanh();

        let value_loss = expectile_loss(q_target.clone(), v.clone(), self.cfg.expectile);
        let critic = critic_loss(q1.clone(), q2, y);
        let adv = q_target - v.clone().detach().inner();
        let weights = awr_weights(adv, self.cfg.temperature, self.cfg.max_weight);
        let actor_loss = match self.cfg.actor {
            ActorKind::Deterministic => awr_deterministic_loss(weights.clone(), mean, actions),
            ActorKind::Gaussian => {
                let log_std = tracked[6].clone().reshape([1, a]).clamp(self.cfg.log_std_min, self.cfg.log_std_max);
                awr_gaussian_loss(weights.clone(), mean, log_std, actions)
            }
        };
        let stats = Tensor::cat(
            vec![
                critic.clone().detach().inner(),
                value_loss.clone().detach().inner(),
                actor_loss.clone().detach().inner(),
                q1.detach().inner().mean(),
                v.detach().inner().mean(),
                weights.mean(),
            ],
            0,
        );
        let total = value_loss + critic + actor_loss;
        let mut grads = total.backward();
        let internal = |what: String| LearnError::Config(format!("internal: {what}"));
        let grads = tracked
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let g = p.grad_remove(&mut grads).ok_or_else(|| internal(format!("no gradient for parameter {i}")))?;
                g.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("gradient {i}: {e:?}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let s = stats.into_data().try_to_vec::<f32>().map_err(|e| internal(format!("reading statistics: {e:?}")))?;
        Ok((grads, std::array::from_fn(|i| s[i] as f64)))
    }

    /// Adam on every parameter (one learning rate per stacked network, the actor's on its
    /// cosine schedule) and the Polyak update of the target critics, in one parallel pass.
    fn apply(&mut self, grads: &[Vec<f32>]) {
        let actor_lr = if self.cfg.cosine_actor_lr {
            cosine_lr(self.cfg.actor_lr, self.core.step - 1, self.total_steps)
        } else {
            self.cfg.actor_lr
        };
        let lrs = [self.cfg.critic_lr, self.cfg.critic_lr, self.cfg.value_lr, actor_lr];
        let step = self.core.step;
        let mut jobs: Vec<TensorJob> =
            lrs.iter().map(|&lr| TensorJob { tensors: Vec::new(), order: Polyak::After, lr, step }).collect();
        let mut all_targets = self.target.iter_mut();
        let arrays = self.params.iter_mut().zip(grads).zip(&mut self.adam_m).zip(&mut self.adam_v);
        for (i, (((p, g), m), v)) in arrays.enumerate() {
            if i >= 6 {
                // `log_std`, the actor's own tensor.
                jobs[ACTOR].tensors.push((p, g, m, v, None));
                continue;
            }
            // The six stacked tensors hold one block per network; the targets, the critics'.
            let block = p.len() / STACK;
            let mut targets = all_targets.next().map(|t| t.chunks_mut(block));
            let blocks = p.chunks_mut(block).zip(g.chunks(block)).zip(m.chunks_mut(block)).zip(v.chunks_mut(block));
            for (k, (((p, g), m), v)) in blocks.enumerate() {
                let target = if matches!(k, Q1 | Q2) { targets.as_mut().and_then(|t| t.next()) } else { None };
                jobs[k].tensors.push((p, g, m, v, target));
            }
        }
        let cfg = &self.cfg;
        adam_polyak_tensors(
            jobs,
            AdamRule { beta1: cfg.adam_beta1, beta2: cfg.adam_beta2, eps: cfg.adam_eps, tau: cfg.tau },
        );
    }

    /// Stacked network `slice`'s output on `x` (`rows` rows of the stack's input width,
    /// row-major), `rows x` its output width, on the host: the same gemm products, bias adds
    /// and ReLUs as burn's forward of [`mlp`].
    fn host_mlp(&self, slice: usize, x: &[f32], rows: usize) -> Vec<f32> {
        let mut h = x.to_vec();
        let mut width = self.shapes[0][1];
        for layer in 0..3 {
            let [_, r, c] = self.shapes[2 * layer];
            debug_assert_eq!(r, width);
            let w = &self.params[2 * layer][slice * r * c..(slice + 1) * r * c];
            let b = &self.params[2 * layer + 1][slice * c..(slice + 1) * c];
            let mut out = vec![0f32; rows * c];
            crate::nets::host::matmul(
                &mut out,
                c,
                crate::nets::host::Mat::row_major(&h, rows, r),
                crate::nets::host::Mat::row_major(w, r, c),
                false,
            );
            for row in out.chunks_mut(c) {
                for (y, bias) in row.iter_mut().zip(b) {
                    *y += bias;
                    if layer < 2 {
                        *y = y.max(0.0);
                    }
                }
            }
            (h, width) = (out, c);
        }
        h
    }

    /// Deterministic actions `tanh(μ(s))` for `n` raw observations (row-major, `n x obs_dim`).
    pub fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        let obs = act_input(&self.core.obs_norm, observations, self.core.obs_dim)?;
        let n = observations.len() / self.core.obs_dim;
        let x = self.host_input(n, &obs, None);
        Ok(self.host_mlp(ACTOR, &x, n).into_iter().map(|x| x.tanh() as f64).collect())
    }

    /// `rows` rows of the stack's input width: the observations, then the actions (zeros
    /// without them); one slice of [`IqlAgent::input`].
    fn host_input(&self, rows: usize, obs: &[f32], actions: Option<&[f32]>) -> Vec<f32> {
        let (o, a) = (self.core.obs_dim, self.core.action_dim);
        let mut x = vec![0f32; rows * (o + a)];
        for (r, dst) in x.chunks_mut(o + a).enumerate() {
            dst[..o].copy_from_slice(&obs[r * o..(r + 1) * o]);
            if let Some(act) = actions {
                dst[o..].copy_from_slice(&act[r * a..(r + 1) * a]);
            }
        }
        x
    }

    /// `V(s)` and `min(Q1, Q2)(s, a)` of the online networks, for inspection and tests.
    pub fn values(&self, observations: &[f64], actions: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let n = observations.len() / self.core.obs_dim;
        let obs = self.normalize(observations);
        let act: Vec<f32> = actions.iter().map(|&x| x as f32).collect();
        let (with, without) = (self.host_input(n, &obs, Some(&act)), self.host_input(n, &obs, None));
        let width = self.shapes[4][2]; // the output layer's, padded to the actor's
        let first = |out: Vec<f32>| -> Vec<f32> { out.chunks(width).map(|row| row[0]).collect() };
        let (q1, q2) = (first(self.host_mlp(Q1, &with, n)), first(self.host_mlp(Q2, &with, n)));
        let v = first(self.host_mlp(VALUE, &without, n));
        Ok((v.iter().map(|&x| x as f64).collect(), q1.iter().zip(&q2).map(|(a, b)| a.min(*b) as f64).collect()))
    }

    /// The tensors of group `g` (`slices` stacked networks), named per network and layer in
    /// PyTorch's layout (the stack's padding is left out).
    fn export_group(&self, prefix: &str, g: &[Vec<f32>], slices: usize, out: &mut Vec<NamedArray>) {
        let h = self.cfg.hidden_size;
        for k in 0..slices {
            for layer in 0..3 {
                let [_, din, dout] = self.shapes[2 * layer];
                let (ri, ro) = real_dims(self.core.obs_dim, self.core.action_dim, h, layer, k);
                let w = &g[2 * layer][k * din * dout..(k + 1) * din * dout];
                let weight = (0..ro).flat_map(|j| (0..ri).map(move |i| w[i * dout + j])).collect();
                let bias = g[2 * layer + 1][k * dout..k * dout + ro].to_vec();
                let name = format!("{prefix}{}.{layer}", NETS[k]);
                out.push(NamedArray { name: format!("{name}.weight"), shape: vec![ro, ri], values: weight });
                out.push(NamedArray { name: format!("{name}.bias"), shape: vec![ro], values: bias });
            }
        }
        if slices == STACK && g.len() > 6 {
            out.push(NamedArray {
                name: format!("{prefix}actor.log_std"),
                shape: vec![self.core.action_dim],
                values: g[6].clone(),
            });
        }
    }

    /// Reads group `g` back from `arrays` (see [`IqlAgent::export_group`]).
    fn import_group(&self, prefix: &str, arrays: &[NamedArray], g: &mut [Vec<f32>], slices: usize) -> Result<()> {
        let h = self.cfg.hidden_size;
        for k in 0..slices {
            for layer in 0..3 {
                let [_, din, dout] = self.shapes[2 * layer];
                let (ri, ro) = real_dims(self.core.obs_dim, self.core.action_dim, h, layer, k);
                let name = format!("{prefix}{}.{layer}", NETS[k]);
                let w = find(arrays, &format!("{name}.weight"), &[ro, ri])?;
                let b = find(arrays, &format!("{name}.bias"), &[ro])?;
                let dst = &mut g[2 * layer][k * din * dout..(k + 1) * din * dout];
                dst.fill(0.0);
                for j in 0..ro {
                    for i in 0..ri {
                        dst[i * dout + j] = w[j * ri + i];
                    }
                }
                let dst = &mut g[2 * layer + 1][k * dout..(k + 1) * dout];
                dst.fill(0.0);
                dst[..ro].copy_from_slice(b);
            }
        }
        if slices == STACK && g.len() > 6 {
            g[6].copy_from_slice(find(arrays, &format!("{prefix}actor.log_std"), &[self.core.action_dim])?);
        }
        Ok(())
    }
}

/// `(in, out)` widths of layer `layer` of stacked network `k` without the stack's padding.
fn real_dims(obs_dim: usize, action_dim: usize, hidden: usize, layer: usize, k: usize) -> (usize, usize) {
    let real_in = match (layer, k) {
        (0, Q1 | Q2) => obs_dim + action_dim,
        (0, _) => obs_dim,
        _ => hidden,
    };
    let real_out = match (layer, k) {
        (2, ACTOR) => action_dim,
        (2, _) => 1,
        _ => hidden,
    };
    (real_in, real_out)
}

impl Learner for IqlAgent {
    fn update(&mut self, batch: &Batch) -> Result<Stats> {
        let s = IqlAgent::update(self, batch)?;
        let lr = if self.cfg.cosine_actor_lr {
            cosine_lr(self.cfg.actor_lr, self.core.step, self.total_steps)
        } else {
            self.cfg.actor_lr
        };
        Ok(vec![
            ("critic_loss", s.critic_loss),
            ("value_loss", s.value_loss),
            ("actor_loss", s.actor_loss),
            ("q_mean", s.q_mean),
            ("v_mean", s.v_mean),
            ("weight_mean", s.weight_mean),
            ("actor_lr", lr),
        ])
    }
    fn act(&self, observations: &[f64]) -> Result<Vec<f64>> {
        IqlAgent::act(self, observations)
    }
    /// Parameters `q1.*, q2.*, value.*, actor.*` (and `actor.log_std`), `target_q1.*,
    /// target_q2.*`, and the Adam moments `adam_m.*`, `adam_v.*` of the parameters.
    fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.export_group("", &self.params, STACK, &mut out);
        self.export_group("target_", &self.target, 2, &mut out);
        self.export_group("adam_m.", &self.adam_m, STACK, &mut out);
        self.export_group("adam_v.", &self.adam_v, STACK, &mut out);
        out
    }
    /// The IQL authors' fine-tuning (`train_finetune.py` with its `antmaze_finetune_config`,
    /// as CORL's `finetune/iql.py`): the same update, the actor's learning rate constant
    /// (`opt_decay_schedule=None`).
    fn go_online(&mut self, _phase: &crate::learner::OnlinePhase) -> Result<()> {
        self.cfg.cosine_actor_lr = false;
        Ok(())
    }
    /// A Gaussian actor samples itself (its clamped log-std); a deterministic one adds noise of
    /// std 0.03 clipped at 0.5 (CORL's `expl_noise`, `noise_clip`).
    fn exploration(&self) -> crate::learner::Exploration {
        match self.cfg.actor {
            ActorKind::Gaussian => {
                let (lo, hi) = (self.cfg.log_std_min, self.cfg.log_std_max);
                let std = self.params[6].iter().map(|&l| (l as f64).clamp(lo, hi).exp()).collect();
                crate::learner::Exploration { std, clip: f64::INFINITY }
            }
            ActorKind::Deterministic => {
                crate::learner::Exploration { std: vec![0.03; self.core.action_dim], clip: 0.5 }
            }
        }
    }
    fn import(&mut self, arrays: &[NamedArray], step: u64) -> Result<()> {
        let mut params = self.params.clone();
        let mut target = self.target.clone();
        let mut m = self.adam_m.clone();
        let mut v = self.adam_v.clone();
        self.import_group("", arrays, &mut params, STACK)?;
        self.import_group("target_", arrays, &mut target, 2)?;
        self.import_group("adam_m.", arrays, &mut m, STACK)?;
        self.import_group("adam_v.", arrays, &mut v, STACK)?;
        (self.params, self.target, self.adam_m, self.adam_v, self.core.step) = (params, target, m, v, step);
        Ok(())
    }
    fn core(&self) -> &LearnerCore {
        &self.core
    }
    fn core_mut(&mut self) -> &mut LearnerCore {
        &mut self.core
    }
}

#[cfg(feature = "burn-reference")]
fn mlp(p: &[Tensor<3>], x: Tensor<3>) -> Tensor<3> {
    mlp_dropout(p, x, None)
}

/// [`mlp`] with each hidden layer's ReLU output multiplied by its mask (inverted dropout).
#[cfg(feature = "burn-reference")]
fn mlp_dropout(p: &[Tensor<3>], x: Tensor<3>, masks: Option<[Tensor<3>; 2]>) -> Tensor<3> {
    let [m1, m2] = masks.map_or([None, None], |m| m.map(Some));
    let drop = |h: Tensor<3>, m: Option<Tensor<3>>| match m {
        Some(m) => h * m,
        None => h,
    };
    let h = drop(relu(x.matmul(p[0].clone()) + p[1].clone()), m1);
    let h = drop(relu(h.matmul(p[2].clone()) + p[3].clone()), m2);
    h.matmul(p[4].clone()) + p[5].clone()
}

#[cfg(test)]
#[cfg(feature = "burn-reference")]
mod tests {
    use super::*;
    use crate::nets::testing::random_batch;

    fn agent(actor: ActorKind, backend: GradientBackend) -> IqlAgent {
        agent_with_dropout(actor, backend, 0.0)
    }

    fn agent_with_dropout(actor: ActorKind, backend: GradientBackend, actor_dropout: f64) -> IqlAgent {
        // A high temperature spreads the AWR weights, so clipped and unclipped rows both occur.
        let cfg = IqlConfig {
            hidden_size: 24,
            actor,
            backend,
            temperature: 8.0,
            max_weight: 20.0,
            actor_dropout,
            ..IqlConfig::default()
        };
        IqlAgent::new(cfg, 5, 2, 1000, 3).unwrap()
    }

    /// The host forward gives burn's actions and values bit for bit, at every batch size the
    /// evaluation uses and after training has moved the weights.
    #[test]
    fn the_host_forward_equals_burns_bit_for_bit() {
        let wide = |actor| {
            let cfg = IqlConfig { actor, ..IqlConfig::default() }; // 256 units, as runs have
            IqlAgent::new(cfg, 5, 2, 1000, 3).unwrap()
        };
        let agents = [ActorKind::Deterministic, ActorKind::Gaussian]
            .into_iter()
            .flat_map(|actor| [(actor, agent(actor, GradientBackend::Fused)), (actor, wide(actor))]);
        for (actor, mut ag) in agents {
            for round in 0..2 {
                for rows in [1usize, 7, 10, 100, 256, 1000] {
                    let mut rng = ChaCha8Rng::seed_from_u64(rows as u64 + 17 * round);
                    let obs: Vec<f64> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
                    let host = ag.act(&obs).unwrap();
                    let t = mlp(&ag.slice_tensors(ACTOR, 1), ag.input(rows, &ag.normalize(&obs), None, 1, 0));
                    let burn = t.reshape([rows, 2]).tanh().into_data().try_to_vec::<f32>().unwrap();
                    let burn: Vec<f64> = burn.into_iter().map(|v| v as f64).collect();
                    assert_eq!(host, burn, "{actor:?}, {rows} rows, round {round}");
                    let acts: Vec<f64> = (0..rows * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let a32: Vec<f32> = acts.iter().map(|&v| v as f32).collect();
                    let stacked = ag.input(rows, &ag.normalize(&obs), Some(&a32), 3, 2);
                    let out = mlp(&ag.slice_tensors(0, 3), stacked).narrow(2, 0, 1).into_data();
                    let out = out.try_to_vec::<f32>().unwrap();
                    let q: Vec<f64> = (0..rows).map(|i| out[i].min(out[rows + i]) as f64).collect();
                    let v: Vec<f64> = (0..rows).map(|i| out[2 * rows + i] as f64).collect();
                    assert_eq!(ag.values(&obs, &acts).unwrap(), (v, q), "values, {rows} rows");
                }
                let mut rng = ChaCha8Rng::seed_from_u64(1000 + round);
                for _ in 0..20 {
                    ag.update(&random_batch(&mut rng, 64, 5, 2)).unwrap();
                }
            }
        }
    }

    fn assert_close(what: &str, a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(1e-3f32, |m, x| m.max(x.abs()));
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-4 * scale, "{what}[{i}]: fused {x} vs burn {y} (scale {scale})");
        }
    }

    /// burn's backends compiled into this build: the CPU one, and each GPU one whose cargo
    /// feature is on (`cargo test -p seabo-learn --features wgpu` checks that path too).
    fn burn_backends() -> Vec<GradientBackend> {
        let mut v = vec![GradientBackend::Burn];
        if cfg!(feature = "wgpu") {
            v.push(GradientBackend::Wgpu);
        }
        if cfg!(feature = "cuda") {
            v.push(GradientBackend::Cuda);
        }
        v
    }

    /// The hand-written gradients equal burn's autodiff of the same losses, on every device,
    /// with and without the actor's dropout (both draw the same masks).
    #[test]
    fn fused_gradients_match_burn_autodiff() {
        for backend in burn_backends() {
            for (actor, dropout) in [
                (ActorKind::Deterministic, 0.0),
                (ActorKind::Gaussian, 0.0),
                (ActorKind::Deterministic, 0.3),
                (ActorKind::Gaussian, 0.3),
            ] {
                let mut fused = agent_with_dropout(actor, GradientBackend::Fused, dropout);
                let burn = agent_with_dropout(actor, backend, dropout);
                let mut rng = ChaCha8Rng::seed_from_u64(9);
                for size in [1, 17, 64] {
                    let batch = random_batch(&mut rng, size, 5, 2);
                    let masks = burn.actor_dropout(size);
                    assert_eq!(masks, fused.actor_dropout(size), "both backends draw the same masks");
                    assert_eq!(masks.is_some(), dropout > 0.0);
                    let (want, want_stats) = burn.burn_gradients(&batch, masks.as_ref()).unwrap();
                    let (got, got_stats) = fused.gradients(&batch).unwrap();
                    let what = format!("{backend:?} {actor:?} dropout {dropout} batch {size}");
                    assert_eq!(got.len(), want.len());
                    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                        assert!(w.iter().any(|&x| x != 0.0), "{what}: burn gradient {i} is all zero");
                        assert_close(&format!("{what} gradient {i}"), g, w);
                    }
                    for (g, w) in got_stats.iter().zip(&want_stats) {
                        assert!(
                            (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
                            "{what}: stats {got_stats:?} vs {want_stats:?}"
                        );
                    }
                    fused.workspace.grads = got;
                }
            }
        }
    }

    /// A short run gives the same parameters with either backend.
    #[test]
    fn backends_train_alike() {
        let mut runs = [GradientBackend::Fused, GradientBackend::Burn].map(|b| agent(ActorKind::Deterministic, b));
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let batches: Vec<Batch> = (0..20).map(|_| random_batch(&mut rng, 32, 5, 2)).collect();
        for r in runs.iter_mut() {
            for b in &batches {
                r.update(b).unwrap();
            }
        }
        let [fused, burn] = &runs;
        for (i, (f, b)) in fused.params.iter().zip(&burn.params).enumerate() {
            assert!((0..f.len()).any(|j| f[j] != fused_initial(i)[j]), "parameter {i} never moved");
            for (j, (x, y)) in f.iter().zip(b).enumerate() {
                assert!((x - y).abs() < 1e-4, "parameter {i}[{j}]: fused {x} vs burn {y}");
            }
        }
        for (f, b) in fused.target.iter().zip(&burn.target) {
            assert!(f.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4));
        }
    }

    /// Dropout changes the actor's gradients only; its masks drop about `rate` of the units,
    /// are a function of the seed and the step, and differ from step to step.
    #[test]
    fn actor_dropout_masks_the_actor_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let batch = random_batch(&mut rng, 64, 5, 2);
        let mut plain = agent(ActorKind::Deterministic, GradientBackend::Fused);
        let mut dropped = agent_with_dropout(ActorKind::Deterministic, GradientBackend::Fused, 0.25);
        let m = dropped.actor_dropout(64).unwrap();
        let kept = 1.0 / 0.75f32;
        for mask in [&m.h1, &m.h2] {
            assert_eq!(mask.len(), 64 * 24);
            assert!(mask.iter().all(|&x| x == 0.0 || x == kept));
            let rate = mask.iter().filter(|&&x| x == 0.0).count() as f64 / mask.len() as f64;
            assert!((rate - 0.25).abs() < 0.04, "dropped {rate}");
        }
        assert_ne!(m.h1, m.h2);
        let (g_plain, _) = plain.gradients(&batch).unwrap();
        let (g_drop, _) = dropped.gradients(&batch).unwrap();
        for (i, (p, d)) in g_plain.iter().zip(&g_drop).enumerate() {
            let n = p.len() / STACK;
            assert_eq!(p[..ACTOR * n], d[..ACTOR * n], "parameter {i}: the critics' and value's gradients");
            assert_ne!(p[ACTOR * n..], d[ACTOR * n..], "parameter {i}: the actor's gradients");
        }
        dropped.update(&batch).unwrap();
        assert_ne!(dropped.actor_dropout(64).unwrap(), m, "step 1 draws other masks");
        let mut again = agent_with_dropout(ActorKind::Deterministic, GradientBackend::Fused, 0.25);
        again.update(&batch).unwrap();
        assert_eq!(again.actor_dropout(64), dropped.actor_dropout(64), "same seed and step, same masks");
        assert_eq!(again.params, dropped.params);
    }

    fn fused_initial(i: usize) -> Vec<f32> {
        agent(ActorKind::Deterministic, GradientBackend::Fused).params[i].clone()
    }
}
