//! The per-tick trace sidecar: one JSON line per control tick, in its own file beside the
//! audit trail (`<run-id>.trace.jsonl`).
//!
//! Ticks come at 10 Hz, so they are not hash-chained one by one and not synced one by one:
//! each is written straight to the file (a SIGKILL loses none), and every audit record
//! carries a [`TraceCheckpoint`](super::TraceCheckpoint) - the trace's length and the
//! SHA-256 of all its bytes so far - after syncing it. The audit chain therefore seals the
//! trace up to its last record; only the ticks after the last record of an interrupted run
//! are unsealed, and the verifier says how many bytes those are.

use serde::{Deserialize, Serialize};

/// One control tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tick {
    /// Station time of the scale reading, seconds.
    pub time_s: f64,
    /// Balance reading, grams.
    pub reading_g: f64,
    /// The balance's stable flag.
    pub stable: bool,
    /// Measured end-effector pose: x, y, z (mm), roll, pitch, yaw (deg).
    pub pose: [f64; 6],
    /// Commanded end-effector pose, same order and units.
    pub action: [f64; 6],
    /// Pouring tilt (the pose's roll), degrees.
    pub tilt_deg: f64,
    /// How long the controller took to decide this tick, seconds (pour ticks with a
    /// planning clock only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planning_s: Option<f64>,
}

impl Tick {
    /// The first number that is not finite, named, if any: such a tick cannot be written.
    pub(crate) fn non_finite(&self) -> Option<(&'static str, f64)> {
        let scalars =
            [("time_s", self.time_s), ("reading_g", self.reading_g), ("tilt_deg", self.tilt_deg)];
        scalars
            .into_iter()
            .chain(self.pose.iter().map(|&v| ("pose", v)))
            .chain(self.action.iter().map(|&v| ("action", v)))
            .chain(self.planning_s.map(|v| ("planning_s", v)))
            .find(|(_, v)| !v.is_finite())
    }
}

/// One line of the sidecar: the tick and the step it belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceLine {
    pub step: usize,
    #[serde(flatten)]
    pub tick: Tick,
}

/// A parsed tick and the byte offset at which its line starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceEntry {
    pub offset: u64,
    pub line: TraceLine,
}

/// Parses the sidecar's complete lines; lines that do not parse (a torn one) are skipped.
pub fn parse_trace(bytes: &[u8]) -> Vec<TraceEntry> {
    let mut entries = Vec::new();
    let mut offset = 0usize;
    for chunk in bytes.split_inclusive(|&b| b == b'\n') {
        if chunk.ends_with(b"\n") {
            if let Ok(line) = serde_json::from_slice::<TraceLine>(&chunk[..chunk.len() - 1]) {
                entries.push(TraceEntry { offset: offset as u64, line });
            }
        }
        offset += chunk.len();
    }
    entries
}

/// The trace file's name for a run.
pub fn trace_file_name(run_id: &str) -> String {
    format!("{run_id}.trace.jsonl")
}

/// A run id from the start time and the recipe's name: `20261213T035817Z-vinaigrette`.
/// Characters a run id may not hold become `_`.
pub fn suggest_run_id(start: super::AuditTime, recipe_name: &str) -> String {
    let name: String = recipe_name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') { c } else { '_' })
        .collect();
    // Milliseconds, so that runs started within one second do not collide (the writer adds
    // a counter where two still do).
    let ms = start.unix_ms().rem_euclid(1000);
    let stamp = start.compact().replace('Z', &format!(".{ms:03}Z"));
    if name.is_empty() {
        stamp
    } else {
        format!("{stamp}-{name}")
    }
}

/// The audit file's name for a run.
pub fn audit_file_name(run_id: &str) -> String {
    format!("{run_id}.audit.jsonl")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_complete_lines_with_offsets_and_skips_a_torn_one() {
        let tick = Tick {
            time_s: 0.1,
            reading_g: 1.5,
            stable: false,
            pose: [0.0; 6],
            action: [1.0; 6],
            tilt_deg: 12.0,
            planning_s: Some(0.004),
        };
        let a = serde_json::to_string(&TraceLine { step: 0, tick }).unwrap();
        let b = serde_json::to_string(&TraceLine { step: 1, tick }).unwrap();
        let text = format!("{a}\n{b}\n{}", &a[..20]);
        let entries = parse_trace(text.as_bytes());
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[1].offset, a.len() as u64 + 1);
        assert_eq!(entries[1].line.step, 1);
        assert_eq!(entries[0].line.tick, tick);
    }

    #[test]
    fn suggested_run_ids_are_valid_file_names() {
        let t = super::super::AuditTime::from_unix_ms(951_827_696_789);
        assert_eq!(suggest_run_id(t, "vinaigrette"), "20000229T123456.789Z-vinaigrette");
        assert_eq!(suggest_run_id(t, "../a b"), "20000229T123456.789Z-.._a_b");
        assert_eq!(suggest_run_id(t, ""), "20000229T123456.789Z");
    }

    #[test]
    fn names_non_finite_fields() {
        let mut tick = Tick {
            time_s: 0.1,
            reading_g: 1.5,
            stable: true,
            pose: [0.0; 6],
            action: [0.0; 6],
            tilt_deg: 0.0,
            planning_s: None,
        };
        assert_eq!(tick.non_finite(), None);
        tick.action[3] = f64::NAN;
        assert_eq!(tick.non_finite().map(|(n, _)| n), Some("action"));
    }
}
