//! `nestdex train-inner`, `train-hvae`, `train-outer`, `dataset …`: [`nestdex_paper::train`].

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::choices::{ArmActionsChoice, ImportKindChoice, PresetChoice, StateFeaturesChoice, name};
use nestdex_paper::train::{self, TrainCommon, TrainHvaeSpec, TrainInnerSpec, TrainOuterSpec};

use crate::{CliResult, Output};

/// Options shared by the training commands.
#[derive(Args, Debug)]
pub struct CommonTrain {
    /// Model preset: paper, small or tiny.
    #[arg(long, value_enum, default_value = "small")]
    preset: PresetChoice,
    /// Optimiser steps (default: the preset's).
    #[arg(long)]
    steps: Option<usize>,
    /// Batch size (default: the preset's).
    #[arg(long)]
    batch: Option<usize>,
    /// Learning rate (default: the preset's).
    #[arg(long)]
    lr: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, or cuda / cuda:N (built with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// CPU threads for training (0: one per core); each batch is split over them (data-parallel).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    /// Also save a whole checkpoint every N steps (0: only at the end): a crash loses ≤ N steps.
    #[arg(long, default_value_t = 0)]
    save_every: usize,
    /// Start from step 0 over a checkpoint in the output (default: resume it, or refuse).
    #[arg(long)]
    fresh: bool,
}

/// Arguments of `nestdex train-inner`.
#[derive(Args, Debug)]
pub struct TrainInnerArgs {
    /// Skill-demonstration dataset.
    #[arg(long)]
    dataset: PathBuf,
    /// The skill to train (episodes whose `skill` metadata names it; all, for one skill).
    #[arg(long)]
    skill: String,
    /// Output policy directory (an existing checkpoint there is resumed).
    #[arg(long)]
    out: PathBuf,
    /// The text a skill selector sees (default: the skill name).
    #[arg(long)]
    description: Option<String>,
    /// History length h.
    #[arg(long, default_value_t = 30)]
    history: usize,
    /// Chunk horizon H_in.
    #[arg(long, default_value_t = 30)]
    horizon: usize,
    /// Which arm–hand pair's hand to learn.
    #[arg(long, default_value_t = 0)]
    pair: usize,
    #[command(flatten)]
    common: CommonTrain,
}

/// Arguments of `nestdex train-hvae`.
#[derive(Args, Debug)]
pub struct TrainHvaeArgs {
    /// Complete-task dataset (hand commands after the guards are the training data).
    #[arg(long)]
    dataset: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Which arm–hand pair's hand.
    #[arg(long, default_value_t = 0)]
    pair: usize,
    /// Train on every episode, not only those labelled successful.
    #[arg(long)]
    all_episodes: bool,
    /// Pool every pair's hand commands (one hand model on each arm, bimanual), not `--pair`'s.
    #[arg(long)]
    all_pairs: bool,
    /// Epochs (paper: 100).
    #[arg(long, default_value_t = 100)]
    epochs: usize,
    /// β, the weight of the KL term in the negative ELBO; default 1, the original VAE's.
    #[arg(long)]
    kl_weight: Option<f64>,
    /// Fix the decoder's output variance at 1 (standardised units) instead of learning it.
    #[arg(long)]
    unit_variance: bool,
    /// Batch size (paper: 512).
    #[arg(long, default_value_t = 512)]
    batch: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, or cuda / cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    /// Replace an H-VAE already in the output directory (without it, that is an error).
    #[arg(long)]
    fresh: bool,
}

/// Arguments of `nestdex train-outer`.
#[derive(Args, Debug)]
pub struct TrainOuterArgs {
    /// Complete-task dataset.
    #[arg(long)]
    dataset: PathBuf,
    /// An H-VAE directory: train on its hand latents instead of hand commands.
    #[arg(long)]
    hvae: Option<PathBuf>,
    /// Output policy directory (an existing checkpoint there is resumed).
    #[arg(long)]
    out: PathBuf,
    /// Chunk horizon H (paper: 100).
    #[arg(long, default_value_t = 100)]
    horizon: usize,
    /// A DINOv3 checkpoint directory: the policy reads this frozen encoder's tokens (cached in
    /// the dataset's embedding cache, built as needed) instead of training its own encoder.
    #[arg(long)]
    encoder: Option<PathBuf>,
    /// The encoder's input size (pixels, square; a multiple of its patch size).
    #[arg(long, default_value_t = 256)]
    encoder_size: usize,
    /// Train on every episode, not only those labelled successful.
    #[arg(long)]
    all_episodes: bool,
    /// Arm actions: `absolute` (the command sent, the paper's) or `relative` (the command minus
    /// the measured arm position when the chunk is predicted).
    #[arg(long, value_enum, default_value = "absolute")]
    arm_actions: ArmActionsChoice,
    /// Held-out demonstrations (recorded like `--dataset`): their loss is measured and reported.
    #[arg(long)]
    held_out: Option<PathBuf>,
    /// Measure the held-out loss every this many steps.
    #[arg(long, default_value_t = 100)]
    eval_every: usize,
    /// Held-out samples per measurement (evenly spaced over the held-out demonstrations).
    #[arg(long, default_value_t = 256)]
    eval_samples: usize,
    /// Stop once the mean held-out loss over the last 20 % of the steps is within 2 % of its
    /// minimum (needs --held-out; --steps stays the cap; never before this many steps).
    #[arg(long)]
    until_converged: Option<usize>,
    /// Keep the checkpoints at these step counts as OUT/steps/N/ (comma-separated).
    #[arg(long, value_delimiter = ',')]
    snapshots: Vec<usize>,
    /// Random-shift augmentation: up to this many pixels per axis, edges repeated (0: off; ≤ 16)
    #[arg(long, default_value_t = 0)]
    image_shift: usize,
    /// Robot-state features the policy reads: `positions` (arm and hand q), `arm-positions`,
    /// `no-arm-effort` or `all` (arm q, arm effort, hand q, hand effort).
    #[arg(long, value_enum, default_value = "positions")]
    state_features: StateFeaturesChoice,
    /// Also read each demonstration's privileged `scene_state` (object placements): an oracle.
    #[arg(long)]
    scene_state: bool,
    /// Remove the demonstrations' interior pauses (nothing moves for ≥ 0.2 s, motion after).
    #[arg(long)]
    trim_pauses: bool,
    #[command(flatten)]
    common: CommonTrain,
}

/// `nestdex dataset …`.
#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Episodes, lengths, skills, success labels and size on disk.
    Info { dir: PathBuf },
    /// Write it as a new LeRobot v3.0 dataset OUT; --fps must divide the control rate.
    ExportLerobot {
        dir: PathBuf,
        out: PathBuf,
        #[arg(long)]
        fps: Option<f64>,
        /// Cameras as MP4 videos through the ffmpeg on PATH: av1 (default) or h264.
        #[arg(long, num_args = 0..=1, default_missing_value = "av1")]
        video: Option<String>,
    },
    /// Read a LeRobot v3.0 dataset SRC into a new NestDex dataset OUT (docs/data-format.md).
    ImportLerobot {
        src: PathBuf,
        out: PathBuf,
        #[arg(long, value_enum, default_value = "task-demos")]
        kind: ImportKindChoice,
        /// Where each pair's signals sit, the state/action keys (JSON; default: an export's names).
        #[arg(long)]
        mapping: Option<PathBuf>,
        /// Image or video features to keep as cameras (default: every one).
        #[arg(long)]
        image: Vec<String>,
        /// Import skill demos that have no efforts with zero efforts.
        #[arg(long)]
        zero_effort: bool,
    },
}

impl CommonTrain {
    /// The library's spec.
    pub(crate) fn spec(&self) -> TrainCommon {
        TrainCommon {
            preset: name(&self.preset),
            steps: self.steps,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            device: self.device.clone(),
            threads: self.threads,
            quiet: self.quiet,
            save_every: self.save_every,
            fresh: self.fresh,
            stop: Some(nestdex_paper::interrupt::stop_flag()),
        }
    }
}

impl TrainInnerArgs {
    /// The library's spec.
    pub(crate) fn spec(&self) -> TrainInnerSpec {
        TrainInnerSpec {
            dataset: self.dataset.clone(),
            skill: self.skill.clone(),
            out: self.out.clone(),
            description: self.description.clone(),
            history: self.history,
            horizon: self.horizon,
            pair: self.pair,
            common: self.common.spec(),
        }
    }
}

impl TrainHvaeArgs {
    /// The library's spec.
    pub(crate) fn spec(&self) -> TrainHvaeSpec {
        TrainHvaeSpec {
            dataset: self.dataset.clone(),
            out: self.out.clone(),
            pair: self.pair,
            all_episodes: self.all_episodes,
            all_pairs: self.all_pairs,
            epochs: self.epochs,
            kl_weight: self.kl_weight,
            unit_variance: self.unit_variance,
            batch: self.batch,
            seed: self.seed,
            device: self.device.clone(),
            quiet: self.quiet,
            fresh: self.fresh,
            stop: Some(nestdex_paper::interrupt::stop_flag()),
        }
    }
}

impl TrainOuterArgs {
    /// The library's spec.
    pub(crate) fn spec(&self) -> TrainOuterSpec {
        TrainOuterSpec {
            dataset: self.dataset.clone(),
            hvae: self.hvae.clone(),
            out: self.out.clone(),
            horizon: self.horizon,
            encoder: self.encoder.clone(),
            encoder_size: self.encoder_size,
            all_episodes: self.all_episodes,
            arm_actions: name(&self.arm_actions),
            held_out: self.held_out.clone(),
            eval_every: self.eval_every,
            eval_samples: self.eval_samples,
            until_converged: self.until_converged,
            snapshots: self.snapshots.clone(),
            image_shift: self.image_shift,
            state_features: name(&self.state_features),
            scene_state: self.scene_state,
            trim_pauses: self.trim_pauses,
            common: self.common.spec(),
        }
    }
}

/// Runs `nestdex train-inner`.
pub fn train_inner_cmd(a: TrainInnerArgs) -> CliResult<Output> {
    Ok(Output::of(&train::train_inner(&a.spec())?))
}

/// Runs `nestdex train-hvae`.
pub fn train_hvae_cmd(a: TrainHvaeArgs) -> CliResult<Output> {
    Ok(Output::of(&train::train_hvae(&a.spec())?))
}

/// Runs `nestdex train-outer`.
pub fn train_outer_cmd(a: TrainOuterArgs) -> CliResult<Output> {
    Ok(Output::of(&train::train_outer(&a.spec())?))
}

/// Runs `nestdex dataset …`.
pub fn dataset_cmd(c: DatasetCommand) -> CliResult<Output> {
    match c {
        DatasetCommand::Info { dir } => Ok(Output::of(&train::dataset_info(&dir)?)),
        DatasetCommand::ExportLerobot {
            dir,
            out,
            fps,
            video,
        } => {
            let v = video.as_deref();
            Ok(Output::of(&train::export_lerobot(&dir, &out, fps, v)?))
        }
        DatasetCommand::ImportLerobot {
            src,
            out,
            kind,
            mapping,
            image,
            zero_effort,
        } => {
            let s = (src, out, name(&kind), mapping, image, zero_effort);
            Ok(Output::of(&train::import_lerobot(&s.into())?))
        }
    }
}
