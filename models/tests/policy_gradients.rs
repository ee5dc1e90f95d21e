//! Every trainable variable of both heads receives a non-zero gradient: the check that
//! catches candle's fused LayerNorm and softmax, which have no backward pass and leave
//! every layer under them untrained while the loss still falls a little.

mod policy_support;

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{PolicyConfig, PolicyNormalisation, PolicySample, SkillPolicy};
use quama_models::train::seeded_var_builder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn assert_all_variables_get_gradients(cfg: PolicyConfig) {
    let episodes = policy_support::pour_episodes(3, 1);
    let samples: Vec<PolicySample> =
        episodes.iter().flat_map(|e| PolicySample::from_episode(e, &cfg).unwrap()).collect();
    let norm = PolicyNormalisation::fit(&samples, &cfg).unwrap();
    let varmap = VarMap::new();
    let policy = SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 5, &Device::Cpu)).unwrap();
    let refs: Vec<&PolicySample> = samples.iter().step_by(3).collect();
    let batch = policy.batch(&refs, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    let grads = policy.loss(&batch).unwrap().backward().unwrap();
    let data = varmap.data().lock().unwrap();
    assert!(data.len() > 30, "only {} variables", data.len());
    let mut missing = Vec::new();
    for (name, var) in data.iter() {
        let norm = grads
            .get(var.as_tensor())
            .map(|g| g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap())
            .unwrap_or(0.0);
        if !(norm > 0.0 && norm.is_finite()) {
            missing.push(name.clone());
        }
    }
    missing.sort();
    assert!(missing.is_empty(), "no gradient reaches {missing:?}");
}

#[test]
fn every_act_variable_receives_a_gradient() {
    assert_all_variables_get_gradients(PolicyConfig::act());
}

#[test]
fn every_diffusion_variable_receives_a_gradient() {
    assert_all_variables_get_gradients(PolicyConfig::diffusion());
}
