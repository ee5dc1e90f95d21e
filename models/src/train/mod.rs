//! What every learned model of this crate shares when it trains: a seeded episode-level
//! train/validation split, seeded parameter initialisation, one fit loop (AdamW, seeded
//! mini-batch shuffling, early stopping on the validation loss, a wall-clock budget and a
//! progress callback), weight files (safetensors with the model's config and normalisation
//! in the header) and model cards (JSON plus a short Markdown page beside the weights).
//!
//! The fit loop knows nothing of any model: it takes the `VarMap` holding the trainable
//! variables and a closure that turns a mini-batch of samples into a scalar loss, so the
//! skill policy and the Quantity Prediction Model train through the same code.

mod card;
mod fit;
mod init;
mod split;
mod weights;

pub use card::{card_paths, file_sha256, held_out, DatasetSummary, ModelCard};
pub use fit::{
    fit, fit_judged, BatchContext, EpochLosses, EpochProgress, FitConfig, FitReport, Phase,
    StopReason,
};
pub use init::seeded_var_builder;
pub use split::{split_episodes, EpisodeSplit};
pub use weights::{load_into_varmap, read_weights, save_weights, WeightsMeta};

/// Why training, a weight file or a model card failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    #[error("tensor computation: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("weight file format: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("JSON of {what}: {source}")]
    Json { what: &'static str, source: serde_json::Error },
    #[error("invalid training setting {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: &'static str },
    #[error("nothing to train on: the training set is empty")]
    EmptyTrainingSet,
    #[error("the loss became {value} at epoch {epoch}, batch {batch}: lower the learning rate")]
    NonFiniteLoss { epoch: usize, batch: usize, value: f64 },
    #[error("weight file has no `{0}` entry in its header")]
    MissingMetadata(&'static str),
    #[error("weight file holds a {found} model, expected {expected}")]
    KindMismatch { expected: String, found: String },
    #[error("weight file lacks tensor `{0}` that the model needs")]
    MissingTensor(String),
    #[error("weight file holds tensor `{0}` that the model does not have")]
    UnexpectedTensor(String),
    #[error(
        "tensor `{name}` has shape {found:?} in the weight file, the model wants {expected:?}"
    )]
    ShapeMismatch { name: String, expected: Vec<usize>, found: Vec<usize> },
    #[error("weights {path} do not match their card (sha256 {found}, card says {expected})")]
    CardMismatch { path: std::path::PathBuf, expected: String, found: String },
    #[error("judging the weights of epoch {epoch}: {source}")]
    Judge { epoch: usize, source: Box<dyn std::error::Error + Send + Sync> },
    #[error("the variable store's lock was poisoned by a panic elsewhere")]
    Poisoned,
}

impl TrainError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        TrainError::Io { path: path.to_path_buf(), source }
    }
}
