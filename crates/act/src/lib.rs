//! # nestdex-act
//!
//! Action-chunk transformers in the ACT style (encoder–decoder, sinusoidal positions for the
//! input tokens, learned queries, one decoder layer over the encoder memory), on candle:
//!
//! * the **inner** policy: proprioceptive history (h × [q, effort]) → H_in joint positions
//!   ([`InnerModel`], trained by [`train_inner`], run by [`InnerPolicy`]);
//! * the **outer** policy: image tokens + per-pair state → H × (arm commands + hand latents or
//!   commands) per pair ([`OuterModel`], trained by [`train_outer`], run by [`OuterPolicy`]);
//! * L1 behaviour cloning, AdamW with clipping and a warm-up/cosine schedule, seeds, a progress
//!   bar, checkpoints as safetensors + JSON + normalisation statistics, and resume;
//! * named presets ([`Preset`]): the paper's, a small CPU one and a tiny one for tests.
//!
//! Both policies implement [`nestdex_core::ChunkPolicy`] on raw observations and return
//! de-normalised chunks.
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::VarMap;
//! use nestdex_act::{InnerConfig, InnerModel, Preset};
//!
//! let preset = Preset::tiny();
//! let cfg = InnerConfig { transformer: preset.transformer, history: 4, horizon: 6, dof: 20 };
//! let vm = VarMap::new();
//! let model = InnerModel::new(&cfg, nestdex_nn::seeded_builder(&vm, 0, DType::F32, &Device::Cpu))?;
//! let obs = Tensor::zeros((2, 4, 40), DType::F32, &Device::Cpu)?;
//! assert_eq!(model.forward_t(&obs, false)?.dims(), &[2, 6, 20]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod config;
mod error;
mod fast;
mod inner;
mod model;
mod outer;
pub mod train;

pub use config::{
    ArmActions, FrozenEncoder, InnerConfig, OuterConfig, Preset, StateFeatures, TrainConfig,
    TransformerConfig,
};
pub use error::{Error, Result};
pub use fast::FastInner;
pub use inner::{
    ACTION_STATS_FILE, CONFIG_FILE, InnerCheckpoint, InnerOptions, InnerPolicy, InnerTraining,
    MODEL_FILE, OBS_STATS_FILE, SkillInfo, train_inner,
};
pub use model::{DTYPE, ImageInput, InnerModel, OuterModel};
pub use outer::{
    MAX_IMAGE_SHIFT, OuterCheckpoint, OuterOptions, OuterPolicy, OuterTraining, train_outer,
    train_outer_frozen,
};
pub use train::{Convergence, HeldOutLoss, OPTIMIZER_FILE, TrainReport};
