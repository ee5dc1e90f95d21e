//! `verify` against each kind of tampering, each with its precise verdict, and against what
//! a crash leaves. The sample run has 8 lines: 1 run_start (seq 0), 2/3 step 0 start/end
//! (seq 1/2), 4/5 step 1 (seq 3/4), 6/7 step 2 (seq 5/6), 8 run_end (seq 7).

mod audit_support;

use audit_support::*;
use quama_engine::records::audit::{verify, Problem, Verdict};

fn sample() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "r1", 3, 20);
    (dir, path)
}

#[test]
fn an_untouched_run_is_intact() {
    let (_dir, path) = sample();
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Intact, "{}", report.summary());
    assert_eq!(report.problems, vec![]);
    assert_eq!(report.records, 8);
    assert_eq!(report.last_seq, Some(7));
    assert!(report.closed);
    let trace = report.trace.unwrap();
    assert!(trace.bytes > 0);
    assert_eq!(trace.sealed_bytes, trace.bytes, "the run_end seals the whole trace");
}

#[test]
fn an_edited_value_breaks_that_records_seal() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    assert!(lines[4].contains("\"final_g\":4.2,"), "{}", lines[4]);
    lines[4] = lines[4].replace("\"final_g\":4.2,", "\"final_g\":5.0,");
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Tampered);
    assert_eq!(report.problems, vec![Problem::Altered { line: 5, seq: 4 }]);
}

#[test]
fn an_edited_and_resealed_record_breaks_the_next_link() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines[4] = reseal(&lines[4].replace("\"final_g\":4.2,", "\"final_g\":5.0,"));
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(report.problems, vec![Problem::ChainBroken { line: 6, seq: 5 }]);
}

#[test]
fn a_deleted_line_leaves_a_gap_and_a_broken_link() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines.remove(3); // step_start of step 1, seq 3
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::SequenceGap { line: 4, expected: 3, found: 4 },
            Problem::ChainBroken { line: 4, seq: 4 },
        ]
    );
}

#[test]
fn an_inserted_line_sends_the_sequence_back() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    let copy = lines[2].clone(); // step_end of step 0, seq 2, replayed after line 5
    lines.insert(5, copy);
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::SequenceBack { line: 6, expected: 5, found: 2 },
            Problem::ChainBroken { line: 6, seq: 2 },
            Problem::ChainBroken { line: 7, seq: 5 },
            // The replayed record's trace checkpoint is older than the one before it.
            Problem::TraceBackwards { line: 6, seq: 2 },
        ]
    );
}

#[test]
fn a_forged_sealed_line_is_caught_by_sequence_and_chain() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    // A forger writes a new step_end that claims seq 5 and links to line 5, sealed properly.
    let forged = reseal(&lines[4].replace("\"seq\":4,", "\"seq\":5,"));
    lines.insert(5, forged);
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::ChainBroken { line: 6, seq: 5 },
            Problem::SequenceBack { line: 7, expected: 6, found: 5 },
            Problem::ChainBroken { line: 7, seq: 5 },
        ]
    );
}

#[test]
fn two_swapped_lines_break_order_and_links() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines.swap(3, 4);
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::SequenceGap { line: 4, expected: 3, found: 4 },
            Problem::ChainBroken { line: 4, seq: 4 },
            Problem::SequenceBack { line: 5, expected: 5, found: 3 },
            Problem::ChainBroken { line: 5, seq: 3 },
            Problem::ChainBroken { line: 6, seq: 5 },
            Problem::TraceBackwards { line: 5, seq: 3 },
        ]
    );
}

#[test]
fn cutting_the_run_end_is_reported_as_open_not_intact() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines.pop();
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Open);
    assert_eq!(report.problems, vec![]);
    assert!(!report.closed);
    assert_eq!((report.last_seq, report.last_record.as_deref()), (Some(6), Some("step_end")));
    let summary = report.summary();
    assert!(summary.contains("no run_end"), "{summary}");
    assert!(summary.contains("cannot be told from a crash"), "{summary}");
}

#[test]
fn cutting_whole_steps_is_caught_by_the_trace() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines.truncate(5); // keeps up to step 1's end; step 2 and the run_end are gone
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Tampered);
    assert_eq!(report.problems, vec![Problem::TraceBeyondAudit { step: 2 }]);
}

#[test]
fn a_torn_last_line_is_a_torn_tail_not_tampering() {
    let (_dir, path) = sample();
    let bytes = std::fs::read(&path).unwrap();
    let last_start = bytes[..bytes.len() - 1].iter().rposition(|&b| b == b'\n').unwrap() + 1;
    let cut = last_start + 40;
    std::fs::write(&path, &bytes[..cut]).unwrap();
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::TornTail, "{}", report.summary());
    assert_eq!(report.problems, vec![]);
    let torn = report.torn_tail.clone().unwrap();
    assert_eq!((torn.line, torn.bytes), (8, 40));
    assert_eq!(report.last_seq, Some(6));
    assert!(
        report
            .summary()
            .starts_with("torn tail: 7 records verify up to seq 6 (step_end); line 8 (40 bytes)"),
        "{}",
        report.summary()
    );
}

#[test]
fn a_garbled_line_in_the_middle_is_malformed() {
    let (_dir, path) = sample();
    let mut lines = read_lines(&path);
    lines[3] = lines[3][..50].to_string();
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::Malformed { line: 4, reason: "does not end in a sha256 seal".into() },
            Problem::SequenceGap { line: 5, expected: 3, found: 4 },
            Problem::ChainBroken { line: 5, seq: 4 },
        ]
    );
}

#[test]
fn an_edited_tick_fails_every_checkpoint_after_it() {
    let (dir, path) = sample();
    let trace = dir.path().join("r1.trace.jsonl");
    let text = std::fs::read_to_string(&trace).unwrap();
    // The 30th tick is step 1's 10th; its bytes are sealed by step 1's end and all later records.
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    // Change one digit of the reading, keeping the length.
    let at = lines[29].find("\"reading_g\":").unwrap() + "\"reading_g\":".len();
    let mut bytes = lines[29].clone().into_bytes();
    bytes[at] = if bytes[at] == b'9' { b'8' } else { b'9' };
    lines[29] = String::from_utf8(bytes).unwrap();
    write_lines(&trace, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(
        report.problems,
        vec![
            Problem::TraceAltered { line: 5, seq: 4 },
            Problem::TraceAltered { line: 6, seq: 5 },
            Problem::TraceAltered { line: 7, seq: 6 },
            Problem::TraceAltered { line: 8, seq: 7 },
        ]
    );
}

#[test]
fn ticks_appended_after_the_run_end_are_caught() {
    let (dir, path) = sample();
    let trace = dir.path().join("r1.trace.jsonl");
    let mut text = std::fs::read_to_string(&trace).unwrap();
    let first = text.lines().next().unwrap().to_string();
    text.push_str(&first);
    text.push('\n');
    std::fs::write(&trace, text).unwrap();
    let report = verify(&path).unwrap();
    assert_eq!(report.problems, vec![Problem::TraceAppended { bytes: first.len() as u64 + 1 }]);
}

#[test]
fn a_missing_trace_is_a_problem() {
    let (dir, path) = sample();
    std::fs::remove_file(dir.path().join("r1.trace.jsonl")).unwrap();
    let report = verify(&path).unwrap();
    assert_eq!(report.problems, vec![Problem::TraceMissing { file: "r1.trace.jsonl".into() }]);
}
