//! [`PacedClock`]: a simulated station's clock held back to a multiple of real time, so a
//! pour can be watched as it would happen (`run --sim-speed`).
//!
//! The engine never reads the wall clock: real time comes from a second [`StationClock`]
//! the caller passes in (the binary's `WallClock`). Station time still comes from the
//! station, so records are as deterministic as without pacing; only the waits change.

use async_trait::async_trait;
use quama_station::{ClockError, StationClock};

/// Station time from `station`, waits stretched to `station seconds / factor` of `real`.
pub struct PacedClock {
    station: Box<dyn StationClock>,
    real: Box<dyn StationClock>,
    factor: f64,
    /// Station and real time when pacing began.
    origin: (f64, f64),
}

impl PacedClock {
    /// Paces `station` at `factor` times real time (`factor` must be positive and finite;
    /// the caller checks its arguments).
    pub fn new(station: Box<dyn StationClock>, real: Box<dyn StationClock>, factor: f64) -> Self {
        let origin = (station.now_s(), real.now_s());
        PacedClock { station, real, factor, origin }
    }
}

#[async_trait]
impl StationClock for PacedClock {
    fn now_s(&self) -> f64 {
        self.station.now_s()
    }

    async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError> {
        self.station.sleep_until(t_s).await?;
        let due_s = self.origin.1 + ((t_s - self.origin.0) / self.factor).max(0.0);
        self.real.sleep_until(due_s).await
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;

    /// A clock that only records what it was asked to wait for.
    #[derive(Clone, Default)]
    struct Recorder(Arc<Mutex<Vec<f64>>>, f64);

    #[async_trait]
    impl StationClock for Recorder {
        fn now_s(&self) -> f64 {
            self.1
        }
        async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError> {
            self.0.lock().map_err(|e| ClockError::Stopped(e.to_string()))?.push(t_s);
            Ok(())
        }
    }

    #[tokio::test]
    async fn waits_for_real_time_at_the_factor_from_where_pacing_began() {
        let station = Recorder(Default::default(), 10.0);
        let real = Recorder(Default::default(), 100.0);
        let (station_waits, real_waits) = (station.0.clone(), real.0.clone());
        let mut paced = PacedClock::new(Box::new(station), Box::new(real), 2.0);
        assert_eq!(paced.now_s(), 10.0);
        paced.sleep_until(14.0).await.unwrap();
        paced.sleep_until(9.0).await.unwrap();
        assert_eq!(*station_waits.lock().unwrap(), vec![14.0, 9.0]);
        // 4 station seconds at twice real time are 2 real seconds; the past is now.
        assert_eq!(*real_waits.lock().unwrap(), vec![102.0, 100.0]);
    }
}
