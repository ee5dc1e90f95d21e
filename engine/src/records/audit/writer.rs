//! [`AuditWriter`]: appends the records of one run and streams its ticks to the sidecar.
//!
//! Files are opened for appending only and never rewritten. Every record is written with
//! one `write` of the whole line and its newline; step_start, progress, step_end, abort,
//! resume and run_end are synced (`File::sync_data`, trace first, then audit) before the call
//! returns, so a step that the caller saw finish is on disk before the next one begins.
//! Ticks go straight to the sidecar file (one `write` each, no user-space buffer), so a
//! killed process loses none; they are synced with the next record.
//!
//! Resuming after a crash ([`AuditWriter::reopen_for_resume`]) appends, never truncates: a
//! torn last line stays where it is, gets its newline, and the resume record that follows
//! describes it (line, length, SHA-256, text), so the verifier can tell it from an edit and
//! no byte that was ever written is lost. A writer holds an exclusive advisory lock on its
//! audit file, so a run cannot be resumed while its first process is still alive.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::record::{
    seal, Abort, Progress, RecordBody, Resume, RunEnd, RunStart, RunStartBody, StepEnd, StepStart,
    TornTail, TraceCheckpoint, FORMAT_VERSION,
};
use super::recover::{state_of, RunState};
use super::time::AuditTime;
use super::trace::{audit_file_name, trace_file_name, Tick, TraceLine};
use super::verify::{AuditLog, Verdict};
use super::{AuditError, Result};

/// Who resumes a run, recorded in the resume record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResumeContext {
    pub operator: String,
    pub host: String,
    pub software_version: String,
}

struct OpenStep {
    start: StepStart,
    last_tick: Option<Tick>,
}

/// Writes one run's audit trail and trace sidecar.
pub struct AuditWriter {
    audit_path: PathBuf,
    audit: File,
    trace_name: String,
    trace_path: PathBuf,
    trace: File,
    trace_hasher: Sha256,
    trace_bytes: u64,
    trace_synced_bytes: u64,
    next_seq: u64,
    prev_sha256: String,
    open_step: Option<OpenStep>,
    /// Set by a failed write: the file may end in a partial line, so nothing more is
    /// appended by this writer (a resume repairs the tail as after a crash).
    failed: bool,
}

impl std::fmt::Debug for AuditWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AuditWriter")
            .field("audit_path", &self.audit_path)
            .field("next_seq", &self.next_seq)
            .field("open_step", &self.open_step.as_ref().map(|s| s.start.index))
            .finish()
    }
}

/// How many ids `create` tries for one run before giving up.
const MAX_ID_ATTEMPTS: u32 = 100;

fn check_run_id(run_id: &str) -> Result<()> {
    let ok = !run_id.is_empty()
        && !run_id.starts_with('.')
        && run_id.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(AuditError::InvalidRunId(run_id.to_string()))
    }
}

fn finite(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(AuditError::NonFinite { field, value })
    }
}

fn create_new(path: &Path) -> Result<File> {
    OpenOptions::new().append(true).create_new(true).open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            AuditError::AlreadyExists { path: path.to_path_buf() }
        } else {
            AuditError::io(path, e)
        }
    })
}

/// Takes the exclusive advisory lock of an audit file for as long as the writer lives, so
/// that a second process cannot resume a run that is still going (the lock goes with the
/// process, so a killed run leaves none behind).
fn lock(file: &File, path: &Path) -> Result<()> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => {
            Err(AuditError::InUse { path: path.to_path_buf() })
        }
        Err(std::fs::TryLockError::Error(e)) => Err(AuditError::io(path, e)),
    }
}

/// Makes the creation of files in `dir` durable (their directory entries).
fn sync_dir(dir: &Path) -> Result<()> {
    #[cfg(unix)]
    File::open(dir).and_then(|d| d.sync_all()).map_err(|e| AuditError::io(dir, e))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

impl AuditWriter {
    /// Creates `<dir>/<run_id>.audit.jsonl` and `<dir>/<run_id>.trace.jsonl` (the folder too
    /// if needed; existing files are never overwritten) and writes the synced run_start.
    pub fn create(dir: &Path, mut run: RunStart, time: AuditTime) -> Result<AuditWriter> {
        check_run_id(&run.run_id)?;
        std::fs::create_dir_all(dir).map_err(|e| AuditError::io(dir, e))?;
        // Two runs with the same id (started in the same millisecond) both get a trail: the
        // second takes the first free `-2`, `-3`, ... (create_new makes the claim atomic).
        let base = run.run_id.clone();
        let mut attempt = 1;
        let (audit, audit_path) = loop {
            let audit_path = dir.join(audit_file_name(&run.run_id));
            match create_new(&audit_path) {
                Ok(file) => break (file, audit_path),
                Err(AuditError::AlreadyExists { .. }) if attempt < MAX_ID_ATTEMPTS => {
                    attempt += 1;
                    run.run_id = format!("{base}-{attempt}");
                }
                Err(e) => return Err(e),
            }
        };
        let trace_name = trace_file_name(&run.run_id);
        let trace_path = dir.join(&trace_name);
        lock(&audit, &audit_path)?;
        let trace = create_new(&trace_path)?;
        sync_dir(dir)?;
        let mut writer = AuditWriter {
            audit_path,
            audit,
            trace_name,
            trace_path,
            trace,
            trace_hasher: Sha256::new(),
            trace_bytes: 0,
            trace_synced_bytes: 0,
            next_seq: 0,
            prev_sha256: super::GENESIS_SHA256.to_string(),
            open_step: None,
            failed: false,
        };
        writer.append(&RecordBody::RunStart(RunStartBody { format: FORMAT_VERSION, run }), time)?;
        Ok(writer)
    }

    /// Reopens an interrupted run for appending and writes a synced resume record; returns
    /// the writer and the state to resume from. Refuses a trail that does not verify or is
    /// closed. A torn last line of the audit (or of the trace) gets its newline and stays;
    /// the resume record describes it. The open step, if any, is closed by the resume
    /// record: the caller starts it again with [`StepStart::prior_dispensed_g`] set to
    /// [`RunState::interrupted`]'s `dispensed_g`.
    pub fn reopen_for_resume(
        audit_path: &Path,
        ctx: ResumeContext,
        time: AuditTime,
    ) -> Result<(AuditWriter, RunState)> {
        let mut audit = OpenOptions::new()
            .append(true)
            .open(audit_path)
            .map_err(|e| AuditError::io(audit_path, e))?;
        lock(&audit, audit_path)?;
        let log = AuditLog::read(audit_path)?;
        let report = &log.report;
        match report.verdict {
            Verdict::Tampered => {
                return Err(AuditError::Tampered {
                    path: audit_path.to_path_buf(),
                    summary: report.summary(),
                })
            }
            // A run that ended on an abort (a trip, a signal) resumes like a crashed one;
            // one that completed has nothing left to do.
            Verdict::Intact if !ended_on_abort(&log) => {
                return Err(AuditError::AlreadyClosed { path: audit_path.to_path_buf() })
            }
            Verdict::Intact | Verdict::Open | Verdict::TornTail => {}
        }
        let state = state_of(&log)?;
        let continued = state.interrupted.as_ref().or(state.aborted.as_ref());
        let torn = match &report.torn_tail {
            Some(torn) => {
                let bytes = super::error::read_capped(audit_path, super::error::MAX_FILE_BYTES)?;
                let terminated = bytes.ends_with(b"\n");
                let end = bytes.len() - usize::from(terminated);
                let start = end.saturating_sub(usize::try_from(torn.bytes).unwrap_or(usize::MAX));
                let text = String::from_utf8_lossy(&bytes[start..end]).into_owned();
                let tail = TornTail {
                    line: torn.line,
                    bytes: torn.bytes,
                    sha256: torn.sha256.clone(),
                    text,
                };
                Some((tail, terminated))
            }
            None => None,
        };
        // Terminate a torn or newline-less last line so the next record starts on its own.
        let needs_newline = match &torn {
            Some((_, terminated)) => !terminated,
            None => report.missing_final_newline,
        };
        if needs_newline {
            audit.write_all(b"\n").map_err(|e| AuditError::io(audit_path, e))?;
        }
        let trace_path = log
            .trace_path
            .clone()
            .ok_or_else(|| AuditError::NoRunStart { path: audit_path.to_path_buf() })?;
        let trace_name = report.trace.as_ref().map(|t| t.file.clone()).unwrap_or_default();
        let mut trace = OpenOptions::new()
            .append(true)
            .open(&trace_path)
            .map_err(|e| AuditError::io(&trace_path, e))?;
        let mut trace_hasher = Sha256::new();
        trace_hasher.update(&log.trace_bytes);
        let mut trace_bytes = log.trace_bytes.len() as u64;
        let trace_torn_bytes = match log.trace_bytes.iter().rposition(|&b| b == b'\n') {
            Some(last_newline) => (log.trace_bytes.len() - last_newline - 1) as u64,
            None => trace_bytes,
        };
        if trace_torn_bytes > 0 {
            trace.write_all(b"\n").map_err(|e| AuditError::io(&trace_path, e))?;
            trace_hasher.update(b"\n");
            trace_bytes += 1;
        }
        let last = log
            .records
            .last()
            .map(|(_, r)| r)
            .ok_or_else(|| AuditError::NoRunStart { path: audit_path.to_path_buf() })?;
        let mut writer = AuditWriter {
            audit_path: audit_path.to_path_buf(),
            audit,
            trace_name,
            trace_path,
            trace,
            trace_hasher,
            trace_bytes,
            trace_synced_bytes: 0,
            next_seq: last.seq + 1,
            prev_sha256: last.sha256.clone(),
            open_step: None,
            failed: false,
        };
        let resume = Resume {
            torn_tail: torn.map(|(t, _)| t),
            interrupted_step: continued.map(|i| i.index),
            dispensed_g: continued.map(|i| i.dispensed_g),
            trace_torn_bytes,
            operator: ctx.operator,
            host: ctx.host,
            software_version: ctx.software_version,
        };
        writer.append(&RecordBody::Resume(resume), time)?;
        Ok((writer, state))
    }

    pub fn audit_path(&self) -> &Path {
        &self.audit_path
    }

    pub fn trace_path(&self) -> &Path {
        &self.trace_path
    }

    /// `sha256` of the last record written: the head of the chain.
    pub fn head_sha256(&self) -> &str {
        &self.prev_sha256
    }

    /// Opens a step (synced). Fails while another step is open.
    pub fn step_start(&mut self, step: StepStart, time: AuditTime) -> Result<()> {
        if let Some(open) = &self.open_step {
            return Err(AuditError::OutOfOrder(format!(
                "step_start of step {} while step {} is open",
                step.index, open.start.index
            )));
        }
        finite("target_g", step.target_g)?;
        finite("prior_dispensed_g", step.prior_dispensed_g)?;
        finite("scale_zero_g", step.scale_zero_g)?;
        finite("start_time_s", step.start_time_s)?;
        if let Some(tol) = step.tolerance_g {
            finite("tolerance_g", tol)?;
        }
        self.append(&RecordBody::StepStart(step.clone()), time)?;
        self.open_step = Some(OpenStep { start: step, last_tick: None });
        Ok(())
    }

    /// Appends one tick of the open step to the sidecar (written at once, synced with the
    /// next record).
    pub fn tick(&mut self, tick: &Tick) -> Result<()> {
        let Some(open) = &mut self.open_step else {
            return Err(AuditError::OutOfOrder("tick while no step is open".into()));
        };
        if let Some((field, value)) = tick.non_finite() {
            return Err(AuditError::NonFinite { field, value });
        }
        let mut line = serde_json::to_vec(&TraceLine { step: open.start.index, tick: *tick })?;
        line.push(b'\n');
        if self.failed {
            return Err(AuditError::WriterFailed { path: self.trace_path.clone() });
        }
        if let Err(e) = self.trace.write_all(&line) {
            self.failed = true;
            return Err(AuditError::io(&self.trace_path, e));
        }
        self.trace_hasher.update(&line);
        self.trace_bytes += line.len() as u64;
        open.last_tick = Some(*tick);
        Ok(())
    }

    /// The mass the open step has dispensed by its latest tick, if there is one.
    pub fn dispensed_g(&self) -> Option<f64> {
        let open = self.open_step.as_ref()?;
        let tick = open.last_tick?;
        Some(open.start.prior_dispensed_g + tick.reading_g - open.start.scale_zero_g)
    }

    /// Writes a synced progress record from the open step's latest tick (call it every few
    /// ticks, e.g. each second: a power cut then loses at most that much of the trace).
    /// Does nothing when the step has no tick yet.
    pub fn progress(&mut self, time: AuditTime) -> Result<()> {
        let Some(open) = &self.open_step else {
            return Err(AuditError::OutOfOrder("progress while no step is open".into()));
        };
        let (Some(tick), Some(dispensed_g)) = (open.last_tick, self.dispensed_g()) else {
            return Ok(());
        };
        let body = Progress {
            index: open.start.index,
            time_s: tick.time_s,
            reading_g: tick.reading_g,
            dispensed_g,
        };
        self.append(&RecordBody::Progress(body), time)
    }

    /// Closes the open step with its result (synced).
    pub fn step_end(&mut self, end: StepEnd, time: AuditTime) -> Result<()> {
        match &self.open_step {
            Some(open) if open.start.index == end.index => {}
            Some(open) => {
                return Err(AuditError::OutOfOrder(format!(
                    "step_end of step {} while step {} is open",
                    end.index, open.start.index
                )))
            }
            None => {
                return Err(AuditError::OutOfOrder(format!(
                    "step_end of step {} that is not open",
                    end.index
                )))
            }
        }
        for (field, value) in [
            ("target_g", end.target_g),
            ("final_g", end.final_g),
            ("error_g", end.error_g),
            ("overshoot_g", end.overshoot_g),
            ("undershoot_g", end.undershoot_g),
            ("duration_s", end.duration_s),
        ] {
            finite(field, value)?;
        }
        self.append(&RecordBody::StepEnd(end), time)?;
        self.open_step = None;
        Ok(())
    }

    /// Records an abort (synced); closes the open step, whose index it must name.
    pub fn abort(&mut self, abort: Abort, time: AuditTime) -> Result<()> {
        let open = self.open_step.as_ref().map(|s| s.start.index);
        if open.is_some() && abort.step_index != open {
            return Err(AuditError::OutOfOrder(format!(
                "abort names step {:?} while step {:?} is open",
                abort.step_index, open
            )));
        }
        finite("dispensed_g", abort.dispensed_g)?;
        self.append(&RecordBody::Abort(abort), time)?;
        self.open_step = None;
        Ok(())
    }

    /// Closes the run (synced) and returns the head of the chain. No step may be open.
    pub fn run_end(mut self, end: RunEnd, time: AuditTime) -> Result<String> {
        if let Some(open) = &self.open_step {
            return Err(AuditError::OutOfOrder(format!(
                "run_end while step {} is open",
                open.start.index
            )));
        }
        self.append(&RecordBody::RunEnd(end), time)?;
        Ok(self.prev_sha256)
    }

    /// Syncs the trace, seals and writes one record, and syncs the audit.
    fn append(&mut self, body: &RecordBody, time: AuditTime) -> Result<()> {
        if self.failed {
            return Err(AuditError::WriterFailed { path: self.audit_path.clone() });
        }
        let result = self.append_unchecked(body, time);
        self.failed = result.is_err();
        result
    }

    fn append_unchecked(&mut self, body: &RecordBody, time: AuditTime) -> Result<()> {
        if self.trace_synced_bytes != self.trace_bytes {
            self.trace.sync_data().map_err(|e| AuditError::io(&self.trace_path, e))?;
            self.trace_synced_bytes = self.trace_bytes;
        }
        let checkpoint = TraceCheckpoint {
            file: self.trace_name.clone(),
            bytes: self.trace_bytes,
            sha256: hex::encode(self.trace_hasher.clone().finalize()),
        };
        let (mut line, hash) = seal(self.next_seq, time, &self.prev_sha256, body, &checkpoint)?;
        line.push('\n');
        self.audit.write_all(line.as_bytes()).map_err(|e| AuditError::io(&self.audit_path, e))?;
        self.audit.sync_data().map_err(|e| AuditError::io(&self.audit_path, e))?;
        self.next_seq += 1;
        self.prev_sha256 = hash;
        Ok(())
    }
}

/// Whether the trail's last record is a run_end of an aborted run.
fn ended_on_abort(log: &AuditLog) -> bool {
    matches!(
        log.records.last().map(|(_, r)| &r.body),
        Some(RecordBody::RunEnd(end)) if end.outcome == super::record::RunOutcome::Aborted
    )
}
