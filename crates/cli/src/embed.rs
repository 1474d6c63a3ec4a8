//! `nestdex embed --weights DIR --image FRAME.png`: one image through a DINOv3 checkpoint.

use std::path::PathBuf;

use clap::Args;

use crate::choices::{DtypeChoice, name};
use nestdex_vision::{Dinov3Vit, Preprocess, parse_dtype, read_png};

use crate::{CliError, CliResult, Output, usage};

/// Arguments of `nestdex embed`.
#[derive(Args, Debug)]
pub struct EmbedArgs {
    /// Checkpoint directory written by `transformers`' `save_pretrained` (`config.json` +
    /// `model.safetensors`, or a sharded `model.safetensors.index.json`).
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

fn err<E: std::fmt::Display>(context: String) -> impl FnOnce(E) -> CliError {
    move |e| CliError::Failed(format!("{context}: {e}"))
}

/// Runs `nestdex embed`: loads the checkpoint, embeds the image and summarises the tokens
/// (`--json`: `{"tokens": [N, D], "cls": […], "registers_mean": […], "patch_mean": […]}`).
pub fn run(args: EmbedArgs) -> CliResult<Output> {
    let dtype =
        parse_dtype(&name(&args.dtype)).map_err(|e| CliError::Usage(format!("--dtype: {e}")))?;
    let device = nestdex_nn::parse_device(&args.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
    let src = args.weights.display().to_string();
    let model = Dinov3Vit::load(&args.weights, &device, dtype)
        .map_err(|e| CliError::Failed(e.to_string()))?;
    let image = read_png(&args.image).map_err(|e| CliError::Failed(e.to_string()))?;
    let (ph, pw) = model.config().patch_hw();
    if args.size == 0 || !args.size.is_multiple_of(ph) || !args.size.is_multiple_of(pw) {
        return usage(format!(
            "--size {}: must be a positive multiple of the {ph}×{pw} patch",
            args.size
        ));
    }
    // Attention costs tokens² per head: 1024 × 1024 at patch 16 is 4096 tokens (64 MiB per
    // head's score matrix); beyond that a single image would need gigabytes.
    const MAX_SIZE: usize = 1024;
    if args.size > MAX_SIZE {
        return usage(format!(
            "--size {}: at most {MAX_SIZE} (attention over {} tokens would need {:.0} GiB per head)",
            args.size,
            (args.size / ph) * (args.size / pw),
            ((args.size / ph) * (args.size / pw)) as f64
                * ((args.size / ph) * (args.size / pw)) as f64
                * 4.0
                / (1u64 << 30) as f64
        ));
    }
    let pre = Preprocess::new(args.size, args.size);
    let px = pre
        .to_tensor(&[image.view()], &device, dtype)
        .map_err(err(args.image.display().to_string()))?;
    let summary = model
        .forward(&px)
        .and_then(|out| out.summary(0))
        .map_err(err(src.clone()))?;
    let c = model.config();
    let mut text = format!(
        "{src}: DINOv3 ViT (D {}, {} blocks, {} heads, {} registers, patch {ph}×{pw}, {} MLP, {}), {dtype:?} on {}\n{}: {}×{} → {}×{}\n{summary}",
        c.hidden_size,
        c.num_hidden_layers,
        c.num_attention_heads,
        c.num_register_tokens,
        if c.use_gated_mlp { "gated" } else { "plain" },
        c.hidden_act,
        args.device,
        args.image.display(),
        image.width,
        image.height,
        args.size,
        args.size,
    );
    if !model.unused_tensors().is_empty() {
        text.push_str(&format!(
            "\nwarning: {} checkpoint tensor(s) unused (config.json may not match): {}",
            model.unused_tensors().len(),
            model.unused_tensors().join(", ")
        ));
    }
    let json = serde_json::to_value(&summary).map_err(err("JSON".into()))?;
    Ok(Output { text, json })
}
