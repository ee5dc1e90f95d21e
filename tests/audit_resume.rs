//! Crash and resume at the level of the audit API: what a SIGKILL mid-step leaves, what
//! `recover` makes of it, and that `reopen_for_resume` appends without destroying a byte.
//! (The end-to-end test that kills `quama-dose run` belongs to the run loop.)

mod audit_support;

use std::path::Path;

use audit_support::*;
use quama_engine::records::audit::{
    recover, verify, Abort, AuditError, AuditWriter, DispensedEvidence, Problem, ResumeContext,
    RunEnd, RunOutcome, StepEnd, StepOutcome, StepStart, Verdict,
};

const N: usize = INTERRUPTED_TICKS;

fn ctx() -> ResumeContext {
    ResumeContext {
        operator: "bob".into(),
        host: "lab-3".into(),
        software_version: "quama-dose 0.1.0".into(),
    }
}

/// What a crash while writing the next record leaves: the first bytes of a record line.
fn tear(path: &Path) -> Vec<u8> {
    let mut bytes = std::fs::read(path).unwrap();
    bytes.extend_from_slice(br#"{"seq":9,"time":"2026-12-13T03:58:30.000Z","prev":"ab"#);
    std::fs::write(path, &bytes).unwrap();
    bytes
}

#[test]
fn a_crash_mid_step_verifies_open_and_recovers_the_dispensed_mass_from_the_trace() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last_reading) = interrupted_run(dir.path(), "crash");
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Open, "{}", report.summary());
    let trace = report.trace.clone().unwrap();
    assert!(trace.bytes > trace.sealed_bytes, "ticks after the progress record are unsealed");
    assert_eq!(report.open_step, Some(1));
    assert!(
        report.summary().contains("Step 2 was running (started, no end). The trace holds"),
        "{}",
        report.summary()
    );
    assert!(report.summary().contains("not yet sealed"));

    let state = recover(&path).unwrap();
    assert_eq!(state.finished.len(), 1);
    assert_eq!(state.finished[0].index, 0);
    assert_eq!(state.finished[0].final_g, 15.2);
    let interrupted = state.interrupted.unwrap();
    assert_eq!(interrupted.index, 1);
    assert_eq!(interrupted.dispensed_g, last_reading);
    assert_eq!(interrupted.evidence, DispensedEvidence::TraceTick { time_s: 100.0 + 2.4 });
    assert!((interrupted.remaining_g() - (5.0 - last_reading)).abs() < 1e-12);
    assert_eq!(state.next_step_index, 1);
}

#[test]
fn without_the_unsealed_ticks_the_progress_record_still_gives_the_mass() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = interrupted_run(dir.path(), "crash");
    // A power cut loses the trace after its last sync (the progress record's checkpoint).
    let sealed = verify(&path).unwrap().trace.unwrap().sealed_bytes as usize;
    let trace = dir.path().join("crash.trace.jsonl");
    let bytes = std::fs::read(&trace).unwrap();
    std::fs::write(&trace, &bytes[..sealed]).unwrap();
    let state = recover(&path).unwrap();
    let interrupted = state.interrupted.unwrap();
    let (target_g, over_g) = target(1);
    assert_eq!(interrupted.dispensed_g, tick(1, 19, N, target_g, over_g).reading_g);
    assert!(matches!(
        interrupted.evidence,
        DispensedEvidence::TraceTick { .. } | DispensedEvidence::Progress { .. }
    ));
}

#[test]
fn a_torn_tail_is_reported_and_resume_keeps_every_byte() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last_reading) = interrupted_run(dir.path(), "crash");
    let before = tear(&path);
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::TornTail, "{}", report.summary());
    let torn = report.torn_tail.clone().unwrap();

    let (mut w, state) = AuditWriter::reopen_for_resume(&path, ctx(), at(30.0)).unwrap();
    assert_eq!(state.interrupted.as_ref().map(|i| i.dispensed_g), Some(last_reading));
    let after = std::fs::read(&path).unwrap();
    assert_eq!(&after[..before.len()], &before[..], "nothing written before is changed");
    assert_eq!(after[before.len()], b'\n', "the torn line is terminated, then the resume follows");

    let mid = verify(&path).unwrap();
    assert_eq!(mid.verdict, Verdict::Open, "{}", mid.summary());
    assert_eq!(mid.resolved_torn_lines, vec![torn.line]);
    assert_eq!(mid.resumes, 1);

    // The run loop starts the interrupted step again for the remainder, then goes on.
    let (target_g, over_g) = target(1);
    let zero_g = last_reading; // the balance was not tared: it still holds what was poured
    let mut again = step(1, target_g);
    again.prior_dispensed_g = last_reading;
    again.scale_zero_g = zero_g;
    w.step_start(again, at(31.0)).unwrap();
    let final_g = target_g + over_g;
    for i in 0..5 {
        let mut t = tick(1, i, 5, final_g - last_reading, 0.0);
        t.reading_g += zero_g;
        w.tick(&t).unwrap();
    }
    assert!((w.dispensed_g().unwrap() - final_g).abs() < 1e-9);
    w.step_end(StepEnd::measured(1, target_g, final_g, Some(0.5), 3.0, "pd"), at(33.0)).unwrap();
    write_step(&mut w, 2, N, 10);
    w.run_end(RunEnd { outcome: RunOutcome::Completed, steps_completed: 3 }, at(50.0)).unwrap();

    let end = verify(&path).unwrap();
    assert_eq!(end.verdict, Verdict::Intact, "{}", end.summary());
    assert_eq!(end.resolved_torn_lines, vec![torn.line]);
    let state = recover(&path).unwrap();
    assert!(state.closed);
    let finals: Vec<(usize, f64, StepOutcome)> =
        state.finished.iter().map(|f| (f.index, f.final_g, f.outcome)).collect();
    assert_eq!(
        finals,
        vec![
            (0, 15.2, StepOutcome::WithinTolerance),
            (1, 4.2, StepOutcome::OutOfTolerance),
            (2, 20.35, StepOutcome::WithinTolerance)
        ]
    );
}

#[test]
fn a_resume_record_whose_torn_bytes_were_removed_is_tampering() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = interrupted_run(dir.path(), "crash");
    tear(&path);
    let (w, _) = AuditWriter::reopen_for_resume(&path, ctx(), at(30.0)).unwrap();
    drop(w);
    let mut lines = read_lines(&path);
    let torn_index = lines.len() - 2;
    lines.remove(torn_index);
    write_lines(&path, &lines);
    let report = verify(&path).unwrap();
    assert_eq!(report.problems, vec![Problem::TornTailMissing { line: torn_index + 1, seq: 9 }]);
}

#[test]
fn a_torn_trace_line_is_terminated_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last_reading) = interrupted_run(dir.path(), "crash");
    let trace = dir.path().join("crash.trace.jsonl");
    let mut bytes = std::fs::read(&trace).unwrap();
    bytes.extend_from_slice(br#"{"step":1,"time_s":102.5,"read"#);
    std::fs::write(&trace, &bytes).unwrap();
    let state = recover(&path).unwrap();
    assert_eq!(state.interrupted.unwrap().dispensed_g, last_reading, "the torn tick is ignored");
    let (w, _) = AuditWriter::reopen_for_resume(&path, ctx(), at(30.0)).unwrap();
    drop(w);
    let lines = read_lines(&path);
    let resume: serde_json::Value = serde_json::from_str(lines.last().unwrap()).unwrap();
    assert_eq!(resume["record"], "resume");
    assert_eq!(resume["trace_torn_bytes"], 30);
    assert_eq!(resume["interrupted_step"], 1);
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Open, "{}", report.summary());
    let trace_status = report.trace.unwrap();
    assert_eq!(trace_status.sealed_bytes, trace_status.bytes);
}

#[test]
fn resume_twice_without_progress_keeps_the_interrupted_step() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last_reading) = interrupted_run(dir.path(), "crash");
    drop(AuditWriter::reopen_for_resume(&path, ctx(), at(30.0)).unwrap());
    let (_w, state) = AuditWriter::reopen_for_resume(&path, ctx(), at(40.0)).unwrap();
    let interrupted = state.interrupted.unwrap();
    assert_eq!(
        (interrupted.index, interrupted.dispensed_g, interrupted.target_g()),
        (1, last_reading, 5.0)
    );
    assert_eq!(verify(&path).unwrap().resumes, 2);
}

#[test]
fn resume_refuses_closed_and_tampered_trails() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "done", 2, 10);
    assert!(matches!(
        AuditWriter::reopen_for_resume(&path, ctx(), at(1.0)),
        Err(AuditError::AlreadyClosed { .. })
    ));
    let (path, _) = interrupted_run(dir.path(), "crash");
    let mut lines = read_lines(&path);
    let end = lines.iter().position(|l| l.contains("\"record\":\"step_end\"")).unwrap();
    lines[end] = lines[end].replace("\"final_g\":15.2,", "\"final_g\":15.0,");
    write_lines(&path, &lines);
    assert!(matches!(
        AuditWriter::reopen_for_resume(&path, ctx(), at(1.0)),
        Err(AuditError::Tampered { .. })
    ));
    assert!(matches!(recover(&path), Err(AuditError::Tampered { .. })));
}

#[test]
fn an_abort_closes_the_step_and_is_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = AuditWriter::create(dir.path(), run_start("ab"), at(0.0)).unwrap();
    w.step_start(step(0, 15.0), at(1.0)).unwrap();
    w.tick(&tick(0, 3, 10, 15.0, 0.0)).unwrap();
    let abort = Abort {
        step_index: Some(0),
        reason: "scale frozen".into(),
        dispensed_g: w.dispensed_g().unwrap(),
        ..Default::default()
    };
    w.abort(abort.clone(), at(2.0)).unwrap();
    w.run_end(RunEnd { outcome: RunOutcome::Aborted, steps_completed: 0 }, at(3.0)).unwrap();
    let path = dir.path().join("ab.audit.jsonl");
    assert_eq!(verify(&path).unwrap().verdict, Verdict::Intact);
    let state = recover(&path).unwrap();
    assert_eq!(state.abort, Some(abort));
    assert!(state.interrupted.is_none());
}

#[test]
fn the_writer_refuses_calls_out_of_order_and_bad_values() {
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        AuditWriter::create(dir.path(), run_start("../escape"), at(0.0)),
        Err(AuditError::InvalidRunId(_))
    ));
    let mut w = AuditWriter::create(dir.path(), run_start("order"), at(0.0)).unwrap();
    // A second run with the same id never overwrites the first: it gets the next free id.
    let second = AuditWriter::create(dir.path(), run_start("order"), at(0.0)).unwrap();
    assert!(second.audit_path().ends_with("order-2.audit.jsonl"));
    drop(second);
    assert!(matches!(w.tick(&tick(0, 0, 2, 1.0, 0.0)), Err(AuditError::OutOfOrder(_))));
    let bad = StepStart { target_g: f64::NAN, ..step(0, 1.0) };
    assert!(matches!(
        w.step_start(bad, at(1.0)),
        Err(AuditError::NonFinite { field: "target_g", .. })
    ));
    w.step_start(step(0, 1.0), at(1.0)).unwrap();
    assert!(matches!(w.step_start(step(1, 1.0), at(1.0)), Err(AuditError::OutOfOrder(_))));
    let mut t = tick(0, 0, 2, 1.0, 0.0);
    t.pose[2] = f64::INFINITY;
    assert!(matches!(w.tick(&t), Err(AuditError::NonFinite { field: "pose", .. })));
    let wrong = StepEnd::measured(3, 1.0, 1.0, None, 1.0, "pd");
    assert!(matches!(w.step_end(wrong, at(2.0)), Err(AuditError::OutOfOrder(_))));
    // Nothing refused was written: the trail still verifies.
    let path = w.audit_path().to_path_buf();
    assert!(matches!(
        w.run_end(RunEnd { outcome: RunOutcome::Completed, steps_completed: 0 }, at(3.0)),
        Err(AuditError::OutOfOrder(_))
    ));
    let report = verify(&path).unwrap();
    assert_eq!((report.verdict, report.records), (Verdict::Open, 2));
}

#[test]
fn a_crash_while_writing_the_run_start_leaves_a_torn_tail_that_cannot_be_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "early", 1, 5);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..100]).unwrap();
    std::fs::write(dir.path().join("early.trace.jsonl"), b"").unwrap(); // no tick yet then
    let report = verify(&path).unwrap();
    assert_eq!((report.verdict, report.records), (Verdict::TornTail, 0));
    assert!(matches!(
        AuditWriter::reopen_for_resume(&path, ctx(), at(1.0)),
        Err(AuditError::NoRunStart { .. })
    ));
}

#[test]
fn a_whole_last_record_without_its_newline_counts_and_resume_terminates_it() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = interrupted_run(dir.path(), "crash");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
    let report = verify(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Open);
    assert!(report.missing_final_newline);
    let records = report.records;
    drop(AuditWriter::reopen_for_resume(&path, ctx(), at(1.0)).unwrap());
    let after = verify(&path).unwrap();
    assert_eq!(
        (after.verdict, after.records, after.missing_final_newline),
        (Verdict::Open, records + 1, false)
    );
    assert_eq!(after.problems, vec![]);
}

#[test]
fn a_run_still_being_written_cannot_be_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = AuditWriter::create(dir.path(), run_start("live"), at(0.0)).unwrap();
    w.step_start(step(0, 5.0), at(1.0)).unwrap();
    let path = w.audit_path().to_path_buf();
    assert!(matches!(
        AuditWriter::reopen_for_resume(&path, ctx(), at(2.0)),
        Err(AuditError::InUse { .. })
    ));
    drop(w); // as when the process dies: the lock goes with it
    let (_w, state) = AuditWriter::reopen_for_resume(&path, ctx(), at(3.0)).unwrap();
    assert_eq!(state.interrupted.map(|i| i.index), Some(0));
}
