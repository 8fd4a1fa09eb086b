//! CQL's gradients on host buffers, for the CPU: every derivative written out by hand, no
//! autodiff graph, buffers reused across updates.
//!
//! The actor runs once on `s` and once on `s'` (side by side); every sample the update needs
//! (the policy loss's, the TD target's, the penalty's `n_actions` at `s` and at `s'`) is drawn
//! from those two outputs, since a repeated state gives the same mean and standard deviation.
//! Each critic then runs on its own thread: its target on `[s', a']`, itself on one matrix of
//! the data rows and the `3 n_actions` penalty rows per state, and on `[s, π(s)]`. After the TD
//! target and the policy's `min(Q1, Q2)` couple them, each critic's backward (its parameter
//! gradients from the data and penalty rows; the action gradient at `[s, π(s)]` without
//! parameter gradients, which CORL computes and throws away) runs on its thread again, and the
//! actor's backward follows.
//!
//! The math is [`super::agent`]'s losses; the tests check these gradients against burn's
//! autodiff ([`super::reference`]).

use super::config::CqlConfig;
use super::policy::{self, Samples};
use super::state::{named_stats, Draws, State, Trained, ALPHA_PRIME_MAX, LOG_ALPHA, LOG_ALPHA_PRIME};
use crate::learner::Stats;
use crate::nets::deep_mlp::{backward, forward, Acts, DeepMlp, Scratch};
use crate::nets::host::{flush_subnormals, Batch, Mat};

/// Buffers of one update.
pub(crate) struct Workspace {
    /// The actor's forward on `s` and on `s'`.
    actor_s: Acts,
    actor_s2: Acts,
    /// Samples: the policy loss's at `s`, the penalty's at `s` and at `s'`, the TD target's.
    pi: Samples,
    current: Samples,
    next_repeat: Samples,
    next: Samples,
    /// The critics' inputs: data and penalty rows, `[s, π(s)]`, `[s', a']`.
    x: Vec<f32>,
    x_policy: Vec<f32>,
    x_target: Vec<f32>,
    /// The TD target of each row.
    y: Vec<f32>,
    critics: [CriticBuffers; 2],
    /// The policy loss's gradient with respect to the actions, and to the actor's output.
    d_action: Vec<f32>,
    d_out: Vec<f32>,
    actor_scratch: Scratch,
    /// The gradients of every trained value.
    pub grads: Trained,
}

impl Workspace {
    pub fn new(like: &Trained) -> Self {
        Self {
            actor_s: Acts::default(),
            actor_s2: Acts::default(),
            pi: Samples::default(),
            current: Samples::default(),
            next_repeat: Samples::default(),
            next: Samples::default(),
            x: Vec::new(),
            x_policy: Vec::new(),
            x_target: Vec::new(),
            y: Vec::new(),
            critics: Default::default(),
            d_action: Vec::new(),
            d_out: Vec::new(),
            actor_scratch: Scratch::default(),
            grads: like.zeros_like(),
        }
    }
}

/// Buffers of one critic.
#[derive(Default)]
struct CriticBuffers {
    /// Its target's forward on `[s', a']`, its forward on the data and penalty rows and on
    /// `[s, π(s)]`.
    target: Acts,
    online: Acts,
    policy: Acts,
    /// Its loss's gradient with respect to its outputs on the data and penalty rows, and the
    /// policy loss's on `[s, π(s)]`.
    dq: Vec<f32>,
    dq_policy: Vec<f32>,
    /// The policy loss's gradient with respect to the actions of `[s, π(s)]` through it.
    dx: Vec<f32>,
    /// The log-sum-exp terms of one state, each with its row.
    terms: Vec<(f32, usize)>,
    scratch: Scratch,
    /// `[mean (Q - y)², mean clipped penalty difference, mean Q(s, a)]`.
    stats: [f64; 3],
}

/// Appends the rows `[obs_r, actions_{r·k + i}]` (`i < k`) of each observation row `r`.
fn append_rows(dst: &mut Vec<f32>, obs: &[f32], o: usize, actions: &[f32], a: usize, k: usize) {
    for (r, s) in obs.chunks_exact(o).enumerate() {
        for i in 0..k {
            dst.extend_from_slice(s);
            dst.extend_from_slice(&actions[(r * k + i) * a..(r * k + i + 1) * a]);
        }
    }
}

/// Runs `f` for critic 0 on `first` and critic 1 on `second`, one thread each, subnormals
/// flushed.
fn side_by_side<A: Send>(first: A, second: A, f: impl Fn(usize, A) + Sync) {
    rayon::join(|| flush_subnormals(|| f(0, first)), || flush_subnormals(|| f(1, second)));
}

/// Every trained value's gradient at `st` (into `ws.grads`), and the statistics of
/// [`crate::learner::Learner::update`].
pub(crate) fn gradients(cfg: &CqlConfig, st: &State, batch: &Batch, d: &Draws, ws: &mut Workspace) -> Stats {
    let p = &st.trained;
    let (b, o, n) = (batch.size, p.actor.net.input, cfg.n_actions);
    let a = p.actor.net.output / 2;
    let scalars = p.actor.scalars();
    let alpha = if cfg.auto_entropy { p.duals[LOG_ALPHA].exp() } else { 1.0 } * cfg.alpha_multiplier as f32;

    // The actor on `s` and `s'`, and its samples.
    let Workspace { actor_s, actor_s2, pi, current, next_repeat, next, .. } = ws;
    let actor = &p.actor.net;
    rayon::join(
        || flush_subnormals(|| forward(actor, Mat::row_major(&batch.observations, b, o), actor_s)),
        || flush_subnormals(|| forward(actor, Mat::row_major(&batch.next_observations, b, o), actor_s2)),
    );
    let k_next = if cfg.max_target_backup { n } else { 1 };
    policy::sample(&actor_s.out, a, 1, &d.pi, scalars, pi);
    policy::sample(&actor_s.out, a, n, &d.current, scalars, current);
    policy::sample(&actor_s2.out, a, n, &d.next_repeat, scalars, next_repeat);
    policy::sample(&actor_s2.out, a, k_next, &d.next, scalars, next);

    // The critics' inputs: `[s, a]`, then per state its random, next-state and current
    // policy actions (the order of [`critic_loss`]'s rows), `[s, π(s)]`, `[s', a']`.
    let (s, s2) = (&batch.observations, &batch.next_observations);
    ws.x.clear();
    append_rows(&mut ws.x, s, o, &batch.actions, a, 1);
    for actions in [&d.random, &ws.next_repeat.actions, &ws.current.actions] {
        append_rows(&mut ws.x, s, o, actions, a, n);
    }
    ws.x_policy.clear();
    append_rows(&mut ws.x_policy, s, o, &ws.pi.actions, a, 1);
    ws.x_target.clear();
    append_rows(&mut ws.x_target, s2, o, &ws.next.actions, a, k_next);
    let w = o + a;
    let x = Mat::row_major(&ws.x, ws.x.len() / w, w);
    let x_policy = Mat::row_major(&ws.x_policy, b, w);
    let x_target = Mat::row_major(&ws.x_target, b * k_next, w);
    let [c1, c2] = &mut ws.critics;
    side_by_side(&mut *c1, &mut *c2, |k, c: &mut CriticBuffers| {
        forward(&st.targets[k], x_target, &mut c.target);
        forward(&p.critics[k], x, &mut c.online);
        forward(&p.critics[k], x_policy, &mut c.policy);
    });

    let target_q = td_targets(cfg, batch, [&c1.target.out, &c2.target.out], &ws.next.log_prob, alpha, &mut ws.y);
    let (policy_q, log_pi) = policy_terms(b, [&mut *c1, &mut *c2], &ws.pi.log_prob);

    // Each critic's loss and backward; the policy loss's action gradient through it.
    let alpha_prime = p.duals[LOG_ALPHA_PRIME].exp().clamp(0.0, ALPHA_PRIME_MAX);
    let weight = cfg.cql_alpha as f32 * if cfg.lagrange { alpha_prime } else { 1.0 };
    let (y, lp) = (&ws.y, [&ws.next_repeat.log_prob[..], &ws.current.log_prob[..]]);
    let [g1, g2] = &mut ws.grads.critics;
    side_by_side((&mut *c1, g1), (&mut *c2, g2), |k, (c, g): (&mut CriticBuffers, &mut DeepMlp)| {
        c.stats = critic_loss(cfg, &c.online.out, y, [b, n, a], lp, weight, &mut c.dq, &mut c.terms);
        backward(&p.critics[k], x, &c.online, &c.dq, Some(g), None, &mut c.scratch);
        c.dx.resize(b * a, 0.0);
        backward(&p.critics[k], x_policy, &c.policy, &c.dq_policy, None, Some((&mut c.dx, o)), &mut c.scratch);
    });

    // The actor's backward from the actions' gradient and `α / B` on each log density.
    ws.d_action.clear();
    ws.d_action.extend(c1.dx.iter().zip(&c2.dx).map(|(x, y)| x + y));
    let g_lp = alpha / b as f32;
    let out = &ws.actor_s.out;
    let g_scalars = policy::backward(out, a, &d.pi, scalars, &ws.pi, &ws.d_action, g_lp, &mut ws.d_out);
    let g = &mut ws.grads;
    flush_subnormals(|| {
        let s = Mat::row_major(s, b, o);
        backward(actor, s, &ws.actor_s, &ws.d_out, Some(&mut g.actor.net), None, &mut ws.actor_scratch)
    });
    g.actor.scalars.copy_from_slice(&g_scalars);

    // The duals' gradients and the statistics.
    let entropy_target = cfg.target_entropy(a) as f32;
    let log_alpha = p.duals[LOG_ALPHA];
    g.duals[LOG_ALPHA] = if cfg.auto_entropy { -(log_pi + entropy_target) } else { 0.0 };
    let [[qf1, diff1, q1_mean], [qf2, diff2, _]] = [c1.stats, c2.stats];
    let gap = cfg.target_action_gap;
    let (alpha_prime, alpha_prime_loss) = if cfg.lagrange {
        let w = alpha_prime as f64 * cfg.cql_alpha;
        let loss = -(w * (diff1 - gap) + w * (diff2 - gap)) / 2.0;
        let passes = p.duals[LOG_ALPHA_PRIME].exp() <= ALPHA_PRIME_MAX;
        g.duals[LOG_ALPHA_PRIME] = if passes { loss as f32 } else { 0.0 };
        (alpha_prime as f64, loss)
    } else {
        g.duals[LOG_ALPHA_PRIME] = 0.0;
        (0.0, 0.0)
    };
    let alpha_loss = if cfg.auto_entropy { -(log_alpha as f64) * (log_pi + entropy_target) as f64 } else { 0.0 };
    named_stats([
        alpha as f64 * log_pi as f64 - policy_q,
        log_pi as f64,
        alpha as f64,
        alpha_loss,
        qf1,
        qf2,
        diff1,
        diff2,
        alpha_prime,
        alpha_prime_loss,
        q1_mean,
        target_q,
    ])
}

/// The TD targets into `y`: per row `r·scale + bias + γ (1 - d) q'`, `q'` the minimum of the
/// target critics at the next action (the best of the row's samples with `max_target_backup`),
/// less `α log π` of that action with `backup_entropy`. Returns the mean `q'`.
fn td_targets(cfg: &CqlConfig, batch: &Batch, t: [&[f32]; 2], log_prob: &[f32], alpha: f32, y: &mut Vec<f32>) -> f64 {
    let k = t[0].len() / batch.size;
    let (gamma, scale, bias) = (cfg.discount as f32, cfg.reward_scale as f32, cfg.reward_bias as f32);
    y.resize(batch.size, 0.0);
    let mut sum = 0f64;
    for (r, y) in y.iter_mut().enumerate() {
        let (mut best, mut at) = (f32::NEG_INFINITY, 0);
        for i in r * k..(r + 1) * k {
            let q = t[0][i].min(t[1][i]);
            if q > best {
                (best, at) = (q, i);
            }
        }
        if cfg.backup_entropy {
            best -= alpha * log_prob[at];
        }
        sum += best as f64;
        *y = (batch.rewards[r] * scale + bias) + batch.not_done[r] * (gamma * best);
    }
    sum / batch.size as f64
}

/// The policy loss's critic term: each critic's output gradient `-1 / B` on the rows whose
/// minimum it gave (Q1 on ties, as `torch.min`'s first argument) into its `dq_policy`. Returns
/// `[mean min(Q1, Q2)(s, π(s)), mean log π(π(s)|s)]`.
fn policy_terms(b: usize, c: [&mut CriticBuffers; 2], log_prob: &[f32]) -> (f64, f32) {
    let [c1, c2] = c;
    let g = -1.0 / b as f32;
    c1.dq_policy.resize(b, 0.0);
    c2.dq_policy.resize(b, 0.0);
    let mut q_sum = 0f64;
    for r in 0..b {
        let (q1, q2) = (c1.policy.out[r], c2.policy.out[r]);
        let first = q1 <= q2;
        q_sum += q1.min(q2) as f64;
        (c1.dq_policy[r], c2.dq_policy[r]) = if first { (g, 0.0) } else { (0.0, g) };
    }
    let lp = log_prob.iter().map(|&v| v as f64).sum::<f64>() / b as f64;
    (q_sum / b as f64, lp as f32)
}

/// One critic's loss on its outputs `q` at the data rows (`0..B`) and the penalty rows (row
/// `B + g·B·N + r·N + i` is sample `i` of state `r` of group `g`: the random actions, those at
/// `s'`, those at `s`), against the TD targets `y`, with the log densities `log_prob` of the
/// groups at `s'` and at `s`: the gradient with respect to `q` into `dq`, and `[mean (Q - y)²,
/// mean clipped difference, mean Q(s, a)]`.
#[allow(clippy::too_many_arguments)]
fn critic_loss(
    cfg: &CqlConfig,
    q: &[f32],
    y: &[f32],
    [b, n, a]: [usize; 3],
    log_prob: [&[f32]; 2],
    weight: f32,
    dq: &mut Vec<f32>,
    terms: &mut Vec<(f32, usize)>,
) -> [f64; 3] {
    let inv_b = 1.0 / b as f32;
    let temp = cfg.temperature as f32;
    // CORL's `np.log(0.5 ** action_dim)`, the uniform density's log on [-1, 1]^A.
    let random_density = 0.5f64.powi(a as i32).ln() as f32;
    let lo = cfg.clip_diff_min.map_or(f32::NEG_INFINITY, |v| v as f32);
    let hi = cfg.clip_diff_max.map_or(f32::INFINITY, |v| v as f32);
    let row = |g: usize, r: usize, i: usize| b + g * b * n + r * n + i;
    dq.resize(q.len(), 0.0);
    let (mut mse, mut diff_sum, mut q_sum) = (0f64, 0f64, 0f64);
    for r in 0..b {
        let qd = q[r];
        // The log-sum-exp's terms, each with its row, in CORL's order: with importance
        // sampling `[rand - log density, next - log π, current - log π]`, else `[rand, Q(s, a),
        // next, current]`.
        terms.clear();
        let shift = if cfg.importance_sample { random_density } else { 0.0 };
        terms.extend((0..n).map(|i| (q[row(0, r, i)] - shift, row(0, r, i))));
        if !cfg.importance_sample {
            terms.push((qd, r));
        }
        for (g, lp) in [(1, log_prob[0]), (2, log_prob[1])] {
            let shift = |i: usize| if cfg.importance_sample { lp[r * n + i] } else { 0.0 };
            terms.extend((0..n).map(|i| (q[row(g, r, i)] - shift(i), row(g, r, i))));
        }
        let m = terms.iter().fold(f32::NEG_INFINITY, |m, &(v, _)| m.max(v / temp));
        let total: f32 = terms.iter().map(|&(v, _)| (v / temp - m).exp()).sum();
        let diff = temp * (m + total.ln()) - qd;
        let passes = lo <= diff && diff <= hi;
        diff_sum += diff.clamp(lo, hi) as f64;
        let err = qd - y[r];
        mse += (err * err) as f64;
        q_sum += qd as f64;
        dq[r] = 2.0 * err * inv_b;
        let c = if passes { weight * inv_b } else { 0.0 };
        dq[r] -= c;
        for &(v, at) in terms.iter() {
            let share = c * (v / temp - m).exp() / total;
            if at == r {
                dq[r] += share;
            } else {
                dq[at] = share;
            }
        }
    }
    [mse / b as f64, diff_sum / b as f64, q_sum / b as f64]
}
