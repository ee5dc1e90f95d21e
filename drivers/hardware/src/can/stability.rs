//! [`StabilityWindow`]: a stable flag for load cells whose TPDO carries no status byte.
//!
//! A reading counts as stable when the readings of the last `window_s` seconds (its own
//! included) number at least `min_readings` and spread over at most `band_g` grams
//! (max - min). The count guards against calling a single fresh reading stable after a gap
//! or a tare; the band is the motion threshold a balance's own stability criterion applies.
//! Defaults (0.5 s, 0.02 g, 4 readings) suit a 10 Hz cell with 0.01 g resolution.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::error::ConfigError;

/// Parameters of the stability judgement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct StabilityCriterion {
    pub window_s: f64,
    pub band_g: f64,
    pub min_readings: usize,
}

impl Default for StabilityCriterion {
    fn default() -> Self {
        StabilityCriterion { window_s: 0.5, band_g: 0.02, min_readings: 4 }
    }
}

impl StabilityCriterion {
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.window_s.is_finite() && self.window_s > 0.0) {
            return Err(ConfigError::StabilityWindow { window_s: self.window_s });
        }
        if !(self.band_g.is_finite() && self.band_g >= 0.0) {
            return Err(ConfigError::StabilityBand { band_g: self.band_g });
        }
        if self.min_readings == 0 {
            return Err(ConfigError::StabilityReadings);
        }
        Ok(())
    }
}

/// The recent readings and the judgement over them.
#[derive(Debug, Clone)]
pub struct StabilityWindow {
    criterion: StabilityCriterion,
    readings: VecDeque<(f64, f64)>,
}

impl StabilityWindow {
    pub fn new(criterion: StabilityCriterion) -> Self {
        StabilityWindow { criterion, readings: VecDeque::new() }
    }

    /// Adds a reading at `time_s` and says whether the window is now stable.
    pub fn push(&mut self, time_s: f64, grams: f64) -> bool {
        self.readings.push_back((time_s, grams));
        let oldest_kept = time_s - self.criterion.window_s;
        while self.readings.front().is_some_and(|&(t, _)| t < oldest_kept) {
            self.readings.pop_front();
        }
        self.is_stable()
    }

    pub fn is_stable(&self) -> bool {
        if self.readings.len() < self.criterion.min_readings {
            return false;
        }
        let (lo, hi) = self
            .readings
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, g)| (lo.min(g), hi.max(g)));
        hi - lo <= self.criterion.band_g
    }

    /// Forgets all readings (after a tare, the weights jump).
    pub fn clear(&mut self) {
        self.readings.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window() -> StabilityWindow {
        StabilityWindow::new(StabilityCriterion { window_s: 0.5, band_g: 0.02, min_readings: 4 })
    }

    #[test]
    fn needs_enough_readings_within_the_band() {
        let mut w = window();
        assert!(!w.push(0.0, 10.00));
        assert!(!w.push(0.1, 10.01));
        assert!(!w.push(0.2, 10.00));
        assert!(w.push(0.3, 10.02));
        assert!(!w.push(0.4, 10.05), "spread 0.05 g exceeds the band");
    }

    #[test]
    fn old_readings_leave_the_window() {
        let mut w = window();
        for (i, g) in [5.0, 9.0, 10.0, 10.0, 10.0, 10.0].iter().enumerate() {
            w.push(i as f64 * 0.1, *g);
        }
        assert!(!w.is_stable(), "5 g and 9 g are still inside the 0.5 s window");
        assert!(w.push(0.65, 10.0));
        w.clear();
        assert!(!w.push(0.7, 10.0));
    }

    #[test]
    fn a_gap_resets_the_count() {
        let mut w = window();
        for i in 0..4 {
            w.push(f64::from(i) * 0.1, 1.0);
        }
        assert!(w.is_stable());
        assert!(!w.push(5.0, 1.0), "one reading after a 4.7 s gap is not a settled window");
    }

    #[test]
    fn validates() {
        assert!(StabilityCriterion::default().validate().is_ok());
        assert!(StabilityCriterion { window_s: 0.0, ..Default::default() }.validate().is_err());
        assert!(StabilityCriterion { band_g: f64::NAN, ..Default::default() }.validate().is_err());
        assert!(StabilityCriterion { min_readings: 0, ..Default::default() }.validate().is_err());
    }
}
