//! [`CanLoadCell`]: a CiA 404-style CANopen load cell as a [`Scale`].
//!
//! On [`start`](CanLoadCell::start) it sends NMT start (unless configured not to), after which
//! the cell publishes TPDO1 (`0x180 + node`) cyclically. [`read`](Scale::read) drains every
//! frame already received and returns the newest reading; if that is older than `max_age_s`
//! it waits up to `reading_timeout_s` for a new one and otherwise fails with a timeout, so a
//! silent cell is noticed instead of its last weight being repeated. An error met while
//! draining after a good reading (a bad frame, a disconnect) is returned by the next `read`. Each reading's time is
//! the station time at which its frame was taken off the bus.
//!
//! Stable flag: from the status byte when the TPDO carries one ([`StatusBits`]: stable,
//! overload, underload, fault); otherwise from a [`StabilityWindow`] over recent readings.
//!
//! Tare and zero, by [`TareMethod`]: `Sdo` writes the cell's own objects (tare: the autotare
//! signature `0x61726174` to 0x6139:0; zero: 0 to the tare value 0x6138:0, clearing the tare)
//! and waits for the SDO answer; `Software` keeps the offset here (for cells without those
//! objects, and for replayed logs, which cannot be written to). After either, readings taken
//! before the tare are discarded.

use std::time::Duration;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

use super::bus::CanBus;
use super::canopen::{self, NmtCommand, NodeId, ObjectAddress, SdoError, SdoResponse};
use super::cia404::{self, CellState, Scaling, StatusBits, TpdoLayout};
use super::error::{CanError, ConfigError};
use super::frame::CanFrame;
use super::stability::{StabilityCriterion, StabilityWindow};
use quama_station::config::CanConfig;
use quama_station::scale::{Scale, ScaleError, ScaleInfo, ScaleReading, WeightStatus};

/// CiA 404 tare value (the "tare zero" object).
pub const TARE_VALUE: ObjectAddress = ObjectAddress { index: 0x6138, subindex: 0 };
/// CiA 404 autotare: writing [`AUTOTARE_SIGNATURE`] tares the present load.
pub const AUTOTARE: ObjectAddress = ObjectAddress { index: 0x6139, subindex: 0 };
/// Most frames one `read` takes off the bus before it answers (a 1 Mbit/s bus carries
/// about 8,000 frames a second; a 10 Hz reader sees some 800 between reads at full load).
pub const MAX_DRAIN_FRAMES: usize = 4096;
/// ASCII "tara", little-endian.
pub const AUTOTARE_SIGNATURE: u32 = 0x6172_6174;
/// CiA 404 decimal digits of the net value.
pub const DECIMAL_DIGITS: ObjectAddress = ObjectAddress { index: 0x6132, subindex: 0 };

/// Where tare and zero happen.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TareMethod {
    /// In the cell, by SDO writes to 0x6139 (tare) and 0x6138 (zero).
    #[default]
    Sdo,
    /// In this driver, as an offset subtracted from the cell's readings.
    Software,
}

/// How to talk to one load cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CanLoadCellConfig {
    pub node_id: NodeId,
    pub scaling: Scaling,
    #[serde(default)]
    pub layout: TpdoLayout,
    #[serde(default)]
    pub status_bits: StatusBits,
    #[serde(default)]
    pub stability: StabilityCriterion,
    #[serde(default)]
    pub tare: TareMethod,
    /// Send NMT start on [`CanLoadCell::start`]; off for a replayed log or a cell another
    /// master starts.
    #[serde(default = "yes")]
    pub nmt_start: bool,
    /// A reading older than this is not returned without waiting for a new one.
    #[serde(default = "default_max_age_s")]
    pub max_age_s: f64,
    /// How long `read` waits for a new TPDO before it reports a timeout.
    #[serde(default = "default_reading_timeout_s")]
    pub reading_timeout_s: f64,
    #[serde(default = "default_sdo_timeout_s")]
    pub sdo_timeout_s: f64,
}

fn yes() -> bool {
    true
}
fn default_max_age_s() -> f64 {
    0.15
}
fn default_reading_timeout_s() -> f64 {
    0.5
}
fn default_sdo_timeout_s() -> f64 {
    0.5
}

impl CanLoadCellConfig {
    /// The cell a station file's CAN section describes, with the defaults for the rest:
    /// its count scale (or decimal digits) and node id.
    pub fn from_station(section: &CanConfig) -> Result<Self, CanError> {
        let scaling = match (section.grams_per_count(), section.decimal_digits) {
            (Some(g), _) => Scaling::CountsPerGram(1.0 / g),
            (None, Some(d)) => Scaling::DecimalDigits(d),
            (None, None) => return Err(ConfigError::NoScaling.into()),
        };
        Ok(CanLoadCellConfig::new(NodeId::new(section.node_id)?, scaling))
    }

    /// A config with the defaults: status byte at byte 4, SDO tare, NMT start, 10 Hz timing.
    pub fn new(node_id: NodeId, scaling: Scaling) -> Self {
        CanLoadCellConfig {
            node_id,
            scaling,
            layout: TpdoLayout::default(),
            status_bits: StatusBits::default(),
            stability: StabilityCriterion::default(),
            tare: TareMethod::Sdo,
            nmt_start: true,
            max_age_s: default_max_age_s(),
            reading_timeout_s: default_reading_timeout_s(),
            sdo_timeout_s: default_sdo_timeout_s(),
        }
    }

    /// Checks every number; a bad one is named in the error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.scaling.validate()?;
        self.stability.validate()?;
        for (name, value) in [
            ("max_age_s", self.max_age_s),
            ("reading_timeout_s", self.reading_timeout_s),
            ("sdo_timeout_s", self.sdo_timeout_s),
        ] {
            if !(value.is_finite() && value > 0.0 && value < 3600.0) {
                return Err(ConfigError::Timeout { field: name, value_s: value });
            }
        }
        Ok(())
    }
}

/// A load cell on a CAN bus. `B` is any backend; the clock gives station time in seconds.
pub struct CanLoadCell<B> {
    bus: B,
    config: CanLoadCellConfig,
    clock: Box<dyn Fn() -> f64 + Send>,
    latest: Option<ScaleReading>,
    window: StabilityWindow,
    software_tare_g: f64,
    deferred_error: Option<CanError>,
    info: ScaleInfo,
}

impl<B: CanBus> CanLoadCell<B> {
    /// Validates `config` and brings the cell up (NMT start if configured).
    pub async fn start(
        bus: B,
        config: CanLoadCellConfig,
        clock: impl Fn() -> f64 + Send + 'static,
    ) -> Result<Self, CanError> {
        config.validate()?;
        // One count is the finest step the cell can report.
        let resolution_g = Some(config.scaling.grams(1).abs());
        let mut cell = CanLoadCell {
            bus,
            window: StabilityWindow::new(config.stability),
            config,
            clock: Box::new(clock),
            latest: None,
            software_tare_g: 0.0,
            deferred_error: None,
            info: ScaleInfo { resolution_g, ..ScaleInfo::UNDECLARED },
        };
        if cell.config.nmt_start {
            cell.bus.send(&canopen::nmt(NmtCommand::Start, cell.config.node_id)).await?;
        }
        Ok(cell)
    }

    pub fn config(&self) -> &CanLoadCellConfig {
        &self.config
    }

    /// What the station file declares beyond the scaling (capacity, rate, lag, a coarser
    /// readability than one count).
    pub fn with_info(mut self, info: ScaleInfo) -> Self {
        self.info =
            ScaleInfo { resolution_g: info.resolution_g.or(self.info.resolution_g), ..info };
        self
    }

    pub fn into_bus(self) -> B {
        self.bus
    }

    /// Takes one frame into account: a weight TPDO becomes the latest reading, the rest is
    /// not for us (other nodes, heartbeats, SDO answers outside a transfer).
    fn handle(&mut self, frame: &CanFrame) -> Result<Option<ScaleReading>, CanError> {
        if frame.id() != self.config.node_id.tpdo1() {
            return Ok(None);
        }
        let sample = cia404::decode_tpdo(frame, &self.config.layout)?;
        let time_s = (self.clock)();
        let grams = self.config.scaling.grams(sample.counts) - self.software_tare_g;
        let settled = self.window.push(time_s, grams);
        let status = match sample.status.map(|s| self.config.status_bits.classify(s)) {
            Some(CellState::Fault) => {
                return Err(CanError::DeviceFault { status: sample.status.unwrap_or_default() })
            }
            Some(CellState::Overload) => WeightStatus::Overload,
            Some(CellState::Underload) => WeightStatus::Underload,
            Some(CellState::Stable) => WeightStatus::Stable,
            Some(CellState::Dynamic) => WeightStatus::Dynamic,
            None if settled => WeightStatus::Stable,
            None => WeightStatus::Dynamic,
        };
        let reading = ScaleReading { time_s, grams, status };
        self.latest = Some(reading);
        Ok(Some(reading))
    }

    /// Handles the frames that have already arrived, without waiting (at most
    /// [`MAX_DRAIN_FRAMES`], so a flooded bus cannot hold `read` forever). An error after a
    /// reading in the same drain is kept for the next call, so that reading is not lost.
    async fn drain(&mut self) -> Result<(), CanError> {
        if let Some(e) = self.deferred_error.take() {
            return Err(e);
        }
        let mut fresh = false;
        for _ in 0..MAX_DRAIN_FRAMES {
            let Ok(received) = tokio::time::timeout(Duration::ZERO, self.bus.recv()).await else {
                break;
            };
            match received.and_then(|frame| self.handle(&frame)) {
                Ok(reading) => fresh |= reading.is_some(),
                Err(e) if fresh => {
                    self.deferred_error = Some(e);
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Waits for the next weight TPDO, up to the reading timeout.
    async fn wait_for_reading(&mut self) -> Result<ScaleReading, CanError> {
        let timeout_s = self.config.reading_timeout_s;
        let result = tokio::time::timeout(Duration::from_secs_f64(timeout_s), async {
            loop {
                let frame = self.bus.recv().await?;
                if let Some(reading) = self.handle(&frame)? {
                    return Ok::<ScaleReading, CanError>(reading);
                }
            }
        })
        .await;
        match result {
            Ok(result) => result,
            Err(_) => Err(CanError::Timeout {
                what: format!(
                    "TPDO1 (COB-ID {}) from node {}",
                    self.config.node_id.tpdo1(),
                    self.config.node_id.get()
                ),
                timeout_ms: (timeout_s * 1000.0) as u64,
            }),
        }
    }

    /// The newest reading, fresh within `max_age_s`.
    pub async fn read_reading(&mut self) -> Result<ScaleReading, CanError> {
        self.drain().await?;
        let now_s = (self.clock)();
        match self.latest {
            Some(r) if now_s - r.time_s <= self.config.max_age_s => Ok(r),
            _ => self.wait_for_reading().await,
        }
    }

    /// Writes 1 to 4 bytes to an object of the cell and waits for its answer.
    pub async fn sdo_write(&mut self, at: ObjectAddress, value: &[u8]) -> Result<(), CanError> {
        let request = canopen::sdo_write(self.config.node_id, at, value)?;
        match self.sdo_transfer(&request, at).await? {
            SdoResponse::WriteDone { .. } => Ok(()),
            SdoResponse::ReadDone { .. } => {
                Err(SdoError::Malformed { reason: "read answer to a write" }.into())
            }
            SdoResponse::Aborted { at, code } => Err(SdoError::Aborted { at, code }.into()),
        }
    }

    /// Reads an object of the cell (expedited: up to 4 bytes).
    pub async fn sdo_read(&mut self, at: ObjectAddress) -> Result<Vec<u8>, CanError> {
        let request = canopen::sdo_read(self.config.node_id, at);
        match self.sdo_transfer(&request, at).await? {
            SdoResponse::ReadDone { data, .. } => Ok(data),
            SdoResponse::WriteDone { .. } => {
                Err(SdoError::Malformed { reason: "write answer to a read" }.into())
            }
            SdoResponse::Aborted { at, code } => Err(SdoError::Aborted { at, code }.into()),
        }
    }

    /// Sends a request and waits for the answer about `at`, handling TPDOs meanwhile.
    async fn sdo_transfer(
        &mut self,
        request: &CanFrame,
        at: ObjectAddress,
    ) -> Result<SdoResponse, CanError> {
        self.bus.send(request).await?;
        let node = self.config.node_id;
        let timeout_s = self.config.sdo_timeout_s;
        let answer = tokio::time::timeout(Duration::from_secs_f64(timeout_s), async {
            loop {
                let frame = self.bus.recv().await?;
                match canopen::parse_sdo_response(node, &frame)? {
                    Some(response) => return Ok::<SdoResponse, CanError>(response),
                    None => {
                        self.handle(&frame)?;
                    }
                }
            }
        })
        .await
        .map_err(|_| CanError::Timeout {
            what: format!("SDO answer for {at} from node {}", node.get()),
            timeout_ms: (timeout_s * 1000.0) as u64,
        })??;
        let got = match &answer {
            SdoResponse::WriteDone { at }
            | SdoResponse::ReadDone { at, .. }
            | SdoResponse::Aborted { at, .. } => *at,
        };
        if got != at {
            return Err(SdoError::WrongObject { expected: at, got }.into());
        }
        Ok(answer)
    }

    /// Tares by the configured method; readings from before are discarded.
    pub async fn tare_cell(&mut self) -> Result<(), CanError> {
        match self.config.tare {
            TareMethod::Sdo => self.sdo_write(AUTOTARE, &AUTOTARE_SIGNATURE.to_le_bytes()).await?,
            TareMethod::Software => {
                let reading = self.read_reading().await?;
                if !reading.has_weight() {
                    return Err(CanError::BadWeightFrame {
                        frame: format!("{:?}", reading.status),
                        reason: "cannot tare on an overload or underload".into(),
                    });
                }
                self.software_tare_g += reading.grams;
            }
        }
        self.forget_readings();
        Ok(())
    }

    /// Clears the tare by the configured method; readings from before are discarded.
    pub async fn zero_cell(&mut self) -> Result<(), CanError> {
        match self.config.tare {
            TareMethod::Sdo => self.sdo_write(TARE_VALUE, &0i32.to_le_bytes()).await?,
            TareMethod::Software => self.software_tare_g = 0.0,
        }
        self.forget_readings();
        Ok(())
    }

    fn forget_readings(&mut self) {
        self.latest = None;
        self.window.clear();
    }
}

/// The `Scale` view of a CAN error.
pub fn to_scale_error(e: CanError, command: &str) -> ScaleError {
    match e {
        CanError::Disconnected { .. } => ScaleError::Disconnected(e.to_string()),
        CanError::Timeout { what, timeout_ms } => ScaleError::Timeout { what, timeout_ms },
        CanError::Io { .. } => ScaleError::Io(e.to_string()),
        // 0x08000022: "not in the present device state", e.g. tare while moving.
        CanError::Sdo(SdoError::Aborted { code: 0x0800_0022, .. }) => {
            ScaleError::Busy { command: command.into() }
        }
        other => ScaleError::Protocol(other.to_string()),
    }
}

#[async_trait]
impl<B: CanBus> Scale for CanLoadCell<B> {
    fn info(&self) -> ScaleInfo {
        self.info
    }

    async fn read(&mut self) -> Result<ScaleReading, ScaleError> {
        self.read_reading().await.map_err(|e| to_scale_error(e, "read"))
    }

    async fn tare(&mut self) -> Result<(), ScaleError> {
        self.tare_cell().await.map_err(|e| to_scale_error(e, "tare"))
    }

    async fn zero(&mut self) -> Result<(), ScaleError> {
        self.zero_cell().await.map_err(|e| to_scale_error(e, "zero"))
    }
}
