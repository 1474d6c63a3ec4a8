//! An outer policy on a frozen pretrained encoder's cached tokens: the tiny DINOv3 fixture the
//! vision crate's tests write (a real `transformers` checkpoint), an embedding cache over a
//! small dataset, training, loading with and without the encoder, inference on raw frames.

use std::path::PathBuf;

use candle_core::{DType, Device};
use nestdex_act::{OuterPolicy, OuterTraining, Preset, TrainConfig, train_outer_frozen};
use nestdex_core::ImageView;
use nestdex_data::{
    CameraDescription, CameraFrames, Dataset, DatasetDescription, Episode, PairDescription,
    PairRecord, Signal,
};
use nestdex_vision::{Dinov3Encoder, EmbeddingCache, Preprocess};

const S: usize = 24;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../vision/tests/fixtures/dinov3_tiny/plain")
}

fn encoder(size: usize) -> Dinov3Encoder {
    Dinov3Encoder::load(fixture(), &Device::Cpu, DType::F32)
        .unwrap()
        .with_preprocess(Preprocess::new(size, size))
        .unwrap()
}

fn dataset(dir: &std::path::Path) -> (DatasetDescription, Vec<Episode>) {
    let desc = DatasetDescription {
        name: "frozen".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec!["grasp".into()],
        cameras: vec![CameraDescription {
            name: "wrist0".into(),
            height: S,
            width: S,
            fps: 20.0,
        }],
        meta: Default::default(),
    };
    let mut ds = Dataset::create(dir, desc.clone()).unwrap();
    for k in 0..3 {
        let len = 30 + 5 * k;
        let s = |t: usize| t as f64 / len as f64;
        let mut pair = PairRecord::new(
            Signal::from_fn(len, 20, |t, j| 0.1 + s(t) * 0.03 * j as f64),
            Signal::from_fn(len, 20, |t, _| (s(t) - 0.7).max(0.0)),
        );
        pair.arm_q = Some(Signal::from_fn(len, 7, |t, j| s(t) * 0.1 * j as f64));
        pair.arm_effort = Some(Signal::zeros(len, 7));
        pair.arm_command = pair.arm_q.clone();
        pair.hand_command = Some(Signal::from_fn(len, 20, |t, j| {
            0.1 + s(t) * 0.031 * j as f64
        }));
        let mut frames = CameraFrames::new(S, S);
        for t in (0..len).step_by(5) {
            let rgb: Vec<u8> = (0..S * S * 3)
                .map(|i| ((i * 7 + t * 13) % 255) as u8)
                .collect();
            frames.push(t, &rgb).unwrap();
        }
        let mut ep = Episode::skill_demo(
            (0..len).map(|t| t as f64 / 100.0).collect(),
            Signal::zeros(len, 20),
            Signal::zeros(len, 20),
        );
        ep.pairs = vec![pair];
        ep.cameras.insert("wrist0".into(), frames);
        ds.append(&ep).unwrap();
    }
    (desc, ds.load_all().unwrap())
}

#[test]
fn an_outer_policy_trains_on_cached_tokens_and_runs_with_its_encoder() {
    let root = std::env::temp_dir().join(format!("nestdex-act-frozen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    let (desc, eps) = dataset(&data);
    let mut enc = encoder(32);
    let (cache, _) = EmbeddingCache::build_or_load(&data, "wrist0", &mut enc).unwrap();
    assert_eq!(cache.episodes(), 3);
    let out = root.join("outer");
    let train = TrainConfig {
        steps: 8,
        batch: 4,
        warmup: 0,
        ..Preset::tiny().outer_train
    };
    let caches = [cache];
    let r = train_outer_frozen(
        &eps,
        &caches,
        &OuterTraining {
            description: &desc,
            codec: None,
            transformer: &Preset::tiny().transformer,
            horizon: 4,
            train: &train,
            device: &Device::Cpu,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    assert_eq!(r.steps, 8);
    let cfg: serde_json::Value = nestdex_nn::Checkpoint::open(&out)
        .unwrap()
        .load_json("config.json")
        .unwrap();
    assert_eq!(cfg["model"]["frozen"]["tokens"], 2, "CLS + pooled patches");

    // Without the encoder, or with another one, loading is refused with a clear message.
    let err = OuterPolicy::load(&out, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("frozen encoder"), "{err}");
    let other = Box::new(encoder(48));
    let err = OuterPolicy::load_with_encoder(&out, &Device::Cpu, other)
        .unwrap_err()
        .to_string();
    assert!(err.contains("was trained on encoder"), "{err}");

    // With it: raw frames in (any size: the encoder resizes), a finite chunk out.
    let policy = OuterPolicy::load_with_encoder(&out, &Device::Cpu, Box::new(encoder(32))).unwrap();
    let frame: Vec<u8> = (0..40 * 40 * 3).map(|i| (i % 251) as u8).collect();
    let img = ImageView::new(40, 40, &frame).unwrap();
    let state = vec![0.1; 54];
    let chunk = policy.predict_raw(&state, &[img]).unwrap();
    assert_eq!(chunk.len(), 4 * 27);
    assert!(chunk.iter().all(|v| v.is_finite()));
    // Different images give different chunks: the tokens reach the policy.
    let frame2: Vec<u8> = frame.iter().map(|v| 255 - v).collect();
    let img2 = ImageView::new(40, 40, &frame2).unwrap();
    assert_ne!(policy.predict_raw(&state, &[img2]).unwrap(), chunk);
    // The dedicated CPU path on the frozen encoder's tokens computes what candle computes.
    let reference = policy.predict_raw_reference(&state, &[img]).unwrap();
    let diff = chunk
        .iter()
        .zip(&reference)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(diff < 1e-4, "fast path differs by {diff}");

    // A cache over other episodes than the training set is refused.
    let err = train_outer_frozen(
        &eps[..2],
        &caches,
        &OuterTraining {
            description: &desc,
            codec: None,
            transformer: &Preset::tiny().transformer,
            horizon: 4,
            train: &train,
            device: &Device::Cpu,
            out: &root.join("x"),
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("covers 3 episodes"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}
