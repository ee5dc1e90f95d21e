//! Misbehaving peers: a controller that stalls, hangs up, or sends malformed, truncated or
//! garbage frames gives the client typed errors, never a hang; garbage sent to the
//! simulated controller ends that connection only, never the server.

use std::time::Duration;

use quama_hardware::xarm::codes::reg;
use quama_hardware::xarm::frame::{
    decode_request, FeedbackKind, FeedbackPush, FrameError, Reply, Request,
};
use quama_hardware::xarm::{
    ClientConfig, ControllerConfig, FollowerConfig, KinematicFollower, ReportKind, ReportReader,
    ServerConfig, SimController, SimXArmServer, Timeouts, XArmClient, XArmError,
};
use tokio::io::{duplex, AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::net::TcpStream;

fn quick() -> ClientConfig {
    let t = Duration::from_millis(300);
    ClientConfig {
        timeouts: Timeouts { default: t, motion_enable: t, moves: t },
        ..Default::default()
    }
}

/// A client wired to a scripted fake controller.
fn pair() -> (XArmClient<DuplexStream>, DuplexStream) {
    let (ours, theirs) = duplex(4096);
    (XArmClient::new(ours, quick()), theirs)
}

/// Reads one request from the fake controller's side.
async fn read_request(peer: &mut DuplexStream) -> Request {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 256];
    loop {
        if let Some((req, _)) = decode_request(&buf).unwrap() {
            return req;
        }
        let n = peer.read(&mut chunk).await.unwrap();
        assert!(n > 0, "client hung up");
        buf.extend_from_slice(&chunk[..n]);
    }
}

fn reply_to(req: &Request, status: u8, data: &[u8]) -> Vec<u8> {
    Reply { tid: req.tid, pid: req.pid, reg: req.reg, status, data: data.to_vec() }.encode()
}

#[tokio::test]
async fn a_stalled_controller_times_out_with_the_register() {
    let (mut client, _peer) = pair();
    let err = client.state().await.unwrap_err();
    assert_eq!(err, XArmError::Timeout { reg: 13, what: "get state", timeout_ms: 300 });
    assert!(err.to_string().contains("within 300 ms"));
    // A timeout is not fatal: a later request with a fresh tid may still succeed.
    assert!(!err.is_fatal());
}

#[tokio::test]
async fn a_late_reply_is_skipped_and_the_right_one_taken() {
    let (mut client, mut peer) = pair();
    let fake = tokio::spawn(async move {
        let first = read_request(&mut peer).await; // left unanswered: times out
        let second = read_request(&mut peer).await;
        let mut bytes = reply_to(&first, 0, &[1]);
        let push = FeedbackPush {
            tid: first.tid,
            pid: first.pid,
            status: 0,
            kind: FeedbackKind::Finished,
            funcode: 21,
            task_id: 1,
            code: 0,
            micros: 5,
        };
        bytes.extend(push.encode());
        bytes.extend(reply_to(&second, 0, &[2]));
        peer.write_all(&bytes).await.unwrap();
        peer
    });
    assert!(matches!(client.state().await, Err(XArmError::Timeout { .. })));
    let state = client.state().await.unwrap();
    assert_eq!(state.code(), 2);
    assert_eq!(client.take_feedback().len(), 1);
    drop(fake.await.unwrap());
}

#[tokio::test]
async fn a_hang_up_is_a_disconnect_and_stays_one() {
    let (mut client, peer) = pair();
    drop(peer);
    let err = client.version().await.unwrap_err();
    assert!(matches!(err, XArmError::Disconnected(_)), "{err}");
    let again = client.state().await.unwrap_err();
    assert!(matches!(again, XArmError::Disconnected(ref m) if m.contains("earlier")), "{again}");
}

#[tokio::test]
async fn a_truncated_reply_then_hang_up_is_a_disconnect() {
    let (mut client, mut peer) = pair();
    let fake = tokio::spawn(async move {
        let req = read_request(&mut peer).await;
        let bytes = reply_to(&req, 0, &[0; 24]);
        peer.write_all(&bytes[..10]).await.unwrap();
    });
    let err = client.tcp_pose().await.unwrap_err();
    fake.await.unwrap();
    assert!(matches!(err, XArmError::Disconnected(ref m) if m.contains("closed")), "{err}");
}

#[tokio::test]
async fn garbage_is_a_frame_error_and_breaks_the_connection() {
    let (mut client, mut peer) = pair();
    let fake = tokio::spawn(async move {
        read_request(&mut peer).await;
        peer.write_all(&[0xde, 0xad, 0xbe, 0xef, 0xff, 0xff, 0, 0]).await.unwrap();
        peer
    });
    let err = client.state().await.unwrap_err();
    assert!(matches!(err, XArmError::Frame(FrameError::BadLength { found: 65535, .. })), "{err}");
    let _peer = fake.await.unwrap();
    assert!(matches!(client.state().await, Err(XArmError::Disconnected(_))));
}

#[tokio::test]
async fn wrong_register_pid_or_length_are_frame_errors() {
    for case in 0..3 {
        let (mut client, mut peer) = pair();
        let fake = tokio::spawn(async move {
            let req = read_request(&mut peer).await;
            let bytes =
                match case {
                    0 => Reply { tid: req.tid, pid: req.pid, reg: 14, status: 0, data: vec![2] }
                        .encode(),
                    1 => Reply { tid: req.tid, pid: 3, reg: req.reg, status: 0, data: vec![2] }
                        .encode(),
                    _ => reply_to(&req, 0, &[2, 2]),
                };
            peer.write_all(&bytes).await.unwrap();
            peer
        });
        let err = client.state().await.unwrap_err();
        let _peer = fake.await.unwrap();
        let expected = match case {
            0 => "reply for register 14: expected register 13",
            1 => "reply with protocol id 3: expected 2 (the request's)",
            _ => "reply to register 13: expected 1 data bytes, got 2",
        };
        assert!(err.to_string().contains(expected), "case {case}: {err}");
    }
}

#[tokio::test]
async fn status_bits_of_a_command_are_resolved_to_codes() {
    let (mut client, mut peer) = pair();
    let fake = tokio::spawn(async move {
        let req = read_request(&mut peer).await;
        peer.write_all(&reply_to(&req, 0x40, &[])).await.unwrap();
        let query = read_request(&mut peer).await;
        assert_eq!(query.reg, reg::GET_ERROR_WARNING);
        peer.write_all(&reply_to(&query, 0x40, &[31, 0])).await.unwrap();
        peer
    });
    let err = client.motion_enable(true).await.unwrap_err();
    let _peer = fake.await.unwrap();
    assert_eq!(err.to_string(), "xArm controller error 31: collision: abnormal joint current");
}

#[tokio::test]
async fn report_stream_faults_are_typed() {
    // Garbage length.
    let (ours, mut theirs) = duplex(4096);
    let mut reports = ReportReader::new(ours, ReportKind::Rich, Duration::from_millis(300));
    theirs.write_all(&[0, 0, 0, 233, 0, 0]).await.unwrap();
    let err = reports.next().await.unwrap_err();
    assert!(matches!(err, XArmError::Report(_)), "{err}");
    // Stalled.
    let (ours, _theirs) = duplex(4096);
    let mut reports = ReportReader::new(ours, ReportKind::Real, Duration::from_millis(200));
    let err = reports.next().await.unwrap_err();
    assert!(err.to_string().contains("no real report packet for 200 ms"), "{err}");
    // Closed mid-packet.
    let (ours, mut theirs) = duplex(4096);
    let mut reports = ReportReader::new(ours, ReportKind::Normal, Duration::from_millis(300));
    theirs.write_all(&[0, 0, 0, 145, 1, 2, 3]).await.unwrap();
    drop(theirs);
    let err = reports.next().await.unwrap_err();
    assert!(matches!(err, XArmError::Disconnected(ref m) if m.contains("closed")), "{err}");
}

async fn server() -> SimXArmServer {
    let config = ControllerConfig::default();
    let backend = KinematicFollower::new(config.start_pose, FollowerConfig::default());
    let server_config = ServerConfig {
        command_tcp: Some("127.0.0.1:0".parse().unwrap()),
        ..ServerConfig::default()
    };
    SimXArmServer::start(server_config, SimController::new(config, Box::new(backend)))
        .await
        .unwrap()
}

/// Reads until the server closes the connection, which it must do within a second.
async fn expect_closed(stream: &mut TcpStream) {
    let mut sink = [0u8; 512];
    let closed = tokio::time::timeout(Duration::from_secs(1), async {
        loop {
            match stream.read(&mut sink).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "the server kept a garbage connection open");
}

#[tokio::test]
async fn the_server_drops_garbage_connections_and_keeps_serving() {
    let server = server().await;
    let addr = server.command_tcp_addr().unwrap();
    let garbage: [&[u8]; 4] = [
        &[0, 1, 0, 9, 0, 1, 13],              // unknown protocol id
        &[0, 1, 0, 2, 0, 0],                  // length 0
        &[0, 1, 0, 2, 0xff, 0xff, 1, 2, 3],   // length beyond the limit
        b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", // another protocol altogether
    ];
    for bytes in garbage {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(bytes).await.unwrap();
        expect_closed(&mut s).await;
    }
    // Truncated frames and hang-ups mid-frame.
    for cut in 1..7 {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(&Request { tid: 1, pid: 2, reg: 11, params: vec![8, 1] }.encode()[..cut])
            .await
            .unwrap();
        drop(s);
    }
    // A client that never reads its replies does not block the others.
    let mut hog = TcpStream::connect(addr).await.unwrap();
    for tid in 1..50u16 {
        hog.write_all(&Request { tid, pid: 2, reg: 1, params: vec![] }.encode()).await.unwrap();
    }
    let stream = TcpStream::connect(addr).await.unwrap();
    let mut client = XArmClient::new(stream, ClientConfig::default());
    assert_eq!(client.version().await.unwrap().axis, 6);
    // Parameters of the wrong size are a warning, not a dropped connection.
    let reply = client.request(reg::SET_STATE, vec![0, 0, 0]).await.unwrap();
    assert_eq!(reply.status & 0x28, 0x28);
    assert!(matches!(client.check().await, Err(XArmError::Warning { code: 12, .. })));
}
