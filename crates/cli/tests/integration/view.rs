//! `nestdex view`: text summary, PNG figures per pair, and its errors, on small datasets built
//! here.

use std::path::{Path, PathBuf};

use nestdex_data::{
    Dataset, DatasetDescription, Episode, Event, EventKind, PairDescription, PairRecord, Signal,
};

use crate::common::{run, run_json};

fn temp_root(name: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("nestdex-cli-view-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

/// A task dataset: one arm–hand pair with every signal, two skills, events; 2 episodes.
fn task_dataset(dir: &Path) {
    let desc = DatasetDescription {
        name: "pour".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec!["grasp".into(), "pour".into()],
        cameras: vec![],
        meta: Default::default(),
    };
    let mut ds = Dataset::create(dir, desc).unwrap();
    for k in 0..2 {
        let len = 60;
        let s = |t: usize| t as f64 / len as f64;
        let mut pair = PairRecord::new(
            Signal::from_fn(len, 20, |t, j| 0.1 + s(t) * 0.03 * j as f64),
            Signal::from_fn(len, 20, |t, _| (s(t) - 0.5).max(0.0)),
        );
        pair.hand_command = Some(Signal::from_fn(len, 20, |t, j| {
            0.1 + s(t) * 0.031 * j as f64
        }));
        pair.hand_command_raw = Some(Signal::from_fn(len, 20, |t, j| {
            0.1 + s(t) * 0.04 * j as f64
        }));
        pair.arm_q = Some(Signal::from_fn(len, 7, |t, j| s(t) * 0.1 * j as f64));
        pair.arm_effort = Some(Signal::zeros(len, 7));
        pair.arm_command = pair.arm_q.clone();
        pair.clutch = Some((0..len).map(|t| (t as f64 * 0.2).sin()).collect());
        // No skill for 10 steps, grasp until 35, then pour.
        let skill = |t: usize| match t {
            0..10 => -1,
            10..35 => 0,
            _ => 1,
        };
        pair.skill = Some((0..len).map(skill).collect());
        pair.exec = Some(
            (0..len)
                .map(|t| match skill(t) {
                    -1 => -1,
                    0 => (t - 10) as i64,
                    _ => (t - 35) as i64,
                })
                .collect(),
        );
        let mut ep = Episode::skill_demo(
            (0..len).map(|t| t as f64 / 100.0).collect(),
            Signal::zeros(len, 20),
            Signal::zeros(len, 20),
        );
        ep.pairs = vec![pair];
        let event = |step, kind| Event {
            step,
            pair: Some(0),
            kind,
            value: 0.0,
        };
        ep.events = vec![
            event(10, EventKind::Reselect),
            event(10, EventKind::AtStart),
            event(12, EventKind::GuardClamp),
            event(35, EventKind::Reselect),
            Event {
                step: 59,
                pair: None,
                kind: EventKind::SuccessLabel,
                value: 1.0,
            },
        ];
        ep.success = Some(k == 0);
        ep.metadata.insert("task".into(), "pour tea".into());
        ds.append(&ep).unwrap();
    }
}

/// Decodes a PNG file: (width, height).
fn png_size(path: &Path) -> (u32, u32) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    (info.width, info.height)
}

#[test]
fn a_task_episode_is_summarised_and_plotted() {
    let root = temp_root("task");
    let data = root.join("data");
    task_dataset(&data);
    let d = data.to_str().unwrap();

    // Text summary without --png.
    let (code, text, err) = run(&["view", d, "--episode", "1"]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("episode 1 of"), "{text}");
    assert!(text.contains("2 episodes"), "{text}");
    assert!(text.contains("60 steps, 0.59 s, failure"), "{text}");
    assert!(text.contains("task: pour tea"), "{text}");
    assert!(
        text.contains("events: 5 (at_start 1, guard_clamp 1, reselect 2, success_label 1)"),
        "{text}"
    );
    assert!(text.contains("skills used: grasp, pour"), "{text}");
    assert!(!text.contains("wrote"), "{text}");

    // DIR:N with --png: one figure for the one pair.
    let out = root.join("figures");
    let source = format!("{d}:0");
    let (code, v, err) = run_json(&["view", &source, "--png", out.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["episode"], 0, "{v}");
    assert_eq!(v["episodes"], 2, "{v}");
    assert_eq!(v["steps"], 60, "{v}");
    assert_eq!(v["success"], true, "{v}");
    assert_eq!(v["events"], 5, "{v}");
    assert_eq!(v["event_kinds"]["reselect"], 2, "{v}");
    assert_eq!(v["skills"], serde_json::json!(["grasp", "pour"]), "{v}");
    let signals = v["pairs"][0]["signals"].as_array().unwrap();
    assert_eq!(signals.len(), 10, "{v}"); // all but arm_command_raw
    let files = v["files"].as_array().unwrap();
    assert_eq!(files.len(), 1, "{v}");
    let f = &files[0];
    let path = PathBuf::from(f["path"].as_str().unwrap());
    assert_eq!(path, out.join("episode0_pair0.png"));
    assert_eq!(
        png_size(&path),
        (
            f["width"].as_u64().unwrap() as u32,
            f["height"].as_u64().unwrap() as u32
        )
    );
    assert_eq!(f["width"], 1400);
    // q, command sent, command before the guards, effort, arm q, arm command, clutch, r.
    let panels = f["panels"].as_array().unwrap();
    assert_eq!(panels.len(), 8, "{f}");
    assert!(
        panels
            .iter()
            .any(|p| p.as_str().unwrap().contains("clutch"))
    );
    assert!(
        panels
            .iter()
            .any(|p| p.as_str().unwrap().starts_with("execution index"))
    );

    // The same with text output names the file.
    let (code, text, err) = run(&["view", d, "--png", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        text.contains("wrote ") && text.contains("episode0_pair0.png"),
        "{text}"
    );
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn a_skill_demo_has_only_positions_and_efforts() {
    let root = temp_root("demo");
    let data = root.join("demos");
    let joints: Vec<String> = (0..3).map(|j| format!("j{j}")).collect();
    let desc = DatasetDescription::skill_demos("grasp-demos", 100.0, "right", joints, vec![]);
    let mut ds = Dataset::create(&data, desc).unwrap();
    let time: Vec<f64> = (0..20).map(|t| t as f64 * 0.01).collect();
    let q = Signal::from_fn(20, 3, |t, j| 0.05 * t as f64 + j as f64);
    let effort = Signal::from_fn(20, 3, |t, _| 0.1 * t as f64);
    let mut demo = Episode::skill_demo(time, q, effort);
    demo.metadata.insert("skill".into(), "grasp".into());
    ds.append(&demo).unwrap();

    let out = root.join("png");
    let (code, v, err) = run_json(&[
        "view",
        data.to_str().unwrap(),
        "--png",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["success"], serde_json::Value::Null, "{v}");
    assert_eq!(v["skills"], serde_json::json!(["grasp"]), "{v}");
    assert_eq!(
        v["pairs"][0]["signals"],
        serde_json::json!(["hand_q", "hand_effort"])
    );
    let f = &v["files"][0];
    assert_eq!(f["panels"].as_array().unwrap().len(), 2, "{f}");
    let (w, h) = png_size(&out.join("episode0_pair0.png"));
    assert_eq!(w as u64, f["width"].as_u64().unwrap());
    assert_eq!(h as u64, f["height"].as_u64().unwrap());
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn bad_input_is_a_one_line_error() {
    let root = temp_root("bad");
    let data = root.join("data");
    task_dataset(&data);
    let d = data.to_str().unwrap();

    let (code, _, err) = run(&["view", d, "--episode", "7"]);
    assert_eq!(code, 2);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("episode 7 is out of range") && err.contains("has 2 episodes (0 to 1)"),
        "{err}"
    );
    let (code, _, err) = run(&["view", &format!("{d}:2")]);
    assert_eq!(code, 2);
    assert!(err.contains("episode 2 is out of range"), "{err}");
    let (code, _, err) = run(&["view", &format!("{d}:1"), "--episode", "0"]);
    assert_eq!(code, 2);
    assert!(err.contains("--episode"), "{err}");

    let missing = root.join("nothing-here");
    let (code, _, err) = run(&["view", missing.to_str().unwrap()]);
    assert_eq!(code, 1, "a missing dataset: {err}");
    assert!(
        err.contains("no dataset directory") && err.contains("nothing-here"),
        "{err}"
    );

    // An output "directory" that is a file.
    let blocker = root.join("blocker");
    std::fs::write(&blocker, b"not a directory").unwrap();
    let (code, _, err) = run(&["view", d, "--png", blocker.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("cannot create output directory") && err.contains("blocker"),
        "{err}"
    );

    // Without the `rerun` feature, --rrd says how to get it (with it, it writes the file).
    let rrd = root.join("ep.rrd");
    let (code, _, err) = run(&["view", d, "--rrd", rrd.to_str().unwrap()]);
    if cfg!(feature = "rerun") {
        assert_eq!(code, 0, "{err}");
        assert!(std::fs::metadata(&rrd).unwrap().len() > 1000);
    } else {
        assert_eq!(code, 2);
        assert!(
            err.contains("--features rerun") && err.contains("ep.rrd"),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&root).ok();
}
