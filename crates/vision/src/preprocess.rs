//! Image preprocessing as the DINOv3 models expect it, and PNG reading.
//!
//! [`Preprocess`] reproduces `transformers`' `DINOv3ViTImageProcessor`: RGB u8 → × 1/255 →
//! bilinear resize **with antialiasing** (PyTorch's `interpolate(mode="bilinear",
//! antialias=True, align_corners=False)`, which is PIL's triangle filter: when shrinking, the
//! filter widens to cover every source pixel) → ImageNet mean/std per channel → `[3, H, W]`
//! planes. The resize is computed in f32 with the same sample positions, support and weight
//! normalisation as PyTorch, so pixel values agree to about 1e-6 (a test checks 1e-5 against
//! the processor's output); the only differences are float rounding.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use nestdex_core::{Error, ImageView, Result};
use serde::{Deserialize, Serialize};

/// ImageNet channel means (RGB), the normalisation of every DINOv3 checkpoint.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Resize and normalisation of RGB u8 images into model input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preprocess {
    /// Output height (pixels).
    pub height: usize,
    /// Output width (pixels).
    pub width: usize,
    /// Per-channel mean subtracted after scaling to [0, 1].
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided by after subtracting the mean.
    pub std: [f32; 3],
}

impl Default for Preprocess {
    /// 256 × 256 with ImageNet statistics (the NestDex wrist-camera setting).
    fn default() -> Self {
        Preprocess::new(256, 256)
    }
}

impl Preprocess {
    /// `height × width` output with ImageNet statistics.
    pub fn new(height: usize, width: usize) -> Self {
        Preprocess {
            height,
            width,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }

    /// Values per preprocessed image (`3 · height · width`).
    pub fn len(&self) -> usize {
        3 * self.height * self.width
    }

    /// True when the output size is zero.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks sizes and statistics.
    pub fn validate(&self) -> Result<()> {
        if self.height == 0 || self.width == 0 {
            return Err(Error::Config(format!(
                "preprocessing: output size {}×{} must be positive",
                self.height, self.width
            )));
        }
        if self.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || self.mean.iter().any(|m| !m.is_finite())
        {
            return Err(Error::Config(format!(
                "preprocessing: mean {:?} must be finite and std {:?} finite and positive",
                self.mean, self.std
            )));
        }
        Ok(())
    }

    /// Writes the preprocessed `[3, height, width]` planes of `image` into `out`
    /// (`out.len()` = [`len`](Self::len)).
    pub fn apply(&self, image: &ImageView<'_>, out: &mut [f32]) -> Result<()> {
        self.validate()?;
        if out.len() != self.len() {
            return Err(Error::len_mismatch(
                "preprocessed image buffer",
                self.len(),
                out.len(),
            ));
        }
        if image.width == 0
            || image.height == 0
            || image.rgb.len() != image.width * image.height * 3
        {
            return Err(Error::Shape {
                what: "RGB image".into(),
                expected: format!("a non-empty {}×{}×3 buffer", image.height, image.width),
                got: format!("{} bytes", image.rgb.len()),
            });
        }
        let (h, w) = (image.height, image.width);
        // u8 HWC → f32 CHW in [0, 1] (the processor's rescale comes before the resize).
        let scale = 1.0f32 / 255.0;
        let mut planes = vec![0f32; 3 * h * w];
        for (i, px) in image.rgb.chunks_exact(3).enumerate() {
            for c in 0..3 {
                planes[c * h * w + i] = f32::from(px[c]) * scale;
            }
        }
        let resized = if (h, w) == (self.height, self.width) {
            planes
        } else {
            resize_bilinear_antialias(&planes, 3, (h, w), (self.height, self.width))
        };
        let plane = self.height * self.width;
        for c in 0..3 {
            let (m, s) = (self.mean[c], self.std[c]);
            for (o, &v) in out[c * plane..(c + 1) * plane]
                .iter_mut()
                .zip(&resized[c * plane..(c + 1) * plane])
            {
                *o = (v - m) / s;
            }
        }
        Ok(())
    }

    /// The preprocessed batch `[B, 3, height, width]` on `device` in `dtype` (the resize runs
    /// on the CPU in f32).
    pub fn to_tensor(
        &self,
        images: &[ImageView<'_>],
        device: &Device,
        dtype: DType,
    ) -> Result<Tensor> {
        if images.is_empty() {
            return Err(Error::Insufficient("no images to preprocess".into()));
        }
        let n = self.len();
        let mut data = vec![0f32; images.len() * n];
        for (im, out) in images.iter().zip(data.chunks_exact_mut(n)) {
            self.apply(im, out)?;
        }
        let run = || -> candle_core::Result<Tensor> {
            Tensor::from_vec(data, (images.len(), 3, self.height, self.width), device)?
                .to_dtype(dtype)
        };
        run().map_err(|e| Error::backend("preprocessing: making the pixel tensor", e))
    }
}

/// Filter taps of one output sample: the first source index and normalised weights.
struct Taps {
    start: usize,
    weights: Vec<f32>,
}

/// PyTorch's antialiased bilinear sample weights (`_compute_indices_weights_aa`, as in PIL):
/// output sample i is centred at `scale · (i + 0.5)` in source coordinates (scale = in/out); the
/// triangle filter's half-width is `max(scale, 1)`; weights are normalised to sum to 1.
fn taps(input: usize, output: usize) -> Vec<Taps> {
    let scale = input as f32 / output as f32;
    let (support, inv) = if scale >= 1.0 {
        (scale, 1.0 / scale)
    } else {
        (1.0, 1.0)
    };
    (0..output)
        .map(|i| {
            let center = scale * (i as f32 + 0.5);
            // `as` truncates towards zero, like the C++ static_cast it mirrors.
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(input as i64).max(0) as usize;
            let mut weights: Vec<f32> = (xmin..xmax.max(xmin))
                .map(|j| {
                    let x = (j as f32 - center + 0.5) * inv;
                    (1.0 - x.abs()).max(0.0)
                })
                .collect();
            let total: f32 = weights.iter().sum();
            if total > 0.0 {
                weights.iter_mut().for_each(|w| *w /= total);
            }
            Taps {
                start: xmin,
                weights,
            }
        })
        .collect()
}

/// Resizes planar `[channels, in_h, in_w]` f32 images to `[channels, out_h, out_w]` with
/// antialiased bilinear filtering (horizontal pass first, then vertical, as PyTorch does).
pub fn resize_bilinear_antialias(
    src: &[f32],
    channels: usize,
    (in_h, in_w): (usize, usize),
    (out_h, out_w): (usize, usize),
) -> Vec<f32> {
    assert_eq!(src.len(), channels * in_h * in_w, "resize: source length");
    let tx = taps(in_w, out_w);
    let ty = taps(in_h, out_h);
    // Horizontal: [C, in_h, in_w] → [C, in_h, out_w].
    let mut mid = vec![0f32; channels * in_h * out_w];
    for (row, out) in src.chunks_exact(in_w).zip(mid.chunks_exact_mut(out_w)) {
        for (o, t) in out.iter_mut().zip(&tx) {
            *o = t
                .weights
                .iter()
                .zip(&row[t.start..])
                .map(|(w, v)| w * v)
                .sum();
        }
    }
    // Vertical: [C, in_h, out_w] → [C, out_h, out_w].
    let mut dst = vec![0f32; channels * out_h * out_w];
    for c in 0..channels {
        let plane = &mid[c * in_h * out_w..(c + 1) * in_h * out_w];
        for (y, t) in ty.iter().enumerate() {
            let out = &mut dst[(c * out_h + y) * out_w..(c * out_h + y + 1) * out_w];
            for (k, &w) in t.weights.iter().enumerate() {
                let row = &plane[(t.start + k) * out_w..(t.start + k + 1) * out_w];
                for (o, &v) in out.iter_mut().zip(row) {
                    *o += w * v;
                }
            }
        }
    }
    dst
}

pub use nestdex_core::RgbImage;

/// The most pixels [`read_png`] decodes (64 Mpx: 192 MiB of RGB); larger headers are refused
/// before anything is allocated.
pub const MAX_IMAGE_PIXELS: u64 = 64 << 20;

/// Reads a PNG file as RGB u8: palette and low bit depths are expanded, 16-bit samples keep
/// their high byte, grey is replicated into R, G and B, and alpha is dropped (as PIL's
/// `convert("RGB")` does). Errors name the file.
pub fn read_png(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    let ctx = || format!("{}: reading PNG", path.display());
    let file = std::fs::File::open(path).map_err(|e| Error::backend(ctx(), e))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| Error::backend(ctx(), e))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS {
        return Err(Error::Config(format!(
            "{}: the PNG header says {w} × {h} pixels, more than the {MAX_IMAGE_PIXELS} this reader decodes",
            path.display()
        )));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::backend(ctx(), "image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::backend(ctx(), e))?;
    let (width, height) = (info.width as usize, info.height as usize);
    let data = &buf[..info.buffer_size()];
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => {
            return Err(Error::backend(
                ctx(),
                format!("unsupported colour type {other:?} after expansion"),
            ));
        }
    };
    let line = info.line_size;
    let mut rgb = Vec::with_capacity(width * height * 3);
    for row in data.chunks_exact(line).take(height) {
        for px in row[..width * channels].chunks_exact(channels) {
            match channels {
                1 | 2 => rgb.extend_from_slice(&[px[0]; 3]),
                _ => rgb.extend_from_slice(&px[..3]),
            }
        }
    }
    if rgb.len() != width * height * 3 {
        return Err(Error::backend(ctx(), "truncated image data"));
    }
    Ok(RgbImage { width, height, rgb })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    /// A valid 1 × 1 RGB PNG whose header is rewritten to claim `w × h` (CRC fixed).
    fn png_claiming(w: u32, h: u32) -> Vec<u8> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 1, 1);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(&[1, 2, 3]).unwrap();
        }
        // Signature (8), IHDR length (4), "IHDR" (4), width, height …, CRC over type + data.
        bytes[16..20].copy_from_slice(&w.to_be_bytes());
        bytes[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        bytes
    }

    #[test]
    fn oversized_png_headers_are_refused_before_decoding() {
        let dir = std::env::temp_dir().join(format!("nestdex-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("huge.png");
        std::fs::write(&path, png_claiming(100_000, 100_000)).unwrap();
        let e = read_png(&path).unwrap_err().to_string();
        assert!(
            e.contains("100000 × 100000") && e.contains("huge.png"),
            "{e}"
        );
        // The untouched image still reads.
        std::fs::write(&path, png_claiming(1, 1)).unwrap();
        assert_eq!(read_png(&path).unwrap().rgb, vec![1, 2, 3]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn identity_size_and_constant_images() {
        // Same size: pixels pass through; a constant image stays constant through any resize.
        let px: Vec<u8> = (0..5 * 4 * 3).map(|i| (i * 13 % 256) as u8).collect();
        let view = ImageView::new(4, 5, &px).unwrap();
        let p = Preprocess::new(5, 4);
        let mut out = vec![0f32; p.len()];
        p.apply(&view, &mut out).unwrap();
        // Pixel (0, 0), green: byte 1 is 13 → (13/255 − 0.456) / 0.224, in plane 1.
        let g = (13.0 / 255.0 - 0.456) / 0.224;
        assert!((out[20] - g).abs() < 1e-6, "{} vs {g}", out[20]);
        let flat = vec![200u8; 7 * 9 * 3];
        let view = ImageView::new(9, 7, &flat).unwrap();
        for (h, w) in [(3, 4), (16, 20), (7, 9)] {
            let p = Preprocess::new(h, w);
            let mut out = vec![0f32; p.len()];
            p.apply(&view, &mut out).unwrap();
            let red = (200.0 / 255.0 - 0.485) / 0.229;
            assert!(out[..h * w].iter().all(|v| (v - red).abs() < 1e-5));
        }
    }

    #[test]
    fn downscale_by_two_averages_pairs_and_upscale_interpolates() {
        // 1-D checks of the filter: halving with the antialiased triangle filter of half-width
        // 2 source pixels weights the four nearest samples 1/8, 3/8, 3/8, 1/8 (clipped and
        // renormalised at the border).
        let src = [0.0f32, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        let out = resize_bilinear_antialias(&src, 1, (1, 8), (1, 4));
        // Sample 1: centre 3 → pixels 1..=4, weights (1/8, 3/8, 3/8, 1/8) → 2.5.
        assert!((out[1] - 2.5).abs() < 1e-6, "{out:?}");
        assert!((out[2] - 4.5).abs() < 1e-6, "{out:?}");
        // Border: centre 1 → pixels 0, 1, 2 with weights 3/8, 3/8, 1/8, renormalised to sevenths.
        let b = (0.0 * 3.0 + 1.0 * 3.0 + 2.0) / 7.0;
        assert!((out[0] - b).abs() < 1e-6, "{out:?} vs {b}");
        // Doubling: plain bilinear with half-pixel centres, clamped at the borders.
        let src = [0.0f32, 4.0, 8.0];
        let out = resize_bilinear_antialias(&src, 1, (1, 3), (1, 6));
        let want = [0.0, 1.0, 3.0, 5.0, 7.0, 8.0];
        for (o, w) in out.iter().zip(want) {
            assert!((o - w).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn errors_name_the_problem() {
        let p = Preprocess::new(4, 4);
        let px = vec![0u8; 2 * 2 * 3];
        let mut short = vec![0f32; 10];
        let e = p
            .apply(&ImageView::new(2, 2, &px).unwrap(), &mut short)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected 48, got 10"), "{e}");
        let bad = Preprocess {
            std: [0.0, 1.0, 1.0],
            ..Preprocess::new(4, 4)
        };
        assert!(bad.validate().unwrap_err().to_string().contains("std"));
        let e = read_png("/nonexistent/frame.png").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/frame.png"), "{e}");
    }
}
