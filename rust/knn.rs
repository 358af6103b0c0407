//! Exact k-nearest-neighbour search: a pruned, vectorised brute force.
//!
//! The reference cloud is held in a [`Layout`]: chunks of [`LANES`] spatially close points
//! with their bounding boxes. For one query point the kernel
//!
//! 1. computes the distance lower bound of every chunk box (vectorised over chunks) and
//!    visits the closest chunk first: the `k`-th smallest distance inside it bounds the
//!    query's true `k`-th neighbour distance from above;
//! 2. visits every other chunk whose lower bound does not exceed that bound — no chunk that
//!    could hold one of the `k` nearest points is skipped, so the result is exact;
//! 3. pushes each visited chunk's squared distances through a branch-free insertion network
//!    that keeps, per lane, the `K` smallest values seen; the union of the per-lane lists
//!    holds the global top-`K`, which a short merge extracts.
//!
//! No distance is stored beyond one chunk, so no N×M matrix exists at any point. `K` is a
//! const generic for `k ≤ MAX_NETWORK_K`; larger `k` take a selection over one row buffer
//! (no pruning). The loops are written so LLVM vectorises them; they are compiled three
//! times (AVX-512, AVX2+FMA, baseline) and the widest the CPU has is picked at run time
//! (by [`crate::simd`]; `MACE_SIMD=avx2|none` narrows it).

use crate::error::{InputError, Result};
pub use crate::layout::{Layout, LANES};
use crate::real::{fmax, Real};
use crate::simd::{simd_level, Simd};
use rayon::prelude::*;

/// Largest `k` served by the register network; larger `k` take the selection path.
pub const MAX_NETWORK_K: usize = 8;
/// Query points per parallel work item.
const QUERY_BLOCK: usize = 256;

/// Squared distances from `q` to one chunk. With `FMA` (only in the copies compiled for
/// CPUs that have it) the sums of products are fused multiply-adds.
#[inline(always)]
fn chunk_dist<T: Real, const FMA: bool>(q: &[T; 3], r: &Layout<T>, c: usize) -> [T; LANES] {
    let (x, y, z) = r.chunk(c);
    let mut d = [T::ZERO; LANES];
    for l in 0..LANES {
        let dx = x[l] - q[0];
        let dy = y[l] - q[1];
        let dz = z[l] - q[2];
        d[l] = if FMA {
            dx.mul_add(dx, dy.mul_add(dy, dz * dz))
        } else {
            dx * dx + dy * dy + dz * dz
        };
    }
    d
}

/// Per-lane sorted lists of the `K` smallest keys seen (see [`insert_network`]).
type Lists<T, const K: usize> = [[<T as Real>::Key; LANES]; K];

/// Pushes one chunk of distances (all ≥ 0) through the per-lane insertion network:
/// afterwards each lane of `best` holds the `K` smallest values it has seen, sorted over
/// the levels. Runs on integer keys (see [`Real::Key`]).
#[inline(always)]
fn insert_network<T: Real, const K: usize>(best: &mut Lists<T, K>, d: &[T; LANES]) {
    let mut v = [T::INFINITY_KEY; LANES];
    for l in 0..LANES {
        v[l] = d[l].key();
    }
    for level in best.iter_mut() {
        for l in 0..LANES {
            let b = level[l];
            level[l] = std::cmp::min(b, v[l]);
            v[l] = std::cmp::max(b, v[l]);
        }
    }
}

/// Like [`insert_network`], carrying the original indices along.
#[inline(always)]
fn insert_network_idx<T: Real, const K: usize>(
    best: &mut [[T; LANES]; K],
    best_i: &mut [[u32; LANES]; K],
    mut d: [T; LANES],
    mut di: [u32; LANES],
) {
    for s in 0..K {
        for l in 0..LANES {
            let b = best[s][l];
            let bi = best_i[s][l];
            let c = d[l] < b;
            best[s][l] = if c { d[l] } else { b };
            best_i[s][l] = if c { di[l] } else { bi };
            d[l] = if c { b } else { d[l] };
            di[l] = if c { bi } else { di[l] };
        }
    }
}

/// One merge step on the per-lane lists: lane `l < H` gets the `K` smallest of lanes `l` and
/// `l + H` — the element-wise minimum of one ascending and one reversed list is exactly the
/// `K` smallest of their union — then (if `SORT`) re-sorts them by an odd-even
/// transposition network. Branch-free and lane-parallel.
#[inline(always)]
fn fold_lanes<T: Real, const K: usize, const H: usize, const SORT: bool>(best: &mut Lists<T, K>) {
    let src = *best;
    for i in 0..K {
        for l in 0..H {
            best[i][l] = std::cmp::min(src[i][l], src[K - 1 - i][l + H]);
        }
    }
    if SORT {
        for round in 0..K {
            let mut i = round % 2;
            while i + 1 < K {
                for l in 0..H {
                    let (a, b) = (best[i][l], best[i + 1][l]);
                    best[i][l] = std::cmp::min(a, b);
                    best[i + 1][l] = std::cmp::max(a, b);
                }
                i += 2;
            }
        }
    }
}

/// Sum and largest of the `K` smallest values held in per-lane sorted lists (consumes them).
#[inline(always)]
fn k_smallest<T: Real, const K: usize>(best: &mut Lists<T, K>) -> (f64, T) {
    fold_lanes::<T, K, 8, true>(best);
    fold_lanes::<T, K, 4, true>(best);
    fold_lanes::<T, K, 2, true>(best);
    fold_lanes::<T, K, 1, false>(best);
    let mut sum = 0.0;
    let mut kth = T::ZERO;
    for level in best.iter() {
        let v = T::from_key(level[0]);
        sum += v.to_f64();
        kth = fmax(kth, v);
    }
    (sum, kth)
}

/// The `K`-th smallest of one chunk's distances (+inf if the chunk has fewer real points).
#[inline(always)]
fn kth_of_chunk<T: Real, const K: usize>(d: &[T; LANES]) -> T {
    let mut top = [T::INFINITY; K];
    for &v in d.iter() {
        if v < top[K - 1] {
            let mut j = K - 1;
            while j > 0 && top[j - 1] > v {
                top[j] = top[j - 1];
                j -= 1;
            }
            top[j] = v;
        }
    }
    top[K - 1]
}

/// Visits, for query `q`, the chunks of `r` that can hold one of its `K` nearest points:
/// `visit(c, d)` gets the chunk index and its squared distances. `bound` is a squared
/// distance that at least `K` reference points are known not to exceed (+inf if none is
/// known: then the chunk with the closest box is visited first and gives one). With `PRUNE`
/// false every chunk is visited (plain brute force). `lb` is scratch of one value per box.
#[inline(always)]
fn visit_candidates<T: Real, const K: usize, const FMA: bool, const PRUNE: bool>(
    q: &[T; 3],
    r: &Layout<T>,
    lb: &mut [T],
    mut bound: T,
    mut visit: impl FnMut(usize, [T; LANES]),
) {
    let n_chunks = r.n_chunks();
    if !PRUNE {
        for c in 0..n_chunks {
            visit(c, chunk_dist::<T, FMA>(q, r, c));
        }
        return;
    }
    // 1. Lower bounds of all chunk boxes.
    for (bx, out) in r.boxes.iter().zip(lb.chunks_exact_mut(LANES)) {
        let mut acc = [T::ZERO; LANES];
        for a in 0..3 {
            let (lo, hi) = (&bx[2 * a], &bx[2 * a + 1]);
            for l in 0..LANES {
                let t = fmax(fmax(lo[l] - q[a], q[a] - hi[l]), T::ZERO);
                acc[l] = if FMA {
                    t.mul_add(t, acc[l])
                } else {
                    acc[l] + t * t
                };
            }
        }
        out.copy_from_slice(&acc);
    }
    // 2. Without a bound: the closest box first; its K-th distance is one.
    let mut skip = usize::MAX;
    if bound.partial_cmp(&T::INFINITY) != Some(std::cmp::Ordering::Less) {
        let mut c0 = 0;
        for (c, &v) in lb[..n_chunks].iter().enumerate() {
            if v < lb[c0] {
                c0 = c;
            }
        }
        let d0 = chunk_dist::<T, FMA>(q, r, c0);
        bound = kth_of_chunk::<T, K>(&d0);
        visit(c0, d0);
        skip = c0;
    }
    // 3. Every chunk whose box is not farther than the bound.
    for (g, lbg) in lb.chunks_exact(LANES).enumerate() {
        let mut bits: u32 = 0;
        for l in 0..LANES {
            bits |= ((lbg[l] <= bound) as u32) << l;
        }
        let base = g * LANES;
        if base + LANES > n_chunks {
            bits &= (1u32 << (n_chunks - base)) - 1;
        }
        if base <= skip && skip < base + LANES {
            bits &= !(1u32 << (skip - base));
        }
        while bits != 0 {
            let c = base + bits.trailing_zeros() as usize;
            visit(c, chunk_dist::<T, FMA>(q, r, c));
            bits &= bits - 1;
        }
    }
}

/// A bound for the next query from the previous one: if `K` points lie within distance
/// √`kth` of `prev`, they lie within √`kth` + ‖q − prev‖ of `q` (triangle inequality), with
/// a relative slack that covers rounding.
#[inline(always)]
fn carried_bound<T: Real>(prev: &[T; 3], kth: T, q: &[T; 3]) -> T {
    let d2: f64 = (0..3).map(|a| (q[a] - prev[a]).to_f64().powi(2)).sum();
    let r = kth.to_f64().sqrt() + d2.sqrt();
    T::from_f64(r * r * (1.0 + 1e-5) + 1e-30)
}

/// Sum and largest of the `K` smallest squared distances from `q` to `r`.
#[inline(always)]
fn sum_k<T: Real, const K: usize, const FMA: bool, const PRUNE: bool>(
    q: &[T; 3],
    r: &Layout<T>,
    lb: &mut [T],
    bound: T,
) -> (f64, T) {
    let mut best: Lists<T, K> = [[T::INFINITY_KEY; LANES]; K];
    visit_candidates::<T, K, FMA, PRUNE>(q, r, lb, bound, |_, d| {
        insert_network::<T, K>(&mut best, &d)
    });
    k_smallest::<T, K>(&mut best)
}

/// Indices of the `K` nearest points of `r` to `q`, nearest first.
#[inline(always)]
fn knn_k<T: Real, const K: usize, const FMA: bool, const PRUNE: bool>(
    q: &[T; 3],
    r: &Layout<T>,
    lb: &mut [T],
    bound: T,
    out: &mut [i64],
) -> T {
    let mut best = [[T::INFINITY; LANES]; K];
    let mut best_i = [[u32::MAX; LANES]; K];
    visit_candidates::<T, K, FMA, PRUNE>(q, r, lb, bound, |c, d| {
        insert_network_idx::<T, K>(&mut best, &mut best_i, d, *r.chunk_idx(c))
    });
    let mut top = [(T::INFINITY, u32::MAX); K];
    for s in 0..K {
        let mut any = false;
        for l in 0..LANES {
            let v = (best[s][l], best_i[s][l]);
            if less(v, top[K - 1]) {
                any = true;
                let mut j = K - 1;
                while j > 0 && less(v, top[j - 1]) {
                    top[j] = top[j - 1];
                    j -= 1;
                }
                top[j] = v;
            }
        }
        if !any {
            break;
        }
    }
    for (o, t) in out.iter_mut().zip(top.iter()) {
        *o = t.1 as i64;
    }
    top[K - 1].0
}

/// Order by distance, then by index (deterministic ties).
#[inline(always)]
fn less<T: Real>(a: (T, u32), b: (T, u32)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

/// The `k` nearest (distance, original index) pairs by selection over one row buffer,
/// nearest first (the path for `k > MAX_NETWORK_K`).
fn k_nearest_select<T: Real>(q: &[T; 3], r: &Layout<T>, k: usize, row: &mut Vec<(T, u32)>) {
    row.clear();
    for c in 0..r.n_chunks() {
        let d = chunk_dist::<T, false>(q, r, c);
        row.extend(d.iter().zip(r.chunk_idx(c)).map(|(&v, &i)| (v, i)));
    }
    row.retain(|v| v.1 != u32::MAX);
    let cmp = |a: &(T, u32), b: &(T, u32)| {
        a.0.partial_cmp(&b.0)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.1.cmp(&b.1))
    };
    if k < row.len() {
        row.select_nth_unstable_by(k - 1, cmp);
        row.truncate(k);
    }
    row.sort_unstable_by(cmp);
}

fn scratch<T: Real>(r: &Layout<T>) -> Vec<T> {
    vec![T::ZERO; r.boxes.len() * LANES]
}

/// Sum over the query points in `slots` (a range of slots of the query layout, visited in
/// its spatial order, so each query inherits a tight bound from the one before).
#[inline(always)]
fn pass_sum_impl<T: Real, const K: usize, const FMA: bool, const PRUNE: bool>(
    queries: &Layout<T>,
    slots: std::ops::Range<usize>,
    r: &Layout<T>,
) -> f64 {
    let mut lb = scratch(r);
    let mut total = 0.0;
    let mut prev: Option<([T; 3], T)> = None;
    for s in slots {
        if queries.idx[s] == u32::MAX {
            continue;
        }
        let q = [queries.x[s], queries.y[s], queries.z[s]];
        let bound = prev.map_or(T::INFINITY, |(p, kth)| carried_bound(&p, kth, &q));
        let (sum, kth) = sum_k::<T, K, FMA, PRUNE>(&q, r, &mut lb, bound);
        total += sum;
        prev = Some((q, kth));
    }
    total
}

/// Neighbour indices of the query points in `slots` of the query layout, written to `out`
/// in slot order (`K` per slot; padding slots are left untouched).
#[inline(always)]
fn pass_knn_impl<T: Real, const K: usize, const FMA: bool, const PRUNE: bool>(
    queries: &Layout<T>,
    slots: std::ops::Range<usize>,
    r: &Layout<T>,
    out: &mut [i64],
) {
    let mut lb = scratch(r);
    let mut prev: Option<([T; 3], T)> = None;
    for (s, o) in slots.zip(out.chunks_exact_mut(K)) {
        if queries.idx[s] == u32::MAX {
            continue;
        }
        let q = [queries.x[s], queries.y[s], queries.z[s]];
        let bound = prev.map_or(T::INFINITY, |(p, kth)| carried_bound(&p, kth, &q));
        let kth = knn_k::<T, K, FMA, PRUNE>(&q, r, &mut lb, bound, o);
        prev = Some((q, kth));
    }
}

// One copy of each pass per SIMD level and pruning mode; the bodies are the same generic
// code, vectorised for the features of the copy.
macro_rules! multiversion {
    ($name:ident, $imp:ident, ($($arg:ident : $ty:ty),*) -> $ret:ty) => {
        mod $name {
            use super::*;
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
            unsafe fn avx512<T: Real, const K: usize, const P: bool>($($arg: $ty),*) -> $ret {
                $imp::<T, K, true, P>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2<T: Real, const K: usize, const P: bool>($($arg: $ty),*) -> $ret {
                $imp::<T, K, true, P>($($arg),*)
            }
            #[inline]
            pub fn run<T: Real, const K: usize, const P: bool>(level: Simd, $($arg: $ty),*) -> $ret {
                match level {
                    // SAFETY: `level` only names a SIMD level that `detect_simd` found on
                    // this CPU (the override can only narrow it).
                    #[cfg(target_arch = "x86_64")]
                    Simd::Avx512 => unsafe { avx512::<T, K, P>($($arg),*) },
                    #[cfg(target_arch = "x86_64")]
                    Simd::Avx2 => unsafe { avx2::<T, K, P>($($arg),*) },
                    _ => $imp::<T, K, false, P>($($arg),*),
                }
            }
        }
    };
}

multiversion!(sum_mv, pass_sum_impl, (queries: &Layout<T>, slots: std::ops::Range<usize>, r: &Layout<T>) -> f64);
multiversion!(knn_mv, pass_knn_impl, (queries: &Layout<T>, slots: std::ops::Range<usize>, r: &Layout<T>, out: &mut [i64]) -> ());

// Evaluates `$body` with `$K` a const equal to `k` for k = 1..=MAX_NETWORK_K, or `$fallback`.
macro_rules! with_k {
    ($k:expr, $K:ident => $body:expr, _ => $fallback:expr) => {
        match $k {
            1 => {
                const $K: usize = 1;
                $body
            }
            2 => {
                const $K: usize = 2;
                $body
            }
            3 => {
                const $K: usize = 3;
                $body
            }
            4 => {
                const $K: usize = 4;
                $body
            }
            5 => {
                const $K: usize = 5;
                $body
            }
            6 => {
                const $K: usize = 6;
                $body
            }
            7 => {
                const $K: usize = 7;
                $body
            }
            8 => {
                const $K: usize = 8;
                $body
            }
            _ => $fallback,
        }
    };
}

/// How a pass searches the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Search {
    pub simd: Simd,
    /// Skip chunks whose bounding box cannot hold a neighbour (the default); `false` is the
    /// plain brute force, kept for tests and benchmarks.
    pub prune: bool,
}

impl Default for Search {
    fn default() -> Self {
        Self {
            simd: simd_level(),
            prune: true,
        }
    }
}

/// Σ over the query points in `slots` of the query layout of the sum of their `k` smallest
/// squared distances to `r`. Requires `1 ≤ k ≤ r.len()`.
pub fn pass_sum<T: Real>(
    s: Search,
    queries: &Layout<T>,
    slots: std::ops::Range<usize>,
    r: &Layout<T>,
    k: usize,
) -> f64 {
    debug_assert!(k >= 1 && k <= r.len());
    with_k!(k, K => if s.prune {
        sum_mv::run::<T, K, true>(s.simd, queries, slots, r)
    } else {
        sum_mv::run::<T, K, false>(s.simd, queries, slots, r)
    }, _ => {
        let mut row = Vec::with_capacity(r.n_chunks() * LANES);
        let mut total = 0.0;
        for i in slots.filter(|&i| queries.idx[i] != u32::MAX) {
            let q = [queries.x[i], queries.y[i], queries.z[i]];
            k_nearest_select(&q, r, k, &mut row);
            total += row.iter().map(|v| v.0.to_f64()).sum::<f64>();
        }
        total
    })
}

/// Writes the original indices of the `k` nearest points of `r` for the query points in
/// `slots` of the query layout into `out`, `k` per slot in slot order, nearest first.
/// Requires `1 ≤ k ≤ r.len()`.
pub fn pass_knn<T: Real>(
    s: Search,
    queries: &Layout<T>,
    slots: std::ops::Range<usize>,
    r: &Layout<T>,
    k: usize,
    out: &mut [i64],
) {
    debug_assert!(k >= 1 && k <= r.len());
    with_k!(k, K => if s.prune {
        knn_mv::run::<T, K, true>(s.simd, queries, slots, r, out)
    } else {
        knn_mv::run::<T, K, false>(s.simd, queries, slots, r, out)
    }, _ => {
        let mut row = Vec::with_capacity(r.n_chunks() * LANES);
        for (i, o) in slots.zip(out.chunks_exact_mut(k)) {
            if queries.idx[i] == u32::MAX {
                continue;
            }
            let q = [queries.x[i], queries.y[i], queries.z[i]];
            k_nearest_select(&q, r, k, &mut row);
            for (oi, v) in o.iter_mut().zip(row.iter()) {
                *oi = v.1 as i64;
            }
        }
    })
}

/// [`pass_knn`] over all query points, in parallel blocks, written to `out` in the queries'
/// original order (`k` per query point).
pub fn par_pass_knn<T: Real>(
    s: Search,
    queries: &Layout<T>,
    r: &Layout<T>,
    k: usize,
    out: &mut [i64],
) {
    let slots = queries.n_chunks() * LANES;
    let mut by_slot = vec![0i64; slots * k];
    by_slot
        .par_chunks_mut(QUERY_BLOCK * k)
        .enumerate()
        .for_each(|(b, o)| {
            let lo = b * QUERY_BLOCK;
            pass_knn(s, queries, lo..lo + o.len() / k, r, k, o)
        });
    for (slot, &i) in queries.idx.iter().enumerate() {
        if i != u32::MAX {
            let i = i as usize;
            out[i * k..(i + 1) * k].copy_from_slice(&by_slot[slot * k..(slot + 1) * k]);
        }
    }
}

/// [`pass_sum`] over all query points, split over blocks on the rayon pool; the block sums
/// are added in a fixed order, so the result does not depend on the scheduling.
pub fn par_pass_sum<T: Real>(s: Search, queries: &Layout<T>, r: &Layout<T>, k: usize) -> f64 {
    let slots = queries.n_chunks() * LANES;
    let blocks: Vec<f64> = (0..slots.div_ceil(QUERY_BLOCK))
        .into_par_iter()
        .map(|b| {
            pass_sum(
                s,
                queries,
                b * QUERY_BLOCK..((b + 1) * QUERY_BLOCK).min(slots),
                r,
                k,
            )
        })
        .collect();
    blocks.iter().sum()
}

/// Checks that `data` (a flat array of 3-vectors grouped in clouds of `per_cloud` points)
/// holds only finite values; the error names the first bad cloud and point.
pub fn check_finite<T: Real>(arg: &'static str, data: &[T], per_cloud: usize) -> Result<()> {
    const CHUNK: usize = 1 << 15;
    if let Some(ci) = data
        .par_chunks(CHUNK)
        .position_first(|c| c.iter().any(|v| !v.is_finite()))
    {
        let off = data[ci * CHUNK..]
            .iter()
            .position(|v| !v.is_finite())
            .unwrap_or(0);
        let flat = ci * CHUNK + off;
        let pt = flat / 3;
        let (cloud, idx) = (pt / per_cloud.max(1), pt % per_cloud.max(1));
        return Err(InputError::new(
            arg,
            format!(
                "must hold only finite values; found {:?} at cloud {cloud}, point {idx}",
                data[flat]
            ),
        ));
    }
    Ok(())
}

/// Shape of a batch of clouds: `batch` clouds of `points` 3-D points each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CloudShape {
    pub batch: usize,
    pub points: usize,
}

impl CloudShape {
    pub fn new(batch: usize, points: usize) -> Self {
        Self { batch, points }
    }

    /// Checks that `data` has this shape and at least one point per cloud.
    pub fn check<T>(&self, arg: &'static str, data: &[T]) -> Result<()> {
        if data.len() != self.batch * self.points * 3 {
            return Err(InputError::new(
                arg,
                format!(
                    "expected {} × {} × 3 = {} values, got {}",
                    self.batch,
                    self.points,
                    self.batch * self.points * 3,
                    data.len()
                ),
            ));
        }
        if self.points == 0 {
            return Err(InputError::new(arg, "is an empty cloud (0 points)"));
        }
        Ok(())
    }
}

/// Validates `k` against the size of the cloud it searches.
pub fn check_k(k: i64, searched: usize, searched_name: &str) -> Result<usize> {
    if k < 1 {
        return Err(InputError::new("k", format!("must be ≥ 1, got {k}")));
    }
    if k as u64 > searched as u64 {
        return Err(InputError::new(
            "k",
            format!("k={k} is larger than the {searched_name} it searches ({searched} points)"),
        ));
    }
    Ok(k as usize)
}

/// The range of coordinate magnitudes a cloud pair may span for the kernels to be exact in
/// `T`: below `hi` no squared distance overflows (3·(2·hi)² < `T::MAX`), and above `lo` no
/// difference between two distinct values squares to a subnormal. Outside it, the clouds
/// are rescaled by a power of two first ([`rescale_exponent`]).
fn exact_range<T: Real>() -> (f64, f64) {
    let (max, min, eps) = if std::mem::size_of::<T>() == 4 {
        (
            f32::MAX as f64,
            f32::MIN_POSITIVE as f64,
            f32::EPSILON as f64,
        )
    } else {
        (f64::MAX, f64::MIN_POSITIVE, f64::EPSILON)
    };
    (min.sqrt() / eps, (max / 16.0).sqrt())
}

/// Largest coordinate magnitude of a flat xyz array (only the points whose `mask` entry is
/// true, if given).
pub(crate) fn max_abs<T: Real>(points: &[T], mask: Option<&[bool]>) -> f64 {
    let mut m = 0.0f64;
    for (i, p) in points.chunks_exact(3).enumerate() {
        if mask.is_none_or(|mk| mk[i]) {
            for v in p {
                m = m.max(v.to_f64().abs());
            }
        }
    }
    m
}

/// `Some(e)` if clouds whose largest coordinate magnitude is `max_abs` must be scaled by
/// 2^−e (bringing it into [1, 2)) for their squared distances to neither overflow nor
/// underflow in `T`; `None` when they are fine as they are (the usual case: then nothing is
/// copied). kNN and Chamfer are invariant under the scaling up to the factor 2^2e on the
/// distances, and a power of two changes no rounding: the neighbours found are exactly the
/// ones the unscaled arithmetic would find if it had the range.
pub(crate) fn rescale_exponent<T: Real>(max_abs: f64) -> Option<i32> {
    let (lo, hi) = exact_range::<T>();
    if max_abs == 0.0 || (lo..=hi).contains(&max_abs) {
        return None;
    }
    Some(max_abs.log2().floor() as i32)
}

/// `v · 2^k`, exact wherever the result is a normal number (two steps, so that `k` may
/// exceed the exponent range of one factor).
pub(crate) fn mul_pow2(v: f64, k: i32) -> f64 {
    let (a, b) = (k / 2, k - k / 2);
    v * 2f64.powi(a) * 2f64.powi(b)
}

/// `points` scaled by 2^−e (see [`rescale_exponent`]).
pub(crate) fn scaled<T: Real>(points: &[T], e: i32) -> Vec<T> {
    points
        .iter()
        .map(|v| T::from_f64(mul_pow2(v.to_f64(), -e)))
        .collect()
}

/// Exact k nearest neighbours: for every query point, the indices of its `k` nearest
/// reference points, nearest first, as a flat `(batch, points, k)` array.
///
/// `reference` holds one cloud of `ref_points` points shared by the whole batch, or (with
/// `ref_batched`) one cloud per query cloud.
pub fn knn<T: Real>(
    query: &[T],
    qshape: CloudShape,
    reference: &[T],
    ref_points: usize,
    ref_batched: bool,
    k: i64,
) -> Result<Vec<i64>> {
    qshape.check("query", query)?;
    let rshape = CloudShape::new(if ref_batched { qshape.batch } else { 1 }, ref_points);
    rshape.check("reference", reference)?;
    let k = check_k(k, ref_points, "reference cloud")?;
    check_finite("query", query, qshape.points)?;
    check_finite("reference", reference, ref_points)?;
    let s = Search::default();
    let mut out = vec![0i64; qshape.batch * qshape.points * k];
    let shared = (!ref_batched).then(|| (Layout::new(reference, None), max_abs(reference, None)));
    out.par_chunks_mut(qshape.points * k)
        .zip(query.par_chunks(qshape.points * 3))
        .enumerate()
        .for_each(|(b, (o, q))| {
            let own_ref = if ref_batched {
                &reference[b * ref_points * 3..][..ref_points * 3]
            } else {
                reference
            };
            let ref_max = match &shared {
                Some((_, m)) => *m,
                None => max_abs(own_ref, None),
            };
            // Clouds whose squared distances would overflow (or underflow) T are searched
            // scaled by a power of two: same neighbours, no infinite distances to tie.
            if let Some(e) = rescale_exponent::<T>(ref_max.max(max_abs(q, None))) {
                let r = Layout::new(&scaled(own_ref, e), None);
                par_pass_knn(s, &Layout::new(&scaled(q, e), None), &r, k, o);
                return;
            }
            let own;
            let r = match &shared {
                Some((l, _)) => l,
                None => {
                    own = Layout::new(own_ref, None);
                    &own
                }
            };
            par_pass_knn(s, &Layout::new(q, None), r, k, o);
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::detect_simd;
    use crate::testing::cloud;

    fn brute_knn(q: &[f64], r: &[f64], k: usize) -> Vec<Vec<usize>> {
        q.chunks(3)
            .map(|p| {
                let mut d: Vec<(f64, usize)> = r
                    .chunks(3)
                    .enumerate()
                    .map(|(j, s)| {
                        (
                            (p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2),
                            j,
                        )
                    })
                    .collect();
                d.sort_by(|a, b| a.partial_cmp(b).unwrap());
                d.iter().take(k).map(|v| v.1).collect()
            })
            .collect()
    }

    #[test]
    fn knn_matches_brute_force_at_every_simd_level_and_k() {
        let q = cloud(1, 70, 2.0);
        let r = cloud(2, 37, 2.0);
        let layout = Layout::new(&r, None);
        let queries = Layout::new(&q, None);
        for s in searches() {
            for k in [1, 2, 5, 8, 9, 20, 37] {
                let want = brute_knn(&q, &r, k);
                let mut out = vec![0i64; 70 * k];
                par_pass_knn(s, &queries, &layout, k, &mut out);
                for (i, w) in want.iter().enumerate() {
                    let got: Vec<usize> = out[i * k..(i + 1) * k]
                        .iter()
                        .map(|&v| v as usize)
                        .collect();
                    assert_eq!(&got, w, "{s:?} k {k} query {i}");
                }
            }
        }
    }

    #[test]
    fn sum_pass_matches_brute_force_with_mask() {
        let q = cloud(3, 50, 1.0);
        let r = cloud(4, 40, 1.0);
        let mask: Vec<bool> = (0..50).map(|i| i % 3 != 0).collect();
        let layout = Layout::new(&r, None);
        let queries = Layout::new(&q, Some(&mask));
        let slots = queries.n_chunks() * LANES;
        for k in [1, 4, 8, 12, 40] {
            let want: f64 = brute_knn(&q, &r, k)
                .iter()
                .enumerate()
                .filter(|(i, _)| mask[*i])
                .map(|(i, nn)| {
                    let p = &q[i * 3..i * 3 + 3];
                    nn.iter()
                        .map(|&j| {
                            let s = &r[j * 3..j * 3 + 3];
                            (p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2)
                        })
                        .sum::<f64>()
                })
                .sum();
            for s in searches() {
                let got = pass_sum(s, &queries, 0..slots, &layout, k);
                assert!(
                    (got - want).abs() <= 1e-12 * want.max(1.0),
                    "{s:?} k {k}: {got} vs {want}"
                );
            }
        }
    }

    /// Every search mode this CPU can run.
    fn searches() -> Vec<Search> {
        let mut levels = vec![Simd::Baseline];
        if detect_simd() != Simd::Baseline {
            levels.push(Simd::Avx2);
        }
        if detect_simd() == Simd::Avx512 {
            levels.push(Simd::Avx512);
        }
        levels
            .into_iter()
            .flat_map(|simd| [true, false].map(|prune| Search { simd, prune }))
            .collect()
    }

    #[test]
    fn pruned_search_is_exact_on_clustered_and_large_clouds() {
        // Clusters far apart, duplicates and a large reference: the cases pruning must get right.
        let mut r = cloud(30, 3000, 1.0);
        for (i, v) in r.iter_mut().enumerate() {
            if (i / 3) % 3 == 0 {
                *v += 50.0;
            }
        }
        r.extend_from_within(..300);
        let q = cloud(31, 400, 120.0);
        let layout = Layout::new(&r, None);
        for k in [1, 5, 8] {
            let want = brute_knn(&q, &r, k);
            let mut out = vec![0i64; 400 * k];
            par_pass_knn(
                Search::default(),
                &Layout::new(&q, None),
                &layout,
                k,
                &mut out,
            );
            for (i, w) in want.iter().enumerate() {
                let dist = |j: usize| {
                    let (p, s) = (&q[i * 3..i * 3 + 3], &r[j * 3..j * 3 + 3]);
                    (p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2)
                };
                for (g, &wj) in out[i * k..(i + 1) * k].iter().zip(w) {
                    // duplicated points tie: compare distances, not indices
                    assert_eq!(dist(*g as usize), dist(wj), "k {k} query {i}");
                }
            }
        }
    }

    #[test]
    fn knn_refuses_bad_input() {
        let q = cloud(6, 10, 1.0);
        let r = cloud(7, 4, 1.0);
        let s = CloudShape::new(1, 10);
        assert_eq!(knn(&q, s, &r, 4, false, 5).unwrap_err().arg, "k");
        assert_eq!(knn(&q, s, &r, 4, false, 0).unwrap_err().arg, "k");
        assert_eq!(knn(&q[..27], s, &r, 4, false, 1).unwrap_err().arg, "query");
        let mut bad = r.clone();
        bad[5] = f64::NAN;
        let e = knn(&q, s, &bad, 4, false, 1).unwrap_err();
        assert_eq!(e.arg, "reference");
        assert!(e.msg.contains("point 1"), "{}", e.msg);
        assert_eq!(
            knn(&q, CloudShape::new(1, 0), &r, 4, false, 1)
                .unwrap_err()
                .arg,
            "query"
        );
    }

    #[test]
    fn knn_indices_stay_valid_when_squared_distances_overflow_or_underflow() {
        // f32: the squared distances (1e40, 4e40) overflow; they used to tie at +inf and
        // give the padding index u32::MAX
        let q = [0.0f32; 3];
        let r = [2e20f32, 0.0, 0.0, 1e20, 0.0, 0.0];
        assert_eq!(
            knn(&q, CloudShape::new(1, 1), &r, 2, false, 2).unwrap(),
            [1, 0]
        );
        // ... and underflow (9e-50, 1e-50, 4e-50: all 0 in f32)
        let r = [3e-25f32, 0.0, 0.0, 1e-25, 0.0, 0.0, 2e-25, 0.0, 0.0];
        assert_eq!(
            knn(&q, CloudShape::new(1, 1), &r, 3, false, 3).unwrap(),
            [1, 2, 0]
        );
        // f64, batched reference: one batch entry huge, one ordinary
        let q = [0.0f64; 6];
        let r = [
            2e154, 0.0, 0.0, 1e154, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0,
        ];
        assert_eq!(
            knn(&q, CloudShape::new(2, 1), &r, 2, true, 2).unwrap(),
            [1, 0, 1, 0]
        );
        assert_eq!(rescale_exponent::<f32>(1.0), None);
        assert_eq!(rescale_exponent::<f32>(1e20), Some(66));
        assert_eq!(rescale_exponent::<f64>(1e20), None);
        assert_eq!(mul_pow2(3.0, -1074), 3.0 * f64::from_bits(1));
        assert_eq!(mul_pow2(f64::MIN_POSITIVE, 2000), 2f64.powi(978));
    }

    #[test]
    fn knn_batched_reference() {
        let q = cloud(8, 2 * 30, 1.0);
        let r = cloud(9, 2 * 25, 1.0);
        let out = knn(&q, CloudShape::new(2, 30), &r, 25, true, 3).unwrap();
        for b in 0..2 {
            let want = brute_knn(&q[b * 90..(b + 1) * 90], &r[b * 75..(b + 1) * 75], 3);
            for (i, w) in want.iter().enumerate() {
                let got: Vec<usize> = out[(b * 30 + i) * 3..(b * 30 + i + 1) * 3]
                    .iter()
                    .map(|&v| v as usize)
                    .collect();
                assert_eq!(&got, w);
            }
        }
    }
}
