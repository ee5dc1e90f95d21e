//! Proposal latency for one observation at the default sizes (d=64, 2 layers, K=8, 10 DDIM
//! steps), the figure the 10 Hz loop depends on. The budget (5 ms ACT, 20 ms diffusion)
//! is asserted on optimised builds (`cargo test --release`); an unoptimised build runs
//! candle's kernels several times slower, so there it gets ten times the room.

mod policy_support;

use std::time::Instant;

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{PolicyConfig, PolicyNormalisation, PolicySample, SkillPolicy};
use quama_models::train::seeded_var_builder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn median_propose_ms(cfg: PolicyConfig) -> f64 {
    let episodes = policy_support::pour_episodes(3, 6);
    let samples: Vec<PolicySample> =
        episodes.iter().flat_map(|e| PolicySample::from_episode(e, &cfg).unwrap()).collect();
    let norm = PolicyNormalisation::fit(&samples, &cfg).unwrap();
    let varmap = VarMap::new();
    let policy = SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 1, &Device::Cpu)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut times: Vec<f64> = samples
        .iter()
        .take(40)
        .map(|s| {
            let start = Instant::now();
            let chunk = policy.propose(&s.observation, &mut rng).unwrap();
            assert_eq!(chunk.len(), 8);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn budget_ms(release_ms: f64) -> f64 {
    if cfg!(debug_assertions) {
        10.0 * release_ms
    } else {
        release_ms
    }
}

#[test]
fn act_proposes_within_its_budget() {
    let ms = median_propose_ms(PolicyConfig::act());
    eprintln!("ACT propose: median {ms:.3} ms");
    assert!(ms < budget_ms(5.0), "{ms} ms");
}

#[test]
fn diffusion_proposes_within_its_budget() {
    let ms = median_propose_ms(PolicyConfig::diffusion());
    eprintln!("diffusion propose (10 DDIM steps): median {ms:.3} ms");
    assert!(ms < budget_ms(20.0), "{ms} ms");
}
