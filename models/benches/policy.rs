//! Skill-policy costs the 10 Hz loop and the training budget depend on, at the default
//! sizes (d=64, 2 layers, K=8, 10 DDIM steps): one proposal per head (the loop allows 5 ms
//! for ACT and 20 ms for diffusion), and one AdamW step at batch 256.
//!
//! `cargo bench -p quama-models --bench policy`. Candle's CPU kernels ran three to six
//! times faster on the 2-core build machine with `RAYON_NUM_THREADS` set (the binary sets
//! it to 2): run the bench with `RAYON_NUM_THREADS=2` to measure what the binary gets.

#[path = "../tests/policy_support/mod.rs"]
mod policy_support;

use candle_core::Device;
use candle_nn::{Optimizer, VarMap};
use criterion::{criterion_group, criterion_main, Criterion};
use quama_models::policy::{PolicyConfig, PolicyNormalisation, PolicySample, SkillPolicy};
use quama_models::train::seeded_var_builder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn policy_and_samples(
    cfg: PolicyConfig,
    episodes: usize,
) -> (SkillPolicy, VarMap, Vec<PolicySample>) {
    let episodes = policy_support::pour_episodes(episodes, 6);
    let samples: Vec<PolicySample> =
        episodes.iter().flat_map(|e| PolicySample::from_episode(e, &cfg).unwrap()).collect();
    let norm = PolicyNormalisation::fit(&samples, &cfg).unwrap();
    let varmap = VarMap::new();
    let policy = SkillPolicy::new(cfg, norm, seeded_var_builder(&varmap, 1, &Device::Cpu)).unwrap();
    (policy, varmap, samples)
}

fn propose(c: &mut Criterion) {
    for (name, cfg) in [("act", PolicyConfig::act()), ("diffusion", PolicyConfig::diffusion())] {
        let (policy, _varmap, samples) = policy_and_samples(cfg, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut i = 0;
        c.bench_function(&format!("propose/{name}"), |b| {
            b.iter(|| {
                i = (i + 1) % samples.len();
                policy.propose(&samples[i].observation, &mut rng).unwrap()
            })
        });
    }
}

fn training_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("train_step_batch256");
    group.sample_size(10);
    for (name, cfg) in [("act", PolicyConfig::act()), ("diffusion", PolicyConfig::diffusion())] {
        let (policy, varmap, samples) = policy_and_samples(cfg, 9);
        let mut opt = candle_nn::AdamW::new_lr(varmap.all_vars(), 1e-3).unwrap();
        let refs: Vec<&PolicySample> = samples.iter().cycle().take(256).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        group.bench_function(name, |b| {
            b.iter(|| {
                let batch = policy.batch(&refs, &mut rng).unwrap();
                opt.backward_step(&policy.loss(&batch).unwrap()).unwrap();
            })
        });
    }
    group.finish();
}

criterion_group!(benches, propose, training_step);
criterion_main!(benches);
