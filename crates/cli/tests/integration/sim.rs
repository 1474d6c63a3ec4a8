//! The simulator end to end through the command line: synthetic skill demos → a tiny inner
//! policy → copilot collection of the bottle grasp on `--platform sim` → an outer policy →
//! an autonomous rollout. The inner policy, trained on measured q and effort only and run closed
//! loop through the clutch executor, must hold the bottle for 5.5 s in most seeded trials.

use nestdex_data::{Dataset, EventKind};

use crate::common::run_json as nestdex;

#[test]
fn skill_demos_to_collection_to_rollout_on_the_simulator() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let p = |name: &str| root.join(name).to_str().unwrap().to_string();

    let (code, v, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "grasp",
        "--demos",
        "10",
        "--out",
        &p("demos"),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["demos"], 10, "{v}");
    let (code, v, err) = nestdex(&[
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
    assert!(
        v["final_loss"].as_f64().unwrap() < 0.3 * v["initial_loss"].as_f64().unwrap(),
        "{v}"
    );
    std::fs::write(
        root.join("skills.json"),
        r#"{"skills": [{"name": "grasp", "description": "close the hand around the object", "checkpoint": "grasp"}]}"#,
    )
    .unwrap();

    // Six seeded copilot attempts at the bottle grasp (success: lifted and held 5.5 s after
    // closure without slip, crush or drop). Measured here: 9 of 10 at seed 0; require 4 of 6.
    let (code, v, err) = nestdex(&[
        "collect",
        "--platform",
        "sim",
        "--task",
        "bottle-grasp",
        "--episodes",
        "6",
        "--skills",
        &p("skills.json"),
        "--out",
        &p("task"),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let s = &v["summary"];
    assert_eq!(s["faults"], 0, "{v}");
    let successes = s["successes"].as_u64().unwrap();
    assert!(successes >= 4, "{successes}/6 held the bottle: {v}");
    let ds = Dataset::open(root.join("task")).unwrap();
    assert_eq!(ds.len(), 6);
    let d = ds.description();
    assert_eq!(
        (d.pairs[0].hand_joints.len(), d.pairs[0].arm_joints.len()),
        (20, 7)
    );
    assert_eq!((d.cameras[0].height, d.cameras[0].width), (64, 64));
    let eps = ds.load_all().unwrap();
    let ok: Vec<_> = eps.iter().filter(|e| e.success == Some(true)).collect();
    assert_eq!(ok.len() as u64, successes);
    for ep in &ok {
        let pair = &ep.pairs[0];
        // The clutch closed the hand to the skill's end, at 20 Hz camera frames.
        assert!(ep.events.iter().any(|e| e.kind == EventKind::AtEnd));
        let frames = &ep.cameras["wrist0"];
        assert_eq!(frames.len(), ep.len().div_ceil(5));
        // Effort rose as the fingers met the bottle.
        let e = pair.hand_effort.as_slice();
        let sum = |t: usize| e[t * 20..(t + 1) * 20].iter().map(|v| v.abs()).sum::<f64>();
        assert!(sum(ep.len() - 1) > 5.0 * sum(0).max(0.02));
    }

    // The same six attempts with 1 % timeouts on every device exchange: the copilot's fault
    // policy holds and retries, so at most one success is lost, every attempt is recorded, and
    // every command recorded (what the devices were sent) is finite.
    let (code, fv, err) = nestdex(&[
        "collect",
        "--platform",
        "sim",
        "--task",
        "bottle-grasp",
        "--episodes",
        "6",
        "--skills",
        &p("skills.json"),
        "--out",
        &p("task-faulty"),
        "--inject-faults",
        "timeout=0.01",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let fs = &fv["summary"];
    assert_eq!(fs["episodes"], 6, "{fv}");
    assert!(
        fs["successes"].as_u64().unwrap() + 1 >= successes,
        "{} with faults against {successes} without: {fv}",
        fs["successes"]
    );
    assert!(fs["device_faults_met"].as_u64().unwrap() > 10, "{fv}");
    assert!(fs["held_cycles"].as_u64().unwrap() > 10, "{fv}");
    let faulty = Dataset::open(root.join("task-faulty")).unwrap();
    assert_eq!(faulty.len(), 6);
    for ep in faulty.load_all().unwrap() {
        let pair = &ep.pairs[0];
        for sig in [
            pair.hand_command.as_ref().unwrap(),
            pair.arm_command.as_ref().unwrap(),
        ] {
            assert!(sig.as_slice().iter().all(|v| v.is_finite()));
        }
    }

    // An outer policy on the successful demos, then one autonomous rollout recorded.
    let (code, _, err) = nestdex(&[
        "train-outer",
        "--dataset",
        &p("task"),
        "--out",
        &p("outer"),
        "--preset",
        "tiny",
        "--steps",
        "20",
        "--batch",
        "4",
        "--horizon",
        "8",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, v, err) = nestdex(&[
        "rollout",
        "--platform",
        "sim",
        "--task",
        "bottle-grasp",
        "--policy",
        &p("outer"),
        "--episodes",
        "1",
        "--out",
        &p("rollouts"),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["summary"]["episodes"], 1, "{v}");
    let r = Dataset::open(root.join("rollouts"))
        .unwrap()
        .episode(0)
        .unwrap();
    // How long a 10-step policy keeps the bottle up is not a property of the code; that the
    // rollout ran until the task judge decided (a label on its last step) or to the step limit
    // is.
    let last_label = r
        .events
        .iter()
        .rev()
        .find(|e| e.kind == EventKind::SuccessLabel);
    assert!(
        r.len() == 1800 || last_label.is_some_and(|e| e.step + 1 == r.len()),
        "{} steps, events {:?}",
        r.len(),
        r.events
    );
    assert_eq!(v["attempts"][0]["success"], r.success == Some(true), "{v}");
    assert!(r.len() > 10, "{} steps", r.len());
    assert!(
        r.pairs[0]
            .hand_command
            .as_ref()
            .unwrap()
            .as_slice()
            .iter()
            .all(|v| v.is_finite())
    );
    let (code, _, err) = nestdex(&[
        "collect",
        "--task",
        "juggling",
        "--skills",
        &p("skills.json"),
        "--out",
        &p("x"),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown task 'juggling'") && err.contains("bottle-grasp"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
