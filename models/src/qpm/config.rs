//! The QPM's shape and formulation, as written in a model card or a training config.

use serde::{Deserialize, Serialize};

use super::QpmError;

/// Number of action features: x, y, z (mm), roll, pitch, yaw (deg).
pub const ACTION_DIM: usize = 6;

/// Epsilon of every LayerNorm of the QPM. Fixed rather than configured so that the tree
/// search in `mpar` and the candle model can never disagree about it.
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// What the QPM predicts for each future token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpmVariant {
    /// Paper Eq. 7: history quantities enter as `q_{t-i} - q_t` and the model predicts
    /// `q_{t+k} - q_t`. Trajectories from every stage of a pour land in one compact space,
    /// which is what lets it extrapolate to unseen targets.
    Delta,
    /// Paper Eq. 6, the ablation: history quantities enter as the absolute poured
    /// quantities `q_{t-i}` (the same numbers the delta model sees, plus `q_t`), and the
    /// model predicts the absolute `q_{t+k}`. Same architecture, tokens, parameter count and
    /// a normaliser of the same form (an offset and a scale fitted to its own targets), so a
    /// comparison isolates the choice of representation. Its loss is the same error in
    /// grams as the delta model's, `(q_{t+k} - q_hat_{t+k})^2`.
    Absolute,
}

/// Nonlinearity of the feed-forward blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// The cheapest on CPU (measured about 12x cheaper than tanh-GELU at d = 64).
    Relu,
    /// `x * sigmoid(x)`.
    Silu,
    /// The tanh approximation of GELU (candle's `Tensor::gelu`).
    Gelu,
}

/// Shape and formulation of a Quantity Prediction Model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QpmConfig {
    /// H: history tokens (observed quantities and the actions that led to them).
    pub history: usize,
    /// K: future tokens (candidate actions), one prediction each.
    pub horizon: usize,
    /// Width of the residual stream.
    pub d_model: usize,
    /// Attention heads; must divide `d_model`.
    pub heads: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Hidden width of the feed-forward block as a multiple of `d_model`.
    pub ffn_multiplier: usize,
    pub activation: Activation,
    pub variant: QpmVariant,
}

impl Default for QpmConfig {
    /// The shipped size: H = 10, K = 8 as in the paper; d = 32, one block, 4 heads, ReLU,
    /// because MPAR evaluates 6561 candidates inside a 100 ms control tick on two shared
    /// cores, and at this size the tree search measured a few milliseconds (two blocks
    /// doubled the p99 past the 10 ms budget in the reference measurements).
    fn default() -> Self {
        Self {
            history: 10,
            horizon: 8,
            d_model: 32,
            heads: 4,
            layers: 1,
            ffn_multiplier: 4,
            activation: Activation::Relu,
            variant: QpmVariant::Delta,
        }
    }
}

impl QpmConfig {
    /// Checks the sizes a model can be built with.
    pub fn validate(&self) -> Result<(), QpmError> {
        let positive = [
            ("history", self.history),
            ("horizon", self.horizon),
            ("d_model", self.d_model),
            ("heads", self.heads),
            ("layers", self.layers),
            ("ffn_multiplier", self.ffn_multiplier),
        ];
        for (field, value) in positive {
            if value == 0 {
                return Err(QpmError::Config(format!("{field} must be at least 1")));
            }
        }
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(QpmError::Config(format!(
                "d_model {} is not a multiple of heads {}",
                self.d_model, self.heads
            )));
        }
        Ok(())
    }

    /// Tokens in one sequence, history then future.
    pub fn sequence_len(&self) -> usize {
        self.history + self.horizon
    }

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.d_model / self.heads
    }

    /// Hidden width of the feed-forward block.
    pub fn ffn_dim(&self) -> usize {
        self.d_model * self.ffn_multiplier
    }
}
