//! A QPM's weights as plain row-major arrays, the hand-off from the candle model to code
//! that runs it without candle (MPAR's tree search).

use super::config::QpmConfig;
use super::data::QpmNormalizer;

/// A linear layer `y = x W^T + b`, `W` (out_dim, in_dim) row-major as candle stores it.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseWeights {
    pub in_dim: usize,
    pub out_dim: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// LayerNorm scale and shift.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerNormWeights {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// One pre-LN Transformer block. `qkv`'s outputs are `[q | k | v]`, each `heads` blocks of
/// `head_dim` columns.
#[derive(Debug, Clone, PartialEq)]
pub struct QpmLayerWeights {
    pub ln1: LayerNormWeights,
    pub qkv: DenseWeights,
    pub out: DenseWeights,
    pub ln2: LayerNormWeights,
    pub up: DenseWeights,
    pub down: DenseWeights,
}

/// Everything needed to run a QPM.
#[derive(Debug, Clone, PartialEq)]
pub struct QpmWeights {
    pub config: QpmConfig,
    pub normalizer: QpmNormalizer,
    /// Input `[quantity feature, 6D action]` of history tokens.
    pub hist_embed: DenseWeights,
    /// Input: the 6D action of future tokens.
    pub future_embed: DenseWeights,
    /// (H + K, d_model) position embedding.
    pub pos: Vec<f32>,
    pub layers: Vec<QpmLayerWeights>,
    pub ln_f: LayerNormWeights,
    /// d_model -> 1.
    pub head: DenseWeights,
}
