//! The engine of quama-dose: recipe language, profile library, validation, controllers, the
//! run loop and the audit trail. Knows nothing of TCP, serial or CAN: a station is only the
//! `quama_drivers` traits.

pub mod audit;
pub mod report;
