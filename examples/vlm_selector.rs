//! Asks a vision-language model server which skill of a manifest fits a camera frame, and
//! prints the chosen skill's name.
//!
//! Run against vLLM, llama.cpp's `llama-server` or Ollama (see `nestdex_select::vlm` for how to
//! start one):
//!
//! ```text
//! cargo run --example vlm_selector -- --url http://127.0.0.1:8000 --model NAME \
//!     [--protocol openai|ollama] --image FRAME.png --skills MANIFEST.json
//! cargo run --example vlm_selector -- --url http://127.0.0.1:11434 --protocol ollama \
//!     --model qwen2.5vl:3b --image frame.rgb --width 640 --height 480 --skills skills.yml
//! ```
//!
//! Options: `--config VLM.yaml` (a `VlmConfig` file; the flags below override it),
//! `--timeout S`, `--retries N`, `--api-key-env VAR`, `--structured-outputs` (vLLM),
//! `--prompt TEXT`. A `.rgb` image is raw row-major RGB8 and needs `--width` and `--height`.
//! The process exits with status 1 and the selector's error when no usable answer came.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nestdex::core::{Error, Result, RgbImage, SkillSelector};
use nestdex::select::{SkillsManifest, VlmConfig, VlmProtocol, VlmSelector, read_png_rgb};

const USAGE: &str = "usage: vlm_selector --url URL --model NAME [--protocol openai|ollama] \
--image FRAME.png|FRAME.rgb [--width W --height H] --skills MANIFEST [--config VLM.yaml] \
[--timeout S] [--retries N] [--api-key-env VAR] [--structured-outputs] [--prompt TEXT]";

#[derive(Default)]
struct Args {
    config: Option<PathBuf>,
    url: Option<String>,
    model: Option<String>,
    protocol: Option<VlmProtocol>,
    image: Option<PathBuf>,
    width: Option<usize>,
    height: Option<usize>,
    skills: Option<PathBuf>,
    timeout: Option<f64>,
    retries: Option<u32>,
    api_key_env: Option<String>,
    structured_outputs: bool,
    prompt: Option<String>,
}

fn parse_args() -> Result<Args> {
    fn number<T: std::str::FromStr>(flag: &str, v: String) -> Result<T> {
        v.parse()
            .map_err(|_| Error::Config(format!("{flag}: '{v}' is not a valid number")))
    }
    let mut a = Args::default();
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        if flag == "--structured-outputs" {
            a.structured_outputs = true;
            continue;
        }
        let Some(v) = it.next() else {
            return Err(Error::Config(format!("{flag} needs a value\n{USAGE}")));
        };
        match flag.as_str() {
            "--config" => a.config = Some(v.into()),
            "--url" => a.url = Some(v),
            "--model" => a.model = Some(v),
            "--protocol" => {
                a.protocol = Some(match v.as_str() {
                    "openai" => VlmProtocol::OpenAi,
                    "ollama" => VlmProtocol::Ollama,
                    _ => {
                        return Err(Error::Config(format!(
                            "--protocol must be openai or ollama, not '{v}'"
                        )));
                    }
                })
            }
            "--image" => a.image = Some(v.into()),
            "--width" => a.width = Some(number(&flag, v)?),
            "--height" => a.height = Some(number(&flag, v)?),
            "--skills" => a.skills = Some(v.into()),
            "--timeout" => a.timeout = Some(number(&flag, v)?),
            "--retries" => a.retries = Some(number(&flag, v)?),
            "--api-key-env" => a.api_key_env = Some(v),
            "--prompt" => a.prompt = Some(v),
            _ => return Err(Error::Config(format!("unknown option {flag}\n{USAGE}"))),
        }
    }
    Ok(a)
}

/// The frame as `(width, height, rgb)`: a PNG, or raw RGB8 with the given size.
fn read_image(path: &Path, width: Option<usize>, height: Option<usize>) -> Result<RgbImage> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return read_png_rgb(path);
    }
    let (Some(w), Some(h)) = (width, height) else {
        return Err(Error::Config(format!(
            "{}: a raw RGB image needs --width and --height",
            path.display()
        )));
    };
    let rgb = std::fs::read(path)
        .map_err(|e| Error::backend(format!("reading {}", path.display()), e))?;
    RgbImage::new(w, h, rgb).map_err(|e| Error::Config(format!("{}: {e}", path.display())))
}

fn run() -> Result<()> {
    let a = parse_args()?;
    let missing = |what: &str| Error::Config(format!("{what} is required\n{USAGE}"));
    let skills_path = a.skills.clone().ok_or_else(|| missing("--skills"))?;
    let manifest = SkillsManifest::load(&skills_path)?;
    let mut config = match &a.config {
        Some(p) => VlmConfig::load(p)?,
        None => VlmConfig::new(
            a.protocol.unwrap_or_default(),
            a.url
                .clone()
                .ok_or_else(|| missing("--url (or --config)"))?,
            a.model
                .clone()
                .ok_or_else(|| missing("--model (or --config)"))?,
        ),
    };
    if let Some(p) = a.protocol {
        config.protocol = p;
    }
    if let Some(u) = a.url {
        config.base_url = u;
    }
    if let Some(m) = a.model {
        config.model = m;
    }
    if let Some(t) = a.timeout {
        config.timeout_s = t;
    }
    if let Some(r) = a.retries {
        config.retries = r;
    }
    if a.api_key_env.is_some() {
        config.api_key_env = a.api_key_env;
    }
    if a.prompt.is_some() {
        config.prompt = a.prompt;
    }
    config.structured_outputs |= a.structured_outputs;

    let image_path = a.image.ok_or_else(|| missing("--image"))?;
    let frame = read_image(&image_path, a.width, a.height)?;
    let (w, h, image) = (frame.width, frame.height, frame.view());

    let mut selector = VlmSelector::new(config)?;
    let descriptions = manifest.descriptions();
    eprintln!(
        "asking {} ({}) about a {w}×{h} frame and {} skills",
        selector.endpoint(),
        selector.config().model,
        descriptions.len()
    );
    let t = Instant::now();
    let id = selector.select(&image, &descriptions)?;
    let skill = &manifest.skills[id.0];
    eprintln!(
        "skill {} ({}) after {} request(s), {:.2} s",
        id.0,
        skill.description,
        selector.attempts(),
        t.elapsed().as_secs_f64()
    );
    println!("{}", skill.name);
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("vlm_selector: {e}");
        std::process::exit(1);
    }
}
