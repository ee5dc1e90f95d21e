//! Observations, training samples, their normalisation and the goal-aware weights.

use serde::{Deserialize, Serialize};

use super::{HandInput, PolicyConfig, PolicyError, Weighting};
use crate::demo::{to_pour_frame, Episode};

/// Pose dimensions: x, y, z (mm), roll, pitch, yaw (deg).
pub const POSE_DIM: usize = 6;
/// Observation features before the hand's and the quantity changes: the pose, q_t, q*,
/// q* - q_t, q_t / q*, the onset tilt and the tilt still to go to it.
pub(crate) const BASE_FEATURES: usize = POSE_DIM + 6;

/// `-ln` of the weight Eq. 4 gives the first frame of the training set's largest pour,
/// relative to a frame at the goal ([`PolicyNormalisation::quantity_scale_g`]).
pub const START_WEIGHT_LOG: f32 = 3.0;

/// What the policy sees at one control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyObservation {
    /// Current end-effector pose in the pour frame ([`crate::demo::to_pour_frame`]): x, y,
    /// z (mm), roll, pitch, yaw (deg) relative to the pose where the pour began.
    pub pose: [f32; POSE_DIM],
    /// Poured quantity now (g).
    pub quantity_g: f32,
    /// Target quantity (g); must be positive.
    pub target_g: f32,
    /// The last quantity changes, most recent first: `q_t - q_{t-1}`, `q_{t-1} - q_{t-2}`,
    /// ... (g per tick), zero before the pour began. Length `history_deltas`.
    pub quantity_deltas_g: Vec<f32>,
    /// Where the flow should start, deg ([`crate::demo::Frame::onset_tilt_deg`]).
    pub onset_tilt_deg: f32,
    /// The hand: where the last command stood relative to the pose now, and how far it
    /// moved from the command before ([`Hand`]).
    #[serde(default)]
    pub hand: Hand,
}

/// The commands most recently sent, as the policy sees them: a position-controlled arm
/// trails its command, and the demonstrator's hand moves with a rate it keeps from tick to
/// tick, so the last command's lead on the pose and its last step carry what the pose alone
/// cannot (how fast the hand is tilting, and where it is already going). Zero before the
/// first command.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Hand {
    /// `a_{t-1} - pose_t` (mm, deg; angles wrapped).
    pub lead: [f32; POSE_DIM],
    /// `a_{t-1} - a_{t-2}` (mm, deg; angles wrapped).
    pub step: [f32; POSE_DIM],
}

impl Hand {
    /// From the pose now and the last two commands (most recent first), all in one frame.
    pub fn from_commands(
        pose: &[f32; POSE_DIM],
        last: Option<&[f32; POSE_DIM]>,
        before: Option<&[f32; POSE_DIM]>,
    ) -> Self {
        let Some(last) = last else { return Hand::default() };
        Hand {
            lead: to_pour_frame(last, pose),
            step: before.map_or([0.0; POSE_DIM], |b| to_pour_frame(last, b)),
        }
    }
}

impl PolicyObservation {
    /// Builds the observation from the quantities read so far in this pour, oldest first
    /// and the current one last (as the engine's pour history keeps them).
    pub fn from_history(
        pose: [f32; POSE_DIM],
        target_g: f32,
        quantities_g: &[f32],
        history_deltas: usize,
        onset_tilt_deg: f32,
        hand: Hand,
    ) -> Result<Self, PolicyError> {
        let quantity_g = *quantities_g.last().ok_or(PolicyError::EmptyHistory)?;
        Ok(PolicyObservation {
            pose,
            quantity_g,
            target_g,
            quantity_deltas_g: recent_deltas(quantities_g, quantities_g.len() - 1, history_deltas),
            onset_tilt_deg,
            hand,
        })
    }

    /// The raw feature vector: pose (6), `q_t`, `q*`, `q* - q_t`, `q_t / q*`, the onset
    /// tilt and `onset - roll`, the hand's lead and step as `cfg.hand` says (6 each), then
    /// the quantity changes. The remaining quantity, the
    /// progress ratio and the tilt to go are given explicitly because stopping and slowing
    /// depend on them, and a small network should not have to learn a subtraction or a
    /// division.
    pub fn features(&self, cfg: &PolicyConfig) -> Result<Vec<f32>, PolicyError> {
        if self.quantity_deltas_g.len() != cfg.history_deltas {
            return Err(PolicyError::HistoryLength {
                expected: cfg.history_deltas,
                found: self.quantity_deltas_g.len(),
            });
        }
        if !(self.target_g.is_finite() && self.target_g > 0.0) {
            return Err(PolicyError::NonPositiveTarget(self.target_g));
        }
        let mut f = Vec::with_capacity(cfg.feature_dim());
        f.extend_from_slice(&self.pose);
        f.extend_from_slice(&[
            self.quantity_g,
            self.target_g,
            self.target_g - self.quantity_g,
            self.quantity_g / self.target_g,
            self.onset_tilt_deg,
            self.onset_tilt_deg - self.pose[3],
        ]);
        if cfg.hand != HandInput::None {
            f.extend_from_slice(&self.hand.lead);
        }
        if cfg.hand == HandInput::LeadAndStep {
            f.extend_from_slice(&self.hand.step);
        }
        f.extend_from_slice(&self.quantity_deltas_g);
        if f.iter().any(|x| !x.is_finite()) {
            return Err(PolicyError::NonFinite("observation"));
        }
        Ok(f)
    }

    /// `|q_t - q*| / q*`: the distance to the goal as a fraction of the target (what the
    /// controllers call near the goal, [`super::NEAR_GOAL`]).
    pub fn goal_distance(&self) -> f32 {
        (self.quantity_g - self.target_g).abs() / self.target_g
    }

    /// `|q_t - q*| / q_scale`: the distance to the goal on the normalised quantity, the `s`
    /// of Eq. 4 ([`PolicyNormalisation::quantity_scale_g`]).
    pub fn weighting_distance(&self, quantity_scale_g: f32) -> f32 {
        (self.quantity_g - self.target_g).abs() / quantity_scale_g
    }
}

/// `q_i - q_{i-1}` for i = now, now-1, ..., zero where i - 1 < 0.
fn recent_deltas(q: &[f32], now: usize, n: usize) -> Vec<f32> {
    (0..n)
        .map(|back| match now.checked_sub(back + 1) {
            Some(prev) => q[prev + 1] - q[prev],
            None => 0.0,
        })
        .collect()
}

/// One training sample: the observation at tick t and the K commanded poses from t on,
/// relative to the pose at t (angles wrapped), with its goal distance for the weighting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySample {
    pub observation: PolicyObservation,
    /// `action[t + k] - pose[t]` for k = 0..K; past the episode end the last action repeats.
    pub relative_chunk: Vec<[f32; POSE_DIM]>,
}

impl PolicySample {
    /// One sample per frame of `episode`.
    pub fn from_episode(episode: &Episode, cfg: &PolicyConfig) -> Result<Vec<Self>, PolicyError> {
        let frames = &episode.frames;
        let quantities: Vec<f32> = episode.quantities_g().collect();
        let origin = episode.pour_origin();
        let mut samples = Vec::with_capacity(frames.len());
        for (t, frame) in frames.iter().enumerate() {
            let mut state = [0.0; POSE_DIM];
            state.copy_from_slice(&frame.state[..POSE_DIM]);
            let pose = to_pour_frame(&state, &origin);
            let observation = PolicyObservation {
                pose,
                quantity_g: frame.state[6],
                target_g: frame.environment_state[1],
                quantity_deltas_g: recent_deltas(&quantities, t, cfg.history_deltas),
                onset_tilt_deg: frame.onset_tilt_deg,
                hand: Hand::from_commands(
                    &state,
                    t.checked_sub(1).map(|i| &frames[i].action),
                    t.checked_sub(2).map(|i| &frames[i].action),
                ),
            };
            observation.features(cfg)?;
            let relative_chunk = (0..cfg.chunk_len)
                .map(|k| {
                    let action = &frames[(t + k).min(frames.len() - 1)].action;
                    to_pour_frame(action, &state)
                })
                .collect::<Vec<_>>();
            if relative_chunk.iter().flatten().any(|x| !x.is_finite()) {
                return Err(PolicyError::NonFinite("action"));
            }
            samples.push(PolicySample { observation, relative_chunk });
        }
        Ok(samples)
    }
}

/// Eq. 4 before normalisation: `exp(-alpha |q_t - q*| / q_scale)`, the quantities
/// normalised by the training set's largest target `q_scale`.
pub fn goal_weight(quantity_g: f32, target_g: f32, quantity_scale_g: f32, alpha: f32) -> f32 {
    (-alpha * (quantity_g - target_g).abs() / quantity_scale_g).exp()
}

/// The weights of one batch from the samples' goal distances `|q_t - q*| / q_scale`, summing to
/// one. `Goal` normalises Eq. 4's weights over the batch (so Eq. 5 is a weighted mean and
/// the loss scale does not depend on how near the goal a batch happens to be); computed
/// relative to the batch's nearest sample so that far-overshot samples cannot underflow
/// every weight to zero. `Vanilla` gives `1 / B` each.
pub fn batch_weights(goal_distances: &[f32], alpha: f32, weighting: Weighting) -> Vec<f32> {
    let n = goal_distances.len();
    match weighting {
        Weighting::Vanilla => vec![1.0 / n as f32; n],
        Weighting::Goal => {
            let nearest = goal_distances.iter().copied().fold(f32::INFINITY, f32::min);
            let raw: Vec<f32> =
                goal_distances.iter().map(|d| (-alpha * (d - nearest)).exp()).collect();
            let sum: f32 = raw.iter().sum();
            raw.iter().map(|w| w / sum).collect()
        }
    }
}

/// Standardisation of the network's inputs and outputs, fitted on the training samples:
/// `(x - mean) / std` per observation feature and per (chunk step, pose dimension) of the
/// relative chunk. Each std is floored (1 mm or deg for the pose and the onset tilts, 0.1 g
/// for quantities, 0.01 for the progress ratio and for the relative poses) so that a dimension constant in
/// the demonstrations is not blown up by a tiny std at run time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyNormalisation {
    pub feature_mean: Vec<f32>,
    pub feature_std: Vec<f32>,
    /// K x 6, chunk step major.
    pub action_mean: Vec<f32>,
    pub action_std: Vec<f32>,
    /// The normalisation of Eq. 4's quantities: `q_scale = (alpha / 3) x` the largest
    /// target of the training set, so that the first frame of the largest pour weighs
    /// e^-3 (5 %) of a frame at the goal and `s = |q_t - q*| / q_scale` lies in
    /// [0, 3 / alpha] before the target. The paper leaves it open; measured here, scales
    /// that leave the start of a pour at e^-10 starve the approach: with the largest
    /// target as the scale the policy stalled short of the flow on 30 g pours (0 g
    /// poured), and with each pour's own target on most 10 g pours.
    pub quantity_scale_g: f32,
}

impl PolicyNormalisation {
    pub fn fit(samples: &[PolicySample], cfg: &PolicyConfig) -> Result<Self, PolicyError> {
        if samples.is_empty() {
            return Err(PolicyError::NoSamples);
        }
        let features =
            samples.iter().map(|s| s.observation.features(cfg)).collect::<Result<Vec<_>, _>>()?;
        let feature_floor: Vec<f32> = (0..cfg.feature_dim())
            .map(|i| match i {
                0..POSE_DIM => 1.0,
                9 => 0.01,
                10 | 11 => 1.0,
                _ => 0.1,
            })
            .collect();
        let (feature_mean, feature_std) = mean_std(&features, &feature_floor);
        let actions: Vec<Vec<f32>> =
            samples.iter().map(|s| s.relative_chunk.iter().flatten().copied().collect()).collect();
        if actions.iter().any(|a| a.len() != cfg.chunk_len * POSE_DIM) {
            return Err(PolicyError::ChunkLength { expected: cfg.chunk_len });
        }
        let (action_mean, action_std) = mean_std(&actions, &vec![0.01; cfg.chunk_len * POSE_DIM]);
        let largest_target_g =
            samples.iter().map(|s| s.observation.target_g).fold(0.0f32, f32::max);
        let quantity_scale_g = largest_target_g * (cfg.alpha / START_WEIGHT_LOG).max(1.0);
        Ok(PolicyNormalisation {
            feature_mean,
            feature_std,
            action_mean,
            action_std,
            quantity_scale_g,
        })
    }

    /// The largest target of the training set, recovered from the scale [`Self::fit`]
    /// derived from it: how far the policy's goal inputs were ever seen.
    pub fn largest_target_g(&self, cfg: &PolicyConfig) -> f32 {
        self.quantity_scale_g / (cfg.alpha / START_WEIGHT_LOG).max(1.0)
    }

    pub(crate) fn check(&self, cfg: &PolicyConfig) -> Result<(), PolicyError> {
        let f = cfg.feature_dim();
        let a = cfg.chunk_len * POSE_DIM;
        if self.feature_mean.len() != f
            || self.feature_std.len() != f
            || self.action_mean.len() != a
            || self.action_std.len() != a
            || !(self.quantity_scale_g.is_finite() && self.quantity_scale_g > 0.0)
            || self.feature_std.iter().chain(&self.action_std).any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(PolicyError::NormalisationMismatch);
        }
        Ok(())
    }

    pub(crate) fn features<'a>(&'a self, raw: &'a [f32]) -> impl Iterator<Item = f32> + 'a {
        raw.iter().zip(&self.feature_mean).zip(&self.feature_std).map(|((x, m), s)| (x - m) / s)
    }
}

/// Per-column mean and population std (floored) of equal-length rows.
fn mean_std(rows: &[Vec<f32>], floor: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let n = rows.len() as f64;
    let mean: Vec<f64> =
        (0..floor.len()).map(|c| rows.iter().map(|r| f64::from(r[c])).sum::<f64>() / n).collect();
    let std = (0..floor.len())
        .map(|c| {
            let var = rows.iter().map(|r| (f64::from(r[c]) - mean[c]).powi(2)).sum::<f64>() / n;
            (var.sqrt() as f32).max(floor[c])
        })
        .collect();
    (mean.into_iter().map(|m| m as f32).collect(), std)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deltas_are_most_recent_first_and_zero_padded() {
        assert_eq!(recent_deltas(&[0.0, 1.0, 3.0], 2, 4), vec![2.0, 1.0, 0.0, 0.0]);
        assert_eq!(recent_deltas(&[5.0], 0, 2), vec![0.0, 0.0]);
    }
}
