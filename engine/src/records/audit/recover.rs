//! [`recover`]: what an interrupted run had done, so that a resume pours nothing twice.
//!
//! Finished steps are those with a step_end. For the step that was open at the crash, the
//! mass dispensed so far is the latest evidence of either kind: the last tick of that attempt
//! in the trace (`prior_dispensed_g + reading_g - scale_zero_g`), or the last synced progress
//! record (which survives even if the unsynced end of the trace does not), or, with neither,
//! the `prior_dispensed_g` it started with.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::record::{Abort, RecordBody, RunStart, StepKind, StepOutcome, StepStart};
use super::verify::{AuditLog, Verdict};
use super::{AuditError, Result};

/// A step with a step_end.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FinishedStep {
    pub index: usize,
    /// `None` when the trail holds no start of the step.
    pub kind: Option<StepKind>,
    pub target_g: f64,
    pub final_g: f64,
    pub outcome: StepOutcome,
}

/// Where the dispensed mass of an interrupted step comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum DispensedEvidence {
    /// The last tick of the step in the trace, at station time `time_s`.
    TraceTick { time_s: f64 },
    /// The last progress record, seq `seq`.
    Progress { seq: u64, time_s: f64 },
    /// A resume record that closed the step (seq `seq`).
    Resume { seq: u64 },
    /// The abort record that closed the step (seq `seq`).
    Abort { seq: u64 },
    /// No tick yet: what the step started with.
    StepStart,
}

/// The step that was open when the run stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InterruptedStep {
    pub index: usize,
    /// The latest attempt's step_start (what the step is, how it counted its mass); `None`
    /// when the trail holds none for it.
    pub start: Option<StepStart>,
    /// Mass of the step dispensed in all its attempts so far.
    pub dispensed_g: f64,
    pub evidence: DispensedEvidence,
}

/// Where an attempt of a pour counted its mass from: a resume continues from the same
/// baseline, since the balance kept everything that landed, including mass that landed
/// after the last recorded tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AttemptBasis {
    /// Mass dispensed before the attempt, grams.
    pub prior_dispensed_g: f64,
    /// The balance reading the attempt counted from, grams.
    pub scale_zero_g: f64,
}

impl InterruptedStep {
    /// The step's whole target mass (0 when the trail holds no start of it).
    pub fn target_g(&self) -> f64 {
        self.start.as_ref().map_or(0.0, |s| s.target_g)
    }

    /// How the latest attempt counted its mass.
    pub fn attempt(&self) -> Option<AttemptBasis> {
        self.start.as_ref().map(|s| AttemptBasis {
            prior_dispensed_g: s.prior_dispensed_g,
            scale_zero_g: s.scale_zero_g,
        })
    }

    /// What is left to pour (never negative).
    pub fn remaining_g(&self) -> f64 {
        (self.target_g() - self.dispensed_g).max(0.0)
    }
}

/// What an audit trail says a run has done.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunState {
    pub audit_file: PathBuf,
    pub run: RunStart,
    pub finished: Vec<FinishedStep>,
    pub interrupted: Option<InterruptedStep>,
    pub abort: Option<Abort>,
    /// The pour the last abort closed, with how its attempt counted: a resume continues
    /// it as it continues an interrupted one (the balance kept what landed).
    pub aborted: Option<InterruptedStep>,
    pub closed: bool,
    pub verdict: Verdict,
    /// The first recipe step neither finished nor interrupted (resume continues with the
    /// interrupted one, then this).
    pub next_step_index: usize,
}

/// Reads, verifies and summarises a trail. Refuses one that does not verify.
pub fn recover(path: &Path) -> Result<RunState> {
    let log = AuditLog::read(path)?;
    if log.report.verdict == Verdict::Tampered {
        return Err(AuditError::Tampered {
            path: path.to_path_buf(),
            summary: log.report.summary(),
        });
    }
    state_of(&log)
}

struct Attempt<'a> {
    start: &'a StepStart,
    trace_from: u64,
    best: (f64, f64, DispensedEvidence),
}

pub(crate) fn state_of(log: &AuditLog) -> Result<RunState> {
    let path = log.report.audit_file.clone();
    let run =
        log.run_start().cloned().ok_or_else(|| AuditError::NoRunStart { path: path.clone() })?;
    let mut finished: Vec<FinishedStep> = Vec::new();
    let mut attempt: Option<Attempt> = None;
    let mut interrupted = None;
    let mut abort = None;
    let mut aborted: Option<InterruptedStep> = None;
    let mut kinds = std::collections::HashMap::new();
    for (_, rec) in &log.records {
        match &rec.body {
            RecordBody::StepStart(start) => {
                kinds.insert(start.index, start.kind);
                interrupted = None;
                aborted = None;
                let best =
                    (f64::NEG_INFINITY, start.prior_dispensed_g, DispensedEvidence::StepStart);
                attempt = Some(Attempt { start, trace_from: rec.trace.bytes, best });
            }
            RecordBody::Progress(p) => {
                if let Some(a) = attempt.as_mut().filter(|a| a.start.index == p.index) {
                    a.best = (
                        p.time_s,
                        p.dispensed_g,
                        DispensedEvidence::Progress { seq: rec.seq, time_s: p.time_s },
                    );
                }
            }
            RecordBody::StepEnd(end) => {
                attempt = None;
                aborted = None;
                finished.retain(|f| f.index != end.index);
                finished.push(FinishedStep {
                    index: end.index,
                    kind: kinds.get(&end.index).copied(),
                    target_g: end.target_g,
                    final_g: end.final_g,
                    outcome: end.outcome,
                });
            }
            RecordBody::Abort(a) => {
                let closed = attempt.take();
                abort = Some(a.clone());
                aborted = match (a.step_index, closed) {
                    (Some(index), Some(open)) if open.start.index == index => {
                        Some(interrupted_from(
                            index,
                            Some(open.start),
                            a.dispensed_g,
                            DispensedEvidence::Abort { seq: rec.seq },
                        ))
                    }
                    _ => None,
                };
            }
            RecordBody::Resume(r) => {
                // The resume closed the open step; it stays interrupted until restarted.
                let closed = attempt.take();
                if let (Some(index), Some(dispensed_g)) = (r.interrupted_step, r.dispensed_g) {
                    let evidence = DispensedEvidence::Resume { seq: rec.seq };
                    interrupted = match (closed, interrupted.take()) {
                        (Some(a), _) => {
                            Some(interrupted_from(index, Some(a.start), dispensed_g, evidence))
                        }
                        // Resumed twice without restarting the step: keep what is known of it.
                        (None, Some(prev)) if prev.index == index => {
                            Some(InterruptedStep { dispensed_g, evidence, ..prev })
                        }
                        // Resumed after an abort: the aborted attempt's basis goes on.
                        (None, None) if aborted.as_ref().is_some_and(|a| a.index == index) => {
                            aborted.take().map(|prev| InterruptedStep {
                                dispensed_g,
                                evidence,
                                ..prev
                            })
                        }
                        (None, _) => Some(interrupted_from(index, None, dispensed_g, evidence)),
                    };
                }
            }
            RecordBody::RunStart(_) | RecordBody::RunEnd(_) => {}
        }
    }
    if let Some(mut a) = attempt {
        for entry in log.ticks() {
            let tick = entry.line.tick;
            if entry.offset >= a.trace_from
                && entry.line.step == a.start.index
                && tick.time_s >= a.best.0
            {
                let dispensed = a.start.prior_dispensed_g + tick.reading_g - a.start.scale_zero_g;
                a.best =
                    (tick.time_s, dispensed, DispensedEvidence::TraceTick { time_s: tick.time_s });
            }
        }
        interrupted = Some(interrupted_from(a.start.index, Some(a.start), a.best.1, a.best.2));
    }
    let next_step_index = match &interrupted {
        Some(i) => i.index,
        None => finished.iter().map(|f| f.index + 1).max().unwrap_or(0),
    };
    finished.sort_by_key(|f| f.index);
    Ok(RunState {
        audit_file: path,
        run,
        finished,
        interrupted,
        abort,
        aborted,
        closed: log.report.closed,
        verdict: log.report.verdict,
        next_step_index,
    })
}

fn interrupted_from(
    index: usize,
    start: Option<&StepStart>,
    dispensed_g: f64,
    evidence: DispensedEvidence,
) -> InterruptedStep {
    InterruptedStep { index, start: start.cloned(), dispensed_g, evidence }
}
