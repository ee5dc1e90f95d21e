//! A station as the engine sees it: an arm, a balance, their clock, and whatever brings a
//! slot's source container into the gripper. Only traits: the engine never learns whether
//! the station is the simulator or hardware.

use async_trait::async_trait;
use quama_station::{Arm, Scale, StationClock};

/// Brings source containers into the gripper and puts them back.
#[async_trait]
pub trait SourceHandler: Send {
    /// Takes the container of `slot` into the gripper, upright.
    async fn pick(&mut self, slot: &str) -> Result<(), SourceError>;
    /// Returns the held container (if any) to its slot.
    async fn put_back(&mut self) -> Result<(), SourceError>;
}

/// Why a source container could not be picked or put back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    #[error("slot {slot} holds no container")]
    EmptySlot { slot: String },
    /// The station cannot bring this slot's container itself: the operator must (the
    /// message says what to do).
    #[error("{0}")]
    NeedsOperator(String),
    #[error("the gripper cannot take the container: {0}")]
    Gripper(String),
}

/// Everything a run needs of a station.
pub struct Station {
    pub arm: Box<dyn Arm>,
    pub scale: Box<dyn Scale>,
    pub clock: Box<dyn StationClock>,
    pub sources: Box<dyn SourceHandler>,
    /// Measures how long the controller takes to decide each pour tick (the planning time
    /// the trace records and the late-tick count). The station clock cannot: a simulated
    /// one stands still while the controller thinks. `None` records no planning time; the
    /// binary installs a monotonic wall-clock stopwatch, because the engine reads no wall
    /// clock itself.
    pub planning_clock: Option<std::sync::Arc<dyn PlanningClock>>,
}

/// A monotonic clock of computation time, seconds from an arbitrary origin.
pub trait PlanningClock: Send + Sync {
    fn now_s(&self) -> f64;
}
