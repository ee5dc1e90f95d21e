//! A scripted demonstrator standing in for the paper's human operators: `run --controller
//! teleop`, and the source of the learned policy's training demonstrations.
//!
//! It sees only what a person at the bench sees, late: the balance display (the
//! observation's reading, with the balance's own lag) and the container's tilt (the arm's
//! reported roll), each perceived after a reaction time drawn from 0.2 to 0.4 s at every
//! tick. From the cup's shape and fill it guesses where the flow will start, with a
//! person's error. It then acts as a careful person does:
//!
//! 1. **Approach**: tilts quickly towards a few degrees short of the guessed onset, easing
//!    off as it gets there.
//! 2. **Creep**: tilts slowly on until the display starts to rise.
//! 3. **Pour**: steers the flow it reads off the display towards a rate that would finish
//!    in a couple of seconds, slowing as the target nears (and hurrying when the budget
//!    runs short).
//! 4. **Back off**: once the display, plus the flow it expects still to land, reaches the
//!    target, it tips back below the onset and watches the display settle; if it is still
//!    clearly short and time is left, it creeps in again, else it stops. Its guess of what
//!    is still in flight is drawn per pour, so it stops imperfectly.
//!
//! For granules it wobbles the container in pitch and yaw (small, a few hertz) while it
//! creeps and pours, harder while nothing flows and softer while the flow is strong:
//! agitation meters the avalanches a tilt alone would let go all at once. The wobble
//! barely does: at 10 commands a second the arm's angular limits leave it under 0.06 g of
//! agitation, about the threshold below which the simulated pile does not stir. With
//! [`GranuleAgitation::Shake`] the person shakes the container up and down instead (4 to 6
//! mm at 2.5 Hz: about 0.15 g, a trickle of 0.5 to 1 g/s from a resting pile) and, with
//! less than an avalanche to go, tips further no faster than the shaken pile creeps. The
//! wobble stays the default because the shipped weights learned from it.
//!
//! Every command is a whole 6D pose moving smoothly (the tilt rate is low-passed, the wobble
//! fades in and out), so a policy can imitate it. Seeded: the same seed and the same
//! observations give the same actions.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::onset::flow_onset_tilt_deg;
use super::{
    elapsed_s, ControlError, Controller, Decision, Observation, PourContext, PourHistory,
    Provenance,
};
use crate::language::profile::MaterialKind;

/// How the demonstrator pours: a careful person's reaction, pace and habits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TeleopSettings {
    /// Reaction time, drawn uniformly at every tick from this range, seconds.
    pub reaction_min_s: f64,
    pub reaction_max_s: f64,
    /// Standard deviation of the person's guess of the onset tilt, degrees.
    pub onset_guess_sd_deg: f64,
    /// The approach ends this far short of the guessed onset, degrees.
    pub approach_margin_deg: f64,
    /// Tilt rate of the approach, deg/s.
    pub approach_rate_deg_per_s: f64,
    /// Tilt rate while creeping towards the flow, deg/s.
    pub creep_rate_deg_per_s: f64,
    /// A rise of the display by more than this within `flow_window_s` is a flow, grams.
    pub flow_threshold_g: f64,
    pub flow_window_s: f64,
    /// The pour aims to finish in this long at the present flow, seconds.
    pub finish_time_s: f64,
    /// The bulk flow a careful person does not exceed, g/s.
    pub max_flow_g_per_s: f64,
    /// Tilt rate per g/s of flow error while pouring, deg/s per g/s.
    pub flow_gain_deg_per_g: f64,
    /// Largest tilt rates while pouring, deg/s: a careful person tips further slowly (the
    /// flow answers steeply and late) and tips back fast.
    pub max_pour_rate_deg_per_s: f64,
    pub max_pour_back_rate_deg_per_s: f64,
    /// Mean and spread (per pour) of the time the person expects the flow to go on landing
    /// after tipping back, seconds: the stop leads the target by that much flow.
    pub anticipation_mean_s: f64,
    pub anticipation_sd_s: f64,
    /// Tip back this far below the angle at which the flow was first seen, degrees.
    pub back_off_deg: f64,
    /// Tilt rate of the back-off, deg/s.
    pub back_off_rate_deg_per_s: f64,
    /// After backing off, the display must hold within `settle_band_g` for this long.
    pub settle_s: f64,
    pub settle_band_g: f64,
    /// Pour again only if at least this much (grams) is missing and `top_up_time_s` is left.
    pub top_up_below_g: f64,
    pub top_up_time_s: f64,
    /// Time constant of the hand's tilt rate, seconds (smooth commands).
    pub hand_lag_s: f64,
    /// Granules: the wobble's frequency (Hz) and its amplitude while nothing flows and
    /// while the flow is at its target, degrees of pitch and yaw.
    pub wobble_hz: f64,
    pub wobble_idle_deg: f64,
    pub wobble_flowing_deg: f64,
    /// Granules: how the person stirs the pile.
    pub granule_agitation: GranuleAgitation,
    /// Granules, shaking: the vertical amplitude while nothing flows and while the flow is
    /// at its target, mm (at `wobble_hz`).
    pub shake_idle_mm: f64,
    pub shake_flowing_mm: f64,
    /// Granules, shaking: while less than this is missing (grams, about one avalanche from
    /// a half-full cup A) it tips further no faster than `granule_trickle_rate_deg_per_s`,
    /// which the shaken pile's creep keeps up with, so no avalanche lets go.
    pub granule_avalanche_g: f64,
    pub granule_trickle_rate_deg_per_s: f64,
}

/// How the demonstrator stirs a granular pile while it creeps and pours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GranuleAgitation {
    /// A small circle in pitch and yaw (what the shipped weights learned from).
    #[default]
    Wobble,
    /// Up and down along z.
    Shake,
}

impl Default for TeleopSettings {
    /// A careful person: reaction 0.2 to 0.4 s (simple visual reaction times), a 5 degree
    /// guess of the onset, bulk flow at most 4 g/s (the budget rule's pace), 2.5 s to
    /// finish.
    fn default() -> Self {
        TeleopSettings {
            reaction_min_s: 0.2,
            reaction_max_s: 0.4,
            onset_guess_sd_deg: 2.0,
            approach_margin_deg: 3.0,
            approach_rate_deg_per_s: 30.0,
            creep_rate_deg_per_s: 3.0,
            flow_threshold_g: 0.05,
            flow_window_s: 0.5,
            finish_time_s: 2.5,
            max_flow_g_per_s: 4.0,
            flow_gain_deg_per_g: 0.8,
            max_pour_rate_deg_per_s: 2.0,
            max_pour_back_rate_deg_per_s: 15.0,
            anticipation_mean_s: 0.35,
            anticipation_sd_s: 0.15,
            back_off_deg: 4.0,
            back_off_rate_deg_per_s: 30.0,
            settle_s: 1.0,
            settle_band_g: 0.03,
            top_up_below_g: 0.3,
            top_up_time_s: 3.0,
            hand_lag_s: 0.15,
            wobble_hz: 2.5,
            wobble_idle_deg: 4.0,
            wobble_flowing_deg: 1.0,
            granule_agitation: GranuleAgitation::Wobble,
            // Chosen on seeds 100 to 109 at fill 0.6 (coix, container A, 10/20/30 g).
            shake_idle_mm: 6.0,
            shake_flowing_mm: 1.0,
            granule_avalanche_g: 12.0,
            granule_trickle_rate_deg_per_s: 0.6,
        }
    }
}

/// A set of people rather than one: each pour draws its demonstrator's pace (the bulk flow
/// they allow, how fast they tip further while pouring) uniformly from these ranges, so a
/// dataset shows fast flows and the stops that follow them, which the careful default's
/// 4 g/s never reaches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopPaceSpread {
    pub max_flow_g_per_s: (f64, f64),
    pub max_pour_rate_deg_per_s: (f64, f64),
}

impl TeleopPaceSpread {
    /// The default person's pace, unspread.
    pub fn none() -> Self {
        let s = TeleopSettings::default();
        TeleopPaceSpread {
            max_flow_g_per_s: (s.max_flow_g_per_s, s.max_flow_g_per_s),
            max_pour_rate_deg_per_s: (s.max_pour_rate_deg_per_s, s.max_pour_rate_deg_per_s),
        }
    }

    /// Why the ranges cannot be drawn from, if they cannot: each must be positive, finite
    /// and low to high.
    pub fn validate(&self) -> Result<(), PaceRangeError> {
        for (field, (low, high)) in [
            ("max_flow_g_per_s", self.max_flow_g_per_s),
            ("max_pour_rate_deg_per_s", self.max_pour_rate_deg_per_s),
        ] {
            if !(low.is_finite() && high.is_finite() && low > 0.0 && low <= high) {
                return Err(PaceRangeError { field, low, high });
            }
        }
        Ok(())
    }

    /// The settings of the person pouring with `seed`. The draw uses its own stream of the
    /// seed, so the demonstrator's habits (reaction, anticipation) under that seed are
    /// those of the unspread person.
    pub fn settings_for(&self, seed: u64) -> TeleopSettings {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(PACE_STREAM);
        let mut draw = |(lo, hi): (f64, f64)| if lo < hi { rng.gen_range(lo..=hi) } else { lo };
        TeleopSettings {
            max_flow_g_per_s: draw(self.max_flow_g_per_s),
            max_pour_rate_deg_per_s: draw(self.max_pour_rate_deg_per_s),
            ..TeleopSettings::default()
        }
    }
}

/// A [`TeleopPaceSpread`] range that cannot be drawn from.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{field}: {low} to {high} is not a positive low-to-high range")]
pub struct PaceRangeError {
    pub field: &'static str,
    pub low: f64,
    pub high: f64,
}

/// The ChaCha stream of a seed that draws a pour's pace (stream 0 is the demonstrator's).
const PACE_STREAM: u64 = 1;

/// The delay (s) that halves a person's creep rate towards the flow.
pub const CREEP_DELAY_S: f64 = 4.0;

/// The viscous delay a person expects per decade of viscosity above water's, seconds.
pub const VISCOUS_DELAY_PER_DECADE_S: f64 = 0.25;

/// Where the demonstrator is in its pour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeleopPhase {
    Approach,
    Creep,
    Pour,
    BackOff,
}

/// The scripted demonstrator.
#[derive(Debug, Clone)]
pub struct TeleopController {
    settings: TeleopSettings,
    seed: u64,
    rng: ChaCha8Rng,
    phase: TeleopPhase,
    /// Commanded roll and its rate (the hand), degrees and deg/s.
    roll_deg: f64,
    rate_deg_per_s: f64,
    /// The stirring's amplitude (degrees of pitch and yaw for a wobble, mm of z for a
    /// shake) and phase (radians).
    stir_amplitude: f64,
    stir_phase_rad: f64,
    /// The approach's end: the guessed onset less the margin.
    approach_to_deg: f64,
    /// How much slower than water's this person creeps towards the flow (1 for water; more
    /// for a liquid they know runs late).
    creep_slowdown: f64,
    /// How late the person expects to see a flow start: reaction plus the viscous delay, s.
    lag_s: f64,
    /// This pour's anticipation of the flow still to land, seconds.
    anticipation_s: f64,
    /// The tilt perceived when the flow was first seen (the onset as experienced).
    flow_tilt_deg: Option<f64>,
    /// Station time of the latest perceived observation (perception never goes back).
    perceived_s: f64,
    /// When the back-off began, and when the display last moved out of the settle band.
    settle_since_s: f64,
    settle_ref_g: f64,
    start_s: Option<f64>,
}

impl TeleopController {
    /// A demonstrator with the default settings, seeded.
    pub fn new(seed: u64) -> Self {
        Self::with_settings(TeleopSettings::default(), seed)
    }

    /// The default person shaking granules instead of wobbling them: the evaluation's
    /// teleop baseline, the demonstrator the shipped granule policies learned from.
    pub fn shaking(seed: u64) -> Self {
        let settings =
            TeleopSettings { granule_agitation: GranuleAgitation::Shake, ..Default::default() };
        Self::with_settings(settings, seed)
    }

    pub fn with_settings(settings: TeleopSettings, seed: u64) -> Self {
        TeleopController {
            settings,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            phase: TeleopPhase::Approach,
            roll_deg: 0.0,
            rate_deg_per_s: 0.0,
            stir_amplitude: 0.0,
            stir_phase_rad: 0.0,
            approach_to_deg: 0.0,
            creep_slowdown: 1.0,
            lag_s: 0.0,
            anticipation_s: settings.anticipation_mean_s,
            flow_tilt_deg: None,
            perceived_s: f64::NEG_INFINITY,
            settle_since_s: 0.0,
            settle_ref_g: 0.0,
            start_s: None,
        }
    }

    pub fn settings(&self) -> TeleopSettings {
        self.settings
    }

    pub fn phase(&self) -> TeleopPhase {
        self.phase
    }

    /// The guessed onset tilt from the cup's shape and fill: where a level surface of this
    /// fill reaches the lip; for granules, a pile's slope further (its static angle of
    /// repose: the pile turns with the cup until it avalanches).
    fn onset_tilt_deg(context: &PourContext) -> f64 {
        flow_onset_tilt_deg(&context.material, &context.container, context.fill_g)
    }

    /// How long after tipping back the person expects the flow to go on landing: longer for
    /// a viscous liquid, whose stream keeps running off the lip (a quarter second more per
    /// decade of viscosity above water's).
    fn anticipation_base_s(&self, context: &PourContext) -> f64 {
        self.settings.anticipation_mean_s + Self::viscous_delay_s(context)
    }

    /// The extra delay a person expects of a viscous liquid's flow (a quarter second per
    /// decade of viscosity above water's: honey about 1 s): how much longer it runs on after
    /// tipping back, and how late it answers a tilt.
    fn viscous_delay_s(context: &PourContext) -> f64 {
        match &context.material.kind {
            MaterialKind::Liquid(l) => {
                VISCOUS_DELAY_PER_DECADE_S * l.viscosity_mpa_s.value.max(1.0).log10()
            }
            MaterialKind::Granular(_) => 0.0,
        }
    }

    /// What the person perceives now: the newest observation at least a reaction time old
    /// (and never older than what was perceived before).
    fn perceive<'h>(&mut self, history: &'h PourHistory) -> Option<&'h Observation> {
        let latest = history.latest()?;
        let reaction_s =
            self.rng.gen_range(self.settings.reaction_min_s..=self.settings.reaction_max_s);
        let until_s = (latest.time_s - reaction_s).max(self.perceived_s);
        let seen = history
            .observations
            .iter()
            .rev()
            .find(|o| o.time_s <= until_s + 1e-9)
            .or(history.observations.first())?;
        self.perceived_s = seen.time_s;
        Some(seen)
    }

    /// The display's rise over the flow window up to `seen` (grams) and as a rate (g/s).
    fn perceived_flow(&self, history: &PourHistory, seen: &Observation) -> (f64, f64) {
        let since_s = seen.time_s - self.settings.flow_window_s;
        let earlier = history
            .observations
            .iter()
            .rev()
            .find(|o| o.time_s <= since_s + 1e-9)
            .or(history.observations.first());
        match earlier {
            Some(o) if seen.time_s - o.time_s > 1e-9 => {
                let rise_g = seen.quantity_g - o.quantity_g;
                (rise_g, rise_g / (seen.time_s - o.time_s))
            }
            _ => (0.0, 0.0),
        }
    }
}

impl Controller for TeleopController {
    fn name(&self) -> &str {
        "teleop"
    }

    fn provenance(&self) -> Provenance {
        let parameters = serde_json::json!({ "seed": self.seed, "settings": self.settings });
        Provenance::built_in(self.name(), parameters, Vec::new())
    }

    fn reset(&mut self, context: &PourContext) -> Result<(), ControlError> {
        let s = self.settings;
        let guess_deg =
            Self::onset_tilt_deg(context) + s.onset_guess_sd_deg * normal(&mut self.rng);
        self.approach_to_deg = (guess_deg - s.approach_margin_deg).clamp(0.0, context.max_tilt_deg);
        // Knowing the flow answers late, a person creeps slower by that delay.
        self.creep_slowdown = 1.0 + Self::viscous_delay_s(context) / CREEP_DELAY_S;
        self.lag_s = 0.5 * (s.reaction_min_s + s.reaction_max_s) + Self::viscous_delay_s(context);
        self.anticipation_s = (self.anticipation_base_s(context)
            + s.anticipation_sd_s * normal(&mut self.rng))
        .max(0.0);
        self.phase = TeleopPhase::Approach;
        self.roll_deg = context.start_pose.roll_deg;
        self.rate_deg_per_s = 0.0;
        self.stir_amplitude = 0.0;
        self.stir_phase_rad = self.rng.gen_range(0.0..std::f64::consts::TAU);
        self.flow_tilt_deg = None;
        self.perceived_s = f64::NEG_INFINITY;
        self.start_s = None;
        Ok(())
    }

    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError> {
        let Some(latest) = history.latest().copied() else {
            return Ok(Decision::Move(context.start_pose));
        };
        let s = self.settings;
        let time_left_s = context.time_budget_s - elapsed_s(&mut self.start_s, &latest);
        let Some(seen) = self.perceive(history).copied() else {
            return Ok(Decision::Move(context.start_pose));
        };
        let (rise_g, flow_g_per_s) = self.perceived_flow(history, &seen);
        let flowing = rise_g > s.flow_threshold_g;
        let seen_tilt_deg = seen.pose.roll_deg;
        let remaining_g = context.target_g - seen.quantity_g;
        // The flow still to land once it tips back, as this person expects it.
        let expected_g = seen.quantity_g + flow_g_per_s.max(0.0) * self.anticipation_s;
        let mut desired_rate = 0.0;
        match self.phase {
            TeleopPhase::Approach => {
                let to_go_deg = self.approach_to_deg - self.roll_deg;
                // Ease off over the last few degrees: rate proportional to what is left.
                desired_rate = (3.0 * to_go_deg).clamp(0.0, s.approach_rate_deg_per_s);
                if to_go_deg <= 0.5 || flowing {
                    self.phase = TeleopPhase::Creep;
                }
            }
            TeleopPhase::Creep => {
                desired_rate = s.creep_rate_deg_per_s / self.creep_slowdown;
                if flowing {
                    self.flow_tilt_deg.get_or_insert(seen_tilt_deg);
                    self.phase = TeleopPhase::Pour;
                    // Seeing the stream start, a person freezes the tilt before steering it.
                    self.rate_deg_per_s = 0.0;
                }
            }
            TeleopPhase::Pour => {}
            TeleopPhase::BackOff => {}
        }
        if self.phase == TeleopPhase::Pour {
            if expected_g >= context.target_g || remaining_g <= 0.0 {
                self.phase = TeleopPhase::BackOff;
                self.settle_since_s = seen.time_s;
                self.settle_ref_g = seen.quantity_g;
            } else {
                // Finish in a couple of seconds, sooner when the budget runs short.
                let finish_s = s.finish_time_s.min(0.4 * time_left_s).max(0.5);
                let want_g_per_s = (remaining_g / finish_s).min(s.max_flow_g_per_s);
                let mut max_rate = s.max_pour_rate_deg_per_s / self.creep_slowdown;
                if context.granular()
                    && s.granule_agitation == GranuleAgitation::Shake
                    && remaining_g < s.granule_avalanche_g
                {
                    max_rate = max_rate.min(s.granule_trickle_rate_deg_per_s);
                }
                desired_rate = (s.flow_gain_deg_per_g * (want_g_per_s - flow_g_per_s))
                    .clamp(-s.max_pour_back_rate_deg_per_s, max_rate);
            }
        }
        if self.phase == TeleopPhase::BackOff {
            // Back below where the flow was seen, or below the guessed onset if that is lower:
            // a late liquid is seen flowing well past where it starts and would run on there.
            let onset_deg = self.flow_tilt_deg.unwrap_or(self.approach_to_deg)
                - s.creep_rate_deg_per_s / self.creep_slowdown * self.lag_s;
            let hold_deg = (onset_deg - s.back_off_deg).max(0.0);
            desired_rate = (3.0 * (hold_deg - self.roll_deg))
                .clamp(-s.back_off_rate_deg_per_s, s.back_off_rate_deg_per_s);
            if (seen.quantity_g - self.settle_ref_g).abs() > s.settle_band_g {
                self.settle_since_s = seen.time_s;
                self.settle_ref_g = seen.quantity_g;
            }
            let settled = seen.time_s - self.settle_since_s >= s.settle_s;
            if settled {
                let short_g = context.target_g - seen.quantity_g;
                if short_g >= s.top_up_below_g && time_left_s >= s.top_up_time_s {
                    self.phase = TeleopPhase::Creep;
                } else {
                    return Ok(Decision::Stop);
                }
            }
            if time_left_s < s.top_up_time_s && self.roll_deg <= hold_deg + 0.5 {
                return Ok(Decision::Stop);
            }
        }
        if remaining_g <= 0.0 && self.phase != TeleopPhase::BackOff {
            return Ok(Decision::Stop);
        }
        // The hand: the rate follows the wish with a lag, so the tilt moves smoothly.
        let k = 1.0 - (-context.period_s / s.hand_lag_s).exp();
        self.rate_deg_per_s += (desired_rate - self.rate_deg_per_s) * k;
        self.roll_deg = (self.roll_deg + self.rate_deg_per_s * context.period_s)
            .clamp(0.0, context.max_tilt_deg);
        let mut pose = context.start_pose.with_roll_deg(self.roll_deg);
        if context.granular() {
            let (idle, flowing) = match s.granule_agitation {
                GranuleAgitation::Wobble => (s.wobble_idle_deg, s.wobble_flowing_deg),
                GranuleAgitation::Shake => (s.shake_idle_mm, s.shake_flowing_mm),
            };
            let target = match self.phase {
                TeleopPhase::Creep => idle,
                TeleopPhase::Pour => {
                    let f = (flow_g_per_s / s.max_flow_g_per_s).clamp(0.0, 1.0);
                    idle + (flowing - idle) * f
                }
                TeleopPhase::Approach | TeleopPhase::BackOff => 0.0,
            };
            self.stir_amplitude += (target - self.stir_amplitude) * k;
            self.stir_phase_rad += std::f64::consts::TAU * s.wobble_hz * context.period_s;
            match s.granule_agitation {
                GranuleAgitation::Wobble => {
                    pose.pitch_deg += self.stir_amplitude * self.stir_phase_rad.sin();
                    pose.yaw_deg += self.stir_amplitude * self.stir_phase_rad.cos();
                }
                GranuleAgitation::Shake => {
                    pose.z_mm += self.stir_amplitude * self.stir_phase_rad.sin();
                }
            }
        }
        Ok(Decision::Move(pose))
    }
}

/// A standard normal draw (Box-Muller), so the demonstrator needs no distribution crate.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use quama_station::Pose;

    use super::*;
    use crate::language::budget::default_time_limit_s;
    use crate::run::control::test_context as context;
    use crate::run::eval::{run_trial, Trial};
    use crate::run::executor::{ExecutorConfig, Phase, PourOutcome, TickRecord};
    use crate::ProfileLibrary;

    fn observe(history: &mut PourHistory, time_s: f64, quantity_g: f64, roll_deg: f64) {
        history.observations.push(Observation {
            time_s,
            reading_time_s: time_s,
            quantity_g,
            stable: false,
            pose: Pose::new(400.0, 0.0, 140.0, roll_deg, 0.0, 0.0),
        });
    }

    #[test]
    fn a_pace_spread_draws_each_pour_within_its_ranges_and_repeats() {
        assert_eq!(TeleopPaceSpread::none().settings_for(7), TeleopSettings::default());
        let spread =
            TeleopPaceSpread { max_flow_g_per_s: (2.0, 12.0), max_pour_rate_deg_per_s: (1.0, 6.0) };
        assert!(spread.validate().is_ok());
        let drawn: Vec<TeleopSettings> = (0..50).map(|seed| spread.settings_for(seed)).collect();
        for s in &drawn {
            assert!((2.0..=12.0).contains(&s.max_flow_g_per_s), "{}", s.max_flow_g_per_s);
            assert!((1.0..=6.0).contains(&s.max_pour_rate_deg_per_s));
            assert_eq!(s.anticipation_mean_s, TeleopSettings::default().anticipation_mean_s);
        }
        assert_eq!(drawn[3], spread.settings_for(3), "a seed draws the same person");
        let fast = drawn.iter().filter(|s| s.max_flow_g_per_s > 8.0).count();
        assert!((5..=35).contains(&fast), "{fast} of 50 above 8 g/s: not spread");
        let reversed = TeleopPaceSpread { max_flow_g_per_s: (5.0, 3.0), ..spread };
        assert_eq!(reversed.validate().unwrap_err().field, "max_flow_g_per_s");
    }

    /// One seeded pour of `target_g` from container A, with its pour ticks.
    async fn pour(material: &str, target_g: f64, seed: u64) -> (Vec<TickRecord>, f64, PourOutcome) {
        pour_with(TeleopSettings::default(), material, target_g, seed).await
    }

    async fn pour_with(
        settings: TeleopSettings,
        material: &str,
        target_g: f64,
        seed: u64,
    ) -> (Vec<TickRecord>, f64, PourOutcome) {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: material.into(),
            container: "A".into(),
            target_g,
            fill_fraction: 0.6,
            seed,
            time_limit_s: default_time_limit_s(target_g),
        };
        let mut ticks = Vec::new();
        let mut keep = |t: &TickRecord| {
            if t.phase == Phase::Pour {
                ticks.push(*t)
            }
        };
        let mut teleop = TeleopController::with_settings(settings, seed);
        let config = ExecutorConfig::default();
        let r = run_trial(&library, &trial, &Default::default(), config, &mut teleop, &mut keep)
            .await
            .unwrap();
        (ticks, r.result.signed_error_g, r.result.outcome)
    }

    #[test]
    fn it_does_not_see_a_reading_before_its_reaction_time() {
        let ctx = context("water");
        let mut teleop = TeleopController::new(7);
        teleop.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        for i in 0..30 {
            observe(&mut history, f64::from(i) * 0.1, 0.0, 0.0);
            teleop.act(&history, &ctx).unwrap();
        }
        // The display jumps past the target: no one reacts within 0.2 s.
        observe(&mut history, 3.0, 25.0, 40.0);
        teleop.act(&history, &ctx).unwrap();
        observe(&mut history, 3.1, 25.0, 40.0);
        teleop.act(&history, &ctx).unwrap();
        assert_ne!(teleop.phase(), TeleopPhase::BackOff, "reacted within 0.1 s");
        // By 0.4 s it has seen it and tips back.
        for t in [3.2, 3.3, 3.4] {
            observe(&mut history, t, 25.0, 40.0);
            teleop.act(&history, &ctx).unwrap();
        }
        assert_eq!(teleop.phase(), TeleopPhase::BackOff, "not backing off 0.4 s later");
    }

    #[test]
    fn granules_are_wobbled_in_pitch_and_yaw_and_liquids_are_not() {
        for (material, wobbles) in [("coix", true), ("water", false)] {
            let (phase, _, largest) = stirring(TeleopSettings::default(), material);
            assert_eq!(phase, TeleopPhase::Creep, "{material}");
            assert_eq!(largest > 1.0, wobbles, "{material}: wobble {largest} deg");
            assert!(largest <= ctx_wobble_limit(), "{material}: wobble {largest} deg");
        }
    }

    #[test]
    fn a_shaking_demonstrator_moves_granules_along_z_only() {
        let shake = TeleopSettings {
            granule_agitation: GranuleAgitation::Shake,
            ..TeleopSettings::default()
        };
        let (phase, largest_mm, turned_deg) = stirring(shake, "coix");
        assert_eq!(phase, TeleopPhase::Creep);
        assert!(largest_mm > 1.0 && largest_mm <= shake.shake_idle_mm + 1e-9, "{largest_mm} mm");
        assert_eq!(turned_deg, 0.0);
    }

    /// Eight seconds of a demonstrator (seed 3) that sees nothing flow: its phase then, and
    /// the largest excursion it commanded along z (mm) and in pitch or yaw (deg).
    fn stirring(settings: TeleopSettings, material: &str) -> (TeleopPhase, f64, f64) {
        let ctx = context(material);
        let mut teleop = TeleopController::with_settings(settings, 3);
        teleop.reset(&ctx).unwrap();
        let mut history = PourHistory::default();
        let (mut largest_mm, mut turned_deg, mut roll): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for i in 0..80 {
            observe(&mut history, f64::from(i) * 0.1, 0.0, roll);
            if let Ok(Decision::Move(p)) = teleop.act(&history, &ctx) {
                largest_mm = largest_mm.max((p.z_mm - ctx.start_pose.z_mm).abs());
                turned_deg = turned_deg.max(p.pitch_deg.abs()).max(p.yaw_deg.abs());
                roll = p.roll_deg;
            }
        }
        (teleop.phase(), largest_mm, turned_deg)
    }

    /// The wobble hardly stirs the simulated pile (under 0.06 g of agitation at 10 Hz
    /// commands), so coix goes in avalanches; shaken, it trickles, and the pours land closer.
    #[tokio::test]
    async fn shaken_coix_lands_closer_to_the_target_than_wobbled() {
        let shake = TeleopSettings {
            granule_agitation: GranuleAgitation::Shake,
            ..TeleopSettings::default()
        };
        let (mut wobbled_g, mut shaken_g) = (0.0, 0.0);
        for seed in 100..104 {
            wobbled_g += pour("coix", 20.0, seed).await.1.abs();
            shaken_g += pour_with(shake, "coix", 20.0, seed).await.1.abs();
        }
        assert!(shaken_g < 0.5 * wobbled_g, "shaken {shaken_g} g, wobbled {wobbled_g} g in all");
    }

    fn ctx_wobble_limit() -> f64 {
        TeleopSettings::default().wobble_idle_deg + 1e-9
    }

    #[tokio::test]
    async fn the_same_seed_pours_the_same_and_another_differs() {
        let (a, error_a, _) = pour("water", 10.0, 4).await;
        let (b, error_b, _) = pour("water", 10.0, 4).await;
        let (c, _, _) = pour("water", 10.0, 5).await;
        assert_eq!(a, b);
        assert_eq!(error_a, error_b);
        assert_ne!(a, c);
    }

    #[tokio::test]
    async fn it_pours_water_like_a_careful_person_within_the_budget() {
        for (target_g, seed) in [(10.0, 1), (20.0, 2)] {
            let (ticks, error_g, outcome) = pour("water", target_g, seed).await;
            assert!(error_g.abs() < 1.0, "{target_g} g: error {error_g} g");
            assert!(!matches!(outcome, PourOutcome::Aborted { .. }), "{outcome:?}");
            // Smooth: the commanded tilt never jumps by more than 4 degrees a tick.
            let rolls: Vec<f64> =
                ticks.iter().filter_map(|t| t.action).map(|a| a.roll_deg).collect();
            for w in rolls.windows(2).take(rolls.len().saturating_sub(2)) {
                assert!((w[1] - w[0]).abs() <= 4.0, "tilt jumped {} -> {}", w[0], w[1]);
            }
        }
    }
}
