//! `--platform mujoco`: the simulator's tasks on MuJoCo physics through the command line (a build
//! with `--features mujoco`), and a clear refusal in a build without it.

use crate::common::run_json as nestdex;

#[cfg(not(feature = "mujoco"))]
#[test]
fn a_build_without_mujoco_refuses_the_platform_and_says_how_to_get_it() {
    let out = std::env::temp_dir().join(format!("nestdex-cli-nomj-{}", std::process::id()));
    let (code, _, err) = nestdex(&[
        "collect",
        "--platform",
        "mujoco",
        "--task",
        "bottle-grasp",
        "--skills",
        "none.json",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--features mujoco"), "{err}");
    assert!(!out.exists(), "nothing is written");
}

#[cfg(feature = "mujoco")]
#[test]
fn skill_demos_to_a_copilot_collection_on_mujoco() {
    use nestdex_data::Dataset;
    let root = std::env::temp_dir().join(format!("nestdex-cli-mujoco-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let p = |name: &str| root.join(name).to_str().unwrap().to_string();
    // Grasp demonstrations recorded on MuJoCo (the thumb-post technique, on the bottle), the
    // quick pipeline's sizes: 10 demos, a tiny inner policy trained 400 steps at h = H = 10.
    let (code, _, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "grasp",
        "--platform",
        "mujoco",
        "--objects",
        "bottle",
        "--demos",
        "10",
        "--out",
        &p("demos"),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let demos = Dataset::open(root.join("demos")).unwrap();
    let generator = &demos.description().meta["generator"];
    assert_eq!(generator["simulator"], "mujoco");
    assert_eq!(generator["technique"], "thumb_post");
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        &p("demos"),
        "--skill",
        "grasp",
        "--out",
        &p("grasp"),
        "--preset",
        "tiny",
        "--steps",
        "400",
        "--history",
        "10",
        "--horizon",
        "10",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    std::fs::write(
        root.join("skills.json"),
        r#"{"skills": [{"name": "grasp", "description": "close the hand around the object", "checkpoint": "grasp"}]}"#,
    )
    .unwrap();
    let (code, v, err) = nestdex(&[
        "collect",
        "--platform",
        "mujoco",
        "--task",
        "bottle-grasp",
        "--episodes",
        "4",
        "--skills",
        &p("skills.json"),
        "--out",
        &p("task"),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["summary"]["faults"], 0, "{v}");
    let ds = Dataset::open(root.join("task")).unwrap();
    assert_eq!(ds.len(), 4);
    assert_eq!(ds.description().name, "mujoco-bottle-grasp");
    let eps = ds.load_all().unwrap();
    for ep in &eps {
        // Every attempt judged from MuJoCo's state, its wrist frames recorded, its hand's
        // efforts MuJoCo's actuator forces (they rise when the fingers meet the bottle).
        assert!(ep.success.is_some());
        assert_eq!(ep.cameras["wrist0"].len(), ep.len().div_ceil(5));
        let e = ep.pairs[0].hand_effort.as_slice();
        assert!(e.iter().all(|v| v.is_finite()));
        assert!(e.iter().any(|v| v.abs() > 0.01));
    }
    eprintln!("MuJoCo collection: {}", v["summary"]);
    // The grasps succeed on MuJoCo physics: the bottle at least 5 cm above where it stood
    // for at least 1 s (measured in MuJoCo's state, the episode's `up_5cm_s`) in at least two
    // of the four attempts, and the task's own judge (held 5.5 s, no slip) agrees.
    let up: Vec<f64> = eps
        .iter()
        .map(|ep| ep.metadata["up_5cm_s"].parse().unwrap())
        .collect();
    eprintln!("seconds ≥ 5 cm up per attempt: {up:?}");
    assert!(up.iter().filter(|s| **s >= 1.0).count() >= 2, "{up:?}");
    assert!(v["summary"]["successes"].as_u64().unwrap() >= 2, "{v}");
}

#[cfg(feature = "mujoco")]
#[test]
fn the_quick_pipeline_runs_on_mujoco_and_its_grasps_succeed_on_mujoco_physics() {
    use nestdex_data::Dataset;
    use serde_json::Value;
    let root = std::env::temp_dir().join(format!("nestdex-cli-mjpipe-{}", std::process::id()));
    let sim_root =
        std::env::temp_dir().join(format!("nestdex-cli-mjpipe-sim-{}", std::process::id()));
    for d in [&root, &sim_root] {
        let _ = std::fs::remove_dir_all(d);
    }
    let (out, sim_out) = (
        root.to_str().unwrap().to_string(),
        sim_root.to_str().unwrap().to_string(),
    );
    // The same plan on the embedded simulator first, for the report's side-by-side section.
    let (code, _, err) = nestdex(&[
        "pipeline", "--quick", "--out", &sim_out, "--quiet", "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let t0 = std::time::Instant::now();
    let (code, v, err) = nestdex(&[
        "pipeline",
        "--platform",
        "mujoco",
        "--quick",
        "--out",
        &out,
        "--beside",
        &sim_out,
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    eprintln!("MuJoCo quick pipeline: {:.0} s", t0.elapsed().as_secs_f64());
    assert_eq!(v["plan"]["platform"], "mujoco", "{v}");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("results.json")).unwrap()).unwrap();
    let stage = |name: &str| &r["stages"][name]["output"];
    // The demonstrations were recorded on MuJoCo, on the upright objects.
    let demos = Dataset::open(root.join("datasets/skill-demos/grasp")).unwrap();
    assert_eq!(demos.description().meta["generator"]["simulator"], "mujoco");
    assert_eq!(
        demos.description().meta["generator"]["technique"],
        "thumb_post"
    );
    // The grasps succeed on MuJoCo physics: in the copilot collection (fixed seeds), at least
    // two attempts with the bottle at least 5 cm above where it stood for at least 1 s,
    // measured in MuJoCo's state, and the task's judge counts them successes.
    let ds = Dataset::open(root.join("datasets/bottle-grasp/copilot")).unwrap();
    assert_eq!(ds.description().name, "mujoco-bottle-grasp");
    let up: Vec<f64> = ds
        .load_all()
        .unwrap()
        .iter()
        .map(|ep| ep.metadata["up_5cm_s"].parse().unwrap())
        .collect();
    eprintln!("copilot collection, seconds ≥ 5 cm up per attempt: {up:?}");
    assert!(up.iter().filter(|s| **s >= 1.0).count() >= 2, "{up:?}");
    let collect = &stage("collect-bottle-grasp")["summary"];
    assert!(collect["successes"].as_u64().unwrap() >= 2, "{collect}");
    // Every stage ran on MuJoCo: the collections and rollouts name it; Q4 ran its trials and Q5
    // its grasp bench there; the report says where the numbers come from.
    for (dir, name) in [
        ("datasets/bottle-grasp/baseline", "mujoco-bottle-grasp"),
        ("datasets/bottle-grasp/held-out", "mujoco-bottle-grasp"),
        ("rollouts/bottle-grasp/copilot", "mujoco-bottle-grasp"),
    ] {
        assert_eq!(
            Dataset::open(root.join(dir)).unwrap().description().name,
            name,
            "{dir}"
        );
    }
    assert!(r["q4"].is_object(), "{}", r["q4"]);
    assert!(r["q5"].is_object(), "{}", r["q5"]);
    let report = std::fs::read_to_string(root.join("report.md")).unwrap();
    assert!(
        report.contains("MuJoCo physics") && report.contains("## Q5: contact adaptation"),
        "{report}"
    );
    // Q4 and Q5 beside the embedded simulator's run: each finding carries both runs' own
    // numbers.
    let sim: Value =
        serde_json::from_str(&std::fs::read_to_string(sim_root.join("results.json")).unwrap())
            .unwrap();
    let beside = &r["platforms"];
    assert_eq!(beside["findings"].as_array().unwrap().len(), 9, "{beside}");
    let q5 = beside["findings"].as_array().unwrap().last().unwrap();
    for (run, value) in [(&sim, &q5["sim_value"]), (&r, &q5["mujoco_value"])] {
        let floor = &run["q5"]["noise_floor"];
        assert_eq!(
            value.as_str().unwrap(),
            format!(
                "{:.3} vs {:.3} rad",
                floor["between_min_rad"].as_f64().unwrap(),
                floor["within_max_rad"].as_f64().unwrap()
            )
        );
    }
    let temporal =
        |run: &Value| run["q4"]["comparison"]["conditions"]["temporal"]["successes"].clone();
    assert_eq!(
        beside["q4"]["sim"]["conditions"]["temporal"]["successes"],
        temporal(&sim)
    );
    assert_eq!(
        beside["q4"]["mujoco"]["conditions"]["temporal"]["successes"],
        temporal(&r)
    );
    assert!(
        report.contains("## Q4 and Q5 on both platforms"),
        "{report}"
    );
    for d in [&root, &sim_root] {
        let _ = std::fs::remove_dir_all(d);
    }
}
