//! The invariants ARCHITECTURE.md states, checked: what each crate may depend on (from
//! `cargo tree`), and that the engine and the simulator never read the wall clock.

use std::path::Path;
use std::process::Command;

/// The packages `package` depends on in normal builds (not dev or build dependencies).
fn normal_dependencies(package: &str) -> Vec<String> {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "--edges", "normal", "--prefix", "none", "--format", "{p}"])
        .args(["--package", package])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next().map(str::to_owned))
        .collect()
}

fn assert_free_of(package: &str, forbidden: &[&str]) {
    let deps = normal_dependencies(package);
    assert!(deps.iter().any(|d| d == package), "cargo tree did not list {package}: {deps:?}");
    for name in forbidden {
        assert!(!deps.iter().any(|d| d == name), "{package} depends on {name}");
    }
}

#[test]
fn the_engine_knows_no_tcp_serial_or_can() {
    assert_free_of("quama-engine", &["quama-hardware", "socketcan", "serialport"]);
    // The check sees through to hardware where it is linked: the binary has it.
    let binary = normal_dependencies("quama-dose");
    assert!(["quama-hardware", "socketcan", "serialport"]
        .iter()
        .all(|d| binary.iter().any(|b| b == d)));
}

#[test]
fn the_station_traits_and_the_simulator_link_no_hardware() {
    for package in ["quama-station", "quama-sim"] {
        assert_free_of(package, &["quama-hardware", "quama-engine", "socketcan", "serialport"]);
    }
}

#[test]
fn the_models_know_nothing_about_robots() {
    assert_free_of(
        "quama-models",
        &["quama-engine", "quama-station", "quama-sim", "quama-hardware", "socketcan"],
    );
}

#[test]
fn only_the_binary_uses_anyhow() {
    for package in ["quama-engine", "quama-station", "quama-sim", "quama-hardware"] {
        let deps = normal_dependencies(package);
        assert!(!deps.iter().any(|d| d == "anyhow"), "{package} depends on anyhow");
    }
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn the_engine_and_the_simulator_never_read_the_wall_clock() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["engine/src", "drivers/sim/src"] {
        sources(&root.join(dir), &mut files);
    }
    assert!(files.len() > 20, "found only {files:?}");
    let clocks = ["SystemTime::now", "Instant::now", "Utc::now", "Local::now", "thread::sleep"];
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        for clock in clocks {
            assert!(!text.contains(clock), "{} reads the wall clock ({clock})", file.display());
        }
    }
}

/// Every `.rs` file of the library crates (the binary's `src/` is not one).
fn library_sources() -> Vec<std::path::PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["engine/src", "drivers/station/src", "drivers/sim/src", "drivers/hardware/src"] {
        sources(&root.join(dir), &mut files);
    }
    sources(&root.join("models/src"), &mut files);
    assert!(files.len() > 50, "found only {files:?}");
    files
}

#[test]
fn unsafe_is_allowed_only_where_architecture_md_says() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut allowed: Vec<String> = library_sources()
        .into_iter()
        .chain({
            let mut bin = Vec::new();
            sources(&root.join("src"), &mut bin);
            bin
        })
        .filter(|f| {
            let text = std::fs::read_to_string(f).unwrap();
            text.lines().any(|l| l.contains("allow(") && l.contains("unsafe_code"))
        })
        .map(|f| f.strip_prefix(root).unwrap().display().to_string())
        .collect();
    allowed.sort();
    assert_eq!(
        allowed,
        [
            "drivers/hardware/src/can/serial.rs",
            "drivers/hardware/src/mtsics/transport.rs",
            "models/src/mpar/kernels.rs",
            "models/src/mpar/tree.rs",
        ]
    );
    // The deny only holds in crates that take the workspace's lints.
    for manifest in ["engine", "drivers/station", "drivers/sim", "drivers/hardware", "models", "."]
    {
        let text = std::fs::read_to_string(root.join(manifest).join("Cargo.toml")).unwrap();
        assert!(text.contains("[lints]\nworkspace = true"), "{manifest}/Cargo.toml has no [lints]");
    }
}

#[test]
fn library_signatures_return_typed_errors() {
    for file in library_sources() {
        let text = std::fs::read_to_string(&file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let stringly = line.contains("Result<") && line.contains(", String>");
            let map_of_strings = line.contains("Map<String, String>");
            assert!(!stringly || map_of_strings, "{}:{}: {line}", file.display(), n + 1);
        }
    }
}

#[test]
fn dependencies_point_one_way() {
    // quama-dose -> engine -> {models, quama-station, quama-sim}
    let engine = normal_dependencies("quama-engine");
    for needed in ["quama-models", "quama-station", "quama-sim"] {
        assert!(engine.iter().any(|d| d == needed), "quama-engine does not use {needed}");
    }
    assert!(!engine.iter().any(|d| d == "quama-dose"), "quama-engine depends on the binary");
    // quama-dose -> quama-hardware -> {quama-station, quama-sim}, and never the engine.
    let hardware = normal_dependencies("quama-hardware");
    for needed in ["quama-station", "quama-sim"] {
        assert!(hardware.iter().any(|d| d == needed), "quama-hardware does not use {needed}");
    }
    assert_free_of("quama-hardware", &["quama-engine", "quama-models", "quama-dose"]);
    // The simulator sits on the station traits alone; the traits on nothing of ours.
    assert_free_of("quama-sim", &["quama-models", "quama-dose"]);
    assert_free_of("quama-station", &["quama-sim", "quama-models", "quama-dose"]);
}

#[test]
fn crates_without_unsafe_forbid_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for file in
        ["engine/src/lib.rs", "drivers/station/src/lib.rs", "drivers/sim/src/lib.rs", "src/main.rs"]
    {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        assert!(text.contains("#![forbid(unsafe_code)]"), "{file} does not forbid unsafe code");
    }
}

#[test]
fn protocol_codecs_do_no_io() {
    // Pure bytes-to-frames codecs; the transports beside them do the I/O (candump's reader
    // and writer take any `BufRead`/`Write`).
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("drivers/hardware/src");
    let codecs = [
        "xarm/frame.rs",
        "xarm/params.rs",
        "xarm/report.rs",
        "mtsics/codec.rs",
        "mtsics/reply.rs",
        "can/frame.rs",
        "can/slcan.rs",
        "can/socketcand.rs",
        "can/candump.rs",
        "can/canopen.rs",
        "can/cia404.rs",
    ];
    for codec in codecs {
        let text = std::fs::read_to_string(root.join(codec)).unwrap();
        for io in ["tokio::", "std::net", "std::fs", "serialport", "socketcan::", "libc::"] {
            assert!(!text.contains(io), "{codec} does I/O ({io})");
        }
        assert!(text.contains("#[cfg(test)]"), "{codec} has no tests of its own");
    }
}

#[test]
fn no_test_is_skipped() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = library_sources();
    for dir in [
        "src",
        "tests",
        "engine/tests",
        "drivers/hardware/tests",
        "drivers/sim/tests",
        "models/tests",
    ] {
        if root.join(dir).is_dir() {
            sources(&root.join(dir), &mut files);
        }
    }
    let ignore = ["#[", "ignore"].concat();
    let mut ignoring: Vec<String> = files
        .iter()
        .filter(|f| std::fs::read_to_string(f).unwrap().contains(&ignore))
        .map(|f| f.strip_prefix(root).unwrap().display().to_string())
        .collect();
    ignoring.sort();
    // The one opt-in experiment ARCHITECTURE.md names: it trains two default-size policies.
    assert_eq!(ignoring, ["models/tests/policy_ablation.rs"]);
}
