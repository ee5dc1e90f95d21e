//! Goal-aware weighting (Eq. 4 and 5) against hand-computed values, and the Vanilla switch.

mod policy_support;

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{
    batch_weights, goal_weight, Hand, PolicyConfig, PolicyNormalisation, PolicyObservation,
    PolicySample, SkillPolicy, Weighting,
};
use quama_models::train::seeded_var_builder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn close(a: &[f32], b: &[f64]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((f64::from(*x) - y).abs() < 1e-6 * y.max(1.0), "{a:?} vs {b:?}");
    }
}

#[test]
fn eq4_weight_matches_hand_computation() {
    // Quantities normalised by a 20 g scale: |15 - 20| / 20 = 0.25; exp(-10 * 0.25).
    close(&[goal_weight(15.0, 20.0, 20.0, 10.0)], &[0.082_084_998_623_898_8]);
    close(&[goal_weight(20.0, 20.0, 20.0, 10.0)], &[1.0]);
    // Overshoot counts like undershoot: |22 - 20| / 20 = 0.1.
    close(&[goal_weight(22.0, 20.0, 20.0, 10.0)], &[(-1.0f64).exp()]);
    // The scale is the training set's, not the pour's: a 10 g pour's start under a 30 g
    // scale, exp(-10 * 10 / 30).
    close(&[goal_weight(0.0, 10.0, 30.0, 10.0)], &[(-10.0f64 / 3.0).exp()]);
    // Distances 0, 0.25, 1: raw 1, e^-2.5, e^-10, then divided by their sum 1.0821304...
    close(
        &batch_weights(&[0.0, 0.25, 1.0], 10.0, Weighting::Goal),
        &[0.924_103_048_335_548, 0.075_854_997_450_964, 4.195_421_348_773e-5],
    );
    close(&batch_weights(&[0.0, 0.25, 1.0], 10.0, Weighting::Vanilla), &[1.0 / 3.0; 3]);
    // Far past the target every raw weight underflows f32; the normalised ones must not.
    let far = batch_weights(&[20.0, 20.0], 10.0, Weighting::Goal);
    close(&far, &[0.5, 0.5]);
}

fn sample(quantity_g: f32, target_g: f32, roll: f32) -> PolicySample {
    PolicySample {
        observation: PolicyObservation {
            pose: [300.0, 0.0, 200.0, roll, 0.0, 0.0],
            quantity_g,
            target_g,
            quantity_deltas_g: vec![0.3, 0.2, 0.1, 0.0, 0.0],
            onset_tilt_deg: 28.0,
            hand: Hand::default(),
        },
        relative_chunk: (0..8).map(|k| [0.0, 0.0, 0.0, k as f32 - roll * 0.1, 0.0, 0.0]).collect(),
    }
}

#[test]
fn batch_weights_and_eq5_loss_follow_the_switch() {
    let samples = [sample(21.0, 20.0, 30.0), sample(10.0, 10.0, 5.0), sample(2.0, 10.0, 40.0)];
    let for_weighting = |weighting| {
        let cfg = PolicyConfig { weighting, ..PolicyConfig::act() };
        let norm = PolicyNormalisation::fit(&samples, &cfg).unwrap();
        let varmap = VarMap::new();
        SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 9, &Device::Cpu)).unwrap()
    };
    let rng = &mut ChaCha8Rng::seed_from_u64(0);
    let refs: Vec<&PolicySample> = samples.iter().collect();

    let goal = for_weighting(Weighting::Goal);
    let batch = goal.batch(&refs, rng).unwrap();
    // Normalised by alpha / 3 times the largest target, 200 / 3 g: distances 0.015, 0, 0.12;
    // raw e^-0.15, 1, e^-1.2 over their sum.
    close(
        &batch.weights_host,
        &[0.398_125_308_845_279_75, 0.462_555_616_713_219_4, 0.139_319_074_441_500_77],
    );
    // Eq. 5: the batch loss is the weighted sum of each sample's own loss.
    let own: Vec<f32> = refs
        .iter()
        .map(|s| goal.loss(&goal.batch(&[*s], rng).unwrap()).unwrap().to_scalar::<f32>().unwrap())
        .collect();
    let weighted: f32 = own.iter().zip(&batch.weights_host).map(|(l, w)| l * w).sum();
    let loss = goal.loss(&batch).unwrap().to_scalar::<f32>().unwrap();
    assert!((loss - weighted).abs() < 1e-5 * weighted.max(1.0), "{loss} vs {weighted}");

    let vanilla = for_weighting(Weighting::Vanilla);
    let batch = vanilla.batch(&refs, rng).unwrap();
    close(&batch.weights_host, &[1.0 / 3.0; 3]);
    let mean: f32 = own.iter().sum::<f32>() / 3.0;
    let loss = vanilla.loss(&batch).unwrap().to_scalar::<f32>().unwrap();
    assert!((loss - mean).abs() < 1e-5 * mean.max(1.0), "{loss} vs {mean}");
}

#[test]
fn samples_come_one_per_frame_with_the_last_action_repeated() {
    let cfg = PolicyConfig::act();
    let episode = policy_support::pour_episode(20.0, 3);
    let samples = PolicySample::from_episode(&episode, &cfg).unwrap();
    assert_eq!(samples.len(), episode.frames.len());
    let last = samples.last().unwrap();
    let frame = episode.frames.last().unwrap();
    for rel in &last.relative_chunk {
        assert_eq!(rel[3], frame.action[3] - frame.state[3]);
    }
    let t = 10;
    let f = &episode.frames;
    assert_eq!(samples[t].relative_chunk[2][3], f[t + 2].action[3] - f[t].state[3]);
    assert_eq!(samples[t].observation.quantity_deltas_g[0], f[t].state[6] - f[t - 1].state[6]);
    assert_eq!(samples[0].observation.quantity_deltas_g, vec![0.0; 5]);
}
