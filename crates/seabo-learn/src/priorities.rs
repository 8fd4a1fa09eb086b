//! A sum tree of sampling priorities: how the trainer draws each minibatch row in proportion to
//! a priority that the learner reports ([`crate::learner::LearnerConfig::prioritized`], TD7's
//! LAP), in O(log n) a draw and an update where TD7's `buffer.py` takes a cumulative sum over
//! every row for each batch.
//!
//! The leaves (one `f32` priority per row, padded with zeros to a power of two) sit under `f64`
//! sums, each recomputed as `left + right` whenever a leaf below it changes, never adjusted by a
//! difference: the tree is a pure function of its leaves, so one rebuilt from saved leaves
//! ([`SumTree::leaves`], [`SumTree::from_leaves`]) is bit for bit the live one, and a resumed run
//! draws exactly what an uninterrupted one draws.

/// Non-negative priorities of `n` rows and their sums, for proportional draws ([`SumTree::find`]).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct SumTree {
    /// Node 1 is the root and node `i`'s children are `2i` and `2i + 1`; the leaves are nodes
    /// `cap..cap + n` (`cap`, half the length, a power of two), zeros after them; node 0 unused.
    nodes: Vec<f64>,
    n: usize,
}

impl SumTree {
    /// `n` rows, each of priority `initial`.
    pub(crate) fn new(n: usize, initial: f32) -> Self {
        Self::from_leaves(&vec![initial; n])
    }

    /// The tree of the priorities `leaves` (one per row, as [`SumTree::leaves`] gives them).
    /// Panics on a priority that is negative or not finite.
    pub(crate) fn from_leaves(leaves: &[f32]) -> Self {
        let cap = leaves.len().next_power_of_two();
        let mut nodes = vec![0.0; 2 * cap];
        for (node, &p) in nodes[cap..].iter_mut().zip(leaves) {
            assert!(p.is_finite() && p >= 0.0, "priority {p}");
            *node = p as f64;
        }
        for i in (1..cap).rev() {
            nodes[i] = nodes[2 * i] + nodes[2 * i + 1];
        }
        Self { nodes, n: leaves.len() }
    }

    /// Sets the priority of `row` to `p` and recomputes the sums above it. Panics on a row out
    /// of range or a priority that is negative or not finite.
    pub(crate) fn set(&mut self, row: usize, p: f32) {
        assert!(row < self.n && p.is_finite() && p >= 0.0, "priority {p} of row {row} of {}", self.n);
        let mut i = self.nodes.len() / 2 + row;
        self.nodes[i] = p as f64;
        while i > 1 {
            i /= 2;
            self.nodes[i] = self.nodes[2 * i] + self.nodes[2 * i + 1];
        }
    }

    /// The sum of every priority.
    pub(crate) fn total(&self) -> f64 {
        // (a single leaf, n <= 1, is its own root)
        self.nodes[1]
    }

    /// The row of the proportional draw `u` in `[0, total)`: the row `i` with
    /// `C(i-1) <= u < C(i)`, where `C(i)` is the sum of the priorities of rows `0..=i`, i.e. the
    /// first row whose cumulative sum is strictly greater than `u` (`torch.searchsorted(csum, u,
    /// right=True)`; TD7's `right=False` differs only where `u` is exactly a cumulative sum, where
    /// it can pick a row of priority 0). So a row of priority 0 is never drawn. `u` at or over the
    /// total (rounding) or NaN gives the last row of positive priority; with every priority 0,
    /// row 0. The sums are the tree's, so near a boundary (within rounding) the row may differ
    /// from a linear cumulative sum's.
    pub(crate) fn find(&self, u: f64) -> usize {
        let cap = self.nodes.len() / 2;
        let mut u = if u < self.total() { u.max(0.0) } else { f64::INFINITY };
        let mut i = 1;
        while i < cap {
            let (left, right) = (self.nodes[2 * i], self.nodes[2 * i + 1]);
            // never into a subtree of sum 0, whatever the rounding of `u - left`
            if u < left || right == 0.0 {
                i *= 2;
            } else {
                u -= left;
                i = 2 * i + 1;
            }
        }
        i - cap
    }

    /// Every row's priority, in row order (for a checkpoint; [`SumTree::from_leaves`] rebuilds).
    pub(crate) fn leaves(&self) -> Vec<f32> {
        let cap = self.nodes.len() / 2;
        self.nodes[cap..cap + self.n].iter().map(|&p| p as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The first row whose cumulative sum (summed in row order) is greater than `u`, else the
    /// last row of positive priority.
    fn linear(p: &[f32], u: f64) -> usize {
        let mut c = 0.0;
        for (i, &x) in p.iter().enumerate() {
            c += x as f64;
            if c > u {
                return i;
            }
        }
        p.iter().rposition(|&x| x > 0.0).unwrap_or(0)
    }

    #[test]
    fn find_matches_a_linear_search_of_the_cumulative_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for n in [1, 2, 3, 7, 8, 9, 100, 1000] {
            // integer priorities (zeros among them): every sum exact, so even u on a boundary agrees
            let p: Vec<f32> = (0..n).map(|_| rng.random_range(0..4) as f32).collect();
            let tree = SumTree::from_leaves(&p);
            let total: f64 = p.iter().map(|&x| x as f64).sum();
            assert_eq!(tree.total(), total);
            let mut us: Vec<f64> = (0..2000).map(|_| rng.random::<f64>() * total).collect();
            let mut c = 0.0;
            for &x in &p {
                us.extend([c, c + 0.5, (c - 1e-9f64).max(0.0)]);
                c += x as f64;
            }
            us.extend([total, total + 1.0, f64::INFINITY, -1.0]);
            for u in us {
                assert_eq!(tree.find(u), linear(&p, u.max(0.0)), "n {n} u {u} p {p:?}");
            }
            // real priorities: the row's interval holds u up to rounding
            let p: Vec<f32> = (0..n).map(|_| if rng.random_bool(0.2) { 0.0 } else { rng.random() }).collect();
            let tree = SumTree::from_leaves(&p);
            let mut c = 0.0;
            let cum: Vec<f64> = p
                .iter()
                .map(|&x| {
                    c += x as f64;
                    c
                })
                .collect();
            let tol = 1e-12 * cum[n - 1];
            for _ in 0..2000 {
                let u = rng.random::<f64>() * tree.total();
                let r = tree.find(u);
                let lo = if r == 0 { 0.0 } else { cum[r - 1] };
                assert!(p[r] > 0.0 && lo - tol <= u && u < cum[r] + tol, "n {n} u {u} row {r}");
            }
        }
    }

    #[test]
    fn a_draw_at_or_over_the_total_is_the_last_row_of_positive_priority() {
        let tree = SumTree::from_leaves(&[0.0, 0.3, 0.1, 0.7, 0.0, 0.0]);
        for u in [tree.total(), tree.total() * (1.0 + 1e-15), 1e30, f64::INFINITY, f64::NAN] {
            assert_eq!(tree.find(u), 3, "{u}");
        }
        assert_eq!(SumTree::new(5, 0.0).find(0.0), 0);
        assert_eq!(SumTree::new(1, 2.0).find(1.0), 0);
    }

    #[test]
    fn draws_are_in_proportion_to_the_priorities() {
        let p = [1.0f32, 2.0, 0.0, 3.0, 4.0];
        let tree = SumTree::from_leaves(&p);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let draws = 100_000;
        let mut counts = [0usize; 5];
        for _ in 0..draws {
            counts[tree.find(rng.random::<f64>() * tree.total())] += 1;
        }
        for (i, &c) in counts.iter().enumerate() {
            let q = p[i] as f64 / 10.0;
            let sd = (draws as f64 * q * (1.0 - q)).sqrt();
            // six standard deviations: fails by chance about once in 10^8 seeds
            assert!((c as f64 - draws as f64 * q).abs() <= 6.0 * sd + 1e-9, "row {i}: {c} of {draws} ({counts:?})");
        }
    }

    #[test]
    fn a_tree_rebuilt_from_its_leaves_is_the_live_one_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut tree = SumTree::new(1000, 1.0);
        for _ in 0..20_000 {
            let p = if rng.random_bool(0.1) { 0.0 } else { rng.random::<f32>() * 10f32.powi(rng.random_range(-6..6)) };
            tree.set(rng.random_range(0..1000), p);
        }
        let rebuilt = SumTree::from_leaves(&tree.leaves());
        let bits = |t: &SumTree| t.nodes.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&rebuilt), bits(&tree));
        assert_eq!(rebuilt, tree);
    }

    #[test]
    fn a_row_of_priority_zero_is_never_drawn() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // wildly different scales, so that the sums round
        let p: Vec<f32> = (0..777)
            .map(|i| if i % 3 == 0 { 0.0 } else { rng.random::<f32>() * 10f32.powi(rng.random_range(-20..20)) })
            .collect();
        let tree = SumTree::from_leaves(&p);
        let mut us: Vec<f64> = (0..50_000).map(|_| rng.random::<f64>() * tree.total()).collect();
        let mut c = 0.0;
        for &x in &p {
            c += x as f64;
            us.extend([c, c * (1.0 - 1e-16), c * (1.0 + 1e-16)]);
        }
        for u in us {
            let r = tree.find(u);
            assert!(p[r] > 0.0, "u {u} drew row {r} of priority 0");
        }
    }
}
