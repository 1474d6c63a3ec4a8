//! [`Dataset`]: a directory of `dataset.json` and `episode_NNNNNN.safetensors` files.

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::atomic::{is_temp_name, sync_dir, write_atomic};
use crate::description::{DatasetDescription, SCHEMA_VERSION};
use crate::episode::Episode;
use crate::error::{Error, Result};

/// The description file's name inside a dataset directory.
pub const DATASET_FILE: &str = "dataset.json";

/// The file name of episode `index`: `episode_{index:06}.safetensors`.
pub fn episode_file_name(index: usize) -> String {
    format!("episode_{index:06}.safetensors")
}

/// The episode index of a canonical episode file name, `None` for any other name.
pub fn parse_episode_file_name(name: &str) -> Option<usize> {
    let digits = name
        .strip_prefix("episode_")?
        .strip_suffix(".safetensors")?;
    if digits.len() < 6 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let index: usize = digits.parse().ok()?;
    (episode_file_name(index) == name).then_some(index)
}

/// A dataset directory opened for reading and appending.
///
/// Episodes are numbered 0, 1, … without gaps; episode i lives in
/// [`episode_file_name(i)`](episode_file_name). Every file is written atomically, so a crash
/// leaves at most a stray temp file (`.episode_….tmp-…`), which [`Dataset::open`] ignores. One
/// writer at a time.
#[derive(Clone, Debug)]
pub struct Dataset {
    dir: PathBuf,
    description: DatasetDescription,
    len: usize,
}

/// A summary of a dataset, as `nestdex dataset info` prints it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetInfo {
    /// Dataset name.
    pub name: String,
    /// Schema version.
    pub schema_version: u32,
    /// Number of episodes.
    pub episodes: usize,
    /// Control steps over all episodes.
    pub total_steps: usize,
    /// Shortest episode length (`None` without episodes).
    pub min_len: Option<usize>,
    /// Longest episode length (`None` without episodes).
    pub max_len: Option<usize>,
    /// Mean episode length (`None` without episodes).
    pub mean_len: Option<f64>,
    /// Episodes labelled successful.
    pub successes: usize,
    /// Episodes labelled failed.
    pub failures: usize,
    /// Episodes without a success label.
    pub unlabelled: usize,
    /// Names of the skills active at some step of some episode, in skill-index order.
    pub skills_seen: Vec<String>,
    /// Camera frames over all episodes and cameras.
    pub frames: usize,
    /// Events over all episodes.
    pub events: usize,
    /// Bytes of `dataset.json` and the episode files.
    pub bytes_on_disk: u64,
    /// Leftover temp files from interrupted writes (ignored; safe to delete).
    pub stray_temp_files: usize,
}

impl fmt::Display for DatasetInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "dataset '{}' (schema {})",
            self.name, self.schema_version
        )?;
        writeln!(f, "  episodes:      {}", self.episodes)?;
        writeln!(f, "  total steps:   {}", self.total_steps)?;
        match (self.min_len, self.max_len, self.mean_len) {
            (Some(lo), Some(hi), Some(mean)) => {
                writeln!(f, "  length:        min {lo}, max {hi}, mean {mean:.1}")?
            }
            _ => writeln!(f, "  length:        -")?,
        }
        writeln!(
            f,
            "  outcome:       {} success, {} failure, {} unlabelled",
            self.successes, self.failures, self.unlabelled
        )?;
        let skills = if self.skills_seen.is_empty() {
            "-".to_string()
        } else {
            self.skills_seen.join(", ")
        };
        writeln!(f, "  skills seen:   {skills}")?;
        writeln!(f, "  frames:        {}", self.frames)?;
        writeln!(f, "  events:        {}", self.events)?;
        write!(f, "  bytes on disk: {}", self.bytes_on_disk)?;
        if self.stray_temp_files > 0 {
            write!(
                f,
                "\n  stray temp files (interrupted writes): {}",
                self.stray_temp_files
            )?;
        }
        Ok(())
    }
}

impl Dataset {
    /// Creates a dataset in `dir` (created if needed), writing `dataset.json` atomically. Fails
    /// if `dir` already holds a `dataset.json` or episode files.
    pub fn create(dir: impl AsRef<Path>, description: DatasetDescription) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let json_path = dir.join(DATASET_FILE);
        description.validate_at(&json_path)?;
        if dir.exists() && !dir.is_dir() {
            return Err(Error::invalid(
                &dir,
                "dataset",
                "is a file, not a directory (a dataset is a directory: give a new path)",
            ));
        }
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, "creating directory", e))?;
        if json_path.exists() {
            return Err(Error::invalid(
                &json_path,
                "dataset",
                "already exists (open it instead of creating it)",
            ));
        }
        let count = scan(&dir)?.0.len();
        if count > 0 {
            return Err(Error::invalid(
                &dir,
                "dataset",
                format!("directory already holds {count} episode file(s) but no {DATASET_FILE}"),
            ));
        }
        let text = description.to_json()?;
        write_atomic(&json_path, text.as_bytes())?;
        if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            // Make the new directory's own entry durable too (best effort on odd parents).
            let _ = sync_dir(parent);
        }
        Ok(Dataset {
            dir,
            description,
            len: 0,
        })
    }

    /// Opens the dataset in `dir`: reads and validates `dataset.json` (schema version first) and
    /// counts the episode files, which must be numbered 0 … n − 1 without gaps. Temp files and
    /// other names are ignored. Episode contents are checked when read.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let description = DatasetDescription::load(&dir.join(DATASET_FILE))?;
        let len = contiguous(&dir, &scan(&dir)?.0)?;
        Ok(Dataset {
            dir,
            description,
            len,
        })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The description from `dataset.json`.
    pub fn description(&self) -> &DatasetDescription {
        &self.description
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no episodes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The path of episode `index` (which need not exist yet).
    pub fn episode_path(&self, index: usize) -> PathBuf {
        self.dir.join(episode_file_name(index))
    }

    /// Validates `episode` against the description and writes it atomically as the next
    /// episode; returns its index. Nothing is written when validation fails.
    pub fn append(&mut self, episode: &Episode) -> Result<usize> {
        let index = self.len;
        let path = self.episode_path(index);
        let bytes = episode.to_safetensors_as(&self.description, &path)?;
        if path.exists() {
            return Err(Error::invalid(
                &path,
                "episode index",
                "the file already exists (another writer appended to this dataset?)",
            ));
        }
        write_atomic(&path, &bytes)?;
        self.len += 1;
        Ok(index)
    }

    /// Reads and validates episode `index`.
    pub fn episode(&self, index: usize) -> Result<Episode> {
        if index >= self.len {
            return Err(Error::OutOfRange {
                what: "episode",
                index,
                len: self.len,
            });
        }
        Episode::read(&self.episode_path(index), &self.description)
    }

    /// The episodes in order, each read and validated when the iterator reaches it.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Result<Episode>> + '_ {
        (0..self.len).map(move |i| self.episode(i))
    }

    /// Reads every episode (the first error stops the read).
    pub fn load_all(&self) -> Result<Vec<Episode>> {
        self.iter().collect()
    }

    /// Reads every episode and summarises the dataset; the first unreadable episode is an error
    /// naming its file.
    pub fn info(&self) -> Result<DatasetInfo> {
        let json_path = self.dir.join(DATASET_FILE);
        let mut bytes_on_disk = file_len(&json_path)?;
        let (mut total, mut lo, mut hi) = (0usize, usize::MAX, 0usize);
        let (mut successes, mut failures, mut unlabelled) = (0, 0, 0);
        let (mut frames, mut events) = (0, 0);
        let mut skills = BTreeSet::new();
        for i in 0..self.len {
            bytes_on_disk += file_len(&self.episode_path(i))?;
            let ep = self.episode(i)?;
            let t = ep.len();
            total += t;
            lo = lo.min(t);
            hi = hi.max(t);
            match ep.success {
                Some(true) => successes += 1,
                Some(false) => failures += 1,
                None => unlabelled += 1,
            }
            frames += ep.cameras.values().map(|c| c.len()).sum::<usize>();
            events += ep.events.len();
            for rec in &ep.pairs {
                if let Some(s) = &rec.skill {
                    skills.extend(s.iter().filter_map(|&k| usize::try_from(k).ok()));
                }
            }
        }
        let (_, stray) = scan(&self.dir)?;
        let some = self.len > 0;
        Ok(DatasetInfo {
            name: self.description.name.clone(),
            schema_version: SCHEMA_VERSION,
            episodes: self.len,
            total_steps: total,
            min_len: some.then_some(lo),
            max_len: some.then_some(hi),
            mean_len: some.then(|| total as f64 / self.len as f64),
            successes,
            failures,
            unlabelled,
            skills_seen: skills
                .into_iter()
                .filter_map(|k| self.description.skills.get(k).cloned())
                .collect(),
            frames,
            events,
            bytes_on_disk,
            stray_temp_files: stray,
        })
    }
}

fn file_len(path: &Path) -> Result<u64> {
    std::fs::metadata(path)
        .map(|m| m.len())
        .map_err(|e| Error::io(path, "reading file size", e))
}

/// The sorted indices of the episode files in `dir` and the number of stray temp files.
fn scan(dir: &Path) -> Result<(Vec<usize>, usize)> {
    let mut indices = Vec::new();
    let mut stray = 0;
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, "listing directory", e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, "listing directory", e))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if is_temp_name(name) {
            stray += 1;
        } else if let Some(i) = parse_episode_file_name(name) {
            indices.push(i);
        }
    }
    indices.sort_unstable();
    Ok((indices, stray))
}

/// Checks that sorted episode `indices` are 0 … n − 1 and returns n.
fn contiguous(dir: &Path, indices: &[usize]) -> Result<usize> {
    for (expected, &i) in indices.iter().enumerate() {
        if i != expected {
            return Err(Error::invalid(
                dir.join(episode_file_name(expected)),
                "episode numbering",
                format!(
                    "is missing, but {} exists (episodes must be numbered 0 … n − 1 without gaps)",
                    episode_file_name(i)
                ),
            ));
        }
    }
    Ok(indices.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_file_names() {
        assert_eq!(episode_file_name(3), "episode_000003.safetensors");
        assert_eq!(episode_file_name(1234567), "episode_1234567.safetensors");
        assert_eq!(
            parse_episode_file_name("episode_000003.safetensors"),
            Some(3)
        );
        assert_eq!(
            parse_episode_file_name("episode_1234567.safetensors"),
            Some(1234567)
        );
        assert_eq!(parse_episode_file_name("episode_3.safetensors"), None);
        assert_eq!(parse_episode_file_name("episode_0000003.safetensors"), None);
        assert_eq!(parse_episode_file_name("episode_00000a.safetensors"), None);
        assert_eq!(
            parse_episode_file_name(".episode_000003.safetensors.tmp-1-0"),
            None
        );
    }
}
