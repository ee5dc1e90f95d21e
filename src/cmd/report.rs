//! `quama-dose report RUN -o out.html`: the self-contained HTML report of a run.
//!
//! RUN is an audit file, or a run id looked up as `<audit-dir>/<RUN>.audit.jsonl`. The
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
    /// Where to write the HTML file.
    #[arg(short, long)]
    output: PathBuf,
    /// Folder of audit trails, for a run given by id.
    #[arg(long, env = "QUAMA_AUDIT_DIR", default_value = "audit")]
    audit_dir: PathBuf,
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
    std::fs::write(&args.output, html)
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    eprintln!("wrote {}", args.output.display());
    if log.report.verdict == Verdict::Tampered {
        eprintln!("warning: {}: {}", path.display(), log.report.summary());
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
