//! Exact search behind a principal-axes lower-bound screen.
//!
//! Expert keys from one trajectory lie close to a low-dimensional set: on Hopper's sas keys
//! (width 25) the leading 8 principal axes hold 99.5% of the variance. For orthonormal axes `P`
//! and the residual `r(x) = x - P^T P x`, every pair of centred keys satisfies
//!
//! ```text
//! |q - e|^2 = |P q - P e|^2 + |r(q) - r(e)|^2 >= |P q - P e|^2 + (|r(q)| - |r(e)|)^2 =: LB(q, e)
//! ```
//!
//! so each expert key is summarised by [`DIMS`] = 8 + 1 numbers (its projection and its residual
//! norm), and an expert key whose bound exceeds the current k-th best exact distance can be
//! skipped *exactly*. The keys are grouped in [`GROUP`]s by a KD split in those coordinates;
//! each group has a bounding box whose distance to the query bounds all its members, so a query
//! looks at every group's box (SIMD over 8 groups), then at the points of the few groups whose
//! box is within the current best distance (best-first), and computes exact f64 distances only
//! for points that survive their own bound: about 5 of 1000 on Hopper.
//!
//! The screen runs in f32 with a rigorous rounding margin ([`Pca::margin`]): a key is skipped
//! only if its computed bound exceeds the current best exact distance by more than every
//! rounding error of the bound could explain, so the answer is the exact f64 k-th smallest
//! distance, as from a full scan.

use super::kth::KSmallest;
use super::{finish, Prepared, Search, Space};
use crate::config::Metric;

/// Principal axes kept for the screen.
pub(crate) const AXES: usize = 8;
/// Screen coordinates per key: the projection onto the axes and the residual norm.
const DIMS: usize = AXES + 1;
/// Expert keys per group (two f32 AVX2 vectors).
const GROUP: usize = 16;
/// Group boxes are scanned this many at a time (padding groups have empty boxes).
const LANES: usize = 8;
/// Keys whose centred norm exceeds this are not screened in f32 (the margin would overflow);
/// their groups are all searched exactly.
pub(super) const MAX_SCREEN_NORM: f64 = 1e15;
/// The per-query scratch (group bounds, index lists) of experts up to this many groups (2048
/// keys) lives on the stack.
const STACK_GROUPS: usize = 128;

/// [`LANES`] boxes in screen coordinates: `.0[d][l]` is the lower end of coordinate `d` of box
/// `l`, `.1` the upper end (an empty box, e.g. padding, has both at +inf).
type Boxes = ([[f32; LANES]; DIMS], [[f32; LANES]; DIMS]);

pub(crate) struct Pca {
    metric: Metric,
    width: usize,
    /// Real groups and groups padded to a multiple of [`LANES`].
    groups: usize,
    padded_groups: usize,
    /// Mean of the expert keys.
    center: Vec<f64>,
    /// The axes transposed: `axes_t[l * AXES + a]` is coordinate `l` of axis `a` (zero rows for
    /// keys narrower than [`AXES`]).
    axes_t: Vec<f64>,
    /// Group boxes, [`LANES`] groups per entry: `boxes[c]` lane `l` is group `c * LANES + l`.
    boxes: Vec<Boxes>,
    /// Boxes of the entries of `boxes` (each the union of its [`LANES`] group boxes), again
    /// [`LANES`] per entry: `supers[e]` lane `l` bounds `boxes[e * LANES + l]`.
    supers: Vec<Boxes>,
    /// Screen coordinates of each group's keys, `points[g][d][i]` (padding slots +inf).
    points: Vec<[[f32; GROUP]; DIMS]>,
    /// The expert keys (as prepared, not centred) in group order, `GROUP` rows per group.
    keys: Vec<f64>,
    /// Number of real keys in each group.
    fill: Vec<u8>,
    /// Largest centred expert norm and largest absolute coordinate of the expert keys.
    max_norm: f64,
    max_abs: f64,
    /// False when the keys are too large for the f32 screen: every group is searched.
    screen: bool,
    /// The CPU has AVX2, FMA and POPCNT: queries run [`x86::kth`].
    avx2: bool,
    /// The nearest key of the last query a batch ended with: the first guess of the next batch
    /// (one env step after another). A hint only: any value gives the same answers.
    hint: std::sync::atomic::AtomicUsize,
    /// Fraction of the expert keys' variance on the axes (for `auto`'s choice).
    pub(crate) explained: f64,
}

impl Pca {
    pub(crate) fn new(expert: &Prepared<'_>) -> Self {
        let (width, len) = (expert.width, expert.len());
        let mut center = vec![0.0; width];
        for i in 0..len {
            center.iter_mut().zip(expert.row(i)).for_each(|(c, x)| *c += x);
        }
        center.iter_mut().for_each(|c| *c /= len as f64);
        let mut cov = vec![0.0; width * width];
        let mut max_norm: f64 = 0.0;
        let mut max_abs: f64 = 0.0;
        let mut centred = vec![0.0; width];
        for i in 0..len {
            let row = expert.row(i);
            centred.iter_mut().zip(row).zip(&center).for_each(|((d, x), c)| *d = x - c);
            max_norm = max_norm.max(centred.iter().map(|x| x * x).sum::<f64>().sqrt());
            max_abs = row.iter().fold(max_abs, |m, x| m.max(x.abs()));
            for a in 0..width {
                let ca = centred[a];
                for b in a..width {
                    cov[a * width + b] += ca * centred[b];
                }
            }
        }
        for a in 0..width {
            for b in 0..a {
                cov[a * width + b] = cov[b * width + a];
            }
        }
        let total: f64 = (0..width).map(|a| cov[a * width + a]).sum();
        let (values, vectors) = symmetric_eigen(&cov, width);
        let mut order: Vec<usize> = (0..width).collect();
        order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
        let kept = AXES.min(width);
        let mut axes: Vec<Vec<f64>> =
            order[..kept].iter().map(|&j| (0..width).map(|l| vectors[l * width + j]).collect()).collect();
        orthonormalise(&mut axes);
        let explained =
            if total > 0.0 { order[..kept].iter().map(|&j| values[j].max(0.0)).sum::<f64>() / total } else { 1.0 };
        let mut axes_t = vec![0.0; width * AXES];
        for (a, axis) in axes.iter().enumerate() {
            for l in 0..width {
                axes_t[l * AXES + a] = axis[l];
            }
        }

        let mut pca = Pca {
            metric: expert.metric,
            width,
            groups: 0,
            padded_groups: 0,
            center,
            axes_t,
            boxes: vec![],
            supers: vec![],
            points: vec![],
            keys: vec![],
            fill: vec![],
            max_norm,
            max_abs,
            screen: max_norm <= MAX_SCREEN_NORM,
            avx2: has_avx2(),
            hint: std::sync::atomic::AtomicUsize::new(0),
            explained,
        };
        // screen coordinates of every expert key, in f64
        let coords: Vec<[f64; DIMS]> = (0..len).map(|i| pca.project(expert.row(i)).0).collect();
        let mut idx: Vec<u32> = (0..len as u32).collect();
        let mut leaves = Vec::new();
        split(&coords, &mut idx, 0, &mut leaves);

        let groups = leaves.len();
        let padded = groups.div_ceil(LANES) * LANES;
        let mut boxes = vec![([[f32::INFINITY; LANES]; DIMS], [[f32::INFINITY; LANES]; DIMS]); padded / LANES];
        let mut points = vec![[[f32::INFINITY; GROUP]; DIMS]; groups];
        let mut keys = vec![0.0; groups * GROUP * width];
        let mut fill = Vec::with_capacity(groups);
        for (g, &(start, end)) in leaves.iter().enumerate() {
            for d in 0..DIMS {
                let mut l = f32::INFINITY;
                let mut h = f32::NEG_INFINITY;
                for (i, &j) in idx[start..end].iter().enumerate() {
                    let v = coords[j as usize][d] as f32;
                    points[g][d][i] = v;
                    l = l.min(v);
                    h = h.max(v);
                }
                boxes[g / LANES].0[d][g % LANES] = l;
                boxes[g / LANES].1[d][g % LANES] = h;
            }
            for (i, &j) in idx[start..end].iter().enumerate() {
                keys[(g * GROUP + i) * width..(g * GROUP + i + 1) * width].copy_from_slice(expert.row(j as usize));
            }
            fill.push((end - start) as u8);
        }
        let mut supers =
            vec![([[f32::INFINITY; LANES]; DIMS], [[f32::INFINITY; LANES]; DIMS]); boxes.len().div_ceil(LANES)];
        for (c, (lo, hi)) in boxes.iter().enumerate() {
            let real = (groups - c * LANES).min(LANES);
            for d in 0..DIMS {
                supers[c / LANES].0[d][c % LANES] = lo[d][..real].iter().copied().fold(f32::INFINITY, f32::min);
                supers[c / LANES].1[d][c % LANES] = hi[d][..real].iter().copied().fold(f32::NEG_INFINITY, f32::max);
            }
        }
        (pca.groups, pca.padded_groups, pca.boxes, pca.supers, pca.points, pca.keys, pca.fill) =
            (groups, padded, boxes, supers, points, keys, fill);
        pca
    }

    /// Key `j` of group `g` (as prepared).
    #[inline(always)]
    fn key(&self, g: usize, j: usize) -> &[f64] {
        self.flat_key(g * GROUP + j)
    }

    /// Key `id = g * GROUP + j` (as prepared).
    #[inline(always)]
    fn flat_key(&self, id: usize) -> &[f64] {
        let w = self.width;
        &self.keys[id * w..(id + 1) * w]
    }

    /// Screen coordinates of a key (projection onto the axes, residual norm) and its centred norm.
    #[inline(always)]
    fn project(&self, x: &[f64]) -> ([f64; DIMS], f64) {
        let mut p = [0.0f64; AXES];
        let mut n2 = 0.0;
        for (l, (&xl, &cl)) in x.iter().zip(&self.center).enumerate() {
            let v = xl - cl;
            n2 += v * v;
            let col = &self.axes_t[l * AXES..(l + 1) * AXES];
            p.iter_mut().zip(col).for_each(|(p, &c)| *p += v * c);
        }
        let p2: f64 = p.iter().map(|v| v * v).sum();
        let mut out = [0.0; DIMS];
        out[..AXES].copy_from_slice(&p);
        out[AXES] = (n2 - p2).max(0.0).sqrt();
        (out, n2.sqrt())
    }

    /// Rigorous bound on how far a computed f32 screen bound of a query with centred norm
    /// `q_norm` can exceed the true `LB` (so `LB_computed - margin <= |q - e|^2` for every key):
    /// - f32 rounding of the stored coordinates, the differences, squares and the 9-term sum:
    ///   below `30 u32 s^2` with `s = |q| + max |e|` (each coordinate is at most `s` in size);
    /// - the residual norms come from `|x|^2 - |Px|^2` in f64, whose cancellation leaves an
    ///   error of at most `sqrt(2 (w + 10) u64) |x|` in each norm, so at most
    ///   `4 sqrt(2 (w + 10) u64) s^2` in `(|r(q)| - |r(e)|)^2`;
    /// - centring in f64 moves each coordinate by at most `2 u64 max|x|`, the axes are
    ///   orthonormal to `1e-13`: `(4 sqrt(w) u64 max|x| + 1e-13 s) (2 s + 1)` covers both.
    ///
    /// The sum is doubled for safety; it costs nothing measurable (it is ~1e-6 s^2).
    fn margin(&self, q_norm: f64, q_abs: f64) -> f64 {
        let u32_ = f32::EPSILON as f64 / 2.0;
        let u64_ = f64::EPSILON / 2.0;
        let w = self.width as f64;
        let s = q_norm + self.max_norm;
        let a = q_abs.max(self.max_abs);
        2.0 * (30.0 * u32_ * s * s
            + 4.0 * (2.0 * (w + 10.0) * u64_).sqrt() * s * s
            + (4.0 * w.sqrt() * u64_ * a + 1e-13 * s) * (2.0 * s + 1.0))
    }

    /// f32 threshold: a key whose computed bound is above it cannot be among the k nearest,
    /// given the current k-th best exact squared distance `best` (+inf while fewer than k).
    #[inline(always)]
    fn threshold(&self, best: f64, margin: f64) -> f32 {
        if !best.is_finite() {
            return f32::MAX; // padding slots (+inf) stay excluded
        }
        // computed exact distances are within (w + 2) u64 relative of the true ones
        let t = best * (1.0 + (self.width as f64 + 2.0) * f64::EPSILON) + margin;
        let t32 = t as f32;
        let t32 = if (t32 as f64) < t { t32.next_up() } else { t32 };
        // never +inf: padding groups, bounds and keys hold +inf and must stay excluded (a
        // threshold past f32::MAX, from keys near 1e20, let them through); real bounds are finite
        t32.min(f32::MAX)
    }
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Splits `idx[..]` (keys by their screen coordinates) into leaves of at most [`GROUP`] keys:
/// median cuts along the coordinate of largest variance, at multiples of `GROUP` so that all
/// leaves but the last are full. Leaves are `(start, end)` ranges of `idx`.
fn split(coords: &[[f64; DIMS]], idx: &mut [u32], offset: usize, leaves: &mut Vec<(usize, usize)>) {
    let n = idx.len();
    if n <= GROUP {
        leaves.push((offset, offset + n));
        return;
    }
    let mut best_d = 0;
    let mut best_var = -1.0;
    for d in 0..DIMS {
        let mean = idx.iter().map(|&j| coords[j as usize][d]).sum::<f64>() / n as f64;
        let var = idx.iter().map(|&j| (coords[j as usize][d] - mean).powi(2)).sum::<f64>();
        if var > best_var {
            (best_d, best_var) = (d, var);
        }
    }
    let half = ((n / 2).div_ceil(GROUP) * GROUP).clamp(GROUP, n - 1);
    idx.select_nth_unstable_by(half, |&a, &b| coords[a as usize][best_d].total_cmp(&coords[b as usize][best_d]));
    let (left, right) = idx.split_at_mut(half);
    split(coords, left, offset, leaves);
    split(coords, right, offset + half, leaves);
}

impl Search for Pca {
    fn kth(&self, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        debug_assert_eq!(queries.space(), Space::SquaredL2);
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU has AVX2, FMA and POPCNT.
            return unsafe { x86::kth(self, queries, k, out) };
        }
        kth_portable(self, queries, k, out);
    }
}

/// The search for a batch of queries in portable code (the x86 AVX2 kernel below does the same
/// with explicit SIMD; tests check that both agree).
fn kth_portable<'a>(pca: &Pca, queries: &Prepared<'a>, k: usize, out: &mut [f64]) {
    let mut lbs = vec![0f32; pca.padded_groups];
    let mut best = KSmallest::new(k);
    for (i, o) in out.iter_mut().enumerate() {
        let q = queries.row(i);
        best.clear();
        let (coords, q_norm) = pca.project(q);
        let q_abs = q.iter().fold(0f64, |m, x| m.max(x.abs()));
        let screen = pca.screen && q_norm <= MAX_SCREEN_NORM;
        let margin = pca.margin(q_norm, q_abs);
        let mut p = [0f32; DIMS];
        p.iter_mut().zip(&coords).for_each(|(p, &c)| *p = c as f32);
        let first = if screen {
            group_bounds(pca, &p, &mut lbs)
        } else {
            lbs.iter_mut().for_each(|v| *v = 0.0);
            lbs[pca.groups..].iter_mut().for_each(|v| *v = f32::INFINITY);
            0
        };
        // the group with the smallest bound sets a first k-th best distance (usually within a
        // few per cent of the final one), then every group whose bound is still within it
        visit_group(pca, first, q, &p, screen, margin, &mut best);
        for (c, chunk) in lbs.chunks_exact(LANES).enumerate() {
            let t = pca.threshold(best.bound(), margin);
            let mut hits = 0u32;
            for (l, &lb) in chunk.iter().enumerate() {
                hits |= ((lb <= t) as u32) << l;
            }
            while hits != 0 {
                let g = c * LANES + hits.trailing_zeros() as usize;
                hits &= hits - 1;
                if g != first && lbs[g] <= pca.threshold(best.bound(), margin) {
                    visit_group(pca, g, q, &p, screen, margin, &mut best);
                }
            }
        }
        *o = finish(pca.metric, best.bound());
    }
}

/// Lower bound of the query's distance to every group's box, `LANES` groups at a time; returns
/// the group with the smallest bound.
#[inline(always)]
fn group_bounds(pca: &Pca, p: &[f32; DIMS], lbs: &mut [f32]) -> usize {
    let mut min_v = [f32::INFINITY; LANES];
    let mut min_i = [0u32; LANES];
    for (c, (out, (lo, hi))) in lbs.chunks_exact_mut(LANES).zip(&pca.boxes).enumerate() {
        let mut acc = [0f32; LANES];
        for d in 0..DIMS {
            for l in 0..LANES {
                let below = lo[d][l] - p[d];
                let above = p[d] - hi[d][l];
                let gap = if below > above { below } else { above };
                let gap = if gap > 0.0 { gap } else { 0.0 };
                acc[l] += gap * gap;
            }
        }
        for l in 0..LANES {
            let smaller = acc[l] < min_v[l];
            min_v[l] = if smaller { acc[l] } else { min_v[l] };
            min_i[l] = if smaller { c as u32 } else { min_i[l] };
        }
        out.copy_from_slice(&acc);
    }
    let mut best = 0;
    for l in 1..LANES {
        if min_v[l] < min_v[best] {
            best = l;
        }
    }
    min_i[best] as usize * LANES + best
}

/// Bounds the query's distance to each key of group `g` and computes the exact distance of
/// those that may still be among the k nearest.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn visit_group(pca: &Pca, g: usize, q: &[f64], p: &[f32; DIMS], screen: bool, margin: f64, best: &mut KSmallest) {
    let w = pca.width;
    let fill = pca.fill[g] as usize;
    let mut lb = [0f32; GROUP];
    if screen {
        let pts = &pca.points[g];
        for d in 0..DIMS {
            let col = &pts[d];
            for i in 0..GROUP {
                let diff = p[d] - col[i];
                lb[i] += diff * diff;
            }
        }
    }
    let mut t = pca.threshold(best.bound(), margin);
    for (i, &b) in lb[..fill].iter().enumerate() {
        if b <= t {
            let row = &pca.keys[(g * GROUP + i) * w..(g * GROUP + i + 1) * w];
            best.push(squared_l2(q, row));
            t = pca.threshold(best.bound(), margin);
        }
    }
}

/// Exact squared L2 distance in f64, four partial sums (vectorised).
#[inline(always)]
pub(crate) fn squared_l2(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    let mut tail = 0.0;
    for (x, y) in ta.iter().zip(tb) {
        tail += (x - y) * (x - y);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The query kernel with explicit AVX2 + FMA: the group boxes 8 at a time, the keys of a
    //! group 16 at a time, compare masks instead of branches, exact f64 distances 4 lanes wide.

    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    use super::{finish, KSmallest, Pca, Prepared, DIMS, GROUP, LANES, MAX_SCREEN_NORM, STACK_GROUPS};

    #[target_feature(enable = "avx2,fma,popcnt")]
    pub(super) unsafe fn kth(pca: &Pca, queries: &Prepared<'_>, k: usize, out: &mut [f64]) {
        // scratch on the stack for experts up to STACK_GROUPS groups (one env step allocates
        // nothing): index lists for k = 1, every group's bound for k > 1
        let mut list_stack = [MaybeUninit::<u32>::uninit(); STACK_WORDS];
        let mut list_heap = HEAP.with_borrow_mut(std::mem::take);
        let mut lists = (k == 1).then(|| Lists::new(pca, &mut list_stack, &mut list_heap));
        let mut stack = [0f32; STACK_GROUPS];
        let mut heap = Vec::new();
        let lbs: &mut [f32] = if k == 1 {
            &mut []
        } else if pca.padded_groups <= STACK_GROUPS {
            &mut stack[..pca.padded_groups]
        } else {
            heap.resize(pca.padded_groups, 0f32);
            &mut heap
        };
        let mut best = KSmallest::new(if k == 1 { 0 } else { k });
        // k = 1: the previous query's nearest key (consecutive queries of a trajectory share
        // it often) is the first guess; any valid key gives the same answers
        let mut warm = pca.hint.load(std::sync::atomic::Ordering::Relaxed);
        if !(warm < pca.groups * GROUP && (warm % GROUP) < pca.fill[warm / GROUP] as usize) {
            warm = 0;
        }
        for (i, o) in out.iter_mut().enumerate() {
            let q = queries.row(i);
            best.reset(k);
            let (coords, q_norm, q_abs) = project(pca, q);
            let margin = pca.margin(q_norm, q_abs);
            if !(pca.screen && q_norm <= MAX_SCREEN_NORM) {
                for g in 0..pca.groups {
                    for j in 0..pca.fill[g] as usize {
                        best.push(squared_l2(q, pca.key(g, j)));
                    }
                }
                *o = finish(pca.metric, best.bound());
                continue;
            }
            let mut p = [_mm256_setzero_ps(); DIMS];
            p.iter_mut().zip(&coords).for_each(|(p, &c)| *p = _mm256_set1_ps(c as f32));
            if let Some(lists) = lists.as_mut() {
                let (d, at) = nearest(pca, q, &p, margin, warm, lists);
                warm = at;
                *o = finish(pca.metric, d);
                continue;
            }
            let first = group_bounds(pca, &p, lbs);
            // the group with the smallest bound sets a first k-th best distance (usually within a
            // few per cent of the final one), then every group whose bound is still within it
            let mut t = pca.threshold(f64::INFINITY, margin);
            visit(pca, first, q, &p, margin, &mut best, &mut t);
            for c in 0..pca.padded_groups / LANES {
                let lb = _mm256_loadu_ps(lbs.as_ptr().add(c * LANES));
                let mut mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, _mm256_set1_ps(t))) as u32;
                while mask != 0 {
                    let g = c * LANES + mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    if g != first && lbs[g] <= t {
                        visit(pca, g, q, &p, margin, &mut best, &mut t);
                    }
                }
            }
            *o = finish(pca.metric, best.bound());
        }
        pca.hint.store(warm, std::sync::atomic::Ordering::Relaxed);
        drop(lists);
        HEAP.with_borrow_mut(|h| *h = list_heap);
    }

    thread_local! {
        /// The heap scratch of [`Lists`] (experts above [`STACK_GROUPS`] groups), kept between
        /// calls: one env step against a whole-dataset expert would otherwise allocate megabytes.
        static HEAP: std::cell::RefCell<Vec<MaybeUninit<u32>>> = const { std::cell::RefCell::new(Vec::new()) };
    }

    /// [`Pca::project`] with independent accumulators (a 25-long chain of dependent FMAs would
    /// cost more than the rest of it), and the query's largest absolute coordinate.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn project(pca: &Pca, x: &[f64]) -> ([f64; DIMS], f64, f64) {
        const _: () = assert!(super::AXES == 8);
        let w = pca.width.min(x.len());
        let (xp, cp, ap) = (x.as_ptr(), pca.center.as_ptr(), pca.axes_t.as_ptr());
        let mut acc = [_mm256_setzero_pd(); 4];
        let mut n2 = [_mm256_setzero_pd(); 2];
        let mut big = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let mut l = 0;
        while l + 4 <= w {
            let xv = _mm256_loadu_pd(xp.add(l));
            let v = _mm256_sub_pd(xv, _mm256_loadu_pd(cp.add(l)));
            n2[(l / 4) % 2] = _mm256_fmadd_pd(v, v, n2[(l / 4) % 2]);
            big = _mm256_max_pd(big, _mm256_andnot_pd(sign, xv));
            let mut vs = [0f64; 4];
            _mm256_storeu_pd(vs.as_mut_ptr(), v);
            for (i, &vi) in vs.iter().enumerate() {
                let b = _mm256_set1_pd(vi);
                let col = ap.add((l + i) * 8);
                let a = 2 * (i % 2);
                acc[a] = _mm256_fmadd_pd(b, _mm256_loadu_pd(col), acc[a]);
                acc[a + 1] = _mm256_fmadd_pd(b, _mm256_loadu_pd(col.add(4)), acc[a + 1]);
            }
            l += 4;
        }
        let mut tail_n2 = 0.0;
        let mut tail_abs = 0f64;
        while l < w {
            let v = *xp.add(l) - *cp.add(l);
            tail_n2 += v * v;
            tail_abs = tail_abs.max((*xp.add(l)).abs());
            let b = _mm256_set1_pd(v);
            let col = ap.add(l * 8);
            acc[0] = _mm256_fmadd_pd(b, _mm256_loadu_pd(col), acc[0]);
            acc[1] = _mm256_fmadd_pd(b, _mm256_loadu_pd(col.add(4)), acc[1]);
            l += 1;
        }
        let mut out = [0f64; DIMS];
        _mm256_storeu_pd(out.as_mut_ptr(), _mm256_add_pd(acc[0], acc[2]));
        _mm256_storeu_pd(out.as_mut_ptr().add(4), _mm256_add_pd(acc[1], acc[3]));
        let mut parts = [0f64; 4];
        _mm256_storeu_pd(parts.as_mut_ptr(), _mm256_add_pd(n2[0], n2[1]));
        let n2 = (parts[0] + parts[1]) + (parts[2] + parts[3]) + tail_n2;
        _mm256_storeu_pd(parts.as_mut_ptr(), big);
        let q_abs = parts.iter().fold(tail_abs, |m, &v| m.max(v));
        let p2: f64 = out[..super::AXES].iter().map(|v| v * v).sum();
        out[super::AXES] = (n2 - p2).max(0.0).sqrt();
        (out, n2.sqrt(), q_abs)
    }

    /// Scratch lists for [`nearest`]: the groups that pass the screen and their bounds, then
    /// the keys (`g * GROUP + j`), each with [`LANES`] slots of slack for the 8-wide stores of
    /// [`append`]. Uninitialised: only entries [`append`] wrote are read (an env step
    /// does not pay for zeroing them).
    pub(super) struct Lists<'a> {
        groups: &'a mut [MaybeUninit<u32>],
        group_bounds: &'a mut [MaybeUninit<f32>],
        keys: &'a mut [MaybeUninit<u32>],
    }

    /// Words of scratch [`Lists`] needs for `pca`.
    fn list_words(pca: &Pca) -> usize {
        2 * (pca.padded_groups + LANES) + pca.groups * GROUP + LANES
    }

    /// Scratch words on the stack: enough for experts of up to [`STACK_GROUPS`] groups.
    pub(super) const STACK_WORDS: usize = 2 * (STACK_GROUPS + LANES) + STACK_GROUPS * GROUP + LANES;

    impl<'a> Lists<'a> {
        /// Lists for `pca`, in `stack` when it is large enough, else in `heap`.
        pub(super) fn new(
            pca: &Pca,
            stack: &'a mut [MaybeUninit<u32>; STACK_WORDS],
            heap: &'a mut Vec<MaybeUninit<u32>>,
        ) -> Self {
            let words = list_words(pca);
            let buf: &mut [MaybeUninit<u32>] = if words <= STACK_WORDS {
                &mut stack[..words]
            } else {
                heap.resize(words, MaybeUninit::uninit());
                heap
            };
            let ng = pca.padded_groups + LANES;
            let (groups, rest) = buf.split_at_mut(ng);
            let (group_bounds, keys) = rest.split_at_mut(ng);
            Lists { groups, group_bounds: as_f32(group_bounds), keys }
        }
    }

    /// Uninitialised u32 scratch as uninitialised f32 scratch.
    fn as_f32(words: &mut [MaybeUninit<u32>]) -> &mut [MaybeUninit<f32>] {
        // SAFETY: f32 and u32 have the same size and alignment, and nothing is initialised.
        unsafe { &mut *(words as *mut [MaybeUninit<u32>] as *mut [MaybeUninit<f32>]) }
    }

    /// `LANE_INDEX[m]`: the positions of the set bits of the 8-bit mask `m`, one per byte from
    /// the lowest (a left-pack table: [`append`] turns a compare mask into a list of indices).
    const LANE_INDEX: [u64; 256] = {
        let mut table = [0u64; 256];
        let mut m = 0;
        while m < 256 {
            let (mut n, mut b) = (0, 0);
            while b < 8 {
                if (m >> b) & 1 == 1 {
                    table[m] |= (b as u64) << (8 * n);
                    n += 1;
                }
                b += 1;
            }
            m += 1;
        }
        table
    };

    /// Appends `base + l` to `ids[*n..]` for each set bit `l` of the 8-bit `mask`, without a
    /// branch (it writes 8 slots and advances `*n` by the number of set bits).
    #[inline]
    #[target_feature(enable = "avx2,fma,popcnt")]
    unsafe fn append(ids: &mut [MaybeUninit<u32>], n: &mut usize, mask: u32, base: u32) {
        debug_assert!(mask < 256 && *n + LANES <= ids.len());
        let id = _mm256_add_epi32(lanes(mask), _mm256_set1_epi32(base as i32));
        _mm256_storeu_si256(ids.as_mut_ptr().add(*n) as *mut __m256i, id);
        *n += mask.count_ones() as usize;
    }

    /// [`append`], and lane `l` of `values` to `vals[*n..]` beside each `base + l`.
    #[inline]
    #[target_feature(enable = "avx2,fma,popcnt")]
    unsafe fn append_with(
        ids: &mut [MaybeUninit<u32>],
        vals: &mut [MaybeUninit<f32>],
        n: &mut usize,
        mask: u32,
        base: u32,
        values: __m256,
    ) {
        debug_assert!(*n + LANES <= vals.len());
        _mm256_storeu_ps(vals.as_mut_ptr().add(*n) as *mut f32, _mm256_permutevar8x32_ps(values, lanes(mask)));
        append(ids, n, mask, base);
    }

    /// The set lanes of the 8-bit `mask`, packed from lane 0 (the rest are 0).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn lanes(mask: u32) -> __m256i {
        _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(LANE_INDEX[mask as usize & 0xff] as i64))
    }

    /// k = 1: the exact nearest squared distance and the key (`g * GROUP + j`) that has it.
    ///
    /// 1. The `warm` key's exact distance sets a threshold `t`.
    /// 2. Every group whose box is within `t` is listed with its bound, looking only into the
    ///    entries of [`Pca::boxes`] whose union box ([`Pca::supers`]) is within `t`.
    /// 3. The key with the smallest bound in the listed group with the smallest bound is the
    ///    second guess (usually the answer or close to it): `t` falls to its distance.
    /// 4. Every key of the listed groups still within `t` is listed, and their exact
    ///    distances are compared.
    ///
    /// Lists (a branchless left-pack of compare masks) instead of nested data-dependent loops:
    /// a mispredicted branch costs about as much as the screen of a whole group.
    #[inline]
    #[target_feature(enable = "avx2,fma,popcnt")]
    unsafe fn nearest(
        pca: &Pca,
        q: &[f64],
        p: &[__m256; DIMS],
        margin: f64,
        warm: usize,
        lists: &mut Lists<'_>,
    ) -> (f64, usize) {
        let mut at = warm;
        let mut best = squared_l2(q, pca.flat_key(warm));
        let tv = _mm256_set1_ps(pca.threshold(best, margin));
        let mut ng = 0;
        for (e, sup) in pca.supers.iter().enumerate() {
            let mut chunks = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(box_bounds(sup, p), tv)) as u32;
            while chunks != 0 {
                let c = e * LANES + chunks.trailing_zeros() as usize;
                chunks &= chunks - 1;
                let lb = box_bounds(pca.boxes.get_unchecked(c), p);
                let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, tv)) as u32;
                append_with(lists.groups, lists.group_bounds, &mut ng, mask, (c * LANES) as u32, lb);
            }
        }
        if ng == 0 {
            return (best, at); // every box is beyond the warm key: it is the nearest
        }
        // selects, not a branch (a mispredicted one costs more than this whole loop)
        let (mut lowest, mut low) = (0, f32::INFINITY);
        for i in 0..ng {
            let b = lists.group_bounds.get_unchecked(i).assume_init();
            let lower = b < low;
            lowest = if lower { i } else { lowest };
            low = if lower { b } else { low };
        }
        let g0 = lists.groups.get_unchecked(lowest).assume_init() as usize;
        let (a0, a1) = key_bounds(pca, g0, p);
        let j0 = argmin(a0, a1);
        let d = squared_l2(q, pca.flat_key(g0 * GROUP + j0));
        if d < best {
            (best, at) = (d, g0 * GROUP + j0);
        }
        let t = pca.threshold(best, margin);
        let mut nk = 0;
        let mask = below(a0, a1, t) & !(1 << j0);
        append(lists.keys, &mut nk, mask & 0xff, (g0 * GROUP) as u32);
        append(lists.keys, &mut nk, mask >> 8, (g0 * GROUP + LANES) as u32);
        for i in 0..ng {
            let g = lists.groups.get_unchecked(i).assume_init() as usize;
            if g == g0 || lists.group_bounds.get_unchecked(i).assume_init() > t {
                continue;
            }
            let (a0, a1) = key_bounds(pca, g, p);
            let mask = below(a0, a1, t);
            append(lists.keys, &mut nk, mask & 0xff, (g * GROUP) as u32);
            append(lists.keys, &mut nk, mask >> 8, (g * GROUP + LANES) as u32);
        }
        for i in 0..nk {
            let id = lists.keys.get_unchecked(i).assume_init() as usize;
            let d = squared_l2(q, pca.flat_key(id));
            if d < best {
                (best, at) = (d, id);
            }
        }
        (best, at)
    }

    /// The lane (0..16) of the smallest of the 16 bounds.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn argmin(a0: __m256, a1: __m256) -> usize {
        let m = _mm256_min_ps(a0, a1);
        let m = _mm256_min_ps(m, _mm256_permute2f128_ps::<1>(m, m));
        let m = _mm256_min_ps(m, _mm256_shuffle_ps::<0b01_00_11_10>(m, m));
        let m = _mm256_min_ps(m, _mm256_shuffle_ps::<0b10_11_00_01>(m, m));
        let e0 = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(a0, m)) as u32;
        let e1 = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(a1, m)) as u32;
        let mask = e0 | (e1 << 8);
        if mask == 0 {
            0 // unreachable for finite bounds; lane 0 is a valid (if poor) guess
        } else {
            mask.trailing_zeros() as usize
        }
    }

    /// The query's squared distance to each of [`LANES`] boxes (0 inside).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn box_bounds((lo, hi): &super::Boxes, p: &[__m256; DIMS]) -> __m256 {
        let zero = _mm256_setzero_ps();
        let mut acc = [zero; 2];
        for d in 0..DIMS {
            let below = _mm256_sub_ps(_mm256_loadu_ps(lo[d].as_ptr()), p[d]);
            let above = _mm256_sub_ps(p[d], _mm256_loadu_ps(hi[d].as_ptr()));
            let gap = _mm256_max_ps(_mm256_max_ps(below, above), zero);
            acc[d % 2] = _mm256_fmadd_ps(gap, gap, acc[d % 2]);
        }
        _mm256_add_ps(acc[0], acc[1])
    }

    /// The screen bounds of the 16 keys of group `g` (two vectors of 8).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn key_bounds(pca: &Pca, g: usize, p: &[__m256; DIMS]) -> (__m256, __m256) {
        let pts = &pca.points[g];
        let mut a0 = _mm256_setzero_ps();
        let mut a1 = _mm256_setzero_ps();
        for d in 0..DIMS {
            let x0 = _mm256_sub_ps(p[d], _mm256_loadu_ps(pts[d].as_ptr()));
            let x1 = _mm256_sub_ps(p[d], _mm256_loadu_ps(pts[d].as_ptr().add(8)));
            a0 = _mm256_fmadd_ps(x0, x0, a0);
            a1 = _mm256_fmadd_ps(x1, x1, a1);
        }
        (a0, a1)
    }

    /// Bit `j` set for each key whose bound is at most `t` (padding keys hold +inf and `t` is at
    /// most f32::MAX, so they never pass).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn below(a0: __m256, a1: __m256, t: f32) -> u32 {
        const _: () = assert!(GROUP == 16);
        let tv = _mm256_set1_ps(t);
        let m0 = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(a0, tv)) as u32;
        let m1 = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(a1, tv)) as u32;
        m0 | (m1 << 8)
    }

    /// Writes every group's box bound into `lbs`; returns the group with the smallest.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn group_bounds(pca: &Pca, p: &[__m256; DIMS], lbs: &mut [f32]) -> usize {
        let mut min_v = _mm256_set1_ps(f32::INFINITY);
        let mut min_c = _mm256_setzero_si256();
        let mut c_v = _mm256_setzero_si256();
        let one = _mm256_set1_epi32(1);
        for (c, b) in pca.boxes.iter().enumerate() {
            let acc = box_bounds(b, p);
            _mm256_storeu_ps(lbs.as_mut_ptr().add(c * LANES), acc);
            let smaller = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(acc, min_v));
            min_v = _mm256_min_ps(acc, min_v);
            min_c = _mm256_blendv_epi8(min_c, c_v, smaller);
            c_v = _mm256_add_epi32(c_v, one);
        }
        let mut v = [0f32; LANES];
        let mut c = [0u32; LANES];
        _mm256_storeu_ps(v.as_mut_ptr(), min_v);
        _mm256_storeu_si256(c.as_mut_ptr() as *mut __m256i, min_c);
        let mut l_best = 0;
        for l in 1..LANES {
            if v[l] < v[l_best] {
                l_best = l;
            }
        }
        c[l_best] as usize * LANES + l_best
    }

    /// Bounds the query's distance to the keys of group `g` and computes the exact distance of
    /// those within the threshold `t`, which it lowers as the k-th best distance falls.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn visit(
        pca: &Pca,
        g: usize,
        q: &[f64],
        p: &[__m256; DIMS],
        margin: f64,
        best: &mut KSmallest,
        t: &mut f32,
    ) {
        let (a0, a1) = key_bounds(pca, g, p);
        let mut mask = below(a0, a1, *t);
        while mask != 0 {
            let j = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let before = best.bound();
            best.push(squared_l2(q, pca.key(g, j)));
            if best.bound() < before {
                *t = pca.threshold(best.bound(), margin);
                mask &= below(a0, a1, *t);
            }
        }
    }

    /// Exact squared L2 distance in f64, 8 columns per step.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn squared_l2(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc0 = _mm256_setzero_pd();
        let mut acc1 = _mm256_setzero_pd();
        let mut j = 0;
        while j + 8 <= n {
            let d0 = _mm256_sub_pd(_mm256_loadu_pd(pa.add(j)), _mm256_loadu_pd(pb.add(j)));
            let d1 = _mm256_sub_pd(_mm256_loadu_pd(pa.add(j + 4)), _mm256_loadu_pd(pb.add(j + 4)));
            acc0 = _mm256_fmadd_pd(d0, d0, acc0);
            acc1 = _mm256_fmadd_pd(d1, d1, acc1);
            j += 8;
        }
        if j + 4 <= n {
            let d0 = _mm256_sub_pd(_mm256_loadu_pd(pa.add(j)), _mm256_loadu_pd(pb.add(j)));
            acc0 = _mm256_fmadd_pd(d0, d0, acc0);
            j += 4;
        }
        let acc = _mm256_add_pd(acc0, acc1);
        let pair = _mm_add_pd(_mm256_castpd256_pd128(acc), _mm256_extractf128_pd::<1>(acc));
        let mut sum = _mm_cvtsd_f64(_mm_add_sd(pair, _mm_unpackhi_pd(pair, pair)));
        while j < n {
            let d = a[j] - b[j];
            sum += d * d;
            j += 1;
        }
        sum
    }
}

/// Eigen-decomposition of a symmetric `n x n` matrix (row-major) by cyclic Jacobi rotations:
/// eigenvalues and the eigenvectors as the columns of a row-major matrix.
pub(crate) fn symmetric_eigen(m: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = m.to_vec();
    let mut v = vec![0.0; n * n];
    (0..n).for_each(|i| v[i * n + i] = 1.0);
    let scale: f64 = a.iter().map(|x| x * x).sum::<f64>();
    for _sweep in 0..64 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j].powi(2))
            .sum();
        if off <= 1e-30 * scale || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

/// Modified Gram-Schmidt, twice (orthonormal to ~1e-15 in f64); a vector that collapses is
/// replaced by zeros (it then bounds nothing, which keeps the bound valid).
fn orthonormalise(vs: &mut [Vec<f64>]) {
    for _ in 0..2 {
        for i in 0..vs.len() {
            for j in 0..i {
                let dot: f64 = vs[i].iter().zip(&vs[j]).map(|(a, b)| a * b).sum();
                let (head, tail) = vs.split_at_mut(i);
                tail[0].iter_mut().zip(&head[j]).for_each(|(a, b)| *a -= dot * b);
            }
            let norm = vs[i].iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 1e-8 {
                vs[i].iter_mut().for_each(|x| *x /= norm);
            } else {
                vs[i].iter_mut().for_each(|x| *x = 0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 kernel and the portable one give the same distances, for k = 1 and k = 3.
    #[test]
    fn avx2_and_portable_kernels_agree() {
        let width = 25;
        let rows: Vec<f64> =
            (0..1500 * width).map(|i| ((i as f64) * 0.0131).sin() * 3.0 + ((i % width) as f64 * 0.7).cos()).collect();
        let (expert, queries) = rows.split_at(500 * width);
        let prepared = Prepared::new(expert, width, Metric::Euclidean, "expert").unwrap();
        let mut pca = Pca::new(&prepared);
        let q = Prepared::new(queries, width, Metric::Euclidean, "queries").unwrap();
        for k in [1, 3] {
            let mut portable = vec![0.0; q.len()];
            kth_portable(&pca, &q, k, &mut portable);
            let avx2 = pca.avx2;
            pca.avx2 = has_avx2();
            let mut fast = vec![0.0; q.len()];
            pca.kth(&q, k, &mut fast);
            pca.avx2 = avx2;
            for (a, b) in portable.iter().zip(&fast) {
                assert!((a - b).abs() <= 1e-13 * (1.0 + a), "k={k}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn jacobi_diagonalises() {
        let n = 5;
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                m[i * n + j] = 1.0 / (1.0 + i as f64 + j as f64) + if i == j { i as f64 } else { 0.0 };
            }
        }
        let (vals, vecs) = symmetric_eigen(&m, n);
        for j in 0..n {
            for i in 0..n {
                let mv: f64 = (0..n).map(|k| m[i * n + k] * vecs[k * n + j]).sum();
                assert!((mv - vals[j] * vecs[i * n + j]).abs() < 1e-12);
            }
        }
    }
}
