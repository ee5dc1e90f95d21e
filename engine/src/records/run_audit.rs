//! The audit side of a run: a [`RunObserver`] that writes every step and tick of the run
//! loop into an [`AuditWriter`]. Wall-clock time for records comes from a closure the binary
//! passes in (the engine never reads the clock itself).

use crate::records::audit::{Abort, AuditTime, AuditWriter, StepEnd, StepStart, Tick};
use crate::run::executor::{ObserverError, PourOutcome, TickRecord};
use crate::run::run_loop::{RunObserver, StepReport, StepStarted};

/// Ticks between progress records: a crash loses at most this many ticks of evidence of
/// the dispensed mass even if the trace's tail is lost.
pub const PROGRESS_EVERY_TICKS: usize = 10;

/// Writes a run into its audit trail.
pub struct AuditRecorder {
    writer: AuditWriter,
    now: Box<dyn FnMut() -> AuditTime + Send>,
    ticks_since_progress: usize,
    open_step: bool,
}

impl AuditRecorder {
    pub fn new(writer: AuditWriter, now: Box<dyn FnMut() -> AuditTime + Send>) -> Self {
        AuditRecorder { writer, now, ticks_since_progress: 0, open_step: false }
    }

    pub fn writer(&self) -> &AuditWriter {
        &self.writer
    }

    /// Closes the trail with its run_end record; returns the chain head.
    pub fn finish(
        mut self,
        end: crate::records::audit::RunEnd,
    ) -> Result<String, crate::records::audit::AuditError> {
        let time = (self.now)();
        self.writer.run_end(end, time)
    }
}

impl RunObserver for AuditRecorder {
    fn step_started(&mut self, step: &StepStarted) -> Result<(), ObserverError> {
        let start = StepStart {
            index: step.index,
            kind: step.kind,
            target_g: step.target_g,
            tolerance_g: step.tolerance_g,
            material: step.material.clone(),
            source: step.source.clone(),
            prior_dispensed_g: step.prior_dispensed_g,
            scale_zero_g: step.baseline_g,
            start_time_s: step.time_s,
        };
        self.ticks_since_progress = 0;
        self.open_step = true;
        let time = (self.now)();
        Ok(self.writer.step_start(start, time)?)
    }

    fn tick(&mut self, _index: usize, tick: &TickRecord) -> Result<(), ObserverError> {
        if !self.open_step {
            // Ticks before the step opens (taking the baseline) carry no dispensed mass.
            return Ok(());
        }
        let pose = tick.pose.to_array();
        let record = Tick {
            time_s: tick.time_s,
            reading_g: tick.reading_g,
            stable: tick.stable,
            pose,
            action: tick.action.map_or(pose, |a| a.to_array()),
            tilt_deg: tick.pose.roll_deg,
            planning_s: tick.planning_s,
        };
        self.writer.tick(&record)?;
        self.ticks_since_progress += 1;
        if self.ticks_since_progress >= PROGRESS_EVERY_TICKS {
            self.ticks_since_progress = 0;
            let time = (self.now)();
            self.writer.progress(time)?;
        }
        Ok(())
    }

    fn step_finished(&mut self, step: &StepReport) -> Result<(), ObserverError> {
        self.open_step = false;
        let time = (self.now)();
        let Some(pour) = &step.pour else {
            let end = StepEnd::measured(step.index, 0.0, 0.0, None, step.duration_s, "-");
            return Ok(self.writer.step_end(end, time)?);
        };
        if let PourOutcome::Aborted { reason } = &pour.outcome {
            let trip = pour.trip.as_ref().map(|t| crate::records::audit::AbortTrip {
                phase: serde_json::to_value(t.phase)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                time_s: t.time_s,
                dispensed_at_trip_g: t.dispensed_at_trip_g,
                flow_bound_g_per_s: Some(t.flow_bound_g_per_s),
                righted: t.righting.righted,
                upright_after_s: t.righting.upright_after_s,
                last_tilt_deg: t.righting.last_tilt_deg,
                righting_problem: t.righting.problem.clone(),
            });
            let abort = Abort {
                step_index: Some(step.index),
                reason: reason.to_string(),
                dispensed_g: pour.final_g,
                kind: Some(reason.kind().to_string()),
                trip,
            };
            return Ok(self.writer.abort(abort, time)?);
        }
        let mut end = StepEnd::measured(
            step.index,
            pour.target_g,
            pour.final_g,
            None,
            step.duration_s,
            pour.controller.clone(),
        );
        end.outcome = pour.outcome.step_outcome();
        Ok(self.writer.step_end(end, time)?)
    }
}
