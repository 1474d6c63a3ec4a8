//! The action-chunk transformers: an encoder over input tokens with fixed sinusoidal positions,
//! learned queries, and a decoder over the encoder memory (ACT's shape, without its optional
//! CVAE latent, which the paper does not use).

use candle_core::{DType, Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};
use nestdex_nn::{DecoderLayer, Dense, EncoderLayer, sinusoidal};
use nestdex_vision::ConvEncoder;

use crate::config::{InnerConfig, OuterConfig, TransformerConfig};

/// The shared transformer core: encoder layers, decoder layers and learned queries.
#[derive(Clone, Debug)]
struct Core {
    encoder: Vec<EncoderLayer>,
    decoder: Vec<DecoderLayer>,
    query: Tensor,
    d_model: usize,
}

impl Core {
    fn new(t: &TransformerConfig, horizon: usize, vb: &VarBuilder) -> Result<Self> {
        let encoder = (0..t.encoder_layers)
            .map(|i| {
                EncoderLayer::new(
                    t.d_model,
                    t.heads,
                    t.ff,
                    vb.pp(format!("encoder.layers.{i}")),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let decoder = (0..t.decoder_layers)
            .map(|i| {
                DecoderLayer::new(
                    t.d_model,
                    t.heads,
                    t.ff,
                    vb.pp(format!("decoder.layers.{i}")),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let query = vb.get_with_hints(
            (horizon, t.d_model),
            "query_embed",
            Init::Randn {
                mean: 0.0,
                stdev: 1.0,
            },
        )?;
        Ok(Core {
            encoder,
            decoder,
            query,
            d_model: t.d_model,
        })
    }

    /// Freezes every fully connected layer for inference (`nestdex_nn::Dense::freeze`).
    fn freeze(&mut self) -> Result<()> {
        for l in &mut self.encoder {
            l.freeze()?;
        }
        for l in &mut self.decoder {
            l.freeze()?;
        }
        Ok(())
    }

    /// tokens [B, T, D] with positions [T, D] → decoder output [B, H, D].
    fn forward_t(&self, tokens: &Tensor, pos: &Tensor, train: bool) -> Result<Tensor> {
        let mut x = tokens.clone();
        for l in &self.encoder {
            x = l.forward_t(&x, Some(pos), train)?;
        }
        let (b, _, _) = x.dims3()?;
        let (h, _) = self.query.dims2()?;
        // ACT starts the decoder from zeros and adds the queries as positions only; then the
        // first self-attention's value projection only ever sees zeros and never learns. The
        // queries start the decoder here (and are still added as positions).
        let mut tgt = nestdex_nn::rows(&self.query, b)?.reshape((b, h, self.d_model))?;
        for l in &self.decoder {
            tgt = l.forward_t(&tgt, Some(&self.query), &x, Some(pos), train)?;
        }
        Ok(tgt)
    }
}

/// The inner (proprioceptive) policy network: h states [q, effort] → H_in joint positions, both
/// in normalised units.
#[derive(Clone, Debug)]
pub struct InnerModel {
    input: Dense,
    core: Core,
    head: Dense,
    pos: Tensor,
    config: InnerConfig,
}

impl InnerModel {
    /// Builds the network (`input_proj`, `encoder.layers.N`, `decoder.layers.N`, `query_embed`,
    /// `action_head`).
    pub fn new(config: &InnerConfig, vb: VarBuilder) -> Result<Self> {
        let t = &config.transformer;
        Ok(InnerModel {
            input: Dense::new(2 * config.dof, t.d_model, vb.pp("input_proj"))?,
            core: Core::new(t, config.horizon, &vb)?,
            head: Dense::new(t.d_model, config.dof, vb.pp("action_head"))?,
            pos: sinusoidal(config.history, t.d_model, vb.device())?.to_dtype(vb.dtype())?,
            config: config.clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &InnerConfig {
        &self.config
    }

    /// Prepares the network for inference only (`nestdex_nn::Dense::freeze` on every fully
    /// connected layer): the same outputs, faster at batch 1, and no longer trainable.
    pub fn freeze(&mut self) -> Result<()> {
        self.input.freeze()?;
        self.core.freeze()?;
        self.head.freeze()
    }

    /// obs [B, h, 2·dof] → chunk [B, H_in, dof]; `train` selects the differentiable path.
    pub fn forward_t(&self, obs: &Tensor, train: bool) -> Result<Tensor> {
        let x = self.input.forward(obs)?;
        let y = self.core.forward_t(&x, &self.pos, train)?;
        self.head.forward(&y)
    }
}

/// What the outer policy sees of the cameras.
#[derive(Clone, Debug)]
pub enum ImageInput {
    /// Images `[B, cameras, 3, H, W]` in [−1, 1], encoded by the policy's own conv encoder.
    Pixels(Tensor),
    /// Precomputed tokens `[B, tokens, token_dim]` (a frozen encoder's cached embeddings).
    Tokens(Tensor),
}

/// The outer (visuomotor) policy network: image tokens + per-pair state → H actions per pair.
#[derive(Clone, Debug)]
pub struct OuterModel {
    backbone: ConvEncoder,
    image_proj: Dense,
    state_proj: Dense,
    pair_embed: Tensor,
    core: Core,
    head: Dense,
    config: OuterConfig,
}

impl OuterModel {
    /// Builds the network (`backbone.convN`, `image_proj`, `state_proj`, `pair_embed`, the
    /// transformer, `action_head`).
    pub fn new(config: &OuterConfig, vb: VarBuilder) -> Result<Self> {
        let t = &config.transformer;
        let backbone = ConvEncoder::new(&config.vision, vb.pp("backbone"))?;
        Ok(OuterModel {
            image_proj: Dense::new(
                config
                    .frozen
                    .as_ref()
                    .map_or(config.vision.token_dim(), |f| f.dim),
                t.d_model,
                vb.pp("image_proj"),
            )?,
            state_proj: Dense::new(config.state_dim, t.d_model, vb.pp("state_proj"))?,
            pair_embed: vb.get_with_hints(
                (config.pairs, t.d_model),
                "pair_embed",
                Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            core: Core::new(t, config.horizon, &vb)?,
            head: Dense::new(
                t.d_model,
                config.pairs * config.action_dim,
                vb.pp("action_head"),
            )?,
            backbone,
            config: config.clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OuterConfig {
        &self.config
    }

    /// Prepares the network for inference only (`nestdex_nn::Dense::freeze` on every fully
    /// connected layer; the conv encoder is unchanged): the same outputs, faster at batch 1,
    /// and no longer trainable.
    pub fn freeze(&mut self) -> Result<()> {
        self.image_proj.freeze()?;
        self.state_proj.freeze()?;
        self.core.freeze()?;
        self.head.freeze()
    }

    /// Image tokens `[B, cameras · N, C]` from pixels `[B, cameras, 3, H, W]`.
    pub fn image_tokens(&self, pixels: &Tensor) -> Result<Tensor> {
        let (b, cams, c, h, w) = pixels.dims5()?;
        let t = self
            .backbone
            .forward(&pixels.reshape((b * cams, c, h, w))?)?;
        let (_, n, d) = t.dims3()?;
        t.reshape((b, cams * n, d))
    }

    /// (images, state [B, pairs, state_dim]) → actions [B, H, pairs · action_dim].
    pub fn forward_t(&self, images: &ImageInput, state: &Tensor, train: bool) -> Result<Tensor> {
        let img = match images {
            ImageInput::Pixels(p) => self.image_tokens(p)?,
            ImageInput::Tokens(t) => t.clone(),
        };
        let img = self.image_proj.forward(&img)?;
        let st = self.state_proj.forward(state)?;
        let (b, pairs, d) = st.dims3()?;
        let st = (st + nestdex_nn::rows(&self.pair_embed, b)?.reshape((b, pairs, d))?)?;
        let tokens = Tensor::cat(&[&st, &img], 1)?;
        let (_, n, d) = tokens.dims3()?;
        let pos = sinusoidal(n, d, tokens.device())?.to_dtype(tokens.dtype())?;
        let y = self.core.forward_t(&tokens, &pos, train)?;
        self.head.forward(&y)
    }
}

/// The dtype models are trained and run in.
pub const DTYPE: DType = DType::F32;
