//! The whole pipeline end to end at its `--quick` size: skill demos → inner policy → copilot
//! and baseline collection → H-VAE → three outer policies → rollouts → Q4/Q5 trials → report;
//! then a resumed run that finds every stage done, and a refused resume with other settings.

use crate::common;

use nestdex_data::Dataset;
use serde_json::Value;

/// Copies directory `from` into `to`, recursively.
fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn quick_pipeline_runs_end_to_end_and_resumes() {
    let root = std::env::temp_dir().join(format!("nestdex-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let out = root.to_str().unwrap().to_string();
    let t0 = std::time::Instant::now();
    let (code, v, err) =
        common::run_json(&["pipeline", "--quick", "--out", &out, "--quiet", "--json"]);
    assert_eq!(code, 0, "{err}");
    let first_run = t0.elapsed().as_secs_f64();
    assert_eq!(v["plan"]["mode"], "quick", "{v}");

    let report = std::fs::read_to_string(root.join("report.md")).unwrap();
    for section in ["Table II", "Table III", "## Q4", "## Q5", "simulator"] {
        assert!(
            report.contains(section),
            "report lacks {section}:\n{report}"
        );
    }
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("results.json")).unwrap()).unwrap();
    let stage = |name: &str| &r["stages"][name]["output"];

    // Datasets are non-empty and valid; losses fall.
    assert_eq!(stage("skill-demos-grasp")["demos"], 10);
    let inner = stage("train-inner-grasp");
    assert!(
        num(&inner["final_loss"]) < 0.5 * num(&inner["initial_loss"]),
        "{inner}"
    );
    let collect = &stage("collect-bottle-grasp")["summary"];
    assert!(collect["successes"].as_u64().unwrap() >= 1, "{collect}");
    let ds = Dataset::open(root.join("datasets/bottle-grasp/copilot")).unwrap();
    assert_eq!(ds.len() as u64, collect["episodes"].as_u64().unwrap());
    assert!(ds.info().unwrap().episodes > 0);
    let hvae = stage("train-hvae-bottle-grasp");
    assert!(
        num(&hvae["final_recon"]) < num(&hvae["initial_recon"]),
        "{hvae}"
    );
    for variant in ["copilot", "copilot-hvae"] {
        let o = stage(&format!("train-outer-bottle-grasp-{variant}"));
        assert!(
            num(&o["final_loss"]) < num(&o["initial_loss"]),
            "{variant}: {o}"
        );
        // Rollouts recorded, every command finite.
        // (A quick-budget policy may end an episode early by knocking the bottle over: the
        // recorded length must match the reported duration, at 100 Hz.)
        let ro = Dataset::open(root.join(format!("rollouts/bottle-grasp/{variant}"))).unwrap();
        assert_eq!(ro.len(), 2, "{variant}");
        let attempts = stage(&format!("rollout-bottle-grasp-{variant}"))["attempts"].clone();
        for (k, ep) in ro.load_all().unwrap().into_iter().enumerate() {
            let cmd = ep.pairs[0].hand_command.as_ref().unwrap();
            assert!(cmd.rows() > 0 && cmd.as_slice().iter().all(|x| x.is_finite()));
            let duration = num(&attempts[k]["duration_s"]);
            assert!(
                (cmd.rows() as f64 / 100.0 - duration).abs() <= 0.011,
                "{variant} episode {k}: {} rows, {duration} s",
                cmd.rows()
            );
        }
    }

    // Q1: both methods over their attempts; the copilot's time includes the demo time.
    let q1 = &r["q1"]["tasks"][0];
    let demo_s = num(&q1["skill_demo_time_s"]);
    assert!(demo_s > 10.0 && demo_s < 60.0, "{q1}");
    let c = &q1["copilot"];
    let total = num(&c["total_time_s"]);
    let ok = c["successes"].as_u64().unwrap();
    assert!(
        (num(&c["time_per_success_s"]) - total / ok as f64).abs() < 1e-9,
        "{c}"
    );
    // Q1's sweep: the main run's cell is Q1 itself; the other cell made its own skill demos
    // with its person (recorded in the dataset) and collected with both methods.
    let cells = r["q1-sweep"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2, "{cells:?}");
    assert_eq!(cells[0]["main_run"], true);
    assert_eq!(cells[0]["tasks"][0], *q1);
    assert_eq!(cells[1]["main_run"], false);
    assert_eq!(cells[1]["human"]["hand_noise"], 0.1);
    assert_eq!(cells[1]["human"]["contact_cue"], false);
    let other = &cells[1]["tasks"][0];
    for method in ["copilot", "baseline"] {
        let trials = other[method]["trials"].as_u64().unwrap();
        assert!((3..=6).contains(&trials), "{other}");
    }
    let cell = root.join("q1-sweep/noise-0.10-cue-off");
    let demos = Dataset::open(cell.join("datasets/skill-demos/grasp")).unwrap();
    let person = &demos.description().meta["generator"]["human"];
    assert_eq!(person["hand_noise"], 0.1, "{person}");
    assert_eq!(person["contact_cue"], false, "{person}");
    let baseline = Dataset::open(cell.join("datasets/bottle-grasp/baseline")).unwrap();
    assert_eq!(
        baseline.len() as u64,
        other["baseline"]["trials"].as_u64().unwrap()
    );
    assert!(
        root.join("experiments/q1-sweep/success-bottle-grasp.png")
            .exists()
    );
    assert!(
        report.contains("## Q1 over the simulated person"),
        "{report}"
    );
    // Q2/Q3: three rows, the first two with two rollouts each.
    let rows = &r["q2q3"]["tasks"][0]["rows"];
    assert_eq!(rows[0]["rollouts"], 2, "{rows}");
    assert_eq!(rows[1]["rollouts"], 2, "{rows}");
    // Q4: three adjudicated trials per closed-loop condition, finite positive jerk.
    let q4 = &r["q4"];
    for key in ["temporal", "first"] {
        let trials = q4["trials"][key].as_array().unwrap();
        assert_eq!(trials.len(), 3, "{key}");
        for t in trials {
            if let Some(j) = t["jerk_executed"][1].as_f64() {
                assert!(j.is_finite() && j > 0.0, "{t}");
            }
        }
    }
    assert!(root.join("experiments/q4/jerk.png").exists());
    // Re-analysing the recorded trials (as one would one's own logs) gives the same numbers.
    let (code, again, err) = common::run_json(&[
        "experiment",
        "q4",
        "--run",
        &out,
        "--trials",
        "3",
        "--analyse-only",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(again["comparison"], q4["comparison"]);
    // Q5: replaying one command trajectory commands the same final posture on every object.
    for d in r["q5"]["distances"]["replay_commanded"].as_array().unwrap() {
        assert!(num(&d["distance_rad"]) < 1e-9, "{d}");
    }
    assert_eq!(
        r["q5"]["distances"]["policy_commanded"]
            .as_array()
            .unwrap()
            .len(),
        6
    );
    assert!(root.join("experiments/q5/postures.png").exists());
    // Q5's noise floor: every object in five scenes, a finite spread, no larger than its
    // largest pairwise distance.
    let floor = &r["q5"]["noise_floor"];
    let objects = floor["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 4, "{floor}");
    for f in objects {
        assert_eq!(f["scenes"], 5, "{f}");
        let (mean, max) = (num(&f["mean_within_rad"]), num(&f["max_within_rad"]));
        assert!(
            mean.is_finite() && mean >= 0.0 && mean <= max + 1e-12,
            "{f}"
        );
    }

    // Q6, leave-one-task-out on every task and the three-stage reuse task: each held-out
    // task's prototype selector was trained on the other tasks only, its confusion matrix
    // holds every judged selection, the scripted selector is always right, and the reuse task
    // has the stages grasp, pinch, grasp.
    let q6 = &r["q6"];
    assert_eq!(q6["skills"], serde_json::json!(["grasp", "pinch"]), "{q6}");
    let held: Vec<&Value> = q6["tasks"].as_array().unwrap().iter().collect();
    // A task is held out unless a skill of it appears in no other task's selections (at
    // quick sizes an episode can fail before its pinch stage): every task is one or the other.
    let mut names: Vec<&str> = held.iter().map(|t| t["task"].as_str().unwrap()).collect();
    for nt in q6["not_tested"].as_array().unwrap() {
        assert_eq!(nt["missing_skill"], "pinch", "{q6}");
        names.push(nt["task"].as_str().unwrap());
    }
    names.sort_unstable();
    assert_eq!(
        names,
        [
            "bimanual-lift",
            "bottle-grasp",
            "pick-place",
            "three-stage",
            "two-stage"
        ],
        "{q6}"
    );
    for t in &held {
        let trained: Vec<&str> = t["trained_on"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect();
        assert!(
            !trained.contains(&t["task"].as_str().unwrap()) && trained.len() == 4,
            "{t}"
        );
        for who in ["prototype", "scripted"] {
            let o = &t[who];
            let total: u64 = o["confusion"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|r| r.as_array().unwrap())
                .map(|c| c.as_u64().unwrap())
                .sum();
            assert_eq!(total, o["selections"].as_u64().unwrap(), "{o}");
            // Every episode selects at start-up at least.
            assert!(total >= o["episodes"].as_u64().unwrap(), "{o}");
        }
        assert_eq!(t["scripted"]["correct"], t["scripted"]["selections"], "{t}");
        assert!(
            t["floor_correct"].as_u64().unwrap() <= t["prototype"]["selections"].as_u64().unwrap()
        );
    }
    let reuse = held.iter().find(|t| t["task"] == "three-stage").unwrap();
    assert_eq!(
        reuse["stages"],
        serde_json::json!(["grasp", "pinch", "grasp"])
    );
    assert!(report.contains("## Q6: skill selection and reuse (leave-one-task-out)"));
    assert!(root.join("experiments/q6/three-stage").exists());

    // Q6 with a vision-language model choosing too: a local server whose every answer is "0"
    // (the grasp), on two tasks of a copy of the run, in real time.
    let vlm_run = std::env::temp_dir().join(format!("nestdex-q6-vlm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&vlm_run);
    copy_dir(
        &root.join("policies/inner"),
        &vlm_run.join("policies/inner"),
    );
    std::fs::copy(root.join("skills-q6.json"), vlm_run.join("skills-q6.json")).unwrap();
    let mut plan: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("plan.json")).unwrap()).unwrap();
    plan["q6_tasks"] = serde_json::json!(["bottle-grasp", "pick-place"]);
    std::fs::write(vlm_run.join("plan.json"), plan.to_string()).unwrap();
    let (addr, seen) = common::chat_server("0", 50);
    let url = format!("http://{addr}");
    let (code, q, err) = common::run_json(&[
        "experiment",
        "q6",
        "--run",
        vlm_run.to_str().unwrap(),
        "--vlm-url",
        &url,
        "--vlm-model",
        "test-vlm",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = &q["vlm"];
    assert_eq!(v["model"], "test-vlm", "{q}");
    assert_eq!(v["tasks"].as_array().unwrap().len(), 2, "{v}");
    let pooled: Vec<Vec<u64>> = serde_json::from_value(v["pooled"].clone()).unwrap();
    assert!(
        pooled[0][0] >= 2 && pooled[0][1] == 0 && pooled[1][1] == 0,
        "{v}"
    );
    assert!(!seen.lock().unwrap().is_empty());
    let _ = std::fs::remove_dir_all(&vlm_run);

    // Held-out demonstrations, measured during outer training; rollouts on scenes neither the
    // collection nor the held-out demonstrations played (recorded seeds, asserted disjoint).
    let seeds = |dir: &str| -> Vec<u64> {
        Dataset::open(root.join(dir))
            .unwrap()
            .load_all()
            .unwrap()
            .iter()
            .map(|e| e.metadata["scene_seed"].parse().unwrap())
            .collect()
    };
    let (train, held, rolled) = (
        seeds("datasets/bottle-grasp/copilot"),
        seeds("datasets/bottle-grasp/held-out"),
        seeds("rollouts/bottle-grasp/copilot-hvae"),
    );
    assert!(!held.is_empty() && rolled.len() == 2);
    for s in &rolled {
        assert!(
            !train.contains(s) && !held.contains(s),
            "{s} in {train:?} / {held:?}"
        );
    }
    assert!(held.iter().all(|s| !train.contains(s)));
    for variant in ["copilot", "copilot-hvae"] {
        let o = stage(&format!("train-outer-bottle-grasp-{variant}"));
        let h = o["held_out"].as_array().unwrap();
        assert!(h.len() >= 2, "{o}");
        assert!(
            h.iter()
                .all(|p| num(&p["loss"]).is_finite() && num(&p["arm"]) > 0.0)
        );
        for k in [10, 20, 30] {
            assert!(
                root.join(format!(
                    "policies/outer/bottle-grasp/{variant}/steps/{k}/checkpoint.json"
                ))
                .exists()
            );
        }
    }
    let row = &rows[1];
    let (lo, hi) = (
        num(&row["wilson95"]["lower"]),
        num(&row["wilson95"]["upper"]),
    );
    assert!(lo >= 0.0 && lo < hi && hi <= 1.0, "{row}");
    assert_eq!(row["per_rollout"].as_array().unwrap().len(), 2);
    assert!(report.contains("say nothing about the method"), "{report}");

    // The autonomy diagnostics write every number, and the report takes them in.
    let (code, d, err) = common::run_json(&[
        "experiment",
        "autonomy-diagnostics",
        "--run",
        &out,
        "--rollouts",
        "1",
        "--max-steps",
        "60",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let t = &d["tasks"][0];
    let what: Vec<&str> = t["rollouts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["what"].as_str().unwrap())
        .collect();
    // Replay; per variant: training scenes, 3 snapshots, the final policy and the oracle.
    assert_eq!(what.len(), 1 + 2 * (1 + 4 + 1), "{what:?}");
    assert!(what[0].contains("replay"));
    assert!(what[6].contains("(oracle)"), "{what:?}");
    for r in t["rollouts"].as_array().unwrap() {
        assert_eq!(r["rollouts"], 1, "{r}");
        assert!(r["successes"].as_u64().unwrap() <= 1);
    }
    // The training-scene rollout played the first training scene.
    let first_ok: u64 = Dataset::open(root.join("datasets/bottle-grasp/copilot"))
        .unwrap()
        .load_all()
        .unwrap()
        .iter()
        .find(|e| e.success == Some(true))
        .map(|e| e.metadata["scene_seed"].parse().unwrap())
        .unwrap();
    let on_train = &t["rollouts"][1]["attempts"][0]["scene_seed"];
    assert_eq!(on_train.as_u64(), Some(first_ok), "{on_train}");
    for c in t["curves"].as_array().unwrap() {
        assert_eq!(c["success_by_steps"].as_array().unwrap().len(), 4, "{c}");
        assert!(c["held_out"].as_array().unwrap().len() >= 2);
        let o = &c["oracle"];
        assert_eq!(o["rollouts"], 1, "{o}");
        assert!(o["steps"].as_u64().unwrap() > 0, "{o}");
        assert!(o["held_out_last"]["loss"].as_f64().unwrap() > 0.0, "{o}");
        assert!(
            o["command"].as_str().unwrap().contains("--scene-state"),
            "{o}"
        );
    }
    // The oracle read what the collection recorded: the bottle's position and size scale as
    // drawn (placement 0.40 ± 0.015 m, 0.0 ± 0.015 m; size ±5 %).
    for e in Dataset::open(root.join("datasets/bottle-grasp/copilot"))
        .unwrap()
        .load_all()
        .unwrap()
    {
        let v = e.scene_state().unwrap().expect("a recorded scene state");
        assert_eq!(v.len(), 4, "{v:?}");
        assert!((v[0] - 0.40).abs() <= 0.015 && v[1].abs() <= 0.015, "{v:?}");
        assert!(v[2] > 0.0 && (v[3] - 1.0).abs() <= 0.05, "{v:?}");
    }
    assert!(num(&d["seconds"]) > 0.0);
    // The perturbation sweep: every perturbation, every condition, one trial each, on Q4's
    // scenes; the replay replays Q4's first successful temporal trial.
    let (code, w, err) = common::run_json(&[
        "experiment",
        "q4-perturbation",
        "--run",
        &out,
        "--trials",
        "1",
        "--quiet",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let rows = w["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 7, "{w}");
    assert_eq!(rows[0]["perturbation"]["scale"], 1.0);
    assert_eq!(rows[3]["perturbation"]["offset_m"], 0.03);
    for r in rows {
        let c = &r["comparison"]["conditions"];
        for k in ["temporal", "first", "replay"] {
            assert_eq!(c[k]["trials"], 1, "{r}");
        }
    }
    assert!(w["replayed_scene_seed"].as_u64().is_some(), "{w}");
    let (code, _, err) = common::run(&["experiment", "report", "--run", &out]);
    assert_eq!(code, 0, "{err}");
    let report = std::fs::read_to_string(root.join("report.md")).unwrap();
    assert!(report.contains("## Autonomy diagnostics"), "{report}");
    assert!(
        report.contains("## Q4 under scene perturbations"),
        "{report}"
    );
    assert!(report.contains("| 30 | 1.00 |"), "{report}");

    // A second run resumes: every stage is found done.
    let t1 = std::time::Instant::now();
    let (code, _, err) = common::run(&["pipeline", "--quick", "--out", &out, "--quiet"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("resuming"), "{err}");
    assert!(
        !err.contains("nestdex train-inner"),
        "a finished stage ran again:\n{err}"
    );
    assert!(t1.elapsed().as_secs_f64() < 0.5 * first_run);
    // Other settings are refused rather than mixed into the run.
    let (code, _, err) = common::run(&["pipeline", "--quick", "--seed", "1", "--out", &out]);
    assert_eq!(code, 2);
    assert!(err.contains("--fresh"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// `--tasks` plans only the tasks it names, with the skills they use; an unknown name is
/// refused before anything runs, naming the known ones.
#[test]
fn pipeline_tasks_pick_the_plan_and_refuse_unknown_names() {
    let dir = std::env::temp_dir().join(format!("nestdex-tasks-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.to_string_lossy().to_string();
    let (code, _, err) = common::run(&[
        "pipeline",
        "--quick",
        "--tasks",
        "pick-place,juggling",
        "--out",
        &out,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown task 'juggling'"), "{err}");
    assert!(err.contains("bottle-grasp, pick-place"), "{err}");
    assert!(!dir.exists(), "nothing may be written for a refused plan");
    // --beside sets an embedded run beside a MuJoCo run only.
    let (code, _, err) = common::run(&["pipeline", "--quick", "--beside", "/tmp", "--out", &out]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("beside a MuJoCo run; add --platform mujoco"),
        "{err}"
    );
    assert!(!dir.exists(), "nothing may be written for a refused plan");
    let plan = nestdex_paper::layout::Plan::for_tasks(
        false,
        false,
        0,
        &nestdex_sim::platform::SimTasks,
        &["bimanual-lift".to_string(), "pick-place".to_string()],
    )
    .unwrap();
    // In the catalogue's order, at the default sizes.
    assert_eq!(plan.tasks, ["pick-place", "bimanual-lift"]);
    assert_eq!((plan.mode.as_str(), plan.rollouts), ("default", 20));
    let full =
        nestdex_paper::layout::Plan::new(false, true, 0, &nestdex_sim::platform::SimTasks).unwrap();
    assert!(
        plan.skills.iter().all(|s| full.skills.contains(s)),
        "{plan:?}"
    );
}
