//! # nestdex-nn
//!
//! The neural-network plumbing the NestDex models share, on candle: seeded parameter
//! initialisation (candle's CPU generator cannot be seeded, so runs would not repeat),
//! transformer blocks whose training path is differentiable (candle 0.11's fused `layer_norm`
//! and `softmax_last_dim` have no backward pass) and whose inference path uses the fused
//! kernels — on the CPU a fully connected layer, multi-head attention and an affine layer norm
//! are one operation each way ([`fused`]) over faer products ([`matmul_f32`]) —, AdamW with global-norm gradient clipping and resumable state, learning-rate
//! schedules, atomic checkpoint files, device selection (CUDA behind the `cuda` feature) and a
//! progress bar.
//!
//! This crate is not in the original crate map: the H-VAE, the vision encoders and the
//! action-chunk transformers all need it, and none of them may depend on another. It depends on
//! `nestdex-data` only for its atomic-write protocol.
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::VarMap;
//! use nestdex_nn::{AdamW, AdamWConfig, EncoderLayer, params_without_gradient, seeded_builder};
//!
//! let dev = Device::Cpu;
//! let vm = VarMap::new();
//! let layer = EncoderLayer::new(8, 2, 16, seeded_builder(&vm, 42, DType::F32, &dev).pp("enc"))?;
//! let x = (Tensor::arange(0f32, 32.0, &dev)?.reshape((1, 4, 8))? / 7.0)?.sin()?;
//! let probe = Tensor::arange(0f32, 32.0, &dev)?.reshape((1, 4, 8))?;
//! let loss = (layer.forward_t(&x, None, true)? * probe)?.sum_all()?;
//! let grads = loss.backward()?;
//! // Every parameter receives a gradient through the differentiable path.
//! assert!(params_without_gradient(&vm, &grads)?.is_empty());
//! let mut opt = AdamW::new(&vm, AdamWConfig::default())?;
//! opt.step(&grads)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod checkpoint;
mod device;
mod error;
pub mod fused;
mod gemm;
mod init;
mod layers;
mod manifest;
mod memory;
mod optim;
mod progress;

pub use checkpoint::{
    load_into_varmap, load_json, load_tensors, save_json, save_tensors, varmap_tensors,
    write_atomic,
};
pub use device::{parse_device, with_threads};
pub use error::{Error, Result};
pub use gemm::{clear_upper_registers, matmul_f32};
pub use init::{SplitMix64, init_values, seeded_builder};
pub use layers::{
    DecoderLayer, Dense, EncoderLayer, FeedForward, LayerNorm, MultiHeadAttention, rows,
    sinusoidal, softmax_t,
};
pub use manifest::{
    Checkpoint, CheckpointWriter, MANIFEST_FILE, MANIFEST_FORMAT, Manifest, ManifestEntry,
    RealStorage, Storage, read_manifest,
};
pub use memory::{MMAP_THRESHOLD, TRIM_THRESHOLD, reuse_freed_buffers};
pub use optim::{AdamW, AdamWConfig, LrSchedule, StepInfo, params_without_gradient};
pub use progress::{CountProgress, TrainProgress};
