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
//!
//! A rate proportional to the error alone would never reach the flow onset on a small
//! target (0.9 g of error tilts at under half a degree a second, and the onset is tens of
//! degrees away), so while the reading shows no flow the tilt rate is at least the
//! approach rate: the controller tips towards the onset at a steady pace until the balance
//! rises, and again whenever the flow has stopped short of the target. A flow counts as
//! seen when the reading rose by more than `flow_threshold_g` over the last
//! `flow_window_s` (noise and the odd drop stay below it).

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
    /// Smallest tilt rate while no flow is seen, deg/s.
    pub approach_rate_deg_per_s: f64,
    /// A rise of the reading above this over `flow_window_s` is a flow, grams.
    pub flow_threshold_g: f64,
    pub flow_window_s: f64,
}

impl Default for PdGains {
    /// Tuned by `quama-dose eval tune-pd` under the protocol's time budget (15 s up to 30 g):
    /// a grid of kp {0.25, 0.5, 1, 2} x kd {0.5, 1, 2, 4} x approach rate {5, 10} on
    /// container A with water, honey and coix at 10/20/30 g, 3 trials per cell on seed 1000
    /// (apart from the evaluation's seed 1). Of the settings that end at most one pour in ten
    /// on the budget, these gave the lowest mean of the liquid and granular MAE (5.44 g).
    /// (Slower ones, kd 2, do better on granules but run out of time on most liquid pours.)
    /// Re-run on the merged low-flow physics (drops, levelling), the search chose the same
    /// gains (mean MAE 5.75 g). Wider searches (docs/SIMULATOR.md, "How PD was tuned") found
    /// none that pours honey near the paper's liquid MAE within the budget.
    fn default() -> Self {
        PdGains {
            kp_deg_per_s_per_g: 0.5,
            kd_deg_per_g: 1.0,
            max_rate_deg_per_s: 20.0,
            approach_rate_deg_per_s: 10.0,
            flow_threshold_g: 0.05,
            flow_window_s: 0.5,
        }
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

impl PdController {
    /// Whether the reading rose by more than the flow threshold over the last flow window
    /// (or since the pour's first observation, early on).
    fn flow_seen(&self, history: &PourHistory) -> bool {
        let Some(latest) = history.latest() else { return false };
        let since_s = latest.time_s - self.gains.flow_window_s;
        let earlier = history
            .observations
            .iter()
            .rev()
            .find(|o| o.time_s <= since_s + 1e-9)
            .or(history.observations.first());
        earlier.is_some_and(|o| latest.quantity_g - o.quantity_g > self.gains.flow_threshold_g)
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
        let parameters = serde_json::to_value(self.gains).unwrap_or(serde_json::Value::Null);
        Provenance::built_in(self.name(), parameters, Vec::new())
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
        let max_rate = self.gains.max_rate_deg_per_s;
        let floor_deg_per_s = if self.flow_seen(history) {
            -max_rate
        } else {
            self.gains.approach_rate_deg_per_s.min(max_rate)
        };
        let rate_deg_per_s = (self.gains.kp_deg_per_s_per_g * error_g
            + self.gains.kd_deg_per_g * error_rate_g_per_s)
            .clamp(floor_deg_per_s, max_rate);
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
    fn a_small_error_still_tips_at_the_approach_rate_until_flow_is_seen() {
        let mut ctx = context();
        ctx.target_g = 0.9;
        let mut pd = PdController::default();
        pd.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        let mut tilt = 0.0;
        for i in 0..10 {
            observe(&mut history, i as f64 * 0.1, 0.0);
            let Ok(Decision::Move(p)) = pd.act(&history, &ctx) else { panic!() };
            tilt = p.roll_deg;
        }
        // 1 s at the approach rate; the proportional term alone would give 0.45 deg.
        let approach = PdGains::default().approach_rate_deg_per_s;
        assert!((tilt - approach).abs() < 1e-9, "tilt {tilt}");
        // The reading rises: the PD law takes over and may tilt back.
        for i in 10..14 {
            observe(&mut history, i as f64 * 0.1, 0.1 * (i - 9) as f64);
            let Ok(Decision::Move(p)) = pd.act(&history, &ctx) else { panic!() };
            assert!(p.roll_deg < tilt, "still tipping at {} deg with flow seen", p.roll_deg);
            tilt = p.roll_deg;
        }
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
