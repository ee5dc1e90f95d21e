//! The [`Scale`] trait: timestamped weight readings with the balance's own stable flag.
//!
//! Implementations: the simulator's balance (`quama-sim`), MT-SICS balances
//! (`quama-hardware`) and CAN load cells (`quama-hardware`).

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

/// What the balance says of a reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightStatus {
    /// Settled: the balance's stability criterion is met.
    Stable,
    /// Still moving.
    Dynamic,
    /// Above the weighing range; `grams` carries no weight.
    Overload,
    /// Below the weighing range; `grams` carries no weight.
    Underload,
}

/// One net-weight reading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScaleReading {
    /// Station time at which the balance sampled this weight, seconds (the
    /// [`crate::StationClock`]'s time base): never later than the sample, so that
    /// `now - time_s` is the reading's true age and a stale balance shows as one.
    pub time_s: f64,
    pub grams: f64,
    pub status: WeightStatus,
}

impl ScaleReading {
    pub fn is_stable(&self) -> bool {
        self.status == WeightStatus::Stable
    }

    /// Whether `grams` is a weight at all (not an overload or underload).
    pub fn has_weight(&self) -> bool {
        matches!(self.status, WeightStatus::Stable | WeightStatus::Dynamic)
    }
}

/// What a balance declares about its readings: the facts a controller that models the
/// balance needs (a learned one is trained on them). `None` where the instrument or its
/// station file does not say.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ScaleInfo {
    /// Readability: readings are multiples of this, grams.
    pub resolution_g: Option<f64>,
    /// Readings per second the balance produces.
    pub update_hz: Option<f64>,
    /// How far the weight lags the load on the pan (its filter's delay), seconds: a
    /// reading sampled at `time_s` shows about the load at `time_s - lag_s`.
    pub lag_s: Option<f64>,
    /// Largest load that still gives a weight, grams.
    pub capacity_g: Option<f64>,
}

impl ScaleInfo {
    /// Declares nothing.
    pub const UNDECLARED: ScaleInfo =
        ScaleInfo { resolution_g: None, update_hz: None, lag_s: None, capacity_g: None };
}

/// A balance or load cell under the receiving vessel.
#[async_trait]
pub trait Scale: Send {
    /// What the balance declares about its readings (resolution, rate, lag, capacity).
    fn info(&self) -> ScaleInfo;
    /// The latest net reading, stable or not.
    async fn read(&mut self) -> Result<ScaleReading, ScaleError>;
    /// Tares: the present load becomes the zero of net readings.
    async fn tare(&mut self) -> Result<(), ScaleError>;
    /// Zeroes the balance (clears tare; the empty pan reads zero).
    async fn zero(&mut self) -> Result<(), ScaleError>;
}

/// Why a scale could not give a reading or obey a command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScaleError {
    #[error("scale connection lost: {0}")]
    Disconnected(String),
    #[error("scale did not answer within {timeout_ms} ms ({what})")]
    Timeout { what: String, timeout_ms: u64 },
    #[error("scale cannot execute {command} now (busy or not stable)")]
    Busy { command: String },
    #[error("scale overload")]
    Overload,
    #[error("scale underload")]
    Underload,
    #[error("scale protocol error: {0}")]
    Protocol(String),
    #[error("scale I/O error: {0}")]
    Io(String),
}
