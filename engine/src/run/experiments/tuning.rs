//! Closed-loop scores on the tuning trials, for choosing among trained weights.
//!
//! A policy's validation loss does not tell whether it pours: two trainings with almost the
//! same loss can differ by a factor of three in MAE, one of them stalling short of the flow
//! (`models/weights/README.md`). So `quama-dose train --select-by pours` scores each epoch
//! by pouring with it on the tuning trials, which `eval tune-pd` also tunes PD on and
//! which are seeded apart from the evaluation's.

use std::path::Path;

use crate::language::profile::ProfileLibrary;
use crate::run::control::learned::MaterialKind;
use crate::run::eval::{baseline_trials, Trial};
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

#[cfg(test)]
mod tests {
    use super::*;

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
