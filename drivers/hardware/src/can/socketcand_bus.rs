//! [`SocketcandBus`]: a CAN bus served by socketcand over TCP (or any byte stream).
//!
//! [`SocketcandBus::handshake`] runs `< hi >`, `< open CH >` / `< ok >`, `< rawmode >` /
//! `< ok >` with a timeout on each answer; a `< error ... >` there means the channel cannot
//! be opened. After it, received `< frame ... >` messages are the bus's frames; a server
//! error later is reported; other messages are skipped.

use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpStream;

use super::bus::CanBus;
use super::error::CanError;
use super::frame::CanFrame;
use super::socketcand::{self, SimpleMessage, SocketcandError, SocketcandMessage};
use super::stream::ByteStream;

pub struct SocketcandBus<T> {
    stream: ByteStream<T>,
}

impl SocketcandBus<TcpStream> {
    /// Connects to `address` (`host:port`) and opens `channel` in raw mode.
    pub async fn connect(
        address: &str,
        channel: &str,
        timeout: Duration,
    ) -> Result<Self, CanError> {
        let tcp = tokio::time::timeout(timeout, TcpStream::connect(address))
            .await
            .map_err(|_| CanError::Timeout {
                what: format!("connecting to socketcand at {address}"),
                timeout_ms: timeout.as_millis() as u64,
            })?
            .map_err(|e| CanError::InterfaceUnavailable {
                backend: "socketcand",
                interface: format!("{channel}@{address}"),
                reason: e.to_string(),
            })?;
        // Small frames at 10 Hz: do not let Nagle hold them back.
        let _ = tcp.set_nodelay(true);
        SocketcandBus::handshake(tcp, channel, timeout).await
    }
}

impl<T: AsyncRead + AsyncWrite + Unpin + Send> SocketcandBus<T> {
    /// Runs the client handshake on an open stream.
    pub async fn handshake(io: T, channel: &str, timeout: Duration) -> Result<Self, CanError> {
        let mut bus = SocketcandBus { stream: ByteStream::new(io, "socketcand") };
        bus.expect(SocketcandMessage::Hi, "< hi >", channel, timeout).await?;
        bus.stream.write_all(&socketcand::encode_simple(&SimpleMessage::Open(channel))).await?;
        bus.expect(SocketcandMessage::Ok, "< ok > to open", channel, timeout).await?;
        bus.stream.write_all(&socketcand::encode_simple(&SimpleMessage::RawMode)).await?;
        bus.expect(SocketcandMessage::Ok, "< ok > to rawmode", channel, timeout).await?;
        Ok(bus)
    }

    async fn next_message(&mut self) -> Result<SocketcandMessage, CanError> {
        loop {
            if let Some(message) = socketcand::decode(&mut self.stream.buf)? {
                return Ok(message);
            }
            self.stream.fill().await?;
        }
    }

    async fn expect(
        &mut self,
        want: SocketcandMessage,
        expected: &'static str,
        channel: &str,
        timeout: Duration,
    ) -> Result<(), CanError> {
        let got = tokio::time::timeout(timeout, self.next_message()).await.map_err(|_| {
            CanError::Timeout {
                what: format!("socketcand handshake, waiting for {expected}"),
                timeout_ms: timeout.as_millis() as u64,
            }
        })??;
        match got {
            m if m == want => Ok(()),
            SocketcandMessage::Error(reason) => Err(CanError::InterfaceUnavailable {
                backend: "socketcand",
                interface: channel.to_string(),
                reason,
            }),
            other => Err(SocketcandError::Handshake { expected, got: format!("{other:?}") }.into()),
        }
    }
}

#[async_trait]
impl<T: AsyncRead + AsyncWrite + Unpin + Send> CanBus for SocketcandBus<T> {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        loop {
            match self.next_message().await? {
                SocketcandMessage::Frame { frame, .. } => return Ok(frame),
                SocketcandMessage::Error(text) => return Err(SocketcandError::Server(text).into()),
                _ => continue,
            }
        }
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let message = socketcand::encode_send(frame)?;
        self.stream.write_all(&message).await
    }
}
