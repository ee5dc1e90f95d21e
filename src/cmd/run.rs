//! `quama-dose run RECIPE`: pours a recipe on a station, with a live line or progress bar
//! per step, a table (or JSON) at the end, and the audit trail in `--audit-dir`.
//!
//! Exit status ([`EXIT_STATUSES`], also in `--help` and the README): 0 every step within
//! tolerance, 1 a step out of tolerance, 2 a usage or input error, 3 a step aborted by a
//! fault or safety trip, 130 interrupted (SIGINT), 143 stopped by SIGTERM, 129 by SIGHUP.
//!
//! Signals: a thread of its own listens for SIGINT, SIGTERM and SIGHUP and sets the engine's
//! [`StopRequest`], which the executor reads at every tick of every phase (the simulated
//! station's clock never yields to the async runtime, so a stop cannot be a task that
//! waits for its turn). The running pour is righted and recorded as aborted; a second
//! SIGINT skips the settle wait after righting.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use quama_engine::language::plan::FillOrigin;
use quama_engine::run::control::ControllerSpec;
use quama_engine::run::executor::{ObserverError, PourOutcome, PourResult, TickRecord};
use quama_engine::run::run_loop::{RunObserver, RunReport, StepKind, StepReport, StepStarted};
use quama_engine::run::session::{
    self, Identity, Pacing, RunParameters, SessionError, SessionRequest,
};
use quama_engine::run::stop::{StopRequest, StopSignal};
use quama_engine::StationFile;
use quama_sim::FaultSpec;
use quama_station::WallClock;

use super::audit::context;

/// `run`'s exit statuses, for `--help`.
pub const EXIT_STATUSES: &str = "Exit status:
  0    every step within tolerance
  1    a step out of tolerance
  2    usage or input error (missing or bad recipe or station file, bad --set), or the
       station could not be opened
  3    a step aborted by a fault or a safety trip (the container was righted first)
  129  stopped by SIGHUP (the container was righted and the abort recorded)
  130  interrupted (SIGINT, Ctrl-C; a second Ctrl-C skips the settle wait)
  143  stopped by SIGTERM (systemd, docker stop)
       a stopped or aborted run continues with --resume AUDIT";

#[derive(Debug, clap::Args)]
#[command(after_help = EXIT_STATUSES)]
pub struct Args {
    /// The recipe to pour (omit with --resume).
    #[arg(required_unless_present = "resume")]
    recipe: Option<PathBuf>,
    /// Station file; without it the built-in simulated station runs.
    #[arg(long)]
    station: Option<PathBuf>,
    /// The controller that pours.
    #[arg(long, default_value = "quama", value_parser = controller_names())]
    controller: String,
    /// The learned controllers' weights folder (default: the repository's models/weights).
    #[arg(long, value_name = "DIR")]
    weights: Option<PathBuf>,
    /// Override a recipe parameter: `--set servings=4` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// A directory of extra material and container profiles.
    #[arg(long)]
    profiles: Option<PathBuf>,
    /// Seed of the simulated station (0 to 2^53 - 1, so that it survives JSON).
    #[arg(long, default_value_t = 0, value_parser = super::numbers::seed)]
    seed: u64,
    /// Pace the simulated station at this multiple of real time (default: as fast as the
    /// physics runs), e.g. 1 to watch a pour as it would happen; 0.01 to 1000.
    #[arg(long, value_name = "FACTOR", value_parser = parse_sim_speed)]
    sim_speed: Option<f64>,
    /// Inject a fault into the built-in simulated station: FAULT[=VALUE]@WHEN, e.g.
    /// freeze@3s, spike=500@pour, error=31@5g, stall@righting (repeatable). Faults:
    /// freeze, dropout, spike, drift, negative, overload (balance); error, stall,
    /// disconnect, pose (arm). WHEN: seconds after the first tilt (3s), grams landed (5g),
    /// or a phase (pour, righting, settle).
    #[arg(long, value_name = "FAULT@WHEN", value_parser = parse_fault, conflicts_with = "resume")]
    inject: Vec<FaultSpec>,
    /// On hardware, move the arm without asking first (unattended use).
    #[arg(long)]
    yes: bool,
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

/// `--sim-speed` range: slower than a hundredth of real time or faster than a thousand
/// times it is no pacing (and 1e-300 overflowed the pacing clock).
const SIM_SPEED_RANGE: std::ops::RangeInclusive<f64> = 0.01..=1000.0;

fn parse_sim_speed(s: &str) -> Result<f64, String> {
    let factor: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !factor.is_finite() || !SIM_SPEED_RANGE.contains(&factor) {
        return Err(format!(
            "{s} is outside {} to {} (1 is real time; leave --sim-speed out to run as fast \
             as the physics allows)",
            SIM_SPEED_RANGE.start(),
            SIM_SPEED_RANGE.end()
        ));
    }
    Ok(factor)
}

fn parse_fault(s: &str) -> Result<FaultSpec, String> {
    let spec = s.parse::<FaultSpec>().map_err(|e| e.to_string())?;
    if spec.kind.is_wire_only() {
        return Err(format!(
            "'{s}' is a wire fault: give it to `sim-balance --inject` or `sim-xarm --inject`"
        ));
    }
    Ok(spec)
}

/// `--controller`'s values: the engine's registry, with each one's help.
pub(crate) fn controller_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(
        ControllerSpec::ALL
            .iter()
            .map(|c| clap::builder::PossibleValue::new(c.name()).help(c.help())),
    )
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    Human,
    Json,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // One worker thread besides this one, so that the Ctrl-C listener runs even while the
    // run loop is busy: without it, SIGINT killed the process mid-pour instead of stopping
    // the pour and exiting 130.
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    runtime.block_on(run_async(args))
}

async fn run_async(args: Args) -> anyhow::Result<ExitCode> {
    let request = match &args.resume {
        Some(audit) => SessionRequest::Resume { audit: audit.clone() },
        None => SessionRequest::New(RunParameters {
            recipe: args.recipe.clone().context("a recipe is required")?,
            station: args.station.clone(),
            profiles: args.profiles.clone(),
            set: args.set.clone(),
            seed: args.seed,
            controller: args.controller.parse()?,
            weights: args.weights.clone(),
        }),
    };
    let mut prepared = match session::prepare(request) {
        Ok(prepared) => prepared,
        Err(SessionError::Invalid(d)) => return Ok(print_diagnostics(&d)),
        Err(e) => return Err(e.into()),
    };
    if !args.inject.is_empty() && prepared.is_hardware() {
        return Err(SessionError::InjectOnHardware.into());
    }
    prepared.inject = args.inject.clone();
    // Signals from here on: before anything can move.
    let stop = Arc::new(StopRequest::new());
    listen_for_signals(stop.clone())?;
    // The recipe did not say what these hold: say what the simulator filled them with.
    if !prepared.is_hardware() && args.format == Format::Human {
        for source in prepared.plan.sources.iter().filter(|s| s.origin == FillOrigin::Default) {
            eprintln!("{}", source.describe());
        }
    }
    let hardware = if prepared.is_hardware() {
        let file = &prepared.station_file;
        confirm_first_motion(file, &prepared.plan, args.yes)?;
        let connecting = crate::station::connect(file);
        let station = tokio::time::timeout(crate::station::CONNECT_TIMEOUT, connecting)
            .await
            .map_err(|_| {
                anyhow::anyhow!(
                    "station '{}': no connection within {} s",
                    file.station,
                    crate::station::CONNECT_TIMEOUT.as_secs()
                )
            })?
            .with_context(|| format!("connecting to station '{}'", file.station))?;
        Some(station)
    } else {
        None
    };
    let identity = Identity {
        operator: context::operator(args.operator.as_deref()),
        host: context::host(),
        software_version: env!("CARGO_PKG_VERSION").into(),
    };
    // Hardware keeps its own (real) time: the engine paces the simulator only.
    let pacing = args
        .sim_speed
        .filter(|f| f.is_finite() && *f > 0.0)
        .map(|factor| Pacing { factor, real: Box::new(WallClock::new()) });
    let mut session =
        prepared.open(hardware, &args.audit_dir, identity, Box::new(context::now), pacing)?;
    session.set_planning_clock(crate::planning_clock());
    if let (Some(audit), Some(i)) = (&args.resume, session.resumed()) {
        eprintln!(
            "resuming {}: step {} had dispensed {:.2} g of {:.2} g; pouring only the remainder",
            audit.display(),
            i.index + 1,
            i.dispensed_g,
            i.target_g()
        );
    }

    let live = !args.quiet && args.format == Format::Human;
    let mut display = Display::new(live, session.plan.steps.len());
    let (recipe, recipe_path) =
        (session.plan.recipe_name.clone(), session.plan.source_path.clone());
    let station_name = session.station_file.station.clone();
    let simulated = session.simulated();
    let end = session.run(&mut display, &stop).await?;
    display.finish();
    let (report, head) = (&end.report, &end.audit_head_sha256);

    match args.format {
        Format::Json => {
            let out = serde_json::json!({
                "recipe": recipe,
                "recipe_path": recipe_path,
                "station": station_name,
                "simulated": simulated,
                "controller": report.controller,
                "audit": end.audit_path,
                "audit_head_sha256": head,
                "all_within_tolerance": report.all_within_tolerance(),
                "report": report,
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
        }
        Format::Human => {
            print!("{}", summary_table(report));
            if let Some(reason) = &report.stopped {
                println!("run stopped: {reason}");
            }
            if report
                .steps
                .iter()
                .filter_map(|step| step.pour.as_ref())
                .any(|p| left_tilted(p).is_some())
            {
                println!(
                    "WARNING: the container may still be tilted: right it by hand and clear the \
                     arm before resuming"
                );
            }
            println!("audit: {} (head {})", end.audit_path.display(), &head[..16.min(head.len())]);
        }
    }
    Ok(exit_status(report, stop.signal()))
}

/// The exit status of a finished run (see [`EXIT_STATUSES`]).
fn exit_status(report: &RunReport, signal: Option<StopSignal>) -> ExitCode {
    let aborted = report.stopped.is_some() || report.steps.iter().any(|s| s.aborted().is_some());
    ExitCode::from(match signal {
        Some(signal) => signal.exit_status(),
        None if aborted => 3,
        None if report.all_within_tolerance() => 0,
        None => 1,
    })
}

/// Listens for SIGINT, SIGTERM and SIGHUP on a thread of its own (with its own runtime, so
/// that it is polled whatever the run loop does) and records each in `stop`. Once
/// listening, none of them kills the process: the run loop rights the container first.
fn listen_for_signals(stop: Arc<StopRequest>) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let (ready, installed) = std::sync::mpsc::channel::<std::io::Result<()>>();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                Ok(runtime) => runtime,
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            runtime.block_on(async move {
                let handlers = (|| {
                    Ok::<_, std::io::Error>((
                        signal(SignalKind::interrupt())?,
                        signal(SignalKind::terminate())?,
                        signal(SignalKind::hangup())?,
                    ))
                })();
                let (mut int, mut term, mut hup) = match handlers {
                    Ok(h) => {
                        let _ = ready.send(Ok(()));
                        h
                    }
                    Err(e) => {
                        let _ = ready.send(Err(e));
                        return;
                    }
                };
                loop {
                    let signal = tokio::select! {
                        Some(()) = int.recv() => StopSignal::Interrupt,
                        Some(()) = term.recv() => StopSignal::Terminate,
                        Some(()) = hup.recv() => StopSignal::Hangup,
                        else => return,
                    };
                    eprintln!(
                        "{}: stopping: righting the container and recording the abort{}",
                        signal.name(),
                        if stop.signal().is_some() { " (not waiting for the balance)" } else { "" }
                    );
                    stop.request(signal);
                }
            })
        })
        .context("starting the signal listener")?;
    // Wait until the handlers are in: no signal may slip through once the run starts.
    installed
        .recv()
        .context("the signal listener stopped")?
        .context("installing the signal handlers")?;
    Ok(())
}

/// Before a hardware arm first moves: names the arm's address and its first motion and
/// asks; `--yes` answers for an unattended run, and without a terminal to ask on the run
/// refuses.
fn confirm_first_motion(
    file: &StationFile,
    plan: &quama_engine::language::plan::Plan,
    yes: bool,
) -> anyhow::Result<()> {
    use std::io::{BufRead, Write};
    let address = match &file.arm {
        quama_engine::language::station_file::ArmConfig::Xarm(x) => x.address.clone(),
        #[allow(unreachable_patterns)]
        _ => return Ok(()),
    };
    let first = plan.steps.iter().find_map(|s| match s {
        quama_engine::language::plan::PlanStep::Pour(p) => Some(p),
        _ => None,
    });
    let Some(first) = first else { return Ok(()) };
    let p = first.vessel.pose;
    let motion = format!(
        "upright to the pour pose above the vessel at x {:.0} y {:.0} z {:.0} mm, holding \
         container {}",
        p.x_mm, p.y_mm, p.z_mm, first.source_slot
    );
    if yes {
        eprintln!("--yes: moving the xArm at {address}: first {motion}");
        return Ok(());
    }
    if !std::io::stdin().is_terminal() {
        anyhow::bail!(
            "refusing to move the xArm at {address} without a confirmation: there is no \
             terminal to ask on; pass --yes for an unattended run"
        );
    }
    eprint!("The xArm at {address} will move: first {motion}.\nClear the workspace and type 'yes' to start: ");
    std::io::stderr().flush()?;
    let mut answer = String::new();
    std::io::stdin().lock().read_line(&mut answer)?;
    if answer.trim().eq_ignore_ascii_case("yes") {
        Ok(())
    } else {
        anyhow::bail!("not confirmed: nothing moved")
    }
}

fn print_diagnostics(d: &quama_engine::Diagnostics) -> ExitCode {
    for diagnostic in d.iter() {
        eprintln!("{}", diagnostic.render_human());
    }
    // An input error, as `validate` gives a file it cannot read.
    ExitCode::from(2)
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

    fn show_step_started(&mut self, step: &StepStarted) {
        if !self.live {
            return;
        }
        let head = format!("[{}/{}] {}", step.index + 1, self.total, step.label);
        self.target_g = step.target_g;
        if self.terminal && step.kind == StepKind::Pour {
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

    fn show_tick(&mut self, tick: &TickRecord) {
        if let Some(bar) = &self.bar {
            bar.set_position((tick.quantity_g.max(0.0) * 100.0).round() as u64);
            bar.set_message(format!(
                "{:.2} / {:.2} g, tilt {:.1} deg, {:?}",
                tick.quantity_g, self.target_g, tick.pose.roll_deg, tick.phase
            ));
        }
    }

    fn show_step_finished(&mut self, step: &StepReport) {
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

/// The terminal sees the run after the audit trail has recorded it.
impl RunObserver for Display {
    fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError> {
        self.show_step_started(step);
        Ok(())
    }

    fn tick(&mut self, _index: usize, tick: &TickRecord) -> Result<(), ObserverError> {
        self.show_tick(tick);
        Ok(())
    }

    fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError> {
        self.show_step_finished(step);
        Ok(())
    }
}

/// Why the container was not righted after an abort, if it was not.
fn left_tilted(pour: &PourResult) -> Option<&str> {
    let righting = &pour.trip.as_ref()?.righting;
    (!righting.righted).then(|| righting.problem.as_deref().unwrap_or("the arm did not answer"))
}

fn step_result(step: &StepReport) -> String {
    match &step.pour {
        None => format!("done in {:.1} s", step.duration_s),
        Some(p) => {
            let verdict = match &p.outcome {
                PourOutcome::WithinTolerance => "within tolerance".into(),
                PourOutcome::OutOfTolerance => "OUT OF TOLERANCE".to_string(),
                PourOutcome::BudgetReached { within_tolerance } => {
                    let t = if *within_tolerance { "within" } else { "OUT OF" };
                    format!("time budget reached, {t} tolerance")
                }
                PourOutcome::Aborted { reason } => match left_tilted(p) {
                    Some(problem) => {
                        format!("ABORTED ({reason}), container NOT RIGHTED: {problem}")
                    }
                    None => format!("ABORTED ({reason})"),
                },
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
                    PourOutcome::WithinTolerance => "ok".to_string(),
                    PourOutcome::OutOfTolerance => "out of tolerance".to_string(),
                    PourOutcome::BudgetReached { .. } => "budget reached".to_string(),
                    PourOutcome::Aborted { .. } => "aborted".to_string(),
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
    // Planning time against the control period (what a 10 Hz loop on these cores allows).
    let pours: Vec<_> = report.steps.iter().filter_map(|s| s.pour.as_ref()).collect();
    let late: usize = pours.iter().map(|p| p.late_ticks).sum();
    if let Some(max_s) = pours.iter().filter_map(|p| p.max_planning_s).reduce(f64::max) {
        out.push_str(&format!(
            "planning: longest tick {:.1} ms; {late} tick(s) missed the control period\n",
            max_s * 1e3
        ));
    }
    out
}

/// Empty cells and a status, for steps that pour nothing.
fn empty_cells(status: &str) -> (String, String, String, String, String, String) {
    let dash = || "-".to_string();
    (dash(), dash(), dash(), dash(), dash(), status.to_string())
}
