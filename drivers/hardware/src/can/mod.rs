//! CAN load cells (CiA 404-style TPDO with net weight) over socketcan, slcan and socketcand,
//! with candump recording and replay.
//!
//! Layers, bottom up, each in its own module:
//!
//! - [`CanFrame`] / [`CanId`] (`frame`): classic CAN frames, validated on construction.
//! - Pure codecs, bytes to frames, tested with byte literals: [`slcan`] (Lawicel ASCII),
//!   [`socketcand`] (`< ... >` over TCP), [`candump`] (log lines), [`canopen`] (NMT, SDO),
//!   [`cia404`] (the weight TPDO, scaling, status bits).
//! - [`CanBus`] backends over them: [`SocketCanBus`] (kernel sockets), [`SlcanBus`] (generic
//!   over `AsyncRead + AsyncWrite`; [`SerialStream`] for ports and ptys), [`SocketcandBus`],
//!   [`ReplayBus`] (a candump log), and [`RecordingBus`] (wraps any bus, writes a log).
//! - [`CanLoadCell`]: a [`Scale`](quama_station::Scale) on any bus.
//!
//! ```no_run
//! # async fn demo() -> Result<(), quama_hardware::can::CanError> {
//! use quama_hardware::can::*;
//! use quama_station::{Scale, StationClock, WallClock};
//! let backend = CanBackend::Slcan { port: "/dev/ttyACM0".into(), bitrate_bps: 500_000,
//!     tty_baud: 115_200, listen_only: false };
//! let bus = open_bus(&backend, Some(std::path::Path::new("cell.log"))).await?;
//! let config = CanLoadCellConfig::new(NodeId::new(1)?, Scaling::DecimalDigits(2));
//! let clock = WallClock::new();
//! let mut cell = CanLoadCell::start(bus, config, move || clock.now_s()).await?;
//! let reading = cell.read().await;
//! # Ok(()) }
//! ```
//!
//! Why so: the protocols are text or fixed binary layouts that fail in many small ways
//! (truncated lines, garbage, wrong lengths); keeping them pure makes every failure a typed
//! value a test can provoke, and keeps the I/O layer thin enough to trust.

mod backend;
mod bus;
pub mod candump;
pub mod canopen;
pub mod cia404;
mod error;
mod frame;
mod hex;
mod load_cell;
mod recorder;
mod replay;
mod serial;
pub mod slcan;
mod slcan_bus;
pub mod socketcan_bus;
pub mod socketcand;
mod socketcand_bus;
mod stability;
mod stream;

pub use backend::{open_bus, CanBackend};
pub use bus::CanBus;
pub use canopen::NodeId;
pub use cia404::{Scaling, StatusBits, TpdoLayout};
pub use error::{CanError, ConfigError};
pub use frame::{CanFrame, CanId, FrameError};
pub use load_cell::{
    to_scale_error, CanLoadCell, CanLoadCellConfig, TareMethod, AUTOTARE, AUTOTARE_SIGNATURE,
    DECIMAL_DIGITS, MAX_DRAIN_FRAMES, TARE_VALUE,
};
/// The station file's CAN section, this backend's configuration (kept with the station
/// traits so the engine can read station files without linking this crate).
pub use quama_station::config::can as station;
pub use recorder::RecordingBus;
pub use replay::{Pacing, ReplayBus};
pub use serial::SerialStream;
pub use slcan_bus::{SlcanBus, SlcanSetup};
pub use socketcan_bus::SocketCanBus;
pub use socketcand_bus::SocketcandBus;
pub use stability::{StabilityCriterion, StabilityWindow};
