//! Inner-policy inference (single sample) at the small and paper shapes, and one training step.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_act::{InnerConfig, InnerModel, Preset, TrainConfig, train};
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
    for preset in [Preset::small(), Preset::paper()] {
        let (m, _) = model(&preset);
        c.bench_function(&format!("inner_forward_{}_h30_H30", preset.name), |b| {
            b.iter(|| {
                black_box(
                    m.forward_t(black_box(&obs), false)
                        .unwrap()
                        .to_vec3::<f32>()
                        .unwrap(),
                )
            })
        });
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
