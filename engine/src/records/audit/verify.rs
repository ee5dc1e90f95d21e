//! Reading an audit trail back and verifying it: [`AuditLog::read`], [`verify`],
//! [`VerifyReport`] and its [`Verdict`].
//!
//! Each line is checked for its own seal (its bytes hash to its `sha256`), its sequence
//! number (one more than the highest before) and its chain link (`prev` is the previous
//! line's `sha256`); every trace checkpoint is checked against the sidecar's bytes. An edit
//! breaks a seal; a deletion leaves a gap in the sequence and a broken link; an insertion or
//! a swap breaks links and sends the sequence back. A cut at a record boundary leaves a valid
//! chain that merely lacks its run_end: that is reported as [`Verdict::Open`], which is also
//! what a crash between two records leaves - the two cannot be told apart from the file
//! alone, except when the trace holds ticks of steps the audit no longer shows (reported as
//! tampering). A crash while a record is being written leaves a last line that is not a
//! record: [`Verdict::TornTail`], not tampering. A resume keeps such torn bytes in place
//! and describes them (length and hash) in its resume record, after which they verify.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::record::{sha256_hex, unseal, Record, RecordBody, TraceCheckpoint, GENESIS_SHA256};
use super::trace::{parse_trace, TraceEntry};
use super::{AuditError, Result};

/// One way in which a trail fails to verify. Lines are 1-based.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "problem", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Problem {
    /// A line before the last that is not a sealed record (and no resume describes it).
    Malformed { line: usize, reason: String },
    /// The line's bytes do not hash to its `sha256`: the record was edited.
    Altered { line: usize, seq: u64 },
    /// The sequence jumps forward: records `expected..found` are missing.
    SequenceGap { line: usize, expected: u64, found: u64 },
    /// The sequence goes back: a record was inserted, repeated or moved.
    SequenceBack { line: usize, expected: u64, found: u64 },
    /// `prev` is not the `sha256` of the line before.
    ChainBroken { line: usize, seq: u64 },
    /// The first record is not a run_start.
    NotRunStart { line: usize },
    /// A second run_start.
    ExtraRunStart { line: usize, seq: u64 },
    /// A record after the run_end.
    AfterRunEnd { line: usize, seq: u64 },
    /// A resume describes torn bytes that are not on the line before it.
    TornTailMissing { line: usize, seq: u64 },
    /// The trace file named by the run_start is absent.
    TraceMissing { file: String },
    /// The trace file name is not a plain file name in the audit's folder.
    BadTraceName { file: String },
    /// A checkpoint names another trace file than the run_start.
    TraceRenamed { line: usize, seq: u64, file: String },
    /// The trace is shorter than a checkpoint says.
    TraceShorter { line: usize, seq: u64, expected_bytes: u64, actual_bytes: u64 },
    /// The trace's first `bytes` bytes do not hash to the checkpoint.
    TraceAltered { line: usize, seq: u64 },
    /// A checkpoint is shorter than the one before it.
    TraceBackwards { line: usize, seq: u64 },
    /// Bytes in the trace after the run_end's checkpoint.
    TraceAppended { bytes: u64 },
    /// Unsealed ticks of a step that the audit does not show open: records were removed.
    TraceBeyondAudit { step: usize },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Problem::*;
        match self {
            Malformed { line, reason } => write!(f, "line {line}: not a record ({reason})"),
            Altered { line, seq } => write!(f, "line {line} (seq {seq}): edited, its seal does not match its bytes"),
            SequenceGap { line, expected, found } => write!(f, "line {line}: seq {found} where {expected} was due: records {expected}..{} missing", found - 1),
            SequenceBack { line, expected, found } => write!(f, "line {line}: seq {found} where {expected} was due: a record was inserted, repeated or moved"),
            ChainBroken { line, seq } => write!(f, "line {line} (seq {seq}): chain broken, prev is not the hash of the line before"),
            NotRunStart { line } => write!(f, "line {line}: the first record is not a run_start"),
            ExtraRunStart { line, seq } => write!(f, "line {line} (seq {seq}): a second run_start"),
            AfterRunEnd { line, seq } => write!(f, "line {line} (seq {seq}): a record after the run_end"),
            TornTailMissing { line, seq } => write!(f, "line {line} (seq {seq}): the resume describes torn bytes that are not on the line before"),
            TraceMissing { file } => write!(f, "trace file {file} is missing"),
            BadTraceName { file } => write!(f, "trace file name '{file}' is not a plain file name"),
            TraceRenamed { line, seq, file } => write!(f, "line {line} (seq {seq}): checkpoint names another trace file, {file}"),
            TraceShorter { line, seq, expected_bytes, actual_bytes } => write!(f, "line {line} (seq {seq}): trace has {actual_bytes} bytes, the checkpoint sealed {expected_bytes}"),
            TraceAltered { line, seq } => write!(f, "line {line} (seq {seq}): trace bytes do not match the checkpoint's hash"),
            TraceBackwards { line, seq } => write!(f, "line {line} (seq {seq}): trace checkpoint shorter than the one before"),
            TraceAppended { bytes } => write!(f, "{bytes} trace bytes after the run_end's checkpoint"),
            TraceBeyondAudit { step } => write!(f, "the trace holds ticks of step {step} after the last record, which does not show that step open: records were removed from the end"),
        }
    }
}

/// The overall finding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every record verifies and the run is closed by its run_end.
    Intact,
    /// Every record verifies, but no run_end follows the last: interrupted between records
    /// (or still running), or cut at a record boundary.
    Open,
    /// Every record verifies; the last line is an incomplete record, as a crash while writing
    /// leaves it.
    TornTail,
    /// At least one [`Problem`].
    Tampered,
}

/// An incomplete last line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TornLine {
    pub line: usize,
    pub bytes: u64,
    pub sha256: String,
}

/// State of the trace sidecar.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TraceStatus {
    pub file: String,
    pub bytes: u64,
    /// Bytes covered by the last checkpoint.
    pub sealed_bytes: u64,
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerifyReport {
    pub audit_file: PathBuf,
    pub verdict: Verdict,
    /// Lines that parse as records (sealed correctly or not).
    pub records: usize,
    pub last_seq: Option<u64>,
    /// The `record` tag of the last record.
    pub last_record: Option<String>,
    /// `sha256` of the last record: publish it to anchor the whole chain.
    pub head_sha256: Option<String>,
    pub closed: bool,
    /// The step started last without an end (step_end, abort or resume) after it.
    pub open_step: Option<usize>,
    pub torn_tail: Option<TornLine>,
    /// Torn lines left by crashes and described by a later resume record.
    pub resolved_torn_lines: Vec<usize>,
    /// The last record is complete but lacks its newline.
    pub missing_final_newline: bool,
    pub resumes: usize,
    pub trace: Option<TraceStatus>,
    pub problems: Vec<Problem>,
}

impl VerifyReport {
    /// Whether the trail is free of tampering (intact, open or torn after a crash).
    pub fn is_trustworthy(&self) -> bool {
        self.problems.is_empty()
    }

    /// One paragraph, for people.
    pub fn summary(&self) -> String {
        let head = self.head_sha256.as_deref().unwrap_or("-");
        let last = match (self.last_seq, &self.last_record) {
            (Some(seq), Some(kind)) => format!("seq {seq} ({kind})"),
            _ => "no record".to_string(),
        };
        let resumed = if self.resumes > 0 {
            format!(", resumed {} time(s)", self.resumes)
        } else {
            String::new()
        };
        match self.verdict {
            Verdict::Intact => format!(
                "intact: {} records chained from genesis to the run_end{resumed}; head {head}",
                self.records
            ),
            Verdict::Open => format!(
                "open: {} records verify up to {last}, but no run_end follows. The run was \
                 interrupted between records (or is still running), or the records after \
                 {last} were removed: a cut at a record boundary cannot be told from a crash. \
                 {}",
                self.records,
                self.unsealed_note()
            ),
            Verdict::TornTail => {
                let torn = self.torn_tail.as_ref();
                format!(
                    "torn tail: {} records verify up to {last}; line {} ({} bytes) is an \
                     incomplete record, as a crash while writing leaves it (not tampering); \
                     no run_end. {}",
                    self.records,
                    torn.map_or(0, |t| t.line),
                    torn.map_or(0, |t| t.bytes),
                    self.unsealed_note()
                )
            }
            Verdict::Tampered => {
                let list: Vec<String> = self.problems.iter().map(|p| format!("  - {p}")).collect();
                format!("TAMPERED: {} problem(s)\n{}", self.problems.len(), list.join("\n"))
            }
        }
    }

    fn unsealed_note(&self) -> String {
        let mut note = match self.open_step {
            // Numbered from 1, as `run` and `audit show` number steps.
            Some(index) => format!("Step {} was running (started, no end).", index + 1),
            None => "No step was running.".to_string(),
        };
        if let Some(t) = self.trace.as_ref().filter(|t| t.bytes > t.sealed_bytes) {
            note.push_str(&format!(
                " The trace holds {} bytes of ticks after the last record, not yet sealed.",
                t.bytes - t.sealed_bytes
            ));
        }
        note
    }
}

/// A trail as read back: its records, its trace and the verification of both.
#[derive(Debug, Clone)]
pub struct AuditLog {
    /// Every line that parses as a record, with its 1-based line number.
    pub records: Vec<(usize, Record)>,
    /// The sidecar's bytes (empty if missing).
    pub trace_bytes: Vec<u8>,
    pub trace_path: Option<PathBuf>,
    pub report: VerifyReport,
}

/// Reads and verifies a trail. Errors only when the audit file cannot be read; every fault
/// in its content is a [`Problem`] of the report.
pub fn verify(path: &Path) -> Result<VerifyReport> {
    Ok(AuditLog::read(path)?.report)
}

/// Why bytes are not an audit trail at all (rather than a damaged one): the writer's every
/// line starts with `{"seq":`, and its first record is written as soon as the file exists.
fn not_an_audit_trail(audit: &[u8]) -> Option<&'static str> {
    if audit.is_empty() {
        return Some("the file is empty (an audit file starts with its run_start record)");
    }
    if !audit.starts_with(br#"{"seq":"#) {
        return Some(
            "it does not start with a sealed record (audit files are named <run-id>.audit.jsonl)",
        );
    }
    None
}

struct Line<'a> {
    number: usize,
    bytes: &'a [u8],
    terminated: bool,
}

fn split_lines(bytes: &[u8]) -> Vec<Line<'_>> {
    bytes
        .split_inclusive(|&b| b == b'\n')
        .enumerate()
        .map(|(i, chunk)| match chunk.strip_suffix(b"\n") {
            Some(body) => Line { number: i + 1, bytes: body, terminated: true },
            None => Line { number: i + 1, bytes: chunk, terminated: false },
        })
        .collect()
}

/// A plain file name: no separators, not `.` or `..`, not empty.
pub(crate) fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains(['/', '\\', '\0'])
        && Path::new(name).file_name().is_some_and(|n| n == name)
}

impl AuditLog {
    pub fn read(path: &Path) -> Result<AuditLog> {
        let audit = super::error::read_capped(path, super::error::MAX_FILE_BYTES)?;
        if let Some(why) = not_an_audit_trail(&audit) {
            return Err(AuditError::NotAnAuditTrail { path: path.to_path_buf(), why });
        }
        let mut log = AuditLog::from_audit_bytes(path, &audit);
        let trace_name = log.trace_name(path);
        let mut trace_problem = None;
        let trace = match trace_name {
            Some(name) if is_plain_file_name(&name) => {
                let trace_path = path.parent().unwrap_or(Path::new(".")).join(&name);
                let bytes =
                    match super::error::read_capped(&trace_path, super::error::MAX_FILE_BYTES) {
                        Ok(bytes) => Some(bytes),
                        Err(AuditError::Io { cause, .. })
                            if cause.kind() == std::io::ErrorKind::NotFound =>
                        {
                            trace_problem = Some(Problem::TraceMissing { file: name.clone() });
                            None
                        }
                        Err(e) => return Err(e),
                    };
                log.trace_path = Some(trace_path);
                bytes.map(|b| (name, b))
            }
            Some(name) => {
                trace_problem = Some(Problem::BadTraceName { file: name });
                None
            }
            None => None,
        };
        log.report.problems.extend(trace_problem);
        if let Some((name, bytes)) = trace {
            log.check_trace(&name, &bytes);
            log.trace_bytes = bytes;
        }
        log.report.verdict = log.verdict();
        Ok(log)
    }

    /// The trace file named by the run_start, or derived from the audit's name.
    fn trace_name(&self, path: &Path) -> Option<String> {
        match self.records.first() {
            Some((_, r)) if matches!(r.body, RecordBody::RunStart(_)) => Some(r.trace.file.clone()),
            _ => {
                let name = path.file_name()?.to_str()?;
                name.strip_suffix(".audit.jsonl").map(super::trace::trace_file_name)
            }
        }
    }

    fn from_audit_bytes(path: &Path, audit: &[u8]) -> AuditLog {
        let mut report = VerifyReport {
            audit_file: path.to_path_buf(),
            verdict: Verdict::Intact,
            records: 0,
            last_seq: None,
            last_record: None,
            head_sha256: None,
            closed: false,
            open_step: None,
            torn_tail: None,
            resolved_torn_lines: Vec::new(),
            missing_final_newline: false,
            resumes: 0,
            trace: None,
            problems: Vec::new(),
        };
        let mut records = Vec::new();
        let lines = split_lines(audit);
        // A line that is not a record, waiting to see whether a resume describes it.
        let mut pending: Option<(TornLine, String)> = None;
        let mut prev_hash = GENESIS_SHA256.to_string();
        let mut ended_aborted = false;
        let mut max_seq: Option<u64> = None;
        for line in &lines {
            let parsed = match unseal(line.bytes) {
                Ok(parsed) => parsed,
                Err(fault) => {
                    if let Some((torn, reason)) = pending.take() {
                        report.problems.push(Problem::Malformed { line: torn.line, reason });
                    }
                    let torn = TornLine {
                        line: line.number,
                        bytes: line.bytes.len() as u64,
                        sha256: sha256_hex(line.bytes),
                    };
                    pending = Some((torn, fault.to_string()));
                    continue;
                }
            };
            let rec = parsed.record;
            let n = line.number;
            match (&rec.body, pending.take()) {
                (RecordBody::Resume(resume), Some((torn, reason))) => {
                    let described = resume.torn_tail.as_ref().is_some_and(|t| {
                        t.line == torn.line && t.bytes == torn.bytes && t.sha256 == torn.sha256
                    });
                    if described {
                        report.resolved_torn_lines.push(torn.line);
                    } else {
                        report.problems.push(Problem::Malformed { line: torn.line, reason });
                    }
                }
                (RecordBody::Resume(resume), None) if resume.torn_tail.is_some() => {
                    report.problems.push(Problem::TornTailMissing { line: n, seq: rec.seq });
                }
                (_, Some((torn, reason))) => {
                    report.problems.push(Problem::Malformed { line: torn.line, reason });
                }
                _ => {}
            }
            if !parsed.seal_ok {
                report.problems.push(Problem::Altered { line: n, seq: rec.seq });
            }
            let expected = max_seq.map_or(0, |s| s + 1);
            if rec.seq > expected {
                report.problems.push(Problem::SequenceGap { line: n, expected, found: rec.seq });
            } else if rec.seq < expected {
                report.problems.push(Problem::SequenceBack { line: n, expected, found: rec.seq });
            }
            if rec.prev != prev_hash {
                report.problems.push(Problem::ChainBroken { line: n, seq: rec.seq });
            }
            let is_run_start = matches!(rec.body, RecordBody::RunStart(_));
            if records.is_empty() && !is_run_start {
                report.problems.push(Problem::NotRunStart { line: n });
            } else if !records.is_empty() && is_run_start {
                report.problems.push(Problem::ExtraRunStart { line: n, seq: rec.seq });
            }
            // A resume may reopen a run that ended on an abort; nothing else follows a run_end.
            let reopens = matches!(rec.body, RecordBody::Resume(_)) && ended_aborted;
            if report.closed && !reopens {
                report.problems.push(Problem::AfterRunEnd { line: n, seq: rec.seq });
            }
            if reopens {
                report.closed = false;
            }
            ended_aborted = matches!(&rec.body, RecordBody::RunEnd(end) if end.outcome == super::record::RunOutcome::Aborted);
            match &rec.body {
                RecordBody::RunEnd(_) => report.closed = true,
                RecordBody::Resume(_) => report.resumes += 1,
                _ => {}
            }
            report.open_step = match &rec.body {
                RecordBody::StepStart(s) => Some(s.index),
                RecordBody::Progress(_) => report.open_step,
                _ => None,
            };
            report.missing_final_newline = !line.terminated;
            prev_hash = rec.sha256.clone();
            max_seq = Some(max_seq.map_or(rec.seq, |s| s.max(rec.seq)));
            report.last_seq = Some(rec.seq);
            report.last_record = Some(rec.body.name().to_string());
            report.head_sha256 = Some(rec.sha256.clone());
            records.push((n, rec));
        }
        // A non-record last line is what a crash mid-write leaves.
        report.torn_tail = pending.map(|(torn, _)| torn);
        report.records = records.len();
        if records.is_empty() && report.torn_tail.is_none() {
            report.problems.push(Problem::NotRunStart { line: 1 });
        }
        AuditLog { records, trace_bytes: Vec::new(), trace_path: None, report }
    }

    fn check_trace(&mut self, name: &str, trace: &[u8]) {
        let mut hasher = Sha256::new();
        let mut hashed = 0usize;
        let mut sealed = 0u64;
        let mut problems = Vec::new();
        let mut open_step: Option<usize> = None;
        for (line, rec) in &self.records {
            let (n, seq) = (*line, rec.seq);
            open_step = match &rec.body {
                RecordBody::StepStart(s) => Some(s.index),
                RecordBody::Progress(_) => open_step,
                _ => None,
            };
            let cp: &TraceCheckpoint = &rec.trace;
            if cp.file != name {
                problems.push(Problem::TraceRenamed { line: n, seq, file: cp.file.clone() });
                continue;
            }
            if cp.bytes < sealed {
                problems.push(Problem::TraceBackwards { line: n, seq });
                continue;
            }
            let Ok(end) = usize::try_from(cp.bytes) else { continue };
            if end > trace.len() {
                problems.push(Problem::TraceShorter {
                    line: n,
                    seq,
                    expected_bytes: cp.bytes,
                    actual_bytes: trace.len() as u64,
                });
                continue;
            }
            hasher.update(&trace[hashed..end]);
            hashed = end;
            sealed = cp.bytes;
            if hex::encode(hasher.clone().finalize()) != cp.sha256 {
                problems.push(Problem::TraceAltered { line: n, seq });
            }
        }
        let unsealed = &trace[hashed.min(trace.len())..];
        if self.report.closed && !unsealed.is_empty() {
            problems.push(Problem::TraceAppended { bytes: unsealed.len() as u64 });
        } else {
            let stray = parse_trace(unsealed)
                .into_iter()
                .map(|e: TraceEntry| e.line.step)
                .find(|&step| Some(step) != open_step);
            if let Some(step) = stray {
                problems.push(Problem::TraceBeyondAudit { step });
            }
        }
        self.report.problems.extend(problems);
        self.report.trace = Some(TraceStatus {
            file: name.to_string(),
            bytes: trace.len() as u64,
            sealed_bytes: sealed,
        });
    }

    fn verdict(&self) -> Verdict {
        let r = &self.report;
        if !r.problems.is_empty() {
            Verdict::Tampered
        } else if r.torn_tail.is_some() {
            Verdict::TornTail
        } else if !r.closed {
            Verdict::Open
        } else {
            Verdict::Intact
        }
    }

    /// The run_start, if the first record is one.
    pub fn run_start(&self) -> Option<&super::RunStart> {
        match self.records.first().map(|(_, r)| &r.body) {
            Some(RecordBody::RunStart(body)) => Some(&body.run),
            _ => None,
        }
    }

    /// The parsed ticks of the trace.
    pub fn ticks(&self) -> Vec<TraceEntry> {
        parse_trace(&self.trace_bytes)
    }
}
