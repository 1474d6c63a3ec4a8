//! Checkpoints written as a whole: a save killed at any filesystem operation, or failing on a
//! full disk at any write, leaves the previous checkpoint or the new one complete; a changed
//! file fails verification; a manifest cannot point outside its directory.

use std::path::{Path, PathBuf};

use nestdex_nn::{Checkpoint, CheckpointWriter, RealStorage, Storage};

/// Fails every operation from the `fail_at`-th on (0-based), as a crash there would stop
/// them; with `torn`, the failing write leaves half its bytes on disk first (a full disk).
struct Faulty {
    ops: usize,
    fail_at: usize,
    torn: bool,
}

impl Faulty {
    fn check(&mut self) -> std::io::Result<()> {
        let n = self.ops;
        self.ops += 1;
        if n >= self.fail_at {
            Err(std::io::Error::other(format!(
                "injected fault at operation {n}"
            )))
        } else {
            Ok(())
        }
    }
}

impl Storage for Faulty {
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        self.check()?;
        RealStorage.create_dir_all(dir)
    }
    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
        if self.ops >= self.fail_at && self.torn && self.ops == self.fail_at {
            std::fs::write(path, &bytes[..bytes.len() / 2])?;
        }
        self.check()?;
        RealStorage.write(path, bytes)
    }
    fn rename(&mut self, from: &Path, to: &Path) -> std::io::Result<()> {
        self.check()?;
        RealStorage.rename(from, to)
    }
    fn remove(&mut self, path: &Path) -> std::io::Result<()> {
        self.check()?;
        RealStorage.remove(path)
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nestdex-manifest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A checkpoint at `step` whose three files all encode the step.
fn writer(dir: &Path, step: usize) -> CheckpointWriter {
    let mut w = CheckpointWriter::new(dir, "test", step);
    w.json("config.json", &serde_json::json!({ "steps_done": step }))
        .unwrap();
    w.bytes("model.safetensors", vec![step as u8; 1000 + step]);
    w.bytes("stats.json", format!("[{step}]").into_bytes());
    w
}

/// The checkpoint in `dir` is complete and wholly of one step; returns it.
fn consistent_step(dir: &Path) -> Option<usize> {
    let ck = Checkpoint::open(dir).ok()?;
    ck.verify()
        .expect("every file the manifest names matches it");
    let step = ck.step()?;
    let cfg: serde_json::Value = ck.load_json("config.json").unwrap();
    assert_eq!(cfg["steps_done"], step);
    assert_eq!(
        ck.read("model.safetensors").unwrap(),
        vec![step as u8; 1000 + step]
    );
    assert_eq!(
        ck.read("stats.json").unwrap(),
        format!("[{step}]").into_bytes()
    );
    Some(step)
}

#[test]
fn a_save_killed_at_any_operation_leaves_the_old_or_the_new_checkpoint() {
    // How many operations a full save of step 40 over step 20 takes.
    let dir = tmp("count");
    writer(&dir, 20).commit().unwrap();
    let mut counter = Faulty {
        ops: 0,
        fail_at: usize::MAX,
        torn: false,
    };
    writer(&dir, 40).commit_to(&mut counter).unwrap();
    let total = counter.ops;
    // A directory, three files (write + rename each), the manifest (write + rename), and the
    // removal of the old step directory.
    assert_eq!(total, 1 + 3 * 2 + 2 + 1);
    assert_eq!(consistent_step(&dir), Some(40));
    let _ = std::fs::remove_dir_all(&dir);

    let mut seen = [0usize; 2];
    for torn in [false, true] {
        for fail_at in 0..total {
            let dir = tmp(&format!("kill-{fail_at}-{torn}"));
            writer(&dir, 20).commit().unwrap();
            let mut fs = Faulty {
                ops: 0,
                fail_at,
                torn,
            };
            let result = writer(&dir, 40).commit_to(&mut fs);
            let step = consistent_step(&dir).expect("a complete checkpoint after every fault");
            // Until the manifest's rename the old one stands; from it on, the new one.
            let renamed_manifest = fail_at > total - 2;
            assert_eq!(
                step,
                if renamed_manifest { 40 } else { 20 },
                "fault at {fail_at}"
            );
            assert_eq!(
                result.is_ok(),
                renamed_manifest,
                "fault at {fail_at}: {result:?}"
            );
            seen[usize::from(step == 40)] += 1;
            // The next save cleans up whatever the failed one left, and succeeds.
            writer(&dir, 60).commit().unwrap();
            assert_eq!(consistent_step(&dir), Some(60));
            let subdirs: Vec<_> = std::fs::read_dir(&dir)
                .unwrap()
                .flatten()
                .filter(|e| e.path().is_dir())
                .map(|e| e.file_name())
                .collect();
            assert_eq!(subdirs.len(), 1, "{subdirs:?}");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    assert!(seen[0] > 0 && seen[1] > 0, "{seen:?}");
}

#[test]
fn a_first_save_killed_early_leaves_no_checkpoint_and_no_error_on_open() {
    for fail_at in 0..8 {
        let dir = tmp(&format!("first-{fail_at}"));
        let mut fs = Faulty {
            ops: 0,
            fail_at,
            torn: true,
        };
        assert!(writer(&dir, 10).commit_to(&mut fs).is_err());
        // No manifest: nothing to resume, and no half checkpoint presented as one.
        if dir.exists() {
            assert!(Checkpoint::open(&dir).unwrap().manifest().is_none());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn changed_files_and_escaping_paths_are_refused_by_name() {
    let dir = tmp("tamper");
    writer(&dir, 5).commit().unwrap();
    let ck = Checkpoint::open(&dir).unwrap();
    // Truncated model.
    let model = ck.path("model.safetensors").unwrap();
    std::fs::write(&model, [5u8; 10]).unwrap();
    let e = ck.read("model.safetensors").unwrap_err().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("10 bytes"),
        "{e}"
    );
    // Same length, other contents.
    std::fs::write(&model, vec![6u8; 1005]).unwrap();
    let e = ck.verify().unwrap_err().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("SHA-256"),
        "{e}"
    );
    // A manifest naming a file outside the directory.
    let manifest = dir.join("checkpoint.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let evil = text.replace("step-5/stats.json", "../../etc/passwd");
    std::fs::write(&manifest, evil).unwrap();
    let e = Checkpoint::open(&dir).unwrap_err().to_string();
    assert!(
        e.contains("outside the checkpoint directory") && e.contains("stats.json"),
        "{e}"
    );
    // Unknown keys in a manifest are refused, naming them.
    let odd = text.replace("\"format\"", "\"formt\": 1, \"format\"");
    std::fs::write(&manifest, odd).unwrap();
    let e = Checkpoint::open(&dir).unwrap_err().to_string();
    assert!(e.contains("formt"), "{e}");
    // A file name with a path in it is refused before anything is written.
    let mut w = CheckpointWriter::new(&dir.join("new"), "test", 1);
    w.bytes("../x", vec![1]);
    assert!(
        w.commit()
            .unwrap_err()
            .to_string()
            .contains("plain file name")
    );
    assert!(!dir.join("new").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn saving_the_same_step_twice_never_overwrites_the_live_files() {
    let dir = tmp("same-step");
    writer(&dir, 7).commit().unwrap();
    let first = Checkpoint::open(&dir).unwrap().path("stats.json").unwrap();
    let mut w = CheckpointWriter::new(&dir, "test", 7);
    w.json("config.json", &serde_json::json!({ "steps_done": 7 }))
        .unwrap();
    w.bytes("model.safetensors", vec![7u8; 1007]);
    w.bytes("stats.json", b"[7]".to_vec());
    // Killed right after the new directory and the first file: the live files are untouched.
    let mut fs = Faulty {
        ops: 0,
        fail_at: 3,
        torn: false,
    };
    assert!(w.commit_to(&mut fs).is_err());
    assert_eq!(consistent_step(&dir), Some(7));
    w.commit().unwrap();
    let second = Checkpoint::open(&dir).unwrap().path("stats.json").unwrap();
    assert_ne!(first, second);
    assert_eq!(consistent_step(&dir), Some(7));
    let _ = std::fs::remove_dir_all(&dir);
}
