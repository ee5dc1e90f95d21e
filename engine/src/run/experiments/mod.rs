//! The paper's experiments on the simulator (`quama-dose eval table1|table2|fig5|fig7|fig8|
//! frontier`): trial grids, a runner that spreads pours over the cores, and the tables and
//! figures ([`tables`], [`figures`]).
//!
//! Every pour is an [`eval::Trial`](crate::run::eval::Trial) on its own seeded simulated
//! station at the protocol's time budget, so a set of results is repeatable whatever the
//! thread count; [`run_jobs`] hands jobs to `threads` workers (std scoped threads, one
//! current-thread runtime each) and returns the results in job order.

pub mod figures;
pub mod tables;
pub mod tuning;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use quama_models::qpm::QpmVariant;
use quama_sim::SimConfig;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::language::budget;
use crate::language::profile::ProfileLibrary;
use crate::records::metrics::Summary;
use crate::run::control::bc::BcController;
use crate::run::control::learned::{LearnedPolicies, LoadedQpm, PolicyVariant};
use crate::run::control::pd::PdController;
use crate::run::control::quama::{QuamaConfig, QuamaController, QuamaModels};
use crate::run::control::shake::GranuleShake;
use crate::run::control::teleop::TeleopController;
use crate::run::control::{ControlError, Controller};
use crate::run::eval::{run_trial_timed, EvalError, Trial, TrialResult};
use crate::run::executor::{ExecutorConfig, Phase, TickRecord};
use crate::run::station::PlanningClock;

/// A controller as the experiments name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Pd,
    Teleop,
    Bc,
    /// BC trained without the goal-aware weights (Fig. 8's ablation).
    BcVanilla,
    Quama,
    /// QuaMa with the absolute QPM (Fig. 7's ablation).
    QuamaAbsolute,
}

impl Method {
    /// The name in tables, JSON and the audit trail.
    pub fn name(self) -> &'static str {
        match self {
            Method::Pd => "pd",
            Method::Teleop => "teleop",
            Method::Bc => "bc",
            Method::BcVanilla => "bc_vanilla",
            Method::Quama => "quama",
            Method::QuamaAbsolute => "quama_absolute",
        }
    }

    /// As the paper labels it.
    pub fn label(self) -> &'static str {
        match self {
            Method::Pd => "PD control",
            Method::Teleop => "Teleop (scripted)",
            Method::Bc => "BC",
            Method::BcVanilla => "BC (vanilla)",
            Method::Quama => "QuaMa",
            Method::QuamaAbsolute => "QuaMa (absolute QPM)",
        }
    }
}

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExperimentError {
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Control(#[from] ControlError),
    #[error("{0}")]
    Plot(#[from] crate::records::plot::PlotError),
    #[error("a worker thread failed: {0}")]
    Worker(String),
    #[error("{0}")]
    Invalid(String),
}

/// The learned models the experiments need, loaded once and shared by every pour.
pub struct Models {
    pub dir: PathBuf,
    weighted: Option<Arc<LearnedPolicies>>,
    vanilla: Option<Arc<LearnedPolicies>>,
    quama: Option<Arc<QuamaModels>>,
    quama_absolute: Option<Arc<QuamaModels>>,
}

impl Models {
    /// Loads from `dir` what `methods` need (PD and teleop need nothing).
    pub fn load(dir: &Path, methods: &[Method]) -> Result<Self, ExperimentError> {
        let needs = |m: Method| methods.contains(&m);
        let weighted = if needs(Method::Bc) {
            Some(Arc::new(LearnedPolicies::load(dir, PolicyVariant::Weighted)?))
        } else {
            None
        };
        let vanilla = if needs(Method::BcVanilla) {
            Some(Arc::new(LearnedPolicies::load(dir, PolicyVariant::Vanilla)?))
        } else {
            None
        };
        let (config, config_file) = QuamaConfig::load_beside(dir)?;
        let quama_policies = match &weighted {
            Some(w) if w.variants == config.policies => Some(w.clone()),
            _ if needs(Method::Quama) || needs(Method::QuamaAbsolute) => {
                Some(Arc::new(LearnedPolicies::load_each(dir, config.policies)?))
            }
            _ => None,
        };
        let quama_of = |variant: QpmVariant| -> Result<Arc<QuamaModels>, ExperimentError> {
            let policies =
                quama_policies.clone().ok_or(ExperimentError::Invalid("no policies".into()))?;
            let qpm = LoadedQpm::load(dir, variant)?;
            Ok(Arc::new(QuamaModels::new(policies, qpm, config.clone(), config_file.clone(), dir)?))
        };
        let quama = if needs(Method::Quama) { Some(quama_of(QpmVariant::Delta)?) } else { None };
        let quama_absolute =
            if needs(Method::QuamaAbsolute) { Some(quama_of(QpmVariant::Absolute)?) } else { None };
        Ok(Models { dir: dir.to_path_buf(), weighted, vanilla, quama, quama_absolute })
    }

    /// A fresh controller of `method` for `trial` (seeded by the trial's seed). Each
    /// pour already has a core of its own, so the tree search runs on one thread.
    pub fn controller(
        &self,
        method: Method,
        trial: &Trial,
    ) -> Result<Box<dyn Controller>, ExperimentError> {
        let missing = || ExperimentError::Invalid(format!("{} was not loaded", method.name()));
        Ok(match method {
            Method::Pd => Box::new(PdController::default()),
            Method::Teleop => Box::new(TeleopController::shaking(trial.seed)),
            Method::Bc => Box::new(BcController::with_policies(
                self.weighted.clone().ok_or_else(missing)?,
                &self.dir,
                trial.seed,
            )),
            Method::BcVanilla => Box::new(BcController::with_policies(
                self.vanilla.clone().ok_or_else(missing)?,
                &self.dir,
                trial.seed,
            )),
            Method::Quama => Box::new(QuamaController::with_threads(
                self.quama.clone().ok_or_else(missing)?,
                trial.seed,
                Some(1),
            )?),
            Method::QuamaAbsolute => Box::new(QuamaController::with_threads(
                self.quama_absolute.clone().ok_or_else(missing)?,
                trial.seed,
                Some(1),
            )?),
        })
    }

    /// The shake QuaMa's granule policies want added, if QuaMa is loaded and they want one.
    pub fn granule_shake(&self) -> Option<GranuleShake> {
        self.quama.as_ref().and_then(|q| q.policies.granule_shake)
    }

    /// The delta and absolute QPMs (Fig. 7).
    pub fn qpms(&self) -> Result<(LoadedQpm, LoadedQpm), ExperimentError> {
        Ok((
            LoadedQpm::load(&self.dir, QpmVariant::Delta)?,
            LoadedQpm::load(&self.dir, QpmVariant::Absolute)?,
        ))
    }
}

/// One pour to run: a controller on a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Job {
    pub method: Method,
    pub trial: Trial,
}

/// A pour and its pour-phase ticks.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    pub method: Method,
    pub result: TrialResult,
    #[serde(skip)]
    pub ticks: Vec<TickRecord>,
}

/// Everything a runner needs besides the jobs.
pub struct Runner<'a> {
    pub library: &'a ProfileLibrary,
    pub models: &'a Models,
    pub threads: usize,
    pub planning_clock: Option<Arc<dyn PlanningClock>>,
    /// Called with (done, total) after every pour.
    pub progress: &'a (dyn Fn(usize, usize) + Sync),
}

/// Runs `jobs` on `runner.threads` workers; results in job order.
pub fn run_jobs(runner: &Runner<'_>, jobs: &[Job]) -> Result<Vec<Run>, ExperimentError> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<Run, ExperimentError>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let worker = || -> Result<(), ExperimentError> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .map_err(|e| ExperimentError::Worker(e.to_string()))?;
        loop {
            let i = next.fetch_add(1, Ordering::SeqCst);
            let Some(job) = jobs.get(i) else { return Ok(()) };
            let outcome = rt.block_on(run_job(runner, job));
            let stop = outcome.is_err();
            slots.lock().map_err(|_| ExperimentError::Worker("poisoned".into()))?[i] =
                Some(outcome);
            (runner.progress)(done.fetch_add(1, Ordering::SeqCst) + 1, jobs.len());
            if stop {
                // Let the other workers run out of jobs too.
                next.store(jobs.len(), Ordering::SeqCst);
                return Ok(());
            }
        }
    };
    std::thread::scope(|scope| -> Result<(), ExperimentError> {
        let handles: Vec<_> = (0..runner.threads.max(1)).map(|_| scope.spawn(worker)).collect();
        for h in handles {
            h.join().map_err(|_| ExperimentError::Worker("a worker panicked".into()))??;
        }
        Ok(())
    })?;
    let slots = slots.into_inner().map_err(|_| ExperimentError::Worker("poisoned".into()))?;
    slots
        .into_iter()
        .map(|s| s.unwrap_or_else(|| Err(ExperimentError::Worker("a job did not run".into()))))
        .collect()
}

async fn run_job(runner: &Runner<'_>, job: &Job) -> Result<Run, ExperimentError> {
    let mut controller = runner.models.controller(job.method, &job.trial)?;
    let mut ticks: Vec<TickRecord> = Vec::new();
    let mut keep = |t: &TickRecord| {
        if t.phase == Phase::Pour {
            ticks.push(*t);
        }
    };
    let result = run_trial_timed(
        runner.library,
        &job.trial,
        &SimConfig::default(),
        ExecutorConfig::default(),
        controller.as_mut(),
        &mut keep,
        runner.planning_clock.clone(),
    )
    .await?;
    Ok(Run { method: job.method, result, ticks })
}

/// Trials on a grid: every container, material and target `reps` times, fill levels drawn
/// from 30 to 90 % of capacity, each at the protocol's budget. Granules are not poured from
/// container F (the paper's Table II: F was tested with liquids only).
pub fn grid_trials(
    library: &ProfileLibrary,
    containers: &[String],
    materials: &[String],
    targets_g: &[f64],
    reps: usize,
    seed: u64,
) -> Result<Vec<Trial>, ExperimentError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut trials = Vec::new();
    for container in containers {
        library
            .container(container)
            .ok_or_else(|| EvalError::UnknownContainer(container.clone()))?;
        for material in materials {
            let profile = library
                .material(material)
                .ok_or_else(|| EvalError::UnknownMaterial(material.clone()))?;
            if profile.is_granular() && container.eq_ignore_ascii_case("F") {
                continue;
            }
            for &target_g in targets_g {
                for _ in 0..reps {
                    trials.push(Trial {
                        material: material.clone(),
                        container: container.clone(),
                        target_g,
                        fill_fraction: rng.gen_range(0.3..0.9),
                        seed: rng.gen(),
                        time_limit_s: budget::default_time_limit_s(target_g),
                    });
                }
            }
        }
    }
    Ok(trials)
}

/// Every method on every trial.
pub fn jobs(methods: &[Method], trials: &[Trial]) -> Vec<Job> {
    methods
        .iter()
        .flat_map(|&method| trials.iter().map(move |t| Job { method, trial: t.clone() }))
        .collect()
}

/// The metrics of some runs, with pour time and spill.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub summary: Summary,
    pub mean_pour_s: f64,
    pub mean_spilled_g: f64,
    pub budget_reached: usize,
    pub aborted: usize,
    /// Pour ticks whose decision took longer than the 0.1 s period, and all pour ticks.
    pub late_ticks: usize,
    pub max_planning_ms: Option<f64>,
}

/// Metrics of the runs that `keep` selects; `None` when it selects none.
pub fn metrics<'a>(runs: impl IntoIterator<Item = &'a Run>) -> Option<Metrics> {
    use crate::run::executor::PourOutcome;
    let runs: Vec<&Run> = runs.into_iter().collect();
    let errors: Vec<f64> = runs.iter().map(|r| r.result.result.signed_error_g).collect();
    let summary = Summary::of_signed_errors(&errors)?;
    let n = runs.len() as f64;
    Some(Metrics {
        summary,
        mean_pour_s: runs.iter().map(|r| r.result.result.pour_s).sum::<f64>() / n,
        mean_spilled_g: runs.iter().map(|r| r.result.spilled_g).sum::<f64>() / n,
        budget_reached: runs
            .iter()
            .filter(|r| matches!(r.result.result.outcome, PourOutcome::BudgetReached { .. }))
            .count(),
        aborted: runs
            .iter()
            .filter(|r| matches!(r.result.result.outcome, PourOutcome::Aborted { .. }))
            .count(),
        late_ticks: runs.iter().map(|r| r.result.result.late_ticks).sum(),
        max_planning_ms: runs
            .iter()
            .filter_map(|r| r.result.result.max_planning_s)
            .reduce(f64::max)
            .map(|s| s * 1e3),
    })
}

/// A file an experiment writes: its name in the output folder and its text.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    pub name: String,
    pub text: String,
}

impl Output {
    pub fn new(name: &str, text: String) -> Self {
        Output { name: name.into(), text }
    }
}

/// The liquids and granules of the paper's Table II, in its column order.
pub const TABLE2_LIQUIDS: [&str; 7] =
    ["water", "beer", "milk", "glycerol", "oil", "honey", "dark-soy-sauce"];
pub const TABLE2_GRANULES: [&str; 7] =
    ["coix", "red-beans", "green-beans", "chocolate-candy", "peanuts", "almonds", "broad-beans"];
pub const TABLE2_CONTAINERS: [&str; 6] = ["A", "B", "C", "D", "E", "F"];
