//! One frame of 21 landmarks from 4 views: DLT only, DLT + refinement, and with one outlier view
//! (every landmark re-solved after rejecting it).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use nestdex_retarget::camera::{Camera, Intrinsics};
use nestdex_retarget::triangulate::{Detection, Triangulation, Triangulator, TriangulatorConfig};
use std::hint::black_box;

/// 21 points in a hand-sized cloud (about 18 × 10 × 4 cm).
fn cloud() -> Vec<Vector3<f64>> {
    (0..21)
        .map(|i| {
            let t = i as f64;
            Vector3::new(
                0.05 * (1.3 * t).sin(),
                0.01 * t - 0.1,
                0.02 * (0.7 * t).cos(),
            )
        })
        .collect()
}

fn rig() -> Vec<Camera> {
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0).expect("valid intrinsics");
    [
        [0.3, -0.2, -1.0],
        [1.0, 0.1, -0.2],
        [-1.0, 0.3, -0.3],
        [0.2, 0.4, 1.0],
    ]
    .iter()
    .map(|d| {
        let eye = Vector3::from(*d).normalize() * 0.6;
        Camera::look_at(k, eye, Vector3::zeros(), Vector3::y()).expect("valid camera")
    })
    .collect()
}

/// Exact projections plus a deterministic ±0.7 px perturbation; `outlier` shifts one view.
fn frame(
    cams: &[Camera],
    pts: &[Vector3<f64>],
    outlier: Option<usize>,
) -> Vec<Vec<Option<Detection>>> {
    cams.iter()
        .enumerate()
        .map(|(i, c)| {
            pts.iter()
                .enumerate()
                .map(|(l, p)| {
                    let q = c.project(p)?;
                    let s = ((i * 31 + l * 7) as f64).sin() * 0.7;
                    let shift = if outlier == Some(i) { 80.0 } else { 0.0 };
                    Some(Detection::new(q.x + s + shift, q.y - s, 0.9))
                })
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let (cams, pts) = (rig(), cloud());
    let mut g = c.benchmark_group("triangulate_21x4");
    for (name, refine, outlier) in [
        ("dlt", false, None),
        ("refined", true, None),
        ("refined_outlier_view", true, Some(2)),
    ] {
        let cfg = TriangulatorConfig {
            refine,
            ..Default::default()
        };
        let mut tri = Triangulator::new(&cams, cfg).expect("valid rig");
        let views = frame(&cams, &pts, outlier);
        let mut out = Triangulation::with_capacity(pts.len());
        tri.triangulate_into(&views, &mut out).expect("valid frame");
        assert_eq!(out.triangulated_count(), pts.len());
        g.bench_with_input(BenchmarkId::from_parameter(name), &(), |b, _| {
            b.iter(|| {
                tri.triangulate_into(black_box(&views), &mut out)
                    .expect("valid frame");
                black_box(&out);
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
