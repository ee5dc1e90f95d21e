//! The paper's Q5 ablation on synthetic pours: goal-aware against vanilla weighting with
//! everything else fixed. Prints both; it trains default-size heads, so it runs only on
//! optimised builds and on request:
//! `cargo test --release -p quama-models --test policy_ablation -- --ignored --nocapture`.

mod policy_support;

use quama_models::policy::{train_policy, PolicyConfig, Weighting};
use quama_models::train::FitConfig;

#[test]
#[ignore = "trains two default-size policies; run with --release --ignored"]
fn goal_weighting_against_vanilla() {
    let episodes = policy_support::pour_episodes(45, 12);
    let fit = FitConfig { max_epochs: 40, batch_size: 128, seed: 4, ..FitConfig::default() };
    let mut near = Vec::new();
    let mut overall = Vec::new();
    for weighting in [Weighting::Goal, Weighting::Vanilla] {
        let cfg = PolicyConfig { weighting, ..PolicyConfig::act() };
        let trained = train_policy(&episodes, cfg, &fit, 0.2, "ablation", |_| {}).unwrap();
        let m = &trained.metrics;
        eprintln!(
            "{weighting:?}: roll MAE {:.3} deg, near-goal roll MAE {:.3} deg ({} samples), \
             {} epochs, {:.1} ms a step, {:.1} s",
            m.roll_mae_deg,
            m.near_goal_roll_mae_deg.unwrap_or(f64::NAN),
            m.near_goal_samples,
            trained.report.epochs_run,
            trained.report.mean_step_ms,
            trained.report.training_time_s
        );
        near.push(m.near_goal_roll_mae_deg.unwrap());
        overall.push(m.roll_mae_deg);
    }
    // Measured (seed 4, 45 episodes): near-goal roll error 1.36 deg goal-weighted against
    // 1.70 vanilla, overall 2.20 against 1.49: the weighting buys precision where stopping
    // is decided with accuracy early in the pour, as the paper's Fig. 8 shows.
    assert!(near[0] < near[1], "near-goal roll MAE goal {} vanilla {}", near[0], near[1]);
    assert!(overall[1] < overall[0], "overall roll MAE goal {} vanilla {}", overall[0], overall[1]);
}
