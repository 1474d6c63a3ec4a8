//! Crash-safe file replacement: write a temp file in the same directory, fsync it, rename it over
//! the final name, fsync the directory.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Temp files are named `.{final name}.tmp-{pid}-{n}`; this marks them.
pub const TEMP_MARKER: &str = ".tmp-";

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// True for a file name this crate uses for temp files (`.{name}.tmp-{pid}-{n}`).
pub fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(TEMP_MARKER)
}

/// The temp path used while writing `path`.
fn temp_path(path: &Path) -> Result<PathBuf> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| Error::invalid(path, "file name", "has no UTF-8 file name"))?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    Ok(path.with_file_name(format!(".{name}{TEMP_MARKER}{}-{n}", std::process::id())))
}

/// The directory holding `path` (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Writes `bytes` to `path` atomically: after a crash at any point, `path` holds either its old
/// content (or does not exist) or all of `bytes`, never a prefix. A leftover temp file may
/// remain; readers ignore names matching [`is_temp_name`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path(path)?;
    let result = write_then_rename(&tmp, path, bytes);
    if result.is_err() {
        // Best effort: the temp file is garbage now; a failure to remove it is harmless.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_then_rename(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(tmp)
        .map_err(|e| Error::io(tmp, "creating temp file", e))?;
    f.write_all(bytes)
        .map_err(|e| Error::io(tmp, "writing temp file", e))?;
    f.sync_all()
        .map_err(|e| Error::io(tmp, "syncing temp file", e))?;
    drop(f);
    std::fs::rename(tmp, path).map_err(|e| Error::io(path, "renaming temp file into place", e))?;
    sync_dir(parent_dir(path))
}

/// Flushes a directory entry change (a rename, a new file) to disk.
pub fn sync_dir(dir: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| Error::io(dir, "syncing directory", e))
    }
    #[cfg(not(unix))]
    {
        // Directories cannot be opened as files here; the rename itself is atomic.
        let _ = dir;
        let _: Option<File> = None;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_recognised() {
        let p = temp_path(Path::new("d/episode_000001.safetensors")).unwrap();
        let name = p.file_name().unwrap().to_str().unwrap();
        assert!(
            name.starts_with(".episode_000001.safetensors.tmp-"),
            "{name}"
        );
        assert!(is_temp_name(name));
        assert!(!is_temp_name("episode_000001.safetensors"));
        assert_eq!(parent_dir(Path::new("x")), Path::new("."));
        assert_eq!(parent_dir(Path::new("a/x")), Path::new("a"));
    }
}
