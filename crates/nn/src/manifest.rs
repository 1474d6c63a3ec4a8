//! Checkpoints written as a whole: a directory's files for one training step go into a
//! step-named subdirectory, and a manifest (`checkpoint.json`: kind, step, and each file's size
//! and SHA-256) is replaced atomically last. A reader — or a crash at any point of a save —
//! finds the previous checkpoint or the new one complete, never a mixture; a file that was
//! changed or truncated after the save fails verification on load, naming the file.
//!
//! ```
//! use nestdex_nn::{Checkpoint, CheckpointWriter};
//!
//! let dir = std::env::temp_dir().join(format!("nestdex-manifest-doc-{}", std::process::id()));
//! let mut w = CheckpointWriter::new(&dir, "example", 20);
//! w.json("config.json", &serde_json::json!({"width": 8}))?;
//! w.bytes("weights.bin", vec![1, 2, 3]);
//! w.commit()?;
//! let ck = Checkpoint::open(&dir)?;
//! assert_eq!((ck.kind(), ck.step()), (Some("example"), Some(20)));
//! assert_eq!(ck.read("weights.bin")?, vec![1, 2, 3]);
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), nestdex_nn::Error>(())
//! ```

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

/// The manifest's file name inside a checkpoint directory.
pub const MANIFEST_FILE: &str = "checkpoint.json";

/// The manifest format this crate writes.
pub const MANIFEST_FORMAT: u32 = 1;

/// One file of a checkpoint.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestEntry {
    /// Where it is stored, relative to the checkpoint directory.
    pub path: String,
    /// Its size in bytes.
    pub bytes: u64,
    /// Its SHA-256, lower-case hex.
    pub sha256: String,
}

/// The contents of `checkpoint.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: u32,
    /// What the checkpoint holds ("inner", "outer", "hvae", …).
    pub kind: String,
    /// Optimiser steps (or epochs) done when it was written.
    pub step: usize,
    /// Each file by its logical name (`config.json`, `model.safetensors`, …).
    pub files: BTreeMap<String, ManifestEntry>,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// The filesystem operations a save is made of, so that tests can fail any one of them (a
/// crash or a full disk at that point). [`RealStorage`] is the implementation for real use.
pub trait Storage {
    /// Creates a directory and its parents.
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()>;
    /// Writes a new file with `bytes` and flushes it to the disk.
    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()>;
    /// Renames `from` to `to` (replacing `to`) and flushes the directory.
    fn rename(&mut self, from: &Path, to: &Path) -> std::io::Result<()>;
    /// Removes a file or a directory tree.
    fn remove(&mut self, path: &Path) -> std::io::Result<()>;
}

/// [`Storage`] on the real filesystem, with `fsync` of files and directories.
#[derive(Clone, Copy, Debug, Default)]
pub struct RealStorage;

impl Storage for RealStorage {
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)
    }

    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
        let mut f = std::fs::File::create(path)?;
        f.write_all(bytes)?;
        f.sync_all()
    }

    fn rename(&mut self, from: &Path, to: &Path) -> std::io::Result<()> {
        std::fs::rename(from, to)?;
        if let Some(dir) = to.parent() {
            // Make the rename itself durable (not supported everywhere: best effort).
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }

    fn remove(&mut self, path: &Path) -> std::io::Result<()> {
        if path.is_dir() {
            std::fs::remove_dir_all(path)
        } else {
            std::fs::remove_file(path)
        }
    }
}

/// Collects the files of one checkpoint and writes them as a whole ([`commit`](Self::commit)).
/// Nothing touches the disk before `commit`; the directory is created then.
#[derive(Debug)]
pub struct CheckpointWriter {
    dir: PathBuf,
    kind: String,
    step: usize,
    files: BTreeMap<String, Vec<u8>>,
}

impl CheckpointWriter {
    /// A checkpoint of `kind` at `step`, to be written into `dir`.
    pub fn new(dir: &Path, kind: &str, step: usize) -> Self {
        CheckpointWriter {
            dir: dir.to_path_buf(),
            kind: kind.to_string(),
            step,
            files: BTreeMap::new(),
        }
    }

    /// Adds a file with these bytes under its logical name (a plain file name).
    pub fn bytes(&mut self, name: &str, bytes: Vec<u8>) -> &mut Self {
        self.files.insert(name.to_string(), bytes);
        self
    }

    /// Adds a value as pretty JSON.
    pub fn json<T: Serialize>(&mut self, name: &str, value: &T) -> Result<&mut Self> {
        let text =
            serde_json::to_string_pretty(value).map_err(|e| io_err(&self.dir.join(name), e))?;
        Ok(self.bytes(name, text.into_bytes()))
    }

    /// Adds named tensors as a safetensors file.
    pub fn tensors(&mut self, name: &str, tensors: &HashMap<String, Tensor>) -> Result<&mut Self> {
        let bytes = safetensors::serialize(tensors, None).map_err(|e| {
            io_err(
                &self.dir.join(name),
                format!("cannot serialise tensors: {e}"),
            )
        })?;
        Ok(self.bytes(name, bytes))
    }

    /// Writes the checkpoint on the real filesystem; see [`commit_to`](Self::commit_to).
    pub fn commit(&self) -> Result<Manifest> {
        self.commit_to(&mut RealStorage)
    }

    /// Writes every file into a new step-named subdirectory (each through a temporary name),
    /// then replaces the manifest atomically, then removes what the manifest no longer names
    /// (older step directories, and files of the old unversioned layout that the new manifest
    /// names). A failure at any operation leaves the previous manifest and everything it names
    /// in place.
    pub fn commit_to(&self, fs: &mut dyn Storage) -> Result<Manifest> {
        for name in self.files.keys() {
            if name.is_empty()
                || name.contains(['/', '\\'])
                || name == MANIFEST_FILE
                || name.starts_with('.')
            {
                return Err(Error::Config(format!(
                    "checkpoint file name '{name}' must be a plain file name other than {MANIFEST_FILE}"
                )));
            }
        }
        let live = read_manifest(&self.dir).ok().flatten();
        // A fresh subdirectory: never one the live manifest points into.
        let mut sub = format!("step-{}", self.step);
        let mut k = 1;
        while live.as_ref().is_some_and(|m| {
            m.files
                .values()
                .any(|e| e.path.starts_with(&format!("{sub}/")))
        }) {
            sub = format!("step-{}.{k}", self.step);
            k += 1;
        }
        let sub_dir = self.dir.join(&sub);
        fs.create_dir_all(&sub_dir)
            .map_err(|e| io_err(&sub_dir, e))?;
        let mut files = BTreeMap::new();
        for (name, bytes) in &self.files {
            let path = sub_dir.join(name);
            let tmp = sub_dir.join(format!(".{name}.tmp"));
            fs.write(&tmp, bytes).map_err(|e| io_err(&path, e))?;
            fs.rename(&tmp, &path).map_err(|e| io_err(&path, e))?;
            files.insert(
                name.clone(),
                ManifestEntry {
                    path: format!("{sub}/{name}"),
                    bytes: bytes.len() as u64,
                    sha256: sha256_hex(bytes),
                },
            );
        }
        let manifest = Manifest {
            format: MANIFEST_FORMAT,
            kind: self.kind.clone(),
            step: self.step,
            files,
        };
        let text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| io_err(&self.dir.join(MANIFEST_FILE), e))?;
        let path = self.dir.join(MANIFEST_FILE);
        let tmp = self.dir.join(format!(".{MANIFEST_FILE}.tmp"));
        fs.write(&tmp, text.as_bytes())
            .map_err(|e| io_err(&path, e))?;
        fs.rename(&tmp, &path).map_err(|e| io_err(&path, e))?;
        // Clean-up: failures here lose nothing (the new manifest is in place).
        if let Ok(entries) = std::fs::read_dir(&self.dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                let stale_step = name.starts_with("step-") && name != sub && entry.path().is_dir();
                let old_layout = self.files.contains_key(&name) && entry.path().is_file();
                if stale_step || old_layout {
                    let _ = fs.remove(&entry.path());
                }
            }
        }
        Ok(manifest)
    }
}

/// Reads `dir/checkpoint.json` (None when there is none).
pub fn read_manifest(dir: &Path) -> Result<Option<Manifest>> {
    let path = dir.join(MANIFEST_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path, e)),
    };
    let m: Manifest = serde_json::from_str(&text).map_err(|e| Error::Checkpoint {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    if m.format != MANIFEST_FORMAT {
        return Err(Error::Checkpoint {
            path: path.display().to_string(),
            message: format!(
                "manifest format {} (this build reads {MANIFEST_FORMAT})",
                m.format
            ),
        });
    }
    for (name, e) in &m.files {
        let p = Path::new(&e.path);
        if p.is_absolute()
            || p.components()
                .any(|c| !matches!(c, std::path::Component::Normal(_)))
        {
            return Err(Error::Checkpoint {
                path: path.display().to_string(),
                message: format!(
                    "file '{name}' is stored at '{}', outside the checkpoint directory",
                    e.path
                ),
            });
        }
    }
    Ok(Some(m))
}

/// A checkpoint directory opened for reading: with a manifest, every file read is checked
/// against its recorded size and hash; without one (a directory written by hand, or by an
/// older version), files are read by their plain names unverified.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    dir: PathBuf,
    manifest: Option<Manifest>,
}

impl Checkpoint {
    /// Opens `dir`: reads and checks its manifest if it has one.
    pub fn open(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(io_err(dir, "no such checkpoint directory"));
        }
        Ok(Checkpoint {
            dir: dir.to_path_buf(),
            manifest: read_manifest(dir)?,
        })
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest (None: an unversioned directory).
    pub fn manifest(&self) -> Option<&Manifest> {
        self.manifest.as_ref()
    }

    /// The manifest's kind.
    pub fn kind(&self) -> Option<&str> {
        self.manifest.as_ref().map(|m| m.kind.as_str())
    }

    /// The manifest's step.
    pub fn step(&self) -> Option<usize> {
        self.manifest.as_ref().map(|m| m.step)
    }

    /// Whether the checkpoint has a file of this logical name.
    pub fn has(&self, name: &str) -> bool {
        match &self.manifest {
            Some(m) => m.files.contains_key(name),
            None => self.dir.join(name).is_file(),
        }
    }

    /// Where the file `name` is stored (unverified).
    pub fn path(&self, name: &str) -> Result<PathBuf> {
        match &self.manifest {
            Some(m) => m
                .files
                .get(name)
                .map(|e| self.dir.join(&e.path))
                .ok_or_else(|| Error::Checkpoint {
                    path: self.dir.join(MANIFEST_FILE).display().to_string(),
                    message: format!("the checkpoint has no '{name}'"),
                }),
            None => Ok(self.dir.join(name)),
        }
    }

    /// The bytes of file `name`, checked against the manifest's size and hash.
    pub fn read(&self, name: &str) -> Result<Vec<u8>> {
        let path = self.path(name)?;
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        if let Some(e) = self.manifest.as_ref().and_then(|m| m.files.get(name)) {
            if bytes.len() as u64 != e.bytes {
                return Err(Error::Checkpoint {
                    path: path.display().to_string(),
                    message: format!(
                        "{} bytes, the manifest recorded {} (truncated or replaced after the save)",
                        bytes.len(),
                        e.bytes
                    ),
                });
            }
            if sha256_hex(&bytes) != e.sha256 {
                return Err(Error::Checkpoint {
                    path: path.display().to_string(),
                    message: "contents differ from the manifest's SHA-256 (changed after the save)"
                        .into(),
                });
            }
        }
        Ok(bytes)
    }

    /// Where file `name` is stored, after checking its size and hash (for readers that open
    /// the file themselves).
    pub fn verified_path(&self, name: &str) -> Result<PathBuf> {
        self.read(name)?;
        self.path(name)
    }

    /// Checks every file the manifest names (sizes and hashes).
    pub fn verify(&self) -> Result<()> {
        if let Some(m) = &self.manifest {
            for name in m.files.keys() {
                self.read(name)?;
            }
        }
        Ok(())
    }

    /// File `name` parsed as JSON (verified).
    pub fn load_json<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        let path = self.path(name)?;
        let bytes = self.read(name)?;
        serde_json::from_slice(&bytes).map_err(|e| Error::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }

    /// File `name` as safetensors, every tensor onto `device` (verified).
    pub fn load_tensors(&self, name: &str, device: &Device) -> Result<HashMap<String, Tensor>> {
        let path = self.path(name)?;
        let bytes = self.read(name)?;
        crate::checkpoint::tensors_from_bytes(&bytes, &path, device)
    }
}
