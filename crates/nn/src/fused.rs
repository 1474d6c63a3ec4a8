//! Fused CPU kernels with hand-written backward passes for the transformer's element-wise
//! pieces: a scaled softmax over the last dimension, ReLU, and layer normalisation's
//! standardisation; and whole pieces of a layer as one operation each ([`linear`],
//! [`attention`], [`layer_norm`]: see their module's notes).
//!
//! candle differentiates these as chains of primitive operations: its softmax takes the row
//! maximum (whose backward compares every element with it), divides by the row sum (whose
//! backward squares the divisor over the whole tensor), and every intermediate tensor gets a
//! zero-filled gradient buffer that the chain then adds into. In a training step of the tiny
//! outer policy at H = 100 those comparisons, squares, fills and adds took about a third of the
//! backward pass (`docs/benchmarks.md`). Each kernel here is one custom operation forwards and
//! one backwards. They run on contiguous f32 CPU tensors; anything else (another device, another
//! dtype) takes candle's composite path, with the same values.

mod blocks;

pub use blocks::{attention, layer_norm, linear, linear_transposed};

/// e^x for x ≤ 0 (softmax arguments after subtracting the row maximum), branch-free, with no
/// library call, so loops over it vectorise: 2^(x·log₂e) split into the nearest integer power
/// and a degree-6 Taylor polynomial for the fraction in [−½, ½] (relative error below 2e-6,
/// mostly from rounding x·log₂e in f32). Arguments below −87 give about 2^−126, never a
/// subnormal.
#[inline]
pub fn exp_neg(x: f32) -> f32 {
    // Adding and subtracting 1.5 · 2²³ rounds to the nearest integer (|t| < 2²²) without the
    // `roundf` call that `f32::round` is on x86-64's baseline instruction set.
    const ROUND: f32 = 12_582_912.0;
    let t = (x * std::f32::consts::LOG2_E).max(-125.5);
    let i = (t + ROUND) - ROUND;
    let f = t - i;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11
                    + f * (0.009_618_129 + f * (0.001_333_355_8 + f * 0.000_154_035_3)))));
    f32::from_bits(((i as i32 + 127) as u32) << 23) * p
}

/// softmax(scale · x) of one row in place, with [`exp_neg`].
pub(crate) fn softmax_row_scaled(row: &mut [f32], scale: f32) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    for v in row.iter_mut() {
        *v = exp_neg((*v - max) * scale);
    }
    let inv = 1.0 / row.iter().sum::<f32>();
    row.iter_mut().for_each(|v| *v *= inv);
}

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, D, DType, Layout, Result, Shape, Tensor,
};

fn cpu_f32<'a>(what: &str, storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        return Err(candle_core::Error::Msg(format!("{what}: f32 only")));
    };
    let Some((a, b)) = layout.contiguous_offsets() else {
        return Err(candle_core::Error::Msg(format!(
            "{what}: contiguous input only"
        )));
    };
    Ok(&data[a..b])
}

/// Whether `x` can take the fused kernels (a contiguous f32 tensor on the CPU, rank ≥ 1).
fn fusable(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == DType::F32 && x.rank() >= 1 && x.is_contiguous()
}

fn last_dim(shape: &Shape) -> Result<usize> {
    shape
        .dims()
        .last()
        .copied()
        .filter(|&d| d > 0)
        .ok_or_else(|| candle_core::Error::Msg("fused kernel: empty last dimension".into()))
}

/// Runs `row(out_row, input_rows)` over every last-dimension row of `N` contiguous f32
/// inputs of one length (a kernel's operands: forwards x; backwards the saved tensors and the
/// incoming gradient), into a fresh output of the first input's shape.
fn map_rows<const N: usize>(
    what: &str,
    inputs: [(&CpuStorage, &Layout); N],
    mut row: impl FnMut(&mut [f32], [&[f32]; N]),
) -> Result<(CpuStorage, Shape)> {
    let shape = inputs[0].1.shape().clone();
    let d = last_dim(&shape)?;
    let mut data: [&[f32]; N] = [&[]; N];
    for (slot, (storage, layout)) in data.iter_mut().zip(inputs) {
        *slot = cpu_f32(what, storage, layout)?;
    }
    if data.iter().any(|x| x.len() != data[0].len()) {
        return Err(candle_core::Error::Msg(format!(
            "{what}: operands of different sizes"
        )));
    }
    let mut out = vec![0f32; data[0].len()];
    for (r, o) in out.chunks_exact_mut(d).enumerate() {
        row(o, data.map(|x| &x[r * d..(r + 1) * d]));
    }
    Ok((CpuStorage::F32(out), shape))
}

// ---------------------------------------------------------------------------------------------
// softmax(scale · x) over the last dimension.

#[derive(Clone, Copy, Debug)]
struct ScaledSoftmax {
    scale: f32,
}

impl CustomOp1 for ScaledSoftmax {
    fn name(&self) -> &'static str {
        "nestdex-scaled-softmax"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_rows("softmax", [(storage, layout)], |yr, [xr]| {
            yr.copy_from_slice(xr);
            softmax_row_scaled(yr, self.scale);
        })
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        Ok(Some(res.apply_op2_no_bwd(
            &g,
            &SoftmaxGrad { scale: self.scale },
        )?))
    }
}

/// dx = scale · y ⊙ (dy − Σ dy ⊙ y) per row, from (y, dy).
#[derive(Clone, Copy, Debug)]
struct SoftmaxGrad {
    scale: f32,
}

impl CustomOp2 for SoftmaxGrad {
    fn name(&self) -> &'static str {
        "nestdex-scaled-softmax-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        map_rows("softmax backward", [(s1, l1), (s2, l2)], |o, [yr, gr]| {
            let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
            for ((o, &yv), &gv) in o.iter_mut().zip(yr).zip(gr) {
                *o = self.scale * yv * (gv - dot);
            }
        })
    }
}

/// softmax(scale · x) over the last dimension, differentiable. On a contiguous f32 CPU tensor
/// and a positive `scale`, one fused kernel each way; otherwise candle's `softmax` of
/// `x · scale`.
pub fn scaled_softmax(x: &Tensor, scale: f64) -> Result<Tensor> {
    if fusable(x) && scale > 0.0 {
        x.apply_op1(ScaledSoftmax {
            scale: scale as f32,
        })
    } else {
        candle_nn::ops::softmax(&(x * scale)?, D::Minus1)
    }
}

// ---------------------------------------------------------------------------------------------
// ReLU.

#[derive(Clone, Copy, Debug)]
struct Relu;

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "nestdex-relu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32("relu", storage, layout)?;
        let y: Vec<f32> = x.iter().map(|&v| v.max(0.0)).collect();
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        Ok(Some(res.apply_op2_no_bwd(&g, &ReluGrad)?))
    }
}

/// dx = dy where y > 0, from (y, dy).
#[derive(Clone, Copy, Debug)]
struct ReluGrad;

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "nestdex-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let y = cpu_f32("relu backward", s1, l1)?;
        let g = cpu_f32("relu backward", s2, l2)?;
        let dx: Vec<f32> = y
            .iter()
            .zip(g)
            .map(|(&y, &g)| if y > 0.0 { g } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// max(x, 0), differentiable (the gradient is 0 where x ≤ 0, as candle's). One fused kernel
/// each way on a contiguous f32 CPU tensor; otherwise candle's `relu`.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    if fusable(x) {
        x.apply_op1(Relu)
    } else {
        x.relu()
    }
}

// ---------------------------------------------------------------------------------------------
// Layer normalisation's standardisation (x − mean) / sqrt(var + eps) over the last dimension.

#[derive(Clone, Copy, Debug)]
struct Standardize {
    eps: f32,
}

/// Mean and 1 / sqrt(var + eps) of one row.
fn row_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

impl CustomOp1 for Standardize {
    fn name(&self) -> &'static str {
        "nestdex-standardize"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_rows("layer norm", [(storage, layout)], |yr, [xr]| {
            let (mean, inv) = row_stats(xr, self.eps);
            for (o, &v) in yr.iter_mut().zip(xr) {
                *o = (v - mean) * inv;
            }
        })
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        Ok(Some(arg.apply_op3_no_bwd(
            res,
            &g,
            &StandardizeGrad { eps: self.eps },
        )?))
    }
}

/// dx = (dŷ − mean(dŷ) − ŷ · mean(dŷ ⊙ ŷ)) / σ per row, from (x, ŷ, dŷ).
#[derive(Clone, Copy, Debug)]
struct StandardizeGrad {
    eps: f32,
}

impl CustomOp3 for StandardizeGrad {
    fn name(&self) -> &'static str {
        "nestdex-standardize-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let n = last_dim(l1.shape())? as f32;
        map_rows(
            "layer norm backward",
            [(s1, l1), (s2, l2), (s3, l3)],
            |o, [xr, yr, gr]| {
                let (_, inv) = row_stats(xr, self.eps);
                let mean_g = gr.iter().sum::<f32>() / n;
                let mean_gy = gr.iter().zip(yr).map(|(a, b)| a * b).sum::<f32>() / n;
                for ((o, &yv), &gv) in o.iter_mut().zip(yr).zip(gr) {
                    *o = (gv - mean_g - yv * mean_gy) * inv;
                }
            },
        )
    }
}

/// (x − mean) / sqrt(var + eps) over the last dimension (biased variance, as layer norm),
/// differentiable. One fused kernel each way on a contiguous f32 CPU tensor; otherwise
/// candle's composite operations.
pub fn standardize(x: &Tensor, eps: f64) -> Result<Tensor> {
    if fusable(x) {
        return x.apply_op1(Standardize { eps: eps as f32 });
    }
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// A [4, 7] input with values spread over about ±3, not symmetric.
    fn input() -> Var {
        let x = Tensor::arange(0f32, 28.0, &Device::Cpu)
            .unwrap()
            .reshape((4, 7))
            .unwrap();
        let x = ((x * 1.37).unwrap().sin().unwrap() * 3.0).unwrap();
        Var::from_tensor(&(x + 0.2).unwrap()).unwrap()
    }

    /// A fixed probe, so the loss Σ probe ⊙ f(x) has a gradient that differs per element.
    fn probe() -> Tensor {
        Tensor::arange(0f32, 28.0, &Device::Cpu)
            .unwrap()
            .reshape((4, 7))
            .unwrap()
            .cos()
            .unwrap()
    }

    /// Values and gradients of `fused` equal those of candle's own composite `reference`.
    fn same_as_candle(fused: impl Fn(&Tensor) -> Tensor, reference: impl Fn(&Tensor) -> Tensor) {
        let x = input();
        let (yf, yr) = (fused(x.as_tensor()), reference(x.as_tensor()));
        let diff = |a: &Tensor, b: &Tensor| -> f32 {
            (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar()
                .unwrap()
        };
        assert!(diff(&yf, &yr) < 1e-5, "values differ by {}", diff(&yf, &yr));
        let gf = (yf * probe())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gr = (yr * probe())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let (gf, gr) = (
            gf.get(x.as_tensor()).unwrap(),
            gr.get(x.as_tensor()).unwrap(),
        );
        let big: f32 = gr.abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(big > 1e-2, "the reference gradient is not trivial");
        assert!(diff(gf, gr) < 1e-4, "gradients differ by {}", diff(gf, gr));
    }

    #[test]
    fn scaled_softmax_matches_candle() {
        for scale in [1.0, 0.125, 2.5] {
            same_as_candle(
                |x| scaled_softmax(x, scale).unwrap(),
                |x| candle_nn::ops::softmax(&(x * scale).unwrap(), D::Minus1).unwrap(),
            );
        }
        // Rows sum to one, and a strided input takes candle's path with the same values.
        let x = input();
        let y = scaled_softmax(x.as_tensor(), 0.5).unwrap();
        let sums: Vec<f32> = y.sum(1).unwrap().to_vec1().unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-6), "{sums:?}");
        let t = x.as_tensor().t().unwrap();
        assert!(!t.is_contiguous());
        let a: Vec<f32> = scaled_softmax(&t, 0.5)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let b: Vec<f32> = scaled_softmax(&t.contiguous().unwrap(), 0.5)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!(a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn exp_neg_is_accurate_and_never_subnormal() {
        for k in 0..4000 {
            let x = -(k as f32) * 0.05;
            let (a, b) = (exp_neg(x), x.exp());
            if b > 1e-30 {
                assert!(
                    ((a - b) / b).abs() < 2e-7 * (1.0 + x.abs()),
                    "x = {x}: {a} vs {b}"
                );
            }
            assert!(a.is_normal(), "x = {x}: {a}");
        }
        assert_eq!(exp_neg(0.0), 1.0);
        // Halfway cases of the rounding and the far tail.
        for x in [
            -0.5 * std::f32::consts::LN_2,
            -1.5 * std::f32::consts::LN_2,
            -1e4,
            f32::MIN,
        ] {
            let (a, b) = (exp_neg(x), x.exp());
            assert!(
                a.is_normal() && (b < 1e-30 || ((a - b) / b).abs() < 2e-6),
                "{x}: {a} vs {b}"
            );
        }
    }

    #[test]
    fn relu_matches_candle() {
        same_as_candle(|x| relu(x).unwrap(), |x| x.relu().unwrap());
    }

    #[test]
    fn standardize_matches_candle() {
        let eps = 1e-5;
        same_as_candle(
            |x| standardize(x, eps).unwrap(),
            |x| {
                let mean = x.mean_keepdim(1).unwrap();
                let xc = x.broadcast_sub(&mean).unwrap();
                let var = xc.sqr().unwrap().mean_keepdim(1).unwrap();
                xc.broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
                    .unwrap()
            },
        );
    }

    /// The fused backward passes against central finite differences of the fused forwards.
    #[test]
    fn gradients_match_finite_differences() {
        type Op = Box<dyn Fn(&Tensor) -> Tensor>;
        let fs: [(&str, Op); 3] = [
            ("softmax", Box::new(|x| scaled_softmax(x, 0.7).unwrap())),
            ("relu", Box::new(|x| relu(x).unwrap())),
            ("standardize", Box::new(|x| standardize(x, 1e-5).unwrap())),
        ];
        let x0: Vec<f64> = input()
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_vec1()
            .unwrap();
        let p: Vec<f64> = probe()
            .flatten_all()
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_vec1()
            .unwrap();
        for (name, f) in &fs {
            let loss = |v: &[f64]| -> f64 {
                let x = Tensor::from_vec(
                    v.iter().map(|&a| a as f32).collect::<Vec<_>>(),
                    (4, 7),
                    &Device::Cpu,
                )
                .unwrap();
                let y: Vec<f32> = f(&x).flatten_all().unwrap().to_vec1().unwrap();
                y.iter().zip(&p).map(|(a, b)| f64::from(*a) * b).sum()
            };
            let x = input();
            let y = f(x.as_tensor());
            let g = (y * probe())
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g: Vec<f32> = g
                .get(x.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let h = 1e-2;
            for i in 0..x0.len() {
                // ReLU's kink: skip elements within a step of zero.
                if *name == "relu" && x0[i].abs() < 2.0 * h {
                    continue;
                }
                let (mut up, mut down) = (x0.clone(), x0.clone());
                up[i] += h;
                down[i] -= h;
                let fd = (loss(&up) - loss(&down)) / (2.0 * h);
                assert!(
                    (fd - f64::from(g[i])).abs() < 2e-3,
                    "{name}: element {i}: finite difference {fd}, backward {}",
                    g[i]
                );
            }
        }
    }
}
