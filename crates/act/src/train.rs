//! The training loop shared by both policies: seeded batches, L1 behaviour cloning, AdamW with
//! clipping and a schedule, progress, checkpoints and resume.

use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use nestdex_nn::{AdamW, AdamWConfig, LrSchedule, SplitMix64, TrainProgress};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result};

/// What a training run did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Steps completed in total (including those before a resume).
    pub steps: usize,
    /// (step, loss) every few steps.
    pub losses: Vec<(usize, f64)>,
    /// Mean loss over the first 10 % of this run's steps.
    pub initial_loss: f64,
    /// Mean loss over the last 10 % of this run's steps.
    pub final_loss: f64,
    /// Training throughput.
    pub samples_per_second: f64,
    /// Steps whose gradient norm was clipped.
    pub clipped_steps: usize,
    /// Held-out losses measured during training (empty without held-out data).
    #[serde(default)]
    pub held_out: Vec<HeldOutLoss>,
    /// The step at which the convergence rule stopped training early (None: ran every step).
    #[serde(default)]
    pub converged_at: Option<usize>,
    /// Whether a stop request ended training early (its checkpoint is at `steps`).
    #[serde(default)]
    pub interrupted: bool,
    /// Steps of the training and held-out demonstrations removed as pauses before sampling
    /// (`OuterOptions::trim_pauses`; 0 without).
    #[serde(default)]
    pub pause_steps_removed: usize,
}

/// The loss on held-out demonstrations at one training step, in the policy's normalised units:
/// masked L1 over every action column, and over the arm and the hand columns alone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutLoss {
    /// Optimiser steps done when it was measured.
    pub step: usize,
    /// Mean |error| over all action columns.
    pub loss: f64,
    /// Mean |error| over the arm columns (NaN when there are none).
    pub arm: f64,
    /// Mean |error| over the hand columns (commands or latents).
    pub hand: f64,
    /// Mean |error| of the hand commands the policy's chunks come to, in the hand's joint units
    /// (rad): for an H-VAE policy its latents decoded, otherwise its hand commands, against the
    /// commands recorded, so both variants compare on what is sent to the hand (NaN where not
    /// measured).
    #[serde(default = "nan")]
    pub hand_joint: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// When to stop training: the mean held-out loss over the last `window` fraction of the steps
/// done is within `tolerance` of the lowest held-out loss so far (the curve has flattened at
/// its minimum), once at least `min_steps` are done. A curve that has turned up by more than
/// the tolerance does not meet it: training then runs to its step cap.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    /// Never stop before this many steps.
    pub min_steps: usize,
    /// The trailing fraction of the steps done whose held-out losses are averaged (0.2).
    pub window: f64,
    /// Relative tolerance against the minimum (0.02).
    pub tolerance: f64,
    /// Held-out measurements the trailing window must hold (at least 2): with too few, one
    /// noisy measurement next to the minimum would stop training.
    pub min_points: usize,
}

impl Default for Convergence {
    fn default() -> Self {
        Convergence {
            min_steps: 0,
            window: 0.2,
            tolerance: 0.02,
            min_points: 4,
        }
    }
}

impl Convergence {
    /// Whether the curve `(step, held-out loss)` (in step order) meets the rule at its last
    /// point. At least `min_points` (and never fewer than two) must fall in the trailing
    /// window.
    pub fn converged(&self, curve: &[(usize, f64)]) -> bool {
        let Some(&(last, _)) = curve.last() else {
            return false;
        };
        if last < self.min_steps || last == 0 {
            return false;
        }
        let from = (1.0 - self.window) * last as f64;
        let tail: Vec<f64> = curve
            .iter()
            .filter(|(s, _)| *s as f64 >= from)
            .map(|(_, l)| *l)
            .collect();
        if tail.len() < self.min_points.max(2) {
            return false;
        }
        let min = curve.iter().map(|(_, l)| *l).fold(f64::INFINITY, f64::min);
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        mean.is_finite() && mean <= (1.0 + self.tolerance) * min
    }
}

/// Masked L1: mean over valid rows of |pred − target| (mask [B, H], or None for all rows).
pub fn l1_loss(
    pred: &Tensor,
    target: &Tensor,
    mask: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    let diff = (pred - target)?.abs()?;
    match mask {
        None => diff.mean_all(),
        Some(m) => {
            let d = diff.dim(2)? as f64;
            let weighted = diff.broadcast_mul(&m.unsqueeze(2)?)?.sum_all()?;
            let count = (m.sum_all()? * d)?;
            weighted.broadcast_div(&count.maximum(1.0)?)
        }
    }
}

/// Masked L1 summed over the valid elements of `pred − target`, and how many there are: the
/// pieces of [`l1_loss`] that add across the shards of a data-parallel batch.
fn l1_sum(
    pred: &Tensor,
    target: &Tensor,
    mask: Option<&Tensor>,
) -> candle_core::Result<(Tensor, f64)> {
    let diff = (pred - target)?.abs()?;
    match mask {
        None => Ok((diff.sum_all()?, diff.elem_count() as f64)),
        Some(m) => {
            let d = diff.dim(2)? as f64;
            let weighted = diff.broadcast_mul(&m.unsqueeze(2)?)?.sum_all()?;
            let rows = f64::from(
                m.sum_all()?
                    .to_dtype(candle_core::DType::F32)?
                    .to_scalar::<f32>()?,
            );
            Ok((weighted, rows * d))
        }
    }
}

/// A batch: model inputs (whatever the closure needs), targets and an optional mask.
pub struct Batch<I> {
    /// The inputs.
    pub inputs: I,
    /// Targets [B, H, D] (normalised).
    pub target: Tensor,
    /// Valid-row mask [B, H] (None: every row valid).
    pub mask: Option<Tensor>,
}

/// What a training loop ([`run`], [`run_monitored`]) trains: its label, its parameters and
/// settings, the number of samples, the step it starts from, and how it reports.
#[derive(Clone, Copy)]
pub struct Loop<'a> {
    /// What is trained (the progress bar's label, and errors').
    pub what: &'a str,
    /// The trained parameters.
    pub varmap: &'a VarMap,
    /// Steps, batch, learning rate, clipping, seed, checkpoint interval.
    pub config: &'a TrainConfig,
    /// Training samples (batches draw indices below this).
    pub samples: usize,
    /// The step to start from (a resumed run's, else 0).
    pub start_step: usize,
    /// Draw a progress bar.
    pub progress: bool,
    /// A stop request: training ends after the step in progress.
    pub stop: Option<&'a nestdex_core::StopFlag>,
}

/// Runs `l.config.steps` optimiser steps (minus `l.start_step`, when resuming).
///
/// `make_batch(indices)` builds a batch from sample indices; `forward(inputs)` returns
/// predictions [B, H, D] on the differentiable path. `checkpoint(step, opt)` is called every
/// `checkpoint_every` steps and at the end.
pub fn run<I>(
    l: &Loop<'_>,
    opt: &mut AdamW,
    make_batch: impl FnMut(&[usize]) -> Result<Batch<I>>,
    forward: impl Fn(&I) -> candle_core::Result<Tensor> + Sync,
    checkpoint: impl FnMut(usize, &AdamW) -> Result<()>,
) -> Result<TrainReport>
where
    I: Send + Sync,
{
    run_monitored(l, opt, make_batch, forward, checkpoint, |_, _| Ok(false))
}

/// [`run`] with `after_step(steps_done, opt)` called after every optimiser step: it may
/// measure held-out losses or keep snapshots, and returns `true` to stop training there (the
/// final checkpoint is then written at that step). A requested `stop` flag ends training the
/// same way after the step in progress (the report says `interrupted`).
///
/// Training is data-parallel over the threads of the current rayon pool (see
/// [`nestdex_nn::with_threads`]): with n > 1 threads each batch is split into n shards whose
/// forward and backward passes run at once, each on a thread of its own, and their gradients
/// are summed — the same gradient as the whole batch's (the loss is normalised by the whole
/// batch's element count), in a different summation order. Candle parallelises large
/// element-wise CPU kernels over a worker pool of its own, which competes with the shards for
/// the cores: a program that trains this way should set `CANDLE_NUM_THREADS=1` before its first
/// tensor operation (the `nestdex` command does for its training subcommands; on two cores the
/// tiny outer policy then trains 1.4–1.7× faster on two threads than on one).
///
/// Before the first step it calls [`nestdex_nn::reuse_freed_buffers`], so that the C
/// allocator keeps the buffers candle frees every step instead of faulting them in again.
pub fn run_monitored<I>(
    l: &Loop<'_>,
    opt: &mut AdamW,
    mut make_batch: impl FnMut(&[usize]) -> Result<Batch<I>>,
    forward: impl Fn(&I) -> candle_core::Result<Tensor> + Sync,
    mut checkpoint: impl FnMut(usize, &AdamW) -> Result<()>,
    mut after_step: impl FnMut(usize, &AdamW) -> Result<bool>,
) -> Result<TrainReport>
where
    I: Send + Sync,
{
    let Loop {
        what,
        varmap,
        config,
        samples,
        start_step,
        progress,
        stop,
    } = *l;
    config.validate()?;
    if samples == 0 {
        return Err(Error::Insufficient(format!("{what}: no training samples")));
    }
    nestdex_nn::reuse_freed_buffers();
    let on_cpu = varmap
        .all_vars()
        .first()
        .is_none_or(|v| v.as_tensor().device().is_cpu());
    let threads = if on_cpu {
        rayon::current_num_threads()
    } else {
        1
    };
    let shards = Shards::new(threads.min(config.batch))?;
    let schedule = if config.warmup > 0 {
        LrSchedule::WarmupCosine {
            warmup: config.warmup,
            total: config.steps,
            floor: 0.1,
        }
    } else {
        LrSchedule::Constant
    };
    let mut rng = SplitMix64::new(config.seed ^ 0x0005_EED0_FBA7_C4E5 ^ start_step as u64);
    let todo = config.steps.saturating_sub(start_step);
    let mut bar = TrainProgress::new(what, todo as u64, progress);
    let mut losses = Vec::new();
    let mut all = Vec::new();
    let mut clipped = 0;
    let mut idx = vec![0usize; config.batch];
    let mut stopped = None;
    let mut interrupted = false;
    for step in start_step..config.steps {
        for i in idx.iter_mut() {
            *i = rng.below(samples);
        }
        let (value, grads) = shards.step(varmap, &idx, &mut make_batch, &forward)?;
        let Some(grads) = grads.filter(|_| value.is_finite()) else {
            return Err(Error::Diverged {
                what: what.to_string(),
                loss: value,
                step,
            });
        };
        opt.set_lr(schedule.rate(config.lr, step));
        let info = opt.step(&grads)?;
        clipped += usize::from(info.clipped);
        all.push(value);
        if step % 10 == 0 || step + 1 == config.steps {
            losses.push((step, value));
        }
        bar.step(config.batch, value);
        let done = step + 1;
        if config.checkpoint_every > 0 && done % config.checkpoint_every == 0 && done < config.steps
        {
            checkpoint(done, opt)?;
        }
        if after_step(done, opt)? && done < config.steps {
            stopped = Some(done);
            break;
        }
        if stop.is_some_and(|s| s.is_requested()) && done < config.steps {
            interrupted = true;
            stopped = Some(done);
            break;
        }
    }
    bar.finish();
    let end = stopped.unwrap_or(config.steps.max(start_step));
    checkpoint(end, opt)?;
    let tenth = (all.len() / 10).max(1);
    let mean = |s: &[f64]| {
        if s.is_empty() {
            f64::NAN
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        }
    };
    Ok(TrainReport {
        steps: end,
        initial_loss: mean(&all[..tenth.min(all.len())]),
        final_loss: mean(&all[all.len().saturating_sub(tenth)..]),
        losses,
        samples_per_second: bar.samples_per_second(),
        clipped_steps: clipped,
        held_out: Vec::new(),
        converged_at: stopped.filter(|_| !interrupted),
        interrupted,
        pause_steps_removed: 0,
    })
}

/// The data-parallel workers of a training run: one single-threaded pool per shard (none when
/// training runs on one thread).
struct Shards {
    pools: Vec<rayon::ThreadPool>,
}

impl Shards {
    fn new(n: usize) -> Result<Self> {
        let pools = if n > 1 {
            (0..n)
                .map(|_| rayon::ThreadPoolBuilder::new().num_threads(1).build())
                .collect::<std::result::Result<Vec<_>, _>>()
                .map_err(|e| Error::Config(format!("data-parallel training threads: {e}")))?
        } else {
            Vec::new()
        };
        Ok(Shards { pools })
    }

    /// The loss of batch `idx` and its gradients, over the shards.
    fn step<I: Send + Sync>(
        &self,
        varmap: &VarMap,
        idx: &[usize],
        make_batch: &mut impl FnMut(&[usize]) -> Result<Batch<I>>,
        forward: &(impl Fn(&I) -> candle_core::Result<Tensor> + Sync),
    ) -> Result<(f64, Option<candle_core::backprop::GradStore>)> {
        if self.pools.is_empty() {
            let batch = make_batch(idx)?;
            let pred = forward(&batch.inputs)?;
            let loss = l1_loss(&pred, &batch.target, batch.mask.as_ref())?;
            let value = f64::from(loss.to_scalar::<f32>()?);
            if !value.is_finite() {
                return Ok((value, None));
            }
            return Ok((value, Some(loss.backward()?)));
        }
        let n = self.pools.len();
        let batches = (0..n)
            .map(|k| make_batch(&idx[k * idx.len() / n..(k + 1) * idx.len() / n]))
            .collect::<Result<Vec<_>>>()?;
        // The whole batch's element count normalises every shard's sum, so the shard losses
        // (and their gradients) add up to the whole batch's.
        let mut total = 0.0;
        for b in &batches {
            total += match &b.mask {
                None => b.target.elem_count() as f64,
                Some(m) => f64::from(m.sum_all()?.to_scalar::<f32>()?) * b.target.dim(2)? as f64,
            };
        }
        let total = total.max(1.0);
        let shard = |b: &Batch<I>| -> candle_core::Result<(f64, candle_core::backprop::GradStore)> {
            let pred = forward(&b.inputs)?;
            let (sum, _) = l1_sum(&pred, &b.target, b.mask.as_ref())?;
            let loss = (sum / total)?;
            let value = f64::from(loss.to_scalar::<f32>()?);
            Ok((value, loss.backward()?))
        };
        let results: Vec<candle_core::Result<(f64, candle_core::backprop::GradStore)>> =
            std::thread::scope(|s| {
                let handles: Vec<_> = batches[1..]
                    .iter()
                    .zip(&self.pools[1..])
                    .map(|(b, pool)| s.spawn(|| pool.install(|| shard(b))))
                    .collect();
                let mut out = vec![self.pools[0].install(|| shard(&batches[0]))];
                out.extend(handles.into_iter().map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(candle_core::Error::Msg("a training shard panicked".into()))
                    })
                }));
                out
            });
        let mut value = 0.0;
        let mut stores = Vec::with_capacity(n);
        for r in results {
            let (v, g) = r?;
            value += v;
            stores.push(g);
        }
        let mut first = stores.remove(0);
        if value.is_finite() {
            for var in varmap.all_vars() {
                let t = var.as_tensor();
                let mut acc = first.remove(t);
                for other in &stores {
                    if let Some(g) = other.get(t) {
                        acc = Some(match acc {
                            Some(a) => (a + g)?,
                            None => g.clone(),
                        });
                    }
                }
                if let Some(a) = acc {
                    first.insert(t, a);
                }
            }
        }
        Ok((value, Some(first)))
    }
}

/// AdamW configured from a training config.
pub fn optimizer(varmap: &VarMap, config: &TrainConfig) -> Result<AdamW> {
    Ok(AdamW::new(
        varmap,
        AdamWConfig {
            lr: config.lr,
            weight_decay: config.weight_decay,
            clip_norm: Some(config.clip_norm),
            ..AdamWConfig::default()
        },
    )?)
}

/// The optimiser state's file name in a training checkpoint.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";

/// Writes a training checkpoint of `kind` as a whole ([`nestdex_nn::CheckpointWriter`]): the
/// configuration (`config.json`), the weights, the optimiser state and the named
/// normalisation statistics. The directory is created on the first save.
pub fn save_checkpoint<C: Serialize>(
    dir: &Path,
    kind: &str,
    step: usize,
    config: &C,
    varmap: &VarMap,
    opt: &AdamW,
    stats: &[(&str, &nestdex_data::NormStats)],
) -> Result<()> {
    let mut w = nestdex_nn::CheckpointWriter::new(dir, kind, step);
    w.json(crate::inner::CONFIG_FILE, config)?;
    w.tensors(
        crate::inner::MODEL_FILE,
        &nestdex_nn::varmap_tensors(varmap),
    )?;
    let (state, _) = opt.state()?;
    w.tensors(OPTIMIZER_FILE, &state)?;
    for (name, s) in stats {
        w.json(name, s)?;
    }
    w.commit()?;
    Ok(())
}

/// What a training run's output directory holds before it starts.
fn existing(dir: &Path) -> Result<bool> {
    if !dir.exists() {
        return Ok(false);
    }
    if !dir.is_dir() {
        return Err(Error::Resume {
            dir: dir.display().to_string(),
            reason: "the output path is a file, not a directory".into(),
        });
    }
    let mut entries = std::fs::read_dir(dir).map_err(|e| Error::Resume {
        dir: dir.display().to_string(),
        reason: e.to_string(),
    })?;
    Ok(entries.next().is_some())
}

/// Where and what [`resume`] resumes.
#[derive(Clone, Copy)]
pub struct Resume<'a> {
    /// The output directory that may hold a checkpoint.
    pub dir: &'a Path,
    /// The model kind the checkpoint must be (`inner`, `outer`).
    pub kind: &'a str,
    /// Start from step 0 whatever the directory holds.
    pub fresh: bool,
    /// The run's step count (a checkpoint already there is refused).
    pub target_steps: usize,
    /// Where the weights go.
    pub device: &'a Device,
}

/// Resumes from the checkpoint in `r.dir`, if there is one: checks it is complete (its manifest
/// and every file's size and hash), of `kind`, with a `config.json` that `compatible(old)`
/// accepts (it returns the steps done, or what does not match), and with fewer steps done than
/// `target_steps`; then loads the weights into `varmap` and the optimiser state, and returns
/// the step to continue from. An empty or missing directory, or `fresh`, starts at step 0.
/// Anything else — a partial or unversioned directory, another kind, another shape, a missing
/// optimiser state, a run already at its steps — is an [`Error::Resume`] naming the mismatch:
/// training never overwrites a checkpoint it cannot continue.
pub fn resume<C: serde::de::DeserializeOwned>(
    r: &Resume<'_>,
    varmap: &VarMap,
    opt: &mut AdamW,
    compatible: impl FnOnce(&C) -> std::result::Result<usize, String>,
) -> Result<usize> {
    let Resume {
        dir,
        kind,
        fresh,
        target_steps,
        device,
    } = *r;
    if fresh || !existing(dir)? {
        return Ok(0);
    }
    let refuse = |reason: String| Error::Resume {
        dir: dir.display().to_string(),
        reason,
    };
    let ck = nestdex_nn::Checkpoint::open(dir)?;
    let Some(manifest) = ck.manifest() else {
        return Err(refuse(format!(
            "it holds files but no manifest ({}): a partial checkpoint, or one written by an older version",
            nestdex_nn::MANIFEST_FILE
        )));
    };
    if manifest.kind != kind {
        return Err(refuse(format!(
            "it holds an {} checkpoint, not an {kind} one",
            manifest.kind
        )));
    }
    for name in [
        crate::inner::CONFIG_FILE,
        crate::inner::MODEL_FILE,
        OPTIMIZER_FILE,
    ] {
        if !ck.has(name) {
            return Err(refuse(format!("its manifest lists no {name}")));
        }
    }
    ck.verify().map_err(|e| refuse(e.to_string()))?;
    let old: C = ck
        .load_json(crate::inner::CONFIG_FILE)
        .map_err(|e| refuse(e.to_string()))?;
    let steps_done = compatible(&old).map_err(refuse)?;
    if steps_done != manifest.step {
        return Err(refuse(format!(
            "config.json says {steps_done} steps done, the manifest {}",
            manifest.step
        )));
    }
    if steps_done >= target_steps {
        return Err(refuse(format!(
            "it has already done {steps_done} steps and {target_steps} were asked for: ask for more steps to continue it"
        )));
    }
    let weights = ck.path(crate::inner::MODEL_FILE)?;
    let tensors = ck.load_tensors(crate::inner::MODEL_FILE, device)?;
    nestdex_nn::load_into_varmap(varmap, &tensors, &weights.display().to_string())?;
    let state = ck.load_tensors(OPTIMIZER_FILE, device)?;
    opt.load_state(&state, steps_done)
        .map_err(|e| refuse(format!("{OPTIMIZER_FILE}: {e}")))?;
    Ok(steps_done)
}

/// Describes how two values of a checkpoint's configuration differ, for [`resume`]'s
/// `compatible`: `Ok(())` when equal, else `"field: old X, now Y"`.
pub fn same<T: PartialEq + std::fmt::Debug>(
    field: &str,
    old: &T,
    now: &T,
) -> std::result::Result<(), String> {
    if old == now {
        Ok(())
    } else {
        Err(format!("its {field} is {old:?}, this run asks for {now:?}"))
    }
}

/// Reads a policy's `config.json` and checks its `kind` field (`kind_of(&c)`) is `expected`.
pub fn load_checkpoint<C: serde::de::DeserializeOwned>(
    dir: &Path,
    expected: &str,
    kind_of: impl FnOnce(&C) -> &str,
) -> Result<C> {
    let ck = nestdex_nn::Checkpoint::open(dir)?;
    let path = ck.path(crate::inner::CONFIG_FILE)?;
    let wrong = |kind: &str| {
        Error::Config(format!(
            "{}: kind '{kind}' is not an {expected} policy",
            path.display()
        ))
    };
    if let Some(kind) = ck.kind().filter(|k| *k != expected) {
        return Err(wrong(kind));
    }
    // The kind first, so that another kind's configuration is named as such rather than by the
    // first field it lacks.
    let value: serde_json::Value = ck.load_json(crate::inner::CONFIG_FILE)?;
    if let Some(kind) = value.get("kind").and_then(|k| k.as_str())
        && kind != expected
    {
        return Err(wrong(kind));
    }
    let c: C = serde_json::from_value(value).map_err(|e| {
        Error::Nn(nestdex_nn::Error::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    })?;
    let kind = kind_of(&c);
    if kind != expected {
        return Err(wrong(kind));
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Trains a masked linear map for a few steps on `threads` threads; returns its weights.
    fn train_linear(threads: usize) -> Vec<f32> {
        nestdex_nn::with_threads(threads, || {
            let dev = Device::Cpu;
            let varmap = VarMap::new();
            let vb = nestdex_nn::seeded_builder(&varmap, 3, candle_core::DType::F32, &dev);
            let lin = candle_nn::linear(4, 6, vb.pp("lin")).unwrap();
            let cfg = TrainConfig {
                steps: 4,
                batch: 7,
                lr: 1e-2,
                weight_decay: 0.0,
                clip_norm: 1e9,
                warmup: 0,
                seed: 1,
                checkpoint_every: 0,
            };
            let mut opt = optimizer(&varmap, &cfg).unwrap();
            let make = |idx: &[usize]| -> Result<Batch<Tensor>> {
                let b = idx.len();
                let x: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| (0..8).map(move |j| ((i * 8 + j) as f32 * 0.37).sin()))
                    .collect();
                let y: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| (0..12).map(move |j| ((i * 12 + j) as f32 * 0.11).cos()))
                    .collect();
                // Sample i keeps i % 3 of its two rows: shards hold unequal counts.
                let m: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| [f32::from(i % 3 > 0), f32::from(i % 3 > 1)])
                    .collect();
                Ok(Batch {
                    inputs: Tensor::from_vec(x, (b, 2, 4), &dev)?,
                    target: Tensor::from_vec(y, (b, 2, 6), &dev)?,
                    mask: Some(Tensor::from_vec(m, (b, 2), &dev)?),
                })
            };
            run(
                &Loop {
                    what: "linear",
                    varmap: &varmap,
                    config: &cfg,
                    samples: 23,
                    start_step: 0,
                    progress: false,
                    stop: None,
                },
                &mut opt,
                make,
                |x| x.apply(&lin),
                |_, _| Ok(()),
            )
            .unwrap();
            lin.weight()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .unwrap()
    }

    #[test]
    fn data_parallel_steps_match_one_thread() {
        let one = train_linear(1);
        let two = train_linear(2);
        let three = train_linear(3);
        // Every weight moved (4 Adam steps at 1e-2), and the shards reproduce it.
        let init = {
            let varmap = VarMap::new();
            let vb = nestdex_nn::seeded_builder(&varmap, 3, candle_core::DType::F32, &Device::Cpu);
            let lin = candle_nn::linear(4, 6, vb.pp("lin")).unwrap();
            lin.weight()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert!(one.iter().zip(&init).all(|(a, b)| (a - b).abs() > 1e-3));
        for other in [&two, &three] {
            let worst = one
                .iter()
                .zip(other)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-5, "sharded training differs by {worst}");
        }
    }

    #[test]
    fn convergence_rule() {
        let rule = Convergence {
            min_steps: 300,
            ..Convergence::default()
        };
        // Still falling 10 % per measurement: the tail mean is well above the minimum.
        let falling: Vec<(usize, f64)> =
            (0..=10).map(|k| (k * 100, 0.9f64.powi(k as i32))).collect();
        assert!(!rule.converged(&falling));
        // Flat within 1 % over the last 20 % (5 points from step 1600): converged.
        let mut flat = falling.clone();
        for k in 11..=20 {
            flat.push((k * 100, 0.9f64.powi(10) * (1.0 + 0.005 * (k % 2) as f64)));
        }
        assert!(rule.converged(&flat));
        // Turned up by 10 % (over-fitting): the tail is not near the minimum, so the rule keeps
        // training (to the step cap).
        let mut up = falling.clone();
        for k in 11..=15 {
            up.push((k * 100, 0.9f64.powi(10) * 1.1));
        }
        assert!(!rule.converged(&up));
        // Never before min_steps, never on one point in the window.
        let early = vec![(100, 1.0), (200, 1.0)];
        assert!(!rule.converged(&early));
        assert!(!Convergence::default().converged(&[(100, 1.0)]));
        assert!(!Convergence::default().converged(&[]));
        // The tolerance is relative: 1.5 % above the minimum passes at 2 %, fails at 1 %.
        let near = vec![(0, 2.0), (400, 1.0), (800, 1.015), (1000, 1.015)];
        let two = Convergence {
            min_points: 2,
            ..Convergence::default()
        };
        assert!(two.converged(&near));
        let strict = Convergence {
            tolerance: 0.01,
            ..two
        };
        assert!(!strict.converged(&near));
        // The default wants 4 measurements in the window: two are not enough.
        assert!(!Convergence::default().converged(&near));
        let dense: Vec<(usize, f64)> = (0..=20)
            .map(|k| (k * 50, if k < 16 { 2.0 - 0.06 * k as f64 } else { 1.1 }))
            .collect();
        assert!(Convergence::default().converged(&dense), "{dense:?}");
    }
}
