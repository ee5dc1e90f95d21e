//! Closed-loop scores on the tuning trials, for choosing among trained weights.
//!
//! A policy's validation loss does not tell whether it pours: two trainings with almost the
//! same loss can differ by a factor of three in MAE, one of them stalling short of the flow
//! (`models/weights/README.md`). So `quama-dose train --select-by pours` scores each epoch
//! by pouring with it on the tuning trials, which `eval tune-pd` also tunes PD on and
//! which are seeded apart from the evaluation's.
//!
//! The PD gain search itself is here too: a [`PdGrid`] of settings, each scored as a
//! [`GainScore`], and [`best_finishing`] to choose among them.

use std::path::Path;

use crate::language::profile::ProfileLibrary;
use crate::run::control::learned::MaterialKind;
use crate::run::control::pd::PdGains;
use crate::run::eval::{baseline_trials, budget_reached, summarize_by_kind, Trial, TrialResult};
use crate::run::experiments::{jobs, run_jobs, ExperimentError, Method, Models, Runner};

/// The seed of the tuning trials (`eval tune-pd`'s default; the evaluation uses 1).
pub const TUNING_SEED: u64 = 1000;

/// The in-distribution protocol's trials of the materials of `kind` (water and honey, or
/// coix), `per_cell` at each target, drawn from `seed`.
pub fn tuning_trials(
    library: &ProfileLibrary,
    kind: MaterialKind,
    per_cell: usize,
    seed: u64,
) -> Vec<Trial> {
    let granular = |t: &Trial| library.material(&t.material).is_some_and(|m| m.is_granular());
    baseline_trials(per_cell, seed)
        .into_iter()
        .filter(|t| granular(t) == (kind == MaterialKind::Granule))
        .collect()
}

/// Mean absolute error, grams, of `method` with the weights in `dir` on `trials`, poured
/// on `threads` workers.
pub fn closed_loop_mae_g(
    library: &ProfileLibrary,
    dir: &Path,
    method: Method,
    trials: &[Trial],
    threads: usize,
) -> Result<f64, ExperimentError> {
    if trials.is_empty() {
        return Err(ExperimentError::Invalid("no tuning trials to pour".into()));
    }
    let models = Models::load(dir, &[method])?;
    let runner =
        Runner { library, models: &models, threads, planning_clock: None, progress: &|_, _| {} };
    let runs = run_jobs(&runner, &jobs(&[method], trials))?;
    let total: f64 = runs.iter().map(|r| r.result.result.signed_error_g.abs()).sum();
    Ok(total / runs.len() as f64)
}

/// The tuning trials of the named materials only, in their order and with the fills and
/// seeds they have in the whole set (so a search on one material pours what the whole
/// search poured of it). Empty `materials` keeps every trial; a name the trials do not hold
/// is returned as the error.
pub fn of_materials<'m>(trials: &[Trial], materials: &'m [String]) -> Result<Vec<Trial>, &'m str> {
    if let Some(missing) = materials.iter().find(|m| !trials.iter().any(|t| &t.material == *m)) {
        return Err(missing);
    }
    Ok(trials
        .iter()
        .filter(|t| materials.is_empty() || materials.contains(&t.material))
        .cloned()
        .collect())
}

/// The settings of a PD gain search: every combination of the listed values, the other
/// gains as `PdGains::default()`.
#[derive(Debug, Clone, PartialEq)]
pub struct PdGrid {
    pub kp_deg_per_s_per_g: Vec<f64>,
    pub kd_deg_per_g: Vec<f64>,
    pub approach_rate_deg_per_s: Vec<f64>,
    pub max_rate_deg_per_s: Vec<f64>,
}

impl Default for PdGrid {
    /// The grid the shipped gains were chosen on (`PdGains::default`'s doc).
    fn default() -> Self {
        PdGrid {
            kp_deg_per_s_per_g: vec![0.25, 0.5, 1.0, 2.0],
            kd_deg_per_g: vec![0.5, 1.0, 2.0, 4.0],
            approach_rate_deg_per_s: vec![5.0, 10.0],
            max_rate_deg_per_s: vec![PdGains::default().max_rate_deg_per_s],
        }
    }
}

impl PdGrid {
    /// Every setting, kp outermost, then kd, approach rate and maximum rate.
    pub fn settings(&self) -> Vec<PdGains> {
        let mut settings = Vec::new();
        for &kp in &self.kp_deg_per_s_per_g {
            for &kd in &self.kd_deg_per_g {
                for &approach in &self.approach_rate_deg_per_s {
                    for &max_rate in &self.max_rate_deg_per_s {
                        settings.push(PdGains {
                            kp_deg_per_s_per_g: kp,
                            kd_deg_per_g: kd,
                            approach_rate_deg_per_s: approach,
                            max_rate_deg_per_s: max_rate,
                            ..PdGains::default()
                        });
                    }
                }
            }
        }
        settings
    }
}

/// One setting of a gain search, scored on the tuning trials.
#[derive(Debug, Clone, PartialEq)]
pub struct GainScore {
    pub gains: PdGains,
    /// MAE of the liquid and of the granular pours, grams (`None` when the trials hold
    /// none of that kind).
    pub liquid_mae_g: Option<f64>,
    pub granule_mae_g: Option<f64>,
    /// Pours that ended on their time budget, of `pours`.
    pub budget_reached: usize,
    pub pours: usize,
}

impl GainScore {
    pub fn of(gains: PdGains, results: &[TrialResult]) -> Self {
        let (liquids, granules) = summarize_by_kind(results);
        let budget_reached = budget_reached(results);
        GainScore {
            gains,
            liquid_mae_g: liquids.map(|s| s.mae_g),
            granule_mae_g: granules.map(|s| s.mae_g),
            budget_reached,
            pours: results.len(),
        }
    }

    /// The mean of the liquid and the granular MAE, over the kinds the trials hold (so
    /// liquids and granules weigh the same however many pours each has), grams.
    pub fn mean_mae_g(&self) -> f64 {
        let present: Vec<f64> =
            [self.liquid_mae_g, self.granule_mae_g].into_iter().flatten().collect();
        if present.is_empty() {
            return f64::NAN;
        }
        present.iter().sum::<f64>() / present.len() as f64
    }

    /// Whether the setting pours within the budget: one that runs out of time on more than
    /// one pour in ten only stops short, and its error says little about its aim.
    pub fn finishes(&self) -> bool {
        10 * self.budget_reached <= self.pours
    }
}

/// Of the settings that finish, the one with the lowest mean MAE (the first of equals).
pub fn best_finishing(scores: &[GainScore]) -> Option<&GainScore> {
    scores
        .iter()
        .filter(|s| s.finishes() && !s.mean_mae_g().is_nan())
        .min_by(|a, b| a.mean_mae_g().total_cmp(&b.mean_mae_g()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::executor::{PourOutcome, PourResult};

    fn result(material: &str, granular: bool, error_g: f64, on_budget: bool) -> TrialResult {
        let trial = Trial {
            material: material.into(),
            container: "A".into(),
            target_g: 10.0,
            fill_fraction: 0.5,
            seed: 0,
            time_limit_s: 15.0,
        };
        let outcome = if on_budget {
            PourOutcome::BudgetReached { within_tolerance: false }
        } else {
            PourOutcome::OutOfTolerance
        };
        let result = PourResult {
            target_g: 10.0,
            final_g: 10.0 + error_g,
            signed_error_g: error_g,
            overshoot_g: error_g.max(0.0),
            undershoot_g: (-error_g).max(0.0),
            duration_s: 10.0,
            pour_s: 8.0,
            controller: "pd".into(),
            settled: true,
            outcome,
            late_ticks: 0,
            max_planning_s: None,
            trip: None,
        };
        TrialResult { trial, granular, result, spilled_g: 0.0, landed_g: 10.0 + error_g }
    }

    #[test]
    fn the_default_grid_holds_the_shipped_gains() {
        let settings = PdGrid::default().settings();
        assert_eq!(settings.len(), 32);
        assert!(settings.contains(&PdGains::default()));
    }

    #[test]
    fn a_search_of_one_kind_is_scored_on_that_kind_alone() {
        let gains = PdGains::default();
        let honey = [result("honey", false, 2.0, false), result("honey", false, -1.0, false)];
        let score = GainScore::of(gains, &honey);
        assert_eq!(score.granule_mae_g, None);
        assert!((score.mean_mae_g() - 1.5).abs() < 1e-12);
        let both = [result("water", false, 1.0, false), result("coix", true, 5.0, false)];
        assert!((GainScore::of(gains, &both).mean_mae_g() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_best_setting_must_pour_within_the_budget() {
        let slow = PdGains { kp_deg_per_s_per_g: 0.25, ..PdGains::default() };
        let fast = PdGains { kp_deg_per_s_per_g: 2.0, ..PdGains::default() };
        // The slow setting is closer but ends 2 of 10 pours on the budget.
        let mut slow_results = vec![result("honey", false, 0.1, false); 8];
        slow_results.extend(vec![result("honey", false, -0.2, true); 2]);
        let fast_results = vec![result("honey", false, 3.0, false); 10];
        let scores = [GainScore::of(slow, &slow_results), GainScore::of(fast, &fast_results)];
        assert!(!scores[0].finishes());
        assert_eq!(best_finishing(&scores).map(|s| s.gains), Some(fast));
        // One in ten on the budget still finishes.
        slow_results[8] = result("honey", false, 0.1, false);
        let scores = [GainScore::of(slow, &slow_results), GainScore::of(fast, &fast_results)];
        assert_eq!(best_finishing(&scores).map(|s| s.gains), Some(slow));
    }

    #[test]
    fn a_search_on_some_materials_pours_their_trials_of_the_whole_set() {
        let all = baseline_trials(2, TUNING_SEED);
        let honey = of_materials(&all, &["honey".to_string()]).unwrap();
        assert_eq!(honey.len(), 6);
        assert!(honey.iter().all(|t| all.contains(t) && t.material == "honey"));
        assert_eq!(of_materials(&all, &[]).unwrap(), all);
        assert_eq!(of_materials(&all, &["glycerol".to_string()]), Err("glycerol"));
    }

    #[test]
    fn tuning_trials_keep_one_kind_and_differ_from_the_evaluation() {
        let library = ProfileLibrary::builtin().unwrap();
        let liquids = tuning_trials(&library, MaterialKind::Liquid, 2, TUNING_SEED);
        let granules = tuning_trials(&library, MaterialKind::Granule, 2, TUNING_SEED);
        assert_eq!(liquids.len(), 12);
        assert!(liquids.iter().all(|t| t.material == "water" || t.material == "honey"));
        assert_eq!(granules.len(), 6);
        assert!(granules.iter().all(|t| t.material == "coix"));
        let evaluation = baseline_trials(2, 1);
        assert!(liquids.iter().all(|t| evaluation.iter().all(|e| e.seed != t.seed)));
    }
}
