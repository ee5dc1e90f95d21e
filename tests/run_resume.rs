//! Crash and resume: `quama-dose run` is killed with SIGKILL in the middle of a pour; the
//! audit trail still verifies, the interrupted step's dispensed mass is recoverable, and
//! `run --resume` completes the recipe without repeating finished steps, pouring only the
//! remainder of the interrupted one on the persisted simulated station.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use quama_engine::records::audit::{recover, AuditLog, RecordBody};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_quama-dose")
}

fn recipe() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("recipes/calibration-series.yaml")
}

fn audit_file(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().ends_with(".audit.jsonl"))
}

/// Step-start records of step `index` in the trail.
fn step_starts(path: &Path, index: usize) -> usize {
    let log = AuditLog::read(path).expect("readable trail");
    log.records
        .iter()
        .filter(|(_, r)| matches!(&r.body, RecordBody::StepStart(s) if s.index == index))
        .count()
}

#[test]
fn killed_mid_pour_resumes_without_pouring_twice() {
    let dir = tempfile::tempdir().unwrap();
    let audit_dir = dir.path().join("audit");
    // 3x real time: the second pour (20 g, recipe step 4) lasts a few seconds of wall time.
    let mut child = Command::new(bin())
        .args(["run", "--quiet", "--sim-speed", "3", "--audit-dir"])
        .arg(&audit_dir)
        .arg(recipe())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("quama-dose runs");

    // Wait until the second pour has dispensed a few grams, then kill without warning.
    let deadline = Instant::now() + Duration::from_secs(120);
    let audit = loop {
        assert!(Instant::now() < deadline, "the second pour never got going");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it was killed");
        if let Some(path) = audit_file(&audit_dir) {
            if let Ok(state) = recover(&path) {
                if state.interrupted.as_ref().is_some_and(|i| i.index == 3 && i.dispensed_g > 3.0) {
                    break path;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();

    // The trail verifies; the crash shows as an open run (or a torn last line), not tampering.
    let verify = Command::new(bin()).args(["audit", "verify"]).arg(&audit).output().unwrap();
    let verdict = String::from_utf8_lossy(&verify.stdout).to_string();
    assert!(verify.status.success(), "audit verify failed after the crash: {verdict}");
    assert!(verdict.contains("open") || verdict.contains("torn"), "verdict: {verdict}");

    // What was dispensed is recoverable.
    let state = recover(&audit).unwrap();
    let finished: Vec<usize> = state.finished.iter().map(|s| s.index).collect();
    assert!(finished.contains(&0), "the first pour finished before the crash: {finished:?}");
    let interrupted = state.interrupted.clone().expect("an interrupted step");
    assert_eq!(interrupted.index, 3);
    assert!(
        interrupted.dispensed_g > 3.0 && interrupted.dispensed_g < 20.0,
        "dispensed so far: {} g",
        interrupted.dispensed_g
    );

    // Resume: finished steps are not repeated, the interrupted pour pours its remainder.
    let resumed = Command::new(bin())
        .args(["run", "--quiet", "--format", "json", "--resume"])
        .arg(&audit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        resumed.status.code() == Some(0) || resumed.status.code() == Some(1),
        "resume failed: {stderr}"
    );
    let out: serde_json::Value = serde_json::from_slice(&resumed.stdout)
        .unwrap_or_else(|e| panic!("resume printed no JSON ({e}): {stderr}"));
    let steps = out["report"]["steps"].as_array().unwrap();
    assert_eq!(steps[0]["skipped"], true, "the finished first pour ran again");
    assert_eq!(steps[3]["skipped"], false);
    let second = &steps[3]["pour"];
    // A pour run twice would read about twice its target; PD itself overshoots water by up
    // to a few grams on the simulator's lip (drops, the balance's lag).
    let final_g = second["final_g"].as_f64().unwrap();
    assert!((final_g - 20.0).abs() < 6.0, "the interrupted 20 g pour ended at {final_g} g");
    let third = steps[6]["pour"]["final_g"].as_f64().unwrap();
    assert!((third - 30.0).abs() < 6.0, "the last pour ended at {third} g");

    assert_eq!(step_starts(&audit, 0), 1, "step 1 was started twice");
    assert_eq!(step_starts(&audit, 3), 2, "the interrupted step: its first attempt and the resume");
    let verify = Command::new(bin()).args(["audit", "verify"]).arg(&audit).output().unwrap();
    assert!(verify.status.success());
    assert!(String::from_utf8_lossy(&verify.stdout).contains("intact"));
}
