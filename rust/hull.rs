//! Convex hulls of point sets and an exact float64 GJK "within distance" test between them,
//! oriented boxes and planes: the narrow phase behind the arm checker's capsules.
//!
//! A [`Hull`] is the convex hull of its vertices, represented by the vertices alone: its
//! support point in a direction is found by a linear scan (structure of arrays; AVX2+FMA
//! where the CPU has it, else SSE2), so it is exact whatever the vertices are — no face
//! structure has to be right. [`gjk`] bounds the distance between two convex sets given by support maps
//! (Gilbert–Johnson–Keerthi, in van den Bergen's formulation) from both sides and stops as
//! soon as the bounds decide the question asked:
//!
//! - the *upper* bound is the norm of a point of the Minkowski difference (a convex
//!   combination of support points): reporting "within" on it is never wrong, and its
//!   accuracy only affects how many iterations the answer takes;
//! - the *lower* bound `v·w / |v|` (with `w` the exact support point of the difference in
//!   direction `−v`) is a separating-plane certificate: "beyond" is only ever reported on
//!   it, so it holds for any direction `v` — a badly conditioned simplex can cost
//!   iterations, never a missed contact.
//!
//! When neither bound decides (the iteration cap, a step without progress, or the two
//! meeting within rounding), the answer is "within": the tests are conservative.

use crate::kinematics::Pose;
use crate::simd::{simd_level, Simd};
use nalgebra::{Matrix3, Vector3};

/// Vertices per step of the support scan (they are padded to a multiple of this): four
/// independent 4-lane accumulators, so the compare–select chains overlap.
const LANES: usize = 16;

/// GJK iterations before giving up (and answering "within").
const MAX_ITERS: usize = 64;

/// The convex hull of a set of points (its vertices, in structure-of-arrays layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Hull {
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    len: usize,
    centroid: Vector3<f64>,
    simd: Simd,
}

impl Hull {
    /// The hull of `points` (at least one, all finite); `None` otherwise. Any point set
    /// will do — interior points only cost time in the support scan, so pass the hull's
    /// vertices ([`hull_vertices`]) for speed.
    pub fn new(points: &[Vector3<f64>]) -> Option<Hull> {
        if points.is_empty() || points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return None;
        }
        let len = points.len();
        let padded = len.div_ceil(LANES) * LANES;
        // pad with copies of the first point: they change no maximum
        let get = |i: usize| points[if i < len { i } else { 0 }];
        let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p) / len as f64;
        Some(Hull {
            xs: (0..padded).map(|i| get(i).x).collect(),
            ys: (0..padded).map(|i| get(i).y).collect(),
            zs: (0..padded).map(|i| get(i).z).collect(),
            len,
            centroid,
            simd: simd_level(),
        })
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no vertices (never, for a constructed hull).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Vertex `i` (`i < len()`: the points given, in order).
    pub fn vertex(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.xs[i], self.ys[i], self.zs[i])
    }

    /// The mean of the vertices (a point inside the hull).
    pub fn centroid(&self) -> Vector3<f64> {
        self.centroid
    }

    /// Index of a vertex maximising `d · v`.
    #[inline]
    pub fn support_index(&self, d: &Vector3<f64>) -> usize {
        self.support_index_at(self.simd, d)
    }

    /// [`Hull::support_index`] at a given SIMD level (for the tests).
    #[inline]
    fn support_index_at(&self, level: Simd, d: &Vector3<f64>) -> usize {
        match level {
            // SAFETY: `level` only names a SIMD level that `simd_level` found on this CPU
            // (or the baseline); the arrays have equal lengths, multiples of LANES.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 | Simd::Avx512 => unsafe {
                scan::argmax_avx2(&self.xs, &self.ys, &self.zs, [d.x, d.y, d.z]).0
            },
            #[cfg(target_arch = "x86_64")]
            _ => unsafe { scan::argmax_sse2(&self.xs, &self.ys, &self.zs, [d.x, d.y, d.z]).0 },
            #[cfg(not(target_arch = "x86_64"))]
            _ => scan::argmax(&self.xs, &self.ys, &self.zs, [d.x, d.y, d.z]).0,
        }
    }

    /// A vertex maximising `d · v` (the support point in direction `d`).
    #[inline]
    pub fn support(&self, d: &Vector3<f64>) -> Vector3<f64> {
        self.vertex(self.support_index(d))
    }

    /// `max_v d · v` over the vertices.
    #[inline]
    pub fn max_dot(&self, d: &Vector3<f64>) -> f64 {
        let i = self.support_index(d);
        d.dot(&self.vertex(i))
    }

    /// Lowest world `z` of the hull placed at `pose` (link frame → world).
    #[inline]
    pub fn min_z(&self, pose: &Pose) -> f64 {
        // z(v) = row 2 of R · v + p.z
        let r = pose.rot.row(2).transpose();
        pose.pos.z - self.max_dot(&(-r))
    }

    /// Whether the hull placed at `pose` (hull frame → box frame) comes within `thr` of the
    /// axis-aligned box `|x_i| ≤ half_i`.
    pub fn within_box(&self, pose: &Pose, half: &Vector3<f64>, thr: f64) -> bool {
        let b = self.box_bounds(pose, half, thr, thr);
        b.lower <= thr
    }

    /// Bounds on the distance from the hull placed at `pose` to the box `|x_i| ≤ half_i`,
    /// refined until they decide `≤ within` or `> beyond` (or meet).
    pub fn box_bounds(&self, pose: &Pose, half: &Vector3<f64>, within: f64, beyond: f64) -> Bounds {
        let rt = pose.rot.transpose();
        let c = pose.apply(&self.centroid);
        let start = c - c.zip_map(half, |x, h| x.clamp(-h, h));
        gjk(
            |d| pose.apply(&self.support(&(rt * d))),
            |d| d.zip_map(half, |x, h| if x >= 0.0 { h } else { -h }),
            // a vertex of the hull inside the box (grown by `within`) ends it
            |a| a.zip_map(half, |x, h| (x.abs() - h).max(0.0)).norm(),
            Start::Point(start),
            within,
            beyond,
        )
    }

    /// Whether this hull and `other` placed at `pose` (other's frame → this one's) come
    /// within `thr` of each other; `hint`, a guess of the direction from `other` towards
    /// this hull, only changes how fast the answer comes.
    pub fn within_hull(
        &self,
        other: &Hull,
        pose: &Pose,
        thr: f64,
        hint: Option<Vector3<f64>>,
    ) -> bool {
        self.hull_bounds_from(other, pose, thr, thr, hint).lower <= thr
    }

    /// Bounds on the distance between this hull and `other` placed at `pose`, refined until
    /// they decide `≤ within` or `> beyond` (or meet).
    pub fn hull_bounds(&self, other: &Hull, pose: &Pose, within: f64, beyond: f64) -> Bounds {
        self.hull_bounds_from(other, pose, within, beyond, None)
    }

    /// [`Hull::hull_bounds`] starting along `hint` (from `other` towards this hull), if
    /// given, else from the difference of the centroids.
    pub fn hull_bounds_from(
        &self,
        other: &Hull,
        pose: &Pose,
        within: f64,
        beyond: f64,
        hint: Option<Vector3<f64>>,
    ) -> Bounds {
        let rt: Matrix3<f64> = pose.rot.transpose();
        let start = match hint {
            Some(n) => Start::Direction(n),
            None => Start::Point(self.centroid - pose.apply(&other.centroid)),
        };
        gjk(
            |d| self.support(d),
            |d| pose.apply(&other.support(&(rt * d))),
            |_| f64::INFINITY,
            start,
            within,
            beyond,
        )
    }
}

/// The support scans: index and value of a largest `d · (x, y, z)_i` (any one of tied
/// indices).
mod scan {
    use super::LANES;

    /// Scalar version (targets without SSE2).
    #[allow(dead_code)]
    pub fn argmax(xs: &[f64], ys: &[f64], zs: &[f64], d: [f64; 3]) -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for i in 0..xs.len() {
            let s = d[0] * xs[i] + d[1] * ys[i] + d[2] * zs[i];
            if s > best.1 {
                best = (i, s);
            }
        }
        best
    }

    /// Lane-wise (value, index) pairs to the overall maximum.
    #[inline(always)]
    fn reduce<const N: usize>(vals: &[f64; N], idx: &[f64; N]) -> (usize, f64) {
        let mut k = 0;
        for l in 1..N {
            if vals[l] > vals[k] {
                k = l;
            }
        }
        (idx[k] as usize, vals[k])
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA; the slices must have one length, a multiple of
    /// [`LANES`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn argmax_avx2(xs: &[f64], ys: &[f64], zs: &[f64], d: [f64; 3]) -> (usize, f64) {
        use std::arch::x86_64::*;
        debug_assert!(
            xs.len() == ys.len() && xs.len() == zs.len() && xs.len().is_multiple_of(LANES)
        );
        let (dx, dy, dz) = (
            _mm256_set1_pd(d[0]),
            _mm256_set1_pd(d[1]),
            _mm256_set1_pd(d[2]),
        );
        let mut best = [_mm256_set1_pd(f64::NEG_INFINITY); 4];
        let mut idx = [_mm256_setzero_pd(); 4];
        let mut at = [
            _mm256_setr_pd(0.0, 1.0, 2.0, 3.0),
            _mm256_setr_pd(4.0, 5.0, 6.0, 7.0),
            _mm256_setr_pd(8.0, 9.0, 10.0, 11.0),
            _mm256_setr_pd(12.0, 13.0, 14.0, 15.0),
        ];
        let step = _mm256_set1_pd(LANES as f64);
        let mut i = 0;
        while i < xs.len() {
            for k in 0..4 {
                let o = i + 4 * k;
                let x = _mm256_loadu_pd(xs.as_ptr().add(o));
                let y = _mm256_loadu_pd(ys.as_ptr().add(o));
                let z = _mm256_loadu_pd(zs.as_ptr().add(o));
                let s = _mm256_fmadd_pd(dz, z, _mm256_fmadd_pd(dy, y, _mm256_mul_pd(dx, x)));
                let m = _mm256_cmp_pd::<_CMP_GT_OQ>(s, best[k]);
                best[k] = _mm256_blendv_pd(best[k], s, m);
                idx[k] = _mm256_blendv_pd(idx[k], at[k], m);
                at[k] = _mm256_add_pd(at[k], step);
            }
            i += LANES;
        }
        // fold the four accumulators into one, then its four lanes
        for (a, b) in [(0, 1), (2, 3), (0, 2)] {
            let m = _mm256_cmp_pd::<_CMP_GT_OQ>(best[b], best[a]);
            best[a] = _mm256_blendv_pd(best[a], best[b], m);
            idx[a] = _mm256_blendv_pd(idx[a], idx[b], m);
        }
        let mut vals = [0.0; 4];
        let mut ids = [0.0; 4];
        _mm256_storeu_pd(vals.as_mut_ptr(), best[0]);
        _mm256_storeu_pd(ids.as_mut_ptr(), idx[0]);
        reduce(&vals, &ids)
    }

    /// # Safety
    /// The slices must have one length, a multiple of [`LANES`] (SSE2 is part of x86_64).
    #[cfg(target_arch = "x86_64")]
    pub unsafe fn argmax_sse2(xs: &[f64], ys: &[f64], zs: &[f64], d: [f64; 3]) -> (usize, f64) {
        use std::arch::x86_64::*;
        debug_assert!(
            xs.len() == ys.len() && xs.len() == zs.len() && xs.len().is_multiple_of(LANES)
        );
        let (dx, dy, dz) = (_mm_set1_pd(d[0]), _mm_set1_pd(d[1]), _mm_set1_pd(d[2]));
        let mut best = [_mm_set1_pd(f64::NEG_INFINITY); 8];
        let mut idx = [_mm_setzero_pd(); 8];
        let mut at = [_mm_setzero_pd(); 8];
        for (k, a) in at.iter_mut().enumerate() {
            *a = _mm_setr_pd(2.0 * k as f64, 2.0 * k as f64 + 1.0);
        }
        let step = _mm_set1_pd(LANES as f64);
        let mut i = 0;
        while i < xs.len() {
            for k in 0..8 {
                let o = i + 2 * k;
                let x = _mm_loadu_pd(xs.as_ptr().add(o));
                let y = _mm_loadu_pd(ys.as_ptr().add(o));
                let z = _mm_loadu_pd(zs.as_ptr().add(o));
                let s = _mm_add_pd(
                    _mm_add_pd(_mm_mul_pd(dx, x), _mm_mul_pd(dy, y)),
                    _mm_mul_pd(dz, z),
                );
                let m = _mm_cmpgt_pd(s, best[k]);
                best[k] = _mm_or_pd(_mm_and_pd(m, s), _mm_andnot_pd(m, best[k]));
                idx[k] = _mm_or_pd(_mm_and_pd(m, at[k]), _mm_andnot_pd(m, idx[k]));
                at[k] = _mm_add_pd(at[k], step);
            }
            i += LANES;
        }
        for (a, b) in [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (4, 6), (0, 4)] {
            let m = _mm_cmpgt_pd(best[b], best[a]);
            best[a] = _mm_or_pd(_mm_and_pd(m, best[b]), _mm_andnot_pd(m, best[a]));
            idx[a] = _mm_or_pd(_mm_and_pd(m, idx[b]), _mm_andnot_pd(m, idx[a]));
        }
        let mut vals = [0.0; 2];
        let mut ids = [0.0; 2];
        _mm_storeu_pd(vals.as_mut_ptr(), best[0]);
        _mm_storeu_pd(ids.as_mut_ptr(), idx[0]);
        reduce(&vals, &ids)
    }
}

/// Where [`gjk`] starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// A point of `A − B` (the difference of two interior points, say).
    Point(Vector3<f64>),
    /// A guess of the direction from `B` to `A` (the axis between two capsules' closest
    /// points, say, non-zero): the first step takes the support points along it.
    Direction(Vector3<f64>),
}

/// Lower and upper bounds on a distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub lower: f64,
    pub upper: f64,
}

/// Bounds on the distance between convex sets `A` and `B` given by their support maps
/// (`support_a(d)` maximises `d · x` over `A`), from `start`.
///
/// `near(a)` is an upper bound on the distance from a point `a` of `A` to `B`
/// (`f64::INFINITY` when there is no cheap one); it is applied to every support point of
/// `A`, which ends contacts early (a corner of the hull inside a box, say). Iterates until `upper ≤ within`,
/// `lower > beyond`, the bounds meet (gap ≤ 1e-10 · upper + 1e-13), a step makes no
/// progress, or [`MAX_ITERS`]. `lower` is 0 when nothing better was proven.
pub fn gjk<SA, SB, N>(
    support_a: SA,
    support_b: SB,
    near: N,
    start: Start,
    within: f64,
    beyond: f64,
) -> Bounds
where
    SA: Fn(&Vector3<f64>) -> Vector3<f64>,
    SB: Fn(&Vector3<f64>) -> Vector3<f64>,
    N: Fn(&Vector3<f64>) -> f64,
{
    let mut simplex = Simplex::default();
    let mut lower = 0.0f64;
    // v: the current point of A − B closest to the origin (or, before the first step of a
    // direction start, just the direction)
    let (mut v, mut upper) = match start {
        Start::Point(p) => (p, p.norm()),
        Start::Direction(n) => (n, f64::INFINITY),
    };
    let mut vn = v.norm();
    if upper <= within || vn == 0.0 {
        return Bounds {
            lower: 0.0,
            upper: upper.min(vn),
        };
    }
    for _ in 0..MAX_ITERS {
        // w: the support point of A − B in direction −v; every x in A − B has
        // x · v ≥ w · v, so the distance is at least w · v / |v|
        let a = support_a(&-v);
        let w = a - support_b(&v);
        lower = lower.max(v.dot(&w) / vn);
        if lower > beyond {
            break;
        }
        upper = upper.min(near(&a));
        if upper <= within {
            break;
        }
        let met = upper.is_finite() && upper - lower <= 1e-10 * upper + 1e-13;
        if met || simplex.contains(&w) {
            break; // converged
        }
        // once v comes from the simplex, adding w can only bring it closer
        let before = (simplex.len > 0).then_some(vn);
        simplex.push(w);
        v = simplex.closest();
        vn = v.norm();
        if simplex.len == 4 || vn <= 1e-15 {
            // the origin is inside the simplex: the sets overlap
            return Bounds {
                lower: 0.0,
                upper: 0.0,
            };
        }
        upper = upper.min(vn);
        if upper <= within || before.is_some_and(|b| vn >= b) {
            break;
        }
    }
    Bounds {
        lower: lower.min(upper),
        upper,
    }
}

/// A GJK simplex (1 to 4 points of the Minkowski difference).
#[derive(Debug, Clone, Copy, Default)]
struct Simplex {
    p: [Vector3<f64>; 4],
    len: usize,
}

impl Simplex {
    fn contains(&self, w: &Vector3<f64>) -> bool {
        self.p[..self.len]
            .iter()
            .any(|p| (p - w).norm_squared() <= 1e-30 + 1e-24 * w.norm_squared())
    }

    fn push(&mut self, w: Vector3<f64>) {
        self.p[self.len] = w;
        self.len += 1;
    }

    /// The point of the simplex's hull closest to the origin; the simplex is reduced to
    /// the smallest face holding it (4 points left means the origin is inside).
    fn closest(&mut self) -> Vector3<f64> {
        let (v, keep) = match self.len {
            1 => (self.p[0], 0b1),
            2 => closest_segment(&self.p[0], &self.p[1]),
            3 => closest_triangle(&self.p[0], &self.p[1], &self.p[2]),
            _ => closest_tetrahedron(&self.p),
        };
        let mut n = 0;
        for i in 0..self.len {
            if keep & (1 << i) != 0 {
                self.p[n] = self.p[i];
                n += 1;
            }
        }
        self.len = n;
        v
    }
}

/// Closest point of segment `a`–`b` to the origin, and the mask of the ends it needs.
fn closest_segment(a: &Vector3<f64>, b: &Vector3<f64>) -> (Vector3<f64>, u8) {
    let ab = b - a;
    let dd = ab.norm_squared();
    let t = if dd > 0.0 { -a.dot(&ab) / dd } else { 0.0 };
    if t <= 0.0 {
        (*a, 0b01)
    } else if t >= 1.0 {
        (*b, 0b10)
    } else {
        (a + ab * t, 0b11)
    }
}

/// Closest point of triangle `abc` to the origin (Ericson, Real-Time Collision Detection,
/// §5.1.5) and the mask of the vertices it needs.
fn closest_triangle(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> (Vector3<f64>, u8) {
    let ab = b - a;
    let ac = c - a;
    let d1 = -ab.dot(a);
    let d2 = -ac.dot(a);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (*a, 0b001);
    }
    let d3 = -ab.dot(b);
    let d4 = -ac.dot(b);
    if d3 >= 0.0 && d4 <= d3 {
        return (*b, 0b010);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let t = d1 / (d1 - d3);
        return (a + ab * t, 0b011);
    }
    let d5 = -ab.dot(c);
    let d6 = -ac.dot(c);
    if d6 >= 0.0 && d5 <= d6 {
        return (*c, 0b100);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let t = d2 / (d2 - d6);
        return (a + ac * t, 0b101);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * t, 0b110);
    }
    let sum = va + vb + vc;
    if !(sum > 0.0 && sum.is_finite()) {
        // degenerate (collinear) triangle: the best of its edges
        let e = [
            (closest_segment(a, b), [0, 1]),
            (closest_segment(b, c), [1, 2]),
            (closest_segment(a, c), [0, 2]),
        ];
        let ((p, m), ids) = e
            .iter()
            .min_by(|x, y| x.0 .0.norm_squared().total_cmp(&y.0 .0.norm_squared()))
            .copied()
            .unwrap_or(((*a, 0b01), [0, 1]));
        let mut mask = 0;
        for (k, id) in ids.iter().enumerate() {
            if m & (1 << k) != 0 {
                mask |= 1 << id;
            }
        }
        return (p, mask);
    }
    let v = vb / sum;
    let w = vc / sum;
    (a + ab * v + ac * w, 0b111)
}

/// Closest point of tetrahedron `p` to the origin and the mask of the vertices it needs
/// (`0b1111`: the origin is inside).
fn closest_tetrahedron(p: &[Vector3<f64>; 4]) -> (Vector3<f64>, u8) {
    // faces as (vertex indices, opposite vertex)
    const FACES: [([usize; 3], usize); 4] = [
        ([0, 1, 2], 3),
        ([0, 2, 3], 1),
        ([0, 3, 1], 2),
        ([1, 3, 2], 0),
    ];
    let mut best: Option<(f64, Vector3<f64>, u8)> = None;
    for (f, opp) in FACES {
        let (a, b, c) = (&p[f[0]], &p[f[1]], &p[f[2]]);
        let n = (b - a).cross(&(c - a));
        let s_origin = -a.dot(&n);
        let s_opp = (p[opp] - a).dot(&n);
        // the origin is on the far side of this face from the opposite vertex (or the
        // tetrahedron is flat: then every face is a candidate)
        let flat = s_opp * s_opp <= 1e-24 * n.norm_squared() * (p[opp] - a).norm_squared();
        if !(flat || s_origin * s_opp < 0.0) {
            continue;
        }
        let (q, m) = closest_triangle(a, b, c);
        let d2 = q.norm_squared();
        if best.is_none_or(|(bd, ..)| d2 < bd) {
            let mut mask = 0;
            for (k, id) in f.iter().enumerate() {
                if m & (1 << k) != 0 {
                    mask |= 1 << id;
                }
            }
            best = Some((d2, q, mask));
        }
    }
    match best {
        Some((_, q, mask)) => (q, mask),
        None => (Vector3::zeros(), 0b1111),
    }
}

/// The vertices of the convex hull of `points` (a subset of them, exact float64 values)
/// and how far, at most, any of `points` lies outside their hull (≈ 0; add it to any
/// clearance so the hull stays conservative). The hull is parry3d's quickhull (float32);
/// the excess is measured with [`gjk`] in float64. Flat, collinear and coincident sets
/// (thinner than [`crate::geometry::FLAT`] times their span) keep the points that span their
/// plane, line or point exactly, the excess covering their thickness; tiny sets (fewer than
/// four points) keep all points.
pub fn hull_vertices(points: &[Vector3<f64>]) -> Option<(Vec<Vector3<f64>>, f64)> {
    Hull::new(points)?; // non-empty and finite
                        // flat, collinear or coincident sets never reach parry's quickhull (which fails or
                        // panics on them): the points whose projections span their plane (line) are kept
    let flat = if points.len() >= 4 {
        crate::geometry::flat_hull(points)
    } else {
        None
    };
    let mut keep: Vec<usize> = match flat {
        Some(f) => f.idx,
        None => match crate::geometry::hull_f32(points) {
            Some((hv, _)) if hv.len() >= 4 => hv,
            _ => (0..points.len()).collect(),
        },
    };
    keep.sort_unstable();
    keep.dedup();
    let verts: Vec<Vector3<f64>> = keep.iter().map(|&i| points[i]).collect();
    let hull = Hull::new(&verts)?;
    let id = Pose::IDENTITY;
    let mut excess = 0.0f64;
    for p in points {
        let single = Hull::new(std::slice::from_ref(p))?;
        // exact distance of p to the hull, up to GJK's convergence
        let b = single.hull_bounds(&hull, &id, 0.0, f64::INFINITY);
        excess = excess.max(b.upper);
    }
    Some((verts, excess))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;
    use parry3d::math::{Isometry, Point, Vector};
    use parry3d::query;
    use parry3d::shape::{ConvexPolyhedron, Cuboid};

    fn blob(rng: &mut Rng, n: usize, scale: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    (rng.unit() - 0.5) * scale,
                    (rng.unit() - 0.5) * scale * 0.6,
                    (rng.unit() - 0.5) * scale * 1.4,
                )
            })
            .collect()
    }

    fn random_pose(rng: &mut Rng, spread: f64) -> Pose {
        let rot = nalgebra::Rotation3::from_euler_angles(
            rng.unit() * 6.3,
            rng.unit() * 6.3,
            rng.unit() * 6.3,
        );
        Pose {
            rot: rot.into_inner(),
            pos: Vector3::new(
                (rng.unit() - 0.5) * spread,
                (rng.unit() - 0.5) * spread,
                (rng.unit() - 0.5) * spread,
            ),
        }
    }

    /// Distance from a point to the box `|x_i| ≤ h_i`.
    fn point_box(p: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
        p.zip_map(h, |x, h| (x.abs() - h).max(0.0)).norm()
    }

    /// Euclidean projection onto the probability simplex.
    fn project_simplex(x: &mut [f64]) {
        let mut s: Vec<f64> = x.to_vec();
        s.sort_by(|a, b| b.total_cmp(a));
        let (mut acc, mut theta) = (0.0, 0.0);
        for (k, v) in s.iter().enumerate() {
            acc += v;
            let t = (acc - 1.0) / (k + 1) as f64;
            if v - t > 0.0 {
                theta = t;
            }
        }
        for v in x.iter_mut() {
            *v = (*v - theta).max(0.0);
        }
    }

    /// Distance between conv(`a` placed at `pose`) and either the box `|x_i| ≤ half_i` or
    /// conv(`b`), as the convex program min |Σλ·a − y|² over weights λ (and μ for `b`),
    /// solved by accelerated projected gradient: slow, simple, independent of GJK.
    fn reference_distance(
        a: &[Vector3<f64>],
        pose: Pose,
        half: Option<Vector3<f64>>,
        b: &[Vector3<f64>],
    ) -> f64 {
        // for the hull pair, `a` is placed at the identity and `b` at `pose`
        let (pa, pb): (Vec<_>, Vec<_>) = match half {
            Some(_) => (a.iter().map(|v| pose.apply(v)).collect(), vec![]),
            None => (a.to_vec(), b.iter().map(|v| pose.apply(v)).collect()),
        };
        let (n, m) = (pa.len(), pb.len());
        let mut x = vec![1.0 / n as f64; n];
        let mut y = vec![1.0 / m.max(1) as f64; m];
        let (mut xp, mut yp) = (x.clone(), y.clone());
        let lip = pa.iter().chain(&pb).map(|v| v.norm_squared()).sum::<f64>() * 2.0;
        let eval = |x: &[f64], y: &[f64]| -> Vector3<f64> {
            let p = x
                .iter()
                .zip(&pa)
                .fold(Vector3::zeros(), |s, (w, v)| s + v * *w);
            match half {
                Some(h) => p - p.zip_map(&h, |c, h| c.clamp(-h, h)),
                None => {
                    p - y
                        .iter()
                        .zip(&pb)
                        .fold(Vector3::zeros(), |s, (w, v)| s + v * *w)
                }
            }
        };
        let mut best = f64::INFINITY;
        let mut t = 1.0f64;
        for _ in 0..6000 {
            // gradient at the extrapolated point
            let g = eval(&xp, &yp);
            best = best.min(g.norm());
            let mut xn: Vec<f64> = xp
                .iter()
                .zip(&pa)
                .map(|(w, v)| w - 2.0 * g.dot(v) / lip)
                .collect();
            let mut yn: Vec<f64> = yp
                .iter()
                .zip(&pb)
                .map(|(w, v)| w + 2.0 * g.dot(v) / lip)
                .collect();
            project_simplex(&mut xn);
            if m > 0 {
                project_simplex(&mut yn);
            }
            let tn = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
            let beta = (t - 1.0) / tn;
            xp = xn.iter().zip(&x).map(|(a, b)| a + beta * (a - b)).collect();
            yp = yn.iter().zip(&y).map(|(a, b)| a + beta * (a - b)).collect();
            project_simplex(&mut xp);
            if m > 0 {
                project_simplex(&mut yp);
            }
            x = xn;
            y = yn;
            t = tn;
        }
        best.min(eval(&x, &y).norm())
    }

    fn exact_box(hull: &Hull, pose: &Pose, h: &Vector3<f64>) -> Bounds {
        hull.box_bounds(pose, h, 0.0, f64::INFINITY)
    }

    #[test]
    fn support_scan_is_the_maximum_at_every_simd_level() {
        let mut rng = Rng(3);
        let mut levels = vec![Simd::Baseline];
        if simd_level() != Simd::Baseline {
            levels.push(Simd::Avx2);
        }
        for n in [1, 3, 4, 5, 16, 17, 152, 260] {
            let pts = blob(&mut rng, n, 1.0);
            let h = Hull::new(&pts).unwrap();
            for _ in 0..200 {
                let d = Vector3::new(rng.unit() - 0.5, rng.unit() - 0.5, rng.unit() - 0.5);
                let best = pts
                    .iter()
                    .map(|p| d.dot(p))
                    .fold(f64::NEG_INFINITY, f64::max);
                for &level in &levels {
                    let i = h.support_index_at(level, &d);
                    assert!(i < n);
                    // FMA may round the winner's dot product differently
                    assert!((d.dot(&h.vertex(i)) - best).abs() <= 1e-15, "{level:?}");
                }
                assert!((h.max_dot(&d) - best).abs() <= 1e-15);
            }
            let i = scan::argmax(&h.xs, &h.ys, &h.zs, [1.0, 0.0, 0.0]).0;
            assert_eq!(
                h.vertex(i).x,
                pts.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max)
            );
        }
        assert!(Hull::new(&[]).is_none());
        assert!(Hull::new(&[Vector3::new(f64::NAN, 0.0, 0.0)]).is_none());
    }

    #[test]
    fn hull_box_distance_matches_parry_and_brute_force() {
        let mut rng = Rng(11);
        let mut intersecting = 0;
        // the reference is slow unoptimised: fewer trials in debug builds
        let trials = if cfg!(debug_assertions) { 150 } else { 600 };
        for trial in 0..trials {
            let pts = blob(&mut rng, 8 + trial % 40, 0.3);
            let (verts, excess) = hull_vertices(&pts).unwrap();
            assert!(excess < 1e-6, "excess {excess}");
            let hull = Hull::new(&verts).unwrap();
            let half = Vector3::new(
                0.02 + rng.unit() * 0.3,
                0.02 + rng.unit() * 0.3,
                0.005 + rng.unit() * 0.1,
            );
            let pose = random_pose(&mut rng, 1.0);
            let b = exact_box(&hull, &pose, &half);
            assert!(b.lower <= b.upper + 1e-15);
            assert!(b.upper - b.lower <= 1e-9, "{b:?}");
            // brute force: no vertex is closer than the distance; and the distance is
            // bounded by the closest vertex
            let vmin = verts
                .iter()
                .map(|v| point_box(&pose.apply(v), &half))
                .fold(f64::INFINITY, f64::min);
            assert!(b.upper <= vmin + 1e-12, "{b:?} vs nearest vertex {vmin}");
            if b.upper == 0.0 {
                intersecting += 1;
            }
            // parry (float32 GJK)
            let pp: Vec<Point<f32>> = verts
                .iter()
                .map(|v| {
                    let w = pose.apply(v);
                    Point::new(w.x as f32, w.y as f32, w.z as f32)
                })
                .collect();
            let poly = ConvexPolyhedron::from_convex_hull(&pp).unwrap();
            let cub = Cuboid::new(Vector::new(half.x as f32, half.y as f32, half.z as f32));
            let id = Isometry::identity();
            let theirs = query::distance(&id, &poly, &id, &cub).unwrap() as f64;
            // parry's float32 GJK stops early (up to ~1% long here): its distance, the
            // length of a segment between the two shapes, bounds ours from above
            assert!(b.upper <= theirs + 1e-5, "{b:?} vs parry {theirs}");
            assert!(b.upper >= theirs * 0.97 - 2e-4, "{b:?} vs parry {theirs}");
            // the reference (every third trial): the distance as a convex program
            if trial % 3 == 0 {
                let want = reference_distance(&verts, pose, Some(half), &[]);
                assert!(
                    (b.upper - want).abs() < 1e-7 && b.lower <= want + 1e-12,
                    "{b:?} vs reference {want}"
                );
            }
            // the boolean test agrees with the bounds on either side of the distance
            let d = b.upper;
            assert!(hull.within_box(&pose, &half, d + 1e-9));
            if d > 1e-6 {
                assert!(!hull.within_box(&pose, &half, d - 1e-6));
            }
        }
        assert!(
            intersecting > trials / 30 && intersecting < trials - trials / 30,
            "{intersecting}"
        );
    }

    #[test]
    fn hull_hull_distance_matches_parry_and_sampling() {
        let mut rng = Rng(5);
        let trials = if cfg!(debug_assertions) { 100 } else { 400 };
        for trial in 0..trials {
            let a = blob(&mut rng, 6 + trial % 30, 0.3);
            let b = blob(&mut rng, 6 + (trial * 7) % 30, 0.2);
            let (ha, hb) = (Hull::new(&a).unwrap(), Hull::new(&b).unwrap());
            let pose = random_pose(&mut rng, 0.8);
            let bounds = ha.hull_bounds(&hb, &pose, 0.0, f64::INFINITY);
            assert!(bounds.upper - bounds.lower <= 1e-9, "{bounds:?}");
            // starting along any direction gives the same answer
            let hint = rng.v(1.0);
            let hinted = ha.hull_bounds_from(&hb, &pose, 0.0, f64::INFINITY, Some(hint));
            assert!(
                (hinted.upper - bounds.upper).abs() <= 1e-9,
                "{hinted:?} vs {bounds:?}"
            );
            assert!(hinted.lower <= bounds.upper + 1e-12);
            for thr in [0.5 * bounds.upper, bounds.upper + 1e-9] {
                assert_eq!(
                    ha.within_hull(&hb, &pose, thr, Some(hint)),
                    bounds.upper <= thr
                );
            }
            let to32 = |v: &Vector3<f64>| Point::new(v.x as f32, v.y as f32, v.z as f32);
            let pa: Vec<_> = a.iter().map(to32).collect();
            let pb: Vec<_> = b.iter().map(|v| to32(&pose.apply(v))).collect();
            let (Some(ca), Some(cb)) = (
                ConvexPolyhedron::from_convex_hull(&pa),
                ConvexPolyhedron::from_convex_hull(&pb),
            ) else {
                continue;
            };
            let id = Isometry::identity();
            let theirs = query::distance(&id, &ca, &id, &cb).unwrap() as f64;
            assert!(
                bounds.upper <= theirs + 1e-5,
                "{bounds:?} vs parry {theirs}"
            );
            assert!(
                bounds.upper >= theirs * 0.97 - 2e-4,
                "{bounds:?} vs parry {theirs}"
            );
            if trial % 3 == 0 {
                let want = reference_distance(&a, pose, None, &b);
                assert!(
                    (bounds.upper - want).abs() < 1e-7 && bounds.lower <= want + 1e-12,
                    "{bounds:?} vs reference {want}"
                );
            }
            // sampled convex combinations are never closer than the distance
            for _ in 0..200 {
                let mix = |pts: &[Vector3<f64>], rng: &mut Rng| {
                    let (i, j) = (
                        (rng.unit() * pts.len() as f64) as usize,
                        (rng.unit() * pts.len() as f64) as usize,
                    );
                    let t = rng.unit();
                    pts[i] * t + pts[j] * (1.0 - t)
                };
                let x = mix(&a, &mut rng);
                let y = pose.apply(&mix(&b, &mut rng));
                assert!((x - y).norm() >= bounds.lower - 1e-12);
            }
        }
    }

    #[test]
    fn hull_vertices_drop_interior_points() {
        let mut rng = Rng(8);
        // a cube's corners plus interior points
        let mut pts: Vec<Vector3<f64>> = (0..8)
            .map(|i| {
                Vector3::new(
                    (i & 1) as f64 - 0.5,
                    ((i >> 1) & 1) as f64 - 0.5,
                    ((i >> 2) & 1) as f64 - 0.5,
                )
            })
            .collect();
        pts.extend(blob(&mut rng, 200, 0.7));
        let (v, excess) = hull_vertices(&pts).unwrap();
        assert_eq!(v.len(), 8);
        assert!(excess < 1e-9);
        // flat sets keep everything
        let flat = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        assert_eq!(hull_vertices(&flat).unwrap().0.len(), 3);
        assert!(hull_vertices(&[]).is_none());
    }

    #[test]
    fn floor_height_of_a_placed_hull() {
        let mut rng = Rng(21);
        let pts = blob(&mut rng, 50, 0.4);
        let h = Hull::new(&pts).unwrap();
        for _ in 0..100 {
            let pose = random_pose(&mut rng, 2.0);
            let want = pts
                .iter()
                .map(|p| pose.apply(p).z)
                .fold(f64::INFINITY, f64::min);
            assert!((h.min_z(&pose) - want).abs() < 1e-12);
        }
    }
}
