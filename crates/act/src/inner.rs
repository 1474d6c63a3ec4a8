//! The inner (proprioceptive) policy: training on skill demonstrations, checkpoints, and the
//! [`ChunkPolicy`] that runs it.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use nestdex_core::{ActionChunk, ChunkPolicy, Observation, SkillSpec};
use nestdex_data::{Episode, InnerWindows, NormAccumulator, NormStats};
use serde::{Deserialize, Serialize};

use crate::config::{InnerConfig, TrainConfig, TransformerConfig};
use crate::error::{Error, Result};
use crate::model::{DTYPE, InnerModel};
use crate::train::{self, Batch, TrainReport};

/// Checkpoint file names inside a policy directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// The JSON configuration beside the weights.
pub const CONFIG_FILE: &str = "config.json";
/// Observation normalisation statistics.
pub const OBS_STATS_FILE: &str = "obs_stats.json";
/// Action normalisation statistics.
pub const ACTION_STATS_FILE: &str = "action_stats.json";

/// The JSON stored beside an inner policy's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InnerCheckpoint {
    /// Always `"inner"`.
    pub kind: String,
    /// Network shape.
    pub model: InnerConfig,
    /// Training configuration.
    pub train: TrainConfig,
    /// Steps trained so far.
    pub steps_done: usize,
    /// The skill: start posture, T_max (Eq. 5), h, H_in, joint names, selector text.
    pub skill: SkillSpec,
}

/// What the skill is called and how the selector sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct SkillInfo {
    /// Short name.
    pub name: String,
    /// Text for the skill selector.
    pub description: String,
    /// Hand joint names (empty: unnamed).
    pub joint_names: Vec<String>,
}

fn fit_stats(windows: &InnerWindows<'_>) -> Result<(NormStats, NormStats)> {
    let (h, dof) = (windows.history_len(), windows.dof());
    let mut obs = vec![0f32; windows.obs_len()];
    let mut target = vec![0f32; windows.target_len()];
    let mut acc_obs = NormAccumulator::new(2 * dof)?;
    let mut acc_act = NormAccumulator::new(dof)?;
    for i in 0..windows.len() {
        windows.fill(i, &mut obs, &mut target)?;
        acc_obs.push_f32(&obs[(h - 1) * 2 * dof..])?;
        acc_act.push_f32(&target[..dof])?;
    }
    Ok((acc_obs.finish(1e-2)?, acc_act.finish(1e-2)?))
}

/// Options of an inner-policy training run ([`InnerTraining::options`]).
#[derive(Clone, Debug, Default)]
pub struct InnerOptions {
    /// Start from step 0 even when `out` holds a checkpoint (it is replaced at the first save);
    /// without, an existing checkpoint is resumed or, if it cannot be, training refuses.
    pub fresh: bool,
    /// Once requested, training ends after the step in progress with its checkpoint saved.
    pub stop: Option<nestdex_core::StopFlag>,
}

/// What an inner-policy training run is given besides its demonstrations.
#[derive(Clone, Copy)]
pub struct InnerTraining<'a> {
    /// Which arm–hand pair's hand to learn.
    pub pair: usize,
    /// The skill's name, description and joint names.
    pub skill: &'a SkillInfo,
    /// The transformer's shape.
    pub transformer: &'a TransformerConfig,
    /// History length h.
    pub history: usize,
    /// Chunk horizon H_in.
    pub horizon: usize,
    /// Optimiser settings.
    pub train: &'a TrainConfig,
    /// Fresh start, stop request.
    pub options: &'a InnerOptions,
    /// Where the model trains.
    pub device: &'a Device,
    /// The checkpoint directory.
    pub out: &'a Path,
    /// Draw the progress bar.
    pub progress: bool,
}

/// Trains an inner policy for one skill on its demonstrations (`t.pair` selects the hand) and
/// writes the checkpoint directory `out` (created at the first save; every
/// `checkpoint_every` steps and at the end, each save complete — see
/// [`nestdex_nn::CheckpointWriter`]). An existing checkpoint in `out` is resumed (weights,
/// optimiser state, step count) when it is a complete inner checkpoint of the same shape and
/// skill with fewer steps done; anything else is an [`Error::Resume`](crate::Error::Resume)
/// (set [`InnerOptions::fresh`] to start afresh).
pub fn train_inner(episodes: &[Episode], t: &InnerTraining<'_>) -> Result<TrainReport> {
    let InnerTraining {
        pair,
        skill,
        transformer,
        history,
        horizon,
        train: train_cfg,
        options,
        device,
        out,
        progress,
    } = *t;
    transformer.validate()?;
    train_cfg.validate()?;
    let windows = InnerWindows::from_episodes(episodes, pair, history, horizon)?;
    if windows.is_empty() {
        return Err(Error::Insufficient(format!(
            "no demonstration of skill '{}' is longer than h + H_in = {}",
            skill.name,
            history + horizon
        )));
    }
    let dof = windows.dof();
    let lengths: Vec<usize> = episodes.iter().map(|e| e.len()).collect();
    let firsts: Vec<&[f64]> = episodes
        .iter()
        .map(|e| e.pairs[pair].hand_q.row(0))
        .collect();
    let spec = SkillSpec {
        name: skill.name.clone(),
        description: skill.description.clone(),
        start_posture: SkillSpec::start_posture_from_demos(&firsts)
            .map_err(|e| Error::Config(e.to_string()))?,
        t_max: SkillSpec::t_max_from_lengths(&lengths).map_err(|e| Error::Config(e.to_string()))?,
        history_len: history,
        chunk_horizon: horizon,
        joint_names: skill.joint_names.clone(),
    };
    let config = InnerConfig {
        transformer: transformer.clone(),
        history,
        horizon,
        dof,
    };
    let (obs_stats, act_stats) = fit_stats(&windows)?;
    let varmap = VarMap::new();
    let model = InnerModel::new(
        &config,
        nestdex_nn::seeded_builder(&varmap, train_cfg.seed, DTYPE, device),
    )?;
    let mut opt = train::optimizer(&varmap, train_cfg)?;
    let start = train::resume(
        &train::Resume {
            dir: out,
            kind: "inner",
            fresh: options.fresh,
            target_steps: train_cfg.steps,
            device,
        },
        &varmap,
        &mut opt,
        |old: &InnerCheckpoint| {
            train::same("kind", &old.kind.as_str(), &"inner")?;
            train::same("skill", &old.skill.name, &spec.name)?;
            train::same("history", &old.model.history, &config.history)?;
            train::same("horizon", &old.model.horizon, &config.horizon)?;
            train::same("joint count", &old.model.dof, &config.dof)?;
            train::same("transformer", &old.model.transformer, &config.transformer)?;
            Ok(old.steps_done)
        },
    )?;
    let (h, b_obs, b_tgt) = (history, windows.obs_len(), windows.target_len());
    let mut obs = vec![0f32; b_obs];
    let mut tgt = vec![0f32; b_tgt];
    let make_batch = |idx: &[usize]| -> Result<Batch<Tensor>> {
        let mut obs_all = Vec::with_capacity(idx.len() * b_obs);
        let mut tgt_all = Vec::with_capacity(idx.len() * b_tgt);
        for &i in idx {
            windows.fill(i, &mut obs, &mut tgt)?;
            for row in obs.chunks_exact_mut(2 * dof) {
                obs_stats.normalize_f32(row)?;
            }
            for row in tgt.chunks_exact_mut(dof) {
                act_stats.normalize_f32(row)?;
            }
            obs_all.extend_from_slice(&obs);
            tgt_all.extend_from_slice(&tgt);
        }
        let b = idx.len();
        Ok(Batch {
            inputs: Tensor::from_vec(obs_all, (b, h, 2 * dof), device)?,
            target: Tensor::from_vec(tgt_all, (b, horizon, dof), device)?,
            mask: None,
        })
    };
    let save = |step: usize, opt: &nestdex_nn::AdamW| -> Result<()> {
        let ck = InnerCheckpoint {
            kind: "inner".into(),
            model: config.clone(),
            train: train_cfg.clone(),
            steps_done: step,
            skill: spec.clone(),
        };
        train::save_checkpoint(
            out,
            "inner",
            step,
            &ck,
            &varmap,
            opt,
            &[
                (OBS_STATS_FILE, &obs_stats),
                (ACTION_STATS_FILE, &act_stats),
            ],
        )
    };
    let what = format!("inner '{}'", skill.name);
    train::run_monitored(
        &train::Loop {
            what: &what,
            varmap: &varmap,
            config: train_cfg,
            samples: windows.len(),
            start_step: start,
            progress,
            stop: options.stop.as_ref(),
        },
        &mut opt,
        make_batch,
        |x| model.forward_t(x, true),
        save,
        |_, _| Ok(false),
    )
}

/// Loads `dir/model.safetensors` and builds a model from it; a missing or mis-shaped tensor is an
/// error naming the tensor and the file. Returns the tensors too (the fast CPU path copies them).
pub(crate) fn load_weights<M>(
    dir: &Path,
    device: &Device,
    build: impl FnOnce(VarBuilder<'static>) -> candle_core::Result<M>,
) -> Result<(M, std::collections::HashMap<String, Tensor>)> {
    let ck = nestdex_nn::Checkpoint::open(dir)?;
    let weights = ck.path(MODEL_FILE)?;
    let tensors = ck.load_tensors(MODEL_FILE, device)?;
    let model = build(VarBuilder::from_tensors(tensors.clone(), DTYPE, device)).map_err(|e| {
        Error::Nn(nestdex_nn::Error::Checkpoint {
            path: weights.display().to_string(),
            message: e.to_string(),
        })
    })?;
    Ok((model, tensors))
}

/// A trained inner policy, ready to run: implements [`ChunkPolicy`] on raw observations (the
/// proprioceptive history of [q, effort]) and returns de-normalised joint-position chunks.
pub struct InnerPolicy {
    model: InnerModel,
    fast: Option<crate::fast::FastInner>,
    out: Vec<f32>,
    checkpoint: InnerCheckpoint,
    obs_stats: NormStats,
    act_stats: NormStats,
    device: Device,
    obs: Vec<f32>,
    dir: PathBuf,
}

impl std::fmt::Debug for InnerPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InnerPolicy")
            .field("dir", &self.dir)
            .field("skill", &self.checkpoint.skill.name)
            .finish()
    }
}

impl InnerPolicy {
    /// Loads a policy directory written by [`train_inner`]. A missing or mis-shaped tensor is an
    /// error naming it and the file.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let checkpoint: InnerCheckpoint =
            train::load_checkpoint(dir, "inner", |c: &InnerCheckpoint| &c.kind)?;
        let c = &checkpoint.model;
        let ck = nestdex_nn::Checkpoint::open(dir)?;
        let obs_stats = NormStats::load_expecting(&ck.verified_path(OBS_STATS_FILE)?, 2 * c.dof)?;
        let act_stats = NormStats::load_expecting(&ck.verified_path(ACTION_STATS_FILE)?, c.dof)?;
        let (model, tensors) = load_weights(dir, device, |vb| InnerModel::new(c, vb))?;
        // On the CPU, inference runs on the dedicated path (same function, far less overhead).
        let fast = if device.is_cpu() {
            Some(crate::fast::FastInner::new(c, &tensors)?)
        } else {
            None
        };
        Ok(InnerPolicy {
            fast,
            out: vec![0.0; c.horizon * c.dof],
            obs: vec![0.0; c.history * 2 * c.dof],
            model,
            checkpoint,
            obs_stats,
            act_stats,
            device: device.clone(),
            dir: dir.to_path_buf(),
        })
    }

    /// The skill this policy executes.
    pub fn skill(&self) -> &SkillSpec {
        &self.checkpoint.skill
    }

    /// The stored checkpoint description.
    pub fn checkpoint(&self) -> &InnerCheckpoint {
        &self.checkpoint
    }

    /// Threads for the CPU fast path's matrix products (1, the default, is sequential; more
    /// run them on the rayon pool). No effect off the CPU.
    pub fn set_inference_threads(&mut self, threads: usize) {
        if let Some(f) = &mut self.fast {
            f.set_threads(threads);
        }
    }

    /// The chunk computed by the candle model (the reference for the fast CPU path).
    pub fn predict_raw_reference(&mut self, history: &[f32]) -> Result<Vec<f32>> {
        let fast = self.fast.take();
        let r = self.predict_raw(history);
        self.fast = fast;
        r
    }

    /// Raw chunk for a raw history `obs` (h × 2·dof values, oldest first).
    pub fn predict_raw(&mut self, history: &[f32]) -> Result<Vec<f32>> {
        let c = &self.checkpoint.model;
        if history.len() != self.obs.len() {
            return Err(Error::Observation(format!(
                "expected {} × {} history values, got {}",
                c.history,
                2 * c.dof,
                history.len()
            )));
        }
        self.obs.copy_from_slice(history);
        self.run()?;
        Ok(self.out.clone())
    }

    /// Normalises the raw history in `self.obs`, runs the model (the fast path when there is
    /// one) and leaves the raw chunk in `self.out`. The fast path allocates nothing.
    fn run(&mut self) -> Result<()> {
        let c = &self.checkpoint.model;
        for row in self.obs.chunks_exact_mut(2 * c.dof) {
            self.obs_stats.normalize_f32(row)?;
        }
        match &mut self.fast {
            Some(fast) => fast.forward(&self.obs, &mut self.out)?,
            None => {
                let x = Tensor::from_slice(&self.obs, (1, c.history, 2 * c.dof), &self.device)?;
                let y: Vec<f32> = self.model.forward_t(&x, false)?.flatten_all()?.to_vec1()?;
                self.out.copy_from_slice(&y);
            }
        }
        for row in self.out.chunks_exact_mut(c.dof) {
            self.act_stats.denormalize_f32(row)?;
        }
        Ok(())
    }
}

impl ChunkPolicy for InnerPolicy {
    fn horizon(&self) -> usize {
        self.checkpoint.model.horizon
    }

    fn action_dim(&self) -> usize {
        self.checkpoint.model.dof
    }

    fn predict(
        &mut self,
        obs: &Observation<'_>,
        out: &mut ActionChunk,
    ) -> nestdex_core::Result<()> {
        let c = &self.checkpoint.model;
        let (history, dof, horizon) = (c.history, c.dof, c.horizon);
        let hist = obs.history;
        if hist.len() != history || hist.dim() != 2 * dof {
            return Err(nestdex_core::Error::Shape {
                what: format!("inner policy '{}' history", self.checkpoint.skill.name),
                expected: format!("{} states of {}", history, 2 * dof),
                got: format!("{} states of {}", hist.len(), hist.dim()),
            });
        }
        if out.horizon() != horizon || out.dim() != dof {
            return Err(nestdex_core::Error::Shape {
                what: "inner policy chunk buffer".into(),
                expected: format!("{horizon}×{dof}"),
                got: format!("{}×{}", out.horizon(), out.dim()),
            });
        }
        for (row, s) in self.obs.chunks_exact_mut(2 * dof).zip(hist.iter()) {
            for (d, v) in row.iter_mut().zip(s) {
                *d = *v as f32;
            }
        }
        self.run().map_err(nestdex_core::Error::from)?;
        for (d, v) in out.as_mut_slice().iter_mut().zip(&self.out) {
            *d = f64::from(*v);
        }
        nestdex_core::check_finite("inner policy chunk", out.as_slice())
    }
}
