//! Skill policy configuration.

use serde::{Deserialize, Serialize};

use super::PolicyError;

/// Which head predicts the action chunk. The paper uses the chunk regressor (ACT) for
/// liquids, whose smooth flow makes the demonstrated actions close to unimodal, and a
/// diffusion policy for granules, where the same state is met by different motions
/// (tilting on, or shaking) and a regressor would average them into neither.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyHead {
    Act,
    Diffusion,
}

/// Per-sample weighting of the behaviour-cloning loss (the paper's ablation, Fig. 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Eq. 4: `w = exp(-alpha |q_t - q*| / q*)`, normalised over the batch.
    Goal,
    /// Plain behaviour cloning: every sample of a batch weighs the same.
    Vanilla,
}

/// The diffusion head's noise schedule and sampler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffusionConfig {
    /// DDPM steps of the (squared-cosine) training schedule.
    pub train_steps: usize,
    /// Deterministic DDIM steps at inference; 10 keeps a proposal within a few ms.
    pub inference_steps: usize,
    /// The denoised chunk (normalised units) is clipped to +-this at each DDIM step, as
    /// Diffusion Policy clips to its data range, so a bad step cannot fling the arm.
    pub sample_clip: f32,
}

impl Default for DiffusionConfig {
    fn default() -> Self {
        DiffusionConfig { train_steps: 100, inference_steps: 10, sample_clip: 5.0 }
    }
}

/// The skill policy: observation in, a chunk of `chunk_len` future 6D poses out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    pub head: PolicyHead,
    /// K, poses predicted per proposal (the paper's 8, as the QPM's horizon).
    pub chunk_len: usize,
    /// Past quantity changes in the observation, most recent first.
    pub history_deltas: usize,
    /// Transformer width, attention heads, layers and feed-forward multiple.
    pub d_model: usize,
    pub heads: usize,
    pub layers: usize,
    pub ffn_mult: usize,
    /// Observation tokens the encoder makes for the decoder to attend to.
    pub memory_tokens: usize,
    /// Eq. 4's alpha, applied to the normalised distance `|q_t - q*| / q_scale`
    /// ([`super::PolicyNormalisation::quantity_scale_g`]).
    pub alpha: f32,
    pub weighting: Weighting,
    pub diffusion: DiffusionConfig,
    /// Which of the hand's features ([`super::Hand`]) the observation carries.
    pub hand: HandInput,
}

/// The hand's features an observation carries: none, the last command's lead on the pose,
/// or the lead and the last command's step. They make the demonstrator's tilt rate visible,
/// and with it the trap of imitation from past actions (the "copycat" policy that repeats
/// its last command). Measured on the shipped demonstrations (BC, water from A, 4 pours
/// each at 10, 20 and 30 g): the vanilla liquid policy given the lead stalled a few
/// degrees short of the flow on all 12 pours, where the same policy without it poured
/// with MAE 0.45, 0.96 and 8.2 g; given the lead and the step, the goal-weighted policy
/// stalled on every 10 and 20 g pour. None is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandInput {
    #[default]
    None,
    Lead,
    LeadAndStep,
}

impl HandInput {
    /// Features it adds.
    pub fn dims(self) -> usize {
        match self {
            HandInput::None => 0,
            HandInput::Lead => super::POSE_DIM,
            HandInput::LeadAndStep => 2 * super::POSE_DIM,
        }
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            head: PolicyHead::Act,
            chunk_len: 8,
            history_deltas: 5,
            d_model: 64,
            heads: 4,
            layers: 2,
            ffn_mult: 4,
            memory_tokens: 4,
            alpha: 10.0,
            weighting: Weighting::Goal,
            diffusion: DiffusionConfig::default(),
            hand: HandInput::default(),
        }
    }
}

impl PolicyConfig {
    /// The chunk regressor, for liquids.
    pub fn act() -> Self {
        PolicyConfig::default()
    }

    /// The diffusion head, for granules.
    pub fn diffusion() -> Self {
        PolicyConfig { head: PolicyHead::Diffusion, ..PolicyConfig::default() }
    }

    /// Width of the raw observation feature vector (see [`super::PolicyObservation::features`]).
    pub fn feature_dim(&self) -> usize {
        super::sample::BASE_FEATURES + self.hand.dims() + self.history_deltas
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field, reason| Err(PolicyError::InvalidConfig { field, reason });
        if self.chunk_len == 0 {
            return bad("chunk_len", "must be at least 1");
        }
        if self.d_model == 0 || self.heads == 0 || !self.d_model.is_multiple_of(self.heads) {
            return bad("d_model", "must be a positive multiple of heads");
        }
        if !self.d_model.is_multiple_of(2) {
            return bad("d_model", "must be even (sinusoidal timestep embedding)");
        }
        if self.layers == 0 || self.ffn_mult == 0 {
            return bad("layers", "layers and ffn_mult must be at least 1");
        }
        if self.memory_tokens < 2 {
            return bad(
                "memory_tokens",
                "must be at least 2 (attention over one token learns nothing)",
            );
        }
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return bad("alpha", "must be zero or positive");
        }
        let d = &self.diffusion;
        if self.head == PolicyHead::Diffusion {
            if d.train_steps < 2 {
                return bad("diffusion.train_steps", "must be at least 2");
            }
            if d.inference_steps == 0 || d.inference_steps > d.train_steps {
                return bad("diffusion.inference_steps", "must lie in 1..=train_steps");
            }
            if !(d.sample_clip.is_finite() && d.sample_clip > 0.0) {
                return bad("diffusion.sample_clip", "must be positive");
            }
        }
        Ok(())
    }
}
