//! The MT-SICS client against scripted peers: the deviations of emulators it must tolerate,
//! and malformed, truncated and garbage replies, stalls and disconnects, each of which must
//! end in a typed error (never a panic, never a hang). Time is tokio's paused clock, so
//! the timeouts elapse at once.

use std::time::Duration;

use quama_hardware::mtsics::client::{ClientConfig, MtSicsClient, Weighing};
use quama_hardware::mtsics::reply::Status;
use quama_hardware::mtsics::MtSicsError;
use quama_station::ScaleError;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, DuplexStream};
use tokio::task::JoinHandle;

/// What the peer does on receiving a command.
enum Then {
    Send(&'static [u8]),
    /// Says nothing (a stalled balance).
    Stall,
    /// Sends these bytes, then closes the link.
    SendAndClose(&'static [u8]),
}

/// A peer that expects `steps` commands in order and answers each as told. Returns the
/// commands it received.
fn scripted(
    steps: Vec<(&'static str, Then)>,
) -> (MtSicsClient<DuplexStream>, JoinHandle<Vec<String>>) {
    let (client_end, peer_end) = tokio::io::duplex(4096);
    let peer = tokio::spawn(async move {
        let (read, mut write) = tokio::io::split(peer_end);
        let mut reader = BufReader::new(read);
        let mut received = Vec::new();
        for (expected, then) in steps {
            let mut line = String::new();
            if reader.read_line(&mut line).await.unwrap_or(0) == 0 {
                break;
            }
            let command = line.trim_end_matches(['\r', '\n']).to_string();
            received.push(command.clone());
            assert_eq!(command, expected, "peer got {received:?}");
            match then {
                Then::Send(bytes) => write.write_all(bytes).await.unwrap(),
                Then::Stall => {}
                Then::SendAndClose(bytes) => {
                    write.write_all(bytes).await.unwrap();
                    return received;
                }
            }
        }
        // Keep the link open until the client is done.
        let mut rest = String::new();
        while reader.read_line(&mut rest).await.unwrap_or(0) > 0 {
            received.push(rest.trim_end().to_string());
            rest.clear();
        }
        received
    });
    let config = ClientConfig {
        reply_timeout: Duration::from_millis(500),
        stable_timeout: Duration::from_secs(3),
    };
    (MtSicsClient::new(client_end, config), peer)
}

#[tokio::test(start_paused = true)]
async fn tolerates_the_emulator_deviations() {
    let (mut client, peer) = scripted(vec![
        ("SI", Then::Send(b"SI S      12.3456 g\r\n")),
        ("S", Then::Send(b"S D      12.3400 g\r\n")),
        ("ZI", Then::Send(b"ZI A\r\n")),
        ("I2", Then::Send(b"I2 A \"B246813579\"\r\n")),
        // CR-only line ends.
        ("SI", Then::Send(b"S D -0.5 g\r")),
        ("TI", Then::Send(b"TI D 3.0 g\r")),
        ("I4", Then::Send(b"I4 A \"B246813579\"\r")),
    ]);
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 12.3456 }));
    assert_eq!(client.weight_stable().await, Ok(Weighing::Dynamic { grams: 12.34 }));
    assert_eq!(client.zero_now().await, Ok(Status::Done));
    assert_eq!(client.balance_data().await.as_deref(), Ok("B246813579"));
    assert_eq!(client.weight_now().await, Ok(Weighing::Dynamic { grams: -0.5 }));
    assert_eq!(client.tare_now().await, Ok((3.0, false)));
    assert_eq!(client.serial_number().await.as_deref(), Ok("B246813579"));
    drop(client);
    assert_eq!(peer.await.unwrap().len(), 7);
}

#[tokio::test(start_paused = true)]
async fn reads_overload_underload_and_converts_units() {
    let (mut client, _peer) = scripted(vec![
        ("SI", Then::Send(b"S +\r\n")),
        ("SI", Then::Send(b"S -\r\n")),
        ("SI", Then::Send(b"S S 0.25 kg\r\n")),
        ("S", Then::Send(b"S S 250 mg\r\n")),
        ("SI", Then::Send(b"S S 1.0 parsec\r\n")),
    ]);
    assert_eq!(client.weight_now().await, Ok(Weighing::Overload));
    assert_eq!(client.weight_now().await, Ok(Weighing::Underload));
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 250.0 }));
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 0.25 }));
    assert!(
        matches!(client.weight_now().await, Err(MtSicsError::UnknownUnit { unit, .. }) if unit == "parsec")
    );
}

#[tokio::test(start_paused = true)]
async fn maps_refusals_and_line_errors_to_typed_errors() {
    let (mut client, _peer) = scripted(vec![
        ("S", Then::Send(b"S I\r\n")),
        ("T", Then::Send(b"T +\r\n")),
        ("Z", Then::Send(b"Z -\r\n")),
        ("ZI", Then::Send(b"ZI I\r\n")),
        ("SI", Then::Send(b"ES\r\n")),
        ("SI", Then::Send(b"ET\r\n")),
        ("SI", Then::Send(b"EL\r\n")),
        ("TI", Then::Send(b"TI L\r\n")),
    ]);
    let busy = client.weight_stable().await;
    assert_eq!(busy, Err(MtSicsError::Busy { command: "S".into() }));
    assert_eq!(ScaleError::from(busy.unwrap_err()), ScaleError::Busy { command: "S".into() });
    let over = client.tare().await.unwrap_err();
    assert_eq!(over, MtSicsError::Overload { command: "T".into() });
    assert_eq!(ScaleError::from(over), ScaleError::Overload);
    assert_eq!(client.zero().await, Err(MtSicsError::Underload { command: "Z".into() }));
    assert_eq!(client.zero_now().await, Err(MtSicsError::Busy { command: "ZI".into() }));
    assert_eq!(client.weight_now().await, Err(MtSicsError::Syntax { command: "SI".into() }));
    assert_eq!(client.weight_now().await, Err(MtSicsError::Transmission { command: "SI".into() }));
    assert_eq!(client.weight_now().await, Err(MtSicsError::Logical { command: "SI".into() }));
    assert_eq!(client.tare_now().await, Err(MtSicsError::BadParameter { command: "TI".into() }));
}

#[tokio::test(start_paused = true)]
async fn malformed_and_garbage_replies_are_typed_errors_and_the_link_goes_on() {
    let (mut client, _peer) = scripted(vec![
        ("SI", Then::Send(b"S S 12.3.4 g\r\n")),
        ("SI", Then::Send(b"S \xff\xfe\x00\r\n")),
        ("SI", Then::Send(b"S S twelve g\r\n")),
        ("SI", Then::Send(b"Z A\r\n")),
        ("@", Then::Send(b"I4 A \"B1\"\r\n")),
        ("I4", Then::Send(b"I4 A \"unterminated\r\n")),
        ("SI", Then::Send(b"S S 1.00 g\r\n")),
    ]);
    assert!(matches!(client.weight_now().await, Err(MtSicsError::Malformed { .. })));
    assert!(matches!(client.weight_now().await, Err(MtSicsError::BadByte { byte: 0xff, .. })));
    assert!(matches!(client.weight_now().await, Err(MtSicsError::Malformed { .. })));
    // A well-formed line answering nothing is skipped; the reply never comes: timeout.
    assert!(matches!(client.weight_now().await, Err(MtSicsError::Timeout { .. })));
    // The next command first resynchronises with @.
    assert!(matches!(client.serial_number().await, Err(MtSicsError::Malformed { .. })));
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 1.0 }));
}

#[tokio::test(start_paused = true)]
async fn skips_stray_lines_and_rejects_floods_of_them() {
    let (mut client, _peer) = scripted(vec![
        ("SI", Then::Send(b"S S 1.0 g\r\nZ A\r\nS S 2.0 g\r\n")),
        ("I4", Then::Send(b"S S 2.0 g\r\nI4 A \"X1\"\r\n")),
    ]);
    // The first matching line answers SI; the rest are stale by the next command.
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 1.0 }));
    assert_eq!(client.serial_number().await.as_deref(), Ok("X1"));

    let flood: &'static [u8] = "Z A\r\n".repeat(100).leak().as_bytes();
    let (mut client, _peer) = scripted(vec![("SI", Then::Send(flood))]);
    assert!(matches!(client.weight_now().await, Err(MtSicsError::Unexpected { .. })));
}

#[tokio::test(start_paused = true)]
async fn over_long_lines_are_rejected() {
    let long: &'static [u8] = format!("S S {} g\r\n", "1".repeat(400)).leak().as_bytes();
    let (mut client, _peer) =
        scripted(vec![("SI", Then::Send(long)), ("SI", Then::Send(b"S S 3.5 g\r\n"))]);
    assert!(matches!(client.weight_now().await, Err(MtSicsError::LineTooLong { .. })));
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 3.5 }));
}

#[tokio::test(start_paused = true)]
async fn a_stall_times_out_and_the_next_command_resynchronises_with_reset() {
    let (mut client, peer) = scripted(vec![
        ("S", Then::Stall),
        ("@", Then::Send(b"S S 9.99 g\r\nI4 A \"B1\"\r\n")),
        ("SI", Then::Send(b"S D 4.2 g\r\n")),
    ]);
    let stalled = client.weight_stable().await.unwrap_err();
    assert_eq!(stalled, MtSicsError::Timeout { command: "S".into(), timeout_ms: 3000 });
    assert!(matches!(ScaleError::from(stalled), ScaleError::Timeout { timeout_ms: 3000, .. }));
    // The late S reply (9.99 g) is dropped by the resync, not taken for SI's answer.
    assert_eq!(client.weight_now().await, Ok(Weighing::Dynamic { grams: 4.2 }));
    drop(client);
    assert_eq!(peer.await.unwrap(), ["S", "@", "SI"]);
}

#[tokio::test(start_paused = true)]
async fn a_request_its_caller_abandons_is_resynchronised_before_the_next() {
    // The engine gives every read its own deadline, shorter than the client's (500 ms
    // here), and drops the read when it passes: the reply still in flight must not answer
    // the next command.
    let (mut client, peer) = scripted(vec![
        ("SI", Then::Stall),
        ("@", Then::Send(b"S S 9.99 g\r\nI4 A \"B1\"\r\n")),
        ("SI", Then::Send(b"S D 4.2 g\r\n")),
    ]);
    let abandoned =
        tokio::time::timeout(std::time::Duration::from_millis(200), client.weight_now()).await;
    assert!(abandoned.is_err(), "the stalled SI answered: {abandoned:?}");
    assert_eq!(client.weight_now().await, Ok(Weighing::Dynamic { grams: 4.2 }));
    drop(client);
    assert_eq!(peer.await.unwrap(), ["SI", "@", "SI"]);
}

#[tokio::test(start_paused = true)]
async fn truncated_replies_and_closed_links_are_disconnects() {
    let (mut client, _peer) = scripted(vec![("SI", Then::SendAndClose(b"S S   12."))]);
    let error = client.weight_now().await.unwrap_err();
    assert!(matches!(error, MtSicsError::Disconnected { .. }), "{error:?}");
    assert!(matches!(ScaleError::from(error), ScaleError::Disconnected(_)));
    // Every later command fails the same way, at once.
    assert!(matches!(client.weight_now().await, Err(MtSicsError::Disconnected { .. })));
}

#[tokio::test(start_paused = true)]
async fn streams_and_stops_with_reset() {
    let (mut client, peer) = scripted(vec![
        ("SIR", Then::Send(b"S D 1.0 g\r\nS D 2.0 g\r\nS S 3.0 g\r\n")),
        ("@", Then::Send(b"S S 3.0 g\r\nI4 A \"B1\"\r\n")),
        ("SI", Then::Send(b"S S 3.0 g\r\n")),
    ]);
    client.start_streaming().await.unwrap();
    assert_eq!(client.next_streamed().await, Ok(Weighing::Dynamic { grams: 1.0 }));
    // Lines that have arrived are skipped for the newest.
    assert_eq!(client.latest_streamed().await, Ok(Weighing::Stable { grams: 3.0 }));
    client.stop_streaming().await.unwrap();
    assert!(!client.is_streaming());
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 3.0 }));
    drop(client);
    assert_eq!(peer.await.unwrap(), ["SIR", "@", "SI"]);
}

#[tokio::test(start_paused = true)]
async fn a_stream_that_stops_flowing_times_out() {
    let (mut client, _peer) = scripted(vec![("SIR", Then::Send(b"S D 1.0 g\r\n"))]);
    client.start_streaming().await.unwrap();
    assert_eq!(client.next_streamed().await, Ok(Weighing::Dynamic { grams: 1.0 }));
    assert!(matches!(client.next_streamed().await, Err(MtSicsError::Timeout { .. })));
    assert!(!client.is_streaming());
}
