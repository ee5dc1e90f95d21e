//! `quama-dose run RECIPE`: pours a recipe on a station, with a live line or progress bar
//! per step, a table (or JSON) at the end, and the audit trail in `--audit-dir`.
//!
//! Exit status: 0 when every step is within tolerance, 1 when a step is out of tolerance or
//! the run was aborted, 2 for usage or I/O errors (bad recipe: 1, with its diagnostics).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use quama_engine::language::plan::FillOrigin;
use quama_engine::records::audit::{
    AuditLog, AuditWriter, ControllerInfo, FileHash, RecordBody, ResumeContext, RunEnd, RunOutcome,
    RunStart, StationInfo,
};
use quama_engine::records::run_audit::AuditRecorder;
use quama_engine::run::control::pd::PdController;
use quama_engine::run::control::{Controller, Provenance};
use quama_engine::run::executor::{ExecutorConfig, ObserverError, Phase, TickRecord};
use quama_engine::run::run_loop::{
    run_plan, InterruptedPour, ResumePoint, RunObserver, RunReport, StepReport, StepStarted,
};
use quama_engine::run::sim_station::{self, SimHandle};
use quama_engine::{load_plan, Plan, ProfileLibrary, StationFile};

use super::audit::context;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recipe to pour (omit with --resume).
    #[arg(required_unless_present = "resume")]
    recipe: Option<PathBuf>,
    /// Station file; without it the built-in simulated station runs.
    #[arg(long)]
    station: Option<PathBuf>,
    /// The controller that pours.
    #[arg(long, value_enum, default_value_t = ControllerKind::Pd)]
    controller: ControllerKind,
    /// Override a recipe parameter: `--set servings=4` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// A directory of extra material and container profiles.
    #[arg(long)]
    profiles: Option<PathBuf>,
    /// Seed of the simulated station.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Pace the simulated station at this multiple of real time (default: as fast as the
    /// physics runs), e.g. 1 to watch a pour as it would happen.
    #[arg(long, value_name = "FACTOR")]
    sim_speed: Option<f64>,
    /// Where audit trails go.
    #[arg(long, env = "QUAMA_AUDIT_DIR", default_value = "audit")]
    audit_dir: PathBuf,
    /// Who runs it (default: the login name).
    #[arg(long)]
    operator: Option<String>,
    /// Continue an interrupted run from its audit trail: finished steps are not repeated and
    /// an interrupted pour pours only its remainder.
    #[arg(long, value_name = "AUDIT", conflicts_with_all = ["recipe", "station", "set", "seed"])]
    resume: Option<PathBuf>,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value_t = Format::Human)]
    format: Format,
    /// No live progress.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ControllerKind {
    /// The paper's PD baseline: tilt only, stops when the reading reaches the target.
    Pd,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    Human,
    Json,
}

/// What `run` records as its parameters, and reads back on `--resume`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct RunParameters {
    recipe: PathBuf,
    station: Option<PathBuf>,
    profiles: Option<PathBuf>,
    set: Vec<String>,
    seed: u64,
    controller: String,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(run_async(args))
}

async fn run_async(args: Args) -> anyhow::Result<ExitCode> {
    let resume_log = match &args.resume {
        Some(audit) => Some(
            AuditLog::read(audit).with_context(|| format!("cannot read {}", audit.display()))?,
        ),
        None => None,
    };
    let (params, resume_from) = match (&args.resume, &resume_log) {
        (Some(audit), Some(log)) => (parameters_of(log)?, Some(audit.clone())),
        _ => (
            RunParameters {
                recipe: args.recipe.clone().context("a recipe is required")?,
                station: args.station.clone(),
                profiles: args.profiles.clone(),
                set: args.set.clone(),
                seed: args.seed,
                controller: "pd".into(),
            },
            None,
        ),
    };
    let overrides = parse_overrides(&params.set)?;
    let mut library = ProfileLibrary::builtin().map_err(|d| anyhow::anyhow!("{d:?}"))?;
    if let Some(dir) = &params.profiles {
        library = match library.with_dir(dir) {
            Ok(l) => l,
            Err(d) => return Ok(print_diagnostics(&d)),
        };
    }
    let (station_file, library) = match &params.station {
        Some(path) => match StationFile::load_with_library(path, library) {
            Ok(pair) => pair,
            Err(d) => return Ok(print_diagnostics(&d)),
        },
        None => (StationFile::builtin_default().map_err(|d| anyhow::anyhow!("{d:?}"))?, library),
    };
    let plan = match load_plan(&params.recipe, &overrides, &library, &station_file) {
        Ok(plan) => plan,
        Err(d) => return Ok(print_diagnostics(&d)),
    };
    let hardware = station_file.is_hardware();
    let (sim, mut station) = if hardware {
        let connecting = crate::station::connect(&station_file);
        let station = tokio::time::timeout(crate::station::CONNECT_TIMEOUT, connecting)
            .await
            .map_err(|_| {
                anyhow::anyhow!(
                    "station '{}': no connection within {} s",
                    station_file.station,
                    crate::station::CONNECT_TIMEOUT.as_secs()
                )
            })?
            .with_context(|| format!("connecting to station '{}'", station_file.station))?;
        (None, station)
    } else {
        // The recipe did not say what these hold: say what the simulator filled them with.
        if args.format == Format::Human {
            for source in plan.sources.iter().filter(|s| s.origin == FillOrigin::Default) {
                eprintln!("{}", source.describe());
            }
        }
        match sim_station::build_for_plan(&station_file, &library, &plan, params.seed) {
            Ok((sim, station)) => (Some(sim), station),
            Err(e) => bail!("{e}"),
        }
    };

    let mut controller = make_controller(&params.controller)?;
    // The audit trail, new or reopened.
    let (writer, resume, sim_state) = match &resume_from {
        None => {
            let run_id =
                quama_engine::records::audit::suggest_run_id(context::now(), &plan.recipe_name);
            let provenance = controller.provenance();
            let start =
                run_start(&run_id, &plan, &params, &station_file, &library, &args, provenance)?;
            let writer = AuditWriter::create(&args.audit_dir, start, context::now())
                .context("cannot create the audit trail")?;
            let sim_state = sim_state_path(writer.audit_path());
            (writer, ResumePoint::default(), sim_state)
        }
        Some(audit) => {
            let log = resume_log.as_ref().context("the audit trail was not read")?;
            if plan.content_sha256 != recorded_recipe_hash(log)? {
                bail!(
                    "{} changed since the run started (its SHA-256 differs from the audit \
                     trail's): refusing to resume a different recipe",
                    params.recipe.display()
                );
            }
            let ctx = ResumeContext {
                operator: context::operator(args.operator.as_deref()),
                host: context::host(),
                software_version: env!("CARGO_PKG_VERSION").into(),
            };
            let (writer, state) = AuditWriter::reopen_for_resume(audit, ctx, context::now())
                .with_context(|| format!("cannot resume from {}", audit.display()))?;
            let sim_state = sim_state_path(audit);
            if let Some(sim) = &sim {
                sim.restore(&sim_state)
                    .map_err(|e| anyhow::anyhow!("restoring the station: {e}"))?;
            }
            let interrupted = match &state.interrupted {
                Some(i) => Some(interrupted_pour(log, i.index)?),
                None => None,
            };
            let resume = ResumePoint {
                finished: state.finished.iter().map(|s| s.index).collect(),
                interrupted,
            };
            if let Some(i) = &state.interrupted {
                eprintln!(
                    "resuming {}: step {} had dispensed {:.2} g of {:.2} g; pouring only the \
                     remainder",
                    audit.display(),
                    i.index + 1,
                    i.dispensed_g,
                    i.target_g
                );
            }
            (writer, resume, sim_state)
        }
    };
    let audit_path = writer.audit_path().to_path_buf();
    let recorder = AuditRecorder::new(writer, Box::new(context::now));

    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                flag.store(true, Ordering::SeqCst);
            }
        });
    }
    let live = !args.quiet && args.format == Format::Human;
    let mut observer = CliObserver {
        recorder,
        sim,
        sim_state: sim_state.clone(),
        display: Display::new(live, plan.steps.len()),
        // Hardware keeps its own (real) time: pacing applies to the simulator only.
        pace: args.sim_speed.filter(|f| !hardware && f.is_finite() && *f > 0.0).map(|factor| {
            Pace { factor, wall_start: std::time::Instant::now(), station_start_s: None }
        }),
    };
    let config = ExecutorConfig::default();
    let report = run_plan(
        &plan,
        &mut station,
        controller.as_mut(),
        config,
        &resume,
        &mut observer,
        &interrupt,
    )
    .await;
    observer.save_sim()?;
    let completed = report.steps.iter().filter(|s| !s.skipped && s.aborted().is_none()).count();
    let outcome =
        if report.stopped.is_some() { RunOutcome::Aborted } else { RunOutcome::Completed };
    let head = observer
        .recorder
        .finish(RunEnd { outcome, steps_completed: completed })
        .map_err(|e| anyhow::anyhow!("audit trail: {e}"))?;
    observer.display.finish();

    match args.format {
        Format::Json => {
            let out = serde_json::json!({
                "recipe": plan.recipe_name,
                "recipe_path": plan.source_path,
                "station": station_file.station,
                "simulated": !hardware,
                "audit": audit_path,
                "audit_head_sha256": head,
                "all_within_tolerance": report.all_within_tolerance(),
                "report": report,
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
        }
        Format::Human => {
            print!("{}", summary_table(&report));
            if let Some(reason) = &report.stopped {
                println!("run stopped: {reason}");
            }
            println!("audit: {} (head {})", audit_path.display(), &head[..16.min(head.len())]);
        }
    }
    Ok(if report.all_within_tolerance() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn make_controller(name: &str) -> anyhow::Result<Box<dyn Controller>> {
    match name {
        "pd" => Ok(Box::new(PdController::default())),
        other => bail!("unknown controller '{other}' in the audit trail"),
    }
}

fn parse_overrides(set: &[String]) -> anyhow::Result<Vec<(String, String)>> {
    set.iter()
        .map(|kv| match kv.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.to_string())),
            _ => bail!("--set takes NAME=VALUE, found '{kv}'"),
        })
        .collect()
}

fn print_diagnostics(d: &quama_engine::Diagnostics) -> ExitCode {
    for diagnostic in d.iter() {
        eprintln!("{}", diagnostic.render_human());
    }
    ExitCode::from(1)
}

fn sim_state_path(audit: &Path) -> PathBuf {
    let name = audit.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".audit.jsonl").unwrap_or(&name);
    audit.with_file_name(format!("{stem}.sim-state.json"))
}

fn run_start(
    run_id: &str,
    plan: &Plan,
    params: &RunParameters,
    station: &StationFile,
    library: &ProfileLibrary,
    args: &Args,
    controller: Provenance,
) -> anyhow::Result<RunStart> {
    let recipe_bytes = std::fs::read(&plan.source_path)
        .with_context(|| format!("cannot read {}", plan.source_path.display()))?;
    let mut profiles: Vec<FileHash> = Vec::new();
    for m in library.materials() {
        profiles.push(FileHash::of_bytes(
            format!("material:{}", m.id),
            serde_json::to_vec(m)?.as_slice(),
        ));
    }
    for c in library.containers() {
        profiles.push(FileHash::of_bytes(
            format!("container:{}", c.id),
            serde_json::to_vec(c)?.as_slice(),
        ));
    }
    let station_hash = match &params.station {
        Some(path) => Some(FileHash::of_file(path)?),
        None => None,
    };
    Ok(RunStart {
        run_id: run_id.to_string(),
        recipe: FileHash::of_bytes(plan.source_path.display().to_string(), &recipe_bytes),
        parameters: serde_json::to_value(params)?,
        station: StationInfo {
            description: if station.is_hardware() {
                format!("{} (hardware)", station.station)
            } else {
                format!("{} (simulated, seed {})", station.station, params.seed)
            },
            file: station_hash,
        },
        profiles,
        model_weights: controller
            .weights
            .iter()
            .map(|w| FileHash { path: w.file.clone(), sha256: w.sha256.clone() })
            .collect(),
        controller: Some(ControllerInfo {
            name: controller.name,
            version: controller.version,
            parameters: controller.parameters,
        }),
        software_version: env!("CARGO_PKG_VERSION").into(),
        operator: context::operator(args.operator.as_deref()),
        host: context::host(),
    })
}

fn parameters_of(log: &AuditLog) -> anyhow::Result<RunParameters> {
    let start = log.run_start().context("the audit trail has no run_start record")?;
    serde_json::from_value(start.parameters.clone())
        .context("the audit trail's run parameters are not those of `quama-dose run`")
}

/// How the interrupted attempt of step `index` counted its mass: its latest step_start.
fn interrupted_pour(log: &AuditLog, index: usize) -> anyhow::Result<InterruptedPour> {
    log.records
        .iter()
        .rev()
        .find_map(|(_, r)| match &r.body {
            RecordBody::StepStart(s) if s.index == index => Some(InterruptedPour {
                index,
                prior_dispensed_g: s.prior_dispensed_g,
                baseline_g: s.scale_zero_g,
            }),
            _ => None,
        })
        .with_context(|| format!("no step_start for the interrupted step {index}"))
}

fn recorded_recipe_hash(log: &AuditLog) -> anyhow::Result<String> {
    let start = log.run_start().context("the audit trail has no run_start record")?;
    Ok(start.recipe.sha256.clone())
}

/// The run's observers: audit trail, persisted simulator state, and the terminal.
struct CliObserver {
    recorder: AuditRecorder,
    /// The simulated station whose state is persisted; none on hardware.
    sim: Option<SimHandle>,
    sim_state: PathBuf,
    display: Display,
    pace: Option<Pace>,
}

/// Holds the simulated station back to a multiple of real time (the binary may read the
/// wall clock; the engine and the simulator never do).
struct Pace {
    factor: f64,
    wall_start: std::time::Instant,
    station_start_s: Option<f64>,
}

impl Pace {
    fn wait_for(&mut self, station_s: f64) {
        let start_s = *self.station_start_s.get_or_insert(station_s);
        let due =
            std::time::Duration::from_secs_f64(((station_s - start_s) / self.factor).max(0.0));
        if let Some(left) = due.checked_sub(self.wall_start.elapsed()) {
            std::thread::sleep(left);
        }
    }
}

impl CliObserver {
    fn save_sim(&self) -> Result<(), ObserverError> {
        match &self.sim {
            Some(sim) => sim.save(&self.sim_state).map_err(ObserverError::StationState),
            None => Ok(()),
        }
    }
}

impl RunObserver for CliObserver {
    fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError> {
        self.recorder.step_started(step)?;
        self.save_sim()?;
        self.display.step_started(step);
        Ok(())
    }

    fn tick(&mut self, index: usize, tick: &TickRecord) -> Result<(), ObserverError> {
        // State first: on a crash between the two, the audit's evidence is never ahead of
        // the station's.
        if matches!(tick.phase, Phase::Pour | Phase::Right | Phase::Settle) {
            self.save_sim()?;
        }
        self.recorder.tick(index, tick)?;
        self.display.tick(tick);
        if let Some(pace) = &mut self.pace {
            pace.wait_for(tick.time_s);
        }
        Ok(())
    }

    fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError> {
        self.recorder.step_finished(step)?;
        self.save_sim()?;
        self.display.step_finished(step);
        Ok(())
    }
}

/// Live output: a progress bar per pour on a terminal, plain lines otherwise.
struct Display {
    live: bool,
    terminal: bool,
    total: usize,
    bar: Option<ProgressBar>,
    target_g: f64,
}

impl Display {
    fn new(live: bool, total: usize) -> Self {
        Display { live, terminal: std::io::stderr().is_terminal(), total, bar: None, target_g: 0.0 }
    }

    fn step_started(&mut self, step: &StepStarted) {
        if !self.live {
            return;
        }
        let head = format!("[{}/{}] {}", step.index + 1, self.total, step.label);
        self.target_g = step.target_g;
        if self.terminal && step.kind == "pour" {
            let bar = ProgressBar::new((step.target_g * 100.0).round() as u64);
            bar.set_style(
                ProgressStyle::with_template("{prefix} [{bar:30}] {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            bar.set_prefix(head);
            self.bar = Some(bar);
        } else {
            eprintln!("{head} ...");
        }
    }

    fn tick(&mut self, tick: &TickRecord) {
        if let Some(bar) = &self.bar {
            bar.set_position((tick.quantity_g.max(0.0) * 100.0).round() as u64);
            bar.set_message(format!(
                "{:.2} / {:.2} g, tilt {:.1} deg, {:?}",
                tick.quantity_g, self.target_g, tick.pose.roll_deg, tick.phase
            ));
        }
    }

    fn step_finished(&mut self, step: &StepReport) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if self.live {
            eprintln!("[{}/{}] {}: {}", step.index + 1, self.total, step.label, step_result(step));
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

fn step_result(step: &StepReport) -> String {
    match &step.pour {
        None => format!("done in {:.1} s", step.duration_s),
        Some(p) => {
            let verdict = match &p.outcome {
                quama_engine::run::executor::StepOutcome::WithinTolerance => {
                    "within tolerance".into()
                }
                quama_engine::run::executor::StepOutcome::OutOfTolerance => {
                    "OUT OF TOLERANCE".to_string()
                }
                quama_engine::run::executor::StepOutcome::Aborted { reason } => {
                    format!("ABORTED ({reason})")
                }
            };
            format!(
                "{:.2} g ({:+.2} g), {verdict}, {:.1} s",
                p.final_g, p.signed_error_g, step.duration_s
            )
        }
    }
}

/// The per-step table printed at the end.
fn summary_table(report: &RunReport) -> String {
    let mut out = format!("\n{} (controller {})\n", report.recipe, report.controller);
    out.push_str(&format!(
        "{:>3}  {:<34} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}  {}\n",
        "#", "step", "target g", "final g", "error g", "over g", "under g", "time s", "outcome"
    ));
    for s in &report.steps {
        let (target, fin, err, over, under, outcome) = match &s.pour {
            Some(p) => (
                format!("{:.2}", p.target_g),
                format!("{:.2}", p.final_g),
                format!("{:+.2}", p.signed_error_g),
                format!("{:.2}", p.overshoot_g),
                format!("{:.2}", p.undershoot_g),
                match &p.outcome {
                    quama_engine::run::executor::StepOutcome::WithinTolerance => "ok".to_string(),
                    quama_engine::run::executor::StepOutcome::OutOfTolerance => {
                        "out of tolerance".to_string()
                    }
                    quama_engine::run::executor::StepOutcome::Aborted { .. } => {
                        "aborted".to_string()
                    }
                },
            ),
            None => {
                let status = if s.skipped { "done before resume" } else { "ok" };
                empty_cells(status)
            }
        };
        out.push_str(&format!(
            "{:>3}  {:<34} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8.1}  {}\n",
            s.index + 1,
            s.label,
            target,
            fin,
            err,
            over,
            under,
            s.duration_s,
            outcome
        ));
    }
    out
}

/// Empty cells and a status, for steps that pour nothing.
fn empty_cells(status: &str) -> (String, String, String, String, String, String) {
    let dash = || "-".to_string();
    (dash(), dash(), dash(), dash(), dash(), status.to_string())
}
