//! Training, saving, loading and evaluating a QPM through the shared fit loop
//! ([`crate::train::fit`]), so it gets the same seeded episode split, early stopping,
//! weight files and model cards as the skill policy.
//!
//! The normaliser lives among the model's variables (so a weight file carries it), but it
//! is fitted, not learned: the fit loop is handed a second store holding only
//! [`Qpm::trainable_vars`], sharing their storage with the full one that is saved.

use candle_core::Device;
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use super::{Qpm, QpmBatch, QpmConfig, QpmError, QpmNormalizer, QpmSample, QpmVariant};
use crate::demo::Episode;
use crate::train::{
    self, fit, held_out, seeded_var_builder, split_episodes, DatasetSummary, EpochProgress,
    FitConfig, FitReport, ModelCard, TrainError, WeightsMeta,
};

/// The `kind` of QPM weight files and cards.
pub const QPM_KIND: &str = "qpm";

/// Why a QPM could not be trained, saved, loaded or evaluated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum QpmTrainError {
    #[error(transparent)]
    Qpm(#[from] QpmError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("tensor computation: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("no QPM windows: every episode is shorter than the horizon")]
    NoSamples,
    #[error("the QPM config in the weight file cannot be read: {0}")]
    Meta(serde_json::Error),
}

/// The windows of every episode in `indices`, with each episode's target kept for grouping;
/// actions in the episode's pour frame ([`crate::demo::to_pour_frame`]), as the controller
/// gives them.
pub fn episode_windows(
    episodes: &[Episode],
    indices: impl IntoIterator<Item = usize>,
    cfg: &QpmConfig,
) -> Result<Vec<QpmSample>, QpmError> {
    let mut all = Vec::new();
    for i in indices {
        let e = &episodes[i];
        let quantities: Vec<f32> = e.quantities_g().collect();
        let origin = e.pour_origin();
        let actions: Vec<[f32; 6]> =
            e.frames.iter().map(|f| crate::demo::to_pour_frame(&f.action, &origin)).collect();
        all.extend(QpmSample::windows(&quantities, &actions, e.target_g as f32, cfg)?);
    }
    Ok(all)
}

/// Prediction errors in grams: of the first predicted step and of the K-th, averaged
/// over windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QpmMetrics {
    pub windows: usize,
    /// Mean |q_hat_{t+1} - q_{t+1}|, grams.
    pub one_step_mae_g: f64,
    /// Mean |q_hat_{t+K} - q_{t+K}|, grams.
    pub k_step_mae_g: f64,
    /// Mean over all K steps, grams.
    pub mean_mae_g: f64,
}

/// Errors of `qpm` on `samples`, in batches of `batch` windows.
pub fn evaluate_qpm(
    qpm: &Qpm,
    samples: &[QpmSample],
    device: &Device,
) -> Result<QpmMetrics, QpmTrainError> {
    let k = qpm.config().horizon;
    let (mut first, mut last, mut all) = (0f64, 0f64, 0f64);
    for chunk in samples.chunks(1024) {
        let batch = QpmBatch::from_samples(chunk, device)?;
        let pred = qpm.predict_delta_g(&batch)?.to_vec2::<f32>()?;
        for (p, s) in pred.iter().zip(chunk) {
            let err = |i: usize| f64::from((p[i] - s.future_dq_g[i]).abs());
            first += err(0);
            last += err(k - 1);
            all += (0..k).map(err).sum::<f64>() / k as f64;
        }
    }
    let n = samples.len().max(1) as f64;
    Ok(QpmMetrics {
        windows: samples.len(),
        one_step_mae_g: first / n,
        k_step_mae_g: last / n,
        mean_mae_g: all / n,
    })
}

/// A trained QPM with what its card needs.
pub struct TrainedQpm {
    pub qpm: Qpm,
    pub varmap: VarMap,
    pub report: FitReport,
    /// On the validation windows (the training ones when there are none).
    pub metrics: QpmMetrics,
    pub dataset: DatasetSummary,
    pub fit_config: FitConfig,
    pub command: String,
}

fn normaliser_json(n: &QpmNormalizer) -> serde_json::Value {
    serde_json::json!({
        "action_mean": n.action_mean,
        "action_std": n.action_std,
        "quantity_offset_g": n.quantity_offset_g,
        "quantity_scale_g": n.quantity_scale_g,
    })
}

impl TrainedQpm {
    /// Saves the weights (normaliser included) and the cards beside them.
    pub fn save(&self, weights: &std::path::Path) -> Result<ModelCard, QpmTrainError> {
        let cfg = self.qpm.config();
        let config = serde_json::to_value(cfg)
            .map_err(|source| TrainError::Json { what: "the QPM config", source })?;
        let normalisation = normaliser_json(&self.qpm.normalizer()?);
        let meta = WeightsMeta { kind: QPM_KIND.into(), config: config.clone(), normalisation };
        train::save_weights(&self.varmap, &meta, weights)?;
        let variant = match cfg.variant {
            QpmVariant::Delta => "delta (Eq. 7)",
            QpmVariant::Absolute => "absolute (Eq. 6, ablation)",
        };
        let card = ModelCard {
            kind: QPM_KIND.into(),
            summary: format!(
                "Quantity Prediction Model, {variant}: causal Transformer, H = {}, K = {}, \
                 d = {}, {} layer(s).",
                cfg.history, cfg.horizon, cfg.d_model, cfg.layers
            ),
            weights_file: weights
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            weights_sha256: train::file_sha256(weights)?,
            parameters: Qpm::trainable_vars(&self.varmap).iter().map(|v| v.elem_count()).sum(),
            config,
            normalisation: meta.normalisation,
            dataset: self.dataset.clone(),
            fit_config: self.fit_config.clone(),
            fit: self.report.clone(),
            metrics: serde_json::to_value(&self.metrics)
                .map_err(|source| TrainError::Json { what: "the QPM metrics", source })?,
            seed: self.fit_config.seed,
            command: self.command.clone(),
        };
        card.write_beside(weights)?;
        Ok(card)
    }
}

/// Rebuilds a QPM from its weight file alone; returns its variable store too.
pub fn load_qpm(path: &std::path::Path, device: &Device) -> Result<(Qpm, VarMap), QpmTrainError> {
    let (meta, tensors) = train::read_weights(path, device)?;
    if meta.kind != QPM_KIND {
        return Err(TrainError::KindMismatch { expected: QPM_KIND.into(), found: meta.kind }.into());
    }
    let cfg: QpmConfig = serde_json::from_value(meta.config).map_err(QpmTrainError::Meta)?;
    let varmap = VarMap::new();
    let qpm = Qpm::new(cfg, seeded_var_builder(&varmap, 0, device))?;
    train::load_into_varmap(&varmap, tensors)?;
    Ok((qpm, varmap))
}

/// Trains a QPM on `episodes`: episode-level split (`validation_fraction`, seeded by
/// `fit_config.seed`), normaliser fitted on the training windows, seeded initial weights,
/// then [`fit`] on Eq. 8 (delta) or its absolute counterpart.
pub fn train_qpm(
    episodes: &[Episode],
    cfg: QpmConfig,
    fit_config: &FitConfig,
    validation_fraction: f64,
    command: &str,
    progress: impl FnMut(&EpochProgress),
) -> Result<TrainedQpm, QpmTrainError> {
    cfg.validate()?;
    let split = split_episodes(episodes.len(), validation_fraction, fit_config.seed)?;
    let train_samples = episode_windows(episodes, split.train.iter().copied(), &cfg)?;
    let validation_samples = episode_windows(episodes, split.validation.iter().copied(), &cfg)?;
    if train_samples.is_empty() {
        return Err(QpmTrainError::NoSamples);
    }
    let device = Device::Cpu;
    let mut varmap = VarMap::new();
    let qpm = Qpm::new(cfg.clone(), seeded_var_builder(&varmap, fit_config.seed, &device))?;
    qpm.set_normalizer(&mut varmap, &QpmNormalizer::fit(&train_samples, cfg.variant)?)?;
    // Only the learned variables go to the optimiser; they share storage with `varmap`.
    let trainable = VarMap::new();
    {
        let all = varmap.data().lock().map_err(|_| TrainError::Poisoned)?;
        let mut learned = trainable.data().lock().map_err(|_| TrainError::Poisoned)?;
        for (name, var) in all.iter() {
            if !name.starts_with(super::NORMALIZER_PREFIX) {
                learned.insert(name.clone(), var.clone());
            }
        }
    }
    let report = fit(
        &trainable,
        &train_samples,
        &validation_samples,
        fit_config,
        |samples, _ctx| {
            let owned: Vec<QpmSample> = samples.iter().map(|s| (*s).clone()).collect();
            let batch =
                QpmBatch::from_samples(&owned, &device).map_err(candle_core::Error::wrap)?;
            qpm.loss(&batch)
        },
        progress,
    )?;
    let judged = held_out(&train_samples, &validation_samples);
    let metrics = evaluate_qpm(&qpm, judged, &device)?;
    let dataset = DatasetSummary::of_split(episodes, &split, &train_samples, &validation_samples);
    Ok(TrainedQpm {
        qpm,
        varmap,
        report,
        metrics,
        dataset,
        fit_config: fit_config.clone(),
        command: command.to_string(),
    })
}
