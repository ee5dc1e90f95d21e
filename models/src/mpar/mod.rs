//! Model Predictive Action Refinement (paper Sec. IV-D, Eq. 9-13).
//!
//! Each tick the skill policy proposes a chunk of K actions. MPAR adds every sequence of
//! per-step offsets from a small delta set to one action dimension (roll by default), asks
//! the QPM what each candidate would pour, and executes the first action of the candidate
//! whose predicted final quantity lands closest to the target.
//!
//! Two implementations of the same search:
//! - [`NaiveMpar`]: every candidate as one row of a candle batch; the reference.
//! - [`TreeMpar`]: the candidates form an m-ary tree (a level per step, a node per distinct
//!   prefix); because the QPM is causal, a node's keys and values are shared by all its
//!   descendants, so the history is computed once and each level costs one batched pass
//!   over its m^k nodes. Plain f32 with an sgemm; the one to run in the control loop.
//!
//! Candidate numbering, shared by both: candidate `j` takes delta index
//! `(j / m^(K-1-k)) % m` at step `k` (the first step is the most significant digit), so a
//! tree node at level `k` with index `n` is the prefix shared by candidates
//! `n * m^(K-1-k) ..`.

mod kernels;
mod naive;
mod tree;

pub use naive::NaiveMpar;
pub use tree::TreeMpar;

use serde::{Deserialize, Serialize};

use crate::qpm::{QpmError, QpmHistory, ACTION_DIM};

/// More candidates than this is a configuration mistake (memory grows with it).
pub const MAX_CANDIDATES: usize = 1 << 20;

/// The action dimension MPAR refines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionDimension {
    X,
    Y,
    Z,
    Roll,
    Pitch,
    Yaw,
}

impl ActionDimension {
    /// Index into a 6D action (x, y, z, roll, pitch, yaw).
    pub fn index(self) -> usize {
        match self {
            Self::X => 0,
            Self::Y => 1,
            Self::Z => 2,
            Self::Roll => 3,
            Self::Pitch => 4,
            Self::Yaw => 5,
        }
    }
}

/// What MPAR searches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MparConfig {
    /// Offsets tried at every step, in the refined dimension's unit (deg for roll, pitch
    /// and yaw, mm for x, y and z). Including 0 lets MPAR keep the proposal.
    pub deltas: Vec<f32>,
    /// Steps refined (at most the QPM's horizon); the objective is the predicted quantity
    /// after the last of them.
    pub horizon: usize,
    pub dimension: ActionDimension,
    /// Threads of the tree search (each takes a share of every large tree level).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Predicted errors within this many grams of the best count as ties, which go to the
    /// unrefined proposal: differences far below the QPM's own error (0.16 g one step
    /// ahead on held-out pours) are noise, and following them lets the search stall the
    /// proposal where the model cannot tell the candidates apart (before the flow starts,
    /// every candidate predicts nothing). 0 keeps only exact ties.
    #[serde(default = "default_tie_band_g")]
    pub tie_band_g: f32,
}

fn default_threads() -> usize {
    2
}

fn default_tie_band_g() -> f32 {
    0.05
}

impl Default for MparConfig {
    /// The paper's setting: roll offsets of -0.5, 0 and +0.5 deg over K = 8 steps, 6561
    /// candidates; two threads for the two cores of the target machine.
    fn default() -> Self {
        Self {
            deltas: vec![-0.5, 0.0, 0.5],
            horizon: 8,
            dimension: ActionDimension::Roll,
            threads: default_threads(),
            tie_band_g: default_tie_band_g(),
        }
    }
}

impl MparConfig {
    /// Checks the configuration against a QPM of horizon `qpm_horizon`.
    pub fn validate(&self, qpm_horizon: usize) -> Result<(), MparError> {
        if self.deltas.is_empty() || self.deltas.iter().any(|d| !d.is_finite()) {
            return Err(MparError::Config(
                "deltas must be a non-empty list of finite numbers".into(),
            ));
        }
        if self.horizon == 0 || self.horizon > qpm_horizon {
            return Err(MparError::Config(format!(
                "horizon {} must be between 1 and the QPM's horizon {qpm_horizon}",
                self.horizon
            )));
        }
        if !(self.tie_band_g.is_finite() && self.tie_band_g >= 0.0) {
            return Err(MparError::Config("tie_band_g must be zero or positive".into()));
        }
        if self.threads == 0 || self.threads > 16 {
            return Err(MparError::Config("threads must be between 1 and 16".into()));
        }
        if self.candidates().is_none() {
            return Err(MparError::Config(format!(
                "{} deltas over {} steps is more than {MAX_CANDIDATES} candidates",
                self.deltas.len(),
                self.horizon
            )));
        }
        Ok(())
    }

    /// `m^K`, if it is at most [`MAX_CANDIDATES`].
    pub fn candidates(&self) -> Option<usize> {
        let m = self.deltas.len();
        let mut n: usize = 1;
        for _ in 0..self.horizon {
            n = n.checked_mul(m).filter(|&n| n <= MAX_CANDIDATES)?;
        }
        Some(n)
    }

    /// The candidate that adds nothing anywhere (the unrefined proposal), if 0 is a delta:
    /// ties are broken toward it.
    pub fn unrefined_candidate(&self) -> Option<usize> {
        let zero = self.deltas.iter().position(|&d| d == 0.0)?;
        let m = self.deltas.len();
        Some((0..self.horizon).fold(0, |acc, _| acc * m + zero))
    }

    /// The delta index of `candidate` at each step.
    fn digits(&self, candidate: usize) -> Vec<usize> {
        let m = self.deltas.len();
        let mut digits = vec![0; self.horizon];
        let mut rest = candidate;
        for d in digits.iter_mut().rev() {
            *d = rest % m;
            rest /= m;
        }
        digits
    }
}

/// One refinement request: what has happened, what the policy proposes, what is wanted.
#[derive(Debug, Clone, Copy)]
pub struct MparQuery<'a> {
    /// The QPM history at the current frame (see [`QpmHistory::from_recent`]).
    pub history: &'a QpmHistory,
    /// The skill policy's chunk `a_t..`, at least MPAR's horizon long.
    pub proposal: &'a [[f32; ACTION_DIM]],
    /// q*, grams.
    pub target_g: f32,
}

/// The chosen action and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Refinement {
    /// `a_t^BC + delta_t^(j*)` (Eq. 13): the action to execute now.
    pub action: [f32; ACTION_DIM],
    /// The chosen offsets, one per refined step.
    pub deltas: Vec<f32>,
    /// Index of the chosen candidate (numbering in the module docs).
    pub candidate: usize,
    /// Candidates evaluated, `m^K`.
    pub candidates: usize,
    /// The chosen candidate's predicted quantity after the last refined step, grams.
    pub predicted_final_g: f32,
    /// The chosen candidate's predicted quantities `q_hat_{t+1..=t+K}`, grams.
    pub predicted_path_g: Vec<f32>,
    /// The unrefined proposal's predicted final quantity, when 0 is among the deltas.
    pub unrefined_final_g: Option<f32>,
}

/// What can go wrong refining.
#[derive(Debug, thiserror::Error)]
pub enum MparError {
    #[error("invalid MPAR configuration: {0}")]
    Config(String),
    #[error("{what} has length {actual}, expected {expected}")]
    Length { what: &'static str, expected: usize, actual: usize },
    #[error("the QPM predicted no finite quantity for any candidate")]
    NonFinite,
    #[error("a worker thread of the tree search panicked")]
    Worker,
    #[error("internal error in the tree search: {0}")]
    Internal(&'static str),
    #[error(transparent)]
    Qpm(#[from] QpmError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Checks a query's lengths against the QPM history length and MPAR's horizon.
fn check_query(query: &MparQuery, history: usize, horizon: usize) -> Result<(), MparError> {
    let h = query.history;
    for (what, actual) in
        [("history.hist_dq_g", h.hist_dq_g.len()), ("history.hist_actions", h.hist_actions.len())]
    {
        if actual != history {
            return Err(MparError::Length { what, expected: history, actual });
        }
    }
    if query.proposal.len() < horizon {
        return Err(MparError::Length {
            what: "proposal",
            expected: horizon,
            actual: query.proposal.len(),
        });
    }
    Ok(())
}

/// Eq. 12 over the candidates' predicted final quantities: the smallest `|q_hat - q*|`;
/// the unrefined proposal where its error is within `tie_band_g` of that, else the lowest
/// index among equal errors. Non-finite predictions are never chosen. The error is taken
/// in f64, where it is exact for f32 inputs: in f32 a large target would round nearby
/// errors together and fake ties.
fn select(
    finals_g: &[f32],
    target_g: f32,
    unrefined: Option<usize>,
    tie_band_g: f32,
) -> Result<usize, MparError> {
    let err = |q: f32| (f64::from(q) - f64::from(target_g)).abs();
    let mut best: Option<(usize, f64)> = None;
    for (j, &q) in finals_g.iter().enumerate() {
        let e = err(q);
        if !e.is_finite() {
            continue;
        }
        if best.is_none_or(|(_, b)| e < b) {
            best = Some((j, e));
        }
    }
    let (j, e) = best.ok_or(MparError::NonFinite)?;
    match unrefined {
        Some(z) if finals_g.get(z).is_some_and(|&q| err(q) <= e + f64::from(tie_band_g)) => Ok(z),
        _ => Ok(j),
    }
}

/// Builds the [`Refinement`] for candidate `j`.
fn refinement(
    cfg: &MparConfig,
    query: &MparQuery,
    finals_g: &[f32],
    j: usize,
    predicted_path_g: Vec<f32>,
) -> Refinement {
    let deltas: Vec<f32> = cfg.digits(j).into_iter().map(|d| cfg.deltas[d]).collect();
    let mut action = query.proposal[0];
    action[cfg.dimension.index()] += deltas[0];
    Refinement {
        action,
        deltas,
        candidate: j,
        candidates: finals_g.len(),
        predicted_final_g: finals_g[j],
        predicted_path_g,
        unrefined_final_g: cfg.unrefined_candidate().and_then(|z| finals_g.get(z).copied()),
    }
}
