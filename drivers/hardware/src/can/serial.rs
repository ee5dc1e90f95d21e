//! [`SerialStream`]: a serial port or pty as a tokio `AsyncRead + AsyncWrite`.
//!
//! The `serialport` crate opens and configures the port (raw mode, baud rate, exclusive
//! access) but its I/O is blocking; we take its file descriptor, make it non-blocking and
//! register it with tokio's reactor (`AsyncFd`), so reads wait without a thread and are
//! cancel-safe. A pty link made by `socat PTY,link=...,rawer` opens the same way.

// The workspace denies unsafe code; this module needs it for an slcan tty as a raw non-blocking fd for tokio: libc and from_raw_fd.
#![allow(unsafe_code)]

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, IntoRawFd};
use std::pin::Pin;
use std::task::{ready, Context, Poll};

use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use super::error::CanError;

pub struct SerialStream {
    fd: AsyncFd<File>,
}

impl SerialStream {
    /// Opens `path` at `baud` bit/s (ignored by ptys and USB CDC adapters). Must run inside a
    /// tokio runtime.
    pub fn open(path: &str, baud: u32) -> Result<Self, CanError> {
        let unavailable = |reason: String| CanError::InterfaceUnavailable {
            backend: "slcan",
            interface: path.to_string(),
            reason,
        };
        let port = serialport::new(path, baud)
            .open_native()
            .map_err(|e| unavailable(format!("cannot open serial port: {e}")))?;
        // SAFETY: `into_raw_fd` hands over sole ownership of an open descriptor.
        let file = unsafe { File::from_raw_fd(port.into_raw_fd()) };
        set_nonblocking(&file)
            .map_err(|e| unavailable(format!("cannot make it non-blocking: {e}")))?;
        // SAFETY: the `File` owns its descriptor for as long as the `AsyncFd` holds it, and
        // its `as_raw_fd` always returns that descriptor.
        let fd = unsafe { AsyncFd::register(file) }
            .map_err(|e| unavailable(format!("cannot register it: {}", e.into_parts().1)))?;
        Ok(SerialStream { fd })
    }
}

fn set_nonblocking(file: &File) -> std::io::Result<()> {
    let raw = file.as_raw_fd();
    // SAFETY: fcntl on a descriptor we own; F_GETFL/F_SETFL take and return plain ints.
    let flags = unsafe { libc::fcntl(raw, libc::F_GETFL) };
    if flags < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: as above.
    if unsafe { libc::fcntl(raw, libc::F_SETFL, flags | libc::O_NONBLOCK) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

impl AsyncRead for SerialStream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        loop {
            let mut guard = ready!(self.fd.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            match guard.try_io(|fd| fd.get_ref().read(unfilled)) {
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for SerialStream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        loop {
            let mut guard = ready!(self.fd.poll_write_ready(cx))?;
            match guard.try_io(|fd| fd.get_ref().write(data)) {
                Ok(result) => return Poll::Ready(result),
                Err(_would_block) => continue,
            }
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        // Writes go straight to the descriptor: nothing is buffered here.
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}
