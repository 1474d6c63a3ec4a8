//! `nestdex skill-demos`: synthetic hand-skill demonstrations written as a dataset, read back
//! and checked; bad arguments are one-line errors with exit status 2.

use std::path::PathBuf;

use nestdex_data::Dataset;
use nestdex_kinematics::robots;

use crate::common::run_json as nestdex;

fn root(name: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("nestdex-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

#[test]
fn skill_demos_writes_a_grasp_dataset_of_measured_positions_and_efforts() {
    let root = root("skill-demos");
    let out = root.join("grasp");
    let o = out.to_str().unwrap();
    let (code, v, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "grasp",
        "--objects",
        "bottle,cup,scallion,radish",
        "--demos",
        "4",
        "--seed",
        "3",
        "--out",
        o,
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["demos"], 4);
    assert_eq!(v["skill"], "grasp");
    assert_eq!(v["out"], o);
    // The default simulated person reacts to contact after 150–250 ms: the paper cup (demo 3
    // of the four objects in turn) does not survive the overshoot (docs/simulator.md).
    assert_eq!(v["crushed"], 1, "{v}");
    assert_eq!(v["objects"].as_array().unwrap().len(), 4);
    let mean = v["mean_length"].as_f64().unwrap();
    assert!((230.0..=340.0).contains(&mean), "{v}");

    let ds = Dataset::open(&out).unwrap();
    let d = ds.description();
    let hand = robots::hand();
    let names: Vec<String> = hand.dof_names().map(str::to_string).collect();
    assert_eq!(d.control_rate_hz, 100.0);
    assert_eq!(d.pairs.len(), 1);
    assert_eq!(d.pairs[0].name, "right");
    assert_eq!(d.pairs[0].hand_joints, names);
    assert!(d.pairs[0].arm_joints.is_empty());
    assert_eq!(d.skills, vec!["grasp".to_string()]);
    assert!(d.cameras.is_empty());
    assert_eq!(ds.len(), 4);

    let (lo, hi) = (hand.lower_limits(), hand.upper_limits());
    let mut total = 0;
    for (i, (ep, object)) in ds
        .load_all()
        .unwrap()
        .iter()
        .zip(["bottle", "cup", "scallion", "radish"])
        .enumerate()
    {
        assert_eq!(ep.metadata.get("skill").map(String::as_str), Some("grasp"));
        assert_eq!(ep.metadata.get("object").map(String::as_str), Some(object));
        let t = ep.len();
        total += t;
        assert!((230..=340).contains(&t), "episode {i}: {t} steps");
        assert_eq!(ep.pairs.len(), 1);
        let p = &ep.pairs[0];
        assert_eq!(p.hand_q.shape(), [t, 20]);
        assert_eq!(p.hand_effort.shape(), [t, 20]);
        assert!(p.arm_q.is_none() && p.hand_command.is_none());
        for (k, time) in ep.time.iter().enumerate() {
            assert_eq!(*time, k as f64 / 100.0);
        }
        for row in p.hand_q.iter_rows() {
            for (j, q) in row.iter().enumerate() {
                assert!(
                    q.is_finite() && *q >= lo[j] && *q <= hi[j],
                    "{i}: joint {j} = {q}"
                );
            }
        }
        assert!(p.hand_effort.as_slice().iter().all(|e| e.is_finite()));
        // The hand closed on the object: effort well above free motion at the end (a crushed
        // cup no longer resists).
        let effort = |r: usize| p.hand_effort.row(r).iter().map(|e| e.abs()).sum::<f64>();
        let crushed = ep.metadata.get("crushed").map(String::as_str) == Some("true");
        assert_eq!(crushed, object == "cup", "{i} ({object})");
        if !crushed {
            assert!(effort(t - 1) > 2.0 * effort(2), "{i} ({object})");
        }
    }
    assert!((total as f64 / 4.0 - mean).abs() < 1e-9);

    // The same --out again: refused, the dataset is left as it was.
    let (code, _, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "grasp",
        "--demos",
        "1",
        "--out",
        o,
        "--quiet",
    ]);
    assert_eq!(code, 1, "a failure while running: {err}");
    assert!(
        err.starts_with("error:") && err.contains("already exists"),
        "{err}"
    );
    assert_eq!(Dataset::open(&out).unwrap().len(), 4);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn unknown_objects_and_skills_are_one_line_errors() {
    let root = root("skill-demos-bad");
    let out = root.join("x");
    let o = out.to_str().unwrap();
    let (code, _, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "grasp",
        "--objects",
        "bottle,teapot",
        "--out",
        o,
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown object 'teapot'"), "{err}");
    assert!(err.contains("scallion, bottle, radish, cup"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.exists(), "nothing is written for bad arguments");

    let (code, _, err) = nestdex(&["skill-demos", "--skill", "pour", "--out", o]);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid value 'pour'") && err.contains("possible values: grasp, pinch"),
        "{err}"
    );
    let (code, _, err) = nestdex(&[
        "skill-demos",
        "--skill",
        "pinch",
        "--demos",
        "0",
        "--out",
        o,
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--demos"), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&root);
}
