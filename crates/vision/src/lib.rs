//! # nestdex-vision
//!
//! Image encoders for the NestDex outer policy.
//!
//! * [`ConvEncoder`], the default for the simulator's small wrist images: a small trainable
//!   convolutional encoder that turns an RGB image into a grid of tokens and is trained jointly
//!   with the policy. It is a candle module (for training) and implements
//!   [`nestdex_core::ImageEncoder`] (for inference on one image).
//! * [`Dinov3Vit`] / [`Dinov3Encoder`] ([`dinov3`]): the frozen DINOv3 ViT/16 family (S, S+, B,
//!   L, H+, 7B) loading Hugging Face `transformers` checkpoints (`config.json` +
//!   `model.safetensors`) and reproducing their features; [`Preprocess`] ([`preprocess`])
//!   resizes and normalises exactly like `DINOv3ViTImageProcessor`; [`TokenSelection`] picks the
//!   CLS, pooled, patch or all tokens for the policy.
//! * [`EmbeddingCache`] ([`cache`]): every frame of a dataset camera embedded once by a frozen
//!   [`CacheableEncoder`], stored beside the dataset under the encoder's identity, reused by
//!   outer-policy training; stale entries are detected and re-embedded (or refused).
//!
//! `docs/vision.md` describes the DINOv3 encoder, the cache format and the benchmark figures.
//!
//! Layout of the conv encoder: images enter as u8 RGB `[H, W, 3]`; [`images_to_tensor`] scales
//! them to [−1, 1] and makes `[B, 3, H, W]`; the encoder returns tokens `[B, N, C]`
//! (N = pooled grid cells, C = last channel count).
//!
//! ```
//! use candle_core::{DType, Device};
//! use candle_nn::VarMap;
//! use nestdex_core::{ImageEncoder, ImageView};
//! use nestdex_nn::seeded_builder;
//! use nestdex_vision::{ConvEncoder, ConvEncoderConfig};
//!
//! let cfg = ConvEncoderConfig::default(); // 64×64 → 4×4 grid of 64-channel tokens
//! let vm = VarMap::new();
//! let mut enc = ConvEncoder::new(&cfg, seeded_builder(&vm, 0, DType::F32, &Device::Cpu).pp("vision"))?;
//! let pixels = vec![128u8; 64 * 64 * 3];
//! let tokens = enc.encode(&ImageView::new(64, 64, &pixels)?)?;
//! assert_eq!((tokens.count, tokens.dim), (16, 64));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod cache;
pub mod dinov3;
pub mod hash;
mod im2col;
pub mod preprocess;

pub use cache::{CacheReport, CacheStatus, CacheableEncoder, EmbeddingCache, cache_path};
pub use dinov3::{
    Dinov3Config, Dinov3Encoder, Dinov3Output, Dinov3Summary, Dinov3Variant, Dinov3Vit,
    TokenSelection, parse_dtype,
};
pub use preprocess::{
    IMAGENET_MEAN, IMAGENET_STD, MAX_IMAGE_PIXELS, Preprocess, RgbImage, read_png,
};

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder, conv2d};
use nestdex_core::{ImageEncoder, ImageView, Tokens};
use serde::{Deserialize, Serialize};

/// Configuration of [`ConvEncoder`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvEncoderConfig {
    /// Input image height and width (pixels).
    pub image_size: (usize, usize),
    /// Output channels of each stride-2 3×3 convolution.
    pub channels: Vec<usize>,
    /// Side of the token grid after average pooling (tokens = grid²).
    pub grid: usize,
}

impl Default for ConvEncoderConfig {
    fn default() -> Self {
        ConvEncoderConfig {
            image_size: (64, 64),
            channels: vec![16, 32, 64],
            grid: 4,
        }
    }
}

impl ConvEncoderConfig {
    /// Feature-map side after the convolutions, (H, W).
    fn conv_out(&self) -> (usize, usize) {
        let (mut h, mut w) = self.image_size;
        for _ in &self.channels {
            h = h.div_ceil(2);
            w = w.div_ceil(2);
        }
        (h, w)
    }

    /// Checks that the grid divides the feature map.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let (h, w) = self.conv_out();
        if self.channels.is_empty() || self.grid == 0 || h % self.grid != 0 || w % self.grid != 0 {
            return Err(format!(
                "conv encoder: a {}×{} image gives a {h}×{w} feature map, which a {g}×{g} token grid does not divide",
                self.image_size.0,
                self.image_size.1,
                g = self.grid
            ));
        }
        Ok(())
    }

    /// Tokens per image.
    pub fn token_count(&self) -> usize {
        self.grid * self.grid
    }

    /// Token dimension (the last channel count).
    pub fn token_dim(&self) -> usize {
        self.channels.last().copied().unwrap_or(0)
    }
}

/// A small convolutional image encoder: stride-2 3×3 convolutions with ReLU (`conv{i}`), then
/// average pooling to a `grid × grid` map whose cells are the tokens.
#[derive(Clone, Debug)]
pub struct ConvEncoder {
    convs: Vec<Conv2d>,
    config: ConvEncoderConfig,
    device: Device,
}

impl ConvEncoder {
    /// Builds the encoder from `vb` (parameters `conv0.weight`, `conv0.bias`, …).
    pub fn new(config: &ConvEncoderConfig, vb: VarBuilder) -> Result<Self> {
        config.validate().map_err(candle_core::Error::Msg)?;
        let mut convs = Vec::new();
        let mut cin = 3;
        let cfg = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        for (i, &c) in config.channels.iter().enumerate() {
            convs.push(conv2d(cin, c, 3, cfg, vb.pp(format!("conv{i}")))?);
            cin = c;
        }
        Ok(ConvEncoder {
            convs,
            config: config.clone(),
            device: vb.device().clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ConvEncoderConfig {
        &self.config
    }

    /// Tokens `[B, N, C]` from images `[B, 3, H, W]` scaled to [−1, 1].
    ///
    /// On the CPU in f32 the convolutions run channels-last as im2col + one matrix product
    /// (with a col2im backward, see `im2col`), and the average pooling is a product with a
    /// fixed pooling matrix; elsewhere candle's `conv2d` and `avg_pool2d`. Both compute the
    /// same function (a test checks values and gradients).
    pub fn forward(&self, images: &Tensor) -> Result<Tensor> {
        if images.device().is_cpu() && images.dtype() == DType::F32 {
            self.forward_nhwc(images)
        } else {
            self.forward_candle(images)
        }
    }

    fn forward_nhwc(&self, images: &Tensor) -> Result<Tensor> {
        let mut x = images.permute((0, 2, 3, 1))?.contiguous()?;
        for c in &self.convs {
            let Some(bias) = c.bias() else {
                return Err(candle_core::Error::Msg(
                    "conv encoder layer without bias".into(),
                ));
            };
            x = im2col::conv_nhwc(&x, c.weight(), bias)?.relu()?;
        }
        let (b, h, w, ch) = x.dims4()?;
        let g = self.config.grid;
        let (kh, kw) = (h / g, w / g);
        let x = x.reshape((b, h * w, ch))?;
        if (kh, kw) == (1, 1) {
            return Ok(x);
        }
        // Average pooling as [g², H·W] · [B, H·W, C]: a constant matrix, so no parameter is
        // broadcast and the input gradient is one batched product.
        let mut pool = vec![0f32; g * g * h * w];
        let share = 1.0 / (kh * kw) as f32;
        for y in 0..h {
            for xx in 0..w {
                let cell = (y / kh) * g + xx / kw;
                pool[cell * h * w + y * w + xx] = share;
            }
        }
        let pool = Tensor::from_vec(pool, (1, g * g, h * w), x.device())?
            .broadcast_as((b, g * g, h * w))?
            .contiguous()?;
        pool.matmul(&x)
    }

    /// candle's own convolution path (any device and dtype).
    fn forward_candle(&self, images: &Tensor) -> Result<Tensor> {
        let mut x = images.clone();
        for c in &self.convs {
            x = candle_core::Module::forward(c, &x)?.relu()?;
        }
        let (_, _, h, w) = x.dims4()?;
        let k = (h / self.config.grid, w / self.config.grid);
        let x = if k == (1, 1) { x } else { x.avg_pool2d(k)? };
        let (b, c, gh, gw) = x.dims4()?;
        x.reshape((b, c, gh * gw))?.transpose(1, 2)?.contiguous()
    }
}

/// u8 RGB images (each `[H, W, 3]`, row-major) → `[B, 3, H, W]` f32 in [−1, 1].
pub fn images_to_tensor(images: &[ImageView<'_>], device: &Device) -> Result<Tensor> {
    let Some(first) = images.first() else {
        return Err(candle_core::Error::Msg("no images to encode".into()));
    };
    let (h, w) = (first.height, first.width);
    let mut data = Vec::with_capacity(images.len() * h * w * 3);
    for im in images {
        if (im.height, im.width) != (h, w) || im.rgb.len() != h * w * 3 {
            return Err(candle_core::Error::Msg(format!(
                "images of one batch must share a size: {}×{} vs {h}×{w}",
                im.height, im.width
            )));
        }
        data.extend(im.rgb.iter().map(|&p| p as f32 / 127.5 - 1.0));
    }
    Tensor::from_vec(data, (images.len(), h, w, 3), device)?
        .permute((0, 3, 1, 2))?
        .contiguous()
}

impl ImageEncoder for ConvEncoder {
    fn token_count(&self) -> usize {
        self.config.token_count()
    }

    fn token_dim(&self) -> usize {
        self.config.token_dim()
    }

    fn encode(&mut self, image: &ImageView<'_>) -> nestdex_core::Result<Tokens> {
        if (image.height, image.width) != self.config.image_size {
            return Err(nestdex_core::Error::Shape {
                what: "image for the conv encoder".into(),
                expected: format!("{}×{}", self.config.image_size.0, self.config.image_size.1),
                got: format!("{}×{}", image.height, image.width),
            });
        }
        let run = || -> Result<Tokens> {
            let x = images_to_tensor(std::slice::from_ref(image), &self.device)?;
            let t = self.forward(&x)?.squeeze(0)?.to_dtype(DType::F32)?;
            let (count, dim) = t.dims2()?;
            Ok(Tokens {
                count,
                dim,
                data: t.flatten_all()?.to_vec1()?,
            })
        };
        run().map_err(|e| nestdex_core::Error::backend("conv encoder", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;
    use nestdex_nn::{params_without_gradient, seeded_builder};

    #[test]
    fn channels_last_path_matches_candle_values_and_gradients() {
        let dev = Device::Cpu;
        for (size, channels, grid) in [((32, 32), vec![4, 8], 2), ((64, 48), vec![16, 32, 64], 2)] {
            let vm = VarMap::new();
            let cfg = ConvEncoderConfig {
                image_size: size,
                channels,
                grid,
            };
            let enc = ConvEncoder::new(&cfg, seeded_builder(&vm, 4, DType::F32, &dev)).unwrap();
            let x = Tensor::randn(0f32, 1.0, (3, 3, size.0, size.1), &dev).unwrap();
            let x = candle_core::Var::from_tensor(&x).unwrap();
            let (a, b) = (
                enc.forward_nhwc(x.as_tensor()).unwrap(),
                enc.forward_candle(x.as_tensor()).unwrap(),
            );
            assert_eq!(a.dims(), b.dims());
            let diff = |p: &Tensor, q: &Tensor| {
                (p - q)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            assert!(diff(&a, &b) < 1e-5, "{}", diff(&a, &b));
            let probe = Tensor::randn(0f32, 1.0, a.dims(), &dev).unwrap();
            let ga = (&a * &probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let gb = (&b * &probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let mut vars: Vec<(String, Tensor)> = vm
                .data()
                .lock()
                .unwrap()
                .iter()
                .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
                .collect();
            vars.push(("input".into(), x.as_tensor().clone()));
            for (name, t) in vars {
                let (p, q) = (ga.get(&t).unwrap(), gb.get(&t).unwrap());
                let scale = q
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                assert!(
                    diff(p, q) <= 1e-4 * scale.max(1.0),
                    "{name}: {}",
                    diff(p, q)
                );
            }
        }
    }

    #[test]
    fn shapes_and_gradients() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let cfg = ConvEncoderConfig {
            image_size: (32, 32),
            channels: vec![4, 8],
            grid: 2,
        };
        let enc = ConvEncoder::new(&cfg, seeded_builder(&vm, 1, DType::F32, &dev)).unwrap();
        let px: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 7 % 251) as u8).collect();
        let views = [
            ImageView::new(32, 32, &px).unwrap(),
            ImageView::new(32, 32, &px).unwrap(),
        ];
        let x = images_to_tensor(&views, &dev).unwrap();
        assert_eq!(x.dims(), &[2, 3, 32, 32]);
        // Pixel (0, 0) red channel: 0 → −1.
        assert_eq!(
            x.get(0)
                .unwrap()
                .get(0)
                .unwrap()
                .get(0)
                .unwrap()
                .get(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap(),
            -1.0
        );
        let t = enc.forward(&x).unwrap();
        assert_eq!(t.dims(), &[2, 4, 8]);
        let probe = Tensor::arange(0f32, 64.0, &dev)
            .unwrap()
            .reshape((2, 4, 8))
            .unwrap();
        let grads = (t * probe).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(params_without_gradient(&vm, &grads).unwrap().is_empty());
        let bad = ConvEncoderConfig {
            image_size: (30, 30),
            channels: vec![4],
            grid: 4,
        };
        assert!(bad.validate().unwrap_err().contains("does not divide"));
    }
}
