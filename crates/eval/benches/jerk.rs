//! P95 jerk of a 10 s, 20-joint, 100 Hz trajectory: resample + Savitzky–Golay deriv 3 + P95.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_eval::{JerkConfig, p95_jerk};

fn trajectory() -> (Vec<f64>, Vec<Vec<f64>>) {
    // Slightly jittered 100 Hz time stamps over 10 s (1001 samples).
    let times: Vec<f64> = (0..=1000)
        .map(|i| i as f64 / 100.0 + if i % 3 == 1 { 0.001 } else { 0.0 })
        .collect();
    let joints = (0..20)
        .map(|j| {
            let f = 0.2 + 0.05 * j as f64;
            times
                .iter()
                .map(|&t| {
                    (std::f64::consts::TAU * f * t).sin() + 0.01 * (37.0 * t + j as f64).sin()
                })
                .collect()
        })
        .collect();
    (times, joints)
}

fn bench(c: &mut Criterion) {
    let (times, joints) = trajectory();
    let cfg = JerkConfig::default();
    c.bench_function("p95_jerk_10s_20joints_100hz", |b| {
        b.iter(|| {
            p95_jerk(black_box(&times), black_box(&joints), &cfg)
                .unwrap()
                .p95
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
