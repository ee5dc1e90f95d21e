//! The records of an audit trail and how one line is sealed and unsealed.
//!
//! A record is one JSON object on one line:
//!
//! ```text
//! {"seq":3,"time":"2026-12-13T04:00:01.250Z","prev":"<64 hex>","record":"step_end",...,
//!  "trace":{"file":"r1.trace.jsonl","bytes":5120,"sha256":"<64 hex>"},"sha256":"<64 hex>"}
//! ```
//!
//! `sha256` is the SHA-256 of the exact bytes of the line with its `,"sha256":"..."` member
//! removed (that is, of the object as first serialised, ending in `}`); `prev` is the `sha256`
//! of the record before (the first record chains from [`GENESIS_SHA256`]). Hashing the bytes
//! as written, rather than a re-serialisation of parsed values, means no canonical-JSON rules
//! are needed: any changed byte changes the hash. `trace` is a checkpoint of the per-tick
//! sidecar: its length and the SHA-256 of all its bytes so far, so every record also seals
//! the trace written before it.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::time::AuditTime;

/// `prev` of the first record of every trail: 64 zeros.
pub const GENESIS_SHA256: &str = "0000000000000000000000000000000000000000000000000000000000000000";

/// Version of the record format, written into the run_start record.
pub const FORMAT_VERSION: u32 = 1;

/// A file that a run depended on, by path and full-content SHA-256 (hex).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileHash {
    pub path: String,
    pub sha256: String,
}

impl FileHash {
    pub fn of_bytes(path: impl Into<String>, bytes: &[u8]) -> Self {
        FileHash { path: path.into(), sha256: sha256_hex(bytes) }
    }

    /// Reads the whole file (at most [`super::error::MAX_FILE_BYTES`]) and hashes it.
    pub fn of_file(path: &std::path::Path) -> super::Result<Self> {
        let bytes = super::error::read_capped(path, super::error::MAX_FILE_BYTES)?;
        Ok(FileHash::of_bytes(path.display().to_string(), &bytes))
    }
}

/// The station a run used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationInfo {
    /// Human-readable: "simulated station (seed 7)", "xArm 6 at 192.168.1.20 + XS205".
    pub description: String,
    /// The station file, when there is one.
    pub file: Option<FileHash>,
    /// The balance's readability, g (exports round masses to it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution_g: Option<f64>,
}

/// The controller of a run, as it reported itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerInfo {
    pub name: String,
    pub version: String,
    /// Its settings (gains, thresholds) as JSON.
    #[serde(default)]
    pub parameters: serde_json::Value,
}

/// What a run was started with: everything needed to say months later what ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStart {
    /// Names the audit and trace files: letters, digits, `.`, `_`, `-`.
    pub run_id: String,
    pub recipe: FileHash,
    /// Run parameters as given (controller, seed, overrides...).
    pub parameters: serde_json::Value,
    pub station: StationInfo,
    /// Material and container profiles used.
    pub profiles: Vec<FileHash>,
    /// Model weight files used (empty for controllers without learned models).
    pub model_weights: Vec<FileHash>,
    /// The controller that poured: its name, code version and settings (absent in trails
    /// written before controllers reported their provenance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerInfo>,
    pub software_version: String,
    /// From `--operator` or the login name; resolved by the binary.
    pub operator: String,
    pub host: String,
}

/// The kind of a plan step; recorded by its name (`"pour"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    Pour,
    Wait,
    Tare,
}

impl StepKind {
    pub fn of(step: &crate::language::plan::PlanStep) -> StepKind {
        use crate::language::plan::PlanStep;
        match step {
            PlanStep::Pour(_) => StepKind::Pour,
            PlanStep::Wait { .. } => StepKind::Wait,
            PlanStep::Tare => StepKind::Tare,
        }
    }

    /// The name the audit trail's step records carry.
    pub fn as_str(self) -> &'static str {
        match self {
            StepKind::Pour => "pour",
            StepKind::Wait => "wait",
            StepKind::Tare => "tare",
        }
    }
}

impl std::fmt::Display for StepKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Opens a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepStart {
    /// Index of the step in the recipe, from 0. A resumed step repeats its index.
    pub index: usize,
    /// The recipe's step kind, recorded by its name: "pour", "wait", "tare".
    pub kind: StepKind,
    /// The step's whole target mass (0 for steps that pour nothing).
    pub target_g: f64,
    pub tolerance_g: Option<f64>,
    pub material: Option<String>,
    /// The source container's slot or name.
    pub source: Option<String>,
    /// Mass of this step dispensed before an interruption (0 unless resumed): the step pours
    /// only `target_g - prior_dispensed_g` now.
    #[serde(default)]
    pub prior_dispensed_g: f64,
    /// Balance reading at the start of this attempt: the mass dispensed so far is
    /// `prior_dispensed_g + reading_g - scale_zero_g` (0 when the balance was tared).
    #[serde(default)]
    pub scale_zero_g: f64,
    /// Station time at the start (the time base of the trace's `time_s`).
    pub start_time_s: f64,
}

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepOutcome {
    WithinTolerance,
    OutOfTolerance,
    /// The pour's time budget ran out; the step ended with its error.
    BudgetReached,
    Aborted,
}

impl StepOutcome {
    pub fn as_str(&self) -> &'static str {
        match self {
            StepOutcome::WithinTolerance => "within_tolerance",
            StepOutcome::OutOfTolerance => "out_of_tolerance",
            StepOutcome::BudgetReached => "budget_reached",
            StepOutcome::Aborted => "aborted",
        }
    }
}

/// Closes a step with its result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepEnd {
    pub index: usize,
    pub target_g: f64,
    pub final_g: f64,
    /// `final_g - target_g`.
    pub error_g: f64,
    /// `max(error_g, 0)`.
    pub overshoot_g: f64,
    /// `max(-error_g, 0)`.
    pub undershoot_g: f64,
    pub duration_s: f64,
    /// Controller and its identity ("quama (policy a1b2..., qpm c3d4...)", "pd").
    pub controller: String,
    pub outcome: StepOutcome,
}

impl StepEnd {
    /// The end of a step that ran to completion: error, over- and undershoot from the
    /// target and final masses, and the outcome from the tolerance (no tolerance: any final
    /// mass is within it).
    pub fn measured(
        index: usize,
        target_g: f64,
        final_g: f64,
        tolerance_g: Option<f64>,
        duration_s: f64,
        controller: impl Into<String>,
    ) -> Self {
        let error_g = final_g - target_g;
        let within = tolerance_g.is_none_or(|tol| error_g.abs() <= tol);
        StepEnd {
            index,
            target_g,
            final_g,
            error_g,
            overshoot_g: error_g.max(0.0),
            undershoot_g: (-error_g).max(0.0),
            duration_s,
            controller: controller.into(),
            outcome: if within {
                StepOutcome::WithinTolerance
            } else {
                StepOutcome::OutOfTolerance
            },
        }
    }
}

/// Mass dispensed so far by the open step, from its latest tick. Written by
/// [`super::AuditWriter::progress`] so that a crash loses at most the ticks since.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub index: usize,
    /// Station time of the tick.
    pub time_s: f64,
    pub reading_g: f64,
    pub dispensed_g: f64,
}

/// The run stopped early: the safety monitor, an error or the operator.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Abort {
    /// The step that was running, if any; that step is closed as aborted.
    pub step_index: Option<usize>,
    pub reason: String,
    /// Mass dispensed by that step so far.
    pub dispensed_g: f64,
    /// The reason's stable name (`frozen_scale`, `arm_fault`, `interrupted`, ...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// When and where the trip happened, and whether the container was righted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trip: Option<AbortTrip>,
}

/// A pour's trip: when it was detected and how righting the container went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AbortTrip {
    /// The phase it happened in (`approach`, `pour`, `right`, `settle`).
    pub phase: String,
    /// Station time of the detection, seconds.
    pub time_s: f64,
    /// The step's mass as the engine knew it at the detection, grams.
    pub dispensed_at_trip_g: f64,
    /// The largest flow the safety monitor allowed this container and material, g/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow_bound_g_per_s: Option<f64>,
    /// The arm reported the container upright afterwards.
    pub righted: bool,
    /// Seconds from the detection to upright (absent: not righted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upright_after_s: Option<f64>,
    /// The last tilt the arm reported, degrees (absent: it never answered).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_tilt_deg: Option<f64>,
    /// What went wrong while righting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub righting_problem: Option<String>,
}

/// Bytes of a line that a crash left incomplete; kept where they are in the file, and
/// described here so that the verifier can tell them from an edit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TornTail {
    /// 1-based line number of the torn bytes.
    pub line: usize,
    pub bytes: u64,
    /// SHA-256 of the torn bytes (without the newline the resume added).
    pub sha256: String,
    /// The torn bytes as text (invalid UTF-8 replaced), for a reader of the file.
    pub text: String,
}

/// A run resumed after an interruption.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Resume {
    pub torn_tail: Option<TornTail>,
    /// The step that was open at the interruption, closed by this record.
    pub interrupted_step: Option<usize>,
    /// Mass that step had dispensed, from its latest tick or progress record.
    pub dispensed_g: Option<f64>,
    /// Bytes of a torn trace line, terminated by this resume (0 if none).
    pub trace_torn_bytes: u64,
    pub operator: String,
    pub host: String,
    pub software_version: String,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunOutcome {
    Completed,
    Aborted,
}

/// Closes a run. Nothing may follow it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEnd {
    pub outcome: RunOutcome,
    pub steps_completed: usize,
}

/// The body of a record, tagged by `"record"`.
// A trail has one run_start among thousands of small records only while they are read
// back; boxing it would only add indirection to every match on the body.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "record", rename_all = "snake_case")]
pub enum RecordBody {
    RunStart(RunStartBody),
    StepStart(StepStart),
    Progress(Progress),
    StepEnd(StepEnd),
    Abort(Abort),
    Resume(Resume),
    RunEnd(RunEnd),
}

/// run_start as written: the caller's [`RunStart`] plus the format version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStartBody {
    pub format: u32,
    #[serde(flatten)]
    pub run: RunStart,
}

impl RecordBody {
    /// The `record` tag.
    pub fn name(&self) -> &'static str {
        match self {
            RecordBody::RunStart(_) => "run_start",
            RecordBody::StepStart(_) => "step_start",
            RecordBody::Progress(_) => "progress",
            RecordBody::StepEnd(_) => "step_end",
            RecordBody::Abort(_) => "abort",
            RecordBody::Resume(_) => "resume",
            RecordBody::RunEnd(_) => "run_end",
        }
    }
}

/// Length and cumulative SHA-256 of the trace sidecar at the time of a record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TraceCheckpoint {
    /// File name of the sidecar, in the audit file's folder.
    pub file: String,
    pub bytes: u64,
    /// SHA-256 of the first `bytes` bytes of the sidecar.
    pub sha256: String,
}

/// One record as read back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub seq: u64,
    pub time: AuditTime,
    pub prev: String,
    #[serde(flatten)]
    pub body: RecordBody,
    pub trace: TraceCheckpoint,
    pub sha256: String,
}

#[derive(Serialize)]
struct Unsealed<'a> {
    seq: u64,
    time: AuditTime,
    prev: &'a str,
    #[serde(flatten)]
    body: &'a RecordBody,
    trace: &'a TraceCheckpoint,
}

const SEAL_OPEN: &str = ",\"sha256\":\"";
/// `,"sha256":"` + 64 hex digits + `"}`.
const SEAL_LEN: usize = SEAL_OPEN.len() + 64 + 2;

/// Serialises and seals one record: the line (without newline) and its hash.
pub(crate) fn seal(
    seq: u64,
    time: AuditTime,
    prev: &str,
    body: &RecordBody,
    trace: &TraceCheckpoint,
) -> Result<(String, String), serde_json::Error> {
    let mut line = serde_json::to_string(&Unsealed { seq, time, prev, body, trace })?;
    let hash = sha256_hex(line.as_bytes());
    line.pop(); // the closing brace, re-added after the seal
    line.push_str(SEAL_OPEN);
    line.push_str(&hash);
    line.push_str("\"}");
    Ok((line, hash))
}

/// Why a line is not a sealed record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LineFault {
    NotUtf8,
    /// The line does not end in a `"sha256"` member.
    NoSeal,
    /// Sealed, but not a record: the JSON error.
    NotARecord(String),
}

impl std::fmt::Display for LineFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LineFault::NotUtf8 => write!(f, "not UTF-8"),
            LineFault::NoSeal => write!(f, "does not end in a sha256 seal"),
            LineFault::NotARecord(e) => write!(f, "not a record: {e}"),
        }
    }
}

/// A parsed line and whether its seal matches its bytes.
#[derive(Debug, Clone)]
pub(crate) struct ParsedLine {
    pub record: Record,
    pub seal_ok: bool,
}

/// Parses one line (without its newline) and checks its seal.
pub(crate) fn unseal(line: &[u8]) -> Result<ParsedLine, LineFault> {
    let text = std::str::from_utf8(line).map_err(|_| LineFault::NotUtf8)?;
    if text.len() < SEAL_LEN + 1
        || !text.ends_with("\"}")
        || !text.is_char_boundary(text.len() - SEAL_LEN)
        || !text[text.len() - SEAL_LEN..].starts_with(SEAL_OPEN)
    {
        return Err(LineFault::NoSeal);
    }
    let record: Record =
        serde_json::from_str(text).map_err(|e| LineFault::NotARecord(e.to_string()))?;
    let mut content = Vec::with_capacity(text.len() - SEAL_LEN + 1);
    content.extend_from_slice(&line[..line.len() - SEAL_LEN]);
    content.push(b'}');
    let seal_ok = sha256_hex(&content) == record.sha256
        && text[text.len() - SEAL_LEN + SEAL_OPEN.len()..text.len() - 2] == record.sha256;
    Ok(ParsedLine { record, seal_ok })
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checkpoint() -> TraceCheckpoint {
        TraceCheckpoint { file: "r.trace.jsonl".into(), bytes: 0, sha256: sha256_hex(b"") }
    }

    fn body() -> RecordBody {
        RecordBody::Progress(Progress { index: 2, time_s: 1.5, reading_g: 3.25, dispensed_g: 3.0 })
    }

    #[test]
    fn sealed_line_unseals_to_the_same_record() {
        let t = AuditTime::from_unix_ms(1_000);
        let (line, hash) = seal(4, t, GENESIS_SHA256, &body(), &checkpoint()).unwrap();
        assert!(line.starts_with(r#"{"seq":4,"time":"1970-01-01T00:00:01.000Z","prev":"000"#));
        assert!(line.contains(r#""record":"progress","index":2"#), "{line}");
        let back = unseal(line.as_bytes()).unwrap();
        assert!(back.seal_ok);
        assert_eq!(back.record.sha256, hash);
        assert_eq!(back.record.seq, 4);
        assert_eq!(back.record.body, body());
    }

    #[test]
    fn any_changed_byte_breaks_the_seal() {
        let t = AuditTime::from_unix_ms(1_000);
        let (line, _) = seal(4, t, GENESIS_SHA256, &body(), &checkpoint()).unwrap();
        let edited = line.replace("3.25", "3.26");
        let back = unseal(edited.as_bytes()).unwrap();
        assert!(!back.seal_ok);
        // Whitespace that leaves the JSON value equal still changes the bytes.
        let spaced = line.replacen(",\"index\"", ", \"index\"", 1);
        assert!(!unseal(spaced.as_bytes()).unwrap().seal_ok);
    }

    #[test]
    fn lines_without_a_seal_are_faults() {
        assert_eq!(unseal(b"{\"seq\":1}").unwrap_err(), LineFault::NoSeal);
        assert_eq!(unseal(&[0xff, 0xfe]).unwrap_err(), LineFault::NotUtf8);
        let t = AuditTime::from_unix_ms(1_000);
        let (line, _) = seal(4, t, GENESIS_SHA256, &body(), &checkpoint()).unwrap();
        assert_eq!(unseal(&line.as_bytes()[..line.len() - 10]).unwrap_err(), LineFault::NoSeal);
    }
}
