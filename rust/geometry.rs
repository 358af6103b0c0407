//! Exact distance tests between capsules, oriented boxes and planes, and a conservative
//! capsule fit to a point set.
//!
//! The collision checker needs only "is the distance at most r?" for segment–segment and
//! segment–box pairs. Both are computed exactly (closed form / piecewise-quadratic
//! minimisation) in f64; the unit tests hold them against parry3d's GJK distances and
//! against brute-force sampling. (parry's own capsule–cuboid intersection test has had
//! false negatives, dimforge/parry#70; distances are what we compare against.)

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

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
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut best: Option<(f64, Capsule)> = None;
    // Start from the principal axes, largest spread first; keep the best result.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    for &k in order.iter().take(starts.clamp(1, 3)) {
        let axis = eig.eigenvectors.column(k).into_owned();
        let frame = Frame::new(axis);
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
/// The hull (parry3d's, in f32; `pad` absorbs the rounding with 1e-6 m to spare) is cut
/// into `pieces` slabs across the axis of its single best capsule, at the cut positions
/// that minimise the total volume (a search over a grid of positions). Each slab's part of
/// the hull is the convex hull of the hull vertices inside the slab and the points where
/// hull edges cross the slab's planes, so a capsule holding those points holds that part:
/// the union covers the whole hull. `pieces = 1` is the plain [`fit_capsule`] of the hull.
pub fn fit_capsules(points: &[Vector3<f64>], pieces: usize, pad: f64) -> Option<Vec<Capsule>> {
    if points.is_empty() || pieces == 0 || points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return None;
    }
    let pts32: Vec<parry3d::math::Point<f32>> = points
        .iter()
        .map(|p| parry3d::math::Point::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let (hv, tris) = if points.len() >= 4 {
        parry3d::transformation::convex_hull(&pts32)
    } else {
        (pts32.clone(), Vec::new())
    };
    let (verts, edges): (Vec<Vector3<f64>>, Vec<(usize, usize)>) = if hv.len() >= 4 {
        let v = hv
            .iter()
            .map(|p| Vector3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect();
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
        (v, e)
    } else {
        // degenerate (flat or tiny) point sets: every pair is an edge
        let n = points.len();
        let e = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
        (points.to_vec(), e)
    };
    let pad = pad + 1e-6;
    let whole = fit_capsule(&verts, 0.0)?;
    if pieces == 1 {
        let mut c = whole;
        c.radius += pad;
        return Some(vec![c]);
    }
    let axis = whole.b - whole.a;
    let axis = if axis.norm() > 1e-9 {
        axis.normalize()
    } else {
        return Some(vec![Capsule {
            radius: whole.radius + pad,
            ..whole
        }]);
    };
    let t: Vec<f64> = verts.iter().map(|v| v.dot(&axis)).collect();
    let (t0, t1) = t
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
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
            if quick { 400 } else { 3000 },
        )
    };
    // cut positions: equal fractions refined over a grid, one cut at a time
    let mut cuts: Vec<f64> = (1..pieces).map(|k| k as f64 / pieces as f64).collect();
    let total = |cuts: &[f64], quick: bool| -> Option<(f64, Vec<Capsule>)> {
        let mut bounds = vec![t0];
        bounds.extend(cuts.iter().map(|c| t0 + c * (t1 - t0)));
        bounds.push(t1);
        let mut caps = Vec::with_capacity(pieces);
        for w in bounds.windows(2) {
            caps.push(slab(w[0], w[1], quick)?);
        }
        Some((caps.iter().map(|c| c.volume()).sum(), caps))
    };
    let mut best = total(&cuts, true)?;
    for _round in 0..2 {
        for k in 0..cuts.len() {
            let lo = if k == 0 { 0.05 } else { cuts[k - 1] + 0.05 };
            let hi = if k + 1 == cuts.len() {
                0.95
            } else {
                cuts[k + 1] - 0.05
            };
            for g in 0..=16 {
                let mut trial = cuts.clone();
                trial[k] = lo + (hi - lo) * g as f64 / 16.0;
                if let Some(r) = total(&trial, true) {
                    if r.0 < best.0 {
                        best = r;
                        cuts = trial;
                    }
                }
            }
        }
    }
    let (_, caps) = total(&cuts, false)?;
    Some(
        caps.into_iter()
            .map(|mut c| {
                c.radius += pad;
                c
            })
            .collect(),
    )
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
    let mut dmax: f64 = 0.0;
    for p in points {
        let d = p - origin;
        let perp2 = d.norm_squared() - axis.dot(&d).powi(2);
        dmax = dmax.max(perp2.max(0.0).sqrt());
    }
    let r = dmax * (1.0 + x[4].abs());
    if !r.is_finite() {
        return None;
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        let d = p - origin;
        let t = axis.dot(&d);
        let perp2 = (d.norm_squared() - t * t).max(0.0);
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
        .map(|p| point_segment_dist2(p, &c.a, &c.b).sqrt())
        .fold(0.0, f64::max);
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
