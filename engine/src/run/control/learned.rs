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
//!   optional.

use quama_models::files::{read_capped, MAX_WEIGHTS_BYTES};
use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use quama_models::policy::{Hand, PolicyObservation, SkillPolicy, POSE_DIM};
use quama_models::qpm::{load_qpm, Qpm, QpmVariant};

use super::onset::flow_onset_tilt_deg;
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
        policy_observation(history, context, self.policy.config().history_deltas)
    }
}

/// The liquid and granule skill policies.
pub struct LearnedPolicies {
    pub variants: PolicyVariants,
    pub liquid: LoadedPolicy,
    pub granule: LoadedPolicy,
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
        })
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
/// recorded.
pub fn policy_observation(
    history: &PourHistory,
    context: &PourContext,
    history_deltas: usize,
) -> Result<PolicyObservation, ControlError> {
    let latest = history
        .latest()
        .ok_or_else(|| ControlError::Unsupported("an empty pour history".into()))?;
    let quantities: Vec<f32> = history.observations.iter().map(|o| o.quantity_g as f32).collect();
    let remaining_g = context.fill_g - latest.quantity_g;
    let onset_deg = flow_onset_tilt_deg(&context.material, &context.container, remaining_g);
    let mut commands = history.actions.iter().rev().map(pose_f32);
    let (last, before) = (commands.next(), commands.next());
    let hand = Hand::from_commands(&pose_f32(&latest.pose), last.as_ref(), before.as_ref());
    PolicyObservation::from_history(
        in_pour_frame(&latest.pose, context),
        context.target_g as f32,
        &quantities,
        history_deltas,
        onset_deg as f32,
        hand,
    )
    .map_err(|e| ControlError::Model(e.to_string()))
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
