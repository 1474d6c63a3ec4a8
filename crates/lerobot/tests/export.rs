//! The LeRobot export against the fixture that LeRobot's own loader checked, and its refusals.

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use nestdex_data::Dataset;
use nestdex_lerobot::{ExportOptions, export};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nestdex-lerobot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read_parquet(path: &Path) -> Vec<RecordBatch> {
    let file = std::fs::File::open(path).unwrap();
    ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap()
        .map(|b| b.unwrap())
        .collect()
}

fn files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_export_equals_the_one_lerobot_read_value_for_value() {
    // LeRobot 0.4.4's LeRobotDataset read the committed export and found every value equal to
    // the collection's (tests/fixtures/check_lerobot.py wrote this result).
    let check: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_check.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(check["ok"], true, "{check}");
    assert_eq!(check["codebase_version"], "v3.0");
    for k in ["observation.state", "action", "timestamp", "nestdex.clutch"] {
        assert_eq!(check["max_abs_error"][k], 0.0, "{k}: {check}");
        assert_eq!(check["values_checked"][k], check["frames"], "{k}");
    }
    // Re-export the same collection: every file holds the same values.
    let out = scratch("same").join("export");
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let report = export(&ds, &out, &ExportOptions::default()).unwrap();
    assert_eq!(report.frames as u64, check["frames"].as_u64().unwrap());
    assert_eq!((report.fps, report.stride), (20.0, 5));
    let committed = fixtures().join("export");
    let names = files(&committed);
    assert_eq!(files(&out), names);
    for name in &names {
        let (a, b) = (out.join(name), committed.join(name));
        if name.extension().is_some_and(|e| e == "parquet") {
            assert_eq!(read_parquet(&a), read_parquet(&b), "{}", name.display());
        } else {
            let ja: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&a).unwrap()).unwrap();
            let jb: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&b).unwrap()).unwrap();
            assert_eq!(ja, jb, "{}", name.display());
        }
    }
    std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
}

#[test]
fn every_control_step_at_the_control_rate() {
    let out = scratch("rate").join("export");
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let opts = ExportOptions {
        fps: Some(100.0),
        robot_type: Some("sim".into()),
        video: None,
    };
    let report = export(&ds, &out, &opts).unwrap();
    assert_eq!(report.stride, 1);
    let ep = ds.episode(1).unwrap();
    let s0 = ep.cameras["wrist0"].steps()[0];
    let batches = read_parquet(&out.join("data/chunk-000/file-001.parquet"));
    let batch = &batches[0];
    assert_eq!(batch.num_rows(), ep.len() - s0);
    // Frame 7: the state measured at step s0 + 7 and the commands sent at the step after it.
    let col = |name: &str| {
        let c = batch.column_by_name(name).unwrap();
        let list = c
            .as_any()
            .downcast_ref::<arrow_array::FixedSizeListArray>()
            .unwrap();
        let v = list.value(7);
        v.as_any()
            .downcast_ref::<arrow_array::Float32Array>()
            .unwrap()
            .values()
            .to_vec()
    };
    let p = &ep.pairs[0];
    let s = s0 + 7;
    let mut want: Vec<f32> = Vec::new();
    for sig in [&p.arm_q, &p.arm_effort] {
        want.extend(sig.as_ref().unwrap().row(s).iter().map(|&v| v as f32));
    }
    want.extend(p.hand_q.row(s).iter().map(|&v| v as f32));
    want.extend(p.hand_effort.row(s).iter().map(|&v| v as f32));
    assert_eq!(col("observation.state"), want);
    let mut want: Vec<f32> = p
        .arm_command
        .as_ref()
        .unwrap()
        .row(s + 1)
        .iter()
        .map(|&v| v as f32)
        .collect();
    want.extend(
        p.hand_command
            .as_ref()
            .unwrap()
            .row(s + 1)
            .iter()
            .map(|&v| v as f32),
    );
    assert_eq!(col("action"), want);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["fps"], 100);
    assert_eq!(info["robot_type"], "sim");
    assert_eq!(info["total_frames"], report.frames);
    assert_eq!(info["features"]["observation.state"]["shape"][0], 54);
    assert_eq!(
        info["features"]["observation.state"]["names"][7],
        "right.arm_effort.arm_joint1"
    );
    std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
}

#[test]
fn bad_requests_are_refused_before_anything_is_written() {
    let dir = scratch("bad");
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let e = export(
        &ds,
        &dir.join("x"),
        &ExportOptions {
            fps: Some(30.0),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("does not divide the control rate 100 Hz") && e.contains("try 100, 50"),
        "{e}"
    );
    // An existing directory is never overwritten.
    std::fs::create_dir_all(dir.join("taken")).unwrap();
    let e = export(&ds, &dir.join("taken"), &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("exists"), "{e}");
    // Nothing was left behind: no partial directory beside the outputs.
    assert_eq!(files(&dir), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Export at the control rate, then import: the same signals to float32 precision, the same
/// camera frame at every step, labels and task kept.
#[test]
fn export_then_import_gives_the_same_episodes() {
    let dir = scratch("round");
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let opts = ExportOptions {
        fps: Some(100.0),
        ..Default::default()
    };
    export(&ds, &dir.join("lerobot"), &opts).unwrap();
    let report = nestdex_lerobot::import(
        &dir.join("lerobot"),
        &dir.join("back"),
        &nestdex_lerobot::ImportOptions::default(),
    )
    .unwrap();
    assert_eq!(report.codebase_version, "v3.0");
    assert_eq!(report.control_rate_hz, 100.0);
    let back = Dataset::open(dir.join("back")).unwrap();
    assert_eq!(back.len(), 2);
    assert_eq!(back.description().pairs, ds.description().pairs);
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32 as f64).collect::<Vec<_>>();
    for e in 0..2 {
        let (a, b) = (ds.episode(e).unwrap(), back.episode(e).unwrap());
        let s0 = a.cameras["wrist0"].steps()[0];
        assert_eq!(b.len(), a.len() - s0);
        let (pa, pb) = (&a.pairs[0], &b.pairs[0]);
        for t in 0..b.len() {
            let s = s0 + t;
            assert_eq!(
                pb.hand_q.row(t),
                f32s(pa.hand_q.row(s)).as_slice(),
                "e{e} t{t}"
            );
            assert_eq!(
                pb.hand_effort.row(t),
                f32s(pa.hand_effort.row(s)).as_slice()
            );
            assert_eq!(
                pb.arm_q.as_ref().unwrap().row(t),
                f32s(pa.arm_q.as_ref().unwrap().row(s)).as_slice()
            );
            // The command of every step after the first exported one (the first is the
            // action of frame 0, sent at the step after it).
            if t > 0 {
                assert_eq!(
                    pb.hand_command.as_ref().unwrap().row(t),
                    f32s(pa.hand_command.as_ref().unwrap().row(s)).as_slice()
                );
                assert_eq!(
                    pb.arm_command.as_ref().unwrap().row(t),
                    f32s(pa.arm_command.as_ref().unwrap().row(s)).as_slice()
                );
            }
            let (ca, cb) = (&a.cameras["wrist0"], &b.cameras["wrist0"]);
            assert_eq!(
                cb.frame(cb.latest_at(t).unwrap()),
                ca.frame(ca.latest_at(s).unwrap()),
                "e{e} t{t}"
            );
        }
        assert_eq!(b.success, a.success);
        assert_eq!(
            b.metadata.get("task"),
            a.metadata.get("task").or(Some(&ds.description().name))
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A dataset LeRobot itself wrote (tests/fixtures/make_lerobot_dataset.py), read with a mapping
/// file: every value it put in, frame t at step t, the command at step t the action of frame
/// t − 1.
#[test]
fn a_dataset_lerobot_wrote_imports_with_a_mapping() {
    let dir = scratch("written");
    let mapping: nestdex_lerobot::Mapping = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_written_mapping.json")).unwrap(),
    )
    .unwrap();
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_written_expected.json")).unwrap(),
    )
    .unwrap();
    let src = fixtures().join("lerobot_written");
    let opts = nestdex_lerobot::ImportOptions {
        mapping: Some(mapping.clone()),
        ..Default::default()
    };
    let report = nestdex_lerobot::import(&src, &dir.join("task"), &opts).unwrap();
    assert_eq!((report.episodes, report.steps), (2, 12));
    assert_eq!(report.control_rate_hz, 30.0);
    assert_eq!(report.cameras, vec!["cam".to_string()]);
    let ds = Dataset::open(dir.join("task")).unwrap();
    assert_eq!(
        ds.description().pairs[0].hand_joints,
        ["thumb", "index", "middle"]
    );
    for (e, want) in expected.as_array().unwrap().iter().enumerate() {
        let ep = ds.episode(e).unwrap();
        let state = want["state"].as_array().unwrap();
        let action = want["action"].as_array().unwrap();
        assert_eq!(ep.len(), state.len());
        assert_eq!(ep.metadata["task"], want["task"].as_str().unwrap());
        // The values are float32 (LeRobot's and the script's): compare them as float32.
        let v = |row: &serde_json::Value, i: usize| row[i].as_f64().unwrap() as f32;
        let f = |r: &[f64]| r.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let p = &ep.pairs[0];
        for t in 0..ep.len() {
            let s = &state[t];
            assert_eq!(f(p.arm_q.as_ref().unwrap().row(t)), [v(s, 0), v(s, 1)]);
            assert_eq!(f(p.hand_q.row(t)), [v(s, 2), v(s, 3), v(s, 4)]);
            assert_eq!(f(p.hand_effort.row(t)), [v(s, 5), v(s, 6), v(s, 7)]);
            let a = &action[t.saturating_sub(1)];
            let hc = f(p.hand_command.as_ref().unwrap().row(t));
            assert_eq!(hc, [v(a, 2), v(a, 3), v(a, 4)]);
            assert_eq!(
                f(p.arm_command.as_ref().unwrap().row(t)),
                [v(a, 0), v(a, 1)]
            );
            let img: Vec<u8> = want["image"][t]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u8)
                .collect();
            assert_eq!(
                ep.cameras["cam"].frame(t).unwrap(),
                img.as_slice(),
                "e{e} t{t}"
            );
        }
    }
    // Skill demonstrations train on efforts: without a range for them the import is refused,
    // unless zero efforts are asked for.
    let mut no_effort = mapping.clone();
    no_effort.pairs[0].hand_effort = None;
    let skill = |zero_effort| nestdex_lerobot::ImportOptions {
        kind: nestdex_lerobot::ImportKind::SkillDemos,
        mapping: Some(no_effort.clone()),
        zero_effort,
        ..Default::default()
    };
    let e = nestdex_lerobot::import(&src, &dir.join("skill"), &skill(false))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no hand efforts") && e.contains("--zero-effort"),
        "{e}"
    );
    assert!(!dir.join("skill").exists());
    let r = nestdex_lerobot::import(&src, &dir.join("skill"), &skill(true)).unwrap();
    assert!(r.cameras.is_empty());
    let ep = Dataset::open(dir.join("skill"))
        .unwrap()
        .episode(1)
        .unwrap();
    assert!(ep.pairs[0].hand_effort.as_slice().iter().all(|&x| x == 0.0));
    // Bad input names the file and the feature.
    let mut wide = mapping.clone();
    wide.pairs[0].hand_q = [2, 9];
    let o = nestdex_lerobot::ImportOptions {
        mapping: Some(wide),
        ..Default::default()
    };
    let e = nestdex_lerobot::import(&src, &dir.join("bad"), &o)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("info.json") && e.contains("hand_q") && e.contains("dimension 8"),
        "{e}"
    );
    // Without a mapping, names that are not an export's say what is missing.
    let e = nestdex_lerobot::import(&src, &dir.join("bad"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("give a mapping file"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The same dataset in LeRobot's v2.1 layout (tests/fixtures/make_lerobot_v21.py) imports to
/// the same episodes as the v3.0 original.
#[test]
fn a_v21_dataset_imports_like_its_v30_original() {
    let dir = scratch("v21");
    let mapping: nestdex_lerobot::Mapping = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_written_mapping.json")).unwrap(),
    )
    .unwrap();
    let opts = nestdex_lerobot::ImportOptions {
        mapping: Some(mapping),
        ..Default::default()
    };
    let a = nestdex_lerobot::import(&fixtures().join("lerobot_written"), &dir.join("v30"), &opts)
        .unwrap();
    let b = nestdex_lerobot::import(
        &fixtures().join("lerobot_written_v21"),
        &dir.join("v21"),
        &opts,
    )
    .unwrap();
    assert_eq!(
        (a.codebase_version.as_str(), b.codebase_version.as_str()),
        ("v3.0", "v2.1")
    );
    let (da, db) = (
        Dataset::open(dir.join("v30")).unwrap(),
        Dataset::open(dir.join("v21")).unwrap(),
    );
    assert_eq!(db.len(), 2);
    for e in 0..2 {
        let (ea, eb) = (da.episode(e).unwrap(), db.episode(e).unwrap());
        assert_eq!(ea, eb, "episode {e}");
        assert!(eb.metadata.contains_key("task"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The `ffmpeg` on PATH, or `None` with a message (CI sets `NESTDEX_REQUIRE_FFMPEG=1`, so
/// there a missing ffmpeg fails these tests instead of skipping them).
fn ffmpeg(test: &str) -> Option<nestdex_lerobot::Ffmpeg> {
    match nestdex_lerobot::Ffmpeg::on_path() {
        Ok(f) => Some(f),
        Err(e) if std::env::var_os("NESTDEX_REQUIRE_FFMPEG").is_some() => {
            panic!("{test}: {e}")
        }
        Err(_) => {
            eprintln!("{test}: skipped, no ffmpeg on PATH (.ci/run installs one)");
            None
        }
    }
}

/// Mean and largest absolute difference of two byte images.
fn pixel_error(a: &[u8], b: &[u8]) -> (f64, u8) {
    assert_eq!(a.len(), b.len());
    let d = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y));
    let (sum, max) = d.fold((0u64, 0u8), |(s, m), v| (s + v as u64, m.max(v)));
    (sum as f64 / a.len() as f64, max)
}

/// How the decoded frames compare with the recorded ones.
#[derive(Debug, Default)]
struct FrameErrors {
    /// The largest mean absolute error of a decoded frame against its recorded frame.
    worst_mean: f64,
    /// The largest error of any pixel.
    worst_pixel: u8,
    /// Interior frames whose decoded image is strictly closest to its own recorded frame
    /// (not the one before or after), and how many were compared.
    aligned: (usize, usize),
}

/// Exports the fixture collection with its camera as a video, checks the layout LeRobot reads
/// (no image column, the `info` block, each episode's file and span), imports it back (and
/// once more from LeRobot v2.1's layout of the same files) and compares the frames.
fn video_round_trip(
    ff: &nestdex_lerobot::Ffmpeg,
    codec: nestdex_lerobot::VideoCodec,
    crf: u8,
) -> FrameErrors {
    let dir = scratch(&format!("video-{}-{crf}", codec.name()));
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let mut video = nestdex_lerobot::VideoExport::new(codec, ff.clone());
    video.crf = crf;
    let opts = ExportOptions {
        video: Some(video),
        ..Default::default()
    };
    let out = dir.join("lerobot");
    let report = export(&ds, &out, &opts).unwrap();
    assert_eq!((report.videos, report.fps), (2, 20.0));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    let cam = &info["features"]["observation.images.wrist0"];
    assert_eq!(cam["dtype"], "video", "{cam}");
    assert_eq!(cam["shape"], serde_json::json!([16, 16, 3]));
    assert_eq!(cam["info"]["video.codec"], codec.name());
    assert_eq!(cam["info"]["video.fps"], 20);
    assert_eq!(
        info["video_path"],
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    );
    let data = read_parquet(&out.join("data/chunk-000/file-001.parquet"));
    assert!(
        data[0]
            .column_by_name("observation.images.wrist0")
            .is_none()
    );
    let episodes = read_parquet(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    let col = |name: &str| episodes[0].column_by_name(name).unwrap().clone();
    let file = col("videos/observation.images.wrist0/file_index");
    let file = file
        .as_any()
        .downcast_ref::<arrow_array::Int64Array>()
        .unwrap();
    assert_eq!(file.values().to_vec(), vec![0, 1]);
    let (to, len) = (
        col("videos/observation.images.wrist0/to_timestamp"),
        col("length"),
    );
    let to = to
        .as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap();
    let len = len
        .as_any()
        .downcast_ref::<arrow_array::Int64Array>()
        .unwrap();
    for e in 0..2 {
        assert_eq!(to.value(e), len.value(e) as f64 / 20.0);
        assert!(
            out.join(format!(
                "videos/observation.images.wrist0/chunk-000/file-{e:03}.mp4"
            ))
            .is_file()
        );
    }
    // Back: the same signals as the image export gives, frames within the codec's error.
    let import = |src: &Path, to: &Path| {
        let opts = nestdex_lerobot::ImportOptions {
            ffmpeg: Some(ff.clone()),
            ..Default::default()
        };
        nestdex_lerobot::import(src, to, &opts).unwrap();
        Dataset::open(to).unwrap()
    };
    let back = import(&out, &dir.join("back"));
    let mut errors = FrameErrors::default();
    for e in 0..2 {
        let (a, b) = (ds.episode(e).unwrap(), back.episode(e).unwrap());
        let s0 = a.cameras["wrist0"].steps()[0];
        let frames = (a.len() - s0).div_ceil(5);
        assert_eq!(b.len(), frames, "e{e}");
        let (ca, cb) = (&a.cameras["wrist0"], &b.cameras["wrist0"]);
        for t in 0..b.len() {
            let s = s0 + 5 * t;
            let f32s = |v: &[f64]| v.iter().map(|&x| x as f32 as f64).collect::<Vec<_>>();
            assert_eq!(
                b.pairs[0].hand_q.row(t),
                f32s(a.pairs[0].hand_q.row(s)).as_slice()
            );
            let (fa, fb) = (
                ca.frame(ca.latest_at(s).unwrap()).unwrap(),
                cb.frame(cb.latest_at(t).unwrap()).unwrap(),
            );
            let (mean, max) = pixel_error(fa, fb);
            errors.worst_mean = errors.worst_mean.max(mean);
            errors.worst_pixel = errors.worst_pixel.max(max);
            if t > 0 && t + 1 < b.len() {
                let before = ca.frame(ca.latest_at(s - 5).unwrap()).unwrap();
                let after = ca.frame(ca.latest_at(s + 5).unwrap()).unwrap();
                let closest = mean < pixel_error(before, fb).0 && mean < pixel_error(after, fb).0;
                errors.aligned.0 += usize::from(closest);
                errors.aligned.1 += 1;
            }
        }
    }
    // The same export in LeRobot v2.1's layout (one file per episode under
    // videos/chunk-000/<key>/episode_NNNNNN.mp4, episodes.jsonl) gives the same frames.
    let v21 = dir.join("v21");
    std::fs::rename(&out, &v21).unwrap();
    let mut info = info;
    info["codebase_version"] = "v2.1".into();
    info["video_path"] =
        "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4".into();
    std::fs::write(v21.join("meta/info.json"), info.to_string()).unwrap();
    let key = "observation.images.wrist0";
    std::fs::create_dir_all(v21.join(format!("videos/chunk-000/{key}"))).unwrap();
    let mut jsonl = String::new();
    for e in 0..2 {
        std::fs::rename(
            v21.join(format!("videos/{key}/chunk-000/file-{e:03}.mp4")),
            v21.join(format!("videos/chunk-000/{key}/episode_{e:06}.mp4")),
        )
        .unwrap();
        jsonl.push_str(&format!(
            "{{\"episode_index\": {e}, \"length\": {}}}\n",
            len.value(e)
        ));
    }
    std::fs::write(v21.join("meta/episodes.jsonl"), jsonl).unwrap();
    std::fs::remove_dir_all(v21.join("meta/episodes")).unwrap();
    let again = import(&v21, &dir.join("again"));
    for e in 0..2 {
        let (b, c) = (back.episode(e).unwrap(), again.episode(e).unwrap());
        assert_eq!(b.cameras["wrist0"], c.cameras["wrist0"], "e{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
    errors
}

#[test]
fn cameras_round_trip_as_av1_and_h264_videos() {
    let Some(ff) = ffmpeg("cameras_round_trip_as_av1_and_h264_videos") else {
        return;
    };
    use nestdex_lerobot::{LEROBOT_CRF, VideoCodec};
    for codec in [VideoCodec::Av1, VideoCodec::H264] {
        // Near-lossless: the decoded frames are the ones recorded at their steps (closer to
        // them than to their neighbours; a frame off by one would be closest to a neighbour),
        // within yuv420p's halved chroma (the sim's saturated 16 × 16 frames lose most there).
        let fine = video_round_trip(&ff, codec, 4);
        eprintln!("{} crf 4: {fine:?}", codec.name());
        assert!(fine.aligned.1 >= 18, "{fine:?}");
        assert!(
            fine.aligned.0 * 10 >= fine.aligned.1 * 9,
            "{}: {fine:?}",
            codec.name()
        );
        assert!(fine.worst_mean < 6.0, "{}: {fine:?}", codec.name());
        assert!(
            fine.worst_mean > 0.0,
            "a lossy codec gave identical frames: nothing decoded?"
        );
        // LeRobot's quality: coarser (on 16 × 16 frames the encoders repeat barely changed
        // frames), never another picture.
        let coarse = video_round_trip(&ff, codec, LEROBOT_CRF);
        eprintln!("{} crf {LEROBOT_CRF}: {coarse:?}", codec.name());
        assert!(coarse.worst_mean < 16.0, "{}: {coarse:?}", codec.name());
        assert!(
            coarse.worst_mean > fine.worst_mean,
            "{coarse:?} vs {fine:?}"
        );
    }
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// A video dataset LeRobot itself wrote (tests/fixtures/make_lerobot_video.py: two episodes in
/// one AV1 file, the second starting at 0.45 s): every state and action it put in, and each
/// frame as LeRobot's own loader decodes it.
#[test]
fn a_video_dataset_lerobot_wrote_imports_frame_for_frame() {
    let Some(ff) = ffmpeg("a_video_dataset_lerobot_wrote_imports_frame_for_frame") else {
        return;
    };
    let dir = scratch("written-video");
    let mapping: nestdex_lerobot::Mapping = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_written_mapping.json")).unwrap(),
    )
    .unwrap();
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_written_video_expected.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(expected["from_timestamp"][1], 0.45);
    let src = fixtures().join("lerobot_written_video");
    let opts = nestdex_lerobot::ImportOptions {
        mapping: Some(mapping),
        ffmpeg: Some(ff),
        ..Default::default()
    };
    let report = nestdex_lerobot::import(&src, &dir.join("task"), &opts).unwrap();
    assert_eq!((report.episodes, report.steps), (2, 15));
    assert_eq!(report.cameras, vec!["wrist".to_string()]);
    let ds = Dataset::open(dir.join("task")).unwrap();
    let (mut vs_lerobot, mut vs_recorded) = (0u8, 0.0f64);
    for (e, want) in expected["episodes"].as_array().unwrap().iter().enumerate() {
        let ep = ds.episode(e).unwrap();
        let state = want["state"].as_array().unwrap();
        assert_eq!(ep.len(), state.len());
        let v = |row: &serde_json::Value, i: usize| row[i].as_f64().unwrap() as f32;
        let hand: Vec<f32> = ep.pairs[0]
            .hand_q
            .row(ep.len() - 1)
            .iter()
            .map(|&x| x as f32)
            .collect();
        let last = &state[ep.len() - 1];
        assert_eq!(hand, [v(last, 2), v(last, 3), v(last, 4)]);
        let cam = &ep.cameras["wrist"];
        for t in 0..ep.len() {
            let got = cam.frame(cam.latest_at(t).unwrap()).unwrap();
            let lerobot = unhex(want["decoded"][t].as_str().unwrap());
            let recorded = unhex(want["image"][t].as_str().unwrap());
            vs_lerobot = vs_lerobot.max(pixel_error(got, &lerobot).1);
            vs_recorded = vs_recorded.max(pixel_error(got, &recorded).0);
        }
    }
    eprintln!(
        "largest pixel difference to LeRobot's decode {vs_lerobot}, largest mean error to the recorded frames {vs_recorded:.2}"
    );
    // Both decoders read the same AV1 frames; they differ only in YUV → RGB rounding.
    assert!(vs_lerobot <= 1, "{vs_lerobot}");
    assert!(vs_recorded < 8.0, "{vs_recorded}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// LeRobot 0.4.4 read the committed `--video` export (tests/fixtures/check_lerobot.py wrote
/// `lerobot_check_video.json`): every signal equal, its decoded frames committed. A fresh
/// export writes the same tables, and nestdex's decoder gives LeRobot's frames.
#[test]
fn the_video_export_is_what_lerobot_read() {
    let Some(ff) = ffmpeg("the_video_export_is_what_lerobot_read") else {
        return;
    };
    let check: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("lerobot_check_video.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(check["ok"], true);
    for k in ["observation.state", "action", "timestamp", "nestdex.clutch"] {
        assert_eq!(check["max_abs_error"][k], 0.0, "{k}");
    }
    let key = "observation.images.wrist0";
    let mean = check["mean_abs_error"][key].as_f64().unwrap();
    assert!(mean > 0.0 && mean < 0.04, "{mean}");
    let lerobot: Vec<Vec<u8>> = check["decoded"][key]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| unhex(h.as_str().unwrap()))
        .collect();
    assert_eq!(lerobot.len(), 24);
    let dir = scratch("video-check");
    // nestdex's decoder on the files LeRobot read.
    let opts = nestdex_lerobot::ImportOptions {
        ffmpeg: Some(ff.clone()),
        ..Default::default()
    };
    let committed = fixtures().join("export_video");
    nestdex_lerobot::import(&committed, &dir.join("back"), &opts).unwrap();
    let decoded = |ds: &Dataset| -> Vec<Vec<u8>> {
        (0..ds.len())
            .flat_map(|e| {
                let ep = ds.episode(e).unwrap();
                let cam = ep.cameras["wrist0"].clone();
                (0..ep.len())
                    .map(|t| cam.frame(cam.latest_at(t).unwrap()).unwrap().to_vec())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let ours = decoded(&Dataset::open(dir.join("back")).unwrap());
    let worst = ours
        .iter()
        .zip(&lerobot)
        .map(|(a, b)| pixel_error(a, b).1)
        .max()
        .unwrap();
    assert_eq!(ours.len(), lerobot.len());
    assert!(
        worst <= 1,
        "largest difference to LeRobot's decode: {worst}"
    );
    // A fresh export of the same collection: the same tables, the same pictures.
    let out = dir.join("export");
    let ds = Dataset::open(fixtures().join("collection")).unwrap();
    let video = nestdex_lerobot::VideoExport::new(nestdex_lerobot::VideoCodec::Av1, ff.clone());
    let o = ExportOptions {
        video: Some(video),
        ..Default::default()
    };
    export(&ds, &out, &o).unwrap();
    let names = files(&committed);
    assert_eq!(files(&out), names);
    for name in &names {
        let (a, b) = (out.join(name), committed.join(name));
        match name.extension().and_then(|e| e.to_str()) {
            Some("parquet") => assert_eq!(read_parquet(&a), read_parquet(&b), "{}", name.display()),
            Some("json") => {
                let j = |p: &Path| -> serde_json::Value {
                    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
                };
                assert_eq!(j(&a), j(&b), "{}", name.display());
            }
            _ => {}
        }
    }
    nestdex_lerobot::import(&out, &dir.join("again"), &opts).unwrap();
    let again = decoded(&Dataset::open(dir.join("again")).unwrap());
    let mean_change = again
        .iter()
        .zip(&ours)
        .map(|(a, b)| pixel_error(a, b).0)
        .fold(0.0f64, f64::max);
    // The same encoder gives the same frames; another ffmpeg build may round differently.
    assert!(mean_change < 1.0, "{mean_change}");
    std::fs::remove_dir_all(&dir).unwrap();
}
