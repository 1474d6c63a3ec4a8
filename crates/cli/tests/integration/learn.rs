//! `nestdex dataset info`, `train-inner`, `train-hvae` and `train-outer` on small datasets.

use std::path::Path;

use nestdex_data::{
    CameraDescription, CameraFrames, Dataset, DatasetDescription, Episode, PairDescription,
    PairRecord, Signal,
};

use crate::common::run_json as nestdex;

fn task_dataset(dir: &Path) {
    let desc = DatasetDescription {
        name: "task".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec!["grasp".into()],
        cameras: vec![CameraDescription {
            name: "wrist".into(),
            height: 16,
            width: 16,
            fps: 100.0,
        }],
        meta: Default::default(),
    };
    let mut ds = Dataset::create(dir, desc).unwrap();
    for k in 0..3 {
        let len = 40 + 5 * k;
        let s = |t: usize| t as f64 / len as f64;
        let mut pair = PairRecord::new(
            Signal::from_fn(len, 20, |t, j| 0.1 + s(t) * 0.03 * j as f64),
            Signal::from_fn(len, 20, |t, _| if s(t) > 0.7 { s(t) - 0.7 } else { 0.0 }),
        );
        pair.arm_q = Some(Signal::from_fn(len, 7, |t, j| s(t) * 0.1 * j as f64));
        pair.arm_effort = Some(Signal::zeros(len, 7));
        pair.arm_command = pair.arm_q.clone();
        pair.hand_command = Some(Signal::from_fn(len, 20, |t, j| {
            0.1 + s(t) * 0.031 * j as f64
        }));
        pair.hand_command_raw = pair.hand_command.clone();
        let mut frames = CameraFrames::new(16, 16);
        for t in 0..len {
            frames
                .push(t, &vec![(t * 5 % 255) as u8; 16 * 16 * 3])
                .unwrap();
        }
        let mut ep = Episode::skill_demo(
            (0..len).map(|t| t as f64 / 100.0).collect(),
            Signal::zeros(len, 20),
            Signal::zeros(len, 20),
        );
        ep.pairs = vec![pair];
        ep.cameras.insert("wrist".into(), frames);
        ep.success = Some(k != 1);
        ds.append(&ep).unwrap();
    }
}

#[test]
fn train_everything_on_a_small_dataset() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-learn-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    task_dataset(&data);
    let d = data.to_str().unwrap();

    let (code, info, err) = nestdex(&["dataset", "info", d, "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(info["episodes"], 3, "{info}");

    let inner = root.join("inner");
    let (code, v, err) = nestdex(&[
        "train-inner",
        "--dataset",
        d,
        "--skill",
        "grasp",
        "--out",
        inner.to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "30",
        "--history",
        "4",
        "--horizon",
        "6",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["steps"], 30);
    assert!(
        v["final_loss"].as_f64().unwrap() < v["initial_loss"].as_f64().unwrap(),
        "{v}"
    );
    let ck = nestdex_nn::Checkpoint::open(&inner).unwrap();
    assert_eq!((ck.kind(), ck.step()), (Some("inner"), Some(30)));
    ck.verify().unwrap();
    // Another horizon into the same directory cannot resume it: a refused setting (exit 2),
    // the checkpoint untouched.
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        d,
        "--skill",
        "grasp",
        "--out",
        inner.to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "40",
        "--history",
        "4",
        "--horizon",
        "7",
        "--quiet",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("cannot resume") && err.contains("--fresh"),
        "{err}"
    );
    assert_eq!(
        nestdex_nn::Checkpoint::open(&inner).unwrap().step(),
        Some(30)
    );
    for f in [
        "model.safetensors",
        "config.json",
        "obs_stats.json",
        "action_stats.json",
        "optimizer.safetensors",
    ] {
        assert!(ck.path(f).unwrap().is_file(), "{f}");
    }

    // An inner checkpoint given where an outer policy is wanted is named by its kind.
    let (code, _, err) = nestdex(&[
        "rollout",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--policy",
        inner.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "a checkpoint of the wrong kind: {err}");
    assert!(err.contains("kind 'inner' is not an outer policy"), "{err}");

    let hvae = root.join("hvae");
    let (code, v, err) = nestdex(&[
        "train-hvae",
        "--dataset",
        d,
        "--out",
        hvae.to_str().unwrap(),
        "--epochs",
        "20",
        "--batch",
        "32",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    // Only the successful demonstrations (episodes 0 and 2: 40 + 50 steps) are learned from.
    assert_eq!(v["commands"], 40 + 50);
    assert_eq!(v["episodes"], 2);
    let ck = nestdex_nn::Checkpoint::open(&hvae).unwrap();
    assert_eq!(ck.kind(), Some("hvae"));
    assert!(ck.path("model.safetensors").unwrap().is_file());
    let every = root.join("hvae-all");
    let (code, v, err) = nestdex(&[
        "train-hvae",
        "--dataset",
        d,
        "--out",
        every.to_str().unwrap(),
        "--epochs",
        "2",
        "--all-episodes",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["commands"], 40 + 45 + 50);
    // The decoder variance is learned by default (it moves from its initial σ = 1) and
    // fixed at 1 with `--unit-variance`, which the checkpoint's config records.
    assert_ne!(v["decoder_std"], 1.0, "{v}");
    let unit = root.join("hvae-unit");
    let (code, u, err) = nestdex(&[
        "train-hvae",
        "--dataset",
        d,
        "--out",
        unit.to_str().unwrap(),
        "--epochs",
        "2",
        "--unit-variance",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(u["decoder_std"], 1.0);
    let cfg: serde_json::Value = nestdex_nn::Checkpoint::open(&unit)
        .unwrap()
        .load_json("config.json")
        .unwrap();
    assert_eq!(cfg["decoder_variance"], "unit");
    assert!(v["active_latents"].as_u64().unwrap() <= 10, "{v}");

    let outer = root.join("outer");
    let (code, v, err) = nestdex(&[
        "train-outer",
        "--dataset",
        d,
        "--hvae",
        hvae.to_str().unwrap(),
        "--out",
        outer.to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "10",
        "--batch",
        "4",
        "--horizon",
        "8",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["steps"], 10);
    let cfg: serde_json::Value = nestdex_nn::Checkpoint::open(&outer)
        .unwrap()
        .load_json("config.json")
        .unwrap();
    assert_eq!(cfg["hand_latent_dim"], 10);

    // Bad input: unknown skill, unknown preset, missing dataset.
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        d,
        "--skill",
        "pinch",
        "--out",
        "/tmp/x",
        "--json",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("no episode of skill 'pinch'"), "{err}");
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        d,
        "--skill",
        "grasp",
        "--out",
        "/tmp/x",
        "--preset",
        "huge",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid value 'huge'") && err.contains("possible values: paper, small, tiny"),
        "{err}"
    );
    let (code, _, err) = nestdex(&["dataset", "info", "/nonexistent/ds"]);
    assert_eq!(code, 1, "a missing dataset: {err}");
    assert!(err.contains("/nonexistent/ds"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn train_outer_on_a_frozen_dinov3_encoder() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-frozen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    task_dataset(&data);
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../vision/tests/fixtures/dinov3_tiny/plain");
    let outer = root.join("outer");
    let args = |out: &Path| {
        vec![
            "train-outer".to_string(),
            "--dataset".into(),
            data.to_str().unwrap().into(),
            "--encoder".into(),
            fixture.to_str().unwrap().into(),
            "--encoder-size".into(),
            "32".into(),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--preset".into(),
            "tiny".into(),
            "--steps".into(),
            "5".into(),
            "--batch".into(),
            "4".into(),
            "--horizon".into(),
            "6".into(),
            "--quiet".into(),
            "--json".into(),
        ]
    };
    // The cache covers every episode: training on only the successful ones is refused with a
    // way out.
    let a = args(&outer);
    let (code, _, err) = nestdex(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 2);
    assert!(
        err.contains("--all-episodes") && err.contains("2 of 3"),
        "{err}"
    );
    let mut a = args(&outer);
    a.push("--all-episodes".into());
    let (code, v, err) = nestdex(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["steps"], 5, "{v}");
    // The cache was written beside the dataset, one file for the one camera.
    let caches: Vec<_> = std::fs::read_dir(data.join("embeddings"))
        .unwrap()
        .collect();
    assert_eq!(caches.len(), 1);
    let cfg: serde_json::Value = nestdex_nn::Checkpoint::open(&outer)
        .unwrap()
        .load_json("config.json")
        .unwrap();
    assert_eq!(cfg["model"]["frozen"]["tokens"], 2);
    // A bad encoder directory is one clear error.
    let mut bad = args(&root.join("outer2"));
    bad[4] = root.join("nowhere").to_str().unwrap().into();
    bad.push("--all-episodes".into());
    let (code, _, err) = nestdex(&bad.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 1, "a missing encoder directory: {err}");
    assert!(err.contains("encoder") && err.contains("nowhere"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// `nestdex train-inner` on the small dataset, tiny preset, many steps, saving every 5.
fn long_training(data: &Path, out: &Path) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_nestdex"))
        .args(["train-inner", "--dataset"])
        .arg(data)
        .args(["--skill", "grasp", "--out"])
        .arg(out)
        .args([
            "--preset",
            "tiny",
            "--steps",
            "1000000",
            "--save-every",
            "5",
            "--history",
            "4",
            "--horizon",
            "6",
            "--quiet",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// The checkpoint in `dir` (if any) is complete and loads; returns its step.
fn complete_step(dir: &Path) -> Option<usize> {
    let ck = nestdex_nn::Checkpoint::open(dir).ok()?;
    ck.manifest()?;
    ck.verify().expect("a complete checkpoint");
    nestdex_act::InnerPolicy::load(dir, &candle_core::Device::Cpu).expect("it loads");
    ck.step()
}

#[test]
fn killed_and_interrupted_training_leaves_a_complete_checkpoint() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    task_dataset(&data);
    // kill -9 at 10 seeded times: each time the directory holds nothing, or a complete
    // checkpoint that loads.
    let mut rng = 0x5eed_u64;
    let mut steps = Vec::new();
    for k in 0..10 {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay_ms = 300 + (rng >> 33) % 2500;
        let out = root.join(format!("kill-{k}"));
        let mut child = long_training(&data, &out);
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        child.kill().unwrap();
        child.wait().unwrap();
        steps.push(complete_step(&out));
    }
    assert!(steps.iter().any(Option::is_some), "{steps:?}");

    // SIGINT: the run saves its checkpoint at the current step, prints its summary, exits 130.
    let out = root.join("int");
    let mut child = long_training(&data, &out);
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        assert!(std::time::Instant::now() < deadline, "no exit after SIGINT");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let output = child.wait_with_output().unwrap();
    assert_eq!(
        code,
        Some(130),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let step = complete_step(&out).expect("a checkpoint at the interruption");
    assert_eq!(v["steps"].as_u64(), Some(step as u64), "{v}");
    assert!(step > 0 && step < 1_000_000);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn dataset_export_lerobot_writes_a_lerobot_dataset_and_refuses_bad_rates() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-lerobot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let collection = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../lerobot/tests/fixtures/collection");
    let out = root.join("lerobot");
    let args = |fps: &str| {
        vec![
            "dataset".to_string(),
            "export-lerobot".into(),
            collection.display().to_string(),
            out.display().to_string(),
            "--fps".into(),
            fps.into(),
            "--json".into(),
        ]
    };
    let a: Vec<String> = args("50");
    let (code, v, err) = nestdex(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");
    // Two episodes of 60 steps from their first camera frame, every second step.
    assert_eq!(
        (v["episodes"].as_u64(), v["stride"].as_u64()),
        (Some(2), Some(2)),
        "{v}"
    );
    assert!(out.join("meta/info.json").is_file());
    // The output exists now: a second export is refused (status 2), and so is a rate that does
    // not divide 100 Hz.
    let (code, _, err) = nestdex(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("exists"), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
    let b: Vec<String> = args("30");
    let (code, _, err) = nestdex(&b.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("does not divide the control rate"), "{err}");
    assert!(!out.exists());
    // A dataset LeRobot itself wrote, read back with a mapping file.
    let fixtures =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../lerobot/tests/fixtures");
    let (src, mapping) = (
        fixtures.join("lerobot_written"),
        fixtures.join("lerobot_written_mapping.json"),
    );
    let back = root.join("back");
    let (s, m, b) = (
        src.to_str().unwrap(),
        mapping.to_str().unwrap(),
        back.to_str().unwrap(),
    );
    let (code, v, err) = nestdex(&["dataset", "import-lerobot", s, b, "--mapping", m, "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        (v["episodes"].as_u64(), v["steps"].as_u64()),
        (Some(2), Some(12)),
        "{v}"
    );
    let (code, info, _) = nestdex(&["dataset", "info", b, "--json"]);
    assert_eq!(code, 0);
    assert_eq!(info["episodes"], 2, "{info}");
    // The same LeRobot dataset as skill demonstrations trains an inner policy.
    let skill = root.join("skill");
    let k = skill.to_str().unwrap();
    let import = [
        "dataset",
        "import-lerobot",
        s,
        k,
        "--mapping",
        m,
        "--kind",
        "skill-demos",
    ];
    let (code, _, err) = nestdex(&import);
    assert_eq!(code, 0, "{err}");
    let policy = root.join("policy");
    let (code, v, err) = nestdex(&[
        "train-inner",
        "--dataset",
        k,
        "--skill",
        "pick",
        "--out",
        policy.to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "40",
        "--history",
        "2",
        "--horizon",
        "3",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        (v["steps"].as_u64(), v["demos"].as_u64()),
        (Some(40), Some(2)),
        "{v}"
    );
    assert!(
        v["final_loss"].as_f64().unwrap() < v["initial_loss"].as_f64().unwrap(),
        "{v}"
    );
    // --video without an ffmpeg on PATH is refused by name, nothing written.
    let video = root.join("video");
    let (code, _, err) = crate::common::run_json_env(
        &[
            "dataset",
            "export-lerobot",
            collection.to_str().unwrap(),
            video.to_str().unwrap(),
            "--video",
        ],
        &[("PATH", root.to_str().unwrap())],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("ffmpeg") && err.contains("PATH"), "{err}");
    assert!(!video.exists());
    // Without a mapping its names do not say where the hand is: refused, nothing written.
    let other = root.join("other");
    let (code, _, err) = nestdex(&["dataset", "import-lerobot", s, other.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("give a mapping file"), "{err}");
    assert!(!other.exists());
    let _ = std::fs::remove_dir_all(&root);
}
