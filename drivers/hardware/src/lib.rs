//! Hardware backends of a pouring station, each implementing a `quama-station` trait:
//!
//! - [`xarm`]: UFACTORY xArm over the controller's own TCP protocol (and `sim-xarm`'s server).
//! - [`mtsics`]: Mettler Toledo MT-SICS balances over serial or TCP (and `sim-balance`'s server).
//! - [`can`]: CAN load cells (CiA 404-style TPDO) over socketcan, slcan and socketcand.
//!
//! Only the binary links this crate: the engine knows no TCP, serial or CAN.

pub mod can;
pub mod mtsics;
pub mod xarm;
