//! Byte streams to and from balances: TCP, serial ports, and pseudo-terminals.
//!
//! TCP is tokio's own stream. Serial ports (the `serialport` crate, whose I/O blocks) and
//! pty masters are bridged onto an in-memory [`DuplexStream`] by two plain threads, one per
//! direction, so the async client and server see one `AsyncRead + AsyncWrite` whatever the
//! link. Threads rather than `spawn_blocking` because a read may block for as long as the
//! link is idle, which would pin tokio's blocking pool; tokio-serial was not used because
//! the bridge is small and keeps the workspace's one serial crate. Serial reads time out
//! every [`POLL_INTERVAL`], so the reading thread notices a dropped stream and ends.

// The workspace denies unsafe code; this module needs it for the pseudo-terminal of sim-balance: openpty and ttyname_r through libc.
#![allow(unsafe_code)]

use std::fs::File;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::net::TcpStream;

use super::error::MtSicsError;

/// How often a blocked serial read wakes to see whether its stream is still wanted.
pub const POLL_INTERVAL: Duration = Duration::from_millis(100);

/// Connects to a balance's TCP port, giving up after `timeout`.
pub async fn connect_tcp(address: &str, timeout: Duration) -> Result<TcpStream, MtSicsError> {
    let context = format!("connecting to {address}");
    let stream = tokio::time::timeout(timeout, TcpStream::connect(address))
        .await
        .map_err(|_| MtSicsError::Timeout {
            command: context.clone(),
            timeout_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
        })?
        .map_err(|e| MtSicsError::io(&context, &e))?;
    // Commands are tiny and latency matters more than throughput.
    stream.set_nodelay(true).map_err(|e| MtSicsError::io(&context, &e))?;
    Ok(stream)
}

/// A serial port's settings; MT-SICS balances default to 9600 8N1.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialSettings {
    pub path: String,
    pub baud_rate: u32,
}

impl SerialSettings {
    pub fn new(path: impl Into<String>) -> Self {
        SerialSettings { path: path.into(), baud_rate: 9600 }
    }
}

/// Opens a serial port (or a pty such as one `socat` made) as an async byte stream. Must be
/// called inside a tokio runtime.
pub async fn open_serial(settings: &SerialSettings) -> Result<DuplexStream, MtSicsError> {
    let context = format!("opening serial port {}", settings.path);
    let builder = serialport::new(settings.path.clone(), settings.baud_rate)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(POLL_INTERVAL);
    let port = tokio::task::spawn_blocking(move || builder.open_native())
        .await
        .map_err(|e| MtSicsError::Io { context: context.clone(), message: e.to_string() })?
        .map_err(|e| MtSicsError::Io { context: context.clone(), message: e.to_string() })?;
    let writer =
        port.try_clone_native().map_err(|e| MtSicsError::Io { context, message: e.to_string() })?;
    Ok(bridge_blocking(port, writer))
}

/// Bridges a blocking reader and writer onto an async stream. Must be called inside a tokio
/// runtime. The stream reads EOF once the reader ends (EOF or error); dropping the stream
/// ends both threads (the reading one at its next wake-up).
pub fn bridge_blocking<R, W>(mut reader: R, mut writer: W) -> DuplexStream
where
    R: Read + Send + 'static,
    W: Write + Send + 'static,
{
    let (ours, theirs) = tokio::io::duplex(16 * 1024);
    let (mut from_client, mut to_client) = tokio::io::split(theirs);
    let closed = Arc::new(AtomicBool::new(false));

    // Device to client: a thread reads, a task writes into the duplex.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(64);
    let reader_closed = closed.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        loop {
            match reader.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => {
                    if tx.blocking_send(buf[..n].to_vec()).is_err() {
                        return;
                    }
                }
                Err(e) if is_idle(&e) => {
                    if reader_closed.load(Ordering::Relaxed) || tx.is_closed() {
                        return;
                    }
                }
                Err(_) => return,
            }
        }
    });
    tokio::spawn(async move {
        while let Some(chunk) = rx.recv().await {
            if to_client.write_all(&chunk).await.is_err() {
                return;
            }
        }
        let _ = to_client.shutdown().await;
    });

    // Client to device: a task reads the duplex, a thread writes.
    let (wtx, wrx) = std::sync::mpsc::channel::<Vec<u8>>();
    tokio::spawn(async move {
        let mut buf = [0u8; 1024];
        loop {
            match from_client.read(&mut buf).await {
                Ok(n) if n > 0 => {
                    if wtx.send(buf[..n].to_vec()).is_err() {
                        break;
                    }
                }
                _ => break,
            }
        }
        closed.store(true, Ordering::Relaxed);
    });
    std::thread::spawn(move || {
        while let Ok(chunk) = wrx.recv() {
            if writer.write_all(&chunk).and_then(|()| writer.flush()).is_err() {
                return;
            }
        }
    });
    ours
}

fn is_idle(error: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(error.kind(), TimedOut | WouldBlock | Interrupted)
}

/// A pseudo-terminal opened by this process: the master as an async stream, and the slave's
/// path for a client to open as if it were a balance's serial port.
///
/// The pty holds the slave open itself, so the master does not see a hang-up (and EOF) each
/// time a client closes the slave; the stream stays usable across clients.
#[derive(Debug)]
pub struct Pty {
    master: DuplexStream,
    slave_path: PathBuf,
    _slave: File,
}

impl Pty {
    pub fn slave_path(&self) -> &std::path::Path {
        &self.slave_path
    }
}

impl tokio::io::AsyncRead for Pty {
    fn poll_read(
        self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.get_mut().master).poll_read(cx, buf)
    }
}

impl tokio::io::AsyncWrite for Pty {
    fn poll_write(
        self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        std::pin::Pin::new(&mut self.get_mut().master).poll_write(cx, buf)
    }

    fn poll_flush(
        self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.get_mut().master).poll_flush(cx)
    }

    fn poll_shutdown(
        self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.get_mut().master).poll_shutdown(cx)
    }
}

/// Opens a pty pair in raw mode (no echo, no line editing, no CR/LF translation). Must be
/// called inside a tokio runtime.
pub fn open_pty() -> Result<Pty, MtSicsError> {
    let fail = |what: &str| MtSicsError::Io {
        context: format!("opening a pseudo-terminal ({what})"),
        message: std::io::Error::last_os_error().to_string(),
    };
    let mut master: libc::c_int = -1;
    let mut slave: libc::c_int = -1;
    // SAFETY: openpty writes two descriptors into the given ints; the name, termios and
    // window-size pointers may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if rc != 0 {
        return Err(fail("openpty"));
    }
    // SAFETY: both descriptors were just opened by openpty and are owned by nobody else.
    let (master_file, slave_file) = unsafe {
        use std::os::fd::FromRawFd;
        (File::from_raw_fd(master), File::from_raw_fd(slave))
    };
    // SAFETY: termios is plain data; tcgetattr fills it from a valid descriptor.
    unsafe {
        let mut tio: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(slave, &mut tio) != 0 {
            return Err(fail("tcgetattr"));
        }
        libc::cfmakeraw(&mut tio);
        if libc::tcsetattr(slave, libc::TCSANOW, &tio) != 0 {
            return Err(fail("tcsetattr"));
        }
    }
    let mut name = [0 as libc::c_char; 256];
    // SAFETY: the buffer is valid for its length; ttyname_r NUL-terminates on success.
    if unsafe { libc::ttyname_r(slave, name.as_mut_ptr(), name.len()) } != 0 {
        return Err(fail("ttyname_r"));
    }
    // SAFETY: NUL-terminated by ttyname_r above.
    let slave_path =
        unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }.to_string_lossy().into_owned();
    let writer =
        master_file.try_clone().map_err(|e| MtSicsError::io("cloning the pty master", &e))?;
    Ok(Pty {
        master: bridge_blocking(master_file, writer),
        slave_path: slave_path.into(),
        _slave: slave_file,
    })
}
