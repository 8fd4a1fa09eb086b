//! A tiny bounded selection of the k smallest values.

/// Keeps the `k` smallest values pushed so far, sorted ascending.
pub(crate) struct KSmallest {
    k: usize,
    vals: Vec<f64>,
}

impl KSmallest {
    pub(crate) fn new(k: usize) -> Self {
        Self { k, vals: Vec::with_capacity(k + 1) }
    }

    pub(crate) fn clear(&mut self) {
        self.vals.clear();
    }

    /// Empties it and sets `k` (a `KSmallest::new(0)` allocates nothing until used).
    pub(crate) fn reset(&mut self, k: usize) {
        self.k = k;
        self.vals.clear();
    }

    /// The current k-th smallest value, or +inf while fewer than k were pushed.
    #[inline]
    pub(crate) fn bound(&self) -> f64 {
        if self.vals.len() < self.k {
            f64::INFINITY
        } else {
            self.vals[self.k - 1]
        }
    }

    #[inline]
    pub(crate) fn push(&mut self, v: f64) {
        if self.k == 1 {
            match self.vals.first_mut() {
                Some(b) if v < *b => *b = v,
                Some(_) => {}
                None => self.vals.push(v),
            }
            return;
        }
        if v >= self.bound() {
            return;
        }
        let pos = self.vals.partition_point(|&x| x <= v);
        self.vals.insert(pos, v);
        self.vals.truncate(self.k);
    }
}

#[cfg(test)]
mod tests {
    use super::KSmallest;

    #[test]
    fn keeps_the_k_smallest() {
        let mut s = KSmallest::new(3);
        for v in [5.0, 1.0, 4.0, 1.0, 9.0, 2.0] {
            s.push(v);
        }
        assert_eq!(s.vals, vec![1.0, 1.0, 2.0]);
        assert_eq!(s.bound(), 2.0);
    }
}
