//! [`MtSicsError`]: everything that can go wrong between an MT-SICS client and a balance,
//! and its mapping onto the station-level [`ScaleError`].
//!
//! Framing, parsing, balance refusals and transport failures are separate variants so a
//! caller can tell a balance that is busy (retry later) from a line that is broken (the
//! link is bad) from a link that is gone.

use quama_station::scale::ScaleError;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MtSicsError {
    /// A reply line was longer than the framing allows.
    #[error("MT-SICS reply line of {length} bytes exceeds the limit")]
    LineTooLong { length: usize },
    /// A byte outside printable ASCII (line noise, wrong baud rate).
    #[error("MT-SICS reply holds byte 0x{byte:02x}: {line:?}")]
    BadByte { byte: u8, line: String },
    /// A line that is not an MT-SICS reply.
    #[error("malformed MT-SICS reply {line:?}: {reason}")]
    Malformed { line: String, reason: String },
    /// A well-formed reply that does not answer the command sent.
    #[error("unexpected reply to {command}: {line:?}")]
    Unexpected { command: String, line: String },
    /// `ES`: the balance did not recognise the command.
    #[error("balance reports a syntax error (ES) for {command}")]
    Syntax { command: String },
    /// `ET`: the balance received a faulty character (parity, framing).
    #[error("balance reports a transmission error (ET) for {command}")]
    Transmission { command: String },
    /// `EL`: the balance could not execute the command logically.
    #[error("balance reports a logical error (EL) for {command}")]
    Logical { command: String },
    /// `<id> I`: understood but not executable now (busy, or stability timed out).
    #[error("balance cannot execute {command} now (busy or not stable)")]
    Busy { command: String },
    /// `<id> L`: a parameter was rejected.
    #[error("balance rejects a parameter of {command}")]
    BadParameter { command: String },
    /// `+` on a command that has no weight to give (tare, zero).
    #[error("balance is in overload (or above the zero range) for {command}")]
    Overload { command: String },
    /// `-` on a command that has no weight to give.
    #[error("balance is in underload (or below the zero range) for {command}")]
    Underload { command: String },
    /// A weight in a unit this client does not convert to grams.
    #[error("unknown weight unit {unit:?} in {line:?}")]
    UnknownUnit { unit: String, line: String },
    #[error("no reply to {command} within {timeout_ms} ms")]
    Timeout { command: String, timeout_ms: u64 },
    #[error("connection to the balance closed ({context})")]
    Disconnected { context: String },
    #[error("MT-SICS I/O error ({context}): {message}")]
    Io { context: String, message: String },
}

impl MtSicsError {
    pub(crate) fn io(context: impl Into<String>, error: &std::io::Error) -> Self {
        MtSicsError::Io { context: context.into(), message: error.to_string() }
    }
}

impl From<MtSicsError> for ScaleError {
    fn from(error: MtSicsError) -> Self {
        match error {
            MtSicsError::Timeout { command, timeout_ms } => {
                ScaleError::Timeout { what: format!("MT-SICS {command}"), timeout_ms }
            }
            MtSicsError::Disconnected { .. } => ScaleError::Disconnected(error.to_string()),
            MtSicsError::Io { .. } => ScaleError::Io(error.to_string()),
            MtSicsError::Busy { command } => ScaleError::Busy { command },
            MtSicsError::Overload { .. } => ScaleError::Overload,
            MtSicsError::Underload { .. } => ScaleError::Underload,
            other => ScaleError::Protocol(other.to_string()),
        }
    }
}
