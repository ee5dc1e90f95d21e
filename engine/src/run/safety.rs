//! The safety monitor: independent of the controller, it judges every balance reading of a
//! pour and says when the step must be aborted. The executor then rights the container and
//! records why.
//!
//! It catches a stale scale (no new reading for too long), a jumping one (a change no pour
//! can make in one period), an overloaded one, and a pour running past its time limit.

use quama_station::{ScaleReading, WeightStatus};
use serde::{Deserialize, Serialize};

/// Limits the monitor enforces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyLimits {
    /// A reading older than this (station time minus reading time) is stale, seconds.
    pub max_reading_age_s: f64,
    /// Largest plausible change of the reading between two ticks, grams.
    pub max_jump_g: f64,
    /// Largest time the pouring phase may take, seconds.
    pub max_pour_s: f64,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        SafetyLimits { max_reading_age_s: 1.0, max_jump_g: 100.0, max_pour_s: 60.0 }
    }
}

/// Why a step was aborted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum AbortReason {
    #[error("scale reading is stale: {age_s:.2} s old")]
    StaleScale { age_s: f64 },
    #[error("scale reading jumped by {jump_g:.2} g in one period")]
    ScaleJump { jump_g: f64 },
    #[error("scale overload or underload")]
    ScaleRange,
    #[error("pour exceeded its time limit of {limit_s:.0} s")]
    TimeLimit { limit_s: f64 },
    #[error("scale failed: {message}")]
    ScaleFault { message: String },
    #[error("arm failed: {message}")]
    ArmFault { message: String },
    #[error("station clock failed: {message}")]
    ClockFault { message: String },
    #[error("controller failed: {message}")]
    ControllerFault { message: String },
    /// An observer (the audit trail, the persisted station state) failed: the run must not
    /// go on unrecorded.
    #[error("recording failed: {message}")]
    RecordFault { message: String },
    #[error("interrupted by the operator")]
    Interrupted,
}

/// Judges the readings of one pour.
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    limits: SafetyLimits,
    pour_start_s: f64,
    previous_grams: Option<f64>,
}

impl SafetyMonitor {
    pub fn new(limits: SafetyLimits, pour_start_s: f64) -> Self {
        SafetyMonitor { limits, pour_start_s, previous_grams: None }
    }

    /// Checks one reading taken at station time `now_s`.
    pub fn check(&mut self, reading: &ScaleReading, now_s: f64) -> Result<(), AbortReason> {
        if matches!(reading.status, WeightStatus::Overload | WeightStatus::Underload) {
            return Err(AbortReason::ScaleRange);
        }
        let age_s = now_s - reading.time_s;
        if age_s > self.limits.max_reading_age_s {
            return Err(AbortReason::StaleScale { age_s });
        }
        if let Some(previous) = self.previous_grams {
            let jump_g = (reading.grams - previous).abs();
            if jump_g > self.limits.max_jump_g {
                return Err(AbortReason::ScaleJump { jump_g });
            }
        }
        self.previous_grams = Some(reading.grams);
        if now_s - self.pour_start_s > self.limits.max_pour_s {
            return Err(AbortReason::TimeLimit { limit_s: self.limits.max_pour_s });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(time_s: f64, grams: f64, status: WeightStatus) -> ScaleReading {
        ScaleReading { time_s, grams, status }
    }

    #[test]
    fn accepts_a_normal_pour() {
        let mut monitor = SafetyMonitor::new(SafetyLimits::default(), 0.0);
        for i in 0..100 {
            let t = i as f64 * 0.1;
            assert_eq!(monitor.check(&reading(t, t * 2.0, WeightStatus::Dynamic), t), Ok(()));
        }
    }

    #[test]
    fn flags_stale_jumping_overloaded_and_slow_pours() {
        let limits = SafetyLimits::default();
        let mut monitor = SafetyMonitor::new(limits, 0.0);
        assert!(matches!(
            monitor.check(&reading(0.0, 0.0, WeightStatus::Dynamic), 2.0),
            Err(AbortReason::StaleScale { .. })
        ));
        let mut monitor = SafetyMonitor::new(limits, 0.0);
        monitor.check(&reading(0.0, 0.0, WeightStatus::Dynamic), 0.0).unwrap();
        assert!(matches!(
            monitor.check(&reading(0.1, 500.0, WeightStatus::Dynamic), 0.1),
            Err(AbortReason::ScaleJump { .. })
        ));
        let mut monitor = SafetyMonitor::new(limits, 0.0);
        assert_eq!(
            monitor.check(&reading(0.0, 0.0, WeightStatus::Overload), 0.0),
            Err(AbortReason::ScaleRange)
        );
        let mut monitor = SafetyMonitor::new(limits, 0.0);
        assert!(matches!(
            monitor.check(&reading(61.0, 0.0, WeightStatus::Dynamic), 61.0),
            Err(AbortReason::TimeLimit { .. })
        ));
    }
}
