//! [`step_rows`]: one row per recipe step from a trail, for `audit show`, `audit export` and
//! the HTML report. A step started again after a resume is one row, with its attempts
//! counted.

use serde::Serialize;

use super::record::{RecordBody, StepKind, StepOutcome};
use super::time::AuditTime;
use super::verify::AuditLog;

/// Where a step stands in the trail.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    WithinTolerance,
    OutOfTolerance,
    BudgetReached,
    Aborted,
    /// Started, then the run stopped (crash) without an end.
    Interrupted,
}

impl StepStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            StepStatus::WithinTolerance => "within_tolerance",
            StepStatus::OutOfTolerance => "out_of_tolerance",
            StepStatus::BudgetReached => "budget_reached",
            StepStatus::Aborted => "aborted",
            StepStatus::Interrupted => "interrupted",
        }
    }
}

impl From<StepOutcome> for StepStatus {
    fn from(o: StepOutcome) -> Self {
        match o {
            StepOutcome::WithinTolerance => StepStatus::WithinTolerance,
            StepOutcome::OutOfTolerance => StepStatus::OutOfTolerance,
            StepOutcome::BudgetReached => StepStatus::BudgetReached,
            StepOutcome::Aborted => StepStatus::Aborted,
        }
    }
}

/// One recipe step as the trail records it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepRow {
    /// The step's number as `run` prints it: its position in the recipe, from 1.
    pub step: usize,
    /// Its index in the plan, from 0 (as the records carry it).
    pub index: usize,
    pub kind: StepKind,
    pub material: Option<String>,
    pub source: Option<String>,
    pub target_g: f64,
    pub tolerance_g: Option<f64>,
    pub final_g: Option<f64>,
    pub error_g: Option<f64>,
    pub overshoot_g: Option<f64>,
    pub undershoot_g: Option<f64>,
    pub duration_s: Option<f64>,
    pub controller: Option<String>,
    pub status: StepStatus,
    /// Times the step was started (more than 1 after a resume).
    pub attempts: usize,
    pub started: AuditTime,
    pub abort_reason: Option<String>,
    /// For aborted and interrupted steps: the mass dispensed, as recorded.
    pub dispensed_g: Option<f64>,
}

/// The steps of a trail in the order they were first started.
pub fn step_rows(log: &AuditLog) -> Vec<StepRow> {
    let mut rows: Vec<StepRow> = Vec::new();
    for (_, rec) in &log.records {
        match &rec.body {
            RecordBody::StepStart(s) => {
                if let Some(row) = rows.iter_mut().find(|r| r.index == s.index) {
                    row.attempts += 1;
                    row.status = StepStatus::Interrupted;
                    continue;
                }
                rows.push(StepRow {
                    step: s.index + 1,
                    index: s.index,
                    kind: s.kind,
                    material: s.material.clone(),
                    source: s.source.clone(),
                    target_g: s.target_g,
                    tolerance_g: s.tolerance_g,
                    final_g: None,
                    error_g: None,
                    overshoot_g: None,
                    undershoot_g: None,
                    duration_s: None,
                    controller: None,
                    status: StepStatus::Interrupted,
                    attempts: 1,
                    started: rec.time,
                    abort_reason: None,
                    dispensed_g: Some(s.prior_dispensed_g),
                });
            }
            RecordBody::Progress(p) => {
                if let Some(row) = rows.iter_mut().find(|r| r.index == p.index) {
                    row.dispensed_g = Some(p.dispensed_g);
                }
            }
            RecordBody::StepEnd(e) => {
                if let Some(row) = rows.iter_mut().find(|r| r.index == e.index) {
                    row.final_g = Some(e.final_g);
                    row.error_g = Some(e.error_g);
                    row.overshoot_g = Some(e.overshoot_g);
                    row.undershoot_g = Some(e.undershoot_g);
                    row.duration_s = Some(e.duration_s);
                    row.controller = Some(e.controller.clone());
                    row.status = e.outcome.into();
                    row.dispensed_g = Some(e.final_g);
                }
            }
            RecordBody::Abort(a) => {
                if let Some(row) = a.step_index.and_then(|i| rows.iter_mut().find(|r| r.index == i))
                {
                    row.status = StepStatus::Aborted;
                    row.abort_reason = Some(a.reason.clone());
                    row.dispensed_g = Some(a.dispensed_g);
                }
            }
            RecordBody::Resume(r) => {
                if let (Some(i), Some(d)) = (r.interrupted_step, r.dispensed_g) {
                    if let Some(row) = rows.iter_mut().find(|row| row.index == i) {
                        row.dispensed_g = Some(d);
                    }
                }
            }
            RecordBody::RunStart(_) | RecordBody::RunEnd(_) => {}
        }
    }
    // The open step's latest tick is newer than any record of it.
    if let Ok(state) = super::recover::state_of(log) {
        if let Some(i) = state.interrupted {
            if let Some(row) =
                rows.iter_mut().find(|r| r.index == i.index && r.status == StepStatus::Interrupted)
            {
                row.dispensed_g = Some(i.dispensed_g);
            }
        }
    }
    rows
}
