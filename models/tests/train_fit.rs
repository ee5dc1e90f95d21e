//! The shared fit loop on toy losses whose optimum is known.

use candle_core::{Device, Tensor};
use candle_nn::{Init, VarMap};
use quama_models::train::{
    fit, fit_judged, seeded_var_builder, FitConfig, Phase, StopReason, TrainError,
};

/// One scalar variable `w` starting at 0.
fn scalar_model() -> (VarMap, Tensor) {
    let varmap = VarMap::new();
    let w = seeded_var_builder(&varmap, 0, &Device::Cpu)
        .get_with_hints(1, "w", Init::Const(0.0))
        .unwrap();
    (varmap, w)
}

fn value(w: &Tensor) -> f32 {
    w.to_vec1::<f32>().unwrap()[0]
}

/// The mean squared distance of `w` from the batch's values: its optimum is their mean.
fn squared_distance(w: &Tensor, batch: &[&f32]) -> candle_core::Result<Tensor> {
    let targets: Vec<f32> = batch.iter().map(|x| **x).collect();
    let t = Tensor::from_vec(targets, batch.len(), &Device::Cpu)?;
    w.broadcast_sub(&t)?.sqr()?.mean_all()
}

fn config() -> FitConfig {
    FitConfig {
        max_epochs: 200,
        batch_size: 4,
        learning_rate: 0.05,
        weight_decay: 0.0,
        patience: 3,
        min_relative_improvement: 0.0,
        budget_s: None,
        seed: 1,
        ema_decay: None,
    }
}

#[test]
fn early_stopping_stops_and_restores_the_best_epoch() {
    // Training pulls w towards +1 while validation prefers w = 0.2: validation improves for
    // a few epochs, then worsens, and the fit must stop `patience` epochs after its best.
    let (varmap, w) = scalar_model();
    let train: Vec<f32> = vec![1.0; 16];
    let validation: Vec<f32> = vec![0.2; 4];
    let mut epochs_seen = Vec::new();
    let report = fit(
        &varmap,
        &train,
        &validation,
        &config(),
        |batch, _ctx| squared_distance(&w, batch),
        |p| epochs_seen.push((p.epoch, p.validation_loss.is_some())),
    )
    .unwrap();
    assert_eq!(report.stop, StopReason::EarlyStopped);
    assert!(report.epochs_run < 50, "ran {} epochs", report.epochs_run);
    assert_eq!(report.epochs_run, report.best_epoch + 3);
    assert_eq!(epochs_seen, (1..=report.epochs_run).map(|e| (e, true)).collect::<Vec<_>>());
    // Restored: w is where the validation loss was best, i.e. near 0.2, not near 1.
    let best = report.history[report.best_epoch - 1].validation_loss.unwrap();
    let w_now = value(&w);
    assert!(((w_now - 0.2).powi(2) as f64 - best).abs() < 1e-6, "w {w_now}, best {best}");
    let later = report.history.last().unwrap().validation_loss.unwrap();
    assert!(later > best);
}

#[test]
fn without_validation_the_training_loss_is_monitored_and_converges() {
    let (varmap, w) = scalar_model();
    let train: Vec<f32> = vec![0.7; 8];
    let cfg = FitConfig { max_epochs: 400, learning_rate: 0.02, patience: 10, ..config() };
    let report =
        fit(&varmap, &train, &[], &cfg, |batch, _| squared_distance(&w, batch), |_| {}).unwrap();
    assert_eq!(report.best_validation_loss, None);
    assert!((value(&w) - 0.7).abs() < 0.05, "w = {}", value(&w));
    assert!(report.best_loss < 1e-2);
}

#[test]
fn the_wall_clock_budget_ends_the_fit() {
    let (varmap, w) = scalar_model();
    let train: Vec<f32> = vec![1.0; 8];
    let cfg = FitConfig { max_epochs: 100_000, patience: 100_000, budget_s: Some(0.3), ..config() };
    let report = fit(
        &varmap,
        &train,
        &train,
        &cfg,
        |batch, _| {
            std::thread::sleep(std::time::Duration::from_millis(5));
            squared_distance(&w, batch)
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(report.stop, StopReason::Budget);
    assert!(report.training_time_s < 1.0, "{} s", report.training_time_s);
}

#[test]
fn shuffling_is_seeded_and_validation_batches_are_marked() {
    let run = |seed| {
        let (varmap, w) = scalar_model();
        let train: Vec<f32> = (0..32).map(|i| i as f32 / 8.0).collect();
        let mut order = Vec::new();
        let mut validation_batches = 0;
        fit(
            &varmap,
            &train,
            &train[..5],
            &FitConfig { max_epochs: 2, seed, ..config() },
            |batch, ctx| {
                match ctx.phase {
                    Phase::Train => order.extend(batch.iter().map(|x| **x)),
                    Phase::Validation => validation_batches += 1,
                }
                squared_distance(&w, batch)
            },
            |_| {},
        )
        .unwrap();
        (order, validation_batches, value(&w))
    };
    let (a, va, wa) = run(1);
    let (b, _, wb) = run(1);
    let (c, _, _) = run(2);
    assert_eq!((a.clone(), wa), (b, wb));
    assert_ne!(a, c);
    assert_eq!(a.len(), 64);
    assert_eq!(va, 2 * 2, "two epochs of two validation batches of at most 4");
    let mut first_epoch = a[..32].to_vec();
    first_epoch.sort_by(f32::total_cmp);
    assert_eq!(first_epoch, (0..32).map(|i| i as f32 / 8.0).collect::<Vec<_>>());
}

#[test]
fn a_non_finite_loss_is_an_error() {
    let (varmap, w) = scalar_model();
    let err = fit(&varmap, &[1.0f32], &[], &config(), |_, _| (w.clone() / 0.0)?.sum_all(), |_| {})
        .unwrap_err();
    assert!(err.to_string().contains("loss became"), "{err}");
}

#[test]
fn a_judge_chooses_the_kept_epoch_and_early_stopping_still_follows_the_loss() {
    // Training and validation both pull w towards 1, so the loss improves every epoch; the
    // judge prefers w nearest 0.5, which an early epoch passes. The fit must keep that epoch's
    // weights, run as long as the loss alone would have, and report the judge's scores.
    let train: Vec<f32> = vec![1.0; 16];
    let cfg = FitConfig { max_epochs: 12, ..config() };
    let (plain_map, plain_w) = scalar_model();
    let plain = fit(&plain_map, &train, &train, &cfg, |b, _| squared_distance(&plain_w, b), |_| {})
        .unwrap();
    let (varmap, w) = scalar_model();
    let mut seen = Vec::new();
    let report = fit_judged(
        &varmap,
        &train,
        &train,
        &cfg,
        |b, _| squared_distance(&w, b),
        |epoch| {
            let now = value(&w);
            seen.push((epoch, now));
            // Epoch 1 is left unjudged: it is neither kept nor scored.
            Ok((epoch > 1).then(|| f64::from((now - 0.5).abs())))
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(report.epochs_run, plain.epochs_run);
    assert_eq!(report.stop, plain.stop);
    let (best_epoch, best_w) = seen[1..]
        .iter()
        .copied()
        .min_by(|a, b| (a.1 - 0.5).abs().total_cmp(&(b.1 - 0.5).abs()))
        .unwrap();
    assert!(best_epoch < report.epochs_run, "the judge's best is not the last epoch");
    assert_eq!(report.best_epoch, best_epoch);
    assert_eq!(value(&w), best_w, "the judged epoch's weights are restored");
    assert_eq!(report.best_judged_score, Some(f64::from((best_w - 0.5).abs())));
    assert_eq!(report.history[0].judged_score, None);
    assert!(report.history[1..].iter().all(|h| h.judged_score.is_some()));
    assert_ne!(report.best_epoch, plain.best_epoch);
}

#[test]
fn judging_time_is_not_charged_to_the_budget_and_judge_errors_stop_the_fit() {
    let (varmap, w) = scalar_model();
    let train: Vec<f32> = vec![1.0; 4];
    let cfg = FitConfig { max_epochs: 4, patience: 100, budget_s: Some(0.5), ..config() };
    let report = fit_judged(
        &varmap,
        &train,
        &train,
        &cfg,
        |b, _| squared_distance(&w, b),
        |_| {
            std::thread::sleep(std::time::Duration::from_millis(200));
            Ok(Some(1.0))
        },
        |_| {},
    )
    .unwrap();
    // Four judged epochs take 0.8 s, past the 0.5 s budget, yet all four ran.
    assert_eq!(report.stop, StopReason::MaxEpochs);
    assert_eq!(report.epochs_run, 4);
    assert!(report.judge_time_s >= 0.8, "{} s", report.judge_time_s);
    // Equal scores keep the first judged epoch.
    assert_eq!(report.best_epoch, 1);

    let (varmap, w) = scalar_model();
    let failed = fit_judged(
        &varmap,
        &train,
        &train,
        &cfg,
        |b, _| squared_distance(&w, b),
        |epoch| Err(TrainError::Judge { epoch, source: "no station".into() }),
        |_| {},
    )
    .unwrap_err();
    assert!(failed.to_string().contains("epoch 1: no station"), "{failed}");
}

#[test]
fn an_average_of_the_weights_is_validated_and_kept_while_training_follows_the_raw_ones() {
    // Training pulls w from 0 towards 1. The raw trajectory (and so every training loss) is
    // the same with and without the average; the average lags behind it, so the weights
    // kept, and the validation losses, are those of a w further from 1.
    let train: Vec<f32> = vec![1.0; 16];
    let cfg = FitConfig { max_epochs: 3, ..config() };
    let run = |ema_decay| {
        let (varmap, w) = scalar_model();
        let cfg = FitConfig { ema_decay, ..cfg.clone() };
        let report =
            fit(&varmap, &train, &train, &cfg, |b, _| squared_distance(&w, b), |_| {}).unwrap();
        (report, value(&w))
    };
    let (raw, raw_w) = run(None);
    let (averaged, averaged_w) = run(Some(0.9));
    let train_losses = |r: &quama_models::train::FitReport| {
        r.history.iter().map(|h| h.train_loss).collect::<Vec<_>>()
    };
    assert_eq!(train_losses(&raw), train_losses(&averaged));
    assert!(averaged_w > 0.0 && averaged_w < raw_w, "average {averaged_w}, raw {raw_w}");
    let last = averaged.history.last().unwrap().validation_loss.unwrap();
    assert!((f64::from((averaged_w - 1.0).powi(2)) - last).abs() < 1e-6);

    let (varmap, w) = scalar_model();
    let bad = FitConfig { ema_decay: Some(1.0), ..cfg };
    let err = fit(&varmap, &train, &train, &bad, |b, _| squared_distance(&w, b), |_| {});
    assert!(err.unwrap_err().to_string().contains("ema_decay"));
}
