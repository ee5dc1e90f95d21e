//! MPAR as the paper runs it: all candidates through the QPM as one batch (here in chunks,
//! which measured faster on CPU than one 6561-row batch and bounds the memory).

use candle_core::Device;

use super::{check_query, refinement, select, MparConfig, MparError, MparQuery, Refinement};
use crate::qpm::{Qpm, QpmBatch, ACTION_DIM};

/// Candidates per QPM call.
const CHUNK: usize = 729;

/// The reference implementation of MPAR, on a candle [`Qpm`].
#[derive(Debug, Clone)]
pub struct NaiveMpar {
    qpm: Qpm,
    cfg: MparConfig,
    device: Device,
}

impl NaiveMpar {
    pub fn new(qpm: Qpm, cfg: MparConfig, device: Device) -> Result<Self, MparError> {
        cfg.validate(qpm.config().horizon)?;
        Ok(Self { qpm, cfg, device })
    }

    pub fn config(&self) -> &MparConfig {
        &self.cfg
    }

    /// Predicted quantities `q_hat_{t+1..=t+K}` of every candidate, row-major
    /// (candidates x MPAR horizon), grams.
    pub fn predict_all(&self, query: &MparQuery) -> Result<Vec<f32>, MparError> {
        let qcfg = self.qpm.config();
        let k_mpar = self.cfg.horizon;
        let k_qpm = qcfg.horizon;
        check_query(query, qcfg.history, k_mpar)?;
        let n = self.cfg.candidates().ok_or(MparError::Internal("candidate count"))?;
        let dim = self.cfg.dimension.index();
        let mut out = Vec::with_capacity(n * k_mpar);
        let mut start = 0;
        while start < n {
            let end = (start + CHUNK).min(n);
            let mut actions = Vec::with_capacity((end - start) * k_qpm * ACTION_DIM);
            for j in start..end {
                let digits = self.cfg.digits(j);
                for k in 0..k_qpm {
                    // Steps past MPAR's horizon cannot influence the steps it scores
                    // (causal mask); the proposal, or its last action, fills them.
                    let mut a = query
                        .proposal
                        .get(k)
                        .or(query.proposal.last())
                        .copied()
                        .ok_or(MparError::Internal("empty proposal"))?;
                    if let Some(&d) = digits.get(k) {
                        a[dim] += self.cfg.deltas[d];
                    }
                    actions.extend_from_slice(&a);
                }
            }
            let batch = QpmBatch::for_candidates(query.history, actions, k_qpm, &self.device)?;
            let q = self.qpm.predict_quantity_g(&batch)?.to_vec2::<f32>()?;
            for row in q {
                out.extend_from_slice(&row[..k_mpar]);
            }
            start = end;
        }
        Ok(out)
    }

    /// Refines `query.proposal`'s first action.
    pub fn refine(&self, query: &MparQuery) -> Result<Refinement, MparError> {
        let all = self.predict_all(query)?;
        self.refine_from_predictions(query, &all)
    }

    /// Eq. 12-13 over predictions already made by [`NaiveMpar::predict_all`] for `query`.
    pub fn refine_from_predictions(
        &self,
        query: &MparQuery,
        all_g: &[f32],
    ) -> Result<Refinement, MparError> {
        let k = self.cfg.horizon;
        let n = self.cfg.candidates().ok_or(MparError::Internal("candidate count"))?;
        if all_g.len() != n * k {
            return Err(MparError::Length {
                what: "predictions",
                expected: n * k,
                actual: all_g.len(),
            });
        }
        let finals: Vec<f32> = all_g.chunks_exact(k).map(|row| row[k - 1]).collect();
        let j =
            select(&finals, query.target_g, self.cfg.unrefined_candidate(), self.cfg.tie_band_g)?;
        let path = all_g[j * k..(j + 1) * k].to_vec();
        Ok(refinement(&self.cfg, query, &finals, j, path))
    }
}
