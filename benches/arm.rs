//! Criterion benches of the arm kinematics and collision checker (plain Rust, no Python).
//!
//! Run with `cargo bench --bench arm`. The Panda's chain and capsules are written out here
//! (joint origins from pybullet_data's panda.urdf, capsules as `mace.robots` fits them) so
//! the bench needs no URDF parser; the scene is the paper's wall, base at (−0.6, 0, 0).

use _core::arm::{Checker, LinkCapsule, Scene};
use _core::geometry::{Capsule, Obb};
use _core::kinematics::{Chain, JointKind, LinkSpec, Pose, Source};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::f64::consts::FRAC_PI_2;
use std::hint::black_box;

#[allow(clippy::approx_constant)] // the URDF's -3.1416
const LOWER: [f64; 7] = [
    -2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671,
];
const UPPER: [f64; 7] = [2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671];

fn panda() -> Chain {
    let rev = |parent: usize, xyz: [f64; 3], roll: f64, d: usize| LinkSpec {
        parent: Some(parent),
        xyz,
        rpy: [roll, 0.0, 0.0],
        axis: [0.0, 0.0, 1.0],
        kind: JointKind::Revolute,
        source: Source::Dof(d),
    };
    let fixed = |parent: usize, xyz: [f64; 3], yaw: f64| LinkSpec {
        parent: Some(parent),
        xyz,
        rpy: [0.0, 0.0, yaw],
        axis: [0.0; 3],
        kind: JointKind::Fixed,
        source: Source::Held(0.0),
    };
    let finger = |axis_y: f64| LinkSpec {
        parent: Some(9),
        xyz: [0.0, 0.0, 0.0584],
        rpy: [0.0; 3],
        axis: [0.0, axis_y, 0.0],
        kind: JointKind::Prismatic,
        source: Source::Held(0.04),
    };
    let mut root = fixed(0, [-0.6, 0.0, 0.0], 0.0);
    root.parent = None;
    let specs = [
        root,
        rev(0, [0.0, 0.0, 0.333], 0.0, 0),
        rev(1, [0.0; 3], -FRAC_PI_2, 1),
        rev(2, [0.0, -0.316, 0.0], FRAC_PI_2, 2),
        rev(3, [0.0825, 0.0, 0.0], FRAC_PI_2, 3),
        rev(4, [-0.0825, 0.384, 0.0], -FRAC_PI_2, 4),
        rev(5, [0.0; 3], FRAC_PI_2, 5),
        rev(6, [0.088, 0.0, 0.0], FRAC_PI_2, 6),
        fixed(7, [0.0, 0.0, 0.107], 0.0),
        fixed(8, [0.0; 3], -std::f64::consts::FRAC_PI_4),
        finger(1.0),
        finger(-1.0),
        fixed(9, [0.0, 0.0, 0.105], 0.0),
    ];
    Chain::new(&specs, &LOWER, &UPPER).unwrap()
}

#[rustfmt::skip]
const CAPSULES: [(usize, [f64; 3], [f64; 3], f64); 12] = [
    (0, [-0.05665, -0.00010, 0.01334], [-0.00003, 0.00000, 0.05163], 0.10530),
    (1, [0.00005, -0.05338, 0.00100], [0.00005, -0.00016, -0.13968], 0.07727),
    (2, [-0.00009, -0.14172, 0.00002], [-0.00013, 0.00152, 0.05350], 0.07721),
    (3, [0.00171, 0.00134, -0.08240], [0.08291, 0.04258, 0.00042], 0.07031),
    (4, [-0.08132, 0.08373, 0.00065], [0.00004, -0.00005, 0.04244], 0.07046),
    (5, [-0.00001, 0.06387, 0.00281], [0.00017, 0.01033, -0.24344], 0.06843),
    (6, [0.02300, 0.00685, 0.00558], [0.08740, 0.00881, 0.00024], 0.07606),
    (7, [-0.00524, -0.00529, 0.07261], [0.01786, 0.01783, 0.07993], 0.05038),
    (7, [0.03301, 0.06110, 0.08251], [0.06102, 0.03323, 0.08250], 0.02365),
    (9, [-0.00010, -0.07582, 0.02119], [-0.00016, 0.06003, 0.03144], 0.05036),
    (10, [0.00003, 0.00842, 0.04063], [0.00000, 0.01445, 0.00524], 0.01772),
    (11, [0.00000, -0.01446, 0.00469], [-0.00012, -0.00967, 0.04172], 0.01756),
];

fn checker(self_collision: bool) -> Checker {
    let capsules = CAPSULES
        .iter()
        .map(|&(link, a, b, radius)| LinkCapsule {
            link,
            capsule: Capsule {
                a: Vector3::from(a),
                b: Vector3::from(b),
                radius,
            },
        })
        .collect();
    // non-adjacent pairs, link7 / hand / fingers being one rigid body
    let body = |l: usize| if l >= 7 { 7 } else { l };
    let mut pairs = Vec::new();
    for &(i, ..) in &CAPSULES {
        for &(j, ..) in &CAPSULES {
            if i < j && body(j) > body(i) + 1 {
                pairs.push((i, j));
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let mut floor = vec![true; 13];
    floor[0] = false;
    let q = [0.0, 0.0, 0.0, 1.0];
    let scene = Scene {
        boxes: vec![
            Obb::new([-0.1, 0.0, 0.5], [0.1, 0.4, 0.005], q),
            Obb::new([-0.25, 0.0, 0.8], [0.055, 0.4, 0.3], q),
        ],
        floor_z: Some(0.0),
        self_collision,
        margin: 0.0,
    };
    Checker::new(panda(), capsules, &floor, &pairs, 12, scene).unwrap()
}

fn configs(n: usize) -> Vec<f64> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n * 7)
        .map(|i| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            LOWER[i % 7] + u * (UPPER[i % 7] - LOWER[i % 7])
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let chain = panda();
    let q = configs(100_000);
    let mut poses = vec![Pose::IDENTITY; chain.len()];
    let mut g = c.benchmark_group("arm");
    g.sample_size(20);
    g.bench_function("fk_one_config_13_links", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % 100_000;
            chain.fk_into(black_box(&q[i * 7..i * 7 + 7]), &mut poses);
            black_box(poses[12].pos)
        })
    });
    for self_collision in [true, false] {
        let chk = checker(self_collision);
        let name = format!("check_100k_wall_self_{self_collision}");
        g.bench_function(&name, |b| {
            b.iter(|| black_box(chk.check_batch(&q).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
