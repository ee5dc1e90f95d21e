//! Model cards: what a set of weights is, what it was trained on and how well it did,
//! written as JSON (for tools) and a short Markdown page (for people) beside the weights.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::fit::{FitConfig, FitReport};
use super::split::EpisodeSplit;
use super::TrainError;
use crate::dataset::dataset_hash;
use crate::demo::Episode;

/// The data a model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSummary {
    /// [`dataset_hash`] of all episodes, training and validation, in their given order.
    pub sha256: String,
    pub episodes: usize,
    pub train_episodes: usize,
    pub validation_episodes: usize,
    pub train_samples: usize,
    pub validation_samples: usize,
    /// Materials present, sorted, without repeats.
    pub materials: Vec<String>,
}

impl DatasetSummary {
    /// Summarises `episodes` as `split` divided them, with the samples drawn from each side.
    pub fn of_split<T>(
        episodes: &[Episode],
        split: &EpisodeSplit,
        train_samples: &[T],
        validation_samples: &[T],
    ) -> Self {
        DatasetSummary::new(
            episodes,
            split.train.len(),
            train_samples.len(),
            validation_samples.len(),
        )
    }

    /// Summarises `episodes` split into `train_episodes` and the rest.
    pub fn new(
        episodes: &[Episode],
        train_episodes: usize,
        train_samples: usize,
        validation_samples: usize,
    ) -> Self {
        let mut materials: Vec<String> = episodes.iter().map(|e| e.material.clone()).collect();
        materials.sort();
        materials.dedup();
        DatasetSummary {
            sha256: dataset_hash(episodes),
            episodes: episodes.len(),
            train_episodes,
            validation_episodes: episodes.len().saturating_sub(train_episodes),
            train_samples,
            validation_samples,
            materials,
        }
    }
}

/// The card of one weight file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// The model family, as in the weight file's header.
    pub kind: String,
    /// A one-line description, e.g. "skill policy, ACT head, goal-weighted".
    pub summary: String,
    /// File name of the weights, relative to the card.
    pub weights_file: String,
    pub weights_sha256: String,
    pub parameters: usize,
    pub config: serde_json::Value,
    pub normalisation: serde_json::Value,
    pub dataset: DatasetSummary,
    pub fit_config: FitConfig,
    pub fit: FitReport,
    /// Model-specific validation metrics in physical units, as a flat JSON object.
    pub metrics: serde_json::Value,
    pub seed: u64,
    /// The command line that rebuilds these weights from the same data.
    pub command: String,
}

/// Where the JSON and Markdown cards of a weight file go: `policy.safetensors` has
/// `policy.card.json` and `policy.card.md`.
pub fn card_paths(weights: &Path) -> (PathBuf, PathBuf) {
    (weights.with_extension("card.json"), weights.with_extension("card.md"))
}

impl ModelCard {
    /// Writes the JSON and Markdown cards beside `weights`.
    pub fn write_beside(&self, weights: &Path) -> Result<(), TrainError> {
        let (json_path, md_path) = card_paths(weights);
        let json = serde_json::to_string_pretty(self)
            .map_err(|source| TrainError::Json { what: "the model card", source })?;
        std::fs::write(&json_path, json + "\n").map_err(|e| TrainError::io(&json_path, e))?;
        std::fs::write(&md_path, self.to_markdown()).map_err(|e| TrainError::io(&md_path, e))
    }

    /// Reads the JSON card of `weights`.
    pub fn read_beside(weights: &Path) -> Result<ModelCard, TrainError> {
        let (json_path, _) = card_paths(weights);
        let text = crate::files::read_text_capped(&json_path, crate::files::MAX_JSON_BYTES)?;
        serde_json::from_str(&text)
            .map_err(|source| TrainError::Json { what: "the model card", source })
    }

    /// Checks that `weights` are the file this card describes.
    pub fn verify_weights(&self, weights: &Path) -> Result<(), TrainError> {
        let found = file_sha256(weights)?;
        if found == self.weights_sha256 {
            Ok(())
        } else {
            Err(TrainError::CardMismatch {
                path: weights.to_path_buf(),
                expected: self.weights_sha256.clone(),
                found,
            })
        }
    }

    /// The short human card.
    pub fn to_markdown(&self) -> String {
        let mut md = String::new();
        let fit = &self.fit;
        let _ = writeln!(md, "# {}\n\n{}\n", self.kind, self.summary);
        let _ = writeln!(md, "| | |\n|---|---|");
        let _ =
            writeln!(md, "| weights | `{}` ({} parameters) |", self.weights_file, self.parameters);
        let _ = writeln!(md, "| weights sha256 | `{}` |", self.weights_sha256);
        let _ = writeln!(md, "| dataset sha256 | `{}` |", self.dataset.sha256);
        let _ = writeln!(
            md,
            "| episodes | {} ({} train, {} validation; {} / {} samples) |",
            self.dataset.episodes,
            self.dataset.train_episodes,
            self.dataset.validation_episodes,
            self.dataset.train_samples,
            self.dataset.validation_samples
        );
        let _ = writeln!(md, "| materials | {} |", self.dataset.materials.join(", "));
        let _ = writeln!(
            md,
            "| best epoch | {} of {} ({:?}) |",
            fit.best_epoch, fit.epochs_run, fit.stop
        );
        let _ = writeln!(md, "| train loss | {:.5} |", fit.best_train_loss);
        match fit.best_validation_loss {
            Some(v) => {
                let _ = writeln!(md, "| validation loss | {v:.5} |");
            }
            None => {
                let _ = writeln!(md, "| validation loss | none (no validation set) |");
            }
        }
        if let Some(score) = fit.best_judged_score {
            let _ = writeln!(
                md,
                "| epoch chosen by | closed-loop MAE on the tuning pours, {score:.3} g ({:.0} s of pouring) |",
                fit.judge_time_s
            );
        }
        if let Some(metrics) = self.metrics.as_object() {
            for (name, value) in metrics {
                match value.as_f64() {
                    Some(x) if value.is_f64() => {
                        let _ = writeln!(md, "| {} | {x:.4} |", name.replace('_', " "));
                    }
                    _ => {
                        let _ = writeln!(md, "| {} | {value} |", name.replace('_', " "));
                    }
                }
            }
        }
        let _ = writeln!(
            md,
            "| training time | {:.1} s ({} steps, {:.1} ms a step) |",
            fit.training_time_s, fit.steps, fit.mean_step_ms
        );
        let _ = writeln!(md, "| seed | {} |", self.seed);
        let _ = writeln!(md, "\nRebuild with:\n\n```sh\n{}\n```", self.command);
        md
    }
}

/// SHA-256 (hex) of a file's bytes.
pub fn file_sha256(path: &Path) -> Result<String, TrainError> {
    let bytes = crate::files::read_capped(path, crate::files::MAX_WEIGHTS_BYTES)?;
    Ok(hex::encode(Sha256::digest(&bytes)))
}

/// The samples a trained model's card metrics are computed on: the held-out ones, or the
/// training ones when the split kept none back.
pub fn held_out<'a, T>(train_samples: &'a [T], validation_samples: &'a [T]) -> &'a [T] {
    if validation_samples.is_empty() {
        train_samples
    } else {
        validation_samples
    }
}
