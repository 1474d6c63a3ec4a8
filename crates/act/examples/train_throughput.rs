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
//!
//! `infer PRESET H CALLS` instead measures the outer policy's inference step on one thread (an
//! H-VAE trained for one epoch and a policy for one step on the same synthetic data, `PRESET`
//! `tiny` or `small`): `OuterPolicy::predict_raw` with a new camera frame each call (conv
//! encoder + transformer) and with the frame of the previous call (cached image tokens), and
//! the H-VAE decode of one latent row (the executed one) and of all H rows; medians and p99 in
//! milliseconds over `CALLS` calls each.
//! ```sh
//! RAYON_NUM_THREADS=1 cargo run --release -p nestdex-act --example train_throughput -- infer small 100 300
//! ```

use std::time::Instant;

use candle_core::Device;
use nestdex_act::{
    InnerTraining, OuterOptions, OuterPolicy, OuterTraining, Preset, SkillInfo, StateFeatures,
    TrainConfig, train_inner, train_outer,
};
use nestdex_core::{ActionCodec, ImageView};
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
    if args.get(1).map(String::as_str) == Some("infer") {
        let preset = Preset::named(args.get(2).map_or("small", String::as_str)).expect("preset");
        let horizon = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(100);
        let calls = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(300);
        nestdex_nn::with_threads(1, || infer(&preset, horizon, calls)).expect("one thread");
        return;
    }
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

/// Median and 99th percentile of `ms`.
fn median_p99(mut ms: Vec<f64>) -> (f64, f64) {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// The `infer` mode (see the module notes).
fn infer(preset: &Preset, horizon: usize, calls: usize) {
    let dev = Device::Cpu;
    let root = std::env::temp_dir().join(format!("nestdex-infer-{}", std::process::id()));
    let (desc, episodes) = outer_data(20, 300);
    let commands: Vec<f64> = episodes
        .iter()
        .flat_map(|e| {
            e.pairs[0]
                .hand_command
                .as_ref()
                .map_or(&[][..], |s| s.as_slice())
                .to_vec()
        })
        .collect();
    let hvae_config = nestdex_hvae::HvaeConfig {
        epochs: 1,
        ..Default::default()
    };
    let (hvae, _) = nestdex_hvae::Hvae::train(&commands, &hvae_config, &dev, false).expect("H-VAE");
    let train = TrainConfig {
        steps: 1,
        batch: 4,
        warmup: 0,
        ..preset.outer_train.clone()
    };
    let out = root.join("outer");
    train_outer(
        &episodes,
        &OuterTraining {
            description: &desc,
            codec: Some(&hvae),
            transformer: &preset.transformer,
            horizon,
            train: &train,
            options: &OuterOptions::default(),
            device: &dev,
            out: &out,
            progress: false,
        },
    )
    .expect("outer training");
    let policy = OuterPolicy::load(&out, &dev).expect("outer policy");
    let state: Vec<f64> = (0..54).map(|i| 0.1 * noise(i)).collect();
    let frames: Vec<Vec<u8>> = (0..2)
        .map(|f| {
            (0..64 * 64 * 3)
                .map(|i| ((noise(f * 7 + i) + 1.0) * 127.0) as u8)
                .collect()
        })
        .collect();
    let view = |k: usize| ImageView {
        width: 64,
        height: 64,
        rgb: &frames[k % 2],
    };
    let time = |f: &mut dyn FnMut(usize)| -> (f64, f64) {
        for k in 0..10 {
            f(k);
        }
        median_p99(
            (0..calls)
                .map(|k| {
                    let t = Instant::now();
                    f(k);
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect(),
        )
    };
    let mut chunk = Vec::new();
    let new_frame = time(&mut |k| chunk = policy.predict_raw(&state, &[view(k)]).expect("predict"));
    let cached = time(&mut |_| chunk = policy.predict_raw(&state, &[view(0)]).expect("predict"));
    // The same cached-frame step with the transformer on candle (the reference path).
    let reference = time(&mut |_| {
        chunk = policy
            .predict_raw_reference(&state, &[view(0)])
            .expect("predict")
    });
    // The hand latents of each row follow its 7 arm commands.
    let per_row = chunk.len() / horizon;
    let latents: Vec<f64> = chunk
        .chunks_exact(per_row)
        .flat_map(|r| r[7..7 + hvae.latent_dim()].iter().map(|&v| f64::from(v)))
        .collect();
    let mut hand = vec![0.0; horizon * hvae.command_dim()];
    let (dl, dc) = (hvae.latent_dim(), hvae.command_dim());
    let one = time(&mut |_| {
        hvae.decode_rows(&latents[..dl], &mut hand[..dc])
            .expect("decode")
    });
    let all = time(&mut |_| hvae.decode_rows(&latents, &mut hand).expect("decode"));
    let _ = std::fs::remove_dir_all(&root);
    println!(
        "{{\"impl\": \"nestdex\", \"mode\": \"infer\", \"preset\": \"{}\", \"horizon\": {horizon}, \"threads\": 1, \"calls\": {calls}, \"predict_new_frame_ms\": [{:.3}, {:.3}], \"predict_cached_frame_ms\": [{:.3}, {:.3}], \"candle_cached_frame_ms\": [{:.3}, {:.3}], \"decode_one_row_ms\": [{:.4}, {:.4}], \"decode_all_rows_ms\": [{:.4}, {:.4}], \"note\": \"[median, p99]\"}}",
        preset.name,
        new_frame.0,
        new_frame.1,
        cached.0,
        cached.1,
        reference.0,
        reference.1,
        one.0,
        one.1,
        all.0,
        all.1
    );
}
