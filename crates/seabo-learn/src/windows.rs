//! Windows of consecutive steps of the data's episodes, for a learner of sequences (the
//! Decision Transformer): which episodes they come from, each row's return-to-go, and the
//! sampler that cuts a minibatch of them, as the Decision Transformer authors' `get_batch`
//! (`kzl/decision-transformer`, `gym/experiment.py`).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::nets::host::Batch;

/// What a learner of sequences asks the trainer for
/// ([`crate::learner::LearnerConfig::windows`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowSpec {
    /// Steps per window.
    pub len: usize,
    /// Windows come from the highest-return episodes holding this share of the steps (at least
    /// the best episode; the authors' `pct_traj`).
    pub top_fraction: f64,
}

/// The episodes of the data, the ones windows are cut from, and each row's return-to-go.
pub(crate) struct EpisodeWindows {
    spec: WindowSpec,
    /// `(start, end)` rows of every episode.
    episodes: Vec<(usize, usize)>,
    /// The episodes windows come from, and the running sum of their lengths (the rows before
    /// each, then the total).
    chosen: Vec<usize>,
    offsets: Vec<usize>,
    /// Each row's undiscounted return from it to its episode's end.
    returns_to_go: Vec<f32>,
}

impl EpisodeWindows {
    /// The windows of `spec.len` steps of the episodes `episodes` (row ranges) of the rewards
    /// `rewards`.
    pub fn new(spec: WindowSpec, episodes: Vec<(usize, usize)>, rewards: &[f64]) -> Self {
        let mut w = Self { spec, episodes, chosen: Vec::new(), offsets: Vec::new(), returns_to_go: Vec::new() };
        w.set_rewards(rewards);
        w
    }

    /// Recomputes the returns-to-go and the chosen episodes for new rewards.
    pub fn set_rewards(&mut self, rewards: &[f64]) {
        self.returns_to_go = vec![0.0; rewards.len()];
        for &(a, b) in &self.episodes {
            let mut sum = 0.0;
            for i in (a..b).rev() {
                sum += rewards[i];
                self.returns_to_go[i] = sum as f32;
            }
        }
        // experiment.py: the highest-return episodes whose lengths add up to at most
        // pct_traj of the steps, at least the best one (a stable sort by return).
        let returns: Vec<f64> = self.episodes.iter().map(|&(a, _)| f64::from(self.returns_to_go[a])).collect();
        let mut order: Vec<usize> = (0..self.episodes.len()).collect();
        order.sort_by(|&i, &j| returns[i].total_cmp(&returns[j]));
        let len = |i: usize| self.episodes[i].1 - self.episodes[i].0;
        let steps: usize = self.episodes.iter().map(|&(a, b)| b - a).sum();
        let budget = ((self.spec.top_fraction * steps as f64) as usize).max(1);
        let mut total = order.last().map_or(0, |&i| len(i));
        let mut count = usize::from(!order.is_empty());
        while count < order.len() && total + len(order[order.len() - 1 - count]) <= budget {
            total += len(order[order.len() - 1 - count]);
            count += 1;
        }
        self.chosen = order[order.len() - count..].to_vec();
        self.offsets = Vec::with_capacity(count + 1);
        let mut at = 0;
        for &i in &self.chosen {
            self.offsets.push(at);
            at += len(i);
        }
        self.offsets.push(at);
    }

    /// Each episode's return and length.
    pub fn episodes(&self) -> Vec<(f64, usize)> {
        self.episodes.iter().map(|&(a, b)| (f64::from(self.returns_to_go[a]), b - a)).collect()
    }

    /// A minibatch of `size` windows into `out`: an episode drawn in proportion to its length
    /// among the chosen ones and a uniform start in it (so: a uniform row of the chosen
    /// episodes), the window `[start, start + len)` cut at the episode's end and left-padded to
    /// `len` steps (zeros, mask 0); observations (`obs_dim` wide, normalised) and actions
    /// (`action_dim`) gathered from `observations` and `actions`, with each step's
    /// return-to-go and its timestep (its index in its episode).
    pub fn sample(
        &self,
        rng: &mut ChaCha8Rng,
        size: usize,
        (observations, obs_dim): (&[f32], usize),
        (actions, action_dim): (&[f32], usize),
        out: &mut Batch,
    ) {
        let k = self.spec.len;
        let total = *self.offsets.last().expect("at least one episode");
        out.size = size;
        out.window = k;
        let zero = |v: &mut Vec<f32>, n: usize| {
            v.clear();
            v.resize(n, 0.0);
        };
        zero(&mut out.observations, size * k * obs_dim);
        zero(&mut out.actions, size * k * action_dim);
        zero(&mut out.returns_to_go, size * k);
        zero(&mut out.mask, size * k);
        out.timesteps.clear();
        out.timesteps.resize(size * k, 0);
        for v in [&mut out.rewards, &mut out.next_observations, &mut out.not_done, &mut out.next_actions] {
            v.clear();
        }
        for w in 0..size {
            let u = rng.random_range(0..total);
            let c = self.offsets.partition_point(|&o| o <= u) - 1;
            let (start, end) = self.episodes[self.chosen[c]];
            let si = u - self.offsets[c];
            let n = k.min(end - start - si);
            let first = w * k + (k - n);
            for j in 0..n {
                let (row, dst) = (start + si + j, first + j);
                out.observations[dst * obs_dim..(dst + 1) * obs_dim]
                    .copy_from_slice(&observations[row * obs_dim..(row + 1) * obs_dim]);
                out.actions[dst * action_dim..(dst + 1) * action_dim]
                    .copy_from_slice(&actions[row * action_dim..(row + 1) * action_dim]);
                out.returns_to_go[dst] = self.returns_to_go[row];
                out.timesteps[dst] = (si + j) as u32;
                out.mask[dst] = 1.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn windows(top_fraction: f64) -> EpisodeWindows {
        // episodes of 3, 5 and 2 rows with returns 3, 10 and 0.5
        let rewards = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 0.25, 0.25];
        EpisodeWindows::new(WindowSpec { len: 4, top_fraction }, vec![(0, 3), (3, 8), (8, 10)], &rewards)
    }

    #[test]
    fn returns_to_go_sum_each_episodes_rest() {
        let w = windows(1.0);
        assert_eq!(w.returns_to_go, vec![3.0, 2.0, 1.0, 10.0, 8.0, 6.0, 4.0, 2.0, 0.5, 0.25]);
        assert_eq!(w.episodes(), vec![(3.0, 3), (10.0, 5), (0.5, 2)]);
    }

    #[test]
    fn the_top_fraction_keeps_the_best_episodes_within_its_share_of_steps() {
        assert_eq!(windows(1.0).chosen, vec![2, 0, 1]);
        assert_eq!(windows(0.8).chosen, vec![0, 1], "5 + 3 rows of 10");
        assert_eq!(windows(0.1).chosen, vec![1], "at least the best");
    }

    #[test]
    fn windows_are_cut_at_the_episode_end_and_left_padded() {
        let w = windows(1.0);
        let obs: Vec<f32> = (0..10).map(|i| i as f32).collect();
        let act: Vec<f32> = (0..20).map(|i| -(i as f32)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut b = Batch::default();
        let mut seen = [0usize; 10];
        for _ in 0..200 {
            w.sample(&mut rng, 5, (&obs, 1), (&act, 2), &mut b);
            assert_eq!((b.size, b.window, b.observations.len(), b.actions.len(), b.mask.len()), (5, 4, 20, 40, 20));
            for win in 0..5 {
                let m = &b.mask[win * 4..win * 4 + 4];
                let real = m.iter().filter(|&&x| x > 0.0).count();
                assert!(m[4 - real..].iter().all(|&x| x == 1.0) && m[..4 - real].iter().all(|&x| x == 0.0));
                let first = b.observations[win * 4 + 4 - real] as usize;
                seen[first] += 1;
                let (start, end) = w.episodes[w.episodes.iter().position(|&(a, b)| a <= first && first < b).unwrap()];
                assert_eq!(real, 4.min(end - first), "cut at the episode's end");
                for j in 0..real {
                    let (dst, row) = (win * 4 + 4 - real + j, first + j);
                    assert_eq!(b.observations[dst], row as f32);
                    assert_eq!(&b.actions[dst * 2..dst * 2 + 2], &act[row * 2..row * 2 + 2]);
                    assert_eq!(b.returns_to_go[dst], w.returns_to_go[row]);
                    assert_eq!(b.timesteps[dst] as usize, row - start);
                }
                for j in 0..4 - real {
                    let dst = win * 4 + j;
                    assert_eq!((b.observations[dst], b.returns_to_go[dst], b.timesteps[dst]), (0.0, 0.0, 0));
                }
            }
        }
        // every row starts a window about equally often (length-proportional episodes, then
        // uniform starts): 1000 windows over 10 rows
        assert!(seen.iter().all(|&c| (60..140).contains(&c)), "{seen:?}");
    }
}
