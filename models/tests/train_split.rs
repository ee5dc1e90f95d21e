//! The episode-level split never puts one episode on both sides, whatever the seed and
//! fraction, and samples inherit their episode's side.

mod policy_support;

use std::collections::HashSet;

use quama_models::policy::{PolicyConfig, PolicySample};
use quama_models::train::split_episodes;

#[test]
fn no_episode_is_on_both_sides() {
    for n in 2..40 {
        for fraction in [0.01, 0.1, 0.2, 0.5, 0.9] {
            for seed in 0..5 {
                let split = split_episodes(n, fraction, seed).unwrap();
                let train: HashSet<usize> = split.train.iter().copied().collect();
                let validation: HashSet<usize> = split.validation.iter().copied().collect();
                assert!(train.is_disjoint(&validation), "n {n} fraction {fraction} seed {seed}");
                assert_eq!(train.len() + validation.len(), n);
                assert_eq!(train.len(), split.train.len(), "no repeats");
                assert!(!validation.is_empty() && !train.is_empty());
            }
        }
    }
}

#[test]
fn samples_of_a_validation_episode_never_reach_training() {
    let episodes = policy_support::pour_episodes(10, 2);
    let cfg = PolicyConfig::act();
    let split = split_episodes(episodes.len(), 0.3, 9).unwrap();
    assert_eq!(split.validation.len(), 3);
    // Each episode has its own initial-roll-free signature: its quantity trajectory.
    let signature = |s: &PolicySample| {
        (s.observation.quantity_g.to_bits(), s.observation.quantity_deltas_g[0].to_bits())
    };
    let side = |idx: &[usize]| -> HashSet<(u32, u32)> {
        idx.iter()
            .flat_map(|&i| PolicySample::from_episode(&episodes[i], &cfg).unwrap())
            .filter(|s| s.observation.quantity_g > 0.5)
            .map(|s| signature(&s))
            .collect()
    };
    assert!(side(&split.train).is_disjoint(&side(&split.validation)));
}
