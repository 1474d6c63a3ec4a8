//! Transformer building blocks with a differentiable training path and a fused inference path.
//!
//! candle 0.11's fused `layer_norm` and `softmax_last_dim` have no backward pass (gradients stop
//! there silently), so every block takes `train`: `true` uses the differentiable forms, `false`
//! the fused kernels. Both compute the same function (a test checks it).
//!
//! **No parameter is broadcast in the training graph.** candle differentiates a broadcast by
//! summing the gradient over the broadcast dimensions, and on the CPU a sum over leading
//! dimensions takes a per-element index computation (profiled: a quarter of an outer-policy
//! training step). A parameter used once per row — a bias, a layer norm's γ and β, learned
//! queries — enters instead as the product of a column of ones and the parameter row
//! ([`rows`]), whose gradient is one matrix product; [`Dense`] multiplies a flattened
//! `[N, in]` input by the weight once instead of broadcasting the weight over the batch.

use candle_core::{D, DType, Module, Result, Tensor};
use candle_nn::{Init, VarBuilder, ops};

/// `n` copies of `row` (any shape with `m` elements) as an `[n, m]` tensor, computed as
/// `ones[n, 1] · row[1, m]` so that its gradient is a matrix product rather than a sum over a
/// broadcast dimension.
pub fn rows(row: &Tensor, n: usize) -> Result<Tensor> {
    let m = row.elem_count();
    let ones = Tensor::ones((n, 1), row.dtype(), row.device())?;
    ones.matmul(&row.reshape((1, m))?)
}

/// A fully connected layer `y = x Wᵀ + b` over the last dimension of an input of any rank,
/// with parameters `weight` `[out, in]` and `bias` `[out]` (candle's `Linear` names and
/// initialisation). The input is flattened to `[N, in]`: one matrix product, no broadcast
/// weight, and a bias gradient that is a matrix product too (see the module docs).
#[derive(Clone, Debug)]
pub struct Dense {
    weight: Tensor,
    bias: Tensor,
    /// A frozen layer's detached copy of the weight transposed, `[in, out]` ([`Dense::freeze`]).
    frozen: Option<Tensor>,
}

impl Dense {
    /// A layer `in_dim → out_dim` initialised like `candle_nn::linear`.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Self> {
        let l = candle_nn::linear(in_dim, out_dim, vb)?;
        let bias = match l.bias() {
            Some(b) => b.clone(),
            None => return Err(candle_core::Error::Msg("linear without bias".into())),
        };
        Ok(Dense {
            weight: l.weight().clone(),
            bias,
            frozen: None,
        })
    }

    /// The weight `[out, in]`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `[out]`.
    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// Prepares the layer for inference only: keeps a detached, contiguous copy of the weight
    /// transposed (`[in, out]`), which faer multiplies without repacking the weight on every
    /// call (at batch 1 the repacking was a quarter of the outer policy's inference step,
    /// `docs/benchmarks.md`). From then on the forward pass no longer reaches the weight
    /// variable: a frozen layer does not train, and later changes to the weight are not seen.
    /// Only on the CPU in f32 (elsewhere a no-op).
    pub fn freeze(&mut self) -> Result<()> {
        let w = &self.weight;
        if w.device().is_cpu() && w.dtype() == DType::F32 {
            self.frozen = Some(w.t()?.contiguous()?.detach());
        }
        Ok(())
    }
}

impl Module for Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match &self.frozen {
            Some(wt) => crate::fused::linear_transposed(x, wt, &self.bias),
            None => crate::fused::linear(x, &self.weight, &self.bias),
        }
    }
}

/// Layer normalisation over the last dimension, parameters `weight` (γ) and `bias` (β).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
}

impl LayerNorm {
    /// A layer norm over `dim` features (γ = 1, β = 0 initially).
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(dim, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(dim, "bias", Init::Const(0.0))?,
            eps: 1e-5,
        })
    }

    /// Normalises `x`; `train` selects the differentiable form (on the CPU in f32 both are one
    /// fused operation, [`crate::fused::layer_norm`]).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let cpu_f32 = x.device().is_cpu() && x.dtype() == DType::F32;
        if !train && !cpu_f32 {
            return ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, self.eps);
        }
        crate::fused::layer_norm(
            &x.contiguous()?,
            &self.weight,
            &self.bias,
            f64::from(self.eps),
        )
    }
}

/// Softmax over the last dimension (`train` selects the differentiable form).
pub fn softmax_t(x: &Tensor, train: bool) -> Result<Tensor> {
    if train {
        ops::softmax(x, D::Minus1)
    } else {
        ops::softmax_last_dim(&x.contiguous()?)
    }
}

/// Multi-head attention with separate q/k/v/output projections (`q_proj`, `k_proj`, `v_proj`,
/// `out_proj`).
#[derive(Clone, Debug)]
pub struct MultiHeadAttention {
    q: Dense,
    k: Dense,
    v: Dense,
    o: Dense,
    heads: usize,
    head_dim: usize,
}

impl MultiHeadAttention {
    /// Attention over `dim` features split into `heads` heads (`dim % heads == 0`).
    pub fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(candle_core::Error::Msg(format!(
                "attention: model dimension {dim} is not divisible by {heads} heads"
            )));
        }
        Ok(MultiHeadAttention {
            q: Dense::new(dim, dim, vb.pp("q_proj"))?,
            k: Dense::new(dim, dim, vb.pp("k_proj"))?,
            v: Dense::new(dim, dim, vb.pp("v_proj"))?,
            o: Dense::new(dim, dim, vb.pp("out_proj"))?,
            heads,
            head_dim: dim / heads,
        })
    }

    /// Freezes the four projections for inference ([`Dense::freeze`]).
    pub fn freeze(&mut self) -> Result<()> {
        for l in [&mut self.q, &mut self.k, &mut self.v, &mut self.o] {
            l.freeze()?;
        }
        Ok(())
    }

    /// Attention of `query` [B, Tq, D] over `key` and `value` [B, Tk, D]. On the CPU in f32,
    /// and whenever `train` is set, the heads are one fused operation
    /// ([`crate::fused::attention`]); otherwise candle's fused inference softmax.
    pub fn forward_t(
        &self,
        query: &Tensor,
        key: &Tensor,
        value: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let q = self.q.forward(query)?;
        let k = self.k.forward(key)?;
        let v = self.v.forward(value)?;
        let cpu_f32 = q.device().is_cpu() && q.dtype() == DType::F32;
        let out = if train || cpu_f32 {
            crate::fused::attention(&q, &k, &v, self.heads)?
        } else {
            let (b, tq, d) = q.dims3()?;
            let split = |x: &Tensor| -> Result<Tensor> {
                let (b, t, _) = x.dims3()?;
                x.reshape((b, t, self.heads, self.head_dim))?
                    .transpose(1, 2)?
                    .contiguous()
            };
            let scale = 1.0 / (self.head_dim as f64).sqrt();
            let attn = softmax_t(&(split(&q)?.matmul(&split(&k)?.t()?)? * scale)?, false)?;
            attn.matmul(&split(&v)?)?
                .transpose(1, 2)?
                .reshape((b, tq, d))?
        };
        self.o.forward(&out)
    }
}

/// Position-wise feed-forward: `linear1` → ReLU → `linear2`.
#[derive(Clone, Debug)]
pub struct FeedForward {
    l1: Dense,
    l2: Dense,
}

impl FeedForward {
    /// A feed-forward block `dim → ff → dim`.
    pub fn new(dim: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(FeedForward {
            l1: Dense::new(dim, ff, vb.pp("linear1"))?,
            l2: Dense::new(ff, dim, vb.pp("linear2"))?,
        })
    }

    /// Freezes both layers for inference ([`Dense::freeze`]).
    pub fn freeze(&mut self) -> Result<()> {
        self.l1.freeze()?;
        self.l2.freeze()
    }

    /// Applies the block.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.l2.forward(&crate::fused::relu(&self.l1.forward(x)?)?)
    }
}

/// x [B, T, D] + pos [T, D] for every batch element (pos repeated by [`rows`], so a learned
/// position gets a matrix-product gradient).
fn add_pos(x: &Tensor, pos: Option<&Tensor>) -> Result<Tensor> {
    match pos {
        Some(p) if x.rank() == 3 && p.rank() == 2 => {
            let b = x.dim(0)?;
            x + rows(p, b)?.reshape(x.shape())?
        }
        Some(p) => x.broadcast_add(p),
        None => Ok(x.clone()),
    }
}

/// A post-norm transformer encoder layer (as ACT's): positions are added to queries and keys.
#[derive(Clone, Debug)]
pub struct EncoderLayer {
    attn: MultiHeadAttention,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
}

impl EncoderLayer {
    /// An encoder layer (`self_attn`, `ff`, `norm1`, `norm2`).
    pub fn new(dim: usize, heads: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(EncoderLayer {
            attn: MultiHeadAttention::new(dim, heads, vb.pp("self_attn"))?,
            ff: FeedForward::new(dim, ff, vb.pp("ff"))?,
            norm1: LayerNorm::new(dim, vb.pp("norm1"))?,
            norm2: LayerNorm::new(dim, vb.pp("norm2"))?,
        })
    }

    /// Freezes the layer's fully connected parts for inference ([`Dense::freeze`]).
    pub fn freeze(&mut self) -> Result<()> {
        self.attn.freeze()?;
        self.ff.freeze()
    }

    /// x ← norm1(x + attn(x + pos, x + pos, x)); x ← norm2(x + ff(x)).
    pub fn forward_t(&self, x: &Tensor, pos: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let qk = add_pos(x, pos)?;
        let x = self
            .norm1
            .forward_t(&(x + self.attn.forward_t(&qk, &qk, x, train)?)?, train)?;
        self.norm2.forward_t(&(&x + self.ff.forward(&x)?)?, train)
    }
}

/// A post-norm transformer decoder layer: self-attention over the queries, cross-attention to
/// the encoder memory, feed-forward.
#[derive(Clone, Debug)]
pub struct DecoderLayer {
    self_attn: MultiHeadAttention,
    cross_attn: MultiHeadAttention,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
}

impl DecoderLayer {
    /// A decoder layer (`self_attn`, `cross_attn`, `ff`, `norm1..3`).
    pub fn new(dim: usize, heads: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(DecoderLayer {
            self_attn: MultiHeadAttention::new(dim, heads, vb.pp("self_attn"))?,
            cross_attn: MultiHeadAttention::new(dim, heads, vb.pp("cross_attn"))?,
            ff: FeedForward::new(dim, ff, vb.pp("ff"))?,
            norm1: LayerNorm::new(dim, vb.pp("norm1"))?,
            norm2: LayerNorm::new(dim, vb.pp("norm2"))?,
            norm3: LayerNorm::new(dim, vb.pp("norm3"))?,
        })
    }

    /// Freezes the layer's fully connected parts for inference ([`Dense::freeze`]).
    pub fn freeze(&mut self) -> Result<()> {
        self.self_attn.freeze()?;
        self.cross_attn.freeze()?;
        self.ff.freeze()
    }

    /// One decoder step over `tgt` [B, Tq, D] with query positions `query_pos` and the encoder
    /// `memory` [B, Tk, D] with positions `memory_pos`.
    pub fn forward_t(
        &self,
        tgt: &Tensor,
        query_pos: Option<&Tensor>,
        memory: &Tensor,
        memory_pos: Option<&Tensor>,
        train: bool,
    ) -> Result<Tensor> {
        let q = add_pos(tgt, query_pos)?;
        let tgt = self.norm1.forward_t(
            &(tgt + self.self_attn.forward_t(&q, &q, tgt, train)?)?,
            train,
        )?;
        let q = add_pos(&tgt, query_pos)?;
        let k = add_pos(memory, memory_pos)?;
        let tgt = self.norm2.forward_t(
            &(&tgt + self.cross_attn.forward_t(&q, &k, memory, train)?)?,
            train,
        )?;
        self.norm3
            .forward_t(&(&tgt + self.ff.forward(&tgt)?)?, train)
    }
}

/// Fixed sinusoidal position embeddings, [n, dim] (dim even): sin on even, cos on odd features.
pub fn sinusoidal(n: usize, dim: usize, device: &candle_core::Device) -> Result<Tensor> {
    let mut v = vec![0f32; n * dim];
    for p in 0..n {
        for i in 0..dim / 2 {
            let freq = 1.0 / 10000f64.powf(2.0 * i as f64 / dim as f64);
            let a = p as f64 * freq;
            v[p * dim + 2 * i] = a.sin() as f32;
            v[p * dim + 2 * i + 1] = a.cos() as f32;
        }
    }
    Tensor::from_vec(v, (n, dim), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::seeded_builder;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn fused_and_differentiable_paths_agree() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = seeded_builder(&vm, 3, DType::F32, &dev);
        let enc = EncoderLayer::new(16, 4, 32, vb.pp("enc")).unwrap();
        let dec = DecoderLayer::new(16, 4, 32, vb.pp("dec")).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2, 5, 16), &dev).unwrap();
        let q = Tensor::randn(0f32, 1.0, (2, 3, 16), &dev).unwrap();
        let pos = sinusoidal(5, 16, &dev).unwrap();
        for (a, b) in [
            (
                enc.forward_t(&x, Some(&pos), true).unwrap(),
                enc.forward_t(&x, Some(&pos), false).unwrap(),
            ),
            (
                dec.forward_t(&q, None, &x, Some(&pos), true).unwrap(),
                dec.forward_t(&q, None, &x, Some(&pos), false).unwrap(),
            ),
        ] {
            let diff = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff < 1e-5, "{diff}");
        }
    }

    /// Largest |a − b| over two tensors.
    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    #[test]
    fn dense_and_layer_norm_match_candle_values_and_gradients() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = seeded_builder(&vm, 5, DType::F32, &dev);
        let dense = Dense::new(6, 5, vb.pp("d")).unwrap();
        let ln = LayerNorm::new(5, vb.pp("ln")).unwrap();
        // Non-trivial γ, β.
        let gamma = Tensor::arange(0f32, 5.0, &dev)
            .unwrap()
            .affine(0.3, 0.5)
            .unwrap();
        let x = Tensor::randn(0f32, 1.0, (3, 4, 6), &dev).unwrap();
        let reference = candle_nn::Linear::new(dense.weight().clone(), Some(dense.bias().clone()));
        let probe = Tensor::randn(0f32, 1.0, (3, 4, 5), &dev).unwrap();
        // Ours and candle's, values and gradients of every parameter.
        let ours = ln
            .forward_t(&dense.forward(&x).unwrap(), true)
            .unwrap()
            .broadcast_mul(&gamma)
            .unwrap();
        let theirs =
            ops::layer_norm_slow(&reference.forward(&x).unwrap(), &ln.weight, &ln.bias, 1e-5)
                .unwrap()
                .broadcast_mul(&gamma)
                .unwrap();
        assert!(max_diff(&ours, &theirs) < 1e-5);
        let g1 = (&ours * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g2 = (&theirs * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for (name, t) in vm.data().lock().unwrap().iter() {
            let (a, b) = (g1.get(t.as_tensor()), g2.get(t.as_tensor()));
            let (Some(a), Some(b)) = (a, b) else {
                panic!("no gradient for {name}");
            };
            let scale = b
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(max_diff(a, b) <= 1e-4 * scale.max(1.0), "{name}");
        }
        // The fused inference path agrees too.
        let fused = ln.forward_t(&dense.forward(&x).unwrap(), false).unwrap();
        let slow = ln.forward_t(&dense.forward(&x).unwrap(), true).unwrap();
        assert!(max_diff(&fused, &slow) < 1e-5);
        // rows: n copies of a parameter, with the summed gradient.
        let r = rows(&gamma, 3).unwrap();
        assert_eq!(r.dims(), &[3, 5]);
        assert_eq!(
            r.to_vec2::<f32>().unwrap()[2],
            gamma.to_vec1::<f32>().unwrap()
        );
    }

    /// A frozen layer computes what it computed before freezing, and its weight no longer
    /// receives a gradient.
    #[test]
    fn frozen_layers_compute_the_same() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = seeded_builder(&vm, 11, DType::F32, &dev);
        let mut enc = EncoderLayer::new(16, 4, 32, vb.pp("enc")).unwrap();
        let mut dec = DecoderLayer::new(16, 4, 32, vb.pp("dec")).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2, 5, 16), &dev).unwrap();
        let q = Tensor::randn(0f32, 1.0, (2, 3, 16), &dev).unwrap();
        let pos = sinusoidal(5, 16, &dev).unwrap();
        let before = (
            enc.forward_t(&x, Some(&pos), false).unwrap(),
            dec.forward_t(&q, None, &x, Some(&pos), false).unwrap(),
        );
        enc.freeze().unwrap();
        dec.freeze().unwrap();
        let after = (
            enc.forward_t(&x, Some(&pos), false).unwrap(),
            dec.forward_t(&q, None, &x, Some(&pos), false).unwrap(),
        );
        assert!(max_diff(&before.0, &after.0) < 1e-5);
        assert!(max_diff(&before.1, &after.1) < 1e-5);
        let grads = after.0.sum_all().unwrap().backward().unwrap();
        let w = vm.data().lock().unwrap()["enc.ff.linear1.weight"].clone();
        assert!(grads.get(w.as_tensor()).is_none());
    }

    #[test]
    fn layer_norm_normalises() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let ln = LayerNorm::new(4, seeded_builder(&vm, 1, DType::F32, &dev)).unwrap();
        let x = Tensor::new(&[[1f32, 2.0, 3.0, 6.0]], &dev).unwrap();
        let y = ln.forward_t(&x, true).unwrap().to_vec2::<f32>().unwrap();
        let mean: f32 = y[0].iter().sum::<f32>() / 4.0;
        let var: f32 = y[0].iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 4.0;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-3,
            "{mean} {var}"
        );
    }

    #[test]
    fn sinusoidal_values() {
        let p = sinusoidal(3, 4, &Device::Cpu)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        assert_eq!(p[0], vec![0.0, 1.0, 0.0, 1.0]);
        assert!((p[2][0] - 2f32.sin()).abs() < 1e-6);
        assert!((p[2][3] - (2.0f64 / 100.0).cos() as f32).abs() < 1e-6);
    }
}
