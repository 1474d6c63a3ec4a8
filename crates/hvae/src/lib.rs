//! # nestdex-hvae
//!
//! The hand-action VAE of NestDex (Section 4.3): a standardised hand command (20-D) → MLP
//! \[128, 64\] → a 10-D Gaussian latent → the mirrored decoder. Trained on the original VAE's
//! objective — the Gaussian decoder's negative log-likelihood summed over the command (a
//! learned variance per feature, [`DecoderVariance`]) + β·KL(q(z|x) ‖ N(0, I)), β = 1
//! ([`HvaeConfig::kl_weight`]) — with the reparameterisation trick; the paper's defaults are 100
//! epochs, batch 512, learning rate 1e-3 ([`HvaeConfig::default`]). [`HvaeReport`] says how many
//! latent dimensions the trained H-VAE uses.
//! [`Hvae::encode`] returns the posterior mean (the outer policy's targets) and
//! [`Hvae::decode`] the full hand command; [`Hvae`] implements [`nestdex_core::ActionCodec`].
//! Saved as `model.safetensors` + `config.json` + `stats.json` (the standardisation).
//!
//! ```
//! use candle_core::Device;
//! use nestdex_core::ActionCodec;
//! use nestdex_hvae::{Hvae, HvaeConfig};
//!
//! // Commands on a 2-D synergy plane of a 6-joint hand.
//! let commands: Vec<f64> = (0..600)
//!     .flat_map(|i| {
//!         let (a, b) = ((i as f64 * 0.37).sin(), (i as f64 * 0.11).cos());
//!         (0..6).map(move |j| 0.5 + a * (j as f64 * 0.1) + b * (1.0 - j as f64 * 0.15))
//!     })
//!     .collect();
//! let cfg = HvaeConfig { command_dim: 6, latent_dim: 2, hidden: vec![32, 16], epochs: 60, batch: 64, ..HvaeConfig::default() };
//! let (vae, report) = Hvae::train(&commands, &cfg, &Device::Cpu, false)?;
//! assert!(report.final_recon < report.initial_recon);
//! let mut z = [0.0; 2];
//! vae.encode(&commands[..6], &mut z)?;
//! let mut back = [0.0; 6];
//! vae.decode(&z, &mut back)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder, VarMap, linear};
use nestdex_core::{ActionCodec, check_finite, check_len};
use nestdex_data::{NormAccumulator, NormStats};
use nestdex_nn::{AdamW, AdamWConfig, SplitMix64, TrainProgress};
use serde::{Deserialize, Serialize};

/// Weights file.
pub const MODEL_FILE: &str = "model.safetensors";
/// Configuration file.
pub const CONFIG_FILE: &str = "config.json";
/// Standardisation statistics file.
pub const STATS_FILE: &str = "stats.json";
/// The kind recorded in an H-VAE checkpoint's manifest.
pub const KIND: &str = "hvae";

/// Errors of the H-VAE.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Invalid configuration or input.
    #[error("H-VAE: {0}")]
    Invalid(String),
    /// Model plumbing or checkpoint problem.
    #[error(transparent)]
    Nn(#[from] nestdex_nn::Error),
    /// Normalisation statistics problem.
    #[error(transparent)]
    Data(#[from] nestdex_data::Error),
    /// Tensor backend.
    #[error("tensor backend: {0}")]
    Candle(#[from] candle_core::Error),
}

/// `Result` with the H-VAE [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Shape and training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HvaeConfig {
    /// Hand command dimension (20 for the paper's hand).
    pub command_dim: usize,
    /// Latent dimension (10 in the paper).
    pub latent_dim: usize,
    /// Encoder hidden widths; the decoder mirrors them (\[128, 64\] in the paper).
    pub hidden: Vec<usize>,
    /// The decoder's Gaussian output variance ([`DecoderVariance`]): learned per feature (the
    /// default, as the original VAE's Gaussian decoder) or fixed at 1. Checkpoints written
    /// before the setting existed read as [`DecoderVariance::Unit`].
    #[serde(default = "DecoderVariance::unit")]
    pub decoder_variance: DecoderVariance,
    /// Weight β of the KL term in the training objective, the negative evidence lower bound of
    /// a decoder with Gaussian output of variance σ_j² on the standardised commands: per
    /// command, ½·Σ_j [(x̂_j − x_j)²/σ_j² + log σ_j²] + β·KL(q(z|x) ‖ N(0, I)) (σ_j = 1 with
    /// [`DecoderVariance::Unit`]). β = 1 (the default) is the original VAE's
    /// objective (Kingma and Welling), as the paper states; smaller β weighs reconstruction more.
    pub kl_weight: f64,
    /// Training epochs.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Seed for initialisation, shuffling and the reparameterisation noise.
    pub seed: u64,
}

impl Default for HvaeConfig {
    fn default() -> Self {
        HvaeConfig {
            command_dim: 20,
            latent_dim: 10,
            hidden: vec![128, 64],
            decoder_variance: DecoderVariance::Learned,
            kl_weight: 1.0,
            epochs: 100,
            batch: 512,
            lr: 1e-3,
            seed: 0,
        }
    }
}

impl HvaeConfig {
    /// Checks every field, naming the first bad one: dimensions and widths in 1..=65536,
    /// at most 16 hidden layers, epochs in 1..=1 000 000, batch in 1..=65536, a finite
    /// non-negative KL weight and a finite positive learning rate.
    pub fn validate(&self) -> Result<()> {
        const MAX: usize = 1 << 16;
        let bad = |m: String| Err(Error::Invalid(m));
        for (name, v) in [
            ("command_dim", self.command_dim),
            ("latent_dim", self.latent_dim),
            ("batch", self.batch),
        ] {
            if v == 0 || v > MAX {
                return bad(format!("{name} = {v}: must be between 1 and {MAX}"));
            }
        }
        if self.hidden.is_empty() || self.hidden.len() > 16 {
            return bad(format!(
                "hidden = {:?}: one to 16 layer widths",
                self.hidden
            ));
        }
        if let Some(w) = self.hidden.iter().find(|&&w| w == 0 || w > MAX) {
            return bad(format!("hidden width {w}: must be between 1 and {MAX}"));
        }
        if self.epochs == 0 || self.epochs > 1_000_000 {
            return bad(format!(
                "epochs = {}: must be between 1 and 1000000",
                self.epochs
            ));
        }
        if !(self.kl_weight.is_finite() && self.kl_weight >= 0.0) {
            return bad(format!(
                "kl_weight = {}: must be finite and ≥ 0",
                self.kl_weight
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!(
                "lr = {}: must be a finite positive number",
                self.lr
            ));
        }
        Ok(())
    }
}

/// The variance of the decoder's Gaussian output, in standardised units.
///
/// With a fixed unit variance the objective treats every detail finer than one standard
/// deviation of a joint as noise, and the H-VAE can leave most latent dimensions unused (the
/// posterior of each equals the prior); a learned variance (Kingma and Welling's Gaussian MLP
/// decoder, here one log-variance per feature, limited to [−9, 4]) shrinks to what the
/// reconstruction reaches, so finer hand detail is worth encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecoderVariance {
    /// σ_j = 1 for every standardised feature.
    Unit,
    /// One learned log σ_j² per feature (initialised at 0).
    Learned,
}

impl DecoderVariance {
    fn unit() -> Self {
        DecoderVariance::Unit
    }
}

/// The smallest and largest learned decoder log-variance.
const DECODER_LOGVAR_RANGE: (f64, f64) = (-9.0, 4.0);

/// A latent dimension counts as used when the posterior mean's standard deviation over the
/// training commands exceeds this (Burda et al.'s activity threshold, 0.01 on the variance).
pub const ACTIVE_LATENT_STD: f64 = 0.1;

/// Training history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HvaeReport {
    /// Reconstruction loss (mean squared error per standardised feature) of the first epoch.
    pub initial_recon: f64,
    /// … and of the last epoch.
    pub final_recon: f64,
    /// KL term (per sample) of the last epoch.
    pub final_kl: f64,
    /// Wall-clock seconds of training.
    pub seconds: f64,
    /// Epochs trained.
    #[serde(default)]
    pub epochs: usize,
    /// A stop request ended training before `config.epochs`.
    #[serde(default)]
    pub interrupted: bool,
    /// Latent dimensions in use after training: those whose posterior mean varies over the
    /// training commands by more than [`ACTIVE_LATENT_STD`] (standard deviation).
    #[serde(default)]
    pub active_latents: usize,
    /// Root mean square of the decoder's output standard deviation σ_j over the features
    /// (standardised units; 1 with [`DecoderVariance::Unit`]).
    #[serde(default = "one")]
    pub decoder_std: f64,
}

fn one() -> f64 {
    1.0
}

struct Net {
    enc: Vec<Linear>,
    mu: Linear,
    logvar: Linear,
    dec: Vec<Linear>,
    out: Linear,
    /// The learned per-feature decoder log-variance (`None`: unit variance).
    out_logvar: Option<Tensor>,
}

impl Net {
    fn new(cfg: &HvaeConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let mut enc = Vec::new();
        let mut d = cfg.command_dim;
        for (i, &h) in cfg.hidden.iter().enumerate() {
            enc.push(linear(d, h, vb.pp(format!("encoder.{i}")))?);
            d = h;
        }
        let mu = linear(d, cfg.latent_dim, vb.pp("mu"))?;
        let logvar = linear(d, cfg.latent_dim, vb.pp("logvar"))?;
        let mut dec = Vec::new();
        let mut d = cfg.latent_dim;
        for (i, &h) in cfg.hidden.iter().rev().enumerate() {
            dec.push(linear(d, h, vb.pp(format!("decoder.{i}")))?);
            d = h;
        }
        let out = linear(d, cfg.command_dim, vb.pp("out"))?;
        let out_logvar = match cfg.decoder_variance {
            DecoderVariance::Unit => None,
            DecoderVariance::Learned => Some(vb.get_with_hints(
                cfg.command_dim,
                "out_logvar",
                candle_nn::Init::Const(0.0),
            )?),
        };
        Ok(Net {
            enc,
            mu,
            logvar,
            dec,
            out,
            out_logvar,
        })
    }

    fn encode(&self, x: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let mut h = x.clone();
        for l in &self.enc {
            h = l.forward(&h)?.relu()?;
        }
        Ok((
            self.mu.forward(&h)?,
            self.logvar.forward(&h)?.clamp(-10.0, 10.0)?,
        ))
    }

    fn decode(&self, z: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = z.clone();
        for l in &self.dec {
            h = l.forward(&h)?.relu()?;
        }
        self.out.forward(&h)
    }
}

/// A trained hand-action VAE.
pub struct Hvae {
    net: Net,
    config: HvaeConfig,
    stats: NormStats,
    device: Device,
    varmap: Option<VarMap>,
    /// Epochs trained (the checkpoint's step).
    epochs_done: usize,
}

impl std::fmt::Debug for Hvae {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hvae")
            .field("config", &self.config)
            .finish()
    }
}

impl Hvae {
    /// Trains on hand commands (row-major, `command_dim` values per row).
    pub fn train(
        commands: &[f64],
        config: &HvaeConfig,
        device: &Device,
        progress: bool,
    ) -> Result<(Self, HvaeReport)> {
        Self::train_with(commands, config, device, progress, None)
    }

    /// [`Hvae::train`], watching `stop`: once it is requested, training ends after the
    /// current epoch and the model trained so far is returned ([`HvaeReport::interrupted`];
    /// [`Hvae::save`] records the epochs done as the checkpoint's step). Like the policies'
    /// training loops, it first calls [`nestdex_nn::reuse_freed_buffers`].
    pub fn train_with(
        commands: &[f64],
        config: &HvaeConfig,
        device: &Device,
        progress: bool,
        stop: Option<&nestdex_core::StopFlag>,
    ) -> Result<(Self, HvaeReport)> {
        config.validate()?;
        nestdex_nn::reuse_freed_buffers();
        let d = config.command_dim;
        if !commands.len().is_multiple_of(d) || commands.is_empty() {
            return Err(Error::Invalid(format!(
                "{} values are not a whole number of {d}-D hand commands",
                commands.len()
            )));
        }
        check_finite("hand commands", commands).map_err(|e| Error::Invalid(e.to_string()))?;
        let n = commands.len() / d;
        let mut acc = NormAccumulator::new(d)?;
        acc.push_rows(commands)?;
        let stats = acc.finish(1e-3)?;
        let mut data: Vec<f32> = commands.iter().map(|&v| v as f32).collect();
        for row in data.chunks_exact_mut(d) {
            stats.normalize_f32(row)?;
        }
        let varmap = VarMap::new();
        let net = Net::new(
            config,
            nestdex_nn::seeded_builder(&varmap, config.seed, DType::F32, device),
        )?;
        let mut opt = AdamW::new(
            &varmap,
            AdamWConfig {
                lr: config.lr,
                weight_decay: 0.0,
                clip_norm: None,
                ..AdamWConfig::default()
            },
        )?;
        let mut rng = SplitMix64::new(config.seed ^ 0xA11CE);
        let mut order: Vec<usize> = (0..n).collect();
        let batches = n.div_ceil(config.batch);
        let bar = TrainProgress::new("H-VAE", (config.epochs * batches) as u64, progress);
        let mut bar = bar;
        let start = std::time::Instant::now();
        let (mut first, mut last, mut last_kl) = (f64::NAN, f64::NAN, f64::NAN);
        let mut batch_buf = Vec::with_capacity(config.batch * d);
        let mut epochs_done = 0;
        for epoch in 0..config.epochs {
            if stop.is_some_and(|f| f.is_requested()) {
                break;
            }
            epochs_done = epoch + 1;
            for i in (1..n).rev() {
                order.swap(i, rng.below(i + 1));
            }
            let (mut sum_rec, mut sum_kl, mut count) = (0.0, 0.0, 0usize);
            for b in 0..batches {
                let idx = &order[b * config.batch..((b + 1) * config.batch).min(n)];
                batch_buf.clear();
                for &i in idx {
                    batch_buf.extend_from_slice(&data[i * d..(i + 1) * d]);
                }
                let x = Tensor::from_slice(&batch_buf, (idx.len(), d), device)?;
                let (mu, logvar) = net.encode(&x)?;
                let eps: Vec<f32> = (0..idx.len() * config.latent_dim)
                    .map(|_| rng.normal() as f32)
                    .collect();
                let eps = Tensor::from_vec(eps, (idx.len(), config.latent_dim), device)?;
                let z = (&mu + (&logvar * 0.5)?.exp()?.mul(&eps)?)?;
                // Mean squared error per feature (what the report shows), and the ELBO's
                // Gaussian negative log-likelihood summed over features.
                let sq = (net.decode(&z)? - &x)?.sqr()?;
                let recon = sq.mean_all()?;
                let kl = ((mu.sqr()? + logvar.exp()? - &logvar)? - 1.0)?
                    .sum(1)?
                    .mean_all()?
                    .affine(0.5, 0.0)?;
                let nll = match &net.out_logvar {
                    None => (&recon * (0.5 * d as f64))?,
                    Some(lv) => {
                        let lv = lv.clamp(DECODER_LOGVAR_RANGE.0, DECODER_LOGVAR_RANGE.1)?;
                        let weighted = sq.broadcast_mul(&lv.neg()?.exp()?)?.sum(1)?.mean_all()?;
                        ((weighted + lv.sum_all()?)? * 0.5)?
                    }
                };
                let loss = (nll + (&kl * config.kl_weight)?)?;
                let grads = loss.backward()?;
                opt.step(&grads)?;
                let r = f64::from(recon.to_scalar::<f32>()?);
                sum_rec += r * idx.len() as f64;
                sum_kl += f64::from(kl.to_scalar::<f32>()?) * idx.len() as f64;
                count += idx.len();
                bar.step(idx.len(), r);
            }
            let rec = sum_rec / count as f64;
            if epoch == 0 {
                first = rec;
            }
            last = rec;
            last_kl = sum_kl / count as f64;
        }
        bar.finish();
        let seconds = start.elapsed().as_secs_f64();
        let vae = Hvae {
            net,
            config: config.clone(),
            stats,
            device: device.clone(),
            varmap: Some(varmap),
            epochs_done,
        };
        let report = HvaeReport {
            initial_recon: first,
            final_recon: last,
            final_kl: last_kl,
            seconds,
            epochs: epochs_done,
            interrupted: epochs_done < config.epochs,
            active_latents: vae.active_latents(commands)?,
            decoder_std: vae.decoder_std()?,
        };
        Ok((vae, report))
    }

    /// How many latent dimensions `commands` (row-major hand commands) use: those whose
    /// posterior mean's standard deviation over them exceeds [`ACTIVE_LATENT_STD`].
    pub fn active_latents(&self, commands: &[f64]) -> Result<usize> {
        let k = self.config.latent_dim;
        let z = self.encode_batch(commands)?;
        let acc = NormStats::fit_with_floor(&z, k, 1e-12)?;
        Ok(acc.std.iter().filter(|&&s| s > ACTIVE_LATENT_STD).count())
    }

    /// Root mean square over the features of the decoder's output standard deviation
    /// (standardised units; 1 for a unit-variance decoder).
    pub fn decoder_std(&self) -> Result<f64> {
        let Some(lv) = &self.net.out_logvar else {
            return Ok(1.0);
        };
        let lv: Vec<f32> = lv
            .clamp(DECODER_LOGVAR_RANGE.0, DECODER_LOGVAR_RANGE.1)?
            .to_vec1()?;
        let mean_var = lv.iter().map(|&v| f64::from(v).exp()).sum::<f64>() / lv.len() as f64;
        Ok(mean_var.sqrt())
    }

    /// The configuration.
    pub fn config(&self) -> &HvaeConfig {
        &self.config
    }

    /// Saves `model.safetensors`, `config.json` and `stats.json` into `dir` as one checkpoint
    /// of kind [`KIND`] at step = the epochs trained ([`nestdex_nn::CheckpointWriter`]: a crash
    /// leaves the previous checkpoint or this one, complete).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let Some(vm) = &self.varmap else {
            return Err(Error::Invalid(
                "only a trained (not a loaded) H-VAE can be saved".into(),
            ));
        };
        let mut w = nestdex_nn::CheckpointWriter::new(dir, KIND, self.epochs_done);
        w.tensors(MODEL_FILE, &nestdex_nn::varmap_tensors(vm))?;
        w.json(CONFIG_FILE, &self.config)?;
        w.json(STATS_FILE, &self.stats)?;
        w.commit()?;
        Ok(())
    }

    /// Loads a directory written by [`Hvae::save`]; a missing or mis-shaped tensor is an error
    /// naming it and the file.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let ck = nestdex_nn::Checkpoint::open(dir)?;
        if let Some(kind) = ck.kind().filter(|k| *k != KIND) {
            return Err(Error::Invalid(format!(
                "{}: a checkpoint of kind '{kind}', not an H-VAE",
                dir.display()
            )));
        }
        let config: HvaeConfig = ck.load_json(CONFIG_FILE)?;
        let stats = NormStats::load_expecting(&ck.verified_path(STATS_FILE)?, config.command_dim)?;
        let path = ck.path(MODEL_FILE)?;
        let tensors = ck.load_tensors(MODEL_FILE, device)?;
        let vb = VarBuilder::from_tensors(tensors, DType::F32, device);
        let net = Net::new(&config, vb).map_err(|e| {
            Error::Nn(nestdex_nn::Error::Checkpoint {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        })?;
        let epochs_done = ck.step().unwrap_or(config.epochs);
        Ok(Hvae {
            net,
            config,
            stats,
            device: device.clone(),
            varmap: None,
            epochs_done,
        })
    }

    /// Posterior means of many commands at once (row-major in and out).
    pub fn encode_batch(&self, commands: &[f64]) -> Result<Vec<f64>> {
        let d = self.config.command_dim;
        if !commands.len().is_multiple_of(d) {
            return Err(Error::Invalid(format!(
                "{} values are not whole {d}-D commands",
                commands.len()
            )));
        }
        check_finite("hand commands", commands).map_err(|e| Error::Invalid(e.to_string()))?;
        let mut x: Vec<f32> = commands.iter().map(|&v| v as f32).collect();
        for row in x.chunks_exact_mut(d) {
            self.stats.normalize_f32(row)?;
        }
        let t = Tensor::from_vec(x, (commands.len() / d, d), &self.device)?;
        let (mu, _) = self.net.encode(&t)?;
        Ok(mu
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(f64::from)
            .collect())
    }

    /// Full hand commands from many latents at once (row-major in and out).
    pub fn decode_batch(&self, latents: &[f64]) -> Result<Vec<f64>> {
        let k = self.config.latent_dim;
        if !latents.len().is_multiple_of(k) {
            return Err(Error::Invalid(format!(
                "{} values are not whole {k}-D latents",
                latents.len()
            )));
        }
        check_finite("hand latents", latents).map_err(|e| Error::Invalid(e.to_string()))?;
        let z: Vec<f32> = latents.iter().map(|&v| v as f32).collect();
        let t = Tensor::from_vec(z, (latents.len() / k, k), &self.device)?;
        let mut y: Vec<f32> = self.net.decode(&t)?.flatten_all()?.to_vec1()?;
        for row in y.chunks_exact_mut(self.config.command_dim) {
            self.stats.denormalize_f32(row)?;
        }
        Ok(y.into_iter().map(f64::from).collect())
    }
}

impl ActionCodec for Hvae {
    fn command_dim(&self) -> usize {
        self.config.command_dim
    }

    fn latent_dim(&self) -> usize {
        self.config.latent_dim
    }

    /// One command: [`encode_rows`](ActionCodec::encode_rows) on a single row.
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> nestdex_core::Result<()> {
        check_len("hand command", command, self.config.command_dim)?;
        check_len("latent output", latent, self.config.latent_dim)?;
        self.encode_rows(command, latent)
    }

    /// One latent: [`decode_rows`](ActionCodec::decode_rows) on a single row.
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> nestdex_core::Result<()> {
        check_len("hand latent", latent, self.config.latent_dim)?;
        check_len("hand command output", command, self.config.command_dim)?;
        self.decode_rows(latent, command)
    }

    /// One batched pass ([`Hvae::encode_batch`]).
    fn encode_rows(&self, commands: &[f64], latents: &mut [f64]) -> nestdex_core::Result<()> {
        let n = nestdex_core::rows_of("hand commands", commands, self.config.command_dim)?;
        check_len("latent rows output", latents, n * self.config.latent_dim)?;
        let z = self
            .encode_batch(commands)
            .map_err(|e| nestdex_core::Error::backend("H-VAE encode", e))?;
        latents.copy_from_slice(&z);
        Ok(())
    }

    /// One batched pass ([`Hvae::decode_batch`]).
    fn decode_rows(&self, latents: &[f64], commands: &mut [f64]) -> nestdex_core::Result<()> {
        let n = nestdex_core::rows_of("hand latents", latents, self.config.latent_dim)?;
        check_len("command rows output", commands, n * self.config.command_dim)?;
        let c = self
            .decode_batch(latents)
            .map_err(|e| nestdex_core::Error::backend("H-VAE decode", e))?;
        check_finite("decoded hand commands", &c)?;
        commands.copy_from_slice(&c);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_receives_a_gradient() {
        let dev = Device::Cpu;
        let cfg = HvaeConfig::default();
        let vm = VarMap::new();
        let net = Net::new(&cfg, nestdex_nn::seeded_builder(&vm, 3, DType::F32, &dev)).unwrap();
        let x = (Tensor::arange(0f32, 80.0, &dev)
            .unwrap()
            .reshape((4, 20))
            .unwrap()
            / 13.0)
            .unwrap()
            .sin()
            .unwrap();
        let (mu, logvar) = net.encode(&x).unwrap();
        let eps = Tensor::ones((4, 10), DType::F32, &dev).unwrap();
        let z = (&mu + (&logvar * 0.5).unwrap().exp().unwrap().mul(&eps).unwrap()).unwrap();
        // The learned decoder log-variance weighs the squared error (the default config).
        let lv = net.out_logvar.as_ref().unwrap();
        let recon = (net.decode(&z).unwrap() - &x)
            .unwrap()
            .sqr()
            .unwrap()
            .broadcast_mul(&lv.neg().unwrap().exp().unwrap())
            .unwrap()
            .mean_all()
            .unwrap();
        let recon = (recon + lv.sum_all().unwrap()).unwrap();
        let kl = ((mu.sqr().unwrap() + logvar.exp().unwrap() - &logvar).unwrap() - 1.0)
            .unwrap()
            .mean_all()
            .unwrap();
        let loss = (recon + kl).unwrap();
        let missing = nestdex_nn::params_without_gradient(&vm, &loss.backward().unwrap()).unwrap();
        assert!(missing.is_empty(), "{missing:?}");
    }
}
