//! Inner-policy inference (single sample) at the small and paper shapes, and one training step.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_act::{FastInner, InnerConfig, InnerModel, Preset, TrainConfig, train};
use std::hint::black_box;

fn model(preset: &Preset) -> (InnerModel, VarMap) {
    let vm = VarMap::new();
    let cfg = InnerConfig {
        transformer: preset.transformer.clone(),
        history: 30,
        horizon: 30,
        dof: 20,
    };
    let m = InnerModel::new(
        &cfg,
        nestdex_nn::seeded_builder(&vm, 0, DType::F32, &Device::Cpu),
    )
    .unwrap();
    (m, vm)
}

fn bench(c: &mut Criterion) {
    let dev = Device::Cpu;
    let obs = (Tensor::arange(0f32, 1200.0, &dev)
        .unwrap()
        .reshape((1, 30, 40))
        .unwrap()
        / 300.0)
        .unwrap();
    let obs_flat: Vec<f32> = obs.flatten_all().unwrap().to_vec1().unwrap();
    for preset in [Preset::small(), Preset::paper()] {
        let (m, vm) = model(&preset);
        c.bench_function(
            &format!("inner_forward_candle_{}_h30_H30", preset.name),
            |b| {
                b.iter(|| {
                    black_box(
                        m.forward_t(black_box(&obs), false)
                            .unwrap()
                            .to_vec3::<f32>()
                            .unwrap(),
                    )
                })
            },
        );
        let mut fast = FastInner::new(m.config(), &nestdex_nn::varmap_tensors(&vm)).unwrap();
        let mut out = vec![0f32; 30 * 20];
        // Median and p99 over 300 single calls (criterion reports means and medians only).
        fast.set_threads(1);
        let mut t: Vec<f64> = (0..300)
            .map(|_| {
                let s = std::time::Instant::now();
                fast.forward(&obs_flat, &mut out).unwrap();
                s.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(f64::total_cmp);
        eprintln!(
            "inner forward (fast, 1 thread, {}): median {:.2} ms, p99 {:.2} ms",
            preset.name, t[150], t[296]
        );
        for threads in [1, 2] {
            fast.set_threads(threads);
            c.bench_function(
                &format!(
                    "inner_forward_fast_{}_h30_H30_threads{threads}",
                    preset.name
                ),
                |b| b.iter(|| fast.forward(black_box(&obs_flat), &mut out).unwrap()),
            );
        }
    }
    // One training step at batch 64 (small preset): forward, L1, backward, AdamW.
    let preset = Preset::small();
    let (m, vm) = model(&preset);
    let cfg = TrainConfig {
        batch: 64,
        ..preset.inner_train.clone()
    };
    let mut opt = train::optimizer(&vm, &cfg).unwrap();
    let x = Tensor::randn(0f32, 1.0, (64, 30, 40), &dev).unwrap();
    let y = Tensor::randn(0f32, 1.0, (64, 30, 20), &dev).unwrap();
    let mut g = c.benchmark_group("inner_train_step");
    g.sample_size(10);
    g.bench_function("small_batch64", |b| {
        b.iter(|| {
            let loss = train::l1_loss(&m.forward_t(&x, true).unwrap(), &y, None).unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
