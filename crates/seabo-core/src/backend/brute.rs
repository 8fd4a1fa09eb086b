//! Blocked SIMD brute force.
//!
//! Squared L2: the expert and each block of queries are centred on the expert's mean and
//! rounded to f32, and one GEMM (the `gemm` crate, AVX2/AVX-512 kernels chosen at run time)
//! gives `|q|^2 + |e|^2 - 2 q.e` for a whole tile. That expansion cancels, so it only
//! *screens*: every expert key whose approximate distance is within a rigorous f32 error bound
//! of the k-th smallest approximation is re-checked exactly in f64 on the original keys, and the
//! answer is the exact k-th smallest of those. L1 has no such expansion and is computed exactly
//! in f64 over a column-major copy of the expert (vectorised over expert rows), and so are
//! squared-L2 batches of a few queries, where the GEMM's set-up would cost more than the search.

use super::kth::KSmallest;
use super::pca::MAX_SCREEN_NORM;
use super::{exact, finish, Prepared, Search, Space};
use crate::config::Metric;

/// Query rows per GEMM.
const ROW_BLOCK: usize = 256;
/// Expert rows per GEMM tile (bounds scratch memory for large experts).
const EXPERT_TILE: usize = 2048;
/// SIMD-friendly lane count for reductions.
const LANES: usize = 16;
/// Squared L2 batches of at most this many queries skip the GEMM (whose set-up costs more than
/// the whole search for a handful of queries, e.g. one env step) and are scanned exactly in f64.
const SCAN_BATCH: usize = 16;
/// Squared L2 keeps the column-major copy for that scan only up to this many expert values.
const SCAN_MAX_VALUES: usize = 1 << 22;

pub(crate) struct Brute {
    expert: Prepared<'static>,
    metric: Metric,
    width: usize,
    len: usize,
    /// Squared L2: mean of the expert keys (f64), the centred expert in f32 (row-major) and its
    /// squared row norms. `columns`: the expert column-major in f64 (L1; squared L2 for the
    /// small-batch scan, when the expert is not too large).
    center: Vec<f64>,
    e32: Vec<f32>,
    e2: Vec<f32>,
    max_norm: f64,
    columns: Vec<f64>,
}

impl Brute {
    pub(crate) fn new(expert: Prepared<'static>) -> Self {
        let (width, len, metric) = (expert.width, expert.len(), expert.metric);
        let mut b = Brute {
            metric,
            width,
            len,
            center: vec![],
            e32: vec![],
            e2: vec![],
            max_norm: 0.0,
            columns: vec![],
            expert,
        };
        match b.expert.space() {
            Space::SquaredL2 => {
                let mut center = vec![0.0; width];
                for i in 0..len {
                    center.iter_mut().zip(b.expert.row(i)).for_each(|(c, x)| *c += x);
                }
                center.iter_mut().for_each(|c| *c /= len as f64);
                let mut e32 = Vec::with_capacity(len * width);
                let mut e2 = Vec::with_capacity(len);
                let mut max_norm: f64 = 0.0;
                for i in 0..len {
                    let start = e32.len();
                    e32.extend(b.expert.row(i).iter().zip(&center).map(|(x, c)| (x - c) as f32));
                    let n2: f64 = e32[start..].iter().map(|&x| (x as f64) * (x as f64)).sum();
                    e2.push(n2 as f32);
                    max_norm = max_norm.max(n2.sqrt());
                }
                (b.center, b.e32, b.e2, b.max_norm) = (center, e32, e2, max_norm);
            }
            Space::L1 => {}
        }
        if b.expert.space() == Space::L1 || len * width <= SCAN_MAX_VALUES {
            let mut columns = vec![0.0; len * width];
            for i in 0..len {
                for (l, x) in b.expert.row(i).iter().enumerate() {
                    columns[l * len + i] = *x;
                }
            }
            b.columns = columns;
        }
        b
    }

    /// Rigorous bound on |approx - exact| squared distance for a query of centred f32 norm `q`:
    /// f32 rounding of both keys (2u(|q|+|e|)^2), of `|e|^2`, of the w-term dot product
    /// (gamma_w |q||e|, doubled) and of the final sums; with a 25% safety margin.
    fn error_bound(&self, q_norm: f64) -> f64 {
        let u = f32::EPSILON as f64 / 2.0;
        let s = q_norm + self.max_norm;
        1.25 * (2.0 * self.width as f64 + 8.0) * u * s * s
    }

    fn kth_l2(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        if queries.len() <= SCAN_BATCH && !self.columns.is_empty() {
            return self.kth_scan(queries, k, out, l2_row);
        }
        if self.beyond_f32(queries) {
            return self.kth_exact(queries, k, out);
        }
        let w = self.width;
        let tile_cap = EXPERT_TILE.min(self.len);
        let mut q32 = vec![0f32; ROW_BLOCK * w];
        let mut gram = vec![0f32; ROW_BLOCK * tile_cap];
        let mut approx_k: Vec<KSmallest> = (0..ROW_BLOCK).map(|_| KSmallest::new(k)).collect();
        let mut candidates: Vec<Vec<(f32, u32)>> = vec![Vec::new(); ROW_BLOCK];
        let mut q2 = vec![0f64; ROW_BLOCK];
        let mut bounds = vec![0f64; ROW_BLOCK];
        let mut exact_k = KSmallest::new(k);

        for (b, out_block) in out.chunks_mut(ROW_BLOCK).enumerate() {
            let rows = out_block.len();
            let first = b * ROW_BLOCK;
            for r in 0..rows {
                let dst = &mut q32[r * w..(r + 1) * w];
                dst.iter_mut()
                    .zip(queries.row(first + r))
                    .zip(&self.center)
                    .for_each(|((d, x), c)| *d = (x - c) as f32);
                q2[r] = dst.iter().map(|&x| (x as f64) * (x as f64)).sum();
                bounds[r] = self.error_bound(q2[r].sqrt());
                approx_k[r].clear();
                candidates[r].clear();
            }
            for tile_start in (0..self.len).step_by(EXPERT_TILE) {
                let tile = EXPERT_TILE.min(self.len - tile_start);
                // gram[r, j] = -2 * q_r . e_(tile_start + j)
                // SAFETY: all pointers cover `rows x w`, `w x tile` and `rows x tile` elements with
                // the given strides, and the buffers do not alias.
                unsafe {
                    gemm::gemm(
                        rows,
                        tile,
                        w,
                        gram.as_mut_ptr(),
                        1,
                        tile as isize,
                        false,
                        q32.as_ptr(),
                        1,
                        w as isize,
                        self.e32.as_ptr().add(tile_start * w),
                        w as isize,
                        1,
                        0.0,
                        -2.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    );
                }
                let e2 = &self.e2[tile_start..tile_start + tile];
                for r in 0..rows {
                    let g = &mut gram[r * tile..(r + 1) * tile];
                    add_assign(g, e2);
                    let g = &*g;
                    // approximate squared distance = q2 + g; track the k-th smallest, then keep
                    // every expert row within twice the error bound of it.
                    if k == 1 {
                        approx_k[r].push(q2[r] + simd_min(g) as f64);
                    } else {
                        let ks = &mut approx_k[r];
                        g.iter().for_each(|&v| ks.push(q2[r] + v as f64));
                    }
                    let threshold = (approx_k[r].bound() + 2.0 * bounds[r] - q2[r]) as f32;
                    collect_below(g, threshold, tile_start as u32, &mut candidates[r]);
                }
            }
            for r in 0..rows {
                let threshold = (approx_k[r].bound() + 2.0 * bounds[r] - q2[r]) as f32;
                let q = queries.row(first + r);
                exact_k.clear();
                for &(v, j) in &candidates[r] {
                    if v <= threshold {
                        exact_k.push(exact(Space::SquaredL2, q, self.expert.row(j as usize)));
                    }
                }
                out_block[r] = finish(self.metric, exact_k.bound());
            }
        }
    }

    /// Whether the expert or a query is so far from the expert's mean (centred norm above
    /// [`MAX_SCREEN_NORM`]) that the f32 GEMM screen would overflow.
    fn beyond_f32(&self, queries: &Prepared<'_>) -> bool {
        let far = |row: &[f64]| {
            let n2: f64 = row.iter().zip(&self.center).map(|(x, c)| (x - c) * (x - c)).sum();
            !(n2.sqrt() <= MAX_SCREEN_NORM)
        };
        self.max_norm > MAX_SCREEN_NORM || (0..queries.len()).any(|i| far(queries.row(i)))
    }

    /// Every query against every expert key, exactly in f64 (keys beyond the f32 screen).
    fn kth_exact(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        let space = queries.space();
        let mut ks = KSmallest::new(k);
        for (i, o) in out.iter_mut().enumerate() {
            ks.clear();
            (0..self.len).for_each(|j| ks.push(exact(space, queries.row(i), self.expert.row(j))));
            *o = finish(self.metric, ks.bound());
        }
    }

    /// Exact f64 scan over the column-major expert: `row(q, columns, acc)` fills the raw
    /// distance of `q` to every expert row.
    fn kth_scan(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64], row: fn(&[f64], &[f64], &mut [f64])) {
        let mut acc = vec![0f64; self.len];
        let mut ks = KSmallest::new(k);
        for (i, o) in out.iter_mut().enumerate() {
            row(queries.row(i), &self.columns, &mut acc);
            let raw = if k == 1 {
                simd_min_f64(&acc)
            } else {
                ks.clear();
                acc.iter().for_each(|&d| ks.push(d));
                ks.bound()
            };
            *o = finish(self.metric, raw);
        }
    }
}

impl Search for Brute {
    fn kth(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        match queries.space() {
            Space::SquaredL2 => self.kth_l2(queries, k, out),
            Space::L1 => self.kth_scan(queries, k, out, l1_row),
        }
    }
}

/// Minimum of a slice, in independent lanes so it vectorises; inlined into the SIMD clones below.
#[inline(always)]
fn lane_min<T: Copy + PartialOrd>(v: &[T], infinity: T) -> T {
    let mut lanes = [infinity; LANES];
    let chunks = v.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        for l in 0..LANES {
            lanes[l] = if c[l] < lanes[l] { c[l] } else { lanes[l] };
        }
    }
    tail.iter().chain(lanes.iter()).fold(infinity, |m, &x| if x < m { x } else { m })
}

/// [`lane_min`] of f32 values (AVX-512 / AVX2 chosen at run time).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn simd_min(v: &[f32]) -> f32 {
    lane_min(v, f32::INFINITY)
}

/// [`lane_min`] of f64 values (the exact scans' k = 1).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn simd_min_f64(v: &[f64]) -> f64 {
    lane_min(v, f64::INFINITY)
}

/// Appends `(value, offset + index)` for every value `<= threshold`, testing a chunk at a time.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn collect_below(v: &[f32], threshold: f32, offset: u32, out: &mut Vec<(f32, u32)>) {
    let mut push_chunk = |start: usize, chunk: &[f32]| {
        for (l, &x) in chunk.iter().enumerate() {
            if x <= threshold {
                out.push((x, offset + (start + l) as u32));
            }
        }
    };
    let chunks = v.chunks_exact(LANES);
    let tail = chunks.remainder();
    for (c, chunk) in chunks.enumerate() {
        let mut hits = 0u32;
        for l in 0..LANES {
            hits |= (chunk[l] <= threshold) as u32;
        }
        if hits != 0 {
            push_chunk(c * LANES, chunk);
        }
    }
    push_chunk(v.len() - tail.len(), tail);
}

/// `gram[j] += e2[j]`, vectorised.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn add_assign(gram: &mut [f32], e2: &[f32]) {
    gram.iter_mut().zip(e2).for_each(|(g, e)| *g += e);
}

/// Expert rows per register tile of the exact scans.
const SCAN_TILE: usize = 32;

/// `acc[j] = sum_l term(q_l, columns[l][j])` over a column-major expert, a tile of
/// [`SCAN_TILE`] rows at a time so the partial sums stay in registers while the columns stream
/// past (one pass over the expert, none over `acc`). Inlined into each SIMD clone below.
#[inline(always)]
fn scan_columns(q: &[f64], columns: &[f64], acc: &mut [f64], term: impl Fn(f64, f64) -> f64) {
    let n = acc.len();
    let mut tiles = acc.chunks_exact_mut(SCAN_TILE);
    for (t, tile) in tiles.by_ref().enumerate() {
        let j0 = t * SCAN_TILE;
        let mut sums = [0f64; SCAN_TILE];
        for (l, &ql) in q.iter().enumerate() {
            let col = &columns[l * n + j0..l * n + j0 + SCAN_TILE];
            sums.iter_mut().zip(col).for_each(|(s, &c)| *s += term(ql, c));
        }
        tile.copy_from_slice(&sums);
    }
    let j0 = n - tiles.into_remainder().len();
    for j in j0..n {
        acc[j] = q.iter().enumerate().fold(0.0, |s, (l, &ql)| s + term(ql, columns[l * n + j]));
    }
}

/// `acc[j] = sum_l |q_l - columns[l][j]|`, exact in f64, vectorised over expert rows.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn l1_row(q: &[f64], columns: &[f64], acc: &mut [f64]) {
    scan_columns(q, columns, acc, |x, c| (x - c).abs());
}

/// `acc[j] = sum_l (q_l - columns[l][j])^2`, exact in f64, vectorised over expert rows.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512bw+avx2+fma", "x86_64+avx2+fma"))]
fn l2_row(q: &[f64], columns: &[f64], acc: &mut [f64]) {
    scan_columns(q, columns, acc, |x, c| (x - c) * (x - c));
}
