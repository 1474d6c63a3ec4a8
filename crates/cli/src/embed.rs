//! `nestdex embed --weights DIR --image FRAME.png`: one image through a DINOv3 checkpoint.

use std::path::PathBuf;

use clap::Args;

use crate::choices::{DtypeChoice, name};
use nestdex_paper::tools::{EmbedSpec, embed};

use crate::{CliResult, Output};

/// Arguments of `nestdex embed`.
#[derive(Args, Debug)]
pub struct EmbedArgs {
    /// A `transformers` `save_pretrained` directory (config.json + model.safetensors or shards).
    #[arg(long)]
    weights: PathBuf,
    /// The image to embed (PNG; grey, RGB or RGBA, 8 or 16 bits).
    #[arg(long)]
    image: PathBuf,
    /// Side of the square model input the image is resized to (a multiple of the patch size).
    #[arg(long, default_value_t = 256)]
    size: usize,
    /// cpu, or cuda / cuda:N (built with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Compute dtype: f32, f16 or bf16 (f16/bf16 are meant for CUDA).
    #[arg(long, value_enum, default_value = "f32")]
    dtype: DtypeChoice,
}

/// Runs `nestdex embed`.
pub fn run(a: EmbedArgs) -> CliResult<Output> {
    let r = embed(&EmbedSpec {
        weights: a.weights,
        image: a.image,
        size: a.size,
        device: a.device,
        dtype: name(&a.dtype),
    })?;
    Ok(Output::of(&r))
}
