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
