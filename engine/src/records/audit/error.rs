//! [`AuditError`]: why an audit trail could not be written, read or resumed.

use std::path::PathBuf;

/// Errors of the audit trail. Each names the file it concerns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AuditError {
    // The io error is part of the message, not a source: a chain would print it twice.
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{path} is not a quama-dose audit trail: {why}")]
    NotAnAuditTrail { path: PathBuf, why: &'static str },
    #[error("run id '{0}' may hold only letters, digits, '.', '_' and '-' (it names files), and must not start with '.'")]
    InvalidRunId(String),
    #[error("{path} already exists: an audit trail is never overwritten")]
    AlreadyExists { path: PathBuf },
    #[error("{field} is {value}, not a finite number: it cannot be recorded")]
    NonFinite { field: &'static str, value: f64 },
    #[error("audit call out of order: {0}")]
    OutOfOrder(String),
    #[error("{path}: the audit trail does not verify ({summary}); refusing to resume from it")]
    Tampered { path: PathBuf, summary: String },
    #[error("{path}: the run is closed by its run_end record; there is nothing to resume")]
    AlreadyClosed { path: PathBuf },
    #[error("{path}: no intact run_start record; this is not a quama-dose audit trail")]
    NoRunStart { path: PathBuf },
    #[error("{path} is in use: another process is writing this run")]
    InUse { path: PathBuf },
    #[error("{path}: an earlier write failed; this writer appends nothing more (resume the run to repair the tail)")]
    WriterFailed { path: PathBuf },
    #[error("cannot encode record: {0}")]
    Encode(#[from] serde_json::Error),
    #[error("{path} is larger than {limit_bytes} bytes: not an audit trail or trace this program wrote (split or check the file)")]
    TooLarge { path: PathBuf, limit_bytes: u64 },
    #[error("{path} is not a regular file (a device, a pipe or a folder): give the .audit.jsonl file itself")]
    NotAFile { path: PathBuf },
}

/// The largest audit trail or trace read, bytes: a 10 Hz trace of a day's pours is tens of
/// megabytes; reading a device like /dev/zero must fail, not exhaust memory.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Reads a whole regular file of at most `limit_bytes`.
pub fn read_capped(path: &std::path::Path, limit_bytes: u64) -> Result<Vec<u8>> {
    use quama_models::files::FileError;
    quama_models::files::read_capped(path, limit_bytes).map_err(|e| match e {
        FileError::Io { path, source } => AuditError::Io { path, cause: source },
        FileError::NotAFile { path } => AuditError::NotAFile { path },
        FileError::TooLarge { path, limit_bytes } => AuditError::TooLarge { path, limit_bytes },
        other => AuditError::Io { path: path.to_path_buf(), cause: std::io::Error::other(other) },
    })
}

impl AuditError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        AuditError::Io { path: path.into(), cause: source }
    }
}

/// Result of the audit trail's operations.
pub type Result<T, E = AuditError> = std::result::Result<T, E>;
