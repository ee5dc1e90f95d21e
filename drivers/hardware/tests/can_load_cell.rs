//! `CanLoadCell` against a scripted in-memory bus: weights and status bits, the stability
//! window, freshness and timeouts, SDO and software tare, bad frames and disconnects.
//! Tokio's clock is paused, so waits and timeouts run in virtual time.

use std::time::Duration;

use async_trait::async_trait;
use quama_hardware::can::*;
use quama_station::{Scale, ScaleError, WeightStatus};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// The test holds the other ends: it pushes frames in and sees what the driver sent.
struct ScriptedBus {
    incoming: mpsc::UnboundedReceiver<CanFrame>,
    sent: mpsc::UnboundedSender<CanFrame>,
}

#[async_trait]
impl CanBus for ScriptedBus {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        self.incoming.recv().await.ok_or(CanError::Disconnected {
            backend: "scripted",
            detail: "test dropped the bus".into(),
        })
    }
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let _ = self.sent.send(*frame);
        Ok(())
    }
}

struct Harness {
    to_cell: mpsc::UnboundedSender<CanFrame>,
    from_cell: mpsc::UnboundedReceiver<CanFrame>,
}

impl Harness {
    fn tpdo(&self, counts: i32, status: Option<u8>) {
        let mut data = counts.to_le_bytes().to_vec();
        data.extend(status);
        self.push(CanFrame::new(CanId::Standard(0x181), &data).unwrap());
    }
    fn push(&self, frame: CanFrame) {
        self.to_cell.send(frame).unwrap();
    }
    fn sent(&mut self) -> Vec<String> {
        let mut out = Vec::new();
        while let Ok(f) = self.from_cell.try_recv() {
            out.push(f.to_string());
        }
        out
    }
}

fn config() -> CanLoadCellConfig {
    CanLoadCellConfig::new(NodeId::new(1).unwrap(), Scaling::DecimalDigits(2))
}

async fn cell_with(config: CanLoadCellConfig) -> (CanLoadCell<ScriptedBus>, Harness) {
    let (to_cell, incoming) = mpsc::unbounded_channel();
    let (sent, from_cell) = mpsc::unbounded_channel();
    let t0 = Instant::now();
    let cell = CanLoadCell::start(ScriptedBus { incoming, sent }, config, move || {
        t0.elapsed().as_secs_f64()
    })
    .await
    .unwrap();
    (cell, Harness { to_cell, from_cell })
}

fn sdo_answer(data: [u8; 8]) -> CanFrame {
    CanFrame::new(CanId::Standard(0x581), &data).unwrap()
}

#[tokio::test(start_paused = true)]
async fn starts_the_node_and_reads_weight_with_status() {
    let (mut cell, mut h) = cell_with(config()).await;
    assert_eq!(h.sent(), ["000#0101"]);
    h.tpdo(12_345, Some(0x01));
    let r = cell.read().await.unwrap();
    assert_eq!((r.grams, r.status), (123.45, WeightStatus::Stable));
    h.tpdo(-250, Some(0x00));
    let r = cell.read().await.unwrap();
    assert_eq!((r.grams, r.status), (-2.5, WeightStatus::Dynamic));
}

#[tokio::test(start_paused = true)]
async fn returns_the_newest_of_the_waiting_frames() {
    let (mut cell, h) = cell_with(config()).await;
    for counts in [100, 200, 300] {
        h.tpdo(counts, Some(1));
    }
    h.push(CanFrame::new(CanId::Standard(0x701), &[0x05]).unwrap()); // heartbeat: not ours
    h.push(CanFrame::new(CanId::Standard(0x182), &[9, 9, 9, 9, 1]).unwrap()); // node 2
    assert_eq!(cell.read().await.unwrap().grams, 3.0);
}

#[tokio::test(start_paused = true)]
async fn a_fresh_reading_is_repeated_a_stale_one_is_not() {
    let (mut cell, h) = cell_with(config()).await;
    h.tpdo(500, Some(1));
    let first = cell.read().await.unwrap();
    tokio::time::advance(Duration::from_millis(50)).await;
    assert_eq!(cell.read().await.unwrap(), first, "50 ms old is within max_age_s");
    tokio::time::advance(Duration::from_millis(200)).await;
    let late = h.to_cell.clone();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(100)).await;
        late.send(CanFrame::new(CanId::Standard(0x181), &[0x58, 0x02, 0, 0, 1]).unwrap()).unwrap();
    });
    let next = cell.read().await.unwrap();
    assert_eq!(next.grams, 6.0);
    assert!(next.time_s > first.time_s + 0.3);
    tokio::time::advance(Duration::from_secs(1)).await;
    match cell.read().await {
        Err(ScaleError::Timeout { what, timeout_ms: 500 }) => {
            assert!(what.contains("181"), "{what}")
        }
        other => panic!("expected a timeout, got {other:?}"),
    }
}

#[tokio::test(start_paused = true)]
async fn without_a_status_byte_stability_comes_from_the_window() {
    let (mut cell, h) = cell_with(config()).await;
    let mut statuses = Vec::new();
    for counts in [1000, 1001, 1000, 1002, 1001, 1010] {
        h.tpdo(counts, None);
        statuses.push(cell.read().await.unwrap().status);
        tokio::time::advance(Duration::from_millis(100)).await;
    }
    use WeightStatus::*;
    assert_eq!(statuses, [Dynamic, Dynamic, Dynamic, Stable, Stable, Dynamic]);
}

#[tokio::test(start_paused = true)]
async fn status_bits_give_overload_underload_and_fault() {
    let (mut cell, h) = cell_with(config()).await;
    h.tpdo(i32::MAX, Some(0x02));
    assert_eq!(cell.read().await.unwrap().status, WeightStatus::Overload);
    h.tpdo(i32::MIN, Some(0x04));
    assert_eq!(cell.read().await.unwrap().status, WeightStatus::Underload);
    h.tpdo(0, Some(0x81));
    match cell.read().await {
        Err(ScaleError::Protocol(message)) => assert!(message.contains("0x81"), "{message}"),
        other => panic!("expected a fault, got {other:?}"),
    }
    let custom = CanLoadCellConfig {
        status_bits: StatusBits {
            stable_mask: 0x10,
            overload_mask: 0x20,
            underload_mask: 0x40,
            fault_mask: 0,
        },
        ..config()
    };
    let (mut cell, h) = cell_with(custom).await;
    h.tpdo(1, Some(0x91));
    assert_eq!(cell.read().await.unwrap().status, WeightStatus::Stable);
}

#[tokio::test(start_paused = true)]
async fn a_short_weight_frame_is_an_error_and_the_next_one_reads() {
    let (mut cell, h) = cell_with(config()).await;
    h.push(CanFrame::new(CanId::Standard(0x181), &[1, 2, 3]).unwrap());
    assert!(matches!(cell.read().await, Err(ScaleError::Protocol(m)) if m.contains("too short")));
    h.tpdo(42, Some(1));
    assert_eq!(cell.read().await.unwrap().grams, 0.42);
}

#[tokio::test(start_paused = true)]
async fn a_lost_bus_is_a_disconnect() {
    let (mut cell, h) = cell_with(config()).await;
    drop(h);
    assert!(matches!(cell.read().await, Err(ScaleError::Disconnected(_))));
}

#[tokio::test(start_paused = true)]
async fn sdo_tare_and_zero_write_the_cell_objects() {
    let (mut cell, mut h) = cell_with(config()).await;
    h.sent();
    h.tpdo(5000, Some(1)); // a reading from before the tare
    h.push(sdo_answer([0x60, 0x39, 0x61, 0x00, 0, 0, 0, 0]));
    cell.tare().await.unwrap();
    assert_eq!(h.sent(), ["601#2339610074617261"]);
    h.tpdo(0, Some(1));
    assert_eq!(cell.read().await.unwrap().grams, 0.0, "the pre-tare reading was discarded");
    h.push(sdo_answer([0x60, 0x38, 0x61, 0x00, 0, 0, 0, 0]));
    cell.zero().await.unwrap();
    assert_eq!(h.sent(), ["601#2338610000000000"]);
}

#[tokio::test(start_paused = true)]
async fn sdo_failures_are_typed() {
    let (mut cell, h) = cell_with(config()).await;
    h.push(sdo_answer([0x80, 0x39, 0x61, 0x00, 0x22, 0x00, 0x00, 0x08]));
    assert_eq!(cell.tare().await, Err(ScaleError::Busy { command: "tare".into() }));
    h.push(sdo_answer([0x80, 0x39, 0x61, 0x00, 0x00, 0x00, 0x02, 0x06]));
    assert!(
        matches!(cell.tare().await, Err(ScaleError::Protocol(m)) if m.contains("does not exist"))
    );
    h.push(sdo_answer([0x60, 0x00, 0x20, 0x00, 0, 0, 0, 0]));
    assert!(matches!(cell.tare().await, Err(ScaleError::Protocol(m)) if m.contains("0x2000")));
    assert!(matches!(cell.tare().await, Err(ScaleError::Timeout { .. })));
    h.push(sdo_answer([0x4F, 0x32, 0x61, 0x00, 0x02, 0, 0, 0]));
    assert_eq!(cell.sdo_read(DECIMAL_DIGITS).await.unwrap(), [2]);
}

#[tokio::test(start_paused = true)]
async fn software_tare_offsets_readings() {
    let config = CanLoadCellConfig { tare: TareMethod::Software, nmt_start: false, ..config() };
    let (mut cell, mut h) = cell_with(config).await;
    assert!(h.sent().is_empty(), "no NMT start when configured off");
    h.tpdo(10_000, Some(1));
    cell.tare().await.unwrap();
    h.tpdo(12_500, Some(1));
    assert_eq!(cell.read().await.unwrap().grams, 25.0);
    cell.zero().await.unwrap();
    h.tpdo(12_500, Some(1));
    assert_eq!(cell.read().await.unwrap().grams, 125.0);
    h.tpdo(0, Some(0x02));
    assert!(cell.tare().await.is_err(), "no tare on an overload");
}

#[tokio::test]
async fn bad_configs_are_refused_at_start() {
    let (_tx, incoming) = mpsc::unbounded_channel();
    let (sent, _rx) = mpsc::unbounded_channel();
    let bad = CanLoadCellConfig { scaling: Scaling::CountsPerGram(0.0), ..config() };
    let result = CanLoadCell::start(ScriptedBus { incoming, sent }, bad, || 0.0).await;
    assert!(matches!(result, Err(CanError::BadConfig { .. })));
}

#[test]
fn config_reads_from_json_with_defaults() {
    let config: CanLoadCellConfig = serde_json::from_str(
        r#"{"node_id": 5, "scaling": {"counts_per_gram": 50.0}, "tare": "software"}"#,
    )
    .unwrap();
    assert_eq!(config.node_id.get(), 5);
    assert_eq!(config.scaling, Scaling::CountsPerGram(50.0));
    assert_eq!(config.tare, TareMethod::Software);
    assert_eq!(config.layout, TpdoLayout::default());
    assert!(config.nmt_start);
    assert!(serde_json::from_str::<CanLoadCellConfig>(
        r#"{"node_id": 0, "scaling": {"decimal_digits": 2}}"#
    )
    .is_err());
    let backend: CanBackend = serde_json::from_str(
        r#"{"backend": "slcan", "port": "/dev/ttyACM0", "bitrate_bps": 500000}"#,
    )
    .unwrap();
    assert_eq!(
        backend,
        CanBackend::Slcan {
            port: "/dev/ttyACM0".into(),
            bitrate_bps: 500_000,
            tty_baud: 115_200,
            listen_only: false
        }
    );
}

/// Always has another weight frame ready, counting up.
struct FloodBus(i32);

#[async_trait]
impl CanBus for FloodBus {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        self.0 += 1;
        let mut data = self.0.to_le_bytes().to_vec();
        data.push(1);
        Ok(CanFrame::new(CanId::Standard(0x181), &data).unwrap())
    }
    async fn send(&mut self, _frame: &CanFrame) -> Result<(), CanError> {
        Ok(())
    }
}

#[tokio::test]
async fn a_flooded_bus_does_not_hold_read_forever() {
    let mut cell = CanLoadCell::start(FloodBus(0), config(), || 0.0).await.unwrap();
    let reading = tokio::time::timeout(Duration::from_secs(30), cell.read())
        .await
        .expect("read returned")
        .unwrap();
    assert_eq!(reading.grams, MAX_DRAIN_FRAMES as f64 / 100.0);
}

#[test]
fn station_files_get_a_schema_of_the_can_config() {
    let cell = serde_json::to_value(schemars::schema_for!(CanLoadCellConfig)).unwrap();
    let required = cell["required"].as_array().unwrap();
    assert!(required.contains(&"node_id".into()) && required.contains(&"scaling".into()), "{cell}");
    let backend = serde_json::to_string(&schemars::schema_for!(CanBackend)).unwrap();
    for name in ["socketcan", "slcan", "socketcand", "replay", "bitrate_bps"] {
        assert!(backend.contains(name), "{name} missing from {backend}");
    }
}

#[test]
fn a_station_files_can_section_builds_the_cell_and_its_bus() {
    let section = station::CanConfig {
        backend: station::CanBackend::Slcan,
        interface: None,
        port: Some("/dev/ttyACM0".into()),
        address: None,
        channel: None,
        bitrate: Some(500_000),
        node_id: 5,
        counts_per_gram: None,
        scale_g_per_count: Some(0.5),
        decimal_digits: None,
        capacity_g: 1000.0,
        resolution_g: None,
    };
    let config = CanLoadCellConfig::from_station(&section).unwrap();
    assert_eq!(config.node_id.get(), 5);
    assert_eq!(config.scaling, Scaling::CountsPerGram(2.0));
    assert_eq!(
        CanBackend::from(section.link().unwrap()),
        CanBackend::Slcan {
            port: "/dev/ttyACM0".into(),
            bitrate_bps: 500_000,
            tty_baud: 115_200,
            listen_only: false
        }
    );
    let digits =
        station::CanConfig { scale_g_per_count: None, decimal_digits: Some(2), ..section.clone() };
    assert_eq!(
        CanLoadCellConfig::from_station(&digits).unwrap().scaling,
        Scaling::DecimalDigits(2)
    );
    let neither = station::CanConfig { decimal_digits: None, ..digits };
    assert!(matches!(
        CanLoadCellConfig::from_station(&neither),
        Err(CanError::BadConfig(ConfigError::NoScaling))
    ));
    let node_zero = station::CanConfig { node_id: 0, ..section };
    assert!(matches!(CanLoadCellConfig::from_station(&node_zero), Err(CanError::Sdo(_))));
}
