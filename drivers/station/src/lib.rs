//! The station's device traits and their types: the [`Arm`] and [`Scale`] traits, the
//! [`StationClock`] that paces a control loop, [`Pose`] and [`ScaleReading`].
//!
//! Implementations live beside this crate: the pouring simulator (`quama-sim`), the built-in
//! station, and the hardware backends (`quama-hardware`: xArm, MT-SICS, CAN). The engine
//! sees a station only through these traits, so the same run loop drives the simulator and
//! the hardware, and the compiler keeps it free of TCP, serial and CAN.

#![forbid(unsafe_code)]

pub mod arm;
pub mod clock;
pub mod config;
pub mod pose;
pub mod scale;

pub use arm::{Arm, ArmError};
pub use clock::{ClockError, StationClock, WallClock};
pub use pose::Pose;
pub use scale::{Scale, ScaleError, ScaleInfo, ScaleReading, WeightStatus};
