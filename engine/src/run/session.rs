//! A run session: everything `quama-dose run` does between its arguments and its summary.
//!
//! [`prepare`] resolves what to run, from new [`RunParameters`] or from an interrupted run's
//! audit trail (whose run start recorded them); [`Prepared::open`] builds the simulated
//! station (a hardware one is connected by the binary, since the engine knows no TCP,
//! serial or CAN, and passed in), writes the audit trail's run start or reopens the trail
//! for a resume (restoring the simulator's persisted state and finding, through
//! [`audit::recover`](crate::records::audit::recover)'s state, where the interrupted pour
//! counted from), and builds the controller from the [`ControllerSpec`] registry;
//! [`Session::run`] runs the plan with the audit trail, the persisted simulator state and
//! the caller's live display as observers, and closes the trail.
//!
//! Crash safety: for each tick the simulator's state is saved before the audit records the
//! tick, so the audit's evidence is never ahead of the station it describes; step records
//! are synced before the next step begins. Wall-clock time for records comes from a closure
//! the binary passes in, and real-time pacing from a clock it passes in ([`Pacing`]).

use std::path::{Path, PathBuf};

use quama_station::StationClock;
use serde::{Deserialize, Serialize};

use crate::language::diagnostic::Diagnostics;
use crate::language::plan::{load_plan, Plan};
use crate::language::profile::ProfileLibrary;
use crate::language::station_file::StationFile;
use crate::records::audit::{
    AuditError, AuditLog, AuditTime, AuditWriter, ControllerInfo, FileHash, InterruptedStep,
    ResumeContext, RunEnd, RunOutcome, RunStart, StationInfo,
};
use crate::records::run_audit::AuditRecorder;
use crate::run::control::{ControlError, Controller, ControllerSetup, ControllerSpec};
use crate::run::executor::{ExecutorConfig, ObserverError, Phase, PourBasis, TickRecord};
use crate::run::paced::PacedClock;
use crate::run::run_loop::{
    run_plan, InterruptedPour, ResumePoint, RunObserver, RunReport, StepReport, StepStarted,
};
use crate::run::sim_station::{self, SimHandle};
use crate::run::station::Station;

/// What a run is started with; recorded as the run start's `parameters` and read back by a
/// resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunParameters {
    pub recipe: PathBuf,
    pub station: Option<PathBuf>,
    pub profiles: Option<PathBuf>,
    /// `--set NAME=VALUE` overrides, as given.
    pub set: Vec<String>,
    /// Seed of the simulated station.
    pub seed: u64,
    pub controller: ControllerSpec,
    /// The learned controllers' weights folder; `None` for the repository's models/weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<PathBuf>,
}

impl RunParameters {
    /// The `--set` overrides as (name, value) pairs.
    pub fn overrides(&self) -> Result<Vec<(String, String)>, SessionError> {
        self.set
            .iter()
            .map(|kv| match kv.split_once('=') {
                Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.to_string())),
                _ => Err(SessionError::BadOverride(kv.clone())),
            })
            .collect()
    }
}

/// A new run, or the resume of an interrupted one from its audit trail.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionRequest {
    New(RunParameters),
    Resume { audit: PathBuf },
}

/// Who runs it, where, with which software: resolved by the binary.
#[derive(Debug, Clone, PartialEq)]
pub struct Identity {
    pub operator: String,
    pub host: String,
    pub software_version: String,
}

/// Real-time pacing of a simulated station: station time runs at `factor` times the time
/// of `real` (hardware keeps its own time and is never paced).
pub struct Pacing {
    pub factor: f64,
    pub real: Box<dyn StationClock>,
}

/// Why a session could not start, run or close.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// The recipe, a profile or the station file is wrong; each diagnostic says where.
    #[error("{0}")]
    Invalid(Diagnostics),
    #[error("--set takes NAME=VALUE, found '{0}'")]
    BadOverride(String),
    #[error("cannot read {path}: {source}")]
    ReadAudit { path: PathBuf, source: AuditError },
    #[error("the audit trail has no run_start record")]
    NoRunStart,
    #[error("the audit trail's run parameters are not those of `quama-dose run`: {0}")]
    Parameters(serde_json::Error),
    #[error(
        "{} changed since the run started (its SHA-256 differs from the audit trail's): \
         refusing to resume a different recipe",
        path.display()
    )]
    RecipeChanged { path: PathBuf },
    #[error(transparent)]
    File(#[from] quama_models::files::FileError),
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    SimStation(#[from] sim_station::SimStationError),
    #[error("restoring the station: {0}")]
    Restore(sim_station::SimStateError),
    #[error("cannot create the audit trail: {0}")]
    CreateAudit(AuditError),
    #[error("cannot resume from {path}: {source}")]
    Reopen { path: PathBuf, source: AuditError },
    #[error("no step_start for the interrupted step {0}")]
    NoAttempt(usize),
    // Transparent: the message already says it is the controller's, and an anyhow chain
    // would print it twice.
    #[error(transparent)]
    Controller(#[from] ControlError),
    #[error(transparent)]
    Record(#[from] ObserverError),
    #[error("audit trail: {0}")]
    Close(AuditError),
    #[error("cannot encode the run start: {0}")]
    Encode(serde_json::Error),
    #[error(
        "--inject works on the built-in simulated station only; on the wire, give \
         `sim-balance --inject` or `sim-xarm --inject` instead"
    )]
    InjectOnHardware,
}

/// A run resolved and checked, before anything is created or moved.
pub struct Prepared {
    pub params: RunParameters,
    pub library: ProfileLibrary,
    pub station_file: StationFile,
    pub plan: Plan,
    /// Faults to inject into the built-in simulated station (`run --inject`).
    pub inject: Vec<quama_sim::FaultSpec>,
    /// The audit trail a resume continues.
    resume: Option<PathBuf>,
}

/// Resolves what to run: loads the profiles, the station file and the recipe into a plan.
/// A resume takes the run's parameters from its trail and refuses a recipe that changed.
pub fn prepare(request: SessionRequest) -> Result<Prepared, SessionError> {
    let (params, resume, recorded_sha256) = match request {
        SessionRequest::New(params) => (params, None, None),
        SessionRequest::Resume { audit } => {
            let log = AuditLog::read(&audit)
                .map_err(|source| SessionError::ReadAudit { path: audit.clone(), source })?;
            let start = log.run_start().ok_or(SessionError::NoRunStart)?;
            let params: RunParameters = serde_json::from_value(start.parameters.clone())
                .map_err(SessionError::Parameters)?;
            let sha256 = start.recipe.sha256.clone();
            (params, Some(audit), Some(sha256))
        }
    };
    let overrides = params.overrides()?;
    let mut library = ProfileLibrary::builtin().map_err(SessionError::Invalid)?;
    if let Some(dir) = &params.profiles {
        library = library.with_dir(dir).map_err(SessionError::Invalid)?;
    }
    let (station_file, library) = match &params.station {
        Some(path) => {
            StationFile::load_with_library(path, library).map_err(SessionError::Invalid)?
        }
        None => (StationFile::builtin_default().map_err(SessionError::Invalid)?, library),
    };
    let plan = load_plan(&params.recipe, &overrides, &library, &station_file)
        .map_err(SessionError::Invalid)?;
    if recorded_sha256.is_some_and(|sha256| sha256 != plan.content_sha256) {
        return Err(SessionError::RecipeChanged { path: params.recipe.clone() });
    }
    Ok(Prepared { params, library, station_file, plan, inject: Vec::new(), resume })
}

impl Prepared {
    /// Whether the station file names hardware (the caller then connects it and passes it
    /// to [`Prepared::open`]).
    pub fn is_hardware(&self) -> bool {
        self.station_file.is_hardware()
    }

    /// Builds the station (the simulated one; `hardware` when the station file names
    /// hardware), opens the audit trail in `audit_dir` (or reopens the resumed one), and
    /// builds the controller.
    pub fn open(
        self,
        hardware: Option<Station>,
        audit_dir: &Path,
        identity: Identity,
        mut now: Box<dyn FnMut() -> AuditTime + Send>,
        pacing: Option<Pacing>,
    ) -> Result<Session, SessionError> {
        let (sim, station) = match hardware {
            Some(_) if !self.inject.is_empty() => return Err(SessionError::InjectOnHardware),
            Some(station) => (None, station),
            None => {
                let (sim, station) = sim_station::build_for_plan(
                    &self.station_file,
                    &self.library,
                    &self.plan,
                    self.params.seed,
                )?;
                let station = match pacing {
                    Some(Pacing { factor, real }) if factor.is_finite() && factor > 0.0 => {
                        let Station { arm, scale, clock, sources, planning_clock } = station;
                        let clock = Box::new(PacedClock::new(clock, real, factor));
                        Station { arm, scale, clock, sources, planning_clock }
                    }
                    _ => station,
                };
                for spec in &self.inject {
                    sim.sim.inject(*spec);
                }
                (Some(sim), station)
            }
        };
        let setup =
            ControllerSetup::new(self.params.seed).with_weights_dir(self.params.weights.clone());
        let controller = self.params.controller.build(&setup)?;
        let (writer, resume, resumed) = match &self.resume {
            None => {
                let run_id = crate::records::audit::suggest_run_id(now(), &self.plan.recipe_name);
                let start = self.run_start(run_id, &identity, controller.as_ref())?;
                let writer = AuditWriter::create(audit_dir, start, now())
                    .map_err(SessionError::CreateAudit)?;
                (writer, ResumePoint::default(), None)
            }
            Some(audit) => {
                let ctx = ResumeContext {
                    operator: identity.operator.clone(),
                    host: identity.host.clone(),
                    software_version: identity.software_version.clone(),
                };
                let (writer, state) = AuditWriter::reopen_for_resume(audit, ctx, now())
                    .map_err(|source| SessionError::Reopen { path: audit.clone(), source })?;
                if let Some(sim) = &sim {
                    sim.restore(&sim_state_path(audit)).map_err(SessionError::Restore)?;
                }
                // An aborted pour continues as an interrupted one does.
                let continued = state.interrupted.as_ref().or(state.aborted.as_ref());
                let interrupted = match continued {
                    Some(i) => {
                        let basis = i.attempt().ok_or(SessionError::NoAttempt(i.index))?;
                        Some(InterruptedPour {
                            index: i.index,
                            basis: PourBasis {
                                prior_dispensed_g: basis.prior_dispensed_g,
                                baseline_g: basis.scale_zero_g,
                            },
                        })
                    }
                    None => None,
                };
                let resume = ResumePoint {
                    finished: state.finished.iter().map(|s| s.index).collect(),
                    interrupted,
                };
                let resumed = state.interrupted.clone().or_else(|| state.aborted.clone());
                (writer, resume, resumed)
            }
        };
        let audit_path = writer.audit_path().to_path_buf();
        Ok(Session {
            plan: self.plan,
            station_file: self.station_file,
            params: self.params,
            station,
            recorder: AuditRecorder::new(writer, now),
            sim,
            sim_state: sim_state_path(&audit_path),
            audit_path,
            controller,
            resume,
            resumed,
        })
    }

    /// The audit trail's run start: the recipe's and every profile's hash, the parameters,
    /// the station, and the controller's provenance.
    fn run_start(
        &self,
        run_id: String,
        identity: &Identity,
        controller: &dyn Controller,
    ) -> Result<RunStart, SessionError> {
        let path = &self.plan.source_path;
        let recipe_bytes =
            quama_models::files::read_capped(path, crate::language::yaml::MAX_FILE_BYTES)?;
        let mut profiles: Vec<FileHash> = Vec::new();
        for m in self.library.materials() {
            let json = serde_json::to_vec(m).map_err(SessionError::Encode)?;
            profiles.push(FileHash::of_bytes(format!("material:{}", m.id), &json));
        }
        for c in self.library.containers() {
            let json = serde_json::to_vec(c).map_err(SessionError::Encode)?;
            profiles.push(FileHash::of_bytes(format!("container:{}", c.id), &json));
        }
        let station_hash = match &self.params.station {
            Some(path) => Some(
                FileHash::of_file(path)
                    .map_err(|source| SessionError::ReadAudit { path: path.clone(), source })?,
            ),
            None => None,
        };
        let provenance = controller.provenance();
        let station = &self.station_file;
        Ok(RunStart {
            run_id,
            recipe: FileHash::of_bytes(path.display().to_string(), &recipe_bytes),
            parameters: serde_json::to_value(&self.params).map_err(SessionError::Encode)?,
            station: StationInfo {
                description: if station.is_hardware() {
                    format!("{} (hardware)", station.station)
                } else {
                    format!("{} (simulated, seed {})", station.station, self.params.seed)
                },
                file: station_hash,
                resolution_g: Some(station.resolution_g()),
            },
            profiles,
            model_weights: provenance
                .weights
                .iter()
                .map(|w| FileHash { path: w.file.clone(), sha256: w.sha256.clone() })
                .collect(),
            controller: Some(ControllerInfo {
                name: provenance.name,
                version: provenance.version,
                parameters: provenance.parameters,
            }),
            software_version: identity.software_version.clone(),
            operator: identity.operator.clone(),
            host: identity.host.clone(),
        })
    }
}

/// An open run: station, controller and audit trail ready.
pub struct Session {
    pub plan: Plan,
    pub station_file: StationFile,
    pub params: RunParameters,
    station: Station,
    recorder: AuditRecorder,
    /// The simulated station whose state is persisted; none on hardware.
    sim: Option<SimHandle>,
    sim_state: PathBuf,
    audit_path: PathBuf,
    controller: Box<dyn Controller>,
    resume: ResumePoint,
    resumed: Option<InterruptedStep>,
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionEnd {
    pub report: RunReport,
    pub audit_path: PathBuf,
    /// The audit trail's chain head after its run_end record.
    pub audit_head_sha256: String,
}

impl Session {
    /// Times each pour tick's decision with `clock` (the binary's monotonic stopwatch): the
    /// trace then carries the planning time and late ticks are counted.
    pub fn set_planning_clock(
        &mut self,
        clock: std::sync::Arc<dyn crate::run::station::PlanningClock>,
    ) {
        self.station.planning_clock = Some(clock);
    }

    pub fn audit_path(&self) -> &Path {
        &self.audit_path
    }

    /// The step a resume continues, as the trail recorded it.
    pub fn resumed(&self) -> Option<&InterruptedStep> {
        self.resumed.as_ref()
    }

    /// Whether the station is simulated.
    pub fn simulated(&self) -> bool {
        self.sim.is_some()
    }

    /// Runs the plan to its end (or its first aborted step), `display` seeing every step
    /// and tick after the audit trail has, and closes the trail.
    pub async fn run(
        mut self,
        display: &mut dyn RunObserver,
        interrupt: &crate::run::stop::StopRequest,
    ) -> Result<SessionEnd, SessionError> {
        let mut observer = SessionObserver {
            recorder: &mut self.recorder,
            sim: self.sim.as_ref(),
            sim_state: &self.sim_state,
            display,
        };
        let report = run_plan(
            &self.plan,
            &mut self.station,
            self.controller.as_mut(),
            ExecutorConfig::default(),
            &self.resume,
            &mut observer,
            interrupt,
        )
        .await;
        observer.save_sim()?;
        let completed = report.steps.iter().filter(|s| !s.skipped && s.aborted().is_none()).count();
        let outcome =
            if report.stopped.is_some() { RunOutcome::Aborted } else { RunOutcome::Completed };
        let audit_head_sha256 = self
            .recorder
            .finish(RunEnd { outcome, steps_completed: completed })
            .map_err(SessionError::Close)?;
        Ok(SessionEnd { report, audit_path: self.audit_path, audit_head_sha256 })
    }
}

/// Where a run's simulator state is persisted: beside its audit trail.
pub fn sim_state_path(audit: &Path) -> PathBuf {
    let name = audit.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".audit.jsonl").unwrap_or(&name);
    audit.with_file_name(format!("{stem}.sim-state.json"))
}

/// The run's observers in their crash-safe order: station state, audit trail, display.
struct SessionObserver<'a> {
    recorder: &'a mut AuditRecorder,
    sim: Option<&'a SimHandle>,
    sim_state: &'a Path,
    display: &'a mut dyn RunObserver,
}

impl SessionObserver<'_> {
    fn save_sim(&self) -> Result<(), ObserverError> {
        match self.sim {
            Some(sim) => sim.save(self.sim_state).map_err(ObserverError::StationState),
            None => Ok(()),
        }
    }
}

impl RunObserver for SessionObserver<'_> {
    fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError> {
        self.recorder.step_started(step)?;
        self.save_sim()?;
        self.display.step_started(step)
    }

    fn tick(&mut self, index: usize, tick: &TickRecord) -> Result<(), ObserverError> {
        // State first: on a crash between the two, the audit's evidence is never ahead of
        // the station's.
        if matches!(tick.phase, Phase::Pour | Phase::Right | Phase::Settle) {
            self.save_sim()?;
        }
        self.recorder.tick(index, tick)?;
        self.display.tick(index, tick)
    }

    fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError> {
        self.recorder.step_finished(step)?;
        self.save_sim()?;
        self.display.step_finished(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::audit::{recover, RecordBody};

    fn params() -> RunParameters {
        RunParameters {
            recipe: Path::new(env!("CARGO_MANIFEST_DIR")).join("../recipes/soy-glaze.yaml"),
            station: None,
            profiles: None,
            set: Vec::new(),
            seed: 4,
            controller: ControllerSpec::Pd,
            weights: None,
        }
    }

    fn identity() -> Identity {
        Identity { operator: "ada".into(), host: "lab".into(), software_version: "test".into() }
    }

    fn clock() -> Box<dyn FnMut() -> AuditTime + Send> {
        Box::new(|| AuditTime::from_unix_ms(1_797_134_297_000))
    }

    /// The display's view: how many audit records existed when it saw each step end.
    struct Display {
        audit: PathBuf,
        records_at_step_end: Vec<usize>,
    }

    impl RunObserver for Display {
        fn step_started(&mut self, _step: &StepStarted) -> Result<(), ObserverError> {
            Ok(())
        }
        fn tick(&mut self, _index: usize, _tick: &TickRecord) -> Result<(), ObserverError> {
            Ok(())
        }
        fn step_finished(&mut self, _step: &StepReport) -> Result<(), ObserverError> {
            let log = AuditLog::read(&self.audit)?;
            self.records_at_step_end.push(log.records.len());
            Ok(())
        }
    }

    #[tokio::test]
    async fn a_session_records_its_start_runs_the_plan_and_closes_the_trail() {
        let dir = tempfile::tempdir().unwrap();
        let prepared = prepare(SessionRequest::New(params())).unwrap();
        assert!(!prepared.is_hardware());
        let session = prepared.open(None, dir.path(), identity(), clock(), None).unwrap();
        let audit = session.audit_path().to_path_buf();
        let mut display = Display { audit: audit.clone(), records_at_step_end: Vec::new() };
        let end = session.run(&mut display, &crate::run::stop::StopRequest::new()).await.unwrap();
        // Every step ran to its end (PD's accuracy is judged by eval, not here).
        assert!(end.report.stopped.is_none(), "{:?}", end.report);
        assert!(end.report.steps.iter().all(|s| !s.skipped), "{:?}", end.report);
        // Each step's end was in the trail before the display heard of it.
        assert_eq!(display.records_at_step_end.len(), end.report.steps.len());
        assert!(display.records_at_step_end.windows(2).all(|w| w[1] > w[0]));
        assert!(sim_state_path(&audit).exists(), "the simulator's state is persisted");

        let state = recover(&audit).unwrap();
        assert!(state.closed);
        assert_eq!(state.run.parameters["controller"], "pd");
        assert_eq!(state.run.operator, "ada");
        let controller = state.run.controller.as_ref().unwrap();
        assert_eq!(
            (controller.name.as_str(), controller.version.as_str()),
            ("pd", env!("CARGO_PKG_VERSION"))
        );
        let log = AuditLog::read(&audit).unwrap();
        assert!(matches!(log.records.last().map(|(_, r)| &r.body), Some(RecordBody::RunEnd(_))));

        // A closed run has nothing to resume.
        let resumed = prepare(SessionRequest::Resume { audit: audit.clone() }).unwrap();
        assert_eq!(resumed.params, params(), "the resume reads the run's parameters back");
        let refused = resumed.open(None, dir.path(), identity(), clock(), None);
        assert!(
            matches!(
                refused,
                Err(SessionError::Reopen { source: AuditError::AlreadyClosed { .. }, .. })
            ),
            "{:?}",
            refused.err()
        );
    }

    #[test]
    fn a_bad_override_is_refused_with_what_was_given() {
        let bad = RunParameters { set: vec!["servings".into()], ..params() };
        assert!(
            matches!(prepare(SessionRequest::New(bad)), Err(SessionError::BadOverride(kv)) if kv == "servings")
        );
    }
}
