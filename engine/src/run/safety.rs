//! The safety monitor: independent of the controller, it judges every tick of every phase
//! of a pour (approach, pour, righting, settle) and says when the step must be aborted. The
//! executor then rights the container with the arm alone and records why.
//!
//! What it catches, by [`AbortReason`]:
//!
//! - balance: a stale reading (no new sample for too long), a frozen one (the same value
//!   while the container is tilted well past the tilt at which its contents must flow,
//!   unless the arm stands still off its command: the stall check names that), a
//!   jump no flow from this container and material can make between two readings (the bound
//!   comes from the profiles, [`PourBounds::max_flow_g_per_s`], and for a granule one
//!   avalanche, [`PourBounds::avalanche_g`]), a net reading below zero
//!   or falling well below what it has shown (the pan only gains), an overload;
//! - arm: a reported tilt beyond the container's safe tilt, a reported pose that jumps
//!   further in one period than an arm can move, a position off the sphere the executor
//!   keeps commands in, an arm that stops following its command (stall) or follows it too
//!   far behind for too long (tracking);
//! - step: the pouring phase's hard time limit, and a dispensed mass past the target plus
//!   a margin.
//!
//! Errors the devices themselves return (arm error and warning codes, a lost connection, a
//! balance that stops answering) are the executor's, as [`AbortReason::ArmFault`] and
//! [`AbortReason::ScaleFault`]; a balance that does not settle after righting is
//! [`AbortReason::Unsettled`].
//!
//! The monitor keeps no clock of its own: every check is given the station time.

use std::sync::Arc;

use quama_sim::LipTable;
use quama_station::{Pose, ScaleInfo, ScaleReading, WeightStatus};
use serde::{Deserialize, Serialize};

use crate::language::profile::{ContainerProfile, MaterialKind, MaterialProfile};
use crate::run::control::onset::avalanche_g;
use crate::run::executor::Phase;

/// Limits the monitor enforces (the profile-derived ones are in [`PourBounds`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyLimits {
    /// A reading older than this (station time minus reading time) is stale, seconds.
    pub max_reading_age_s: f64,
    /// A balance or arm that has not answered a read within this is silent, seconds: the
    /// step aborts then rather than after the driver's own timeout (seconds, during which a
    /// tilted container keeps pouring). Well above a sound device's reply time (an MT-SICS
    /// `SI` at 9600 baud answers in about 20 ms, the xArm's report comes every 4 ms).
    pub max_reply_s: f64,
    /// Largest time the pouring phase may take, seconds.
    pub max_pour_s: f64,
    /// A reading that has not changed for this long while flow is certain is frozen, s
    /// (for water; a viscous liquid gets twice its levelling time more, see
    /// [`PourBounds::frozen_after_s`]). A frozen balance under a controller that waits for
    /// progress is a container emptying, so this is short.
    pub frozen_after_s: f64,
    /// The declared fill may hold this fraction less than it says (at least
    /// `fill_uncertainty_min_g`): flow is certain only once even that smaller fill is past the
    /// lip. A fill declared further off than this can trip a frozen balance falsely, and
    /// the abort's message names the tilt the fill predicts.
    pub fill_uncertainty_fraction: f64,
    pub fill_uncertainty_min_g: f64,
    /// Flow is certain once that smaller fill stands this much above the lip, grams: less
    /// leaves as drops or runs down the outside of the lip (the teapot effect), never
    /// reaching the balance.
    pub flow_certain_excess_g: f64,
    /// A net reading below minus this is impossible (the pan only gains), grams.
    pub negative_margin_g: f64,
    /// A net reading this far below the largest it has shown is impossible, grams (above
    /// the impact force a stream adds while it falls).
    pub fall_margin_g: f64,
    /// A reported tilt this far past the container's safe tilt trips, degrees.
    pub tilt_margin_deg: f64,
    /// Largest change of the reported pose in one period, mm and degrees. A report that
    /// comes later than a period after the last may have moved as much further as the time
    /// between them allows: the arm rights at 180 deg/s, so one late tick on a loaded
    /// machine would otherwise read as a jump.
    pub pose_jump_mm: f64,
    pub pose_jump_deg: f64,
    /// An arm whose reported pose stays exactly the same this long while its command is
    /// elsewhere has stalled, seconds.
    pub stall_after_s: f64,
    /// While pouring and righting, a reported pose further than this from its command for
    /// `tracking_after_s` is an arm that does not follow (a degraded servo, a slipping
    /// grip), mm and degrees. Every move of those phases stays inside the pour envelope and
    /// the safe tilt, which a sound arm (60 deg/s, 25 mm/s at least) closes well within it.
    pub tracking_limit_mm: f64,
    pub tracking_limit_deg: f64,
    pub tracking_after_s: f64,
    /// Dispensed mass may pass the target by at most the larger of this and
    /// `overdispense_fraction` of the target (and three tolerances), grams.
    pub overdispense_margin_g: f64,
    pub overdispense_fraction: f64,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        SafetyLimits {
            max_reading_age_s: 1.0,
            max_reply_s: 0.5,
            max_pour_s: 60.0,
            frozen_after_s: 0.5,
            fill_uncertainty_fraction: 0.05,
            fill_uncertainty_min_g: 3.0,
            flow_certain_excess_g: 2.0,
            negative_margin_g: 1.0,
            fall_margin_g: 5.0,
            tilt_margin_deg: 3.0,
            pose_jump_mm: 40.0,
            pose_jump_deg: 25.0,
            stall_after_s: 1.5,
            tracking_limit_mm: 10.0,
            tracking_limit_deg: 5.0,
            tracking_after_s: 2.0,
            overdispense_margin_g: 10.0,
            overdispense_fraction: 0.5,
        }
    }
}

/// Why a step was aborted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum AbortReason {
    #[error("scale reading is stale: {age_s:.2} s old")]
    StaleScale { age_s: f64 },
    #[error(
        "scale reading frozen at {grams:.2} g for {frozen_s:.1} s while the container is \
         tilted {tilt_deg:.0} deg (its declared contents flow from {onset_deg:.0} deg): \
         check the balance, and whether the container holds less than declared (spilled \
         or clogged)"
    )]
    FrozenScale { grams: f64, frozen_s: f64, tilt_deg: f64, onset_deg: f64 },
    #[error(
        "scale reading jumped by {jump_g:.2} g in one period (no pour from this container \
         can exceed {bound_g:.2} g)"
    )]
    ScaleJump { jump_g: f64, bound_g: f64 },
    #[error("scale reading impossible: net {net_g:.2} g, {why}")]
    ScaleImpossible { net_g: f64, why: String },
    #[error("scale overload or underload")]
    ScaleRange,
    #[error("scale did not settle within {waited_s:.0} s after righting")]
    Unsettled { waited_s: f64 },
    #[error(
        "arm reports a tilt of {tilt_deg:.1} deg, past the container's safe {limit_deg:.0} deg"
    )]
    ArmTilt { tilt_deg: f64, limit_deg: f64 },
    #[error(
        "arm reported pose moved {distance_mm:.1} mm / {distance_deg:.1} deg in one period \
         (far from where it was commanded)"
    )]
    ArmPoseJump { distance_mm: f64, distance_deg: f64 },
    #[error("arm reported {distance_mm:.0} mm from the pour pose, outside its {limit_mm:.0} mm")]
    ArmWorkspace { distance_mm: f64, limit_mm: f64 },
    #[error(
        "arm stalled: no motion for {stalled_s:.1} s while commanded {distance_deg:.1} deg away"
    )]
    ArmStall { stalled_s: f64, distance_deg: f64 },
    #[error(
        "arm does not follow: {distance_mm:.1} mm / {distance_deg:.1} deg from its command \
         for {lagging_s:.1} s"
    )]
    ArmTracking { lagging_s: f64, distance_mm: f64, distance_deg: f64 },
    #[error("dispensed {dispensed_g:.2} g, past the target's limit of {limit_g:.2} g")]
    Overdispensed { dispensed_g: f64, limit_g: f64 },
    #[error("pour exceeded its time limit of {limit_s:.0} s")]
    TimeLimit { limit_s: f64 },
    #[error("{device} did not answer within {waited_s:.2} s")]
    Silent { device: Device, waited_s: f64 },
    #[error("scale failed: {message}")]
    ScaleFault { message: String },
    #[error("arm failed: {message}")]
    ArmFault { message: String },
    #[error("station clock failed: {message}")]
    ClockFault { message: String },
    #[error("controller failed: {message}")]
    ControllerFault { message: String },
    /// An observer (the audit trail, the persisted station state) failed: the run must not
    /// go on unrecorded.
    #[error("recording failed: {message}")]
    RecordFault { message: String },
    /// SIGINT (Ctrl-C).
    #[error("interrupted by the operator")]
    Interrupted,
    /// SIGTERM or SIGHUP: the service manager or a closed terminal stopped the run.
    #[error("stopped by {signal}")]
    Stopped { signal: String },
}

impl AbortReason {
    /// The reason's stable name (the `kind` of its JSON form), for the audit trail.
    pub fn kind(&self) -> &'static str {
        match self {
            AbortReason::StaleScale { .. } => "stale_scale",
            AbortReason::FrozenScale { .. } => "frozen_scale",
            AbortReason::ScaleJump { .. } => "scale_jump",
            AbortReason::ScaleImpossible { .. } => "scale_impossible",
            AbortReason::ScaleRange => "scale_range",
            AbortReason::Unsettled { .. } => "unsettled",
            AbortReason::ArmTilt { .. } => "arm_tilt",
            AbortReason::ArmPoseJump { .. } => "arm_pose_jump",
            AbortReason::ArmWorkspace { .. } => "arm_workspace",
            AbortReason::ArmStall { .. } => "arm_stall",
            AbortReason::ArmTracking { .. } => "arm_tracking",
            AbortReason::Overdispensed { .. } => "overdispensed",
            AbortReason::TimeLimit { .. } => "time_limit",
            AbortReason::Silent { device: Device::Scale, .. } => "scale_silent",
            AbortReason::Silent { device: Device::Arm, .. } => "arm_silent",
            AbortReason::ScaleFault { .. } => "scale_fault",
            AbortReason::ArmFault { .. } => "arm_fault",
            AbortReason::ClockFault { .. } => "clock_fault",
            AbortReason::ControllerFault { .. } => "controller_fault",
            AbortReason::RecordFault { .. } => "record_fault",
            AbortReason::Interrupted => "interrupted",
            AbortReason::Stopped { .. } => "stopped",
        }
    }

    /// Whether the balance is the suspect: righting then never waits on it.
    pub fn balance_suspect(&self) -> bool {
        matches!(
            self,
            AbortReason::StaleScale { .. }
                | AbortReason::FrozenScale { .. }
                | AbortReason::ScaleJump { .. }
                | AbortReason::ScaleImpossible { .. }
                | AbortReason::ScaleRange
                | AbortReason::ScaleFault { .. }
                | AbortReason::Silent { device: Device::Scale, .. }
                | AbortReason::Unsettled { .. }
        )
    }
}

/// The device a reason blames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Device {
    Scale,
    Arm,
}

impl std::fmt::Display for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Device::Scale => "the balance",
            Device::Arm => "the arm",
        })
    }
}

/// Beverloo's constants (granular discharge through an opening).
const BEVERLOO_C: f64 = 0.58;
const BEVERLOO_K: f64 = 1.4;
/// Standard gravity, m/s^2.
const G: f64 = 9.81;
/// Reading changes also carry the falling stream's impact and the balance's overshoot.
const JUMP_SAFETY_FACTOR: f64 = 2.0;
/// Discharge coefficient of a sharp-crested weir (the lip), dimensionless.
const WEIR_DISCHARGE: f64 = 0.62;
/// Highest tilt at which a viscous liquid's levelling time is taken for the frozen-balance
/// window, degrees: the levelling is slower nearer upright, so a container whose flow is
/// certain lower (a full wide bowl: about 10 degrees) takes it there.
const LEVELLING_TILT_DEG: f64 = 30.0;
/// The largest head of a pour above the lip, mm: higher, the container is dumping its
/// contents, which no controller asks for (and the mass limit catches).
const POUR_HEAD_MM: f64 = 12.0;

/// The profile-derived bounds of one pour.
#[derive(Debug, Clone)]
pub struct PourBounds {
    /// Largest outflow of a pour from this container and material, g/s: for a liquid a
    /// weir over the whole opening with a 12 mm head (film flow only lowers it); for a
    /// granule Beverloo's law through half the opening (the part under a tilted surface).
    pub max_flow_g_per_s: f64,
    /// The largest avalanche a granule's pile lets go at the lip over this pour's fills,
    /// grams (zero for a liquid): it leaves within a period, faster than the discharge
    /// bound says (that law holds for a steady stream, not for a surface giving way).
    pub avalanche_g: f64,
    /// The container's safe tilt, degrees.
    pub safe_tilt_deg: f64,
    /// Dispensed mass that trips the monitor, grams; an attempt that starts past it (a
    /// resume after an overshoot) may add at most `dispensed_margin_g` more.
    pub dispensed_limit_g: f64,
    pub dispensed_margin_g: f64,
    /// How long an unchanged reading under certain flow takes to count as frozen, s.
    pub frozen_after_s: f64,
    /// Fill of the container before this attempt and the material's density, for the tilt
    /// at which flow must start.
    fill_g: f64,
    density_g_per_ml: f64,
    /// Granules stand at their repose angle: flow starts that much later.
    repose_deg: f64,
    /// Mass the fill may lack (the declared fill's uncertainty) plus the excess over the
    /// lip at which flow certainly reaches the balance, grams.
    flow_certain_short_g: f64,
    lip: Arc<LipTable>,
    /// The balance's readability, grams (0.01 undeclared).
    resolution_g: f64,
    /// The balance's capacity, grams, if declared.
    capacity_g: Option<f64>,
}

impl PourBounds {
    /// Bounds for pouring `target_g` (of which `already_g` was dispensed before) from a
    /// container holding `fill_g`.
    pub fn from_profiles(
        material: &MaterialProfile,
        container: &ContainerProfile,
        fill_g: f64,
        target_g: f64,
        tolerance_g: f64,
        scale: ScaleInfo,
        limits: &SafetyLimits,
    ) -> Self {
        let lip = crate::run::sim_station::container_geometry(container).lip_table();
        let (max_flow_g_per_s, density_g_per_ml, repose_deg) = match &material.kind {
            MaterialKind::Liquid(l) => {
                // A weir over the whole opening with a pour's largest head above the lip:
                // viscous liquids flow less (film flow), so the bound holds for every one.
                let crest_m = container.opening_diameter_mm.max(1.0) / 1000.0;
                let q_m3_s = 2.0 / 3.0
                    * WEIR_DISCHARGE
                    * (2.0 * G).sqrt()
                    * crest_m
                    * (POUR_HEAD_MM / 1000.0).powf(1.5);
                let density = l.density_g_per_ml.value.max(0.1);
                (q_m3_s * 1e6 * density, density, 0.0)
            }
            MaterialKind::Granular(g) => {
                // Beverloo's law through half the opening: the part under a tilted surface.
                let opening_m = container.opening_diameter_mm.max(1.0) / 1000.0;
                let d_m = g.particle_size_mm.value.max(0.0) / 1000.0;
                let free_m = (opening_m / 2.0 - BEVERLOO_K * d_m).max(d_m.max(1e-3));
                let bulk = g.bulk_density_g_per_ml.value.max(0.05);
                let w_kg_s = BEVERLOO_C * bulk * 1000.0 * G.sqrt() * free_m.powf(2.5);
                // At least a few particles a period: granules leave in whole particles.
                let floor = 3.0 * g.particle_mass_mean_g.value * 10.0;
                ((w_kg_s * 1000.0).max(floor), bulk, g.static_repose_deg.value.max(0.0))
            }
        };
        let margin_g = limits
            .overdispense_margin_g
            .max(limits.overdispense_fraction * target_g)
            .max(3.0 * tolerance_g);
        let dispensed_limit_g = target_g + margin_g;
        let avalanche_g = [fill_g, (fill_g - dispensed_limit_g).max(0.0)]
            .into_iter()
            .filter_map(|g| avalanche_g(material, container, g))
            .fold(0.0, f64::max);
        let mut bounds = PourBounds {
            max_flow_g_per_s,
            avalanche_g,
            safe_tilt_deg: container.max_safe_tilt_deg,
            dispensed_limit_g,
            dispensed_margin_g: margin_g,
            frozen_after_s: limits.frozen_after_s,
            fill_g,
            density_g_per_ml,
            repose_deg,
            flow_certain_short_g: (limits.fill_uncertainty_fraction * fill_g)
                .max(limits.fill_uncertainty_min_g)
                + limits.flow_certain_excess_g,
            lip,
            resolution_g: scale.resolution_g.filter(|r| *r > 0.0).unwrap_or(0.01),
            capacity_g: scale.capacity_g,
        };
        // Water levels at once; honey takes seconds to run to the lip once tilted, and
        // until then nothing flows however far the container is tilted. The clock starts
        // where flow becomes certain, and this attempt's first such tilt is its lowest.
        let levelling_tilt_deg = bounds.flow_certain_tilt_deg(0.0).min(LEVELLING_TILT_DEG);
        let levelling_s = match crate::run::sim_station::material_physics(material) {
            quama_sim::MaterialPhysics::Liquid(physics) => quama_sim::liquid::levelling_s(
                &physics,
                container.lip_radius_mm(),
                levelling_tilt_deg,
            ),
            quama_sim::MaterialPhysics::Granular(_) => 0.0,
        };
        bounds.frozen_after_s += 2.0 * levelling_s.max(0.0);
        bounds
    }

    /// Largest plausible change of the reading over `dt_s`, grams: the largest flow for
    /// that long, or one avalanche, whichever is more.
    pub fn jump_bound_g(&self, dt_s: f64) -> f64 {
        (self.max_flow_g_per_s * dt_s).max(self.avalanche_g) * JUMP_SAFETY_FACTOR
            + 10.0 * self.resolution_g
            + 1.0
    }

    /// The tilt at which the contents, `dispensed_g` of them gone, reach the lip, degrees.
    pub fn onset_tilt_deg(&self, dispensed_g: f64) -> f64 {
        let volume_ml = (self.fill_g - dispensed_g).max(0.0) / self.density_g_per_ml;
        self.lip.onset_tilt_deg(volume_ml) + self.repose_deg
    }

    /// The tilt past which flow onto the balance is certain, `dispensed_g` gone, degrees:
    /// the onset of the smallest fill the declaration allows, less the excess that must
    /// stand above the lip before a stream separates from it.
    pub fn flow_certain_tilt_deg(&self, dispensed_g: f64) -> f64 {
        let certain_g = self.fill_g - self.flow_certain_short_g - dispensed_g;
        if certain_g <= 0.0 {
            return f64::INFINITY;
        }
        self.lip.onset_tilt_deg(certain_g / self.density_g_per_ml) + self.repose_deg
    }
}

/// How far (degrees) the arm's command is, when the arm reports the pose it reported last
/// while that command is more than 2 mm or 2 degrees away: the makings of a stall.
fn held_off_command(pose: &Pose, previous: &Pose, command: Option<Pose>) -> Option<f64> {
    let (away_mm, away_deg) = pose.distance(&command?);
    (pose == previous && (away_mm > 2.0 || away_deg > 2.0)).then_some(away_deg)
}

/// One observation of a tick, as the monitor judges it.
#[derive(Debug, Clone, Copy)]
pub struct TickView<'a> {
    pub phase: Phase,
    pub now_s: f64,
    pub reading: &'a ScaleReading,
    /// Net mass of this attempt (reading minus baseline), grams.
    pub net_g: f64,
    /// Mass of the whole step (an earlier attempt's included), grams.
    pub dispensed_g: f64,
    pub pose: Pose,
    /// The pose last commanded, if any.
    pub command: Option<Pose>,
}

/// Judges the ticks of one pour.
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    limits: SafetyLimits,
    bounds: PourBounds,
    /// Upright pose over the vessel, and the radius commands are kept within, mm.
    pour_pose: Pose,
    envelope_mm: f64,
    period_s: f64,
    pour_start_s: Option<f64>,
    hard_limit_s: f64,
    previous: Option<(f64, f64)>,
    max_net_g: f64,
    /// Since when the reading has held its value (and the value).
    unchanged_since: Option<(f64, f64)>,
    /// The last reported pose, with the station time it was checked at.
    previous_pose: Option<(f64, Pose)>,
    pose_unchanged_since: Option<f64>,
    /// Since when the reported pose has been beyond the tracking limit of its command.
    off_command_since: Option<f64>,
    /// The step's mass at this attempt's first tick.
    attempt_start_g: Option<f64>,
}

impl SafetyMonitor {
    pub fn new(
        limits: SafetyLimits,
        bounds: PourBounds,
        pour_pose: Pose,
        envelope_mm: f64,
        period_s: f64,
    ) -> Self {
        SafetyMonitor {
            hard_limit_s: limits.max_pour_s,
            limits,
            bounds,
            pour_pose,
            envelope_mm,
            period_s,
            pour_start_s: None,
            previous: None,
            max_net_g: 0.0,
            unchanged_since: None,
            previous_pose: None,
            pose_unchanged_since: None,
            off_command_since: None,
            attempt_start_g: None,
        }
    }

    pub fn bounds(&self) -> &PourBounds {
        &self.bounds
    }

    /// The pouring phase starts now, with this hard time limit.
    pub fn start_pour(&mut self, now_s: f64, hard_limit_s: f64) {
        self.pour_start_s = Some(now_s);
        self.hard_limit_s = hard_limit_s;
    }

    /// Checks one tick: the balance's reading, then the arm's report, then the step.
    pub fn check(&mut self, tick: &TickView) -> Result<(), AbortReason> {
        self.check_scale(tick)?;
        self.check_arm(tick)?;
        self.check_step(tick)
    }

    /// The balance alone (also for the baseline's ticks, before a pour has a net mass).
    pub fn check_scale(&mut self, tick: &TickView) -> Result<(), AbortReason> {
        let reading = tick.reading;
        if matches!(reading.status, WeightStatus::Overload | WeightStatus::Underload) {
            return Err(AbortReason::ScaleRange);
        }
        if self.bounds.capacity_g.is_some_and(|c| reading.grams > c) {
            return Err(AbortReason::ScaleRange);
        }
        let age_s = tick.now_s - reading.time_s;
        if age_s > self.limits.max_reading_age_s {
            return Err(AbortReason::StaleScale { age_s });
        }
        if let Some((previous_t, previous_g)) = self.previous {
            let dt_s = (reading.time_s - previous_t).max(self.period_s);
            let jump_g = (reading.grams - previous_g).abs();
            let bound_g = self.bounds.jump_bound_g(dt_s);
            if jump_g > bound_g {
                return Err(AbortReason::ScaleJump { jump_g, bound_g });
            }
        }
        self.previous = Some((reading.time_s, reading.grams));
        if tick.phase != Phase::Baseline {
            if tick.net_g < -self.limits.negative_margin_g {
                return Err(AbortReason::ScaleImpossible {
                    net_g: tick.net_g,
                    why: "below zero (the pan only gains)".into(),
                });
            }
            if tick.net_g < self.max_net_g - self.limits.fall_margin_g {
                return Err(AbortReason::ScaleImpossible {
                    net_g: tick.net_g,
                    why: format!(
                        "{:.2} g below the {:.2} g it showed",
                        self.max_net_g - tick.net_g,
                        self.max_net_g
                    ),
                });
            }
            self.max_net_g = self.max_net_g.max(tick.net_g);
        }
        // Frozen: the same value, to the balance's readability, while flow is certain.
        let same = self
            .unchanged_since
            .is_some_and(|(_, g)| (reading.grams - g).abs() < self.bounds.resolution_g / 2.0);
        if !same {
            self.unchanged_since = Some((tick.now_s, reading.grams));
        }
        // The bounds know this attempt's fill: what it has poured counts against it.
        let dispensed_g = tick.net_g.max(0.0);
        let onset_deg = self.bounds.onset_tilt_deg(dispensed_g);
        // The pouring tilt: the roll towards the lip (a pitch tips the contents sideways,
        // towards no lip the profile describes), never more than the true tilt.
        let tilt_deg = tick.pose.tilt_deg().min(tick.pose.roll_deg.abs());
        let flow_certain = tilt_deg >= self.bounds.flow_certain_tilt_deg(dispensed_g);
        // An arm standing still off its command holds the contents still too (a resting
        // pile of granules does not flow at a tilt it has reached): the still reading is
        // the arm's fault, which the stall check names.
        let arm_held = self.previous_pose.is_some_and(|(_, previous)| {
            held_off_command(&tick.pose, &previous, tick.command).is_some()
        });
        if !flow_certain || arm_held {
            // The clock starts when flow becomes certain, not when the value last changed.
            self.unchanged_since = Some((tick.now_s, reading.grams));
        } else if let Some((since_s, grams)) = self.unchanged_since {
            let frozen_s = tick.now_s - since_s;
            if frozen_s >= self.bounds.frozen_after_s {
                return Err(AbortReason::FrozenScale { grams, frozen_s, tilt_deg, onset_deg });
            }
        }
        Ok(())
    }

    /// The arm's report against the container's safe tilt, the envelope and its command.
    pub fn check_arm(&mut self, tick: &TickView) -> Result<(), AbortReason> {
        let pose = tick.pose;
        if pose.to_array().iter().any(|v| !v.is_finite()) {
            return Err(AbortReason::ArmFault { message: format!("reported pose {pose:?}") });
        }
        let limit_deg = self.bounds.safe_tilt_deg;
        let tilt_deg = pose.tilt_deg();
        if tilt_deg > limit_deg + self.limits.tilt_margin_deg {
            return Err(AbortReason::ArmTilt { tilt_deg, limit_deg });
        }
        if let Some((previous_s, previous)) = self.previous_pose {
            let (distance_mm, distance_deg) = pose.distance(&previous);
            let periods = ((tick.now_s - previous_s) / self.period_s).max(1.0);
            if distance_mm > self.limits.pose_jump_mm * periods
                || distance_deg > self.limits.pose_jump_deg * periods
            {
                return Err(AbortReason::ArmPoseJump { distance_mm, distance_deg });
            }
            if pose != previous {
                self.pose_unchanged_since = Some(tick.now_s);
            }
            if let (Some(distance_deg), Some(since_s)) =
                (held_off_command(&pose, &previous, tick.command), self.pose_unchanged_since)
            {
                let stalled_s = tick.now_s - since_s;
                if stalled_s >= self.limits.stall_after_s {
                    return Err(AbortReason::ArmStall { stalled_s, distance_deg });
                }
            }
        } else {
            self.pose_unchanged_since = Some(tick.now_s);
        }
        self.previous_pose = Some((tick.now_s, pose));
        self.check_tracking(tick)?;
        if matches!(tick.phase, Phase::Pour) {
            let (distance_mm, _) = pose.distance(&self.pour_pose);
            let limit_mm = self.envelope_mm + 2.0 * self.limits.tilt_margin_deg + 5.0;
            if distance_mm > limit_mm {
                return Err(AbortReason::ArmWorkspace { distance_mm, limit_mm });
            }
        }
        Ok(())
    }

    /// While pouring and righting: the reported pose stays near its command.
    fn check_tracking(&mut self, tick: &TickView) -> Result<(), AbortReason> {
        let command = tick.command.filter(|_| matches!(tick.phase, Phase::Pour | Phase::Right));
        let Some(command) = command else {
            self.off_command_since = None;
            return Ok(());
        };
        let (distance_mm, distance_deg) = tick.pose.distance(&command);
        if distance_mm <= self.limits.tracking_limit_mm
            && distance_deg <= self.limits.tracking_limit_deg
        {
            self.off_command_since = None;
            return Ok(());
        }
        let since_s = *self.off_command_since.get_or_insert(tick.now_s);
        let lagging_s = tick.now_s - since_s;
        if lagging_s >= self.limits.tracking_after_s {
            return Err(AbortReason::ArmTracking { lagging_s, distance_mm, distance_deg });
        }
        Ok(())
    }

    /// The step's time and mass.
    pub fn check_step(&mut self, tick: &TickView) -> Result<(), AbortReason> {
        let attempt_start_g = *self.attempt_start_g.get_or_insert(tick.dispensed_g);
        let limit_g =
            self.bounds.dispensed_limit_g.max(attempt_start_g + self.bounds.dispensed_margin_g);
        if tick.phase == Phase::Pour {
            if let Some(start_s) = self.pour_start_s {
                if tick.now_s - start_s > self.hard_limit_s {
                    return Err(AbortReason::TimeLimit { limit_s: self.hard_limit_s });
                }
            }
            if tick.dispensed_g > limit_g {
                return Err(AbortReason::Overdispensed { dispensed_g: tick.dispensed_g, limit_g });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ProfileLibrary;

    fn reading(time_s: f64, grams: f64, status: WeightStatus) -> ScaleReading {
        ScaleReading { time_s, grams, status }
    }

    fn bounds(material: &str, container: &str, limits: &SafetyLimits) -> PourBounds {
        let library = ProfileLibrary::builtin().unwrap();
        let scale = ScaleInfo {
            resolution_g: Some(0.01),
            capacity_g: Some(2000.0),
            ..ScaleInfo::UNDECLARED
        };
        PourBounds::from_profiles(
            library.material(material).unwrap(),
            library.container(container).unwrap(),
            200.0,
            20.0,
            0.5,
            scale,
            limits,
        )
    }

    fn monitor(material: &str) -> SafetyMonitor {
        let limits = SafetyLimits::default();
        let mut m =
            SafetyMonitor::new(limits, bounds(material, "A", &limits), Pose::default(), 50.0, 0.1);
        m.start_pour(0.0, 60.0);
        m
    }

    fn tick(phase: Phase, t: f64, r: &ScaleReading, tilt_deg: f64) -> TickView<'_> {
        TickView {
            phase,
            now_s: t,
            reading: r,
            net_g: r.grams,
            dispensed_g: r.grams,
            pose: Pose::default().with_roll_deg(tilt_deg),
            command: Some(Pose::default().with_roll_deg(tilt_deg)),
        }
    }

    #[test]
    fn accepts_a_normal_pour() {
        let mut monitor = monitor("water");
        for i in 0..100 {
            let t = i as f64 * 0.1;
            let r = reading(t, t * 2.0, WeightStatus::Dynamic);
            assert_eq!(monitor.check(&tick(Phase::Pour, t, &r, t * 3.0)), Ok(()));
        }
    }

    #[test]
    fn the_jump_bound_comes_from_the_profiles_and_catches_a_filtered_500_g_spike() {
        let limits = SafetyLimits::default();
        let water = bounds("water", "A", &limits);
        let honey = bounds("honey", "A", &limits);
        let coix = bounds("coix", "A", &limits);
        // The spike: +92.6 g in one tick, under the old fixed 100 g.
        for b in [&water, &honey, &coix] {
            eprintln!(
                "max flow {:.1} g/s, jump bound {:.2} g",
                b.max_flow_g_per_s,
                b.jump_bound_g(0.1)
            );
            assert!(b.jump_bound_g(0.1) < 92.6, "{}", b.max_flow_g_per_s);
            assert!(b.jump_bound_g(0.1) > 1.0, "{}", b.max_flow_g_per_s);
        }
        // A granule's bound holds one avalanche, the largest change a pile makes in a
        // period: almonds from the jar D shed 6 to 14 g at once, and their discharge
        // bound alone allowed 7.1 g (Table II's pours from D tripped on 7.4 to 15.4 g jumps).
        let almonds = bounds("almonds", "D", &limits);
        assert!(almonds.avalanche_g > 8.0, "{}", almonds.avalanche_g);
        assert!(almonds.jump_bound_g(0.1) > 2.0 * almonds.avalanche_g, "{almonds:?}");
        assert!(almonds.jump_bound_g(0.1) < 92.6 && water.avalanche_g == 0.0);
        // A denser liquid carries more mass over the same weir.
        assert!(honey.max_flow_g_per_s > water.max_flow_g_per_s);
        // A narrower opening bounds the flow lower.
        let bottle = bounds("water", "F", &limits);
        eprintln!("bottle water {:.1} g/s", bottle.max_flow_g_per_s);
        assert!(bottle.max_flow_g_per_s < water.max_flow_g_per_s);
        let mut m = monitor("water");
        let r = reading(0.0, 1.0, WeightStatus::Dynamic);
        m.check(&tick(Phase::Pour, 0.0, &r, 30.0)).unwrap();
        let r = reading(0.1, 93.6, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Pour, 0.1, &r, 30.0)),
            Err(AbortReason::ScaleJump { .. })
        ));
    }

    #[test]
    fn flags_stale_overloaded_negative_falling_and_slow_pours() {
        let mut m = monitor("water");
        let r = reading(0.0, 0.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Pour, 2.0, &r, 0.0)),
            Err(AbortReason::StaleScale { .. })
        ));
        let mut m = monitor("water");
        let r = reading(0.0, 0.0, WeightStatus::Overload);
        assert_eq!(m.check(&tick(Phase::Right, 0.0, &r, 0.0)), Err(AbortReason::ScaleRange));
        let mut m = monitor("water");
        let r = reading(0.0, -3.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Settle, 0.0, &r, 0.0)),
            Err(AbortReason::ScaleImpossible { .. })
        ));
        let mut m = monitor("water");
        for (i, g) in [10.0, 12.0, 14.0, 13.0, 11.0, 8.5].iter().enumerate() {
            let t = i as f64 * 0.1;
            let r = reading(t, *g, WeightStatus::Dynamic);
            let out = m.check(&tick(Phase::Pour, t, &r, 40.0));
            assert_eq!(out.is_err(), i == 5, "{i}: {out:?}");
        }
        let mut m = monitor("water");
        let r = reading(61.0, 0.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Pour, 61.0, &r, 0.0)),
            Err(AbortReason::TimeLimit { .. })
        ));
        let mut m = monitor("water");
        for (t, g) in [(0.8, 0.0), (0.9, 20.0)] {
            let r = reading(t, g, WeightStatus::Dynamic);
            m.check(&tick(Phase::Pour, t, &r, 40.0)).unwrap();
        }
        let r = reading(1.0, 31.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Pour, 1.0, &r, 40.0)),
            Err(AbortReason::Overdispensed { .. })
        ));
        // A resumed attempt that starts past the limit may add only the margin.
        let mut m = monitor("water");
        let r = reading(0.0, 35.0, WeightStatus::Dynamic);
        m.check(&tick(Phase::Pour, 0.0, &r, 40.0)).unwrap();
    }

    #[test]
    fn a_frozen_reading_trips_only_while_flow_is_certain() {
        let mut m = monitor("water");
        // Upright, the same value for long: nothing flows, nothing is wrong.
        for i in 0..60 {
            let t = i as f64 * 0.1;
            let r = reading(t, 5.0, WeightStatus::Stable);
            m.check(&tick(Phase::Settle, t, &r, 0.0)).unwrap();
        }
        // Tilted far past the onset from the first tick: frozen after 3 s.
        let mut m = monitor("water");
        let onset = m.bounds().onset_tilt_deg(5.0);
        let tilt = (onset + 20.0).min(85.0);
        let mut tripped = None;
        for i in 60..120 {
            let t = i as f64 * 0.1;
            let r = reading(t, 5.0, WeightStatus::Stable);
            if let Err(e) = m.check(&tick(Phase::Pour, t, &r, tilt)) {
                tripped = Some((t, e));
                break;
            }
        }
        let (t, e) = tripped.expect("never tripped");
        assert!(matches!(e, AbortReason::FrozenScale { .. }), "{e:?}");
        assert!((t - 6.5).abs() < 0.15, "tripped at {t}");
    }

    /// Seconds a healthy simulated balance reads still after flow becomes certain, and the
    /// monitor's verdict over them: `material` in `container` at 80 % of its capacity,
    /// tilted at 5 deg/s (a careful approach) to 12 degrees past the flow-certain tilt and
    /// held until the reading rises.
    fn still_after_certain_flow(material: &str, container: &str) -> (f64, PourBounds, bool) {
        let library = ProfileLibrary::builtin().unwrap();
        let (m, c) = (library.material(material).unwrap(), library.container(container).unwrap());
        let fill_g = 0.8 * c.capacity_ml * m.density_g_per_ml();
        let limits = SafetyLimits::default();
        let scale = ScaleInfo { resolution_g: Some(0.01), ..ScaleInfo::UNDECLARED };
        let bounds = PourBounds::from_profiles(m, c, fill_g, 20.0, 0.5, scale, &limits);
        let station = quama_sim::SimStation::new(quama_sim::SimConfig::default()).unwrap();
        station
            .hold(quama_sim::SourceContainer {
                geometry: crate::run::sim_station::container_geometry(c),
                material: crate::run::sim_station::material_physics(m),
                fill_g,
            })
            .unwrap();
        let home = station.config().home_pose;
        let hold_deg = bounds.flow_certain_tilt_deg(0.0) + 12.0;
        let mut monitor = SafetyMonitor::new(limits, bounds.clone(), Pose::default(), 50.0, 0.1);
        monitor.start_pour(0.0, 60.0);
        let (mut certain_at_s, mut tripped) = (None, false);
        for i in 1..400 {
            let t = i as f64 * 0.1;
            let roll = (5.0 * t).min(hold_deg);
            station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(roll))).unwrap();
            station.advance_to(t);
            let (truth, r) = (station.truth(), station.reading());
            let pose = Pose::default().with_roll_deg(truth.tilt_deg);
            let view = TickView {
                phase: Phase::Pour,
                now_s: t,
                reading: &r,
                net_g: r.grams,
                dispensed_g: r.grams,
                pose,
                command: Some(Pose::default().with_roll_deg(roll)),
            };
            tripped |= monitor.check(&view).is_err();
            if certain_at_s.is_none() && truth.tilt_deg >= bounds.flow_certain_tilt_deg(0.0) {
                certain_at_s = Some(t);
            }
            // Flow for certain: 0.05 g is over twelve standard deviations of the balance's
            // noise (0.004 g), so noise alone does not cross it.
            if r.grams >= 0.05 {
                return (t - certain_at_s.unwrap_or(t), bounds, tripped);
            }
        }
        panic!("{material} from {container}: nothing read in 40 s");
    }

    #[test]
    fn a_viscous_liquid_that_reaches_the_lip_late_is_not_a_frozen_balance() {
        // Glycerol from a full wide bowl (flow certain at about 10 degrees) read nothing
        // for 1.4 s at 21.6 degrees under QuaMa, and the window taken at 30 degrees had
        // tripped it as frozen.
        for (material, container) in
            [("glycerol", "E"), ("honey", "E"), ("honey", "A"), ("glycerol", "A"), ("water", "E")]
        {
            let (still_s, bounds, tripped) = still_after_certain_flow(material, container);
            eprintln!(
                "{material} from {container}: still {still_s:.1} s after certain flow at \
                 {:.1} deg, window {:.2} s",
                bounds.flow_certain_tilt_deg(0.0),
                bounds.frozen_after_s
            );
            assert!(!tripped, "{material} from {container}: tripped a healthy balance");
            assert!(still_s < bounds.frozen_after_s, "{material} from {container}");
        }
    }

    #[test]
    fn a_still_reading_under_an_arm_stalled_tilted_is_the_arms_fault() {
        // Stalled far past the onset on the way upright (a resting pile does not flow
        // there): the stall names it after 1.5 s, not the balance after 0.5 s.
        for material in ["coix", "water"] {
            let mut m = monitor(material);
            let tilt = (m.bounds().flow_certain_tilt_deg(5.0) + 5.0).min(85.0);
            let mut tripped = None;
            for i in 0..40 {
                let t = i as f64 * 0.1;
                let r = reading(t, 5.0, WeightStatus::Dynamic);
                let mut view = tick(Phase::Right, t, &r, tilt);
                view.command = Some(Pose::default());
                if let Err(e) = m.check(&view) {
                    tripped = Some((t, e));
                    break;
                }
            }
            let (t, e) = tripped.expect("never tripped");
            assert!(matches!(e, AbortReason::ArmStall { .. }), "{material}: {e:?}");
            assert!((t - 1.5).abs() < 0.15, "{material}: tripped at {t}");
        }
    }

    #[test]
    fn flow_is_certain_once_a_fill_short_by_its_uncertainty_stands_above_the_lip() {
        let limits = SafetyLimits::default();
        for (material, fill_g) in [("water", 200.0), ("coix", 200.0)] {
            let b = bounds(material, "A", &limits);
            let onset = b.onset_tilt_deg(0.0);
            let certain = b.flow_certain_tilt_deg(0.0);
            // 5 % of 200 g plus 2 g above the lip: some degrees, not the old fixed 10.
            let short_ml = 12.0 / b.density_g_per_ml;
            let expected = b.lip.onset_tilt_deg(fill_g / b.density_g_per_ml - short_ml);
            eprintln!("{material}: onset {onset:.2} deg, flow certain {certain:.2} deg");
            assert!(certain > onset + 1.0 && certain < onset + 10.0, "{onset} {certain}");
            assert!((certain - expected - b.repose_deg).abs() < 1e-9);
            // What has been poured leaves less to flow: both tilts rise.
            assert!(b.flow_certain_tilt_deg(50.0) > certain);
            assert_eq!(b.flow_certain_tilt_deg(fill_g), f64::INFINITY);
        }
        // Frozen at 3 g, held 1 degree short of certain flow for long: no trip; past it,
        // after the frozen window.
        let mut m = monitor("water");
        let certain = m.bounds().flow_certain_tilt_deg(3.0);
        for i in 0..50 {
            let t = i as f64 * 0.1;
            let r = reading(t, 3.0, WeightStatus::Dynamic);
            m.check(&tick(Phase::Pour, t, &r, certain - 1.0)).unwrap();
        }
        let mut tripped = None;
        for i in 50..70 {
            let t = i as f64 * 0.1;
            let r = reading(t, 3.0, WeightStatus::Dynamic);
            if let Err(e) = m.check(&tick(Phase::Pour, t, &r, certain + 0.5)) {
                tripped = Some(t);
                assert!(matches!(e, AbortReason::FrozenScale { .. }), "{e:?}");
                break;
            }
        }
        let t = tripped.expect("never tripped");
        assert!((t - 5.5).abs() < 0.15, "tripped at {t}");
    }

    #[test]
    fn a_late_report_may_have_moved_as_far_as_its_time_allows() {
        // Righting at 180 deg/s: 27 degrees is 0.15 s of it, a jump only within 0.1 s.
        let from = |m: &mut SafetyMonitor| {
            let r = reading(0.0, 0.0, WeightStatus::Dynamic);
            m.check(&tick(Phase::Right, 0.0, &r, 40.0)).unwrap();
        };
        let mut m = monitor("water");
        from(&mut m);
        let r = reading(0.15, 0.0, WeightStatus::Dynamic);
        m.check(&tick(Phase::Right, 0.15, &r, 13.0)).unwrap();
        let mut m = monitor("water");
        from(&mut m);
        let r = reading(0.1, 0.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Right, 0.1, &r, 13.0)),
            Err(AbortReason::ArmPoseJump { .. })
        ));
        // Late or not, a report past what the time allows is still a jump.
        let mut m = monitor("water");
        from(&mut m);
        let r = reading(0.15, 0.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Right, 0.15, &r, -5.0)),
            Err(AbortReason::ArmPoseJump { .. })
        ));
    }

    #[test]
    fn flags_tilt_past_safe_pose_jumps_and_stalls() {
        let mut m = monitor("water");
        let r = reading(0.0, 0.0, WeightStatus::Dynamic);
        let safe = m.bounds().safe_tilt_deg;
        assert!(matches!(
            m.check(&tick(Phase::Pour, 0.0, &r, safe + 5.0)),
            Err(AbortReason::ArmTilt { .. })
        ));
        let mut m = monitor("water");
        m.check(&tick(Phase::Pour, 0.0, &r, 10.0)).unwrap();
        let r1 = reading(0.1, 0.0, WeightStatus::Dynamic);
        assert!(matches!(
            m.check(&tick(Phase::Pour, 0.1, &r1, 50.0)),
            Err(AbortReason::ArmPoseJump { .. })
        ));
        let mut m = monitor("water");
        let mut stalled = None;
        for i in 0..40 {
            let t = i as f64 * 0.1;
            let r = reading(t, 0.0, WeightStatus::Dynamic);
            let mut view = tick(Phase::Approach, t, &r, 10.0);
            view.command = Some(Pose::default());
            if let Err(e) = m.check(&view) {
                stalled = Some((t, e));
                break;
            }
        }
        let (t, e) = stalled.expect("a stall was not caught");
        assert!(matches!(e, AbortReason::ArmStall { .. }) && (t - 1.5).abs() < 0.15, "{t} {e:?}");
    }

    #[test]
    fn an_arm_that_follows_far_behind_for_long_trips_and_a_brief_gap_does_not() {
        // Moving at 2 deg/s towards a command 5 to 12 deg ahead: tracking, after 2 s.
        let mut m = monitor("water");
        let mut tripped = None;
        for i in 0..60 {
            let t = i as f64 * 0.1;
            let r = reading(t, 0.0, WeightStatus::Dynamic);
            let mut view = tick(Phase::Pour, t, &r, 10.0 + 2.0 * t);
            view.command = Some(Pose::default().with_roll_deg(22.0 + 3.0 * t));
            if let Err(e) = m.check(&view) {
                tripped = Some((t, e));
                break;
            }
        }
        let (t, e) = tripped.expect("a lagging arm was not caught");
        assert!(
            matches!(e, AbortReason::ArmTracking { .. }) && (t - 2.0).abs() < 0.15,
            "{t} {e:?}"
        );
        // A 30 degree step closed at 60 deg/s: half a second off its command, no trip.
        let mut m = monitor("water");
        for i in 0..30 {
            let t = i as f64 * 0.1;
            let r = reading(t, 0.0, WeightStatus::Dynamic);
            let mut view = tick(Phase::Right, t, &r, (30.0 - 60.0 * t).max(0.0));
            view.command = Some(Pose::default());
            m.check(&view).unwrap();
        }
        // Approaching, the pose may be far from its command for long (the stall check
        // covers an arm that does not move at all).
        let mut m = monitor("water");
        for i in 0..50 {
            let t = i as f64 * 0.1;
            let r = reading(t, 0.0, WeightStatus::Dynamic);
            let mut view = tick(Phase::Approach, t, &r, 0.0);
            view.pose.x_mm = 300.0 - 20.0 * t;
            view.command = Some(Pose::default());
            m.check(&view).unwrap();
        }
    }
}
