//! The outer (visuomotor) policy: training on complete-task demonstrations, checkpoints and the
//! [`ChunkPolicy`] that runs it.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use nestdex_core::{ActionChunk, ActionCodec, ChunkPolicy, Observation};
use nestdex_data::{
    DatasetDescription, Episode, NormAccumulator, NormStats, OuterSamples, PauseRule,
};
use nestdex_vision::{CacheableEncoder, ConvEncoderConfig, EmbeddingCache};
use serde::{Deserialize, Serialize};

use crate::config::{
    ArmActions, FrozenEncoder, OuterConfig, StateFeatures, TrainConfig, TransformerConfig,
};
use crate::error::{Error, Result};
use crate::inner::{ACTION_STATS_FILE, OBS_STATS_FILE};
use crate::model::{DTYPE, ImageInput, OuterModel};
use crate::train::{self, Batch, Convergence, HeldOutLoss, TrainReport};
use nestdex_nn::SplitMix64;

/// The JSON stored beside an outer policy's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OuterCheckpoint {
    /// Always `"outer"`.
    pub kind: String,
    /// Network shape.
    pub model: OuterConfig,
    /// Training configuration.
    pub train: TrainConfig,
    /// Steps trained so far.
    pub steps_done: usize,
    /// Camera names, in the order the policy reads them.
    pub cameras: Vec<String>,
    /// Arm joints per pair.
    pub arm_dof: usize,
    /// Hand command joints per pair.
    pub hand_dof: usize,
    /// Hand latent dimension when trained on H-VAE latents (None: direct hand commands).
    pub hand_latent_dim: Option<usize>,
}

impl OuterCheckpoint {
    /// Per-pair action layout: arm commands, then hand latents or commands.
    pub fn hand_action_dim(&self) -> usize {
        self.hand_latent_dim.unwrap_or(self.hand_dof)
    }
}

/// What an outer-policy training run is given besides its demonstrations.
#[derive(Clone, Copy)]
pub struct OuterTraining<'a> {
    /// The dataset description of the demonstrations (pairs, cameras).
    pub description: &'a DatasetDescription,
    /// With a codec, hand commands become its latents (the H-VAE variant); without, the policy
    /// predicts hand commands directly.
    pub codec: Option<&'a dyn ActionCodec>,
    /// The transformer's shape.
    pub transformer: &'a TransformerConfig,
    /// Chunk horizon H.
    pub horizon: usize,
    /// Optimiser settings.
    pub train: &'a TrainConfig,
    /// Arm action representation, held-out curves, convergence, snapshots, augmentation,
    /// state features, fresh start, stop request.
    pub options: &'a OuterOptions<'a>,
    /// Where the model trains.
    pub device: &'a Device,
    /// The checkpoint directory.
    pub out: &'a Path,
    /// Draw the progress bar.
    pub progress: bool,
}

/// Trains an outer policy on complete-task demonstrations; the policy trains its own small
/// conv encoder on the camera frames.
pub fn train_outer(episodes: &[Episode], t: &OuterTraining<'_>) -> Result<TrainReport> {
    train_outer_impl(episodes, None, t)
}

/// Like [`train_outer`], but the policy sees a frozen pretrained encoder's tokens (DINOv3),
/// read from `caches`: one [`EmbeddingCache`] per dataset camera, in the description's camera
/// order, built over `episodes` (all of the dataset's episodes, in order) by one encoder. Run
/// the result with [`OuterPolicy::load_with_encoder`] and the same encoder.
pub fn train_outer_frozen(
    episodes: &[Episode],
    caches: &[EmbeddingCache],
    t: &OuterTraining<'_>,
) -> Result<TrainReport> {
    train_outer_impl(episodes, Some(caches), t)
}

/// Checks that `caches` hold one camera each, in the dataset's order, from one encoder, over
/// exactly `episodes`' frames; returns the frozen-encoder description.
fn check_caches(
    caches: &[EmbeddingCache],
    episodes: &[Episode],
    cameras: &[String],
) -> Result<FrozenEncoder> {
    if caches.len() != cameras.len() {
        return Err(Error::Config(format!(
            "{} embedding caches for the dataset's {} cameras {cameras:?}",
            caches.len(),
            cameras.len()
        )));
    }
    let first = &caches[0];
    for (cache, cam) in caches.iter().zip(cameras) {
        if cache.camera() != cam
            || cache.identity() != first.identity()
            || cache.token_count() != first.token_count()
            || cache.token_dim() != first.token_dim()
        {
            return Err(Error::Config(format!(
                "embedding cache of camera '{}' ({}, {}×{} tokens) does not match camera '{cam}' and the first cache ({}, {}×{})",
                cache.camera(),
                cache.identity(),
                cache.token_count(),
                cache.token_dim(),
                first.identity(),
                first.token_count(),
                first.token_dim()
            )));
        }
        if cache.episodes() != episodes.len() {
            return Err(Error::Config(format!(
                "embedding cache of camera '{cam}' covers {} episodes, training uses {} (train on the whole dataset the cache was built for)",
                cache.episodes(),
                episodes.len()
            )));
        }
        for (e, ep) in episodes.iter().enumerate() {
            let n = ep.cameras.get(cam).map_or(0, |f| f.len());
            if cache.frames(e) != n {
                return Err(Error::Config(format!(
                    "embedding cache of camera '{cam}' is stale: episode {e} has {n} frames, the cache {} (rebuild it)",
                    cache.frames(e)
                )));
            }
        }
    }
    Ok(FrozenEncoder {
        identity: first.identity().to_string(),
        tokens: first.token_count(),
        dim: first.token_dim(),
    })
}

/// Options of [`train_outer`] beyond the network shape and the optimiser.
#[derive(Clone, Debug, Default)]
pub struct OuterOptions<'a> {
    /// How the arm actions are expressed ([`ArmActions::Absolute`], the paper's, by default).
    pub arm_actions: ArmActions,
    /// Held-out demonstrations (same description as the training ones, never trained on):
    /// their loss is measured every `eval_every` steps and drives `converge`.
    pub held_out: &'a [Episode],
    /// Measure the held-out loss every this many steps (0: every 100).
    pub eval_every: usize,
    /// At most this many held-out samples per measurement, evenly spaced (0: 512).
    pub eval_samples: usize,
    /// Stop when the held-out loss has converged (needs `held_out`); `TrainConfig::steps`
    /// stays the cap.
    pub converge: Option<Convergence>,
    /// Also keep the checkpoints at these step counts, as `OUT/steps/N/` (each loadable by
    /// [`OuterPolicy::load`]).
    pub snapshots: Vec<usize>,
    /// Start from step 0 even when `out` holds a checkpoint (replaced at the first save);
    /// without, an existing checkpoint is resumed or, if it cannot be, training refuses.
    pub fresh: bool,
    /// Once requested, training ends after the step in progress with its checkpoint saved.
    pub stop: Option<nestdex_core::StopFlag>,
    /// Random-shift augmentation of the training frames: each frame of a training batch is
    /// shifted by a random whole-pixel offset in −n..=n along each axis, the border repeating
    /// its edge pixels (the same as padding by n and cropping back at a random place). 0 (the
    /// default): off. Held-out batches and inference are never shifted. At most
    /// [`MAX_IMAGE_SHIFT`]; not with a frozen encoder's cached tokens.
    pub image_shift: usize,
    /// Which robot-state features the policy reads (by default arm and hand positions:
    /// [`StateFeatures`]).
    pub state_features: StateFeatures,
    /// Also read each episode's privileged scene state ([`Episode::scene_state`], the same
    /// length in every training and held-out episode), appended to every pair's state: an
    /// oracle policy, which needs the scene state at run time too
    /// ([`OuterPolicy::set_scene_state`]).
    pub scene_state: bool,
    /// Remove each training and held-out demonstration's interior pauses before sampling
    /// ([`Episode::without_pauses`]): stretches where no command and no measured position
    /// moves, followed by motion, whose end nothing the policy observes announces. `None`
    /// (the default): every step is sampled. Not with a frozen encoder's cached tokens.
    pub trim_pauses: Option<PauseRule>,
}

/// Each episode without its interior pauses, and the steps removed in all.
fn trimmed(episodes: &[Episode], rule: &PauseRule, what: &str) -> Result<(Vec<Episode>, usize)> {
    let mut out = Vec::with_capacity(episodes.len());
    let mut removed = 0;
    for (e, ep) in episodes.iter().enumerate() {
        let (t, n) = ep
            .without_pauses(rule)
            .map_err(|err| Error::Config(format!("{what} episode {e}: {err}")))?;
        out.push(t);
        removed += n;
    }
    Ok((out, removed))
}

/// The largest [`OuterOptions::image_shift`] (pixels).
pub const MAX_IMAGE_SHIFT: usize = 16;

/// Outer samples with, for an H-VAE policy, every step's hand latent encoded once
/// (`latents[episode][pair]`: T × latent dim), so a batch never runs the codec.
struct SampleSet<'a> {
    samples: OuterSamples<'a>,
    latents: Option<Vec<Vec<Vec<f32>>>>,
    /// Each episode's privileged scene state (empty rows when the policy reads none).
    scene: Vec<Vec<f32>>,
}

/// Every episode's scene state ([`Episode::scene_state`]), which must be present and of one
/// length; `what` names the set in errors.
fn scene_states(episodes: &[Episode], what: &str) -> Result<Vec<Vec<f32>>> {
    let mut out: Vec<Vec<f32>> = Vec::with_capacity(episodes.len());
    for (e, ep) in episodes.iter().enumerate() {
        let Some(v) = ep.scene_state()? else {
            return Err(Error::Config(format!(
                "{what} episode {e} records no scene state (the '{}' metadata): record the demonstrations on a platform that gives one",
                nestdex_data::META_SCENE_STATE
            )));
        };
        if let Some(first) = out.first()
            && first.len() != v.len()
        {
            return Err(Error::Config(format!(
                "{what} episode {e} records {} scene-state values, episode 0 {}",
                v.len(),
                first.len()
            )));
        }
        out.push(v.iter().map(|&x| x as f32).collect());
    }
    if out.first().is_some_and(|v| v.is_empty()) {
        return Err(Error::Config(format!("{what}: the scene state is empty")));
    }
    Ok(out)
}

impl<'a> SampleSet<'a> {
    fn new(
        episodes: &'a [Episode],
        description: &DatasetDescription,
        horizon: usize,
        codec: Option<&dyn ActionCodec>,
        scene: Option<&str>,
    ) -> Result<Self> {
        let samples = OuterSamples::new(episodes, description, horizon)?;
        let scene = match scene {
            Some(what) => scene_states(episodes, what)?,
            None => vec![Vec::new(); episodes.len()],
        };
        let latents = match codec {
            None => None,
            Some(c) => {
                let mut all = Vec::with_capacity(episodes.len());
                let mut lat = Vec::new();
                for (e, ep) in episodes.iter().enumerate() {
                    let mut per_pair = Vec::with_capacity(ep.pairs.len());
                    for (k, pair) in ep.pairs.iter().enumerate() {
                        let Some(cmd) = &pair.hand_command else {
                            return Err(Error::Config(format!(
                                "episode {e}: pair {k} has no hand commands to encode"
                            )));
                        };
                        if cmd.cols() != c.command_dim() {
                            return Err(Error::Config(format!(
                                "the hand codec encodes {}-D commands, the dataset's hands have {} joints",
                                c.command_dim(),
                                cmd.cols()
                            )));
                        }
                        lat.resize(cmd.rows() * c.latent_dim(), 0.0);
                        c.encode_rows(cmd.as_slice(), &mut lat)
                            .map_err(|err| Error::Config(format!("episode {e}: {err}")))?;
                        per_pair.push(lat.iter().map(|&v| v as f32).collect());
                    }
                    all.push(per_pair);
                }
                Some(all)
            }
        };
        Ok(SampleSet {
            samples,
            latents,
            scene,
        })
    }
}

/// Turns outer samples into normalised training batches (shared by the training and the
/// held-out sets).
struct Assembler<'c> {
    caches: Option<&'c [EmbeddingCache]>,
    /// The H-VAE of a latent policy (decodes its hand latents for the held-out joint error).
    codec: Option<&'c dyn ActionCodec>,
    frozen: Option<FrozenEncoder>,
    arm_actions: ArmActions,
    horizon: usize,
    pairs: usize,
    arm_dof: usize,
    hand_dof: usize,
    hand_act: usize,
    /// The recorded state's length (every pair's arm q, arm effort, hand q, hand effort).
    state_dim: usize,
    /// The columns of the recorded state the policy reads ([`StateFeatures`]), over all pairs.
    state_cols: Vec<usize>,
    /// Scene-state values appended to each pair's features.
    scene: usize,
    ncam: usize,
    image: (usize, usize),
    device: Device,
}

impl Assembler<'_> {
    fn act_per_pair(&self) -> usize {
        self.arm_dof + self.hand_act
    }

    fn row_len(&self) -> usize {
        self.pairs * self.act_per_pair()
    }

    /// Actions of sample `i` in the policy's layout (arm + hand latent/command per pair),
    /// un-normalised, and its mask.
    fn actions(
        &self,
        set: &SampleSet<'_>,
        i: usize,
        out_rows: &mut [f32],
        mask: &mut [f32],
    ) -> Result<()> {
        let samples = &set.samples;
        let (horizon, arm_dof, hand_dof, hand_act) =
            (self.horizon, self.arm_dof, self.hand_dof, self.hand_act);
        let apr = self.act_per_pair();
        samples.fill_mask(i, mask)?;
        let (e, t) = samples.sample(i)?;
        let mut arm = vec![0f32; horizon * arm_dof];
        let mut hand = vec![0f32; horizon * hand_dof];
        let mut state = vec![0f32; self.state_dim];
        if self.arm_actions == ArmActions::Relative {
            samples.fill_state(i, &mut state)?;
        }
        let per_pair_state = self.state_dim / self.pairs;
        for p in 0..self.pairs {
            samples.fill_arm_actions(i, p, &mut arm)?;
            if set.latents.is_none() {
                samples.fill_hand_actions(i, p, &mut hand)?;
            }
            let arm_q = &state[p * per_pair_state..p * per_pair_state + arm_dof];
            for k in 0..horizon {
                let row = &mut out_rows[k * self.pairs * apr + p * apr..][..apr];
                row[..arm_dof].copy_from_slice(&arm[k * arm_dof..(k + 1) * arm_dof]);
                if self.arm_actions == ArmActions::Relative {
                    for (a, q) in row[..arm_dof].iter_mut().zip(arm_q) {
                        *a -= q;
                    }
                }
                match &set.latents {
                    Some(lat) => {
                        // The latent of the command sent at t + 1 + k (the last one past the end).
                        let rows = &lat[e][p];
                        let len = rows.len() / hand_act;
                        let s = (t + 1 + k).min(len - 1);
                        row[arm_dof..].copy_from_slice(&rows[s * hand_act..(s + 1) * hand_act]);
                    }
                    None => row[arm_dof..].copy_from_slice(&hand[k * hand_dof..(k + 1) * hand_dof]),
                }
            }
        }
        Ok(())
    }

    /// Length of the policy's state over all pairs.
    fn policy_state_len(&self) -> usize {
        self.state_cols.len() + self.pairs * self.scene
    }

    /// The policy's state of sample `i` into `out`: per pair, its features of the recorded
    /// state `full`, then the episode's scene state.
    fn select(&self, set: &SampleSet<'_>, i: usize, full: &[f32], out: &mut [f32]) -> Result<()> {
        let (e, _) = set.samples.sample(i)?;
        let scene = &set.scene[e];
        let per_pair = self.state_cols.len() / self.pairs;
        let width = per_pair + self.scene;
        for p in 0..self.pairs {
            let row = &mut out[p * width..(p + 1) * width];
            for (o, &c) in row.iter_mut().zip(&self.state_cols[p * per_pair..]) {
                *o = full[c];
            }
            row[per_pair..].copy_from_slice(scene);
        }
        Ok(())
    }

    /// Normalisation statistics over states and (valid) action rows.
    fn stats(&self, set: &SampleSet<'_>) -> Result<(NormStats, NormStats)> {
        let samples = &set.samples;
        let row_len = self.row_len();
        let mut acc_s = NormAccumulator::new(self.policy_state_len())?;
        let mut acc_a = NormAccumulator::new(row_len)?;
        let mut full = vec![0f32; self.state_dim];
        let mut st = vec![0f32; self.policy_state_len()];
        let mut acts = vec![0f32; self.horizon * row_len];
        let mut mask = vec![0f32; self.horizon];
        let stride = (samples.len() / 2000).max(1);
        for i in (0..samples.len()).step_by(stride) {
            samples.fill_state(i, &mut full)?;
            self.select(set, i, &full, &mut st)?;
            acc_s.push_f32(&st)?;
            self.actions(set, i, &mut acts, &mut mask)?;
            for (k, m) in mask.iter().enumerate() {
                if *m > 0.0 {
                    acc_a.push_f32(&acts[k * row_len..(k + 1) * row_len])?;
                }
            }
        }
        let mut a_stats = acc_a.finish(1e-2)?;
        if self.codec.is_some() {
            // H-VAE latents keep their prior's unit scale: the KL term already puts a used
            // latent dimension at about unit spread, and a dimension the H-VAE leaves unused
            // (its posterior mean barely varies) would otherwise be scaled up to weigh in the
            // loss as much as the used ones, with nothing to predict in it.
            for p in 0..self.pairs {
                let first = p * self.act_per_pair() + self.arm_dof;
                a_stats.std[first..first + self.hand_act].fill(1.0);
            }
        }
        Ok((acc_s.finish(1e-2)?, a_stats))
    }

    /// A normalised batch of samples `idx`; with `shift` (the largest offset and a generator),
    /// every frame shifted by a random offset ([`OuterOptions::image_shift`]).
    fn batch(
        &self,
        set: &SampleSet<'_>,
        idx: &[usize],
        s_stats: &NormStats,
        a_stats: &NormStats,
        mut shift: Option<(usize, &mut SplitMix64)>,
    ) -> Result<Batch<(ImageInput, Tensor)>> {
        let samples = &set.samples;
        let b = idx.len();
        let (h_img, w_img) = self.image;
        let (ncam, state_dim, horizon, row_len) = (
            self.ncam,
            self.policy_state_len(),
            self.horizon,
            self.row_len(),
        );
        let mut px = Vec::with_capacity(if self.caches.is_some() {
            0
        } else {
            b * ncam * 3 * h_img * w_img
        });
        let mut toks = Vec::new();
        let mut states = Vec::with_capacity(b * state_dim);
        let mut targets = Vec::with_capacity(b * horizon * row_len);
        let mut masks = Vec::with_capacity(b * horizon);
        let mut full = vec![0f32; self.state_dim];
        let mut st = vec![0f32; state_dim];
        let mut acts = vec![0f32; horizon * row_len];
        let mut mask = vec![0f32; horizon];
        for &i in idx {
            if let Some(caches) = self.caches {
                let (e, _) = samples.sample(i)?;
                for (c, cache) in caches.iter().enumerate() {
                    let f = samples.frame_index(i, c)?;
                    let t = cache.tokens(e, f).ok_or_else(|| {
                        Error::Config(format!(
                            "embedding cache: no tokens for episode {e}, frame {f}"
                        ))
                    })?;
                    toks.extend_from_slice(t);
                }
            } else {
                for c in 0..ncam {
                    let frame = samples.frame(i, c)?;
                    match shift.as_mut() {
                        Some((n, rng)) => {
                            let n = *n as i64;
                            let mut draw = || rng.below(2 * n as usize + 1) as i64 - n;
                            let (dy, dx) = (draw(), draw());
                            push_shifted(&mut px, frame, (h_img, w_img), (dy, dx));
                        }
                        // HWC u8 → CHW in [−1, 1].
                        None => push_shifted(&mut px, frame, (h_img, w_img), (0, 0)),
                    }
                }
            }
            samples.fill_state(i, &mut full)?;
            self.select(set, i, &full, &mut st)?;
            s_stats.normalize_f32(&mut st)?;
            states.extend_from_slice(&st);
            self.actions(set, i, &mut acts, &mut mask)?;
            for row in acts.chunks_exact_mut(row_len) {
                a_stats.normalize_f32(row)?;
            }
            targets.extend_from_slice(&acts);
            masks.extend_from_slice(&mask);
        }
        let device = &self.device;
        let images = match &self.frozen {
            Some(f) => {
                ImageInput::Tokens(Tensor::from_vec(toks, (b, ncam * f.tokens, f.dim), device)?)
            }
            None => ImageInput::Pixels(Tensor::from_vec(px, (b, ncam, 3, h_img, w_img), device)?),
        };
        let state = Tensor::from_vec(states, (b, self.pairs, state_dim / self.pairs), device)?;
        Ok(Batch {
            inputs: (images, state),
            target: Tensor::from_vec(targets, (b, horizon, row_len), device)?,
            mask: Some(Tensor::from_vec(masks, (b, horizon), device)?),
        })
    }

    /// Masked L1 of the model on samples `idx` of `samples` (batches of 64), overall and per
    /// output group.
    fn held_out_loss(
        &self,
        model: &OuterModel,
        samples: &SampleSet<'_>,
        idx: &[usize],
        stats: (&NormStats, &NormStats),
        step: usize,
    ) -> Result<HeldOutLoss> {
        let apr = self.act_per_pair();
        let (mut all, mut arm, mut hand) = ([0f64; 2], [0f64; 2], [0f64; 2]);
        let mut joint = [0f64; 2];
        for part in idx.chunks(64) {
            let batch = self.batch(samples, part, stats.0, stats.1, None)?;
            let pred = model.forward_t(&batch.inputs.0, &batch.inputs.1, false)?;
            let pred: Vec<f32> = pred.flatten_all()?.to_vec1()?;
            self.hand_joint_error(samples, part, &pred, stats.1, &mut joint)?;
            let target: Vec<f32> = batch.target.flatten_all()?.to_vec1()?;
            let mask: Vec<f32> = match &batch.mask {
                Some(m) => m.flatten_all()?.to_vec1()?,
                None => vec![1.0; part.len() * self.horizon],
            };
            for (r, (pr, tr)) in pred
                .chunks_exact(self.row_len())
                .zip(target.chunks_exact(self.row_len()))
                .enumerate()
            {
                if mask[r] <= 0.0 {
                    continue;
                }
                for (c, (p, t)) in pr.iter().zip(tr).enumerate() {
                    let e = f64::from((p - t).abs());
                    all[0] += e;
                    all[1] += 1.0;
                    let g = if c % apr < self.arm_dof {
                        &mut arm
                    } else {
                        &mut hand
                    };
                    g[0] += e;
                    g[1] += 1.0;
                }
            }
        }
        let mean = |g: [f64; 2]| if g[1] > 0.0 { g[0] / g[1] } else { f64::NAN };
        Ok(HeldOutLoss {
            step,
            loss: mean(all),
            arm: mean(arm),
            hand: mean(hand),
            hand_joint: mean(joint),
        })
    }

    /// Adds to `acc` (sum, count) the absolute errors of the hand commands that the normalised
    /// predictions `pred` of samples `idx` come to (H-VAE latents decoded by the codec) against
    /// the commands recorded, over the valid chunk rows.
    fn hand_joint_error(
        &self,
        set: &SampleSet<'_>,
        idx: &[usize],
        pred: &[f32],
        a_stats: &NormStats,
        acc: &mut [f64; 2],
    ) -> Result<()> {
        let (horizon, row_len, apr) = (self.horizon, self.row_len(), self.act_per_pair());
        let mut row = vec![0f32; row_len];
        let mut truth = vec![0f32; horizon * self.hand_dof];
        let mut mask = vec![0f32; horizon];
        // Every valid row's hand part (latents or commands) and the command recorded, so an
        // H-VAE decodes them all in one pass.
        let mut hand = Vec::new();
        let mut recorded = Vec::new();
        for (j, &i) in idx.iter().enumerate() {
            set.samples.fill_mask(i, &mut mask)?;
            for p in 0..self.pairs {
                set.samples.fill_hand_actions(i, p, &mut truth)?;
                for k in (0..horizon).filter(|&k| mask[k] > 0.0) {
                    row.copy_from_slice(&pred[(j * horizon + k) * row_len..][..row_len]);
                    a_stats.denormalize_f32(&mut row)?;
                    let h = &row[p * apr + self.arm_dof..(p + 1) * apr];
                    hand.extend(h.iter().map(|&v| f64::from(v)));
                    let t = &truth[k * self.hand_dof..(k + 1) * self.hand_dof];
                    recorded.extend(t.iter().map(|&v| f64::from(v)));
                }
            }
        }
        let commands = match self.codec {
            Some(c) => {
                let mut out = vec![0f64; recorded.len()];
                c.decode_rows(&hand, &mut out)
                    .map_err(|e| Error::Config(e.to_string()))?;
                out
            }
            None => hand,
        };
        for (c, t) in commands.iter().zip(&recorded) {
            acc[0] += (c - t).abs();
            acc[1] += 1.0;
        }
        Ok(())
    }
}

/// Appends HWC u8 `frame` (`h` × `w` × 3) to `px` as CHW values in [−1, 1], shifted by
/// `(dy, dx)` pixels: output pixel (y, x) is input pixel (y + dy, x + dx), clamped to the image
/// (the edge repeats).
fn push_shifted(px: &mut Vec<f32>, frame: &[u8], (h, w): (usize, usize), (dy, dx): (i64, i64)) {
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    for ch in 0..3 {
        for y in 0..h {
            let sy = clamp(y as i64 + dy, h);
            let row = &frame[sy * w * 3..(sy + 1) * w * 3];
            px.extend((0..w).map(|x| {
                let sx = clamp(x as i64 + dx, w);
                row[sx * 3 + ch] as f32 / 127.5 - 1.0
            }));
        }
    }
}

fn train_outer_impl(
    episodes: &[Episode],
    caches: Option<&[EmbeddingCache]>,
    t: &OuterTraining<'_>,
) -> Result<TrainReport> {
    let OuterTraining {
        description,
        codec,
        transformer,
        horizon,
        train: train_cfg,
        options,
        device,
        out,
        progress,
    } = *t;
    transformer.validate()?;
    train_cfg.validate()?;
    if options.image_shift > MAX_IMAGE_SHIFT {
        return Err(Error::Config(format!(
            "image shift {} px: at most {MAX_IMAGE_SHIFT}",
            options.image_shift
        )));
    }
    if options.image_shift > 0 && caches.is_some() {
        return Err(Error::Config(
            "image shift augmentation needs pixels; a frozen encoder's cached tokens cannot be shifted".into(),
        ));
    }
    let trims = match &options.trim_pauses {
        None => None,
        Some(_) if caches.is_some() => {
            return Err(Error::Config(
                "trimming pauses changes the frames; a frozen encoder's cached tokens cannot follow"
                    .into(),
            ));
        }
        Some(rule) => Some((
            trimmed(episodes, rule, "training")?,
            trimmed(options.held_out, rule, "held-out")?,
        )),
    };
    let (episodes, held_out, pause_steps_removed) = match &trims {
        None => (episodes, options.held_out, 0),
        Some(((train, a), (held, b))) => (&train[..], &held[..], a + b),
    };
    let scene_of = |what| options.scene_state.then_some(what);
    let set = SampleSet::new(episodes, description, horizon, codec, scene_of("training"))?;
    let samples = &set.samples;
    if samples.is_empty() {
        return Err(Error::Insufficient(
            "no outer-policy samples in the dataset".into(),
        ));
    }
    let held_samples = if held_out.is_empty() {
        None
    } else {
        if caches.is_some() {
            return Err(Error::Config(
                "held-out demonstrations are not supported with a frozen encoder's embedding cache"
                    .into(),
            ));
        }
        let h = SampleSet::new(held_out, description, horizon, codec, scene_of("held-out"))?;
        if h.scene.first().map(Vec::len) != set.scene.first().map(Vec::len) {
            return Err(Error::Config(
                "the held-out episodes record a scene state of another length than the training episodes"
                    .into(),
            ));
        }
        if h.samples.is_empty() {
            return Err(Error::Insufficient(
                "the held-out demonstrations hold no outer-policy sample".into(),
            ));
        }
        Some(h)
    };
    if options.converge.is_some() && held_samples.is_none() {
        return Err(Error::Config(
            "stopping on convergence needs held-out demonstrations".into(),
        ));
    }
    let pairs = samples.pairs();
    let (arm_dof, hand_dof) = (samples.arm_dof(0)?, samples.hand_dof(0)?);
    for p in 1..pairs {
        if samples.arm_dof(p)? != arm_dof || samples.hand_dof(p)? != hand_dof {
            return Err(Error::Config(
                "all arm–hand pairs must have the same joint counts".into(),
            ));
        }
    }
    if let Some(c) = codec
        && c.command_dim() != hand_dof
    {
        return Err(Error::Config(format!(
            "the hand codec encodes {}-D commands, the dataset's hands have {hand_dof} joints",
            c.command_dim()
        )));
    }
    let hand_act = codec.map_or(hand_dof, |c| c.latent_dim());
    let act_per_pair = arm_dof + hand_act;
    let cameras: Vec<String> = samples.camera_names().to_vec();
    if cameras.is_empty() {
        return Err(Error::Config(
            "the outer policy needs at least one camera in the dataset".into(),
        ));
    }
    let cam0 = description.camera_index(&cameras[0])?;
    let cam = &description.cameras[cam0];
    // Three stride-2 convolutions, then the largest token grid (4, 2 or 1) the map allows.
    let (fh, fw) = (cam.height.div_ceil(8), cam.width.div_ceil(8));
    let grid = [4, 2, 1]
        .into_iter()
        .find(|g| fh % g == 0 && fw % g == 0)
        .unwrap_or(1);
    let vision = ConvEncoderConfig {
        image_size: (cam.height, cam.width),
        channels: vec![16, 32, 64],
        grid,
    };
    vision.validate().map_err(Error::Config)?;
    let frozen = match caches {
        Some(c) => Some(check_caches(c, episodes, &cameras)?),
        None => None,
    };
    let state_dim = samples.state_dim();
    if state_dim != pairs * 2 * (arm_dof + hand_dof) {
        return Err(Error::Config(format!(
            "the outer policy needs each pair's arm q, arm effort, hand q and hand effort ({} values per pair); the dataset's state has {}",
            2 * (arm_dof + hand_dof),
            state_dim / pairs.max(1)
        )));
    }
    let per_pair = options.state_features.columns(arm_dof, hand_dof);
    let state_cols: Vec<usize> = (0..pairs)
        .flat_map(|p| {
            per_pair
                .iter()
                .map(move |c| p * 2 * (arm_dof + hand_dof) + c)
        })
        .collect();
    let scene = set.scene.first().map_or(0, Vec::len);
    let config = OuterConfig {
        transformer: transformer.clone(),
        horizon,
        pairs,
        state_dim: per_pair.len() + scene,
        action_dim: act_per_pair,
        vision,
        cameras: cameras.len(),
        frozen: frozen.clone(),
        arm_actions: options.arm_actions,
        state_features: options.state_features,
        scene_state: scene,
    };
    let asm = Assembler {
        caches,
        codec,
        frozen,
        arm_actions: options.arm_actions,
        horizon,
        pairs,
        arm_dof,
        hand_dof,
        hand_act,
        state_dim,
        state_cols,
        scene,
        ncam: cameras.len(),
        image: config.vision.image_size,
        device: device.clone(),
    };
    let (s_stats, a_stats) = asm.stats(&set)?;
    let varmap = VarMap::new();
    let model = OuterModel::new(
        &config,
        nestdex_nn::seeded_builder(&varmap, train_cfg.seed, DTYPE, device),
    )?;
    let mut opt = train::optimizer(&varmap, train_cfg)?;
    let ckpt = OuterCheckpoint {
        kind: "outer".into(),
        model: config.clone(),
        train: train_cfg.clone(),
        steps_done: 0,
        cameras: cameras.clone(),
        arm_dof,
        hand_dof,
        hand_latent_dim: codec.map(|c| c.latent_dim()),
    };
    let start = train::resume(
        &train::Resume {
            dir: out,
            kind: "outer",
            fresh: options.fresh,
            target_steps: train_cfg.steps,
            device,
        },
        &varmap,
        &mut opt,
        |old: &OuterCheckpoint| {
            train::same("kind", &old.kind.as_str(), &"outer")?;
            train::same("cameras", &old.cameras, &ckpt.cameras)?;
            train::same(
                "hand latent dimension (H-VAE)",
                &old.hand_latent_dim,
                &ckpt.hand_latent_dim,
            )?;
            train::same("chunk horizon", &old.model.horizon, &config.horizon)?;
            train::same("arm actions", &old.model.arm_actions, &config.arm_actions)?;
            train::same("transformer", &old.model.transformer, &config.transformer)?;
            train::same("model", &old.model, &config)?;
            Ok(old.steps_done)
        },
    )?;
    let save_to = |dir: &Path, step: usize, opt: &nestdex_nn::AdamW| -> Result<()> {
        train::save_checkpoint(
            dir,
            "outer",
            step,
            &OuterCheckpoint {
                steps_done: step,
                ..ckpt.clone()
            },
            &varmap,
            opt,
            &[(OBS_STATS_FILE, &s_stats), (ACTION_STATS_FILE, &a_stats)],
        )
    };
    // Held-out samples, evenly spaced, the same at every measurement.
    let eval_idx: Vec<usize> = match &held_samples {
        Some(h) => {
            let n = if options.eval_samples == 0 {
                512
            } else {
                options.eval_samples
            }
            .min(h.samples.len());
            (0..n).map(|k| k * h.samples.len() / n).collect()
        }
        None => Vec::new(),
    };
    let eval_every = if options.eval_every == 0 {
        100
    } else {
        options.eval_every
    };
    // The shift augmentation's draws, reproducible for a seed and a starting step.
    let mut shift_rng = SplitMix64::new(train_cfg.seed ^ 0x5_41F7_A06D ^ start as u64);
    let mut held: Vec<HeldOutLoss> = Vec::new();
    if let Some(h) = &held_samples
        && start == 0
    {
        held.push(asm.held_out_loss(&model, h, &eval_idx, (&s_stats, &a_stats), 0)?);
    }
    let mut report = train::run_monitored(
        &train::Loop {
            what: "outer policy",
            varmap: &varmap,
            config: train_cfg,
            samples: samples.len(),
            start_step: start,
            progress,
            stop: options.stop.as_ref(),
        },
        &mut opt,
        |idx| {
            let shift = (options.image_shift > 0).then_some((options.image_shift, &mut shift_rng));
            asm.batch(&set, idx, &s_stats, &a_stats, shift)
        },
        |(img, state)| model.forward_t(img, state, true),
        |step, opt| save_to(out, step, opt),
        |done, opt| {
            if options.snapshots.contains(&done) {
                save_to(&out.join("steps").join(done.to_string()), done, opt)?;
            }
            let Some(h) = &held_samples else {
                return Ok(false);
            };
            if !(done.is_multiple_of(eval_every) || done == train_cfg.steps) {
                return Ok(false);
            }
            held.push(asm.held_out_loss(&model, h, &eval_idx, (&s_stats, &a_stats), done)?);
            let curve: Vec<(usize, f64)> = held.iter().map(|l| (l.step, l.loss)).collect();
            Ok(options.converge.is_some_and(|c| c.converged(&curve)))
        },
    )?;
    report.held_out = held;
    report.pause_steps_removed = pause_steps_removed;
    Ok(report)
}

/// The last frames' bytes, their conv tokens, and the tokens flat (empty without a fast path).
type ImageCache = Option<(Vec<u8>, Tensor, Vec<f32>)>;

/// A trained outer policy: implements [`ChunkPolicy`] on raw observations — the latest history
/// entry is the robot state (per pair: arm q, arm effort, hand q, hand effort), `images` one
/// frame per camera — and returns de-normalised chunks of H × pairs · (arm commands + hand
/// latents or commands).
pub struct OuterPolicy {
    model: OuterModel,
    checkpoint: OuterCheckpoint,
    s_stats: NormStats,
    a_stats: NormStats,
    device: Device,
    dir: PathBuf,
    /// The frozen encoder of a policy trained on cached tokens.
    encoder: Option<std::cell::RefCell<Box<dyn CacheableEncoder>>>,
    /// The last frames seen and their conv-encoder tokens (as a tensor, and flat for the
    /// dedicated path when there is one).
    image_cache: std::cell::RefCell<ImageCache>,
    /// On the CPU, the transformer runs on the dedicated path (`crate::fast`).
    fast: Option<std::cell::RefCell<crate::fast::FastOuter>>,
    /// The privileged scene state an oracle policy reads ([`OuterPolicy::set_scene_state`]).
    scene_state: Option<Vec<f32>>,
}

impl std::fmt::Debug for OuterPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OuterPolicy")
            .field("dir", &self.dir)
            .field("frozen", &self.checkpoint.model.frozen)
            .finish()
    }
}

impl OuterPolicy {
    /// Loads a directory written by [`train_outer`]. A policy trained on a frozen encoder's
    /// tokens ([`train_outer_frozen`]) needs [`load_with_encoder`](Self::load_with_encoder).
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let policy = Self::load_any(dir, device)?;
        if let Some(f) = &policy.checkpoint.model.frozen {
            return Err(Error::Config(format!(
                "outer policy {} was trained on the tokens of a frozen encoder ({}): load it with that encoder (OuterPolicy::load_with_encoder, or --encoder on the command line)",
                dir.display(),
                f.identity
            )));
        }
        Ok(policy)
    }

    /// Loads a directory written by [`train_outer_frozen`] with the encoder it was trained on
    /// (its identity must match the checkpoint's).
    pub fn load_with_encoder(
        dir: &Path,
        device: &Device,
        encoder: Box<dyn CacheableEncoder>,
    ) -> Result<Self> {
        let mut policy = Self::load_any(dir, device)?;
        let Some(f) = &policy.checkpoint.model.frozen else {
            return Err(Error::Config(format!(
                "outer policy {} trains its own image encoder: load it without one",
                dir.display()
            )));
        };
        let id = encoder.identity();
        if id != f.identity || encoder.token_count() != f.tokens || encoder.token_dim() != f.dim {
            return Err(Error::Config(format!(
                "outer policy {} was trained on encoder {} ({}×{} tokens), not {id} ({}×{})",
                dir.display(),
                f.identity,
                f.tokens,
                f.dim,
                encoder.token_count(),
                encoder.token_dim()
            )));
        }
        policy.encoder = Some(std::cell::RefCell::new(encoder));
        Ok(policy)
    }

    fn load_any(dir: &Path, device: &Device) -> Result<Self> {
        let checkpoint: OuterCheckpoint =
            train::load_checkpoint(dir, "outer", |c: &OuterCheckpoint| &c.kind)?;
        let c = &checkpoint.model;
        let features = c
            .state_features
            .columns(checkpoint.arm_dof, checkpoint.hand_dof)
            .len();
        if c.state_dim != features + c.scene_state {
            return Err(Error::Config(format!(
                "outer policy {}: state_dim {} does not match its state features '{}' of a {}-joint arm and a {}-joint hand ({features} values) and {} scene-state values",
                dir.display(),
                c.state_dim,
                c.state_features.name(),
                checkpoint.arm_dof,
                checkpoint.hand_dof,
                c.scene_state
            )));
        }
        let ck = nestdex_nn::Checkpoint::open(dir)?;
        let s_stats =
            NormStats::load_expecting(&ck.verified_path(OBS_STATS_FILE)?, c.pairs * c.state_dim)?;
        let a_stats = NormStats::load_expecting(
            &ck.verified_path(ACTION_STATS_FILE)?,
            c.pairs * c.action_dim,
        )?;
        let (mut model, tensors) =
            crate::inner::load_weights(dir, device, |vb| OuterModel::new(c, vb))?;
        // A loaded policy only runs: its layers keep their weights transposed for faer.
        model.freeze()?;
        let image_rows = c.cameras
            * c.frozen
                .as_ref()
                .map_or(c.vision.token_count(), |f| f.tokens);
        let fast = match device.is_cpu() {
            true => Some(std::cell::RefCell::new(crate::fast::FastOuter::new(
                c, image_rows, &tensors,
            )?)),
            false => None,
        };
        Ok(OuterPolicy {
            model,
            checkpoint,
            s_stats,
            a_stats,
            device: device.clone(),
            dir: dir.to_path_buf(),
            encoder: None,
            image_cache: std::cell::RefCell::new(None),
            fast,
            scene_state: None,
        })
    }

    /// How many privileged scene-state values the policy reads (0: none; an oracle policy
    /// trained with [`OuterOptions::scene_state`] reads its platform's).
    pub fn scene_state_dim(&self) -> usize {
        self.checkpoint.model.scene_state
    }

    /// Sets the scene state of the episode about to run (the platform's, as the training
    /// episodes recorded it; `None` clears it). A policy that reads none refuses one, and an
    /// oracle policy refuses a state of another length or with a non-finite value.
    pub fn set_scene_state(&mut self, state: Option<&[f64]>) -> Result<()> {
        let want = self.scene_state_dim();
        self.scene_state = match state {
            None => None,
            Some(v) if v.len() != want => {
                return Err(Error::Observation(format!(
                    "the policy reads {want} scene-state values, got {}",
                    v.len()
                )));
            }
            Some(v) if v.iter().any(|x| !x.is_finite()) => {
                return Err(Error::Observation(
                    "the scene state holds a non-finite value".into(),
                ));
            }
            Some(v) => Some(v.iter().map(|&x| x as f32).collect()),
        };
        Ok(())
    }

    /// The stored checkpoint description.
    pub fn checkpoint(&self) -> &OuterCheckpoint {
        &self.checkpoint
    }

    /// Raw chunk (H × pairs · action_dim) from a raw state and one RGB frame per camera: arm
    /// commands are absolute whatever [`ArmActions`] the policy was trained with.
    pub fn predict_raw(
        &self,
        state: &[f64],
        frames: &[nestdex_core::ImageView<'_>],
    ) -> Result<Vec<f32>> {
        self.predict_raw_with(state, frames, true)
    }

    /// [`predict_raw`](Self::predict_raw) with the transformer evaluated by candle (the
    /// reference the dedicated CPU path is checked against).
    pub fn predict_raw_reference(
        &self,
        state: &[f64],
        frames: &[nestdex_core::ImageView<'_>],
    ) -> Result<Vec<f32>> {
        self.predict_raw_with(state, frames, false)
    }

    fn predict_raw_with(
        &self,
        state: &[f64],
        frames: &[nestdex_core::ImageView<'_>],
        use_fast: bool,
    ) -> Result<Vec<f32>> {
        let c = &self.checkpoint.model;
        let (arm_dof, hand_dof) = (self.checkpoint.arm_dof, self.checkpoint.hand_dof);
        // The recorded state of a pair: arm q, arm effort, hand q, hand effort.
        let full = 2 * (arm_dof + hand_dof);
        if state.len() != c.pairs * full {
            return Err(Error::Observation(format!(
                "expected a {}-value robot state, got {}",
                c.pairs * full,
                state.len()
            )));
        }
        if frames.len() != c.cameras
            || (c.frozen.is_none()
                && frames
                    .iter()
                    .any(|f| (f.height, f.width) != c.vision.image_size))
        {
            return Err(Error::Observation(format!(
                "expected {} camera frame(s) of {}×{}",
                c.cameras, c.vision.image_size.0, c.vision.image_size.1
            )));
        }
        let columns = c.state_features.columns(arm_dof, hand_dof);
        let scene: &[f32] = match (&self.scene_state, c.scene_state) {
            (_, 0) => &[],
            (Some(v), _) => v,
            (None, k) => {
                return Err(Error::Observation(format!(
                    "the policy reads {k} privileged scene-state values: set them for the episode first (OuterPolicy::set_scene_state)"
                )));
            }
        };
        let mut st: Vec<f32> = Vec::with_capacity(c.pairs * c.state_dim);
        for p in 0..c.pairs {
            st.extend(columns.iter().map(|&k| state[p * full + k] as f32));
            st.extend_from_slice(scene);
        }
        self.s_stats.normalize_f32(&mut st)?;
        // The transformer: the dedicated CPU path on the flat tokens, or candle's on a tensor.
        let fast = self.fast.as_ref().filter(|_| use_fast);
        let run_fast = |fast: &std::cell::RefCell<crate::fast::FastOuter>,
                        image: &[f32],
                        st: &[f32]|
         -> Result<Vec<f32>> {
            let mut out = vec![0f32; c.horizon * c.pairs * c.action_dim];
            fast.borrow_mut().forward(image, st, &mut out)?;
            Ok(out)
        };
        let run_candle = |images: ImageInput, st: Vec<f32>| -> Result<Vec<f32>> {
            let state_t = Tensor::from_vec(st, (1, c.pairs, c.state_dim), &self.device)?;
            let y = self.model.forward_t(&images, &state_t, false)?;
            Ok(y.flatten_all()?.to_vec1()?)
        };
        let mut out: Vec<f32> = match (&c.frozen, &self.encoder) {
            (Some(f), Some(encoder)) => {
                let mut encoder = encoder.borrow_mut();
                let mut data = Vec::with_capacity(frames.len() * f.tokens * f.dim);
                for frame in frames {
                    let tokens = encoder
                        .encode(frame)
                        .map_err(|e| Error::Observation(format!("frozen image encoder: {e}")))?;
                    data.extend(tokens.data);
                }
                match fast {
                    Some(fast) => run_fast(fast, &data, &st)?,
                    None => {
                        let shape = (1, frames.len() * f.tokens, f.dim);
                        let tokens = Tensor::from_vec(data, shape, &self.device)?;
                        run_candle(ImageInput::Tokens(tokens), st)?
                    }
                }
            }
            (Some(f), None) => {
                return Err(Error::Config(format!(
                    "outer policy needs its frozen encoder ({})",
                    f.identity
                )));
            }
            (None, _) => {
                // The camera runs slower than the control loop: the same frames come back
                // several steps in a row, and their conv tokens are reused (flat too, for the
                // dedicated path, copied out of the tensor once per new frame).
                let mut cache = self.image_cache.borrow_mut();
                let same = cache.as_ref().is_some_and(|(bytes, _, _)| {
                    bytes.len() == frames.iter().map(|f| f.rgb.len()).sum::<usize>()
                        && frames
                            .iter()
                            .scan(0, |at, f| {
                                let s = *at;
                                *at += f.rgb.len();
                                Some((s, f))
                            })
                            .all(|(s, f)| &bytes[s..s + f.rgb.len()] == f.rgb)
                });
                if !same {
                    let px =
                        nestdex_vision::images_to_tensor(frames, &self.device)?.unsqueeze(0)?;
                    let tokens = self.model.image_tokens(&px)?;
                    let flat = match self.fast {
                        Some(_) => tokens.flatten_all()?.to_vec1()?,
                        None => Vec::new(),
                    };
                    let bytes = frames.iter().flat_map(|f| f.rgb.iter().copied()).collect();
                    *cache = Some((bytes, tokens, flat));
                }
                let Some((_, tokens, flat)) = cache.as_ref() else {
                    return Err(Error::Config("image token cache is empty".into()));
                };
                match fast {
                    Some(fast) => run_fast(fast, flat, &st)?,
                    None => run_candle(ImageInput::Tokens(tokens.clone()), st)?,
                }
            }
        };
        for row in out.chunks_exact_mut(c.pairs * c.action_dim) {
            self.a_stats.denormalize_f32(row)?;
            if c.arm_actions == ArmActions::Relative {
                for p in 0..c.pairs {
                    let q = &state[p * full..p * full + arm_dof];
                    for (a, q) in row[p * c.action_dim..p * c.action_dim + arm_dof]
                        .iter_mut()
                        .zip(q)
                    {
                        *a += *q as f32;
                    }
                }
            }
        }
        Ok(out)
    }
}

impl ChunkPolicy for OuterPolicy {
    fn horizon(&self) -> usize {
        self.checkpoint.model.horizon
    }

    fn action_dim(&self) -> usize {
        self.checkpoint.model.pairs * self.checkpoint.model.action_dim
    }

    fn predict(
        &mut self,
        obs: &Observation<'_>,
        out: &mut ActionChunk,
    ) -> nestdex_core::Result<()> {
        let Some(state) = obs.history.latest() else {
            return Err(nestdex_core::Error::Insufficient(
                "the outer policy needs a robot state".into(),
            ));
        };
        let chunk = self
            .predict_raw(state, obs.images)
            .map_err(nestdex_core::Error::from)?;
        if out.horizon() != self.horizon() || out.dim() != self.action_dim() {
            return Err(nestdex_core::Error::Shape {
                what: "outer policy chunk buffer".into(),
                expected: format!("{}×{}", self.horizon(), self.action_dim()),
                got: format!("{}×{}", out.horizon(), out.dim()),
            });
        }
        for (d, v) in out.as_mut_slice().iter_mut().zip(&chunk) {
            *d = f64::from(*v);
        }
        nestdex_core::check_finite("outer policy chunk", out.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::push_shifted;

    /// A 2 × 3 RGB frame whose pixel (y, x), channel c holds 100·c + 10·y + x.
    fn frame() -> Vec<u8> {
        let mut f = Vec::new();
        for y in 0..2u8 {
            for x in 0..3u8 {
                for c in 0..3u8 {
                    f.push(100 * c + 10 * y + x);
                }
            }
        }
        f
    }

    /// The shifted frame back as CHW byte values.
    fn shifted(dy: i64, dx: i64) -> Vec<u8> {
        let mut px = Vec::new();
        push_shifted(&mut px, &frame(), (2, 3), (dy, dx));
        px.iter()
            .map(|v| ((v + 1.0) * 127.5).round() as u8)
            .collect()
    }

    #[test]
    fn no_shift_is_the_chw_frame() {
        let want: Vec<u8> = (0..3u8)
            .flat_map(|c| (0..2u8).flat_map(move |y| (0..3u8).map(move |x| 100 * c + 10 * y + x)))
            .collect();
        assert_eq!(shifted(0, 0), want);
    }

    #[test]
    fn a_shift_moves_the_content_and_repeats_the_edge() {
        // Output (y, x) reads input (y + dy, x + dx), clamped. Channel 0 only.
        assert_eq!(&shifted(0, 1)[..6], &[1, 2, 2, 11, 12, 12]);
        assert_eq!(&shifted(0, -1)[..6], &[0, 0, 1, 10, 10, 11]);
        assert_eq!(&shifted(1, 0)[..6], &[10, 11, 12, 10, 11, 12]);
        assert_eq!(&shifted(-5, 7)[..6], &[2, 2, 2, 2, 2, 2]);
        // Channel 2 of a shifted frame.
        assert_eq!(&shifted(-1, 1)[12..], &[201, 202, 202, 201, 202, 202]);
    }
}
