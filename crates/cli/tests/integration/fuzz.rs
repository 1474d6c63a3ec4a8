//! Mutation fuzzing of every file parser, from valid fixtures: byte flips, truncation, numbers
//! set to 0, −1, 1e9, 1e308, NaN and other extremes, deleted and repeated lines, huge length
//! fields. Each parser gets `CASES` cases in a child process whose address space is limited to
//! 2 GiB (so an oversized allocation aborts the child and fails the test, instead of
//! succeeding on a large machine); a panic is a failure too. Every case must end in `Ok` or a
//! typed error.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::process::Command;

const CASES: usize = 5000;
const CHILD_ENV: &str = "NESTDEX_FUZZ_PARSER";

/// The parsers, by name.
const PARSERS: &[&str] = &[
    "urdf",
    "retarget-yaml",
    "skills-manifest",
    "dataset",
    "checkpoint",
    "dinov3",
    "png",
    "landmark-csv",
];

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1e9",
    "1e308",
    "-1e308",
    "NaN",
    "nan",
    "inf",
    "1000000000",
    "4294967296",
    "18446744073709551616",
    "0.0",
    "-0",
    "99999999999999999999999",
];

/// One mutation of `input`.
fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = input.to_vec();
    match rng.below(7) {
        0 => {
            for _ in 0..1 + rng.below(4) {
                if !b.is_empty() {
                    let i = rng.below(b.len());
                    b[i] = rng.next() as u8;
                }
            }
        }
        1 => b.truncate(rng.below(b.len() + 1)),
        2 | 3 => {
            // Replace one number token (a run of digits, with sign, point and exponent).
            let starts: Vec<usize> = (0..b.len())
                .filter(|&i| b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric()))
                .collect();
            if !starts.is_empty() {
                let s = starts[rng.below(starts.len())];
                let mut e = s;
                while e < b.len() && (b[e].is_ascii_digit() || b"+-.eE".contains(&b[e])) {
                    e += 1;
                }
                let s = if s > 0 && b[s - 1] == b'-' { s - 1 } else { s };
                let n = NUMBERS[rng.below(NUMBERS.len())].as_bytes();
                b.splice(s..e, n.iter().copied());
            }
        }
        4 => {
            // Delete or repeat a line.
            let lines: Vec<&[u8]> = b.split(|&c| c == b'\n').collect();
            if lines.len() > 1 {
                let k = rng.below(lines.len());
                let mut out: Vec<&[u8]> = lines.clone();
                if rng.below(2) == 0 {
                    out.remove(k);
                } else {
                    out.insert(k, lines[k]);
                }
                b = out.join(&b'\n');
            }
        }
        5 => {
            // A huge little-endian length where one may be (safetensors' header length).
            if b.len() >= 8 {
                let v = [u64::MAX, 1 << 40, 1 << 32, (b.len() as u64) * 4][rng.below(4)];
                b[..8].copy_from_slice(&v.to_le_bytes());
            }
        }
        _ => {
            // Insert random bytes.
            let i = rng.below(b.len() + 1);
            let n = 1 + rng.below(8);
            let junk: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
            b.splice(i..i, junk);
        }
    }
    b
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nestdex-fuzz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// A small dataset (2 episodes with arm, hand, commands and one camera).
fn dataset(dir: &Path) {
    use nestdex_data::{
        CameraDescription, CameraFrames, Dataset, DatasetDescription, Episode, PairDescription,
        PairRecord, Signal,
    };
    let desc = DatasetDescription {
        name: "fuzz".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..3).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..2).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec!["grasp".into()],
        cameras: vec![CameraDescription {
            name: "wrist".into(),
            height: 4,
            width: 4,
            fps: 100.0,
        }],
        meta: Default::default(),
    };
    let mut ds = Dataset::create(dir, desc).unwrap();
    for k in 0..2 {
        let len = 6 + k;
        let mut pair = PairRecord::new(
            Signal::from_fn(len, 3, |t, j| (t * 3 + j) as f64 * 0.01),
            Signal::zeros(len, 3),
        );
        pair.arm_q = Some(Signal::from_fn(len, 2, |t, j| (t + j) as f64 * 0.1));
        pair.arm_effort = Some(Signal::zeros(len, 2));
        pair.arm_command = pair.arm_q.clone();
        pair.hand_command = Some(Signal::from_fn(len, 3, |t, _| t as f64 * 0.02));
        let mut frames = CameraFrames::new(4, 4);
        for t in 0..len {
            frames.push(t, &[(t * 9) as u8; 4 * 4 * 3]).unwrap();
        }
        let mut ep = Episode::skill_demo(
            (0..len).map(|t| t as f64 / 100.0).collect(),
            Signal::zeros(len, 3),
            Signal::zeros(len, 3),
        );
        ep.pairs = vec![pair];
        ep.cameras.insert("wrist".into(), frames);
        ep.success = Some(k == 0);
        ds.append(&ep).unwrap();
    }
}

/// A tiny inner-policy checkpoint, 2 training steps.
fn checkpoint(dir: &Path) {
    use nestdex_act::{InnerTraining, Preset, SkillInfo, TrainConfig, train_inner};
    use nestdex_data::{Episode, Signal};
    let demo = |len: usize| {
        Episode::skill_demo(
            (0..len).map(|t| t as f64 / 100.0).collect(),
            Signal::from_fn(len, 4, |t, j| (t * 4 + j) as f64 * 0.001),
            Signal::zeros(len, 4),
        )
    };
    let preset = Preset::tiny();
    train_inner(
        &[demo(20), demo(22)],
        &InnerTraining {
            pair: 0,
            skill: &SkillInfo {
                name: "grasp".into(),
                description: "grasp".into(),
                joint_names: vec![],
            },
            transformer: &preset.transformer,
            history: 3,
            horizon: 4,
            train: &TrainConfig {
                steps: 2,
                batch: 2,
                warmup: 0,
                ..preset.inner_train.clone()
            },
            device: &candle_core::Device::Cpu,
            out: dir,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
}

/// A parser under test: its fixture files (relative path → bytes) and how to parse a
/// directory holding them.
struct Target {
    files: Vec<(String, Vec<u8>)>,
    parse: Box<dyn Fn(&Path) -> bool>,
}

fn target(name: &str, work: &Path) -> Target {
    let read_all = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut out = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap().flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                    out.push((rel, std::fs::read(&p).unwrap()));
                }
            }
        }
        out.sort();
        out
    };
    let one = |file: &str, bytes: &[u8]| vec![(file.to_string(), bytes.to_vec())];
    match name {
        "urdf" => Target {
            files: one("hand.urdf", nestdex_kinematics::robots::HAND_URDF.as_bytes()),
            parse: Box::new(|d| {
                nestdex_kinematics::KinematicTree::from_urdf_file(d.join("hand.urdf")).is_ok()
            }),
        },
        "retarget-yaml" => Target {
            files: one(
                "config.yml",
                b"retargeting:\n  type: vector\n  urdf_path: hand.urdf\n  target_origin_link_names: [palm, palm, palm]\n  target_task_link_names: [index_tip, thumb_tip, middle_tip]\n  target_link_human_indices: [[0, 0, 0], [8, 4, 12]]\n  scaling_factor: 1.2\n  huber_delta: 0.02\n  normal_delta: 0.004\n  low_pass_alpha: 0.2\n  target_joint_names: null\n  ignore_mimic_joint: false\n",
            ),
            parse: Box::new(|d| {
                nestdex_retarget::RetargetConfig::from_yaml_file(d.join("config.yml")).is_ok()
            }),
        },
        "skills-manifest" => Target {
            files: one(
                "skills.yml",
                b"skills:\n  - name: grasp\n    description: close the hand around the object\n    checkpoint: policies/grasp\n  - name: press\n    description: press the button\n    checkpoint: policies/press\n",
            ),
            parse: Box::new(|d| nestdex_select::SkillsManifest::load(&d.join("skills.yml")).is_ok()),
        },
        "dataset" => {
            let src = work.join("dataset-src");
            dataset(&src);
            Target {
                files: read_all(&src),
                parse: Box::new(|d| match nestdex_data::Dataset::open(d) {
                    Ok(ds) => ds.load_all().is_ok(),
                    Err(_) => false,
                }),
            }
        }
        "checkpoint" => {
            let src = work.join("checkpoint-src");
            checkpoint(&src);
            Target {
                files: read_all(&src),
                parse: Box::new(|d| {
                    nestdex_act::InnerPolicy::load(d, &candle_core::Device::Cpu).is_ok()
                }),
            }
        }
        "dinov3" => {
            let src = work.join("dinov3-src");
            copy_dir(
                &Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../vision/tests/fixtures/dinov3_tiny/plain"),
                &src,
            );
            Target {
                files: read_all(&src),
                parse: Box::new(|d| {
                    nestdex_vision::Dinov3Vit::load(
                        d,
                        &candle_core::Device::Cpu,
                        candle_core::DType::F32,
                    )
                    .is_ok()
                }),
            }
        }
        "png" => {
            let px: Vec<u8> = (0..6 * 5 * 3).map(|i| (i * 7) as u8).collect();
            let view = nestdex_core::ImageView::new(6, 5, &px).unwrap();
            Target {
                files: one("frame.png", &nestdex_select::encode_png_rgb(&view).unwrap()),
                parse: Box::new(|d| {
                    let a = nestdex_vision::read_png(d.join("frame.png")).is_ok();
                    let bytes = std::fs::read(d.join("frame.png")).unwrap();
                    let b = nestdex_select::decode_png_rgb(&bytes).is_ok();
                    a && b
                }),
            }
        }
        "landmark-csv" => {
            let mut text = String::from("frame");
            for i in 0..21 {
                text += &format!(",x{i},y{i},z{i}");
            }
            for f in 0..4 {
                text += &format!("\n{f}");
                for v in 0..63 {
                    text += &format!(",{:.5}", (f * 63 + v) as f64 * 1.3e-3 - 0.04);
                }
            }
            text.push('\n');
            Target {
                files: one("hand.csv", text.as_bytes()),
                parse: Box::new(|d| {
                    nestdex_retarget::landmark_csv::LandmarkSequence::read(d.join("hand.csv"))
                        .is_ok()
                }),
            }
        }
        other => panic!("unknown parser {other}"),
    }
}

/// The child: runs `CASES` mutations of one parser's fixture; prints how many were accepted.
fn child(name: &str) {
    let work = tmp(&format!("child-{name}"));
    let t = target(name, &work);
    let case_dir = work.join("case");
    // The fixture itself parses.
    copy_files(&t.files, &case_dir);
    assert!(
        (t.parse)(&case_dir),
        "{name}: the unmutated fixture does not parse"
    );
    let mut rng = Rng(0xF022 ^ (name.len() as u64 * 7919));
    let mut accepted = 0;
    for case in 0..CASES {
        let mut files = t.files.clone();
        // Mutate one file (often the small text one of a directory).
        let k = rng.below(files.len());
        files[k].1 = mutate(&files[k].1, &mut rng);
        if rng.below(8) == 0 {
            let k2 = rng.below(files.len());
            files[k2].1 = mutate(&files[k2].1, &mut rng);
        }
        copy_files(&files, &case_dir);
        match catch_unwind(AssertUnwindSafe(|| (t.parse)(&case_dir))) {
            Ok(true) => accepted += 1,
            Ok(false) => {}
            Err(_) => panic!("{name}: case {case} panicked (mutating {})", files[k].0),
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    println!("\nFUZZ-RESULT {accepted} of {CASES} mutated inputs accepted");
}

fn copy_files(files: &[(String, Vec<u8>)], dir: &Path) {
    let _ = std::fs::remove_dir_all(dir);
    for (rel, bytes) in files {
        let p = dir.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

#[test]
fn every_parser_survives_mutated_inputs_within_2_gib() {
    if let Ok(name) = std::env::var(CHILD_ENV) {
        child(&name);
        return;
    }
    let exe = std::env::current_exe().unwrap();
    // The harness names this test by its path below the test binary's root module.
    let this = "every_parser_survives_mutated_inputs_within_2_gib";
    let test = match module_path!().split_once("::") {
        Some((_, module)) => format!("{module}::{this}"),
        None => this.to_string(),
    };
    for name in PARSERS {
        let t0 = std::time::Instant::now();
        let out = Command::new("sh")
            .arg("-c")
            .arg("ulimit -v 2097152 && exec \"$0\" \"$@\"")
            .arg(&exe)
            .args(["--exact", &test, "--nocapture", "--test-threads", "1"])
            .env(CHILD_ENV, name)
            .env("MALLOC_ARENA_MAX", "2")
            .env("RAYON_NUM_THREADS", "1")
            .env("CANDLE_NUM_THREADS", "1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && stdout.contains("FUZZ-RESULT"),
            "{name}: the child failed ({:?}) after {:.1} s\n{stdout}\n{stderr}",
            out.status,
            t0.elapsed().as_secs_f64()
        );
        let line = stdout
            .lines()
            .find_map(|l| l.split("FUZZ-RESULT ").nth(1))
            .unwrap();
        eprintln!(
            "{name}: {CASES} cases, {line} ({:.1} s)",
            t0.elapsed().as_secs_f64()
        );
    }
}
