//! Controllers: what decides the next end-effector pose during a pour.
//!
//! The run loop ([`crate::run::executor`]) calls [`Controller::act`] once per control period
//! (10 Hz) with the whole observation and action history of the pour and the target. A
//! controller returns the next 6D pose target, or [`Decision::Stop`] once it judges the
//! target reached; the executor then rights the container itself. The loop owns safety,
//! timing and recording, so a learned controller (skill policy plus MPAR) plugs in here
//! without reshaping it.
//!
//! - [`pd::PdController`]: the paper's PD baseline (its reference [18]).

pub mod pd;

use quama_station::Pose;
use serde::{Deserialize, Serialize};

/// What a controller sees at one control tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Station time, seconds.
    pub time_s: f64,
    /// Quantity poured in this step so far as the balance reads it (net of the step's
    /// starting reading), grams.
    pub quantity_g: f64,
    /// The balance's stable flag for this reading.
    pub stable: bool,
    /// The end-effector pose the arm reports.
    pub pose: Pose,
}

/// What a controller may know about the pour before it starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PourContext {
    pub target_g: f64,
    pub tolerance_g: f64,
    /// The upright pose above the receiving vessel where the pour begins.
    pub start_pose: Pose,
    /// Never tilt further than this.
    pub max_tilt_deg: f64,
    /// Whether the material is a granule (particles) rather than a liquid.
    pub granular: bool,
    /// The control period, seconds (0.1 at 10 Hz).
    pub period_s: f64,
    /// Longest the pouring phase may take, seconds: at the first tick this long after the
    /// pour's first observation the executor rights the container itself.
    pub time_budget_s: f64,
}

/// The history of one pour: observations and the pose targets commanded after each.
///
/// `actions[i]` was commanded after `observations[i]`; while the controller decides,
/// `observations` is one longer than `actions`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PourHistory {
    pub observations: Vec<Observation>,
    pub actions: Vec<Pose>,
}

impl PourHistory {
    /// The latest observation. The executor never calls a controller on an empty history.
    pub fn latest(&self) -> Option<&Observation> {
        self.observations.last()
    }

    /// The pose last commanded, if any.
    pub fn last_action(&self) -> Option<&Pose> {
        self.actions.last()
    }
}

/// A controller's answer for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Move towards this pose target.
    Move(Pose),
    /// The pour is complete: right the container.
    Stop,
}

/// Decides the next pose of a pour from its history.
pub trait Controller: Send {
    /// A short name for tables and audit records (`pd`, `quama`).
    fn name(&self) -> &str;
    /// Prepares for a new pour.
    fn reset(&mut self, context: &PourContext);
    /// The next action, given everything observed and commanded in this pour so far.
    fn act(&mut self, history: &PourHistory, context: &PourContext) -> Decision;
}
