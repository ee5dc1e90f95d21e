//! What a simulated MT-SICS balance weighs: the [`BalanceBackend`] trait (pan load in, net
//! reading out, tare, zero) and [`LagBalance`], a small first-order-lag balance.
//!
//! The server in [`super::server`] speaks the protocol and keeps time; a backend only does
//! the weighing physics and the balance's own bookkeeping of zero and tare, so the pouring
//! simulator's balance model can stand behind the same server. [`LagBalance`] is the
//! stand-in: the load cell follows the pan load with one time constant, readings are rounded
//! to the resolution, and "stable" means the reading has drifted by less than half a digit
//! per hold time, for a hold time, as real balances judge it. It carries no noise, so tests of the protocol are
//! exact.

use quama_station::scale::WeightStatus;

/// One reading of the balance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackendReading {
    /// Net weight (gross minus tare), rounded to the resolution; meaningless on overload or
    /// underload.
    pub net_g: f64,
    pub status: WeightStatus,
}

/// Why zeroing was refused: the load is outside the zero-setting range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZeroRefused {
    AboveRange,
    BelowRange,
}

/// What the balance says of itself (`I2`, `I4`).
#[derive(Debug, Clone, PartialEq)]
pub struct BalanceIdentity {
    pub model: String,
    pub serial_number: String,
    pub capacity_g: f64,
    pub resolution_g: f64,
}

/// The weighing physics and bookkeeping behind a simulated balance.
pub trait BalanceBackend: Send {
    /// Advances the balance by `dt_s` with `pan_load_g` on the pan.
    fn step(&mut self, dt_s: f64, pan_load_g: f64);
    /// The reading now.
    fn reading(&self) -> BackendReading;
    /// Takes the present gross load as tare; returns the tare in grams.
    fn tare(&mut self) -> f64;
    /// The tare in use, grams (0 without one).
    fn tare_g(&self) -> f64;
    fn clear_tare(&mut self);
    /// Makes the present load the zero, if within the zero-setting range; clears the tare.
    fn zero(&mut self) -> Result<(), ZeroRefused>;
    fn identity(&self) -> BalanceIdentity;
}

/// Parameters of a [`LagBalance`].
#[derive(Debug, Clone, PartialEq)]
pub struct LagBalanceConfig {
    pub capacity_g: f64,
    pub resolution_g: f64,
    /// Time constant of the load cell's response, seconds.
    pub time_constant_s: f64,
    /// How long the reading must drift by less than half a digit per this time to count as
    /// stable, seconds (also the time it must have done so).
    pub stability_hold_s: f64,
    /// Zero-setting range, as a fraction of capacity either side of the power-on zero.
    pub zero_range_fraction: f64,
    pub model: String,
    pub serial_number: String,
}

impl Default for LagBalanceConfig {
    fn default() -> Self {
        LagBalanceConfig {
            capacity_g: 220.0,
            resolution_g: 0.01,
            time_constant_s: 0.25,
            stability_hold_s: 0.3,
            zero_range_fraction: 0.02,
            model: "QD-SIM220 Simulated".into(),
            serial_number: "QD00000001".into(),
        }
    }
}

/// A first-order-lag balance without noise.
#[derive(Debug, Clone)]
pub struct LagBalance {
    config: LagBalanceConfig,
    /// Load seen by the cell, grams above the power-on zero.
    cell_g: f64,
    zero_g: f64,
    tare_g: f64,
    /// Time the reading has drifted slowly enough to count as stable, seconds.
    held_s: f64,
}

impl LagBalance {
    pub fn new(config: LagBalanceConfig) -> Self {
        LagBalance { config, cell_g: 0.0, zero_g: 0.0, tare_g: 0.0, held_s: 0.0 }
    }

    fn round(&self, grams: f64) -> f64 {
        (grams / self.config.resolution_g).round() * self.config.resolution_g
    }

    fn gross_g(&self) -> f64 {
        self.cell_g - self.zero_g
    }

    fn is_stable(&self) -> bool {
        self.held_s >= self.config.stability_hold_s
    }
}

impl BalanceBackend for LagBalance {
    fn step(&mut self, dt_s: f64, pan_load_g: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 || !pan_load_g.is_finite() {
            return;
        }
        let alpha = 1.0 - (-dt_s / self.config.time_constant_s.max(1e-6)).exp();
        let moved_g = alpha * (pan_load_g - self.cell_g);
        self.cell_g += moved_g;
        // Judged on the rate, not on a reference value: under a constant load the rate only
        // falls, so a reading once stable stays stable instead of flickering.
        let drift_over_hold_g = moved_g.abs() / dt_s * self.config.stability_hold_s;
        if drift_over_hold_g < 0.5 * self.config.resolution_g {
            self.held_s += dt_s;
        } else {
            self.held_s = 0.0;
        }
    }

    fn reading(&self) -> BackendReading {
        let digit = self.config.resolution_g;
        let status = if self.cell_g > self.config.capacity_g + 9.0 * digit {
            WeightStatus::Overload
        } else if self.cell_g
            < -self.config.zero_range_fraction * self.config.capacity_g - 9.0 * digit
        {
            WeightStatus::Underload
        } else if self.is_stable() {
            WeightStatus::Stable
        } else {
            WeightStatus::Dynamic
        };
        // Adding 0.0 turns a rounded -0.0 into 0.0.
        BackendReading { net_g: self.round(self.gross_g() - self.tare_g) + 0.0, status }
    }

    fn tare(&mut self) -> f64 {
        self.tare_g = self.round(self.gross_g());
        self.tare_g
    }

    fn tare_g(&self) -> f64 {
        self.tare_g
    }

    fn clear_tare(&mut self) {
        self.tare_g = 0.0;
    }

    fn zero(&mut self) -> Result<(), ZeroRefused> {
        let range_g = self.config.zero_range_fraction * self.config.capacity_g;
        if self.cell_g > range_g {
            return Err(ZeroRefused::AboveRange);
        }
        if self.cell_g < -range_g {
            return Err(ZeroRefused::BelowRange);
        }
        self.zero_g = self.cell_g;
        self.tare_g = 0.0;
        Ok(())
    }

    fn identity(&self) -> BalanceIdentity {
        BalanceIdentity {
            model: self.config.model.clone(),
            serial_number: self.config.serial_number.clone(),
            capacity_g: self.config.capacity_g,
            resolution_g: self.config.resolution_g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settle(balance: &mut LagBalance, load_g: f64, seconds: f64) {
        for _ in 0..(seconds / 0.01).round() as usize {
            balance.step(0.01, load_g);
        }
    }

    #[test]
    fn follows_the_load_with_a_lag_then_settles_stable() {
        let mut b = LagBalance::new(LagBalanceConfig::default());
        settle(&mut b, 0.0, 1.0);
        assert_eq!(b.reading().status, WeightStatus::Stable);
        settle(&mut b, 10.0, 0.25);
        let r = b.reading();
        assert_eq!(r.status, WeightStatus::Dynamic);
        // One time constant: about 63 % of the step.
        assert!((r.net_g - 6.32).abs() < 0.05, "{r:?}");
        settle(&mut b, 10.0, 3.0);
        assert_eq!(b.reading(), BackendReading { net_g: 10.0, status: WeightStatus::Stable });
    }

    #[test]
    fn once_stable_stays_stable_under_a_constant_load() {
        let mut b = LagBalance::new(LagBalanceConfig::default());
        let mut became_stable = None;
        for i in 0..1000 {
            b.step(0.01, 3.21);
            let stable = b.reading().status == WeightStatus::Stable;
            match became_stable {
                None if stable => became_stable = Some(i),
                Some(_) => assert!(stable, "flickered back to dynamic at step {i}"),
                None => {}
            }
        }
        assert!(became_stable.is_some());
    }

    #[test]
    fn tares_zeroes_and_flags_overload() {
        let mut b = LagBalance::new(LagBalanceConfig::default());
        settle(&mut b, 50.0, 3.0);
        assert_eq!(b.tare(), 50.0);
        settle(&mut b, 62.5, 3.0);
        assert_eq!(b.reading().net_g, 12.5);
        assert_eq!(b.zero(), Err(ZeroRefused::AboveRange));
        settle(&mut b, 300.0, 3.0);
        assert_eq!(b.reading().status, WeightStatus::Overload);
        settle(&mut b, 2.0, 3.0);
        assert_eq!(b.zero(), Ok(()));
        assert_eq!(b.tare_g(), 0.0);
        assert_eq!(b.reading().net_g, 0.0);
        settle(&mut b, -30.0, 3.0);
        assert_eq!(b.reading().status, WeightStatus::Underload);
    }
}
