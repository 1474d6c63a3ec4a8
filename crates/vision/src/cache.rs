//! The embedding cache: a frozen encoder embeds every frame of one camera of a dataset once;
//! outer-policy training then reads the stored tokens instead of running the encoder.
//!
//! ## Layout
//!
//! `DATASET/embeddings/{camera}.{key}.safetensors`, where `key` is the FNV-1a 64 (16 hex
//! digits) of the encoder's [identity](CacheableEncoder::identity). One file per camera and
//! encoder, written atomically (`nestdex_data::atomic::write_atomic`). Tensors, per episode `i`
//! with frames (`{i:06}` zero-padded):
//!
//! * `episode_{i}/tokens`: F32 `[frames, token_count, token_dim]`;
//! * `episode_{i}/steps`: I64 `[frames]`, the control step of each frame.
//!
//! The safetensors metadata key `nestdex.embeddings` holds a JSON header: `format`
//! (`"nestdex-embeddings"`), `version` (1), the full encoder `identity`, `camera`,
//! `token_count`, `token_dim`, and per dataset episode its `frames` and `fingerprint` — the
//! FNV-1a 64 of the camera's frame count, height, width, steps and pixel bytes.
//!
//! ## Staleness
//!
//! A cache entry is used only if the file's identity and camera equal the encoder's, its token
//! shape equals the encoder's, and the episode at the same index has the same frame count and
//! fingerprint now. [`EmbeddingCache::build_or_load`] re-embeds exactly the episodes that fail
//! this (new, changed or re-recorded episodes; all of them after any header mismatch), drops
//! entries past the dataset's end, rewrites the file when anything changed and says so in its
//! [`CacheReport`]. [`EmbeddingCache::open`] is the strict reader for training: any mismatch is
//! an error naming the file and the first stale episode; it never embeds.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nestdex_core::{Error, ImageEncoder, ImageView, Result, Tokens};
use nestdex_data::{CameraFrames, Dataset};
use serde::{Deserialize, Serialize};

use crate::hash::{Fnv1a64, fnv1a64};

/// The directory inside a dataset that holds embedding caches.
pub const CACHE_DIR: &str = "embeddings";
/// The metadata key of the cache header.
pub const HEADER_KEY: &str = "nestdex.embeddings";
/// The `format` value of the header.
pub const FORMAT: &str = "nestdex-embeddings";
/// The header version this crate writes and reads.
pub const VERSION: u32 = 1;
/// Frames per encoder call while building.
pub const BUILD_BATCH: usize = 8;

/// A frozen encoder whose tokens can be cached: an [`ImageEncoder`] with an identity string
/// that changes whenever its tokens could (weights, configuration, dtype, preprocessing, token
/// selection).
pub trait CacheableEncoder: ImageEncoder {
    /// Everything that determines the tokens, as one string.
    fn identity(&self) -> String;
    /// Embeds several images (the default calls [`ImageEncoder::encode`] on each).
    fn encode_batch(&mut self, images: &[ImageView<'_>]) -> Result<Vec<Tokens>> {
        images.iter().map(|im| self.encode(im)).collect()
    }
}

/// The cache header (the `nestdex.embeddings` metadata).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The encoder's identity.
    pub identity: String,
    /// The camera name.
    pub camera: String,
    /// Tokens per frame.
    pub token_count: usize,
    /// Values per token.
    pub token_dim: usize,
    /// One entry per dataset episode, in order.
    pub episodes: Vec<EpisodeEntry>,
}

/// What the cache knows about one episode.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// Frames of the camera in the episode.
    pub frames: usize,
    /// [`frames_fingerprint`] of those frames, 16 hex digits.
    pub fingerprint: String,
}

/// FNV-1a 64 over a camera's frames: frame count, height, width (u64 LE each), every step
/// (u64 LE) and every pixel byte.
pub fn frames_fingerprint(frames: &CameraFrames) -> u64 {
    let mut h = Fnv1a64::new();
    h.update_u64(frames.len() as u64)
        .update_u64(frames.height() as u64)
        .update_u64(frames.width() as u64);
    for &s in frames.steps() {
        h.update_u64(s as u64);
    }
    h.update(frames.images());
    h.finish()
}

/// The cache file of `camera` for an encoder of `identity` in `dataset_dir`.
pub fn cache_path(dataset_dir: impl AsRef<Path>, camera: &str, identity: &str) -> PathBuf {
    dataset_dir.as_ref().join(CACHE_DIR).join(format!(
        "{camera}.{:016x}.safetensors",
        fnv1a64(identity.as_bytes())
    ))
}

/// How [`EmbeddingCache::build_or_load`] got its tokens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CacheStatus {
    /// The file was fresh and used as it was.
    Fresh,
    /// No usable file: every episode was embedded (`reason` says why: absent, unreadable,
    /// another identity, another token shape).
    Built {
        /// Why nothing could be reused.
        reason: String,
    },
    /// Some episodes were reused, the listed ones were (re-)embedded, and the file rewritten.
    Updated {
        /// Indices of the episodes embedded now.
        stale: Vec<usize>,
        /// Entries dropped because the dataset has fewer episodes now.
        dropped: usize,
    },
}

/// What a build-or-load did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CacheReport {
    /// The cache file.
    pub path: PathBuf,
    /// How the tokens were obtained.
    pub status: CacheStatus,
    /// Episodes reused from the file.
    pub reused_episodes: usize,
    /// Frames embedded by this call.
    pub embedded_frames: usize,
}

/// One episode's cached tokens.
#[derive(Clone, Debug, PartialEq)]
struct EpisodeTokens {
    steps: Vec<usize>,
    fingerprint: u64,
    /// `frames · token_count · token_dim` values.
    data: Vec<f32>,
}

/// Cached tokens of every frame of one camera of a dataset, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct EmbeddingCache {
    path: PathBuf,
    identity: String,
    camera: String,
    token_count: usize,
    token_dim: usize,
    episodes: Vec<EpisodeTokens>,
}

fn data_err(e: nestdex_data::Error) -> Error {
    Error::backend("embedding cache: reading the dataset", e)
}

fn hex(v: u64) -> String {
    format!("{v:016x}")
}

/// The camera frames of every episode (empty frames when an episode has none).
fn dataset_frames(dataset: &Dataset, camera: &str) -> Result<Vec<CameraFrames>> {
    let desc = dataset.description();
    let Some(cam) = desc.cameras.iter().find(|c| c.name == camera) else {
        let names: Vec<&str> = desc.cameras.iter().map(|c| c.name.as_str()).collect();
        return Err(Error::Config(format!(
            "{}: the dataset has no camera '{camera}' (cameras: {})",
            dataset.dir().display(),
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        )));
    };
    let (h, w) = (cam.height, cam.width);
    dataset
        .iter()
        .map(|ep| {
            let mut ep = ep.map_err(data_err)?;
            Ok(ep
                .cameras
                .remove(camera)
                .unwrap_or_else(|| CameraFrames::new(h, w)))
        })
        .collect()
}

/// One stored episode: frame steps and tokens.
type Stored = (Vec<usize>, Vec<f32>);

/// Reads a cache file: header and tensors, checked against each other.
fn read_file(path: &Path) -> Result<(CacheHeader, Vec<Stored>)> {
    let ctx = || path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::backend(ctx(), e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::backend(ctx(), format!("not a valid safetensors file: {e}")))?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| Error::backend(ctx(), format!("not a valid safetensors file: {e}")))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(HEADER_KEY))
        .ok_or_else(|| Error::backend(ctx(), format!("no '{HEADER_KEY}' header")))?;
    let header: CacheHeader = serde_json::from_str(text)
        .map_err(|e| Error::backend(ctx(), format!("bad '{HEADER_KEY}' header: {e}")))?;
    if header.format != FORMAT || header.version != VERSION {
        return Err(Error::backend(
            ctx(),
            format!(
                "format '{}' version {}, expected '{FORMAT}' version {VERSION}",
                header.format, header.version
            ),
        ));
    }
    let per_frame = header.token_count * header.token_dim;
    let mut episodes = Vec::with_capacity(header.episodes.len());
    for (i, entry) in header.episodes.iter().enumerate() {
        if entry.frames == 0 {
            episodes.push((Vec::new(), Vec::new()));
            continue;
        }
        let tname = format!("episode_{i:06}/tokens");
        let sname = format!("episode_{i:06}/steps");
        let missing = |n: &str| Error::backend(ctx(), format!("missing tensor '{n}'"));
        let tv = st.tensor(&tname).map_err(|_| missing(&tname))?;
        let sv = st.tensor(&sname).map_err(|_| missing(&sname))?;
        let want = [entry.frames, header.token_count, header.token_dim];
        if tv.dtype() != safetensors::Dtype::F32 || tv.shape() != want {
            return Err(Error::Shape {
                what: format!("{}: tensor '{tname}'", ctx()),
                expected: format!("F32 {want:?}"),
                got: format!("{:?} {:?}", tv.dtype(), tv.shape()),
            });
        }
        if sv.dtype() != safetensors::Dtype::I64 || sv.shape() != [entry.frames] {
            return Err(Error::Shape {
                what: format!("{}: tensor '{sname}'", ctx()),
                expected: format!("I64 [{}]", entry.frames),
                got: format!("{:?} {:?}", sv.dtype(), sv.shape()),
            });
        }
        let data: Vec<f32> = tv
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        debug_assert_eq!(data.len(), entry.frames * per_frame);
        let steps: Vec<usize> = sv
            .data()
            .chunks_exact(8)
            .map(|b| {
                let v = i64::from_le_bytes(b.try_into().expect("8 bytes"));
                usize::try_from(v).unwrap_or(usize::MAX)
            })
            .collect();
        episodes.push((steps, data));
    }
    Ok((header, episodes))
}

impl EmbeddingCache {
    /// Loads the cache of `camera` for `encoder` in `dataset_dir`, embedding what is missing or
    /// stale (see the module documentation) in batches of [`BUILD_BATCH`] frames and rewriting
    /// the file if anything changed. A header that cannot be read, another identity or another
    /// token shape rebuilds everything; the report says which case happened.
    pub fn build_or_load<E: CacheableEncoder + ?Sized>(
        dataset_dir: impl AsRef<Path>,
        camera: &str,
        encoder: &mut E,
    ) -> Result<(EmbeddingCache, CacheReport)> {
        Self::build_or_load_showing(dataset_dir, camera, encoder, false)
    }

    /// [`build_or_load`](Self::build_or_load) with a progress bar over the episodes on stderr
    /// when `progress` is on (and stderr is a terminal).
    pub fn build_or_load_showing<E: CacheableEncoder + ?Sized>(
        dataset_dir: impl AsRef<Path>,
        camera: &str,
        encoder: &mut E,
        progress: bool,
    ) -> Result<(EmbeddingCache, CacheReport)> {
        let dir = dataset_dir.as_ref();
        let dataset = Dataset::open(dir).map_err(data_err)?;
        let frames = dataset_frames(&dataset, camera)?;
        let identity = encoder.identity();
        let (count, dim) = (encoder.token_count(), encoder.token_dim());
        let path = cache_path(dir, camera, &identity);

        // What can be reused, per episode index.
        let mut old: HashMap<usize, EpisodeTokens> = HashMap::new();
        let mut old_len = 0;
        let reason = if !path.exists() {
            Some("no cache file".to_string())
        } else {
            match read_file(&path) {
                Err(e) => Some(format!("unreadable cache file ({e})")),
                Ok((h, _)) if h.identity != identity => {
                    Some(format!("cache built by another encoder ({})", h.identity))
                }
                Ok((h, _)) if h.camera != camera => {
                    Some(format!("cache built for camera '{}'", h.camera))
                }
                Ok((h, _)) if (h.token_count, h.token_dim) != (count, dim) => Some(format!(
                    "cache holds {}×{} tokens, the encoder makes {count}×{dim}",
                    h.token_count, h.token_dim
                )),
                Ok((h, eps)) => {
                    old_len = h.episodes.len();
                    for (i, (entry, (steps, data))) in h.episodes.iter().zip(eps).enumerate() {
                        if let Ok(fp) = u64::from_str_radix(&entry.fingerprint, 16) {
                            old.insert(
                                i,
                                EpisodeTokens {
                                    steps,
                                    fingerprint: fp,
                                    data,
                                },
                            );
                        }
                    }
                    None
                }
            }
        };

        let mut episodes = Vec::with_capacity(frames.len());
        let mut stale = Vec::new();
        let mut embedded_frames = 0;
        let bar = nestdex_nn::CountProgress::new(
            &format!("embedding {camera}"),
            frames.len() as u64,
            progress,
        );
        for (i, cam) in frames.iter().enumerate() {
            let fp = frames_fingerprint(cam);
            match old.remove(&i) {
                Some(e) if e.fingerprint == fp && e.steps == cam.steps() => episodes.push(e),
                _ => {
                    stale.push(i);
                    embedded_frames += cam.len();
                    episodes.push(embed_episode(encoder, cam, fp, (count, dim))?);
                }
            }
            bar.inc(format!("{embedded_frames} frames embedded"));
        }
        drop(bar);
        let cache = EmbeddingCache {
            path: path.clone(),
            identity,
            camera: camera.to_string(),
            token_count: count,
            token_dim: dim,
            episodes,
        };
        let dropped = old_len.saturating_sub(frames.len());
        let status = match reason {
            Some(reason) => CacheStatus::Built { reason },
            None if stale.is_empty() && dropped == 0 => CacheStatus::Fresh,
            None => CacheStatus::Updated { stale, dropped },
        };
        if status != CacheStatus::Fresh {
            cache.write()?;
        }
        let reused_episodes = cache.episodes.len()
            - match &status {
                CacheStatus::Fresh => 0,
                CacheStatus::Built { .. } => cache.episodes.len(),
                CacheStatus::Updated { stale, .. } => stale.len(),
            };
        Ok((
            cache,
            CacheReport {
                path,
                status,
                reused_episodes,
                embedded_frames,
            },
        ))
    }

    /// Opens the cache of `camera` for an encoder of `identity` and checks it against the
    /// dataset as it is now, without embedding anything: a missing file, another identity, a
    /// different episode count or any episode whose frames changed is an error naming the file
    /// (and the episode).
    pub fn open(dataset_dir: impl AsRef<Path>, camera: &str, identity: &str) -> Result<Self> {
        let dir = dataset_dir.as_ref();
        let dataset = Dataset::open(dir).map_err(data_err)?;
        let frames = dataset_frames(&dataset, camera)?;
        let path = cache_path(dir, camera, identity);
        let stale = |why: String| {
            Error::State(format!(
                "{}: stale embedding cache: {why} (rebuild it with EmbeddingCache::build_or_load)",
                path.display()
            ))
        };
        if !path.exists() {
            return Err(stale("no cache file for this encoder and camera".into()));
        }
        let (header, data) = read_file(&path)?;
        if header.identity != identity {
            return Err(stale(format!(
                "built by encoder '{}', expected '{identity}'",
                header.identity
            )));
        }
        if header.camera != camera {
            return Err(stale(format!("built for camera '{}'", header.camera)));
        }
        if header.episodes.len() != frames.len() {
            return Err(stale(format!(
                "holds {} episodes, the dataset has {}",
                header.episodes.len(),
                frames.len()
            )));
        }
        let mut episodes = Vec::with_capacity(frames.len());
        for (i, ((entry, (steps, data)), cam)) in
            header.episodes.iter().zip(data).zip(&frames).enumerate()
        {
            let fp = frames_fingerprint(cam);
            if entry.frames != cam.len() || entry.fingerprint != hex(fp) || steps != cam.steps() {
                return Err(stale(format!(
                    "episode {i}: camera '{camera}' frames changed since the cache was built ({} frames, fingerprint {}; now {} frames, fingerprint {})",
                    entry.frames,
                    entry.fingerprint,
                    cam.len(),
                    hex(fp)
                )));
            }
            episodes.push(EpisodeTokens {
                steps,
                fingerprint: fp,
                data,
            });
        }
        Ok(EmbeddingCache {
            path,
            identity: header.identity,
            camera: header.camera,
            token_count: header.token_count,
            token_dim: header.token_dim,
            episodes,
        })
    }

    fn write(&self) -> Result<()> {
        let per_frame = self.token_count * self.token_dim;
        let header = CacheHeader {
            format: FORMAT.into(),
            version: VERSION,
            identity: self.identity.clone(),
            camera: self.camera.clone(),
            token_count: self.token_count,
            token_dim: self.token_dim,
            episodes: self
                .episodes
                .iter()
                .map(|e| EpisodeEntry {
                    frames: e.steps.len(),
                    fingerprint: hex(e.fingerprint),
                })
                .collect(),
        };
        let mut bytes: Vec<(String, Vec<usize>, safetensors::Dtype, Vec<u8>)> = Vec::new();
        for (i, e) in self.episodes.iter().enumerate() {
            let n = e.steps.len();
            if n == 0 {
                continue;
            }
            debug_assert_eq!(e.data.len(), n * per_frame);
            bytes.push((
                format!("episode_{i:06}/tokens"),
                vec![n, self.token_count, self.token_dim],
                safetensors::Dtype::F32,
                e.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ));
            bytes.push((
                format!("episode_{i:06}/steps"),
                vec![n],
                safetensors::Dtype::I64,
                e.steps
                    .iter()
                    .flat_map(|&s| (s as i64).to_le_bytes())
                    .collect(),
            ));
        }
        let views = bytes
            .iter()
            .map(|(name, shape, dtype, data)| {
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), data)
                    .map(|v| (name.clone(), v))
            })
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::backend(self.path.display().to_string(), e))?;
        let meta = HashMap::from([(
            HEADER_KEY.to_string(),
            serde_json::to_string(&header).expect("header serialises"),
        )]);
        let file = safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::backend(self.path.display().to_string(), e))?;
        if let Some(parent) = self.path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| Error::backend(parent.display().to_string(), e))?;
        }
        nestdex_data::atomic::write_atomic(&self.path, &file)
            .map_err(|e| Error::backend("embedding cache: writing", e))
    }

    /// The cache file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The identity of the encoder that made the tokens.
    pub fn identity(&self) -> &str {
        &self.identity
    }

    /// The camera.
    pub fn camera(&self) -> &str {
        &self.camera
    }

    /// Tokens per frame.
    pub fn token_count(&self) -> usize {
        self.token_count
    }

    /// Values per token.
    pub fn token_dim(&self) -> usize {
        self.token_dim
    }

    /// Values per frame (`token_count · token_dim`).
    pub fn frame_len(&self) -> usize {
        self.token_count * self.token_dim
    }

    /// Number of episodes.
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Frames of `episode` (0 past the end).
    pub fn frames(&self, episode: usize) -> usize {
        self.episodes.get(episode).map_or(0, |e| e.steps.len())
    }

    /// The control steps of `episode`'s frames.
    pub fn steps(&self, episode: usize) -> Option<&[usize]> {
        self.episodes.get(episode).map(|e| e.steps.as_slice())
    }

    /// Tokens of frame `frame` of `episode`, `token_count · token_dim` values row-major.
    pub fn tokens(&self, episode: usize, frame: usize) -> Option<&[f32]> {
        let e = self.episodes.get(episode)?;
        let n = self.frame_len();
        (frame < e.steps.len()).then(|| &e.data[frame * n..(frame + 1) * n])
    }

    /// Tokens of the latest frame taken at or before control `step` (what `OuterSamples`
    /// shows the policy at that step); `None` before the first frame.
    pub fn tokens_at_step(&self, episode: usize, step: usize) -> Option<&[f32]> {
        let e = self.episodes.get(episode)?;
        let frame = e.steps.partition_point(|&s| s <= step).checked_sub(1)?;
        self.tokens(episode, frame)
    }

    /// Copies [`tokens_at_step`](Self::tokens_at_step) into `out` (no allocation: the
    /// training hot path).
    pub fn fill_at_step(&self, episode: usize, step: usize, out: &mut [f32]) -> Result<()> {
        if out.len() != self.frame_len() {
            return Err(Error::len_mismatch(
                "cached token buffer",
                self.frame_len(),
                out.len(),
            ));
        }
        let t = self.tokens_at_step(episode, step).ok_or_else(|| {
            Error::Insufficient(format!(
                "episode {episode} has no '{}' frame at or before step {step}",
                self.camera
            ))
        })?;
        out.copy_from_slice(t);
        Ok(())
    }
}

fn embed_episode<E: CacheableEncoder + ?Sized>(
    encoder: &mut E,
    cam: &CameraFrames,
    fingerprint: u64,
    (count, dim): (usize, usize),
) -> Result<EpisodeTokens> {
    let mut data = Vec::with_capacity(cam.len() * count * dim);
    let frames: Vec<ImageView<'_>> = (0..cam.len())
        .map(|i| ImageView {
            width: cam.width(),
            height: cam.height(),
            rgb: cam.frame(i).expect("frame in range"),
        })
        .collect();
    for batch in frames.chunks(BUILD_BATCH) {
        for t in encoder.encode_batch(batch)? {
            if (t.count, t.dim) != (count, dim) || t.data.len() != count * dim {
                return Err(Error::Shape {
                    what: "encoder tokens for the embedding cache".into(),
                    expected: format!("{count}×{dim}"),
                    got: format!("{}×{} ({} values)", t.count, t.dim, t.data.len()),
                });
            }
            data.extend_from_slice(&t.data);
        }
    }
    Ok(EpisodeTokens {
        steps: cam.steps().to_vec(),
        fingerprint,
        data,
    })
}
