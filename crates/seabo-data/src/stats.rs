//! Summary statistics and rank agreement (Pearson, Spearman) for `seabo info`.

use serde::Serialize;

/// Mean, standard deviation (population), minimum and maximum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Statistics of `x` (all NaN when empty).
    pub fn of(x: &[f64]) -> Self {
        let mut first = FirstPass::new();
        first.add(x);
        let mut second = first.second_pass();
        second.add(x);
        second.finish()
    }
}

/// The first pass of [`Stats`] over values that come in pieces (a streamed dataset's
/// rewards): count, sum, minimum and maximum, each added left to right, so that the pieces
/// give bit for bit what [`Stats::of`] gives their concatenation.
#[derive(Debug, Clone, Copy)]
pub struct FirstPass {
    n: usize,
    sum: f64,
    min: f64,
    max: f64,
}

impl Default for FirstPass {
    fn default() -> Self {
        Self::new()
    }
}

impl FirstPass {
    /// Nothing seen yet.
    pub fn new() -> Self {
        // -0.0 is the additive identity (0.0 + -0.0 is 0.0), where `Iterator::sum` starts
        Self { n: 0, sum: -0.0, min: f64::INFINITY, max: f64::NEG_INFINITY }
    }
    /// Adds the next values.
    pub fn add(&mut self, x: &[f64]) {
        for &v in x {
            self.sum += v;
            self.min = self.min.min(v);
            self.max = self.max.max(v);
        }
        self.n += x.len();
    }
    /// Number of values seen.
    pub fn count(&self) -> usize {
        self.n
    }
    /// The second pass, which must see the same values in the same order.
    pub fn second_pass(self) -> SecondPass {
        SecondPass { first: self, mean: self.sum / self.n as f64, squares: -0.0 }
    }
}

/// The second pass of [`Stats`]: the squared deviations from the first pass's mean.
#[derive(Debug, Clone, Copy)]
pub struct SecondPass {
    first: FirstPass,
    mean: f64,
    squares: f64,
}

impl SecondPass {
    /// Adds the next values.
    pub fn add(&mut self, x: &[f64]) {
        for &v in x {
            self.squares += (v - self.mean) * (v - self.mean);
        }
    }
    /// The statistics (all NaN when no value was seen).
    pub fn finish(self) -> Stats {
        let FirstPass { n, min, max, .. } = self.first;
        if n == 0 {
            return Stats { mean: f64::NAN, std: f64::NAN, min: f64::NAN, max: f64::NAN };
        }
        Stats { mean: self.mean, std: (self.squares / n as f64).sqrt(), min, max }
    }
}

/// Pearson correlation; NaN when either side is constant or lengths differ.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    if x.len() != y.len() || x.len() < 2 {
        return f64::NAN;
    }
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx == 0.0 || syy == 0.0 {
        return f64::NAN;
    }
    sxy / (sxx.sqrt() * syy.sqrt())
}

/// Ranks with ties averaged (1-based), as `scipy.stats.rankdata`.
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman rank correlation (Pearson of tie-averaged ranks), as `scipy.stats.spearmanr`.
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    pearson(&ranks(x), &ranks(y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [2.0, 1.0, 4.0, 3.0, 7.0];
        // scipy.stats.pearsonr(x, y)[0] = 0.8241633836921339; spearmanr = 0.8
        assert!((pearson(&x, &y) - 0.8241633836921339).abs() < 1e-12);
        assert!((spearman(&x, &y) - 0.8).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0]), vec![2.5, 1.0, 2.5]);
        assert!(pearson(&[1.0, 1.0], &[1.0, 2.0]).is_nan());
        let s = Stats::of(&[1.0, 3.0]);
        assert_eq!((s.mean, s.std, s.min, s.max), (2.0, 1.0, 1.0, 3.0));
        assert!(Stats::of(&[]).mean.is_nan());
    }

    #[test]
    fn stats_in_pieces_equal_the_two_pass_formula_bit_for_bit() {
        let x: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1013) as f64 * 0.1 - 33.3 + 1e-9 * i as f64).collect();
        // the textbook two-pass formula, written out independently
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let std = (x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
        let whole = Stats::of(&x);
        assert_eq!((whole.mean.to_bits(), whole.std.to_bits()), (mean.to_bits(), std.to_bits()));
        let mut first = FirstPass::new();
        x.chunks(37).for_each(|c| first.add(c));
        assert_eq!(first.count(), 1000);
        let mut second = first.second_pass();
        x.chunks(101).for_each(|c| second.add(c));
        assert_eq!(second.finish(), whole);
    }
}
