//! The MT-SICS client and `MtSicsBalance` against the simulated balance server, over an
//! in-memory duplex (paused tokio time), over TCP on loopback, and over a pseudo-terminal
//! opened through the `serialport` crate (real time).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use quama_hardware::mtsics::server::run_physics;
use quama_hardware::mtsics::{
    open_pty, open_serial, serve_connection, serve_tcp, ClientConfig, LagBalance, LagBalanceConfig,
    MtSicsBalance, MtSicsClient, MtSicsError, ReadMode, SerialSettings, ServerConfig,
    SharedBalance, Weighing,
};
use quama_station::{ClockError, Scale, ScaleError, StationClock, WallClock, WeightStatus};

fn balance() -> SharedBalance {
    let balance = SharedBalance::new(Box::new(LagBalance::new(LagBalanceConfig::default())));
    tokio::spawn(run_physics(balance.clone(), WallClock::new(), Duration::from_millis(10)));
    balance
}

fn in_memory(balance: &SharedBalance) -> MtSicsClient<tokio::io::DuplexStream> {
    let (client, server) = tokio::io::duplex(4096);
    tokio::spawn(serve_connection(server, balance.clone(), ServerConfig::default()));
    MtSicsClient::new(client, ClientConfig::default())
}

/// A clock the test sets, to show where readings get their time stamps.
#[derive(Clone, Default)]
struct TestClock(Arc<AtomicU64>);

impl TestClock {
    fn set(&self, t_s: f64) {
        self.0.store(t_s.to_bits(), Ordering::SeqCst);
    }
}

#[async_trait]
impl StationClock for TestClock {
    fn now_s(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::SeqCst))
    }
    async fn sleep_until(&mut self, _t_s: f64) -> Result<(), ClockError> {
        Ok(())
    }
}

#[tokio::test(start_paused = true)]
async fn weighs_tares_and_zeroes_through_the_protocol() {
    let balance = balance();
    let mut client = in_memory(&balance);
    assert_eq!(client.serial_number().await.as_deref(), Ok("QD00000001"));
    assert_eq!(client.balance_data().await.as_deref(), Ok("QD-SIM220 Simulated 220.00 g"));
    balance.set_pan_load_g(42.0);
    // S waits for the balance to settle; the reading then equals the load.
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 42.0 }));
    assert_eq!(client.tare().await, Ok(42.0));
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 0.0 }));
    balance.set_pan_load_g(57.25);
    tokio::time::sleep(Duration::from_millis(50)).await;
    let moving = client.weight_now().await.unwrap();
    assert!(
        matches!(moving, Weighing::Dynamic { grams } if grams > 0.0 && grams < 15.25),
        "{moving:?}"
    );
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 15.25 }));
    // 57 g is outside the zero range of a 220 g balance.
    assert_eq!(client.zero().await, Err(MtSicsError::Overload { command: "Z".into() }));
    balance.set_pan_load_g(1.5);
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(client.zero().await, Ok(()));
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 0.0 }));
    balance.set_pan_load_g(400.0);
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(client.weight_now().await, Ok(Weighing::Overload));
    assert_eq!(client.tare().await, Err(MtSicsError::Overload { command: "T".into() }));
}

#[tokio::test(start_paused = true)]
async fn streamed_readings_follow_the_load() {
    let balance = balance();
    let mut client = in_memory(&balance);
    balance.set_pan_load_g(10.0);
    client.start_streaming().await.unwrap();
    let mut readings = Vec::new();
    for _ in 0..30 {
        readings.push(client.next_streamed().await.unwrap());
    }
    let grams: Vec<f64> = readings
        .iter()
        .map(|w| match w {
            Weighing::Stable { grams } | Weighing::Dynamic { grams } => *grams,
            other => panic!("{other:?}"),
        })
        .collect();
    assert!(grams.windows(2).all(|w| w[1] >= w[0]), "a lag rises monotonically: {grams:?}");
    assert_eq!(readings.last(), Some(&Weighing::Stable { grams: 10.0 }));
    client.stop_streaming().await.unwrap();
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 10.0 }));
}

#[tokio::test(start_paused = true)]
async fn balance_implements_scale_with_clock_time_stamps() {
    for mode in [ReadMode::Poll, ReadMode::Stream] {
        let sim = balance();
        let clock = TestClock::default();
        let mut scale = MtSicsBalance::new(in_memory(&sim), clock.clone(), mode);
        sim.set_pan_load_g(20.0);
        tokio::time::sleep(Duration::from_secs(3)).await;
        clock.set(12.5);
        let reading = scale.read().await.unwrap();
        assert_eq!(
            (reading.time_s, reading.grams, reading.status),
            (12.5, 20.0, WeightStatus::Stable),
            "{mode:?}"
        );
        scale.tare().await.unwrap();
        clock.set(13.0);
        let reading = scale.read().await.unwrap();
        assert_eq!((reading.time_s, reading.grams), (13.0, 0.0), "{mode:?}");
        sim.set_pan_load_g(500.0);
        tokio::time::sleep(Duration::from_secs(3)).await;
        let reading = scale.read().await.unwrap();
        assert_eq!(reading.status, WeightStatus::Overload, "{mode:?}");
        assert!(!reading.has_weight());
        assert_eq!(scale.zero().await, Err(ScaleError::Overload));
    }
}

#[tokio::test]
async fn works_over_tcp_and_a_closed_server_is_a_disconnect() {
    let sim = balance();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap().to_string();
    let server = tokio::spawn(serve_tcp(listener, sim.clone(), ServerConfig::default()));
    let endpoint = quama_hardware::mtsics::Endpoint::Tcp(address.clone());
    let mut client =
        quama_hardware::mtsics::connect(&endpoint, ClientConfig::default()).await.unwrap();
    sim.set_pan_load_g(7.5);
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 7.5 }));
    // A second client shares the same balance.
    let mut other =
        quama_hardware::mtsics::connect(&endpoint, ClientConfig::default()).await.unwrap();
    assert_eq!(other.weight_now().await, Ok(Weighing::Stable { grams: 7.5 }));
    server.abort();
    drop(other);
    // Aborting the accept loop leaves served connections; a refused connect is the check.
    let refused = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            match quama_hardware::mtsics::connect(&endpoint, ClientConfig::default()).await {
                Err(error) => return error,
                Ok(_) => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        }
    })
    .await
    .expect("connecting to a closed port fails");
    assert!(matches!(refused, MtSicsError::Io { .. }), "{refused:?}");
}

#[tokio::test]
async fn works_over_a_pty_through_the_serial_port_crate() {
    let sim = balance();
    let pty = open_pty().unwrap();
    let path = pty.slave_path().to_string_lossy().into_owned();
    tokio::spawn(serve_connection(pty, sim.clone(), ServerConfig::default()));
    let link = open_serial(&SerialSettings::new(path.clone())).await.unwrap();
    let mut client = MtSicsClient::new(link, ClientConfig::default());
    sim.set_pan_load_g(3.21);
    assert_eq!(client.weight_stable().await, Ok(Weighing::Stable { grams: 3.21 }));
    assert_eq!(client.tare_now().await, Ok((3.21, true)));
    assert_eq!(client.zero_now().await.map(|s| s.letter()), Ok('S'));
    assert_eq!(client.serial_number().await.as_deref(), Ok("QD00000001"));
    // Opening the same pty again after closing it works: the server keeps the line up. The
    // port is opened exclusively and its bridge lets go within a poll interval.
    drop(client);
    let mut reopened = Err(MtSicsError::Disconnected { context: "not tried".into() });
    for _ in 0..20 {
        tokio::time::sleep(quama_hardware::mtsics::transport::POLL_INTERVAL).await;
        reopened = open_serial(&SerialSettings::new(path.clone())).await;
        if reopened.is_ok() {
            break;
        }
    }
    let link = reopened.unwrap();
    let mut client = MtSicsClient::new(link, ClientConfig::default());
    assert_eq!(client.weight_now().await, Ok(Weighing::Stable { grams: 0.0 }));
}

#[tokio::test]
async fn opening_a_missing_serial_port_is_a_typed_error() {
    let error = open_serial(&SerialSettings::new("/nonexistent/tty-quama")).await.unwrap_err();
    assert!(
        matches!(error, MtSicsError::Io { ref context, .. } if context.contains("/nonexistent/tty-quama")),
        "{error:?}"
    );
}

/// A balance that answers `SI` only after `delay`: its reading is as old as the wait, so the
/// engine's staleness check can see a balance that has fallen behind.
#[tokio::test(start_paused = true)]
async fn a_slow_reply_is_stamped_when_asked_not_when_it_arrives() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let (client, mut server) = tokio::io::duplex(4096);
    tokio::spawn(async move {
        let mut buf = [0u8; 64];
        while let Ok(n) = server.read(&mut buf).await {
            if n == 0 {
                break;
            }
            tokio::time::sleep(Duration::from_secs(2)).await;
            if server.write_all(b"S D      20.00 g\r\n").await.is_err() {
                break;
            }
        }
    });
    let clock = WallClock::new();
    let config = ClientConfig { reply_timeout: Duration::from_secs(5), ..ClientConfig::default() };
    let mut scale =
        MtSicsBalance::new(MtSicsClient::new(client, config), clock.clone(), ReadMode::Poll);
    tokio::time::sleep(Duration::from_secs(1)).await;
    let reading = scale.read().await.unwrap();
    assert_eq!((reading.grams, reading.status), (20.0, WeightStatus::Dynamic));
    let age_s = clock.now_s() - reading.time_s;
    assert!((reading.time_s - 1.0).abs() < 0.01, "stamped at {} s", reading.time_s);
    assert!(age_s >= 2.0, "a reading that took 2 s to come looks {age_s} s old");
}

#[test]
fn a_station_files_mtsics_section_names_its_endpoint() {
    use quama_hardware::mtsics::station::{MtsicsConfig, SerialLink};
    use quama_hardware::mtsics::{Endpoint, SerialSettings};
    let serial = MtsicsConfig {
        serial: Some(SerialLink { port: "/dev/ttyUSB0".into(), baud: 9600 }),
        tcp: None,
        resolution_g: 0.01,
        capacity_g: 220.0,
    };
    assert_eq!(
        Endpoint::from(serial.link().unwrap()),
        Endpoint::Serial(SerialSettings { path: "/dev/ttyUSB0".into(), baud_rate: 9600 })
    );
    let info = serial.scale_info();
    assert_eq!((info.resolution_g, info.capacity_g), (Some(0.01), Some(220.0)));
    let tcp = MtsicsConfig { serial: None, tcp: Some("127.0.0.1:4001".into()), ..serial.clone() };
    assert_eq!(Endpoint::from(tcp.link().unwrap()), Endpoint::Tcp("127.0.0.1:4001".into()));
    let both = MtsicsConfig { tcp: Some("127.0.0.1:4001".into()), ..serial };
    assert_eq!(both.link().unwrap_err().code, "invalid-link");
}
