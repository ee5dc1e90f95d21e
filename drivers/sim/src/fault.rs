//! Injected faults: what goes wrong with a balance or an arm, and when, for proving that a
//! run stops safely on each ([`FaultSpec`], parsed from `FAULT[=VALUE]@WHEN`).
//!
//! The model is pure: [`Injector::update`] is told what the world is doing (time, tilt,
//! commanded tilt, landed mass) and says whether the fault is active, and
//! [`FaultKind::apply_to_reading`] changes a balance reading. The simulated station applies
//! them to its handles; `sim-balance` and `sim-xarm` apply them on the wire.
//!
//! Faults: `freeze` (the reading stops changing, fresh timestamps), `dropout` (no new
//! reading: the last one ages), `spike[=G]` (a load of G grams, 500 by default, through the
//! balance's lag), `drift[=G_PER_S]` (-2 g/s by default), `negative[=G]` (-40 g),
//! `overload`; `error[=CODE]` (an arm controller error, 31 by default, until cleared),
//! `stall[=S]` (the arm ignores commands for S s, 3 by default), `disconnect[=S]` (the arm
//! does not answer for S s, 1 by default), `slow[=FRACTION]` (the arm moves on at FRACTION of
//! its speed, 0.05 by default: a degraded servo), `pose[=DEG]` (the arm reports its roll DEG off,
//! 40 by default, for a second); on the wire only, `drop` (the server closes the
//! connection), `garbage` (it answers with bytes that are no protocol), `silence` (it stops
//! answering).
//!
//! When: `3s` (seconds after the container first tilts), `5g` (grams landed on the pan),
//! `pour` (the container first tilts past 10 degrees), `righting` (commanded upright while
//! still tilted, after a pour), `settle` (upright again after a pour).

use std::fmt;
use std::str::FromStr;

use quama_station::{ScaleReading, WeightStatus};
use serde::{Deserialize, Serialize};

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "fault", rename_all = "snake_case")]
pub enum FaultKind {
    Freeze,
    Dropout,
    Spike {
        load_g: f64,
    },
    Drift {
        g_per_s: f64,
    },
    Negative {
        reading_g: f64,
    },
    Overload,
    ArmError {
        code: u8,
    },
    Stall {
        duration_s: f64,
    },
    /// A degraded servo: the arm moves on at `fraction` of its speed, for good.
    Slow {
        fraction: f64,
    },
    Disconnect {
        duration_s: f64,
    },
    PoseError {
        roll_offset_deg: f64,
    },
    /// On the wire only: the server closes the connection.
    Drop,
    /// On the wire only: the server answers with bytes that are no protocol.
    Garbage,
    /// On the wire only: the server stops answering.
    Silence,
}

/// When it starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "when", rename_all = "snake_case")]
pub enum When {
    /// Seconds after the container first tilts past [`POUR_TILT_DEG`].
    AfterS {
        seconds: f64,
    },
    /// Grams landed on the pan.
    LandedG {
        grams: f64,
    },
    Pour,
    Righting,
    Settle,
}

/// A fault and when it strikes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaultSpec {
    pub kind: FaultKind,
    pub when: When,
}

/// The container counts as pouring past this tilt, degrees.
pub const POUR_TILT_DEG: f64 = 10.0;
/// Upright, for `righting` and `settle`, within this tilt, degrees.
pub const UPRIGHT_DEG: f64 = 1.0;
/// How long a reported pose error lasts, seconds.
pub const POSE_ERROR_S: f64 = 1.0;
/// Time constant a spike's load shows with, as a balance's filter would, seconds.
pub const SPIKE_LAG_S: f64 = 0.5;

/// Why a fault specification is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--inject '{given}': {why}; expected FAULT[=VALUE]@WHEN, e.g. freeze@3s, spike=500@pour, error=31@5g, stall@righting (faults: freeze, dropout, spike, drift, negative, overload, error, stall, disconnect, pose, and on the wire drop, garbage, silence; WHEN: 3s, 5g, pour, righting, settle)")]
pub struct FaultParseError {
    pub given: String,
    pub why: String,
}

impl FromStr for FaultSpec {
    type Err = FaultParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |why: &str| FaultParseError { given: s.to_string(), why: why.to_string() };
        let (fault, when) = s.trim().split_once('@').ok_or_else(|| err("no '@WHEN'"))?;
        let (name, value) = match fault.split_once('=') {
            Some((n, v)) => {
                let v: f64 = v.trim().parse().map_err(|_| err("the value is not a number"))?;
                if !v.is_finite() {
                    return Err(err("the value is not finite"));
                }
                (n.trim(), Some(v))
            }
            None => (fault.trim(), None),
        };
        let positive = |v: f64, what: &str| {
            if v > 0.0 && v <= 3600.0 {
                Ok(v)
            } else {
                Err(err(&format!("{what} must be above 0 and at most 3600")))
            }
        };
        let kind = match name.to_ascii_lowercase().as_str() {
            "freeze" => FaultKind::Freeze,
            "dropout" => FaultKind::Dropout,
            "spike" => FaultKind::Spike { load_g: value.unwrap_or(500.0) },
            "drift" => FaultKind::Drift { g_per_s: value.unwrap_or(-2.0) },
            "negative" => FaultKind::Negative { reading_g: value.unwrap_or(-40.0) },
            "overload" => FaultKind::Overload,
            "error" => {
                let code = value.unwrap_or(31.0);
                if !(1.0..=255.0).contains(&code) || code.fract() != 0.0 {
                    return Err(err("an error code is a whole number from 1 to 255"));
                }
                FaultKind::ArmError { code: code as u8 }
            }
            "stall" => FaultKind::Stall { duration_s: positive(value.unwrap_or(3.0), "a stall")? },
            "slow" => {
                let fraction = value.unwrap_or(0.05);
                if !(fraction > 0.0 && fraction < 1.0) {
                    return Err(err("a slow arm's speed fraction is above 0 and below 1"));
                }
                FaultKind::Slow { fraction }
            }
            "disconnect" => FaultKind::Disconnect {
                duration_s: positive(value.unwrap_or(1.0), "a disconnection")?,
            },
            "pose" => FaultKind::PoseError { roll_offset_deg: value.unwrap_or(40.0) },
            "drop" => FaultKind::Drop,
            "garbage" => FaultKind::Garbage,
            "silence" => FaultKind::Silence,
            _ => return Err(err(&format!("unknown fault '{name}'"))),
        };
        let when = when.trim().to_ascii_lowercase();
        let number = |t: &str, what: &str| -> Result<f64, FaultParseError> {
            let v: f64 = t.trim().parse().map_err(|_| err(&format!("'{when}' is not {what}")))?;
            if v.is_finite() && (0.0..=1e6).contains(&v) {
                Ok(v)
            } else {
                Err(err(&format!("{what} must be from 0 to 1000000")))
            }
        };
        let when = match when.as_str() {
            "pour" => When::Pour,
            "righting" | "right" => When::Righting,
            "settle" | "settling" => When::Settle,
            w if w.ends_with('s') => When::AfterS { seconds: number(&w[..w.len() - 1], "a time")? },
            w if w.ends_with('g') => When::LandedG { grams: number(&w[..w.len() - 1], "a mass")? },
            _ => return Err(err("WHEN is a time (3s), a mass (5g) or a phase")),
        };
        Ok(FaultSpec { kind, when })
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FaultKind::Freeze => write!(f, "freeze")?,
            FaultKind::Dropout => write!(f, "dropout")?,
            FaultKind::Spike { load_g } => write!(f, "spike={load_g}")?,
            FaultKind::Drift { g_per_s } => write!(f, "drift={g_per_s}")?,
            FaultKind::Negative { reading_g } => write!(f, "negative={reading_g}")?,
            FaultKind::Overload => write!(f, "overload")?,
            FaultKind::ArmError { code } => write!(f, "error={code}")?,
            FaultKind::Stall { duration_s } => write!(f, "stall={duration_s}")?,
            FaultKind::Slow { fraction } => write!(f, "slow={fraction}")?,
            FaultKind::Disconnect { duration_s } => write!(f, "disconnect={duration_s}")?,
            FaultKind::PoseError { roll_offset_deg } => write!(f, "pose={roll_offset_deg}")?,
            FaultKind::Drop => write!(f, "drop")?,
            FaultKind::Garbage => write!(f, "garbage")?,
            FaultKind::Silence => write!(f, "silence")?,
        }
        match self.when {
            When::AfterS { seconds } => write!(f, "@{seconds}s"),
            When::LandedG { grams } => write!(f, "@{grams}g"),
            When::Pour => write!(f, "@pour"),
            When::Righting => write!(f, "@righting"),
            When::Settle => write!(f, "@settle"),
        }
    }
}

impl FaultKind {
    /// Whether only a protocol server can play it (`drop`, `garbage`, `silence`).
    pub fn is_wire_only(&self) -> bool {
        matches!(self, FaultKind::Drop | FaultKind::Garbage | FaultKind::Silence)
    }

    /// Whether the balance is the faulty device (else the arm).
    pub fn is_balance(&self) -> bool {
        matches!(
            self,
            FaultKind::Freeze
                | FaultKind::Dropout
                | FaultKind::Spike { .. }
                | FaultKind::Drift { .. }
                | FaultKind::Negative { .. }
                | FaultKind::Overload
        )
    }

    /// The reading a faulty balance gives: `healthy` now, `at_fire` the reading when the
    /// fault struck, `since_s` seconds ago.
    pub fn apply_to_reading(
        &self,
        healthy: ScaleReading,
        at_fire: ScaleReading,
        since_s: f64,
    ) -> ScaleReading {
        match *self {
            FaultKind::Freeze => ScaleReading { time_s: healthy.time_s, ..at_fire },
            FaultKind::Dropout => at_fire,
            FaultKind::Spike { load_g } => ScaleReading {
                grams: healthy.grams + load_g * (1.0 - (-since_s / SPIKE_LAG_S).exp()),
                status: WeightStatus::Dynamic,
                ..healthy
            },
            FaultKind::Drift { g_per_s } => {
                ScaleReading { grams: healthy.grams + g_per_s * since_s, ..healthy }
            }
            FaultKind::Negative { reading_g } => {
                ScaleReading { grams: reading_g, status: WeightStatus::Dynamic, ..healthy }
            }
            FaultKind::Overload => ScaleReading { status: WeightStatus::Overload, ..healthy },
            _ => healthy,
        }
    }
}

/// What the world is doing, as the injector needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldView {
    pub time_s: f64,
    pub tilt_deg: f64,
    /// The tilt the arm is commanded to.
    pub target_tilt_deg: f64,
    pub landed_g: f64,
}

/// One fault's trigger: watches the world and fires once.
#[derive(Debug, Clone, PartialEq)]
pub struct Injector {
    pub spec: FaultSpec,
    pour_start_s: Option<f64>,
    fired_at_s: Option<f64>,
}

impl Injector {
    pub fn new(spec: FaultSpec) -> Self {
        Injector { spec, pour_start_s: None, fired_at_s: None }
    }

    /// Updates the trigger with the world now; returns since when the fault is active.
    pub fn update(&mut self, view: &WorldView) -> Option<f64> {
        if self.pour_start_s.is_none() && view.tilt_deg > POUR_TILT_DEG {
            self.pour_start_s = Some(view.time_s);
        }
        if self.fired_at_s.is_none() {
            let poured = self.pour_start_s.is_some();
            let fire = match self.spec.when {
                When::AfterS { seconds } => {
                    self.pour_start_s.is_some_and(|t0| view.time_s - t0 >= seconds)
                }
                When::LandedG { grams } => view.landed_g >= grams,
                When::Pour => poured,
                When::Righting => {
                    poured
                        && view.target_tilt_deg < UPRIGHT_DEG
                        && view.tilt_deg > 2.0 * UPRIGHT_DEG
                }
                When::Settle => {
                    poured && view.target_tilt_deg < UPRIGHT_DEG && view.tilt_deg < UPRIGHT_DEG
                }
            };
            if fire {
                self.fired_at_s = Some(view.time_s);
            }
        }
        self.fired_at_s
    }

    /// When the fault struck, if it has.
    pub fn fired_at_s(&self) -> Option<f64> {
        self.fired_at_s
    }

    /// Whether a fault with a duration is still on at `time_s`.
    pub fn active_at(&self, time_s: f64) -> bool {
        let Some(t0) = self.fired_at_s else { return false };
        let elapsed = time_s - t0;
        match self.spec.kind {
            FaultKind::Stall { duration_s } | FaultKind::Disconnect { duration_s } => {
                elapsed < duration_s
            }
            FaultKind::PoseError { .. } => elapsed < POSE_ERROR_S,
            _ => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_faults_values_and_times() {
        let spec: FaultSpec = "spike=250@pour".parse().unwrap();
        assert_eq!(spec.kind, FaultKind::Spike { load_g: 250.0 });
        assert_eq!(spec.when, When::Pour);
        let spec: FaultSpec = "error@5g".parse().unwrap();
        assert_eq!(
            spec,
            FaultSpec {
                kind: FaultKind::ArmError { code: 31 },
                when: When::LandedG { grams: 5.0 }
            }
        );
        let spec: FaultSpec = "Freeze@3.5s".parse().unwrap();
        assert_eq!(spec.when, When::AfterS { seconds: 3.5 });
        assert_eq!("stall@righting".parse::<FaultSpec>().unwrap().to_string(), "stall=3@righting");
        for round in ["drift=-2@settle", "negative=-40@2s", "disconnect=1@4g", "pose=40@pour"] {
            assert_eq!(round.parse::<FaultSpec>().unwrap().to_string(), round);
        }
    }

    #[test]
    fn refuses_what_is_not_a_fault_and_says_what_is() {
        for bad in [
            "freeze",
            "melt@pour",
            "error=300@pour",
            "error=3.5@pour",
            "stall=0@pour",
            "freeze@soon",
            "freeze@-3s",
            "spike=nan@pour",
            "freeze@1e300s",
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.to_string().contains("expected FAULT[=VALUE]@WHEN"), "{bad}: {e}");
        }
    }

    fn view(time_s: f64, tilt_deg: f64, target_tilt_deg: f64, landed_g: f64) -> WorldView {
        WorldView { time_s, tilt_deg, target_tilt_deg, landed_g }
    }

    #[test]
    fn triggers_fire_once_on_time_mass_and_phase() {
        let mut at3 = Injector::new("freeze@3s".parse().unwrap());
        assert_eq!(at3.update(&view(1.0, 0.0, 30.0, 0.0)), None);
        assert_eq!(at3.update(&view(2.0, 12.0, 30.0, 0.0)), None);
        assert_eq!(at3.update(&view(5.0, 30.0, 30.0, 4.0)), Some(5.0));
        assert_eq!(at3.update(&view(6.0, 0.0, 0.0, 4.0)), Some(5.0));
        let mut mass = Injector::new("freeze@5g".parse().unwrap());
        assert_eq!(mass.update(&view(1.0, 30.0, 30.0, 4.9)), None);
        assert_eq!(mass.update(&view(1.1, 30.0, 30.0, 5.0)), Some(1.1));
        let mut righting = Injector::new("freeze@righting".parse().unwrap());
        // Upright before any pour is no righting.
        assert_eq!(righting.update(&view(0.0, 5.0, 0.0, 0.0)), None);
        assert_eq!(righting.update(&view(1.0, 30.0, 30.0, 1.0)), None);
        assert_eq!(righting.update(&view(2.0, 25.0, 0.0, 2.0)), Some(2.0));
        let mut settle = Injector::new("freeze@settle".parse().unwrap());
        settle.update(&view(1.0, 30.0, 30.0, 1.0));
        assert_eq!(settle.update(&view(2.0, 25.0, 0.0, 2.0)), None);
        assert_eq!(settle.update(&view(3.0, 0.5, 0.0, 2.0)), Some(3.0));
        let mut stall = Injector::new("stall=2@pour".parse().unwrap());
        stall.update(&view(1.0, 11.0, 30.0, 0.0));
        assert!(stall.active_at(2.9) && !stall.active_at(3.1));
    }

    #[test]
    fn a_faulty_balance_freezes_ages_spikes_drifts_and_overloads() {
        let at_fire = ScaleReading { time_s: 1.0, grams: 5.0, status: WeightStatus::Dynamic };
        let now = ScaleReading { time_s: 3.0, grams: 9.0, status: WeightStatus::Dynamic };
        assert_eq!(FaultKind::Freeze.apply_to_reading(now, at_fire, 2.0).grams, 5.0);
        assert_eq!(FaultKind::Freeze.apply_to_reading(now, at_fire, 2.0).time_s, 3.0);
        assert_eq!(FaultKind::Dropout.apply_to_reading(now, at_fire, 2.0).time_s, 1.0);
        let spike = FaultKind::Spike { load_g: 500.0 }.apply_to_reading(now, at_fire, 0.1);
        assert!(spike.grams > 9.0 + 80.0 && spike.grams < 9.0 + 100.0, "{spike:?}");
        assert_eq!(
            FaultKind::Drift { g_per_s: -2.0 }.apply_to_reading(now, at_fire, 2.0).grams,
            5.0
        );
        assert_eq!(
            FaultKind::Negative { reading_g: -40.0 }.apply_to_reading(now, at_fire, 0.0).grams,
            -40.0
        );
        assert_eq!(
            FaultKind::Overload.apply_to_reading(now, at_fire, 0.0).status,
            WeightStatus::Overload
        );
        assert!(!FaultKind::ArmError { code: 31 }.is_balance());
    }
}
