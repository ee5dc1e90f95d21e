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
//! - [`train_qpm`], [`load_qpm`], [`evaluate_qpm`]: through the shared fit loop, weight
//!   files and model cards of [`crate::train`].

mod config;
mod data;
mod model;
mod train;
mod weights;

pub use config::{Activation, QpmConfig, QpmVariant, ACTION_DIM, LAYER_NORM_EPS};
pub use data::{QpmBatch, QpmHistory, QpmNormalizer, QpmSample};
pub use model::{Qpm, NORMALIZER_PREFIX};
pub use train::{
    episode_windows, evaluate_qpm, load_qpm, train_qpm, QpmMetrics, QpmTrainError, TrainedQpm,
    QPM_KIND,
};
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
