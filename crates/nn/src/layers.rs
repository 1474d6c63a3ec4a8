//! Transformer building blocks with a differentiable training path and a fused inference path.
//!
//! candle 0.11's fused `layer_norm` and `softmax_last_dim` have no backward pass (gradients stop
//! there silently), so every block takes `train`: `true` uses the differentiable forms
//! (`ops::layer_norm_slow`, `ops::softmax`), `false` the fused kernels. Both compute the same
//! function (a test checks it).

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder, linear, ops};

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

    /// Normalises `x`; `train` selects the differentiable form.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if train {
            ops::layer_norm_slow(x, &self.weight, &self.bias, self.eps)
        } else {
            ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, self.eps)
        }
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
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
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
            q: linear(dim, dim, vb.pp("q_proj"))?,
            k: linear(dim, dim, vb.pp("k_proj"))?,
            v: linear(dim, dim, vb.pp("v_proj"))?,
            o: linear(dim, dim, vb.pp("out_proj"))?,
            heads,
            head_dim: dim / heads,
        })
    }

    fn split(&self, x: &Tensor) -> Result<Tensor> {
        let (b, t, _) = x.dims3()?;
        x.reshape((b, t, self.heads, self.head_dim))?
            .transpose(1, 2)?
            .contiguous()
    }

    /// Attention of `query` [B, Tq, D] over `key` and `value` [B, Tk, D].
    pub fn forward_t(
        &self,
        query: &Tensor,
        key: &Tensor,
        value: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let (b, tq, d) = query.dims3()?;
        let q = self.split(&self.q.forward(query)?)?;
        let k = self.split(&self.k.forward(key)?)?;
        let v = self.split(&self.v.forward(value)?)?;
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        let scores = (q.matmul(&k.t()?)? * scale)?;
        let attn = softmax_t(&scores, train)?;
        let out = attn.matmul(&v)?.transpose(1, 2)?.reshape((b, tq, d))?;
        self.o.forward(&out)
    }
}

/// Position-wise feed-forward: `linear1` → ReLU → `linear2`.
#[derive(Clone, Debug)]
pub struct FeedForward {
    l1: Linear,
    l2: Linear,
}

impl FeedForward {
    /// A feed-forward block `dim → ff → dim`.
    pub fn new(dim: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(FeedForward {
            l1: linear(dim, ff, vb.pp("linear1"))?,
            l2: linear(ff, dim, vb.pp("linear2"))?,
        })
    }

    /// Applies the block.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.l2.forward(&self.l1.forward(x)?.relu()?)
    }
}

fn add_pos(x: &Tensor, pos: Option<&Tensor>) -> Result<Tensor> {
    match pos {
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
