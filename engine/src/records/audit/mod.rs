//! The audit trail: a tamper-evident, append-only record of every run.
//!
//! One run writes two files in its folder: `<run-id>.audit.jsonl`, hash-chained records
//! (run_start, step_start, progress, step_end, abort, resume, run_end; see [`record`]), and
//! `<run-id>.trace.jsonl`, one line per control tick (see [`trace`]), sealed by checkpoints
//! in the records. [`AuditWriter`] writes them; [`verify()`] checks them; [`recover()`] says
//! what an interrupted run had done; [`export`] and [`steps`] turn them into tables.
//!
//! ```no_run
//! # use quama_engine::records::audit::*;
//! # fn demo(run: RunStart, t: AuditTime, tick: Tick) -> Result<()> {
//! let mut w = AuditWriter::create(std::path::Path::new("runs"), run, t)?;
//! w.step_start(StepStart { index: 0, kind: StepKind::Pour, target_g: 15.0, tolerance_g: Some(0.5),
//!     material: Some("water".into()), source: Some("A".into()), prior_dispensed_g: 0.0,
//!     scale_zero_g: 0.0, start_time_s: 0.0 }, t)?;
//! w.tick(&tick)?;
//! w.step_end(StepEnd::measured(0, 15.0, 15.2, Some(0.5), 12.5, "pd"), t)?;
//! let head = w.run_end(RunEnd { outcome: RunOutcome::Completed, steps_completed: 1 }, t)?;
//! # Ok(()) }
//! ```
//!
//! For the run loop:
//!
//! - Per step: [`AuditWriter::step_start`], then [`AuditWriter::tick`] on every tick, and
//!   [`AuditWriter::progress`] every 10 ticks or so (one synced record a second at 10 Hz,
//!   so a power cut loses at most a second of the trace; a killed process loses nothing),
//!   then [`AuditWriter::step_end`] (e.g. from [`StepEnd::measured`]) or
//!   [`AuditWriter::abort`]. Each returns only once the record is on disk.
//! - [`AuditWriter::run_end`] returns the chain head; print it, so it can be kept apart.
//! - To resume: [`AuditWriter::reopen_for_resume`] verifies the trail, refuses a tampered or
//!   closed one (and one another process still writes), appends a resume record and returns
//!   the [`RunState`]: skip `finished`, start `interrupted` again with
//!   `prior_dispensed_g = dispensed_g` (and `scale_zero_g` = the balance reading then, unless
//!   tared) so that it pours only [`InterruptedStep::remaining_g`], then carry on from
//!   `next_step_index`. Its `final_g` at the end is the step's whole mass.
//! - A SIGKILL leaves whole lines (each record and tick is one `write`), so `verify` then
//!   says [`Verdict::Open`] with the running step named; [`Verdict::TornTail`] needs a write
//!   cut short (power loss, full disk).
//!
//! Why so: the chain and the per-line seals make any edit, deletion, insertion or swap
//! visible without a database; JSON Lines stay readable with a text editor for decades;
//! syncing every step record means a step the operator saw finish is never lost; and
//! nothing is ever truncated or rewritten, not even after a crash (see [`writer`]). Times
//! are passed in: the engine never reads the wall clock.

pub mod error;
pub mod export;
pub mod record;
pub mod recover;
pub mod steps;
pub mod time;
pub mod trace;
pub mod verify;
pub mod writer;

pub use error::{read_capped, AuditError, Result, MAX_FILE_BYTES};
pub use record::{
    Abort, AbortTrip, ControllerInfo, FileHash, Progress, Record, RecordBody, Resume, RunEnd,
    RunOutcome, RunStart, StationInfo, StepEnd, StepKind, StepOutcome, StepStart, TornTail,
    TraceCheckpoint, GENESIS_SHA256,
};
pub use recover::{
    recover, AttemptBasis, DispensedEvidence, FinishedStep, InterruptedStep, RunState,
};
pub use steps::{step_rows, StepRow, StepStatus};
pub use time::AuditTime;
pub use trace::{suggest_run_id, Tick, TraceEntry, TraceLine};
pub use verify::{verify, AuditLog, Problem, TornLine, TraceStatus, Verdict, VerifyReport};
pub use writer::{AuditWriter, ResumeContext};
