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

/// A batch: model inputs (whatever the closure needs), targets and an optional mask.
pub struct Batch<I> {
    /// The inputs.
    pub inputs: I,
    /// Targets [B, H, D] (normalised).
    pub target: Tensor,
    /// Valid-row mask [B, H] (None: every row valid).
    pub mask: Option<Tensor>,
}

/// Runs `config.steps` optimiser steps (minus `start_step`, when resuming).
///
/// `make_batch(indices)` builds a batch from sample indices; `forward(inputs)` returns
/// predictions [B, H, D] on the differentiable path. `checkpoint(step, opt)` is called every
/// `checkpoint_every` steps and at the end.
#[allow(clippy::too_many_arguments)]
pub fn run<I>(
    what: &str,
    varmap: &VarMap,
    config: &TrainConfig,
    samples: usize,
    start_step: usize,
    opt: &mut AdamW,
    progress: bool,
    make_batch: impl FnMut(&[usize]) -> Result<Batch<I>>,
    forward: impl Fn(&I) -> candle_core::Result<Tensor>,
    checkpoint: impl FnMut(usize, &AdamW) -> Result<()>,
) -> Result<TrainReport> {
    run_monitored(
        what,
        varmap,
        config,
        samples,
        start_step,
        opt,
        progress,
        make_batch,
        forward,
        checkpoint,
        |_, _| Ok(false),
    )
}

/// [`run`] with `after_step(steps_done, opt)` called after every optimiser step: it may
/// measure held-out losses or keep snapshots, and returns `true` to stop training there (the
/// final checkpoint is then written at that step).
#[allow(clippy::too_many_arguments)]
pub fn run_monitored<I>(
    what: &str,
    varmap: &VarMap,
    config: &TrainConfig,
    samples: usize,
    start_step: usize,
    opt: &mut AdamW,
    progress: bool,
    mut make_batch: impl FnMut(&[usize]) -> Result<Batch<I>>,
    forward: impl Fn(&I) -> candle_core::Result<Tensor>,
    mut checkpoint: impl FnMut(usize, &AdamW) -> Result<()>,
    mut after_step: impl FnMut(usize, &AdamW) -> Result<bool>,
) -> Result<TrainReport> {
    if samples == 0 {
        return Err(Error::Insufficient(format!("{what}: no training samples")));
    }
    if config.batch == 0 {
        return Err(Error::Config("batch size must be ≥ 1".into()));
    }
    let _ = varmap;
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
    let mut all = Vec::with_capacity(todo);
    let mut clipped = 0;
    let mut idx = vec![0usize; config.batch];
    let mut stopped = None;
    for step in start_step..config.steps {
        for i in idx.iter_mut() {
            *i = rng.below(samples);
        }
        let batch = make_batch(&idx)?;
        let pred = forward(&batch.inputs)?;
        let loss = l1_loss(&pred, &batch.target, batch.mask.as_ref())?;
        let value = f64::from(loss.to_scalar::<f32>()?);
        if !value.is_finite() {
            return Err(Error::Insufficient(format!(
                "{what}: loss became {value} at step {step}"
            )));
        }
        opt.set_lr(schedule.rate(config.lr, step));
        let grads = loss.backward()?;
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
        converged_at: stopped,
    })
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

/// Writes the optimiser state beside a model (`optimizer.safetensors`).
pub fn save_optimizer(dir: &Path, opt: &AdamW) -> Result<()> {
    let (state, _) = opt.state();
    nestdex_nn::save_tensors(&dir.join("optimizer.safetensors"), &state)?;
    Ok(())
}

/// Restores the optimiser state written by [`save_optimizer`] (if present).
pub fn load_optimizer(dir: &Path, opt: &mut AdamW, step: usize, device: &Device) -> Result<()> {
    let path = dir.join("optimizer.safetensors");
    if path.is_file() {
        let state = nestdex_nn::load_tensors(&path, device)?;
        opt.load_state(&state, step)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

/// Resumes from a checkpoint in `dir` when `compatible(old)` accepts its stored configuration:
/// loads the weights into `varmap` and the optimiser state, and returns the step to continue
/// from (0 when there is nothing to resume).
pub fn resume<C: serde::de::DeserializeOwned>(
    dir: &Path,
    varmap: &VarMap,
    opt: &mut AdamW,
    device: &Device,
    compatible: impl FnOnce(&C) -> Option<usize>,
) -> Result<usize> {
    let (cfg, weights) = (
        dir.join(crate::inner::CONFIG_FILE),
        dir.join(crate::inner::MODEL_FILE),
    );
    if !(cfg.is_file() && weights.is_file()) {
        return Ok(0);
    }
    let old: C = nestdex_nn::load_json(&cfg)?;
    let Some(steps_done) = compatible(&old) else {
        return Ok(0);
    };
    let tensors = nestdex_nn::load_tensors(&weights, device)?;
    nestdex_nn::load_into_varmap(varmap, &tensors, &weights.display().to_string())?;
    load_optimizer(dir, opt, steps_done, device)?;
    Ok(steps_done)
}

/// Reads a policy's `config.json` and checks its `kind` field (`kind_of(&c)`) is `expected`.
pub fn load_checkpoint<C: serde::de::DeserializeOwned>(
    dir: &Path,
    expected: &str,
    kind_of: impl FnOnce(&C) -> &str,
) -> Result<C> {
    let path = dir.join(crate::inner::CONFIG_FILE);
    let c: C = nestdex_nn::load_json(&path)?;
    let kind = kind_of(&c);
    if kind != expected {
        return Err(Error::Config(format!(
            "{}: kind '{kind}' is not an {expected} policy",
            path.display()
        )));
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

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
