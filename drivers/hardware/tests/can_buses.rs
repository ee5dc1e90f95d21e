//! The byte-stream backends over in-memory pipes (slcan, socketcand), the candump recorder,
//! and replay of logs (ours and python-can's format) as a bus and as a balance.

use std::time::Duration;

use quama_hardware::can::*;
use quama_station::{Scale, ScaleError, WeightStatus};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CanId::Standard(id), data).unwrap()
}

async fn read_exactly(peer: &mut DuplexStream, want: usize) -> Vec<u8> {
    let mut got = vec![0u8; want];
    tokio::time::timeout(Duration::from_secs(5), peer.read_exact(&mut got)).await.unwrap().unwrap();
    got
}

async fn recv(bus: &mut impl CanBus) -> Result<CanFrame, CanError> {
    tokio::time::timeout(Duration::from_secs(5), bus.recv()).await.expect("recv hung")
}

fn setup() -> SlcanSetup {
    SlcanSetup {
        bitrate: slcan::SlcanBitrate::from_bits_per_s(500_000).unwrap(),
        listen_only: false,
    }
}

#[tokio::test]
async fn slcan_bus_sets_up_sends_and_receives() {
    let (ours, mut adapter) = tokio::io::duplex(1024);
    let mut bus = SlcanBus::open(ours, setup()).await.unwrap();
    assert_eq!(read_exactly(&mut adapter, 7).await, b"C\rS6\rO\r");
    bus.send(&frame(0x000, &[0x01, 0x01])).await.unwrap();
    assert_eq!(read_exactly(&mut adapter, 10).await, b"t00020101\r");
    // Replies and a peer's setup lines are skipped; a frame split over writes is joined.
    adapter.write_all(b"\rz\rC\rS6\rO\rt18153930").await.unwrap();
    let pending = tokio::spawn(async move {
        let got = recv(&mut bus).await;
        (bus, got)
    });
    adapter.write_all(b"000001\r").await.unwrap();
    let (mut bus, got) = pending.await.unwrap();
    assert_eq!(got.unwrap(), frame(0x181, &[0x39, 0x30, 0, 0, 1]));
    // Garbage is an error for one recv; the next frame still arrives.
    adapter.write_all(b"t18G\xff\rT0000018120102\r").await.unwrap();
    assert!(matches!(
        recv(&mut bus).await,
        Err(CanError::Slcan(slcan::SlcanError::BadLine { .. }))
    ));
    assert_eq!(
        recv(&mut bus).await.unwrap(),
        CanFrame::new(CanId::Extended(0x181), &[1, 2]).unwrap()
    );
    adapter.write_all(b"\x07").await.unwrap();
    assert!(matches!(recv(&mut bus).await, Err(CanError::Slcan(slcan::SlcanError::Refused))));
    adapter.write_all(&[b'x'; 100]).await.unwrap();
    assert!(matches!(
        recv(&mut bus).await,
        Err(CanError::Slcan(slcan::SlcanError::LineTooLong { .. }))
    ));
    drop(adapter);
    assert!(matches!(recv(&mut bus).await, Err(CanError::Disconnected { backend: "slcan", .. })));
    assert!(
        matches!(recv(&mut bus).await, Err(CanError::Disconnected { .. })),
        "stays disconnected"
    );
}

#[tokio::test]
async fn slcan_recv_is_cancel_safe() {
    let (ours, mut adapter) = tokio::io::duplex(1024);
    let mut bus = SlcanBus::open(ours, setup()).await.unwrap();
    adapter.write_all(b"t1812").await.unwrap();
    // A recv abandoned mid-line must not lose the half line it had read.
    assert!(tokio::time::timeout(Duration::from_millis(20), bus.recv()).await.is_err());
    adapter.write_all(b"0102\r").await.unwrap();
    assert_eq!(recv(&mut bus).await.unwrap(), frame(0x181, &[1, 2]));
}

#[tokio::test]
async fn opening_a_missing_serial_port_is_a_typed_error() {
    let setup = setup();
    match SlcanBus::open_serial("/nonexistent/ttyQUAMA", 115_200, setup).await {
        Err(CanError::InterfaceUnavailable { backend: "slcan", interface, .. }) => {
            assert_eq!(interface, "/nonexistent/ttyQUAMA")
        }
        other => panic!("expected InterfaceUnavailable, got {:?}", other.err()),
    }
}

/// Plays the server side of a socketcand handshake on `server`.
async fn serve_handshake(server: &mut DuplexStream, open_answer: &[u8]) {
    server.write_all(b"< hi >").await.unwrap();
    assert_eq!(read_exactly(server, 13).await, b"< open can0 >");
    server.write_all(open_answer).await.unwrap();
    if open_answer == b"< ok >" {
        assert_eq!(read_exactly(server, 11).await, b"< rawmode >");
        server.write_all(b"< ok >").await.unwrap();
    }
}

#[tokio::test]
async fn socketcand_bus_handshakes_sends_and_receives() {
    let (ours, mut server) = tokio::io::duplex(1024);
    let client = tokio::spawn(async move {
        SocketcandBus::handshake(ours, "can0", Duration::from_secs(5)).await
    });
    serve_handshake(&mut server, b"< ok >").await;
    let mut bus = client.await.unwrap().unwrap();
    bus.send(&frame(0x601, &[0x40, 0x32, 0x61, 0, 0, 0, 0, 0])).await.unwrap();
    assert_eq!(read_exactly(&mut server, 38).await, b"< send 601 8 40 32 61 00 00 00 00 00 >");
    server.write_all(b"< frame 181 1700000000.000000 3930000001 >< echo >").await.unwrap();
    assert_eq!(recv(&mut bus).await.unwrap(), frame(0x181, &[0x39, 0x30, 0, 0, 1]));
    server.write_all(b"junk< frame 181 1.0 01 >").await.unwrap();
    assert!(matches!(
        recv(&mut bus).await,
        Err(CanError::Socketcand(socketcand::SocketcandError::Garbage(_)))
    ));
    assert_eq!(recv(&mut bus).await.unwrap(), frame(0x181, &[1]));
    server.write_all(b"< error bus off >").await.unwrap();
    assert!(
        matches!(recv(&mut bus).await, Err(CanError::Socketcand(socketcand::SocketcandError::Server(m))) if m == "bus off")
    );
    let remote = CanFrame::remote(CanId::Standard(0x181), 0).unwrap();
    assert!(bus.send(&remote).await.is_err());
    drop(server);
    assert!(matches!(
        recv(&mut bus).await,
        Err(CanError::Disconnected { backend: "socketcand", .. })
    ));
}

#[tokio::test]
async fn socketcand_handshake_failures_are_typed() {
    let (ours, mut server) = tokio::io::duplex(1024);
    let client = tokio::spawn(async move {
        SocketcandBus::handshake(ours, "can0", Duration::from_secs(5)).await
    });
    serve_handshake(&mut server, b"< error no such device >").await;
    match client.await.unwrap() {
        Err(CanError::InterfaceUnavailable { reason, .. }) => assert_eq!(reason, "no such device"),
        other => panic!("expected InterfaceUnavailable, got {:?}", other.err()),
    }

    let (ours, mut server) = tokio::io::duplex(1024);
    server.write_all(b"< ok >").await.unwrap();
    let result = SocketcandBus::handshake(ours, "can0", Duration::from_secs(5)).await;
    assert!(matches!(
        result,
        Err(CanError::Socketcand(socketcand::SocketcandError::Handshake { .. }))
    ));

    let (ours, _silent) = tokio::io::duplex(1024);
    let result = SocketcandBus::handshake(ours, "can0", Duration::from_millis(50)).await;
    assert!(matches!(result, Err(CanError::Timeout { .. })));

    let (ours, server) = tokio::io::duplex(1024);
    drop(server);
    let result = SocketcandBus::handshake(ours, "can0", Duration::from_secs(5)).await;
    assert!(matches!(result, Err(CanError::Disconnected { .. })));
}

#[tokio::test]
async fn connecting_to_no_socketcand_server_is_a_typed_error() {
    // Bind then drop a listener: the port is (almost certainly) closed now.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    drop(listener);
    let result = SocketcandBus::connect(&address, "can0", Duration::from_secs(5)).await;
    assert!(matches!(result, Err(CanError::InterfaceUnavailable { backend: "socketcand", .. })));
}

/// A bus that hands out a fixed list of frames, then reports a disconnect.
struct ListBus(std::collections::VecDeque<CanFrame>, Vec<CanFrame>);

#[async_trait::async_trait]
impl CanBus for ListBus {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        self.0.pop_front().ok_or(CanError::Disconnected { backend: "list", detail: "empty".into() })
    }
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.1.push(*frame);
        Ok(())
    }
}

#[tokio::test]
async fn the_recorder_writes_candump_lines_in_both_directions() {
    let inner =
        ListBus(vec![frame(0x181, &[0x0A, 0x1B, 0x2C, 0x3D, 0, 0, 0, 0])].into(), Vec::new());
    let mut bus = RecordingBus::new(inner, Vec::new(), "can0");
    bus.send(&frame(0x000, &[0x01, 0x01])).await.unwrap();
    bus.recv().await.unwrap();
    assert!(bus.recv().await.is_err());
    let (inner, log) = bus.into_parts();
    assert_eq!(inner.1, [frame(0x000, &[1, 1])]);
    let text = String::from_utf8(log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2);
    assert!(lines[0].ends_with(") can0 000#0101 T"), "{}", lines[0]);
    assert!(lines[1].ends_with(") can0 181#0A1B2C3D00000000 R"), "{}", lines[1]);
    let back: Vec<_> = candump::LogReader::new(text.as_bytes()).collect::<Result<_, _>>().unwrap();
    assert!(back[0].timestamp_us <= back[1].timestamp_us);
    assert!(back[0].timestamp_us > 1_600_000_000_000_000, "Unix time in microseconds");
}

/// A python-can style log: TPDOs of node 1 every 100 ms with the driver's own NMT start (T),
/// another channel, an unmarked line, an error frame, and a remote frame.
const LOG: &str = "\
(1700000000.000000) can0 000#0101 T
(1700000000.050000) can0 181#1027000000 R
(1700000000.100000) can1 181#FFFFFFFF00 R
(1700000000.150000) can0 181#2040000001
(1700000000.200000) can0 20000080#0000000000000000
(1700000000.250000) can0 181#R
(1700000000.350000) can0 181#30750000 R
";

#[tokio::test(start_paused = true)]
async fn replay_plays_received_frames_of_one_channel_at_log_pace() {
    let mut bus = ReplayBus::from_reader(Box::new(LOG.as_bytes()), Some("can0"), Pacing::RealTime);
    let start = tokio::time::Instant::now();
    let mut played = Vec::new();
    loop {
        match bus.recv().await {
            Ok(f) => played.push((f.to_string(), start.elapsed().as_millis())),
            Err(CanError::Disconnected { backend: "replay", detail }) => {
                assert!(detail.contains("line 7"), "{detail}");
                break;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(
        played,
        [
            ("181#1027000000".to_string(), 0),
            ("181#2040000001".to_string(), 100),
            ("181#R".to_string(), 200),
            ("181#30750000".to_string(), 300)
        ]
    );
    assert!(matches!(bus.send(&frame(0, &[1, 1])).await, Err(CanError::Unsupported { .. })));
}

#[tokio::test]
async fn replay_reports_bad_lines_and_carries_on() {
    let log = "(1.0) can0 181#01 R\nnot a log line\n(1.1) can0 181#02 R\n";
    let mut bus = ReplayBus::from_reader(Box::new(log.as_bytes()), None, Pacing::AsFastAsRead);
    assert_eq!(bus.recv().await.unwrap(), frame(0x181, &[1]));
    assert!(matches!(
        bus.recv().await,
        Err(CanError::Log(candump::LogError::Line { line_no: 2, .. }))
    ));
    assert_eq!(bus.recv().await.unwrap(), frame(0x181, &[2]));
}

#[tokio::test(start_paused = true)]
async fn a_replayed_log_is_a_balance() {
    let bus = ReplayBus::from_reader(Box::new(LOG.as_bytes()), Some("can0"), Pacing::RealTime);
    let config = CanLoadCellConfig {
        tare: TareMethod::Software,
        nmt_start: false,
        ..CanLoadCellConfig::new(NodeId::new(1).unwrap(), Scaling::DecimalDigits(2))
    };
    let t0 = tokio::time::Instant::now();
    let mut cell =
        CanLoadCell::start(bus, config, move || t0.elapsed().as_secs_f64()).await.unwrap();
    let r = cell.read().await.unwrap();
    assert_eq!((r.grams, r.status), (100.0, WeightStatus::Dynamic));
    tokio::time::sleep(Duration::from_millis(120)).await;
    let r = cell.read().await.unwrap();
    assert_eq!((r.grams, r.status), (164.16, WeightStatus::Stable));
    tokio::time::sleep(Duration::from_millis(120)).await;
    assert!(matches!(cell.read().await, Err(ScaleError::Protocol(m)) if m.contains("remote")));
    assert_eq!(cell.read().await.unwrap().grams, 164.16, "taken 120 ms ago: still fresh");
    tokio::time::sleep(Duration::from_millis(100)).await;
    let r = cell.read().await.unwrap();
    assert_eq!((r.grams, r.status), (300.0, WeightStatus::Dynamic), "no status byte, one reading");
    // The end of the log came in the same drain as the last reading: it is reported next.
    assert!(matches!(cell.read().await, Err(ScaleError::Disconnected(_))));
}

#[tokio::test]
async fn open_bus_opens_a_replay_and_records_it() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("in.log");
    std::fs::write(&source, LOG).unwrap();
    let recorded = dir.path().join("out.log");
    let backend = CanBackend::Replay {
        path: source,
        channel: Some("can0".into()),
        pacing: Pacing::AsFastAsRead,
    };
    let mut bus = open_bus(&backend, Some(&recorded)).await.unwrap();
    let mut n = 0;
    while bus.recv().await.is_ok() {
        n += 1;
    }
    drop(bus);
    assert_eq!(n, 4);
    let text = std::fs::read_to_string(&recorded).unwrap();
    assert_eq!(text.lines().count(), 4);
    assert!(text.lines().all(|l| l.contains(" can0 181#") && l.ends_with(" R")), "{text}");
    let missing = CanBackend::Replay {
        path: dir.path().join("none.log"),
        channel: None,
        pacing: Pacing::RealTime,
    };
    assert!(matches!(
        open_bus(&missing, None).await.err(),
        Some(CanError::InterfaceUnavailable { .. })
    ));
    let bad_rate = CanBackend::Slcan {
        port: "/dev/null".into(),
        bitrate_bps: 12_345,
        tty_baud: 115_200,
        listen_only: false,
    };
    assert!(matches!(open_bus(&bad_rate, None).await.err(), Some(CanError::Slcan(_))));
    let kernel = CanBackend::Socketcan { interface: "quama-none0".into() };
    assert!(matches!(
        open_bus(&kernel, None).await.err(),
        Some(CanError::InterfaceUnavailable { .. })
    ));
}
