//! Bounds a learned controller puts on a liquid pour's executed tilt. Trained on cup A
//! only, the skill policy climbs onto the flow's onset at 10 deg/s or more and the QPM has
//! never seen a gush: from a bottle's neck or a wide bowl's rim one degree past the onset
//! pours 30 g/s, and a 10 g pour of soy sauce from bottle F ended at 13.4 g, its stop taken
//! with 5.8 g still to land. `liquid_tilt.json` beside the weights says how BC and QuaMa
//! bound the tilt; its absence leaves the tilt to the models:
//!
//! - only liquids thinner than `thinner_than_mpa_s`: a viscous one needs tilt well past the
//!   onset before it flows, levels for seconds after, and a slow climb spends its budget;
//! - in the flow: the tilt does not climb while the present flow (at least
//!   `gush_above_g_per_s`, when given) would pour what is left within `hold_within_s`,
//!   and falls by `back.rate_deg_per_s` while it would within `back.within_s`;
//! - optionally, the `approach`: the tilt climbs no faster than its `rate_deg_per_s`
//!   from `near_onset_deg` under the estimated onset until the first drops land. The
//!   shipped file has none: it cost the tuning trials' zero-shot table more than it won
//!   (`models/weights/README.md`).

use std::path::Path;

use quama_models::policy::POSE_DIM;
use serde::{Deserialize, Serialize};

use super::learned::{in_pour_frame, load_json_beside, FLOW_SEEN_G};
use super::{ControlError, PourContext, PourHistory};
use crate::language::profile::MaterialKind;

/// The bounds' file in a weights folder.
pub const LIQUID_TILT_FILE: &str = "liquid_tilt.json";

/// Periods the present flow is measured over.
const FLOW_TICKS: usize = 2;

/// The bounds on a liquid's tilt (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiquidTilt {
    /// The bounds are for liquids thinner than this, mPa s.
    pub thinner_than_mpa_s: f64,
    /// The slow approach to the onset before the first drops (none: as the models have it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<TiltApproach>,
    /// The flow bounds apply only while the present flow is at least this, g/s (none: any
    /// flow).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gush_above_g_per_s: Option<f64>,
    /// No climb while the present flow would pour the rest within this, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_within_s: Option<f64>,
    /// The fall near the end of the flow (none: no fall but the models').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub back: Option<TiltBack>,
}

/// The tilt climbs no faster than `rate_deg_per_s` from `near_onset_deg` under the
/// estimated onset until the first drops land.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltApproach {
    pub near_onset_deg: f64,
    pub rate_deg_per_s: f64,
}

/// The tilt falls by `rate_deg_per_s` while the present flow would pour the rest within
/// `within_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltBack {
    pub within_s: f64,
    pub rate_deg_per_s: f64,
}

impl LiquidTilt {
    /// `liquid_tilt.json` in `dir`, or none. A file that does not parse, or holds a value
    /// out of range, is an error naming the file (and the line and column).
    pub fn load_beside(dir: &Path) -> Result<Option<Self>, ControlError> {
        let fields = "fields: thinner_than_mpa_s, and optionally approach {near_onset_deg, \
                      rate_deg_per_s}, gush_above_g_per_s, hold_within_s, back {within_s, \
                      rate_deg_per_s}; delete the file for no bounds";
        Ok(load_json_beside(dir, LIQUID_TILT_FILE, fields, Self::validate)?.map(|(t, _)| t))
    }

    fn validate(&self) -> Result<(), &'static str> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.thinner_than_mpa_s.is_nan() || self.thinner_than_mpa_s < 0.0 {
            return Err("liquid_tilt.thinner_than_mpa_s must be a viscosity >= 0 mPa s");
        }
        if let Some(approach) = self.approach {
            if !(0.0..=90.0).contains(&approach.near_onset_deg) {
                return Err("liquid_tilt.approach.near_onset_deg must lie in 0..=90 deg");
            }
            if !positive(approach.rate_deg_per_s) {
                return Err("liquid_tilt.approach.rate_deg_per_s must be a rate > 0 deg/s");
            }
        }
        if self.gush_above_g_per_s.is_some_and(|f| !positive(f)) {
            return Err("liquid_tilt.gush_above_g_per_s must be a flow > 0 g/s");
        }
        if self.hold_within_s.is_some_and(|s| !positive(s)) {
            return Err("liquid_tilt.hold_within_s must be a time > 0 s");
        }
        match self.back {
            Some(back) if !(positive(back.within_s) && positive(back.rate_deg_per_s)) => {
                Err("liquid_tilt.back.within_s and rate_deg_per_s must be > 0")
            }
            _ => Ok(()),
        }
    }

    /// Bounds a pour-frame action's tilt, given the pour so far and the onset estimate.
    pub fn apply(
        &self,
        action: &mut [f32; POSE_DIM],
        onset_tilt_deg: f32,
        history: &PourHistory,
        context: &PourContext,
    ) {
        let MaterialKind::Liquid(liquid) = &context.material.kind else { return };
        if liquid.viscosity_mpa_s.value >= self.thinner_than_mpa_s {
            return;
        }
        let (Some(now), Some(last)) = (history.latest(), history.actions.last()) else { return };
        let last_roll_deg = f64::from(in_pour_frame(last, context)[3]);
        let per_tick = |rate_deg_per_s: f64| rate_deg_per_s * context.period_s;
        let high_deg = if now.quantity_g <= FLOW_SEEN_G {
            let Some(approach) = self.approach else { return };
            let near = last_roll_deg >= f64::from(onset_tilt_deg) - approach.near_onset_deg;
            near.then(|| last_roll_deg + per_tick(approach.rate_deg_per_s))
        } else {
            self.flowing_high_deg(last_roll_deg, history, context)
        };
        if let Some(high_deg) = high_deg {
            action[3] = action[3].min(high_deg as f32);
        }
    }

    /// The highest tilt while the liquid flows, deg, if bounded.
    fn flowing_high_deg(
        &self,
        last_roll_deg: f64,
        history: &PourHistory,
        context: &PourContext,
    ) -> Option<f64> {
        let now = history.latest()?;
        let least_g_per_s = self.gush_above_g_per_s.unwrap_or(f64::MIN_POSITIVE);
        let flow_g_per_s = history.flow_g_per_s(FLOW_TICKS).filter(|f| *f >= least_g_per_s)?;
        let rest_s = (context.target_g - now.quantity_g) / flow_g_per_s;
        if let Some(back) = self.back.filter(|back| rest_s < back.within_s) {
            return Some(last_roll_deg - back.rate_deg_per_s * context.period_s);
        }
        self.hold_within_s.filter(|within_s| rest_s < *within_s).map(|_| last_roll_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tilt() -> LiquidTilt {
        LiquidTilt {
            thinner_than_mpa_s: 100.0,
            approach: Some(TiltApproach { near_onset_deg: 3.0, rate_deg_per_s: 2.0 }),
            gush_above_g_per_s: Some(4.0),
            hold_within_s: Some(3.0),
            back: Some(TiltBack { within_s: 1.5, rate_deg_per_s: 5.0 }),
        }
    }

    /// How far the bounded action turns from the last commanded tilt (45 deg) when the
    /// models ask for `by_deg`, after `quantities` (g, one a tick) of a 20 g pour.
    fn turn(tilt: &LiquidTilt, material: &str, quantities: &[f64], onset: f32, by: f32) -> f32 {
        let context = crate::run::control::test_context(material);
        let h = crate::run::control::test_history(quantities, 45.0);
        let mut action = in_pour_frame(h.last_action().unwrap(), &context);
        let before = action[3];
        action[3] += by;
        tilt.apply(&mut action, onset, &h, &context);
        action[3] - before
    }

    #[test]
    fn a_thin_liquid_creeps_onto_its_onset_and_a_viscous_one_does_not() {
        let dry = [0.0; 3];
        // 2 deg/s is 0.2 deg a tick, from 3 deg under the onset on.
        assert!((turn(&tilt(), "water", &dry, 46.0, 5.0) - 0.2).abs() < 1e-4);
        assert_eq!(turn(&tilt(), "water", &dry, 50.0, 5.0), 5.0);
        // Honey (19 000 mPa s) climbs as the models ask; falling is never bounded here.
        assert_eq!(turn(&tilt(), "honey", &dry, 46.0, 5.0), 5.0);
        assert_eq!(turn(&tilt(), "water", &dry, 46.0, -5.0), -5.0);
        let no_approach = LiquidTilt { approach: None, ..tilt() };
        assert_eq!(turn(&no_approach, "water", &dry, 46.0, 5.0), 5.0);
    }

    #[test]
    fn in_a_gush_the_tilt_holds_then_falls() {
        let flowing = |g_per_tick: f64| [4.0, 4.0 + g_per_tick, 4.0 + 2.0 * g_per_tick];
        // 2 g/s with 14 g to go: 7 s of flow, left alone; with 1 g to go, no gush either.
        assert_eq!(turn(&tilt(), "water", &flowing(0.2), 40.0, 1.0), 1.0);
        assert_eq!(turn(&tilt(), "water", &[18.6, 18.8, 19.0], 40.0, 1.0), 1.0);
        // 6 g/s: 2.3 s, held; 20 g/s: 0.6 s, falling at 5 deg/s.
        assert_eq!(turn(&tilt(), "water", &flowing(0.6), 40.0, 1.0), 0.0);
        assert!((turn(&tilt(), "water", &flowing(2.0), 40.0, 1.0) + 0.5).abs() < 1e-4);
        // A fall the models ask for stands, and honey is left alone.
        assert_eq!(turn(&tilt(), "water", &flowing(0.6), 40.0, -2.0), -2.0);
        assert_eq!(turn(&tilt(), "honey", &flowing(0.6), 40.0, 1.0), 1.0);
        let hold_only = LiquidTilt { back: None, ..tilt() };
        assert_eq!(turn(&hold_only, "water", &flowing(2.0), 40.0, 1.0), 0.0);
    }

    #[test]
    fn a_file_out_of_range_or_misspelt_is_an_error_naming_it() {
        let load = |text: &str| {
            let dir = tempfile::tempdir().unwrap();
            std::fs::write(dir.path().join(LIQUID_TILT_FILE), text).unwrap();
            LiquidTilt::load_beside(dir.path())
        };
        assert_eq!(LiquidTilt::load_beside(tempfile::tempdir().unwrap().path()).unwrap(), None);
        let good = serde_json::to_string(&tilt()).unwrap();
        assert_eq!(load(&good).unwrap(), Some(tilt()));
        let cases = [
            (good.replace("\"near_onset_deg\":3.0", "\"near_onset_deg\":-1"), "near_onset_deg"),
            (good.replace(",\"rate_deg_per_s\":5.0", ""), "missing field `rate_deg_per_s`"),
            (good.replace("\"near_onset_deg\":3.0,", ""), "missing field `near_onset_deg`"),
            (good.replace("\"gush_above_g_per_s\":4.0", "\"gush_above_g_per_s\":0"), "gush_above"),
            (good.replace("hold_within_s", "hold_for_s"), "hold_within_s"),
        ];
        for (text, expected) in cases {
            let e = load(&text).unwrap_err().to_string();
            assert!(e.contains(LIQUID_TILT_FILE) && e.contains(expected), "{text}: {e}");
        }
    }
}
