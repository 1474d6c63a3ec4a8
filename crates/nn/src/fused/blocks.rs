//! Whole transformer pieces as single differentiable operations: a fully connected layer, the
//! scaled dot-product attention of all heads, and an affine layer norm.
//!
//! candle's backward pass gives every node of the graph a zero-filled gradient buffer and adds
//! the node's contribution into it, reshapes and transposes included. A fully connected layer
//! written with candle's primitives is seven such nodes (flatten, transpose, product, the bias
//! rows, the sum, the reshape back); multi-head attention is another dozen, with the head split
//! copied both ways. Each operation here is one node: its forward pass writes the result with
//! faer matrix products over the operands' own row-major layouts (a head is a column block of
//! `[B, T, D]`, nothing is split or copied), and its backward pass computes every operand's
//! gradient in one go. Attention keeps its probabilities for the backward pass.
//!
//! They run on contiguous f32 CPU tensors; anything else takes candle's composite path with the
//! same values (tested below against candle's own gradients and against finite differences).

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, D, DType, Layout, Result, Shape, Storage, Tensor};
use faer::{Accum, MatMut, MatRef, Par};

use super::{cpu_f32, row_stats};

fn err(msg: String) -> candle_core::Error {
    candle_core::Error::Msg(msg)
}

fn rm(data: &[f32], rows: usize, cols: usize) -> MatRef<'_, f32> {
    MatRef::from_row_major_slice(data, rows, cols)
}

fn rm_mut(data: &mut [f32], rows: usize, cols: usize) -> MatMut<'_, f32> {
    MatMut::from_row_major_slice_mut(data, rows, cols)
}

/// `dst ← (add ? dst : 0) + alpha · a · b`, single-threaded: training is data-parallel over
/// shards, one shard per thread (see `nestdex_act`'s training loop).
fn gemm(dst: MatMut<'_, f32>, add: bool, a: MatRef<'_, f32>, b: MatRef<'_, f32>, alpha: f32) {
    let accum = if add { Accum::Add } else { Accum::Replace };
    crate::matmul_f32(dst, accum, a, b, alpha, Par::Seq);
}

/// Runs `f` on the contiguous f32 CPU data of each tensor.
fn with_data<const N: usize, R>(
    what: &str,
    tensors: [&Tensor; N],
    f: impl FnOnce([&[f32]; N]) -> R,
) -> Result<R> {
    let guards = tensors.map(|t| t.storage_and_layout());
    let mut data: [&[f32]; N] = [&[]; N];
    for (slot, (storage, layout)) in data.iter_mut().zip(&guards) {
        let Storage::Cpu(cpu) = &**storage else {
            return Err(err(format!("{what}: CPU tensors only")));
        };
        *slot = cpu_f32(what, cpu, layout)?;
    }
    Ok(f(data))
}

fn fusable(tensors: &[&Tensor]) -> bool {
    tensors
        .iter()
        .all(|t| t.device().is_cpu() && t.dtype() == DType::F32 && t.is_contiguous())
}

fn tensor(data: Vec<f32>, shape: &Shape, like: &Tensor) -> Result<Tensor> {
    Tensor::from_vec(data, shape.clone(), like.device())
}

// ---------------------------------------------------------------------------------------------
// y = x Wᵀ + b over the last dimension.

/// `y = x Wᵀ + b`; `transposed`: the weight operand is Wᵀ, `[in, out]` (a frozen layer's
/// copy, whose product faer runs without repacking the weight on every call).
#[derive(Clone, Copy, Debug)]
struct Linear {
    transposed: bool,
}

impl Linear {
    /// (out, in) of the weight operand.
    fn dims(&self, w: &Shape) -> Result<(usize, usize)> {
        let (a, b) = w.dims2()?;
        Ok(if self.transposed { (b, a) } else { (a, b) })
    }

    /// The weight as the `[in, out]` right-hand factor of `x · Wᵀ`.
    fn rhs<'a>(&self, w: &'a [f32], out: usize, inp: usize) -> MatRef<'a, f32> {
        if self.transposed {
            rm(w, inp, out)
        } else {
            rm(w, out, inp).transpose()
        }
    }
}

impl CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "nestdex-linear"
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
        let (x, w, b) = (
            cpu_f32("linear", s1, l1)?,
            cpu_f32("linear", s2, l2)?,
            cpu_f32("linear", s3, l3)?,
        );
        let (out, inp) = self.dims(l2.shape())?;
        let x_dims = l1.shape().dims();
        if x_dims.last() != Some(&inp) || b.len() != out {
            return Err(err(format!(
                "linear: input {x_dims:?}, weight [{out}, {inp}], bias [{}]",
                b.len()
            )));
        }
        let n = x.len() / inp;
        let mut y = Vec::with_capacity(n * out);
        for _ in 0..n {
            y.extend_from_slice(b);
        }
        gemm(
            rm_mut(&mut y, n, out),
            true,
            rm(x, n, inp),
            self.rhs(w, out, inp),
            1.0,
        );
        let mut dims = x_dims.to_vec();
        if let Some(last) = dims.last_mut() {
            *last = out;
        }
        Ok((CpuStorage::F32(y), Shape::from(dims)))
    }

    #[allow(clippy::type_complexity)]
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = grad.contiguous()?;
        let (out, inp) = self.dims(w.shape())?;
        let (dx, dw, db) = with_data("linear backward", [x, w, &g], |[x, w, g]| {
            let n = x.len() / inp;
            let mut dx = vec![0f32; n * inp];
            gemm(
                rm_mut(&mut dx, n, inp),
                false,
                rm(g, n, out),
                self.rhs(w, out, inp).transpose(),
                1.0,
            );
            // dW = gᵀ x, [out, in]; for a transposed operand its transpose xᵀ g, [in, out].
            let mut dw = vec![0f32; out * inp];
            if self.transposed {
                gemm(
                    rm_mut(&mut dw, inp, out),
                    false,
                    rm(x, n, inp).transpose(),
                    rm(g, n, out),
                    1.0,
                );
            } else {
                gemm(
                    rm_mut(&mut dw, out, inp),
                    false,
                    rm(g, n, out).transpose(),
                    rm(x, n, inp),
                    1.0,
                );
            }
            let mut db = vec![0f32; out];
            for row in g.chunks_exact(out) {
                for (s, v) in db.iter_mut().zip(row) {
                    *s += v;
                }
            }
            (dx, dw, db)
        })?;
        Ok((
            Some(tensor(dx, x.shape(), x)?),
            Some(tensor(dw, w.shape(), w)?),
            Some(tensor(db, b.shape(), b)?),
        ))
    }
}

/// `x Wᵀ + b` over the last dimension of `x` (any rank), with `weight` `[out, in]` and `bias`
/// `[out]`, differentiable. One fused operation each way on contiguous f32 CPU tensors;
/// otherwise candle's composite (a flattened product plus the bias as rows, see [`crate::rows`]).
pub fn linear(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    linear_any(x, weight, bias, false)
}

/// [`linear`] with the weight given transposed, `weight_t` `[in, out]` (what a frozen layer
/// keeps for inference: faer then multiplies without repacking the weight on every call).
pub fn linear_transposed(x: &Tensor, weight_t: &Tensor, bias: &Tensor) -> Result<Tensor> {
    linear_any(x, weight_t, bias, true)
}

fn linear_any(x: &Tensor, weight: &Tensor, bias: &Tensor, transposed: bool) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let Some((&in_dim, lead)) = dims.split_last() else {
        return Err(err("linear layer on a scalar".into()));
    };
    let op = Linear { transposed };
    let (out_dim, w_in) = op.dims(weight.shape())?;
    if w_in != in_dim || bias.dims() != [out_dim] {
        return Err(err(format!(
            "linear: input {dims:?}, weight {:?}{}, bias {:?}",
            weight.dims(),
            if transposed { " (transposed)" } else { "" },
            bias.dims()
        )));
    }
    if fusable(&[x, weight, bias]) {
        return x.apply_op3(weight, bias, op);
    }
    let n: usize = lead.iter().product();
    let wt = if transposed {
        weight.clone()
    } else {
        weight.t()?
    };
    let y = x.reshape((n, in_dim))?.matmul(&wt)?;
    let y = (y + crate::rows(bias, n)?)?;
    let mut shape = lead.to_vec();
    shape.push(out_dim);
    y.reshape(shape)
}

// ---------------------------------------------------------------------------------------------
// Multi-head scaled dot-product attention on [B, T, D] operands.

#[derive(Debug)]
struct Attention {
    heads: usize,
    scale: f32,
    /// The forward pass's probabilities, [B, heads, Tq, Tk], for the backward pass.
    probs: Mutex<Vec<f32>>,
}

/// The shapes of one attention call: batch, query rows, key rows, model width.
#[derive(Clone, Copy, Debug)]
struct Dims {
    b: usize,
    tq: usize,
    tk: usize,
    d: usize,
}

impl Dims {
    fn of(q: &Shape, k: &Shape, v: &Shape, heads: usize) -> Result<Self> {
        let (b, tq, d) = q.dims3()?;
        let (bk, tk, dk) = k.dims3()?;
        if (bk, tk, dk) != v.dims3()? || bk != b || dk != d || heads == 0 || d % heads != 0 {
            return Err(err(format!(
                "attention: query {q:?}, key {k:?}, value {v:?}, {heads} heads"
            )));
        }
        Ok(Dims { b, tq, tk, d })
    }
}

impl CustomOp3 for Attention {
    fn name(&self) -> &'static str {
        "nestdex-attention"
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
        let Dims { b, tq, tk, d } = Dims::of(l1.shape(), l2.shape(), l3.shape(), self.heads)?;
        let (q, k, v) = (
            cpu_f32("attention", s1, l1)?,
            cpu_f32("attention", s2, l2)?,
            cpu_f32("attention", s3, l3)?,
        );
        let hd = d / self.heads;
        let mut out = vec![0f32; b * tq * d];
        let mut probs = vec![0f32; b * self.heads * tq * tk];
        for (bi, pb) in probs.chunks_exact_mut(self.heads * tq * tk).enumerate() {
            let qb = rm(&q[bi * tq * d..(bi + 1) * tq * d], tq, d);
            let kb = rm(&k[bi * tk * d..(bi + 1) * tk * d], tk, d);
            let vb = rm(&v[bi * tk * d..(bi + 1) * tk * d], tk, d);
            let ob = &mut out[bi * tq * d..(bi + 1) * tq * d];
            for (h, p) in pb.chunks_exact_mut(tq * tk).enumerate() {
                let cols = h * hd;
                gemm(
                    rm_mut(p, tq, tk),
                    false,
                    qb.subcols(cols, hd),
                    kb.subcols(cols, hd).transpose(),
                    1.0,
                );
                p.chunks_exact_mut(tk)
                    .for_each(|row| super::softmax_row_scaled(row, self.scale));
                gemm(
                    rm_mut(ob, tq, d).subcols_mut(cols, hd),
                    false,
                    rm(p, tq, tk),
                    vb.subcols(cols, hd),
                    1.0,
                );
            }
        }
        *self
            .probs
            .lock()
            .map_err(|_| err("attention: poisoned state".into()))? = probs;
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    #[allow(clippy::type_complexity)]
    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = grad.contiguous()?;
        let Dims { b, tq, tk, d } = Dims::of(q.shape(), k.shape(), v.shape(), self.heads)?;
        let hd = d / self.heads;
        let probs = self
            .probs
            .lock()
            .map_err(|_| err("attention: poisoned state".into()))?;
        if probs.len() != b * self.heads * tq * tk {
            return Err(err("attention backward: no forward pass recorded".into()));
        }
        let (dq, dk, dv) = with_data("attention backward", [q, k, v, &g], |[q, k, v, g]| {
            let (mut dq, mut dk, mut dv) = (
                vec![0f32; b * tq * d],
                vec![0f32; b * tk * d],
                vec![0f32; b * tk * d],
            );
            let mut ds = vec![0f32; tq * tk];
            for bi in 0..b {
                let (qs, ks) = (
                    bi * tq * d..(bi + 1) * tq * d,
                    bi * tk * d..(bi + 1) * tk * d,
                );
                let (qb, kb, vb, gb) = (
                    rm(&q[qs.clone()], tq, d),
                    rm(&k[ks.clone()], tk, d),
                    rm(&v[ks.clone()], tk, d),
                    rm(&g[qs.clone()], tq, d),
                );
                for h in 0..self.heads {
                    let cols = h * hd;
                    let start = (bi * self.heads + h) * tq * tk;
                    let p = &probs[start..start + tq * tk];
                    // dV = Pᵀ dO; dP = dO Vᵀ.
                    gemm(
                        rm_mut(&mut dv[ks.clone()], tk, d).subcols_mut(cols, hd),
                        false,
                        rm(p, tq, tk).transpose(),
                        gb.subcols(cols, hd),
                        1.0,
                    );
                    gemm(
                        rm_mut(&mut ds, tq, tk),
                        false,
                        gb.subcols(cols, hd),
                        vb.subcols(cols, hd).transpose(),
                        1.0,
                    );
                    // dS = scale · P ⊙ (dP − Σⱼ P dP) per row.
                    for (dr, pr) in ds.chunks_exact_mut(tk).zip(p.chunks_exact(tk)) {
                        let dot: f32 = dr.iter().zip(pr).map(|(a, b)| a * b).sum();
                        for (x, &pv) in dr.iter_mut().zip(pr) {
                            *x = self.scale * pv * (*x - dot);
                        }
                    }
                    // dQ = dS K; dK = dSᵀ Q.
                    gemm(
                        rm_mut(&mut dq[qs.clone()], tq, d).subcols_mut(cols, hd),
                        false,
                        rm(&ds, tq, tk),
                        kb.subcols(cols, hd),
                        1.0,
                    );
                    gemm(
                        rm_mut(&mut dk[ks.clone()], tk, d).subcols_mut(cols, hd),
                        false,
                        rm(&ds, tq, tk).transpose(),
                        qb.subcols(cols, hd),
                        1.0,
                    );
                }
            }
            (dq, dk, dv)
        })?;
        Ok((
            Some(tensor(dq, q.shape(), q)?),
            Some(tensor(dk, k.shape(), k)?),
            Some(tensor(dv, v.shape(), v)?),
        ))
    }
}

/// softmax(q kᵀ / √(D / heads)) v for every head, on `q` `[B, Tq, D]` and `k`, `v`
/// `[B, Tk, D]` whose last dimension holds the heads side by side (head h in columns
/// `h·D/heads ..`); the result is `[B, Tq, D]` in the same layout. Differentiable. One fused
/// operation each way on contiguous f32 CPU tensors; otherwise candle's composite.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    let Dims { b, tq, tk, d } = Dims::of(q.shape(), k.shape(), v.shape(), heads)?;
    let hd = d / heads;
    let scale = 1.0 / (hd as f64).sqrt();
    if fusable(&[q, k, v]) {
        return q.apply_op3(
            k,
            v,
            Attention {
                heads,
                scale: scale as f32,
                probs: Mutex::new(Vec::new()),
            },
        );
    }
    let split = |x: &Tensor, t: usize| -> Result<Tensor> {
        x.reshape((b, t, heads, hd))?.transpose(1, 2)?.contiguous()
    };
    let (qh, kh, vh) = (split(q, tq)?, split(k, tk)?, split(v, tk)?);
    let attn = super::scaled_softmax(&qh.matmul(&kh.t()?)?, scale)?;
    attn.matmul(&vh)?.transpose(1, 2)?.reshape((b, tq, d))
}

// ---------------------------------------------------------------------------------------------
// Layer normalisation with its affine parameters.

#[derive(Clone, Copy, Debug)]
struct LayerNormOp {
    eps: f32,
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "nestdex-layer-norm"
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
        let (x, g, b) = (
            cpu_f32("layer norm", s1, l1)?,
            cpu_f32("layer norm", s2, l2)?,
            cpu_f32("layer norm", s3, l3)?,
        );
        let d = g.len();
        if d == 0 || b.len() != d || l1.shape().dims().last() != Some(&d) {
            return Err(err(format!(
                "layer norm: input {:?}, weight [{d}], bias [{}]",
                l1.shape(),
                b.len()
            )));
        }
        let mut y = vec![0f32; x.len()];
        for (yr, xr) in y.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
            let (mean, inv) = row_stats(xr, self.eps);
            for (((o, &xv), &gv), &bv) in yr.iter_mut().zip(xr).zip(g).zip(b) {
                *o = (xv - mean) * inv * gv + bv;
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    #[allow(clippy::type_complexity)]
    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = grad.contiguous()?;
        let (dx, dg, db) = with_data("layer norm backward", [x, gamma, &dy], |[x, g, dy]| {
            let d = g.len();
            let n = d as f32;
            let mut dx = vec![0f32; x.len()];
            let (mut dg, mut db) = (vec![0f32; d], vec![0f32; d]);
            let mut gh = vec![0f32; d];
            for ((dxr, xr), dyr) in dx
                .chunks_exact_mut(d)
                .zip(x.chunks_exact(d))
                .zip(dy.chunks_exact(d))
            {
                let (mean, inv) = row_stats(xr, self.eps);
                let (mut sum_g, mut sum_gx) = (0f32, 0f32);
                for j in 0..d {
                    let xh = (xr[j] - mean) * inv;
                    dg[j] += dyr[j] * xh;
                    db[j] += dyr[j];
                    gh[j] = dyr[j] * g[j];
                    sum_g += gh[j];
                    sum_gx += gh[j] * xh;
                }
                let (mg, mgx) = (sum_g / n, sum_gx / n);
                for j in 0..d {
                    let xh = (xr[j] - mean) * inv;
                    dxr[j] = (gh[j] - mg - xh * mgx) * inv;
                }
            }
            (dx, dg, db)
        })?;
        Ok((
            Some(tensor(dx, x.shape(), x)?),
            Some(tensor(dg, gamma.shape(), gamma)?),
            Some(tensor(db, beta.shape(), beta)?),
        ))
    }
}

/// Layer normalisation over the last dimension, `γ ⊙ (x − mean) / sqrt(var + eps) + β`
/// (biased variance), differentiable in `x`, `γ` and `β`. One fused operation each way on
/// contiguous f32 CPU tensors; otherwise [`super::standardize`] and `γ`, `β` as rows.
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    let d = x.dim(D::Minus1)?;
    if gamma.dims() != [d] || beta.dims() != [d] {
        return Err(err(format!(
            "layer norm: input {:?}, weight {:?}, bias {:?}",
            x.dims(),
            gamma.dims(),
            beta.dims()
        )));
    }
    if fusable(&[x, gamma, beta]) {
        return x.apply_op3(gamma, beta, LayerNormOp { eps: eps as f32 });
    }
    let dims = x.dims().to_vec();
    let n = x.elem_count() / d;
    let xhat = super::standardize(&x.reshape((n, d))?.contiguous()?, eps)?;
    ((xhat * crate::rows(gamma, n)?)? + crate::rows(beta, n)?)?.reshape(dims)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn var(shape: &[usize], salt: f64, amplitude: f64) -> Var {
        let n: usize = shape.iter().product();
        let t = Tensor::arange(0f32, n as f32, &Device::Cpu)
            .unwrap()
            .affine(0.731, salt)
            .unwrap()
            .sin()
            .unwrap()
            .affine(amplitude, 0.0)
            .unwrap()
            .reshape(shape)
            .unwrap();
        Var::from_tensor(&t).unwrap()
    }

    fn max_abs(t: &Tensor) -> f32 {
        t.abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    /// Values, and the gradient of Σ probe ⊙ y for every operand, of the fused operation and of
    /// the same function written with candle's own primitives agree: values to 1e-5, gradients
    /// to 1e-4 of the largest.
    fn same_as_candle(
        vars: &[Var],
        fused: impl Fn(&[Tensor]) -> Tensor,
        reference: impl Fn(&[Tensor]) -> Tensor,
    ) {
        let t: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let (yf, yr) = (fused(&t), reference(&t));
        assert_eq!(yf.dims(), yr.dims());
        let probe = Tensor::arange(0f32, yf.elem_count() as f32, &Device::Cpu)
            .unwrap()
            .cos()
            .unwrap()
            .reshape(yf.shape())
            .unwrap();
        let diff = max_abs(&(&yf - &yr).unwrap());
        assert!(diff < 1e-5, "values differ by {diff}");
        let gf = (yf * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gr = (yr * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for (i, v) in vars.iter().enumerate() {
            let (a, b) = (
                gf.get(v.as_tensor()).unwrap(),
                gr.get(v.as_tensor()).unwrap(),
            );
            let scale = max_abs(b);
            assert!(
                scale > 1e-3,
                "operand {i}: the reference gradient is trivial"
            );
            let diff = max_abs(&(a - b).unwrap());
            assert!(
                diff <= 1e-4 * scale.max(1.0),
                "operand {i}: gradients differ by {diff}"
            );
        }
    }

    #[test]
    fn linear_matches_candle() {
        let vars = [
            var(&[3, 4, 6], 0.1, 1.0),
            var(&[5, 6], 0.7, 1.0),
            var(&[5], 1.3, 1.0),
        ];
        same_as_candle(
            &vars,
            |t| linear(&t[0], &t[1], &t[2]).unwrap(),
            |t| {
                t[0].broadcast_matmul(&t[1].t().unwrap())
                    .unwrap()
                    .broadcast_add(&t[2])
                    .unwrap()
            },
        );
        // The transposed-weight form: the same values and gradients (its weight gradient
        // transposed).
        same_as_candle(
            &vars,
            |t| linear_transposed(&t[0], &t[1].t().unwrap().contiguous().unwrap(), &t[2]).unwrap(),
            |t| {
                t[0].broadcast_matmul(&t[1].t().unwrap())
                    .unwrap()
                    .broadcast_add(&t[2])
                    .unwrap()
            },
        );
        // A strided input takes the composite path, with the same values.
        let (x, w, b) = (
            vars[0].as_tensor(),
            vars[1].as_tensor(),
            vars[2].as_tensor(),
        );
        let xt = x
            .transpose(0, 1)
            .unwrap()
            .contiguous()
            .unwrap()
            .transpose(0, 1)
            .unwrap();
        assert!(!xt.is_contiguous());
        let d = max_abs(&(linear(&xt, w, b).unwrap() - linear(x, w, b).unwrap()).unwrap());
        assert!(d < 1e-6, "{d}");
    }

    /// Multi-head attention written with candle's primitives: split the heads, softmax of the
    /// scaled scores, merge.
    fn reference_attention(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Tensor {
        let (b, tq, d) = q.dims3().unwrap();
        let tk = k.dim(1).unwrap();
        let hd = d / heads;
        let split = |x: &Tensor, t: usize| {
            x.reshape((b, t, heads, hd))
                .unwrap()
                .transpose(1, 2)
                .unwrap()
                .contiguous()
                .unwrap()
        };
        let s = (split(q, tq).matmul(&split(k, tk).t().unwrap()).unwrap() / (hd as f64).sqrt())
            .unwrap();
        candle_nn::ops::softmax(&s, D::Minus1)
            .unwrap()
            .matmul(&split(v, tk))
            .unwrap()
            .transpose(1, 2)
            .unwrap()
            .reshape((b, tq, d))
            .unwrap()
    }

    #[test]
    fn attention_matches_candle() {
        // Cross-attention shapes (Tq ≠ Tk), two heads, scores of a few units.
        let vars = [
            var(&[2, 5, 8], 0.2, 2.0),
            var(&[2, 3, 8], 0.9, 1.5),
            var(&[2, 3, 8], 1.7, 1.0),
        ];
        same_as_candle(
            &vars,
            |t| attention(&t[0], &t[1], &t[2], 2).unwrap(),
            |t| reference_attention(&t[0], &t[1], &t[2], 2),
        );
    }

    #[test]
    fn layer_norm_matches_candle() {
        let vars = [
            var(&[3, 4, 6], 0.4, 3.0),
            var(&[6], 0.5, 1.0),
            var(&[6], 2.1, 1.0),
        ];
        same_as_candle(
            &vars,
            |t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
            |t| candle_nn::ops::layer_norm_slow(&t[0], &t[1], &t[2], 1e-5).unwrap(),
        );
    }

    /// Each fused backward pass against central finite differences of its own forward pass.
    #[test]
    fn gradients_match_finite_differences() {
        type Op = Box<dyn Fn(&[Tensor]) -> Tensor>;
        let cases: [(&str, Vec<Vec<usize>>, Op); 3] = [
            (
                "linear",
                vec![vec![2, 3, 4], vec![3, 4], vec![3]],
                Box::new(|t| linear(&t[0], &t[1], &t[2]).unwrap()),
            ),
            (
                "attention",
                vec![vec![2, 3, 4], vec![2, 4, 4], vec![2, 4, 4]],
                Box::new(|t| attention(&t[0], &t[1], &t[2], 2).unwrap()),
            ),
            (
                "layer norm",
                vec![vec![2, 3, 4], vec![4], vec![4]],
                Box::new(|t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap()),
            ),
        ];
        for (name, shapes, f) in &cases {
            let vars: Vec<Var> = shapes
                .iter()
                .enumerate()
                .map(|(i, s)| var(s, 0.3 + i as f64, 2.0))
                .collect();
            let values: Vec<Vec<f32>> = vars
                .iter()
                .map(|v| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
                .collect();
            let tensors = |vals: &[Vec<f32>]| -> Vec<Tensor> {
                vals.iter()
                    .zip(shapes)
                    .map(|(v, s)| Tensor::from_vec(v.clone(), s.as_slice(), &Device::Cpu).unwrap())
                    .collect()
            };
            let y0 = f(&tensors(&values));
            let probe: Vec<f64> = (0..y0.elem_count())
                .map(|i| (i as f64 * 0.37).cos())
                .collect();
            let loss = |vals: &[Vec<f32>]| -> f64 {
                let y: Vec<f32> = f(&tensors(vals)).flatten_all().unwrap().to_vec1().unwrap();
                y.iter().zip(&probe).map(|(a, p)| f64::from(*a) * p).sum()
            };
            let p = Tensor::from_vec(
                probe.iter().map(|&v| v as f32).collect::<Vec<_>>(),
                y0.shape(),
                &Device::Cpu,
            )
            .unwrap();
            let direct: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
            let grads = (f(&direct) * p)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let h = 1e-2f32;
            for (vi, v) in vars.iter().enumerate() {
                let g: Vec<f32> = grads
                    .get(v.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                for i in 0..values[vi].len() {
                    let (mut up, mut down) = (values.clone(), values.clone());
                    up[vi][i] += h;
                    down[vi][i] -= h;
                    let fd = (loss(&up) - loss(&down)) / (2.0 * f64::from(h));
                    assert!(
                        (fd - f64::from(g[i])).abs() < 3e-3 * (1.0 + fd.abs()),
                        "{name}: operand {vi} element {i}: finite difference {fd}, backward {}",
                        g[i]
                    );
                }
            }
        }
    }
}
