//! `quama-dose`: the command line. Argument parsing, output formatting and exit codes only;
//! everything else lives in the library crates.

mod cmd;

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
    /// Print a shell completion script.
    Completions(cmd::completions::Args),
    /// Run a simulated xArm controller (vendor protocol on TCP and the SDK's Unix sockets).
    SimXarm(Box<cmd::sim_xarm::Args>),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let outcome = match cli.command {
        Command::Completions(args) => cmd::completions::run(args, &mut Cli::command()),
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

/// Logs go to stderr, filtered by `RUST_LOG` (default: warnings).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
}
