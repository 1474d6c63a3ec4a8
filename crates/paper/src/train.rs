//! Training from datasets: one inner policy per skill ([`train_inner`]), the H-VAE
//! ([`train_hvae`]) and the outer policy ([`train_outer`], on hand commands or H-VAE latents,
//! its own small encoder or a frozen DINOv3 one), as `nestdex train-*` runs them, with the
//! dataset checks those commands make (a skill the dataset lacks, no successful episode, a
//! held-out set recorded differently) as named errors.

use std::fmt;
use std::path::{Path, PathBuf};

use nestdex_act::{
    ArmActions, Convergence, HeldOutLoss, InnerOptions, InnerTraining, OuterOptions, OuterTraining,
    Preset, SkillInfo, StateFeatures, TrainConfig,
};
use nestdex_data::{Dataset, DatasetInfo, Episode};
use nestdex_hvae::{Hvae, HvaeConfig};
use serde::Serialize;

use crate::{Error, Result, err, fail, usage};

/// Options shared by the training commands.
#[derive(Clone, Debug)]
pub struct TrainCommon {
    /// Model preset: paper, small or tiny.
    pub preset: String,
    /// Optimiser steps (default: the preset's).
    pub steps: Option<usize>,
    /// Batch size (default: the preset's).
    pub batch: Option<usize>,
    /// Learning rate (default: the preset's).
    pub lr: Option<f64>,
    /// Seed.
    pub seed: u64,
    /// cpu, or cuda / cuda:N (built with --features cuda).
    pub device: String,
    /// CPU threads for training (0: one per core); each batch is split over them (data-parallel).
    pub threads: usize,
    /// Hide the progress bar.
    pub quiet: bool,
    /// Also save a checkpoint every this many steps (0: only at the end); each save is
    /// complete on its own, so a crash loses at most this many steps.
    pub save_every: usize,
    /// Start from step 0 even if the output directory holds a checkpoint (it is replaced at
    /// the first save). Without it, a checkpoint there is resumed, or training refuses.
    pub fresh: bool,
    /// A stop request (Ctrl-C): training saves what it has and stops.
    pub stop: Option<nestdex_core::StopFlag>,
}

/// What `nestdex train-inner` is asked for.
#[derive(Clone, Debug)]
pub struct TrainInnerSpec {
    /// Skill-demonstration dataset.
    pub dataset: PathBuf,
    /// The skill to train (episodes whose `skill` metadata names it, or every episode of a
    /// single-skill dataset).
    pub skill: String,
    /// Output policy directory (an existing checkpoint there is resumed).
    pub out: PathBuf,
    /// The text a skill selector sees (default: the skill name).
    pub description: Option<String>,
    /// History length h.
    pub history: usize,
    /// Chunk horizon H_in.
    pub horizon: usize,
    /// Which arm–hand pair's hand to learn.
    pub pair: usize,
    /// The shared training settings.
    pub common: TrainCommon,
}

/// What `nestdex train-hvae` is asked for.
#[derive(Clone, Debug)]
pub struct TrainHvaeSpec {
    /// Complete-task dataset (hand commands after the guards are the training data).
    pub dataset: PathBuf,
    /// Output directory.
    pub out: PathBuf,
    /// Which arm–hand pair's hand.
    pub pair: usize,
    /// Train on every episode, not only those labelled successful.
    pub all_episodes: bool,
    /// Pool the hand commands of every pair (same hand model on each arm, as in the bimanual
    /// task) instead of `--pair`'s alone.
    pub all_pairs: bool,
    /// Epochs (paper: 100).
    pub epochs: usize,
    /// β, the weight of the KL term in the negative ELBO (the decoder's Gaussian negative
    /// log-likelihood of the standardised command + β·KL); default 1, the original VAE's
    /// objective (`HvaeConfig::default`).
    pub kl_weight: Option<f64>,
    /// Fix the decoder's output variance at 1 ([`nestdex_hvae::DecoderVariance::Unit`])
    /// instead of learning it.
    pub unit_variance: bool,
    /// Batch size (paper: 512).
    pub batch: usize,
    /// Seed.
    pub seed: u64,
    /// cpu, or cuda / cuda:N.
    pub device: String,
    /// Hide the progress bar.
    pub quiet: bool,
    /// Replace an H-VAE already in the output directory (without it, that is an error).
    pub fresh: bool,
    /// A stop request (Ctrl-C): training saves what it has and stops.
    pub stop: Option<nestdex_core::StopFlag>,
}

/// What `nestdex train-outer` is asked for.
#[derive(Clone, Debug)]
pub struct TrainOuterSpec {
    /// Complete-task dataset.
    pub dataset: PathBuf,
    /// An H-VAE directory: train on its hand latents instead of hand commands.
    pub hvae: Option<PathBuf>,
    /// Output policy directory (an existing checkpoint there is resumed).
    pub out: PathBuf,
    /// Chunk horizon H (paper: 100).
    pub horizon: usize,
    /// A DINOv3 checkpoint directory: the policy sees this frozen encoder's tokens, embedded
    /// once into the dataset's embedding cache (built or refreshed as needed), instead of
    /// training its own small encoder.
    pub encoder: Option<PathBuf>,
    /// The encoder's input size (pixels, square; a multiple of its patch size).
    pub encoder_size: usize,
    /// Train on every episode, not only those labelled successful.
    pub all_episodes: bool,
    /// Arm actions: `absolute` (the command sent, the paper's) or `relative` (the command minus
    /// the measured arm position when the chunk is predicted).
    pub arm_actions: String,
    /// Held-out demonstrations (a dataset recorded like `--dataset`, its successful episodes):
    /// their loss is measured during training and reported.
    pub held_out: Option<PathBuf>,
    /// Measure the held-out loss every this many steps.
    pub eval_every: usize,
    /// Held-out samples per measurement (evenly spaced over the held-out demonstrations).
    pub eval_samples: usize,
    /// Stop once the mean held-out loss over the last 20 % of the steps is within 2 % of its
    /// minimum (needs --held-out; --steps stays the cap; never before this many steps).
    pub until_converged: Option<usize>,
    /// Keep the checkpoints at these step counts as OUT/steps/N/ (comma-separated).
    pub snapshots: Vec<usize>,
    /// Random-shift augmentation: shift each training frame by up to this many pixels along
    /// each axis, edges repeated (0: off; at most 16).
    pub image_shift: usize,
    /// Robot-state features the policy reads: `positions` (arm and hand q), `arm-positions`,
    /// `no-arm-effort` or `all` (arm q, arm effort, hand q, hand effort).
    pub state_features: String,
    /// Also read each demonstration's privileged scene state (its `scene_state` metadata):
    /// an oracle policy, rolled out on a platform that gives the state.
    pub scene_state: bool,
    /// Remove the demonstrations' interior pauses before sampling (the default
    /// [`nestdex_data::PauseRule`]: no command moving 0.01 rad and no position 0.005 rad for
    /// 0.2 s or more, motion after).
    pub trim_pauses: bool,
    /// The shared training settings.
    pub common: TrainCommon,
}

impl TrainCommon {
    fn train_config(&self, base: &TrainConfig) -> TrainConfig {
        TrainConfig {
            steps: self.steps.unwrap_or(base.steps),
            batch: self.batch.unwrap_or(base.batch),
            lr: self.lr.unwrap_or(base.lr),
            seed: self.seed,
            warmup: if self.steps.is_some_and(|s| s < base.warmup * 4) {
                0
            } else {
                base.warmup
            },
            checkpoint_every: self.save_every,
            ..base.clone()
        }
    }
}

/// A training error with `context`: a checkpoint that cannot be resumed is a refused setting
/// (the way out is `--fresh` or another output directory), anything else a failure.
fn train_err(context: String) -> impl FnOnce(nestdex_act::Error) -> Error {
    move |e| match e {
        nestdex_act::Error::Resume { .. } => Error::Usage(format!("{context}: {e}")),
        other => Error::Failed(format!("{context}: {other}")),
    }
}

fn open(path: &Path) -> Result<(Dataset, Vec<Episode>)> {
    let ds = Dataset::open(path).map_err(err(format!("dataset {}", path.display())))?;
    let eps = ds
        .load_all()
        .map_err(err(format!("dataset {}", path.display())))?;
    Ok((ds, eps))
}

/// The demonstrations a task-level model learns from: the successful episodes when any episode
/// carries a success label (failed and unlabelled attempts stay in the dataset but are not
/// imitated), or every episode with `all`.
fn demonstrations(path: &std::path::Path, eps: Vec<Episode>, all: bool) -> Result<Vec<Episode>> {
    if all || eps.iter().all(|e| e.success.is_none()) {
        return Ok(eps);
    }
    let n = eps.len();
    let ok: Vec<Episode> = eps
        .into_iter()
        .filter(|e| e.success == Some(true))
        .collect();
    if ok.is_empty() {
        return fail(format!(
            "dataset {}: none of its {n} episodes succeeded (nothing to imitate; --all-episodes trains on them anyway)",
            path.display()
        ));
    }
    Ok(ok)
}

/// Trains one inner policy on a skill's demonstrations (`nestdex train-inner`).
pub fn train_inner(a: &TrainInnerSpec) -> Result<InnerTrained> {
    let preset =
        Preset::named(&a.common.preset).map_err(|e| Error::Usage(format!("--preset: {e}")))?;
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| Error::Usage(format!("--device: {e}")))?;
    let (ds, eps) = open(&a.dataset)?;
    let tagged = eps.iter().any(|e| e.metadata.contains_key("skill"));
    let chosen: Vec<Episode> = if tagged {
        eps.into_iter()
            .filter(|e| e.metadata.get("skill").map(String::as_str) == Some(a.skill.as_str()))
            .collect()
    } else if ds.description().skills.is_empty() || ds.description().skills == [a.skill.clone()] {
        eps
    } else {
        return usage(format!(
            "dataset {}: no episode of skill '{}' (it holds skills {:?} and its episodes carry no 'skill' metadata)",
            a.dataset.display(),
            a.skill,
            ds.description().skills
        ));
    };
    if chosen.is_empty() {
        return usage(format!(
            "dataset {}: no episode of skill '{}'",
            a.dataset.display(),
            a.skill
        ));
    }
    let pair = ds
        .description()
        .pairs
        .get(a.pair)
        .ok_or_else(|| Error::Failed(format!("dataset has no pair {}", a.pair)))?;
    let skill = SkillInfo {
        name: a.skill.clone(),
        description: a.description.clone().unwrap_or_else(|| a.skill.clone()),
        joint_names: pair.hand_joints.clone(),
    };
    let cfg = a.common.train_config(&preset.inner_train);
    let r = nestdex_act::train_inner(
        &chosen,
        &InnerTraining {
            pair: a.pair,
            skill: &skill,
            transformer: &preset.transformer,
            history: a.history,
            horizon: a.horizon,
            train: &cfg,
            options: &InnerOptions {
                fresh: a.common.fresh,
                stop: a.common.stop.clone(),
            },
            device: &device,
            out: &a.out,
            progress: !a.common.quiet,
        },
    )
    .map_err(train_err(format!("training inner policy '{}'", a.skill)))?;
    Ok(InnerTrained {
        skill: a.skill.clone(),
        demos: chosen.len(),
        preset: preset.name.to_string(),
        steps: r.steps,
        initial_loss: r.initial_loss,
        final_loss: r.final_loss,
        samples_per_second: r.samples_per_second,
        out: a.out.clone(),
    })
}

/// Trains the H-VAE on a dataset's hand commands (`nestdex train-hvae`).
pub fn train_hvae(a: &TrainHvaeSpec) -> Result<HvaeTrained> {
    let device =
        nestdex_nn::parse_device(&a.device).map_err(|e| Error::Usage(format!("--device: {e}")))?;
    let (ds, eps) = open(&a.dataset)?;
    let eps = demonstrations(&a.dataset, eps, a.all_episodes)?;
    let pair = ds
        .description()
        .pairs
        .get(a.pair)
        .ok_or_else(|| Error::Failed(format!("dataset has no pair {}", a.pair)))?;
    let pairs: Vec<usize> = if a.all_pairs {
        let d = ds.description();
        if let Some(k) = d.pairs.iter().position(|p| p.hand_dof() != pair.hand_dof()) {
            return fail(format!(
                "--all-pairs: pair {k} has {} hand joints, pair {} has {}",
                d.pairs[k].hand_dof(),
                a.pair,
                pair.hand_dof()
            ));
        }
        (0..d.pairs.len()).collect()
    } else {
        vec![a.pair]
    };
    let mut commands = Vec::new();
    for (i, e) in eps.iter().enumerate() {
        for &k in &pairs {
            match &e.pairs[k].hand_command {
                Some(c) => commands.extend_from_slice(c.as_slice()),
                None => {
                    return fail(format!(
                        "dataset {}: episode {i} has no hand commands for pair {k}",
                        a.dataset.display()
                    ));
                }
            }
        }
    }
    if commands.is_empty() {
        return fail(format!(
            "dataset {} has no hand commands",
            a.dataset.display()
        ));
    }
    let cfg = HvaeConfig {
        command_dim: pair.hand_dof(),
        epochs: a.epochs,
        batch: a.batch,
        seed: a.seed,
        kl_weight: a.kl_weight.unwrap_or(HvaeConfig::default().kl_weight),
        decoder_variance: if a.unit_variance {
            nestdex_hvae::DecoderVariance::Unit
        } else {
            nestdex_hvae::DecoderVariance::Learned
        },
        ..HvaeConfig::default()
    };
    if !a.fresh
        && nestdex_nn::Checkpoint::open(&a.out).is_ok_and(|c| c.has(nestdex_hvae::CONFIG_FILE))
    {
        return usage(format!(
            "{} already holds an H-VAE (train-hvae does not resume one): pass --fresh to replace it",
            a.out.display()
        ));
    }
    let (vae, r) = Hvae::train_with(&commands, &cfg, &device, !a.quiet, a.stop.as_ref())
        .map_err(err("training the H-VAE".into()))?;
    if r.epochs == 0 {
        return fail("interrupted before the first epoch: nothing was trained or saved");
    }
    vae.save(&a.out).map_err(err("saving the H-VAE".into()))?;
    let n = commands.len() / pair.hand_dof();
    Ok(HvaeTrained {
        commands: n,
        episodes: eps.len(),
        command_dim: cfg.command_dim,
        latent_dim: cfg.latent_dim,
        initial_recon: r.initial_recon,
        final_recon: r.final_recon,
        final_kl: r.final_kl,
        seconds: r.seconds,
        epochs: r.epochs,
        planned_epochs: cfg.epochs,
        interrupted: r.interrupted,
        active_latents: r.active_latents,
        decoder_std: r.decoder_std,
        out: a.out.clone(),
    })
}

/// Trains an outer policy on hand commands or H-VAE latents (`nestdex train-outer`).
pub fn train_outer(a: &TrainOuterSpec) -> Result<OuterTrained> {
    let preset =
        Preset::named(&a.common.preset).map_err(|e| Error::Usage(format!("--preset: {e}")))?;
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| Error::Usage(format!("--device: {e}")))?;
    let (ds, all) = open(&a.dataset)?;
    let total = all.len();
    let eps = demonstrations(&a.dataset, all, a.all_episodes)?;
    if a.encoder.is_some() && eps.len() != total {
        return usage(format!(
            "dataset {}: with --encoder the outer policy reads the embedding cache of every episode; {} of {total} succeeded — pass --all-episodes, or collect the successful ones into their own dataset",
            a.dataset.display(),
            eps.len()
        ));
    }
    let vae = match &a.hvae {
        Some(dir) => {
            Some(Hvae::load(dir, &device).map_err(err(format!("H-VAE {}", dir.display())))?)
        }
        None => None,
    };
    let cfg = a.common.train_config(&preset.outer_train);
    let codec = vae.as_ref().map(|v| v as &dyn nestdex_core::ActionCodec);
    let held_out = match &a.held_out {
        Some(dir) => {
            let (hds, heps) = open(dir)?;
            if hds.description().pairs != ds.description().pairs
                || hds.description().cameras != ds.description().cameras
            {
                return fail(format!(
                    "held-out dataset {} was recorded with other pairs or cameras than {}",
                    dir.display(),
                    a.dataset.display()
                ));
            }
            demonstrations(dir, heps, a.all_episodes)?
        }
        None => Vec::new(),
    };
    if a.until_converged.is_some() && held_out.is_empty() {
        return usage("--until-converged needs --held-out DATASET");
    }
    let options = OuterOptions {
        arm_actions: ArmActions::named(&a.arm_actions).map_err(err("--arm-actions".into()))?,
        held_out: &held_out,
        eval_every: a.eval_every,
        eval_samples: a.eval_samples,
        converge: a.until_converged.map(|min_steps| Convergence {
            min_steps,
            ..Convergence::default()
        }),
        snapshots: a.snapshots.clone(),
        fresh: a.common.fresh,
        stop: a.common.stop.clone(),
        image_shift: a.image_shift,
        state_features: StateFeatures::named(&a.state_features)
            .map_err(err("--state-features".into()))?,
        scene_state: a.scene_state,
        trim_pauses: a.trim_pauses.then(nestdex_data::PauseRule::default),
    };
    if a.encoder.is_some() && (!held_out.is_empty() || options.arm_actions != ArmActions::Absolute)
    {
        return usage("--encoder does not combine with --held-out or --arm-actions relative yet");
    }
    let r = match &a.encoder {
        None => nestdex_nn::with_threads(a.common.threads, || {
            let codec = vae.as_ref().map(|v| v as &dyn nestdex_core::ActionCodec);
            nestdex_act::train_outer(
                &eps,
                &OuterTraining {
                    description: ds.description(),
                    codec,
                    transformer: &preset.transformer,
                    horizon: a.horizon,
                    train: &cfg,
                    options: &options,
                    device: &device,
                    out: &a.out,
                    progress: !a.common.quiet,
                },
            )
        })
        .map_err(err("--threads".into()))?,
        Some(dir) => {
            let mut enc = crate::rollout::load_encoder(dir, a.encoder_size)?;
            let mut caches = Vec::new();
            for cam in &ds.description().cameras {
                let (cache, _) = nestdex_vision::EmbeddingCache::build_or_load_showing(
                    &a.dataset,
                    &cam.name,
                    &mut enc,
                    !a.common.quiet,
                )
                .map_err(err(format!("embedding camera '{}'", cam.name)))?;
                caches.push(cache);
            }
            nestdex_act::train_outer_frozen(
                &eps,
                &caches,
                &nestdex_act::OuterTraining {
                    description: ds.description(),
                    codec,
                    transformer: &preset.transformer,
                    horizon: a.horizon,
                    train: &cfg,
                    device: &device,
                    out: &a.out,
                    progress: !a.common.quiet,
                    options: &Default::default(),
                },
            )
        }
    }
    .map_err(train_err("training the outer policy".into()))?;
    Ok(OuterTrained {
        episodes: eps.len(),
        hvae: a.hvae.clone(),
        encoder: a.encoder.clone(),
        preset: preset.name.to_string(),
        steps: r.steps,
        initial_loss: r.initial_loss,
        final_loss: r.final_loss,
        samples_per_second: r.samples_per_second,
        out: a.out.clone(),
        arm_actions: a.arm_actions.clone(),
        held_out_episodes: held_out.len(),
        losses: r.losses,
        held_out: r.held_out,
        converged_at: r.converged_at,
        pause_steps_removed: r.pause_steps_removed,
    })
}

/// A dataset's contents, as `nestdex dataset info` shows them.
#[derive(Clone, Debug, Serialize)]
pub struct DatasetSummary {
    /// Episodes, lengths, skills, success labels, size on disk.
    #[serde(flatten)]
    pub info: DatasetInfo,
    /// The dataset directory.
    #[serde(skip)]
    pub dir: PathBuf,
}

impl fmt::Display for DatasetSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.dir.display(), self.info)
    }
}

/// What `nestdex dataset info` says about the dataset in `dir`.
pub fn dataset_info(dir: &Path) -> Result<DatasetSummary> {
    let ds = Dataset::open(dir).map_err(err(format!("dataset {}", dir.display())))?;
    let info = ds
        .info()
        .map_err(err(format!("dataset {}", dir.display())))?;
    Ok(DatasetSummary {
        info,
        dir: dir.to_path_buf(),
    })
}

/// What `nestdex dataset export-lerobot` wrote.
#[derive(Clone, Debug, Serialize)]
pub struct LerobotExported(pub nestdex_lerobot::ExportReport);

impl fmt::Display for LerobotExported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.0;
        write!(
            f,
            "wrote LeRobot {} dataset {}: {} episodes, {} frames at {} fps (every {} control steps), \
             {} tasks, {} video files\nfeatures: {}",
            nestdex_lerobot::CODEBASE_VERSION,
            r.out.display(),
            r.episodes,
            r.frames,
            r.fps,
            r.stride,
            r.tasks.len(),
            r.videos,
            r.features.join(", ")
        )
    }
}

/// Exports the dataset in `dir` as a LeRobot v3.0 dataset in `out` ([`nestdex_lerobot::export`]);
/// with `video` (a codec name: `av1` or `h264`) the cameras become MP4 video features encoded
/// by the `ffmpeg` on `PATH` (looked for before anything is written).
pub fn export_lerobot(
    dir: &Path,
    out: &Path,
    fps: Option<f64>,
    video: Option<&str>,
) -> Result<LerobotExported> {
    let video = match video {
        Some(codec) => Some(nestdex_lerobot::VideoExport::new(
            nestdex_lerobot::VideoCodec::named(codec)?,
            nestdex_lerobot::Ffmpeg::on_path()?,
        )),
        None => None,
    };
    let ds = Dataset::open(dir).map_err(err(format!("dataset {}", dir.display())))?;
    let opts = nestdex_lerobot::ExportOptions {
        fps,
        robot_type: None,
        video,
    };
    Ok(LerobotExported(nestdex_lerobot::export(&ds, out, &opts)?))
}

/// What `nestdex dataset import-lerobot` reads and how.
#[derive(Clone, Debug)]
pub struct LerobotImportSpec {
    /// The LeRobot dataset.
    pub src: PathBuf,
    /// The NestDex dataset to create.
    pub out: PathBuf,
    /// `skill-demos` or `task-demos`.
    pub kind: String,
    /// A mapping file (JSON, [`nestdex_lerobot::Mapping`]).
    pub mapping: Option<PathBuf>,
    /// Image features to keep (empty: all).
    pub images: Vec<String>,
    /// Zero efforts for skill demos without them.
    pub zero_effort: bool,
}

impl From<(PathBuf, PathBuf, String, Option<PathBuf>, Vec<String>, bool)> for LerobotImportSpec {
    /// (src, out, kind, mapping, images, zero_effort).
    fn from(v: (PathBuf, PathBuf, String, Option<PathBuf>, Vec<String>, bool)) -> Self {
        let (src, out, kind, mapping, images, zero_effort) = v;
        LerobotImportSpec {
            src,
            out,
            kind,
            mapping,
            images,
            zero_effort,
        }
    }
}

/// What `nestdex dataset import-lerobot` wrote.
#[derive(Clone, Debug, Serialize)]
pub struct LerobotImported(pub nestdex_lerobot::ImportReport);

impl fmt::Display for LerobotImported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.0;
        write!(
            f,
            "read LeRobot {} into {}: {} episodes, {} steps at {} Hz, cameras: {}",
            r.codebase_version,
            r.out.display(),
            r.episodes,
            r.steps,
            r.control_rate_hz,
            if r.cameras.is_empty() {
                "none".into()
            } else {
                r.cameras.join(", ")
            }
        )
    }
}

/// Reads a LeRobot v3.0 dataset into a new NestDex dataset ([`nestdex_lerobot::import`]).
pub fn import_lerobot(spec: &LerobotImportSpec) -> Result<LerobotImported> {
    let mapping: Option<nestdex_lerobot::Mapping> = match &spec.mapping {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(err(p.display().to_string()))?;
            let m = serde_json::from_str(&text)
                .map_err(|e| Error::Usage(format!("mapping file {}: {e}", p.display())))?;
            Some(m)
        }
    };
    let defaults = nestdex_lerobot::ImportOptions::default();
    let key = |get: fn(&nestdex_lerobot::Mapping) -> Option<String>, default: String| {
        mapping.as_ref().and_then(get).unwrap_or(default)
    };
    let opts = nestdex_lerobot::ImportOptions {
        kind: nestdex_lerobot::ImportKind::named(&spec.kind)?,
        state_key: key(|m| m.state.clone(), defaults.state_key),
        action_key: key(|m| m.action.clone(), defaults.action_key),
        image_keys: spec.images.clone(),
        mapping: mapping.clone(),
        zero_effort: spec.zero_effort,
        ffmpeg: None,
    };
    Ok(LerobotImported(nestdex_lerobot::import(
        &spec.src, &spec.out, &opts,
    )?))
}

/// One inner policy trained ([`train_inner`]).
#[derive(Clone, Debug, Serialize)]
pub struct InnerTrained {
    /// The skill.
    pub skill: String,
    /// Demonstrations trained on.
    pub demos: usize,
    /// The preset.
    #[serde(skip)]
    pub preset: String,
    /// Optimiser steps taken (in this run and any it resumed).
    pub steps: usize,
    /// Loss at the first step.
    pub initial_loss: f64,
    /// Loss at the last step.
    pub final_loss: f64,
    /// Training throughput (samples/s over whole steps).
    pub samples_per_second: f64,
    /// The policy directory.
    pub out: PathBuf,
}

impl fmt::Display for InnerTrained {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "inner policy '{}' ({} demos, preset {}): loss {:.4} → {:.4} over {} steps, {:.0} samples/s\nwrote {}",
            self.skill,
            self.demos,
            self.preset,
            self.initial_loss,
            self.final_loss,
            self.steps,
            self.samples_per_second,
            self.out.display()
        )
    }
}

/// The H-VAE trained ([`train_hvae`]).
#[derive(Clone, Debug, Serialize)]
pub struct HvaeTrained {
    /// Hand commands trained on.
    pub commands: usize,
    /// Episodes they came from.
    pub episodes: usize,
    /// Command width.
    #[serde(skip)]
    pub command_dim: usize,
    /// Latent width.
    #[serde(skip)]
    pub latent_dim: usize,
    /// Reconstruction loss of the first epoch.
    pub initial_recon: f64,
    /// Reconstruction loss of the last epoch.
    pub final_recon: f64,
    /// KL term of the last epoch.
    pub final_kl: f64,
    /// Training time (s).
    pub seconds: f64,
    /// Epochs run.
    pub epochs: usize,
    /// Epochs asked for.
    #[serde(skip)]
    pub planned_epochs: usize,
    /// Whether an interrupt ended training early.
    pub interrupted: bool,
    /// Latent dimensions in use ([`nestdex_hvae::HvaeReport::active_latents`]).
    pub active_latents: usize,
    /// The decoder's output standard deviation, standardised units (RMS over the features).
    pub decoder_std: f64,
    /// The H-VAE directory.
    pub out: PathBuf,
}

impl fmt::Display for HvaeTrained {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "H-VAE ({} hand commands of {} episodes, {} → {}, {} latents used): reconstruction {:.4} → {:.4}, KL {:.3}, decoder σ {:.3}, {:.1} s",
            self.commands,
            self.episodes,
            self.command_dim,
            self.latent_dim,
            self.active_latents,
            self.initial_recon,
            self.final_recon,
            self.final_kl,
            self.decoder_std,
            self.seconds,
        )?;
        if self.interrupted {
            write!(
                f,
                ", interrupted after {} of {} epochs",
                self.epochs, self.planned_epochs
            )?;
        }
        write!(f, "\nwrote {}", self.out.display())
    }
}

/// An outer policy trained ([`train_outer`]).
#[derive(Clone, Debug, Serialize)]
pub struct OuterTrained {
    /// Demonstrations trained on.
    pub episodes: usize,
    /// The H-VAE whose latents it predicts.
    pub hvae: Option<PathBuf>,
    /// The frozen DINOv3 encoder it reads.
    pub encoder: Option<PathBuf>,
    /// The preset.
    #[serde(skip)]
    pub preset: String,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Loss at the first step.
    pub initial_loss: f64,
    /// Loss at the last step.
    pub final_loss: f64,
    /// Training throughput (samples/s over whole steps).
    pub samples_per_second: f64,
    /// The policy directory.
    pub out: PathBuf,
    /// `absolute` or `relative`.
    pub arm_actions: String,
    /// Held-out demonstrations measured.
    pub held_out_episodes: usize,
    /// (step, training loss) samples.
    pub losses: Vec<(usize, f64)>,
    /// Held-out losses measured during training.
    pub held_out: Vec<HeldOutLoss>,
    /// The step the held-out loss converged at.
    pub converged_at: Option<usize>,
    /// Demonstration steps removed as pauses before sampling (`--trim-pauses`; 0 without).
    pub pause_steps_removed: usize,
}

impl fmt::Display for OuterTrained {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "outer policy ({} episodes, {}, preset {}): loss {:.4} → {:.4} over {} steps, {:.0} samples/s",
            self.episodes,
            if self.hvae.is_some() {
                "H-VAE latents"
            } else {
                "hand commands"
            },
            self.preset,
            self.initial_loss,
            self.final_loss,
            self.steps,
            self.samples_per_second,
        )?;
        if let (Some(first), Some(last)) = (self.held_out.first(), self.held_out.last()) {
            write!(
                f,
                "; held-out loss {:.4} → {:.4} (arm {:.4}, hand {:.4})",
                first.loss, last.loss, last.arm, last.hand
            )?;
            if let Some(s) = self.converged_at {
                write!(f, ", converged at step {s}")?;
            }
        }
        write!(f, "\nwrote {}", self.out.display())
    }
}
