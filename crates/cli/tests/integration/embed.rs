//! `nestdex embed` on the tiny DINOv3 fixture of `nestdex-vision` (a random `DINOv3ViTModel`
//! saved by `transformers`, and the summary PyTorch computed for its test image).

use std::path::PathBuf;

fn fixture(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../vision/tests/fixtures/dinov3_tiny")
        .join(rel)
        .display()
        .to_string()
}

use crate::common::run as nestdex;

/// A refused argument (exit status 2) or a failure while running (exit status 1): one line
/// naming the problem.
fn assert_one_line_error_with(want: i32, code: i32, stderr: &str, needle: &str) {
    assert_eq!(code, want, "stderr: {stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "not one line: {stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(stderr.contains(needle), "'{needle}' not in: {stderr}");
}

#[test]
fn embed_json_matches_pytorch() {
    let (weights, image) = (fixture("plain"), fixture("image.png"));
    let (code, out, err) = nestdex(&["embed", "--weights", &weights, "--image", &image, "--json"]);
    assert_eq!(code, 0, "{err}");
    let got: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("summary_256.json")).unwrap())
            .unwrap();
    assert_eq!(got.as_object().unwrap().len(), 4, "{got}");
    assert_eq!(got["tokens"], serde_json::json!([261, 24]));
    for key in ["cls", "registers_mean", "patch_mean"] {
        let (a, b) = (got[key].as_array().unwrap(), want[key].as_array().unwrap());
        assert_eq!(a.len(), 24, "{key}");
        for (x, y) in a.iter().zip(b) {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() < 1e-4, "{key}: {x} vs {y}");
        }
    }
}

#[test]
fn embed_text_summarises_the_tokens() {
    let (weights, image) = (fixture("gated"), fixture("image.png"));
    let (code, out, err) = nestdex(&["embed", "--weights", &weights, "--image", &image]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("120×90 → 256×256"), "{out}");
    assert!(
        out.contains("tokens: 261 × 24 (1 CLS, 4 registers, 256 patches on a 16×16 grid)"),
        "{out}"
    );
    assert!(
        out.contains("gated MLP") && out.contains("patch mean"),
        "{out}"
    );
    // A smaller input: 64 × 64 is a 4 × 4 grid.
    let (code, out, _) = nestdex(&[
        "embed",
        "--weights",
        &weights,
        "--image",
        &image,
        "--size",
        "64",
        "--json",
    ]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["tokens"], serde_json::json!([21, 24]));
}

#[test]
fn embed_errors_are_one_line_and_name_the_problem() {
    let image = fixture("image.png");
    let weights = fixture("plain");
    let missing = fixture("no-such-dir");
    let (code, _, err) = nestdex(&["embed", "--weights", &missing, "--image", &image]);
    assert_one_line_error_with(1, code, &err, "config.json");
    let (code, _, err) = nestdex(&["embed", "--weights", &weights, "--image", "nope.png"]);
    assert_one_line_error_with(1, code, &err, "nope.png");
    let (code, _, err) = nestdex(&[
        "embed",
        "--weights",
        &weights,
        "--image",
        &image,
        "--size",
        "100",
    ]);
    assert_one_line_error_with(2, code, &err, "multiple of the 16×16 patch");
    for size in ["4096", "100000"] {
        let (code, _, err) = nestdex(&[
            "embed",
            "--weights",
            &weights,
            "--image",
            &image,
            "--size",
            size,
        ]);
        assert_one_line_error_with(2, code, &err, "at most 1024");
    }
    let (code, _, err) = nestdex(&[
        "embed",
        "--weights",
        &weights,
        "--image",
        &image,
        "--dtype",
        "f8",
    ]);
    // A fixed set of choices: clap refuses the value and lists the possible ones.
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("invalid value 'f8'") && err.contains("possible values: f32, f16, bf16"),
        "{err}"
    );
}
