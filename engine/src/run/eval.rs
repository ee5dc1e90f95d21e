//! Evaluation harness: pours on fresh simulated stations under a controller, with the
//! paper's protocol and metrics.
//!
//! A [`Trial`] names a material, a container, a target and a fill fraction; each runs on its
//! own simulated world seeded from the trial, so a set of trials is repeatable and any one
//! can be rerun alone. [`baseline_trials`] is the in-distribution protocol of Table I
//! (container A; water, honey, coix; 10, 20, 30 g; random fill levels).
//!
//! The protocol's time budget is the recipe language's default rule
//! ([`crate::language::budget::default_time_limit_s`]: 15 s up to 30 g, plus 0.25 s a gram
//! above, a careful person's pace); every controller is held to it, and [`with_budget`]
//! sets another one for the accuracy-speed sweep. [`cells`] summarises a set of results per
//! material and target: error, pour time (mean and 90th percentile), spilled mass.

use quama_sim::{SimConfig, SourceContainer};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::language::budget;
use crate::language::profile::{ContainerProfile, MaterialProfile, ProfileLibrary};
use crate::records::metrics::Summary;
use crate::run::control::Controller;
use crate::run::executor::{
    Executor, ExecutorConfig, NoObserver, PourOutcome, PourResult, PourSpec, SetUpError,
    StepObserver,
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
    /// The pour's time budget, seconds.
    pub time_limit_s: f64,
}

impl Trial {
    /// What this trial pours from: the profiles it names and its initial fill.
    pub fn source(&self, library: &ProfileLibrary) -> Result<PourSource, EvalError> {
        let material = library
            .material(&self.material)
            .ok_or_else(|| EvalError::UnknownMaterial(self.material.clone()))?;
        let container = library
            .container(&self.container)
            .ok_or_else(|| EvalError::UnknownContainer(self.container.clone()))?;
        let fill_g = self.fill_fraction * container.capacity_ml * material.density_g_per_ml();
        Ok(PourSource { material: material.clone(), container: container.clone(), fill_g })
    }
}

/// What a pour pours from: the material, the container and its fill.
#[derive(Debug, Clone)]
pub struct PourSource {
    pub material: MaterialProfile,
    pub container: ContainerProfile,
    /// The fill at the start of the pour, grams.
    pub fill_g: f64,
}

/// A trial and how it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    pub trial: Trial,
    pub granular: bool,
    pub result: PourResult,
    /// Mass that missed the vessel (the simulator's books), grams.
    pub spilled_g: f64,
    /// Mass in the vessel at the end (the simulator's books), grams.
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
    Station(#[from] quama_sim::SimError),
    #[error("cannot build the simulated station: {0}")]
    Pick(#[from] crate::run::station::SourceError),
    #[error("cannot build the simulated station: {0}")]
    Baseline(crate::run::safety::AbortReason),
}

/// The materials of the baseline trials (Table I's): two liquids and a granule.
pub const BASELINE_MATERIALS: [&str; 3] = ["water", "honey", "coix"];

/// The paper's in-distribution protocol on container A: `per_cell` trials of each of
/// water, honey and coix at each of 10, 20 and 30 g, fill levels drawn uniformly from 30 to
/// 90 % of capacity.
pub fn baseline_trials(per_cell: usize, seed: u64) -> Vec<Trial> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut trials = Vec::new();
    for material in BASELINE_MATERIALS {
        for target_g in [10.0, 20.0, 30.0] {
            for _ in 0..per_cell {
                trials.push(Trial {
                    material: material.into(),
                    container: "A".into(),
                    target_g,
                    fill_fraction: rng.gen_range(0.3..0.9),
                    seed: rng.gen(),
                    time_limit_s: budget::default_time_limit_s(target_g),
                });
            }
        }
    }
    trials
}

/// The same trials with every pour's time budget set to `budget_s` (the sweep's).
pub fn with_budget(trials: &[Trial], budget_s: f64) -> Vec<Trial> {
    trials.iter().map(|t| Trial { time_limit_s: budget_s, ..t.clone() }).collect()
}

/// One material and target of an evaluation, summarised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub material: String,
    pub target_g: f64,
    pub summary: Summary,
    pub mean_pour_s: f64,
    /// 90th percentile of the pour time (nearest rank), seconds.
    pub p90_pour_s: f64,
    /// Mean mass that missed the vessel, grams.
    pub mean_spilled_g: f64,
    /// Pours that ended on their time budget.
    pub budget_reached: usize,
    /// Pours aborted (safety, faults).
    pub aborted: usize,
}

/// The nearest-rank percentile `p` (0 to 100) of `values`; `None` when empty.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// How many of these pours ended on their time budget.
pub fn budget_reached<'r>(results: impl IntoIterator<Item = &'r TrialResult>) -> usize {
    results
        .into_iter()
        .filter(|r| matches!(r.result.outcome, PourOutcome::BudgetReached { .. }))
        .count()
}

/// Summaries per material and target, in the order the trials first name them.
pub fn cells(results: &[TrialResult]) -> Vec<Cell> {
    let mut keys: Vec<(String, f64)> = Vec::new();
    for r in results {
        let key = (r.trial.material.clone(), r.trial.target_g);
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    keys.into_iter()
        .filter_map(|(material, target_g)| {
            let cell: Vec<&TrialResult> = results
                .iter()
                .filter(|r| r.trial.material == material && r.trial.target_g == target_g)
                .collect();
            let errors: Vec<f64> = cell.iter().map(|r| r.result.signed_error_g).collect();
            let times: Vec<f64> = cell.iter().map(|r| r.result.pour_s).collect();
            let n = cell.len() as f64;
            Some(Cell {
                summary: Summary::of_signed_errors(&errors)?,
                mean_pour_s: times.iter().sum::<f64>() / n,
                p90_pour_s: percentile(&times, 90.0)?,
                mean_spilled_g: cell.iter().map(|r| r.spilled_g).sum::<f64>() / n,
                budget_reached: budget_reached(cell.iter().copied()),
                aborted: cell
                    .iter()
                    .filter(|r| matches!(r.result.outcome, PourOutcome::Aborted { .. }))
                    .count(),
                material,
                target_g,
            })
        })
        .collect()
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
    run_trial_timed(library, trial, base, executor, controller, observer, None).await
}

/// [`run_trial`] with a planning clock on the station, so the pour records each tick's
/// planning time and counts the ticks that missed the control period.
pub async fn run_trial_timed(
    library: &ProfileLibrary,
    trial: &Trial,
    base: &SimConfig,
    executor: ExecutorConfig,
    controller: &mut dyn Controller,
    observer: &mut dyn StepObserver,
    planning_clock: Option<std::sync::Arc<dyn crate::run::station::PlanningClock>>,
) -> Result<TrialResult, EvalError> {
    let PourSource { material, container, fill_g } = trial.source(library)?;
    let source = SourceContainer {
        geometry: container_geometry(&container),
        material: material_physics(&material),
        fill_g,
    };
    let config = SimConfig { seed: trial.seed, ..base.clone() };
    // Over the vessel for this container, fill and material: the stream, not the lip.
    let pour_pose = quama_sim::pour_pose(&config, &source);
    let (sim, mut station) = single_source(config, source)?;
    station.planning_clock = planning_clock;
    let mut executor = Executor::new(&mut station, executor);
    let spec = PourSpec {
        target_g: trial.target_g,
        tolerance_g: 1.0,
        pour_pose,
        material: material.clone(),
        container: container.clone(),
        fill_g,
        time_budget_s: Some(trial.time_limit_s),
        already_dispensed_g: 0.0,
        baseline_g: 0.0,
    };
    let spec = executor.set_up_pour("A", spec, None, observer).await.map_err(|e| match e {
        SetUpError::Pick(e) => EvalError::Pick(e),
        SetUpError::Baseline(reason) => EvalError::Baseline(reason),
    })?;
    let mut result = executor.pour(&spec, controller, observer).await;
    let truth = sim.sim.truth();
    // An aborted pour is judged by what landed. Its step ends on the last reading the
    // monitor trusted, which can come from before the fault: a balance that jumps by an
    // avalanche's 44 g in one reading is distrusted, and the pour ends on the reading
    // before the jump, while the simulator knows what is in the vessel.
    if matches!(result.outcome, PourOutcome::Aborted { .. }) {
        result.set_final_g(truth.landed_g);
    }
    Ok(TrialResult {
        trial: trial.clone(),
        granular: material.is_granular(),
        result,
        spilled_g: truth.spilled_g,
        landed_g: truth.landed_g,
    })
}

/// Runs trials one after another with a fresh controller from `make` for each (given the
/// trial, so that a seeded controller can take the trial's seed).
pub async fn run_trials(
    library: &ProfileLibrary,
    trials: &[Trial],
    base: &SimConfig,
    executor: ExecutorConfig,
    make: &dyn Fn(&Trial) -> Box<dyn Controller>,
) -> Result<Vec<TrialResult>, EvalError> {
    let mut results = Vec::with_capacity(trials.len());
    for trial in trials {
        let mut controller = make(trial);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(percentile(&v, 90.0), Some(9.0));
        assert_eq!(percentile(&v, 100.0), Some(10.0));
        assert_eq!(percentile(&[3.0], 90.0), Some(3.0));
        assert_eq!(percentile(&[], 90.0), None);
    }

    #[tokio::test]
    async fn every_controller_pours_half_a_gram_to_two_grams_within_its_budget() {
        use crate::run::control::pd::PdController;
        use crate::run::control::teleop::TeleopController;
        let library = ProfileLibrary::builtin().unwrap();
        for target_g in [0.5, 1.0, 2.0] {
            let trial = Trial {
                material: "water".into(),
                container: "A".into(),
                target_g,
                fill_fraction: 0.6,
                seed: 21,
                time_limit_s: budget::default_time_limit_s(target_g),
            };
            let controllers: [Box<dyn Controller>; 2] =
                [Box::new(PdController::default()), Box::new(TeleopController::new(21))];
            for mut controller in controllers {
                let r = run_trial(
                    &library,
                    &trial,
                    &SimConfig::default(),
                    ExecutorConfig::default(),
                    controller.as_mut(),
                    &mut NoObserver,
                )
                .await
                .unwrap();
                let name = controller.name().to_string();
                assert!(
                    matches!(
                        r.result.outcome,
                        PourOutcome::WithinTolerance | PourOutcome::OutOfTolerance
                    ),
                    "{name} {target_g} g: {:?}",
                    r.result
                );
                assert!(r.result.final_g > 0.0, "{name} {target_g} g poured nothing");
            }
        }
    }

    use crate::run::control::{ControlError, Decision, PourContext, PourHistory, Provenance};

    /// Tips the container to its largest tilt at once and holds it there.
    struct Dump;

    impl Controller for Dump {
        fn name(&self) -> &str {
            "dump"
        }

        fn provenance(&self) -> Provenance {
            Provenance::built_in("dump", serde_json::Value::Null, Vec::new())
        }

        fn reset(&mut self, _context: &PourContext) -> Result<(), ControlError> {
            Ok(())
        }

        fn act(
            &mut self,
            _history: &PourHistory,
            context: &PourContext,
        ) -> Result<Decision, ControlError> {
            Ok(Decision::Move(context.start_pose.with_roll_deg(context.max_tilt_deg)))
        }
    }

    #[tokio::test]
    async fn an_aborted_pour_is_judged_by_what_landed_not_by_its_last_trusted_reading() {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: "almonds".into(),
            container: "D".into(),
            target_g: 20.0,
            fill_fraction: 0.6,
            seed: 4,
            time_limit_s: 15.0,
        };
        let r = run_trial(
            &library,
            &trial,
            &SimConfig::default(),
            ExecutorConfig::default(),
            &mut Dump,
            &mut NoObserver,
        )
        .await
        .unwrap();
        let x = &r.result;
        let trip = x.trip.as_ref().expect("a dump trips the monitor");
        assert!(matches!(x.outcome, PourOutcome::Aborted { .. }), "{x:?}");
        assert_eq!(x.final_g, r.landed_g);
        assert!(x.final_g > trip.dispensed_at_trip_g + 5.0, "{x:?}, landed {}", r.landed_g);
        assert!((x.signed_error_g - (r.landed_g - 20.0)).abs() < 1e-9);
        assert_eq!(x.overshoot_g, x.signed_error_g.max(0.0));
    }

    #[test]
    fn the_protocol_holds_every_pour_to_its_budget_and_the_sweep_overrides_it() {
        let trials = baseline_trials(2, 1);
        assert_eq!(trials.len(), 18);
        assert!(trials.iter().all(|t| t.time_limit_s == 15.0));
        assert!(with_budget(&trials, 5.0).iter().all(|t| t.time_limit_s == 5.0));
    }
}
