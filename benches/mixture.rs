//! Criterion benches of the IK prior's kernels (plain Rust, no Python): one draw of 4096
//! configurations and the log-likelihood gradient of the box tuning's 16 elites, on a
//! model of the paper's size (7 nets of 5 × 200, 2 components) with random weights.
//!
//! Run with `cargo bench --bench mixture`; `RAYON_NUM_THREADS` sets the threads.

use _core::mixture::{ArMixture, Cond};
use _core::testing::cloud_f32;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

const DOF: usize = 7;
const COND: usize = 3;

struct Weights {
    sizes: Vec<usize>,
    w: Vec<Vec<f32>>,
    b: Vec<Vec<f32>>,
    min_std: Vec<f32>,
}

fn weights() -> Weights {
    let sizes = vec![COND + DOF - 1, 200, 200, 200, 200, 200, 6];
    let mut w = Vec::new();
    let mut b = Vec::new();
    for k in 0..sizes.len() - 1 {
        let n = DOF * sizes[k] * sizes[k + 1];
        let scale = 2.0 / (sizes[k] as f64).sqrt();
        // cloud_f32 gives xyz triples: ask for enough and cut
        w.push(cloud_f32(k as u64 + 1, n.div_ceil(3), scale)[..n].to_vec());
        let m = DOF * sizes[k + 1];
        b.push(cloud_f32(k as u64 + 101, m.div_ceil(3), 0.2)[..m].to_vec());
    }
    Weights {
        sizes,
        w,
        b,
        min_std: vec![0.001; DOF],
    }
}

fn bench(c: &mut Criterion) {
    let ws = weights();
    let model = ArMixture::new(
        ws.sizes.clone(),
        ws.w.iter().map(|v| &v[..]).collect(),
        ws.b.iter().map(|v| &v[..]).collect(),
        COND,
        2,
        1.1,
        &ws.min_std,
    )
    .unwrap();
    let n = 4096;
    let pick: Vec<f32> = cloud_f32(7, n * DOF / 3 + 1, 1.0)[..n * DOF]
        .iter()
        .map(|v| v + 0.5)
        .collect();
    let eps: Vec<f32> = cloud_f32(8, n * DOF / 3 + 1, 3.0)[..n * DOF].to_vec();
    let cond = [0.3f32, -0.2, 0.1];
    let mut u = vec![0.0f32; n * DOF];
    c.bench_function("ar_mixture sample 4096", |bch| {
        bch.iter(|| {
            model
                .sample(Cond::Shared(&cond), &pick, &eps, &mut u)
                .unwrap();
            black_box(&u);
        })
    });
    let elites = &u[..16 * DOF];
    let g = vec![-1.0f32 / 16.0; 16];
    let mut gw: Vec<Vec<f32>> = ws.w.iter().map(|v| vec![0.0; v.len()]).collect();
    let mut gb: Vec<Vec<f32>> = ws.b.iter().map(|v| vec![0.0; v.len()]).collect();
    c.bench_function("ar_mixture log_prob_backward 16", |bch| {
        bch.iter(|| {
            let lp = model
                .log_prob_backward(
                    Cond::Shared(&cond),
                    elites,
                    &g,
                    gw.iter_mut().map(|v| &mut v[..]).collect(),
                    gb.iter_mut().map(|v| &mut v[..]).collect(),
                )
                .unwrap();
            black_box(lp);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
