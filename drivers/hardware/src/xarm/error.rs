//! [`XArmError`]: everything that can go wrong talking to an xArm controller, and its
//! mapping onto the driver-neutral [`ArmError`].

use super::codes::{error_meaning, reg_name, warning_meaning};
use super::frame::FrameError;
use super::report::ReportError;
use quama_station::arm::ArmError;

/// Why an xArm request failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum XArmError {
    #[error("xArm connection lost: {0}")]
    Disconnected(String),
    #[error("xArm did not answer {what} (register {reg}) within {timeout_ms} ms")]
    Timeout { reg: u8, what: &'static str, timeout_ms: u64 },
    #[error("xArm I/O error on {what}: {message}")]
    Io { what: String, message: String },
    #[error("xArm sent a malformed frame: {0}")]
    Frame(#[from] FrameError),
    #[error("xArm report stream: {0}")]
    Report(#[from] ReportError),
    #[error("xArm controller error {code}: {meaning}")]
    Controller { code: u8, meaning: &'static str },
    #[error("xArm controller warning {code}: {meaning}")]
    Warning { code: u8, meaning: &'static str },
    #[error("xArm is not ready to move ({what}): enable it, clear errors and set state 0")]
    NotReady { what: &'static str },
    #[error("xArm refused {what} (register {reg}) as invalid")]
    Rejected { reg: u8, what: &'static str },
    #[error("xArm stayed in state {state} instead of {wanted} for {timeout_ms} ms")]
    StateTimeout { wanted: u8, state: u8, timeout_ms: u64 },
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    #[error("the peer is not an xArm controller: it answered with bytes that are not xArm protocol frames; expected an xArm controller's command port (502 on its IP address)")]
    NotAnXArm,
}

impl XArmError {
    pub fn controller(code: u8) -> Self {
        XArmError::Controller { code, meaning: error_meaning(code) }
    }

    pub fn warning(code: u8) -> Self {
        XArmError::Warning { code, meaning: warning_meaning(code) }
    }

    pub fn timeout(reg: u8, timeout: std::time::Duration) -> Self {
        XArmError::Timeout { reg, what: reg_name(reg), timeout_ms: timeout.as_millis() as u64 }
    }

    pub fn io(what: impl Into<String>, err: &std::io::Error) -> Self {
        XArmError::Io { what: what.into(), message: err.to_string() }
    }

    /// Whether the connection is unusable after this error.
    pub fn is_fatal(&self) -> bool {
        matches!(
            self,
            XArmError::Disconnected(_)
                | XArmError::Io { .. }
                | XArmError::Frame(_)
                | XArmError::NotAnXArm
        )
    }
}

impl From<XArmError> for ArmError {
    fn from(err: XArmError) -> Self {
        match err {
            XArmError::Disconnected(m) => ArmError::Disconnected(m),
            XArmError::Timeout { what, timeout_ms, .. } => {
                ArmError::Timeout { what: what.to_string(), timeout_ms }
            }
            XArmError::StateTimeout { timeout_ms, .. } => {
                ArmError::Timeout { what: err.to_string(), timeout_ms }
            }
            XArmError::Io { .. } => ArmError::Io(err.to_string()),
            XArmError::Controller { code, meaning } => {
                ArmError::Controller { code, meaning: meaning.to_string() }
            }
            XArmError::Warning { code, meaning } => {
                ArmError::Warning { code, meaning: meaning.to_string() }
            }
            XArmError::InvalidArgument(m) => ArmError::Workspace(m),
            other => ArmError::Protocol(other.to_string()),
        }
    }
}
