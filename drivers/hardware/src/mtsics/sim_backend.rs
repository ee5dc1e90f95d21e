//! The pouring simulator's balance behind the MT-SICS server: [`SimBalanceBackend`] adapts
//! [`BalanceSim`] to [`BalanceBackend`], so `quama-dose sim-balance` serves the same lag,
//! noise, frame rate, readability and stable flag as the in-process simulated station.
//!
//! The adapter adds only what a real balance's firmware has and the simulator leaves to its
//! owner: the zero-setting range (2 % of capacity either side of the power-on zero) and the
//! identity strings. Readings are the simulator's latest frame, so between frames a client
//! sees the previous frame, as on a real balance.

use super::backend::{BackendReading, BalanceBackend, BalanceIdentity, ZeroRefused};
use quama_sim::{BalanceModel, BalanceSim};

/// Zero-setting range as a fraction of capacity, either side of the power-on zero.
const ZERO_RANGE_FRACTION: f64 = 0.02;

/// A [`BalanceSim`] served over MT-SICS.
#[derive(Debug, Clone)]
pub struct SimBalanceBackend {
    sim: BalanceSim,
    model_name: String,
    serial_number: String,
}

impl SimBalanceBackend {
    /// A zeroed balance of `model`, its noise seeded by `seed`; `model_name` is what `I2`
    /// reports.
    pub fn new(model: BalanceModel, seed: u64, model_name: impl Into<String>) -> Self {
        SimBalanceBackend {
            sim: BalanceSim::new(model, seed),
            model_name: model_name.into(),
            serial_number: format!("QD{:08}", seed % 100_000_000),
        }
    }

    /// The simulator behind the protocol.
    pub fn sim(&self) -> &BalanceSim {
        &self.sim
    }

    fn round(&self, grams: f64) -> f64 {
        let res = self.sim.model().resolution_g.max(1e-12);
        (grams / res).round() * res + 0.0
    }
}

impl BalanceBackend for SimBalanceBackend {
    fn step(&mut self, dt_s: f64, pan_load_g: f64) {
        if pan_load_g.is_finite() {
            self.sim.step(dt_s, pan_load_g);
        }
    }

    fn reading(&self) -> BackendReading {
        let frame = self.sim.latest();
        BackendReading { net_g: frame.grams + 0.0, status: frame.status }
    }

    fn tare(&mut self) -> f64 {
        self.sim.tare();
        self.round(self.sim.tare_g())
    }

    fn tare_g(&self) -> f64 {
        self.round(self.sim.tare_g())
    }

    fn clear_tare(&mut self) {
        self.sim.clear_tare();
    }

    fn zero(&mut self) -> Result<(), ZeroRefused> {
        let range_g = ZERO_RANGE_FRACTION * self.sim.model().capacity_g;
        let load_g = self.sim.cell_load_g();
        if load_g > range_g {
            return Err(ZeroRefused::AboveRange);
        }
        if load_g < -range_g {
            return Err(ZeroRefused::BelowRange);
        }
        self.sim.zero();
        Ok(())
    }

    fn identity(&self) -> BalanceIdentity {
        let model = self.sim.model();
        BalanceIdentity {
            model: self.model_name.clone(),
            serial_number: self.serial_number.clone(),
            capacity_g: model.capacity_g,
            resolution_g: model.resolution_g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quama_station::scale::WeightStatus;

    fn settle(b: &mut SimBalanceBackend, load_g: f64, seconds: f64) {
        for _ in 0..(seconds / 0.01).round() as usize {
            b.step(0.01, load_g);
        }
    }

    #[test]
    fn serves_the_simulators_frames() {
        let model = BalanceModel::lab_0_01g();
        let mut backend = SimBalanceBackend::new(model, 7, "QD lab");
        let mut alone = BalanceSim::new(model, 7);
        for i in 0..300 {
            let load_g = if i < 100 { 0.0 } else { 25.0 };
            backend.step(0.01, load_g);
            alone.step(0.01, load_g);
            let frame = alone.latest();
            assert_eq!(backend.reading().net_g, frame.grams + 0.0);
            assert_eq!(backend.reading().status, frame.status);
        }
        assert_eq!(backend.reading().status, WeightStatus::Stable);
        assert!((backend.reading().net_g - 25.0).abs() <= 0.02, "{:?}", backend.reading());
    }

    #[test]
    fn lags_behind_a_step_and_settles() {
        let mut b = SimBalanceBackend::new(BalanceModel::lab_0_01g(), 1, "QD lab");
        settle(&mut b, 0.0, 1.0);
        assert_eq!(b.reading().status, WeightStatus::Stable);
        settle(&mut b, 10.0, 0.1);
        let r = b.reading();
        assert_eq!(r.status, WeightStatus::Dynamic);
        assert!(r.net_g < 9.0, "a 0.16 s lag cannot reach 10 g in 0.1 s: {r:?}");
        settle(&mut b, 10.0, 3.0);
        assert_eq!(b.reading().status, WeightStatus::Stable);
        assert!((b.reading().net_g - 10.0).abs() <= 0.02);
    }

    #[test]
    fn tares_clears_and_refuses_zero_out_of_range() {
        let mut b = SimBalanceBackend::new(BalanceModel::lab_0_01g(), 3, "QD lab");
        settle(&mut b, 120.0, 3.0);
        let tare_g = b.tare();
        assert!((tare_g - 120.0).abs() <= 0.02, "{tare_g}");
        assert_eq!(b.tare_g(), tare_g);
        settle(&mut b, 130.0, 3.0);
        assert!((b.reading().net_g - 10.0).abs() <= 0.02, "{:?}", b.reading());
        assert_eq!(b.zero(), Err(ZeroRefused::AboveRange));
        b.clear_tare();
        assert_eq!(b.tare_g(), 0.0);
        settle(&mut b, 130.0, 0.5);
        assert!((b.reading().net_g - 130.0).abs() <= 0.02, "{:?}", b.reading());
        settle(&mut b, 0.5, 3.0);
        assert_eq!(b.zero(), Ok(()));
        settle(&mut b, 0.5, 1.0);
        assert!(b.reading().net_g.abs() <= 0.02, "{:?}", b.reading());
        settle(&mut b, -100.0, 3.0);
        assert_eq!(b.reading().status, WeightStatus::Underload);
        assert_eq!(b.zero(), Err(ZeroRefused::BelowRange));
        assert_eq!(b.identity().resolution_g, 0.01);
    }
}
