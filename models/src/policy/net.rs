//! The network both heads share: an ACT-style chunk decoder.
//!
//! An MLP encodes the normalised observation into a few memory tokens; K query tokens (one
//! per future pose) pass through pre-LayerNorm decoder blocks (self-attention among the
//! queries, cross-attention to the memory, a ReLU feed-forward) and each is read out as a
//! 6D pose. For the ACT head the queries are learned position embeddings only; for the
//! diffusion head they also embed the noisy chunk, and a timestep token joins the memory
//! (the transformer variant of Diffusion Policy).
//!
//! Everything trained uses `layer_norm_slow` and `softmax(.., D::Minus1)`: candle's fused
//! `LayerNorm` and `softmax_last_dim` have no backward pass and would silently stop the
//! gradients before the layers under them.

use candle_core::{Device, Module, Tensor, D};
use candle_nn::init::Init;
use candle_nn::ops::{layer_norm_slow, softmax};
use candle_nn::{linear, Linear, VarBuilder};

use super::sample::POSE_DIM;
use super::{PolicyConfig, PolicyHead};

struct Norm {
    weight: Tensor,
    bias: Tensor,
}

impl Norm {
    fn new(d: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Norm {
            weight: vb.get_with_hints(d, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(d, "bias", Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        layer_norm_slow(x, &self.weight, &self.bias, 1e-5)
    }
}

struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    fn new(d: usize, heads: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Attention {
            q: linear(d, d, vb.pp("q"))?,
            k: linear(d, d, vb.pp("k"))?,
            v: linear(d, d, vb.pp("v"))?,
            o: linear(d, d, vb.pp("o"))?,
            heads,
        })
    }

    /// `x` (B, Lq, d) attends to `memory` (B, Lk, d).
    fn forward(&self, x: &Tensor, memory: &Tensor) -> candle_core::Result<Tensor> {
        let (b, lq, d) = x.dims3()?;
        let lk = memory.dim(1)?;
        let dh = d / self.heads;
        let split =
            |t: Tensor, l: usize| t.reshape((b, l, self.heads, dh))?.transpose(1, 2)?.contiguous();
        let q = split(self.q.forward(x)?, lq)?;
        let k = split(self.k.forward(memory)?, lk)?;
        let v = split(self.v.forward(memory)?, lk)?;
        let scores = (q.matmul(&k.t()?.contiguous()?)? * (1.0 / (dh as f64).sqrt()))?;
        let attention = softmax(&scores, D::Minus1)?;
        let y = attention.matmul(&v)?.transpose(1, 2)?.contiguous()?.reshape((b, lq, d))?;
        self.o.forward(&y)
    }
}

struct Block {
    norm_self: Norm,
    self_attention: Attention,
    norm_cross: Norm,
    cross_attention: Attention,
    norm_ffn: Norm,
    ffn_in: Linear,
    ffn_out: Linear,
}

impl Block {
    fn new(cfg: &PolicyConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let d = cfg.d_model;
        Ok(Block {
            norm_self: Norm::new(d, vb.pp("norm_self"))?,
            self_attention: Attention::new(d, cfg.heads, vb.pp("self_attention"))?,
            norm_cross: Norm::new(d, vb.pp("norm_cross"))?,
            cross_attention: Attention::new(d, cfg.heads, vb.pp("cross_attention"))?,
            norm_ffn: Norm::new(d, vb.pp("norm_ffn"))?,
            ffn_in: linear(d, d * cfg.ffn_mult, vb.pp("ffn_in"))?,
            ffn_out: linear(d * cfg.ffn_mult, d, vb.pp("ffn_out"))?,
        })
    }

    fn forward(&self, x: &Tensor, memory: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.norm_self.forward(x)?;
        let x = (x + self.self_attention.forward(&h, &h)?)?;
        let h = self.norm_cross.forward(&x)?;
        let x = (&x + self.cross_attention.forward(&h, memory)?)?;
        let h = self.norm_ffn.forward(&x)?;
        &x + self.ffn_out.forward(&self.ffn_in.forward(&h)?.relu()?)?
    }
}

/// The diffusion head's extra inputs: the noisy chunk and the timestep.
struct DiffusionInputs {
    action_in: Linear,
    time_in: Linear,
    time_out: Linear,
}

pub(crate) struct ChunkNet {
    encoder_in: Linear,
    encoder_out: Linear,
    memory_position: Tensor,
    memory_norm: Norm,
    query_position: Tensor,
    diffusion: Option<DiffusionInputs>,
    blocks: Vec<Block>,
    out_norm: Norm,
    out: Linear,
    d_model: usize,
    chunk_len: usize,
    memory_tokens: usize,
}

impl ChunkNet {
    pub(crate) fn new(cfg: &PolicyConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let d = cfg.d_model;
        let m = cfg.memory_tokens;
        let diffusion = match cfg.head {
            PolicyHead::Act => None,
            PolicyHead::Diffusion => Some(DiffusionInputs {
                action_in: linear(POSE_DIM, d, vb.pp("action_in"))?,
                time_in: linear(d, d, vb.pp("time_in"))?,
                time_out: linear(d, d, vb.pp("time_out"))?,
            }),
        };
        let memory_len = m + usize::from(diffusion.is_some());
        let embedding = Init::Randn { mean: 0.0, stdev: 0.02 };
        Ok(ChunkNet {
            encoder_in: linear(cfg.feature_dim(), d, vb.pp("encoder_in"))?,
            encoder_out: linear(d, d * m, vb.pp("encoder_out"))?,
            memory_position: vb.get_with_hints((memory_len, d), "memory_position", embedding)?,
            memory_norm: Norm::new(d, vb.pp("memory_norm"))?,
            query_position: vb.get_with_hints((cfg.chunk_len, d), "query_position", embedding)?,
            diffusion,
            blocks: (0..cfg.layers)
                .map(|i| Block::new(cfg, vb.pp(format!("block{i}"))))
                .collect::<candle_core::Result<_>>()?,
            out_norm: Norm::new(d, vb.pp("out_norm"))?,
            out: linear(d, POSE_DIM, vb.pp("out"))?,
            d_model: d,
            chunk_len: cfg.chunk_len,
            memory_tokens: m,
        })
    }

    /// Observation tokens (B, M, d) from normalised features (B, F), before positions.
    pub(crate) fn encode(&self, features: &Tensor) -> candle_core::Result<Tensor> {
        let b = features.dim(0)?;
        self.encoder_out.forward(&self.encoder_in.forward(features)?.relu()?)?.reshape((
            b,
            self.memory_tokens,
            self.d_model,
        ))
    }

    fn decode(&self, queries: Tensor, memory: &Tensor) -> candle_core::Result<Tensor> {
        let memory = self.memory_norm.forward(&memory.broadcast_add(&self.memory_position)?)?;
        let mut x = queries;
        for block in &self.blocks {
            x = block.forward(&x, &memory)?;
        }
        self.out.forward(&self.out_norm.forward(&x)?)
    }

    /// ACT: the normalised relative chunk (B, K, 6).
    pub(crate) fn chunk(&self, features: &Tensor) -> candle_core::Result<Tensor> {
        let memory = self.encode(features)?;
        let b = memory.dim(0)?;
        let queries = self
            .query_position
            .unsqueeze(0)?
            .broadcast_as((b, self.chunk_len, self.d_model))?
            .contiguous()?;
        self.decode(queries, &memory)
    }

    /// Diffusion: the predicted noise (B, K, 6) in `noisy` (B, K, 6) at the timesteps whose
    /// sinusoidal embeddings are `time` (B, d), given encoded observation tokens.
    pub(crate) fn noise(
        &self,
        tokens: &Tensor,
        noisy: &Tensor,
        time: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let Some(inputs) = &self.diffusion else {
            candle_core::bail!("the ACT head predicts no noise")
        };
        let time_token =
            inputs.time_out.forward(&inputs.time_in.forward(time)?.relu()?)?.unsqueeze(1)?;
        let memory = Tensor::cat(&[tokens, &time_token], 1)?;
        let queries = inputs.action_in.forward(noisy)?.broadcast_add(&self.query_position)?;
        self.decode(queries, &memory)
    }
}

/// Sinusoidal embeddings (len(ts), d) of integer diffusion timesteps.
pub(crate) fn timestep_embedding(
    ts: &[usize],
    d: usize,
    device: &Device,
) -> candle_core::Result<Tensor> {
    let half = d / 2;
    let mut data = Vec::with_capacity(ts.len() * d);
    for &t in ts {
        let t = t as f32;
        let freqs = (0..half).map(|i| (-(10_000f32.ln()) * i as f32 / half as f32).exp());
        let angles: Vec<f32> = freqs.map(|f| t * f).collect();
        data.extend(angles.iter().map(|a| a.sin()));
        data.extend(angles.iter().map(|a| a.cos()));
    }
    Tensor::from_vec(data, (ts.len(), d), device)
}
