//! A byte stream with a receive buffer, shared by the text-protocol backends (slcan over a
//! serial port, socketcand over TCP).
//!
//! Reading appends to the buffer with `read_buf`, which is cancel-safe, so a backend's `recv`
//! can be dropped mid-line and resume where it was. End of stream and the errors a closed
//! pty or socket gives become [`CanError::Disconnected`].

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::error::CanError;

pub(crate) struct ByteStream<T> {
    io: T,
    pub(crate) buf: Vec<u8>,
    backend: &'static str,
    closed: bool,
}

/// EIO is what reading a pty gives once its other side has closed.
const EIO: i32 = 5;

impl<T: AsyncRead + AsyncWrite + Unpin + Send> ByteStream<T> {
    pub(crate) fn new(io: T, backend: &'static str) -> Self {
        ByteStream { io, buf: Vec::with_capacity(512), backend, closed: false }
    }

    /// Reads at least one more byte into the buffer.
    pub(crate) async fn fill(&mut self) -> Result<(), CanError> {
        if self.closed {
            return Err(self.disconnected("closed earlier"));
        }
        match self.io.read_buf(&mut self.buf).await {
            Ok(0) => {
                self.closed = true;
                Err(self.disconnected("end of stream"))
            }
            Ok(_) => Ok(()),
            Err(e) => Err(self.map_error("read", e)),
        }
    }

    pub(crate) async fn write_all(&mut self, bytes: &[u8]) -> Result<(), CanError> {
        if self.closed {
            return Err(self.disconnected("closed earlier"));
        }
        self.io.write_all(bytes).await.map_err(|e| self.map_error("write", e))?;
        self.io.flush().await.map_err(|e| self.map_error("flush", e))
    }

    fn disconnected(&self, detail: &str) -> CanError {
        CanError::Disconnected { backend: self.backend, detail: detail.to_string() }
    }

    fn map_error(&mut self, what: &str, e: std::io::Error) -> CanError {
        use std::io::ErrorKind::*;
        let lost =
            matches!(e.kind(), UnexpectedEof | ConnectionReset | ConnectionAborted | BrokenPipe)
                || e.raw_os_error() == Some(EIO);
        if lost {
            self.closed = true;
            self.disconnected(&format!("{what}: {e}"))
        } else {
            CanError::io(format!("{} {what}", self.backend), e)
        }
    }
}
