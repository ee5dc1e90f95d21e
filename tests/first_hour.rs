//! The first hour of a new user, fixed: each test is one of the rough edges a fresh clone
//! showed (issue 11), driving the real binary, the scripts and the shipped files.

mod audit_support;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use audit_support::*;
use quama_engine::records::audit::{Abort, AuditWriter, RunEnd, RunOutcome};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn quama() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_quama-dose"));
    c.current_dir(root());
    c
}

fn run(args: &[&str]) -> Output {
    quama().args(args).output().expect("the quama-dose binary runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A folder of executables for a PATH that has only what the test gives it.
fn bin_dir(dir: &Path, links: &[&str], scripts: &[(&str, &str)]) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    for name in links {
        let target = ["/usr/bin", "/bin"]
            .iter()
            .map(|d| Path::new(d).join(name))
            .find(|p| p.exists())
            .unwrap_or_else(|| panic!("{name} is not installed"));
        std::os::unix::fs::symlink(target, bin.join(name)).unwrap();
    }
    for (name, body) in scripts {
        let p = write(&bin, name, &format!("#!/bin/bash\n{body}\n"));
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    bin
}

// 1. tests/run-all does its own set-up, or stops before building saying what is missing.

#[test]
fn run_all_without_a_way_to_install_stops_before_building_and_says_what_to_install() {
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("cargo-ran");
    // No socat, no chromium, no apt-get, no sudo; a cargo that would leave a mark.
    let bin = bin_dir(
        dir.path(),
        &["bash", "dirname", "id", "cmp", "cp", "python3"],
        &[("cargo", &format!("touch {}", marker.display()))],
    );
    let out = Command::new(bin.join("bash"))
        .arg(root().join("tests/run-all"))
        .env_clear()
        .env("PATH", &bin)
        .output()
        .unwrap();
    let (_, err) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("missing socat chromium"), "{err}");
    assert!(err.contains("sudo apt-get install -y socat chromium"), "{err}");
    assert_eq!(err.matches("run-all:").count(), 1, "one message: {err}");
    assert!(!marker.exists(), "nothing was built");
}

#[test]
fn run_all_runs_every_test_binary_and_the_doc_tests_even_after_a_failure() {
    let dir = tempfile::tempdir().unwrap();
    // A copy of the script in a scratch tree whose venv is already set up.
    let tree = dir.path().join("tree");
    std::fs::create_dir_all(tree.join("tests")).unwrap();
    std::fs::create_dir_all(tree.join(".venv-peers/bin")).unwrap();
    std::fs::copy(root().join("tests/run-all"), tree.join("tests/run-all")).unwrap();
    write(&tree.join("tests"), "peers-requirements.txt", "pinned==1\n");
    write(&tree.join(".venv-peers"), ".requirements", "pinned==1\n");
    let log = dir.path().join("cargo.log");
    // The first cargo call fails, as a failing test binary does; chromium is the Ubuntu name.
    let cargo =
        format!("echo \"$*\" >> {log}; [ \"$(wc -l < {log})\" -gt 1 ]", log = log.display());
    let bin = bin_dir(
        dir.path(),
        &["bash", "dirname", "id", "cmp", "cp", "python3", "wc"],
        &[("cargo", &cargo), ("socat", "true"), ("chromium-browser", "true")],
    );
    let out = Command::new(bin.join("bash"))
        .arg(tree.join("tests/run-all"))
        .env_clear()
        .env("PATH", &bin)
        .output()
        .unwrap();
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(out.status.code(), Some(1), "the first failure's status: {}", text(&out).1);
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert!(calls[0].contains("--all-targets") && calls[0].contains("--no-fail-fast"), "{calls:?}");
    assert!(calls[1].contains("--doc") && calls[1].contains("--no-fail-fast"), "{calls:?}");
}

// 2. Two runs of one recipe within a second both get their own audit trail.

#[test]
fn two_runs_of_one_recipe_at_once_both_succeed_with_their_own_trail() {
    let ignore = std::fs::read_to_string(root().join(".gitignore")).unwrap();
    assert!(ignore.lines().any(|l| l == "/audit/" || l == "audit/"), "audit/ is ignored");
    let dir = tempfile::tempdir().unwrap();
    let recipe = write(dir.path(), "r.yaml", "recipe: quick\nsteps:\n  - pour 5 g water from A\n");
    let audit = dir.path().join("audit");
    let spawn = || {
        quama()
            .args(["run", "--quiet", "--audit-dir", s(&audit), s(&recipe)])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    for child in [a, b] {
        let out = child.wait_with_output().unwrap();
        assert!(matches!(out.status.code(), Some(0 | 1)), "{:?}", text(&out));
    }
    let trails: Vec<_> = std::fs::read_dir(&audit)
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().into_string().ok())
        .filter(|n| n.ends_with(".audit.jsonl"))
        .collect();
    assert_eq!(trails.len(), 2, "{trails:?}");
    // The same id twice (the same millisecond) still gets two trails.
    let w1 = AuditWriter::create(&audit, run_start("same-id"), at(0.0)).unwrap();
    let w2 = AuditWriter::create(&audit, run_start("same-id"), at(0.0)).unwrap();
    assert_ne!(w1.audit_path(), w2.audit_path());
    assert!(w2.audit_path().ends_with("same-id-2.audit.jsonl"), "{}", w2.audit_path().display());
}

// 4. validate and run say the same of a bad file; a station file is named as one.

#[test]
fn validate_and_run_give_the_same_diagnostics_for_one_bad_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(
        dir.path(),
        "bad.yaml",
        "recipe: t\nsteps:\n  - pour 15 g mlik from B\n  - pour 10 g water from G within 0.001 g\n",
    );
    let station = "recipes/stations/sim-default.yaml";
    let (validated, _) = text(&run(&["validate", "--station", station, s(&bad)]));
    let (_, ran) = text(&run(&["run", "--quiet", s(&bad)]));
    let diagnostics = |t: &str| -> String {
        t.split("\n\n").filter(|b| b.starts_with("error[")).collect::<Vec<_>>().join("\n\n")
    };
    assert!(validated.contains("error[unknown-material]"), "{validated}");
    assert_eq!(diagnostics(&validated), diagnostics(&ran), "run said:\n{ran}");
    for (file, kind) in [(station, "station"), ("recipes/materials/milk.yaml", "material")] {
        let (_, err) = text(&run(&["run", "--quiet", file]));
        assert!(err.contains(&format!("this is a {kind} file, not a recipe")), "{err}");
    }
}

// 5. An aborted step's reason is in the audit, `audit show`, the export and the report.

#[test]
fn an_aborted_steps_reason_is_recorded_shown_exported_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = AuditWriter::create(dir.path(), run_start("aborted"), at(0.0)).unwrap();
    write_step(&mut w, 0, 10, 0);
    w.step_start(step(1, 5.0), at(10.0)).unwrap();
    w.tick(&tick(1, 0, 10, 5.0, 0.0)).unwrap();
    let reason = "balance unstable for 5.0 s";
    let abort = Abort {
        step_index: Some(1),
        reason: reason.into(),
        dispensed_g: 0.4,
        ..Default::default()
    };
    w.abort(abort, at(11.0)).unwrap();
    let path = w.audit_path().to_path_buf();
    w.run_end(RunEnd { outcome: RunOutcome::Aborted, steps_completed: 1 }, at(12.0)).unwrap();
    let trail = std::fs::read_to_string(&path).unwrap();
    assert!(trail.contains(reason));
    let (shown, _) = text(&run(&["audit", "show", s(&path)]));
    let row = shown.lines().find(|l| l.starts_with("2 ")).unwrap_or_default();
    assert!(row.contains(&format!("aborted: {reason}")), "{shown}");
    let (csv, _) = text(&run(&["audit", "export", s(&path)]));
    assert!(
        csv.lines().nth(2).is_some_and(|l| l.starts_with("2,") && l.ends_with(reason)),
        "{csv}"
    );
    let html = dir.path().join("r.html");
    run(&["report", s(&path), "-o", s(&html)]);
    assert!(std::fs::read_to_string(&html).unwrap().contains(&format!("aborted: {reason}")));
}

// 6. A closed pipe ends quietly; a full disk is a clear error; never a panic.

#[test]
fn output_into_a_closed_pipe_ends_quietly_and_into_a_full_disk_fails_clearly() {
    let mut child = quama()
        .args(["completions", "bash"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut first = [0u8; 16];
    stdout.read_exact(&mut first).unwrap();
    drop(stdout); // `| head -c 16`
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let status = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.is_empty(), "{err}");

    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    for args in [&["completions", "bash"][..], &["validate", "recipes/"][..]] {
        let out = quama().args(args).stdout(full.try_clone().unwrap()).output().unwrap();
        let (_, err) = text(&out);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("cannot write to standard output: No space left on device"), "{err}");
    }
}

// 7. An I/O error names the file once.

#[test]
fn io_errors_name_the_file_and_the_cause_once() {
    for args in [
        &["audit", "verify", "no/such.audit.jsonl"][..],
        &["audit", "show", "no/such.audit.jsonl"][..],
        &["report", "no/such.audit.jsonl"][..],
    ] {
        let (_, err) = text(&run(args));
        assert_eq!(err.matches("No such file or directory").count(), 1, "{args:?}: {err}");
        assert_eq!(err.matches("no/such.audit.jsonl").count(), 1, "{args:?}: {err}");
    }
}

// 8. `audit verify` on something that is not an audit trail says so.

#[test]
fn verify_on_a_file_that_is_not_an_audit_trail_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let empty = write(dir.path(), "empty.audit.jsonl", "");
    for file in ["recipes/vinaigrette.yaml", s(&empty)] {
        let out = run(&["audit", "verify", file]);
        let (o, err) = text(&out);
        assert!(!o.contains("TAMPERED") && !err.contains("TAMPERED"), "{o}{err}");
        assert!(err.contains("is not a quama-dose audit trail"), "{err}");
        assert_eq!(out.status.code(), Some(2));
    }
}

// 9 and 10. Step numbers from 1 everywhere; CSV at the balance's readability; defaults.

#[test]
fn steps_are_numbered_from_1_everywhere_and_exports_have_sensible_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let path = closed_run(dir.path(), "numbers", 2, 10);
    let (shown, _) = text(&run(&["audit", "show", s(&path)]));
    let numbers: Vec<&str> = shown
        .lines()
        .skip_while(|l| !l.starts_with("step "))
        .skip(1)
        .take_while(|l| !l.is_empty())
        .map(|l| l.split_whitespace().next().unwrap())
        .collect();
    assert_eq!(numbers, ["1", "2"], "{shown}");
    // CSV on standard output by default, masses at the trail's 0.01 g.
    let (csv, _) = text(&run(&["audit", "export", s(&path)]));
    let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(&first[..2], ["1", "pour"]);
    assert_eq!(&first[4..10], ["15.00", "0.50", "15.20", "0.20", "0.20", "0.00"], "{csv}");
    let (json, _) = text(&run(&["audit", "export", s(&path), "--format", "json"]));
    let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(doc["steps"][0]["step"], 1);
    // The report goes beside the trail without -o, with the same numbers.
    let out = run(&["report", s(&path)]);
    let html = dir.path().join("numbers.html");
    assert!(html.is_file(), "{:?}", text(&out));
    let html = std::fs::read_to_string(html).unwrap();
    assert!(
        html.contains("Step 1: pour") && html.contains("Step 2: pour") && !html.contains("Step 0")
    );
}

// 11. The operator is the login name even without $USER.

#[test]
fn the_operator_is_the_login_name_without_user_in_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = write(dir.path(), "r.yaml", "recipe: who\nsteps:\n  - tare\n");
    let audit = dir.path().join("audit");
    let out = quama()
        .args(["run", "--quiet", "--audit-dir", s(&audit), s(&recipe)])
        .env_remove("USER")
        .env_remove("LOGNAME")
        .env_remove("USERNAME")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{:?}", text(&out));
    let trail = std::fs::read_dir(&audit)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".audit.jsonl"))
        .unwrap();
    let first = std::fs::read_to_string(trail).unwrap();
    let start: serde_json::Value = serde_json::from_str(first.lines().next().unwrap()).unwrap();
    let id = Command::new("id").arg("-un").output().unwrap();
    let login = String::from_utf8_lossy(&id.stdout).trim().to_string();
    assert_eq!(start["operator"], login.as_str());
}

// 12. The README says how to get the command, and ships the station file it uses.

#[test]
fn the_readme_says_how_to_get_the_command_and_its_wire_station_file_validates() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    assert!(readme.contains("cargo install --path ."), "how to install");
    assert!(readme.contains("target/release/quama-dose"), "where the binary is");
    let station = "recipes/stations/wire.yaml";
    assert!(readme.contains(&format!("--station {station}")), "the README uses it");
    let out = run(&["validate", station]);
    assert_eq!(out.status.code(), Some(0), "{:?}", text(&out));
    let yaml = std::fs::read_to_string(root().join(station)).unwrap();
    // The addresses are those the README's sim-xarm and sim-balance commands listen on.
    assert!(yaml.contains("127.0.0.1:18502") && readme.contains("--tcp 127.0.0.1:18601"));
    assert!(yaml.contains("\"127.0.0.1:18601\""));
    let out = run(&["validate", "--station", station, "recipes/calibration-series.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{:?}", text(&out));
}

// 14. Recipe repositories adopt `validate` as a pre-commit hook and a CI job.

#[test]
fn the_pre_commit_hook_rejects_a_bad_recipe_in_a_scratch_repository_with_its_location() {
    #[derive(serde::Deserialize)]
    struct Hook {
        id: String,
        entry: String,
        language: String,
        files: String,
        exclude: Option<String>,
    }
    let hooks: Vec<Hook> = serde_yaml::from_str(
        &std::fs::read_to_string(root().join(".pre-commit-hooks.yaml")).unwrap(),
    )
    .unwrap();
    let hook = hooks.iter().find(|h| h.id == "quama-dose-validate").expect("the hook");
    assert_eq!(hook.language, "rust", "pre-commit builds it from this repository");
    let files = regex::Regex::new(&hook.files).unwrap();
    let exclude = hook.exclude.as_deref().map(|e| regex::Regex::new(e).unwrap());

    // A recipe repository with one good and one bad recipe staged, as a commit would have it.
    let repo = tempfile::tempdir().unwrap();
    let git = |args: &[&str]| {
        let out = Command::new("git").args(args).current_dir(repo.path()).output().unwrap();
        assert!(out.status.success(), "git {args:?}: {:?}", text(&out));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    git(&["init", "-q"]);
    std::fs::create_dir(repo.path().join("recipes")).unwrap();
    std::fs::copy(root().join("recipes/honey-milk.yaml"), repo.path().join("recipes/good.yaml"))
        .unwrap();
    write(
        &repo.path().join("recipes"),
        "bad.yaml",
        "recipe: t\nsteps:\n  - pour 15 g mlik from B\n",
    );
    write(repo.path(), ".pre-commit-config.yaml", "repos: []\n");
    write(repo.path(), "notes.txt", "not yaml\n");
    git(&["add", "-A"]);
    // What pre-commit does: the staged files its `files`/`exclude` select, after the entry.
    let staged = git(&["diff", "--cached", "--name-only"]);
    let selected: Vec<&str> = staged
        .lines()
        .filter(|f| files.is_match(f) && !exclude.as_ref().is_some_and(|e| e.is_match(f)))
        .collect();
    assert_eq!(selected, ["recipes/bad.yaml", "recipes/good.yaml"]);
    let mut entry = hook.entry.split_whitespace();
    assert_eq!(entry.next(), Some("quama-dose"));
    let out = Command::new(env!("CARGO_BIN_EXE_quama-dose"))
        .args(entry)
        .args(&selected)
        .current_dir(repo.path())
        .output()
        .unwrap();
    let (o, _) = text(&out);
    assert_eq!(out.status.code(), Some(1), "the commit is refused\n{o}");
    assert!(o.contains("--> recipes/bad.yaml:3:15"), "{o}");
    // The documented CI job's format: an annotation with the location.
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    assert!(readme.contains("quama-dose validate --format github recipes/"));
    let out = Command::new(env!("CARGO_BIN_EXE_quama-dose"))
        .args(["validate", "--format", "github", "recipes/"])
        .current_dir(repo.path())
        .output()
        .unwrap();
    let (o, _) = text(&out);
    assert!(o.contains("::error file=recipes/bad.yaml,line=3,col=15"), "{o}");
}

// 3. `run`'s exit statuses are distinct and documented; a missing file is 2 in both commands.

#[test]
fn run_exit_statuses_are_distinct_documented_and_agree_with_validate() {
    let (help, _) = text(&run(&["run", "--help"]));
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    for (code, meaning) in [
        ("0", "every step within tolerance"),
        ("1", "a step out of tolerance"),
        ("2", "usage or input error"),
        ("3", "a step aborted by a fault or a safety trip"),
        ("130", "interrupted"),
    ] {
        let line = format!("{code:<5}{meaning}");
        assert!(help.contains(&line), "--help lacks '{line}':\n{help}");
        assert!(readme.contains(&format!("`{code}` {meaning}")), "the README lacks {code}");
    }
    let dir = tempfile::tempdir().unwrap();
    let audit = dir.path().join("audit");
    let status = |args: &[&str]| {
        let mut all = vec!["run", "--quiet", "--audit-dir", s(&audit)];
        all.extend_from_slice(args);
        let out = run(&all);
        (out.status.code(), text(&out).1)
    };
    let missing = "no/such/recipe.yaml";
    assert_eq!(status(&[missing]).0, Some(2));
    assert_eq!(run(&["validate", missing]).status.code(), Some(2), "the same status");
    let bad = write(dir.path(), "bad.yaml", "recipe: t\nsteps:\n  - pour 15 g mlik from B\n");
    assert_eq!(status(&[s(&bad)]).0, Some(2));
    let ok =
        write(dir.path(), "ok.yaml", "recipe: t\nsteps:\n  - pour 10 g water from A within 1 g\n");
    assert_eq!(status(&[s(&ok), "--set", "servings"]).0, Some(2), "a bad --set");
    assert_eq!(status(&[s(&ok)]).0, Some(0));
    // Soy sauce from the bottle F overshoots 10 g by grams under the default controller
    // (see the README).
    let soy = write(
        dir.path(),
        "soy.yaml",
        "recipe: t\nsteps:\n  - pour 10 g dark soy sauce from F within 0.5 g\n",
    );
    let (code, err) = status(&[s(&soy)]);
    assert_eq!(code, Some(1), "{err}");
    // Ctrl-C mid-pour (paced in real time, so the pour is still running).
    let mut child = quama()
        .args(["run", "--quiet", "--sim-speed", "1", "--audit-dir", s(&audit), s(&ok)])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let code = child.wait().unwrap().code();
    assert_eq!(code, Some(130));
    // 3 (a step aborted by a fault) is asserted where a fault can be made: tests/wire_e2e.rs
    // kills the balance mid-pour.
}

#[test]
fn tune_pd_searches_the_grid_and_materials_it_is_given_and_names_a_bad_material() {
    let out = run(&[
        "eval",
        "tune-pd",
        "--trials",
        "1",
        "--materials",
        "honey",
        "--kp",
        "0.5",
        "--kd",
        "1,8",
        "--approach-rate",
        "10",
        "--max-rate",
        "20",
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("container A, honey at 10/20/30 g"), "{stdout}");
    // Two settings, each scored on honey alone (no granule column) over its 3 pours.
    assert!(stdout.contains("| 0.5 | 1 | 10 | 20 |"), "{stdout}");
    assert!(stdout.contains("| 0.5 | 8 | 10 | 20 |"), "{stdout}");
    assert_eq!(stdout.matches(" | - | ").count(), 2, "{stdout}");
    assert_eq!(stdout.matches("/3 |").count(), 2, "{stdout}");
    assert!(stdout.contains("lowest error of any setting: kp 0.5"), "{stdout}");

    let out = run(&["eval", "tune-pd", "--materials", "glycerol"]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--materials: 'glycerol'"), "{stderr}");
    assert!(stderr.contains("pick from water, honey, coix"), "{stderr}");
}
