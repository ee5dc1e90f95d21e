//! The paper's metrics over a set of pours: mean absolute error, Success@tau, and the
//! overshoot / undershoot decomposition of Eq. 14 and 15 (each a mean over all trials, so
//! `over + under = MAE`).

use serde::{Deserialize, Serialize};

/// Metrics of a group of trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub trials: usize,
    pub mae_g: f64,
    /// Fraction of trials with |error| <= 1 g.
    pub success_at_1g: f64,
    pub overshoot_g: f64,
    pub undershoot_g: f64,
    /// Largest absolute error, grams.
    pub max_error_g: f64,
}

impl Summary {
    /// Summarises signed errors (`final - target`, grams). `None` for no trials.
    pub fn of_signed_errors(errors_g: &[f64]) -> Option<Summary> {
        if errors_g.is_empty() {
            return None;
        }
        let n = errors_g.len() as f64;
        let mean = |f: &dyn Fn(f64) -> f64| errors_g.iter().map(|e| f(*e)).sum::<f64>() / n;
        Some(Summary {
            trials: errors_g.len(),
            mae_g: mean(&|e| e.abs()),
            success_at_1g: mean(&|e| if e.abs() <= 1.0 { 1.0 } else { 0.0 }),
            overshoot_g: mean(&|e| e.max(0.0)),
            undershoot_g: mean(&|e| (-e).max(0.0)),
            max_error_g: errors_g.iter().fold(0.0, |m, e| f64::max(m, e.abs())),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decomposes_error_as_the_paper_does() {
        let s = Summary::of_signed_errors(&[0.5, -0.25, 2.0, 0.0]).unwrap();
        assert_eq!(s.trials, 4);
        assert!((s.mae_g - 0.6875).abs() < 1e-12);
        assert!((s.overshoot_g - 0.625).abs() < 1e-12);
        assert!((s.undershoot_g - 0.0625).abs() < 1e-12);
        assert!((s.overshoot_g + s.undershoot_g - s.mae_g).abs() < 1e-12);
        assert_eq!(s.success_at_1g, 0.75);
        assert_eq!(s.max_error_g, 2.0);
        assert!(Summary::of_signed_errors(&[]).is_none());
    }
}
