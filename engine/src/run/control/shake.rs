//! The vertical shake a learned controller adds to a granular pour. A tilt alone meters a
//! pile one avalanche at a time (3 to 14 g from container A in the simulator), while a
//! shake makes it creep out as a trickle. The skill policy's per-tick samples do not
//! reproduce a 2.5 Hz shake, so a policy is trained on shaken demonstrations held at the
//! pour's height (`quama-dose train --hold-granule-z`) and the controller that runs it, BC
//! or QuaMa, adds the shake back to the action it executes: `granule_shake.json` beside
//! the weights says how, and its absence means no shake (the policy's motion alone). The
//! models see the pour without the shake ([`without_shake`]), as they learned it. The
//! same file bounds the executed tilt where the policy's draws pour worst: slowed near the
//! target, falling slowly from the first grains, held while an avalanche runs, and never
//! climbing faster than a cap; and it says how a stalled pour climbs again
//! ([`GranuleRestart`]).

use std::borrow::Cow;
use std::path::Path;

use quama_models::policy::POSE_DIM;
use serde::{Deserialize, Serialize};

use super::learned::{in_pour_frame, load_json_beside, FLOW_SEEN_G};
use super::onset::avalanche_g;
use super::{ControlError, PourContext, PourHistory};

/// The shake's file in a weights folder, when the granule policies there want one.
pub const GRANULE_SHAKE_FILE: &str = "granule_shake.json";

/// The demonstrator's vertical shake for granules (`TeleopSettings`' `Shake`): `idle_mm`
/// while nothing flows, easing to `flowing_mm` at `full_flow_g_per_s`, at `hz`; with less
/// than `slow_below_g` to go the roll climbs no faster than `slow_rate_deg_per_s` and falls
/// no faster than `slow_back_rate_deg_per_s`; before that, from the first grains, it falls
/// no faster than `pour_back_rate_deg_per_s` and does not climb while the flow is at least
/// `hold_above_g_per_s`, when given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GranuleShake {
    pub idle_mm: f64,
    pub flowing_mm: f64,
    pub hz: f64,
    pub full_flow_g_per_s: f64,
    pub slow_below_g: f64,
    pub slow_rate_deg_per_s: f64,
    /// How fast the tilt may fall meanwhile (the stop rights the container regardless).
    pub slow_back_rate_deg_per_s: f64,
    /// After the first grains, with `slow_below_g` or more to go, the tilt falls no faster
    /// than this, deg/s (none: as the policy has it). The policy's draws dip by degrees
    /// tick to tick; a dip stops the trickle, and the pile then needs more tilt than
    /// before to start again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_back_rate_deg_per_s: Option<f64>,
    /// Meanwhile the tilt does not climb while the flow over the last two periods is at
    /// least this, g/s (none: as the policy has it): an avalanche is running, and the
    /// policy, seeing the first grams, tips further by degrees in a tick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_above_g_per_s: Option<f64>,
    /// How a stalled pour climbs again (none: it waits on the policy, which after an
    /// avalanche often holds the tilt the pile has just fallen back from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<GranuleRestart>,
    /// The executed tilt never climbs faster than this, deg/s (none: as the policy has
    /// it). The demonstrator's fastest climb is 30 deg/s, but the policy's draws now and
    /// then jump by 25 degrees in a tick, through the onset or on from the first grains,
    /// and a quiet pile tipped that far lets tens of grams go at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_climb_deg_per_s: Option<f64>,
    /// The slow climb also begins with less than this many of the container's avalanches
    /// to go ([`avalanche_g`]), when that is more than `slow_below_g` (none: `slow_below_g`
    /// alone). `slow_below_g` is about one avalanche from container A; a wide container's
    /// is twice that, and a fast climb lets it go whole.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slow_below_avalanches: Option<f64>,
}

/// A stalled granular pour climbs fast to `ease_deg` under the estimated onset, then at
/// `rate_deg_per_s`, slow enough for the shaken pile to creep out rather than let go at
/// once, on past the onset if nothing comes ([`super::learned::restart_if_stalled`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GranuleRestart {
    pub ease_deg: f64,
    pub rate_deg_per_s: f64,
    /// A trickle too slow to finish within the budget also creeps on at `rate_deg_per_s`
    /// from the tilt it is at (false: only stillness restarts a granular pour).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub when_too_slow: bool,
    /// "Too slow" judges the flow against a budget this much shorter, s (0: the whole
    /// budget): a creep that begins only once the trickle cannot finish in time ends short.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub too_slow_margin_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl GranuleShake {
    /// `granule_shake.json` in `dir`, or none. A file that does not parse, or holds a value
    /// out of range, is an error naming the file (and the line and column).
    pub fn load_beside(dir: &Path) -> Result<Option<Self>, ControlError> {
        let fields = "fields: idle_mm, flowing_mm, hz, full_flow_g_per_s, slow_below_g, \
                      slow_rate_deg_per_s, slow_back_rate_deg_per_s, and optionally \
                      pour_back_rate_deg_per_s, hold_above_g_per_s, restart {ease_deg, \
                      rate_deg_per_s, when_too_slow, too_slow_margin_s}, max_climb_deg_per_s, \
                      slow_below_avalanches; delete the file for no shake";
        Ok(load_json_beside(dir, GRANULE_SHAKE_FILE, fields, Self::validate)?.map(|(s, _)| s))
    }

    fn validate(&self) -> Result<(), &'static str> {
        let mm = 0.0..=20.0;
        if !(mm.contains(&self.idle_mm) && mm.contains(&self.flowing_mm)) {
            return Err("granule_shake.idle_mm and flowing_mm must lie in 0..=20 mm");
        }
        if !(self.hz > 0.0 && self.hz <= 5.0) {
            return Err("granule_shake.hz must lie in (0, 5] (at most half the 10 Hz loop)");
        }
        if !(self.full_flow_g_per_s.is_finite() && self.full_flow_g_per_s > 0.0) {
            return Err("granule_shake.full_flow_g_per_s must be a flow > 0 g/s");
        }
        if !(self.slow_below_g.is_finite() && self.slow_below_g >= 0.0) {
            return Err("granule_shake.slow_below_g must be a number of grams >= 0");
        }
        if !(self.slow_rate_deg_per_s.is_finite() && self.slow_rate_deg_per_s > 0.0) {
            return Err("granule_shake.slow_rate_deg_per_s must be a rate > 0 deg/s");
        }
        if !(self.slow_back_rate_deg_per_s.is_finite() && self.slow_back_rate_deg_per_s >= 0.0) {
            return Err("granule_shake.slow_back_rate_deg_per_s must be a rate >= 0 deg/s");
        }
        if self.pour_back_rate_deg_per_s.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
            return Err("granule_shake.pour_back_rate_deg_per_s must be a rate > 0 deg/s");
        }
        if self.hold_above_g_per_s.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
            return Err("granule_shake.hold_above_g_per_s must be a flow > 0 g/s");
        }
        if self.max_climb_deg_per_s.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
            return Err("granule_shake.max_climb_deg_per_s must be a rate > 0 deg/s");
        }
        if self.slow_below_avalanches.is_some_and(|n| !(n.is_finite() && n >= 0.0)) {
            return Err("granule_shake.slow_below_avalanches must be a number >= 0");
        }
        if let Some(r) = self.restart {
            if !((0.0..=30.0).contains(&r.ease_deg)) {
                return Err("granule_shake.restart.ease_deg must lie in 0..=30 deg");
            }
            if !(r.rate_deg_per_s.is_finite() && r.rate_deg_per_s > 0.0) {
                return Err("granule_shake.restart.rate_deg_per_s must be a rate > 0 deg/s");
            }
            if !((0.0..=60.0).contains(&r.too_slow_margin_s)) {
                return Err("granule_shake.restart.too_slow_margin_s must lie in 0..=60 s");
            }
        }
        Ok(())
    }
}

/// Where a granular pour's shake stands: its amplitude follows the flow with the hand's
/// lag, its phase advances one period a tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShakeState {
    amplitude_mm: f64,
    phase_rad: f64,
    /// Grams to go under which the climb is slow, set at the pour's first tick.
    slow_below_g: Option<f64>,
}

/// The history to show the models: the pour [`without_shake`] when it is being shaken, else
/// as it is.
pub fn as_the_models_learned<'a>(
    shake: Option<&GranuleShake>,
    history: &'a PourHistory,
    context: &PourContext,
) -> Cow<'a, PourHistory> {
    match shake {
        Some(_) => Cow::Owned(without_shake(history, context)),
        None => Cow::Borrowed(history),
    }
}

/// The pour as the models knew it: the demonstrations they learned from held z at the
/// pour's start, so the shake the controller adds is taken out of the poses and commands
/// they see.
pub fn without_shake(history: &PourHistory, context: &PourContext) -> PourHistory {
    let z_mm = context.start_pose.z_mm;
    let mut h = history.clone();
    h.observations.iter_mut().for_each(|o| o.pose.z_mm = z_mm);
    h.actions.iter_mut().for_each(|a| a.z_mm = z_mm);
    h
}

/// The hand's lag on the shake's amplitude (the demonstrator's `hand_lag_s`).
const SHAKE_LAG_S: f64 = 0.15;
/// How far below the estimated onset the slow climb begins before any grain is seen, deg.
const SHAKE_NEAR_ONSET_DEG: f32 = 3.0;

impl GranuleShake {
    /// Grams to go under which the climb is slow, for this pour's container and fill.
    pub fn slow_below_g(&self, context: &PourContext) -> f64 {
        let avalanche = self.slow_below_avalanches.and_then(|n| {
            avalanche_g(&context.material, &context.container, context.fill_g).map(|g| n * g)
        });
        avalanche.map_or(self.slow_below_g, |g| g.max(self.slow_below_g))
    }

    /// The bounds on this tick's roll in the pour frame, deg, given the last commanded one.
    fn tilt_bounds_deg(
        &self,
        last_roll_deg: f32,
        onset_tilt_deg: f32,
        quantity_g: f64,
        flow_g_per_s: f64,
        slow_below_g: f64,
        context: &PourContext,
    ) -> (f32, f32) {
        let per_tick = |rate_deg_per_s: f64| (rate_deg_per_s * context.period_s) as f32;
        let climb_cap = self.max_climb_deg_per_s.map_or(f32::MAX, |r| last_roll_deg + per_tick(r));
        let seen = quantity_g > FLOW_SEEN_G;
        let slow = context.target_g - quantity_g < slow_below_g;
        let near_onset = last_roll_deg >= onset_tilt_deg - SHAKE_NEAR_ONSET_DEG;
        if slow && (seen || near_onset) {
            // Neither way fast: the policy's per-tick draws dip by degrees, and dips that
            // the slow climb must win back leave the pour short on its budget.
            return (
                last_roll_deg - per_tick(self.slow_back_rate_deg_per_s),
                (last_roll_deg + per_tick(self.slow_rate_deg_per_s)).min(climb_cap),
            );
        }
        if !seen {
            // Below the onset, before any grain, the climb is the approach's; near the
            // target it runs free only up to where the slow climb begins, never past it in
            // one jump.
            let high = if slow {
                (onset_tilt_deg - SHAKE_NEAR_ONSET_DEG)
                    .max(last_roll_deg + per_tick(self.slow_rate_deg_per_s))
            } else {
                f32::MAX
            };
            return (f32::MIN, high.min(climb_cap));
        }
        let low = self.pour_back_rate_deg_per_s.map_or(f32::MIN, |r| last_roll_deg - per_tick(r));
        // While an avalanche runs, tipping further only adds to it.
        let hold = self.hold_above_g_per_s.is_some_and(|g_per_s| flow_g_per_s >= g_per_s);
        (low, if hold { last_roll_deg } else { climb_cap })
    }
}

impl ShakeState {
    /// Adds the shake to a pour-frame action and bounds its tilt: slowed both ways near
    /// the target, and from the first grains as the file asks ([`GranuleShake`]).
    pub fn apply(
        &mut self,
        shake: &GranuleShake,
        action: &mut [f32; POSE_DIM],
        onset_tilt_deg: f32,
        history: &PourHistory,
        context: &PourContext,
    ) {
        let (Some(now), Some(flow_g_per_s)) = (history.latest(), history.flow_g_per_s(2)) else {
            return;
        };
        let slow_below_g = *self.slow_below_g.get_or_insert_with(|| shake.slow_below_g(context));
        if let Some(last) = history.actions.last() {
            let last_roll = in_pour_frame(last, context)[3];
            let (low, high) = shake.tilt_bounds_deg(
                last_roll,
                onset_tilt_deg,
                now.quantity_g,
                flow_g_per_s,
                slow_below_g,
                context,
            );
            action[3] = action[3].clamp(low, high);
        }
        let f = (flow_g_per_s.max(0.0) / shake.full_flow_g_per_s).clamp(0.0, 1.0);
        let target_mm = shake.idle_mm + (shake.flowing_mm - shake.idle_mm) * f;
        let k = 1.0 - (-context.period_s / SHAKE_LAG_S).exp();
        self.amplitude_mm += (target_mm - self.amplitude_mm) * k;
        self.phase_rad += std::f64::consts::TAU * shake.hz * context.period_s;
        action[2] += (self.amplitude_mm * self.phase_rad.sin()) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Loaded = Result<Option<GranuleShake>, ControlError>;

    /// The range of the commanded z over a 20 g coix pour from container A, mm, and the
    /// controller's provenance.
    async fn coix_pour_z_range_mm(
        controller: &mut dyn crate::run::control::Controller,
    ) -> (f64, serde_json::Value) {
        use crate::run::eval::{run_trial, Trial};
        use crate::run::executor::{ExecutorConfig, Phase, TickRecord};
        let library = crate::ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: "coix".into(),
            container: "A".into(),
            target_g: 20.0,
            fill_fraction: 0.6,
            seed: 3,
            time_limit_s: 15.0,
        };
        let mut z_mm = Vec::new();
        let mut keep = |t: &TickRecord| {
            if let (Phase::Pour, Some(a)) = (t.phase, t.action) {
                z_mm.push(a.z_mm)
            }
        };
        let config = ExecutorConfig::default();
        run_trial(&library, &trial, &Default::default(), config, controller, &mut keep)
            .await
            .unwrap();
        let range = z_mm.iter().copied().fold(f64::MIN, f64::max)
            - z_mm.iter().copied().fold(f64::MAX, f64::min);
        (range, controller.provenance().parameters)
    }

    #[tokio::test]
    async fn bc_and_quama_shake_a_granular_pour_only_when_the_weights_ask_for_it() {
        use crate::run::control::bc::BcController;
        use crate::run::control::learned::{default_weights_dir, PolicyVariant};
        use crate::run::control::quama::QuamaController;
        let shaken = tempfile::tempdir().unwrap();
        for entry in std::fs::read_dir(default_weights_dir()).unwrap() {
            let path = entry.unwrap().path();
            if path.is_file() {
                std::fs::copy(&path, shaken.path().join(path.file_name().unwrap())).unwrap();
            }
        }
        let text = serde_json::to_string(&shake()).unwrap();
        std::fs::write(shaken.path().join(GRANULE_SHAKE_FILE), text).unwrap();
        for dir in [shaken.path().to_path_buf(), default_weights_dir()] {
            let asks = dir.join(GRANULE_SHAKE_FILE).exists();
            let mut bc = BcController::load(&dir, PolicyVariant::Weighted, 3).unwrap();
            let mut quama = QuamaController::load(&dir, 3).unwrap();
            for controller in [&mut bc as &mut dyn crate::run::control::Controller, &mut quama] {
                let (range_mm, parameters) = coix_pour_z_range_mm(controller).await;
                let name = controller.name().to_string();
                assert_eq!(parameters["granule_shake"].is_null(), !asks, "{name}");
                if asks {
                    assert!(range_mm > 4.0, "{name}: z moved {range_mm} mm");
                } else {
                    assert!(range_mm < 1.0, "{name}: z moved {range_mm} mm unshaken");
                }
            }
        }
    }

    fn shake_in(text: &str) -> (tempfile::TempDir, Loaded) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(GRANULE_SHAKE_FILE), text).unwrap();
        let loaded = GranuleShake::load_beside(dir.path());
        (dir, loaded)
    }

    fn shake() -> GranuleShake {
        GranuleShake {
            idle_mm: 6.0,
            flowing_mm: 1.0,
            hz: 2.5,
            full_flow_g_per_s: 4.0,
            slow_below_g: 12.0,
            slow_rate_deg_per_s: 0.6,
            slow_back_rate_deg_per_s: 0.3,
            pour_back_rate_deg_per_s: None,
            hold_above_g_per_s: None,
            restart: None,
            max_climb_deg_per_s: None,
            slow_below_avalanches: None,
        }
    }

    fn restart(ease_deg: f64, rate_deg_per_s: f64) -> GranuleRestart {
        GranuleRestart { ease_deg, rate_deg_per_s, when_too_slow: false, too_slow_margin_s: 0.0 }
    }

    #[test]
    fn a_granule_shake_moves_z_and_slows_the_tilt_only_near_the_target() {
        let coix = crate::run::control::test_context("coix");
        let turn = |h: &PourHistory, state: &mut ShakeState, by_deg: f32| {
            let mut action = in_pour_frame(h.last_action().unwrap(), &coix);
            let before = action;
            action[3] += by_deg;
            state.apply(&shake(), &mut action, 40.0, h, &coix);
            (action[2] - before[2], action[3] - before[3])
        };
        // Nothing poured, well below the onset: the approach climbs freely, shaken.
        let (mut state, mut largest_mm) = (ShakeState::default(), 0f32);
        let approach = crate::run::control::test_history(&[0.0; 5], 20.0);
        for _ in 0..8 {
            let (dz_mm, droll_deg) = turn(&approach, &mut state, 5.0);
            assert_eq!(droll_deg, 5.0);
            largest_mm = largest_mm.max(dz_mm.abs());
        }
        assert!(largest_mm > 1.0 && largest_mm <= 6.0 + 1e-4, "{largest_mm} mm");
        // 10 g poured of 20 and still: under 12 g to go, the tilt climbs 0.06 deg a tick
        // and falls 0.03 at most. With 15 g to go it is free.
        let near = crate::run::control::test_history(&[10.0; 5], 45.0);
        let (_, up_deg) = turn(&near, &mut ShakeState::default(), 5.0);
        assert!((up_deg - 0.06).abs() < 1e-4, "{up_deg}");
        let (_, down_deg) = turn(&near, &mut ShakeState::default(), -5.0);
        assert!((down_deg + 0.03).abs() < 1e-4, "{down_deg}");
        let far = crate::run::control::test_history(&[5.0; 5], 45.0);
        assert_eq!(turn(&far, &mut ShakeState::default(), 5.0).1, 5.0);
        assert_eq!(turn(&far, &mut ShakeState::default(), -5.0).1, -5.0);
    }

    #[test]
    fn the_tilt_never_jumps_past_the_slow_climb_nor_climbs_faster_than_its_cap() {
        let coix = crate::run::control::test_context("coix");
        let turn = |shake: &GranuleShake, target_g: f64, quantities: &[f64], by_deg: f32| {
            let context = PourContext { target_g, ..coix.clone() };
            let h = crate::run::control::test_history(quantities, 20.0);
            let mut action = in_pour_frame(h.last_action().unwrap(), &context);
            let before = action[3];
            action[3] += by_deg;
            ShakeState::default().apply(shake, &mut action, 40.0, &h, &context);
            action[3] - before
        };
        // 10 g to go from 20 deg, the onset at 40, nothing seen: a 30 deg jump stops where
        // the slow climb begins, 3 deg under the onset. With 20 g to go it stands.
        assert!((turn(&shake(), 10.0, &[0.0; 5], 30.0) - 17.0).abs() < 1e-4);
        assert_eq!(turn(&shake(), 20.0, &[0.0; 5], 30.0), 30.0);
        // Capped at 20 deg/s: 2 deg a tick before the first grains and after them, and a
        // fall stands.
        let capped = GranuleShake { max_climb_deg_per_s: Some(20.0), ..shake() };
        assert!((turn(&capped, 20.0, &[0.0; 5], 30.0) - 2.0).abs() < 1e-4);
        assert!((turn(&capped, 30.0, &[4.0, 4.5, 5.0], 30.0) - 2.0).abs() < 1e-4);
        assert_eq!(turn(&capped, 30.0, &[4.0, 4.5, 5.0], -5.0), -5.0);
        assert_eq!(turn(&capped, 30.0, &[4.0, 4.5, 5.0], 1.0), 1.0);
    }

    #[test]
    fn the_slow_climb_begins_sooner_from_a_container_that_lets_larger_avalanches_go() {
        let in_a = crate::run::control::test_context("coix");
        let library = crate::ProfileLibrary::builtin().unwrap();
        let in_e =
            PourContext { container: library.container("E").unwrap().clone(), ..in_a.clone() };
        let by_avalanche = GranuleShake { slow_below_avalanches: Some(1.5), ..shake() };
        let (zone_a, zone_e) = (by_avalanche.slow_below_g(&in_a), by_avalanche.slow_below_g(&in_e));
        assert!(12.0 < zone_a && zone_a < 22.0 && zone_e > zone_a + 4.0, "{zone_a} {zone_e}");
        // Without the field the zone is slow_below_g, whatever the container.
        assert_eq!(shake().slow_below_g(&in_e), 12.0);
        let turn = |shake: &GranuleShake, context: &PourContext, target_g: f64| {
            let context = PourContext { target_g, ..context.clone() };
            let h = crate::run::control::test_history(&[0.0; 5], 38.0);
            let mut action = in_pour_frame(h.last_action().unwrap(), &context);
            let before = action[3];
            action[3] += 5.0;
            ShakeState::default().apply(shake, &mut action, 40.0, &h, &context);
            action[3] - before
        };
        // Near the onset, nothing poured, a zone's width above the target from A: from
        // the bowl the climb is slow (0.06 deg a tick), from the cup it is free.
        let target_g = zone_a + 1.0;
        assert!((turn(&by_avalanche, &in_e, target_g) - 0.06).abs() < 1e-4);
        assert_eq!(turn(&by_avalanche, &in_a, target_g), 5.0);
        assert_eq!(turn(&shake(), &in_e, target_g), 5.0);
    }

    #[test]
    fn from_the_first_grains_the_tilt_falls_slowly_and_holds_in_an_avalanche_when_asked() {
        let coix = crate::run::control::test_context("coix");
        let capped = GranuleShake { pour_back_rate_deg_per_s: Some(3.0), ..shake() };
        let turn = |shake: &GranuleShake, quantities: &[f64], by_deg: f32| {
            let h = crate::run::control::test_history(quantities, 45.0);
            let mut action = in_pour_frame(h.last_action().unwrap(), &coix);
            let before = action[3];
            action[3] += by_deg;
            ShakeState::default().apply(shake, &mut action, 40.0, &h, &coix);
            action[3] - before
        };
        // 5 g poured of 20: a dip of 5 deg becomes 0.3 deg (3 deg/s), a climb stays.
        let flowing = [4.0, 4.5, 5.0];
        assert!((turn(&capped, &flowing, -5.0) + 0.3).abs() < 1e-4);
        assert_eq!(turn(&capped, &flowing, 5.0), 5.0);
        // Without the field, or before any grain, the policy's fall stands.
        assert_eq!(turn(&shake(), &flowing, -5.0), -5.0);
        assert_eq!(turn(&capped, &[0.0; 3], -5.0), -5.0);
        // With a hold at 10 g/s the tilt climbs at 2.5 g/s, not at 20 g/s (an avalanche),
        // and may still fall slowly then.
        let holding = GranuleShake { hold_above_g_per_s: Some(10.0), ..capped };
        assert_eq!(turn(&holding, &flowing, 5.0), 5.0);
        let avalanche = [1.0, 3.0, 5.0];
        assert_eq!(turn(&holding, &avalanche, 5.0), 0.0);
        assert!((turn(&holding, &avalanche, -5.0) + 0.3).abs() < 1e-4);
        assert_eq!(turn(&capped, &avalanche, 5.0), 5.0);
    }

    #[test]
    fn the_models_see_a_shaken_pour_at_its_starting_height() {
        let coix = crate::run::control::test_context("coix");
        let mut h = crate::run::control::test_history(&[0.0, 0.5, 1.0], 45.0);
        h.observations[1].pose.z_mm += 4.0;
        h.actions[2].z_mm -= 6.0;
        let seen = without_shake(&h, &coix);
        assert!(seen.observations.iter().all(|o| o.pose.z_mm == coix.start_pose.z_mm));
        assert!(seen.actions.iter().all(|a| a.z_mm == coix.start_pose.z_mm));
        assert_eq!(seen.latest().unwrap().quantity_g, 1.0);
    }

    #[test]
    fn a_shake_file_out_of_range_or_misspelt_is_an_error_naming_it() {
        let capped = GranuleShake {
            max_climb_deg_per_s: Some(20.0),
            slow_below_avalanches: Some(2.0),
            ..shake()
        };
        let too_slow =
            GranuleRestart { when_too_slow: true, too_slow_margin_s: 2.0, ..restart(3.0, 1.0) };
        let late = GranuleRestart { too_slow_margin_s: -1.0, ..too_slow };
        let restarts = GranuleShake { restart: Some(too_slow), ..shake() };
        for good in [
            shake(),
            GranuleShake { restart: Some(restart(3.0, 1.0)), ..shake() },
            capped,
            restarts,
        ] {
            let ok = serde_json::to_string(&good).unwrap();
            assert_eq!(shake_in(&ok).1.unwrap(), Some(good));
        }
        for (bad, field) in [
            (GranuleShake { hz: 8.0, ..shake() }, "hz"),
            (GranuleShake { idle_mm: 40.0, ..shake() }, "idle_mm"),
            (GranuleShake { slow_rate_deg_per_s: 0.0, ..shake() }, "slow_rate_deg_per_s"),
            (GranuleShake { pour_back_rate_deg_per_s: Some(-1.0), ..shake() }, "pour_back_rate"),
            (GranuleShake { hold_above_g_per_s: Some(0.0), ..shake() }, "hold_above_g_per_s"),
            (GranuleShake { restart: Some(restart(40.0, 0.5)), ..shake() }, "restart.ease_deg"),
            (GranuleShake { restart: Some(restart(3.0, 0.0)), ..shake() }, "restart.rate"),
            (GranuleShake { max_climb_deg_per_s: Some(0.0), ..shake() }, "max_climb_deg_per_s"),
            (GranuleShake { slow_below_avalanches: Some(-1.0), ..shake() }, "slow_below_aval"),
            (GranuleShake { restart: Some(late), ..shake() }, "restart.too_slow_margin_s"),
        ] {
            let e = shake_in(&serde_json::to_string(&bad).unwrap()).1.unwrap_err().to_string();
            assert!(e.contains(&format!("granule_shake.{field}")), "{e}");
        }
        let (dir, loaded) = shake_in("{\n  \"idle\": 6\n}\n");
        let e = loaded.unwrap_err().to_string();
        let file = dir.path().join(GRANULE_SHAKE_FILE);
        assert!(e.contains(&format!("{}:2:", file.display())) && e.contains("idle_mm"), "{e}");
        let none = tempfile::tempdir().unwrap();
        assert!(GranuleShake::load_beside(none.path()).unwrap().is_none());
    }
}
