//! A short training run on synthetic pour-like episodes lowers the loss, for both heads,
//! and the trained policy proposes sensible chunks.

mod policy_support;

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{
    Hand, PolicyConfig, PolicyNormalisation, PolicyObservation, PolicySample, SkillPolicy,
};
use quama_models::train::{fit, seeded_var_builder, split_episodes, FitConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Small enough for an unoptimised test build on two cores.
fn small(cfg: PolicyConfig) -> PolicyConfig {
    PolicyConfig { d_model: 32, layers: 1, ffn_mult: 2, ..cfg }
}

fn samples_of(
    episodes: &[quama_models::demo::Episode],
    idx: &[usize],
    cfg: &PolicyConfig,
) -> Vec<PolicySample> {
    idx.iter().flat_map(|&i| PolicySample::from_episode(&episodes[i], cfg).unwrap()).collect()
}

fn mean_loss(policy: &SkillPolicy, samples: &[PolicySample]) -> f32 {
    // Fixed noise for the diffusion head, so before and after compare the same draws.
    let refs: Vec<&PolicySample> = samples.iter().collect();
    let batch = policy.batch(&refs, &mut ChaCha8Rng::seed_from_u64(77)).unwrap();
    policy.loss(&batch).unwrap().to_scalar::<f32>().unwrap()
}

fn train_and_check(
    cfg: PolicyConfig,
    epochs: usize,
    required_ratio: f32,
) -> (SkillPolicy, Vec<PolicySample>) {
    let episodes = policy_support::pour_episodes(9, 4);
    let split = split_episodes(episodes.len(), 0.25, 3).unwrap();
    let train = samples_of(&episodes, &split.train, &cfg);
    let validation = samples_of(&episodes, &split.validation, &cfg);
    let norm = PolicyNormalisation::fit(&train, &cfg).unwrap();
    let varmap = VarMap::new();
    let policy =
        SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 11, &Device::Cpu)).unwrap();
    let before = mean_loss(&policy, &validation);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let fit_cfg = FitConfig {
        max_epochs: epochs,
        batch_size: 64,
        learning_rate: 3e-3,
        patience: epochs,
        budget_s: Some(120.0),
        ..FitConfig::default()
    };
    let report = fit(
        &varmap,
        &train,
        &validation,
        &fit_cfg,
        |s, _| {
            policy
                .batch(s, &mut rng)
                .map_err(candle_core::Error::wrap)
                .and_then(|b| policy.loss(&b))
        },
        |_| {},
    )
    .unwrap();
    let after = mean_loss(&policy, &validation);
    eprintln!(
        "{:?}: validation loss {before:.4} -> {after:.4}, {} epochs, {:.1} ms a step",
        policy.config().head,
        report.epochs_run,
        report.mean_step_ms
    );
    assert!(after < required_ratio * before, "loss {before} -> {after}");
    let first = report.history[0].train_loss;
    assert!(report.best_train_loss < first, "training loss {first} -> {}", report.best_train_loss);
    (policy, validation)
}

#[test]
fn act_training_lowers_the_loss_and_proposes_a_tilt_back_near_the_goal() {
    let (policy, _) = train_and_check(small(PolicyConfig::act()), 8, 0.5);
    let at = |quantity_g: f32, roll: f32| {
        // In the pour frame: relative to the pose where the pour began.
        let obs = PolicyObservation {
            pose: [0.0, 0.0, 0.0, roll, 0.0, 0.0],
            quantity_g,
            target_g: 20.0,
            quantity_deltas_g: vec![0.4, 0.4, 0.4, 0.4, 0.4],
            onset_tilt_deg: 25.0,
            hand: Hand::default(),
        };
        policy.propose(&obs, &mut ChaCha8Rng::seed_from_u64(0)).unwrap()
    };
    let early = at(2.0, 30.0);
    let late = at(19.5, 30.0);
    assert_eq!(early.len(), 8);
    // Demonstrations right the container once near the target and keep tilting early on.
    assert!(late[7][3] < early[7][3] - 5.0, "early {:?} late {:?}", early[7], late[7]);
    // Position stays where the demonstrations held it: the pour frame's origin.
    assert!(early.iter().all(|p| p[0].abs() < 5.0 && p[2].abs() < 5.0), "{early:?}");
}

#[test]
fn diffusion_training_lowers_the_loss_and_sampling_is_seeded() {
    let (policy, validation) = train_and_check(small(PolicyConfig::diffusion()), 8, 0.8);
    let obs = &validation[validation.len() / 2].observation;
    let a = policy.propose(obs, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    let b = policy.propose(obs, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    let c = policy.propose(obs, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(a.iter().flatten().all(|x| x.is_finite()));
    // Clipped denoising keeps the chunk within a few normalised stds of the data.
    let norm = policy.normalisation();
    for (k, pose) in a.iter().enumerate() {
        for (d, (x, now)) in pose.iter().zip(&obs.pose).enumerate() {
            let i = k * 6 + d;
            let rel = x - now;
            assert!(
                (rel - norm.action_mean[i]).abs() <= 5.0 * norm.action_std[i] + 1e-3,
                "step {k} dim {d}: {rel}"
            );
        }
    }
}
