//! The `nestdex` binary end to end: outputs with known answers, and one-line errors.

use std::path::PathBuf;

use crate::common::run as nestdex;

fn json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.trim()).expect("one JSON object")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nestdex-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A refused argument: exit status 2 and one line naming it.
fn assert_one_line_error(code: i32, stderr: &str, needle: &str) {
    assert_eq!(code, 2, "stderr: {stderr}");
    assert_one_line(stderr, needle);
}

/// A failure while running (a bad file): exit status 1 and one line naming it.
fn assert_runtime_error(code: i32, stderr: &str, needle: &str) {
    assert_eq!(code, 1, "stderr: {stderr}");
    assert_one_line(stderr, needle);
}

fn assert_one_line(stderr: &str, needle: &str) {
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "not one line: {stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(stderr.contains(needle), "'{needle}' not in: {stderr}");
}

#[test]
fn fisher_reproduces_the_papers_p() {
    // The paper: fixed-command replay 3/10 vs closed loop with ensembling 9/10, p = 0.0198.
    let (code, out, _) = nestdex(&["stats", "fisher", "3", "10", "9", "10"]);
    assert_eq!(code, 0);
    let last = out.trim_end().lines().last().unwrap();
    let p: f64 = last.trim_start_matches("p = ").parse().unwrap();
    assert_eq!(format!("{p:.4}"), "0.0198");
    let (_, out, _) = nestdex(&["stats", "fisher", "3", "10", "9", "10", "--json"]);
    assert_eq!(json(&out)["p"].as_f64().unwrap(), p);
}

#[test]
fn fisher_rejects_impossible_counts() {
    let (code, _, err) = nestdex(&["stats", "fisher", "11", "10", "9", "10"]);
    assert_one_line_error(code, &err, "trials");
}

#[test]
fn mann_whitney_small_exact_case() {
    // Complete separation of 3 vs 3: U_A = 0, exact two-sided p = 2 · 1/C(6,3) = 0.1.
    let (code, out, _) = nestdex(&[
        "stats",
        "mannwhitney",
        "--a",
        "1,2,3",
        "--b",
        "4,5,6",
        "--json",
    ]);
    assert_eq!(code, 0);
    let v = json(&out);
    assert_eq!(v["u"].as_f64().unwrap(), 0.0);
    assert!((v["p"].as_f64().unwrap() - 0.1).abs() < 1e-12);
    let (_, text, _) = nestdex(&["stats", "mannwhitney", "--a", "-1.5,2", "--b", "0.3"]);
    assert!(text.contains("U = "), "{text}");
}

#[test]
fn mann_whitney_rejects_bad_samples() {
    let (code, _, err) = nestdex(&["stats", "mannwhitney", "--a", "", "--b", "1,2"]);
    assert_one_line_error(code, &err, "empty");
    let (code, _, err) = nestdex(&["stats", "mannwhitney", "--a", "1,NaN", "--b", "1,2"]);
    assert_one_line_error(code, &err, "not finite");
    let (code, _, err) = nestdex(&["stats", "mannwhitney", "--a", "1,x", "--b", "1,2"]);
    assert_one_line_error(code, &err, "not a number");
}

fn write_cubic(path: &PathBuf, n: usize) {
    // q0 = t³ (jerk 6), q1 = −2t³ + t (jerk −12): P95 of |jerk| pooled is 12.
    let mut s = String::from("t,j0,j1\n");
    for k in 0..n {
        let t = k as f64 / 100.0;
        s.push_str(&format!("{t},{},{}\n", t * t * t, -2.0 * t * t * t + t));
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn jerk_of_cubics_is_exact() {
    let traj = tmp("cubic.csv");
    let series = tmp("cubic_jerk.csv");
    write_cubic(&traj, 300);
    let (code, out, err) = nestdex(&[
        "jerk",
        traj.to_str().unwrap(),
        "--series",
        series.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert!((v["p95"].as_f64().unwrap() - 12.0).abs() < 1e-6, "{v}");
    assert_eq!(v["window_samples"].as_u64().unwrap(), 21);
    assert_eq!(v["samples"].as_u64().unwrap(), 300);
    let written = std::fs::read_to_string(&series).unwrap();
    let mut lines = written.lines();
    assert_eq!(lines.next().unwrap(), "t,j0,j1");
    let row: Vec<f64> = lines
        .nth(150)
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    assert!(
        (row[1] - 6.0).abs() < 1e-6 && (row[2] + 12.0).abs() < 1e-6,
        "{row:?}"
    );
    // 0.11 s → 11 samples.
    let (_, out, _) = nestdex(&["jerk", traj.to_str().unwrap(), "--window", "0.11", "--json"]);
    assert_eq!(json(&out)["window_samples"].as_u64().unwrap(), 11);
}

#[test]
fn jerk_rejects_bad_trajectories() {
    let p = tmp("bad_t.csv");
    std::fs::write(&p, "time,j0\n0,1\n0.01,2\n").unwrap();
    let (code, _, err) = nestdex(&["jerk", p.to_str().unwrap()]);
    assert_runtime_error(code, &err, "'t'");

    std::fs::write(&p, "t,j0\n0,1\n0.02,2\n0.01,3\n").unwrap();
    let (code, _, err) = nestdex(&["jerk", p.to_str().unwrap()]);
    assert_runtime_error(code, &err, "increasing");

    std::fs::write(&p, "t,j0\n0,1\n0.01,nan\n").unwrap();
    let (code, _, err) = nestdex(&["jerk", p.to_str().unwrap()]);
    assert_runtime_error(code, &err, "line 3");

    let short = tmp("short.csv");
    write_cubic(&short, 10);
    let (code, _, err) = nestdex(&["jerk", short.to_str().unwrap()]);
    assert_runtime_error(code, &err, "window");

    let (code, _, err) = nestdex(&["jerk", "/nonexistent/traj.csv"]);
    assert_runtime_error(code, &err, "cannot open");

    std::fs::write(&p, "t\n0\n0.01\n").unwrap();
    let (code, _, err) = nestdex(&["jerk", p.to_str().unwrap()]);
    assert_runtime_error(code, &err, "no joint columns");

    // Sizes that would allocate billions of samples are refused by name before anything is
    // computed; an order with no third derivative is a refused argument.
    let ok = tmp("ok.csv");
    write_cubic(&ok, 200);
    let o = ok.to_str().unwrap();
    let (code, _, err) = nestdex(&["jerk", o, "--rate", "1e9", "--window", "1e-5"]);
    assert_runtime_error(code, &err, "10^8 samples");
    let (code, _, err) = nestdex(&["jerk", o, "--window", "1e6"]);
    assert_runtime_error(code, &err, "window seconds");
    let (code, _, err) = nestdex(&["jerk", o, "--order", "2"]);
    assert_one_line_error(code, &err, "order = 2");
    std::fs::write(&p, "t,j0\n0,1\n0.01,2\n1000000000,3\n").unwrap();
    let (code, _, err) = nestdex(&["jerk", p.to_str().unwrap()]);
    assert_runtime_error(code, &err, "check the time stamps");
    // Fisher's exact test on counts of 10^9 answers at once.
    let (code, out, err) = nestdex(&[
        "stats",
        "fisher",
        "1000000000",
        "2000000000",
        "1000000000",
        "2000000000",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains('p'), "{out}");
}

#[test]
fn a_closed_stdout_is_a_normal_end() {
    // `nestdex stats fisher … | head -0`: the reader is gone before the result is written.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_nestdex"))
        .args(["stats", "fisher", "3", "10", "1", "10"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn errors_under_json_are_one_object_and_the_status_tells_usage_from_failure() {
    // A refused argument: exit status 2, `{"error": …}` on stdout, the same line on stderr.
    let (code, out, err) = nestdex(&["stats", "fisher", "11", "10", "1", "10", "--json"]);
    assert_eq!(code, 2, "{err}");
    let v = json(&out);
    let msg = v["error"].as_str().expect("an error string");
    assert!(msg.contains("11 successes out of 10 trials"), "{v}");
    assert_eq!(v.as_object().unwrap().len(), 1, "{v}");
    assert_eq!(err.trim_end(), format!("error: {msg}"));
    // A failure while running (a file that is not there): exit status 1.
    let (code, out, err) = nestdex(&["jerk", "/nonexistent/traj.csv", "--json"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        json(&out)["error"]
            .as_str()
            .unwrap()
            .contains("cannot open")
    );
    // Without --json nothing but the result goes to stdout.
    let (code, out, _) = nestdex(&["jerk", "/nonexistent/traj.csv"]);
    assert_eq!((code, out.as_str()), (1, ""));
}

#[test]
fn pipeline_seeds_are_bounded_before_anything_runs() {
    let out = tmp("seeds-run");
    for n in ["0", "101"] {
        let (code, _, err) = nestdex(&[
            "pipeline",
            "--quick",
            "--seeds",
            n,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_one_line_error(code, &err, &format!("--seeds {n}: between 1 and 100"));
    }
    assert!(!out.exists());
}
