//! DINOv3 vision transformers (patch 16) as Hugging Face `transformers` defines
//! `DINOv3ViTModel`, loading the checkpoints that library writes.
//!
//! * [`Dinov3Config`]: every hyper-parameter, read from the checkpoint's own `config.json`
//!   (unknown keys such as `architectures` or `out_features` are ignored; absent keys take the
//!   library's defaults). [`Dinov3Variant`] lists the published shapes for random-weight
//!   benchmarks — a real checkpoint's `config.json` always wins.
//! * [`Dinov3Vit`]: the network, inference only. `embeddings.patch_embeddings` (a 16 × 16
//!   stride-16 convolution, computed as patchify + one matrix product) → `[CLS, registers…,
//!   patches…]` → `num_hidden_layers` pre-norm blocks (`norm1` → attention with 2-D rotary
//!   position embeddings on the patch tokens only → `layer_scale1` → residual; `norm2` → plain
//!   or gated MLP → `layer_scale2` → residual) → the final `norm`. Rotary embeddings: patch
//!   centres normalised to [−1, 1] per axis, `head_dim / 4` frequencies `rope_theta^(−4k /
//!   head_dim)` per axis, angles `2π · coordinate · frequency`, y frequencies then x, applied in
//!   the rotate-half layout. `pos_embed_shift`, `pos_embed_jitter` and `pos_embed_rescale` are
//!   training-time augmentations and do not exist at inference.
//! * [`Dinov3Encoder`]: preprocessing ([`Preprocess`], 256 × 256 by default) + the network, as a
//!   [`nestdex_core::ImageEncoder`] whose tokens are chosen by [`TokenSelection`].
//!
//! Fused candle ops do the work: `layer_norm`, `rope`, `softmax_last_dim`, one matrix product
//! for q, k and v together, and (gated MLP) one for gate and up. At load time the attention
//! scale `head_dim^−½` is folded into the query projection and each layer scale into the
//! projection before it (`o_proj`, `down_proj`); these are exact up to float rounding.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use candle_core::{D, DType, Device, Tensor};
use nestdex_core::{Error, ImageEncoder, ImageView, Result, Tokens};
use serde::{Deserialize, Serialize};

use crate::cache::CacheableEncoder;
use crate::hash::fnv1a64;
use crate::preprocess::Preprocess;

/// The `model_type` of DINOv3 ViT checkpoints.
pub const MODEL_TYPE: &str = "dinov3_vit";
/// The configuration file of a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";
/// The weights file of a single-file checkpoint.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The index of a sharded checkpoint (`weight_map`: tensor name → shard file).
pub const WEIGHTS_INDEX_FILE: &str = "model.safetensors.index.json";

fn candle<T>(r: candle_core::Result<T>, context: impl FnOnce() -> String) -> Result<T> {
    r.map_err(|e| Error::backend(context(), e))
}

/// A compute dtype by name: `f32`, `f16` or `bf16` (f16/bf16 are meant for CUDA; the CPU runs
/// them, slowly).
pub fn parse_dtype(name: &str) -> Result<DType> {
    match name {
        "f32" => Ok(DType::F32),
        "f16" => Ok(DType::F16),
        "bf16" => Ok(DType::BF16),
        other => Err(Error::Config(format!(
            "unknown dtype '{other}' (f32, f16 or bf16)"
        ))),
    }
}

/// An image or patch extent: one number (square) or `[height, width]`, as `config.json`
/// writes `image_size` and `patch_size`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Extent {
    /// Height = width.
    Square(usize),
    /// `[height, width]`.
    HeightWidth([usize; 2]),
}

impl Extent {
    /// (height, width).
    pub fn hw(self) -> (usize, usize) {
        match self {
            Extent::Square(s) => (s, s),
            Extent::HeightWidth([h, w]) => (h, w),
        }
    }
}

/// The hyper-parameters of a `DINOv3ViTModel`, field for field as `transformers` names them in
/// `config.json`. Defaults are the library's (ViT-S/16 without registers).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Dinov3Config {
    /// `"dinov3_vit"` in a checkpoint (checked when present).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_type: Option<String>,
    /// Token width D.
    pub hidden_size: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Number of transformer blocks.
    pub num_hidden_layers: usize,
    /// Attention heads (D / heads = head_dim, a multiple of 4 for the 2-D rotary embedding).
    pub num_attention_heads: usize,
    /// MLP activation: `gelu` (erf), `gelu_pytorch_tanh` / `gelu_new` / `gelu_fast` (tanh
    /// approximation), `silu` / `swish`, `relu`.
    pub hidden_act: String,
    /// Epsilon of every layer norm.
    pub layer_norm_eps: f64,
    /// Base period of the rotary embeddings.
    pub rope_theta: f64,
    /// Training image size (informative: the network takes any multiple of the patch size).
    pub image_size: Extent,
    /// Patch size.
    pub patch_size: Extent,
    /// Input channels (3).
    pub num_channels: usize,
    /// Bias on the query projection.
    pub query_bias: bool,
    /// Bias on the key projection (false in the published checkpoints).
    pub key_bias: bool,
    /// Bias on the value projection.
    pub value_bias: bool,
    /// Bias on the attention output projection.
    pub proj_bias: bool,
    /// Biases on the MLP projections.
    pub mlp_bias: bool,
    /// Initial layer-scale value (used only by [`Dinov3Vit::random_weights`]).
    pub layerscale_value: f64,
    /// Gated MLP `down(act(gate(x)) · up(x))` instead of `down(act(up(x)))`.
    pub use_gated_mlp: bool,
    /// Register tokens between CLS and the patches.
    pub num_register_tokens: usize,
}

impl Default for Dinov3Config {
    fn default() -> Self {
        Dinov3Config {
            model_type: None,
            hidden_size: 384,
            intermediate_size: 1536,
            num_hidden_layers: 12,
            num_attention_heads: 6,
            hidden_act: "gelu".into(),
            layer_norm_eps: 1e-5,
            rope_theta: 100.0,
            image_size: Extent::Square(224),
            patch_size: Extent::Square(16),
            num_channels: 3,
            query_bias: true,
            key_bias: false,
            value_bias: true,
            proj_bias: true,
            mlp_bias: true,
            layerscale_value: 1.0,
            use_gated_mlp: false,
            num_register_tokens: 0,
        }
    }
}

/// MLP activations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Activation {
    Gelu,
    GeluTanh,
    Silu,
    Relu,
}

impl Activation {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "gelu" => Activation::Gelu,
            "gelu_pytorch_tanh" | "gelu_new" | "gelu_fast" => Activation::GeluTanh,
            "silu" | "swish" => Activation::Silu,
            "relu" => Activation::Relu,
            _ => return None,
        })
    }

    fn apply(self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Activation::Gelu => x.gelu_erf(),
            Activation::GeluTanh => x.gelu(),
            Activation::Silu => x.silu(),
            Activation::Relu => x.relu(),
        }
    }
}

impl Dinov3Config {
    /// Parses `config.json` text and validates it.
    pub fn from_json(text: &str) -> Result<Self> {
        let cfg: Dinov3Config = serde_json::from_str(text)
            .map_err(|e| Error::Config(format!("DINOv3 config.json: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a checkpoint's `config.json`; errors name the file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::backend(format!("{}: reading", path.display()), e))?;
        let cfg: Dinov3Config = serde_json::from_str(&text)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        cfg.validate()
            .map_err(|e| Error::Config(format!("{}: {}", path.display(), strip_config(&e))))?;
        Ok(cfg)
    }

    /// Head width D / heads.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads.max(1)
    }

    /// Patch (height, width).
    pub fn patch_hw(&self) -> (usize, usize) {
        self.patch_size.hw()
    }

    /// Tokens before the patches: CLS + registers.
    pub fn prefix_tokens(&self) -> usize {
        1 + self.num_register_tokens
    }

    /// Checks that the network can be built: positive sizes, heads dividing the width, a head
    /// width divisible by 4, a known activation, positive eps and theta, the right
    /// `model_type`. Errors name the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, why: String| Err(Error::Config(format!("{field}: {why}")));
        if let Some(t) = &self.model_type
            && t != MODEL_TYPE
        {
            return bad(
                "model_type",
                format!("'{t}' is not a DINOv3 ViT ('{MODEL_TYPE}')"),
            );
        }
        // Upper bounds far above every published variant (ViT-7B: 4096 wide, 40 blocks), so
        // that an absurd value is refused before anything is allocated for it.
        for (field, v, max) in [
            ("hidden_size", self.hidden_size, 1 << 14),
            ("intermediate_size", self.intermediate_size, 1 << 16),
            ("num_hidden_layers", self.num_hidden_layers, 1 << 10),
            ("num_attention_heads", self.num_attention_heads, 1 << 10),
            ("num_channels", self.num_channels, 64),
        ] {
            if v == 0 {
                return bad(field, "must be positive".into());
            }
            if v > max {
                return bad(
                    field,
                    format!("{v} is beyond any DINOv3 model (at most {max})"),
                );
            }
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return bad(
                "num_attention_heads",
                format!(
                    "{} heads do not divide hidden_size {}",
                    self.num_attention_heads, self.hidden_size
                ),
            );
        }
        if !self.head_dim().is_multiple_of(4) {
            return bad(
                "num_attention_heads",
                format!(
                    "head width {} is not a multiple of 4 (the 2-D rotary embedding needs it)",
                    self.head_dim()
                ),
            );
        }
        let (ph, pw) = self.patch_hw();
        if ph == 0 || pw == 0 {
            return bad("patch_size", format!("{ph}×{pw} must be positive"));
        }
        if Activation::parse(&self.hidden_act).is_none() {
            return bad(
                "hidden_act",
                format!(
                    "'{}' is not supported (gelu, gelu_pytorch_tanh, gelu_new, gelu_fast, silu, swish, relu)",
                    self.hidden_act
                ),
            );
        }
        if !(self.layer_norm_eps.is_finite() && self.layer_norm_eps > 0.0) {
            return bad(
                "layer_norm_eps",
                format!("{} must be positive", self.layer_norm_eps),
            );
        }
        if !(self.rope_theta.is_finite() && self.rope_theta > 0.0) {
            return bad(
                "rope_theta",
                format!("{} must be positive", self.rope_theta),
            );
        }
        Ok(())
    }

    /// FNV-1a 64 of this configuration's canonical JSON (field order of this struct).
    pub fn fingerprint(&self) -> u64 {
        let text = serde_json::to_string(self).unwrap_or_default();
        fnv1a64(text.as_bytes())
    }

    /// Parameter count of the network.
    pub fn parameter_count(&self) -> usize {
        let d = self.hidden_size;
        let i = self.intermediate_size;
        let (ph, pw) = self.patch_hw();
        let b = |on: bool, n: usize| if on { n } else { 0 };
        let attn = 4 * d * d
            + b(self.query_bias, d)
            + b(self.key_bias, d)
            + b(self.value_bias, d)
            + b(self.proj_bias, d);
        let mlp = if self.use_gated_mlp {
            3 * d * i + b(self.mlp_bias, 2 * i + d)
        } else {
            2 * d * i + b(self.mlp_bias, i + d)
        };
        let block = attn + mlp + 6 * d;
        let embed = d * self.num_channels * ph * pw + d + d * (2 + self.num_register_tokens);
        embed + self.num_hidden_layers * block + 2 * d
    }
}

fn strip_config(e: &Error) -> String {
    match e {
        Error::Config(m) => m.clone(),
        other => other.to_string(),
    }
}

/// The published DINOv3 ViT shapes (patch 16, 4 registers, LVD-1689M pre-training), for
/// random-weight benchmarks and documentation. A downloaded checkpoint's `config.json` always
/// rules; these are not used when loading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dinov3Variant {
    /// ViT-S/16: D 384, 12 blocks, 6 heads, MLP 1536 (GELU), 21 M parameters.
    VitS16,
    /// ViT-S+/16: D 384, 12 blocks, 6 heads, gated MLP 1536 (SiLU), 29 M.
    VitSPlus16,
    /// ViT-B/16: D 768, 12 blocks, 12 heads, MLP 3072 (GELU), 86 M.
    VitB16,
    /// ViT-L/16: D 1024, 24 blocks, 16 heads, MLP 4096 (GELU), 0.3 B.
    VitL16,
    /// ViT-H+/16: D 1280, 32 blocks, 20 heads, gated MLP 5120 (SiLU), 0.84 B.
    VitHPlus16,
    /// ViT-7B/16: D 4096, 40 blocks, 32 heads, gated MLP 8192 (SiLU), no q/v biases, 6.7 B.
    Vit7B16,
}

impl Dinov3Variant {
    /// Every variant, smallest first.
    pub const ALL: [Dinov3Variant; 6] = [
        Dinov3Variant::VitS16,
        Dinov3Variant::VitSPlus16,
        Dinov3Variant::VitB16,
        Dinov3Variant::VitL16,
        Dinov3Variant::VitHPlus16,
        Dinov3Variant::Vit7B16,
    ];

    /// The paper's name ("ViT-S/16", …).
    pub fn name(self) -> &'static str {
        match self {
            Dinov3Variant::VitS16 => "ViT-S/16",
            Dinov3Variant::VitSPlus16 => "ViT-S+/16",
            Dinov3Variant::VitB16 => "ViT-B/16",
            Dinov3Variant::VitL16 => "ViT-L/16",
            Dinov3Variant::VitHPlus16 => "ViT-H+/16",
            Dinov3Variant::Vit7B16 => "ViT-7B/16",
        }
    }

    /// The Hugging Face repository of the LVD-1689M checkpoint.
    pub fn hub_id(self) -> &'static str {
        match self {
            Dinov3Variant::VitS16 => "facebook/dinov3-vits16-pretrain-lvd1689m",
            Dinov3Variant::VitSPlus16 => "facebook/dinov3-vits16plus-pretrain-lvd1689m",
            Dinov3Variant::VitB16 => "facebook/dinov3-vitb16-pretrain-lvd1689m",
            Dinov3Variant::VitL16 => "facebook/dinov3-vitl16-pretrain-lvd1689m",
            Dinov3Variant::VitHPlus16 => "facebook/dinov3-vith16plus-pretrain-lvd1689m",
            Dinov3Variant::Vit7B16 => "facebook/dinov3-vit7b16-pretrain-lvd1689m",
        }
    }

    /// The configuration of this shape.
    pub fn config(self) -> Dinov3Config {
        let (d, i, l, h, gated) = match self {
            Dinov3Variant::VitS16 => (384, 1536, 12, 6, false),
            Dinov3Variant::VitSPlus16 => (384, 1536, 12, 6, true),
            Dinov3Variant::VitB16 => (768, 3072, 12, 12, false),
            Dinov3Variant::VitL16 => (1024, 4096, 24, 16, false),
            Dinov3Variant::VitHPlus16 => (1280, 5120, 32, 20, true),
            Dinov3Variant::Vit7B16 => (4096, 8192, 40, 32, true),
        };
        let big = self == Dinov3Variant::Vit7B16;
        Dinov3Config {
            model_type: Some(MODEL_TYPE.into()),
            hidden_size: d,
            intermediate_size: i,
            num_hidden_layers: l,
            num_attention_heads: h,
            hidden_act: if gated { "silu" } else { "gelu" }.into(),
            use_gated_mlp: gated,
            num_register_tokens: 4,
            query_bias: !big,
            value_bias: !big,
            ..Dinov3Config::default()
        }
    }
}

/// Where the tensors come from while building a [`Dinov3Vit`].
trait WeightSource {
    /// Shape and whether the dtype is a float type, or `None` when absent.
    fn info(&self, name: &str) -> Option<(Vec<usize>, String)>;
    /// Loads one tensor as f32 on `device`.
    fn load(&self, name: &str, device: &Device) -> candle_core::Result<Tensor>;
    /// Every tensor name.
    fn names(&self) -> Vec<String>;
    /// The file (or label) holding `name`, for error messages.
    fn origin(&self, name: &str) -> String;
}

struct MapSource<'a> {
    tensors: &'a HashMap<String, Tensor>,
    label: &'a str,
}

impl WeightSource for MapSource<'_> {
    fn info(&self, name: &str) -> Option<(Vec<usize>, String)> {
        self.tensors
            .get(name)
            .map(|t| (t.dims().to_vec(), format!("{:?}", t.dtype())))
    }
    fn load(&self, name: &str, device: &Device) -> candle_core::Result<Tensor> {
        self.tensors[name].to_device(device)?.to_dtype(DType::F32)
    }
    fn names(&self) -> Vec<String> {
        self.tensors.keys().cloned().collect()
    }
    fn origin(&self, _: &str) -> String {
        self.label.to_string()
    }
}

struct FileSource<'a> {
    files: Vec<(PathBuf, safetensors::SafeTensors<'a>)>,
    /// The memory map behind each file's views.
    maps: Vec<&'a memmap2::Mmap>,
    index: HashMap<String, usize>,
}

impl WeightSource for FileSource<'_> {
    fn info(&self, name: &str) -> Option<(Vec<usize>, String)> {
        let f = *self.index.get(name)?;
        let view = self.files[f].1.tensor(name).ok()?;
        Some((view.shape().to_vec(), format!("{:?}", view.dtype())))
    }
    fn load(&self, name: &str, device: &Device) -> candle_core::Result<Tensor> {
        use candle_core::safetensors::Load;
        let f = self.index[name];
        let view = self.files[f]
            .1
            .tensor(name)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let tensor = view.load(device)?.to_dtype(DType::F32)?;
        release(self.maps[f], view.data());
        Ok(tensor)
    }
    fn names(&self) -> Vec<String> {
        self.index.keys().cloned().collect()
    }
    fn origin(&self, name: &str) -> String {
        match self.index.get(name) {
            Some(&f) => self.files[f].0.display().to_string(),
            None => self
                .files
                .iter()
                .map(|(p, _)| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        }
    }
}

/// Takes tensors from a source by name, checking presence, dtype and shape, and remembering
/// which were used.
struct Taker<'s> {
    src: &'s dyn WeightSource,
    device: Device,
    used: HashSet<String>,
}

impl Taker<'_> {
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let Some((got, dtype)) = self.src.info(name) else {
            return Err(Error::backend(
                self.src.origin(name),
                format!("missing tensor '{name}' (expected shape {shape:?})"),
            ));
        };
        if !matches!(dtype.as_str(), "F32" | "F16" | "BF16" | "F64") {
            return Err(Error::backend(
                self.src.origin(name),
                format!("tensor '{name}' has dtype {dtype}, expected a float type"),
            ));
        }
        if got != shape {
            return Err(Error::Shape {
                what: format!("{}: tensor '{name}'", self.src.origin(name)),
                expected: format!("shape {shape:?}"),
                got: format!("{got:?}"),
            });
        }
        self.used.insert(name.to_string());
        let t = candle(self.src.load(name, &self.device), || {
            format!("{}: loading tensor '{name}'", self.src.origin(name))
        })?;
        // NaN or ±inf anywhere makes 0 · t non-finite in its sum.
        let probe = candle((&t * 0.0).and_then(|z| z.sum_all()), || {
            format!("checking tensor '{name}'")
        })?;
        let probe = candle(probe.to_scalar::<f32>(), || {
            format!("checking tensor '{name}'")
        })?;
        if !probe.is_finite() {
            return Err(Error::backend(
                self.src.origin(name),
                format!("tensor '{name}' holds NaN or infinite values"),
            ));
        }
        Ok(t)
    }

    fn take_if(&mut self, on: bool, name: &str, shape: &[usize]) -> Result<Option<Tensor>> {
        if on {
            self.take(name, shape).map(Some)
        } else {
            Ok(None)
        }
    }
}

/// One block's weights after load-time folding.
#[derive(Clone, Debug)]
struct Block {
    norm1: (Tensor, Tensor),
    /// `[3D, D]`: q (scaled by head_dim^−½), k, v.
    qkv_w: Tensor,
    qkv_b: Option<Tensor>,
    /// Output projection with `layer_scale1` folded in.
    o_w: Tensor,
    o_b: Option<Tensor>,
    norm2: (Tensor, Tensor),
    mlp: Mlp,
}

#[derive(Clone, Debug)]
enum Mlp {
    Plain {
        up_w: Tensor,
        up_b: Option<Tensor>,
        down_w: Tensor,
        down_b: Option<Tensor>,
    },
    Gated {
        /// `[2I, D]`: gate then up.
        gate_up_w: Tensor,
        gate_up_b: Option<Tensor>,
        down_w: Tensor,
        down_b: Option<Tensor>,
    },
}

/// `x [N, in] · wᵀ + b`.
fn linear(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> candle_core::Result<Tensor> {
    let y = x.matmul(&w.t()?)?;
    match b {
        Some(b) => y.broadcast_add(b),
        None => Ok(y),
    }
}

/// The network's output for a batch, after the final norm.
#[derive(Clone, Debug)]
pub struct Dinov3Output {
    /// `last_hidden_state` `[B, 1 + R + N, D]`: CLS, the R registers, the N patches (row-major
    /// over the patch grid).
    pub hidden: Tensor,
    /// CLS tokens `[B, D]` (`pooler_output`).
    pub cls: Tensor,
    /// Register tokens `[B, R, D]`.
    pub registers: Tensor,
    /// Patch tokens `[B, N, D]`.
    pub patches: Tensor,
    /// The patch grid (rows, columns); N = rows · columns.
    pub grid: (usize, usize),
}

/// What `nestdex embed` prints for one image: token count and width, the CLS token and the
/// means of the register and patch tokens (serialised as exactly these four keys).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dinov3Summary {
    /// `[1 + R + N, D]`.
    pub tokens: [usize; 2],
    /// The CLS token.
    pub cls: Vec<f32>,
    /// Mean of the register tokens (empty without registers).
    pub registers_mean: Vec<f32>,
    /// Mean of the patch tokens.
    pub patch_mean: Vec<f32>,
    /// Register count.
    #[serde(skip)]
    pub registers: usize,
    /// Patch grid (rows, columns).
    #[serde(skip)]
    pub grid: (usize, usize),
}

fn norm(v: &[f32]) -> f64 {
    v.iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>()
        .sqrt()
}

fn head(v: &[f32]) -> String {
    let shown: Vec<String> = v.iter().take(4).map(|x| format!("{x:.4}")).collect();
    if v.len() > 4 {
        format!("[{}, …]", shown.join(", "))
    } else {
        format!("[{}]", shown.join(", "))
    }
}

impl fmt::Display for Dinov3Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [n, d] = self.tokens;
        writeln!(
            f,
            "tokens: {n} × {d} (1 CLS, {} registers, {} patches on a {}×{} grid)",
            self.registers,
            self.grid.0 * self.grid.1,
            self.grid.0,
            self.grid.1
        )?;
        writeln!(
            f,
            "cls:            |x| {:.4}  {}",
            norm(&self.cls),
            head(&self.cls)
        )?;
        if self.registers > 0 {
            writeln!(
                f,
                "registers mean: |x| {:.4}  {}",
                norm(&self.registers_mean),
                head(&self.registers_mean)
            )?;
        }
        write!(
            f,
            "patch mean:     |x| {:.4}  {}",
            norm(&self.patch_mean),
            head(&self.patch_mean)
        )
    }
}

impl Dinov3Output {
    /// Batch size.
    pub fn batch(&self) -> usize {
        self.hidden.dims()[0]
    }

    /// The summary of batch element `index`.
    pub fn summary(&self, index: usize) -> Result<Dinov3Summary> {
        let run = || -> candle_core::Result<Dinov3Summary> {
            let (_, n, d) = self.hidden.dims3()?;
            let r = self.registers.dims()[1];
            let cls = self.cls.get(index)?.to_dtype(DType::F32)?.to_vec1()?;
            let registers_mean = if r > 0 {
                self.registers
                    .get(index)?
                    .to_dtype(DType::F32)?
                    .mean(0)?
                    .to_vec1()?
            } else {
                Vec::new()
            };
            let patch_mean = self
                .patches
                .get(index)?
                .to_dtype(DType::F32)?
                .mean(0)?
                .to_vec1()?;
            Ok(Dinov3Summary {
                tokens: [n, d],
                cls,
                registers_mean,
                patch_mean,
                registers: r,
                grid: self.grid,
            })
        };
        candle(run(), || format!("DINOv3 summary of batch element {index}"))
    }
}

/// A DINOv3 ViT for inference, on one device in one dtype (f32 on the CPU; f16 or bf16 on CUDA
/// with the `cuda` feature; any float dtype works on either).
#[derive(Clone, Debug)]
pub struct Dinov3Vit {
    config: Dinov3Config,
    act: Activation,
    device: Device,
    dtype: DType,
    weights_id: String,
    unused: Vec<String>,
    cls_token: Tensor,
    register_tokens: Option<Tensor>,
    /// `[D, C · ph · pw]`.
    patch_w: Tensor,
    patch_b: Tensor,
    blocks: Vec<Block>,
    norm: (Tensor, Tensor),
}

impl Dinov3Vit {
    /// Loads a checkpoint directory as `save_pretrained` writes it: `config.json` and
    /// `model.safetensors` (or a sharded `model.safetensors.index.json` and its shards).
    /// Tensors may be stored in f32, f16, bf16 or f64 and are converted to `dtype`. Block
    /// tensors are found under `layer.N.…` (the published checkpoints) or `model.layer.N.…`
    /// (a `transformers` 5 state dict). A missing or mis-shaped tensor is an error naming it,
    /// the file and the shape expected. The weights' identity is the SHA-256 of each weight
    /// file, the digest the Hugging Face Hub shows for it (see [`weights_id`](Self::weights_id)).
    /// The files are memory-mapped, not read: loading needs little more memory than the model.
    pub fn load(dir: impl AsRef<Path>, device: &Device, dtype: DType) -> Result<Self> {
        let dir = dir.as_ref();
        let config = Dinov3Config::from_file(dir.join(CONFIG_FILE))?;
        let files = weight_files(dir)?;
        let mut buffers = Vec::with_capacity(files.len());
        let mut digests = Vec::with_capacity(files.len());
        for path in &files {
            digests.push(sha256_file(path)?);
            buffers.push((path.clone(), map_file(path)?));
        }
        let mut parsed = Vec::with_capacity(buffers.len());
        let mut index = HashMap::new();
        for (i, (path, bytes)) in buffers.iter().enumerate() {
            let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| {
                Error::backend(
                    path.display().to_string(),
                    format!("not a valid safetensors file: {e}"),
                )
            })?;
            for name in st.names() {
                index.insert(name.to_string(), i);
            }
            parsed.push((path.clone(), st));
        }
        let src = FileSource {
            files: parsed,
            maps: buffers.iter().map(|(_, m)| m).collect(),
            index,
        };
        let weights_id = format!("sha256:{}", digests.join(","));
        Self::build(config, &src, device, dtype, weights_id)
    }

    /// Builds the network from named tensors (the names `transformers` writes), e.g. from
    /// [`random_weights`](Self::random_weights); `label` names the source in errors and is the
    /// weights' identity.
    pub fn from_tensors(
        config: Dinov3Config,
        tensors: &HashMap<String, Tensor>,
        label: &str,
        device: &Device,
        dtype: DType,
    ) -> Result<Self> {
        config.validate()?;
        let src = MapSource { tensors, label };
        Self::build(config, &src, device, dtype, label.to_string())
    }

    /// A network of `config`'s shape with seeded random weights
    /// ([`random_weights`](Self::random_weights)), for benchmarks and tests; its weights
    /// identity is `random:seed=N`.
    pub fn random(config: Dinov3Config, seed: u64, device: &Device, dtype: DType) -> Result<Self> {
        let tensors = Self::random_weights(&config, seed)?;
        Self::from_tensors(
            config,
            &tensors,
            &format!("random:seed={seed}"),
            device,
            dtype,
        )
    }

    /// Seeded random tensors (CPU, f32) under the names `transformers` writes, for every
    /// parameter of `config`: projection and patch weights N(0, 1/fan_in), biases N(0, 0.02²),
    /// norm weights 1 and biases 0, layer scales `layerscale_value`, CLS and register tokens
    /// N(0, 1). Each tensor's stream is seeded by (seed, name), so the values do not depend on
    /// creation order.
    pub fn random_weights(config: &Dinov3Config, seed: u64) -> Result<HashMap<String, Tensor>> {
        config.validate()?;
        let mut out = HashMap::new();
        for (name, shape) in tensor_shapes(config, "layer.") {
            let n: usize = shape.iter().product();
            let mut rng = nestdex_nn::SplitMix64::new(seed ^ fnv1a64(name.as_bytes()));
            let values: Vec<f32> = if name.ends_with("lambda1") {
                vec![config.layerscale_value as f32; n]
            } else if name.contains("norm") {
                let v = if name.ends_with("weight") { 1.0 } else { 0.0 };
                vec![v; n]
            } else if name.ends_with("_token") || name.ends_with("_tokens") {
                (0..n).map(|_| rng.normal() as f32).collect()
            } else if name.ends_with("bias") {
                (0..n).map(|_| (0.02 * rng.normal()) as f32).collect()
            } else {
                let fan_in: usize = shape[1..].iter().product();
                let std = 1.0 / (fan_in.max(1) as f64).sqrt();
                (0..n).map(|_| (std * rng.normal()) as f32).collect()
            };
            let t = candle(Tensor::from_vec(values, shape, &Device::Cpu), || {
                format!("random tensor '{name}'")
            })?;
            out.insert(name, t);
        }
        Ok(out)
    }

    fn build(
        config: Dinov3Config,
        src: &dyn WeightSource,
        device: &Device,
        dtype: DType,
        weights_id: String,
    ) -> Result<Self> {
        if !dtype.is_float() {
            return Err(Error::Config(format!(
                "DINOv3 dtype {dtype:?} is not a float type"
            )));
        }
        let act = Activation::parse(&config.hidden_act).expect("validated");
        let layer = if src.info("model.layer.0.norm1.weight").is_some()
            && src.info("layer.0.norm1.weight").is_none()
        {
            "model.layer."
        } else {
            "layer."
        };
        check_against_weights(&config, src, layer)?;
        let mut tk = Taker {
            src,
            device: device.clone(),
            used: HashSet::new(),
        };
        let d = config.hidden_size;
        let inter = config.intermediate_size;
        let r = config.num_register_tokens;
        let c = config.num_channels;
        let (ph, pw) = config.patch_hw();
        let cast = |t: Tensor, name: &str| {
            candle(t.to_dtype(dtype), || {
                format!("converting '{name}' to {dtype:?}")
            })
        };
        let fold =
            |r: candle_core::Result<Tensor>, name: &str| candle(r, || format!("folding '{name}'"));

        let cls_token = tk.take("embeddings.cls_token", &[1, 1, d])?;
        let register_tokens = if r > 0 {
            Some(tk.take("embeddings.register_tokens", &[1, r, d])?)
        } else {
            if src.info("embeddings.register_tokens").is_some() {
                tk.used.insert("embeddings.register_tokens".into());
            }
            None
        };
        let pw_name = "embeddings.patch_embeddings.weight";
        let patch_w = tk.take(pw_name, &[d, c, ph, pw])?;
        let patch_w = fold(patch_w.reshape((d, c * ph * pw)), pw_name)?;
        let patch_b = tk.take("embeddings.patch_embeddings.bias", &[d])?;

        let scale = 1.0 / (config.head_dim() as f64).sqrt();
        let mut blocks = Vec::with_capacity(config.num_hidden_layers);
        for i in 0..config.num_hidden_layers {
            let p = |s: &str| format!("{layer}{i}.{s}");
            let ln = |s: &str, tk: &mut Taker| -> Result<(Tensor, Tensor)> {
                let w = tk.take(&p(&format!("{s}.weight")), &[d])?;
                let b = tk.take(&p(&format!("{s}.bias")), &[d])?;
                Ok((cast(w, s)?, cast(b, s)?))
            };
            let norm1 = ln("norm1", &mut tk)?;
            let norm2 = ln("norm2", &mut tk)?;
            let q_w = tk.take(&p("attention.q_proj.weight"), &[d, d])?;
            let k_w = tk.take(&p("attention.k_proj.weight"), &[d, d])?;
            let v_w = tk.take(&p("attention.v_proj.weight"), &[d, d])?;
            let o_w = tk.take(&p("attention.o_proj.weight"), &[d, d])?;
            let q_b = tk.take_if(config.query_bias, &p("attention.q_proj.bias"), &[d])?;
            let k_b = tk.take_if(config.key_bias, &p("attention.k_proj.bias"), &[d])?;
            let v_b = tk.take_if(config.value_bias, &p("attention.v_proj.bias"), &[d])?;
            let o_b = tk.take_if(config.proj_bias, &p("attention.o_proj.bias"), &[d])?;
            let ls1 = tk.take(&p("layer_scale1.lambda1"), &[d])?;
            let ls2 = tk.take(&p("layer_scale2.lambda1"), &[d])?;

            let name = p("attention");
            let qkv_w = fold((|| Tensor::cat(&[(q_w * scale)?, k_w, v_w], 0))(), &name)?;
            let qkv_b = if q_b.is_some() || k_b.is_some() || v_b.is_some() {
                let zeros = || Tensor::zeros(d, DType::F32, device);
                let parts = (|| {
                    let q = match q_b {
                        Some(b) => (b * scale)?,
                        None => zeros()?,
                    };
                    let k = match k_b {
                        Some(b) => b,
                        None => zeros()?,
                    };
                    let v = match v_b {
                        Some(b) => b,
                        None => zeros()?,
                    };
                    Tensor::cat(&[q, k, v], 0)
                })();
                Some(cast(fold(parts, &name)?, &name)?)
            } else {
                None
            };
            let o_w = fold(
                o_w.broadcast_mul(
                    &ls1.unsqueeze(1)
                        .map_err(|e| Error::backend("layer scale", e))?,
                ),
                &name,
            )?;
            let o_b = match o_b {
                Some(b) => Some(cast(fold(b * &ls1, &name)?, &name)?),
                None => None,
            };

            let mlp_name = p("mlp");
            let ls2_col = fold(ls2.unsqueeze(1), &mlp_name)?;
            let down_w = tk.take(&p("mlp.down_proj.weight"), &[d, inter])?;
            let down_w = cast(fold(down_w.broadcast_mul(&ls2_col), &mlp_name)?, &mlp_name)?;
            let down_b = match tk.take_if(config.mlp_bias, &p("mlp.down_proj.bias"), &[d])? {
                Some(b) => Some(cast(fold(b * &ls2, &mlp_name)?, &mlp_name)?),
                None => None,
            };
            let up_w = tk.take(&p("mlp.up_proj.weight"), &[inter, d])?;
            let up_b = tk.take_if(config.mlp_bias, &p("mlp.up_proj.bias"), &[inter])?;
            let mlp = if config.use_gated_mlp {
                let gate_w = tk.take(&p("mlp.gate_proj.weight"), &[inter, d])?;
                let gate_b = tk.take_if(config.mlp_bias, &p("mlp.gate_proj.bias"), &[inter])?;
                let gate_up_w = cast(fold(Tensor::cat(&[gate_w, up_w], 0), &mlp_name)?, &mlp_name)?;
                let gate_up_b = match (gate_b, up_b) {
                    (Some(g), Some(u)) => {
                        Some(cast(fold(Tensor::cat(&[g, u], 0), &mlp_name)?, &mlp_name)?)
                    }
                    _ => None,
                };
                Mlp::Gated {
                    gate_up_w,
                    gate_up_b,
                    down_w,
                    down_b,
                }
            } else {
                Mlp::Plain {
                    up_w: cast(up_w, &mlp_name)?,
                    up_b: up_b.map(|b| cast(b, &mlp_name)).transpose()?,
                    down_w,
                    down_b,
                }
            };
            blocks.push(Block {
                norm1,
                qkv_w: cast(qkv_w, &name)?,
                qkv_b,
                o_w: cast(o_w, &name)?,
                o_b,
                norm2,
                mlp,
            });
        }
        let norm_w = tk.take("norm.weight", &[d])?;
        let norm_b = tk.take("norm.bias", &[d])?;

        let mut unused: Vec<String> = src
            .names()
            .into_iter()
            .filter(|n| !tk.used.contains(n) && n != "embeddings.mask_token")
            .collect();
        unused.sort();
        Ok(Dinov3Vit {
            act,
            device: device.clone(),
            dtype,
            weights_id,
            unused,
            cls_token: cast(cls_token, "embeddings.cls_token")?,
            register_tokens: register_tokens
                .map(|t| cast(t, "embeddings.register_tokens"))
                .transpose()?,
            patch_w: cast(patch_w, pw_name)?,
            patch_b: cast(patch_b, "embeddings.patch_embeddings.bias")?,
            blocks,
            norm: (cast(norm_w, "norm.weight")?, cast(norm_b, "norm.bias")?),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Dinov3Config {
        &self.config
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The compute dtype.
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// The weights' identity: `sha256:<64 hex digits>` of the weight file, the digest the Hub
    /// shows (for a sharded checkpoint one digest per shard, in file-name order,
    /// comma-separated), or the label given to
    /// [`from_tensors`](Self::from_tensors) (`random:seed=N`).
    pub fn weights_id(&self) -> &str {
        &self.weights_id
    }

    /// Tensors of the checkpoint the network does not use (`embeddings.mask_token`, a
    /// pre-training parameter, is not listed), sorted. Non-empty usually means the
    /// `config.json` does not match the weights (a bias the config turns off, extra blocks).
    pub fn unused_tensors(&self) -> &[String] {
        &self.unused
    }

    /// Rotary tables for a grid of `nh × nw` patches behind `prefix` tokens: cos and sin
    /// `[prefix + nh·nw, head_dim / 2]`, the prefix rows the identity rotation.
    fn rope_tables(&self, nh: usize, nw: usize) -> candle_core::Result<(Tensor, Tensor)> {
        let hd = self.config.head_dim();
        let quarter = hd / 4;
        let prefix = self.config.prefix_tokens();
        let t = prefix + nh * nw;
        let theta = self.config.rope_theta as f32;
        // inv_freq[k] = 1 / theta^(4k / head_dim), in f32 as transformers computes it.
        let inv: Vec<f32> = (0..quarter)
            .map(|k| 1.0 / theta.powf((4 * k) as f32 / hd as f32))
            .collect();
        let mut cos = vec![1f32; t * hd / 2];
        let mut sin = vec![0f32; t * hd / 2];
        let two_pi = std::f32::consts::TAU;
        for iy in 0..nh {
            let y = 2.0 * ((iy as f32 + 0.5) / nh as f32) - 1.0;
            for ix in 0..nw {
                let x = 2.0 * ((ix as f32 + 0.5) / nw as f32) - 1.0;
                let row = (prefix + iy * nw + ix) * hd / 2;
                for (axis, coord) in [y, x].into_iter().enumerate() {
                    for (k, f) in inv.iter().enumerate() {
                        let a = two_pi * coord * f;
                        cos[row + axis * quarter + k] = a.cos();
                        sin[row + axis * quarter + k] = a.sin();
                    }
                }
            }
        }
        let cos = Tensor::from_vec(cos, (t, hd / 2), &self.device)?.to_dtype(self.dtype)?;
        let sin = Tensor::from_vec(sin, (t, hd / 2), &self.device)?.to_dtype(self.dtype)?;
        Ok((cos, sin))
    }

    /// Runs the network on normalised pixels `[B, C, H, W]` (H, W multiples of the patch size;
    /// any device and float dtype: converted to the model's).
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Dinov3Output> {
        let (b, c, h, w) = candle(pixel_values.dims4(), || "DINOv3 pixel values".into())?;
        let (ph, pw) = self.config.patch_hw();
        if c != self.config.num_channels
            || !h.is_multiple_of(ph)
            || !w.is_multiple_of(pw)
            || h == 0
            || w == 0
        {
            return Err(Error::Shape {
                what: "DINOv3 pixel values".into(),
                expected: format!(
                    "[B, {}, H, W] with H a multiple of {ph} and W of {pw}",
                    self.config.num_channels
                ),
                got: format!("[{b}, {c}, {h}, {w}]"),
            });
        }
        candle(self.forward_inner(pixel_values, (h / ph, w / pw)), || {
            "DINOv3 forward".into()
        })
    }

    fn forward_inner(
        &self,
        px: &Tensor,
        (nh, nw): (usize, usize),
    ) -> candle_core::Result<Dinov3Output> {
        let cfg = &self.config;
        let (b, c, _, _) = px.dims4()?;
        let (ph, pw) = cfg.patch_hw();
        let d = cfg.hidden_size;
        let n = nh * nw;
        let x = px.to_device(&self.device)?.to_dtype(self.dtype)?;
        // Patchify: [B, C, nh, ph, nw, pw] → [B·N, C·ph·pw] (the conv weight's order).
        let x = x
            .reshape((b, c, nh, ph, nw, pw))?
            .permute((0, 2, 4, 1, 3, 5))?
            .contiguous()?
            .reshape((b * n, c * ph * pw))?;
        let patches = linear(&x, &self.patch_w, Some(&self.patch_b))?.reshape((b, n, d))?;
        let mut parts = vec![self.cls_token.broadcast_as((b, 1, d))?];
        if let Some(reg) = &self.register_tokens {
            parts.push(reg.broadcast_as((b, cfg.num_register_tokens, d))?);
        }
        parts.push(patches);
        let mut hs = Tensor::cat(&parts, 1)?;
        let (cos, sin) = self.rope_tables(nh, nw)?;
        for block in &self.blocks {
            hs = self.block(block, &hs, &cos, &sin)?;
        }
        let eps = cfg.layer_norm_eps as f32;
        let hidden = candle_nn::ops::layer_norm(&hs, &self.norm.0, &self.norm.1, eps)?;
        let r = cfg.num_register_tokens;
        Ok(Dinov3Output {
            cls: hidden.narrow(1, 0, 1)?.squeeze(1)?,
            registers: hidden.narrow(1, 1, r)?,
            patches: hidden.narrow(1, 1 + r, n)?,
            hidden,
            grid: (nh, nw),
        })
    }

    fn block(
        &self,
        blk: &Block,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let cfg = &self.config;
        let (b, t, d) = x.dims3()?;
        let heads = cfg.num_attention_heads;
        let hd = cfg.head_dim();
        let eps = cfg.layer_norm_eps as f32;
        let h = candle_nn::ops::layer_norm(x, &blk.norm1.0, &blk.norm1.1, eps)?;
        let qkv = linear(&h.reshape((b * t, d))?, &blk.qkv_w, blk.qkv_b.as_ref())?
            .reshape((b, t, 3, heads, hd))?
            .permute((2, 0, 3, 1, 4))?
            .contiguous()?; // [3, B, heads, T, hd]
        let q = candle_nn::rotary_emb::rope(&qkv.get(0)?, cos, sin)?;
        let k = candle_nn::rotary_emb::rope(&qkv.get(1)?, cos, sin)?;
        let v = qkv.get(2)?;
        let att = candle_nn::ops::softmax_last_dim(&q.matmul(&k.t()?)?)?;
        let o = att.matmul(&v)?.transpose(1, 2)?.reshape((b * t, d))?;
        let o = linear(&o, &blk.o_w, blk.o_b.as_ref())?.reshape((b, t, d))?;
        let x = (x + o)?;
        let h =
            candle_nn::ops::layer_norm(&x, &blk.norm2.0, &blk.norm2.1, eps)?.reshape((b * t, d))?;
        let m = match &blk.mlp {
            Mlp::Plain {
                up_w,
                up_b,
                down_w,
                down_b,
            } => {
                let u = self.act.apply(&linear(&h, up_w, up_b.as_ref())?)?;
                linear(&u, down_w, down_b.as_ref())?
            }
            Mlp::Gated {
                gate_up_w,
                gate_up_b,
                down_w,
                down_b,
            } => {
                let gu = linear(&h, gate_up_w, gate_up_b.as_ref())?;
                let i = cfg.intermediate_size;
                let g = self.act.apply(&gu.narrow(D::Minus1, 0, i)?)?;
                let u = (g * gu.narrow(D::Minus1, i, i)?)?;
                linear(&u, down_w, down_b.as_ref())?
            }
        };
        x + m.reshape((b, t, d))?
    }
}

/// Checks the configuration's sizes against the weights before anything is built: the block
/// count against the `layer.N.` indices present (the weights must hold at least as many), and `hidden_size` against the CLS token's
/// width; errors name the `config.json` field.
fn check_against_weights(config: &Dinov3Config, src: &dyn WeightSource, layer: &str) -> Result<()> {
    let blocks = src
        .names()
        .iter()
        .filter_map(|n| {
            n.strip_prefix(layer)?
                .split('.')
                .next()?
                .parse::<usize>()
                .ok()
        })
        .max()
        .map_or(0, |m| m + 1);
    // More blocks in the weights than configured is allowed (they are reported unused).
    if blocks < config.num_hidden_layers {
        return Err(Error::Config(format!(
            "{CONFIG_FILE}: num_hidden_layers is {} but the weights ({}) hold {blocks} blocks",
            config.num_hidden_layers,
            src.origin("embeddings.cls_token")
        )));
    }
    if let Some((shape, _)) = src.info("embeddings.cls_token")
        && shape.last() != Some(&config.hidden_size)
    {
        return Err(Error::Config(format!(
            "{CONFIG_FILE}: hidden_size is {} but embeddings.cls_token in {} has shape {shape:?}",
            config.hidden_size,
            src.origin("embeddings.cls_token")
        )));
    }
    Ok(())
}

/// A read-only memory map of `path`.
fn map_file(path: &Path) -> Result<memmap2::Mmap> {
    let file = std::fs::File::open(path)
        .map_err(|e| Error::backend(format!("{}: opening", path.display()), e))?;
    // SAFETY: the map is only read, and only while the model is built from it (the tensors
    // are copied out); a checkpoint file changed by another process during those seconds
    // would give wrong weights, the same as reading it while it is being written.
    #[allow(unsafe_code)]
    let map = unsafe { memmap2::Mmap::map(&file) }
        .map_err(|e| Error::backend(format!("{}: mapping", path.display()), e))?;
    Ok(map)
}

/// Lower-case hex SHA-256 of the file at `path`, read in 1 MiB pieces (through the page
/// cache, not into this process's memory at once).
fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest;
    use std::io::Read;
    let ctx = || format!("{}: reading", path.display());
    let mut file = std::fs::File::open(path).map_err(|e| Error::backend(ctx(), e))?;
    let mut hasher = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf).map_err(|e| Error::backend(ctx(), e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Gives back the resident pages of `bytes`, a region of `map` whose tensor was copied out, so
/// the file's pages do not stay in memory beside the model while it is built.
fn release(map: &memmap2::Mmap, bytes: &[u8]) {
    #[cfg(unix)]
    {
        let offset = (bytes.as_ptr() as usize).wrapping_sub(map.as_ptr() as usize);
        if bytes.is_empty()
            || offset
                .checked_add(bytes.len())
                .is_none_or(|end| end > map.len())
        {
            return;
        }
        // SAFETY: `map` is a read-only mapping of a file nobody writes while the model loads;
        // MADV_DONTNEED drops its pages and a later read (another tensor sharing the first or
        // last page) faults them back in from the file with the same bytes.
        #[allow(unsafe_code)]
        let _ = unsafe {
            map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, offset, bytes.len())
        };
    }
    #[cfg(not(unix))]
    let _ = (map, bytes);
}

/// The weight files of a checkpoint directory: `model.safetensors`, or the shards named by
/// `model.safetensors.index.json` (sorted, each once).
fn weight_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let single = dir.join(WEIGHTS_FILE);
    if single.is_file() {
        return Ok(vec![single]);
    }
    let index = dir.join(WEIGHTS_INDEX_FILE);
    if !index.is_file() {
        return Err(Error::Config(format!(
            "{}: no {WEIGHTS_FILE} or {WEIGHTS_INDEX_FILE} (expected a directory written by save_pretrained)",
            dir.display()
        )));
    }
    #[derive(Deserialize)]
    struct Index {
        weight_map: HashMap<String, String>,
    }
    let text = std::fs::read_to_string(&index)
        .map_err(|e| Error::backend(format!("{}: reading", index.display()), e))?;
    let parsed: Index = serde_json::from_str(&text)
        .map_err(|e| Error::Config(format!("{}: {e}", index.display())))?;
    let shards: BTreeSet<String> = parsed.weight_map.into_values().collect();
    if let Some(bad) = shards.iter().find(|s| {
        let p = Path::new(s.as_str());
        p.components().count() != 1
            || !matches!(p.components().next(), Some(std::path::Component::Normal(_)))
    }) {
        return Err(Error::Config(format!(
            "{}: shard '{bad}' is not a file name inside the checkpoint directory",
            index.display()
        )));
    }
    if shards.is_empty() {
        return Err(Error::Config(format!(
            "{}: weight_map is empty",
            index.display()
        )));
    }
    Ok(shards.into_iter().map(|s| dir.join(s)).collect())
}

/// Every parameter tensor of `config` and its shape, under `transformers`' names with
/// `layer_prefix` (`"layer."`) before the block index. `embeddings.mask_token` (pre-training
/// only) is not listed.
pub fn tensor_shapes(config: &Dinov3Config, layer_prefix: &str) -> Vec<(String, Vec<usize>)> {
    let d = config.hidden_size;
    let i = config.intermediate_size;
    let (ph, pw) = config.patch_hw();
    let mut v: Vec<(String, Vec<usize>)> = vec![
        ("embeddings.cls_token".into(), vec![1, 1, d]),
        (
            "embeddings.patch_embeddings.weight".into(),
            vec![d, config.num_channels, ph, pw],
        ),
        ("embeddings.patch_embeddings.bias".into(), vec![d]),
    ];
    if config.num_register_tokens > 0 {
        v.push((
            "embeddings.register_tokens".into(),
            vec![1, config.num_register_tokens, d],
        ));
    }
    for l in 0..config.num_hidden_layers {
        let p = |s: &str| format!("{layer_prefix}{l}.{s}");
        for n in ["norm1", "norm2"] {
            v.push((p(&format!("{n}.weight")), vec![d]));
            v.push((p(&format!("{n}.bias")), vec![d]));
        }
        for (proj, bias) in [
            ("q_proj", config.query_bias),
            ("k_proj", config.key_bias),
            ("v_proj", config.value_bias),
            ("o_proj", config.proj_bias),
        ] {
            v.push((p(&format!("attention.{proj}.weight")), vec![d, d]));
            if bias {
                v.push((p(&format!("attention.{proj}.bias")), vec![d]));
            }
        }
        v.push((p("layer_scale1.lambda1"), vec![d]));
        v.push((p("layer_scale2.lambda1"), vec![d]));
        let mut mlp = vec![("up_proj", vec![i, d], i), ("down_proj", vec![d, i], d)];
        if config.use_gated_mlp {
            mlp.push(("gate_proj", vec![i, d], i));
        }
        for (proj, shape, out) in mlp {
            v.push((p(&format!("mlp.{proj}.weight")), shape));
            if config.mlp_bias {
                v.push((p(&format!("mlp.{proj}.bias")), vec![out]));
            }
        }
    }
    v.push(("norm.weight".into(), vec![d]));
    v.push(("norm.bias".into(), vec![d]));
    v
}

/// Which tokens [`Dinov3Encoder`] hands to the outer policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TokenSelection {
    /// The CLS token alone: 1 token.
    Cls,
    /// Two tokens: the CLS token, then the mean of the patch tokens (the default).
    #[default]
    ClsAndPooledPatches,
    /// The N patch tokens (row-major over the grid).
    Patches,
    /// Everything, in the model's order: CLS, the R registers, the N patches.
    All,
}

impl TokenSelection {
    /// A short name (`cls`, `cls+mean_patch`, `patches`, `all`), used in encoder identities.
    pub fn name(self) -> &'static str {
        match self {
            TokenSelection::Cls => "cls",
            TokenSelection::ClsAndPooledPatches => "cls+mean_patch",
            TokenSelection::Patches => "patches",
            TokenSelection::All => "all",
        }
    }

    /// Tokens per image for `patches` patch tokens and `registers` registers.
    pub fn count(self, registers: usize, patches: usize) -> usize {
        match self {
            TokenSelection::Cls => 1,
            TokenSelection::ClsAndPooledPatches => 2,
            TokenSelection::Patches => patches,
            TokenSelection::All => 1 + registers + patches,
        }
    }

    /// The selected tokens `[B, count, D]` of an output.
    pub fn select(self, out: &Dinov3Output) -> Result<Tensor> {
        let run = || -> candle_core::Result<Tensor> {
            match self {
                TokenSelection::Cls => out.cls.unsqueeze(1),
                TokenSelection::ClsAndPooledPatches => {
                    let mean = out.patches.to_dtype(DType::F32)?.mean(1)?;
                    Tensor::stack(&[out.cls.to_dtype(DType::F32)?, mean], 1)
                }
                TokenSelection::Patches => Ok(out.patches.clone()),
                TokenSelection::All => Ok(out.hidden.clone()),
            }
        };
        candle(run(), || format!("selecting tokens ({})", self.name()))
    }
}

/// A frozen DINOv3 encoder: [`Preprocess`] (resize to 256 × 256 and ImageNet normalisation by
/// default) + [`Dinov3Vit`], returning the tokens chosen by [`TokenSelection`] as f32. Implements
/// [`ImageEncoder`] (one image) and [`CacheableEncoder`] (batches, and an identity for the
/// embedding cache).
#[derive(Clone, Debug)]
pub struct Dinov3Encoder {
    model: Dinov3Vit,
    preprocess: Preprocess,
    selection: TokenSelection,
}

impl Dinov3Encoder {
    /// Wraps `model` with the default preprocessing (256 × 256) and selection (CLS + mean patch).
    pub fn new(model: Dinov3Vit) -> Result<Self> {
        let enc = Dinov3Encoder {
            model,
            preprocess: Preprocess::default(),
            selection: TokenSelection::default(),
        };
        enc.check_preprocess(&enc.preprocess)?;
        Ok(enc)
    }

    /// [`Dinov3Vit::load`] + [`new`](Self::new).
    pub fn load(dir: impl AsRef<Path>, device: &Device, dtype: DType) -> Result<Self> {
        Self::new(Dinov3Vit::load(dir, device, dtype)?)
    }

    fn check_preprocess(&self, p: &Preprocess) -> Result<()> {
        p.validate()?;
        let (ph, pw) = self.model.config.patch_hw();
        if !p.height.is_multiple_of(ph) || !p.width.is_multiple_of(pw) {
            return Err(Error::Config(format!(
                "DINOv3 input {}×{} is not a multiple of the {ph}×{pw} patch",
                p.height, p.width
            )));
        }
        Ok(())
    }

    /// Replaces the preprocessing (its size must be a multiple of the patch size).
    pub fn with_preprocess(mut self, preprocess: Preprocess) -> Result<Self> {
        self.check_preprocess(&preprocess)?;
        self.preprocess = preprocess;
        Ok(self)
    }

    /// Replaces the token selection.
    pub fn with_selection(mut self, selection: TokenSelection) -> Self {
        self.selection = selection;
        self
    }

    /// The network.
    pub fn model(&self) -> &Dinov3Vit {
        &self.model
    }

    /// The preprocessing.
    pub fn preprocess(&self) -> &Preprocess {
        &self.preprocess
    }

    /// The token selection.
    pub fn selection(&self) -> TokenSelection {
        self.selection
    }

    /// Patch tokens per image at the preprocessing size.
    pub fn num_patches(&self) -> usize {
        let (ph, pw) = self.model.config.patch_hw();
        (self.preprocess.height / ph) * (self.preprocess.width / pw)
    }

    /// Every token of a batch of images (preprocessed, then the network).
    pub fn features(&self, images: &[ImageView<'_>]) -> Result<Dinov3Output> {
        let px = self
            .preprocess
            .to_tensor(images, &self.model.device, self.model.dtype)?;
        self.model.forward(&px)
    }

    /// The selected tokens of each image, as f32.
    pub fn encode_images(&self, images: &[ImageView<'_>]) -> Result<Vec<Tokens>> {
        let out = self.features(images)?;
        let sel = self.selection.select(&out)?;
        let run = || -> candle_core::Result<Vec<Tokens>> {
            let (b, count, dim) = sel.dims3()?;
            let flat: Vec<f32> = sel.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
            Ok((0..b)
                .map(|i| Tokens {
                    count,
                    dim,
                    data: flat[i * count * dim..(i + 1) * count * dim].to_vec(),
                })
                .collect())
        };
        candle(run(), || "DINOv3 tokens to host".into())
    }

    /// The encoder's identity: everything that determines its tokens — the configuration
    /// fingerprint, the weights' identity, the compute dtype, the preprocessing and the token
    /// selection (not the device). The embedding cache is keyed by it.
    pub fn identity(&self) -> String {
        let p = &self.preprocess;
        format!(
            "dinov3_vit config=fnv1a64:{:016x} weights={} dtype={:?} input={}x{} mean={:?} std={:?} tokens={}",
            self.model.config.fingerprint(),
            self.model.weights_id,
            self.model.dtype,
            p.height,
            p.width,
            p.mean,
            p.std,
            self.selection.name()
        )
    }
}

impl ImageEncoder for Dinov3Encoder {
    fn token_count(&self) -> usize {
        self.selection
            .count(self.model.config.num_register_tokens, self.num_patches())
    }

    fn token_dim(&self) -> usize {
        self.model.config.hidden_size
    }

    fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
        let mut v = self.encode_images(std::slice::from_ref(image))?;
        Ok(v.pop().expect("one image in, one out"))
    }
}

impl CacheableEncoder for Dinov3Encoder {
    fn identity(&self) -> String {
        Dinov3Encoder::identity(self)
    }

    fn encode_batch(&mut self, images: &[ImageView<'_>]) -> Result<Vec<Tokens>> {
        self.encode_images(images)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(registers: usize, gated: bool) -> Dinov3Config {
        Dinov3Config {
            hidden_size: 16,
            intermediate_size: 24,
            num_hidden_layers: 2,
            num_attention_heads: 2,
            num_register_tokens: registers,
            use_gated_mlp: gated,
            hidden_act: if gated { "silu" } else { "gelu" }.into(),
            ..Dinov3Config::default()
        }
    }

    #[test]
    fn config_reads_transformers_json_and_validates() {
        let json = r#"{"architectures": ["DINOv3ViTModel"], "model_type": "dinov3_vit",
            "hidden_size": 384, "num_attention_heads": 6, "num_register_tokens": 4,
            "patch_size": 16, "image_size": [224, 224], "rope_theta": 100,
            "pos_embed_jitter": null, "out_features": ["stage12"]}"#;
        let mut c = Dinov3Config::from_json(json).unwrap();
        assert_eq!(c.head_dim(), 64);
        assert_eq!(c.image_size.hw(), (224, 224));
        c.image_size = Extent::Square(224);
        assert_eq!(c, Dinov3Variant::VitS16.config());
        let e = Dinov3Config::from_json(r#"{"hidden_size": 100, "num_attention_heads": 3}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("num_attention_heads"), "{e}");
        let e = Dinov3Config::from_json(r#"{"hidden_size": 36, "num_attention_heads": 2}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("multiple of 4"), "{e}");
        let e = Dinov3Config::from_json(r#"{"hidden_act": "mish"}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("hidden_act") && e.contains("mish"), "{e}");
        let e = Dinov3Config::from_json(r#"{"model_type": "dinov3_convnext"}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("model_type"), "{e}");
    }

    #[test]
    fn variant_parameter_counts_match_the_published_sizes() {
        let m = |v: Dinov3Variant| v.config().parameter_count() as f64 / 1e6;
        assert!((m(Dinov3Variant::VitS16) - 21.6).abs() < 0.5);
        assert!((m(Dinov3Variant::VitSPlus16) - 28.7).abs() < 0.5);
        assert!((m(Dinov3Variant::VitB16) - 85.7).abs() < 1.0);
        assert!((m(Dinov3Variant::VitL16) - 303.0).abs() < 3.0);
        assert!((m(Dinov3Variant::VitHPlus16) - 840.0).abs() < 10.0);
        assert!((m(Dinov3Variant::Vit7B16) - 6716.0).abs() < 60.0);
        // The shape list agrees with the count.
        for v in Dinov3Variant::ALL.into_iter().take(3) {
            let c = v.config();
            let n: usize = tensor_shapes(&c, "layer.")
                .iter()
                .map(|(_, s)| s.iter().product::<usize>())
                .sum();
            // parameter_count also counts the mask token (D), which tensor_shapes omits.
            assert_eq!(n + c.hidden_size, c.parameter_count(), "{}", v.name());
        }
    }

    #[test]
    fn shapes_without_registers_and_gated_mlp() {
        let dev = Device::Cpu;
        for (registers, gated) in [(0, false), (3, true)] {
            let cfg = tiny(registers, gated);
            let m = Dinov3Vit::random(cfg.clone(), 5, &dev, DType::F32).unwrap();
            assert!(m.unused_tensors().is_empty());
            let px = Tensor::zeros((2, 3, 32, 48), DType::F32, &dev).unwrap();
            let out = m.forward(&px).unwrap();
            assert_eq!(out.grid, (2, 3));
            assert_eq!(out.hidden.dims(), &[2, 1 + registers + 6, 16]);
            assert_eq!(out.cls.dims(), &[2, 16]);
            assert_eq!(out.registers.dims(), &[2, registers, 16]);
            assert_eq!(out.patches.dims(), &[2, 6, 16]);
            let s = out.summary(1).unwrap();
            assert_eq!(s.tokens, [1 + registers + 6, 16]);
            assert_eq!(s.registers_mean.len(), if registers > 0 { 16 } else { 0 });
            let e = m
                .forward(&Tensor::zeros((1, 3, 30, 32), DType::F32, &dev).unwrap())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("multiple of 16") && e.contains("[1, 3, 30, 32]"),
                "{e}"
            );
        }
    }

    #[test]
    fn rope_leaves_prefix_tokens_alone_and_rotates_patches() {
        let m = Dinov3Vit::random(tiny(2, false), 1, &Device::Cpu, DType::F32).unwrap();
        let (cos, sin) = m.rope_tables(2, 3).unwrap();
        let cos: Vec<Vec<f32>> = cos.to_vec2().unwrap();
        let sin: Vec<Vec<f32>> = sin.to_vec2().unwrap();
        assert_eq!(cos.len(), 3 + 6);
        assert!(cos[..3].iter().flatten().all(|&c| c == 1.0));
        assert!(sin[..3].iter().flatten().all(|&s| s == 0.0));
        // head_dim 8 → 2 frequencies per axis: 1 and 100^(−1/2) = 0.1. Patch (row 1, col 2) of
        // a 2 × 3 grid is centred at y = 0.5, x = 2/3; its first y angle is 2π · 0.5 · 1 = π.
        let row = &sin[3 + 5];
        let c = &cos[3 + 5];
        assert!((c[0] + 1.0).abs() < 1e-6 && row[0].abs() < 1e-6);
        let ax = std::f32::consts::TAU * (2.0 / 3.0) * 0.1;
        assert!((row[3] - ax.sin()).abs() < 1e-6, "{row:?}");
    }

    #[test]
    fn encoder_selections_and_identity() {
        let m = Dinov3Vit::random(tiny(4, false), 3, &Device::Cpu, DType::F32).unwrap();
        let px: Vec<u8> = (0..40 * 30 * 3).map(|i| (i * 31 % 256) as u8).collect();
        let img = ImageView::new(40, 30, &px).unwrap();
        let base = Dinov3Encoder::new(m)
            .unwrap()
            .with_preprocess(Preprocess::new(32, 32))
            .unwrap();
        let all = base.clone().with_selection(TokenSelection::All);
        let t_all = all.clone().encode(&img).unwrap();
        assert_eq!((t_all.count, t_all.dim), (1 + 4 + 4, 16));
        assert_eq!(all.token_count(), 9);
        let mut pooled = base.clone();
        let t = pooled.encode(&img).unwrap();
        assert_eq!((t.count, pooled.token_count()), (2, 2));
        assert_eq!(t.data[..16], t_all.data[..16], "first token is CLS");
        for j in 0..16 {
            let mean: f32 = (0..4).map(|p| t_all.data[(5 + p) * 16 + j]).sum::<f32>() / 4.0;
            assert!((t.data[16 + j] - mean).abs() < 1e-5);
        }
        let mut patches = base.clone().with_selection(TokenSelection::Patches);
        assert_eq!(patches.encode(&img).unwrap().data[..], t_all.data[5 * 16..]);
        let t_cls = base
            .clone()
            .with_selection(TokenSelection::Cls)
            .encode(&img)
            .unwrap();
        assert_eq!(t_cls.data[..], t_all.data[..16]);
        // The identity separates selection, input size and weights.
        assert_ne!(base.identity(), all.identity());
        let other = Dinov3Encoder::new(
            Dinov3Vit::random(tiny(4, false), 4, &Device::Cpu, DType::F32).unwrap(),
        )
        .unwrap();
        assert!(other.identity().contains("random:seed=4"));
        assert!(other.identity().contains("input=256x256"));
        assert!(base.identity().contains("tokens=cls+mean_patch"));
        // A batch gives each image's own tokens.
        let flat = vec![90u8; 40 * 30 * 3];
        let img2 = ImageView::new(40, 30, &flat).unwrap();
        let batch = base.encode_images(&[img, img2]).unwrap();
        for (a, b) in batch[0].data.iter().zip(&t.data) {
            assert!((a - b).abs() < 1e-5);
        }
        let e = base
            .clone()
            .with_preprocess(Preprocess::new(30, 32))
            .unwrap_err()
            .to_string();
        assert!(e.contains("30×32"), "{e}");
    }
}
