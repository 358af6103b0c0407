//! The k-wise Chamfer distance of the MACE paper (appendix C), batched.
//!
//! For a sample cloud P and a target cloud Q:
//!
//! CD_k(P, Q) = (1/k) Σ_{p∈P} Σ_{q∈kNN_Q(p)} ‖p−q‖² + (1/k) Σ_{q∈Q} Σ_{p∈kNN_P(q)} ‖q−p‖²
//!
//! (squared distances, summed over points, averaged over the k neighbours). The one-sided
//! variant keeps only the target→sample term. With a sample mask only the masked-in points
//! of a sample take part, as queries and as neighbours; a sample with fewer than `k`
//! masked-in points has no k neighbours to give and gets `+inf`.

use crate::error::{InputError, Result};
use crate::knn::{
    check_finite, check_k, max_abs, mul_pow2, par_pass_sum, rescale_exponent, scaled, CloudShape,
    Layout, Search,
};
use crate::real::Real;
use rayon::prelude::*;

/// Options of [`chamfer_k`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChamferOptions {
    /// Number of nearest neighbours averaged per point.
    pub k: i64,
    /// Keep only the target→sample term.
    pub one_sided: bool,
    /// Skip reference chunks that cannot hold a neighbour (the default); `false` is the
    /// plain brute force, kept for tests and benchmarks. Both are exact.
    pub prune: bool,
}

impl ChamferOptions {
    pub fn new(k: i64, one_sided: bool) -> Self {
        Self {
            k,
            one_sided,
            prune: true,
        }
    }
}

/// CD_k of every sample cloud against the target, as f64.
///
/// `samples` is a flat `(shape.batch, shape.points, 3)` array; `target` holds one cloud of
/// `target_points` points shared by the batch, or one per sample (`target_batched`);
/// `mask`, if given, is a flat `(shape.batch, shape.points)` array.
pub fn chamfer_k<T: Real>(
    samples: &[T],
    shape: CloudShape,
    target: &[T],
    target_points: usize,
    target_batched: bool,
    mask: Option<&[bool]>,
    opts: ChamferOptions,
) -> Result<Vec<f64>> {
    shape.check("samples", samples)?;
    let tshape = CloudShape::new(if target_batched { shape.batch } else { 1 }, target_points);
    tshape.check("target", target)?;
    if let Some(m) = mask {
        if m.len() != shape.batch * shape.points {
            return Err(InputError::new(
                "sample_mask",
                format!(
                    "expected shape ({}, {}) matching samples, got {} entries",
                    shape.batch,
                    shape.points,
                    m.len()
                ),
            ));
        }
    }
    let k = check_k(opts.k, shape.points, "sample cloud")?;
    if !opts.one_sided {
        check_k(opts.k, target_points, "target cloud")?;
    }
    check_finite("samples", samples, shape.points)?;
    check_finite("target", target, target_points)?;

    let search = Search {
        prune: opts.prune,
        ..Search::default()
    };
    let (n, m) = (shape.points, target_points);
    let shared = (!target_batched).then(|| (Layout::new(target, None), max_abs(target, None)));
    let out = (0..shape.batch)
        .into_par_iter()
        .map(|b| {
            let cloud = &samples[b * n * 3..(b + 1) * n * 3];
            let cmask = mask.map(|mk| &mk[b * n..(b + 1) * n]);
            let own_target = if target_batched {
                &target[b * m * 3..(b + 1) * m * 3]
            } else {
                target
            };
            let t_max = match &shared {
                Some((_, mx)) => *mx,
                None => max_abs(own_target, None),
            };
            // Clouds whose squared distances would overflow (or underflow) T are scored
            // scaled by a power of two 2^-e, and the sum scaled back by 2^2e in f64.
            if let Some(e) = rescale_exponent::<T>(t_max.max(max_abs(cloud, cmask))) {
                let sample = Layout::new(&scaled(cloud, e), cmask);
                if sample.len() < k {
                    return f64::INFINITY;
                }
                let t = Layout::new(&scaled(own_target, e), None);
                let mut total = par_pass_sum(search, &t, &sample, k);
                if !opts.one_sided {
                    total += par_pass_sum(search, &sample, &t, k);
                }
                return mul_pow2(total / k as f64, 2 * e);
            }
            let sample = Layout::new(cloud, cmask);
            if sample.len() < k {
                return f64::INFINITY;
            }
            let own;
            let t = match &shared {
                Some((l, _)) => l,
                None => {
                    own = Layout::new(own_target, None);
                    &own
                }
            };
            // target → sample: every target point must be explained by the sample.
            let mut total = par_pass_sum(search, t, &sample, k);
            if !opts.one_sided {
                total += par_pass_sum(search, &sample, t, k);
            }
            total / k as f64
        })
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::LANES;
    use crate::testing::cloud;

    /// Straight from the formula: all pair distances, sorted.
    fn reference(p: &[f64], q: &[f64], k: usize, one_sided: bool) -> f64 {
        let side = |a: &[f64], b: &[f64]| -> f64 {
            a.chunks(3)
                .map(|x| {
                    let mut d: Vec<f64> = b
                        .chunks(3)
                        .map(|y| {
                            (x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)
                        })
                        .collect();
                    d.sort_by(|u, v| u.partial_cmp(v).unwrap());
                    d[..k].iter().sum::<f64>()
                })
                .sum()
        };
        let mut t = side(q, p);
        if !one_sided {
            t += side(p, q);
        }
        t / k as f64
    }

    fn opts(k: i64, one_sided: bool) -> ChamferOptions {
        ChamferOptions::new(k, one_sided)
    }

    #[test]
    fn matches_formula() {
        let b = 3;
        let n = 45;
        let m = 2 * LANES + 3;
        let s = cloud(11, b * n, 1.0);
        let t = cloud(12, m, 1.5);
        for (k, one_sided, prune) in [1, 5, 8, 9, m as i64]
            .into_iter()
            .flat_map(|k| [(k, false), (k, true)])
            .flat_map(|(k, o)| [(k, o, true), (k, o, false)])
        {
            {
                let o = ChamferOptions {
                    prune,
                    ..opts(k, one_sided)
                };
                let got = chamfer_k(&s, CloudShape::new(b, n), &t, m, false, None, o).unwrap();
                for (i, g) in got.iter().enumerate() {
                    let want = reference(&s[i * n * 3..(i + 1) * n * 3], &t, k as usize, one_sided);
                    assert!(
                        (g - want).abs() <= 1e-10 * want,
                        "k {k} one_sided {one_sided}: {g} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_squared_distance_that_overflows_does_not_make_the_average_inf() {
        // the target point's 5 neighbours: four at 0, one at 2e19 (squared: 4e38 > f32::MAX)
        let mut s = [0.0f32; 15];
        s[12] = 2e19;
        let o = opts(5, true);
        let got = chamfer_k(&s, CloudShape::new(1, 5), &[0.0f32; 3], 1, false, None, o).unwrap();
        assert!((got[0] - 8e37).abs() <= 1e-6 * 8e37, "{got:?}");
        // and the same in f64 (1.5e154² overflows), with a mask
        let mut s = [0.0f64; 18];
        s[12] = 1.5e154;
        s[15] = 1e300; // masked out
        let mask = [true, true, true, true, true, false];
        let got = chamfer_k(
            &s,
            CloudShape::new(1, 6),
            &[0.0; 3],
            1,
            false,
            Some(&mask),
            o,
        )
        .unwrap();
        assert!((got[0] - 4.5e307).abs() <= 1e-9 * 4.5e307, "{got:?}");
    }

    #[test]
    fn f32_agrees_with_f64() {
        let s = cloud(13, 2 * 300, 1.0);
        let t = cloud(14, 200, 1.0);
        let s32: Vec<f32> = s.iter().map(|&v| v as f32).collect();
        let t32: Vec<f32> = t.iter().map(|&v| v as f32).collect();
        let a = chamfer_k(
            &s,
            CloudShape::new(2, 300),
            &t,
            200,
            false,
            None,
            opts(5, false),
        )
        .unwrap();
        let b = chamfer_k(
            &s32,
            CloudShape::new(2, 300),
            &t32,
            200,
            false,
            None,
            opts(5, false),
        )
        .unwrap();
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x - y).abs() <= 1e-5 * x, "{x} vs {y}");
        }
    }

    #[test]
    fn mask_selects_points_and_too_few_is_infinite() {
        let n = 30;
        let s = cloud(15, 2 * n, 1.0);
        let t = cloud(16, 20, 1.0);
        let mut mask = vec![false; 2 * n];
        for (i, v) in mask.iter_mut().enumerate().take(n) {
            *v = i % 2 == 0;
        }
        mask[n] = true; // second sample: a single point, fewer than k = 2
        let got = chamfer_k(
            &s,
            CloudShape::new(2, n),
            &t,
            20,
            false,
            Some(&mask),
            opts(2, false),
        )
        .unwrap();
        let kept: Vec<f64> = s[..n * 3]
            .chunks(3)
            .enumerate()
            .filter(|(i, _)| i % 2 == 0)
            .flat_map(|(_, p)| p.to_vec())
            .collect();
        let want = reference(&kept, &t, 2, false);
        assert!((got[0] - want).abs() <= 1e-10 * want);
        assert!(got[1].is_infinite());
    }

    #[test]
    fn batched_target() {
        let s = cloud(17, 2 * 25, 1.0);
        let t = cloud(18, 2 * 19, 1.0);
        let got = chamfer_k(
            &s,
            CloudShape::new(2, 25),
            &t,
            19,
            true,
            None,
            opts(3, false),
        )
        .unwrap();
        for b in 0..2 {
            let want = reference(&s[b * 75..(b + 1) * 75], &t[b * 57..(b + 1) * 57], 3, false);
            assert!((got[b] - want).abs() <= 1e-10 * want);
        }
    }

    #[test]
    fn refuses_bad_input() {
        let s = cloud(19, 10, 1.0);
        let t = cloud(20, 4, 1.0);
        let sh = CloudShape::new(1, 10);
        let err = |r: Result<Vec<f64>>| r.unwrap_err().arg;
        assert_eq!(
            err(chamfer_k(&s, sh, &t, 4, false, None, opts(5, false))),
            "k"
        );
        // one-sided does not search the target: k = 5 ≤ 10 sample points is fine
        assert!(chamfer_k(&s, sh, &t, 4, false, None, opts(5, true)).is_ok());
        assert_eq!(
            err(chamfer_k(&s, sh, &t, 4, false, None, opts(11, true))),
            "k"
        );
        assert_eq!(
            err(chamfer_k(
                &s,
                sh,
                &t,
                4,
                false,
                Some(&[true; 3]),
                opts(1, false)
            )),
            "sample_mask"
        );
        assert_eq!(
            err(chamfer_k(&s, sh, &t[..0], 0, false, None, opts(1, false))),
            "target"
        );
        let mut bad = s.clone();
        bad[4] = f64::INFINITY;
        assert_eq!(
            err(chamfer_k(&bad, sh, &t, 4, false, None, opts(1, false))),
            "samples"
        );
    }

    #[test]
    fn empty_batch_gives_empty_result() {
        let t = cloud(21, 4, 1.0);
        let got = chamfer_k::<f64>(
            &[],
            CloudShape::new(0, 10),
            &t,
            4,
            false,
            None,
            opts(1, false),
        )
        .unwrap();
        assert!(got.is_empty());
    }
}
