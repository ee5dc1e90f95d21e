//! [`SlcanBus`]: a CAN bus through an slcan (Lawicel) adapter, over any byte stream.
//!
//! Generic over `AsyncRead + AsyncWrite`, so the same code runs on a serial port
//! ([`SerialStream`](super::SerialStream)), a pty, or an in-memory duplex in tests. Opening
//! sends `C` (close, in case the adapter was left open), `Sn` (bitrate) and `O` (open) or
//! `L` (listen only) without waiting for replies: adapters differ in whether they answer, and
//! a peer host on a pty pair never does. Replies and a peer's setup lines are skipped; a BEL
//! (the adapter refused a command) is reported.

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncWrite};

use super::bus::CanBus;
use super::error::CanError;
use super::frame::CanFrame;
use super::serial::SerialStream;
use super::slcan::{self, SlcanBitrate, SlcanCommand, SlcanError, SlcanMessage};
use super::stream::ByteStream;

/// How to bring the adapter up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlcanSetup {
    pub bitrate: SlcanBitrate,
    /// Open with `L` (listen only, no acknowledgements on the bus) instead of `O`.
    pub listen_only: bool,
}

pub struct SlcanBus<T> {
    stream: ByteStream<T>,
}

impl SlcanBus<SerialStream> {
    /// Opens the adapter on a serial port or pty path at `tty_baud` bit/s.
    pub async fn open_serial(
        path: &str,
        tty_baud: u32,
        setup: SlcanSetup,
    ) -> Result<Self, CanError> {
        let port = SerialStream::open(path, tty_baud)?;
        SlcanBus::open(port, setup).await
    }
}

impl<T: AsyncRead + AsyncWrite + Unpin + Send> SlcanBus<T> {
    /// Sends the setup lines on `io` and returns the open bus.
    pub async fn open(io: T, setup: SlcanSetup) -> Result<Self, CanError> {
        let mut stream = ByteStream::new(io, "slcan");
        let open = if setup.listen_only { SlcanCommand::ListenOnly } else { SlcanCommand::Open };
        for command in [SlcanCommand::Close, SlcanCommand::Bitrate(setup.bitrate), open] {
            stream.write_all(&slcan::encode_command(command)).await?;
        }
        Ok(SlcanBus { stream })
    }

    /// Sends `C` so the adapter stops forwarding traffic.
    pub async fn close(mut self) -> Result<(), CanError> {
        self.stream.write_all(&slcan::encode_command(SlcanCommand::Close)).await
    }
}

#[async_trait]
impl<T: AsyncRead + AsyncWrite + Unpin + Send> CanBus for SlcanBus<T> {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        loop {
            match slcan::decode(&mut self.stream.buf)? {
                Some(SlcanMessage::Frame { frame, .. }) => return Ok(frame),
                Some(SlcanMessage::Nack) => return Err(SlcanError::Refused.into()),
                Some(SlcanMessage::Ack | SlcanMessage::Command(_)) => continue,
                None => self.stream.fill().await?,
            }
        }
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.stream.write_all(&slcan::encode_frame(frame)).await
    }
}
