//! The inner policy: gradients reach every parameter, it overfits synthetic closing trajectories
//! at the tiny preset, runs closed loop through the clutch executor, and save → load is exact.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use nestdex_act::{
    InnerConfig, InnerModel, InnerPolicy, InnerTraining, Preset, SkillInfo, TrainConfig,
    train_inner,
};
use nestdex_core::{ActionChunk, ChunkPolicy, Observation, ProprioHistory};
use nestdex_data::{Episode, Signal};

const DOF: usize = 20;

/// A closing demonstration: every joint moves from 0.1 towards its own closed angle along a
/// smooth profile; the effort rises once the joint passes 70 % of the way ("contact").
fn demo(len: usize, speed: f64, scale: f64) -> Episode {
    let q = Signal::from_fn(len, DOF, |t, j| {
        let s = ((t as f64 * speed) / len as f64).min(1.0);
        let closed = scale * (0.4 + 0.05 * j as f64);
        0.1 + (closed - 0.1) * (0.5 - 0.5 * (std::f64::consts::PI * s).cos())
    });
    let e = Signal::from_fn(len, DOF, |t, j| {
        let s = ((t as f64 * speed) / len as f64).min(1.0);
        if s > 0.7 {
            (s - 0.7) * (1.0 + 0.02 * j as f64)
        } else {
            0.0
        }
    });
    let time = (0..len).map(|t| t as f64 / 100.0).collect();
    Episode::skill_demo(time, q, e)
}

fn demos() -> Vec<Episode> {
    vec![demo(60, 1.2, 1.0), demo(70, 1.3, 0.9), demo(64, 1.25, 1.1)]
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("nestdex-act-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn every_parameter_receives_a_gradient() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let cfg = InnerConfig {
        transformer: Preset::tiny().transformer,
        history: 5,
        horizon: 7,
        dof: DOF,
    };
    let model =
        InnerModel::new(&cfg, nestdex_nn::seeded_builder(&vm, 1, DType::F32, &dev)).unwrap();
    let obs = (Tensor::arange(0f32, (2 * 5 * 40) as f32, &dev)
        .unwrap()
        .reshape((2, 5, 40))
        .unwrap()
        / 97.0)
        .unwrap()
        .sin()
        .unwrap();
    let target = Tensor::ones((2, 7, DOF), DType::F32, &dev).unwrap();
    let loss = (model.forward_t(&obs, true).unwrap() - target)
        .unwrap()
        .abs()
        .unwrap()
        .mean_all()
        .unwrap();
    let missing = nestdex_nn::params_without_gradient(&vm, &loss.backward().unwrap()).unwrap();
    assert!(missing.is_empty(), "no gradient reaches {missing:?}");
    // The fused inference path computes the same function.
    let a = model.forward_t(&obs, true).unwrap();
    let b = model.forward_t(&obs, false).unwrap();
    let d = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(d < 1e-4, "{d}");
}

#[test]
fn overfits_closing_demos_and_replays_them_closed_loop() {
    let dev = Device::Cpu;
    let out = tmp("overfit");
    let episodes = demos();
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 400,
        batch: 32,
        lr: 2e-3,
        warmup: 20,
        ..preset.inner_train.clone()
    };
    let skill = SkillInfo {
        name: "grasp".into(),
        description: "close the hand".into(),
        joint_names: vec![],
    };
    let report = train_inner(
        &episodes,
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: 4,
            horizon: 8,
            train: &train,
            device: &dev,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    // Stated bound: normalised L1 below 0.15 (it starts near 0.8).
    assert!(report.final_loss < 0.15, "{report:?}");
    assert!(report.final_loss < 0.3 * report.initial_loss, "{report:?}");

    let mut policy = InnerPolicy::load(&out, &dev).unwrap();
    let spec = policy.skill().clone();
    assert_eq!(spec.t_max, 70);
    assert_eq!(spec.history_len, 4);
    // Start posture = mean of the first q of each demo.
    assert!((spec.start_posture[0] - 0.1).abs() < 1e-12);

    // Closed loop on the first demo: feed the demo's own states and compare the chunk's first
    // row with the next demo position.
    let ep = &episodes[0];
    let mut hist = ProprioHistory::new(4, 2 * DOF).unwrap();
    let mut chunk = ActionChunk::zeros(8, DOF);
    let mut worst: f64 = 0.0;
    for t in 0..ep.len() - 1 {
        hist.push_parts(&[ep.pairs[0].hand_q.row(t), ep.pairs[0].hand_effort.row(t)])
            .unwrap();
        if !hist.is_full() {
            continue;
        }
        policy
            .predict(&Observation::proprio(&hist), &mut chunk)
            .unwrap();
        let next = ep.pairs[0].hand_q.row(t + 1);
        for (c, n) in chunk.row(0).iter().zip(next) {
            worst = worst.max((c - n).abs());
        }
    }
    // Joint ranges are about 0.3–1.3 rad; the replayed command stays within 0.08 rad.
    assert!(worst < 0.08, "worst one-step error {worst} rad");

    // The fast CPU path computes what the candle model computes.
    let flat: Vec<f32> = hist
        .iter()
        .flat_map(|s| s.iter().map(|&v| v as f32))
        .collect();
    let fast = policy.predict_raw(&flat).unwrap();
    let reference = policy.predict_raw_reference(&flat).unwrap();
    let diff = fast
        .iter()
        .zip(&reference)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-4, "fast path differs from candle by {diff}");
    // With two threads the same values.
    policy.set_inference_threads(2);
    let two = policy.predict_raw(&flat).unwrap();
    policy.set_inference_threads(1);
    let split = two
        .iter()
        .zip(&fast)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(split < 1e-6, "two threads differ from one by {split}");

    // Save → load gives identical outputs.
    let mut again = InnerPolicy::load(&out, &dev).unwrap();
    let mut c2 = ActionChunk::zeros(8, DOF);
    policy
        .predict(&Observation::proprio(&hist), &mut chunk)
        .unwrap();
    again
        .predict(&Observation::proprio(&hist), &mut c2)
        .unwrap();
    assert_eq!(chunk, c2);

    // Resume: asking for more steps continues from the stored step count.
    let more = TrainConfig {
        steps: 420,
        ..train.clone()
    };
    let r2 = train_inner(
        &episodes,
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: 4,
            horizon: 8,
            train: &more,
            device: &dev,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    assert_eq!(r2.steps, 420);
    assert_eq!(r2.losses.first().map(|l| l.0), Some(400));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn broken_checkpoints_are_errors_naming_the_tensor() {
    let dev = Device::Cpu;
    let out = tmp("broken");
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 2,
        batch: 4,
        ..preset.inner_train.clone()
    };
    let skill = SkillInfo {
        name: "grasp".into(),
        description: String::new(),
        joint_names: vec![],
    };
    train_inner(
        &demos(),
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: 4,
            horizon: 8,
            train: &train,
            device: &dev,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    // Drop one tensor and change another's shape (rewriting the checkpoint through its
    // manifest, so the hashes match and the shape check is what fails).
    let ck = nestdex_nn::Checkpoint::open(&out).unwrap();
    let mut tensors = ck.load_tensors("model.safetensors", &dev).unwrap();
    let rewrite = |tensors: &std::collections::HashMap<String, Tensor>| {
        let ck = nestdex_nn::Checkpoint::open(&out).unwrap();
        let mut w = nestdex_nn::CheckpointWriter::new(&out, "inner", ck.step().unwrap());
        for name in ck.manifest().unwrap().files.keys() {
            w.bytes(name, ck.read(name).unwrap());
        }
        w.tensors("model.safetensors", tensors).unwrap();
        w.commit().unwrap();
    };
    tensors.remove("action_head.weight").unwrap();
    rewrite(&tensors);
    let e = InnerPolicy::load(&out, &dev).unwrap_err().to_string();
    assert!(
        e.contains("action_head.weight") && e.contains("model.safetensors"),
        "{e}"
    );
    tensors.insert(
        "action_head.weight".into(),
        Tensor::zeros((3, 3), DType::F32, &dev).unwrap(),
    );
    rewrite(&tensors);
    let e = InnerPolicy::load(&out, &dev).unwrap_err().to_string();
    assert!(e.contains("action_head.weight"), "{e}");
    // A file changed after the save fails verification, naming it.
    let cfg = nestdex_nn::Checkpoint::open(&out)
        .unwrap()
        .path("config.json")
        .unwrap();
    std::fs::write(&cfg, "{not json").unwrap();
    let e = InnerPolicy::load(&out, &dev).unwrap_err().to_string();
    assert!(e.contains("config.json") && e.contains("manifest"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Trains the tiny preset for `steps` (saving every 3) into `out`.
fn train_tiny(
    out: &std::path::Path,
    steps: usize,
    history: usize,
    skill: &str,
    fresh: bool,
) -> nestdex_act::Result<nestdex_act::TrainReport> {
    let preset = Preset::tiny();
    let info = SkillInfo {
        name: skill.into(),
        description: "close".into(),
        joint_names: vec![],
    };
    let cfg = TrainConfig {
        steps,
        batch: 4,
        warmup: 0,
        checkpoint_every: 3,
        ..preset.inner_train.clone()
    };
    nestdex_act::train_inner(
        &demos(),
        &nestdex_act::InnerTraining {
            pair: 0,
            skill: &info,
            transformer: &preset.transformer,
            history,
            horizon: 6,
            train: &cfg,
            options: &nestdex_act::InnerOptions { fresh, stop: None },
            device: &Device::Cpu,
            out,
            progress: false,
        },
    )
}

fn refusal(r: nestdex_act::Result<nestdex_act::TrainReport>) -> String {
    match r {
        Err(e @ nestdex_act::Error::Resume { .. }) => e.to_string(),
        other => panic!(
            "expected a refused resume, got {:?}",
            other.map(|r| r.steps)
        ),
    }
}

#[test]
fn resume_continues_compatible_checkpoints_and_refuses_everything_else() {
    let out = tmp("resume");
    let model_bytes = |d: &std::path::Path| {
        nestdex_nn::Checkpoint::open(d)
            .unwrap()
            .read("model.safetensors")
            .unwrap()
    };
    // Nothing is created before the first save; a rejected configuration creates nothing.
    let bad = nestdex_act::TrainConfig {
        lr: -1.0,
        ..Preset::tiny().inner_train
    };
    let e = train_inner(
        &demos(),
        &InnerTraining {
            pair: 0,
            skill: &SkillInfo {
                name: "close".into(),
                description: "close".into(),
                joint_names: vec![],
            },
            transformer: &Preset::tiny().transformer,
            history: 4,
            horizon: 6,
            train: &bad,
            device: &Device::Cpu,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("lr = -1"), "{e}");
    assert!(!out.exists());
    assert!(
        train_tiny(&out, 0, 4, "close", false)
            .unwrap_err()
            .to_string()
            .contains("steps = 0")
    );

    let r = train_tiny(&out, 8, 4, "close", false).unwrap();
    assert_eq!(r.steps, 8);
    let ck = nestdex_nn::Checkpoint::open(&out).unwrap();
    assert_eq!((ck.kind(), ck.step()), (Some("inner"), Some(8)));
    let at8 = model_bytes(&out);

    // Another history, another skill, fewer or equal steps: refused, the checkpoint untouched.
    let e = refusal(train_tiny(&out, 12, 5, "close", false));
    assert!(e.contains("history") && e.contains("--fresh"), "{e}");
    let e = refusal(train_tiny(&out, 12, 4, "open", false));
    assert!(
        e.contains("skill") && e.contains("\"close\"") && e.contains("\"open\""),
        "{e}"
    );
    let e = refusal(train_tiny(&out, 8, 4, "close", false));
    assert!(e.contains("already done 8 steps"), "{e}");
    assert_eq!(model_bytes(&out), at8);

    // The compatible resume continues from step 8 (the loss history covers steps 8..12 only).
    let r = train_tiny(&out, 12, 4, "close", false).unwrap();
    assert_eq!(r.steps, 12);
    assert_eq!(
        r.losses.iter().map(|l| l.0).collect::<Vec<_>>(),
        vec![10, 11]
    );
    assert_ne!(model_bytes(&out), at8);

    // A checkpoint of another kind is refused by kind.
    let hvae_like = tmp("resume-kind");
    let mut w = nestdex_nn::CheckpointWriter::new(&hvae_like, "outer", 3);
    w.bytes("config.json", b"{}".to_vec());
    w.commit().unwrap();
    let e = refusal(train_tiny(&hvae_like, 12, 4, "close", false));
    assert!(e.contains("outer checkpoint, not an inner"), "{e}");

    // Files without a manifest (a partial or old-format checkpoint) are refused.
    let partial = tmp("resume-partial");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("model.safetensors"), b"x").unwrap();
    let e = refusal(train_tiny(&partial, 12, 4, "close", false));
    assert!(e.contains("no manifest"), "{e}");

    // A checkpoint whose optimiser state is missing from the manifest is refused.
    let ck = nestdex_nn::Checkpoint::open(&out).unwrap();
    let no_opt = tmp("resume-noopt");
    let mut w = nestdex_nn::CheckpointWriter::new(&no_opt, "inner", 12);
    for name in ck.manifest().unwrap().files.keys() {
        if name != "optimizer.safetensors" {
            w.bytes(name, ck.read(name).unwrap());
        }
    }
    w.commit().unwrap();
    let e = refusal(train_tiny(&no_opt, 16, 4, "close", false));
    assert!(e.contains("optimizer.safetensors"), "{e}");

    // A stop request ends training after the step in progress, with its checkpoint saved.
    let stopped = tmp("resume-stop");
    let stop = nestdex_core::StopFlag::new();
    stop.request();
    let r = nestdex_act::train_inner(
        &demos(),
        &nestdex_act::InnerTraining {
            pair: 0,
            skill: &SkillInfo {
                name: "close".into(),
                description: "close".into(),
                joint_names: vec![],
            },
            transformer: &Preset::tiny().transformer,
            history: 4,
            horizon: 6,
            train: &TrainConfig {
                steps: 50,
                batch: 4,
                ..Preset::tiny().inner_train
            },
            options: &nestdex_act::InnerOptions {
                fresh: false,
                stop: Some(stop),
            },
            device: &Device::Cpu,
            out: &stopped,
            progress: false,
        },
    )
    .unwrap();
    assert!(r.interrupted && r.converged_at.is_none());
    assert_eq!(r.steps, 1);
    assert_eq!(
        nestdex_nn::Checkpoint::open(&stopped).unwrap().step(),
        Some(1)
    );
    let _ = std::fs::remove_dir_all(&stopped);

    // --fresh replaces any of them.
    for d in [&hvae_like, &partial, &no_opt] {
        let r = train_tiny(d, 4, 5, "close", true).unwrap();
        assert_eq!(r.steps, 4);
        InnerPolicy::load(d, &Device::Cpu).unwrap();
        // The old layout's stray file is gone; only the manifest's step directory remains.
        assert!(!d.join("model.safetensors").exists());
        let _ = std::fs::remove_dir_all(d);
    }
    let _ = std::fs::remove_dir_all(&out);
}
