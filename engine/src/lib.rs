//! The engine of quama-dose: recipe language, profile library, validation, controllers, the
//! run loop and the audit trail. Knows nothing of TCP, serial or CAN: a station is only the
//! `quama_drivers` traits.
//!
//! - [`control`]: the [`control::Controller`] trait and the PD baseline.
//! - [`executor`]: runs one pour on a station, phase by phase, at the control rate.
//! - [`metrics`]: MAE, Success@1g, overshoot and undershoot as the paper defines them.
//! - [`safety`]: the safety monitor that aborts a pour on a faulty scale or a runaway step.

pub mod control;
pub mod executor;
pub mod metrics;
pub mod safety;
