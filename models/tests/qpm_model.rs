//! The QPM: data windows, gradients, training, the delta formulation and weight files.

mod qpm_support;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use qpm_support::{new_model, randomize, synthetic_episodes, train, windows};
use quama_models::qpm::{
    Activation, Qpm, QpmBatch, QpmConfig, QpmHistory, QpmNormalizer, QpmSample, QpmVariant,
    NORMALIZER_PREFIX,
};

fn small(variant: QpmVariant) -> QpmConfig {
    QpmConfig {
        history: 6,
        horizon: 4,
        d_model: 16,
        heads: 2,
        layers: 1,
        ffn_multiplier: 2,
        activation: Activation::Relu,
        variant,
    }
}

fn pose(roll: f32) -> [f32; 6] {
    [1.0, 2.0, 3.0, roll, 0.0, 0.0]
}

#[test]
fn qpm_windows_align_history_future_and_pad_the_start() {
    let cfg = QpmConfig { history: 3, horizon: 2, ..small(QpmVariant::Delta) };
    let q = [0.0f32, 1.0, 3.0, 6.0, 10.0];
    let actions: Vec<[f32; 6]> = (0..5).map(|s| pose(10.0 * s as f32)).collect();
    let w = QpmSample::windows(&q, &actions, 12.0, &cfg).unwrap();
    // Frames 0, 1, 2 have two frames after them.
    assert_eq!(w.len(), 3);
    // t = 0: the history is frame 0 three times, led to by actions[0].
    assert_eq!(w[0].hist_dq_g, vec![0.0, 0.0, 0.0]);
    assert_eq!(w[0].hist_actions, vec![pose(0.0); 3]);
    assert_eq!(w[0].future_actions, vec![pose(0.0), pose(10.0)]);
    assert_eq!(w[0].future_dq_g, vec![1.0, 3.0]);
    // t = 2: frames 0, 1, 2; frame s was led to by action s - 1 (frame 0 by action 0).
    assert_eq!(w[2].q_now_g, 3.0);
    assert_eq!(w[2].hist_dq_g, vec![-3.0, -2.0, 0.0]);
    assert_eq!(w[2].hist_actions, vec![pose(0.0), pose(0.0), pose(10.0)]);
    assert_eq!(w[2].future_actions, vec![pose(20.0), pose(30.0)]);
    assert_eq!(w[2].future_dq_g, vec![3.0, 7.0]);
    assert_eq!(w[2].target_g, 12.0);

    // The live history at frame 2 is the training history at frame 2.
    let previous: Vec<[f32; 6]> = (0..3).map(|s| actions[s.max(1) - 1]).collect();
    let live = QpmHistory::from_recent(&q[..3], &previous, 3).unwrap();
    assert_eq!(live.hist_dq_g, w[2].hist_dq_g);
    assert_eq!(live.hist_actions, w[2].hist_actions);
    assert_eq!(live.q_now_g, 3.0);

    assert!(QpmSample::windows(&q[..2], &actions[..2], 12.0, &cfg).unwrap().is_empty());
    assert!(QpmSample::windows(&q, &actions[..4], 12.0, &cfg).is_err());
}

#[test]
fn qpm_every_trainable_variable_receives_a_gradient() {
    let episodes = synthetic_episodes(4, 1);
    for (variant, activation, layers) in [
        (QpmVariant::Delta, Activation::Relu, 2),
        (QpmVariant::Absolute, Activation::Gelu, 1),
        (QpmVariant::Delta, Activation::Silu, 1),
    ] {
        let cfg = QpmConfig { activation, layers, ..small(variant) };
        let samples = windows(&episodes, &cfg);
        let (qpm, varmap) = new_model(&cfg, &samples);
        randomize(&varmap, 7);
        let batch = QpmBatch::from_samples(&samples[..64], &Device::Cpu).unwrap();
        let grads = qpm.loss(&batch).unwrap().backward().unwrap();
        let data = varmap.data().lock().unwrap();
        let mut trainable = 0;
        for (name, var) in data.iter() {
            let grad = grads.get(var);
            if name.starts_with(NORMALIZER_PREFIX) {
                assert!(grad.is_none(), "{name}: the normaliser must not be trained");
                continue;
            }
            trainable += 1;
            let grad = grad.unwrap_or_else(|| panic!("{name}: no gradient ({variant:?})"));
            let size = grad.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(size > 0.0, "{name}: zero gradient ({variant:?})");
        }
        drop(data);
        // hist/future embed, pos, per layer 12 variables, ln_f, head.
        assert_eq!(trainable, 2 + 2 + 1 + 12 * layers + 2 + 2);
        assert_eq!(Qpm::trainable_vars(&varmap).len(), trainable);
    }
}

#[test]
fn qpm_short_training_lowers_the_loss_well_below_predicting_no_change() {
    let cfg = small(QpmVariant::Delta);
    let train_set = windows(&synthetic_episodes(12, 2), &cfg);
    let held_out = windows(&synthetic_episodes(4, 3), &cfg);
    let (qpm, varmap) = new_model(&cfg, &train_set);
    let held = QpmBatch::from_samples(&held_out, &Device::Cpu).unwrap();
    let held_loss = |q: &Qpm| q.loss(&held).unwrap().to_scalar::<f32>().unwrap();
    let held_before = held_loss(&qpm);
    let (before, after) = train(&qpm, &varmap, &train_set, 250, 64, 3e-3, 4);
    let held_after = held_loss(&qpm);
    // Predicting "nothing changes" costs the mean squared future delta.
    let zero_loss = held_out.iter().flat_map(|s| s.future_dq_g.iter()).map(|d| d * d).sum::<f32>()
        / (held_out.len() * cfg.horizon) as f32;
    assert!(after < 0.3 * before, "train loss {before} -> {after}");
    assert!(held_after < 0.3 * held_before, "held-out {held_before} -> {held_after}");
    assert!(held_after < 0.3 * zero_loss, "held-out {held_after} vs no-change {zero_loss}");
}

#[test]
fn qpm_quantity_is_current_quantity_plus_predicted_delta() {
    let episodes = synthetic_episodes(3, 5);
    for variant in [QpmVariant::Delta, QpmVariant::Absolute] {
        let cfg = small(variant);
        let samples = windows(&episodes, &cfg);
        let (qpm, varmap) = new_model(&cfg, &samples);
        randomize(&varmap, 11);
        let batch = QpmBatch::from_samples(&samples, &Device::Cpu).unwrap();
        let q_hat = qpm.predict_quantity_g(&batch).unwrap().to_vec2::<f32>().unwrap();
        let dq_hat = qpm.predict_delta_g(&batch).unwrap().to_vec2::<f32>().unwrap();
        let raw = qpm.forward_g(&batch, false).unwrap().to_vec2::<f32>().unwrap();
        let mut spread = 0f32;
        for (i, s) in samples.iter().enumerate() {
            for k in 0..cfg.horizon {
                let expect = s.q_now_g + dq_hat[i][k];
                assert!((q_hat[i][k] - expect).abs() < 1e-4, "{variant:?} {i} {k}");
                // The delta model's raw output is the delta; the absolute one's the quantity.
                let raw_is = match variant {
                    QpmVariant::Delta => dq_hat[i][k],
                    QpmVariant::Absolute => q_hat[i][k],
                };
                assert_eq!(raw[i][k], raw_is);
                spread = spread.max((dq_hat[i][k] - dq_hat[0][0]).abs());
            }
        }
        assert!(spread > 1e-3, "predictions must depend on the input");
    }
}

#[test]
fn qpm_delta_model_ignores_how_much_is_already_poured_and_absolute_does_not() {
    // Eq. 7: the delta model sees only q_{t-i} - q_t, so shifting the whole pour by a
    // constant leaves its deltas unchanged; the absolute model sees q_t itself.
    let episodes = synthetic_episodes(2, 8);
    for variant in [QpmVariant::Delta, QpmVariant::Absolute] {
        let cfg = small(variant);
        let samples = windows(&episodes, &cfg);
        let (qpm, varmap) = new_model(&cfg, &samples);
        randomize(&varmap, 12);
        let shifted: Vec<QpmSample> =
            samples.iter().map(|s| QpmSample { q_now_g: s.q_now_g + 25.0, ..s.clone() }).collect();
        let dev = Device::Cpu;
        let a = QpmBatch::from_samples(&samples, &dev).unwrap();
        let b = QpmBatch::from_samples(&shifted, &dev).unwrap();
        let diff = (qpm.predict_delta_g(&a).unwrap() - qpm.predict_delta_g(&b).unwrap())
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        match variant {
            QpmVariant::Delta => assert!(diff < 1e-5, "delta model moved by {diff}"),
            QpmVariant::Absolute => assert!(diff > 1e-2, "absolute model moved by {diff}"),
        }
    }
}

#[test]
fn qpm_inference_kernels_match_the_training_path() {
    let cfg = QpmConfig { layers: 2, activation: Activation::Gelu, ..small(QpmVariant::Delta) };
    let samples = windows(&synthetic_episodes(2, 9), &cfg);
    let (qpm, varmap) = new_model(&cfg, &samples);
    randomize(&varmap, 13);
    let batch = QpmBatch::from_samples(&samples, &Device::Cpu).unwrap();
    let slow = qpm.forward_g(&batch, true).unwrap();
    let fused = qpm.forward_g(&batch, false).unwrap();
    let diff = (slow - fused).unwrap().abs().unwrap().max_all().unwrap();
    assert!(diff.to_scalar::<f32>().unwrap() < 1e-4);
}

#[test]
fn qpm_future_token_sees_no_later_action() {
    let cfg = small(QpmVariant::Delta);
    let samples = windows(&synthetic_episodes(1, 10), &cfg);
    let (qpm, varmap) = new_model(&cfg, &samples);
    randomize(&varmap, 14);
    let mut changed = samples[20].clone();
    changed.future_actions[2][3] += 15.0;
    let dev = Device::Cpu;
    let before = qpm
        .predict_delta_g(&QpmBatch::from_samples(&samples[20..21], &dev).unwrap())
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    let after = qpm
        .predict_delta_g(&QpmBatch::from_samples(&[changed], &dev).unwrap())
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    assert_eq!(before[0][..2], after[0][..2], "steps before the change must not move");
    assert!((before[0][2] - after[0][2]).abs() > 1e-4, "the changed step must move");
}

#[test]
fn qpm_weight_file_carries_the_normaliser() {
    let cfg = small(QpmVariant::Absolute);
    let samples = windows(&synthetic_episodes(3, 15), &cfg);
    let (qpm, varmap) = new_model(&cfg, &samples);
    randomize(&varmap, 16);
    let fitted = QpmNormalizer::fit(&samples, cfg.variant).unwrap();
    assert_eq!(qpm.normalizer().unwrap(), fitted);
    assert!(fitted.quantity_offset_g > 1.0 && fitted.quantity_scale_g > 1.0);
    assert!(fitted.action_std[3] > 5.0, "roll varies by tens of degrees");
    // Within one episode z never varies: its scale is 1, not a division by ~0.
    let one = windows(&synthetic_episodes(1, 15), &cfg);
    assert_eq!(QpmNormalizer::fit(&one, cfg.variant).unwrap().action_std[2], 1.0);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("qpm.safetensors");
    varmap.save(&path).unwrap();
    let dev = Device::Cpu;
    let tensors = candle_core::safetensors::load(&path, &dev).unwrap();
    let loaded =
        Qpm::new(cfg.clone(), VarBuilder::from_tensors(tensors, DType::F32, &dev)).unwrap();
    assert_eq!(loaded.normalizer().unwrap(), fitted);
    let batch = QpmBatch::from_samples(&samples, &dev).unwrap();
    let a = qpm.predict_quantity_g(&batch).unwrap();
    let b = loaded.predict_quantity_g(&batch).unwrap();
    let diff: Tensor = (a - b).unwrap().abs().unwrap().max_all().unwrap();
    assert_eq!(diff.to_scalar::<f32>().unwrap(), 0.0);

    // A fresh VarMap has the identity normaliser.
    let fresh = Qpm::new(cfg, VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev)).unwrap();
    assert_eq!(fresh.normalizer().unwrap(), QpmNormalizer::default());
}

#[test]
fn qpm_rejects_bad_configs_and_mismatched_batches() {
    let dev = Device::Cpu;
    let vb = || VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev);
    let bad = QpmConfig { d_model: 10, heads: 4, ..QpmConfig::default() };
    assert!(Qpm::new(bad, vb()).is_err());
    assert!(Qpm::new(QpmConfig { layers: 0, ..QpmConfig::default() }, vb()).is_err());
    let cfg = small(QpmVariant::Delta);
    let qpm = Qpm::new(cfg.clone(), vb()).unwrap();
    let other = QpmConfig { history: 5, ..cfg };
    let samples = windows(&synthetic_episodes(1, 17), &other);
    let batch = QpmBatch::from_samples(&samples, &dev).unwrap();
    assert!(qpm.loss(&batch).is_err());
    assert!(QpmBatch::from_samples(&[], &dev).is_err());
    let json = serde_json::to_string(&QpmConfig::default()).unwrap();
    assert_eq!(serde_json::from_str::<QpmConfig>(&json).unwrap(), QpmConfig::default());
    assert!(serde_json::from_str::<QpmConfig>(&json.replace("history", "histroy")).is_err());
}
