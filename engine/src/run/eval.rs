//! Evaluation harness: pours on fresh simulated stations under a controller, with the
//! paper's protocol and metrics.
//!
//! A [`Trial`] names a material, a container, a target and a fill fraction; each runs on its
//! own simulated world seeded from the trial, so a set of trials is repeatable and any one
//! can be rerun alone. [`baseline_trials`] is the in-distribution protocol of Table I
//! (container A; water, honey, coix; 10, 20, 30 g; random fill levels).

use quama_sim::{SimConfig, SourceContainer};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::language::profile::ProfileLibrary;
use crate::records::metrics::Summary;
use crate::run::control::Controller;
use crate::run::executor::{
    Executor, ExecutorConfig, NoObserver, PourResult, PourSpec, StepObserver,
};
use crate::run::sim_station::{container_geometry, material_physics, single_source};

/// One pour of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub material: String,
    pub container: String,
    pub target_g: f64,
    /// Initial fill as a fraction of the container's capacity.
    pub fill_fraction: f64,
    pub seed: u64,
}

/// A trial and how it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    pub trial: Trial,
    pub granular: bool,
    pub result: PourResult,
    /// Ground truth from the simulator at the end of the trial: what fell (or ran) beside
    /// the vessel, and what is in it.
    #[serde(default)]
    pub spilled_g: f64,
    #[serde(default)]
    pub landed_g: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    #[error("unknown material '{0}'")]
    UnknownMaterial(String),
    #[error("unknown container '{0}'")]
    UnknownContainer(String),
    #[error("cannot build the simulated station: {0}")]
    Station(String),
}

/// The paper's in-distribution protocol on container A: `per_cell` trials of each of
/// water, honey and coix at each of 10, 20 and 30 g, fill levels drawn uniformly from 30 to
/// 90 % of capacity.
pub fn baseline_trials(per_cell: usize, seed: u64) -> Vec<Trial> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut trials = Vec::new();
    for material in ["water", "honey", "coix"] {
        for target_g in [10.0, 20.0, 30.0] {
            for _ in 0..per_cell {
                trials.push(Trial {
                    material: material.into(),
                    container: "A".into(),
                    target_g,
                    fill_fraction: rng.gen_range(0.3..0.9),
                    seed: rng.gen(),
                });
            }
        }
    }
    trials
}

/// Runs one trial on a fresh simulated station.
pub async fn run_trial(
    library: &ProfileLibrary,
    trial: &Trial,
    base: &SimConfig,
    executor: ExecutorConfig,
    controller: &mut dyn Controller,
    observer: &mut dyn StepObserver,
) -> Result<TrialResult, EvalError> {
    let material = library
        .material(&trial.material)
        .ok_or_else(|| EvalError::UnknownMaterial(trial.material.clone()))?;
    let container = library
        .container(&trial.container)
        .ok_or_else(|| EvalError::UnknownContainer(trial.container.clone()))?;
    let fill_g = trial.fill_fraction * container.capacity_ml * material.density_g_per_ml();
    let source = SourceContainer {
        geometry: container_geometry(container),
        material: material_physics(material),
        fill_g,
    };
    let config = SimConfig { seed: trial.seed, ..base.clone() };
    // Over the vessel for this container, fill and material: the stream, not the lip.
    let pour_pose = quama_sim::pour_pose(&config, &source);
    let (sim, mut station) =
        single_source(config, source).map_err(|e| EvalError::Station(e.to_string()))?;
    station.sources.pick("A").await.map_err(|e| EvalError::Station(e.to_string()))?;
    let mut executor = Executor::new(&mut station, executor);
    let baseline_g = match executor.take_baseline(observer).await {
        Ok(reading) => reading.grams,
        Err(reason) => return Err(EvalError::Station(reason.to_string())),
    };
    let spec = PourSpec {
        target_g: trial.target_g,
        tolerance_g: 1.0,
        pour_pose,
        material: material.clone(),
        container: container.clone(),
        fill_g,
        time_budget_s: None,
        already_dispensed_g: 0.0,
        baseline_g,
    };
    let result = executor.pour(&spec, controller, observer).await;
    let truth = sim.sim.truth();
    Ok(TrialResult {
        trial: trial.clone(),
        granular: material.is_granular(),
        result,
        spilled_g: truth.spilled_g,
        landed_g: truth.landed_g,
    })
}

/// Runs trials one after another with a fresh controller from `make` for each.
pub async fn run_trials(
    library: &ProfileLibrary,
    trials: &[Trial],
    base: &SimConfig,
    executor: ExecutorConfig,
    make: &dyn Fn() -> Box<dyn Controller>,
) -> Result<Vec<TrialResult>, EvalError> {
    let mut results = Vec::with_capacity(trials.len());
    for trial in trials {
        let mut controller = make();
        results.push(
            run_trial(library, trial, base, executor, controller.as_mut(), &mut NoObserver).await?,
        );
    }
    Ok(results)
}

/// Metrics of the liquid trials and of the granular trials.
pub fn summarize_by_kind(results: &[TrialResult]) -> (Option<Summary>, Option<Summary>) {
    let errors = |granular: bool| -> Vec<f64> {
        results.iter().filter(|r| r.granular == granular).map(|r| r.result.signed_error_g).collect()
    };
    (Summary::of_signed_errors(&errors(false)), Summary::of_signed_errors(&errors(true)))
}
