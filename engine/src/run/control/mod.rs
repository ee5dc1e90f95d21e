//! Controllers: what decides the next end-effector pose during a pour.
//!
//! The run loop ([`crate::run::executor`]) calls [`Controller::act`] once per control period
//! (10 Hz) with the whole observation and action history of the pour and the target. A
//! controller returns the next 6D pose target, or [`Decision::Stop`] once it judges the
//! target reached; the executor then rights the container itself. The loop owns safety,
//! timing and recording, so a learned controller (skill policy plus MPAR) plugs in here
//! without reshaping it.
//!
//! The boundary: a [`PourContext`] says everything known before the pour (target, the
//! material and container profiles, the fill, the time budget, the balance's declared
//! resolution, rate and lag); each [`Observation`] carries the reading's own sample time.
//! `act` may fail with a [`ControlError`]: the executor then aborts the step with the
//! reason and rights the container. Whatever a controller commands, the executor bounds
//! the true tilt to the container's safe tilt and the position to an envelope around the
//! pour pose. [`Controller::provenance`] goes into the audit trail's run start.
//!
//! - [`quama::QuamaController`]: the paper's method (skill policy, delta QPM, MPAR), `run`'s
//!   default.
//! - [`pd::PdController`]: the paper's PD baseline (its reference [18]).
//! - [`bc::BcController`]: the skill policy alone, the paper's BC baseline; the weights
//!   it and the QuaMa controller load are found through [`learned`].
//! - [`teleop::TeleopController`]: a scripted demonstrator standing in for the paper's human
//!   operators (the source of training demonstrations).

pub mod bc;
pub mod learned;
pub mod liquid_tilt;
pub mod onset;
pub mod pd;
pub mod quama;
pub mod registry;
pub mod shake;
pub mod teleop;

pub use registry::{ControllerSetup, ControllerSpec};

use quama_station::{Pose, ScaleInfo};
use serde::{Deserialize, Serialize};

use crate::language::profile::{ContainerProfile, MaterialProfile};

/// What a controller sees at one control tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Station time of the tick, seconds.
    pub time_s: f64,
    /// Station time at which the balance sampled this reading, seconds (at most `time_s`;
    /// `time_s - reading_time_s` is the reading's age, before the balance's own lag).
    pub reading_time_s: f64,
    /// Quantity poured in this step so far as the balance reads it (net of the step's
    /// starting reading), grams.
    pub quantity_g: f64,
    /// The balance's stable flag for this reading.
    pub stable: bool,
    /// The end-effector pose the arm reports.
    pub pose: Pose,
}

/// What a controller may know about the pour before it starts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourContext {
    /// The step's whole target, grams (observations count towards it from the step's
    /// start, including an interrupted attempt's mass).
    pub target_g: f64,
    pub tolerance_g: f64,
    /// The upright pose above the receiving vessel where the pour begins.
    pub start_pose: Pose,
    /// The true tilt (the container axis from vertical, all three rotations) the executor
    /// allows: the container's safe tilt. Commands beyond it are cut back to it.
    pub max_tilt_deg: f64,
    /// Largest distance from `start_pose`'s position the executor lets a command go, mm.
    pub envelope_mm: f64,
    /// The control period, seconds (0.1 at 10 Hz).
    pub period_s: f64,
    /// Longest the pouring phase may take, seconds: at the first tick this long after the
    /// pour's first observation the executor rights the container itself and the step ends
    /// with its error as `budget_reached`.
    pub time_budget_s: f64,
    /// What is poured.
    pub material: MaterialProfile,
    /// The source container held in the gripper.
    pub container: ContainerProfile,
    /// Mass in the source container as this attempt starts, grams (the station file's fill
    /// less earlier pours from it).
    pub fill_g: f64,
    /// What the balance declares about its readings.
    pub scale: ScaleInfo,
}

impl PourContext {
    /// Whether the material is a granule (particles) rather than a liquid.
    pub fn granular(&self) -> bool {
        self.material.is_granular()
    }
}

/// The history of one pour: observations and the pose targets commanded after each.
///
/// `actions[i]` was commanded after `observations[i]`; while the controller decides,
/// `observations` is one longer than `actions`. Actions are the poses the executor sent,
/// after its tilt and envelope bounds.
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

    /// The reading's rise over the last `ticks` periods, per second: none before there are
    /// that many, or if the clock did not move.
    pub fn flow_g_per_s(&self, ticks: usize) -> Option<f64> {
        let obs = &self.observations;
        let (now, then) = (obs.last()?, &obs[obs.len().checked_sub(ticks + 1)?]);
        let dt_s = now.time_s - then.time_s;
        (dt_s > 0.0).then(|| (now.quantity_g - then.quantity_g) / dt_s)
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

/// Why a controller could not decide. The executor aborts the step with the message,
/// rights the container and records it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ControlError {
    /// The context or history is outside what the controller can act on (a material or
    /// container it was not trained for, a history of the wrong shape).
    #[error("the controller cannot act on this pour: {0}")]
    Unsupported(String),
    /// A learned model failed (loading weights, running inference).
    #[error("the controller's model failed: {0}")]
    Model(String),
    /// The controller produced a pose that is not a number.
    #[error("the controller produced a non-finite {0}")]
    NotFinite(String),
}

/// Where a controller comes from, for the audit's run start: enough to say months later
/// which controller poured and with which weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The registry name (`pd`, `quama`).
    pub name: String,
    /// The version of the controller's code (the crate version for built-in ones).
    pub version: String,
    /// The settings it runs with (gains, thresholds), as JSON.
    pub parameters: serde_json::Value,
    /// Every weights file it loaded, with its SHA-256; empty for controllers without
    /// learned parts.
    pub weights: Vec<WeightsHash>,
}

impl Provenance {
    /// A built-in controller's provenance: the version of its code is this crate's.
    pub fn built_in(name: &str, parameters: serde_json::Value, weights: Vec<WeightsHash>) -> Self {
        Provenance {
            name: name.into(),
            version: env!("CARGO_PKG_VERSION").into(),
            parameters,
            weights,
        }
    }
}

/// Seconds since the pour's first observation, which `start_s` remembers (a controller
/// clears it on reset): the time budget counts from there.
pub fn elapsed_s(start_s: &mut Option<f64>, latest: &Observation) -> f64 {
    latest.time_s - *start_s.get_or_insert(latest.time_s)
}

/// One weights file a controller loaded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WeightsHash {
    /// The file as given (path or name).
    pub file: String,
    /// SHA-256 of its bytes, lower-case hex.
    pub sha256: String,
}

impl WeightsHash {
    /// The hash of weights already read into memory (hash the bytes the model was built
    /// from, not the file again, so the record is of what ran).
    pub fn of_bytes(file: impl Into<String>, bytes: &[u8]) -> Self {
        use sha2::Digest;
        WeightsHash { file: file.into(), sha256: hex::encode(sha2::Sha256::digest(bytes)) }
    }
}

/// Decides the next pose of a pour from its history.
pub trait Controller: Send {
    /// A short name for tables and audit records (`pd`, `quama`).
    fn name(&self) -> &str;
    /// Where it comes from (version, settings, weights' hashes), for the audit trail.
    fn provenance(&self) -> Provenance;
    /// Prepares for a new pour.
    fn reset(&mut self, context: &PourContext) -> Result<(), ControlError>;
    /// The next action, given everything observed and commanded in this pour so far.
    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError>;
}

/// For tests: a history of `quantities_g`, one a tick (10 Hz), held at `roll_deg`.
#[cfg(test)]
pub(crate) fn test_history(quantities_g: &[f64], roll_deg: f64) -> PourHistory {
    let pose = Pose::new(400.0, 0.0, 140.0, roll_deg, 0.0, 0.0);
    let mut h = PourHistory::default();
    for (i, q) in quantities_g.iter().enumerate() {
        let time_s = i as f64 * 0.1;
        h.observations.push(Observation {
            time_s,
            reading_time_s: time_s,
            quantity_g: *q,
            stable: true,
            pose,
        });
        h.actions.push(pose);
    }
    h
}

/// For tests: a pour of 20 g (1 g tolerance, 15 s budget) from container A holding 150 g
/// of `material`, at 10 Hz, on an undeclared scale.
#[cfg(test)]
pub(crate) fn test_context(material: &str) -> PourContext {
    let library = crate::ProfileLibrary::builtin().unwrap();
    PourContext {
        target_g: 20.0,
        tolerance_g: 1.0,
        start_pose: Pose::new(400.0, 0.0, 140.0, 0.0, 0.0, 0.0),
        max_tilt_deg: 110.0,
        envelope_mm: 50.0,
        period_s: 0.1,
        time_budget_s: 15.0,
        material: library.material(material).unwrap().clone(),
        container: library.container("A").unwrap().clone(),
        fill_g: 150.0,
        scale: ScaleInfo::UNDECLARED,
    }
}
