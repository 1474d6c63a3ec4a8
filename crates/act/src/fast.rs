//! A dedicated f32 inference path for the policies' transformers: the same function as
//! [`InnerModel::forward_t`](crate::InnerModel::forward_t) (and the transformer part of
//! [`OuterModel::forward_t`](crate::OuterModel::forward_t)) in inference mode, computed with
//! faer matrix products into buffers allocated once, with no per-op tensor allocation. At
//! batch 1 candle spends most of its time outside the arithmetic; this path does not.

use std::collections::HashMap;

use candle_core::Tensor;
use faer::{Accum, MatMut, MatRef, Par};
// faer's product, then `vzeroupper` (see `nestdex_nn::matmul_f32`).
use nestdex_nn::fused::exp_neg;
use nestdex_nn::matmul_f32 as matmul;

use crate::config::{InnerConfig, TransformerConfig};
use crate::error::{Error, Result};

#[derive(Clone, Debug)]
struct Lin {
    /// The weight transposed, row-major [in × out]: faer then multiplies without repacking it
    /// on every call (candle stores [out × in]).
    w: Vec<f32>,
    b: Vec<f32>,
    inp: usize,
    out: usize,
}

#[derive(Clone, Debug)]
struct Norm {
    g: Vec<f32>,
    b: Vec<f32>,
}

#[derive(Clone, Debug)]
struct Attn {
    q: Lin,
    k: Lin,
    v: Lin,
    o: Lin,
}

#[derive(Clone, Debug)]
struct Enc {
    attn: Attn,
    ff1: Lin,
    ff2: Lin,
    n1: Norm,
    n2: Norm,
}

#[derive(Clone, Debug)]
struct Dec {
    sa: Attn,
    ca: Attn,
    ff1: Lin,
    ff2: Lin,
    n1: Norm,
    n2: Norm,
    n3: Norm,
}

fn take(t: &HashMap<String, Tensor>, name: &str, len: usize) -> Result<Vec<f32>> {
    let v = t
        .get(name)
        .ok_or_else(|| Error::Config(format!("fast inference: missing tensor '{name}'")))?
        .flatten_all()?
        .to_vec1::<f32>()?;
    if v.len() != len {
        return Err(Error::Config(format!(
            "fast inference: tensor '{name}' has {} values, expected {len}",
            v.len()
        )));
    }
    Ok(v)
}

fn lin(t: &HashMap<String, Tensor>, p: &str, inp: usize, out: usize) -> Result<Lin> {
    Ok(Lin {
        w: {
            let w = take(t, &format!("{p}.weight"), inp * out)?;
            (0..inp * out)
                .map(|k| w[(k % out) * inp + k / out])
                .collect()
        },
        b: take(t, &format!("{p}.bias"), out)?,
        inp,
        out,
    })
}

fn norm(t: &HashMap<String, Tensor>, p: &str, d: usize) -> Result<Norm> {
    Ok(Norm {
        g: take(t, &format!("{p}.weight"), d)?,
        b: take(t, &format!("{p}.bias"), d)?,
    })
}

fn attn(t: &HashMap<String, Tensor>, p: &str, d: usize) -> Result<Attn> {
    Ok(Attn {
        q: lin(t, &format!("{p}.q_proj"), d, d)?,
        k: lin(t, &format!("{p}.k_proj"), d, d)?,
        v: lin(t, &format!("{p}.v_proj"), d, d)?,
        o: lin(t, &format!("{p}.out_proj"), d, d)?,
    })
}

fn rm(data: &[f32], rows: usize, cols: usize) -> MatRef<'_, f32> {
    MatRef::from_row_major_slice(data, rows, cols)
}

fn rm_mut(data: &mut [f32], rows: usize, cols: usize) -> MatMut<'_, f32> {
    MatMut::from_row_major_slice_mut(data, rows, cols)
}

/// out[rows × l.out] = x[rows × l.inp] · Wᵀ + b.
fn linear(x: &[f32], rows: usize, l: &Lin, out: &mut [f32], par: Par) {
    for r in out[..rows * l.out].chunks_exact_mut(l.out) {
        r.copy_from_slice(&l.b);
    }
    matmul(
        rm_mut(&mut out[..rows * l.out], rows, l.out),
        Accum::Add,
        rm(&x[..rows * l.inp], rows, l.inp),
        rm(&l.w, l.inp, l.out),
        1.0f32,
        par,
    );
}

fn layer_norm(x: &mut [f32], d: usize, n: &Norm) {
    for row in x.chunks_exact_mut(d) {
        let mean = row.iter().sum::<f32>() / d as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / (var + 1e-5).sqrt();
        for ((v, g), b) in row.iter_mut().zip(&n.g).zip(&n.b) {
            *v = (*v - mean) * inv * g + b;
        }
    }
}

/// Scratch buffers, sized for the largest token count.
#[derive(Clone, Debug)]
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    s: Vec<f32>,
    o: Vec<f32>,
    tmp: Vec<f32>,
    hid: Vec<f32>,
}

/// The transformer core both policies share (encoder layers over `tokens` input rows with
/// fixed sinusoidal positions, learned queries, decoder layers over the encoder memory),
/// evaluated without candle: the caller writes the input rows into [`FastCore::input`], runs
/// it, and reads the decoder output from [`FastCore::output`].
#[derive(Clone, Debug)]
pub(crate) struct FastCore {
    d: usize,
    heads: usize,
    tokens: usize,
    horizon: usize,
    enc: Vec<Enc>,
    dec: Vec<Dec>,
    query: Vec<f32>,
    pos: Vec<f32>,
    x: Vec<f32>,
    tgt: Vec<f32>,
    qin: Vec<f32>,
    kin: Vec<f32>,
    sc: Scratch,
    par: Par,
}

impl FastCore {
    /// Copies the core's weights (`encoder.layers.*`, `decoder.layers.*`, `query_embed`) for
    /// `tokens` input rows and `horizon` queries.
    pub(crate) fn new(
        tc: &TransformerConfig,
        tokens: usize,
        horizon: usize,
        t: &HashMap<String, Tensor>,
    ) -> Result<Self> {
        let d = tc.d_model;
        let enc = (0..tc.encoder_layers)
            .map(|i| {
                let p = format!("encoder.layers.{i}");
                Ok(Enc {
                    attn: attn(t, &format!("{p}.self_attn"), d)?,
                    ff1: lin(t, &format!("{p}.ff.linear1"), d, tc.ff)?,
                    ff2: lin(t, &format!("{p}.ff.linear2"), tc.ff, d)?,
                    n1: norm(t, &format!("{p}.norm1"), d)?,
                    n2: norm(t, &format!("{p}.norm2"), d)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let dec = (0..tc.decoder_layers)
            .map(|i| {
                let p = format!("decoder.layers.{i}");
                Ok(Dec {
                    sa: attn(t, &format!("{p}.self_attn"), d)?,
                    ca: attn(t, &format!("{p}.cross_attn"), d)?,
                    ff1: lin(t, &format!("{p}.ff.linear1"), d, tc.ff)?,
                    ff2: lin(t, &format!("{p}.ff.linear2"), tc.ff, d)?,
                    n1: norm(t, &format!("{p}.norm1"), d)?,
                    n2: norm(t, &format!("{p}.norm2"), d)?,
                    n3: norm(t, &format!("{p}.norm3"), d)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let pos = nestdex_nn::sinusoidal(tokens, d, &candle_core::Device::Cpu)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let n = tokens.max(horizon);
        let buf = |k: usize| vec![0f32; n * k];
        Ok(FastCore {
            d,
            heads: tc.heads,
            tokens,
            horizon,
            query: take(t, "query_embed", horizon * d)?,
            enc,
            dec,
            pos,
            x: buf(d),
            tgt: buf(d),
            qin: buf(d),
            kin: buf(d),
            sc: Scratch {
                q: buf(d),
                k: buf(d),
                v: buf(d),
                s: vec![0f32; n * n],
                o: buf(d),
                tmp: buf(d),
                hid: buf(tc.ff),
            },
            par: Par::Seq,
        })
    }

    fn set_threads(&mut self, threads: usize) {
        self.par = match std::num::NonZeroUsize::new(threads) {
            Some(n) if threads > 1 => Par::Rayon(n),
            _ => Par::Seq,
        };
    }

    /// The input rows (`tokens` × d) the next [`run`](Self::run) reads.
    fn input(&mut self) -> &mut [f32] {
        &mut self.x[..self.tokens * self.d]
    }

    /// The decoder output (`horizon` × d) of the last run.
    fn output(&self) -> &[f32] {
        &self.tgt[..self.horizon * self.d]
    }

    fn run(&mut self) {
        let (d, th, tq, heads, par) = (self.d, self.tokens, self.horizon, self.heads, self.par);
        for l in &self.enc {
            // x ← norm1(x + attn(x + pos, x + pos, x)); x ← norm2(x + ff(x))
            add_into(&mut self.qin[..th * d], &self.x[..th * d], &self.pos);
            attention(
                &l.attn,
                heads,
                d,
                Queries {
                    input: &self.qin[..th * d],
                    rows: th,
                },
                KeyValues {
                    keys: None,
                    values: &self.x,
                    rows: th,
                },
                &mut self.sc,
                par,
            );
            residual_norm(&mut self.x[..th * d], &self.sc.tmp[..th * d], d, &l.n1);
            feed_forward(&l.ff1, &l.ff2, &self.x, th, &mut self.sc, par);
            residual_norm(&mut self.x[..th * d], &self.sc.tmp[..th * d], d, &l.n2);
        }
        self.tgt[..tq * d].copy_from_slice(&self.query);
        add_into(&mut self.kin[..th * d], &self.x[..th * d], &self.pos);
        for l in &self.dec {
            add_into(&mut self.qin[..tq * d], &self.tgt[..tq * d], &self.query);
            attention(
                &l.sa,
                heads,
                d,
                Queries {
                    input: &self.qin[..tq * d],
                    rows: tq,
                },
                KeyValues {
                    keys: None,
                    values: &self.tgt,
                    rows: tq,
                },
                &mut self.sc,
                par,
            );
            residual_norm(&mut self.tgt[..tq * d], &self.sc.tmp[..tq * d], d, &l.n1);
            add_into(&mut self.qin[..tq * d], &self.tgt[..tq * d], &self.query);
            attention(
                &l.ca,
                heads,
                d,
                Queries {
                    input: &self.qin[..tq * d],
                    rows: tq,
                },
                KeyValues {
                    keys: Some(&self.kin[..th * d]),
                    values: &self.x,
                    rows: th,
                },
                &mut self.sc,
                par,
            );
            residual_norm(&mut self.tgt[..tq * d], &self.sc.tmp[..tq * d], d, &l.n2);
            feed_forward(&l.ff1, &l.ff2, &self.tgt, tq, &mut self.sc, par);
            residual_norm(&mut self.tgt[..tq * d], &self.sc.tmp[..tq * d], d, &l.n3);
        }
    }
}

/// The inner transformer, evaluated without candle.
#[derive(Clone, Debug)]
pub struct FastInner {
    cfg: InnerConfig,
    input: Lin,
    head: Lin,
    core: FastCore,
}

impl FastInner {
    /// Copies the weights of an inner model (its checkpoint tensors) into the fast path.
    pub fn new(cfg: &InnerConfig, t: &HashMap<String, Tensor>) -> Result<Self> {
        let d = cfg.transformer.d_model;
        Ok(FastInner {
            input: lin(t, "input_proj", 2 * cfg.dof, d)?,
            head: lin(t, "action_head", d, cfg.dof)?,
            core: FastCore::new(&cfg.transformer, cfg.history, cfg.horizon, t)?,
            cfg: cfg.clone(),
        })
    }

    /// Uses `threads` threads for the matrix products (1: sequential, the default — at these
    /// sizes threading rarely pays).
    pub fn set_threads(&mut self, threads: usize) {
        self.core.set_threads(threads);
    }

    /// obs (h × 2·dof, normalised) → chunk (H_in × dof, normalised).
    pub fn forward(&mut self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let c = &self.cfg;
        let (th, tq) = (c.history, c.horizon);
        if obs.len() != th * 2 * c.dof || out.len() != tq * c.dof {
            return Err(Error::Observation(format!(
                "fast inference: expected {} observation and {} output values, got {} and {}",
                th * 2 * c.dof,
                tq * c.dof,
                obs.len(),
                out.len()
            )));
        }
        let par = self.core.par;
        linear(obs, th, &self.input, self.core.input(), par);
        self.core.run();
        linear(self.core.output(), tq, &self.head, out, par);
        Ok(())
    }
}

/// The outer policy's projections and transformer, evaluated without candle (its conv encoder,
/// or a frozen encoder, makes the image tokens): state rows (one per arm–hand pair, plus the
/// pair's learned embedding) then image rows, as [`OuterModel`](crate::OuterModel) orders them.
#[derive(Clone, Debug)]
pub(crate) struct FastOuter {
    image_proj: Lin,
    state_proj: Lin,
    pair_embed: Vec<f32>,
    head: Lin,
    pairs: usize,
    image_rows: usize,
    core: FastCore,
}

impl FastOuter {
    /// Copies an outer model's weights for `image_rows` image tokens.
    pub(crate) fn new(
        cfg: &crate::config::OuterConfig,
        image_rows: usize,
        t: &HashMap<String, Tensor>,
    ) -> Result<Self> {
        let d = cfg.transformer.d_model;
        let token_dim = cfg
            .frozen
            .as_ref()
            .map_or(cfg.vision.token_dim(), |f| f.dim);
        Ok(FastOuter {
            image_proj: lin(t, "image_proj", token_dim, d)?,
            state_proj: lin(t, "state_proj", cfg.state_dim, d)?,
            pair_embed: take(t, "pair_embed", cfg.pairs * d)?,
            head: lin(t, "action_head", d, cfg.pairs * cfg.action_dim)?,
            pairs: cfg.pairs,
            image_rows,
            core: FastCore::new(&cfg.transformer, cfg.pairs + image_rows, cfg.horizon, t)?,
        })
    }

    /// (image tokens `image_rows` × token_dim, normalised state `pairs` × state_dim) → the
    /// normalised chunk (H × pairs · action_dim).
    pub(crate) fn forward(&mut self, image: &[f32], state: &[f32], out: &mut [f32]) -> Result<()> {
        let d = self.core.d;
        let (p, n) = (self.pairs, self.image_rows);
        if image.len() != n * self.image_proj.inp
            || state.len() != p * self.state_proj.inp
            || out.len() != self.core.horizon * self.head.out
        {
            return Err(Error::Observation(format!(
                "fast inference: expected {} image, {} state and {} output values, got {}, {} and {}",
                n * self.image_proj.inp,
                p * self.state_proj.inp,
                self.core.horizon * self.head.out,
                image.len(),
                state.len(),
                out.len()
            )));
        }
        let par = self.core.par;
        let x = self.core.input();
        let (xs, xi) = x.split_at_mut(p * d);
        linear(state, p, &self.state_proj, xs, par);
        for (v, e) in xs.iter_mut().zip(&self.pair_embed) {
            *v += e;
        }
        linear(image, n, &self.image_proj, xi, par);
        self.core.run();
        let tq = self.core.horizon;
        linear(self.core.output(), tq, &self.head, out, par);
        Ok(())
    }
}

fn add_into(dst: &mut [f32], a: &[f32], b: &[f32]) {
    for ((d, x), y) in dst.iter_mut().zip(a).zip(b) {
        *d = x + y;
    }
}

fn residual_norm(x: &mut [f32], add: &[f32], d: usize, n: &Norm) {
    for (a, b) in x.iter_mut().zip(add) {
        *a += b;
    }
    layer_norm(x, d, n);
}

fn feed_forward(l1: &Lin, l2: &Lin, x: &[f32], rows: usize, sc: &mut Scratch, par: Par) {
    linear(x, rows, l1, &mut sc.hid, par);
    sc.hid[..rows * l1.out]
        .iter_mut()
        .for_each(|v| *v = v.max(0.0));
    linear(&sc.hid, rows, l2, &mut sc.tmp, par);
}

/// The query input of an attention: `rows` rows of width d.
#[derive(Clone, Copy)]
struct Queries<'a> {
    input: &'a [f32],
    rows: usize,
}

/// The key and value inputs of an attention: `rows` rows each; the keys default to the
/// queries' input (self-attention).
#[derive(Clone, Copy)]
struct KeyValues<'a> {
    keys: Option<&'a [f32]>,
    values: &'a [f32],
    rows: usize,
}

/// sc.tmp[tq × d] = out_proj(MHA(q_in · Wq, k_in · Wk, v_in · Wv)); k_in defaults to q_in.
fn attention(
    a: &Attn,
    heads: usize,
    d: usize,
    q: Queries<'_>,
    kv: KeyValues<'_>,
    sc: &mut Scratch,
    par: Par,
) {
    let (q_in, tq, v_in, tk) = (q.input, q.rows, kv.values, kv.rows);
    let k_in = kv.keys.unwrap_or(q_in);
    linear(q_in, tq, &a.q, &mut sc.q, par);
    linear(k_in, tk, &a.k, &mut sc.k, par);
    linear(v_in, tk, &a.v, &mut sc.v, par);
    let dh = d / heads;
    let scale = 1.0 / (dh as f32).sqrt();
    for h in 0..heads {
        let qh = rm(&sc.q[..tq * d], tq, d).subcols(h * dh, dh);
        let kh = rm(&sc.k[..tk * d], tk, d).subcols(h * dh, dh);
        let vh = rm(&sc.v[..tk * d], tk, d).subcols(h * dh, dh);
        matmul(
            rm_mut(&mut sc.s[..tq * tk], tq, tk),
            Accum::Replace,
            qh,
            kh.transpose(),
            scale,
            par,
        );
        for row in sc.s[..tq * tk].chunks_exact_mut(tk) {
            let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            for v in row.iter_mut() {
                *v = exp_neg(*v - m);
            }
            let inv = 1.0 / row.iter().sum::<f32>();
            row.iter_mut().for_each(|v| *v *= inv);
        }
        let oh = rm_mut(&mut sc.o[..tq * d], tq, d).subcols_mut(h * dh, dh);
        matmul(
            oh,
            Accum::Replace,
            rm(&sc.s[..tq * tk], tq, tk),
            vh,
            1.0f32,
            par,
        );
    }
    linear(&sc.o, tq, &a.o, &mut sc.tmp, par);
}
