//! A station as the engine sees it: an arm, a balance, their clock, and whatever brings a
//! slot's source container into the gripper. Only traits: the engine never learns whether
//! the station is the simulator or hardware.

use async_trait::async_trait;
use quama_station::{Arm, Scale, StationClock};

/// Brings source containers into the gripper and puts them back.
#[async_trait]
pub trait SourceHandler: Send {
    /// Takes the container of `slot` into the gripper, upright.
    async fn pick(&mut self, slot: &str) -> Result<(), String>;
    /// Returns the held container (if any) to its slot.
    async fn put_back(&mut self) -> Result<(), String>;
}

/// Everything a run needs of a station.
pub struct Station {
    pub arm: Box<dyn Arm>,
    pub scale: Box<dyn Scale>,
    pub clock: Box<dyn StationClock>,
    pub sources: Box<dyn SourceHandler>,
}
