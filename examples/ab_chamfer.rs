//! A/B timing of the pruned k-wise Chamfer search against the plain brute force, run
//! alternately in one process so that a busy machine slows both alike.
//! `cargo run --release --example ab_chamfer [one_sided]`

use _core::chamfer::{chamfer_k, ChamferOptions};
use _core::knn::CloudShape;
use _core::testing::cloud_f32;
use std::time::Instant;

/// Points on the unit sphere (a surface, like real scans) instead of filling a cube.
fn surface(mut c: Vec<f32>) -> Vec<f32> {
    for p in c.chunks_exact_mut(3) {
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-6);
        p.iter_mut().for_each(|v| *v /= r);
    }
    c
}

fn main() {
    let one_sided = std::env::args().any(|a| a == "one_sided");
    let on_surface = std::env::args().any(|a| a == "surface");
    let (b, n, m) = (256, 2048, if one_sided { 700 } else { 1024 });
    let (mut s, mut t) = (cloud_f32(1, b * n, 1.0), cloud_f32(2, m, 1.0));
    if on_surface {
        (s, t) = (surface(s), surface(t));
    }
    let shape = CloudShape::new(b, n);
    let mut best = [f64::INFINITY; 2];
    let mut res = [0.0; 2];
    for _ in 0..6 {
        for (i, prune) in [true, false].into_iter().enumerate() {
            let o = ChamferOptions {
                prune,
                ..ChamferOptions::new(5, one_sided)
            };
            let t0 = Instant::now();
            let r = chamfer_k(&s, shape, &t, m, false, None, o).unwrap();
            best[i] = best[i].min(t0.elapsed().as_secs_f64());
            res[i] = r.iter().sum();
        }
    }
    let t0 = Instant::now();
    for c in s.chunks_exact(n * 3) {
        std::hint::black_box(_core::knn::Layout::new(c, None));
    }
    println!(
        "layouts     {:.1} ms (all {b} sample clouds)",
        t0.elapsed().as_secs_f64() * 1e3
    );
    println!("pruned      {:.1} ms", best[0] * 1e3);
    println!("brute force {:.1} ms", best[1] * 1e3);
    println!(
        "ratio       {:.2}  (results agree to {:.1e})",
        best[1] / best[0],
        (res[0] - res[1]).abs() / res[1]
    );
}
