//! Devices of a pouring station: the [`Arm`] and [`Scale`] traits, the [`StationClock`] that
//! paces a control loop, and their implementations.
//!
//! - [`sim`]: the pouring simulator, the built-in station. Arm, container contents, stream
//!   and balance share one world stepped in virtual time; seeded and deterministic.
//! - [`xarm`]: UFACTORY xArm over the controller's own TCP protocol.
//! - [`mtsics`]: Mettler Toledo MT-SICS balances over serial or TCP.
//! - [`can`]: CAN load cells (CiA 404-style TPDO) over socketcan, slcan and socketcand.
//!
//! This crate knows devices and physics, nothing of recipes or learning. The engine sees a
//! station only through the traits below, so the same run loop drives the simulator and the
//! hardware.

pub mod arm;
pub mod can;
pub mod clock;
pub mod mtsics;
pub mod pose;
pub mod scale;
pub mod sim;
pub mod xarm;

pub use arm::{Arm, ArmError};
pub use clock::{ClockError, StationClock, WallClock};
pub use pose::Pose;
pub use scale::{Scale, ScaleError, ScaleReading, WeightStatus};
