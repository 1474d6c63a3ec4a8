//! The vision-language-model skill selector: asks a VLM server over HTTP which skill to run.
//!
//! [`VlmSelector`] shows the server the wrist image (as a PNG) and the numbered skill
//! descriptions, and asks for the number of the skill to run next. Two wire protocols are
//! spoken ([`VlmProtocol`]):
//!
//! * `openai`: the OpenAI-compatible chat-completions API (`POST {base_url}/v1/chat/completions`),
//!   served by vLLM, llama.cpp's `llama-server`, SGLang, LM Studio, Ollama's `/v1` layer and
//!   OpenAI itself. The image travels as a `data:image/png;base64,…` URL in an `image_url`
//!   content part; the answer is `choices[0].message.content`.
//! * `ollama`: Ollama's native chat API (`POST {base_url}/api/chat`, `"stream": false`); the image
//!   travels as bare base64 in the message's `images`; the answer is `message.content`.
//!
//! ## Numbering and parsing
//!
//! Skills are numbered **from 0**, so the number the model answers is the [`SkillId`] itself.
//! The answer is parsed strictly by [`parse_choice`]: after trimming white space, one trailing
//! period and one pair of surrounding quotes (`"`, `'` or `` ` ``) may be removed; what remains
//! must be decimal digits naming a listed skill. `"2"`, `" 2.\n"` and `"'2'"` are skill 2;
//! `"I think 2"`, `"2, then 1"`, `"-1"`, `"2.0"` and an empty answer are unusable.
//!
//! ## Retries and errors
//!
//! Every failure of one attempt is retried up to [`VlmConfig::retries`] times: an unusable or
//! out-of-range answer, a response without the expected field, a non-2xx HTTP status (any: the
//! server's answer is in the message), a timeout, a refused or dropped connection. After an
//! HTTP-level failure the selector waits [`RETRY_PAUSE`] before the next attempt; an unusable
//! answer is retried at once. When every attempt failed, `select` returns an
//! [`Error::Backend`] whose text names the endpoint URL and model and lists every attempt's
//! failure (status code, the unusable answer text, the timeout): never a silent default.
//! Configuration problems ([`Error::Config`]: an `https` URL without the `tls` feature, an unset
//! API-key variable) are reported by [`VlmSelector::new`] and never retried.
//!
//! `timeout_s` is ureq's *global* timeout of one attempt (connect, send, wait, read the whole
//! answer), so one `select` takes at most about `(1 + retries) · timeout_s` plus the pauses. Run
//! it behind [`crate::BackgroundSelector`] so the control loop never waits for it.
//!
//! Proxies follow the usual `HTTP_PROXY` / `HTTPS_PROXY` / `NO_PROXY` environment variables.
//!
//! ## Structured outputs (vLLM)
//!
//! With `structured_outputs: true` the OpenAI request also carries vLLM's
//! `"structured_outputs": {"choice": ["0", "1", …]}`, which restricts decoding to exactly one of
//! the skill numbers. This is the field of current vLLM (the older top-level `guided_choice` was
//! deprecated and removed in vLLM 0.12; servers older than the `structured_outputs` field need
//! this option left off). Other servers may reject or ignore the field; the answer is parsed
//! strictly either way. It is a configuration error with the `ollama` protocol.
//!
//! ## Configuration
//!
//! [`VlmConfig`] is JSON or YAML, by itself ([`VlmConfig::load`]) or as `vlm.json`,
//! `vlm.yaml` or `vlm.yml` beside the skills manifest ([`VlmConfig::from_manifest_dir`]):
//!
//! ```yaml
//! protocol: openai            # or: ollama
//! base_url: http://127.0.0.1:8000
//! model: Qwen/Qwen2.5-VL-3B-Instruct
//! api_key_env: VLM_API_KEY    # optional: the variable holding a bearer token
//! timeout_s: 10               # per attempt (default 10)
//! retries: 2                  # extra attempts (default 2)
//! structured_outputs: true    # vLLM only (default false)
//! max_tokens: 8               # default 8
//! # prompt: "Pick the skill for this image:\n{skills}Reply with one number from 0 to {last}."
//! ```
//!
//! A `prompt` replaces the default instruction: `{skills}` is replaced by the numbered list
//! (`0: description` lines) and `{last}` by the highest number; without `{skills}` the list is
//! appended after the text. See [`build_prompt`].
//!
//! ## Running a server
//!
//! * **vLLM** (GPU): `vllm serve Qwen/Qwen2.5-VL-3B-Instruct --port 8000 --max-model-len 8192`
//!   (add `--api-key TOKEN` and set `api_key_env` to a variable holding `TOKEN`); config
//!   `protocol: openai`, `base_url: http://127.0.0.1:8000`, the served model name as `model`,
//!   and `structured_outputs: true`.
//! * **llama.cpp**: `llama-server -m model.gguf --mmproj mmproj.gguf --port 8080` (a vision
//!   model with its projector, for example a Qwen2.5-VL or Gemma 3 GGUF); config
//!   `protocol: openai`, `base_url: http://127.0.0.1:8080`, any `model` name, structured outputs
//!   off.
//! * **Ollama**: `ollama pull qwen2.5vl:3b` (or `llava`, `gemma3`), `ollama serve`; config
//!   `protocol: ollama`, `base_url: http://127.0.0.1:11434`, `model: qwen2.5vl:3b`.
//!
//! Try a server by hand with the facade's example:
//! `cargo run --example vlm_selector -- --url http://127.0.0.1:8000 --model NAME --image frame.png --skills skills.json`.
//! `https://` endpoints need the crate feature `tls` (rustls with the webpki roots).

use std::fmt;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nestdex_core::{Error, ImageView, Result, RgbImage, SkillId};
use serde::{Deserialize, Serialize};

/// How long the selector waits before retrying after an HTTP-level failure (status, timeout,
/// connection). An unusable answer is retried without a pause.
pub const RETRY_PAUSE: Duration = Duration::from_millis(100);

/// The largest response body read (1 MiB); a longer one is a failed attempt.
#[cfg(feature = "vlm")]
const MAX_RESPONSE_BYTES: u64 = 1 << 20;

/// The most characters of a server's text quoted in an error message.
const QUOTE_CHARS: usize = 300;

/// The wire protocol of a VLM server.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum VlmProtocol {
    /// OpenAI-compatible chat completions (`/v1/chat/completions`): vLLM, llama.cpp, SGLang, …
    #[default]
    #[serde(rename = "openai")]
    OpenAi,
    /// Ollama's native chat API (`/api/chat`).
    #[serde(rename = "ollama")]
    Ollama,
}

impl fmt::Display for VlmProtocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            VlmProtocol::OpenAi => "openai",
            VlmProtocol::Ollama => "ollama",
        })
    }
}

fn default_timeout_s() -> f64 {
    10.0
}

fn default_retries() -> u32 {
    2
}

fn default_max_tokens() -> u32 {
    8
}

/// Configuration of a [`VlmSelector`] (JSON or YAML; see the [module docs](self)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlmConfig {
    /// Wire protocol (default `openai`).
    #[serde(default)]
    pub protocol: VlmProtocol,
    /// Server root, for example `http://127.0.0.1:8000`. A trailing `/` and, for `openai`, a
    /// trailing `/v1` are accepted.
    pub base_url: String,
    /// The model name the server knows.
    pub model: String,
    /// Name of an environment variable holding a bearer token (sent as
    /// `Authorization: Bearer …`); read when the selector is built, an error if unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub api_key_env: Option<String>,
    /// Timeout of one attempt in seconds, end to end (default 10).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// Extra attempts after a failed one (default 2).
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// Send vLLM's `structured_outputs.choice` with the skill numbers (default off).
    #[serde(default)]
    pub structured_outputs: bool,
    /// Token budget of the answer (`max_tokens`, Ollama's `num_predict`; default 8).
    #[serde(default = "default_max_tokens")]
    pub max_tokens: u32,
    /// Replaces the default instruction (`{skills}`, `{last}` placeholders; see
    /// [`build_prompt`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prompt: Option<String>,
}

impl VlmConfig {
    /// A configuration with the defaults: no API key, 10 s timeout, 2 retries, no structured
    /// outputs, 8 answer tokens, the default prompt.
    pub fn new(
        protocol: VlmProtocol,
        base_url: impl Into<String>,
        model: impl Into<String>,
    ) -> Self {
        VlmConfig {
            protocol,
            base_url: base_url.into(),
            model: model.into(),
            api_key_env: None,
            timeout_s: default_timeout_s(),
            retries: default_retries(),
            structured_outputs: false,
            max_tokens: default_max_tokens(),
            prompt: None,
        }
    }

    /// Reads a configuration file (`.json`, YAML otherwise) and validates it.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        let c: VlmConfig = if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text)
                .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?
        } else {
            serde_saphyr::from_str(&text).map_err(|e| {
                Error::Config(format!(
                    "{}: {}",
                    path.display(),
                    e.to_string().replace('\n', " ")
                ))
            })?
        };
        c.validate()
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        Ok(c)
    }

    /// Loads `vlm.json`, `vlm.yaml` or `vlm.yml` (the first that exists) from the folder of
    /// the skills manifest `manifest` (or from `manifest` itself when it is a folder).
    pub fn from_manifest_dir(manifest: &Path) -> Result<Self> {
        let dir = if manifest.is_dir() {
            manifest
        } else {
            manifest.parent().unwrap_or(Path::new("."))
        };
        let tried: Vec<PathBuf> = ["vlm.json", "vlm.yaml", "vlm.yml"]
            .iter()
            .map(|n| dir.join(n))
            .collect();
        match tried.iter().find(|p| p.is_file()) {
            Some(p) => Self::load(p),
            None => Err(Error::Config(format!(
                "no VLM selector configuration beside the skills manifest (looked for {})",
                tried
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        }
    }

    /// Checks the URL, model, timeout, token budget and prompt.
    pub fn validate(&self) -> Result<()> {
        let url = self.base_url.trim();
        let lower = url.to_ascii_lowercase();
        let rest = lower
            .strip_prefix("http://")
            .or_else(|| lower.strip_prefix("https://"));
        match rest {
            None => {
                return Err(Error::Config(format!(
                    "VLM base_url '{url}' must start with http:// or https://"
                )));
            }
            Some(r) if r.is_empty() || r.starts_with('/') => {
                return Err(Error::Config(format!("VLM base_url '{url}' has no host")));
            }
            Some(r) if r.contains(['?', '#', ' ']) => {
                return Err(Error::Config(format!(
                    "VLM base_url '{url}' must be a plain server root (no query, fragment or space)"
                )));
            }
            Some(_) => {}
        }
        if self.model.trim().is_empty() {
            return Err(Error::Config("VLM model name is empty".into()));
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0 && self.timeout_s <= 86_400.0) {
            return Err(Error::Config(format!(
                "VLM timeout_s must be a positive number of seconds, got {}",
                self.timeout_s
            )));
        }
        if self.max_tokens == 0 {
            return Err(Error::Config("VLM max_tokens must be at least 1".into()));
        }
        if let Some(p) = &self.prompt
            && p.trim().is_empty()
        {
            return Err(Error::Config("VLM prompt override is empty".into()));
        }
        if let Some(v) = &self.api_key_env
            && v.trim().is_empty()
        {
            return Err(Error::Config("VLM api_key_env names no variable".into()));
        }
        if self.structured_outputs && self.protocol == VlmProtocol::Ollama {
            return Err(Error::Config(
                "VLM structured_outputs is a vLLM option of the openai protocol, not of ollama"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The per-attempt timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.timeout_s)
    }

    /// The URL requests are posted to: `{base_url}/v1/chat/completions` or `{base_url}/api/chat`.
    pub fn endpoint(&self) -> String {
        let base = self.base_url.trim().trim_end_matches('/');
        match self.protocol {
            VlmProtocol::OpenAi => {
                let base = base.strip_suffix("/v1").unwrap_or(base);
                format!("{base}/v1/chat/completions")
            }
            VlmProtocol::Ollama => format!("{base}/api/chat"),
        }
    }
}

/// The prompt shown with the image: skills numbered from 0, one `N: description` line each.
///
/// Without a template: an instruction, the list and "Answer with only the number of the skill
/// (0 to N-1), nothing else." With a template: `{last}` becomes N-1 and `{skills}` the list
/// (appended after the template when it has no `{skills}`). Line breaks inside a description
/// become spaces so the numbering stays unambiguous.
///
/// ```
/// let p = nestdex_select::build_prompt(None, &["grasp the bottle", "press the button"]);
/// assert!(p.contains("0: grasp the bottle\n1: press the button\n"));
/// assert!(p.contains("(0 to 1)"));
/// ```
pub fn build_prompt(template: Option<&str>, descriptions: &[&str]) -> String {
    let mut list = String::new();
    for (i, d) in descriptions.iter().enumerate() {
        let d: String = d
            .trim()
            .chars()
            .map(|c| if c == '\n' || c == '\r' { ' ' } else { c })
            .collect();
        list.push_str(&format!("{i}: {d}\n"));
    }
    let last = descriptions.len().saturating_sub(1).to_string();
    match template {
        None => format!(
            "This is the robot's wrist camera image. Which hand skill should run next? \
             The skills are numbered from 0:\n{list}\
             Answer with only the number of the skill (0 to {last}), nothing else."
        ),
        Some(t) => {
            let t = t.replace("{last}", &last);
            if t.contains("{skills}") {
                t.replace("{skills}", &list)
            } else {
                format!("{}\n{list}", t.trim_end())
            }
        }
    }
}

/// At most [`QUOTE_CHARS`] characters of `s`, marked when cut.
fn quote(s: &str) -> String {
    match s.char_indices().nth(QUOTE_CHARS) {
        None => s.to_string(),
        Some((i, _)) => format!("{}…", &s[..i]),
    }
}

/// Parses a model's answer strictly into one of `count` skills (numbered from 0).
///
/// Accepts decimal digits with surrounding white space, one trailing period and one pair of
/// surrounding quotes; anything else is an [`Error::State`] quoting the answer.
///
/// ```
/// use nestdex_core::SkillId;
/// use nestdex_select::parse_choice;
///
/// assert_eq!(parse_choice(" 1.\n", 3)?, SkillId(1));
/// assert_eq!(parse_choice("\"2\"", 3)?, SkillId(2));
/// assert!(parse_choice("I think 2", 3).is_err());
/// assert!(parse_choice("3", 3).is_err()); // out of range
/// # Ok::<(), nestdex_core::Error>(())
/// ```
pub fn parse_choice(answer: &str, count: usize) -> Result<SkillId> {
    fn strip_period(s: &str) -> &str {
        s.strip_suffix('.').unwrap_or(s).trim_end()
    }
    let mut s = strip_period(answer.trim());
    for q in ['"', '\'', '`'] {
        if s.len() >= 2 && s.starts_with(q) && s.ends_with(q) {
            s = strip_period(s[1..s.len() - 1].trim());
            break;
        }
    }
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(Error::State(format!(
            "answer {:?} is not a single skill number",
            quote(answer)
        )));
    }
    let range = || {
        if count == 0 {
            "no skill is listed".to_string()
        } else {
            format!("skills are numbered 0 to {}", count - 1)
        }
    };
    match s.parse::<usize>() {
        Ok(n) if n < count => Ok(SkillId(n)),
        _ => Err(Error::State(format!(
            "answer {:?} is out of range: {}",
            quote(answer),
            range()
        ))),
    }
}

/// Encodes an RGB8 image as a PNG file in memory.
pub fn encode_png_rgb(image: &ImageView<'_>) -> Result<Vec<u8>> {
    if image.width == 0 || image.height == 0 {
        return Err(Error::Shape {
            what: "image to encode as PNG".into(),
            expected: "a non-empty image".into(),
            got: format!("{}×{}", image.width, image.height),
        });
    }
    let (Ok(w), Ok(h)) = (u32::try_from(image.width), u32::try_from(image.height)) else {
        return Err(Error::Shape {
            what: "image to encode as PNG".into(),
            expected: "width and height below 2^32".into(),
            got: format!("{}×{}", image.width, image.height),
        });
    };
    if image.rgb.len() != image.width * image.height * 3 {
        return Err(Error::len_mismatch(
            "RGB image to encode as PNG",
            image.width * image.height * 3,
            image.rgb.len(),
        ));
    }
    let mut out = Vec::with_capacity(image.rgb.len() / 2 + 1024);
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc
        .write_header()
        .map_err(|e| Error::backend("encoding the image as PNG", e))?;
    writer
        .write_image_data(image.rgb)
        .map_err(|e| Error::backend("encoding the image as PNG", e))?;
    writer
        .finish()
        .map_err(|e| Error::backend("encoding the image as PNG", e))?;
    Ok(out)
}

/// The most pixels [`decode_png_rgb`] decodes (64 Mpx); larger headers are refused before
/// anything is allocated.
pub const MAX_PNG_PIXELS: u64 = 64 << 20;

/// Decodes a PNG file (any colour type and depth) into an [`RgbImage`], RGB8 row-major:
/// palettes are expanded, 16-bit samples reduced to 8, grey replicated, alpha dropped.
pub fn decode_png_rgb(bytes: &[u8]) -> Result<RgbImage> {
    let ctx = "decoding a PNG image";
    let mut dec = png::Decoder::new(Cursor::new(bytes));
    dec.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = dec.read_info().map_err(|e| Error::backend(ctx, e))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if u64::from(w) * u64::from(h) > MAX_PNG_PIXELS {
        return Err(Error::Insufficient(format!(
            "the PNG header says {w} × {h} pixels, more than the {MAX_PNG_PIXELS} this decoder accepts"
        )));
    }
    let size = reader.output_buffer_size().ok_or_else(|| {
        Error::Insufficient("the PNG image is too large to decode in memory".into())
    })?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::backend(ctx, e))?;
    buf.truncate(info.buffer_size());
    if info.bit_depth != png::BitDepth::Eight {
        return Err(Error::State(format!(
            "decoded PNG has {:?}-bit samples, expected 8",
            info.bit_depth
        )));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => {
            return Err(Error::State(
                "decoded PNG is still palette-indexed after expansion".into(),
            ));
        }
    };
    if rgb.len() != w * h * 3 {
        return Err(Error::len_mismatch(
            "decoded PNG pixels",
            w * h * 3,
            rgb.len(),
        ));
    }
    RgbImage::new(w, h, rgb)
}

/// Reads a PNG file into an [`RgbImage`] (see [`decode_png_rgb`]); errors name the path.
pub fn read_png_rgb(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::backend(format!("reading the PNG image {}", path.display()), e))?;
    decode_png_rgb(&bytes).map_err(|e| Error::State(format!("{}: {e}", path.display())))
}

#[cfg(feature = "vlm")]
pub use client::VlmSelector;

/// The HTTP client (the `vlm` feature: it pulls in ureq).
#[cfg(feature = "vlm")]
mod client {
    use super::*;
    use base64::Engine as _;
    use base64::engine::general_purpose::STANDARD as BASE64;
    use nestdex_core::SkillSelector;
    use serde_json::{Value, json};

    /// One failed attempt, and whether a pause should precede the next.
    struct Failure {
        text: String,
        transport: bool,
    }

    impl Failure {
        fn transport(text: String) -> Self {
            Failure {
                text,
                transport: true,
            }
        }
        fn answer(text: String) -> Self {
            Failure {
                text,
                transport: false,
            }
        }
    }

    /// A [`SkillSelector`] asking a vision-language model over HTTP (see the [module docs](super)).
    ///
    /// Blocking: one `select` may take up to `(1 + retries) · timeout_s`; wrap it in
    /// [`crate::BackgroundSelector`] for the control loop.
    pub struct VlmSelector {
        config: VlmConfig,
        endpoint: String,
        authorization: Option<String>,
        agent: ureq::Agent,
        attempts: u64,
    }

    impl fmt::Debug for VlmSelector {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            // The bearer token is never printed.
            f.debug_struct("VlmSelector")
                .field("protocol", &self.config.protocol)
                .field("endpoint", &self.endpoint)
                .field("model", &self.config.model)
                .field(
                    "authorization",
                    &self.authorization.as_ref().map(|_| "<set>"),
                )
                .field("attempts", &self.attempts)
                .finish()
        }
    }

    impl VlmSelector {
        /// Validates `config`, reads the API key from `api_key_env` (an error if the variable is
        /// unset or empty) and builds the HTTP agent with the configured timeout. An `https` URL
        /// needs the crate feature `tls`.
        pub fn new(config: VlmConfig) -> Result<Self> {
            config.validate()?;
            let endpoint = config.endpoint();
            if endpoint.to_ascii_lowercase().starts_with("https://") && !cfg!(feature = "tls") {
                return Err(Error::Config(format!(
                    "VLM endpoint {endpoint} is https, but nestdex-select was built without its `tls` feature"
                )));
            }
            let authorization = match &config.api_key_env {
                None => None,
                Some(var) => match std::env::var(var.trim()) {
                    Ok(v) if !v.trim().is_empty() => Some(format!("Bearer {}", v.trim())),
                    Ok(_) => {
                        return Err(Error::Config(format!(
                            "VLM api_key_env names the environment variable {var}, which is empty"
                        )));
                    }
                    Err(_) => {
                        return Err(Error::Config(format!(
                            "VLM api_key_env names the environment variable {var}, which is not set (or not unicode)"
                        )));
                    }
                },
            };
            let agent: ureq::Agent = ureq::Agent::config_builder()
                .timeout_global(Some(config.timeout()))
                .http_status_as_error(false)
                .build()
                .into();
            Ok(VlmSelector {
                config,
                endpoint,
                authorization,
                agent,
                attempts: 0,
            })
        }

        /// The configuration.
        pub fn config(&self) -> &VlmConfig {
            &self.config
        }

        /// The URL requests are posted to.
        pub fn endpoint(&self) -> &str {
            &self.endpoint
        }

        /// HTTP requests sent so far (every attempt, retries included).
        pub fn attempts(&self) -> u64 {
            self.attempts
        }

        /// The prompt this selector sends for `descriptions`.
        pub fn prompt(&self, descriptions: &[&str]) -> String {
            build_prompt(self.config.prompt.as_deref(), descriptions)
        }

        /// The JSON request body for a prompt, a base64 PNG and `count` skills.
        fn body(&self, prompt: &str, png_base64: &str, count: usize) -> Value {
            let c = &self.config;
            match c.protocol {
                VlmProtocol::OpenAi => {
                    let mut body = json!({
                        "model": c.model,
                        "temperature": 0,
                        "max_tokens": c.max_tokens,
                        "messages": [{
                            "role": "user",
                            "content": [
                                {"type": "text", "text": prompt},
                                {"type": "image_url",
                                 "image_url": {"url": format!("data:image/png;base64,{png_base64}")}},
                            ],
                        }],
                    });
                    if c.structured_outputs {
                        let choices: Vec<String> = (0..count).map(|i| i.to_string()).collect();
                        body["structured_outputs"] = json!({ "choice": choices });
                    }
                    body
                }
                VlmProtocol::Ollama => json!({
                    "model": c.model,
                    "stream": false,
                    "options": {"temperature": 0, "num_predict": c.max_tokens},
                    "messages": [{
                        "role": "user",
                        "content": prompt,
                        "images": [png_base64],
                    }],
                }),
            }
        }

        /// One HTTP exchange: the chosen skill, or why this attempt failed.
        fn attempt(&mut self, body: &[u8], count: usize) -> std::result::Result<SkillId, Failure> {
            self.attempts += 1;
            let mut req = self
                .agent
                .post(&self.endpoint)
                .header("Content-Type", "application/json")
                .header("Accept", "application/json");
            if let Some(a) = &self.authorization {
                req = req.header("Authorization", a);
            }
            let timeout_s = self.config.timeout_s;
            let describe = |e: ureq::Error| match e {
                ureq::Error::Timeout(t) => format!("timed out after {timeout_s} s ({t})"),
                other => other.to_string(),
            };
            let mut resp = req
                .send(body)
                .map_err(|e| Failure::transport(format!("request failed: {}", describe(e))))?;
            let status = resp.status().as_u16();
            let text = resp
                .body_mut()
                .with_config()
                .limit(MAX_RESPONSE_BYTES)
                .read_to_string()
                .map_err(|e| {
                    Failure::transport(format!(
                        "HTTP {status}, reading the response failed: {}",
                        describe(e)
                    ))
                })?;
            if !(200..300).contains(&status) {
                return Err(Failure::transport(format!(
                    "HTTP status {status}: {:?}",
                    quote(text.trim())
                )));
            }
            let v: Value = serde_json::from_str(&text).map_err(|e| {
                Failure::answer(format!(
                    "response is not JSON ({e}): {:?}",
                    quote(text.trim())
                ))
            })?;
            let (pointer, field) = match self.config.protocol {
                VlmProtocol::OpenAi => ("/choices/0/message/content", "choices[0].message.content"),
                VlmProtocol::Ollama => ("/message/content", "message.content"),
            };
            let Some(content) = v.pointer(pointer).and_then(Value::as_str) else {
                return Err(Failure::answer(format!(
                    "response has no text {field}: {:?}",
                    quote(text.trim())
                )));
            };
            parse_choice(content, count).map_err(|e| Failure::answer(e.to_string()))
        }
    }

    impl SkillSelector for VlmSelector {
        fn select(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
            if descriptions.is_empty() {
                return Err(Error::Insufficient(
                    "the VLM selector was given no skill descriptions to choose from".into(),
                ));
            }
            let png = encode_png_rgb(image)?;
            let prompt = self.prompt(descriptions);
            let body = self.body(&prompt, &BASE64.encode(&png), descriptions.len());
            let body = serde_json::to_vec(&body)
                .map_err(|e| Error::backend("serialising the VLM request", e))?;
            let total = self.config.retries as usize + 1;
            let mut failures = Vec::with_capacity(total);
            for i in 0..total {
                match self.attempt(&body, descriptions.len()) {
                    Ok(id) => return Ok(id),
                    Err(f) => {
                        let pause = f.transport && i + 1 < total;
                        failures.push(format!("attempt {}: {}", i + 1, f.text));
                        if pause {
                            std::thread::sleep(RETRY_PAUSE);
                        }
                    }
                }
            }
            Err(Error::backend(
                format!(
                    "VLM selector ({} protocol, {}, model '{}'): no usable answer after {total} attempt{}",
                    self.config.protocol,
                    self.endpoint,
                    self.config.model,
                    if total == 1 { "" } else { "s" }
                ),
                failures.join("; "),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsing_is_strict() {
        for (a, id) in [
            ("0", 0),
            ("2", 2),
            (" 2\n", 2),
            ("2.", 2),
            ("\"1\"", 1),
            ("'1'.", 1),
            ("`2`", 2),
            ("\"2.\"", 2),
            ("02", 2),
        ] {
            assert_eq!(parse_choice(a, 3).unwrap(), SkillId(id), "{a:?}");
        }
        for a in [
            "",
            " ",
            "I think 2",
            "2, then 1",
            "-1",
            "+1",
            "2.0",
            "1 2",
            "\"2",
            "two",
            "2..",
            "²",
            "\"\"",
        ] {
            let e = parse_choice(a, 3).unwrap_err().to_string();
            assert!(e.contains("not a single skill number"), "{a:?}: {e}");
        }
        let e = parse_choice("3", 3).unwrap_err().to_string();
        assert!(e.contains("out of range") && e.contains("0 to 2"), "{e}");
        let e = parse_choice("99999999999999999999999", 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("out of range"), "{e}");
        assert!(
            parse_choice("0", 0)
                .unwrap_err()
                .to_string()
                .contains("no skill")
        );
    }

    #[test]
    fn prompt_numbers_from_zero_and_fills_templates() {
        let p = build_prompt(None, &["grasp\nit", "press"]);
        assert!(p.contains("0: grasp it\n1: press\n"), "{p}");
        assert!(p.contains("(0 to 1)"));
        let p = build_prompt(Some("Pick:\n{skills}Max {last}."), &["a", "b", "c"]);
        assert_eq!(p, "Pick:\n0: a\n1: b\n2: c\nMax 2.");
        let p = build_prompt(Some("Pick one.\n"), &["a"]);
        assert_eq!(p, "Pick one.\n0: a\n");
        // A description mentioning a placeholder is left alone.
        let p = build_prompt(Some("{skills}"), &["say {last}"]);
        assert_eq!(p, "0: say {last}\n");
    }

    #[test]
    fn png_round_trips_and_decodes_other_colour_types() {
        let rgb: Vec<u8> = (0..5 * 3 * 3).map(|i| (i * 7 % 256) as u8).collect();
        let img = ImageView::new(5, 3, &rgb).unwrap();
        let png = encode_png_rgb(&img).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(
            decode_png_rgb(&png).unwrap(),
            RgbImage::new(5, 3, rgb.clone()).unwrap()
        );

        // A grey + alpha, 16-bit image comes back as replicated 8-bit RGB.
        let mut grey = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut grey, 2, 1);
            enc.set_color(png::ColorType::GrayscaleAlpha);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[0x12, 0x34, 0xff, 0xff, 0xab, 0xcd, 0x00, 0x00])
                .unwrap();
        }
        let decoded = decode_png_rgb(&grey).unwrap();
        assert_eq!((decoded.width, decoded.height), (2, 1));
        assert_eq!(decoded.rgb, [0x12, 0x12, 0x12, 0xab, 0xab, 0xab]);
        assert!(decode_png_rgb(b"not a png").is_err());
        let empty = ImageView::new(0, 0, &[]).unwrap();
        assert!(encode_png_rgb(&empty).is_err());
    }

    #[test]
    fn config_parses_defaults_and_rejects_bad_values() {
        let c: VlmConfig =
            serde_saphyr::from_str("base_url: http://127.0.0.1:8000/\nmodel: m\n").unwrap();
        assert_eq!(
            c,
            VlmConfig::new(VlmProtocol::OpenAi, "http://127.0.0.1:8000/", "m")
        );
        assert_eq!(c.timeout_s, 10.0);
        assert_eq!(c.retries, 2);
        assert_eq!(c.endpoint(), "http://127.0.0.1:8000/v1/chat/completions");
        let mut v1 = c.clone();
        v1.base_url = "http://h:1/v1".into();
        assert_eq!(v1.endpoint(), "http://h:1/v1/chat/completions");
        let o: VlmConfig = serde_json::from_str(
            r#"{"protocol":"ollama","base_url":"http://h:11434","model":"llava","timeout_s":0.5,"retries":0}"#,
        )
        .unwrap();
        assert_eq!(o.protocol, VlmProtocol::Ollama);
        assert_eq!(o.endpoint(), "http://h:11434/api/chat");
        assert_eq!(o.timeout(), Duration::from_millis(500));
        assert!(
            serde_json::from_str::<VlmConfig>(r#"{"base_url":"x","model":"m","tmeout":1}"#)
                .is_err()
        );
        assert!(
            serde_json::from_str::<VlmConfig>(r#"{"protocol":"grpc","base_url":"x","model":"m"}"#)
                .is_err()
        );

        let bad = |f: &dyn Fn(&mut VlmConfig), needle: &str| {
            let mut c = VlmConfig::new(VlmProtocol::OpenAi, "http://127.0.0.1:8000", "m");
            f(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(needle), "{needle}: {e}");
        };
        bad(
            &|c| c.base_url = "127.0.0.1:8000".into(),
            "must start with http",
        );
        bad(&|c| c.base_url = "http://".into(), "has no host");
        bad(
            &|c| c.base_url = "http://h/?x=1".into(),
            "plain server root",
        );
        bad(&|c| c.model = " ".into(), "model name is empty");
        bad(&|c| c.timeout_s = 0.0, "timeout_s");
        bad(&|c| c.timeout_s = f64::NAN, "timeout_s");
        bad(&|c| c.max_tokens = 0, "max_tokens");
        bad(&|c| c.prompt = Some("".into()), "prompt");
        // The API key is read when the client is built.
        #[cfg(feature = "vlm")]
        {
            let mut c = VlmConfig::new(VlmProtocol::OpenAi, "http://127.0.0.1:8000", "m");
            c.api_key_env = Some("NESTDEX_SELECT_SURELY_UNSET_VARIABLE".into());
            let e = VlmSelector::new(c).unwrap_err().to_string();
            assert!(
                e.contains("NESTDEX_SELECT_SURELY_UNSET_VARIABLE, which is not set"),
                "{e}"
            );
        }
        bad(
            &|c| {
                c.protocol = VlmProtocol::Ollama;
                c.structured_outputs = true;
            },
            "structured_outputs",
        );
        #[cfg(all(feature = "vlm", not(feature = "tls")))]
        {
            let c = VlmConfig::new(VlmProtocol::OpenAi, "https://vlm.example", "m");
            let e = VlmSelector::new(c).unwrap_err().to_string();
            assert!(e.contains("`tls` feature"), "{e}");
        }
        #[cfg(feature = "tls")]
        assert!(
            VlmSelector::new(VlmConfig::new(
                VlmProtocol::OpenAi,
                "https://vlm.example",
                "m"
            ))
            .is_ok()
        );
    }

    #[test]
    fn config_loads_from_beside_the_manifest() {
        let dir = std::env::temp_dir().join(format!("nestdex-select-vlm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let manifest = dir.join("skills.yml");
        let e = VlmConfig::from_manifest_dir(&manifest)
            .unwrap_err()
            .to_string();
        assert!(e.contains("vlm.json") && e.contains("vlm.yml"), "{e}");
        std::fs::write(
            dir.join("vlm.yaml"),
            "protocol: ollama\nbase_url: http://127.0.0.1:11434\nmodel: qwen2.5vl:3b\nretries: 1\n",
        )
        .unwrap();
        let c = VlmConfig::from_manifest_dir(&manifest).unwrap();
        assert_eq!((c.protocol, c.retries), (VlmProtocol::Ollama, 1));
        assert_eq!(c.model, "qwen2.5vl:3b");
        std::fs::write(
            dir.join("vlm.json"),
            r#"{"base_url":"ftp://x","model":"m"}"#,
        )
        .unwrap();
        let e = VlmConfig::from_manifest_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("vlm.json") && e.contains("ftp://x"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    #[cfg(feature = "vlm")]
    fn debug_hides_the_token() {
        // Setting a variable needs `unsafe` in edition 2024 (denied here), so read one that is
        // always set: cargo sets CARGO_PKG_NAME for the test run, PATH is the fallback.
        let var = if std::env::var("CARGO_PKG_NAME").is_ok() {
            "CARGO_PKG_NAME"
        } else {
            "PATH"
        };
        let token = std::env::var(var).unwrap();
        let mut c = VlmConfig::new(VlmProtocol::OpenAi, "http://127.0.0.1:1", "m");
        c.api_key_env = Some(var.into());
        let s = VlmSelector::new(c).unwrap();
        let d = format!("{s:?}");
        assert!(d.contains("<set>") && !d.contains(&token), "{d}");
        assert!(d.contains("http://127.0.0.1:1/v1/chat/completions"), "{d}");
    }
}
