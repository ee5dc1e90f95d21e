//! Shared by the audit and report tests: writes sample runs through the real writer, and
//! edits files the way a tamperer or a crash would.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use quama_engine::records::audit::{
    AuditTime, AuditWriter, FileHash, RunEnd, RunOutcome, RunStart, StationInfo, StepEnd,
    StepStart, Tick,
};

pub const T0_MS: i64 = 1_797_134_297_000; // 2026-12-13T03:58:17Z

pub fn at(seconds: f64) -> AuditTime {
    AuditTime::from_unix_ms(T0_MS + (seconds * 1000.0) as i64)
}

pub fn run_start(run_id: &str) -> RunStart {
    RunStart {
        run_id: run_id.to_string(),
        recipe: FileHash::of_bytes("recipes/vinaigrette.yaml", b"recipe: vinaigrette\nsteps: []\n"),
        parameters: serde_json::json!({"controller": "pd", "seed": 7}),
        station: StationInfo {
            description: "simulated station (seed 7)".into(),
            file: None,
            resolution_g: Some(0.01),
        },
        profiles: vec![FileHash::of_bytes("recipes/materials/water.yaml", b"name: water\n")],
        model_weights: vec![],
        controller: None,
        software_version: "quama-dose 0.1.0".into(),
        operator: "alice".into(),
        host: "lab-3".into(),
    }
}

pub fn step(index: usize, target_g: f64) -> StepStart {
    StepStart {
        index,
        kind: quama_engine::records::audit::StepKind::Pour,
        target_g,
        tolerance_g: Some(0.5),
        material: Some("water".into()),
        source: Some("A".into()),
        prior_dispensed_g: 0.0,
        scale_zero_g: 0.0,
        start_time_s: 100.0 * index as f64,
    }
}

/// Tick `i` of a pour towards `target_g`: the reading rises along a smooth curve and ends
/// `overshoot_g` above the target at tick `n - 1`; tilt rises, then returns upright.
pub fn tick(index: usize, i: usize, n: usize, target_g: f64, overshoot_g: f64) -> Tick {
    let u = i as f64 / (n - 1) as f64;
    let reading_g = (target_g + overshoot_g) * (3.0 * u * u - 2.0 * u * u * u);
    let tilt_deg = 60.0 * (std::f64::consts::PI * u).sin();
    let pose = [300.0, 0.0, 200.0, tilt_deg, 0.0, 0.0];
    Tick {
        time_s: 100.0 * index as f64 + 0.1 * i as f64,
        reading_g,
        stable: i + 1 == n,
        pose,
        action: pose,
        tilt_deg,
        planning_s: None,
    }
}

/// A step's target and overshoot in the samples.
pub fn target(index: usize) -> (f64, f64) {
    [(15.0, 0.2), (5.0, -0.8), (20.0, 0.35)][index % 3]
}

/// Writes one whole step: start, `n` ticks (a progress record every `progress_every` ticks
/// when non-zero), end.
pub fn write_step(w: &mut AuditWriter, index: usize, n: usize, progress_every: usize) {
    let (target_g, over_g) = target(index);
    let t = 10.0 * index as f64;
    w.step_start(step(index, target_g), at(t)).unwrap();
    for i in 0..n {
        w.tick(&tick(index, i, n, target_g, over_g)).unwrap();
        if progress_every > 0 && (i + 1) % progress_every == 0 {
            w.progress(at(t + 0.1 * i as f64)).unwrap();
        }
    }
    let end =
        StepEnd::measured(index, target_g, target_g + over_g, Some(0.5), 0.1 * n as f64, "pd");
    w.step_end(end, at(t + 5.0)).unwrap();
}

/// A closed run of `steps` steps of `n` ticks, without progress records: the audit has
/// exactly `2 + 2 * steps` lines (run_start, step_start/step_end pairs, run_end).
pub fn closed_run(dir: &Path, run_id: &str, steps: usize, n: usize) -> PathBuf {
    let mut w = AuditWriter::create(dir, run_start(run_id), at(0.0)).unwrap();
    for index in 0..steps {
        write_step(&mut w, index, n, 0);
    }
    let path = w.audit_path().to_path_buf();
    w.run_end(RunEnd { outcome: RunOutcome::Completed, steps_completed: steps }, at(60.0)).unwrap();
    path
}

/// Ticks per step of [`interrupted_run`].
pub const INTERRUPTED_TICKS: usize = 40;

/// Step 0 finished; step 1 (target 5 g) started, 25 of its 40 ticks written, a progress
/// record after tick 20; then the process dies. Returns the audit path and the reading of
/// the last tick written.
pub fn interrupted_run(dir: &Path, run_id: &str) -> (PathBuf, f64) {
    let mut w = AuditWriter::create(dir, run_start(run_id), at(0.0)).unwrap();
    write_step(&mut w, 0, INTERRUPTED_TICKS, 10);
    let (target_g, over_g) = target(1);
    w.step_start(step(1, target_g), at(10.0)).unwrap();
    let mut last = 0.0;
    for i in 0..25 {
        let t = tick(1, i, INTERRUPTED_TICKS, target_g, over_g);
        w.tick(&t).unwrap();
        last = t.reading_g;
        if i == 19 {
            w.progress(at(12.0)).unwrap();
        }
    }
    let path = w.audit_path().to_path_buf();
    drop(w); // the files stay as a killed process leaves them: every write is already in the file
    (path, last)
}

pub fn read_lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path).unwrap().lines().map(str::to_string).collect()
}

pub fn write_lines(path: &Path, lines: &[String]) {
    let mut text = lines.join("\n");
    text.push('\n');
    std::fs::write(path, text).unwrap();
}

/// Re-seals a hand-edited line the way a forger who knows the format would.
pub fn reseal(line: &str) -> String {
    use sha2::{Digest, Sha256};
    let cut = line.rfind(",\"sha256\":\"").unwrap();
    let content = format!("{}}}", &line[..cut]);
    let hash = hex::encode(Sha256::digest(content.as_bytes()));
    format!("{},\"sha256\":\"{hash}\"}}", &line[..cut])
}

/// The path of the quama-dose binary under test.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_quama-dose"))
}
