//! Proposal latency for one observation at the default sizes (d=64, 2 layers, K=8, 10 DDIM
//! steps), the figure the 10 Hz loop depends on. The budget (5 ms ACT, 20 ms diffusion)
//! is asserted on optimised builds (`cargo test --release`); an unoptimised build runs
//! candle's kernels several times slower, so there it gets ten times the room.
//!
//! The assertion is on the fastest of 40 proposals, the cost of the work itself: on a
//! shared, oversubscribed machine the median also measures how often the scheduler takes
//! the core away, which no change to this code can fix. Both are printed. Measured on the
//! 2-core build machine, candle's CPU kernels ran three to six times faster when the
//! process had `RAYON_NUM_THREADS` set (1 or 2) than with it unset, though candle reports
//! 2 threads either way: the binary should set it before starting any thread.

mod policy_support;

use std::time::Instant;

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{PolicyConfig, PolicyNormalisation, PolicySample, SkillPolicy};
use quama_models::train::seeded_var_builder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// (fastest, median) milliseconds of one proposal.
fn propose_ms(cfg: PolicyConfig) -> (f64, f64) {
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
    (times[0], times[times.len() / 2])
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
    let (fastest, median) = propose_ms(PolicyConfig::act());
    eprintln!("ACT propose: fastest {fastest:.3} ms, median {median:.3} ms");
    assert!(fastest < budget_ms(5.0), "{fastest} ms");
}

#[test]
fn diffusion_proposes_within_its_budget() {
    let (fastest, median) = propose_ms(PolicyConfig::diffusion());
    eprintln!("diffusion propose (10 DDIM steps): fastest {fastest:.3} ms, median {median:.3} ms");
    assert!(fastest < budget_ms(20.0), "{fastest} ms");
}

/// Milliseconds per AdamW step at the default sizes and batch 256: what sizes a training
/// budget. Only meaningful optimised, so only run there.
#[test]
#[cfg_attr(debug_assertions, ignore = "timing of an unoptimised build means nothing")]
fn training_step_time_at_default_sizes() {
    use candle_nn::Optimizer;
    for cfg in [PolicyConfig::act(), PolicyConfig::diffusion()] {
        let episodes = policy_support::pour_episodes(9, 2);
        let samples: Vec<PolicySample> =
            episodes.iter().flat_map(|e| PolicySample::from_episode(e, &cfg).unwrap()).collect();
        let norm = PolicyNormalisation::fit(&samples, &cfg).unwrap();
        let varmap = VarMap::new();
        let head = cfg.head;
        let policy =
            SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 1, &Device::Cpu)).unwrap();
        let mut opt = candle_nn::AdamW::new_lr(varmap.all_vars(), 1e-3).unwrap();
        let refs: Vec<&PolicySample> = samples.iter().cycle().take(256).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut times = Vec::new();
        for _ in 0..6 {
            let start = Instant::now();
            let batch = policy.batch(&refs, &mut rng).unwrap();
            opt.backward_step(&policy.loss(&batch).unwrap()).unwrap();
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        eprintln!("{head:?} training step, batch 256: median {:.1} ms", times[3]);
        assert!(times[3] < 2000.0);
    }
}
