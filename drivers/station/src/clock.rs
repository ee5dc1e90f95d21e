//! Station time. The run loop never reads the wall clock: it asks a [`StationClock`] for the
//! time and to wait for the next tick. The simulator's clock steps its world in virtual time
//! (no sleeping); [`WallClock`] sleeps in real time for hardware.

use async_trait::async_trait;

/// The time base of one station, in seconds from an arbitrary origin.
#[async_trait]
pub trait StationClock: Send {
    fn now_s(&self) -> f64;
    /// Returns once station time has reached `t_s` (at once if it already has).
    async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError>;
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClockError {
    #[error("station clock stopped: {0}")]
    Stopped(String),
}

/// Real time for hardware stations, from a monotonic origin taken at construction.
#[derive(Debug, Clone)]
pub struct WallClock {
    origin: tokio::time::Instant,
}

impl WallClock {
    pub fn new() -> Self {
        WallClock { origin: tokio::time::Instant::now() }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

#[async_trait]
impl StationClock for WallClock {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError> {
        let deadline = self.origin + std::time::Duration::from_secs_f64(t_s.max(0.0));
        tokio::time::sleep_until(deadline).await;
        Ok(())
    }
}
