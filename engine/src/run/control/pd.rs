//! The PD baseline of the paper (its reference [18]): a one-dimensional controller that
//! regulates only the tilt (roll) from the quantity error and rights the container once the
//! reading reaches the target.
//!
//! Velocity form: the tilt rate is `kp * e + kd * de/dt` on the error `e = target - reading`
//! (grams), clamped to a maximum rate, and the tilt to `[0, max_tilt]`. Far from the target
//! the error is large and the container tips quickly towards flow; as the reading rises the
//! derivative term brakes. It sees only the current reading, so it cannot anticipate the
//! mass in flight, the balance's lag or the drain-down: that is why it overshoots.
//! It never shakes: all other pose axes stay at the start pose.

use serde::{Deserialize, Serialize};

use super::{ControlError, Controller, Decision, PourContext, PourHistory, Provenance};

/// Gains and limits of the PD baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PdGains {
    /// Tilt rate per gram of error, deg/s per g.
    pub kp_deg_per_s_per_g: f64,
    /// Tilt rate per g/s of error rate, deg/s per (g/s).
    pub kd_deg_per_g: f64,
    /// Largest tilt rate the controller commands, deg/s.
    pub max_rate_deg_per_s: f64,
}

impl Default for PdGains {
    /// Tuned by `quama-dose eval tune-pd`: a grid of kp {0.5, 1, 2, 4} x kd {0, 0.5, 1, 2} x
    /// max rate {10, 20, 40} on container A with water, honey and coix at 10/20/30 g, 3
    /// trials per cell on seed 1000 (apart from the evaluation's seed 1); these gains gave
    /// the lowest mean of the liquid and granular MAE. No limit on pour time was imposed, so
    /// the tuned PD pours water slowly (about 30 s).
    fn default() -> Self {
        PdGains { kp_deg_per_s_per_g: 0.5, kd_deg_per_g: 2.0, max_rate_deg_per_s: 20.0 }
    }
}

/// The PD tilt controller.
#[derive(Debug, Clone)]
pub struct PdController {
    gains: PdGains,
    tilt_deg: f64,
    previous_error_g: Option<f64>,
}

impl PdController {
    pub fn new(gains: PdGains) -> Self {
        PdController { gains, tilt_deg: 0.0, previous_error_g: None }
    }

    pub fn gains(&self) -> PdGains {
        self.gains
    }
}

impl Default for PdController {
    fn default() -> Self {
        Self::new(PdGains::default())
    }
}

impl Controller for PdController {
    fn name(&self) -> &str {
        "pd"
    }

    fn provenance(&self) -> Provenance {
        Provenance {
            name: self.name().into(),
            version: env!("CARGO_PKG_VERSION").into(),
            parameters: serde_json::to_value(self.gains).unwrap_or(serde_json::Value::Null),
            weights: Vec::new(),
        }
    }

    fn reset(&mut self, context: &PourContext) -> Result<(), ControlError> {
        self.tilt_deg = context.start_pose.roll_deg;
        self.previous_error_g = None;
        Ok(())
    }

    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError> {
        let Some(latest) = history.latest() else {
            return Ok(Decision::Move(context.start_pose));
        };
        let error_g = context.target_g - latest.quantity_g;
        if error_g <= 0.0 {
            return Ok(Decision::Stop);
        }
        let error_rate_g_per_s =
            self.previous_error_g.map_or(0.0, |previous| (error_g - previous) / context.period_s);
        self.previous_error_g = Some(error_g);
        let rate_deg_per_s = (self.gains.kp_deg_per_s_per_g * error_g
            + self.gains.kd_deg_per_g * error_rate_g_per_s)
            .clamp(-self.gains.max_rate_deg_per_s, self.gains.max_rate_deg_per_s);
        self.tilt_deg =
            (self.tilt_deg + rate_deg_per_s * context.period_s).clamp(0.0, context.max_tilt_deg);
        Ok(Decision::Move(context.start_pose.with_roll_deg(self.tilt_deg)))
    }
}

#[cfg(test)]
mod tests {
    use quama_station::{Pose, ScaleInfo};

    use super::*;
    use crate::run::control::Observation;
    use crate::ProfileLibrary;

    fn context() -> PourContext {
        let library = ProfileLibrary::builtin().unwrap();
        PourContext {
            target_g: 20.0,
            tolerance_g: 1.0,
            start_pose: Pose::new(300.0, 0.0, 200.0, 0.0, 0.0, 0.0),
            max_tilt_deg: 110.0,
            envelope_mm: 50.0,
            period_s: 0.1,
            time_budget_s: 60.0,
            material: library.material("water").unwrap().clone(),
            container: library.container("A").unwrap().clone(),
            fill_g: 200.0,
            scale: ScaleInfo::UNDECLARED,
        }
    }

    fn observe(history: &mut PourHistory, time_s: f64, quantity_g: f64) {
        history.observations.push(Observation {
            time_s,
            reading_time_s: time_s,
            quantity_g,
            stable: false,
            pose: Pose::default(),
        });
    }

    #[test]
    fn tilts_while_far_from_target_and_stops_at_it() {
        let ctx = context();
        let mut pd = PdController::default();
        pd.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        observe(&mut history, 0.0, 0.0);
        let Ok(Decision::Move(first)) = pd.act(&history, &ctx) else { panic!("stopped at 0 g") };
        assert!(first.roll_deg > 0.0, "no tilt with 20 g to go");
        observe(&mut history, 0.1, 20.0);
        assert_eq!(pd.act(&history, &ctx), Ok(Decision::Stop));
    }

    #[test]
    fn rising_reading_brakes_the_tilt() {
        let ctx = context();
        let mut pd = PdController::default();
        pd.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        observe(&mut history, 0.0, 10.0);
        let Ok(Decision::Move(a)) = pd.act(&history, &ctx) else { panic!() };
        // 4 g in 0.1 s: the derivative term outweighs the proportional one.
        observe(&mut history, 0.1, 14.0);
        let Ok(Decision::Move(b)) = pd.act(&history, &ctx) else { panic!() };
        assert!(b.roll_deg < a.roll_deg, "tilt {} did not fall below {}", b.roll_deg, a.roll_deg);
        // Only the roll moves.
        assert_eq!((b.x_mm, b.y_mm, b.z_mm, b.pitch_deg), (300.0, 0.0, 200.0, 0.0));
    }

    #[test]
    fn tilt_never_exceeds_the_limit() {
        let mut ctx = context();
        ctx.max_tilt_deg = 30.0;
        let mut pd = PdController::default();
        pd.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        for i in 0..200 {
            observe(&mut history, i as f64 * 0.1, 0.0);
            if let Ok(Decision::Move(p)) = pd.act(&history, &ctx) {
                assert!(p.roll_deg <= 30.0 + 1e-9);
            }
        }
    }
}
