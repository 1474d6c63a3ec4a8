//! LeRobot v3.0 (and v2.1) datasets read into NestDex episodes ([`import`]), so `train-inner`,
//! `train-hvae` and `train-outer` train on a team's existing LeRobot demonstrations.
//!
//! One LeRobot frame becomes one NestDex control step (the control rate is LeRobot's fps). A
//! [`Mapping`] says, per arm–hand pair, where its signals sit in the state and action vectors;
//! for an export written by [`crate::export`] the mapping is read off the feature names
//! (`<pair>.<signal>.<joint>`). The action convention is the export's: the action of frame t is
//! the command sent at step t + 1, so the command at step t is the action of frame t − 1 (frame
//! 0's own at step 0).

use std::collections::BTreeMap;
use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};

use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    LargeBinaryArray, ListArray, StructArray,
};
use nestdex_data::{
    CameraDescription, CameraFrames, Dataset, DatasetDescription, Episode, META_TASK,
    PairDescription, PairRecord, Signal,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::{Error, Ffmpeg, Result, io};

/// What the imported episodes are for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImportKind {
    /// Hand-skill demonstrations (`train-inner`): measured hand positions and efforts.
    SkillDemos,
    /// Complete-task demonstrations (`train-hvae`, `train-outer`): states, commands, images.
    TaskDemos,
}

impl ImportKind {
    /// The kind named `skill-demos` or `task-demos`.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "skill-demos" => Ok(ImportKind::SkillDemos),
            "task-demos" => Ok(ImportKind::TaskDemos),
            other => Err(Error::Invalid(format!(
                "unknown import kind '{other}' (skill-demos or task-demos)"
            ))),
        }
    }
}

/// Where one pair's signals sit: index ranges `[start, end]` (end exclusive, written as a
/// two-element array in the mapping file) into the state vector (`*_q`, `*_effort`) and the
/// action vector (`*_command`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairMapping {
    /// The pair's name.
    pub name: String,
    /// Hand joint positions in the state.
    pub hand_q: [usize; 2],
    /// Hand joint efforts in the state (absent: refused for skill demos unless zero efforts
    /// are asked for).
    #[serde(default)]
    pub hand_effort: Option<[usize; 2]>,
    /// Arm joint positions in the state.
    #[serde(default)]
    pub arm_q: Option<[usize; 2]>,
    /// Arm joint efforts in the state.
    #[serde(default)]
    pub arm_effort: Option<[usize; 2]>,
    /// Hand commands in the action (task demos).
    #[serde(default)]
    pub hand_command: Option<[usize; 2]>,
    /// Arm commands in the action (task demos).
    #[serde(default)]
    pub arm_command: Option<[usize; 2]>,
    /// Hand joint names (default: the state's names, else `hand_0`, `hand_1`, …).
    #[serde(default)]
    pub hand_joints: Option<Vec<String>>,
    /// Arm joint names (default: the state's names, else `arm_0`, …).
    #[serde(default)]
    pub arm_joints: Option<Vec<String>>,
}

/// The mapping file: one entry per pair, in order, and optionally the state and action
/// features' names (default `observation.state` and `action`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// The pairs.
    pub pairs: Vec<PairMapping>,
    /// The state feature.
    #[serde(default)]
    pub state: Option<String>,
    /// The action feature.
    #[serde(default)]
    pub action: Option<String>,
}

/// How to import.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    /// What the episodes are for.
    pub kind: ImportKind,
    /// The state feature (default `observation.state`).
    pub state_key: String,
    /// The action feature (default `action`).
    pub action_key: String,
    /// The image features to keep as cameras (empty: every image feature).
    pub image_keys: Vec<String>,
    /// Where the signals sit (default: read off an export's feature names).
    pub mapping: Option<Mapping>,
    /// Import skill demos without efforts as zero efforts.
    pub zero_effort: bool,
    /// The decoder for video features (default: the `ffmpeg` on `PATH`, looked for only when
    /// a video feature is imported).
    pub ffmpeg: Option<Ffmpeg>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            kind: ImportKind::TaskDemos,
            state_key: "observation.state".into(),
            action_key: "action".into(),
            image_keys: Vec::new(),
            mapping: None,
            zero_effort: false,
            ffmpeg: None,
        }
    }
}

/// What [`import`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ImportReport {
    /// The NestDex dataset written.
    pub out: PathBuf,
    /// The LeRobot codebase version read.
    pub codebase_version: String,
    /// Episodes written.
    pub episodes: usize,
    /// Control steps written.
    pub steps: usize,
    /// The control rate (LeRobot's fps).
    pub control_rate_hz: f64,
    /// The cameras imported.
    pub cameras: Vec<String>,
}

/// `[start, end]` as a range.
fn span(r: [usize; 2]) -> Range<usize> {
    r[0]..r[1]
}

fn bad(file: &Path, message: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("{}: {message}", file.display()))
}

/// The mapping of an export written by this crate: ranges of `<pair>.<signal>.<joint>` names.
pub fn mapping_from_names(state: &[String], action: &[String]) -> Option<Mapping> {
    let mut pairs: Vec<PairMapping> = Vec::new();
    let mut joints: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    let mut ranges: BTreeMap<(String, String), Range<usize>> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for (names, is_action) in [(state, false), (action, true)] {
        for (i, n) in names.iter().enumerate() {
            let mut parts = n.splitn(3, '.');
            let (p, sig, j) = (parts.next()?, parts.next()?, parts.next()?);
            let sig = if is_action && sig == "hand_q_next" {
                "hand_command"
            } else {
                sig
            };
            if !order.iter().any(|o| o == p) {
                order.push(p.to_string());
            }
            let key = (p.to_string(), sig.to_string());
            let r = ranges.entry(key.clone()).or_insert(i..i);
            if r.end != i {
                return None;
            }
            r.end = i + 1;
            joints.entry(key).or_default().push(j.to_string());
        }
    }
    for p in order {
        let get = |s: &str| {
            ranges
                .get(&(p.clone(), s.to_string()))
                .map(|r| [r.start, r.end])
        };
        let hand_q = get("hand_q")?;
        pairs.push(PairMapping {
            name: p.clone(),
            hand_joints: joints.get(&(p.clone(), "hand_q".into())).cloned(),
            arm_joints: joints.get(&(p.clone(), "arm_q".into())).cloned(),
            hand_q,
            hand_effort: get("hand_effort"),
            arm_q: get("arm_q"),
            arm_effort: get("arm_effort"),
            hand_command: get("hand_command"),
            arm_command: get("arm_command"),
        });
    }
    (!pairs.is_empty()).then_some(Mapping {
        pairs,
        state: None,
        action: None,
    })
}

/// A feature's declared dtype, shape and names from `info.json`.
struct FeatureInfo {
    dtype: String,
    shape: Vec<usize>,
    names: Vec<String>,
}

fn feature_info(info: &Value, key: &str) -> Option<FeatureInfo> {
    let f = info.get("features")?.get(key)?;
    Some(FeatureInfo {
        dtype: f.get("dtype")?.as_str()?.to_string(),
        shape: f
            .get("shape")?
            .as_array()?
            .iter()
            .filter_map(|v| v.as_u64().map(|v| v as usize))
            .collect(),
        names: f
            .get("names")
            .and_then(Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default(),
    })
}

/// A numeric column as f64 rows of `width` (float32/float64/int64 scalars, fixed-size or
/// variable lists of them).
fn numeric_rows(col: &ArrayRef, width: usize) -> Option<Vec<f64>> {
    let flat = |a: &dyn Array| -> Option<Vec<f64>> {
        if let Some(x) = a.as_any().downcast_ref::<Float32Array>() {
            Some(x.values().iter().map(|&v| v as f64).collect())
        } else if let Some(x) = a.as_any().downcast_ref::<Float64Array>() {
            Some(x.values().to_vec())
        } else {
            a.as_any()
                .downcast_ref::<Int64Array>()
                .map(|x| x.values().iter().map(|&v| v as f64).collect())
        }
    };
    let values = if let Some(l) = col.as_any().downcast_ref::<FixedSizeListArray>() {
        let v = flat(l.values().as_ref())?;
        let start = l.offset() * l.value_length() as usize;
        v[start..start + l.len() * l.value_length() as usize].to_vec()
    } else if let Some(l) = col.as_any().downcast_ref::<ListArray>() {
        let v = flat(l.values().as_ref())?;
        let mut out = Vec::with_capacity(l.len() * width);
        for i in 0..l.len() {
            let (a, b) = (
                l.value_offsets()[i] as usize,
                l.value_offsets()[i + 1] as usize,
            );
            if b - a != width {
                return None;
            }
            out.extend_from_slice(&v[a..b]);
        }
        out
    } else {
        flat(col.as_ref())?
    };
    (values.len() == col.len() * width).then_some(values)
}

/// The image bytes of a `struct<bytes, path>` column.
fn image_bytes(col: &ArrayRef) -> Option<Vec<Vec<u8>>> {
    let s = col.as_any().downcast_ref::<StructArray>()?;
    let b = s.column_by_name("bytes")?;
    if let Some(b) = b.as_any().downcast_ref::<BinaryArray>() {
        Some((0..b.len()).map(|i| b.value(i).to_vec()).collect())
    } else {
        let b = b.as_any().downcast_ref::<LargeBinaryArray>()?;
        Some((0..b.len()).map(|i| b.value(i).to_vec()).collect())
    }
}

fn decode_png(bytes: &[u8], h: usize, w: usize, what: &str) -> Result<Vec<u8>> {
    if !bytes.starts_with(b"\x89PNG") {
        return Err(Error::Invalid(format!(
            "{what}: only PNG images are read (this one starts with {:02x?})",
            &bytes[..bytes.len().min(4)]
        )));
    }
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec
        .read_info()
        .map_err(|e| Error::Invalid(format!("{what}: {e}")))?;
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::Invalid(format!("{what}: {e}")))?;
    if (info.height as usize, info.width as usize) != (h, w) {
        return Err(Error::Invalid(format!(
            "{what}: {}×{} pixels, info.json says {h}×{w}",
            info.height, info.width
        )));
    }
    let px = &buf[..info.buffer_size()];
    Ok(match info.color_type {
        png::ColorType::Rgb => px.to_vec(),
        png::ColorType::Rgba => px
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => px.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => px
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        other => {
            return Err(Error::Invalid(format!("{what}: PNG colour type {other:?}")));
        }
    })
}

/// One record batch of a data file, its columns decoded once.
struct Batch {
    path: PathBuf,
    /// The state rows, `state_dim` each.
    state: Vec<f64>,
    /// The action rows, `action_dim` each (empty for skill demos).
    action: Vec<f64>,
    /// Per kept camera, each row's image bytes (none for a video feature).
    images: Vec<Vec<Vec<u8>>>,
    /// Each row's timestamp (read when a video feature is imported).
    timestamp: Option<Vec<f64>>,
    /// Each row's task_index, when the column is there.
    task: Option<Vec<f64>>,
    /// Each row's `nestdex.success`, when the column is there.
    success: Option<Vec<f64>>,
}

/// Every row of a data file.
fn read_table(path: &Path) -> Result<Vec<arrow_array::RecordBatch>> {
    let file = File::open(path).map_err(io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| bad(path, e))?;
    reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| bad(path, e))
}

/// Reads the LeRobot v3.0 dataset in `src` into a new NestDex dataset in `out` (which must not
/// exist). The dataset is written beside `out` and renamed into place: `out` is absent or whole.
pub fn import(src: &Path, out: &Path, opts: &ImportOptions) -> Result<ImportReport> {
    if out.exists() {
        return Err(Error::Invalid(format!(
            "{} exists; the import writes a new dataset",
            out.display()
        )));
    }
    let mut report = crate::whole_directory(out, |dir| import_into(src, dir, opts))?;
    report.out = out.to_path_buf();
    Ok(report)
}

fn import_into(src: &Path, out: &Path, opts: &ImportOptions) -> Result<ImportReport> {
    let info_path = src.join("meta/info.json");
    let text = std::fs::read_to_string(&info_path).map_err(io(&info_path))?;
    let info: Value = serde_json::from_str(&text).map_err(|e| bad(&info_path, e))?;
    let version = info
        .get("codebase_version")
        .and_then(Value::as_str)
        .unwrap_or("")
        .to_string();
    if version != "v3.0" && version != "v2.1" {
        return Err(bad(
            &info_path,
            format!(
                "codebase_version '{version}' is not read here (v3.0 and v2.1 are; convert older \
                 datasets with lerobot's converters first)"
            ),
        ));
    }
    let fps = info
        .get("fps")
        .and_then(Value::as_f64)
        .filter(|f| f.is_finite() && *f > 0.0)
        .ok_or_else(|| bad(&info_path, "no positive 'fps'"))?;
    let state = feature_info(&info, &opts.state_key)
        .ok_or_else(|| bad(&info_path, format!("no feature '{}'", opts.state_key)))?;
    let action = feature_info(&info, &opts.action_key);
    if opts.kind == ImportKind::TaskDemos && action.is_none() {
        return Err(bad(
            &info_path,
            format!(
                "no feature '{}' (task demos need commands)",
                opts.action_key
            ),
        ));
    }
    for (key, f) in [
        (&opts.state_key, Some(&state)),
        (&opts.action_key, action.as_ref()),
    ] {
        if let Some(f) = f
            && !matches!(f.dtype.as_str(), "float32" | "float64" | "int64")
        {
            return Err(bad(
                &info_path,
                format!("'{key}' has dtype {} (a number type is read)", f.dtype),
            ));
        }
    }
    let state_dim = state.shape.iter().product::<usize>();
    let action_dim = action.as_ref().map_or(0, |a| a.shape.iter().product());
    let mapping = match &opts.mapping {
        Some(m) => m.clone(),
        None => mapping_from_names(&state.names, action.as_ref().map_or(&[][..], |a| &a.names))
            .ok_or_else(|| {
                bad(
                    &info_path,
                    "its feature names do not say which entries are hand and arm joints: give a \
                     mapping file (per pair: index ranges of hand_q, hand_effort, arm_q, \
                     arm_effort in the state and of the commands in the action)",
                )
            })?,
    };
    for p in &mapping.pairs {
        let check = |what: &str, r: &Option<[usize; 2]>, dim: usize, key: &str| -> Result<()> {
            match r.map(span) {
                Some(r) if r.start >= r.end || r.end > dim => Err(bad(
                    &info_path,
                    format!(
                        "pair '{}': {what} {r:?} is outside '{key}' (dimension {dim})",
                        p.name
                    ),
                )),
                _ => Ok(()),
            }
        };
        check("hand_q", &Some(p.hand_q), state_dim, &opts.state_key)?;
        check("hand_effort", &p.hand_effort, state_dim, &opts.state_key)?;
        check("arm_q", &p.arm_q, state_dim, &opts.state_key)?;
        check("arm_effort", &p.arm_effort, state_dim, &opts.state_key)?;
        check(
            "hand_command",
            &p.hand_command,
            action_dim,
            &opts.action_key,
        )?;
        check("arm_command", &p.arm_command, action_dim, &opts.action_key)?;
        if opts.kind == ImportKind::SkillDemos && p.hand_effort.is_none() && !opts.zero_effort {
            return Err(bad(
                &info_path,
                format!(
                    "pair '{}' has no hand efforts; skill demonstrations train on them (give \
                     --zero-effort to import them as zeros)",
                    p.name
                ),
            ));
        }
        if opts.kind == ImportKind::TaskDemos && p.hand_command.is_none() {
            return Err(bad(
                &info_path,
                format!("pair '{}' has no hand_command range in the action", p.name),
            ));
        }
    }
    let features = info
        .get("features")
        .and_then(Value::as_object)
        .cloned()
        .unwrap_or_default();
    let mut cameras = Vec::new();
    for (key, f) in &features {
        let dtype = f.get("dtype").and_then(Value::as_str).unwrap_or("");
        let wanted = opts.image_keys.is_empty() || opts.image_keys.contains(key);
        if wanted && (dtype == "image" || dtype == "video") && opts.kind == ImportKind::TaskDemos {
            let fi = feature_info(&info, key).ok_or_else(|| bad(&info_path, key))?;
            if fi.shape.len() != 3 || !fi.shape.contains(&3) {
                return Err(bad(
                    &info_path,
                    format!(
                        "'{key}' has shape {:?} (an RGB image is [height, width, 3])",
                        fi.shape
                    ),
                ));
            }
            let (h, w) = match fi.names.iter().position(|n| n == "height") {
                Some(0) | None => (fi.shape[0], fi.shape[1]),
                Some(_) => (fi.shape[1], fi.shape[2]),
            };
            let video = (dtype == "video").then(|| {
                f.get("info")
                    .and_then(|i| i.get("video.fps"))
                    .and_then(Value::as_f64)
                    .unwrap_or(fps)
            });
            cameras.push(Camera {
                key: key.clone(),
                h,
                w,
                video,
            });
        }
    }
    for k in &opts.image_keys {
        if !cameras.iter().any(|c| c.key == *k) {
            return Err(bad(&info_path, format!("no image or video feature '{k}'")));
        }
    }
    // Videos: the decoder, and each episode's file and start in it.
    let mut videos: Vec<BTreeMap<i64, (PathBuf, f64)>> = Vec::new();
    let ffmpeg = match cameras.iter().find(|c| c.video.is_some()) {
        None => None,
        Some(c) => Some(match &opts.ffmpeg {
            Some(f) => f.clone(),
            None => Ffmpeg::on_path().map_err(|e| {
                bad(
                    &info_path,
                    format!(
                        "'{}' is a video feature: {e} (or leave it out with --image)",
                        c.key
                    ),
                )
            })?,
        }),
    };
    for c in &cameras {
        videos.push(match c.video {
            Some(_) => video_files(src, &info, &version, &c.key)?,
            None => BTreeMap::new(),
        });
    }
    let cam_name = |k: &str| {
        k.strip_prefix("observation.images.")
            .unwrap_or(k)
            .to_string()
    };
    let joints = |given: &Option<Vec<String>>, r: &[usize; 2], prefix: &str| -> Vec<String> {
        let r = span(*r);
        match given {
            Some(g) if g.len() == r.len() => g.clone(),
            _ => (0..r.len()).map(|i| format!("{prefix}_{i}")).collect(),
        }
    };
    let desc = DatasetDescription {
        name: src
            .file_name()
            .map_or("lerobot".into(), |n| n.to_string_lossy().into_owned()),
        control_rate_hz: fps,
        pairs: mapping
            .pairs
            .iter()
            .map(|p| PairDescription {
                name: p.name.clone(),
                hand_joints: joints(&p.hand_joints, &p.hand_q, "hand"),
                arm_joints: p
                    .arm_q
                    .as_ref()
                    .map_or(Vec::new(), |r| joints(&p.arm_joints, r, "arm")),
            })
            .collect(),
        skills: Vec::new(),
        cameras: cameras
            .iter()
            .map(|c| CameraDescription {
                name: cam_name(&c.key),
                height: c.h,
                width: c.w,
                fps,
            })
            .collect(),
        meta: BTreeMap::from([(
            "lerobot_source".to_string(),
            Value::String(src.display().to_string()),
        )]),
    };
    if out.exists() {
        return Err(Error::Invalid(format!(
            "{} exists; the import writes a new dataset",
            out.display()
        )));
    }
    // Every data file, every row, grouped by episode and ordered by frame.
    let mut files: Vec<PathBuf> = Vec::new();
    let data = src.join("data");
    for chunk in std::fs::read_dir(&data).map_err(io(&data))? {
        let chunk = chunk.map_err(io(&data))?.path();
        if chunk.is_dir() {
            for f in std::fs::read_dir(&chunk).map_err(io(&chunk))? {
                let f = f.map_err(io(&chunk))?.path();
                if f.extension().is_some_and(|e| e == "parquet") {
                    files.push(f);
                }
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(bad(&data, "no Parquet data files"));
    }
    let tasks = read_tasks(src)?;
    let mut ds = Dataset::create(out, desc.clone())?;
    let mut steps = 0;
    // Every batch's columns decoded once; each episode's rows located by (batch, row) and
    // ordered by frame.
    let mut episodes: BTreeMap<i64, Vec<(i64, usize, usize)>> = BTreeMap::new();
    let mut batches: Vec<Batch> = Vec::new();
    for path in &files {
        for b in read_table(path)? {
            let index = |key: &str| {
                b.column_by_name(key)
                    .and_then(|c| numeric_rows(c, 1))
                    .ok_or_else(|| bad(path, format!("no int64 column '{key}'")))
            };
            let (ep, fr) = (index("episode_index")?, index("frame_index")?);
            for (row, (e, f)) in ep.iter().zip(&fr).enumerate() {
                let rows = episodes.entry(*e as i64).or_default();
                rows.push((*f as i64, batches.len(), row));
            }
            let values = |key: &str, width: usize| -> Result<Vec<f64>> {
                let col = b
                    .column_by_name(key)
                    .ok_or_else(|| bad(path, format!("no column '{key}'")))?;
                let v = numeric_rows(col, width).ok_or_else(|| {
                    bad(
                        path,
                        format!("'{key}' is not a numeric column of width {width}"),
                    )
                })?;
                match v.iter().find(|v| !v.is_finite()) {
                    Some(x) => Err(bad(path, format!("'{key}' holds {x}"))),
                    None => Ok(v),
                }
            };
            let images = cameras
                .iter()
                .map(|c| match c.video {
                    Some(_) => Ok(Vec::new()),
                    None => b
                        .column_by_name(&c.key)
                        .and_then(image_bytes)
                        .ok_or_else(|| bad(path, format!("'{}' is not an image column", c.key))),
                })
                .collect::<Result<Vec<_>>>()?;
            let timestamp = match cameras.iter().any(|c| c.video.is_some()) {
                true => Some(values("timestamp", 1)?),
                false => None,
            };
            batches.push(Batch {
                path: path.clone(),
                state: values(&opts.state_key, state_dim)?,
                action: match opts.kind {
                    ImportKind::TaskDemos => values(&opts.action_key, action_dim)?,
                    ImportKind::SkillDemos => Vec::new(),
                },
                images,
                timestamp,
                task: b
                    .column_by_name("task_index")
                    .and_then(|c| numeric_rows(c, 1)),
                success: b
                    .column_by_name("nestdex.success")
                    .and_then(|c| numeric_rows(c, 1)),
            });
        }
    }
    for (&e, rows) in episodes.iter_mut() {
        rows.sort();
        let t_len = rows.len();
        let gather = |get: fn(&Batch) -> &[f64], width: usize| -> Vec<f64> {
            let mut out = Vec::with_capacity(t_len * width);
            for &(_, bi, r) in rows.iter() {
                out.extend_from_slice(&get(&batches[bi])[r * width..(r + 1) * width]);
            }
            out
        };
        let state_v = gather(|b| &b.state, state_dim);
        let action_v = match opts.kind {
            ImportKind::TaskDemos => Some(gather(|b| &b.action, action_dim)),
            ImportKind::SkillDemos => None,
        };
        let take = |flat: &[f64], dim: usize, r: &[usize; 2], shift: bool| -> Signal {
            let r = span(*r);
            Signal::from_fn(t_len, r.len(), |t, j| {
                let src_t = if shift { t.saturating_sub(1) } else { t };
                flat[src_t * dim + r.start + j]
            })
        };
        let mut pairs = Vec::new();
        for p in &mapping.pairs {
            let hand_q = take(&state_v, state_dim, &p.hand_q, false);
            let hand_effort = match &p.hand_effort {
                Some(r) => take(&state_v, state_dim, r, false),
                None => Signal::zeros(t_len, span(p.hand_q).len()),
            };
            let mut rec = PairRecord::new(hand_q, hand_effort);
            rec.arm_q = p
                .arm_q
                .as_ref()
                .map(|r| take(&state_v, state_dim, r, false));
            rec.arm_effort = p
                .arm_effort
                .as_ref()
                .map(|r| take(&state_v, state_dim, r, false));
            if let Some(a) = &action_v {
                rec.hand_command = p
                    .hand_command
                    .as_ref()
                    .map(|r| take(a, action_dim, r, true));
                rec.arm_command = p.arm_command.as_ref().map(|r| take(a, action_dim, r, true));
            }
            pairs.push(rec);
        }
        let time: Vec<f64> = (0..t_len).map(|t| t as f64 / fps).collect();
        let mut ep = Episode::skill_demo(time, Signal::zeros(t_len, 1), Signal::zeros(t_len, 1));
        ep.pairs = pairs;
        for (c, cam) in cameras.iter().enumerate() {
            let (key, h, w) = (&cam.key, cam.h, cam.w);
            let mut frames = CameraFrames::new(h, w);
            match (cam.video, &ffmpeg) {
                (Some(vfps), Some(ff)) => {
                    let (file, from) = videos[c].get(&e).ok_or_else(|| {
                        bad(
                            &src.join("meta/episodes"),
                            format!("episode {e} has no '{key}' video"),
                        )
                    })?;
                    let index: Vec<usize> = rows
                        .iter()
                        .map(|&(_, bi, r)| {
                            let ts = batches[bi].timestamp.as_ref().map_or(0.0, |t| t[r]);
                            (ts * vfps).round().max(0.0) as usize
                        })
                        .collect();
                    let count = index.iter().max().map_or(0, |m| m + 1);
                    let rgb = ff.decode(file, (h, w), vfps, *from, count)?;
                    let len = h * w * 3;
                    for (t, k) in index.iter().enumerate() {
                        frames.push(t, &rgb[k * len..(k + 1) * len])?;
                    }
                }
                _ => {
                    for (t, &(_, bi, r)) in rows.iter().enumerate() {
                        let b = &batches[bi];
                        let what = format!("{} '{key}' row {r}", b.path.display());
                        frames.push(t, &decode_png(&b.images[c][r], h, w, &what)?)?;
                    }
                }
            }
            ep.cameras.insert(cam_name(key), frames);
        }
        if let Some(&(_, bi, r)) = rows.first() {
            let b = &batches[bi];
            if let Some(task) = b.task.as_ref().and_then(|v| tasks.get(v[r] as usize)) {
                ep.metadata.insert(META_TASK.into(), task.clone());
            }
            if let Some(s) = &b.success {
                ep.success = match s[r] as i64 {
                    1 => Some(true),
                    0 => Some(false),
                    _ => None,
                };
            }
        }
        steps += t_len;
        ds.append(&ep)?;
    }
    Ok(ImportReport {
        out: out.to_path_buf(),
        codebase_version: version,
        episodes: ds.len(),
        steps,
        control_rate_hz: fps,
        cameras: desc.cameras.iter().map(|c| c.name.clone()).collect(),
    })
}

/// A kept camera feature.
struct Camera {
    key: String,
    h: usize,
    w: usize,
    /// A video feature's frame rate (`None`: an image feature).
    video: Option<f64>,
}

/// `template` (a Python format string such as LeRobot's `video_path`) with `{name}` and
/// `{name:0Nd}` fields filled from `values`.
fn fill(template: &str, values: &[(&str, String)]) -> Option<String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..].find('}')? + open;
        let field = &rest[open + 1..close];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let value = &values.iter().find(|(k, _)| *k == name)?.1;
        match spec.strip_prefix('0').and_then(|w| w.strip_suffix('d')) {
            Some(width) => {
                let width: usize = width.parse().ok()?;
                let n: i64 = value.parse().ok()?;
                out.push_str(&format!("{n:0width$}"));
            }
            None if spec.is_empty() => out.push_str(value),
            None => return None,
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Some(out)
}

/// Each episode's video file of feature `key` and the time its first frame is shown at in
/// it: v3.0 reads `videos/<key>/{chunk_index, file_index, from_timestamp}` from the episodes
/// tables; v2.1 has one file per episode, starting at 0.
fn video_files(
    src: &Path,
    info: &Value,
    version: &str,
    key: &str,
) -> Result<BTreeMap<i64, (PathBuf, f64)>> {
    let info_path = src.join("meta/info.json");
    let template = info
        .get("video_path")
        .and_then(Value::as_str)
        .ok_or_else(|| {
            bad(
                &info_path,
                format!("'{key}' is a video feature and there is no video_path"),
            )
        })?;
    let chunks = info
        .get("chunks_size")
        .and_then(Value::as_i64)
        .unwrap_or(1000)
        .max(1);
    let path_of = |fields: &[(&str, String)]| -> Result<PathBuf> {
        fill(template, fields).map(|p| src.join(p)).ok_or_else(|| {
            bad(
                &info_path,
                format!("video_path '{template}' has a field not known here"),
            )
        })
    };
    let mut out = BTreeMap::new();
    if version == "v2.1" {
        let jsonl = src.join("meta/episodes.jsonl");
        let text = std::fs::read_to_string(&jsonl).map_err(io(&jsonl))?;
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let v: Value = serde_json::from_str(line).map_err(|e| bad(&jsonl, e))?;
            let e = v["episode_index"]
                .as_i64()
                .ok_or_else(|| bad(&jsonl, "a line without episode_index"))?;
            let path = path_of(&[
                ("video_key", key.to_string()),
                ("episode_chunk", (e / chunks).to_string()),
                ("episode_index", e.to_string()),
            ])?;
            out.insert(e, (path, 0.0));
        }
        return Ok(out);
    }
    let dir = src.join("meta/episodes");
    let mut files = Vec::new();
    let mut stack = vec![dir.clone()];
    while let Some(d) = stack.pop() {
        for f in std::fs::read_dir(&d).map_err(io(&d))? {
            let f = f.map_err(io(&d))?.path();
            if f.is_dir() {
                stack.push(f);
            } else if f.extension().is_some_and(|x| x == "parquet") {
                files.push(f);
            }
        }
    }
    files.sort();
    for path in &files {
        for b in read_table(path)? {
            let col = |name: String| {
                b.column_by_name(&name)
                    .and_then(|c| numeric_rows(c, 1))
                    .ok_or_else(|| bad(path, format!("no numeric column '{name}'")))
            };
            let eps = col("episode_index".into())?;
            let chunk = col(format!("videos/{key}/chunk_index"))?;
            let file = col(format!("videos/{key}/file_index"))?;
            let from = col(format!("videos/{key}/from_timestamp"))?;
            for i in 0..eps.len() {
                let p = path_of(&[
                    ("video_key", key.to_string()),
                    ("chunk_index", (chunk[i] as i64).to_string()),
                    ("file_index", (file[i] as i64).to_string()),
                ])?;
                out.insert(eps[i] as i64, (p, from[i]));
            }
        }
    }
    Ok(out)
}

/// Task strings by task_index from `meta/tasks.parquet` (v3.0: pandas' index column, or a
/// `task` column) or `meta/tasks.jsonl` (v2.1: one `{"task_index", "task"}` object per line).
fn read_tasks(src: &Path) -> Result<Vec<String>> {
    let path = src.join("meta/tasks.parquet");
    let jsonl = src.join("meta/tasks.jsonl");
    if !path.exists() && jsonl.exists() {
        let text = std::fs::read_to_string(&jsonl).map_err(io(&jsonl))?;
        let mut out: BTreeMap<i64, String> = BTreeMap::new();
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let v: Value = serde_json::from_str(line)
                .map_err(|e| bad(&jsonl, format!("line {}: {e}", i + 1)))?;
            let (Some(k), Some(t)) = (v["task_index"].as_i64(), v["task"].as_str()) else {
                return Err(bad(
                    &jsonl,
                    format!("line {}: no task_index and task", i + 1),
                ));
            };
            out.insert(k, t.to_string());
        }
        return Ok(out.into_values().collect());
    }
    if !path.exists() {
        return Ok(Vec::new());
    }
    let batches = read_table(&path)?;
    let mut out: BTreeMap<i64, String> = BTreeMap::new();
    for b in &batches {
        let idx = b
            .column_by_name("task_index")
            .and_then(|c| numeric_rows(c, 1))
            .ok_or_else(|| bad(&path, "no task_index column"))?;
        let names = b
            .column_by_name("__index_level_0__")
            .or_else(|| b.column_by_name("task"))
            .ok_or_else(|| bad(&path, "no task column"))?;
        let strings: Vec<String> = if let Some(s) = names
            .as_any()
            .downcast_ref::<arrow_array::LargeStringArray>()
        {
            (0..s.len()).map(|i| s.value(i).to_string()).collect()
        } else if let Some(s) = names.as_any().downcast_ref::<arrow_array::StringArray>() {
            (0..s.len()).map(|i| s.value(i).to_string()).collect()
        } else {
            return Err(bad(&path, "the task column is not a string column"));
        };
        for (i, s) in idx.iter().zip(strings) {
            out.insert(*i as i64, s);
        }
    }
    Ok(out.into_values().collect())
}

#[cfg(test)]
mod tests {
    use super::fill;

    #[test]
    fn path_templates_fill_like_python_format() {
        let v = |k: &'static str, x: &str| (k, x.to_string());
        assert_eq!(
            fill(
                "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
                &[
                    v("video_key", "observation.images.top"),
                    v("chunk_index", "2"),
                    v("file_index", "17")
                ]
            )
            .unwrap(),
            "videos/observation.images.top/chunk-002/file-017.mp4"
        );
        assert_eq!(
            fill(
                "episode_{episode_index:06d}.mp4",
                &[v("episode_index", "1234")]
            )
            .unwrap(),
            "episode_001234.mp4"
        );
        // A field not given, or a format spec not read here, is no path.
        assert_eq!(fill("{episode_index}", &[]), None);
        assert_eq!(fill("{episode_index:>6}", &[v("episode_index", "1")]), None);
    }
}
