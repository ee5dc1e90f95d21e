//! [`CanBus`]: the one thing a load cell needs of a CAN backend, frames in and out.
//!
//! Backends: [`SocketCanBus`](super::SocketCanBus) (kernel), [`SlcanBus`](super::SlcanBus)
//! (serial adapters), [`SocketcandBus`](super::SocketcandBus) (TCP), and
//! [`ReplayBus`](super::ReplayBus) (a candump log); [`RecordingBus`](super::RecordingBus)
//! wraps any of them and logs the traffic. `recv` must be cancel-safe (a `recv` dropped
//! before it completes loses no frame), because the load cell polls it under timeouts.

use async_trait::async_trait;

use super::error::CanError;
use super::frame::CanFrame;

/// A CAN bus as the driver sees it.
#[async_trait]
pub trait CanBus: Send {
    /// The next frame from the bus. Cancel-safe. A malformed frame is an error, after which
    /// the bus carries on with the next one; a lost connection is
    /// [`CanError::Disconnected`] and stays so.
    async fn recv(&mut self) -> Result<CanFrame, CanError>;
    /// Transmits a frame.
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError>;
}

#[async_trait]
impl<B: CanBus + ?Sized> CanBus for Box<B> {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        (**self).recv().await
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        (**self).send(frame).await
    }
}
