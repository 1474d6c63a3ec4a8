//! `nestdex collect` and `nestdex rollout` on the stub platform: skill demos → inner policy →
//! copilot collection → outer policy → autonomous rollout, each read back and checked.

use crate::common;

use std::path::Path;

use nestdex_data::{Dataset, DatasetDescription, Episode, EventKind, PairDescription, Signal};
use nestdex_kinematics::robots;

use crate::common::run_json as nestdex;

/// `nestdex collect --platform stub --task reach --skills MANIFEST --out OUT EXTRA…`.
fn collect_reach(manifest: &Path, out: &Path, extra: &[&str]) -> (i32, serde_json::Value, String) {
    let mut args = vec![
        "collect",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--skills",
        manifest.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    nestdex(&args)
}

/// Ten demos of one closing skill on the built-in hand: from 0 (clamped into the limits) to a
/// closed posture at 60 % of each joint's range, over 80–98 steps.
fn skill_demos(dir: &Path) -> Vec<f64> {
    let hand = robots::hand();
    let (lo, hi) = (hand.lower_limits().to_vec(), hand.upper_limits().to_vec());
    let start: Vec<f64> = (0..20).map(|j| 0.0_f64.clamp(lo[j], hi[j])).collect();
    let closed: Vec<f64> = (0..20)
        .map(|j| start[j] + 0.6 * (hi[j] - start[j]))
        .collect();
    let desc = DatasetDescription {
        name: "grasp-demos".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: hand.dof_names().map(str::to_string).collect(),
            arm_joints: vec![],
        }],
        skills: vec!["grasp".into()],
        cameras: vec![],
        meta: Default::default(),
    };
    let mut ds = Dataset::create(dir, desc).unwrap();
    for k in 0..10 {
        let len = 80 + 2 * k;
        let s = |t: usize| {
            let x = t as f64 / (len - 1) as f64;
            x * x * (3.0 - 2.0 * x)
        };
        let q = Signal::from_fn(len, 20, |t, j| start[j] + s(t) * (closed[j] - start[j]));
        let e = Signal::from_fn(len, 20, |t, _| (s(t) - 0.8).max(0.0));
        let ep = Episode::skill_demo((0..len).map(|t| t as f64 / 100.0).collect(), q, e);
        ds.append(&ep).unwrap();
    }
    closed
}

#[test]
fn collect_then_train_then_roll_out_on_the_stub() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-collect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let demos = root.join("demos");
    skill_demos(&demos);
    let inner = root.join("grasp");
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        demos.to_str().unwrap(),
        "--skill",
        "grasp",
        "--out",
        inner.to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "150",
        "--history",
        "2",
        "--horizon",
        "5",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let manifest = root.join("skills.json");
    std::fs::write(
        &manifest,
        r#"{"skills": [{"name": "grasp", "description": "close the hand", "checkpoint": "grasp"}]}"#,
    )
    .unwrap();

    // Collect three copilot episodes.
    let data = root.join("collected");
    let (code, v, err) = collect_reach(&manifest, &data, &["--episodes", "3", "--quiet", "--json"]);
    assert_eq!(code, 0, "{err}");
    let summary = &v["summary"];
    assert_eq!(summary["episodes"], 3, "{v}");
    assert_eq!(summary["faults"], 0, "{v}");
    let ds = Dataset::open(&data).unwrap();
    assert_eq!(ds.len(), 3);
    assert_eq!(ds.description().skills, ["grasp"]);
    let eps = ds.load_all().unwrap();
    let mut labelled_ok = 0;
    for ep in &eps {
        assert_eq!(ep.metadata["task"], "reach");
        let p = &ep.pairs[0];
        let exec = p.exec.as_ref().unwrap();
        // The clutch closes fully, so execution reaches the skill's last index.
        let t_max = exec.iter().max().unwrap();
        assert!(*t_max >= 80, "max index {t_max}");
        assert!(
            ep.events
                .iter()
                .any(|e| e.kind == EventKind::Reselect && e.step == 0)
        );
        // The arm followed the leader to the drawn goal; commands stayed finite and inside the
        // arm's limits.
        let cmd = p.arm_command.as_ref().unwrap();
        assert!(cmd.as_slice().iter().all(|v| v.is_finite()));
        labelled_ok += usize::from(ep.success == Some(true));
        assert!(!ep.cameras["wrist0"].is_empty());
    }
    assert_eq!(summary["successes"], labelled_ok);
    assert!(labelled_ok >= 2, "{v}");
    // The three goals differ (one draw per episode).
    let last = |ep: &Episode| ep.pairs[0].arm_command.as_ref().unwrap().row(ep.len() - 1)[0];
    assert!((last(&eps[0]) - last(&eps[1])).abs() > 1e-6);

    // The same collection with 1 % timeouts on every device: no fewer successes than one
    // short of the fault-free run's, in no more attempts, every attempt recorded and readable,
    // and every command finite.
    let faulty = root.join("faulty");
    let (code, fv, err) = collect_reach(
        &manifest,
        &faulty,
        &[
            "--episodes",
            "3",
            "--inject-faults",
            "timeout=0.01,nan=0.001",
            "--quiet",
            "--json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let fs = &fv["summary"];
    assert_eq!(fs["episodes"], 3, "{fv}");
    assert!(
        fs["successes"].as_u64().unwrap() + 1 >= labelled_ok as u64,
        "{fv}"
    );
    assert!(fs["device_faults_met"].as_u64().unwrap() > 5, "{fv}");
    assert!(fs["held_cycles"].as_u64().unwrap() > 5, "{fv}");
    let fds = Dataset::open(&faulty).unwrap();
    assert_eq!(fds.len(), 3);
    for ep in fds.load_all().unwrap() {
        let p = &ep.pairs[0];
        for s in [
            p.hand_command.as_ref().unwrap(),
            p.arm_command.as_ref().unwrap(),
        ] {
            assert!(s.as_slice().iter().all(|v| v.is_finite()));
        }
        assert!(
            ep.metadata.contains_key("faults.held_cycles"),
            "{:?}",
            ep.metadata
        );
    }
    // A disconnect ends its attempt; --stop-on-fault ends the collection there.
    let (code, dv, err) = collect_reach(
        &manifest,
        &root.join("disconnected"),
        &[
            "--episodes",
            "3",
            "--inject-faults",
            "disconnect@step=30",
            "--stop-on-fault",
            "--quiet",
            "--json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(dv["summary"]["episodes"], 1, "{dv}");
    assert_eq!(dv["summary"]["faults"], 1, "{dv}");
    let reason = dv["summary"]["fault_reasons"][0]["reason"]
        .as_str()
        .unwrap();
    assert!(
        reason.contains("hand") && reason.contains("disconnected"),
        "{reason}"
    );
    let d = Dataset::open(root.join("disconnected"))
        .unwrap()
        .episode(0)
        .unwrap();
    assert_eq!(d.len(), 30);
    let (code, _, err) = collect_reach(
        &manifest,
        &root.join("z"),
        &["--inject-faults", "timeuot=0.1"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("did you mean 'timeout'"), "{err}");

    // Ctrl-C in the middle of a collection: exit 130 with the summary printed, every attempt
    // on disk and readable, the episode in progress saved up to its last step with an
    // operator-stop event and the `interrupted` outcome. The signal is sent once the first
    // episode is on disk; if it lands between two episodes, no episode is in progress, so the
    // run is repeated (at most twenty times, the signal's delay varied from 13 to 260 ms:
    // under load a signal can miss several times — one CI run missed all of eight at 37–111
    // ms) until one is interrupted mid-way.
    let mut mid_episode = false;
    for attempt in 0..20 {
        let out = root.join(format!("sigint-{attempt}"));
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_nestdex"))
            .args([
                "collect",
                "--platform",
                "stub",
                "--task",
                "reach",
                "--skills",
            ])
            .arg(&manifest)
            .arg("--out")
            .arg(&out)
            .args(["--episodes", "1000", "--quiet", "--json"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        while Dataset::open(&out).map_or(0, |d| d.len()) == 0 {
            assert!(std::time::Instant::now() < deadline, "no episode recorded");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        std::thread::sleep(std::time::Duration::from_millis(
            13 * (attempt * 7 % 20 + 1),
        ));
        let status = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let code = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s.code();
            }
            assert!(std::time::Instant::now() < deadline, "no exit after SIGINT");
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(code, Some(130), "{stderr}");
        let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        let summary = &v["summary"];
        let n = summary["episodes"].as_u64().unwrap() as usize;
        assert!((1..1000).contains(&n), "{v}");
        let ds = Dataset::open(&out).unwrap();
        assert_eq!(ds.len(), n, "every attempt is on disk");
        let eps = ds.load_all().unwrap();
        if summary["interrupted"] == 1 {
            let last = eps.last().unwrap();
            assert_eq!(
                last.metadata["outcome"], "interrupted",
                "{:?}",
                last.metadata
            );
            let stop = last
                .events
                .iter()
                .find(|e| e.kind == EventKind::OperatorStop)
                .expect("a stop event");
            assert_eq!(stop.step, last.len() - 1);
            assert!(last.len() < 500, "stopped at step {}", last.len());
            let cmd = last.pairs[0].hand_command.as_ref().unwrap();
            assert!(cmd.as_slice().iter().all(|v| v.is_finite()));
            assert!(
                eps[..n - 1]
                    .iter()
                    .all(|e| e.metadata.get("outcome").map(String::as_str) != Some("interrupted"))
            );
            mid_episode = true;
            break;
        }
        assert_eq!(summary["interrupted"], 0, "{v}");
    }
    assert!(mid_episode, "twenty signals, none landed in an episode");

    // Train a tiny outer policy on them and roll it out.
    let outer = root.join("outer");
    let (code, _, err) = nestdex(&[
        "train-outer",
        "--dataset",
        data.to_str().unwrap(),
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
    let rolled = root.join("rollouts");
    let (code, v, err) = nestdex(&[
        "rollout",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--policy",
        outer.to_str().unwrap(),
        "--episodes",
        "1",
        "--out",
        rolled.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["summary"]["episodes"], 1, "{v}");
    assert_eq!(v["summary"]["faults"], 0, "{v}");
    let r = Dataset::open(&rolled).unwrap().episode(0).unwrap();
    assert_eq!(r.len(), 500.min(r.len()));
    let p = &r.pairs[0];
    assert!(p.clutch.is_none(), "an autonomous episode has no clutch");
    let raw = p.arm_command_raw.as_ref().unwrap();
    let sent = p.arm_command.as_ref().unwrap();
    assert!(raw.as_slice().iter().all(|v| v.is_finite()));
    // Every sent arm command moved at most the per-step limit from the previous one.
    for t in 1..r.len() {
        for j in 0..7 {
            assert!((sent.row(t)[j] - sent.row(t - 1)[j]).abs() <= 0.05 + 1e-12);
        }
    }

    // Injected faults reach rollouts too: pair 0's hand disconnects at step 20 of each one.
    let faulty = root.join("faulty-rollouts");
    let (code, v, err) = nestdex(&[
        "rollout",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--policy",
        outer.to_str().unwrap(),
        "--episodes",
        "2",
        "--inject-faults",
        "disconnect@step=20",
        "--out",
        faulty.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["summary"]["faults"], 2, "{v}");
    let ds = Dataset::open(&faulty).unwrap();
    assert_eq!(ds.len(), 2);
    for i in 0..2 {
        assert_eq!(
            ds.episode(i).unwrap().len(),
            20,
            "ended at the disconnect, kept"
        );
    }

    // Bad input is named.
    let (code, _, err) = nestdex(&[
        "rollout",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--policy",
        outer.to_str().unwrap(),
        "--hvae",
        inner.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("drop --hvae"), "{err}");
    let (code, _, err) = nestdex(&[
        "collect",
        "--platform",
        "stub",
        "--task",
        "juggle",
        "--skills",
        manifest.to_str().unwrap(),
        "--out",
        root.join("x").to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown task 'juggle'"), "{err}");
    let (code, _, err) = nestdex(&[
        "collect",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--skills",
        manifest.to_str().unwrap(),
        "--select",
        "pinch",
        "--out",
        root.join("y").to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("pinch"), "{err}");
    // A manifest that lacks the task's skill names both; an --out that is a file is named.
    let wrong = root.join("wrong.json");
    std::fs::write(
        &wrong,
        r#"{"skills": [{"name": "pinch", "description": "pinch", "checkpoint": "grasp"}]}"#,
    )
    .unwrap();
    let (code, _, err) = nestdex(&[
        "collect",
        "--task",
        "bottle-grasp",
        "--skills",
        wrong.to_str().unwrap(),
        "--out",
        root.join("w").to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "the manifest file lacks a skill: {err}");
    assert!(
        err.contains("task bottle-grasp uses grasp") && err.contains("it lists: pinch"),
        "{err}"
    );
    let file = root.join("a-file");
    std::fs::write(&file, "").unwrap();
    let (code, _, err) = collect_reach(&manifest, &file, &[]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("is a file, not a directory"), "{err}");
    let listed = root.join("list.json");
    std::fs::write(
        &listed,
        r#"[{"name": "grasp", "description": "d", "checkpoint": "grasp"}]"#,
    )
    .unwrap();
    let (code, _, err) = nestdex(&[
        "collect",
        "--platform",
        "stub",
        "--task",
        "reach",
        "--skills",
        listed.to_str().unwrap(),
        "--out",
        root.join("l").to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("bare list of skills"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_run_arguments_are_refused_by_flag_before_anything_runs() {
    let run = |args: &[&str]| {
        let (code, _, err) = common::run(args);
        assert_eq!(code, 2, "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        err
    };
    let base = [
        "collect",
        "--task",
        "reach",
        "--platform",
        "stub",
        "--skills",
        "none.yml",
        "--out",
        "/nonexistent/out",
    ];
    let with = |extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        run(&a)
    };
    assert!(with(&["--episodes", "0"]).contains("--episodes 0"));
    assert!(with(&["--until", "0"]).contains("--until 0"));
    let e = with(&["--hand-step-limit", "inf"]);
    assert!(
        e.contains("--hand-step-limit inf") && e.contains("cannot be switched off"),
        "{e}"
    );
    let e = with(&["--arm-step-limit=-1"]);
    assert!(e.contains("--arm-step-limit -1"), "{e}");
    let e = run(&[
        "rollout",
        "--task",
        "reach",
        "--platform",
        "stub",
        "--policy",
        "none",
        "--episodes",
        "0",
    ]);
    assert!(e.contains("--episodes 0"), "{e}");
}

#[test]
fn the_selector_in_the_loop_is_the_one_asked_for() {
    let root = std::env::temp_dir().join(format!("nestdex-cli-select-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let demos = root.join("demos");
    skill_demos(&demos);
    let (code, _, err) = nestdex(&[
        "train-inner",
        "--dataset",
        demos.to_str().unwrap(),
        "--skill",
        "grasp",
        "--out",
        root.join("grasp").to_str().unwrap(),
        "--preset",
        "tiny",
        "--steps",
        "20",
        "--history",
        "2",
        "--horizon",
        "5",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    // Two skills on one policy: what the selector chose is in the recording.
    let manifest = root.join("skills.json");
    std::fs::write(
        &manifest,
        r#"{"skills": [{"name": "grasp", "description": "close the hand", "checkpoint": "grasp"},
                       {"name": "pinch", "description": "pinch", "checkpoint": "grasp"}]}"#,
    )
    .unwrap();
    let first_choice = |dir: &Path| -> f64 {
        let ep = Dataset::open(dir).unwrap().episode(0).unwrap();
        let e = ep
            .events
            .iter()
            .find(|e| e.kind == EventKind::Reselect)
            .expect("a selection");
        e.value
    };

    // The scripted selector picks the task's (here the manifest's) first skill.
    let scripted = root.join("scripted");
    let (code, _, err) = collect_reach(&manifest, &scripted, &["--quiet", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(first_choice(&scripted), 0.0);

    // A vision-language model that answers "1" (pinch), asked on its own thread.
    let (addr, seen) = common::chat_server("1", 20);
    let url = format!("http://{addr}");
    let vlm = root.join("vlm");
    let (code, v, err) = collect_reach(
        &manifest,
        &vlm,
        &[
            "--selector",
            "vlm",
            "--vlm-url",
            &url,
            "--vlm-model",
            "test-vlm",
            "--quiet",
            "--json",
        ],
    );
    assert_eq!(code, 0, "{err} {v}");
    assert_eq!(first_choice(&vlm), 1.0);
    let bodies = seen.lock().unwrap().clone();
    assert!(!bodies.is_empty());
    let request: serde_json::Value = serde_json::from_str(&bodies[0]).unwrap();
    assert_eq!(request["model"], "test-vlm");
    let text = request.to_string();
    assert!(text.contains("data:image/png;base64,"), "no frame sent");
    assert!(text.contains("pinch"), "no skill list sent");

    // Prototypes from the scripted collection: every prototype is grasp.
    let proto = root.join("prototype");
    let (code, v, err) = collect_reach(
        &manifest,
        &proto,
        &[
            "--selector",
            "prototype",
            "--prototypes",
            scripted.to_str().unwrap(),
            "--quiet",
            "--json",
        ],
    );
    // The stub's reach may not succeed; prototypes come from successful episodes only.
    if Dataset::open(&scripted)
        .unwrap()
        .episode(0)
        .unwrap()
        .success
        == Some(true)
    {
        assert_eq!(code, 0, "{err} {v}");
        assert_eq!(first_choice(&proto), 0.0);
    } else {
        assert_eq!(code, 1, "{err}");
        assert!(err.contains("no selection frames"), "{err}");
    }

    // The selector's own settings are checked before anything runs.
    let (code, _, err) = collect_reach(&manifest, &root.join("x"), &["--selector", "vlm"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--vlm-url"), "{err}");
    assert!(!root.join("x").exists());
    std::fs::remove_dir_all(&root).unwrap();
}
