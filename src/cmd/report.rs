//! `quama-dose report RUN [-o out.html]`: the self-contained HTML report of a run.
//!
//! RUN is an audit file, or a run id looked up as `<audit-dir>/<RUN>.audit.jsonl`. Without
//! `-o` the report is `<run-id>.html` beside the audit trail. The
//! report is written even for a trail that does not verify (with the verdict at its top);
//! the exit code is then 1.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use quama_engine::records::audit::{AuditLog, Verdict};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run: its `.audit.jsonl` file or its run id.
    run: String,
    /// Where to write the HTML file (default: `<run-id>.html` beside the audit trail).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Folder of audit trails, for a run given by id.
    #[arg(long, env = "QUAMA_AUDIT_DIR", default_value = "audit")]
    audit_dir: PathBuf,
}

/// `<dir>/<run-id>.html` for `<dir>/<run-id>.audit.jsonl`.
fn beside(audit: &std::path::Path) -> PathBuf {
    let name = audit.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let run_id = name.strip_suffix(".audit.jsonl").unwrap_or(&name);
    audit.with_file_name(format!("{run_id}.html"))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let direct = PathBuf::from(&args.run);
    let path = if direct.is_file() {
        direct
    } else {
        args.audit_dir.join(quama_engine::records::audit::trace::audit_file_name(&args.run))
    };
    let log = AuditLog::read(&path)?;
    let html = quama_engine::records::report::render_html(&log);
    let output = args.output.clone().unwrap_or_else(|| beside(&path));
    std::fs::write(&output, html).with_context(|| format!("cannot write {}", output.display()))?;
    eprintln!("wrote {}", output.display());
    if log.report.verdict == Verdict::Tampered {
        eprintln!("warning: {}: {}", path.display(), log.report.summary());
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
