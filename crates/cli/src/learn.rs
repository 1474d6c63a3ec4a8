//! `nestdex train-inner`, `train-hvae`, `train-outer` and `dataset info`.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use nestdex_act::{
    ArmActions, Convergence, InnerOptions, OuterOptions, Preset, SkillInfo, StateFeatures,
    TrainConfig, train_inner_with, train_outer_with,
};
use nestdex_data::{Dataset, Episode};
use nestdex_hvae::{Hvae, HvaeConfig};
use serde_json::json;

use crate::{CliError, CliResult, Output, fail, usage};

fn err<E: std::fmt::Display>(context: String) -> impl FnOnce(E) -> CliError {
    move |e| CliError::Failed(format!("{context}: {e}"))
}

/// Options shared by the training commands.
#[derive(Args, Debug)]
pub struct CommonTrain {
    /// Model preset: paper, small or tiny.
    #[arg(long, default_value = "small")]
    preset: String,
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
    /// Also save a checkpoint every this many steps (0: only at the end); each save is
    /// complete on its own, so a crash loses at most this many steps.
    #[arg(long, default_value_t = 0)]
    save_every: usize,
    /// Start from step 0 even if the output directory holds a checkpoint (it is replaced at
    /// the first save). Without it, a checkpoint there is resumed, or training refuses.
    #[arg(long)]
    fresh: bool,
}

impl CommonTrain {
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

/// Arguments of `nestdex train-inner`.
#[derive(Args, Debug)]
pub struct TrainInnerArgs {
    /// Skill-demonstration dataset.
    #[arg(long)]
    dataset: PathBuf,
    /// The skill to train (episodes whose `skill` metadata names it, or every episode of a
    /// single-skill dataset).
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
    /// Pool the hand commands of every pair (same hand model on each arm, as in the bimanual
    /// task) instead of `--pair`'s alone.
    #[arg(long)]
    all_pairs: bool,
    /// Epochs (paper: 100).
    #[arg(long, default_value_t = 100)]
    epochs: usize,
    /// β, the weight of the KL term in the negative ELBO (½·summed squared reconstruction
    /// error of the standardised command + β·KL); default 1, the original VAE's objective
    /// (`HvaeConfig::default`).
    #[arg(long)]
    kl_weight: Option<f64>,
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
    /// A DINOv3 checkpoint directory: the policy sees this frozen encoder's tokens, embedded
    /// once into the dataset's embedding cache (built or refreshed as needed), instead of
    /// training its own small encoder.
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
    #[arg(long, default_value = "absolute")]
    arm_actions: String,
    /// Held-out demonstrations (a dataset recorded like `--dataset`, its successful episodes):
    /// their loss is measured during training and reported.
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
    /// Random-shift augmentation: shift each training frame by up to this many pixels along
    /// each axis, edges repeated (0: off; at most 16).
    #[arg(long, default_value_t = 0)]
    image_shift: usize,
    /// Robot-state features the policy reads: `positions` (arm and hand q), `no-arm-effort`
    /// or `all` (arm q, arm effort, hand q, hand effort).
    #[arg(long, default_value = "positions")]
    state_features: String,
    #[command(flatten)]
    common: CommonTrain,
}

/// Loads a DINOv3 encoder for `--encoder DIR --encoder-size N` (CPU, f32).
pub fn load_encoder(
    dir: &std::path::Path,
    size: usize,
) -> CliResult<nestdex_vision::Dinov3Encoder> {
    nestdex_vision::Dinov3Encoder::load(dir, &candle_core::Device::Cpu, candle_core::DType::F32)
        .and_then(|e| e.with_preprocess(nestdex_vision::Preprocess::new(size, size)))
        .map_err(err(format!("encoder {}", dir.display())))
}

/// `nestdex dataset …`.
#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Episodes, lengths, skills, success labels and size on disk.
    Info {
        /// The dataset directory.
        dir: PathBuf,
    },
}

fn open(path: &PathBuf) -> CliResult<(Dataset, Vec<Episode>)> {
    let ds = Dataset::open(path).map_err(err(format!("dataset {}", path.display())))?;
    let eps = ds
        .load_all()
        .map_err(err(format!("dataset {}", path.display())))?;
    Ok((ds, eps))
}

/// The demonstrations a task-level model learns from: the successful episodes when any episode
/// carries a success label (failed and unlabelled attempts stay in the dataset but are not
/// imitated), or every episode with `all`.
fn demonstrations(path: &std::path::Path, eps: Vec<Episode>, all: bool) -> CliResult<Vec<Episode>> {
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

/// Runs `nestdex train-inner`.
pub fn train_inner_cmd(a: TrainInnerArgs) -> CliResult<Output> {
    let preset =
        Preset::named(&a.common.preset).map_err(|e| CliError::Usage(format!("--preset: {e}")))?;
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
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
        .ok_or_else(|| CliError::Failed(format!("dataset has no pair {}", a.pair)))?;
    let skill = SkillInfo {
        name: a.skill.clone(),
        description: a.description.clone().unwrap_or_else(|| a.skill.clone()),
        joint_names: pair.hand_joints.clone(),
    };
    let cfg = a.common.train_config(&preset.inner_train);
    let r = train_inner_with(
        &chosen,
        a.pair,
        &skill,
        &preset.transformer,
        a.history,
        a.horizon,
        &cfg,
        &InnerOptions {
            fresh: a.common.fresh,
            stop: Some(crate::interrupt::stop_flag()),
        },
        &device,
        &a.out,
        !a.common.quiet,
    )
    .map_err(err(format!("training inner policy '{}'", a.skill)))?;
    Ok(Output {
        text: format!(
            "inner policy '{}' ({} demos, preset {}): loss {:.4} → {:.4} over {} steps, {:.0} samples/s\nwrote {}",
            a.skill,
            chosen.len(),
            preset.name,
            r.initial_loss,
            r.final_loss,
            r.steps,
            r.samples_per_second,
            a.out.display()
        ),
        json: json!({ "skill": a.skill, "demos": chosen.len(), "steps": r.steps, "initial_loss": r.initial_loss,
                      "final_loss": r.final_loss, "samples_per_second": r.samples_per_second, "out": a.out }),
    })
}

/// Runs `nestdex train-hvae`.
pub fn train_hvae_cmd(a: TrainHvaeArgs) -> CliResult<Output> {
    let device = nestdex_nn::parse_device(&a.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
    let (ds, eps) = open(&a.dataset)?;
    let eps = demonstrations(&a.dataset, eps, a.all_episodes)?;
    let pair = ds
        .description()
        .pairs
        .get(a.pair)
        .ok_or_else(|| CliError::Failed(format!("dataset has no pair {}", a.pair)))?;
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
    let stop = crate::interrupt::stop_flag();
    let (vae, r) = Hvae::train_with(&commands, &cfg, &device, !a.quiet, Some(&stop))
        .map_err(err("training the H-VAE".into()))?;
    if r.epochs == 0 {
        return fail("interrupted before the first epoch: nothing was trained or saved");
    }
    vae.save(&a.out).map_err(err("saving the H-VAE".into()))?;
    let n = commands.len() / pair.hand_dof();
    Ok(Output {
        text: format!(
            "H-VAE ({n} hand commands of {} episodes, {} → {}): reconstruction {:.4} → {:.4}, KL {:.3}, {:.1} s{}\nwrote {}",
            eps.len(),
            cfg.command_dim,
            cfg.latent_dim,
            r.initial_recon,
            r.final_recon,
            r.final_kl,
            r.seconds,
            if r.interrupted {
                format!(", interrupted after {} of {} epochs", r.epochs, cfg.epochs)
            } else {
                String::new()
            },
            a.out.display()
        ),
        json: json!({ "commands": n, "episodes": eps.len(), "initial_recon": r.initial_recon, "final_recon": r.final_recon,
                      "final_kl": r.final_kl, "seconds": r.seconds, "epochs": r.epochs, "interrupted": r.interrupted, "out": a.out }),
    })
}

/// Runs `nestdex train-outer`.
pub fn train_outer_cmd(a: TrainOuterArgs) -> CliResult<Output> {
    let preset =
        Preset::named(&a.common.preset).map_err(|e| CliError::Usage(format!("--preset: {e}")))?;
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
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
        stop: Some(crate::interrupt::stop_flag()),
        image_shift: a.image_shift,
        state_features: StateFeatures::named(&a.state_features)
            .map_err(err("--state-features".into()))?,
    };
    if a.encoder.is_some() && (!held_out.is_empty() || options.arm_actions != ArmActions::Absolute)
    {
        return usage("--encoder does not combine with --held-out or --arm-actions relative yet");
    }
    let r = match &a.encoder {
        None => nestdex_nn::with_threads(a.common.threads, || {
            let codec = vae.as_ref().map(|v| v as &dyn nestdex_core::ActionCodec);
            train_outer_with(
                &eps,
                ds.description(),
                codec,
                &preset.transformer,
                a.horizon,
                &cfg,
                &options,
                &device,
                &a.out,
                !a.common.quiet,
            )
        })
        .map_err(err("--threads".into()))?,
        Some(dir) => {
            let mut enc = load_encoder(dir, a.encoder_size)?;
            let mut caches = Vec::new();
            for cam in &ds.description().cameras {
                let (cache, _) =
                    nestdex_vision::EmbeddingCache::build_or_load(&a.dataset, &cam.name, &mut enc)
                        .map_err(err(format!("embedding camera '{}'", cam.name)))?;
                caches.push(cache);
            }
            nestdex_act::train_outer_frozen(
                &eps,
                ds.description(),
                &caches,
                codec,
                &preset.transformer,
                a.horizon,
                &cfg,
                &device,
                &a.out,
                !a.common.quiet,
            )
        }
    }
    .map_err(err("training the outer policy".into()))?;
    let held_text = match (r.held_out.first(), r.held_out.last()) {
        (Some(f), Some(l)) => format!(
            "; held-out loss {:.4} → {:.4} (arm {:.4}, hand {:.4}){}",
            f.loss,
            l.loss,
            l.arm,
            l.hand,
            r.converged_at
                .map_or(String::new(), |s| format!(", converged at step {s}"))
        ),
        _ => String::new(),
    };
    Ok(Output {
        text: format!(
            "outer policy ({} episodes, {}, preset {}): loss {:.4} → {:.4} over {} steps, {:.0} samples/s{held_text}\nwrote {}",
            eps.len(),
            if vae.is_some() {
                "H-VAE latents"
            } else {
                "hand commands"
            },
            preset.name,
            r.initial_loss,
            r.final_loss,
            r.steps,
            r.samples_per_second,
            a.out.display()
        ),
        json: json!({ "episodes": eps.len(), "hvae": a.hvae, "encoder": a.encoder, "steps": r.steps, "initial_loss": r.initial_loss,
                      "final_loss": r.final_loss, "samples_per_second": r.samples_per_second, "out": a.out,
                      "arm_actions": a.arm_actions, "held_out_episodes": held_out.len(),
                      "losses": r.losses, "held_out": r.held_out, "converged_at": r.converged_at }),
    })
}

/// Runs `nestdex dataset …`.
pub fn dataset_cmd(c: DatasetCommand) -> CliResult<Output> {
    match c {
        DatasetCommand::Info { dir } => {
            let ds = Dataset::open(&dir).map_err(err(format!("dataset {}", dir.display())))?;
            let info = ds
                .info()
                .map_err(err(format!("dataset {}", dir.display())))?;
            let json = serde_json::to_value(&info).map_err(err("dataset info".into()))?;
            Ok(Output {
                text: format!("{}: {info}", dir.display()),
                json,
            })
        }
    }
}
