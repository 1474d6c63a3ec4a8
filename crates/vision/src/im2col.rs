//! A differentiable im2col for the conv encoder's 3 × 3, stride-2, padding-1 convolutions on
//! channels-last (NHWC) maps, so that a convolution is one matrix product forwards and two
//! backwards.
//!
//! candle differentiates `conv2d` with a direct `conv_transpose2d` kernel that dominated the
//! encoder's backward pass on the CPU; here the input gradient is a col2im scatter (one add
//! per patch element) and the weight gradient is the matrix product candle already does well.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};

/// The patch geometry: 3 × 3 kernel, stride 2, zero padding 1.
const K: usize = 3;
const STRIDE: usize = 2;
const PAD: usize = 1;

/// Output side of the convolution for an input side `n`.
pub(crate) fn out_side(n: usize) -> usize {
    (n + 2 * PAD - K) / STRIDE + 1
}

/// im2col of an NHWC f32 map `[B, H, W, C]` → `[B · OH · OW, 9 · C]`, column order
/// (ky, kx, c); out-of-image taps are zero.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Im2Col;

/// Calls `tap(col, pix)` for every in-image kernel tap of every output position of an NHWC map
/// `(b, h, w, c)`: `col` is the tap's offset in the `[B · OH · OW, 9 · C]` patch matrix, `pix`
/// the offset of the input pixel it reads (both the first of `c` channels). Out-of-image taps
/// (the zero padding) are skipped. The forward copies along these pairs, the backward adds.
fn for_each_tap((b, h, w, c): (usize, usize, usize, usize), mut tap: impl FnMut(usize, usize)) {
    let (oh, ow) = (out_side(h), out_side(w));
    let row = K * K * c;
    for n in 0..b {
        for oy in 0..oh {
            for ox in 0..ow {
                let base = ((n * oh + oy) * ow + ox) * row;
                for ky in 0..K {
                    let Some(iy) = (oy * STRIDE + ky).checked_sub(PAD).filter(|&y| y < h) else {
                        continue;
                    };
                    for kx in 0..K {
                        let Some(ix) = (ox * STRIDE + kx).checked_sub(PAD).filter(|&x| x < w)
                        else {
                            continue;
                        };
                        tap(base + (ky * K + kx) * c, ((n * h + iy) * w + ix) * c);
                    }
                }
            }
        }
    }
}

fn dims(shape: &Shape) -> Result<(usize, usize, usize, usize)> {
    shape.dims4()
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-3x3-s2-p1"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else {
            return Err(candle_core::Error::Msg("im2col: f32 only".into()));
        };
        let Some((o1, o2)) = layout.contiguous_offsets() else {
            return Err(candle_core::Error::Msg(
                "im2col: contiguous input only".into(),
            ));
        };
        let x = &data[o1..o2];
        let (b, h, w, c) = dims(layout.shape())?;
        let (oh, ow) = (out_side(h), out_side(w));
        let row = K * K * c;
        let mut out = vec![0f32; b * oh * ow * row];
        for_each_tap((b, h, w, c), |col, pix| {
            out[col..col + c].copy_from_slice(&x[pix..pix + c]);
        });
        Ok((CpuStorage::F32(out), Shape::from((b * oh * ow, row))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let (b, h, w, c) = dims(arg.shape())?;
        let g: Vec<f32> = grad_res.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
        let mut gx = vec![0f32; b * h * w * c];
        for_each_tap((b, h, w, c), |col, pix| {
            for (d, s) in gx[pix..pix + c].iter_mut().zip(&g[col..col + c]) {
                *d += s;
            }
        });
        Ok(Some(Tensor::from_vec(gx, (b, h, w, c), arg.device())?))
    }
}

/// One 3 × 3 / stride 2 / padding 1 convolution of an NHWC map `x` `[B, H, W, Cin]` with a
/// candle-layout `weight` `[Cout, Cin, 3, 3]` and `bias` `[Cout]`: `[B, OH, OW, Cout]`.
pub(crate) fn conv_nhwc(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    let (b, h, w, cin) = x.dims4()?;
    let cout = weight.dim(0)?;
    let (oh, ow) = (out_side(h), out_side(w));
    let cols = x.contiguous()?.apply_op1(Im2Col)?;
    // [Cout, Cin, ky, kx] → [(ky, kx, Cin), Cout], the column order of the patches.
    let wm = weight
        .permute((2, 3, 1, 0))?
        .contiguous()?
        .reshape((K * K * cin, cout))?;
    let y = (cols.matmul(&wm)? + nestdex_nn::rows(bias, b * oh * ow)?)?;
    y.reshape((b, oh, ow, cout))
}
