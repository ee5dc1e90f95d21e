//! `quama-dose`: the command line. Argument parsing, output formatting and exit codes only;
//! everything else lives in the library crates.

#![forbid(unsafe_code)]

mod cmd;
mod output;
mod station;

use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};

/// Turns recipe files into precise, audited robotic pours.
#[derive(Debug, Parser)]
#[command(name = "quama-dose", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Pour a recipe on a station (the built-in simulated one without --station).
    Run(Box<cmd::run::Args>),
    /// Print a shell completion script.
    Completions(cmd::completions::Args),
    /// Record demonstrations on the simulator into a LeRobot v3.0 dataset.
    Demos(cmd::demos::Args),
    /// Train the shipped models (skill policies, QPMs) from a demonstration dataset.
    Train(Box<cmd::train::Args>),
    /// Evaluate controllers on the simulator with the paper's protocol.
    Eval(cmd::eval::Args),
    /// Verify, show or export an audit trail.
    Audit(cmd::audit::Args),
    /// Write the self-contained HTML report of a run.
    Report(cmd::report::Args),
    /// Check recipe, profile and station files; exit 0 valid, 1 invalid, 2 usage or I/O error.
    Validate(cmd::validate::Args),
    /// Write the JSON Schemas of recipes, materials, containers and stations.
    Schema(cmd::schema::Args),
    /// Run a simulated balance speaking MT-SICS (TCP, pty or serial).
    SimBalance(cmd::sim_balance::Args),
    /// Run a simulated xArm controller (vendor protocol on TCP and the SDK's Unix sockets).
    SimXarm(Box<cmd::sim_xarm::Args>),
}

// glibc's allocator hands the freed top of its heap back after every training step and
// faults it in again on the next: with it, a QPM step measured 148 ms, half of it system
// time; with mimalloc, which keeps freed pages for reuse, 63 ms (`models/weights/README.md`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // candle's CPU kernels use rayon, and the networks here are small: one thread measured
    // 126 ms a training step against 540 ms with two on the shared 2-core machine (load 5
    // to 7), where rayon's waiting threads compete with everything else. The MPAR tree
    // search runs its own threads. Set before any pool exists.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let cli = Cli::parse();
    init_logging();
    let outcome = match cli.command {
        Command::Run(args) => cmd::run::run(*args),
        Command::Completions(args) => cmd::completions::run(args, &mut Cli::command()),
        Command::Demos(args) => cmd::demos::run(args),
        Command::Train(args) => cmd::train::run(*args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Audit(args) => cmd::audit::run(args),
        Command::Report(args) => cmd::report::run(args),
        Command::Validate(args) => cmd::validate::run(args),
        Command::Schema(args) => cmd::schema::run(args),
        Command::SimBalance(args) => cmd::sim_balance::run(args),
        Command::SimXarm(args) => cmd::sim_xarm::run(*args),
    };
    match outcome {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}

/// The stopwatch of the controllers' planning time (a monotonic wall clock: the binary may
/// read one, the engine may not).
pub(crate) fn planning_clock() -> std::sync::Arc<dyn quama_engine::run::station::PlanningClock> {
    struct Monotonic(std::time::Instant);
    impl quama_engine::run::station::PlanningClock for Monotonic {
        fn now_s(&self) -> f64 {
            self.0.elapsed().as_secs_f64()
        }
    }
    std::sync::Arc::new(Monotonic(std::time::Instant::now()))
}

/// Logs go to stderr, filtered by `RUST_LOG` (default: warnings).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
}
