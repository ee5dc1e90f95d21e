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
        assert!(m.roll_mae_deg.is_finite());
    }
}
