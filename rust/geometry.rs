//! Exact distance tests between capsules, oriented boxes and planes, and a conservative
//! capsule fit to a point set.
//!
//! The collision checker needs only "is the distance at most r?" for segment–segment and
//! segment–box pairs. Both are computed exactly (closed form / piecewise-quadratic
//! minimisation) in f64; the unit tests hold them against parry3d's GJK distances and
//! against brute-force sampling. (parry's own capsule–cuboid intersection test has had
//! false negatives, dimforge/parry#70; distances are what we compare against.)

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rayon::prelude::*;

/// A capsule: the points within `radius` of the segment `a`–`b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius: f64,
}

impl Capsule {
    /// Whether every point of `points` lies within the capsule, up to `tol`.
    pub fn contains_all(&self, points: &[Vector3<f64>], tol: f64) -> bool {
        points
            .iter()
            .all(|p| point_segment_dist2(p, &self.a, &self.b).sqrt() <= self.radius + tol)
    }

    /// Volume.
    pub fn volume(&self) -> f64 {
        let r = self.radius;
        std::f64::consts::PI * r * r * ((self.b - self.a).norm() + 4.0 / 3.0 * r)
    }
}

/// An oriented box: centre, rotation (box frame → world) and half edge lengths.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    pub center: Vector3<f64>,
    /// Columns are the box's axes in world coordinates.
    pub rot: Matrix3<f64>,
    pub half: Vector3<f64>,
}

impl Obb {
    /// A box from its centre, half edge lengths and a unit quaternion `(x, y, z, w)`.
    pub fn new(center: [f64; 3], half: [f64; 3], quat_xyzw: [f64; 4]) -> Obb {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            quat_xyzw[3],
            quat_xyzw[0],
            quat_xyzw[1],
            quat_xyzw[2],
        ));
        Obb {
            center: Vector3::from(center),
            rot: q.to_rotation_matrix().into_inner(),
            half: Vector3::from(half),
        }
    }

    /// Radius of the sphere about the centre that holds the box.
    pub fn bounding_radius(&self) -> f64 {
        self.half.norm()
    }

    /// A world point in the box frame.
    #[inline(always)]
    pub fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.tr_mul(&(p - self.center))
    }

    /// Squared distance from a world point to the box (0 inside).
    #[inline(always)]
    pub fn point_dist2(&self, p: &Vector3<f64>) -> f64 {
        let l = self.to_local(p);
        let mut d2 = 0.0;
        for i in 0..3 {
            let e = l[i].abs() - self.half[i];
            if e > 0.0 {
                d2 += e * e;
            }
        }
        d2
    }

    /// Whether the segment `a`–`b` (world) comes within `r` of the box.
    #[inline]
    pub fn segment_within(&self, a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> bool {
        let la = self.to_local(a);
        let lb = self.to_local(b);
        segment_aabb_dist2(&la, &(lb - la), &self.half, r * r) <= r * r
    }
}

/// Squared distance from point `p` to segment `a`–`b`.
#[inline]
pub fn point_segment_dist2(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = b - a;
    let dd = d.norm_squared();
    let t = if dd > 0.0 {
        ((p - a).dot(&d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm_squared()
}

/// Squared distance between segments `p1`–`q1` and `p2`–`q2` (Ericson, Real-Time Collision
/// Detection, §5.1.9, with the degenerate cases handled).
#[inline]
pub fn segment_segment_dist2(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> f64 {
    segment_segment_closest(p1, q1, p2, q2).0
}

/// [`segment_segment_dist2`] and the closest points' parameters `(s, t)` along the two
/// segments (`p1 + s (q1 − p1)`, `p2 + t (q2 − p2)`).
#[inline]
pub fn segment_segment_closest(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> (f64, f64, f64) {
    const EPS: f64 = 1e-18;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    let (s, t);
    if a <= EPS && e <= EPS {
        return (r.norm_squared(), 0.0, 0.0);
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let tnom = b * s0 + f;
            let t0;
            if tnom < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if tnom > e {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t0 = tnom / e;
            }
            s = s0;
            t = t0;
        }
    }
    ((p1 + d1 * s - (p2 + d2 * t)).norm_squared(), s, t)
}

/// Squared distance between the segment `a + t·d`, `t ∈ [0, 1]`, and the axis-aligned box
/// `|x_i| ≤ h_i` — exact. Returns as soon as a value `≤ stop` is found (pass 0 for the exact
/// minimum always; a positive `stop` turns it into an early-exit "within" test).
///
/// The squared distance `f(t) = Σ_i max(0, |a_i + t d_i| − h_i)²` is convex and piecewise
/// quadratic, with breakpoints where the segment crosses a face plane; it is minimised on
/// each piece in closed form.
#[inline]
pub fn segment_aabb_dist2(a: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>, stop: f64) -> f64 {
    let mut ts = [0.0f64; 8];
    let mut n = 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for s in [-1.0, 1.0] {
                let t = (s * h[i] - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    // insertion sort of the (at most 8) breakpoints
    for i in 1..n {
        let mut j = i;
        while j > 0 && ts[j - 1] > ts[j] {
            ts.swap(j - 1, j);
            j -= 1;
        }
    }
    let mut best = f64::INFINITY;
    for k in 0..n - 1 {
        let (t0, t1) = (ts[k], ts[k + 1]);
        let tm = 0.5 * (t0 + t1);
        // f(t) = A t² + B t + C on this piece
        let (mut qa, mut qb, mut qc) = (0.0, 0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + tm * d[i];
            let e = if x > h[i] {
                a[i] - h[i]
            } else if x < -h[i] {
                a[i] + h[i]
            } else {
                continue;
            };
            qa += d[i] * d[i];
            qb += 2.0 * e * d[i];
            qc += e * e;
        }
        let t = if qa > 0.0 {
            (-qb / (2.0 * qa)).clamp(t0, t1)
        } else {
            t0
        };
        let v = ((qa * t + qb) * t + qc).max(0.0);
        if v < best {
            best = v;
            if best <= stop {
                return best;
            }
        }
    }
    best
}

/// The smallest-volume capsule (found by a Nelder–Mead search over its axis, its offset and
/// its radius) that holds every point, grown by `pad`. Every point is guaranteed to lie
/// within it: for a given axis line and radius, the segment's ends are computed exactly
/// from the points, so the search only moves the volume, never the containment.
pub fn fit_capsule(points: &[Vector3<f64>], pad: f64) -> Option<Capsule> {
    fit_capsule_with(points, pad, 3, 3000)
}

/// [`fit_capsule`] with `starts` principal axes tried (1 to 3, largest spread first) and
/// `evals` Nelder–Mead evaluations each.
fn fit_capsule_with(
    points: &[Vector3<f64>],
    pad: f64,
    starts: usize,
    evals: usize,
) -> Option<Capsule> {
    if points.is_empty() || points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return None;
    }
    let (centroid, axes, _) = principal_spans(points);
    let mut best: Option<(f64, Capsule)> = None;
    // Start from the principal axes, largest spread first; keep the best result.
    for axis in axes.iter().take(starts.clamp(1, 3)) {
        let frame = Frame::new(*axis);
        let r0 = points
            .iter()
            .map(|p| frame.perp(&(p - centroid)).norm())
            .fold(0.0, f64::max);
        // parameters: two axis tilts, two offsets, log radius scale
        let x0 = [0.0, 0.0, 0.0, 0.0, 0.0];
        let scale = r0.max(1e-6);
        let cost = |x: &[f64; 5]| {
            capsule_for(points, &centroid, &frame, x).map_or(f64::INFINITY, |c| c.volume())
        };
        let x = nelder_mead(&cost, x0, [0.3, 0.3, 0.3 * scale, 0.3 * scale, 0.3], evals);
        if let Some(c) = capsule_for(points, &centroid, &frame, &x) {
            let v = c.volume();
            if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                best = Some((v, c));
            }
        }
    }
    best.map(|(_, mut c)| {
        c.radius += pad;
        c
    })
}

/// Capsules, `pieces` of them, whose union holds the convex hull of `points` (the shape
/// PyBullet collides), grown by `pad`.
///
/// The hull (parry3d's quickhull, run in f32 on the points centred and scaled to unit size,
/// its vertices mapped back to the exact input points; `pad` gets 1e-6 m to spare) is cut
/// into `pieces` slabs across the axis of its single best capsule, at the cut positions
/// that minimise the total volume (a search over a grid of positions). Each slab's part of
/// the hull is the convex hull of the hull vertices inside the slab and the points where
/// hull edges cross the slab's planes, so a capsule holding those points holds that part:
/// the union covers the whole hull. `pieces = 1` is the plain [`fit_capsule`] of the hull.
///
/// Flat, collinear and coincident sets ([`flat_hull`]) never reach parry (whose quickhull
/// fails or panics on them): their hull is the exact polygon (segment, point) of their
/// projection onto their plane (line), and their thickness is added to every radius. Every
/// search is bounded (Nelder–Mead evaluations, a fixed grid of cuts), and the quick fits of
/// the cut search get fewer evaluations above 300 hull vertices, so a fit of 1,000 points
/// takes well under a second whatever their arrangement. Finally the radii are grown, if
/// rounding requires, until the capsules hold every input point.
pub fn fit_capsules(points: &[Vector3<f64>], pieces: usize, pad: f64) -> Option<Vec<Capsule>> {
    if points.is_empty() || pieces == 0 || points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return None;
    }
    // The hull as vertices and edges: parry's (float32) for solid sets; for flat,
    // collinear or coincident ones (on which parry's quickhull fails or panics), the exact
    // hull of their projection onto their plane or line, with `thick` (their largest
    // distance from it) added to every radius, so the capsules still hold every point.
    let flat = if points.len() >= 4 {
        flat_hull(points)
    } else {
        None
    };
    let solid = match flat {
        Some(_) => None,
        None if points.len() >= 4 => hull_f32(points).filter(|(hv, _)| hv.len() >= 4),
        None => None,
    };
    let (verts, edges, thick): (Vec<Vector3<f64>>, Vec<(usize, usize)>, f64) =
        if let Some((hv, tris)) = solid {
            // the hull's vertices are input points: keep their exact float64 values
            let v = hv.iter().map(|&i| points[i]).collect();
            let mut e: Vec<(usize, usize)> = tris
                .iter()
                .flat_map(|t| {
                    let t = [t[0] as usize, t[1] as usize, t[2] as usize];
                    [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]
                })
                .map(|(a, b)| (a.min(b), a.max(b)))
                .collect();
            e.sort_unstable();
            e.dedup();
            (v, e, 0.0)
        } else if points.len() < 4 {
            // one to three points: every pair is an edge
            let n = points.len();
            let e = (0..n)
                .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
                .collect();
            (points.to_vec(), e, 0.0)
        } else {
            let f = flat.unwrap_or_else(|| flat_hull_forced(points));
            let n = f.proj.len();
            // the polygon's sides (or the segment, or nothing for one point)
            let e = match n {
                1 => vec![],
                2 => vec![(0, 1)],
                _ => (0..n)
                    .map(|i| (i.min((i + 1) % n), i.max((i + 1) % n)))
                    .collect(),
            };
            (f.proj, e, f.thick)
        };
    let pad = pad + 1e-6 + thick * (1.0 + 1e-9);
    let whole = fit_capsule(&verts, 0.0)?;
    if pieces == 1 {
        let mut c = whole;
        c.radius += pad;
        return Some(cover_points(vec![c], points));
    }
    let axis = whole.b - whole.a;
    // a capsule that is (relative to the set's size, or absolutely) a sphere has no axis to
    // cut across
    let size = verts
        .iter()
        .map(|v| (v - verts[0]).norm())
        .fold(0.0, f64::max);
    let axis = if axis.norm() > 1e-9 * size.min(1.0) {
        axis.normalize()
    } else {
        let c = Capsule {
            radius: whole.radius + pad,
            ..whole
        };
        return Some(cover_points(vec![c], points));
    };
    let t: Vec<f64> = verts.iter().map(|v| v.dot(&axis)).collect();
    let (t0, t1) = t
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    // The quick fits (of the cut search) get a budget of point evaluations: 400 Nelder–Mead
    // evaluations each up to 300 hull vertices, fewer above (at least 100), so that the
    // search takes about as long for any hull (its result only picks the cuts).
    let quick_evals = if verts.len() <= 300 {
        400
    } else {
        (400 * 300 / verts.len()).max(100)
    };
    let slab = |lo: f64, hi: f64, quick: bool| -> Option<Capsule> {
        let mut p: Vec<Vector3<f64>> = verts
            .iter()
            .zip(&t)
            .filter(|(_, &x)| x >= lo && x <= hi)
            .map(|(v, _)| *v)
            .collect();
        for &(i, j) in &edges {
            for plane in [lo, hi] {
                let (ti, tj) = (t[i], t[j]);
                if (ti - plane) * (tj - plane) < 0.0 {
                    let s = (plane - ti) / (tj - ti);
                    p.push(verts[i] + (verts[j] - verts[i]) * s);
                }
            }
        }
        fit_capsule_with(
            &p,
            0.0,
            if quick { 1 } else { 3 },
            if quick { quick_evals } else { 3000 },
        )
    };
    // cut positions: equal fractions refined over a grid, one cut at a time. Each trial
    // moves one cut, so only the two slabs beside it are refitted (the others are the
    // current ones), and the trials of one cut are fitted in parallel; the trials are
    // compared in grid order, so the result is that of trying them one after another.
    let mut cuts: Vec<f64> = (1..pieces).map(|k| k as f64 / pieces as f64).collect();
    let at = |c: f64| t0 + c * (t1 - t0);
    let bounds_of = |cuts: &[f64]| -> Vec<f64> {
        let mut b = vec![t0];
        b.extend(cuts.iter().map(|&c| at(c)));
        b.push(t1);
        b
    };
    let mut vols: Vec<f64> = Vec::with_capacity(pieces);
    for w in bounds_of(&cuts).windows(2) {
        vols.push(slab(w[0], w[1], true)?.volume());
    }
    let mut best: f64 = vols.iter().sum();
    for _round in 0..2 {
        for k in 0..cuts.len() {
            let lo = if k == 0 { 0.05 } else { cuts[k - 1] + 0.05 };
            let hi = if k + 1 == cuts.len() {
                0.95
            } else {
                cuts[k + 1] - 0.05
            };
            let b = bounds_of(&cuts);
            let (below, above) = (b[k], b[k + 2]);
            let trials: Vec<(f64, Option<(f64, f64)>)> = (0..=16usize)
                .into_par_iter()
                .map(|g| {
                    let c = lo + (hi - lo) * g as f64 / 16.0;
                    let x = at(c);
                    let pair = slab(below, x, true)
                        .zip(slab(x, above, true))
                        .map(|(a, b)| (a.volume(), b.volume()));
                    (c, pair)
                })
                .collect();
            for (c, pair) in trials {
                let Some((va, vb)) = pair else { continue };
                let mut v = vols.clone();
                (v[k], v[k + 1]) = (va, vb);
                let sum: f64 = v.iter().sum();
                if sum < best {
                    best = sum;
                    vols = v;
                    cuts[k] = c;
                }
            }
        }
    }
    let mut caps = Vec::with_capacity(pieces);
    for w in bounds_of(&cuts).windows(2) {
        caps.push(slab(w[0], w[1], false)?);
    }
    for c in caps.iter_mut() {
        c.radius += pad;
    }
    Some(cover_points(caps, points))
}

/// `caps` with every radius grown, if need be, until their union holds every point of
/// `points` (a guard against the float32 hull's rounding; a no-op when they already do).
fn cover_points(mut caps: Vec<Capsule>, points: &[Vector3<f64>]) -> Vec<Capsule> {
    let worst = points
        .iter()
        .map(|p| {
            caps.iter()
                .map(|c| point_segment_dist2(p, &c.a, &c.b).sqrt() - c.radius)
                .fold(f64::INFINITY, f64::min)
        })
        .fold(f64::NEG_INFINITY, f64::max);
    if worst > 0.0 {
        for c in caps.iter_mut() {
            c.radius += worst * (1.0 + 1e-9) + f64::MIN_POSITIVE;
        }
    }
    caps
}

/// parry's quickhull of `points`, run in float32 on the points centred on their bounding
/// box and scaled by a power of two to unit size (so that float32 resolves every set to
/// the same relative precision): the hull's vertices as indices into `points`, and its
/// triangles as indices into those. `None` where quickhull fails.
pub(crate) fn hull_f32(points: &[Vector3<f64>]) -> Option<(Vec<usize>, Vec<[u32; 3]>)> {
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let center = lo * 0.5 + hi * 0.5;
    let half = (hi * 0.5 - lo * 0.5).max();
    let scale = if half > 0.0 {
        2f64.powi((half.log2().ceil() as i32).clamp(-1022, 1023))
    } else {
        1.0
    };
    let pts32: Vec<parry3d::math::Point<f32>> = points
        .iter()
        .map(|p| {
            let q = (p - center) / scale;
            parry3d::math::Point::new(q.x as f32, q.y as f32, q.z as f32)
        })
        .collect();
    let (hv, tris) = parry3d::transformation::try_convex_hull(&pts32).ok()?;
    // map the float32 hull vertices back to the input points they came from
    let key = |p: &parry3d::math::Point<f32>| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits());
    let mut index = std::collections::HashMap::new();
    for (i, p) in pts32.iter().enumerate() {
        index.entry(key(p)).or_insert(i);
    }
    let idx: Option<Vec<usize>> = hv.iter().map(|p| index.get(&key(p)).copied()).collect();
    Some((idx?, tris))
}

/// Relative thickness (to the largest span) below which a point set counts as flat (or
/// collinear, or coincident): its hull is then taken in its plane (line, point), which is
/// exact, where parry's float32 quickhull fails or panics.
pub const FLAT: f64 = 1e-5;

/// The hull of a flat, collinear or coincident point set, in its plane (line, point).
#[derive(Debug, Clone, PartialEq)]
pub struct FlatHull {
    /// Indices of the points whose projections are the hull's vertices: a convex polygon
    /// in order, a segment's two ends, or one point.
    pub idx: Vec<usize>,
    /// Those projections onto the set's plane (line, point).
    pub proj: Vec<Vector3<f64>>,
    /// The largest distance of any point from the plane (line, point): every point lies
    /// within `thick` of the convex hull of `proj`.
    pub thick: f64,
}

/// Principal axes of `points` (largest spread first), their centroid and the points' span
/// along each axis.
fn principal_spans(points: &[Vector3<f64>]) -> (Vector3<f64>, [Vector3<f64>; 3], [f64; 3]) {
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let axes = order.map(|k| {
        let a = eig.eigenvectors.column(k).into_owned();
        let n = a.norm();
        if n > 0.0 && n.is_finite() {
            a / n
        } else {
            Vector3::ith(k, 1.0)
        }
    });
    let spans = axes.map(|a| {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let t = a.dot(&(p - centroid));
                (lo.min(t), hi.max(t))
            });
        hi - lo
    });
    (centroid, axes, spans)
}

/// The hull of `points` in their plane (line, point) if they are flat: thinner than
/// [`FLAT`] times their largest span across some axis; `None` for solid sets (and for an
/// empty one).
pub fn flat_hull(points: &[Vector3<f64>]) -> Option<FlatHull> {
    if points.is_empty() {
        return None;
    }
    let (c, axes, spans) = principal_spans(points);
    let w = spans[0];
    if !w.is_finite() || spans[2].is_nan() || spans[2] > FLAT * w {
        return None;
    }
    Some(flat_hull_in(points, c, axes, spans))
}

/// [`flat_hull`] whatever the set's thickness (a fallback where a 3-D hull failed: `thick`
/// then covers it).
fn flat_hull_forced(points: &[Vector3<f64>]) -> FlatHull {
    let (c, axes, spans) = principal_spans(points);
    flat_hull_in(points, c, axes, spans)
}

fn flat_hull_in(
    points: &[Vector3<f64>],
    c: Vector3<f64>,
    axes: [Vector3<f64>; 3],
    spans: [f64; 3],
) -> FlatHull {
    let w = spans[0];
    // dimension of the set: 0 (a point), 1 (a line) or 2 (a plane)
    let dim = if w.is_nan() || w <= 0.0 {
        0
    } else if spans[1] <= FLAT * w {
        1
    } else {
        2
    };
    let coord = |p: &Vector3<f64>, k: usize| axes[k].dot(&(p - c));
    let project =
        |p: &Vector3<f64>| -> Vector3<f64> { (0..dim).fold(c, |s, k| s + axes[k] * coord(p, k)) };
    let idx: Vec<usize> = match dim {
        0 => vec![0],
        1 => {
            let key = |i: &usize| coord(&points[*i], 0);
            let lo = (0..points.len()).min_by(|a, b| key(a).total_cmp(&key(b)));
            let hi = (0..points.len()).max_by(|a, b| key(a).total_cmp(&key(b)));
            vec![lo.unwrap_or(0), hi.unwrap_or(0)]
        }
        _ => {
            let uv: Vec<(f64, f64)> = points.iter().map(|p| (coord(p, 0), coord(p, 1))).collect();
            convex_polygon(&uv)
        }
    };
    let proj: Vec<Vector3<f64>> = idx.iter().map(|&i| project(&points[i])).collect();
    let thick = points
        .iter()
        .map(|p| (p - project(p)).norm())
        .fold(0.0, f64::max);
    FlatHull { idx, proj, thick }
}

/// Indices of the vertices of the convex hull of 2-D points, counter-clockwise (Andrew's
/// monotone chain: O(n log n), no iteration to converge; points on an edge are dropped).
fn convex_polygon(p: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| p[a].0.total_cmp(&p[b].0).then(p[a].1.total_cmp(&p[b].1)));
    order.dedup_by(|a, b| p[*a] == p[*b]);
    if order.len() < 3 {
        return order;
    }
    let cross = |o: usize, a: usize, b: usize| {
        (p[a].0 - p[o].0) * (p[b].1 - p[o].1) - (p[a].1 - p[o].1) * (p[b].0 - p[o].0)
    };
    let mut hull: Vec<usize> = Vec::with_capacity(2 * order.len());
    for pass in 0..2 {
        let start = hull.len();
        let seq: Box<dyn Iterator<Item = &usize>> = if pass == 0 {
            Box::new(order.iter())
        } else {
            Box::new(order.iter().rev())
        };
        for &i in seq {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], i) <= 0.0
            {
                hull.pop();
            }
            hull.push(i);
        }
        hull.pop(); // the last point starts the other chain
    }
    if hull.len() < 2 {
        // all points on one line (within rounding): its two ends
        return vec![order[0], order[order.len() - 1]];
    }
    hull
}

/// An orthonormal frame `(u, v, w)` with `w` the capsule's nominal axis.
struct Frame {
    u: Vector3<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
}

impl Frame {
    fn new(w: Vector3<f64>) -> Frame {
        let w = w.normalize();
        let helper = if w.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = w.cross(&helper).normalize();
        let v = w.cross(&u);
        Frame { u, v, w }
    }

    fn perp(&self, d: &Vector3<f64>) -> Vector3<f64> {
        d - self.w * self.w.dot(d)
    }
}

/// The tightest capsule holding `points` for search parameters `x`: axis
/// `w + x0·u + x1·v`, through `centroid + x2·u + x3·v`, radius `max perpendicular
/// distance · exp(x4)` (≥ that distance).
fn capsule_for(
    points: &[Vector3<f64>],
    centroid: &Vector3<f64>,
    f: &Frame,
    x: &[f64; 5],
) -> Option<Capsule> {
    let axis = (f.w + f.u * x[0] + f.v * x[1]).normalize();
    let origin = centroid + f.u * x[2] + f.v * x[3];
    // per point: its position t along the axis and its squared distance to the origin
    // (one pass; the second reuses them)
    let mut tn: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    let mut perp_max: f64 = 0.0;
    for p in points {
        let d = p - origin;
        let t = axis.dot(&d);
        let n2 = d.norm_squared();
        perp_max = perp_max.max(n2 - t * t);
        tn.push((t, n2));
    }
    // sqrt is monotone and correctly rounded: the sqrt of the largest is the largest sqrt
    let dmax = perp_max.max(0.0).sqrt();
    let r = dmax * (1.0 + x[4].abs());
    if !r.is_finite() {
        return None;
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(t, n2) in &tn {
        let perp2 = (n2 - t * t).max(0.0);
        let w = (r * r - perp2).max(0.0).sqrt();
        lo = lo.min(t + w);
        hi = hi.max(t - w);
    }
    // the segment must span [lo', hi'] with lo' ≤ lo and hi' ≥ hi; when lo > hi a single
    // point anywhere in [hi, lo] will do
    let (s0, s1) = if lo <= hi {
        (lo, hi)
    } else {
        let m = 0.5 * (lo + hi);
        (m, m)
    };
    // guard against rounding: grow the radius until every point is inside
    let mut c = Capsule {
        a: origin + axis * s0,
        b: origin + axis * s1,
        radius: r,
    };
    let worst = points
        .iter()
        .map(|p| point_segment_dist2(p, &c.a, &c.b))
        .fold(0.0, f64::max)
        .sqrt();
    c.radius = c.radius.max(worst) * (1.0 + 1e-12) + 1e-12;
    Some(c)
}

/// Minimises `f` with Nelder–Mead from `x0` with initial steps `step`.
fn nelder_mead<const N: usize>(
    f: &dyn Fn(&[f64; N]) -> f64,
    x0: [f64; N],
    step: [f64; N],
    max_evals: usize,
) -> [f64; N] {
    let mut simplex: Vec<([f64; N], f64)> = Vec::with_capacity(N + 1);
    simplex.push((x0, f(&x0)));
    for i in 0..N {
        let mut x = x0;
        x[i] += step[i];
        simplex.push((x, f(&x)));
    }
    let mut evals = N + 1;
    while evals < max_evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[N].1);
        if (worst - best).abs() <= 1e-13 * best.abs().max(1e-30) {
            break;
        }
        let mut c = [0.0; N];
        for (x, _) in &simplex[..N] {
            for i in 0..N {
                c[i] += x[i] / N as f64;
            }
        }
        let along = |t: f64| {
            let mut x = [0.0; N];
            for i in 0..N {
                x[i] = c[i] + t * (simplex[N].0[i] - c[i]);
            }
            x
        };
        let xr = along(-1.0);
        let fr = f(&xr);
        evals += 1;
        if fr < simplex[0].1 {
            let xe = along(-2.0);
            let fe = f(&xe);
            evals += 1;
            simplex[N] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[N - 1].1 {
            simplex[N] = (xr, fr);
        } else {
            let xc = if fr < simplex[N].1 {
                along(-0.5)
            } else {
                along(0.5)
            };
            let fc = f(&xc);
            evals += 1;
            if fc < simplex[N].1.min(fr) {
                simplex[N] = (xc, fc);
            } else {
                let x_best = simplex[0].0;
                for (x, fx) in simplex.iter_mut().skip(1) {
                    for i in 0..N {
                        x[i] = x_best[i] + 0.5 * (x[i] - x_best[i]);
                    }
                    *fx = f(x);
                }
                evals += N;
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex[0].0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;
    use parry3d::math::{Isometry, Point, Vector};
    use parry3d::query;
    use parry3d::shape::{Capsule as PCapsule, Cuboid};

    fn pv(v: &Vector3<f64>) -> Point<f32> {
        Point::new(v.x as f32, v.y as f32, v.z as f32)
    }

    #[test]
    fn segment_box_distance_matches_parry() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        for _ in 0..3000 {
            let h = Vector3::new(
                0.05 + rng.unit(),
                0.05 + rng.unit(),
                0.05 + rng.unit() * 0.2,
            );
            let a = rng.v(4.0);
            let b = if rng.unit() < 0.1 { a } else { rng.v(4.0) };
            let ours = segment_aabb_dist2(&a, &(b - a), &h, 0.0).sqrt();
            let cap = PCapsule::new(pv(&a), pv(&b), 0.0);
            let cub = Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32));
            let id = Isometry::identity();
            let theirs = query::distance(&id, &cap, &id, &cub).unwrap() as f64;
            // parry runs GJK in f32 with a relative stopping tolerance
            assert!(
                (ours - theirs).abs() < 2e-4 + 1e-3 * theirs,
                "{ours} vs {theirs}: a={a:?} b={b:?} h={h:?}"
            );
        }
    }

    #[test]
    fn segment_box_distance_matches_sampling() {
        let mut rng = Rng(99);
        for _ in 0..300 {
            let h = Vector3::new(0.1 + rng.unit(), 0.1 + rng.unit(), 0.1 + rng.unit());
            let a = rng.v(3.0);
            let b = rng.v(3.0);
            let ours = segment_aabb_dist2(&a, &(b - a), &h, 0.0);
            let mut brute = f64::INFINITY;
            for k in 0..=20000 {
                let p = a + (b - a) * (k as f64 / 20000.0);
                let mut d2 = 0.0;
                for i in 0..3 {
                    let e = (p[i].abs() - h[i]).max(0.0);
                    d2 += e * e;
                }
                brute = brute.min(d2);
            }
            assert!(ours <= brute + 1e-12, "exact {ours} above sampled {brute}");
            assert!(brute.sqrt() - ours.sqrt() < 1e-3);
        }
    }

    #[test]
    fn segment_segment_distance_matches_parry() {
        let mut rng = Rng(7);
        for i in 0..3000 {
            let p1 = rng.v(2.0);
            let q1 = if i % 17 == 0 { p1 } else { rng.v(2.0) };
            let p2 = rng.v(2.0);
            let q2 = if i % 5 == 0 {
                p2 + (q1 - p1) * 0.7 // parallel
            } else {
                rng.v(2.0)
            };
            let ours = segment_segment_dist2(&p1, &q1, &p2, &q2).sqrt();
            let c1 = PCapsule::new(pv(&p1), pv(&q1), 0.0);
            let c2 = PCapsule::new(pv(&p2), pv(&q2), 0.0);
            let id = Isometry::identity();
            let theirs = query::distance(&id, &c1, &id, &c2).unwrap() as f64;
            assert!(
                (ours - theirs).abs() < 2e-4 + 1e-3 * theirs,
                "{ours} vs {theirs}"
            );
        }
    }

    #[test]
    fn obb_rotation_and_within() {
        // a box rotated 45° about z: its corner reaches sqrt(2)·0.5 along x
        let s = std::f64::consts::FRAC_PI_8.sin();
        let c = std::f64::consts::FRAC_PI_8.cos();
        let b = Obb::new([0.0; 3], [0.5, 0.5, 0.5], [0.0, 0.0, s, c]);
        let x = 0.5 * 2f64.sqrt();
        let a = Vector3::new(x + 0.1, -1.0, 0.0);
        let e = Vector3::new(x + 0.1, 1.0, 0.0);
        assert!(!b.segment_within(&a, &e, 0.099));
        assert!(b.segment_within(&a, &e, 0.101));
        assert!((b.point_dist2(&Vector3::new(x + 0.1, 0.0, 0.0)) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn degenerate_sets_are_fitted_fast_and_covered() {
        let mut rng = Rng(17);
        let n = 1000;
        let dir = Vector3::new(0.3, -0.5, 0.8).normalize();
        let sets: Vec<(&str, Vec<Vector3<f64>>)> = vec![
            ("collinear", (0..n).map(|_| dir * rng.unit()).collect()),
            (
                "coplanar",
                (0..n)
                    .map(|_| Vector3::new(rng.unit(), rng.unit(), 0.0))
                    .collect(),
            ),
            ("identical", vec![Vector3::new(0.1, 0.2, 0.3); n]),
            (
                "two points",
                (0..n).map(|i| Vector3::repeat((i % 2) as f64)).collect(),
            ),
            (
                "offset",
                (0..n).map(|_| rng.v(1.0) + Vector3::repeat(1e6)).collect(),
            ),
        ];
        for (name, pts) in &sets {
            for pieces in [1, 2, 8] {
                let t = std::time::Instant::now();
                // parry's quickhull panicked on the identical points; collinear ones in 8
                // pieces took minutes
                let caps = fit_capsules(pts, pieces, 0.0).unwrap();
                let secs = t.elapsed().as_secs_f64();
                assert!(
                    secs < 1.0 || cfg!(debug_assertions),
                    "{name} {pieces}: {secs} s"
                );
                let size = pts.iter().map(|p| p.amax()).fold(1.0, f64::max);
                for p in pts {
                    let out = caps
                        .iter()
                        .map(|c| point_segment_dist2(p, &c.a, &c.b).sqrt() - c.radius)
                        .fold(f64::INFINITY, f64::min);
                    assert!(out <= 1e-12 * size, "{name} {pieces}: outside by {out}");
                }
            }
        }
        let flat = flat_hull(&sets[1].1).unwrap();
        assert!(flat.idx.len() >= 3 && flat.thick < 1e-12);
        assert_eq!(flat_hull(&sets[0].1).unwrap().idx.len(), 2);
        assert_eq!(flat_hull(&sets[2].1).unwrap().idx.len(), 1);
        assert!(flat_hull(&sets[4].1).is_none());
    }

    #[test]
    fn fitted_capsule_holds_every_point_and_is_tight() {
        let mut rng = Rng(5);
        // points of a cylinder of radius 0.1 from z=-0.5 to z=0.5, tilted
        let rot = nalgebra::Rotation3::from_euler_angles(0.4, -0.3, 1.0);
        let pts: Vec<_> = (0..2000)
            .map(|_| {
                let th = rng.unit() * std::f64::consts::TAU;
                let z = rng.unit() - 0.5;
                rot * Vector3::new(0.1 * th.cos(), 0.1 * th.sin(), z) + Vector3::new(1.0, 2.0, 3.0)
            })
            .collect();
        let c = fit_capsule(&pts, 0.0).unwrap();
        assert!(c.contains_all(&pts, 0.0));
        assert!(c.radius < 0.11, "radius {}", c.radius);
        assert!((c.b - c.a).norm() < 1.0, "length {}", (c.b - c.a).norm());
        let padded = fit_capsule(&pts, 0.01).unwrap();
        assert!((padded.radius - c.radius - 0.01).abs() < 1e-9);
        // a blob of random points
        let blob: Vec<_> = (0..500).map(|_| rng.v(0.3)).collect();
        let c = fit_capsule(&blob, 0.0).unwrap();
        assert!(c.contains_all(&blob, 0.0));
        assert!(fit_capsule(&[], 0.0).is_none());
        // pieces: the union of the slab capsules holds every point of the hull (sampled as
        // random convex combinations of the points) and is smaller than one capsule
        let ell: Vec<_> = (0..400)
            .map(|i| {
                let u = rng.v(1.0);
                if i % 2 == 0 {
                    Vector3::new(u.x * 0.1, u.y * 0.1, u.z * 0.6)
                } else {
                    Vector3::new(u.x * 0.5 + 0.2, u.y * 0.1, u.z * 0.1 + 0.3)
                }
            })
            .collect();
        let one = fit_capsules(&ell, 1, 0.0).unwrap();
        let three = fit_capsules(&ell, 3, 0.0).unwrap();
        assert_eq!((one.len(), three.len()), (1, 3));
        let vol = |c: &[Capsule]| c.iter().map(|c| c.volume()).sum::<f64>();
        assert!(vol(&three) < vol(&one), "{} vs {}", vol(&three), vol(&one));
        for _ in 0..20000 {
            let k = 2 + (rng.unit() * 3.0) as usize; // segments, triangles, tetrahedra
            let idx: Vec<usize> = (0..k)
                .map(|_| (rng.unit() * ell.len() as f64) as usize)
                .collect();
            let w: Vec<f64> = (0..k).map(|_| rng.unit()).collect();
            let sum: f64 = w.iter().sum();
            let p = idx
                .iter()
                .zip(&w)
                .fold(Vector3::zeros(), |s, (&i, &wi)| s + ell[i] * (wi / sum));
            assert!(
                three.iter().any(|c| c.contains_all(&[p], 1e-9)),
                "{p:?} outside"
            );
        }
        let one = fit_capsule(&[Vector3::new(1.0, 1.0, 1.0)], 0.0).unwrap();
        assert!(one.radius < 1e-9 && (one.a - Vector3::new(1.0, 1.0, 1.0)).norm() < 1e-9);
    }
}
