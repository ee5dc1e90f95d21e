//! Training samples for the QPM, cut from episodes, and their tensor batches.
//!
//! Time alignment (paper Sec. IV-C): at time `t` the model sees the quantities
//! `q_{t-H+1..=t}`, each paired with the action that led to it (`a_{s-1}` for `q_s`), and the
//! candidate actions `a_t..a_{t+K-1}`; future token `k` predicts `q_{t+k+1}`. An action
//! `a_s` is the pose target commanded after observing `q_s` (see [`crate::demo::Frame`]).

use candle_core::{Device, Tensor};

use super::config::{QpmConfig, QpmVariant, ACTION_DIM};
use super::QpmError;

/// The history part of a QPM input, chronological (oldest first).
#[derive(Debug, Clone, PartialEq)]
pub struct QpmHistory {
    /// `q_s - q_t` for the H most recent frames, grams; the last entry is the current
    /// frame and therefore 0.
    pub hist_dq_g: Vec<f32>,
    /// The action that led to each of those frames (`a_{s-1}` for frame `s`).
    pub hist_actions: Vec<[f32; ACTION_DIM]>,
    /// `q_t`, grams.
    pub q_now_g: f32,
}

impl QpmHistory {
    /// The history at the last frame of `quantities_g`, as the controller sees it live.
    ///
    /// `previous_actions[s]` is the action that led to `quantities_g[s]` (for the first
    /// frame, the pose the robot held), so both slices have one entry per observed frame.
    /// When fewer than `history` frames exist, the first frame is repeated, the same
    /// padding [`QpmSample::windows`] trains with: a pour starts from rest, so "nothing
    /// happened before" is what the repeated first frame says.
    pub fn from_recent(
        quantities_g: &[f32],
        previous_actions: &[[f32; ACTION_DIM]],
        history: usize,
    ) -> Result<Self, QpmError> {
        if quantities_g.len() != previous_actions.len() {
            return Err(QpmError::Length {
                what: "previous_actions",
                expected: quantities_g.len(),
                actual: previous_actions.len(),
            });
        }
        let Some(last) = quantities_g.len().checked_sub(1) else {
            return Err(QpmError::Empty("quantities_g"));
        };
        Ok(history_at(quantities_g, last, history, |s| previous_actions[s]))
    }

    /// The history after the frames `quantities_g` (absolute, grams), each led to by the
    /// action beside it: what the QPM would see once they happened, to roll a prediction
    /// past its own horizon.
    pub fn advanced(
        &self,
        quantities_g: &[f32],
        actions: &[[f32; ACTION_DIM]],
    ) -> Result<Self, QpmError> {
        if quantities_g.len() != actions.len() {
            return Err(QpmError::Length {
                what: "actions",
                expected: quantities_g.len(),
                actual: actions.len(),
            });
        }
        let h = self.hist_dq_g.len();
        let mut q: Vec<f32> = self.hist_dq_g.iter().map(|dq| dq + self.q_now_g).collect();
        q.extend_from_slice(quantities_g);
        let mut a = self.hist_actions.clone();
        a.extend_from_slice(actions);
        let q = &q[q.len() - h..];
        let q_now_g = q[h - 1];
        Ok(QpmHistory {
            hist_dq_g: q.iter().map(|v| v - q_now_g).collect(),
            hist_actions: a[a.len() - h..].to_vec(),
            q_now_g,
        })
    }
}

/// The history at frame `t` of an episode; `led_to(s)` is the action that led to frame
/// `s`. Frames before 0 repeat frame 0.
fn history_at(
    quantities_g: &[f32],
    t: usize,
    history: usize,
    led_to: impl Fn(usize) -> [f32; ACTION_DIM],
) -> QpmHistory {
    let q_now_g = quantities_g[t];
    let mut hist_dq_g = Vec::with_capacity(history);
    let mut hist_actions = Vec::with_capacity(history);
    for i in 0..history {
        // Frame t - (history - 1) + i, clamped at the start of the episode.
        let s = (t + i + 1).saturating_sub(history);
        hist_dq_g.push(quantities_g[s] - q_now_g);
        hist_actions.push(led_to(s));
    }
    QpmHistory { hist_dq_g, hist_actions, q_now_g }
}

/// One training window: the history at `t`, the K actions that followed and what they did.
#[derive(Debug, Clone, PartialEq)]
pub struct QpmSample {
    /// `q_s - q_t`, grams, chronological; the last entry is 0.
    pub hist_dq_g: Vec<f32>,
    /// The action that led to each history frame.
    pub hist_actions: Vec<[f32; ACTION_DIM]>,
    /// `a_t..a_{t+K-1}`.
    pub future_actions: Vec<[f32; ACTION_DIM]>,
    /// `q_{t+k+1} - q_t`, grams, for k in 0..K (Eq. 8's target).
    pub future_dq_g: Vec<f32>,
    /// `q_t`, grams: what turns deltas into quantities (Eq. 7) and the absolute ablation's
    /// offset.
    pub q_now_g: f32,
    /// The episode's target. Not a model input (the paper's QPM never sees `q*`, which is
    /// what makes it target-agnostic); kept so evaluations can group errors by target.
    pub target_g: f32,
}

impl QpmSample {
    /// Every window of one episode: one per frame `t` that has K frames after it.
    ///
    /// `quantities_g[s]` is the quantity observed at frame `s` and `actions[s]` the action
    /// commanded after it, as in [`crate::demo::Frame`]. The history of early frames is
    /// padded by repeating the first frame (its quantity, and `actions[0]` as the action
    /// that led to it). An episode with K frames or fewer yields no window.
    pub fn windows(
        quantities_g: &[f32],
        actions: &[[f32; ACTION_DIM]],
        target_g: f32,
        cfg: &QpmConfig,
    ) -> Result<Vec<QpmSample>, QpmError> {
        if quantities_g.len() != actions.len() {
            return Err(QpmError::Length {
                what: "actions",
                expected: quantities_g.len(),
                actual: actions.len(),
            });
        }
        let n = quantities_g.len();
        let k_len = cfg.horizon;
        if n <= k_len {
            return Ok(Vec::new());
        }
        let led_to = |s: usize| actions[s.saturating_sub(1)];
        let windows = (0..n - k_len)
            .map(|t| {
                let hist = history_at(quantities_g, t, cfg.history, led_to);
                let future_actions = actions[t..t + k_len].to_vec();
                let future_dq_g = (1..=k_len).map(|k| quantities_g[t + k] - hist.q_now_g).collect();
                QpmSample {
                    hist_dq_g: hist.hist_dq_g,
                    hist_actions: hist.hist_actions,
                    future_actions,
                    future_dq_g,
                    q_now_g: hist.q_now_g,
                    target_g,
                }
            })
            .collect();
        Ok(windows)
    }
}

/// A batch of samples as tensors. Variant-agnostic: the model derives absolute inputs and
/// targets from the deltas and `q_now_g` itself, so one batch serves both ablation arms.
#[derive(Debug, Clone)]
pub struct QpmBatch {
    /// (B, H) grams.
    pub hist_dq_g: Tensor,
    /// (B, H, 6).
    pub hist_actions: Tensor,
    /// (B, K, 6).
    pub future_actions: Tensor,
    /// (B, K) grams; zeros when built for prediction only.
    pub future_dq_g: Tensor,
    /// (B, 1) grams.
    pub q_now_g: Tensor,
}

impl QpmBatch {
    /// Stacks samples; all must have the lengths of the first.
    pub fn from_samples(samples: &[QpmSample], device: &Device) -> Result<Self, QpmError> {
        let first = samples.first().ok_or(QpmError::Empty("samples"))?;
        let (h, k) = (first.hist_dq_g.len(), first.future_actions.len());
        let b = samples.len();
        let mut hist_dq = Vec::with_capacity(b * h);
        let mut hist_act: Vec<f32> = Vec::with_capacity(b * h * ACTION_DIM);
        let mut fut_act: Vec<f32> = Vec::with_capacity(b * k * ACTION_DIM);
        let mut fut_dq = Vec::with_capacity(b * k);
        let mut q_now = Vec::with_capacity(b);
        for s in samples {
            check_len("hist_dq_g", h, s.hist_dq_g.len())?;
            check_len("hist_actions", h, s.hist_actions.len())?;
            check_len("future_actions", k, s.future_actions.len())?;
            check_len("future_dq_g", k, s.future_dq_g.len())?;
            hist_dq.extend_from_slice(&s.hist_dq_g);
            hist_act.extend(s.hist_actions.iter().flatten());
            fut_act.extend(s.future_actions.iter().flatten());
            fut_dq.extend_from_slice(&s.future_dq_g);
            q_now.push(s.q_now_g);
        }
        Ok(Self {
            hist_dq_g: Tensor::from_vec(hist_dq, (b, h), device)?,
            hist_actions: Tensor::from_vec(hist_act, (b, h, ACTION_DIM), device)?,
            future_actions: Tensor::from_vec(fut_act, (b, k, ACTION_DIM), device)?,
            future_dq_g: Tensor::from_vec(fut_dq, (b, k), device)?,
            q_now_g: Tensor::from_vec(q_now, (b, 1), device)?,
        })
    }

    /// One history against many candidate action sequences (no targets): what MPAR's
    /// naive search feeds the model. `candidates` is (B, K, 6) flattened row-major.
    pub fn for_candidates(
        history: &QpmHistory,
        candidates: Vec<f32>,
        horizon: usize,
        device: &Device,
    ) -> Result<Self, QpmError> {
        let h = history.hist_dq_g.len();
        check_len("hist_actions", h, history.hist_actions.len())?;
        let per = horizon * ACTION_DIM;
        if per == 0 || !candidates.len().is_multiple_of(per) {
            return Err(QpmError::Length {
                what: "candidates",
                expected: per,
                actual: candidates.len(),
            });
        }
        let b = candidates.len() / per;
        let hist_dq = Tensor::from_slice(&history.hist_dq_g, (1, h), device)?;
        let hist_act: Vec<f32> = history.hist_actions.iter().flatten().copied().collect();
        let hist_act = Tensor::from_vec(hist_act, (1, h, ACTION_DIM), device)?;
        Ok(Self {
            hist_dq_g: hist_dq.broadcast_as((b, h))?.contiguous()?,
            hist_actions: hist_act.broadcast_as((b, h, ACTION_DIM))?.contiguous()?,
            future_actions: Tensor::from_vec(candidates, (b, horizon, ACTION_DIM), device)?,
            future_dq_g: Tensor::zeros((b, horizon), candle_core::DType::F32, device)?,
            q_now_g: Tensor::full(history.q_now_g, (b, 1), device)?,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.q_now_g.dims().first().copied().unwrap_or(0)
    }

    /// True for a batch of no samples (never built by the constructors above).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<(), QpmError> {
    if expected == actual {
        Ok(())
    } else {
        Err(QpmError::Length { what, expected, actual })
    }
}

/// Input and output scaling, fitted on training data and stored inside the model's
/// variables (`norm.*`), so a weight file always carries the scaling it was trained with.
#[derive(Debug, Clone, PartialEq)]
pub struct QpmNormalizer {
    /// Per-feature mean of the actions (mm, deg).
    pub action_mean: [f32; ACTION_DIM],
    /// Per-feature standard deviation of the actions; a feature that never varies gets 1 so
    /// it passes through centred instead of blowing up.
    pub action_std: [f32; ACTION_DIM],
    /// Subtracted from quantity inputs and added back to outputs, grams: 0 for the delta
    /// variant (a delta of 0 g must stay 0), the mean quantity for the absolute one.
    pub quantity_offset_g: f32,
    /// Grams per normalised unit, for quantity inputs and outputs alike.
    pub quantity_scale_g: f32,
}

impl Default for QpmNormalizer {
    /// The identity scaling.
    fn default() -> Self {
        Self {
            action_mean: [0.0; ACTION_DIM],
            action_std: [1.0; ACTION_DIM],
            quantity_offset_g: 0.0,
            quantity_scale_g: 1.0,
        }
    }
}

/// Below this a standard deviation counts as "never varies".
const MIN_STD: f64 = 1e-4;

impl QpmNormalizer {
    /// Fits the scaling to the samples a model of `variant` trains on: action statistics
    /// over history and future actions; for the delta variant the root mean square of the
    /// future deltas, for the absolute variant the mean and standard deviation of the
    /// future quantities.
    pub fn fit(samples: &[QpmSample], variant: QpmVariant) -> Result<Self, QpmError> {
        if samples.is_empty() {
            return Err(QpmError::Empty("samples"));
        }
        let mut sum = [0f64; ACTION_DIM];
        let mut sum_sq = [0f64; ACTION_DIM];
        let mut count = 0f64;
        let (mut q_sum, mut q_sum_sq, mut q_count) = (0f64, 0f64, 0f64);
        for s in samples {
            for a in s.hist_actions.iter().chain(&s.future_actions) {
                for (j, &v) in a.iter().enumerate() {
                    sum[j] += f64::from(v);
                    sum_sq[j] += f64::from(v) * f64::from(v);
                }
                count += 1.0;
            }
            for &dq in &s.future_dq_g {
                let q = match variant {
                    QpmVariant::Delta => f64::from(dq),
                    QpmVariant::Absolute => f64::from(s.q_now_g) + f64::from(dq),
                };
                q_sum += q;
                q_sum_sq += q * q;
                q_count += 1.0;
            }
        }
        if count == 0.0 || q_count == 0.0 {
            return Err(QpmError::Empty("sample actions or targets"));
        }
        let mut action_mean = [0f32; ACTION_DIM];
        let mut action_std = [1f32; ACTION_DIM];
        for j in 0..ACTION_DIM {
            let mean = sum[j] / count;
            let var = (sum_sq[j] / count - mean * mean).max(0.0);
            action_mean[j] = mean as f32;
            let std = var.sqrt();
            action_std[j] = if std < MIN_STD { 1.0 } else { std as f32 };
        }
        let q_mean = q_sum / q_count;
        let (offset, scale) = match variant {
            QpmVariant::Delta => (0.0, (q_sum_sq / q_count).sqrt()),
            QpmVariant::Absolute => {
                (q_mean, (q_sum_sq / q_count - q_mean * q_mean).max(0.0).sqrt())
            }
        };
        Ok(Self {
            action_mean,
            action_std,
            quantity_offset_g: offset as f32,
            quantity_scale_g: if scale < MIN_STD { 1.0 } else { scale as f32 },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_advanced_history_is_the_history_of_the_longer_pour() {
        let q = [0.0, 0.5, 1.5, 3.0, 4.0];
        let a: Vec<[f32; ACTION_DIM]> =
            (0..5).map(|i| [0.0, 0.0, 0.0, i as f32, 0.0, 0.0]).collect();
        let whole = QpmHistory::from_recent(&q, &a, 3).unwrap();
        let early = QpmHistory::from_recent(&q[..3], &a[..3], 3).unwrap();
        assert_eq!(early.advanced(&q[3..], &a[3..]).unwrap(), whole);
        assert!(early.advanced(&q[3..], &a[4..]).is_err());
    }
}
