//! MT-SICS against third-party peers, each process under a watchdog:
//!
//! - our client against `mt-sics-emulator` (PyPI) over TCP, its weight set through the
//!   emulator's HTTP control port;
//! - `mettler-toledo-device` (PyPI) against `quama-dose sim-balance`, over a `socat` pty
//!   pair and over the pty `sim-balance` opens itself;
//! - `sim-balance` taking its pan load from a TCP feed, and a killed `sim-balance` showing
//!   up as a disconnect.
//!
//! The peers live in `<workspace>/.venv-peers` (or `$QUAMA_PEERS_PYTHON`); a missing one
//! fails the test with the line that installs it.

mod peer_process;

use peer_process::{Peer, WATCHDOG};

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use quama_hardware::mtsics::reply::Status;
use quama_hardware::mtsics::{
    connect, ClientConfig, Endpoint, MtSicsClient, MtSicsError, Weighing,
};

const PEERS: &str = "python3 -m venv .venv-peers && .venv-peers/bin/pip install \
    mt-sics-emulator==0.1.1 mettler-toledo-device==1.5.0 serial_interface==2.3.1 pyserial==3.5";

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The peers' interpreter, checked to import `module` (from the pip package `package`).
fn peers_python(module: &str, package: &str) -> PathBuf {
    let python = std::env::var_os("QUAMA_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv-peers/bin/python"));
    assert!(
        python.exists(),
        "test peer {package} missing: no interpreter at {}; install with: {PEERS}",
        python.display()
    );
    let ok = Command::new(&python)
        .args(["-c", &format!("import {module}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "test peer {package} missing from {}: install with: {PEERS}", python.display());
    python
}

fn socat() -> PathBuf {
    let found = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())
        .map(|dir| dir.join("socat"))
        .find(|p| p.exists());
    found.unwrap_or_else(|| {
        panic!("test peer socat missing: apt-get update && apt-get install -y socat")
    })
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port()
}

fn wait_for(what: &str, mut ready: impl FnMut() -> bool) {
    let deadline = Instant::now() + WATCHDOG;
    while !ready() {
        assert!(Instant::now() < deadline, "{what} not ready within {WATCHDOG:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `POST path` with a JSON body to the emulator's control port; returns the status line.
fn http_post(port: u16, path: &str, body: &str) -> String {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).expect("control port");
    stream.set_read_timeout(Some(WATCHDOG)).unwrap();
    write!(
        stream,
        "POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).expect("control reply");
    response.lines().next().unwrap_or_default().to_string()
}

fn grams(weighing: Weighing) -> f64 {
    match weighing {
        Weighing::Stable { grams } | Weighing::Dynamic { grams } => grams,
        other => panic!("no weight: {other:?}"),
    }
}

/// Polls `SI` until the weight is within `tolerance_g` of `target_g`; returns the readings.
async fn until_near<T>(
    client: &mut MtSicsClient<T>,
    target_g: f64,
    tolerance_g: f64,
) -> Vec<Weighing>
where
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    let deadline = Instant::now() + WATCHDOG;
    let mut seen = Vec::new();
    loop {
        let weighing = client.weight_now().await.expect("SI");
        seen.push(weighing);
        if matches!(weighing, Weighing::Stable { grams } | Weighing::Dynamic { grams } if (grams - target_g).abs() <= tolerance_g)
        {
            return seen;
        }
        assert!(Instant::now() < deadline, "weight never reached {target_g} g: {seen:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_follows_mt_sics_emulator_over_tcp() {
    let python = peers_python("mtsics.transport.tcp", "mt-sics-emulator==0.1.1");
    let (port, control) = (free_port(), free_port());
    let _emulator = Peer::spawn(
        "mt-sics-emulator",
        Command::new(python)
            .args(["-m", "mtsics.transport.tcp", "--host", "127.0.0.1", "--profile", "mt-xs204"])
            .args(["--port", &port.to_string(), "--control-port", &control.to_string()]),
    );
    wait_for("mt-sics-emulator", || TcpStream::connect(("127.0.0.1", control)).is_ok());
    let config = ClientConfig {
        reply_timeout: Duration::from_secs(5),
        stable_timeout: Duration::from_secs(10),
    };
    let mut client =
        connect(&Endpoint::Tcp(format!("127.0.0.1:{port}")), config).await.expect("connect");

    assert_eq!(client.serial_number().await.as_deref(), Ok("B246813579"));
    // Its I2 answers what I1 should, and its SI answers `SI S`: both tolerated.
    assert!(client.balance_data().await.is_ok());
    assert!(http_post(control, "/weight", r#"{"value": 12.3456, "snap": true}"#).contains("200"));
    let snapped = until_near(&mut client, 12.3456, 1e-9).await;
    assert_eq!(snapped.last().copied().map(grams), Some(12.3456));

    // Settling towards a target with noise: readings follow it.
    assert!(http_post(control, "/weight", r#"{"target": 20}"#).contains("200"));
    let settling = until_near(&mut client, 20.0, 0.01).await;
    assert!(settling.len() > 1, "the emulator settles over time: {settling:?}");
    let stable = client.weight_stable().await.expect("S");
    assert!((grams(stable) - 20.0).abs() < 0.01, "{stable:?}");

    // Tare, then the net weight is about zero.
    assert!(http_post(control, "/weight", r#"{"value": 50.0, "snap": true}"#).contains("200"));
    until_near(&mut client, 50.0, 1e-9).await;
    let tare_g = client.tare().await.expect("T");
    assert!((tare_g - 50.0).abs() < 1e-9, "{tare_g}");
    assert_eq!(client.weight_now().await.map(grams), Ok(0.0));

    // Streaming follows a change, and @ stops it.
    client.start_streaming().await.expect("SIR");
    assert!(http_post(control, "/weight", r#"{"value": 61.5, "snap": true}"#).contains("200"));
    let deadline = Instant::now() + WATCHDOG;
    loop {
        let weighing = client.next_streamed().await.expect("SIR line");
        if (grams(weighing) - 11.5).abs() < 1e-9 {
            break;
        }
        assert!(Instant::now() < deadline, "stream never showed the new weight");
    }
    client.stop_streaming().await.expect("@ stops SIR");
    // The emulator's @ also clears the tare.
    assert_eq!(client.weight_now().await.map(grams), Ok(61.5));

    // ZI is answered `ZI A` by the emulator.
    assert!(http_post(control, "/weight", r#"{"value": 0.0, "snap": true}"#).contains("200"));
    until_near(&mut client, 0.0, 1e-9).await;
    assert_eq!(client.zero_now().await, Ok(Status::Done));

    // Over capacity (220 g) is an overload state, not an error.
    assert!(http_post(control, "/weight", r#"{"value": 500, "snap": true}"#).contains("200"));
    let deadline = Instant::now() + WATCHDOG;
    while client.weight_now().await != Ok(Weighing::Overload) {
        assert!(Instant::now() < deadline, "no overload");
    }
    assert_eq!(client.weight_stable().await, Ok(Weighing::Overload));
}

/// Starts `sim-balance` with `args` plus a control port; returns it, its control port and
/// the endpoint lines it printed (`tcp ADDR`, `pty PATH`, `serial PATH`).
fn sim_balance(args: &[&str]) -> (Peer, BalanceControl, Vec<String>) {
    let mut peer = Peer::spawn(
        "quama-dose sim-balance",
        Command::new(env!("CARGO_BIN_EXE_quama-dose"))
            .arg("sim-balance")
            // The noise-free balance: these tests check exact protocol numbers.
            .arg("--lag")
            .args(args)
            .args(["--control", "127.0.0.1:0"]),
    );
    let mut control = None;
    let mut endpoints = Vec::new();
    loop {
        let line = peer.line();
        match line.split_once(' ') {
            Some(("control", address)) => control = Some(address.to_string()),
            _ if line == "ready" => break,
            _ => endpoints.push(line),
        }
    }
    let control =
        BalanceControl::connect(&control.expect("sim-balance prints its control address"));
    peer.name = format!("quama-dose sim-balance {endpoints:?}");
    (peer, control, endpoints)
}

struct BalanceControl {
    stream: BufReader<TcpStream>,
}

impl BalanceControl {
    fn connect(address: &str) -> Self {
        let stream = TcpStream::connect(address).expect("control port");
        stream.set_read_timeout(Some(WATCHDOG)).unwrap();
        BalanceControl { stream: BufReader::new(stream) }
    }

    fn ask(&mut self, line: &str) -> String {
        writeln!(self.stream.get_mut(), "{line}").expect("control write");
        let mut reply = String::new();
        self.stream.read_line(&mut reply).expect("control reply within the watchdog");
        reply.trim().to_string()
    }

    /// Puts `grams` on the pan and waits until the balance reads it, stable.
    fn settle(&mut self, grams: f64) {
        assert_eq!(self.ask(&format!("load {grams}")), "ok");
        let expected = format!("net {grams} stable");
        wait_for("sim-balance settling", || self.ask("status").ends_with(&expected));
    }
}

/// Runs the mettler-toledo-device script on `port` against a balance with 25.5 g on it.
fn mettler_toledo_device_session(port: &Path, control: &mut BalanceControl) {
    let python = peers_python(
        "mettler_toledo_device",
        "mettler-toledo-device==1.5.0 (with serial_interface==2.3.1)",
    );
    control.settle(25.5);
    let script = workspace_root().join("tests/peers/mettler_client.py");
    let mut client = Peer::spawn("mettler_client.py", Command::new(python).arg(script).arg(port));
    let first: serde_json::Value =
        serde_json::from_str(&client.line()).expect("JSON from the script");
    assert!(first.get("error").is_none(), "mettler-toledo-device failed: {first}");
    assert_eq!(first["serial_number"], "QD00000001");
    assert_eq!(first["balance_data"], serde_json::json!(["QD-SIM220", "Simulated", "220.00", "g"]));
    assert_eq!(first["weight_stable"], serde_json::json!([25.5, "g"]));
    assert_eq!(first["weight"], serde_json::json!([25.5, "g", "S"]));
    assert_eq!(first["zero_stable_loaded"], false, "25.5 g is outside the zero range");

    control.settle(1.25);
    client.send_line("next");
    let second: serde_json::Value =
        serde_json::from_str(&client.line()).expect("JSON from the script");
    assert!(second.get("error").is_none(), "mettler-toledo-device failed: {second}");
    assert_eq!(second["zero_stable"], true);
    assert_eq!(second["weight_after_zero"], serde_json::json!([0.0, "g", "S"]));
    assert_eq!(second["zero_immediate"], "S");
    assert!(client.wait().success());
}

#[test]
fn mettler_toledo_device_weighs_on_sim_balance_over_a_socat_pty_pair() {
    let socat = socat();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("tty-a"), dir.path().join("tty-b"));
    let _pair = Peer::spawn(
        "socat",
        Command::new(socat)
            .arg(format!("PTY,link={},rawer", a.display()))
            .arg(format!("PTY,link={},rawer", b.display())),
    );
    wait_for("socat pty pair", || a.exists() && b.exists());
    let a_arg = a.to_string_lossy().into_owned();
    let (_balance, mut control, _) = sim_balance(&["--serial", &a_arg]);
    mettler_toledo_device_session(&b, &mut control);
}

#[test]
fn mettler_toledo_device_weighs_on_the_pty_sim_balance_opens() {
    let (_balance, mut control, endpoints) = sim_balance(&["--pty"]);
    let pty = endpoint(&endpoints, "pty");
    mettler_toledo_device_session(Path::new(&pty), &mut control);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_balance_takes_its_pan_load_from_a_feed() {
    let feed = TcpListener::bind("127.0.0.1:0").unwrap();
    let feed_address = feed.local_addr().unwrap().to_string();
    let (_balance, _control, endpoints) =
        sim_balance(&["--tcp", "127.0.0.1:0", "--feed", &feed_address]);
    let config = ClientConfig {
        reply_timeout: Duration::from_secs(5),
        stable_timeout: Duration::from_secs(10),
    };
    let mut client =
        connect(&Endpoint::Tcp(endpoint(&endpoints, "tcp")), config).await.expect("connect");

    let (tx, publisher) = std::sync::mpsc::channel::<String>();
    let accepting = std::thread::spawn(move || {
        feed.set_nonblocking(false).unwrap();
        let (mut stream, _) = feed.accept().expect("sim-balance connects to the feed");
        for line in publisher {
            if stream.write_all(line.as_bytes()).is_err() {
                return;
            }
        }
    });
    tx.send("0.0 5.0\n".into()).unwrap();
    until_near(&mut client, 5.0, 0.0).await;
    // A bad line is skipped; a line older than the newest applied is dropped.
    tx.send("garbage\n1.0 12.0\n0.5 99.0\n".into()).unwrap();
    until_near(&mut client, 12.0, 0.0).await;
    let stable = client.weight_stable().await.expect("S");
    assert_eq!(stable, Weighing::Stable { grams: 12.0 });
    drop(tx);
    accepting.join().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_sim_balance_is_a_disconnect_not_a_hang() {
    let (mut balance, mut control, endpoints) = sim_balance(&["--tcp", "127.0.0.1:0"]);
    let config = ClientConfig {
        reply_timeout: Duration::from_secs(5),
        stable_timeout: Duration::from_secs(10),
    };
    let mut client =
        connect(&Endpoint::Tcp(endpoint(&endpoints, "tcp")), config).await.expect("connect");
    control.settle(2.0);
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 2.0 }));
    balance.child.kill().unwrap();
    balance.wait();
    let error = client.weight_now().await.unwrap_err();
    assert!(matches!(error, MtSicsError::Disconnected { .. }), "{error:?}");
}

fn endpoint(endpoints: &[String], kind: &str) -> String {
    endpoints
        .iter()
        .find_map(|line| line.strip_prefix(kind).map(|rest| rest.trim().to_string()))
        .unwrap_or_else(|| panic!("sim-balance printed no {kind} endpoint: {endpoints:?}"))
}
