//! The fit loop shared by every model.

use std::time::Instant;

use candle_core::{Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::TrainError;

/// How to fit. Defaults are sized for the 2-core CPU machines the project trains on: a
/// d=64 network at batch 256 costs a few tens of milliseconds a step, so 60 epochs of a
/// few thousand samples fit in minutes, and early stopping usually ends sooner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitConfig {
    pub max_epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Epochs without an improvement of the monitored loss before stopping.
    pub patience: usize,
    /// Relative improvement of the monitored loss that counts as one (0.001 = 0.1 %).
    pub min_relative_improvement: f64,
    /// Wall-clock budget for the whole fit, seconds; `None` for no limit.
    pub budget_s: Option<f64>,
    /// Seeds the split, the initial weights and the shuffling.
    pub seed: u64,
    /// Keep an exponential moving average of the weights with this decay per step (0.999 =
    /// a memory of about a thousand steps), and validate, judge and keep the average
    /// rather than the last step's weights; `None` keeps the raw weights.
    pub ema_decay: Option<f64>,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            max_epochs: 60,
            batch_size: 256,
            learning_rate: 1e-3,
            weight_decay: 1e-4,
            patience: 8,
            min_relative_improvement: 1e-3,
            budget_s: Some(900.0),
            seed: 0,
            ema_decay: None,
        }
    }
}

impl FitConfig {
    fn validate(&self) -> Result<(), TrainError> {
        let bad = |field, reason| Err(TrainError::InvalidConfig { field, reason });
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be a positive number");
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad("weight_decay", "must be zero or positive");
        }
        if !(self.min_relative_improvement.is_finite() && self.min_relative_improvement >= 0.0) {
            return bad("min_relative_improvement", "must be zero or positive");
        }
        if self.ema_decay.is_some_and(|d| !(d.is_finite() && (0.0..1.0).contains(&d))) {
            return bad("ema_decay", "must be at least 0 and below 1");
        }
        if let Some(b) = self.budget_s {
            if !(b.is_finite() && b > 0.0) {
                return bad("budget_s", "must be a positive number of seconds");
            }
        }
        Ok(())
    }
}

/// Which pass a batch belongs to, so a loss with randomness (diffusion noise) can draw it
/// from a fixed stream for validation and keep validation losses comparable across epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Train,
    Validation,
}

/// Where in the fit a batch is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchContext {
    pub phase: Phase,
    /// 1-based epoch.
    pub epoch: usize,
    /// 0-based batch within this epoch and phase.
    pub batch: usize,
}

/// Reported after every epoch, for a progress bar.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochProgress {
    /// 1-based.
    pub epoch: usize,
    pub max_epochs: usize,
    /// Mean training loss of this epoch (per sample over its batches).
    pub train_loss: f64,
    /// Validation loss after this epoch; `None` without a validation set.
    pub validation_loss: Option<f64>,
    /// The judge's score of this epoch's weights (lower is better), when it judged them.
    pub judged_score: Option<f64>,
    /// The monitored loss of the selected epoch so far, and that epoch.
    pub best_loss: f64,
    pub best_epoch: usize,
    pub epochs_without_improvement: usize,
    pub elapsed_s: f64,
}

/// Losses of one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLosses {
    pub epoch: usize,
    pub train_loss: f64,
    pub validation_loss: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub judged_score: Option<f64>,
}

/// Why the fit ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    MaxEpochs,
    EarlyStopped,
    Budget,
}

/// What the fit did. The variables hold the weights of `best_epoch` when it returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub epochs_run: usize,
    /// The epoch whose weights were kept: the best judged one when a judge scored any
    /// epoch, otherwise the one with the lowest monitored loss.
    pub best_epoch: usize,
    /// The monitored loss (validation, or training without a validation set) at `best_epoch`.
    pub best_loss: f64,
    /// The judge's score at `best_epoch`; `None` when nothing was judged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_judged_score: Option<f64>,
    /// Seconds spent judging, which the budget does not count.
    #[serde(default)]
    pub judge_time_s: f64,
    pub best_train_loss: f64,
    pub best_validation_loss: Option<f64>,
    pub stop: StopReason,
    pub steps: usize,
    pub mean_step_ms: f64,
    pub training_time_s: f64,
    pub history: Vec<EpochLosses>,
    pub train_samples: usize,
    pub validation_samples: usize,
}

/// Fits the variables of `varmap` by AdamW on `loss` over mini-batches of `train`.
///
/// Each epoch shuffles the training samples (ChaCha8 seeded with `cfg.seed`), steps once a
/// batch, then evaluates `validation` in fixed-order batches. The monitored loss is the
/// validation loss, or the training loss when `validation` is empty. Training stops after
/// `cfg.max_epochs`, after `cfg.patience` epochs without a relative improvement of
/// `cfg.min_relative_improvement`, or when `cfg.budget_s` is spent (checked after every
/// batch; the interrupted epoch is still validated). The best epoch's weights are restored
/// before returning, so the caller saves what the report describes.
pub fn fit<T, L, P>(
    varmap: &VarMap,
    train: &[T],
    validation: &[T],
    cfg: &FitConfig,
    loss: L,
    progress: P,
) -> Result<FitReport, TrainError>
where
    L: FnMut(&[&T], BatchContext) -> candle_core::Result<Tensor>,
    P: FnMut(&EpochProgress),
{
    fit_judged(varmap, train, validation, cfg, loss, |_| Ok(None), progress)
}

/// [`fit`], with the kept epoch chosen by `judge` rather than by the monitored loss.
///
/// After each epoch's validation, `judge(epoch)` may score the variables as they are then
/// (lower is better; `None` leaves the epoch unjudged). The weights kept are those of the
/// best-scored epoch, or, until an epoch is scored, those of the lowest monitored loss.
/// Early stopping still follows the monitored loss, so a judge changes which epoch is kept,
/// not how long training runs; the time it takes is not charged to `cfg.budget_s`. This is
/// for scores that the loss does not predict, such as closed-loop pours.
pub fn fit_judged<T, L, J, P>(
    varmap: &VarMap,
    train: &[T],
    validation: &[T],
    cfg: &FitConfig,
    mut loss: L,
    mut judge: J,
    mut progress: P,
) -> Result<FitReport, TrainError>
where
    L: FnMut(&[&T], BatchContext) -> candle_core::Result<Tensor>,
    J: FnMut(usize) -> Result<Option<f64>, TrainError>,
    P: FnMut(&EpochProgress),
{
    cfg.validate()?;
    if train.is_empty() {
        return Err(TrainError::EmptyTrainingSet);
    }
    let start = Instant::now();
    let vars = sorted_vars(varmap)?;
    let params = ParamsAdamW {
        lr: cfg.learning_rate,
        weight_decay: cfg.weight_decay,
        ..ParamsAdamW::default()
    };
    let mut average = match cfg.ema_decay {
        Some(decay) => Some(Average { decay, weights: snapshot(&vars)? }),
        None => None,
    };
    let mut optimiser = AdamW::new(vars.iter().map(|(_, v)| v.clone()).collect(), params)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: Vec<usize> = (0..train.len()).collect();

    // The lowest monitored loss drives early stopping; the selected epoch is what is kept.
    let mut lowest_loss = f64::INFINITY;
    let mut since_best = 0;
    let mut selected: Option<Selected> = None;
    let mut best_weights = snapshot(&vars)?;
    let mut history = Vec::new();
    let mut steps = 0usize;
    let mut step_time_s = 0.0;
    let mut judge_time_s = 0.0;
    let mut stop = StopReason::MaxEpochs;
    let over_budget = |start: &Instant, judge_time_s: f64| {
        cfg.budget_s.is_some_and(|b| start.elapsed().as_secs_f64() - judge_time_s >= b)
    };

    for epoch in 1..=cfg.max_epochs {
        order.shuffle(&mut rng);
        let mut sum = 0.0;
        let mut count = 0usize;
        for (batch, indices) in order.chunks(cfg.batch_size).enumerate() {
            let step_start = Instant::now();
            let samples: Vec<&T> = indices.iter().map(|&i| &train[i]).collect();
            let value = loss(&samples, BatchContext { phase: Phase::Train, epoch, batch })?;
            let scalar = f64::from(value.to_scalar::<f32>()?);
            if !scalar.is_finite() {
                return Err(TrainError::NonFiniteLoss { epoch, batch, value: scalar });
            }
            optimiser.backward_step(&value)?;
            steps += 1;
            if let Some(ema) = average.as_mut() {
                ema.update(&vars, steps)?;
            }
            step_time_s += step_start.elapsed().as_secs_f64();
            sum += scalar * samples.len() as f64;
            count += samples.len();
            if over_budget(&start, judge_time_s) {
                stop = StopReason::Budget;
                break;
            }
        }
        let train_loss = sum / count.max(1) as f64;
        // With an average, the epoch is judged on it; training resumes from the raw weights.
        let raw = average.as_ref().map(|ema| ema.swap_in(&vars)).transpose()?;
        let validation_loss = evaluate(validation, cfg.batch_size, epoch, &mut loss)?;
        let monitored = validation_loss.unwrap_or(train_loss);
        if !monitored.is_finite() {
            return Err(TrainError::NonFiniteLoss { epoch, batch: 0, value: monitored });
        }
        let judge_start = Instant::now();
        let judged_score = judge(epoch)?;
        judge_time_s += judge_start.elapsed().as_secs_f64();
        history.push(EpochLosses { epoch, train_loss, validation_loss, judged_score });
        let improved = monitored < lowest_loss * (1.0 - cfg.min_relative_improvement)
            || lowest_loss.is_infinite();
        if improved {
            lowest_loss = monitored;
            since_best = 0;
        } else {
            since_best += 1;
        }
        let select = match (judged_score, selected.and_then(|s| s.judged_score)) {
            (Some(score), Some(best)) => score < best,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (None, None) => improved,
        };
        let this = Selected { epoch, loss: monitored, train_loss, validation_loss, judged_score };
        if select {
            selected = Some(this);
            best_weights = snapshot(&vars)?;
        }
        if let Some(raw) = raw {
            restore(&vars, &raw)?;
        }
        let kept = selected.unwrap_or(this);
        progress(&EpochProgress {
            epoch,
            max_epochs: cfg.max_epochs,
            train_loss,
            validation_loss,
            judged_score,
            best_loss: kept.loss,
            best_epoch: kept.epoch,
            epochs_without_improvement: since_best,
            elapsed_s: start.elapsed().as_secs_f64(),
        });
        if stop == StopReason::Budget {
            break;
        }
        if since_best >= cfg.patience {
            stop = StopReason::EarlyStopped;
            break;
        }
        if over_budget(&start, judge_time_s) {
            stop = StopReason::Budget;
            break;
        }
    }
    restore(&vars, &best_weights)?;
    // The first epoch always improves on an infinite loss, so one is selected.
    let kept = selected.ok_or(TrainError::EmptyTrainingSet)?;
    Ok(FitReport {
        epochs_run: history.len(),
        best_epoch: kept.epoch,
        best_loss: kept.loss,
        best_judged_score: kept.judged_score,
        judge_time_s,
        best_train_loss: kept.train_loss,
        best_validation_loss: kept.validation_loss,
        stop,
        steps,
        mean_step_ms: 1e3 * step_time_s / steps.max(1) as f64,
        training_time_s: start.elapsed().as_secs_f64(),
        history,
        train_samples: train.len(),
        validation_samples: validation.len(),
    })
}

/// The epoch whose weights are kept, with its losses.
#[derive(Debug, Clone, Copy)]
struct Selected {
    epoch: usize,
    loss: f64,
    train_loss: f64,
    validation_loss: Option<f64>,
    judged_score: Option<f64>,
}

/// Mean loss per sample over `samples` in fixed-order batches; `None` when empty.
fn evaluate<T, L>(
    samples: &[T],
    batch_size: usize,
    epoch: usize,
    loss: &mut L,
) -> Result<Option<f64>, TrainError>
where
    L: FnMut(&[&T], BatchContext) -> candle_core::Result<Tensor>,
{
    if samples.is_empty() {
        return Ok(None);
    }
    let mut sum = 0.0;
    for (batch, chunk) in samples.chunks(batch_size).enumerate() {
        let refs: Vec<&T> = chunk.iter().collect();
        let value = loss(&refs, BatchContext { phase: Phase::Validation, epoch, batch })?.detach();
        sum += f64::from(value.to_scalar::<f32>()?) * refs.len() as f64;
    }
    Ok(Some(sum / samples.len() as f64))
}

/// The map's variables sorted by name, so optimiser state and snapshots line up.
pub(crate) fn sorted_vars(varmap: &VarMap) -> Result<Vec<(String, Var)>, TrainError> {
    let data = varmap.data().lock().map_err(|_| TrainError::Poisoned)?;
    let mut vars: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(vars)
}

/// An exponential moving average of the weights (Polyak averaging): the last step's weights
/// carry that step's gradient noise, and a policy's closed-loop pours swing with it from
/// epoch to epoch (`models/weights/README.md`).
struct Average {
    /// Per optimiser step, as `FitConfig::ema_decay`.
    decay: f64,
    weights: Vec<Tensor>,
}

impl Average {
    /// Folds in the weights after optimiser step `step` (1-based). The decay ramps up as
    /// (1 + step) / (10 + step) so the first steps are not averaged with the initial weights.
    fn update(&mut self, vars: &[(String, Var)], step: usize) -> Result<(), TrainError> {
        let d = self.decay.min((1.0 + step as f64) / (10.0 + step as f64));
        for (avg, (_, var)) in self.weights.iter_mut().zip(vars) {
            *avg = ((&*avg * d)? + (var.as_tensor() * (1.0 - d))?)?.detach();
        }
        Ok(())
    }

    /// Sets the variables to the average; returns the raw weights they held.
    fn swap_in(&self, vars: &[(String, Var)]) -> Result<Vec<Tensor>, TrainError> {
        let raw = snapshot(vars)?;
        restore(vars, &self.weights)?;
        Ok(raw)
    }
}

fn restore(vars: &[(String, Var)], weights: &[Tensor]) -> Result<(), TrainError> {
    for ((_, var), saved) in vars.iter().zip(weights) {
        var.set(saved)?;
    }
    Ok(())
}

fn snapshot(vars: &[(String, Var)]) -> Result<Vec<Tensor>, TrainError> {
    Ok(vars.iter().map(|(_, v)| v.as_tensor().copy()).collect::<candle_core::Result<_>>()?)
}
