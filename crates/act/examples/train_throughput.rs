//! Training throughput of the tiny outer policy (H = 20 and 100, batch 16) and the small inner
//! policy (h = H = 30, batch 64) on synthetic data of the simulator's shapes, counted over whole
//! optimiser steps with batch assembly included — the Rust side of
//! `benches/peers/train_throughput.py` (the PyTorch replica; run both on the same machine).
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo run --release -p nestdex-act --example train_throughput -- outer 100 30
//! RAYON_NUM_THREADS=2 cargo run --release -p nestdex-act --example train_throughput -- inner 30 10
//! ```
//! Arguments: `outer H STEPS` or `inner H STEPS` (H: the chunk horizon; inner uses h = H).
//! Prints one JSON line: samples/s, ms per step, parameter count.

use std::time::Instant;

use candle_core::Device;
use nestdex_act::{
    InnerTraining, OuterOptions, OuterTraining, Preset, SkillInfo, StateFeatures, TrainConfig,
    train_inner, train_outer,
};
use nestdex_data::{
    CameraDescription, CameraFrames, DatasetDescription, Episode, PairDescription, PairRecord,
    Signal,
};

/// A deterministic pseudo-random value in [−1, 1).
fn noise(i: usize) -> f64 {
    let x = (i as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .rotate_left(17)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn outer_data(episodes: usize, len: usize) -> (DatasetDescription, Vec<Episode>) {
    let desc = DatasetDescription {
        name: "synthetic".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec![],
        cameras: vec![CameraDescription {
            name: "wrist0".into(),
            height: 64,
            width: 64,
            fps: 20.0,
        }],
        meta: Default::default(),
    };
    let eps = (0..episodes)
        .map(|e| {
            let sig = |c: usize, salt: usize| {
                Signal::from_fn(len, c, |t, j| {
                    (t as f64 / len as f64) + 0.1 * noise(e * 7919 + t * 31 + j + salt)
                })
            };
            let mut pair = PairRecord::new(sig(20, 1), sig(20, 2));
            pair.arm_q = Some(sig(7, 3));
            pair.arm_effort = Some(sig(7, 4));
            pair.arm_command = Some(sig(7, 5));
            pair.hand_command = Some(sig(20, 6));
            let mut frames = CameraFrames::new(64, 64);
            for t in (0..len).step_by(5) {
                let px: Vec<u8> = (0..64 * 64 * 3)
                    .map(|i| ((noise(e * 131 + t * 17 + i) + 1.0) * 127.0) as u8)
                    .collect();
                frames.push(t, &px).expect("frame");
            }
            let mut ep = Episode::skill_demo(
                (0..len).map(|t| t as f64 / 100.0).collect(),
                Signal::zeros(len, 20),
                Signal::zeros(len, 20),
            );
            ep.pairs = vec![pair];
            ep.cameras.insert("wrist0".into(), frames);
            ep
        })
        .collect();
    (desc, eps)
}

fn inner_data(episodes: usize, len: usize) -> Vec<Episode> {
    (0..episodes)
        .map(|e| {
            let sig = |salt: usize| {
                Signal::from_fn(len, 20, |t, j| {
                    (t as f64 / len as f64) + 0.1 * noise(e * 7919 + t * 31 + j + salt)
                })
            };
            Episode::skill_demo((0..len).map(|t| t as f64 / 100.0).collect(), sig(1), sig(2))
        })
        .collect()
}

fn params(dir: &std::path::Path) -> usize {
    nestdex_nn::Checkpoint::open(dir)
        .and_then(|c| c.load_tensors(nestdex_act::MODEL_FILE, &Device::Cpu))
        .expect("weights")
        .values()
        .map(|t| t.elem_count())
        .sum()
}

fn main() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // As the `nestdex` command does for training: candle's element-wise worker pool would
        // compete with the data-parallel shards for the cores.
        // SAFETY: no other thread exists yet.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("CANDLE_NUM_THREADS", "1")
        };
    }
    let args: Vec<String> = std::env::args().collect();
    let model = args.get(1).map_or("outer", String::as_str).to_string();
    let horizon: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(100);
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(30);
    let warmup = 5;
    let dev = Device::Cpu;
    let root = std::env::temp_dir().join(format!("nestdex-throughput-{}", std::process::id()));
    let (preset, batch) = if model == "inner" {
        (Preset::small(), 64)
    } else {
        (Preset::tiny(), 16)
    };
    // NESTDEX_BATCH overrides the batch (to compare shard-sized batches).
    let batch = std::env::var("NESTDEX_BATCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(batch);
    let cfg = |n: usize| TrainConfig {
        steps: n,
        batch,
        warmup: 0,
        ..preset.outer_train.clone()
    };
    let outer = outer_data(20, 1100);
    let inner = inner_data(10, 300);
    // Two runs, `warmup` and `warmup + steps` long: their difference is `steps` whole steps
    // (set-up, statistics and the checkpoint write cancel out).
    let run = |n: usize, tag: &str| -> f64 {
        let out = root.join(tag);
        let _ = std::fs::remove_dir_all(&out);
        let t = Instant::now();
        if model == "inner" {
            let skill = SkillInfo {
                name: "s".into(),
                description: "s".into(),
                joint_names: vec![],
            };
            train_inner(
                &inner,
                &InnerTraining {
                    pair: 0,
                    skill: &skill,
                    transformer: &preset.transformer,
                    history: horizon,
                    horizon,
                    train: &cfg(n),
                    device: &dev,
                    out: &out,
                    progress: false,
                    options: &Default::default(),
                },
            )
            .expect("inner training");
        } else {
            // Every state feature, as the PyTorch replica reads them (equal parameter counts).
            let options = OuterOptions {
                state_features: StateFeatures::All,
                ..OuterOptions::default()
            };
            let train = cfg(n);
            train_outer(
                &outer.1,
                &OuterTraining {
                    description: &outer.0,
                    codec: None,
                    transformer: &preset.transformer,
                    horizon,
                    train: &train,
                    options: &options,
                    device: &dev,
                    out: &out,
                    progress: false,
                },
            )
            .expect("outer training");
        }
        t.elapsed().as_secs_f64()
    };
    let short = run(warmup, "short");
    let long = run(warmup + steps, "long");
    let per_step = (long - short) / steps as f64;
    let n_params = params(&root.join("long"));
    let _ = std::fs::remove_dir_all(&root);
    println!(
        "{{\"impl\": \"nestdex\", \"model\": \"{model}\", \"horizon\": {horizon}, \"batch\": {batch}, \"threads\": \"{}\", \"steps\": {steps}, \"ms_per_step\": {:.2}, \"samples_per_s\": {:.1}, \"params\": {n_params}}}",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into()),
        1000.0 * per_step,
        batch as f64 / per_step
    );
}
