//! The CAN load-cell driver against third-party peers.
//!
//! - A python `canopen` 2.4.1 LocalNode (tests/peers/can_load_cell_node.py, object dictionary
//!   tests/peers/load_cell.eds) on python-can 4.6.1's slcan interface, on one end of a socat
//!   pty pair; the driver's `SlcanBus` on the other end must follow the weights the node
//!   publishes, tare and zero it by SDO, and see the pty vanish as a disconnect.
//! - python-can's `CanutilsLogReader` reads the candump log the driver recorded meanwhile,
//!   frame for frame; our reader reads a log python-can's `CanutilsLogWriter` wrote.
//! - socketcand: no socketcand server is installable here, so the test runs a small
//!   socketcand-protocol hub of its own (built on the driver's codec); python-can's socketcand
//!   client (carrying the canopen node) and the driver's `SocketcandBus` both connect to it.
//!
//! Peers come from `$QUAMA_PEERS_PYTHON` or `<workspace>/.venv-peers/bin/python`, and socat
//! from PATH; a missing one fails the test with what to install. Every spawned process is
//! killed when the test ends, has its own watchdog (the node exits after 90 s, socat after
//! 60 s without traffic), and every wait on one is bounded.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use quama_hardware::can::candump::{Direction, LogFrame, LogReader};
use quama_hardware::can::canopen::{ObjectAddress, SdoError};
use quama_hardware::can::*;
use quama_station::{Scale, ScaleError, ScaleReading, WeightStatus};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::process::{Child, ChildStdin, ChildStdout, Command};

/// The longest any single wait on a peer may take.
const STEP: Duration = Duration::from_secs(15);
const PEERS: &str = "python-can==4.6.1 canopen==2.4.1 pyserial==3.5";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn peers_dir() -> PathBuf {
    root().join("tests").join("peers")
}

/// The peers' interpreter, checked to have the packages.
fn peers_python() -> PathBuf {
    let python = std::env::var_os("QUAMA_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv-peers/bin/python"));
    let install = format!(
        "python3 -m venv .venv-peers && .venv-peers/bin/pip install {PEERS} (or set QUAMA_PEERS_PYTHON)"
    );
    assert!(
        python.exists(),
        "CAN peer tests need {PEERS}; no interpreter at {}: {install}",
        python.display()
    );
    let check = std::process::Command::new(&python)
        .args(["-c", "import can, canopen, serial; assert can.__version__ == '4.6.1', can.__version__; print(canopen.__version__)"])
        .output()
        .expect("running the peers' python");
    assert!(
        check.status.success(),
        "the peers' python at {} lacks {PEERS}: {}\n{install}",
        python.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    python
}

fn socat() -> PathBuf {
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths).map(|p| p.join("socat")).find(|p| p.is_file())
    });
    found.unwrap_or_else(|| {
        panic!("CAN slcan peer test needs socat on PATH: apt-get install -y socat")
    })
}

async fn within<T>(what: &str, future: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(STEP, future)
        .await
        .unwrap_or_else(|_| panic!("watchdog: no {what} within {STEP:?}"))
}

/// Two linked ptys made by socat, `a` for the python node, `b` for the driver.
struct PtyPair {
    socat: Child,
    a: PathBuf,
    b: PathBuf,
}

async fn pty_pair(dir: &Path) -> PtyPair {
    let (a, b) = (dir.join("tty-node"), dir.join("tty-driver"));
    let socat = Command::new(socat())
        .args(["-T", "60"])
        .arg(format!("PTY,link={},rawer", a.display()))
        .arg(format!("PTY,link={},rawer", b.display()))
        .kill_on_drop(true)
        .spawn()
        .expect("starting socat");
    within("pty links from socat", async {
        while !(a.exists() && b.exists()) {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    PtyPair { socat, a, b }
}

/// The python load cell, driven over its stdin and stdout.
struct Node {
    _child: Child,
    stdin: ChildStdin,
    stdout: Lines<BufReader<ChildStdout>>,
}

impl Node {
    fn spawn(args: &[&str]) -> Node {
        let mut child = Command::new(peers_python())
            .arg(peers_dir().join("can_load_cell_node.py"))
            .args(args)
            .args(["--watchdog-s", "90"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .expect("starting the canopen load-cell node");
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout")).lines();
        Node { _child: child, stdin, stdout }
    }

    async fn line(&mut self, what: &str) -> String {
        within(what, self.stdout.next_line())
            .await
            .expect("reading the node's stdout")
            .unwrap_or_else(|| {
                panic!("the load-cell node exited while waiting for {what} (its stderr is above)")
            })
    }

    async fn expect(&mut self, want: &str) {
        let got = self.line(want).await;
        assert_eq!(got, want, "the load-cell node said something else");
    }

    async fn command(&mut self, command: &str) -> String {
        within("writing to the node", self.stdin.write_all(format!("{command}\n").as_bytes()))
            .await
            .expect("writing to the node");
        self.line(command).await
    }
}

/// Records every frame the driver sees, in order, with its direction.
#[derive(Clone, Default)]
struct Seen(Arc<Mutex<Vec<(Direction, CanFrame)>>>);

struct TapBus<B> {
    inner: B,
    seen: Seen,
}

#[async_trait]
impl<B: CanBus> CanBus for TapBus<B> {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        let frame = self.inner.recv().await?;
        self.seen.0.lock().unwrap().push((Direction::Rx, frame));
        Ok(frame)
    }
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.inner.send(frame).await?;
        self.seen.0.lock().unwrap().push((Direction::Tx, *frame));
        Ok(())
    }
}

fn config() -> CanLoadCellConfig {
    CanLoadCellConfig {
        sdo_timeout_s: 2.0,
        ..CanLoadCellConfig::new(NodeId::new(1).unwrap(), Scaling::DecimalDigits(2))
    }
}

fn wall_clock() -> impl Fn() -> f64 + Send + 'static {
    let t0 = std::time::Instant::now();
    move || t0.elapsed().as_secs_f64()
}

/// Reads until a reading satisfies `want` (timeouts while the node warms up are retried).
async fn read_until(
    cell: &mut impl Scale,
    what: &str,
    want: impl Fn(&ScaleReading) -> bool,
) -> ScaleReading {
    let mut last = None;
    let deadline = tokio::time::Instant::now() + STEP;
    while tokio::time::Instant::now() < deadline {
        match cell.read().await {
            Ok(r) if want(&r) => return r,
            Ok(r) => last = Some(Ok(r)),
            Err(e @ ScaleError::Timeout { .. }) => last = Some(Err(e)),
            Err(e) => panic!("reading {what}: {e}"),
        }
    }
    panic!("no reading of {what} within {STEP:?}; last: {last:?}")
}

#[tokio::test]
async fn canopen_node_over_slcan_feeds_the_driver_and_python_can_reads_its_log() {
    let dir = tempfile::tempdir().unwrap();
    let pair = pty_pair(dir.path()).await;
    let mut node = Node::spawn(&["--interface", "slcan", "--channel", pair.a.to_str().unwrap()]);
    node.expect("ready").await;

    let setup = SlcanSetup {
        bitrate: slcan::SlcanBitrate::from_bits_per_s(500_000).unwrap(),
        listen_only: false,
    };
    let slcan = SlcanBus::open_serial(pair.b.to_str().unwrap(), 115_200, setup).await.unwrap();
    let seen = Seen::default();
    let log_path = dir.path().join("driver.log");
    let log = std::io::BufWriter::new(std::fs::File::create(&log_path).unwrap());
    let bus = RecordingBus::new(TapBus { inner: slcan, seen: seen.clone() }, log, "can0");
    let mut cell = CanLoadCell::start(bus, config(), wall_clock()).await.unwrap();
    node.expect("operational").await;

    assert_eq!(node.command("set 12345 1").await, "ok 12345 1");
    read_until(&mut cell, "123.45 g stable", |r| {
        r.grams == 123.45 && r.status == WeightStatus::Stable
    })
    .await;
    assert_eq!(node.command("set 20000 0").await, "ok 20000 0");
    read_until(&mut cell, "200 g dynamic", |r| {
        r.grams == 200.0 && r.status == WeightStatus::Dynamic
    })
    .await;
    node.command("set 2147483647 3").await;
    read_until(&mut cell, "an overload", |r| r.status == WeightStatus::Overload).await;
    node.command("set -5 5").await;
    read_until(&mut cell, "an underload", |r| r.status == WeightStatus::Underload).await;
    node.command("set 20000 1").await;
    read_until(&mut cell, "200 g stable", |r| r.grams == 200.0 && r.status == WeightStatus::Stable)
        .await;

    // Tare and zero go to the node's own objects by SDO.
    cell.tare().await.unwrap();
    assert_eq!(node.command("state").await, "state OPERATIONAL 20000 20000 0");
    read_until(&mut cell, "0 g after tare", |r| r.grams == 0.0).await;
    node.command("set 25000 1").await;
    read_until(&mut cell, "50 g net", |r| r.grams == 50.0).await;
    cell.zero().await.unwrap();
    assert_eq!(node.command("state").await, "state OPERATIONAL 25000 0 25000");
    read_until(&mut cell, "250 g after zero", |r| r.grams == 250.0).await;
    assert_eq!(cell.sdo_read(DECIMAL_DIGITS).await.unwrap(), [2]);
    let missing = ObjectAddress { index: 0x2000, subindex: 0 };
    assert!(matches!(
        cell.sdo_read(missing).await,
        Err(CanError::Sdo(SdoError::Aborted { code: 0x0602_0000, .. }))
    ));
    let device_type = ObjectAddress { index: 0x1000, subindex: 0 };
    assert!(matches!(
        cell.sdo_write(device_type, &[0, 0, 0, 0]).await,
        Err(CanError::Sdo(SdoError::Aborted { code: 0x0601_0002, .. }))
    ));

    // The node goes away, then the "adapter" (socat, holding the pty masters) is unplugged:
    // the driver says so.
    assert_eq!(node.command("quit").await, "bye");
    let mut pair = pair;
    pair.socat.kill().await.unwrap();
    let end = within("the driver noticing the node is gone", async {
        loop {
            match cell.read().await {
                Ok(_) | Err(ScaleError::Timeout { .. }) => continue,
                Err(e) => return e,
            }
        }
    })
    .await;
    assert!(matches!(end, ScaleError::Disconnected(_)), "{end:?}");
    drop(cell);

    let seen = seen.0.lock().unwrap().clone();
    compare_python_reading_of_log(&log_path, &seen).await;
}

/// python-can's reading of the driver's log must be, frame for frame, what the driver saw.
async fn compare_python_reading_of_log(log_path: &Path, seen: &[(Direction, CanFrame)]) {
    let output = within(
        "python-can reading the log",
        Command::new(peers_python())
            .arg(peers_dir().join("can_read_log.py"))
            .arg(log_path)
            .kill_on_drop(true)
            .output(),
    )
    .await
    .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let python: Vec<serde_json::Value> = String::from_utf8(output.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let ours: Vec<_> =
        LogReader::new(std::io::BufReader::new(std::fs::File::open(log_path).unwrap()))
            .collect::<Result<_, _>>()
            .unwrap();
    assert!(seen.len() > 10, "NMT, SDO both ways and a TPDO per weight, saw {}", seen.len());
    assert_eq!(python.len(), seen.len(), "python-can read every frame the driver saw");
    assert_eq!(ours.len(), seen.len());
    for ((msg, (direction, frame)), record) in python.iter().zip(seen).zip(&ours) {
        assert_eq!(msg["id"], frame.id().raw(), "{msg}");
        assert_eq!(msg["extended"], frame.id().is_extended(), "{msg}");
        assert_eq!(msg["remote"], frame.is_remote(), "{msg}");
        assert_eq!(msg["error"], false, "{msg}");
        assert_eq!(msg["rx"], *direction == Direction::Rx, "{msg}");
        assert_eq!(msg["dlc"], frame.dlc(), "{msg}");
        assert_eq!(msg["data"], hex(frame.data()), "{msg}");
        assert_eq!(msg["channel"], "can0");
        let python_us = (msg["timestamp"].as_f64().unwrap() * 1e6).round() as u64;
        assert!(python_us.abs_diff(record.timestamp_us) <= 1, "{msg} vs {record}");
    }
    let kinds: HashSet<u32> = seen.iter().map(|(_, f)| f.id().raw()).collect();
    assert!(
        kinds.is_superset(&[0x000, 0x181, 0x581, 0x601].into()),
        "NMT, TPDO and SDO both ways: {kinds:?}"
    );
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02x}")).collect()
}

#[tokio::test]
async fn the_driver_reads_a_log_python_can_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("python.log");
    let output = within(
        "python-can writing a log",
        Command::new(peers_python())
            .arg(peers_dir().join("can_write_log.py"))
            .arg(&log_path)
            .kill_on_drop(true)
            .output(),
    )
    .await
    .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let written: Vec<serde_json::Value> = String::from_utf8(output.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let records: Vec<_> =
        LogReader::new(std::io::BufReader::new(std::fs::File::open(&log_path).unwrap()))
            .collect::<Result<_, _>>()
            .unwrap();
    assert_eq!(records.len(), written.len());
    for (msg, record) in written.iter().zip(&records) {
        let stamp_us = (msg["timestamp"].as_f64().unwrap() * 1e6).round() as u64;
        assert_eq!(record.timestamp_us, stamp_us, "{msg}");
        assert_eq!(msg["channel"], record.channel.as_str(), "{msg}");
        match &record.frame {
            LogFrame::Error { data, .. } => {
                assert_eq!(msg["error"], true, "{msg}");
                assert_eq!(msg["data"], hex(data));
                assert_eq!(
                    record.direction, None,
                    "python-can writes error frames without direction"
                );
            }
            LogFrame::Can(frame) => {
                assert_eq!(msg["error"], false, "{msg}");
                assert_eq!(msg["id"], frame.id().raw(), "{msg}");
                assert_eq!(msg["extended"], frame.id().is_extended(), "{msg}");
                assert_eq!(msg["remote"], frame.is_remote(), "{msg}");
                assert_eq!(msg["data"], hex(frame.data()), "{msg}");
                let direction = if msg["rx"] == true { Direction::Rx } else { Direction::Tx };
                assert_eq!(record.direction, Some(direction), "{msg}");
            }
        }
    }
    // Replayed as can0's bus: received frames only, no error frame, no other channel.
    let mut bus = ReplayBus::open(&log_path, Some("can0"), Pacing::AsFastAsRead).unwrap();
    let mut played = Vec::new();
    loop {
        match bus.recv().await {
            Ok(frame) => played.push(frame.to_string()),
            Err(CanError::Disconnected { .. }) => break,
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(
        played,
        [
            "701#05",
            "181#0000000000",
            "181#D204000000",
            "181#C409000000",
            "181#C409000001",
            "181#C509000001",
            "181#88FFFFFF01",
            "1ABCDEF0#DEAD",
            "601#R"
        ]
    );
}

/// A minimal socketcand-protocol hub on loopback: every client's `< send >` goes to all the
/// other clients as `< frame >`. Built on the driver's codec, for lack of an installable
/// socketcand; python-can's own client checks that it speaks the protocol.
mod hub {
    use quama_hardware::can::socketcand::{self, SimpleMessage, SocketcandMessage};
    use quama_hardware::can::CanFrame;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::{TcpListener, TcpStream};
    use tokio::sync::broadcast;
    use tokio::task::JoinSet;

    pub async fn start() -> (String, JoinSet<()>) {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let address = listener.local_addr().unwrap().to_string();
        let mut tasks = JoinSet::new();
        tasks.spawn(async move {
            let (bus, _) = broadcast::channel::<(usize, CanFrame)>(256);
            let mut clients = JoinSet::new();
            for id in 0.. {
                let Ok((stream, _)) = listener.accept().await else { return };
                let bus = bus.clone();
                clients.spawn(async move {
                    let _ = serve(id, stream, bus).await;
                });
            }
        });
        (address, tasks)
    }

    async fn next(stream: &mut TcpStream, buf: &mut Vec<u8>) -> Option<SocketcandMessage> {
        loop {
            match socketcand::decode(buf) {
                Ok(Some(message)) => return Some(message),
                Ok(None) => {}
                Err(_) => continue,
            }
            if stream.read_buf(buf).await.ok()? == 0 {
                return None;
            }
        }
    }

    async fn serve(
        id: usize,
        mut stream: TcpStream,
        bus: broadcast::Sender<(usize, CanFrame)>,
    ) -> Option<()> {
        stream.set_nodelay(true).ok()?;
        let mut buf = Vec::new();
        stream.write_all(&socketcand::encode_simple(&SimpleMessage::Hi)).await.ok()?;
        let SocketcandMessage::Open(_) = next(&mut stream, &mut buf).await? else { return None };
        stream.write_all(&socketcand::encode_simple(&SimpleMessage::Ok)).await.ok()?;
        let SocketcandMessage::RawMode = next(&mut stream, &mut buf).await? else { return None };
        stream.write_all(&socketcand::encode_simple(&SimpleMessage::Ok)).await.ok()?;
        let mut frames = bus.subscribe();
        loop {
            tokio::select! {
                message = next(&mut stream, &mut buf) => {
                    if let SocketcandMessage::Send(frame) = message? {
                        let _ = bus.send((id, frame));
                    }
                }
                received = frames.recv() => {
                    let (from, frame) = received.ok()?;
                    if from != id {
                        let now_us = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).ok()?.as_micros() as u64;
                        stream.write_all(&socketcand::encode_frame(&frame, now_us).ok()?).await.ok()?;
                    }
                }
            }
        }
    }
}

#[tokio::test]
async fn canopen_node_over_python_can_socketcand_feeds_the_driver() {
    let (address, mut hub) = hub::start().await;
    let port = address.rsplit(':').next().unwrap().to_string();
    let mut node =
        Node::spawn(&["--interface", "socketcand", "--channel", "can0", "--port", &port]);
    node.expect("ready").await;
    let bus = SocketcandBus::connect(&address, "can0", STEP).await.unwrap();
    let mut cell = CanLoadCell::start(bus, config(), wall_clock()).await.unwrap();
    node.expect("operational").await;

    node.command("set 5000 1").await;
    read_until(&mut cell, "50 g stable", |r| r.grams == 50.0 && r.status == WeightStatus::Stable)
        .await;
    node.command("set 7550 0").await;
    read_until(&mut cell, "75.5 g dynamic", |r| {
        r.grams == 75.5 && r.status == WeightStatus::Dynamic
    })
    .await;
    cell.tare().await.unwrap();
    assert_eq!(node.command("state").await, "state OPERATIONAL 7550 7550 0");
    read_until(&mut cell, "0 g after tare", |r| r.grams == 0.0).await;

    // The hub goes away: the driver's connection drops.
    hub.abort_all();
    while hub.join_next().await.is_some() {}
    let end = within("the driver noticing the hub is gone", async {
        loop {
            match cell.read().await {
                Ok(_) | Err(ScaleError::Timeout { .. }) => continue,
                Err(e) => return e,
            }
        }
    })
    .await;
    assert!(matches!(end, ScaleError::Disconnected(_)), "{end:?}");
}
