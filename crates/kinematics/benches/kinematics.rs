//! FK of the 20-DoF hand plus the Jacobians of its 15 retargeting key vectors.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Matrix3xX;
use nestdex_kinematics::{FkState, robots};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let hand = robots::hand();
    let mut fk = FkState::new(&hand);
    let mut jac = Matrix3xX::zeros(hand.dof());
    let palm = hand.link("palm").unwrap();
    let tasks: Vec<usize> = robots::FINGERS
        .iter()
        .flat_map(|f| ["link3", "link4", "tip"].map(|s| hand.link(&format!("{f}_{s}")).unwrap()))
        .collect();
    let q: Vec<f64> = hand
        .dofs()
        .iter()
        .map(|d| 0.5 * (d.lower + d.upper))
        .collect();
    c.bench_function("hand_fk", |b| {
        b.iter(|| hand.forward(black_box(&q), &mut fk).unwrap())
    });
    c.bench_function("hand_fk_plus_15_key_vector_jacobians", |b| {
        b.iter(|| {
            hand.forward(black_box(&q), &mut fk).unwrap();
            let mut acc = 0.0;
            for &t in &tasks {
                hand.vector_jacobian_in(&fk, palm, t, palm, &mut jac)
                    .unwrap();
                acc += jac[(0, 0)];
            }
            black_box(acc)
        })
    });
}

criterion_group!(benches, bench);

fn bench_parts(c: &mut Criterion) {
    let hand = robots::hand();
    let mut fk = FkState::new(&hand);
    let mut jac = Matrix3xX::zeros(hand.dof());
    let palm = hand.link("palm").unwrap();
    let tip = hand.link("index_tip").unwrap();
    let q: Vec<f64> = hand
        .dofs()
        .iter()
        .map(|d| 0.5 * (d.lower + d.upper))
        .collect();
    hand.forward(&q, &mut fk).unwrap();
    c.bench_function("one_vector_jacobian", |b| {
        b.iter(|| {
            hand.vector_jacobian_in(&fk, palm, black_box(tip), palm, &mut jac)
                .unwrap();
            black_box(jac[(0, 0)])
        })
    });
    c.bench_function("fill_zero", |b| {
        b.iter(|| {
            black_box(&mut jac).as_mut_slice().fill(0.0);
        })
    });
}

criterion_group!(parts, bench_parts);
criterion_main!(benches, parts);
