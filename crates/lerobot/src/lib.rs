//! # nestdex-lerobot
//!
//! NestDex datasets as [LeRobot](https://github.com/huggingface/lerobot) datasets (codebase
//! v3.0) and back: [`import`] reads a LeRobot dataset into NestDex episodes (so the inner and
//! outer policies train on a team's LeRobot demonstrations), and [`export`] writes a NestDex
//! collection for LeRobot's policies and the Hugging Face Hub:
//!
//! ```text
//! OUT/meta/info.json                           features, fps, counts, path templates
//! OUT/meta/stats.json                          min/max/mean/std/count/q01…q99 per feature
//! OUT/meta/tasks.parquet                       task string → task_index
//! OUT/meta/episodes/chunk-000/file-000.parquet one row per episode (length, data file, frame range)
//! OUT/data/chunk-CCC/file-FFF.parquet          one file per episode (chunks of 1000 files)
//! OUT/videos/<camera>/chunk-CCC/file-FFF.mp4   with ExportOptions::video, one per episode
//! ```
//!
//! Video features go through an `ffmpeg` executable ([`video::Ffmpeg`], found on `PATH`),
//! with LeRobot's own encoder settings (AV1 by default); [`import`] decodes them the same way.
//!
//! ## What a LeRobot frame holds
//!
//! LeRobot has one `fps`; NestDex records at the control rate (100 Hz for the paper's robots)
//! and its cameras slower (20 Hz). A frame is exported every `stride = control rate / fps`
//! control steps (`fps` must divide the control rate; default: the slowest camera's rate, or
//! the control rate without cameras), from the first step at which every camera has a frame.
//! For the frame at control step s:
//!
//! * `observation.state` (float32): per arm–hand pair, `[arm_q, arm_effort, hand_q,
//!   hand_effort]` measured at s (what NestDex's outer policy reads), named
//!   `<pair>.<signal>.<joint>`;
//! * `action` (float32): per pair, `[arm_command, hand_command]` **sent at step s + 1** — the
//!   first command after observation s, NestDex's own training convention (observation t ↔
//!   command t + 1; the last step repeats its own command). Skill demonstrations record no
//!   commands: their action is the measured `hand_q` at s + 1, the inner policy's target;
//! * `observation.images.<camera>`: the camera's latest frame at or before s, as a PNG (LeRobot's
//!   `image` feature);
//! * `timestamp` = frame_index / fps (LeRobot checks frames against its fps), `frame_index`,
//!   `episode_index`, `index`, `task_index` (the episode's `task` metadata, else the dataset's
//!   name);
//! * NestDex's own signals as extra features: `nestdex.time` (float64, the recorded time from
//!   the episode's first exported step), `nestdex.clutch` (float32, per pair), `nestdex.skill`
//!   and `nestdex.exec` (int64, per pair; −1: none), `nestdex.event` (int64: the code of the
//!   last event recorded in the frame's control steps, −1: none) and `nestdex.success` (int64:
//!   1 success, 0 failure, −1 not labelled).
//!
//! Features a dataset does not record (no arm, no clutch) are left out. The export is written
//! into a scratch directory beside `OUT` and renamed into place, so `OUT` is either absent or
//! whole; an existing `OUT` is refused.
//!
//! ```
//! use nestdex_data::{Dataset, DatasetDescription, Episode, PairDescription, Signal};
//! use nestdex_lerobot::{ExportOptions, export};
//!
//! let root = std::env::temp_dir().join(format!("nestdex-lerobot-doc-{}", std::process::id()));
//! let desc = DatasetDescription {
//!     name: "pinch demos".into(),
//!     control_rate_hz: 100.0,
//!     pairs: vec![PairDescription {
//!         name: "right".into(),
//!         hand_joints: vec!["j0".into(), "j1".into()],
//!         arm_joints: vec![],
//!     }],
//!     skills: vec!["pinch".into()],
//!     cameras: vec![],
//!     meta: Default::default(),
//! };
//! let mut ds = Dataset::create(root.join("demos"), desc)?;
//! let time: Vec<f64> = (0..50).map(|t| t as f64 / 100.0).collect();
//! let q = Signal::from_fn(50, 2, |t, j| 0.01 * t as f64 + j as f64);
//! ds.append(&Episode::skill_demo(time, q, Signal::zeros(50, 2)))?;
//!
//! // 50 Hz: every second control step is a LeRobot frame.
//! let opts = ExportOptions { fps: Some(50.0), ..Default::default() };
//! let report = export(&ds, &root.join("lerobot"), &opts)?;
//! assert_eq!((report.frames, report.stride), (25, 2));
//! assert!(root.join("lerobot/meta/info.json").is_file());
//! assert!(root.join("lerobot/data/chunk-000/file-000.parquet").is_file());
//! // A rate that does not divide the control rate is refused by name.
//! let bad = ExportOptions { fps: Some(30.0), ..Default::default() };
//! assert!(export(&ds, &root.join("x"), &bad).unwrap_err().to_string().contains("does not divide"));
//! # std::fs::remove_dir_all(&root).ok();
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod import;
mod parquet_out;
mod stats;
pub mod video;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nestdex_data::{CameraFrames, Dataset, DatasetDescription, Episode, META_TASK};
use serde::Serialize;
use serde_json::{Value, json};

pub use import::{ImportKind, ImportOptions, ImportReport, Mapping, PairMapping, import};
pub use stats::FeatureStats;
pub use video::{Ffmpeg, LEROBOT_CRF, VideoCodec};

/// The LeRobot codebase version written.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Data files per chunk directory (LeRobot's default `chunks_size`).
pub const CHUNK_SIZE: usize = 1000;

/// Everything that can go wrong exporting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The NestDex dataset could not be read.
    #[error(transparent)]
    Data(#[from] nestdex_data::Error),
    /// A file could not be written.
    #[error("{path}: {message}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The options or the dataset do not allow an export; the message names why.
    #[error("{0}")]
    Invalid(String),
    /// A video feature was asked for and no `ffmpeg` is on `PATH`.
    #[error(
        "video features need an ffmpeg executable and none is on PATH (install it: `apt install \
         ffmpeg`, or `pip install imageio-ffmpeg` and link the binary it ships as `ffmpeg` into \
         a directory on PATH)"
    )]
    FfmpegNotFound,
    /// Encoding or decoding a video file failed.
    #[error("video {path}: {message}")]
    Video {
        /// The video file.
        path: PathBuf,
        /// What went wrong (ffmpeg's own message where it gave one).
        message: String,
    },
    /// Parquet encoding failed.
    #[error("writing {path}: {message}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        message: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |e| Error::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// How to export.
#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// LeRobot's frame rate (Hz); it must divide the control rate. Default: the slowest
    /// camera's rate, or the control rate without cameras.
    pub fps: Option<f64>,
    /// `robot_type` in `info.json` (default "nestdex").
    pub robot_type: Option<String>,
    /// Write the cameras as MP4 video features instead of PNG image features.
    pub video: Option<VideoExport>,
}

/// How cameras are written as videos.
#[derive(Clone, Debug)]
pub struct VideoExport {
    /// The codec.
    pub codec: VideoCodec,
    /// Constant quality (ffmpeg's `-crf`; lower is closer to the recorded frames).
    pub crf: u8,
    /// The encoder.
    pub ffmpeg: Ffmpeg,
}

impl VideoExport {
    /// `codec` at LeRobot's quality ([`LEROBOT_CRF`]) through `ffmpeg`.
    pub fn new(codec: VideoCodec, ffmpeg: Ffmpeg) -> Self {
        VideoExport {
            codec,
            crf: LEROBOT_CRF,
            ffmpeg,
        }
    }
}

/// What [`export`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ExportReport {
    /// The LeRobot dataset's directory.
    pub out: PathBuf,
    /// Episodes written.
    pub episodes: usize,
    /// Frames written.
    pub frames: usize,
    /// LeRobot's fps.
    pub fps: f64,
    /// Control steps per frame.
    pub stride: usize,
    /// The features, as named in `info.json`.
    pub features: Vec<String>,
    /// The tasks, by task_index.
    pub tasks: Vec<String>,
    /// Video files written (one per camera and episode; 0 with image features).
    pub videos: usize,
}

/// One feature column of the data files.
#[derive(Clone, Debug)]
pub(crate) enum Column {
    /// float32 values, `width` per frame (shape `[width]`; a scalar column when 1).
    F32 { width: usize, values: Vec<f32> },
    /// float64 scalars.
    F64(Vec<f64>),
    /// int64 values, `width` per frame (a scalar column when 1).
    I64 { width: usize, values: Vec<i64> },
    /// PNG images, with a histogram of each channel's 8-bit values over them.
    Image {
        pngs: Vec<Vec<u8>>,
        hist: Box<[[u64; 256]; 3]>,
    },
    /// RGB frames for a video file (not a column of the data files), with the same histogram.
    Video {
        rgb: Vec<u8>,
        frames: usize,
        hist: Box<[[u64; 256]; 3]>,
        codec: VideoCodec,
        fps: f64,
    },
}

/// A feature: its name, LeRobot dtype/shape/names and its column.
pub(crate) struct Feature {
    pub name: String,
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub names: Option<Vec<String>>,
    pub column: Column,
}

/// The stride from the options and the description.
fn stride_of(desc: &DatasetDescription, opts: &ExportOptions) -> Result<(f64, usize)> {
    let rate = desc.control_rate_hz;
    let fps = match opts.fps {
        Some(f) => f,
        None => desc
            .cameras
            .iter()
            .map(|c| c.fps)
            .fold(None, |m: Option<f64>, f| Some(m.map_or(f, |m| m.min(f))))
            .unwrap_or(rate),
    };
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::Invalid(format!(
            "--fps must be a positive number (got {fps})"
        )));
    }
    let stride = (rate / fps).round();
    if stride < 1.0 || ((rate / stride) - fps).abs() > 1e-9 * fps {
        return Err(Error::Invalid(format!(
            "--fps {fps} does not divide the control rate {rate} Hz (LeRobot has one frame rate; \
             a frame is every control-rate/fps steps): try {}",
            divisors(rate).join(", ")
        )));
    }
    Ok((fps, stride as usize))
}

fn divisors(rate: f64) -> Vec<String> {
    let r = rate.round() as usize;
    (1..=r.min(1000))
        .filter(|k| r.is_multiple_of(*k))
        .map(|k| format!("{}", r / k))
        .take(8)
        .collect()
}

/// Joint names of one pair's signal, `<pair>.<signal>.<joint>`.
fn names(pair: &str, signal: &str, joints: &[String]) -> Vec<String> {
    joints
        .iter()
        .map(|j| format!("{pair}.{signal}.{j}"))
        .collect()
}

/// The frames of one episode: control steps s₀, s₀ + stride, … < T.
fn frame_steps(ep: &Episode, desc: &DatasetDescription, stride: usize) -> Vec<usize> {
    let first = desc
        .cameras
        .iter()
        .filter_map(|c| ep.cameras.get(&c.name))
        .map(|f| f.steps().first().copied().unwrap_or(usize::MAX))
        .max()
        .unwrap_or(0);
    (first..ep.len()).step_by(stride).collect()
}

/// PNG bytes of one RGB frame.
fn encode_png(h: usize, w: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| Error::Invalid(format!("PNG encoding: {e}"));
        let mut writer = enc.write_header().map_err(err)?;
        writer.write_image_data(rgb).map_err(err)?;
    }
    Ok(out)
}

fn camera_frame(cam: &CameraFrames, step: usize) -> Option<&[u8]> {
    cam.latest_at(step).and_then(|i| cam.frame(i))
}

/// Builds the feature columns of one episode (`episode_index` e, global index from `offset`;
/// cameras as PNG images, or as raw frames for a video file when `video` names a codec).
fn episode_features(
    ep: &Episode,
    desc: &DatasetDescription,
    steps: &[usize],
    (fps, video): (f64, Option<VideoCodec>),
    e: usize,
    offset: usize,
    task_index: usize,
) -> Result<Vec<Feature>> {
    let n = steps.len();
    let last = ep.len().saturating_sub(1);
    let mut state_names = Vec::new();
    let mut action_names = Vec::new();
    let mut state = vec![Vec::<f32>::new(); n];
    let mut action = vec![Vec::<f32>::new(); n];
    let push =
        |rows: &mut Vec<Vec<f32>>, sig: &nestdex_data::Signal, at: &dyn Fn(usize) -> usize| {
            for (r, &s) in rows.iter_mut().zip(steps) {
                r.extend(sig.row(at(s)).iter().map(|&v| v as f32));
            }
        };
    let now = |s: usize| s;
    let next = |s: usize| (s + 1).min(last);
    for (pd, pr) in desc.pairs.iter().zip(&ep.pairs) {
        let p = pd.name.as_str();
        if let Some(a) = &pr.arm_q {
            push(&mut state, a, &now);
            state_names.extend(names(p, "arm_q", &pd.arm_joints));
        }
        if let Some(a) = &pr.arm_effort {
            push(&mut state, a, &now);
            state_names.extend(names(p, "arm_effort", &pd.arm_joints));
        }
        push(&mut state, &pr.hand_q, &now);
        state_names.extend(names(p, "hand_q", &pd.hand_joints));
        push(&mut state, &pr.hand_effort, &now);
        state_names.extend(names(p, "hand_effort", &pd.hand_joints));
        if let Some(a) = &pr.arm_command {
            push(&mut action, a, &next);
            action_names.extend(names(p, "arm_command", &pd.arm_joints));
        }
        match &pr.hand_command {
            Some(h) => {
                push(&mut action, h, &next);
                action_names.extend(names(p, "hand_command", &pd.hand_joints));
            }
            None => {
                push(&mut action, &pr.hand_q, &next);
                action_names.extend(names(p, "hand_q_next", &pd.hand_joints));
            }
        }
    }
    let flat = |rows: Vec<Vec<f32>>| rows.into_iter().flatten().collect::<Vec<f32>>();
    let mut features = vec![
        Feature {
            name: "observation.state".into(),
            dtype: "float32",
            shape: vec![state_names.len()],
            names: Some(state_names.clone()),
            column: Column::F32 {
                width: state_names.len(),
                values: flat(state),
            },
        },
        Feature {
            name: "action".into(),
            dtype: "float32",
            shape: vec![action_names.len()],
            names: Some(action_names.clone()),
            column: Column::F32 {
                width: action_names.len(),
                values: flat(action),
            },
        },
    ];
    for cam in &desc.cameras {
        let Some(frames) = ep.cameras.get(&cam.name) else {
            return Err(Error::Invalid(format!(
                "an episode has no frames of camera '{}'",
                cam.name
            )));
        };
        let mut pngs = Vec::with_capacity(if video.is_some() { 0 } else { n });
        let mut raw = Vec::new();
        let mut hist = Box::new([[0u64; 256]; 3]);
        for &s in steps {
            let rgb = camera_frame(frames, s).ok_or_else(|| {
                Error::Invalid(format!("camera '{}' has no frame at step {s}", cam.name))
            })?;
            for px in rgb.chunks_exact(3) {
                for (c, &v) in px.iter().enumerate() {
                    hist[c][v as usize] += 1;
                }
            }
            match video {
                Some(_) => raw.extend_from_slice(rgb),
                None => pngs.push(encode_png(frames.height(), frames.width(), rgb)?),
            }
        }
        let column = match video {
            Some(codec) => Column::Video {
                rgb: raw,
                frames: n,
                hist,
                codec,
                fps,
            },
            None => Column::Image { pngs, hist },
        };
        features.push(Feature {
            name: format!("observation.images.{}", cam.name),
            dtype: if video.is_some() { "video" } else { "image" },
            shape: vec![frames.height(), frames.width(), 3],
            names: Some(vec!["height".into(), "width".into(), "channels".into()]),
            column,
        });
    }
    let pair_names: Vec<String> = desc.pairs.iter().map(|p| p.name.clone()).collect();
    let t0 = steps.first().map_or(0.0, |&s| ep.time[s]);
    features.push(Feature {
        name: "nestdex.time".into(),
        dtype: "float64",
        shape: vec![1],
        names: None,
        column: Column::F64(steps.iter().map(|&s| ep.time[s] - t0).collect()),
    });
    if ep.pairs.iter().all(|p| p.clutch.is_some()) {
        let values = steps
            .iter()
            .flat_map(|&s| {
                ep.pairs
                    .iter()
                    .map(move |p| p.clutch.as_ref().unwrap()[s] as f32)
            })
            .collect();
        features.push(Feature {
            name: "nestdex.clutch".into(),
            dtype: "float32",
            shape: vec![ep.pairs.len()],
            names: Some(pair_names.clone()),
            column: Column::F32 {
                width: ep.pairs.len(),
                values,
            },
        });
    }
    fn skill(p: &nestdex_data::PairRecord) -> Option<&Vec<i64>> {
        p.skill.as_ref()
    }
    fn exec(p: &nestdex_data::PairRecord) -> Option<&Vec<i64>> {
        p.exec.as_ref()
    }
    type Get = fn(&nestdex_data::PairRecord) -> Option<&Vec<i64>>;
    for (name, get) in [
        ("nestdex.skill", skill as Get),
        ("nestdex.exec", exec as Get),
    ] {
        if ep.pairs.iter().all(|p| get(p).is_some()) {
            let values = steps
                .iter()
                .flat_map(|&s| ep.pairs.iter().map(move |p| get(p).unwrap()[s]))
                .collect();
            features.push(Feature {
                name: name.into(),
                dtype: "int64",
                shape: vec![ep.pairs.len()],
                names: Some(pair_names.clone()),
                column: Column::I64 {
                    width: ep.pairs.len(),
                    values,
                },
            });
        }
    }
    // The last event in each frame's control steps (s − stride, s].
    let mut event = vec![-1i64; n];
    for ev in &ep.events {
        let code = ev
            .kind
            .code()
            .unwrap_or(nestdex_data::EventKind::OTHER_BASE);
        if let Some(k) = steps.iter().position(|&s| s >= ev.step) {
            event[k] = code;
        }
    }
    features.push(scalar_i64("nestdex.event", event));
    let success = match ep.success {
        Some(true) => 1,
        Some(false) => 0,
        None => -1,
    };
    features.push(scalar_i64("nestdex.success", vec![success; n]));
    features.push(Feature {
        name: "timestamp".into(),
        dtype: "float32",
        shape: vec![1],
        names: None,
        column: Column::F32 {
            width: 1,
            values: (0..n).map(|i| (i as f64 / fps) as f32).collect(),
        },
    });
    features.push(scalar_i64("frame_index", (0..n as i64).collect()));
    features.push(scalar_i64("episode_index", vec![e as i64; n]));
    features.push(scalar_i64(
        "index",
        (offset as i64..(offset + n) as i64).collect(),
    ));
    features.push(scalar_i64("task_index", vec![task_index as i64; n]));
    Ok(features)
}

fn scalar_i64(name: &str, values: Vec<i64>) -> Feature {
    Feature {
        name: name.into(),
        dtype: "int64",
        shape: vec![1],
        names: None,
        column: Column::I64 { width: 1, values },
    }
}

/// `info.json`'s entry for a feature (a video's with the `info` block LeRobot writes).
fn feature_json(f: &Feature) -> Value {
    match &f.column {
        Column::Video { codec, fps, .. } => json!({
            "dtype": f.dtype, "shape": f.shape, "names": f.names,
            "info": {
                "video.height": f.shape[0],
                "video.width": f.shape[1],
                "video.codec": codec.name(),
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": false,
                "video.fps": fps_value(*fps),
                "video.channels": 3,
                "has_audio": false,
            }
        }),
        _ => json!({"dtype": f.dtype, "shape": f.shape, "names": f.names}),
    }
}

/// An fps as JSON: an integer when it is one (as LeRobot writes it).
fn fps_value(fps: f64) -> Value {
    if fps.fract() == 0.0 {
        json!(fps as u64)
    } else {
        json!(fps)
    }
}

/// Exports `dataset` as a LeRobot v3.0 dataset in `out` (which must not exist).
pub fn export(dataset: &Dataset, out: &Path, opts: &ExportOptions) -> Result<ExportReport> {
    if out.exists() {
        return Err(Error::Invalid(format!(
            "{} exists; the export writes a new directory (remove it or name another)",
            out.display()
        )));
    }
    let desc = dataset.description();
    let (fps, stride) = stride_of(desc, opts)?;
    if dataset.is_empty() {
        return Err(Error::Invalid(format!(
            "{} has no episodes to export",
            dataset.dir().display()
        )));
    }
    let mut report = whole_directory(out, |dir| write_all(dataset, dir, fps, stride, opts))?;
    report.out = out.to_path_buf();
    Ok(report)
}

/// Runs `write` on a fresh scratch directory beside `out` and renames it to `out` when it
/// succeeds (removing it when it fails), so `out` is absent or whole.
pub(crate) fn whole_directory<T>(out: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let scratch = scratch_beside(out)?;
    match write(&scratch) {
        Ok(v) => {
            std::fs::rename(&scratch, out).map_err(io(out))?;
            Ok(v)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            Err(e)
        }
    }
}

/// A fresh scratch directory path beside `out` (its parent created).
fn scratch_beside(out: &Path) -> Result<PathBuf> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let scratch = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(scratch)
}

fn write_all(
    dataset: &Dataset,
    dir: &Path,
    fps: f64,
    stride: usize,
    opts: &ExportOptions,
) -> Result<ExportReport> {
    let desc = dataset.description();
    let mut tasks: Vec<String> = Vec::new();
    let mut stats = stats::Accumulator::default();
    let mut episodes = parquet_out::EpisodeRows::default();
    let mut info_features: Option<Vec<(String, Value)>> = None;
    let mut offset = 0usize;
    let mut videos = 0usize;
    for e in 0..dataset.len() {
        let ep = dataset.episode(e)?;
        let steps = frame_steps(&ep, desc, stride);
        if steps.is_empty() {
            return Err(Error::Invalid(format!(
                "episode {e} has no step at which every camera has a frame"
            )));
        }
        let task = ep
            .metadata
            .get(META_TASK)
            .cloned()
            .unwrap_or_else(|| desc.name.clone());
        let task_index = match tasks.iter().position(|t| *t == task) {
            Some(i) => i,
            None => {
                tasks.push(task.clone());
                tasks.len() - 1
            }
        };
        let codec = opts.video.as_ref().map(|v| v.codec);
        let features = episode_features(&ep, desc, &steps, (fps, codec), e, offset, task_index)?;
        let spec: Vec<(String, Value)> = features
            .iter()
            .map(|f| (f.name.clone(), feature_json(f)))
            .collect();
        match &info_features {
            None => info_features = Some(spec),
            Some(first) if *first != spec => {
                return Err(Error::Invalid(format!(
                    "episode {e} records other signals than episode 0 (LeRobot's features are \
                     one set per dataset)"
                )));
            }
            Some(_) => {}
        }
        let (chunk, file) = (e / CHUNK_SIZE, e % CHUNK_SIZE);
        let path = dir.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"));
        parquet_out::write_data(&path, &features, steps.len())?;
        for f in &features {
            if let (Column::Video { rgb, frames, .. }, Some(v)) = (&f.column, &opts.video) {
                let rel = format!("videos/{}/chunk-{chunk:03}/file-{file:03}.mp4", f.name);
                let size = (f.shape[0], f.shape[1]);
                let frame_len = size.0 * size.1 * 3;
                let frames_in = rgb.chunks_exact(frame_len);
                v.ffmpeg
                    .encode(&dir.join(&rel), size, fps, (v.codec, v.crf), frames_in)?;
                episodes.push_video(&f.name, chunk, file, *frames as f64 / fps);
                videos += 1;
            }
        }
        stats.add(&features);
        episodes.push(e, &task, steps.len(), chunk, file, offset);
        offset += steps.len();
    }
    let features = info_features.unwrap_or_default();
    let meta = dir.join("meta");
    parquet_out::write_tasks(&meta.join("tasks.parquet"), &tasks)?;
    parquet_out::write_episodes(&meta.join("episodes/chunk-000/file-000.parquet"), &episodes)?;
    let mut fmap = serde_json::Map::new();
    for (k, v) in &features {
        fmap.insert(k.clone(), v.clone());
    }
    let fps_json = fps_value(fps);
    let video_path = match opts.video {
        Some(_) => json!("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"),
        None => Value::Null,
    };
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": opts.robot_type.clone().unwrap_or_else(|| "nestdex".into()),
        "total_episodes": dataset.len(),
        "total_frames": offset,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNK_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps_json,
        "splits": {"train": format!("0:{}", dataset.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": video_path,
        "features": Value::Object(fmap),
        "nestdex": {
            "control_rate_hz": desc.control_rate_hz,
            "stride": stride,
            "action": "commands sent at control step s + 1 for the observation at step s",
        },
    });
    write_json(&meta.join("info.json"), &info)?;
    let stats_json: BTreeMap<String, Value> = stats
        .finish()
        .into_iter()
        .map(|(k, s)| (k, s.to_json()))
        .collect();
    write_json(
        &meta.join("stats.json"),
        &serde_json::to_value(stats_json).unwrap_or_default(),
    )?;
    Ok(ExportReport {
        out: dir.to_path_buf(),
        episodes: dataset.len(),
        frames: offset,
        fps,
        stride,
        features: features.into_iter().map(|(k, _)| k).collect(),
        tasks,
        videos,
    })
}

fn write_json(path: &Path, value: &Value) -> Result<()> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(io(p))?;
    }
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    std::fs::write(path, text).map_err(io(path))
}
