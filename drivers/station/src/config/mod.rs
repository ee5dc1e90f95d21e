//! The hardware sections of a station file, as plain data: [`XarmConfig`], [`MtsicsConfig`]
//! and [`CanConfig`], each with the checks of its own fields ([`ConfigProblem`]s) and the
//! link it describes.
//!
//! They are the backends' configuration types (`quama-hardware` re-exports each beside its
//! backend and builds the device from it), kept here, with serde and schemars only, because
//! the engine reads and validates station files and must not link the hardware crate. One
//! home for each field, default and required-field rule: the engine's station file embeds
//! these, and the binary opens devices from them without checks of its own.

pub mod can;
pub mod mtsics;
pub mod xarm;

pub use can::{CanBackend, CanConfig, CanLink, MissingLinkField};
pub use mtsics::{MtsicsConfig, MtsicsLink, SerialLink};
pub use xarm::XarmConfig;

/// A problem of one field of a device section, found without opening anything.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigProblem {
    /// The field, relative to the section; `None` for the section as a whole.
    pub field: Option<&'static str>,
    /// A stable code (`out-of-range`, `invalid-address`, `missing-field`, ...).
    pub code: &'static str,
    pub message: String,
}

impl ConfigProblem {
    pub fn new(field: Option<&'static str>, code: &'static str, message: String) -> Self {
        ConfigProblem { field, code, message }
    }
}

/// Positive and finite (NaN is not).
pub fn positive(v: f64) -> bool {
    v > 0.0 && v.is_finite()
}

/// `host:port` with a port above 0.
pub fn valid_host_port(s: &str) -> bool {
    match s.rsplit_once(':') {
        Some((host, port)) => {
            !host.is_empty()
                && !host.contains(char::is_whitespace)
                && port.parse::<u16>().is_ok_and(|p| p > 0)
        }
        None => false,
    }
}
