//! Datasets on disk: round trips, atomic writes, validation errors, Python readability.

use crate::common;

use std::collections::HashMap;
use std::path::Path;

use crate::common::{TempDir, assert_bit_identical, task_description, task_episode};
use nestdex_data::{
    CameraFrames, Dataset, DatasetDescription, Episode, Error, Event, EventKind, PairRecord,
    Signal, episode_file_name,
};
use proptest::prelude::*;
use safetensors::Dtype;
use safetensors::tensor::TensorView;

// ---------------------------------------------------------------------------------------------
// Round trip
// ---------------------------------------------------------------------------------------------

#[test]
fn full_episode_round_trips_through_a_dataset() {
    let dir = TempDir::new("full");
    let d = task_description(2, 3, 2, &[("wrist0", 2, 3), ("wrist1", 1, 1)]);
    let mut ds = Dataset::create(dir.path(), d.clone()).unwrap();
    let ep = task_episode(&d, 9, 0, 5);
    assert_eq!(ds.append(&ep).unwrap(), 0);
    let mut skill_only = ep.clone();
    skill_only.success = Some(false);
    for p in &mut skill_only.pairs {
        p.skill = Some(vec![1; 9]);
    }
    assert_eq!(ds.append(&skill_only).unwrap(), 1);
    let back = Dataset::open(dir.path()).unwrap();
    assert_eq!(back.description(), &d);
    assert_eq!(back.len(), 2);
    assert_bit_identical(&back.episode(0).unwrap(), &ep);
    assert_bit_identical(&back.episode(1).unwrap(), &skill_only);
    let all: Vec<Episode> = back.iter().collect::<Result<_, _>>().unwrap();
    assert_eq!(all.len(), 2);

    let info = back.info().unwrap();
    assert_eq!(info.episodes, 2);
    assert_eq!(info.total_steps, 18);
    assert_eq!((info.min_len, info.max_len), (Some(9), Some(9)));
    assert_eq!(info.mean_len, Some(9.0));
    assert_eq!((info.successes, info.failures, info.unlabelled), (1, 1, 0));
    assert_eq!(
        info.skills_seen,
        vec!["grasp".to_string(), "pinch".to_string()]
    );
    assert_eq!(info.frames, 2 * (2 + 2));
    assert_eq!(info.events, 4);
    let on_disk: u64 = ["dataset.json", &episode_file_name(0), &episode_file_name(1)]
        .iter()
        .map(|f| std::fs::metadata(dir.join(f)).unwrap().len())
        .sum();
    assert_eq!(info.bytes_on_disk, on_disk);
    assert_eq!(info.stray_temp_files, 0);
    let text = info.to_string();
    assert!(text.contains("episodes:      2"), "{text}");
    assert!(text.contains("skills seen:   grasp, pinch"), "{text}");
}

#[test]
fn skill_demo_has_only_the_minimal_tensors() {
    let d = DatasetDescription::skill_demos("s", 100.0, "right", common::names("j", 2), vec![]);
    let ep = Episode::skill_demo(
        vec![0.0, 0.01, 0.02],
        Signal::from_fn(3, 2, |t, j| (t + j) as f64),
        Signal::zeros(3, 2),
    );
    let bytes = ep.to_safetensors(&d).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut got = st.names();
    got.sort();
    assert_eq!(got, vec!["pair0/hand_effort", "pair0/hand_q", "time"]);
    let back = Episode::from_safetensors(&bytes, &d, Path::new("x")).unwrap();
    assert_bit_identical(&back, &ep);
}

/// Finite f64 of every kind: normal, subnormal and both zeros, either sign.
fn finite() -> impl Strategy<Value = f64> {
    prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO
}

#[derive(Debug, Clone)]
struct Case {
    pairs: usize,
    arm: bool,
    t_len: usize,
    flags: u32,
    pool: Vec<f64>,
    increments: Vec<f64>,
    t0: f64,
    events: Vec<(usize, i64, usize, f64)>,
    frame_mask: Vec<bool>,
    frame_bytes: Vec<u8>,
    success: Option<bool>,
    skills: Vec<i64>,
    execs: Vec<i64>,
    task: Option<String>,
}

fn case() -> impl Strategy<Value = Case> {
    (
        (1usize..=2, any::<bool>(), 1usize..10, any::<u32>()),
        prop::collection::vec(finite(), 64),
        (
            prop::collection::vec(1e-6f64..1.0, 10),
            -1e3f64..1e3,
            prop::collection::vec((0usize..100, -1i64..2, 0usize..14, finite()), 0..6),
        ),
        (
            prop::collection::vec(any::<bool>(), 10),
            prop::collection::vec(any::<u8>(), 10 * 2 * 3 * 3),
            prop::option::of(any::<bool>()),
        ),
        (
            prop::collection::vec(-1i64..2, 10),
            prop::collection::vec(-1i64..50, 10),
            prop::option::of("[a-z ]{0,12}"),
        ),
    )
        .prop_map(
            |(
                (pairs, arm, t_len, flags),
                pool,
                (increments, t0, events),
                (frame_mask, frame_bytes, success),
                (skills, execs, task),
            )| Case {
                pairs,
                arm,
                t_len,
                flags,
                pool,
                increments,
                t0,
                events,
                frame_mask,
                frame_bytes,
                success,
                skills,
                execs,
                task,
            },
        )
}

fn build(c: &Case) -> (DatasetDescription, Episode) {
    let d = task_description(c.pairs, 3, if c.arm { 2 } else { 0 }, &[("wrist0", 2, 3)]);
    let t_len = c.t_len;
    let mut off = 0usize;
    let mut sig = |cols: usize| {
        off += 7;
        let o = off;
        Signal::from_fn(t_len, cols, |t, j| {
            c.pool[(o + t * cols + j) % c.pool.len()]
        })
    };
    let flag = |bit: u32| c.flags & (1 << bit) != 0;
    let mut pairs = Vec::new();
    for k in 0..c.pairs {
        let b = 8 * k as u32;
        let mut r = PairRecord::new(sig(3), sig(3));
        r.hand_command_raw = flag(b).then(|| sig(3));
        r.hand_command = flag(b + 1).then(|| sig(3));
        if c.arm {
            r.arm_q = flag(b + 2).then(|| sig(2));
            r.arm_effort = flag(b + 3).then(|| sig(2));
            r.arm_command = flag(b + 4).then(|| sig(2));
            r.arm_command_raw = flag(b + 4).then(|| sig(2));
        }
        r.clutch = flag(b + 5).then(|| sig(1).into_vec());
        r.skill = flag(b + 6).then(|| c.skills[..t_len].to_vec());
        r.exec = flag(b + 7).then(|| c.execs[..t_len].to_vec());
        pairs.push(r);
    }
    let mut time = Vec::with_capacity(t_len);
    let mut t = c.t0;
    for inc in &c.increments[..t_len] {
        time.push(t);
        t += inc;
    }
    let mut events: Vec<Event> = c
        .events
        .iter()
        .map(|&(s, p, kind, value)| Event {
            step: s % t_len,
            pair: usize::try_from(p).ok().map(|p| p % c.pairs),
            kind: match kind {
                12 => EventKind::Other("custom_a".into()),
                13 => EventKind::Other("custom b".into()),
                k => EventKind::BUILTIN[k].clone(),
            },
            value,
        })
        .collect();
    events.sort_by_key(|e| e.step);
    let mut cameras = std::collections::BTreeMap::new();
    if flag(16) {
        let mut f = CameraFrames::new(2, 3);
        for s in (0..t_len).filter(|&s| c.frame_mask[s]) {
            f.push(s, &c.frame_bytes[s * 18..(s + 1) * 18]).unwrap();
        }
        cameras.insert("wrist0".to_string(), f);
    }
    let mut metadata = std::collections::BTreeMap::new();
    if let Some(task) = &c.task {
        metadata.insert("task".to_string(), task.clone());
    }
    let ep = Episode {
        time,
        pairs,
        events,
        success: c.success,
        cameras,
        metadata,
    };
    (d, ep)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_episodes_round_trip_bit_identically(c in case()) {
        let (d, ep) = build(&c);
        let bytes = ep.to_safetensors(&d).unwrap();
        let back = Episode::from_safetensors(&bytes, &d, Path::new("mem")).unwrap();
        assert_bit_identical(&back, &ep);
        // And through the dataset directory (atomic write, file read).
        let dir = TempDir::new("prop");
        let mut ds = Dataset::create(dir.path(), d).unwrap();
        let i = ds.append(&ep).unwrap();
        assert_bit_identical(&ds.episode(i).unwrap(), &ep);
    }
}

// ---------------------------------------------------------------------------------------------
// Atomic writes
// ---------------------------------------------------------------------------------------------

fn small_dataset(dir: &TempDir, n: usize) -> (Dataset, Episode) {
    let d = task_description(1, 3, 2, &[("wrist0", 2, 2)]);
    let mut ds = Dataset::create(dir.path(), d.clone()).unwrap();
    let ep = task_episode(&d, 6, 0, 2);
    for _ in 0..n {
        ds.append(&ep).unwrap();
    }
    (ds, ep)
}

fn names_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

#[test]
fn numbering_continues_after_reopen_and_no_temp_files_remain() {
    let dir = TempDir::new("reopen");
    let (ds, ep) = small_dataset(&dir, 2);
    drop(ds);
    let mut ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.append(&ep).unwrap(), 2);
    assert_eq!(
        names_in(dir.path()),
        vec![
            "dataset.json",
            "episode_000000.safetensors",
            "episode_000001.safetensors",
            "episode_000002.safetensors"
        ]
    );
    assert!(ds.episode(3).is_err());
}

#[test]
fn interrupted_writes_leave_only_ignored_temp_files() {
    let dir = TempDir::new("crash");
    let (ds, ep) = small_dataset(&dir, 2);
    // A crash before the rename leaves a temp file: empty, truncated, or even complete.
    let good = std::fs::read(ds.episode_path(0)).unwrap();
    std::fs::write(
        dir.join(".episode_000002.safetensors.tmp-4242-0"),
        &good[..good.len() / 2],
    )
    .unwrap();
    std::fs::write(dir.join(".episode_000002.safetensors.tmp-4242-1"), b"").unwrap();
    std::fs::write(dir.join(".dataset.json.tmp-4242-2"), b"{\"schema_").unwrap();
    let mut ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.len(), 2);
    let info = ds.info().unwrap();
    assert_eq!(info.episodes, 2);
    assert_eq!(info.stray_temp_files, 3);
    assert!(info.to_string().contains("stray temp files"));
    // Appending after the crash works and numbers the episode 2.
    assert_eq!(ds.append(&ep).unwrap(), 2);
    assert_bit_identical(&ds.episode(2).unwrap(), &ep);
    assert_eq!(Dataset::open(dir.path()).unwrap().len(), 3);
}

#[test]
fn a_truncated_episode_file_is_an_error_naming_the_file() {
    let dir = TempDir::new("trunc");
    let (ds, _) = small_dataset(&dir, 2);
    let path = ds.episode_path(1);
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 5, 100, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        assert!(ds.episode(0).is_ok());
        let e = ds.episode(1).unwrap_err();
        assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("{}: not a valid safetensors file", path.display())),
            "{msg}"
        );
        let msg = ds.info().unwrap_err().to_string();
        assert!(msg.contains("episode_000001.safetensors"), "{msg}");
    }
}

#[test]
fn a_failed_append_writes_nothing() {
    let dir = TempDir::new("failed");
    let (mut ds, ep) = small_dataset(&dir, 1);
    let mut bad = ep.clone();
    bad.pairs[0].hand_q.row_mut(3)[1] = f64::NAN;
    let e = ds.append(&bad).unwrap_err().to_string();
    let path = ds.episode_path(1);
    assert_eq!(
        e,
        format!(
            "{}: tensor 'pair0/hand_q': value at step 3, column 1 is not finite (NaN)",
            path.display()
        )
    );
    let mut bad = ep.clone();
    bad.events[0].value = f64::INFINITY;
    let e = ds.append(&bad).unwrap_err().to_string();
    assert!(
        e.contains("tensor 'events/value'") && e.contains("step 0"),
        "{e}"
    );
    let mut bad = ep.clone();
    bad.pairs[0].clutch.as_mut().unwrap()[4] = f64::NEG_INFINITY;
    let e = ds.append(&bad).unwrap_err().to_string();
    assert!(
        e.contains("'pair0/clutch': value at step 4, column 0"),
        "{e}"
    );
    assert_eq!(ds.len(), 1);
    assert_eq!(
        names_in(dir.path()),
        vec!["dataset.json", "episode_000000.safetensors"]
    );
}

#[test]
fn gaps_and_existing_datasets_are_rejected() {
    let dir = TempDir::new("gaps");
    let (ds, _) = small_dataset(&dir, 3);
    let d = ds.description().clone();
    let e = Dataset::create(dir.path(), d.clone())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dataset.json") && e.contains("already exists"),
        "{e}"
    );
    std::fs::remove_file(ds.episode_path(1)).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("episode_000001.safetensors: episode numbering: is missing"),
        "{e}"
    );
    std::fs::remove_file(dir.join("dataset.json")).unwrap();
    let e = Dataset::create(dir.path(), d).unwrap_err().to_string();
    assert!(e.contains("episode file(s) but no dataset.json"), "{e}");
}

#[test]
fn dataset_json_is_validated() {
    let dir = TempDir::new("json");
    let (_ds, _) = small_dataset(&dir, 0);
    let path = dir.join("dataset.json");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replace("\"schema_version\": 1", "\"schema_version\": 2"),
    )
    .unwrap();
    let e = Dataset::open(dir.path()).unwrap_err();
    assert!(matches!(e, Error::Schema { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!("{}: schema version: expected 1, found 2", path.display())
    );
    std::fs::write(&path, text.replace("\"schema_version\": 1,", "")).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(e.ends_with("expected 1, found missing"), "{e}");
    std::fs::write(
        &path,
        text.replace("\"control_rate_hz\": 100.0", "\"control_rate_hz\": -1.0"),
    )
    .unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("dataset.json: control_rate_hz: must be finite and > 0"),
        "{e}"
    );
    std::fs::write(&path, text.replace("\"fps\"", "\"fsp\"")).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("dataset.json: invalid JSON") && e.contains("fsp"),
        "{e}"
    );
    std::fs::write(&path, &text).unwrap();
    assert!(Dataset::open(dir.path()).is_ok());
}

// ---------------------------------------------------------------------------------------------
// Validation of files written directly with the safetensors crate
// ---------------------------------------------------------------------------------------------

struct Raw {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    meta: HashMap<String, String>,
}

fn f64s(v: impl IntoIterator<Item = f64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn i64s(v: impl IntoIterator<Item = i64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Raw {
    /// A valid skill-demo file: T = 4, one hand of 2 joints.
    fn valid() -> Raw {
        let mut r = Raw {
            tensors: Vec::new(),
            meta: [("nestdex.schema_version".to_string(), "1".to_string())].into(),
        };
        r.set("time", Dtype::F64, vec![4], f64s([0.0, 0.01, 0.02, 0.03]));
        r.set(
            "pair0/hand_q",
            Dtype::F64,
            vec![4, 2],
            f64s((0..8).map(f64::from)),
        );
        r.set("pair0/hand_effort", Dtype::F64, vec![4, 2], f64s([0.0; 8]));
        r
    }

    fn set(&mut self, name: &str, dtype: Dtype, shape: Vec<usize>, data: Vec<u8>) -> &mut Self {
        self.remove(name);
        self.tensors.push((name.to_string(), dtype, shape, data));
        self
    }

    fn remove(&mut self, name: &str) -> &mut Self {
        self.tensors.retain(|t| t.0 != name);
        self
    }

    fn bytes(&self) -> Vec<u8> {
        let views: Vec<(String, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        safetensors::serialize(views, Some(self.meta.clone())).unwrap()
    }

    /// The error reading this file against `d` as `bad.safetensors`.
    fn error(&self, d: &DatasetDescription) -> Error {
        Episode::from_safetensors(&self.bytes(), d, Path::new("bad.safetensors")).unwrap_err()
    }
}

fn skill_desc() -> DatasetDescription {
    let mut d = DatasetDescription::skill_demos(
        "s",
        100.0,
        "right",
        common::names("j", 2),
        vec!["grasp".into()],
    );
    d.cameras.push(nestdex_data::CameraDescription {
        name: "wrist0".into(),
        height: 2,
        width: 2,
        fps: 20.0,
    });
    d
}

#[test]
fn the_valid_raw_file_reads() {
    let d = skill_desc();
    let ep = Episode::from_safetensors(&Raw::valid().bytes(), &d, Path::new("ok")).unwrap();
    assert_eq!(ep.len(), 4);
    assert_eq!(ep.pairs[0].hand_q.row(3), &[6.0, 7.0]);
}

#[test]
fn wrong_dtype_names_the_tensor() {
    let d = skill_desc();
    let mut r = Raw::valid();
    let f32s: Vec<u8> = (0..8).flat_map(|x| (x as f32).to_le_bytes()).collect();
    r.set("pair0/hand_q", Dtype::F32, vec![4, 2], f32s);
    let e = r.error(&d);
    assert!(matches!(e, Error::Dtype { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "bad.safetensors: tensor 'pair0/hand_q': expected dtype F64, got F32"
    );
    let mut r = Raw::valid();
    r.set("pair0/skill", Dtype::F64, vec![4], f64s([0.0; 4]));
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: tensor 'pair0/skill': expected dtype I64, got F64"
    );
}

#[test]
fn wrong_shape_names_the_tensor() {
    let d = skill_desc();
    let mut r = Raw::valid();
    r.set("pair0/hand_effort", Dtype::F64, vec![4, 3], f64s([0.0; 12]));
    let e = r.error(&d);
    assert!(matches!(e, Error::Shape { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "bad.safetensors: tensor 'pair0/hand_effort': expected shape [4, 2], got [4, 3]"
    );
    let mut r = Raw::valid();
    r.set("pair0/hand_q", Dtype::F64, vec![3, 2], f64s([0.0; 6]));
    assert!(
        r.error(&d)
            .to_string()
            .contains("expected shape [4, 2], got [3, 2]")
    );
    let mut r = Raw::valid();
    r.set("pair0/clutch", Dtype::F64, vec![5], f64s([0.0; 5]));
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: tensor 'pair0/clutch': expected shape [4], got [5]"
    );
    let mut r = Raw::valid();
    r.set("time", Dtype::F64, vec![2, 2], f64s([0.0, 1.0, 2.0, 3.0]));
    assert!(
        r.error(&d)
            .to_string()
            .contains("'time': expected shape [T], got [2, 2]")
    );
    let mut r = Raw::valid();
    r.set("camera/wrist0/steps", Dtype::I64, vec![1], i64s([0]));
    r.set(
        "camera/wrist0/images",
        Dtype::U8,
        vec![1, 2, 3, 3],
        vec![0; 18],
    );
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: tensor 'camera/wrist0/images': expected shape [1, 2, 2, 3], got [1, 2, 3, 3]"
    );
}

#[test]
fn missing_tensors_are_named() {
    let d = skill_desc();
    for name in ["time", "pair0/hand_q", "pair0/hand_effort"] {
        let mut r = Raw::valid();
        r.remove(name);
        let e = r.error(&d);
        assert!(matches!(e, Error::MissingTensor { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!("bad.safetensors: required tensor '{name}' is missing")
        );
    }
    let mut r = Raw::valid();
    r.set("events/step", Dtype::I64, vec![1], i64s([0]));
    r.set("events/pair", Dtype::I64, vec![1], i64s([0]));
    r.set("events/kind", Dtype::I64, vec![1], i64s([0]));
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: required tensor 'events/value' is missing"
    );
    let mut r = Raw::valid();
    r.set("camera/wrist0/images", Dtype::U8, vec![0, 2, 2, 3], vec![]);
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: required tensor 'camera/wrist0/steps' is missing"
    );
}

#[test]
fn bad_time_is_rejected() {
    let d = skill_desc();
    let mut r = Raw::valid();
    r.set("time", Dtype::F64, vec![4], f64s([0.0, 0.01, 0.01, 0.03]));
    let e = r.error(&d);
    assert!(
        matches!(e, Error::NonIncreasingTime { step: 2, .. }),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "bad.safetensors: tensor 'time': time stamps must be strictly increasing, but t[2] = 0.01 does not exceed t[1] = 0.01"
    );
    let mut r = Raw::valid();
    r.set(
        "time",
        Dtype::F64,
        vec![4],
        f64s([0.0, 0.01, f64::NAN, 0.03]),
    );
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: tensor 'time': value at step 2, column 0 is not finite (NaN)"
    );
    let mut r = Raw::valid();
    r.set(
        "pair0/hand_q",
        Dtype::F64,
        vec![4, 2],
        f64s([0., 0., 0., 0., 0., f64::INFINITY, 0., 0.]),
    );
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: tensor 'pair0/hand_q': value at step 2, column 1 is not finite (inf)"
    );
    let mut r = Raw::valid();
    r.set("time", Dtype::F64, vec![0], vec![]);
    r.set("pair0/hand_q", Dtype::F64, vec![0, 2], vec![]);
    r.set("pair0/hand_effort", Dtype::F64, vec![0, 2], vec![]);
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: time: episode has no steps"
    );
}

#[test]
fn schema_version_in_the_file_is_checked() {
    let d = skill_desc();
    let mut r = Raw::valid();
    r.meta.insert("nestdex.schema_version".into(), "2".into());
    let e = r.error(&d);
    assert!(matches!(e, Error::Schema { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "bad.safetensors: schema version: expected 1, found '2'"
    );
    r.meta.clear();
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: schema version: expected 1, found missing"
    );
}

#[test]
fn unknown_pairs_cameras_and_tensors_are_named() {
    let d = skill_desc();
    let mut r = Raw::valid();
    r.set("pair1/hand_q", Dtype::F64, vec![4, 2], f64s([0.0; 8]));
    let e = r.error(&d);
    assert!(matches!(e, Error::UnknownPair { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "bad.safetensors: unknown pair 1 (tensor 'pair1/hand_q') (dataset.json describes 1 pair(s))"
    );
    let mut r = Raw::valid();
    r.set("camera/top/steps", Dtype::I64, vec![0], vec![]);
    let e = r.error(&d);
    assert!(matches!(e, Error::UnknownCamera { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "bad.safetensors: unknown camera 'top' (dataset.json describes: wrist0)"
    );
    for name in [
        "foo",
        "pair0/hand_qq",
        "pair00/hand_q",
        "camera/wrist0/depth",
        "events/x",
    ] {
        let mut r = Raw::valid();
        r.set(name, Dtype::F64, vec![1], f64s([0.0]));
        assert_eq!(
            r.error(&d).to_string(),
            format!("bad.safetensors: unknown tensor '{name}'")
        );
    }
    let mut r = Raw::valid();
    r.set("pair0/arm_q", Dtype::F64, vec![4, 0], vec![]);
    assert_eq!(
        r.error(&d).to_string(),
        "bad.safetensors: pair0/arm_q: pair 'right' has no arm joints in dataset.json"
    );
}

#[test]
fn event_camera_and_metadata_values_are_checked() {
    let d = skill_desc();
    let events = |steps: [i64; 2], pairs: [i64; 2], kinds: [i64; 2], n_value: usize| {
        let mut r = Raw::valid();
        r.set("events/step", Dtype::I64, vec![2], i64s(steps));
        r.set("events/pair", Dtype::I64, vec![2], i64s(pairs));
        r.set("events/kind", Dtype::I64, vec![2], i64s(kinds));
        r.set(
            "events/value",
            Dtype::F64,
            vec![n_value],
            f64s(vec![1.0; n_value]),
        );
        r
    };
    let ok = events([0, 3], [-1, 0], [11, 1000], 2);
    let mut ok2 = Raw {
        tensors: ok.tensors.clone(),
        meta: ok.meta.clone(),
    };
    ok2.meta
        .insert("nestdex.event_kinds".into(), "[\"bump\"]".into());
    let ep = Episode::from_safetensors(&ok2.bytes(), &d, Path::new("ok")).unwrap();
    assert_eq!(ep.events[1].kind, EventKind::Other("bump".into()));
    assert_eq!(ep.events[0].pair, None);
    let e = ok.error(&d).to_string();
    assert!(
        e.contains("events/kind: event 1: unknown kind code 1000"),
        "{e}"
    );
    let e = events([0, 3], [-1, 0], [11, 1], 3).error(&d).to_string();
    assert_eq!(
        e,
        "bad.safetensors: tensor 'events/value': expected shape [2], got [3]"
    );
    let e = events([0, 4], [-1, 0], [11, 1], 2).error(&d).to_string();
    assert!(
        e.contains("events/step: event 1: step 4 is outside the episode (4 steps)"),
        "{e}"
    );
    let e = events([2, 1], [-1, 0], [11, 1], 2).error(&d).to_string();
    assert!(
        e.contains("events/step: event 1: step 1 is before the previous"),
        "{e}"
    );
    let e = events([0, 1], [-1, 1], [11, 1], 2).error(&d).to_string();
    assert!(e.contains("unknown pair 1 (event 1"), "{e}");
    let e = events([-1, 1], [-1, 0], [11, 1], 2).error(&d).to_string();
    assert!(
        e.contains("events/step: event 0: step -1 is negative"),
        "{e}"
    );

    let mut r = Raw::valid();
    r.set("camera/wrist0/steps", Dtype::I64, vec![2], i64s([1, 1]));
    r.set(
        "camera/wrist0/images",
        Dtype::U8,
        vec![2, 2, 2, 3],
        vec![0; 24],
    );
    let e = r.error(&d).to_string();
    assert!(
        e.contains("camera/wrist0/steps: frame 1: step 1 does not exceed"),
        "{e}"
    );

    let mut r = Raw::valid();
    r.set("pair0/skill", Dtype::I64, vec![4], i64s([-1, 0, 1, 0]));
    let e = r.error(&d).to_string();
    assert!(
        e.contains("pair0/skill: step 2: skill index 1 is not −1 or one of the 1 skills"),
        "{e}"
    );

    let mut r = Raw::valid();
    r.meta.insert("nestdex.success".into(), "yes".into());
    let e = r.error(&d).to_string();
    assert!(
        e.contains("__metadata__.nestdex.success: expected \"true\" or \"false\""),
        "{e}"
    );
    let mut r = Raw::valid();
    r.meta.insert("nestdex.colour".into(), "red".into());
    let e = r.error(&d).to_string();
    assert!(
        e.contains("__metadata__.nestdex.colour: unknown reserved metadata key"),
        "{e}"
    );
}

#[test]
fn in_memory_episodes_are_validated_at_write() {
    let d = task_description(2, 3, 2, &[("wrist0", 2, 2)]);
    let ep = task_episode(&d, 5, 0, 2);
    let check = |ep: &Episode| ep.to_safetensors(&d).unwrap_err().to_string();
    let mut bad = ep.clone();
    bad.pairs.pop();
    assert_eq!(
        check(&bad),
        "<episode>: required tensor 'pair1/hand_q' is missing"
    );
    let mut bad = ep.clone();
    bad.pairs[1].arm_command = Some(Signal::zeros(5, 3));
    assert_eq!(
        check(&bad),
        "<episode>: tensor 'pair1/arm_command': expected shape [5, 2], got [5, 3]"
    );
    let mut bad = ep.clone();
    bad.cameras.insert("top".into(), CameraFrames::new(2, 2));
    assert!(check(&bad).contains("unknown camera 'top'"));
    let mut bad = ep.clone();
    bad.metadata.insert("nestdex.success".into(), "true".into());
    assert!(check(&bad).contains("reserved"));
    let mut bad = ep.clone();
    bad.events.push(Event {
        step: 1,
        pair: None,
        kind: EventKind::Other("hold".into()),
        value: 0.0,
    });
    bad.events.sort_by_key(|e| e.step);
    assert!(
        check(&bad).contains("not a built-in kind"),
        "{}",
        check(&bad)
    );
    let mut bad = ep.clone();
    bad.time[3] = bad.time[2];
    assert!(check(&bad).contains("t[3]"));
    let mut bad = ep.clone();
    bad.pairs[0].exec.as_mut().unwrap()[2] = -5;
    assert!(check(&bad).contains("pair0/exec: step 2: execution index -5"));
    let core: nestdex_core::Error = bad.validate(&d).unwrap_err().into();
    assert!(core.to_string().contains("pair0/exec"));
}

// ---------------------------------------------------------------------------------------------
// Python
// ---------------------------------------------------------------------------------------------

/// Runs `tests/read_episode.py` on a written episode when python3 with `safetensors` and numpy
/// is installed; otherwise prints a skip message (CI needs no Python).
#[test]
fn python_reads_an_episode_with_safetensors_only() {
    let has_python = std::process::Command::new("python3")
        .args(["-c", "import safetensors.numpy, numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !has_python {
        eprintln!(
            "skipping python_reads_an_episode_with_safetensors_only: python3 with safetensors + numpy not found"
        );
        return;
    }
    let dir = TempDir::new("python");
    let d = task_description(2, 3, 2, &[("wrist0", 2, 3)]);
    let mut ds = Dataset::create(dir.path(), d.clone()).unwrap();
    ds.append(&task_episode(&d, 6, 1, 2)).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_episode.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(ds.episode_path(0))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{stdout}");
    for line in [
        "time float64 (6,)",
        "pair0/hand_q float64 (6, 3)",
        "pair1/arm_command float64 (6, 2)",
        "pair0/skill int64 (6,)",
        "camera/wrist0/images uint8 (3, 2, 3, 3)",
        "camera/wrist0/steps int64 (3,)",
        "events/kind int64 (2,)",
        "meta nestdex.schema_version = 1",
        "meta nestdex.success = true",
        "meta task = pour tea",
        "pair1/hand_command[2] = [1302.0, 1302.01, 1302.02]",
        "T = 6, success = True",
    ] {
        assert!(
            stdout.lines().any(|l| l == line),
            "missing '{line}' in:\n{stdout}"
        );
    }
}
