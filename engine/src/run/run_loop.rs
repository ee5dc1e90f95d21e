//! The run loop: executes a [`Plan`] step by step on a [`Station`] under a [`Controller`].
//!
//! For each pour it picks the slot's container, takes a stable baseline, tells the
//! [`RunObserver`] where the step's mass is counted from, pours with the [`Executor`], and
//! puts the container back; waits advance the station clock; tares tare the balance. The
//! observer sees every step start, tick and end (audit trail, progress display, persisted
//! simulator state) and may stop the run by returning an error: nothing runs unrecorded.
//!
//! A [`ResumePoint`] (recovered from an audit trail) skips the steps already finished and
//! pours only the remainder of an interrupted one, counted from the balance as it is now.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::language::plan::{Plan, PlanStep, PourStep};
/// The kind of a plan step (the audit trail records it by name).
pub use crate::records::audit::StepKind;
use crate::run::control::Controller;
use crate::run::executor::{
    Executor, ExecutorConfig, ObserverError, PourBasis, PourResult, PourSpec, SetUpError,
    StepObserver, TickRecord,
};
use crate::run::safety::AbortReason;
use crate::run::station::Station;

/// Where a resumed run picks up.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ResumePoint {
    /// Steps (by recipe index) that finished before the interruption.
    pub finished: BTreeSet<usize>,
    /// The pour that was running when the run stopped.
    pub interrupted: Option<InterruptedPour>,
}

/// A pour cut short, and how its mass was being counted.
///
/// The resumed attempt counts from the interrupted attempt's own baseline: the balance has
/// kept everything that landed (on hardware, and on the simulator because its state is
/// persisted), so `prior + reading - baseline` is exact, including mass that landed after
/// the last recorded tick. Re-taking a baseline instead would lose that mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InterruptedPour {
    pub index: usize,
    /// How the interrupted attempt counted its mass; the resumed one counts the same way.
    #[serde(flatten)]
    pub basis: PourBasis,
}

/// What the observer learns when a step starts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepStarted {
    pub index: usize,
    pub kind: StepKind,
    /// "pour 15 g milk from C".
    pub label: String,
    pub target_g: f64,
    pub tolerance_g: Option<f64>,
    pub material: Option<String>,
    pub source: Option<String>,
    /// Mass this step dispensed before an interruption (0 unless resumed).
    pub prior_dispensed_g: f64,
    /// Balance reading the step's mass is counted from.
    pub baseline_g: f64,
    /// Station time, seconds.
    pub time_s: f64,
}

/// How one step of a run went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    pub index: usize,
    pub kind: StepKind,
    pub label: String,
    /// Line of the step in the recipe.
    pub line: Option<usize>,
    /// The pour's result (pours only).
    pub pour: Option<PourResult>,
    /// Station time the step took, seconds.
    pub duration_s: f64,
    /// A step finished before a resume and not run again.
    pub skipped: bool,
}

impl StepReport {
    /// Whether the step met its tolerance (non-pour steps always do).
    pub fn ok(&self) -> bool {
        self.pour.as_ref().is_none_or(|p| p.outcome.within_tolerance())
    }

    pub fn aborted(&self) -> Option<&AbortReason> {
        match &self.pour.as_ref()?.outcome {
            crate::run::executor::PourOutcome::Aborted { reason } => Some(reason),
            _ => None,
        }
    }
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunReport {
    pub recipe: String,
    pub controller: String,
    pub steps: Vec<StepReport>,
    /// Why the run stopped early, if it did.
    pub stopped: Option<String>,
}

impl RunReport {
    /// Every step ran and every pour is within tolerance.
    pub fn all_within_tolerance(&self) -> bool {
        self.stopped.is_none() && self.steps.iter().all(StepReport::ok)
    }
}

/// Sees a run as it happens. An error stops the run: a step start's before the step moves
/// anything, a tick's at that tick (the running pour is aborted with
/// [`AbortReason::RecordFault`] and the container righted), a step end's before the next
/// step.
pub trait RunObserver {
    fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError>;
    fn tick(&mut self, index: usize, tick: &TickRecord) -> Result<(), ObserverError>;
    fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError>;
}

/// Why a step could not run (a pour that runs and fails is an aborted step instead).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    #[error(transparent)]
    Record(#[from] ObserverError),
    #[error("pick: {0}")]
    Pick(crate::run::station::SourceError),
    #[error("put back: {0}")]
    PutBack(crate::run::station::SourceError),
    #[error("wait: {0}")]
    Wait(quama_station::ClockError),
    #[error("tare: {0}")]
    Tare(quama_station::ScaleError),
    #[error("baseline: {0}")]
    Baseline(AbortReason),
}

/// Runs `plan` to its end or to the first aborted step.
pub async fn run_plan(
    plan: &Plan,
    station: &mut Station,
    controller: &mut dyn Controller,
    config: ExecutorConfig,
    resume: &ResumePoint,
    observer: &mut dyn RunObserver,
    interrupt: &crate::run::stop::StopRequest,
) -> RunReport {
    let mut report = RunReport {
        recipe: plan.recipe_name.clone(),
        controller: controller.name().to_string(),
        steps: Vec::new(),
        stopped: None,
    };
    for (position, step) in plan.steps.iter().enumerate() {
        let index = step_index(step, position);
        let label = step_label(step);
        if resume.finished.contains(&index) {
            report.steps.push(StepReport {
                index,
                kind: StepKind::of(step),
                label,
                line: step_line(step),
                pour: None,
                duration_s: 0.0,
                skipped: true,
            });
            continue;
        }
        if let Some(signal) = interrupt.signal() {
            report.stopped = Some(signal.reason().to_string());
            break;
        }
        let resumed = resume.interrupted.filter(|i| i.index == index);
        let outcome =
            run_step(step, index, label, resumed, station, controller, config, observer, interrupt)
                .await;
        match outcome {
            Ok(step_report) => {
                let aborted = step_report.aborted().map(|r| r.to_string());
                let recorded = observer.step_finished(&step_report);
                report.steps.push(step_report);
                if let Some(reason) = aborted {
                    report.stopped = Some(reason);
                    break;
                }
                if let Err(e) = recorded {
                    report.stopped = Some(e.to_string());
                    break;
                }
            }
            Err(e) => {
                report.stopped = Some(e.to_string());
                break;
            }
        }
    }
    report
}

#[allow(clippy::too_many_arguments)]
async fn run_step(
    step: &PlanStep,
    index: usize,
    label: String,
    resumed: Option<InterruptedPour>,
    station: &mut Station,
    controller: &mut dyn Controller,
    config: ExecutorConfig,
    observer: &mut dyn RunObserver,
    interrupt: &crate::run::stop::StopRequest,
) -> Result<StepReport, StepError> {
    let start_s = station.clock.now_s();
    let mut started = StepStarted {
        index,
        kind: StepKind::of(step),
        label: label.clone(),
        target_g: 0.0,
        tolerance_g: None,
        material: None,
        source: None,
        prior_dispensed_g: 0.0,
        baseline_g: 0.0,
        time_s: start_s,
    };
    let pour = match step {
        PlanStep::Wait { seconds } => {
            observer.step_started(&started)?;
            station.clock.sleep_until(start_s + seconds).await.map_err(StepError::Wait)?;
            None
        }
        PlanStep::Tare => {
            observer.step_started(&started)?;
            station.scale.tare().await.map_err(StepError::Tare)?;
            None
        }
        PlanStep::Pour(p) => {
            let mut ticks = TickForwarder { index, observer: &mut *observer };
            let mut executor = Executor::new(station, config).with_interrupt(interrupt);
            let spec = executor
                .set_up_pour(&p.source_slot, pour_spec(p), resumed.map(|r| r.basis), &mut ticks)
                .await
                .map_err(|e| match e {
                    SetUpError::Pick(e) => StepError::Pick(e),
                    SetUpError::Baseline(reason) => StepError::Baseline(reason),
                })?;
            started.target_g = p.target_g;
            started.tolerance_g = Some(p.tolerance_g);
            started.material = Some(p.material.id.clone());
            started.source = Some(p.source_slot.clone());
            started.prior_dispensed_g = spec.already_dispensed_g;
            started.baseline_g = spec.baseline_g;
            started.time_s = executor.now_s();
            ticks.observer.step_started(&started)?;
            let result = executor.pour(&spec, controller, &mut ticks).await;
            station.sources.put_back().await.map_err(StepError::PutBack)?;
            Some(result)
        }
    };
    Ok(StepReport {
        index,
        kind: StepKind::of(step),
        label,
        line: step_line(step),
        pour,
        duration_s: station.clock.now_s() - start_s,
        skipped: false,
    })
}

/// The spec of a plan's pour, counted from nothing until [`Executor::set_up_pour`] sets its
/// basis.
fn pour_spec(p: &PourStep) -> PourSpec {
    PourSpec {
        target_g: p.target_g,
        tolerance_g: p.tolerance_g,
        pour_pose: p.vessel.pose.with_roll_deg(0.0),
        material: p.material.clone(),
        container: p.source.clone(),
        fill_g: p.source_fill_g,
        // A resumed attempt gets the whole budget again: the interruption, not the pour,
        // spent the time in between.
        time_budget_s: Some(p.time_limit_s),
        already_dispensed_g: 0.0,
        baseline_g: 0.0,
    }
}

/// Hands executor ticks to the run observer; its error stops the pour.
struct TickForwarder<'a> {
    index: usize,
    observer: &'a mut dyn RunObserver,
}

impl StepObserver for TickForwarder<'_> {
    fn on_tick(&mut self, tick: &TickRecord) -> Result<(), ObserverError> {
        self.observer.tick(self.index, tick)
    }
}

fn step_index(step: &PlanStep, position: usize) -> usize {
    match step {
        PlanStep::Pour(p) => p.index,
        _ => position,
    }
}

fn step_line(step: &PlanStep) -> Option<usize> {
    match step {
        PlanStep::Pour(p) => Some(p.line),
        _ => None,
    }
}

/// A short human description of a step.
pub fn step_label(step: &PlanStep) -> String {
    match step {
        PlanStep::Pour(p) => {
            format!("pour {} g {} from {}", trim_g(p.target_g), p.material.id, p.source_slot)
        }
        PlanStep::Wait { seconds } => format!("wait {} s", trim_g(*seconds)),
        PlanStep::Tare => "tare".into(),
    }
}

fn trim_g(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::records::audit::{
        AuditError, AuditTime, AuditWriter, FileHash, RecordBody, RunStart, StationInfo,
    };
    use crate::records::run_audit::AuditRecorder;
    use crate::run::control::pd::PdController;
    use crate::run::executor::Phase;
    use crate::{load_plan, ProfileLibrary, StationFile};

    /// The audit recorder on a disk that fails at the `fail_at`-th tick of the pour and
    /// stays broken.
    struct FailingDisk {
        recorder: AuditRecorder,
        pour_ticks: usize,
        fail_at: usize,
        broken: bool,
        pour_ticks_after_failure: usize,
    }

    impl FailingDisk {
        fn check(&self) -> Result<(), ObserverError> {
            if self.broken {
                let io = std::io::Error::other("no space left on device");
                return Err(AuditError::io("audit/run.audit.jsonl", io).into());
            }
            Ok(())
        }
    }

    impl RunObserver for FailingDisk {
        fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError> {
            self.check()?;
            self.recorder.step_started(step)
        }

        fn tick(&mut self, index: usize, tick: &TickRecord) -> Result<(), ObserverError> {
            if tick.phase == Phase::Pour {
                if self.broken {
                    self.pour_ticks_after_failure += 1;
                }
                self.pour_ticks += 1;
                self.broken |= self.pour_ticks == self.fail_at;
            }
            self.check()?;
            self.recorder.tick(index, tick)
        }

        fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError> {
            self.check()?;
            self.recorder.step_finished(step)
        }
    }

    #[tokio::test]
    async fn a_failed_audit_write_stops_the_pour_at_that_tick_and_rights_the_container() {
        let library = ProfileLibrary::builtin().unwrap();
        let station_file = StationFile::builtin_default().unwrap();
        let recipe =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../recipes/calibration-series.yaml");
        let plan = load_plan(&recipe, &[], &library, &station_file).unwrap();
        let (sim, mut station) =
            crate::run::sim_station::build(&station_file, &library, 3).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let start = RunStart {
            run_id: "disk-full".into(),
            recipe: FileHash::of_bytes("calibration-series.yaml", b""),
            parameters: serde_json::Value::Null,
            station: StationInfo {
                description: "simulated".into(),
                file: None,
                resolution_g: None,
            },
            profiles: Vec::new(),
            model_weights: Vec::new(),
            controller: None,
            software_version: "test".into(),
            operator: "test".into(),
            host: "test".into(),
        };
        let time = || AuditTime::from_unix_ms(1_797_134_297_000);
        let writer = AuditWriter::create(dir.path(), start, time()).unwrap();
        let audit_path = writer.audit_path().to_path_buf();
        let mut observer = FailingDisk {
            recorder: AuditRecorder::new(writer, Box::new(time)),
            pour_ticks: 0,
            fail_at: 30,
            broken: false,
            pour_ticks_after_failure: 0,
        };
        let report = run_plan(
            &plan,
            &mut station,
            &mut PdController::default(),
            ExecutorConfig::default(),
            &ResumePoint::default(),
            &mut observer,
            &crate::run::stop::StopRequest::new(),
        )
        .await;

        assert_eq!(report.steps.len(), 1, "the run went on after the failure: {report:?}");
        let reason = report.steps[0].aborted().expect("the pour was aborted");
        assert!(
            matches!(reason, AbortReason::RecordFault { message } if message.contains("no space left")),
            "{reason:?}"
        );
        let stopped = report.stopped.as_deref().unwrap_or_default();
        assert!(stopped.starts_with("recording failed"), "{stopped}");
        assert_eq!(observer.pour_ticks_after_failure, 0, "the pour went on unrecorded");
        assert!(sim.sim.truth().tilt_deg <= 0.5, "left tilted: {:?}", sim.sim.truth());
        // What reached the disk before the failure is intact, the step left open.
        let log = crate::records::audit::AuditLog::read(&audit_path).unwrap();
        assert!(log.records.iter().any(|(_, r)| matches!(r.body, RecordBody::StepStart(_))));
        assert!(!log.records.iter().any(|(_, r)| matches!(r.body, RecordBody::StepEnd(_))));
    }
}
