//! The shipped learned models as controllers use them: where the weight files live, loading
//! them with their SHA-256 for the audit trail, and the skill policy's observation built
//! from a pour's history. Shared by `bc` (the policy alone) and the QuaMa controller
//! (policy, QPM and MPAR).
//!
//! File names in a weights folder (`quama-dose train` writes them, each with a
//! `.card.json` and `.card.md` beside it):
//!
//! - `policy_liquid.safetensors` (ACT head) and `policy_granule.safetensors` (diffusion
//!   head), goal-weighted; `policy_liquid_vanilla.safetensors` and
//!   `policy_granule_vanilla.safetensors`, plain BC, for the ablation;
//! - `qpm_delta.safetensors` and `qpm_absolute.safetensors` (ablation);
//! - `quama.json`, the QuaMa controller's configuration (`super::quama::QuamaConfig`),
//!   optional;
//! - `granule_shake.json`, the shake BC and QuaMa add to a granular pour for granule
//!   policies trained without it (`super::shake::GranuleShake`), optional;
//! - `liquid_tilt.json`, the bounds BC and QuaMa put on a liquid pour's tilt near the
//!   onset and in a gush (`super::liquid_tilt::LiquidTilt`), optional.

use quama_models::files::{read_capped, read_text_capped, MAX_JSON_BYTES, MAX_WEIGHTS_BYTES};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{Hand, PolicyObservation, SkillPolicy, POSE_DIM};
use quama_models::qpm::{load_qpm, Qpm, QpmVariant};

use super::liquid_tilt::LiquidTilt;
use super::onset::flow_onset_tilt_deg;
use super::shake::{GranuleRestart, GranuleShake};
use super::{
    elapsed_s, ControlError, Decision, Observation, PourContext, PourHistory, WeightsHash,
};

/// The repository's `models/weights`, resolved at build time so that `cargo run` on a fresh
/// clone finds the shipped weights from any working directory.
pub const DEFAULT_WEIGHTS_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights");

/// The default weights folder as a path.
pub fn default_weights_dir() -> PathBuf {
    PathBuf::from(DEFAULT_WEIGHTS_DIR)
}

/// Grams on the balance that mean the first drops or grains landed (the demonstrator's
/// flow threshold).
pub const FLOW_SEEN_G: f64 = 0.05;

/// The optional JSON file `file` in the weights folder `dir`, parsed and checked, with its
/// path; none when there is no such file. An error names the file (with the line and
/// column when it does not parse) and, for a parse error, `fields`: the fields it may
/// hold and how to do without it.
pub fn load_json_beside<T: DeserializeOwned>(
    dir: &Path,
    file: &str,
    fields: &str,
    validate: impl FnOnce(&T) -> Result<(), &'static str>,
) -> Result<Option<(T, PathBuf)>, ControlError> {
    let path = dir.join(file);
    let text = match read_text_capped(&path, MAX_JSON_BYTES) {
        Ok(text) => text,
        Err(e) if e.is_not_found() => return Ok(None),
        Err(e) => return Err(ControlError::Model(format!("{}: {e}", path.display()))),
    };
    let value: T = serde_json::from_str(&text).map_err(|e| {
        ControlError::Model(format!(
            "{}:{}:{}: {e} ({fields})",
            path.display(),
            e.line(),
            e.column()
        ))
    })?;
    validate(&value).map_err(|e| ControlError::Model(format!("{}: {e}", path.display())))?;
    Ok(Some((value, path)))
}

/// Which skill-policy training the weights come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyVariant {
    /// Goal-aware weighted BC (Eq. 4 and 5): what ships.
    Weighted,
    /// Plain BC, for the ablation.
    Vanilla,
}

/// Which training each material class's skill policy comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyVariants {
    #[serde(default = "weighted")]
    pub liquid: PolicyVariant,
    #[serde(default = "weighted")]
    pub granule: PolicyVariant,
}

fn weighted() -> PolicyVariant {
    PolicyVariant::Weighted
}

impl PolicyVariants {
    /// The same variant for liquids and granules.
    pub fn both(variant: PolicyVariant) -> Self {
        PolicyVariants { liquid: variant, granule: variant }
    }
}

impl Default for PolicyVariants {
    /// The paper's: goal-weighted for both.
    fn default() -> Self {
        Self::both(PolicyVariant::Weighted)
    }
}

/// Whether the policy pours a liquid (ACT head) or a granule (diffusion head).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaterialKind {
    Liquid,
    Granule,
}

impl MaterialKind {
    pub fn of(context: &PourContext) -> Self {
        if context.granular() {
            MaterialKind::Granule
        } else {
            MaterialKind::Liquid
        }
    }
}

/// The file name of a skill policy's weights.
pub fn policy_file(kind: MaterialKind, variant: PolicyVariant) -> &'static str {
    match (kind, variant) {
        (MaterialKind::Liquid, PolicyVariant::Weighted) => "policy_liquid.safetensors",
        (MaterialKind::Granule, PolicyVariant::Weighted) => "policy_granule.safetensors",
        (MaterialKind::Liquid, PolicyVariant::Vanilla) => "policy_liquid_vanilla.safetensors",
        (MaterialKind::Granule, PolicyVariant::Vanilla) => "policy_granule_vanilla.safetensors",
    }
}

/// The file name of a QPM's weights.
pub fn qpm_file(variant: QpmVariant) -> &'static str {
    match variant {
        QpmVariant::Delta => "qpm_delta.safetensors",
        QpmVariant::Absolute => "qpm_absolute.safetensors",
    }
}

/// Reads a weight file's bytes for its hash, with an error naming the file and the fix.
fn hash_file(path: &Path) -> Result<WeightsHash, ControlError> {
    let bytes = read_capped(path, MAX_WEIGHTS_BYTES).map_err(|e| {
        ControlError::Model(format!(
            "cannot read the weights: {e} (train them with `quama-dose train --data DIR`, \
             or point --weights at a folder holding them)"
        ))
    })?;
    Ok(WeightsHash::of_bytes(path.display().to_string(), &bytes))
}

/// One skill policy with its weights' hash.
pub struct LoadedPolicy {
    pub policy: SkillPolicy,
    /// Holds the variables the policy was built from.
    _varmap: VarMap,
    pub hash: WeightsHash,
}

impl LoadedPolicy {
    pub fn load(path: &Path) -> Result<Self, ControlError> {
        let hash = hash_file(path)?;
        let (policy, varmap) = SkillPolicy::load(path, &Device::Cpu)
            .map_err(|e| ControlError::Model(format!("{}: {e}", path.display())))?;
        Ok(LoadedPolicy { policy, _varmap: varmap, hash })
    }

    /// The policy's observation at the latest tick of `history`.
    pub fn observation(
        &self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<PolicyObservation, ControlError> {
        policy_observation(
            history,
            context,
            self.policy.config().history_deltas,
            self.policy.largest_target_g(),
        )
    }
}

/// The liquid and granule skill policies.
pub struct LearnedPolicies {
    pub variants: PolicyVariants,
    pub liquid: LoadedPolicy,
    pub granule: LoadedPolicy,
    /// The shake the granule policies want added (`granule_shake.json`), if any.
    pub granule_shake: Option<GranuleShake>,
    /// The bounds on a liquid pour's tilt (`liquid_tilt.json`), if any.
    pub liquid_tilt: Option<LiquidTilt>,
}

impl LearnedPolicies {
    /// Loads both policies of `variant` from `dir`.
    pub fn load(dir: &Path, variant: PolicyVariant) -> Result<Self, ControlError> {
        Self::load_each(dir, PolicyVariants::both(variant))
    }

    /// Loads each material class's policy of its own variant from `dir`.
    pub fn load_each(dir: &Path, variants: PolicyVariants) -> Result<Self, ControlError> {
        let file = |kind, variant| dir.join(policy_file(kind, variant));
        Ok(LearnedPolicies {
            variants,
            liquid: LoadedPolicy::load(&file(MaterialKind::Liquid, variants.liquid))?,
            granule: LoadedPolicy::load(&file(MaterialKind::Granule, variants.granule))?,
            granule_shake: GranuleShake::load_beside(dir)?,
            liquid_tilt: LiquidTilt::load_beside(dir)?,
        })
    }

    /// The shake to add to this pour, if it is granular and the policies want one.
    pub fn shake_for(&self, context: &PourContext) -> Option<GranuleShake> {
        self.granule_shake.filter(|_| context.granular())
    }

    /// The bounds on this pour's tilt, if it is a liquid and the weights ask for them.
    pub fn liquid_tilt_for(&self, context: &PourContext) -> Option<LiquidTilt> {
        self.liquid_tilt.filter(|_| !context.granular())
    }

    /// The policy for this pour's material.
    pub fn for_pour(&self, context: &PourContext) -> &LoadedPolicy {
        match MaterialKind::of(context) {
            MaterialKind::Liquid => &self.liquid,
            MaterialKind::Granule => &self.granule,
        }
    }

    /// Both files' hashes, for the audit trail.
    pub fn weights(&self) -> Vec<WeightsHash> {
        vec![self.liquid.hash.clone(), self.granule.hash.clone()]
    }
}

/// A QPM with its weights' hash.
pub struct LoadedQpm {
    pub qpm: Qpm,
    pub varmap: VarMap,
    pub hash: WeightsHash,
}

impl LoadedQpm {
    pub fn load(dir: &Path, variant: QpmVariant) -> Result<Self, ControlError> {
        let path = dir.join(qpm_file(variant));
        let hash = hash_file(&path)?;
        let (qpm, varmap) = load_qpm(&path, &Device::Cpu)
            .map_err(|e| ControlError::Model(format!("{}: {e}", path.display())))?;
        Ok(LoadedQpm { qpm, varmap, hash })
    }
}

/// A pose as the networks take it (f32, x y z mm, roll pitch yaw deg).
pub fn pose_f32(pose: &quama_station::Pose) -> [f32; POSE_DIM] {
    pose.to_array().map(|v| v as f32)
}

/// A pose in this pour's frame (relative to the upright pose where it began), as the
/// networks were trained on it ([`quama_models::demo::to_pour_frame`]).
pub fn in_pour_frame(pose: &quama_station::Pose, context: &PourContext) -> [f32; POSE_DIM] {
    quama_models::demo::to_pour_frame(&pose_f32(pose), &pose_f32(&context.start_pose))
}

/// A pose the networks proposed in this pour's frame, back at the station.
pub fn at_station(relative: &[f32; POSE_DIM], context: &PourContext) -> quama_station::Pose {
    let absolute = quama_models::demo::from_pour_frame(relative, &pose_f32(&context.start_pose));
    quama_station::Pose::from_array(absolute.map(f64::from))
}

/// The skill policy's observation at the latest tick: pose, quantity, target, the last
/// `history_deltas` quantity changes and the last two commands, as the demonstrations were
/// recorded, seen through the goal window ([`GoalWindow`]).
pub fn policy_observation(
    history: &PourHistory,
    context: &PourContext,
    history_deltas: usize,
    largest_target_g: f32,
) -> Result<PolicyObservation, ControlError> {
    let latest = history
        .latest()
        .ok_or_else(|| ControlError::Unsupported("an empty pour history".into()))?;
    let window = GoalWindow::new(context.target_g, f64::from(largest_target_g));
    let quantities: Vec<f32> =
        history.observations.iter().map(|o| window.quantity_g(o.quantity_g) as f32).collect();
    let remaining_g = context.fill_g - latest.quantity_g;
    let onset_deg = flow_onset_tilt_deg(&context.material, &context.container, remaining_g);
    let mut commands = history.actions.iter().rev().map(pose_f32);
    let (last, before) = (commands.next(), commands.next());
    let hand = Hand::from_commands(&pose_f32(&latest.pose), last.as_ref(), before.as_ref());
    PolicyObservation::from_history(
        in_pour_frame(&latest.pose, context),
        window.target_g as f32,
        &quantities,
        history_deltas,
        onset_deg as f32,
        hand,
    )
    .map_err(|e| ControlError::Model(e.to_string()))
}

/// How a pour larger than any the policy was trained on looks to it: as its largest
/// trained pour, whose first grams are held back until only that much is left. Quantity
/// and its changes read 0 g until the remainder is the largest target, then climb as in
/// a pour it knows. Without it, the policy given a target outside its training (200 g of
/// milk, trained on 10 to 30 g) holds the container upright and pours nothing; the delta
/// QPM needs no window, as it sees only changes of the quantity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalWindow {
    /// Grams held back before the policy sees any.
    pub offset_g: f64,
    /// The target the policy sees, g.
    pub target_g: f64,
}

impl GoalWindow {
    pub fn new(target_g: f64, largest_target_g: f64) -> Self {
        // Under a balance digit it is the stored scale's rounding, not a larger pour.
        let offset_g = Some(target_g - largest_target_g).filter(|g| *g >= 0.01).unwrap_or(0.0);
        GoalWindow { offset_g, target_g: target_g - offset_g }
    }

    /// A quantity as the policy sees it, g (unchanged when nothing is held back).
    pub fn quantity_g(&self, quantity_g: f64) -> f64 {
        if self.offset_g > 0.0 {
            (quantity_g - self.offset_g).max(0.0)
        } else {
            quantity_g
        }
    }
}

/// What a learned controller does before it asks its models.
pub(crate) enum Gate {
    /// Decided without them.
    Decided(Decision),
    /// Ask them, at this observation.
    Ask(Observation),
}

/// The rule the learned controllers share: before the first observation, move to the start
/// pose; stop a control period before the time budget ends (so the righting command goes
/// out within it) or once the target is reached; otherwise ask the models.
pub(crate) fn gate(
    history: &PourHistory,
    context: &PourContext,
    start_s: &mut Option<f64>,
) -> Gate {
    let Some(latest) = history.latest().copied() else {
        return Gate::Decided(Decision::Move(context.start_pose));
    };
    if elapsed_s(start_s, &latest) >= context.time_budget_s - context.period_s
        || latest.quantity_g >= context.target_g
    {
        return Gate::Decided(Decision::Stop);
    }
    Gate::Ask(latest)
}

/// How long the reading must have stood still for a pour to count as settled or stalled, s.
const STALL_WINDOW_S: f64 = 1.0;
/// What "stood still" allows over that window, g (a few balance steps of noise).
const STALL_RISE_G: f64 = 0.05;
/// A pour settled this close below its target ends; further below, it pours again, g.
/// Chosen on the tuning trials (seed 1000): 0.3 and 0.5 g gave the same Table I.
pub const RESTART_SHORT_G: f64 = 0.3;
/// How far the chunk must climb over its length for the policy to count as still
/// approaching, deg.
const STALL_CLIMB_DEG: f32 = 1.0;
/// Windows of stillness after which a pour whose executed tilt has not climbed restarts,
/// whatever its chunk proposes.
const HELD_WINDOWS: usize = 2;
/// A stalled pour within this of the estimated onset counts as at it, deg.
const AT_ONSET_DEG: f32 = 1.0;
/// The tilt rate of a restart over its last [`RESTART_EASE_DEG`] to the onset, deg/s.
const RESTART_RATE_DEG_PER_S: f32 = 10.0;
/// The tilt rate of a restart further under the onset, deg/s: the PD baseline's approach
/// rate. A restart comes after a stop that righted the container, often with 5 s or less
/// of the budget left, and climbing back at 10 deg/s all the way spent 4 s of it.
/// Chosen on the tuning trials (seeds 1000 and 2000, the mean of Table I's and Table II's
/// QuaMa liquid MAE): 30 deg/s easing 6 deg under the onset 0.658 g, easing 3 deg under it
/// 0.670 g, 30 deg/s all the way 0.690 g, 10 deg/s all the way 0.702 g.
const RESTART_FAR_RATE_DEG_PER_S: f32 = 30.0;
/// Where a restart eases to [`RESTART_RATE_DEG_PER_S`], deg under the onset.
const RESTART_EASE_DEG: f32 = 6.0;
/// The tilt rate of a restart past the estimated onset, deg/s: the demonstrator's creep
/// towards a flow that has not yet come (the estimate errs with the fill, and honey's
/// surface arrives late).
const RESTART_CREEP_DEG_PER_S: f32 = 3.0;

/// The end of a learned pour. The controllers' own stop rules (QuaMa's predicted
/// righting, BC's righting chunk near the goal) fire while liquid is still on its way,
/// and the QPM's drain-down prediction errs both ways, so a stop rule rights the container
/// and waits for the reading to stand still before the pour ends: within
/// [`RESTART_SHORT_G`] of the target (or over it) it ends; further short, the pour goes
/// on, and [`restart_if_stalled`] tilts it back to the onset. Measured on Table I's
/// tuning trials (seed 1000) with QuaMa: liquids 2.097 -> 1.804 g, water 10 g
/// 0.897 -> 0.440 g, 30 g 2.141 -> 0.969 g; mean pour 10.8 -> 13.2 s.
#[derive(Debug, Default, Clone)]
pub(crate) struct Finish {
    settling: bool,
}

impl Finish {
    pub fn reset(&mut self) {
        self.settling = false;
    }

    /// What the end of the pour decides this tick, given the controller's own stop rule,
    /// or `None` to let the controller pour.
    pub fn decide(
        &mut self,
        stop_rule: bool,
        history: &PourHistory,
        context: &PourContext,
    ) -> Option<Decision> {
        self.settling |= stop_rule;
        if !self.settling {
            return None;
        }
        if !reading_still(history, context) {
            return Some(Decision::Move(context.start_pose));
        }
        let quantity_g = history.latest().map_or(0.0, |o| o.quantity_g);
        if context.target_g - quantity_g <= RESTART_SHORT_G {
            return Some(Decision::Stop);
        }
        self.settling = false;
        None
    }
}

/// Restarts a stalled liquid pour: a learned policy that rights the container short of
/// the target often holds it there until the budget runs out, because no demonstration
/// shows a second approach and a refinement a few degrees wide cannot reach the onset from
/// there. When the reading has stood still for [`STALL_WINDOW_S`], the pour is more than
/// [`RESTART_SHORT_G`] short and the chunk does not climb (or, still for two windows, the
/// executed tilt has not: [`held_still`]), its tilt becomes a climb at
/// [`RESTART_FAR_RATE_DEG_PER_S`], easing to [`RESTART_RATE_DEG_PER_S`] over the last
/// [`RESTART_EASE_DEG`], up to the onset, or, at the onset already, a creep at
/// [`RESTART_CREEP_DEG_PER_S`] beyond it (MPAR may add to it, never take it back). A reading
/// that rises, but too slowly to finish within the budget ([`too_slow_to_finish`]), gets
/// that creep from the tilt it is at, as the least the chunk climbs. A granular pour
/// restarts only when `granule_shake.json` says how ([`GranuleRestart`]), from stillness
/// and, when it asks, from a trickle too slow to finish, at its slow rate: after an
/// avalanche the policy often holds the tilt the pile has just fallen back from, degrees
/// under the next one, until the budget runs out. It climbs fast to a
/// few degrees under the onset, then slowly enough for the shaken pile to creep. Without
/// the file granules are left alone: a liquid's rates set off an avalanche. Returns
/// whether it restarted.
pub fn restart_if_stalled(
    chunk: &mut [[f32; POSE_DIM]],
    obs: &PolicyObservation,
    history: &PourHistory,
    context: &PourContext,
    granule_restart: Option<&GranuleRestart>,
) -> bool {
    let Some(latest) = history.latest() else { return false };
    if context.target_g - latest.quantity_g <= RESTART_SHORT_G {
        return false;
    }
    let still = reading_still(history, context);
    // A granular pour restarts from stillness, or from a trickle too slow when the file
    // asks: tipping a creeping pile faster than its slow rate sets off an avalanche.
    let (ease_deg, near_rate_deg_per_s, creep_deg_per_s, moving) = if !context.granular() {
        let moving = too_slow_to_finish(history, context, 0.0);
        (RESTART_EASE_DEG, RESTART_RATE_DEG_PER_S, RESTART_CREEP_DEG_PER_S, moving)
    } else if let Some(r) = granule_restart {
        let moving = r.when_too_slow && too_slow_to_finish(history, context, r.too_slow_margin_s);
        (r.ease_deg as f32, r.rate_deg_per_s as f32, r.rate_deg_per_s as f32, moving)
    } else {
        return false;
    };
    if !(still || moving) {
        return false;
    }
    let (roll_now, onset) = (obs.pose[3], obs.onset_tilt_deg);
    let climb = chunk.last().map_or(0.0, |a| a[3] - roll_now);
    if still && climb >= STALL_CLIMB_DEG && !held_still(history, context) {
        return false;
    }
    // Below the onset, climb to it; at it with nothing flowing, the estimate was low:
    // creep on until the flow comes. A flow that is only too slow creeps on from where it
    // is: it flows already, and a fast climb into a lagging liquid overshoots.
    let (rate_deg_per_s, ceiling_deg) = if still && roll_now < onset - AT_ONSET_DEG {
        (near_rate_deg_per_s, onset)
    } else {
        (creep_deg_per_s, context.max_tilt_deg as f32)
    };
    let period_s = context.period_s as f32;
    let mut roll_deg = roll_now;
    // Never below the policy's own tilt at a step.
    for action in chunk.iter_mut() {
        let far = still && roll_deg < onset - ease_deg;
        let rate = if far { RESTART_FAR_RATE_DEG_PER_S } else { rate_deg_per_s };
        roll_deg = (roll_deg + rate * period_s).min(ceiling_deg);
        action[3] = roll_deg.max(action[3]);
    }
    true
}

/// Whether the reading has stood still for [`HELD_WINDOWS`] windows while the arm's tilt
/// climbed less than [`STALL_CLIMB_DEG`]: a chunk that ends a degree higher each tick, but
/// whose first pose (the one executed) does not climb, holds the tilt as surely as a flat
/// one. Traced on the tuning trials: 40 g of water from the bowl E stood at 28.5 g and
/// 4 degrees for 14 s, 11.5 g short, while every chunk climbed a degree over its length.
fn held_still(history: &PourHistory, context: &PourContext) -> bool {
    let obs = &history.observations;
    let window_ticks = (STALL_WINDOW_S / context.period_s).round() as usize;
    let back = obs.len().checked_sub(HELD_WINDOWS * window_ticks + 1);
    let (Some(then), Some(now)) = (back.map(|i| &obs[i]), obs.last()) else { return false };
    let roll_deg = |pose: &quama_station::Pose| in_pour_frame(pose, context)[3];
    let still = (0..HELD_WINDOWS).all(|windows_back| {
        window_rise(history, context, windows_back)
            .is_some_and(|(rise_g, _)| rise_g <= STALL_RISE_G)
    });
    still && roll_deg(&now.pose) - roll_deg(&then.pose) < STALL_CLIMB_DEG
}

/// The reading's rise over the [`STALL_WINDOW_S`] that ended `windows_back` windows ago,
/// grams, and how long that window lasted, seconds; `None` before the history is that long.
fn window_rise(
    history: &PourHistory,
    context: &PourContext,
    windows_back: usize,
) -> Option<(f64, f64)> {
    let window_ticks = (STALL_WINDOW_S / context.period_s).round() as usize;
    let n = history.observations.len();
    let at = |back: usize| n.checked_sub(back + 1).map(|i| &history.observations[i]);
    let end = at(windows_back * window_ticks)?;
    let start = at((windows_back + 1) * window_ticks)?;
    Some((end.quantity_g - start.quantity_g, end.time_s - start.time_s))
}

/// Whether the reading has risen by at most [`STALL_RISE_G`] over the last
/// [`STALL_WINDOW_S`].
pub fn reading_still(history: &PourHistory, context: &PourContext) -> bool {
    window_rise(history, context, 0).is_some_and(|(rise_g, _)| rise_g <= STALL_RISE_G)
}

/// Whether the flow of the last [`STALL_WINDOW_S`], no faster than the one before it and
/// kept up for the rest of the time budget, would not reach the target: a policy that
/// eased a viscous pour back to a trickle (honey from jar D: 0.3 g/s, 4.9 g short with 5 s
/// left) would otherwise run out of time as surely as one that stopped.
fn too_slow_to_finish(history: &PourHistory, context: &PourContext, margin_s: f64) -> bool {
    let (Some(first), Some(latest), Some((rise_g, window_s)), Some((rise_before_g, _))) = (
        history.observations.first(),
        history.latest(),
        window_rise(history, context, 0),
        window_rise(history, context, 1),
    ) else {
        return false;
    };
    // A flow still gathering pace (it has just begun) is not judged on its first second.
    if rise_g > rise_before_g {
        return false;
    }
    let left_s = context.time_budget_s - margin_s - (latest.time_s - first.time_s);
    rise_g / window_s * left_s < context.target_g - latest.quantity_g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::language::budget::default_time_limit_s;
    use crate::run::control::quama::QuamaController;
    use crate::run::control::test_context as context;
    use crate::run::control::test_history as history;
    use crate::run::control::Controller;
    use crate::run::eval::{run_trial, Trial};
    use crate::run::executor::{ExecutorConfig, TickRecord};
    use crate::ProfileLibrary;

    fn observation(h: &PourHistory, ctx: &PourContext) -> PolicyObservation {
        policy_observation(h, ctx, 5, 30.0).unwrap()
    }

    #[test]
    fn a_pour_larger_than_any_trained_shows_the_policy_its_last_part_only() {
        let window = GoalWindow::new(200.0, 30.0);
        assert_eq!((window.offset_g, window.target_g), (170.0, 30.0));
        assert_eq!(window.quantity_g(100.0), 0.0);
        assert_eq!(window.quantity_g(185.0), 15.0);
        // Within the training, and at its largest target up to the stored scale's rounding,
        // the policy sees the pour as it is (a reading a hair below zero included).
        for (target, largest) in [(20.0, 30.0), (30.0, 29.999_998)] {
            let window = GoalWindow::new(target, largest);
            assert_eq!((window.offset_g, window.target_g), (0.0, target));
            assert_eq!(window.quantity_g(-0.01), -0.01);
        }
        let mut ctx = context("water");
        ctx.target_g = 100.0;
        let obs = observation(&history(&[69.0, 70.0, 72.0], 40.0), &ctx);
        assert_eq!((obs.target_g, obs.quantity_g), (30.0, 2.0));
        assert_eq!(&obs.quantity_deltas_g[..3], &[2.0, 0.0, 0.0]);
    }

    #[test]
    fn a_still_short_liquid_pour_below_the_onset_is_tilted_back_towards_it() {
        let ctx = context("water");
        let still = history(&[15.0; 12], 10.0);
        let obs = observation(&still, &ctx);
        assert!(obs.onset_tilt_deg > 20.0, "{}", obs.onset_tilt_deg);
        let holding = vec![obs.pose; 8];
        let mut chunk = holding.clone();
        assert!(restart_if_stalled(&mut chunk, &obs, &still, &ctx, None));
        let rolls: Vec<f32> = chunk.iter().map(|a| a[3]).collect();
        // 3 deg a tick (30 deg/s) from 10 deg, 1 deg a tick over the last 6 to the onset.
        let mut expected = 10.0;
        for roll in &rolls {
            let step = if expected < obs.onset_tilt_deg - 6.0 { 3.0 } else { 1.0 };
            expected = (expected + step).min(obs.onset_tilt_deg);
            assert!((roll - expected).abs() < 1e-4, "{rolls:?}, onset {}", obs.onset_tilt_deg);
        }
        assert!((rolls[0] - 13.0).abs() < 1e-4, "{rolls:?}");
        // Not while the reading rises fast enough to finish in the budget (0.6 g in the
        // last second, 13.9 s left, 4.4 g to go), nor within RESTART_SHORT_G of the target,
        // nor while the policy climbs by itself, nor for granules without a restart of
        // their own.
        let mut rising: Vec<f64> = vec![15.0; 12];
        rising[11] = 15.6;
        let mut chunk = holding.clone();
        assert!(!restart_if_stalled(&mut chunk, &obs, &history(&rising, 10.0), &ctx, None));
        let near = history(&[19.8; 12], 10.0);
        assert!(!restart_if_stalled(&mut chunk, &observation(&near, &ctx), &near, &ctx, None));
        let mut climbing = holding.clone();
        climbing[7][3] += 2.0;
        assert!(!restart_if_stalled(&mut climbing, &obs, &still, &ctx, None));
        let coix = context("coix");
        let grains = observation(&still, &coix);
        assert!(!restart_if_stalled(&mut chunk, &grains, &still, &coix, None));
        assert_eq!(chunk, holding);
    }

    #[test]
    fn a_pour_held_still_for_two_seconds_restarts_whatever_its_chunk_proposes() {
        let ctx = context("water");
        // Every chunk ends 2 deg higher, but the tilt executed (its first pose) holds.
        let climbing_chunk = |obs: &PolicyObservation| {
            let mut chunk = vec![obs.pose; 8];
            chunk[7][3] += 2.0;
            chunk
        };
        let one_second = history(&[15.0; 12], 10.0);
        let obs = observation(&one_second, &ctx);
        assert!(!restart_if_stalled(&mut climbing_chunk(&obs), &obs, &one_second, &ctx, None));
        let two_seconds = history(&[15.0; 22], 10.0);
        let obs = observation(&two_seconds, &ctx);
        let mut chunk = climbing_chunk(&obs);
        assert!(restart_if_stalled(&mut chunk, &obs, &two_seconds, &ctx, None));
        assert!((chunk[0][3] - 13.0).abs() < 1e-4, "{chunk:?}");
        // A reading that rose in the second before last has not been still for two.
        let mut rose = vec![14.0; 11];
        rose.extend([15.0; 11]);
        let h = history(&rose, 10.0);
        let obs = observation(&h, &ctx);
        assert!(!restart_if_stalled(&mut climbing_chunk(&obs), &obs, &h, &ctx, None));
    }

    #[test]
    fn a_still_short_granular_pour_climbs_fast_then_slowly_when_the_shake_file_says_how() {
        let coix = context("coix");
        let restart = GranuleRestart {
            ease_deg: 5.0,
            rate_deg_per_s: 0.5,
            when_too_slow: false,
            too_slow_margin_s: 0.0,
        };
        let below = history(&[8.0; 12], 30.0);
        let obs = observation(&below, &coix);
        let onset = obs.onset_tilt_deg;
        assert!(onset > 45.0, "{onset}");
        let mut chunk = vec![obs.pose; 8];
        assert!(restart_if_stalled(&mut chunk, &obs, &below, &coix, Some(&restart)));
        // 3 deg a tick (30 deg/s) from 30 deg, 0.05 deg a tick over the last 5 deg.
        let mut expected = 30.0;
        for roll in chunk.iter().map(|a| a[3]) {
            expected = (expected + if expected < onset - 5.0 { 3.0 } else { 0.05 }).min(onset);
            assert!((roll - expected).abs() < 1e-4, "{chunk:?}, onset {onset}");
        }
        assert!((chunk[0][3] - 33.0).abs() < 1e-4, "{chunk:?}");
        // Within 5 deg of the onset: 0.05 deg a tick, and on past it if nothing comes.
        for start in [onset - 4.0, onset + 2.0] {
            let near = history(&[8.0; 12], f64::from(start));
            let obs = observation(&near, &coix);
            let mut chunk = vec![obs.pose; 8];
            assert!(restart_if_stalled(&mut chunk, &obs, &near, &coix, Some(&restart)));
            let climb: Vec<f32> = chunk.iter().map(|a| a[3] - obs.pose[3]).collect();
            assert!((climb[0] - 0.05).abs() < 1e-4 && (climb[7] - 0.4).abs() < 1e-4, "{climb:?}");
        }
        // A pile creeping out, however slowly, is left to the policy.
        let creeping = history(&two_seconds(8.2, 0.1, 0.1), f64::from(onset));
        let obs = observation(&creeping, &coix);
        let mut chunk = vec![obs.pose; 8];
        assert!(!restart_if_stalled(&mut chunk, &obs, &creeping, &coix, Some(&restart)));
        // Unless the file asks: then a trickle too slow to finish (0.1 g/s, 11.8 g short
        // with 12.9 s left) creeps on at the slow rate from the tilt it is at.
        let asked = GranuleRestart { when_too_slow: true, ..restart };
        assert!(restart_if_stalled(&mut chunk, &obs, &creeping, &coix, Some(&asked)));
        let climb: Vec<f32> = chunk.iter().map(|a| a[3] - obs.pose[3]).collect();
        assert!((climb[0] - 0.05).abs() < 1e-4 && (climb[7] - 0.4).abs() < 1e-4, "{climb:?}");
        // A trickle fast enough to finish is left alone all the same.
        let enough = history(&two_seconds(17.0, 1.0, 1.0), f64::from(onset));
        let obs = observation(&enough, &coix);
        let mut chunk = vec![obs.pose; 8];
        assert!(!restart_if_stalled(&mut chunk, &obs, &enough, &coix, Some(&asked)));
    }

    /// 22 readings a tick apart: `rise_before_g` over the second before last, then
    /// `rise_last_g` over the last, ending at `end_g`.
    fn two_seconds(end_g: f64, rise_before_g: f64, rise_last_g: f64) -> Vec<f64> {
        let mut q = vec![end_g - rise_last_g - rise_before_g; 11];
        q.extend(vec![end_g - rise_last_g; 10]);
        q.push(end_g);
        q
    }

    #[test]
    fn a_pour_too_slow_to_finish_in_its_budget_restarts_like_a_stalled_one() {
        let ctx = context("water");
        // 0.2 g in the last second, as in the one before: with 12.9 s left, 2.6 g more of
        // the 4.8 g missing.
        let h = history(&two_seconds(15.2, 0.2, 0.2), 10.0);
        assert!(too_slow_to_finish(&h, &ctx, 0.0) && !reading_still(&h, &ctx));
        let obs = observation(&h, &ctx);
        let mut chunk = vec![obs.pose; 8];
        assert!(restart_if_stalled(&mut chunk, &obs, &h, &ctx, None));
        // It flows already: the creep (3 deg/s) from the tilt it is at, not the climb.
        let climb: Vec<f32> = chunk.iter().map(|a| a[3] - obs.pose[3]).collect();
        assert!((climb[0] - 0.3).abs() < 1e-4 && (climb[7] - 2.4).abs() < 1e-4, "{climb:?}");
        // A policy that climbs, but slower than the creep, is brought up to it.
        let mut slow_climb: Vec<_> = (1..=8)
            .map(|k| {
                let mut a = obs.pose;
                a[3] += 0.2 * k as f32;
                a
            })
            .collect();
        assert!(restart_if_stalled(&mut slow_climb, &obs, &h, &ctx, None));
        assert!((slow_climb[7][3] - obs.pose[3] - 2.4).abs() < 1e-4, "{slow_climb:?}");
        // Not a flow that has just begun (faster than the second before), nor one fast
        // enough (0.6 g/s: 7.7 g more).
        assert!(!too_slow_to_finish(&history(&two_seconds(15.2, 0.0, 0.2), 10.0), &ctx, 0.0));
        let fast = history(&two_seconds(15.6, 0.6, 0.6), 10.0);
        assert!(!too_slow_to_finish(&fast, &ctx, 0.0));
        // Judged against a budget 6 s shorter (6.9 s left: 4.1 g of the 4.4 g), too slow.
        assert!(too_slow_to_finish(&fast, &ctx, 6.0));
        // The fast one is too slow with a budget nearly spent (1.9 s left of 4 s).
        let short = PourContext { time_budget_s: 4.0, ..context("water") };
        assert!(too_slow_to_finish(&fast, &short, 0.0));
    }

    #[test]
    fn a_still_short_liquid_pour_held_at_its_estimated_onset_creeps_past_it() {
        let ctx = context("water");
        let onset = observation(&history(&[15.0; 12], 10.0), &ctx).onset_tilt_deg;
        // Held at the estimated onset, nothing flows: the estimate was low.
        let at_onset = history(&[15.0; 12], f64::from(onset));
        let obs = observation(&at_onset, &ctx);
        let mut chunk = vec![obs.pose; 8];
        assert!(restart_if_stalled(&mut chunk, &obs, &at_onset, &ctx, None));
        let climb: Vec<f32> = chunk.iter().map(|a| a[3] - obs.pose[3]).collect();
        // The demonstrator's creep, 3 deg/s, beyond the onset.
        assert!((climb[0] - 0.3).abs() < 1e-4 && (climb[7] - 2.4).abs() < 1e-4, "{climb:?}");
        // Never past the container's largest tilt.
        let steep = history(&[15.0; 12], ctx.max_tilt_deg - 0.5);
        let obs = observation(&steep, &ctx);
        let mut chunk = vec![obs.pose; 8];
        assert!(restart_if_stalled(&mut chunk, &obs, &steep, &ctx, None));
        assert!(chunk.iter().all(|a| a[3] <= ctx.max_tilt_deg as f32), "{chunk:?}");
    }

    #[test]
    fn a_stop_rule_rights_the_container_and_ends_the_pour_only_once_it_settles_near_the_target() {
        let ctx = context("water");
        let mut finish = Finish::default();
        let mut draining: Vec<f64> = (0..12).map(|i| 18.0 + 0.1 * f64::from(i)).collect();
        let h = history(&draining, 5.0);
        assert_eq!(finish.decide(true, &h, &ctx), Some(Decision::Move(ctx.start_pose)));
        // It keeps righting, stop rule or not, until the reading stands still.
        assert_eq!(finish.decide(false, &h, &ctx), Some(Decision::Move(ctx.start_pose)));
        draining.extend([19.8; 11]);
        assert_eq!(finish.decide(false, &history(&draining, 0.0), &ctx), Some(Decision::Stop));
        // Settled too far short, the pour goes on.
        let mut finish = Finish::default();
        assert_eq!(finish.decide(true, &history(&[17.0; 12], 0.0), &ctx), None);
        assert_eq!(finish.decide(false, &history(&[17.0; 12], 0.0), &ctx), None);
    }

    #[tokio::test]
    async fn quama_pours_a_target_five_times_its_largest_trained_one() {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: "water".into(),
            container: "A".into(),
            target_g: 100.0,
            fill_fraction: 0.8,
            seed: 3,
            time_limit_s: default_time_limit_s(100.0),
        };
        let mut quama = QuamaController::load(&default_weights_dir(), 3).unwrap();
        let config = ExecutorConfig::default();
        let r = run_trial(
            &library,
            &trial,
            &Default::default(),
            config,
            &mut quama,
            &mut |_: &TickRecord| {},
        )
        .await
        .unwrap();
        // Without the goal window the policy held the cup upright: 0 g.
        let error_g = r.result.signed_error_g;
        assert!(error_g.abs() < 5.0, "{error_g:+.2} g of 100 g ({:?})", r.result.outcome);
        assert_eq!(quama.name(), "quama");
    }
}
