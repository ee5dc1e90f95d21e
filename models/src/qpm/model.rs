//! The QPM network in candle: a causal pre-LayerNorm Transformer over H history tokens and
//! K future tokens.
//!
//! Tokens: history token `i` embeds `[quantity feature, 6D action]` (7 inputs), future
//! token `k` embeds the candidate action (6 inputs); a learned position embedding is added
//! to both. Mask: history tokens attend to all history tokens; future token `k` attends to
//! the whole history and future tokens `0..=k`. Future token `k` is therefore a function of
//! the history and `a_t..a_{t+k}` only, which is what lets MPAR share one computation
//! among all candidates with a common prefix.

use candle_core::{DType, Device, Module, Tensor, Var, D};
use candle_nn::{Linear, VarBuilder, VarMap};

use super::config::{Activation, QpmConfig, QpmVariant, ACTION_DIM, LAYER_NORM_EPS};
use super::data::{QpmBatch, QpmNormalizer};
use super::weights::{DenseWeights, LayerNormWeights, QpmLayerWeights, QpmWeights};
use super::QpmError;

/// Prefix of the variables that hold the normaliser. They are detached in the forward pass
/// (no gradient, so an optimiser leaves them alone) and excluded by [`Qpm::trainable_vars`].
pub const NORMALIZER_PREFIX: &str = "norm.";

const NORM_ACTION_MEAN: &str = "norm.action_mean";
const NORM_ACTION_STD: &str = "norm.action_std";
const NORM_Q_OFFSET: &str = "norm.quantity_offset_g";
const NORM_Q_SCALE: &str = "norm.quantity_scale_g";

/// Additive mask value for attention that is not allowed: `exp` of it is exactly 0 in f32.
const MASKED: f32 = -1e9;

#[derive(Debug, Clone)]
struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    fn new(d: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(d, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(d, "bias", candle_nn::Init::Const(0.0))?,
        })
    }

    /// The fused kernel has no backward pass, so training must take the slow one.
    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let eps = LAYER_NORM_EPS as f32;
        if train {
            candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, eps)
        } else {
            candle_nn::ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, eps)
        }
    }
}

#[derive(Debug, Clone)]
struct Block {
    ln1: LayerNorm,
    qkv: Linear,
    out: Linear,
    ln2: LayerNorm,
    up: Linear,
    down: Linear,
}

/// A Quantity Prediction Model.
#[derive(Debug, Clone)]
pub struct Qpm {
    cfg: QpmConfig,
    hist_embed: Linear,
    future_embed: Linear,
    pos: Tensor,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
    head: Linear,
    action_mean: Tensor,
    action_std: Tensor,
    q_offset: Tensor,
    q_scale: Tensor,
    mask: Tensor,
}

impl Qpm {
    /// Builds the model from `vb`: fresh variables from a [`VarMap`] (then set the
    /// normaliser with [`Qpm::set_normalizer`]), or a loaded weight file, which carries its
    /// normaliser.
    pub fn new(cfg: QpmConfig, vb: VarBuilder) -> Result<Self, QpmError> {
        cfg.validate()?;
        let d = cfg.d_model;
        let t = cfg.sequence_len();
        let hist_embed = candle_nn::linear(1 + ACTION_DIM, d, vb.pp("hist_embed"))?;
        let future_embed = candle_nn::linear(ACTION_DIM, d, vb.pp("future_embed"))?;
        let pos =
            vb.get_with_hints((t, d), "pos", candle_nn::Init::Randn { mean: 0.0, stdev: 0.1 })?;
        let mut blocks = Vec::with_capacity(cfg.layers);
        for l in 0..cfg.layers {
            let vb = vb.pp(format!("layers.{l}"));
            blocks.push(Block {
                ln1: LayerNorm::new(d, vb.pp("ln1"))?,
                qkv: candle_nn::linear(d, 3 * d, vb.pp("attn.qkv"))?,
                out: candle_nn::linear(d, d, vb.pp("attn.out"))?,
                ln2: LayerNorm::new(d, vb.pp("ln2"))?,
                up: candle_nn::linear(d, cfg.ffn_dim(), vb.pp("ffn.up"))?,
                down: candle_nn::linear(cfg.ffn_dim(), d, vb.pp("ffn.down"))?,
            });
        }
        let ln_f = LayerNorm::new(d, vb.pp("ln_f"))?;
        let head = candle_nn::linear(d, 1, vb.pp("head"))?;
        let c0 = candle_nn::Init::Const(0.0);
        let c1 = candle_nn::Init::Const(1.0);
        let action_mean = vb.get_with_hints(ACTION_DIM, NORM_ACTION_MEAN, c0)?;
        let action_std = vb.get_with_hints(ACTION_DIM, NORM_ACTION_STD, c1)?;
        let q_offset = vb.get_with_hints(1, NORM_Q_OFFSET, c0)?;
        let q_scale = vb.get_with_hints(1, NORM_Q_SCALE, c1)?;
        let mask = causal_mask(cfg.history, cfg.horizon, vb.device())?;
        Ok(Self {
            cfg,
            hist_embed,
            future_embed,
            pos,
            blocks,
            ln_f,
            head,
            action_mean,
            action_std,
            q_offset,
            q_scale,
            mask,
        })
    }

    pub fn config(&self) -> &QpmConfig {
        &self.cfg
    }

    /// Writes `norm` into the model's normaliser variables in `varmap` (the one the model
    /// was built from; the model sees the change, it shares their storage).
    pub fn set_normalizer(
        &self,
        varmap: &mut VarMap,
        norm: &QpmNormalizer,
    ) -> Result<(), QpmError> {
        let dev = self.action_mean.device();
        varmap
            .set_one(NORM_ACTION_MEAN, Tensor::from_slice(&norm.action_mean, ACTION_DIM, dev)?)?;
        varmap.set_one(NORM_ACTION_STD, Tensor::from_slice(&norm.action_std, ACTION_DIM, dev)?)?;
        varmap.set_one(NORM_Q_OFFSET, Tensor::from_slice(&[norm.quantity_offset_g], 1, dev)?)?;
        varmap.set_one(NORM_Q_SCALE, Tensor::from_slice(&[norm.quantity_scale_g], 1, dev)?)?;
        Ok(())
    }

    /// The normaliser the model currently uses.
    pub fn normalizer(&self) -> Result<QpmNormalizer, QpmError> {
        Ok(QpmNormalizer {
            action_mean: to_array(&self.action_mean)?,
            action_std: to_array(&self.action_std)?,
            quantity_offset_g: scalar(&self.q_offset)?,
            quantity_scale_g: scalar(&self.q_scale)?,
        })
    }

    /// The variables of `varmap` an optimiser should update: all but the normaliser.
    pub fn trainable_vars(varmap: &VarMap) -> Vec<Var> {
        let Ok(data) = varmap.data().lock() else {
            return Vec::new();
        };
        let mut named: Vec<(&String, &Var)> =
            data.iter().filter(|(name, _)| !name.starts_with(NORMALIZER_PREFIX)).collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        named.into_iter().map(|(_, v)| v.clone()).collect()
    }

    /// The raw output in grams, (B, K): `q_{t+k+1} - q_t` for the delta variant, the
    /// absolute `q_{t+k+1}` for the absolute one. `train` selects the differentiable (slow)
    /// LayerNorm and softmax; inference takes the fused kernels.
    pub fn forward_g(&self, batch: &QpmBatch, train: bool) -> candle_core::Result<Tensor> {
        let (b, h) = batch.hist_dq_g.dims2()?;
        let k = batch.future_actions.dim(1)?;
        if h != self.cfg.history || k != self.cfg.horizon {
            candle_core::bail!(
                "batch has {h} history and {k} future tokens, the model {} and {}",
                self.cfg.history,
                self.cfg.horizon
            );
        }
        let mean = self.action_mean.detach();
        let std = self.action_std.detach();
        let offset = self.q_offset.detach();
        let scale = self.q_scale.detach();
        let hist_q = match self.cfg.variant {
            QpmVariant::Delta => batch.hist_dq_g.clone(),
            QpmVariant::Absolute => batch.hist_dq_g.broadcast_add(&batch.q_now_g)?,
        };
        let hist_q = hist_q.broadcast_sub(&offset)?.broadcast_div(&scale)?.unsqueeze(2)?;
        let norm_actions = |a: &Tensor| -> candle_core::Result<Tensor> {
            a.broadcast_sub(&mean)?.broadcast_div(&std)
        };
        let hist_in = Tensor::cat(&[hist_q, norm_actions(&batch.hist_actions)?], D::Minus1)?;
        let hist = self.hist_embed.forward(&hist_in)?;
        let fut = self.future_embed.forward(&norm_actions(&batch.future_actions)?)?;
        let mut x = Tensor::cat(&[hist, fut], 1)?.broadcast_add(&self.pos)?;
        for block in &self.blocks {
            x = self.block_forward(block, &x, train)?;
        }
        let y = self.ln_f.forward(&x.narrow(1, h, k)?, train)?;
        let y = self.head.forward(&y)?.reshape((b, k))?;
        y.broadcast_mul(&scale)?.broadcast_add(&offset)
    }

    fn block_forward(&self, blk: &Block, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let (b, t, d) = x.dims3()?;
        let nh = self.cfg.heads;
        let hd = self.cfg.head_dim();
        let a = blk.ln1.forward(x, train)?;
        let qkv = blk.qkv.forward(&a)?.reshape((b, t, 3, nh, hd))?;
        let heads = |i: usize| -> candle_core::Result<Tensor> {
            qkv.narrow(2, i, 1)?.squeeze(2)?.transpose(1, 2)?.contiguous()
        };
        let (q, kk, v) = (heads(0)?, heads(1)?, heads(2)?);
        let scores =
            (q.matmul(&kk.t()?.contiguous()?)? / (hd as f64).sqrt())?.broadcast_add(&self.mask)?;
        let p = if train {
            candle_nn::ops::softmax(&scores, D::Minus1)?
        } else {
            candle_nn::ops::softmax_last_dim(&scores)?
        };
        let att = p.matmul(&v)?.transpose(1, 2)?.contiguous()?.reshape((b, t, d))?;
        let x = (x + blk.out.forward(&att)?)?;
        let m = blk.ln2.forward(&x, train)?;
        let m = blk.up.forward(&m)?;
        let m = match self.cfg.activation {
            Activation::Relu => m.relu()?,
            Activation::Silu => m.silu()?,
            Activation::Gelu => m.gelu()?,
        };
        x + blk.down.forward(&m)?
    }

    /// Eq. 8: mean over samples and steps of the squared error in grams. For the absolute
    /// variant the error `q_{t+k} - q_hat_{t+k}` is the same number of grams, so the two
    /// losses compare directly.
    pub fn loss(&self, batch: &QpmBatch) -> candle_core::Result<Tensor> {
        let pred = self.forward_g(batch, true)?;
        let target = match self.cfg.variant {
            QpmVariant::Delta => batch.future_dq_g.clone(),
            QpmVariant::Absolute => batch.future_dq_g.broadcast_add(&batch.q_now_g)?,
        };
        (pred - target)?.sqr()?.mean_all()
    }

    /// Predicted `q_hat_{t+k} - q_t`, grams, (B, K), for k = 1..=K.
    pub fn predict_delta_g(&self, batch: &QpmBatch) -> candle_core::Result<Tensor> {
        let out = self.forward_g(batch, false)?;
        match self.cfg.variant {
            QpmVariant::Delta => Ok(out),
            QpmVariant::Absolute => out.broadcast_sub(&batch.q_now_g),
        }
    }

    /// Predicted `q_hat_{t+k}`, grams, (B, K): `q_t + delta_q_hat` for the delta variant
    /// (Eq. 7), the output itself for the absolute one.
    pub fn predict_quantity_g(&self, batch: &QpmBatch) -> candle_core::Result<Tensor> {
        let out = self.forward_g(batch, false)?;
        match self.cfg.variant {
            QpmVariant::Delta => out.broadcast_add(&batch.q_now_g),
            QpmVariant::Absolute => Ok(out),
        }
    }

    /// Copies every weight out into plain row-major `Vec<f32>`s, for inference without
    /// candle (the tree search of `mpar`).
    pub fn export_weights(&self) -> Result<QpmWeights, QpmError> {
        let layers = self
            .blocks
            .iter()
            .map(|b| {
                Ok(QpmLayerWeights {
                    ln1: ln_weights(&b.ln1)?,
                    qkv: dense(&b.qkv)?,
                    out: dense(&b.out)?,
                    ln2: ln_weights(&b.ln2)?,
                    up: dense(&b.up)?,
                    down: dense(&b.down)?,
                })
            })
            .collect::<Result<Vec<_>, QpmError>>()?;
        Ok(QpmWeights {
            config: self.cfg.clone(),
            normalizer: self.normalizer()?,
            hist_embed: dense(&self.hist_embed)?,
            future_embed: dense(&self.future_embed)?,
            pos: flat(&self.pos)?,
            layers,
            ln_f: ln_weights(&self.ln_f)?,
            head: dense(&self.head)?,
        })
    }
}

/// (T, T) additive mask: history rows see the history; future row `H + k` sees the history
/// and future tokens `0..=k`.
fn causal_mask(h: usize, k: usize, device: &Device) -> candle_core::Result<Tensor> {
    let t = h + k;
    let mut m = vec![0f32; t * t];
    for i in 0..t {
        let visible = if i < h { h } else { i + 1 };
        for v in &mut m[i * t + visible..(i + 1) * t] {
            *v = MASKED;
        }
    }
    Tensor::from_vec(m, (t, t), device)
}

fn flat(t: &Tensor) -> Result<Vec<f32>, QpmError> {
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
}

fn dense(l: &Linear) -> Result<DenseWeights, QpmError> {
    let (out_dim, in_dim) = l.weight().dims2()?;
    let bias = match l.bias() {
        Some(b) => flat(b)?,
        None => vec![0.0; out_dim],
    };
    Ok(DenseWeights { in_dim, out_dim, weight: flat(l.weight())?, bias })
}

fn ln_weights(l: &LayerNorm) -> Result<LayerNormWeights, QpmError> {
    Ok(LayerNormWeights { weight: flat(&l.weight)?, bias: flat(&l.bias)? })
}

fn to_array(t: &Tensor) -> Result<[f32; ACTION_DIM], QpmError> {
    let v = flat(t)?;
    v.as_slice().try_into().map_err(|_| QpmError::Length {
        what: "normaliser action statistics",
        expected: ACTION_DIM,
        actual: v.len(),
    })
}

fn scalar(t: &Tensor) -> Result<f32, QpmError> {
    let v = flat(t)?;
    v.first().copied().ok_or(QpmError::Empty("normaliser scalar"))
}
