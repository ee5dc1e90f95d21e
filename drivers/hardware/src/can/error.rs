//! [`CanError`]: why a CAN bus or a load cell on it failed, with the backend and context.
//!
//! Codec errors stay typed per protocol ([`SlcanError`], [`SocketcandError`], [`LogError`],
//! [`SdoError`], [`FrameError`]) and are wrapped here, so a caller can tell a garbled line
//! from a lost connection. [`CanLoadCell`](super::CanLoadCell) maps them onto
//! [`ScaleError`](quama_station::ScaleError) at the `Scale` boundary.

use super::candump::LogError;
use super::canopen::SdoError;
use super::frame::FrameError;
use super::slcan::SlcanError;
use super::socketcand::SocketcandError;

/// A failure of a CAN backend or of the protocol above it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanError {
    /// The interface cannot be opened at all (no kernel CAN, no such device).
    #[error("CAN interface {interface} ({backend}) unavailable: {reason}")]
    InterfaceUnavailable { backend: &'static str, interface: String, reason: String },
    /// The peer closed the connection or the device went away.
    #[error("CAN bus {backend} disconnected: {detail}")]
    Disconnected { backend: &'static str, detail: String },
    #[error("no answer within {timeout_ms} ms ({what})")]
    Timeout { what: String, timeout_ms: u64 },
    #[error("CAN I/O error ({context}): {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error(transparent)]
    Slcan(#[from] SlcanError),
    #[error(transparent)]
    Socketcand(#[from] SocketcandError),
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Sdo(#[from] SdoError),
    /// The backend cannot do this (sending on a replayed log, CAN FD, ...).
    #[error("not supported by {backend}: {what}")]
    Unsupported { backend: &'static str, what: String },
    /// An error frame from the bus (error class bits as Linux reports them).
    #[error("CAN bus error frame, error class {class:#X}")]
    BusErrorFrame { class: u32 },
    /// The load cell itself reports a fault in its status byte.
    #[error("load cell reports a fault (status byte {status:#04X})")]
    DeviceFault { status: u8 },
    #[error("bad CAN configuration: {0}")]
    BadConfig(#[from] ConfigError),
    /// A load-cell frame that does not carry a weight.
    #[error("bad load-cell frame {frame}: {reason}")]
    BadWeightFrame { frame: String, reason: String },
}

/// A CAN backend or load-cell configuration number that cannot work, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("counts per gram must be finite and non-zero, not {counts_per_g}")]
    CountsPerGram { counts_per_g: f64 },
    #[error("decimal digits must be 0 to 9, not {digits}")]
    DecimalDigits { digits: u8 },
    #[error("stability window must be positive seconds, not {window_s}")]
    StabilityWindow { window_s: f64 },
    #[error("stability band must be non-negative grams, not {band_g}")]
    StabilityBand { band_g: f64 },
    #[error("stability needs at least one reading")]
    StabilityReadings,
    #[error("{field} must be positive seconds below an hour, not {value_s}")]
    Timeout { field: &'static str, value_s: f64 },
    #[error("{field} must be finite non-negative seconds, not {value_s}")]
    Duration { field: &'static str, value_s: f64 },
    #[error("the load cell needs counts_per_gram, scale_g_per_count or decimal_digits")]
    NoScaling,
}

impl CanError {
    pub(crate) fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        CanError::Io { context: context.into(), source }
    }
}
