//! One ensembler step (add a chunk, take the next command).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nestdex_core::{ActionChunk, Ensembler};
use nestdex_ensemble::{FirstAction, TemporalEnsembler};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("ensembler_step");
    for (h, d) in [(30usize, 20usize), (100, 34)] {
        let mut e = TemporalEnsembler::new(h, d, 0.01).unwrap();
        let mut chunk = ActionChunk::zeros(h, d);
        for (i, v) in chunk.as_mut_slice().iter_mut().enumerate() {
            *v = (i as f64 * 0.001).sin();
        }
        let mut out = vec![0.0; d];
        // Fill the window so every step folds H predictions.
        for _ in 0..h {
            e.add(&chunk).unwrap();
            e.next(&mut out).unwrap();
        }
        g.bench_with_input(
            BenchmarkId::new("temporal", format!("H{h}_D{d}")),
            &(),
            |b, _| {
                b.iter(|| {
                    e.add(black_box(&chunk)).unwrap();
                    e.next(black_box(&mut out)).unwrap();
                })
            },
        );
        let mut f = FirstAction::new(h, d).unwrap();
        g.bench_with_input(
            BenchmarkId::new("first_action", format!("H{h}_D{d}")),
            &(),
            |b, _| {
                b.iter(|| {
                    f.add(black_box(&chunk)).unwrap();
                    f.next(black_box(&mut out)).unwrap();
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
