//! The Quantity Prediction Model (paper Sec. IV-C): given the recent quantities and
//! actions and a candidate sequence of K future actions, it predicts the quantity change
//! each prefix of the sequence causes (Eq. 7, delta variant) or, for the ablation, the
//! absolute quantity (Eq. 6).
//!
//! - [`QpmConfig`]: size and formulation (serde, for configs and model cards).
//! - [`QpmSample::windows`] cuts training windows from an episode; [`QpmHistory`] is the
//!   same history as the controller builds it live; [`QpmBatch`] stacks them as tensors.
//! - [`Qpm`]: the candle network, with its [`QpmNormalizer`] stored among its variables;
//!   [`Qpm::loss`] is Eq. 8, [`Qpm::export_weights`] hands plain arrays to `mpar`.

mod config;
mod data;
mod model;
mod weights;

pub use config::{Activation, QpmConfig, QpmVariant, ACTION_DIM, LAYER_NORM_EPS};
pub use data::{QpmBatch, QpmHistory, QpmNormalizer, QpmSample};
pub use model::{Qpm, NORMALIZER_PREFIX};
pub use weights::{DenseWeights, LayerNormWeights, QpmLayerWeights, QpmWeights};

/// What can go wrong building, feeding or exporting a QPM.
#[derive(Debug, thiserror::Error)]
pub enum QpmError {
    #[error("invalid QPM configuration: {0}")]
    Config(String),
    #[error("{what} has length {actual}, expected {expected}")]
    Length { what: &'static str, expected: usize, actual: usize },
    #[error("{0} is empty")]
    Empty(&'static str),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}
