//! Writes a DINOv3 checkpoint directory (`config.json` + `model.safetensors`) of one published
//! size with seeded random weights: what `nestdex embed` and the memory benchmarks load when the
//! real (gated) weights cannot be downloaded.
//!
//! ```sh
//! cargo run --release -p nestdex-vision --example random_checkpoint -- vits16 /tmp/vits16
//! ```

use nestdex_vision::{Dinov3Variant, Dinov3Vit};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (variant, out) = match args.as_slice() {
        [v, out] => (v.as_str(), std::path::PathBuf::from(out)),
        _ => {
            return Err("usage: random_checkpoint VARIANT OUT (vits16, vitsplus16, vitb16)".into());
        }
    };
    let variant = match variant {
        "vits16" => Dinov3Variant::VitS16,
        "vitsplus16" => Dinov3Variant::VitSPlus16,
        "vitb16" => Dinov3Variant::VitB16,
        other => {
            return Err(format!("unknown variant '{other}' (vits16, vitsplus16, vitb16)").into());
        }
    };
    let config = variant.config();
    let tensors = Dinov3Vit::random_weights(&config, 7)?;
    std::fs::create_dir_all(&out)?;
    std::fs::write(
        out.join("config.json"),
        serde_json::to_string_pretty(&config)?,
    )?;
    candle_core::safetensors::save(&tensors, out.join("model.safetensors"))?;
    let bytes = std::fs::metadata(out.join("model.safetensors"))?.len();
    println!(
        "{}: {} tensors, {:.1} MB, in {}",
        variant.name(),
        tensors.len(),
        bytes as f64 / 1e6,
        out.display()
    );
    Ok(())
}
