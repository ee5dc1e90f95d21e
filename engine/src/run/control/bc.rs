//! `bc`: the skill policy alone, the paper's behaviour-cloning baseline (Table I, "BC").
//!
//! Every tick the policy proposes a chunk of K poses from the current observation and the
//! first is executed (receding horizon, no temporal ensemble: the ACT head is deterministic
//! and re-planning at 10 Hz already smooths it, and an ensemble would lag the stop the
//! goal weighting is there to sharpen). The pour ends, and the executor rights the
//! container, when
//!
//! - the policy itself turns back to upright near the target (the reading is within
//!   [`NEAR_GOAL`] of the target and the chunk's last pose has given back at least half of
//!   the tilt from the start pose: what the demonstrator does once it judges the target
//!   reached) and, righted, the reading has stood still within a few tenths of a gram of
//!   the target (`learned::Finish`; further short, the pour goes on, and a policy
//!   that stalls is tilted back to the onset, or on past it, as QuaMa's is), or
//! - the reading has reached the target (any more flow only overshoots), or
//! - the time budget is one control period from its end (righting then ends the pour
//!   cleanly instead of an abort).
//!
//! A granular pour is shaken as QuaMa's is when the weights folder asks for it
//! (`super::shake`), so both run the same policy the same way.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use quama_models::policy::NEAR_GOAL;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::learned::{
    at_station, gate, restart_if_stalled, Finish, Gate, LearnedPolicies, PolicyVariant,
};
use super::shake::{as_the_models_learned, ShakeState};
use super::{ControlError, Controller, Decision, PourContext, PourHistory, Provenance};

/// Fraction of the tilt (from the start pose) the chunk's last pose must give back for the
/// policy to count as righting.
pub const RIGHTING_FRACTION: f64 = 0.5;

/// The BC baseline controller.
pub struct BcController {
    policies: Arc<LearnedPolicies>,
    weights_dir: PathBuf,
    seed: u64,
    rng: ChaCha8Rng,
    start_s: Option<f64>,
    finish: Finish,
    shake: ShakeState,
}

impl BcController {
    /// Loads the policies of `variant` from `dir`.
    pub fn load(dir: &Path, variant: PolicyVariant, seed: u64) -> Result<Self, ControlError> {
        let policies = Arc::new(LearnedPolicies::load(dir, variant)?);
        Ok(Self::with_policies(policies, dir, seed))
    }

    /// A controller over policies already loaded (an evaluation loads them once).
    pub fn with_policies(policies: Arc<LearnedPolicies>, dir: &Path, seed: u64) -> Self {
        BcController {
            policies,
            weights_dir: dir.to_path_buf(),
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            start_s: None,
            finish: Finish::default(),
            shake: ShakeState::default(),
        }
    }
}

fn not_finite(pose: &[f32; 6]) -> bool {
    pose.iter().any(|v| !v.is_finite())
}

impl Controller for BcController {
    fn name(&self) -> &str {
        "bc"
    }

    fn provenance(&self) -> Provenance {
        let parameters = serde_json::json!({
            "policies": self.policies.variants,
            "weights_dir": self.weights_dir.display().to_string(),
            "seed": self.seed,
            "near_goal": NEAR_GOAL,
            "righting_fraction": RIGHTING_FRACTION,
            "granule_shake": self.policies.granule_shake,
            "liquid_tilt": self.policies.liquid_tilt,
        });
        Provenance::built_in(self.name(), parameters, self.policies.weights())
    }

    fn reset(&mut self, _context: &PourContext) -> Result<(), ControlError> {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.start_s = None;
        self.finish.reset();
        self.shake = ShakeState::default();
        Ok(())
    }

    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError> {
        let latest = match gate(history, context, &mut self.start_s) {
            Gate::Ask(latest) => latest,
            Gate::Decided(decision) => return Ok(decision),
        };
        let shake = self.policies.shake_for(context);
        let history = &*as_the_models_learned(shake.as_ref(), history, context);
        let loaded = self.policies.for_pour(context);
        let obs = loaded.observation(history, context)?;
        let mut chunk = loaded
            .policy
            .propose(&obs, &mut self.rng)
            .map_err(|e| ControlError::Model(e.to_string()))?;
        let (Some(first), Some(last)) = (chunk.first(), chunk.last()) else {
            return Err(ControlError::Model("the policy proposed an empty chunk".into()));
        };
        if not_finite(first) || not_finite(last) {
            return Err(ControlError::NotFinite("pose proposal".into()));
        }
        // The chunk is in the pour frame: its roll is the tilt from the start pose.
        let tilt_now = latest.pose.roll_deg - context.start_pose.roll_deg;
        let tilt_end = f64::from(last[3]);
        let near = obs.goal_distance() < NEAR_GOAL;
        let righting = near && tilt_now > 1.0 && tilt_end <= (1.0 - RIGHTING_FRACTION) * tilt_now;
        if let Some(decision) = self.finish.decide(righting, history, context) {
            return Ok(decision);
        }
        let granule_restart = shake.as_ref().and_then(|s| s.restart.as_ref());
        restart_if_stalled(&mut chunk, &obs, history, context, granule_restart);
        let mut action = chunk[0];
        if let Some(shake) = &shake {
            self.shake.apply(shake, &mut action, obs.onset_tilt_deg, history, context);
        }
        if let Some(tilt) = self.policies.liquid_tilt_for(context) {
            tilt.apply(&mut action, obs.onset_tilt_deg, history, context);
        }
        Ok(Decision::Move(at_station(&action, context)))
    }
}
