//! The audit trail's run start says which controller poured: its name, code version and
//! settings, and the hashes of any weights it loaded.

use std::path::Path;
use std::process::Command;

use quama_engine::records::audit::AuditLog;

/// The run start of `run --quiet --format json [extra] calibration-series.yaml`.
fn run_start(extra: &[&str]) -> quama_engine::records::audit::RunStart {
    let dir = tempfile::tempdir().unwrap();
    let audit_dir = dir.path().join("audit");
    let recipe = Path::new(env!("CARGO_MANIFEST_DIR")).join("recipes/calibration-series.yaml");
    let out = Command::new(env!("CARGO_BIN_EXE_quama-dose"))
        .args(["run", "--quiet", "--format", "json"])
        .args(extra)
        .arg("--audit-dir")
        .arg(&audit_dir)
        .arg(&recipe)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no JSON ({e}): {stderr}"));
    let audit = json["audit"].as_str().expect("an audit path");
    let log = AuditLog::read(Path::new(audit)).unwrap();
    log.run_start().expect("a run_start").clone()
}

#[test]
fn the_default_controller_is_quama_and_the_run_start_names_its_weights() {
    let start = run_start(&[]);
    let controller = start.controller.as_ref().expect("the controller's provenance");
    assert_eq!(controller.name, "quama");
    assert!(controller.parameters["mpar"].is_object(), "{:?}", controller.parameters);
    // Two skill policies and the delta QPM, each with its SHA-256.
    assert_eq!(start.model_weights.len(), 3, "{:?}", start.model_weights);
}

#[test]
fn the_run_start_records_the_controllers_provenance() {
    let start = run_start(&["--controller", "pd"]);
    let controller = start.controller.as_ref().expect("the controller's provenance");
    assert_eq!(controller.name, "pd");
    assert_eq!(controller.version, env!("CARGO_PKG_VERSION"));
    assert_eq!(controller.parameters["kp_deg_per_s_per_g"], 0.5, "{:?}", controller.parameters);
    assert!(start.model_weights.is_empty(), "the PD baseline loads no weights");
}

#[test]
fn run_with_the_demonstrator_records_it_and_its_seed() {
    let dir = tempfile::tempdir().unwrap();
    let audit_dir = dir.path().join("audit");
    let recipe = Path::new(env!("CARGO_MANIFEST_DIR")).join("recipes/calibration-series.yaml");
    let out = Command::new(env!("CARGO_BIN_EXE_quama-dose"))
        .args(["run", "--quiet", "--format", "json", "--controller", "teleop", "--seed", "5"])
        .arg("--audit-dir")
        .arg(&audit_dir)
        .arg(&recipe)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no JSON ({e}): {stderr}"));
    assert_eq!(json["controller"], "teleop", "{json}");
    let log = AuditLog::read(Path::new(json["audit"].as_str().unwrap())).unwrap();
    let controller = log.run_start().unwrap().controller.clone().unwrap();
    assert_eq!(controller.name, "teleop");
    assert_eq!(controller.parameters["seed"], 5, "{:?}", controller.parameters);
    // Every pour ended on the demonstrator's stop or its budget, none aborted.
    for step in json["report"]["steps"].as_array().unwrap() {
        let outcome = &step["pour"]["outcome"]["outcome"];
        assert_ne!(outcome, "aborted", "{step}");
    }
}
