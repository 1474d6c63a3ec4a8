//! The single-purpose commands as functions with typed results: retarget a recorded landmark
//! sequence ([`retarget_file`]), the P95 jerk of a trajectory file ([`jerk_file`]), the
//! paper's two-sided tests ([`fisher`], [`mann_whitney`]), one image through a DINOv3
//! checkpoint ([`embed`]) and one recorded episode summarised or drawn ([`view`]).
//!
//! Each result is [`Serialize`] (the `--json` object, keys as the command line has always
//! printed them) and `Display` (the text for people).

use std::fmt;
use std::path::{Path, PathBuf};

use nestdex_data::Dataset;
use nestdex_eval::{JerkConfig, fisher_exact, mann_whitney_u, p95_jerk};
use nestdex_kinematics::{KinematicTree, robots};
use nestdex_plot::episode::{EpisodeSummary, pair_figure};
use nestdex_plot::render_png;
use nestdex_plot::rerun_export::HandMount;
use nestdex_plot::retarget::{KeyVectorFrame, key_vector_figure};
use nestdex_retarget::landmark_csv::LandmarkSequence;
use nestdex_retarget::{RetargetConfig, SequenceRetargeter};
use nestdex_vision::{Dinov3Summary, Dinov3Vit, Preprocess, parse_dtype, read_png};
use serde::Serialize;

use crate::table::{Table, write_columns};
use crate::{Error, Result, err, fail, usage};

// ---------------------------------------------------------------------------------------------
// Retargeting.

/// What [`retarget_file`] retargets onto which hand.
#[derive(Clone, Debug)]
pub struct RetargetSpec {
    /// A robot description (URDF or MJCF) replacing the config's (or the built-in hand).
    pub urdf: Option<PathBuf>,
    /// Where the config's relative `urdf_path` is found (dex-retargeting's
    /// `set_default_urdf_dir`); default: the config's directory and its parents.
    pub urdf_dir: Option<PathBuf>,
    /// A dex-retargeting YAML config, vector, position or DexPilot (default: the built-in hand's
    /// vector config).
    pub config: Option<PathBuf>,
    /// The landmark sequence (CSV: frame, then x, y, z of each landmark).
    pub keypoints: PathBuf,
    /// Output CSV: frame, one column per joint, solved.
    pub out: PathBuf,
    /// Skip the config's low-pass filter.
    pub no_filter: bool,
    /// Draw the human target vectors beside the robot's for a few frames
    /// ([`RETARGET_PNG_FRAMES`], evenly spaced) as `frame_NNNNNN.png` files in this directory.
    pub png: Option<PathBuf>,
}

/// How many frames `retarget --png` draws.
pub const RETARGET_PNG_FRAMES: usize = 4;

/// What [`retarget_file`] solved.
#[derive(Clone, Debug, Serialize)]
pub struct Retargeted {
    /// Frames read.
    pub frames: usize,
    /// Frames solved.
    pub solved: usize,
    /// Frames skipped (missing or non-finite landmarks).
    pub skipped: usize,
    /// Median solve time per frame (µs).
    pub median_solve_us: f64,
    /// 99th-percentile solve time per frame (µs).
    pub p99_solve_us: f64,
    /// Mean key-vector error (m).
    pub mean_error_m: f64,
    /// Mean accepted solver iterations per solved frame.
    pub mean_iterations: f64,
    /// Solved frames that stopped at the solver's iteration limit.
    pub unconverged: usize,
    /// The hand's joints, in the output's column order.
    pub joints: Vec<String>,
    /// The landmark file.
    #[serde(skip)]
    pub source: PathBuf,
    /// The CSV written.
    #[serde(skip)]
    pub out: PathBuf,
    /// The pictures drawn (`png`).
    pub pngs: Vec<PathBuf>,
}

impl fmt::Display for Retargeted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} frames, {} solved, {} skipped (missing or non-finite landmarks)\n\
             solve time per frame: median {:.1} µs, p99 {:.1} µs; {:.1} solver iterations per frame, {} frames at the iteration limit\n\
             mean key-vector error: {:.2} mm\nwrote {} ({} joints){}",
            self.source.display(),
            self.frames,
            self.solved,
            self.skipped,
            self.median_solve_us,
            self.p99_solve_us,
            self.mean_iterations,
            self.unconverged,
            self.mean_error_m * 1e3,
            self.out.display(),
            self.joints.len(),
            match self.pngs.first().and_then(|p| p.parent()) {
                Some(d) => format!("\ndrew {} frames in {}", self.pngs.len(), d.display()),
                None => String::new(),
            }
        )
    }
}

/// Retargets a recorded landmark sequence onto a robot hand (Eq. 3) and writes the joint
/// trajectory as CSV.
pub fn retarget_file(a: &RetargetSpec) -> Result<Retargeted> {
    let (config, tree): (RetargetConfig, KinematicTree) = match &a.config {
        Some(path) => {
            let (cfg, dir) = RetargetConfig::from_yaml_file(path).map_err(err("config".into()))?;
            let urdf = match (&a.urdf, &a.urdf_dir) {
                (Some(u), _) => Some(u.clone()),
                (None, Some(d)) => cfg.urdf_in(d),
                (None, None) => None,
            };
            let tree = cfg
                .load_tree(&dir, urdf.as_deref())
                .map_err(err("robot description".into()))?;
            (cfg, tree)
        }
        None => {
            if a.urdf_dir.is_some() {
                return usage("--urdf-dir needs --config (it resolves the config's urdf_path)");
            }
            let tree = match &a.urdf {
                Some(p) => {
                    KinematicTree::from_urdf_file(p).map_err(err("robot description".into()))?
                }
                None => robots::hand(),
            };
            (RetargetConfig::builtin_hand(), tree)
        }
    };
    let solver = config.build(tree).map_err(err("config".into()))?;
    let alpha = if a.no_filter {
        None
    } else {
        config.filter_alpha()
    };
    let src = a.keypoints.display().to_string();
    let landmarks =
        LandmarkSequence::read(&a.keypoints).map_err(|e| Error::Failed(e.to_string()))?;
    let joints: Vec<String> = solver.tree().dof_names().map(str::to_string).collect();
    let mut seq = SequenceRetargeter::new(solver, alpha);
    // The frames to draw, evenly spaced; each drawn when solved.
    let n = landmarks.len();
    let picks: Vec<usize> = match &a.png {
        Some(_) if n > 0 => {
            let k = RETARGET_PNG_FRAMES.min(n);
            (0..k).map(|i| i * (n - 1) / (k - 1).max(1)).collect()
        }
        _ => Vec::new(),
    };
    let mut drawn = Vec::new();
    let mut scratch = seq.solver().workspace();
    let out = seq
        .retarget_all_inspect(&landmarks, |row, s| {
            if !picks.contains(&row) {
                return;
            }
            let m = s.solver().vector_count();
            let mut o = vec![nalgebra::Vector3::zeros(); m];
            let mut t = o.clone();
            if s.solver()
                .endpoints(s.solution(), &mut scratch, &mut o, &mut t)
                .is_ok()
            {
                let arr =
                    |v: &[nalgebra::Vector3<f64>]| v.iter().map(|x| [x.x, x.y, x.z]).collect();
                drawn.push(KeyVectorFrame {
                    frame: landmarks.frames()[row],
                    origins: arr(&o),
                    tasks: arr(&t),
                    targets: arr(s.workspace().targets()),
                });
            }
        })
        .map_err(err(src))?;
    let mut pngs = Vec::new();
    if let Some(dir) = &a.png {
        std::fs::create_dir_all(dir).map_err(err(dir.display().to_string()))?;
        let title = a
            .config
            .as_ref()
            .and_then(|c| c.file_name())
            .map_or("built-in hand".to_string(), |f| {
                f.to_string_lossy().into_owned()
            });
        for f in &drawn {
            let path = dir.join(format!("frame_{:06}.png", f.frame));
            render_png(&key_vector_figure(f, &title), &path)?;
            pngs.push(path);
        }
    }
    let frame_col: Vec<f64> = out.frames.iter().map(|&f| f as f64).collect();
    let solved_col: Vec<f64> = out.solved.iter().map(|&s| f64::from(u8::from(s))).collect();
    let mut header = vec!["frame".to_string()];
    header.extend(joints.iter().cloned());
    header.push("solved".into());
    let mut cols: Vec<&[f64]> = vec![&frame_col];
    cols.extend(out.joints.iter().map(Vec::as_slice));
    cols.push(&solved_col);
    write_columns(&a.out, &header, &cols)?;
    let s = seq.stats();
    Ok(Retargeted {
        frames: s.frames,
        solved: s.solved,
        skipped: s.skipped,
        median_solve_us: s.solve_time_percentile(50.0).unwrap_or(f64::NAN) * 1e6,
        p99_solve_us: s.solve_time_percentile(99.0).unwrap_or(f64::NAN) * 1e6,
        mean_error_m: s.mean_error().unwrap_or(f64::NAN),
        mean_iterations: s.mean_iterations().unwrap_or(f64::NAN),
        unconverged: s.unconverged,
        joints,
        source: a.keypoints.clone(),
        out: a.out.clone(),
        pngs,
    })
}

// ---------------------------------------------------------------------------------------------
// Jerk.

/// What [`jerk_file`] measures.
#[derive(Clone, Debug)]
pub struct JerkSpec {
    /// Trajectory CSV: a `t` column (s), then one column per joint.
    pub traj: PathBuf,
    /// Resampling rate (Hz).
    pub rate: f64,
    /// Savitzky–Golay window (s).
    pub window: f64,
    /// Savitzky–Golay polynomial order (at least 3).
    pub order: usize,
    /// Also write the jerk series as CSV here.
    pub series: Option<PathBuf>,
}

/// The P95 absolute jerk of a trajectory file.
#[derive(Clone, Debug, Serialize)]
pub struct JerkMeasured {
    /// P95 of |jerk| over every joint and sample.
    pub p95: f64,
    /// The Savitzky–Golay window in samples.
    pub window_samples: usize,
    /// Resampling rate (Hz).
    pub rate: f64,
    /// Polynomial order.
    pub order: usize,
    /// Joint columns.
    pub joints: usize,
    /// Resampled samples.
    pub samples: usize,
    /// The trajectory file.
    #[serde(skip)]
    pub source: PathBuf,
}

impl fmt::Display for JerkMeasured {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} joints, {} samples at {} Hz, Savitzky–Golay window {} samples, order {}\nP95 |jerk| = {}",
            self.source.display(),
            self.joints,
            self.samples,
            self.rate,
            self.window_samples,
            self.order,
            self.p95
        )
    }
}

/// P95 absolute joint jerk of a recorded trajectory (Savitzky–Golay third derivative).
pub fn jerk_file(a: &JerkSpec) -> Result<JerkMeasured> {
    if a.order < 3 {
        return usage(format!(
            "--order {0}: invalid order = {0}: must be at least 3 (a lower polynomial has no third derivative)",
            a.order
        ));
    }
    for (flag, v) in [("--rate", a.rate), ("--window", a.window)] {
        if !(v.is_finite() && v > 0.0) {
            return usage(format!("{flag} {v}: must be a finite positive number"));
        }
    }
    let src = a.traj.display().to_string();
    let table = Table::read(&a.traj)?;
    if table.names[0] != "t" {
        return fail(format!(
            "{src}: the first column must be 't' (seconds), found '{}'",
            table.names[0]
        ));
    }
    if table.names.len() < 2 {
        return fail(format!("{src}: no joint columns after 't'"));
    }
    let times = table.column("t", &src)?;
    let joints = &table.columns[1..];
    let cfg = JerkConfig {
        rate_hz: a.rate,
        window_s: a.window,
        order: a.order,
    };
    let report = p95_jerk(times, joints, &cfg).map_err(err(src))?;
    let samples = report.jerk.first().map_or(0, Vec::len);
    if let Some(out) = &a.series {
        let t: Vec<f64> = (0..samples).map(|k| times[0] + k as f64 / a.rate).collect();
        let mut cols: Vec<&[f64]> = vec![&t];
        cols.extend(report.jerk.iter().map(Vec::as_slice));
        write_columns(out, &table.names, &cols)?;
    }
    Ok(JerkMeasured {
        p95: report.p95,
        window_samples: report.window,
        rate: a.rate,
        order: a.order,
        joints: joints.len(),
        samples,
        source: a.traj.clone(),
    })
}

// ---------------------------------------------------------------------------------------------
// Statistical tests.

/// Fisher's exact test, two-sided, of A's against B's success counts.
#[derive(Clone, Debug, Serialize)]
pub struct FisherTest {
    /// The p-value.
    pub p: f64,
    /// A's successes and trials.
    #[serde(skip)]
    pub a: (u64, u64),
    /// B's successes and trials.
    #[serde(skip)]
    pub b: (u64, u64),
}

impl fmt::Display for FisherTest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Fisher's exact test, two-sided: A {}/{} vs B {}/{}\np = {}",
            self.a.0, self.a.1, self.b.0, self.b.1, self.p
        )
    }
}

/// Fisher's exact test of `a` = (successes, trials) against `b` (a count out of range is a
/// refused setting).
pub fn fisher(a: (u64, u64), b: (u64, u64)) -> Result<FisherTest> {
    let p = fisher_exact(a.0, a.1, b.0, b.1).map_err(|e| Error::Usage(e.to_string()))?;
    Ok(FisherTest { p, a, b })
}

/// The Mann–Whitney U test, two-sided.
#[derive(Clone, Debug, Serialize)]
pub struct MannWhitneyTest {
    /// U of sample A.
    pub u: f64,
    /// The p-value.
    pub p: f64,
    /// `exact` or `asymptotic`.
    pub method: String,
    /// Whether the p-value is corrected for ties.
    #[serde(skip)]
    pub ties: bool,
    /// Sample sizes of A and B.
    #[serde(skip)]
    pub sizes: (usize, usize),
}

impl fmt::Display for MannWhitneyTest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Mann–Whitney U test, two-sided ({}{}): n_A = {}, n_B = {}\nU = {}\np = {}",
            self.method,
            if self.ties { ", ties corrected" } else { "" },
            self.sizes.0,
            self.sizes.1,
            self.u,
            self.p
        )
    }
}

/// A comma-separated sample of finite numbers named `name` in errors.
pub fn parse_sample(name: &str, s: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for (i, cell) in s.split(',').map(str::trim).enumerate() {
        if cell.is_empty() {
            if s.trim().is_empty() {
                return usage(format!("sample {name} is empty"));
            }
            return usage(format!("sample {name}: value {} is empty", i + 1));
        }
        let v: f64 = cell.parse().map_err(|_| {
            Error::Usage(format!(
                "sample {name}: value {} ('{cell}') is not a number",
                i + 1
            ))
        })?;
        if !v.is_finite() {
            return usage(format!(
                "sample {name}: value {} ({cell}) is not finite",
                i + 1
            ));
        }
        out.push(v);
    }
    Ok(out)
}

/// The Mann–Whitney U test of two comma-separated samples.
pub fn mann_whitney(a: &str, b: &str) -> Result<MannWhitneyTest> {
    let a = parse_sample("A", a)?;
    let b = parse_sample("B", b)?;
    let r = mann_whitney_u(&a, &b).map_err(|e| Error::Usage(e.to_string()))?;
    Ok(MannWhitneyTest {
        u: r.u1,
        p: r.p,
        method: format!("{:?}", r.method).to_lowercase(),
        ties: r.ties,
        sizes: (a.len(), b.len()),
    })
}

// ---------------------------------------------------------------------------------------------
// DINOv3 embedding.

/// What [`embed`] runs.
#[derive(Clone, Debug)]
pub struct EmbedSpec {
    /// The checkpoint directory (config.json + model.safetensors).
    pub weights: PathBuf,
    /// The PNG image.
    pub image: PathBuf,
    /// Input size (square, a multiple of the patch size, at most [`MAX_EMBED_SIZE`]).
    pub size: usize,
    /// cpu, or cuda / cuda:N.
    pub device: String,
    /// f32, f16 or bf16.
    pub dtype: String,
}

/// Largest input side [`embed`] takes: attention costs tokens² per head, and 1024 × 1024 at
/// patch 16 is 4096 tokens (64 MiB per head's score matrix).
pub const MAX_EMBED_SIZE: usize = 1024;

/// One image's DINOv3 tokens, summarised.
#[derive(Clone, Debug, Serialize)]
pub struct Embedded {
    /// Token shape, CLS token, register and patch means.
    #[serde(flatten)]
    pub summary: Dinov3Summary,
    /// The model and input, in words (the first lines of the text).
    #[serde(skip)]
    pub header: String,
    /// Checkpoint tensors the model did not use.
    #[serde(skip)]
    pub unused: Vec<String>,
}

impl fmt::Display for Embedded {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}\n{}", self.header, self.summary)?;
        if !self.unused.is_empty() {
            write!(
                f,
                "\nwarning: {} checkpoint tensor(s) unused (config.json may not match): {}",
                self.unused.len(),
                self.unused.join(", ")
            )?;
        }
        Ok(())
    }
}

/// Runs one image through a DINOv3 checkpoint.
pub fn embed(a: &EmbedSpec) -> Result<Embedded> {
    let dtype = parse_dtype(&a.dtype).map_err(|e| Error::Usage(format!("--dtype: {e}")))?;
    let device =
        nestdex_nn::parse_device(&a.device).map_err(|e| Error::Usage(format!("--device: {e}")))?;
    let src = a.weights.display().to_string();
    let model =
        Dinov3Vit::load(&a.weights, &device, dtype).map_err(|e| Error::Failed(e.to_string()))?;
    let image = read_png(&a.image).map_err(|e| Error::Failed(e.to_string()))?;
    let (ph, pw) = model.config().patch_hw();
    if a.size == 0 || !a.size.is_multiple_of(ph) || !a.size.is_multiple_of(pw) {
        return usage(format!(
            "--size {}: must be a positive multiple of the {ph}×{pw} patch",
            a.size
        ));
    }
    if a.size > MAX_EMBED_SIZE {
        let tokens = ((a.size / ph) * (a.size / pw)) as f64;
        return usage(format!(
            "--size {}: at most {MAX_EMBED_SIZE} (attention over {tokens} tokens would need {:.0} GiB per head)",
            a.size,
            tokens * tokens * 4.0 / (1u64 << 30) as f64
        ));
    }
    let pre = Preprocess::new(a.size, a.size);
    let px = pre
        .to_tensor(&[image.view()], &device, dtype)
        .map_err(err(a.image.display().to_string()))?;
    let summary = model
        .forward(&px)
        .and_then(|out| out.summary(0))
        .map_err(err(src.clone()))?;
    let c = model.config();
    let header = format!(
        "{src}: DINOv3 ViT (D {}, {} blocks, {} heads, {} registers, patch {ph}×{pw}, {} MLP, {}), {dtype:?} on {}\n{}: {}×{} → {}×{}",
        c.hidden_size,
        c.num_hidden_layers,
        c.num_attention_heads,
        c.num_register_tokens,
        if c.use_gated_mlp { "gated" } else { "plain" },
        c.hidden_act,
        a.device,
        a.image.display(),
        image.width,
        image.height,
        a.size,
        a.size,
    );
    Ok(Embedded {
        summary,
        header,
        unused: model.unused_tensors().to_vec(),
    })
}

// ---------------------------------------------------------------------------------------------
// Viewing an episode.

/// What [`view`] shows.
#[derive(Clone, Debug)]
pub struct ViewSpec {
    /// A dataset directory, or `DIR:N` naming episode N.
    pub source: String,
    /// The episode (default 0; must agree with a `DIR:N` source).
    pub index: Option<usize>,
    /// Write one PNG figure per arm–hand pair into this directory.
    pub png: Option<PathBuf>,
    /// Write a rerun recording here (needs the `rerun` feature of `nestdex-plot`).
    pub rrd: Option<PathBuf>,
    /// Where the hand sits on the arm's flange (for the rerun recording).
    pub mount: HandMount,
}

/// One pair of a viewed episode.
#[derive(Clone, Debug, Serialize)]
pub struct ViewedPair {
    /// The pair's name.
    pub name: String,
    /// The signals it recorded.
    pub signals: Vec<&'static str>,
}

/// A file [`view`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ViewedFile {
    /// Where.
    pub path: String,
    /// The pair a figure draws.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pair: Option<usize>,
    /// A figure's width (px).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    /// A figure's height (px).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    /// A figure's panel titles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub panels: Option<Vec<String>>,
    /// A rerun recording's steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerun_steps: Option<usize>,
}

/// One recorded episode, summarised.
#[derive(Clone, Debug, Serialize)]
pub struct Viewed {
    /// The dataset directory.
    pub dataset: String,
    /// The dataset's name.
    pub name: String,
    /// The episode's index.
    pub episode: usize,
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Control steps.
    pub steps: usize,
    /// Duration (s).
    pub duration_s: f64,
    /// The success label.
    pub success: Option<bool>,
    /// The task.
    pub task: Option<String>,
    /// Events recorded.
    pub events: usize,
    /// Event counts by kind.
    pub event_kinds: std::collections::BTreeMap<String, usize>,
    /// The skills used, in order of first use.
    pub skills: Vec<String>,
    /// The arm–hand pairs.
    pub pairs: Vec<ViewedPair>,
    /// Files written.
    pub files: Vec<ViewedFile>,
    /// The summary in words.
    #[serde(skip)]
    pub text: String,
}

impl fmt::Display for Viewed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)?;
        for file in &self.files {
            write!(f, "\nwrote {}", file.path)?;
        }
        Ok(())
    }
}

/// The dataset directory and episode index `source` and `index` name.
fn locate(source: &str, index: Option<usize>) -> Result<(PathBuf, usize)> {
    let whole = PathBuf::from(source);
    let (dir, from_source) = if whole.exists() {
        (whole, None)
    } else if let Some((dir, n)) = source.rsplit_once(':')
        && let Ok(n) = n.parse::<usize>()
    {
        (PathBuf::from(dir), Some(n))
    } else {
        (whole, None)
    };
    let index = match (from_source, index) {
        (Some(a), Some(b)) if a != b => {
            return usage(format!(
                "{source} names episode {a} but --episode says {b}: give one of them"
            ));
        }
        (Some(a), _) => a,
        (None, b) => b.unwrap_or(0),
    };
    if !dir.is_dir() {
        return fail(format!("no dataset directory at {}", dir.display()));
    }
    Ok((dir, index))
}

/// Summarises one recorded episode, and draws it (PNG per pair, rerun recording) on request.
pub fn view(a: &ViewSpec) -> Result<Viewed> {
    let (dir, index) = locate(&a.source, a.index)?;
    let in_dataset = |e| Error::Failed(format!("dataset {}: {e}", dir.display()));
    let ds = Dataset::open(&dir).map_err(in_dataset)?;
    let n = ds.len();
    if n == 0 {
        return fail(format!("dataset {} has no episodes", dir.display()));
    }
    if index >= n {
        let count = if n == 1 {
            "1 episode (0)".to_string()
        } else {
            format!("{n} episodes (0 to {})", n - 1)
        };
        return usage(format!(
            "episode {index} is out of range: {} has {count}",
            dir.display()
        ));
    }
    let ep = ds.episode(index).map_err(in_dataset)?;
    let desc = ds.description();
    let summary = EpisodeSummary::of(&ep, desc);
    let mut files = Vec::new();
    if let Some(out) = &a.png {
        create_dir(out)?;
        for k in 0..ep.pairs.len() {
            let fig = pair_figure(&ep, desc, index, k, &summary);
            let path = out.join(format!("episode{index}_pair{k}.png"));
            render_png(&fig, &path)?;
            files.push(ViewedFile {
                path: path.display().to_string(),
                pair: Some(k),
                width: Some(fig.width),
                height: Some(fig.height),
                panels: Some(fig.panels.iter().map(|p| p.title.clone()).collect()),
                rerun_steps: None,
            });
        }
    }
    if let Some(path) = &a.rrd {
        let steps = nestdex_plot::rerun_export::export(desc, &ep, path, &a.mount)?;
        files.push(ViewedFile {
            path: path.display().to_string(),
            pair: None,
            width: None,
            height: None,
            panels: None,
            rerun_steps: Some(steps),
        });
    }
    Ok(Viewed {
        dataset: dir.display().to_string(),
        name: desc.name.clone(),
        episode: index,
        episodes: n,
        steps: summary.steps,
        duration_s: summary.duration,
        success: ep.success,
        task: ep.task().map(str::to_string),
        events: ep.events.len(),
        event_kinds: summary.event_kinds.clone(),
        skills: summary.skills.clone(),
        pairs: desc
            .pairs
            .iter()
            .zip(&summary.signals)
            .map(|(p, s)| ViewedPair {
                name: p.name.clone(),
                signals: s.clone(),
            })
            .collect(),
        files,
        text: summary.text(&ep, &ds, index),
    })
}

fn create_dir(out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| {
        Error::Failed(format!(
            "cannot create output directory {}: {e}",
            out.display()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Output;

    #[test]
    fn tests_render_as_text_and_as_the_json_keys_scripts_read() {
        // Complete separation of 3 against 3: U = 0, exact two-sided p = 2 / C(6, 3) = 0.1.
        let mw = mann_whitney("1, 2, 3", "4,5,6").unwrap();
        assert_eq!((mw.u, mw.method.as_str(), mw.sizes), (0.0, "exact", (3, 3)));
        assert!((mw.p - 0.1).abs() < 1e-12, "{}", mw.p);
        let out = Output::of(&mw);
        assert_eq!(
            out.json,
            serde_json::json!({ "u": 0.0, "p": mw.p, "method": "exact" })
        );
        assert!(
            out.text.contains("n_A = 3, n_B = 3\nU = 0\n"),
            "{}",
            out.text
        );

        let f = fisher((3, 10), (8, 10)).unwrap();
        let out = Output::of(&f);
        assert_eq!(out.json, serde_json::json!({ "p": f.p }));
        assert!(
            out.text
                .starts_with("Fisher's exact test, two-sided: A 3/10 vs B 8/10\n")
        );
        assert!(matches!(fisher((11, 10), (1, 2)), Err(Error::Usage(_))));
    }

    #[test]
    fn samples_name_the_bad_value() {
        let e = parse_sample("A", "1,x,3").unwrap_err().to_string();
        assert_eq!(e, "sample A: value 2 ('x') is not a number");
        let e = parse_sample("B", "1,,3").unwrap_err().to_string();
        assert_eq!(e, "sample B: value 2 is empty");
        assert_eq!(
            parse_sample("B", " ").unwrap_err().to_string(),
            "sample B is empty"
        );
        let e = parse_sample("A", "1,inf").unwrap_err().to_string();
        assert_eq!(e, "sample A: value 2 (inf) is not finite");
    }

    #[test]
    fn jerk_refuses_settings_before_reading_the_file() {
        let spec = |order, rate| JerkSpec {
            traj: "/nonexistent.csv".into(),
            rate,
            window: 0.21,
            order,
            series: None,
        };
        assert!(matches!(jerk_file(&spec(2, 100.0)), Err(Error::Usage(_))));
        assert!(matches!(
            jerk_file(&spec(3, f64::NAN)),
            Err(Error::Usage(_))
        ));
        assert!(matches!(jerk_file(&spec(3, 100.0)), Err(Error::Failed(_))));
    }
}
