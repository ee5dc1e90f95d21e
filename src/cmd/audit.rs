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
    Show {
        /// The `<run-id>.audit.jsonl` file.
        file: PathBuf,
    },
    /// Export the steps (CSV, to standard output by default) or the run, its verification and
    /// steps (JSON).
    Export {
        /// The `<run-id>.audit.jsonl` file.
        file: PathBuf,
        /// CSV: one row per step, masses rounded to the balance's readability. JSON: the
        /// whole run.
        #[arg(long, value_enum, default_value_t = ExportFormat::Csv)]
        format: ExportFormat,
        /// Write here instead of standard output.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum VerifyFormat {
    /// The verdict and each problem, for people.
    Text,
    /// The whole verification report, for programs.
    Json,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    /// One row per step.
    Csv,
    /// The run, its verification and its steps.
    Json,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        AuditCommand::Verify { file, format, strict } => {
            let report = quama_engine::records::audit::verify(&file)?;
            match format {
                VerifyFormat::Text => {
                    crate::output::print(&format!("{}: {}\n", file.display(), report.summary()))?
                }
                VerifyFormat::Json => {
                    crate::output::print(&format!("{}\n", serde_json::to_string_pretty(&report)?))?
                }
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
            crate::output::print(&export::show(&log))?;
            Ok(tampered_code(&log))
        }
        AuditCommand::Export { file, format, output } => {
            let log = AuditLog::read(&file)?;
            let text = match format {
                ExportFormat::Csv => export::steps_csv(
                    &quama_engine::records::audit::step_rows(&log),
                    log.run_start().and_then(|r| r.station.resolution_g),
                ),
                ExportFormat::Json => export::export_json(&log)? + "\n",
            };
            match output {
                Some(path) => std::fs::write(&path, text)
                    .with_context(|| format!("cannot write {}", path.display()))?,
                None => crate::output::print(&text)?,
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

    /// `--operator` if given, else the login name (`$USER`, `$LOGNAME`, `$USERNAME`, else
    /// the account of the process's user id, as under cron or `env -i`), else "unknown".
    pub fn operator(flag: Option<&str>) -> String {
        let from_env = || {
            ["USER", "LOGNAME", "USERNAME"]
                .iter()
                .find_map(|k| std::env::var(k).ok().filter(|v| !v.trim().is_empty()))
        };
        flag.map(str::to_string)
            .filter(|v| !v.trim().is_empty())
            .or_else(from_env)
            .or_else(account_name)
            .unwrap_or_else(|| "unknown".to_string())
    }

    /// The name `/etc/passwd` gives the user owning this process (the owner of
    /// `/proc/self`), without unsafe calls into libc.
    fn account_name() -> Option<String> {
        use std::os::unix::fs::MetadataExt;
        let uid = std::fs::metadata("/proc/self").ok()?.uid();
        passwd_name(&std::fs::read_to_string("/etc/passwd").ok()?, uid)
    }

    /// The name of `uid` in passwd(5) text.
    pub fn passwd_name(passwd: &str, uid: u32) -> Option<String> {
        passwd.lines().find_map(|line| {
            let mut fields = line.split(':');
            let name = fields.next()?;
            let id: u32 = fields.nth(1)?.parse().ok()?;
            (id == uid && !name.is_empty()).then(|| name.to_string())
        })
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

    #[cfg(test)]
    mod tests {
        #[test]
        fn the_passwd_entry_names_the_user() {
            let passwd =
                "root:x:0:0:root:/root:/bin/bash\n# comment\nada:x:1000:1000::/home/ada:/bin/sh\n";
            assert_eq!(super::passwd_name(passwd, 1000).as_deref(), Some("ada"));
            assert_eq!(super::passwd_name(passwd, 0).as_deref(), Some("root"));
            assert_eq!(super::passwd_name(passwd, 7), None);
        }
    }
}
