//! The vendor's own SDK (`xarm-python-sdk` 1.18.4, in `.venv-peers`) drives `quama-dose
//! sim-xarm` run as a separate process: connect, enable, mode 0, state 0,
//! `set_position(..., wait=True)` under a watchdog, and `get_position` gives back the pose
//! it set. And garbage sent to the running binary ends that connection, not the server.
//!
//! Each test gets its own socket directory: the peer script redirects the SDK's literal
//! `/tmp/xarmcontroller_uds_<port>` there (`XARM_UDS_DIR`), so tests run side by side.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use quama_hardware::xarm::frame::{decode_inbound, Inbound, Request};
use quama_hardware::xarm::params::VersionInfo;

const PEER: &str = "xarm-python-sdk==1.18.4";
const PEER_TIMEOUT: Duration = Duration::from_secs(60);

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The peers' interpreter, with the SDK importable; panics naming what is missing.
fn peers_python() -> PathBuf {
    let python = std::env::var_os("QUAMA_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv-peers/bin/python"));
    let install = format!(
        "create it with `python3 -m venv .venv-peers && .venv-peers/bin/pip install {PEER}`"
    );
    assert!(
        python.exists(),
        "missing test peer {PEER}: no interpreter at {}; {install}",
        python.display()
    );
    let import = Command::new(&python).args(["-c", "import xarm.wrapper"]).output().unwrap();
    assert!(
        import.status.success(),
        "missing test peer {PEER}: `import xarm.wrapper` fails in {}: {}; {install}",
        python.display(),
        String::from_utf8_lossy(&import.stderr)
    );
    python
}

/// `quama-dose sim-xarm` on Unix sockets in a fresh directory; stopped on drop.
struct SimXarm {
    child: Child,
    dir: tempfile::TempDir,
}

impl SimXarm {
    fn spawn() -> SimXarm {
        let dir = tempfile::tempdir().unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_quama-dose"))
            .args(["sim-xarm", "--no-tcp", "--exit-on-stdin-eof", "--uds-dir"])
            .arg(dir.path())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawning quama-dose sim-xarm");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) if line == "sim-xarm: ready" => break,
                Ok(_) => {}
                Err(e) => panic!("sim-xarm did not get ready: {e}"),
            }
        }
        SimXarm { child, dir }
    }

    fn socket(&self) -> PathBuf {
        self.dir.path().join("xarmcontroller_uds_502")
    }

    fn is_running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }
}

impl Drop for SimXarm {
    fn drop(&mut self) {
        drop(self.child.stdin.take()); // --exit-on-stdin-eof: it removes its sockets and exits
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs the SDK peer script against `sim`; returns its JSON report.
fn run_sdk(sim: &SimXarm, report_type: &str, target: [f64; 6]) -> serde_json::Value {
    let python = peers_python();
    let script = workspace_root().join("tests/peers/xarm_sdk_move.py");
    let mut child = Command::new(python)
        .arg(script)
        .args(target.map(|v| v.to_string()))
        .env("XARM_UDS_DIR", sim.dir.path())
        .env("XARM_REPORT_TYPE", report_type)
        .env("XARM_PEER_WATCHDOG_S", "45")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + PEER_TIMEOUT;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the SDK peer ran past {PEER_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    child.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    assert!(status.success(), "SDK peer failed ({status}):\n{stdout}\n{stderr}");
    let line = stdout.lines().rev().find(|l| l.starts_with('{')).unwrap_or_else(|| {
        panic!("no JSON from the SDK peer:\n{stdout}\n{stderr}");
    });
    serde_json::from_str(line).unwrap()
}

fn assert_sdk_moved_to(out: &serde_json::Value, target: [f64; 6]) {
    for key in ["motion_enable", "set_mode", "set_state", "set_position", "get_position"] {
        assert_eq!(out[key], 0, "SDK {key} returned {}: {out}", out[key]);
    }
    assert_eq!(out["state"], 2, "{out}");
    assert_eq!(
        (out["error_code"].clone(), out["warn_code"].clone()),
        (0.into(), 0.into()),
        "{out}"
    );
    let pose: Vec<f64> =
        out["pose"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    for i in 0..6 {
        let d = pose[i] - target[i];
        let d = if i < 3 { d.abs() } else { ((d + 180.0).rem_euclid(360.0) - 180.0).abs() };
        assert!(d < 0.01, "axis {i}: SDK read {} for {}: {out}", pose[i], target[i]);
    }
}

#[test]
fn vendor_sdk_moves_the_simulated_xarm_and_reads_back_the_pose() {
    let sim = SimXarm::spawn();
    let target = [350.0, 60.0, 250.0, 180.0, 0.0, 30.0];
    let out = run_sdk(&sim, "rich", target);
    assert!(out["version"].as_str().unwrap().ends_with("v2.5.0"), "{out}");
    assert_sdk_moved_to(&out, target);
}

#[test]
fn vendor_sdk_works_over_the_real_time_report_stream() {
    let sim = SimXarm::spawn();
    let target = [280.0, -30.0, 320.0, 170.0, 5.0, -20.0];
    let out = run_sdk(&sim, "real", target);
    assert_sdk_moved_to(&out, target);
}

fn get_version(socket: &Path) -> VersionInfo {
    let mut s = UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s.write_all(&Request { tid: 1, pid: 2, reg: 1, params: vec![] }.encode()).unwrap();
    let mut buf = Vec::new();
    let mut chunk = [0u8; 256];
    loop {
        if let Some((Inbound::Reply(reply), _)) = decode_inbound(&buf).unwrap() {
            return VersionInfo::decode(&reply.data).unwrap();
        }
        let n = s.read(&mut chunk).expect("a reply within 2 s");
        assert!(n > 0, "closed before replying");
        buf.extend_from_slice(&chunk[..n]);
    }
}

#[test]
fn sim_xarm_survives_garbage_truncation_and_hang_ups() {
    let mut sim = SimXarm::spawn();
    let socket = sim.socket();
    let attacks: [&[u8]; 4] = [
        &[0xff; 64],
        &[0, 1, 0, 2, 0, 0, 0, 0],
        &[0, 1, 0, 2, 0, 9, 21, 1, 2], // truncated move line, then hang-up
        b"\x00\x01\x00\x02\x04\x00garbage",
    ];
    for bytes in attacks {
        let mut s = UnixStream::connect(&socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        s.write_all(bytes).unwrap();
        let _ = s.shutdown(std::net::Shutdown::Write);
        let mut sink = Vec::new();
        let _ = s.read_to_end(&mut sink);
    }
    assert!(sim.is_running(), "sim-xarm exited on garbage");
    assert_eq!(get_version(&socket).firmware, (2, 5, 0));
}
