//! `quama-dose audit verify|show|export FILE`: check, print and export an audit trail.
//!
//! Exit codes of `verify`: 0 when nothing was tampered with (intact, open after an
//! interruption, or torn tail after a crash; the verdict is printed), 1 when tampered, 3
//! with `--strict` when the trail verifies but is not closed by its run_end.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use quama_engine::records::audit::{export, AuditLog, Verdict};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: AuditCommand,
}

#[derive(Debug, clap::Subcommand)]
enum AuditCommand {
    /// Verify the hash chain, the sequence and the trace sidecar of an audit trail.
    Verify {
        /// The `<run-id>.audit.jsonl` file.
        file: PathBuf,
        /// Text for people, JSON for programs.
        #[arg(long, value_enum, default_value_t = VerifyFormat::Text)]
        format: VerifyFormat,
        /// Fail (exit 3) unless the run is closed by its run_end.
        #[arg(long)]
        strict: bool,
    },
    /// Print the run and its steps as a table, with the verdict.
    Show { file: PathBuf },
    /// Export the steps (CSV) or the run, its verification and steps (JSON).
    Export {
        file: PathBuf,
        #[arg(long, value_enum)]
        format: ExportFormat,
        /// Write here instead of standard output.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum VerifyFormat {
    Text,
    Json,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    Csv,
    Json,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        AuditCommand::Verify { file, format, strict } => {
            let report = quama_engine::records::audit::verify(&file)?;
            match format {
                VerifyFormat::Text => println!("{}: {}", file.display(), report.summary()),
                VerifyFormat::Json => println!("{}", serde_json::to_string_pretty(&report)?),
            }
            Ok(match report.verdict {
                Verdict::Tampered => ExitCode::from(1),
                Verdict::Intact => ExitCode::SUCCESS,
                Verdict::Open | Verdict::TornTail if strict => ExitCode::from(3),
                Verdict::Open | Verdict::TornTail => ExitCode::SUCCESS,
            })
        }
        AuditCommand::Show { file } => {
            let log = AuditLog::read(&file)?;
            print!("{}", export::show(&log));
            Ok(tampered_code(&log))
        }
        AuditCommand::Export { file, format, output } => {
            let log = AuditLog::read(&file)?;
            let text = match format {
                ExportFormat::Csv => {
                    export::steps_csv(&quama_engine::records::audit::step_rows(&log))
                }
                ExportFormat::Json => export::export_json(&log)? + "\n",
            };
            match output {
                Some(path) => std::fs::write(&path, text)
                    .with_context(|| format!("cannot write {}", path.display()))?,
                None => print!("{text}"),
            }
            if log.report.verdict == Verdict::Tampered {
                eprintln!("warning: {}: {}", file.display(), log.report.summary());
            }
            Ok(tampered_code(&log))
        }
    }
}

fn tampered_code(log: &AuditLog) -> ExitCode {
    if log.report.verdict == Verdict::Tampered {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// What the binary resolves for the audit trail (the engine reads neither clock nor
/// environment): for `run` and `run --resume`.
pub mod context {
    use quama_engine::records::audit::AuditTime;

    /// The wall-clock time now.
    pub fn now() -> AuditTime {
        AuditTime::from_system_time(std::time::SystemTime::now())
    }

    /// `--operator` if given, else the login name (`$USER`, `$LOGNAME`, `$USERNAME`), else
    /// "unknown".
    pub fn operator(flag: Option<&str>) -> String {
        let from_env = || {
            ["USER", "LOGNAME", "USERNAME"]
                .iter()
                .find_map(|k| std::env::var(k).ok().filter(|v| !v.trim().is_empty()))
        };
        flag.map(str::to_string)
            .filter(|v| !v.trim().is_empty())
            .or_else(from_env)
            .unwrap_or_else(|| "unknown".to_string())
    }

    /// The host's name (`/proc/sys/kernel/hostname`, `/etc/hostname`, `$HOSTNAME`), else
    /// "unknown".
    pub fn host() -> String {
        ["/proc/sys/kernel/hostname", "/etc/hostname"]
            .iter()
            .find_map(|p| std::fs::read_to_string(p).ok())
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| "unknown".to_string())
    }
}
