//! `quama-dose audit verify|show|export` through the binary: output and exit codes.

mod audit_support;

use std::process::{Command, Output};

use audit_support::*;

fn audit(args: &[&str]) -> Output {
    Command::new(bin()).arg("audit").args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn verify_exit_codes_follow_the_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "cli", 3, 10);
    let p = path.to_str().unwrap();
    let ok = audit(&["verify", p]);
    assert_eq!(ok.status.code(), Some(0));
    assert!(stdout(&ok).contains(": intact: 8 records"), "{}", stdout(&ok));

    // Torn tail: passes (a crash is not tampering), but not with --strict.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 30]).unwrap();
    let torn = audit(&["verify", p]);
    assert_eq!(torn.status.code(), Some(0));
    assert!(stdout(&torn).contains("torn tail: 7 records verify"), "{}", stdout(&torn));
    assert_eq!(audit(&["verify", "--strict", p]).status.code(), Some(3));

    let json = audit(&["verify", "--format", "json", p]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["verdict"], "torn_tail");
    assert_eq!(v["torn_tail"]["line"], 8);

    let mut lines = read_lines(&path);
    lines.truncate(7);
    lines.swap(1, 2);
    write_lines(&path, &lines);
    let bad = audit(&["verify", p]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stdout(&bad).contains("TAMPERED: "), "{}", stdout(&bad));
    assert!(
        stdout(&bad).contains("line 2: seq 2 where 1 was due: records 1..1 missing"),
        "{}",
        stdout(&bad)
    );
}

#[test]
fn show_prints_the_steps_as_a_table() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "show", 3, 10);
    let out = audit(&["show", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0));
    let text = stdout(&out);
    assert!(
        text.contains("run show  started 2026-12-13T03:58:17.000Z  operator alice  host lab-3"),
        "{text}"
    );
    let table: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("step") || l.chars().next().is_some_and(|c| c.is_ascii_digit()))
        .collect();
    assert_eq!(table.len(), 4, "{text}");
    let cols: Vec<&str> = table[2].split_whitespace().collect();
    assert_eq!(
        cols,
        [
            "2",
            "pour",
            "water",
            "A",
            "5.00",
            "4.20",
            "-0.80",
            "0.00",
            "0.80",
            "1.0",
            "pd",
            "out_of_tolerance"
        ]
    );
    assert!(text.contains("intact: 8 records"));
}

#[test]
fn export_writes_csv_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "exp", 3, 10);
    let p = path.to_str().unwrap();
    let csv = stdout(&audit(&["export", p, "--format", "csv"]));
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 4);
    assert!(rows[0].starts_with("step,kind,material,source,target_g,tolerance_g,final_g,error_g"));
    let cells: Vec<&str> = rows[3].split(',').collect();
    assert_eq!(&cells[..7], ["3", "pour", "water", "A", "20.00", "0.50", "20.35"]);

    let out = dir.path().join("exp.json");
    let status = audit(&["export", p, "--format", "json", "-o", out.to_str().unwrap()]).status;
    assert_eq!(status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(v["run"]["operator"], "alice");
    assert_eq!(v["verification"]["verdict"], "intact");
    assert_eq!(v["steps"].as_array().unwrap().len(), 3);
    assert_eq!(v["steps"][0]["final_g"], 15.2);
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let out = audit(&["verify", "/nonexistent/x.audit.jsonl"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/x.audit.jsonl"), "{err}");
}

#[test]
fn an_interrupted_run_verifies_open_and_shows_the_mass_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last_reading) = interrupted_run(dir.path(), "cut");
    let p = path.to_str().unwrap();
    let out = audit(&["verify", p]);
    assert_eq!(out.status.code(), Some(0));
    let text = stdout(&out);
    assert!(text.contains("open: 9 records verify up to seq 8 (progress)"), "{text}");
    assert!(text.contains("Step 2 was running (started, no end)."), "{text}");
    let show = stdout(&audit(&["show", p]));
    let row = show.lines().find(|l| l.starts_with("2 ")).unwrap();
    assert!(row.contains(&format!("({last_reading:.2})")), "{row}");
    assert!(row.ends_with("interrupted"), "{row}");
}
