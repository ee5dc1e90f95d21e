//! The step executor: runs one pour on a station under a [`Controller`].
//!
//! Before a pour the caller takes a baseline ([`Executor::take_baseline`]: a stable reading;
//! the step's quantity is net of it), so that it can record where the step's mass is counted
//! from before anything moves. The pour then runs its phases in order: approach (move
//! upright to the pour pose above the vessel), pour (the controller at the control rate,
//! every reading checked by the [`SafetyMonitor`]), right (back to upright), settle (wait
//! until the balance is stable and the reading has stopped changing, so mass in flight and
//! drain-down have landed), then the final quantity.
//!
//! Every tick is handed to a [`StepObserver`] (traces, demonstrations, progress bars).
//! Time comes only from the station's clock. On any fault (the controller's errors
//! included) the container is righted and the step ends as [`PourOutcome::Aborted`] with
//! the mass dispensed so far.
//!
//! The executor owns safety whatever the controller asks: every command's true tilt (the
//! container axis from vertical, from all three rotations) is cut back to the container's
//! safe tilt, its position to a sphere of `envelope_mm` around the pour pose, and a command
//! that is not a number aborts the step.
//!
//! Every pour has a time budget ([`PourSpec::time_budget_s`], told to the controller): once
//! the pouring phase has lasted that long the executor rights the container, lets the
//! balance settle and ends the step with its error as [`PourOutcome::BudgetReached`]. The
//! safety monitor's hard time limit stays above the budget
//! ([`crate::language::budget::hard_time_limit_s`]).

use quama_station::{Pose, ScaleReading};
use serde::{Deserialize, Serialize};

use crate::language::budget;
use crate::language::profile::{ContainerProfile, MaterialProfile};
use crate::records::audit::StepOutcome;
use crate::run::control::{
    ControlError, Controller, Decision, Observation, PourContext, PourHistory,
};
use crate::run::safety::{AbortReason, Device, PourBounds, SafetyLimits, SafetyMonitor, TickView};
use crate::run::station::Station;
use crate::run::stop::StopRequest;

/// Timing and tolerances of the executor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecutorConfig {
    /// Control period, seconds (10 Hz).
    pub period_s: f64,
    /// The arm counts as arrived within this distance, mm and deg.
    pub arrive_mm: f64,
    pub arrive_deg: f64,
    /// Longest time to reach a pose (approach, righting), seconds.
    pub move_timeout_s: f64,
    /// Longest wait for a stable baseline before pouring, seconds.
    pub baseline_timeout_s: f64,
    /// After righting: the reading must stay within `settle_band_g` for `settle_window_s`
    /// with the stable flag set; give up waiting after `settle_timeout_s`.
    pub settle_band_g: f64,
    pub settle_window_s: f64,
    pub settle_timeout_s: f64,
    /// Largest distance a pour command may move the container from the pour pose, mm: a
    /// learned policy may shake or shift the container, but not leave the vessel.
    pub envelope_mm: f64,
    pub safety: SafetyLimits,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            period_s: 0.1,
            arrive_mm: 1.0,
            arrive_deg: 0.5,
            move_timeout_s: 20.0,
            baseline_timeout_s: 10.0,
            settle_band_g: 0.02,
            settle_window_s: 1.0,
            settle_timeout_s: 30.0,
            envelope_mm: 50.0,
            safety: SafetyLimits::default(),
        }
    }
}

/// One pour to execute.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourSpec {
    pub target_g: f64,
    pub tolerance_g: f64,
    /// Upright pose above the vessel where pouring starts.
    pub pour_pose: Pose,
    pub material: MaterialProfile,
    /// The source container; its safe tilt bounds every command.
    pub container: ContainerProfile,
    /// Mass in the source container before this step, grams.
    pub fill_g: f64,
    /// Longest the pouring phase may take, seconds; `None` is the protocol rule
    /// ([`crate::language::budget::default_time_limit_s`]) for the target.
    pub time_budget_s: Option<f64>,
    /// Grams already dispensed towards this target by an earlier, interrupted attempt; the
    /// executor pours only the remainder and reports the total.
    pub already_dispensed_g: f64,
    /// The balance reading this attempt's mass is counted from, grams.
    pub baseline_g: f64,
}

/// What a pour's mass is counted from: `prior + reading - baseline`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PourBasis {
    /// Mass dispensed by earlier attempts, grams.
    pub prior_dispensed_g: f64,
    /// The balance reading this attempt counts from, grams.
    pub baseline_g: f64,
}

/// Why a pour could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetUpError {
    #[error("pick: {0}")]
    Pick(crate::run::station::SourceError),
    #[error("baseline: {0}")]
    Baseline(AbortReason),
}

/// The phase a tick belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Approach,
    Baseline,
    Pour,
    Right,
    Settle,
}

/// One control tick as recorded: what was read and what was commanded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    pub phase: Phase,
    pub time_s: f64,
    /// Net quantity of this step (including any earlier attempt's), grams.
    pub quantity_g: f64,
    /// The raw balance reading, grams.
    pub reading_g: f64,
    pub stable: bool,
    pub pose: Pose,
    /// The pose commanded after this reading, if any.
    pub action: Option<Pose>,
    /// How long the controller took to decide this pour tick (wall clock, from the
    /// station's [`PlanningClock`](crate::run::station::PlanningClock)), seconds; `None`
    /// outside the pouring phase or without a planning clock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planning_s: Option<f64>,
}

/// Receives the ticks of a step as they happen. An error stops the pour at this tick:
/// nothing more is commanded, the container is righted and the step is aborted with
/// [`AbortReason::RecordFault`] (a run must not go on unrecorded).
pub trait StepObserver {
    fn on_tick(&mut self, tick: &TickRecord) -> Result<(), ObserverError>;
}

/// Why an observer could not take a tick, a step or a run's end.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObserverError {
    #[error("cannot write the audit trail: {0}")]
    Audit(#[from] crate::records::audit::AuditError),
    #[error("cannot save the simulated station's state: {0}")]
    StationState(crate::run::sim_station::SimStateError),
}

/// An observer that keeps nothing.
pub struct NoObserver;

impl StepObserver for NoObserver {
    fn on_tick(&mut self, _tick: &TickRecord) -> Result<(), ObserverError> {
        Ok(())
    }
}

impl<F: FnMut(&TickRecord)> StepObserver for F {
    fn on_tick(&mut self, tick: &TickRecord) -> Result<(), ObserverError> {
        self(tick);
        Ok(())
    }
}

/// How a pour ended, with the details the run needs: whether a pour cut at its budget was
/// within tolerance, why an aborted one stopped. Its kind is the one [`StepOutcome`] the
/// audit trail records ([`PourOutcome::step_outcome`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum PourOutcome {
    WithinTolerance,
    OutOfTolerance,
    /// The time budget ran out before the controller stopped: the container was righted
    /// and the step ended with whatever error it had.
    BudgetReached {
        within_tolerance: bool,
    },
    Aborted {
        reason: AbortReason,
    },
}

impl PourOutcome {
    /// How the step ended, without the details.
    pub fn step_outcome(&self) -> StepOutcome {
        match self {
            PourOutcome::WithinTolerance => StepOutcome::WithinTolerance,
            PourOutcome::OutOfTolerance => StepOutcome::OutOfTolerance,
            PourOutcome::BudgetReached { .. } => StepOutcome::BudgetReached,
            PourOutcome::Aborted { .. } => StepOutcome::Aborted,
        }
    }

    /// Whether the final quantity is within the tolerance (never for an aborted step).
    pub fn within_tolerance(&self) -> bool {
        match self {
            PourOutcome::WithinTolerance => true,
            PourOutcome::BudgetReached { within_tolerance } => *within_tolerance,
            PourOutcome::OutOfTolerance | PourOutcome::Aborted { .. } => false,
        }
    }
}

/// The result of one pour, in the paper's terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PourResult {
    pub target_g: f64,
    pub final_g: f64,
    /// `final - target`; positive is overshoot.
    pub signed_error_g: f64,
    pub overshoot_g: f64,
    pub undershoot_g: f64,
    pub duration_s: f64,
    /// Time from the first tilt command to the righting command, seconds.
    pub pour_s: f64,
    pub controller: String,
    pub settled: bool,
    pub outcome: PourOutcome,
    /// Pour ticks whose decision took longer than the control period (each is logged as it
    /// happens): on hardware such a tick's command goes out late.
    #[serde(default)]
    pub late_ticks: usize,
    /// The longest decision of the pour, seconds (`None` without a planning clock).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_planning_s: Option<f64>,
    /// How an aborted pour was stopped and righted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trip: Option<Trip>,
}

/// What happened when a fault, the safety monitor or a signal stopped a pour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trip {
    /// The phase the trip happened in.
    pub phase: Phase,
    /// Station time of the detection, seconds.
    pub time_s: f64,
    /// The step's mass as the engine knew it at the trip, grams.
    pub dispensed_at_trip_g: f64,
    /// The largest flow the monitor allowed this container and material, g/s: what may
    /// have landed unseen while a balance was blind.
    pub flow_bound_g_per_s: f64,
    pub righting: Righting,
}

/// How righting the container after a trip went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Righting {
    /// The arm reported the container upright.
    pub righted: bool,
    /// Seconds from the trip to the arm reporting upright (`None`: not righted).
    pub upright_after_s: Option<f64>,
    /// The last tilt the arm reported, degrees (`None`: it never answered).
    pub last_tilt_deg: Option<f64>,
    /// What went wrong while righting, if anything.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

impl PourResult {
    pub fn abs_error_g(&self) -> f64 {
        self.signed_error_g.abs()
    }

    /// Sets the final mass, grams, and the errors that follow from it.
    pub fn set_final_g(&mut self, final_g: f64) {
        self.final_g = final_g;
        self.signed_error_g = final_g - self.target_g;
        self.overshoot_g = self.signed_error_g.max(0.0);
        self.undershoot_g = (-self.signed_error_g).max(0.0);
    }
}

/// Executes pours on one station.
pub struct Executor<'a> {
    station: &'a mut Station,
    config: ExecutorConfig,
    interrupt: Option<&'a StopRequest>,
}

/// Internal: the step failed; carries why.
type Fault = AbortReason;

impl<'a> Executor<'a> {
    pub fn new(station: &'a mut Station, config: ExecutorConfig) -> Self {
        Executor { station, config, interrupt: None }
    }

    /// Station time now, seconds.
    pub fn now_s(&self) -> f64 {
        self.station.clock.now_s()
    }

    /// A stop request that, once made (a signal), aborts the running step at its next tick.
    pub fn with_interrupt(mut self, flag: &'a StopRequest) -> Self {
        self.interrupt = Some(flag);
        self
    }

    /// Runs one pour to its end. Never returns early with the container tilted.
    pub async fn pour(
        &mut self,
        spec: &PourSpec,
        controller: &mut dyn Controller,
        observer: &mut dyn StepObserver,
    ) -> PourResult {
        let start_s = self.station.clock.now_s();
        let bounds = PourBounds::from_profiles(
            &spec.material,
            &spec.container,
            (spec.fill_g - spec.already_dispensed_g).max(0.0),
            spec.target_g,
            spec.tolerance_g,
            self.station.scale.info(),
            &self.config.safety,
        );
        let monitor = SafetyMonitor::new(
            self.config.safety,
            bounds,
            spec.pour_pose.with_roll_deg(0.0),
            self.config.envelope_mm,
            self.config.period_s,
        );
        let mut progress = Progress {
            baseline_g: Some(spec.baseline_g),
            last_reading: None,
            pour_start_s: None,
            late_ticks: 0,
            max_planning_s: None,
            monitor: Some(monitor),
            phase: Phase::Approach,
            command: None,
            last_pose: None,
        };
        let run = self.pour_phases(spec, controller, observer, &mut progress).await;
        let mut trip = None;
        let (final_g, settled, pour_s, outcome) = match run {
            Ok(done) => {
                let within = (done.final_g - spec.target_g).abs() <= spec.tolerance_g;
                let outcome = match (done.budget_reached, within) {
                    (true, within_tolerance) => PourOutcome::BudgetReached { within_tolerance },
                    (false, true) => PourOutcome::WithinTolerance,
                    (false, false) => PourOutcome::OutOfTolerance,
                };
                (done.final_g, done.settled, done.pour_s, outcome)
            }
            Err(reason) => {
                let trip_s = self.now_s();
                let pour_s = progress.pour_start_s.map_or(0.0, |t| trip_s - t);
                let phase = progress.phase;
                let dispensed_at_trip_g =
                    spec.already_dispensed_g + progress.net_g().unwrap_or(0.0);
                tracing::warn!(%reason, ?phase, time_s = trip_s, "safety trip: righting the container");
                let righting = self.right_after_fault(spec, observer, &mut progress, trip_s).await;
                let mut settled = false;
                if righting.righted && !reason.balance_suspect() {
                    // The balance is sound: let what is in flight land, so the recorded mass
                    // is final (a second Ctrl-C skips this wait; the container is upright).
                    settled = self.settle_after_fault(spec, observer, &mut progress).await;
                }
                let dispensed_g = spec.already_dispensed_g + progress.net_g().unwrap_or(0.0);
                let flow_bound_g_per_s =
                    progress.monitor.as_ref().map_or(0.0, |m| m.bounds().max_flow_g_per_s);
                trip = Some(Trip {
                    phase,
                    time_s: trip_s,
                    dispensed_at_trip_g,
                    flow_bound_g_per_s,
                    righting,
                });
                (dispensed_g, settled, pour_s, PourOutcome::Aborted { reason })
            }
        };
        let mut result = PourResult {
            target_g: spec.target_g,
            final_g,
            signed_error_g: 0.0,
            overshoot_g: 0.0,
            undershoot_g: 0.0,
            duration_s: self.station.clock.now_s() - start_s,
            pour_s,
            controller: controller.name().to_string(),
            settled,
            outcome,
            late_ticks: progress.late_ticks,
            max_planning_s: progress.max_planning_s,
            trip,
        };
        result.set_final_g(final_g);
        result
    }

    async fn pour_phases(
        &mut self,
        spec: &PourSpec,
        controller: &mut dyn Controller,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
    ) -> Result<Done, Fault> {
        let upright = spec.pour_pose.with_roll_deg(0.0);
        self.move_to(upright, Phase::Approach, spec, observer, progress).await?;
        let pour_start_s = self.station.clock.now_s();
        progress.pour_start_s = Some(pour_start_s);
        progress.phase = Phase::Pour;
        let budget_reached = self.pour_loop(spec, controller, observer, progress).await?;
        let pour_s = self.station.clock.now_s() - pour_start_s;
        progress.phase = Phase::Right;
        self.move_to(upright, Phase::Right, spec, observer, progress).await?;
        progress.phase = Phase::Settle;
        let settled = self.settle(spec, observer, progress).await?;
        if !settled {
            // An unsettled final reading is no measurement: never within tolerance.
            return Err(AbortReason::Unsettled { waited_s: self.config.settle_timeout_s });
        }
        let final_g = spec.already_dispensed_g + progress.net_g().unwrap_or(0.0);
        Ok(Done { final_g, settled, pour_s, budget_reached })
    }

    async fn pour_loop(
        &mut self,
        spec: &PourSpec,
        controller: &mut dyn Controller,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
    ) -> Result<bool, Fault> {
        let time_budget_s =
            spec.time_budget_s.unwrap_or_else(|| budget::default_time_limit_s(spec.target_g));
        let context = PourContext {
            target_g: spec.target_g,
            tolerance_g: spec.tolerance_g,
            start_pose: spec.pour_pose.with_roll_deg(0.0),
            max_tilt_deg: spec.container.max_safe_tilt_deg,
            envelope_mm: self.config.envelope_mm,
            period_s: self.config.period_s,
            time_budget_s,
            material: spec.material.clone(),
            container: spec.container.clone(),
            fill_g: (spec.fill_g - spec.already_dispensed_g).max(0.0),
            scale: self.station.scale.info(),
        };
        controller.reset(&context).map_err(controller_fault)?;
        let now_s = self.station.clock.now_s();
        let start_s = now_s;
        let hard_limit_s = budget::hard_time_limit_s(time_budget_s, self.config.safety.max_pour_s);
        if let Some(monitor) = progress.monitor.as_mut() {
            monitor.start_pour(now_s, hard_limit_s);
        }
        let mut history = PourHistory::default();
        let mut next_tick_s = now_s;
        loop {
            let (reading, pose) = self.observe_checked(Phase::Pour, spec, progress).await?;
            let now_s = self.station.clock.now_s();
            let quantity_g = spec.already_dispensed_g + progress.net_g().unwrap_or(0.0);
            history.observations.push(Observation {
                time_s: now_s,
                reading_time_s: reading.time_s,
                quantity_g,
                stable: reading.is_stable(),
                pose,
            });
            // Out of time: the executor stops the pour itself, whatever the controller wants.
            let out_of_time = now_s - start_s >= time_budget_s - 1e-9;
            let planning_start_s = self.station.planning_clock.as_ref().map(|c| c.now_s());
            let decision = if out_of_time {
                Decision::Stop
            } else {
                controller.act(&history, &context).map_err(controller_fault)?
            };
            let planning_s = match (&self.station.planning_clock, planning_start_s) {
                (Some(clock), Some(t0)) => Some((clock.now_s() - t0).max(0.0)),
                _ => None,
            };
            if let Some(p) = planning_s {
                progress.max_planning_s = Some(progress.max_planning_s.map_or(p, |m| m.max(p)));
                if p > self.config.period_s {
                    progress.late_ticks += 1;
                    tracing::warn!(
                        controller = controller.name(),
                        planning_ms = p * 1e3,
                        period_ms = self.config.period_s * 1e3,
                        time_s = now_s,
                        "a pour tick missed its control period"
                    );
                }
            }
            // On stop, this tick's command is the executor's own: back to upright.
            let action = match decision {
                Decision::Move(target) => bound_command(target, &context)?,
                Decision::Stop => context.start_pose,
            };
            observer
                .on_tick(&TickRecord {
                    phase: Phase::Pour,
                    time_s: now_s,
                    quantity_g,
                    reading_g: reading.grams,
                    stable: reading.is_stable(),
                    pose,
                    action: Some(action),
                    planning_s,
                })
                .map_err(record_fault)?;
            progress.command = Some(action);
            self.station.arm.command_pose(action).await.map_err(arm_fault)?;
            history.actions.push(action);
            next_tick_s += self.config.period_s;
            self.sleep_until(next_tick_s).await?;
            if decision == Decision::Stop {
                return Ok(out_of_time);
            }
        }
    }

    /// Streams `target` until the arm reports it there.
    async fn move_to(
        &mut self,
        target: Pose,
        phase: Phase,
        spec: &PourSpec,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
    ) -> Result<(), Fault> {
        let deadline_s = self.station.clock.now_s() + self.config.move_timeout_s;
        loop {
            let (reading, pose) = self.observe_checked(phase, spec, progress).await?;
            let now_s = self.station.clock.now_s();
            let (distance_mm, distance_deg) = pose.distance(&target);
            let arrived =
                distance_mm <= self.config.arrive_mm && distance_deg <= self.config.arrive_deg;
            if arrived {
                // The next phase records this instant as its first tick.
                return Ok(());
            }
            self.record(phase, spec, progress, &reading, pose, Some(target), observer)?;
            if now_s > deadline_s {
                return Err(AbortReason::ArmFault {
                    message: format!(
                        "did not reach the {phase:?} pose within {:.0} s ({distance_mm:.1} mm, \
                         {distance_deg:.1} deg away)",
                        self.config.move_timeout_s
                    ),
                });
            }
            progress.command = Some(target);
            self.station.arm.command_pose(target).await.map_err(arm_fault)?;
            self.sleep_until(now_s + self.config.period_s).await?;
        }
    }

    /// Sets a pour up, the same way for a run's step and an evaluation trial: picks the
    /// container in `slot`, then counts the pour from a stable baseline taken now, or, for a
    /// resumed attempt, from the interrupted attempt's own (see
    /// [`InterruptedPour`](crate::run::run_loop::InterruptedPour)). Returns `spec` with its
    /// count filled in.
    pub async fn set_up_pour(
        &mut self,
        slot: &str,
        spec: PourSpec,
        resumed: Option<PourBasis>,
        observer: &mut dyn StepObserver,
    ) -> Result<PourSpec, SetUpError> {
        self.station.sources.pick(slot).await.map_err(SetUpError::Pick)?;
        let basis = match resumed {
            Some(basis) => basis,
            None => PourBasis {
                prior_dispensed_g: 0.0,
                baseline_g: self.take_baseline(observer).await.map_err(SetUpError::Baseline)?.grams,
            },
        };
        Ok(PourSpec {
            already_dispensed_g: basis.prior_dispensed_g,
            baseline_g: basis.baseline_g,
            ..spec
        })
    }

    /// Waits (up to the baseline timeout) for a stable reading to count a pour from. The
    /// container must be upright and still.
    pub async fn take_baseline(
        &mut self,
        observer: &mut dyn StepObserver,
    ) -> Result<ScaleReading, AbortReason> {
        let mut progress = Progress {
            baseline_g: None,
            last_reading: None,
            pour_start_s: None,
            late_ticks: 0,
            max_planning_s: None,
            monitor: None,
            phase: Phase::Baseline,
            command: None,
            last_pose: None,
        };
        let deadline_s = self.station.clock.now_s() + self.config.baseline_timeout_s;
        loop {
            self.check_interrupt()?;
            let (reading, pose) = self.observe(&mut progress).await?;
            let now_s = self.station.clock.now_s();
            observer
                .on_tick(&TickRecord {
                    phase: Phase::Baseline,
                    time_s: now_s,
                    quantity_g: 0.0,
                    reading_g: reading.grams,
                    stable: reading.is_stable(),
                    pose,
                    action: None,
                    planning_s: None,
                })
                .map_err(record_fault)?;
            if !reading.has_weight() {
                return Err(AbortReason::ScaleRange);
            }
            if reading.is_stable() || now_s > deadline_s {
                if !reading.is_stable() {
                    tracing::warn!("balance not stable before pouring; using a dynamic baseline");
                }
                return Ok(reading);
            }
            self.sleep_until(now_s + self.config.period_s).await?;
        }
    }

    /// Waits for the reading to settle after righting. Returns whether it did in time.
    async fn settle(
        &mut self,
        spec: &PourSpec,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
    ) -> Result<bool, Fault> {
        let start_s = self.station.clock.now_s();
        let mut window: std::collections::VecDeque<(f64, f64)> = Default::default();
        loop {
            let (reading, pose) = self.observe_checked(Phase::Settle, spec, progress).await?;
            let now_s = self.station.clock.now_s();
            self.record(Phase::Settle, spec, progress, &reading, pose, None, observer)?;
            if !reading.has_weight() {
                return Err(AbortReason::ScaleRange);
            }
            window.push_back((now_s, reading.grams));
            // Keep the newest reading at least a window old: on a wall clock ticks are not
            // exactly a period apart, so dropping everything older than the window would
            // leave a window that never quite spans it, and settling would always time out.
            while window
                .get(1)
                .is_some_and(|(t, _)| now_s - t >= self.config.settle_window_s - 1e-9)
            {
                window.pop_front();
            }
            let spans_window = window
                .front()
                .is_some_and(|(t, _)| now_s - t >= self.config.settle_window_s - 1e-9);
            let (low, high) =
                window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, g)| {
                    (lo.min(*g), hi.max(*g))
                });
            if spans_window && reading.is_stable() && high - low <= self.config.settle_band_g {
                return Ok(true);
            }
            if now_s - start_s > self.config.settle_timeout_s {
                return Ok(false);
            }
            self.sleep_until(now_s + self.config.period_s).await?;
        }
    }

    /// After a trip: rights the container using the arm alone (the fault may be the
    /// balance's, so it is never read here: a dead balance would hold each command back by
    /// its timeout), at the arm's own safe speed, retrying a failed arm until the move
    /// timeout; an arm error or warning is cleared once so that it can move. Ticks are
    /// recorded with the last reading known. Returns how it went.
    async fn right_after_fault(
        &mut self,
        spec: &PourSpec,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
        trip_s: f64,
    ) -> Righting {
        let upright = spec.pour_pose.with_roll_deg(0.0);
        let deadline_s = trip_s + self.config.move_timeout_s;
        let mut last_tilt_deg = progress.last_pose.map(|p| p.tilt_deg());
        let mut problem: Option<String> = None;
        // An arm that fails is asked to recover (clear its error, reconnect) at most twice
        // a second until the deadline.
        let mut next_recover_s = f64::NEG_INFINITY;
        loop {
            let now_s = self.now_s();
            match self.read_arm().await {
                Ok(pose) => {
                    last_tilt_deg = Some(pose.tilt_deg());
                    let reading = ScaleReading {
                        time_s: now_s,
                        grams: progress.last_reading.unwrap_or(spec.baseline_g),
                        status: quama_station::WeightStatus::Dynamic,
                    };
                    // Righting goes on whatever the observer says: the fault may be its own.
                    let recorded = self.record(
                        Phase::Right,
                        spec,
                        progress,
                        &reading,
                        pose,
                        Some(upright),
                        observer,
                    );
                    if let Err(err) = recorded {
                        tracing::error!("while righting the container: {err}");
                    }
                    let (distance_mm, distance_deg) = pose.distance(&upright);
                    if distance_mm <= self.config.arrive_mm
                        && distance_deg <= self.config.arrive_deg
                    {
                        return Righting {
                            righted: true,
                            upright_after_s: Some(now_s - trip_s),
                            last_tilt_deg,
                            problem,
                        };
                    }
                    if let Err(err) = self.station.arm.command_pose(upright).await {
                        tracing::error!("cannot right the container: {err}");
                        problem = Some(format!("cannot command upright: {err}"));
                        if now_s >= next_recover_s {
                            next_recover_s = now_s + 0.5;
                            if let Err(err) = self.station.arm.recover().await {
                                tracing::error!("cannot clear the arm's error: {err}");
                            }
                        }
                    }
                }
                Err(err) => {
                    tracing::error!("cannot read the arm to right the container: {err}");
                    problem = Some(format!("cannot read the arm: {err}"));
                    if now_s >= next_recover_s {
                        next_recover_s = now_s + 0.5;
                        if let Err(err) = self.station.arm.recover().await {
                            tracing::error!("cannot clear the arm's error: {err}");
                        }
                    }
                }
            }
            if now_s > deadline_s {
                tracing::error!("the container did not reach upright after a fault");
                let _ = self.station.arm.stop().await;
                let message = format!(
                    "not upright within {:.0} s{}",
                    self.config.move_timeout_s,
                    problem.map(|p| format!(" ({p})")).unwrap_or_default()
                );
                return Righting {
                    righted: false,
                    upright_after_s: None,
                    last_tilt_deg,
                    problem: Some(message),
                };
            }
            if let Err(err) = self.sleep_until(now_s + self.config.period_s).await {
                let _ = self.station.arm.stop().await;
                return Righting {
                    righted: false,
                    upright_after_s: None,
                    last_tilt_deg,
                    problem: Some(err.to_string()),
                };
            }
        }
    }

    /// After a trip, with the container upright and the balance sound: waits (up to the
    /// settle timeout, or until a second stop request) for the balance to settle, so that
    /// the abort records what landed. Any failure ends the wait; nothing is commanded.
    async fn settle_after_fault(
        &mut self,
        spec: &PourSpec,
        observer: &mut dyn StepObserver,
        progress: &mut Progress,
    ) -> bool {
        let start_s = self.now_s();
        let mut window: std::collections::VecDeque<(f64, f64)> = Default::default();
        loop {
            if self.interrupt.is_some_and(|stop| stop.urgent()) {
                return false;
            }
            let Ok(reading) = self.read_scale().await else { return false };
            let Ok(pose) = self.read_arm().await else { return false };
            let now_s = self.now_s();
            if !reading.has_weight()
                || now_s - reading.time_s > self.config.safety.max_reading_age_s
            {
                return false;
            }
            progress.last_reading = Some(reading.grams);
            if let Err(err) =
                self.record(Phase::Settle, spec, progress, &reading, pose, None, observer)
            {
                tracing::error!("while settling after a trip: {err}");
            }
            window.push_back((now_s, reading.grams));
            while window
                .get(1)
                .is_some_and(|(t, _)| now_s - t >= self.config.settle_window_s - 1e-9)
            {
                window.pop_front();
            }
            let spans = window
                .front()
                .is_some_and(|(t, _)| now_s - t >= self.config.settle_window_s - 1e-9);
            let (low, high) =
                window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, g)| {
                    (lo.min(*g), hi.max(*g))
                });
            if spans && reading.is_stable() && high - low <= self.config.settle_band_g {
                return true;
            }
            if now_s - start_s > self.config.settle_timeout_s {
                return false;
            }
            if self.sleep_until(now_s + self.config.period_s).await.is_err() {
                return false;
            }
        }
    }

    /// Observes one tick of `phase` and has the safety monitor judge it; a stop request
    /// trips here too, so every tick of every phase can be stopped.
    async fn observe_checked(
        &mut self,
        phase: Phase,
        spec: &PourSpec,
        progress: &mut Progress,
    ) -> Result<(ScaleReading, Pose), Fault> {
        progress.phase = phase;
        self.check_interrupt()?;
        let trusted_g = progress.last_reading;
        let (reading, pose) = self.observe(progress).await?;
        let now_s = self.now_s();
        let net_g = progress.net_g().unwrap_or(0.0);
        let view = TickView {
            phase,
            now_s,
            reading: &reading,
            net_g,
            dispensed_g: spec.already_dispensed_g + net_g,
            pose,
            command: progress.command,
        };
        if let Some(monitor) = progress.monitor.as_mut() {
            if let Err(reason) = monitor.check(&view) {
                if reason.balance_suspect() {
                    // The tripping reading is no evidence of the mass: keep the last good one.
                    progress.last_reading = trusted_g;
                }
                return Err(reason);
            }
        }
        Ok((reading, pose))
    }

    async fn observe(&mut self, progress: &mut Progress) -> Result<(ScaleReading, Pose), Fault> {
        let reading = self.read_scale().await?;
        let pose = self.read_arm().await?;
        progress.last_pose = Some(pose);
        if reading.has_weight() {
            progress.last_reading = Some(reading.grams);
        }
        Ok((reading, pose))
    }

    /// One balance reading, or [`AbortReason::Silent`] once the balance has taken longer
    /// than `max_reply_s` of station time to answer: a read never waits out the driver's
    /// own, longer timeout while the container may be tilted.
    async fn read_scale(&mut self) -> Result<ScaleReading, Fault> {
        let waited_s = self.config.safety.max_reply_s;
        let station = &mut *self.station;
        let read = station.scale.read();
        let read =
            async { read.await.map_err(|e| AbortReason::ScaleFault { message: e.to_string() }) };
        within_reply_time(station.clock.as_mut(), waited_s, Device::Scale, read).await
    }

    /// The arm's pose, with the same deadline as [`Self::read_scale`].
    async fn read_arm(&mut self) -> Result<Pose, Fault> {
        let waited_s = self.config.safety.max_reply_s;
        let station = &mut *self.station;
        let read = station.arm.pose();
        let read = async { read.await.map_err(arm_fault) };
        within_reply_time(station.clock.as_mut(), waited_s, Device::Arm, read).await
    }

    #[allow(clippy::too_many_arguments)]
    fn record(
        &self,
        phase: Phase,
        spec: &PourSpec,
        progress: &Progress,
        reading: &ScaleReading,
        pose: Pose,
        action: Option<Pose>,
        observer: &mut dyn StepObserver,
    ) -> Result<(), Fault> {
        observer
            .on_tick(&TickRecord {
                phase,
                time_s: self.station.clock.now_s(),
                quantity_g: spec.already_dispensed_g + progress.net_g().unwrap_or(0.0),
                reading_g: reading.grams,
                stable: reading.is_stable(),
                pose,
                action,
                planning_s: None,
            })
            .map_err(record_fault)
    }

    async fn sleep_until(&mut self, t_s: f64) -> Result<(), Fault> {
        self.station
            .clock
            .sleep_until(t_s)
            .await
            .map_err(|e| AbortReason::ClockFault { message: e.to_string() })
    }

    fn check_interrupt(&self) -> Result<(), Fault> {
        match self.interrupt.and_then(|stop| stop.signal()) {
            Some(signal) => Err(signal.reason()),
            None => Ok(()),
        }
    }
}

struct Done {
    final_g: f64,
    settled: bool,
    pour_s: f64,
    /// The pour ended on its time budget, not on the controller's stop.
    budget_reached: bool,
}

/// What is known of the step's quantity while it runs.
struct Progress {
    baseline_g: Option<f64>,
    last_reading: Option<f64>,
    /// When the pouring phase began (station time), once it has.
    pour_start_s: Option<f64>,
    late_ticks: usize,
    max_planning_s: Option<f64>,
    /// The pour's safety monitor (none while taking a baseline).
    monitor: Option<SafetyMonitor>,
    /// The phase of the latest tick.
    phase: Phase,
    /// The pose last commanded, and the pose the arm last reported.
    command: Option<Pose>,
    last_pose: Option<Pose>,
}

impl Progress {
    /// Net quantity of this attempt: latest reading minus the baseline.
    fn net_g(&self) -> Option<f64> {
        Some(self.last_reading? - self.baseline_g?)
    }
}

fn arm_fault(err: quama_station::ArmError) -> AbortReason {
    AbortReason::ArmFault { message: err.to_string() }
}

fn record_fault(err: ObserverError) -> AbortReason {
    AbortReason::RecordFault { message: err.to_string() }
}

fn controller_fault(err: ControlError) -> AbortReason {
    AbortReason::ControllerFault { message: err.to_string() }
}

/// The executor, not the controller, guarantees the container's safe tilt and keeps it over
/// the vessel: the command's position is pulled back into a sphere of `envelope_mm` around
/// the start pose, and its roll and pitch are scaled back towards the start pose's until the
/// true tilt is within `max_tilt_deg` (yaw, a turn about the vertical, tilts nothing). A
/// negative roll tips the container away from its lip and is never a pour: it is 0, as
/// before the pitch was counted.
/// `read`'s answer, or [`AbortReason::Silent`] for `device` once `waited_s` of station time
/// has passed without one.
async fn within_reply_time<T>(
    clock: &mut dyn quama_station::StationClock,
    waited_s: f64,
    device: Device,
    read: impl std::future::Future<Output = Result<T, Fault>>,
) -> Result<T, Fault> {
    let deadline_s = clock.now_s() + waited_s;
    tokio::select! {
        // A simulated device answers at once; the station clock is polled only while a
        // device keeps the read pending.
        biased;
        answer = read => answer,
        slept = clock.sleep_until(deadline_s) => Err(match slept {
            Ok(()) => AbortReason::Silent { device, waited_s },
            Err(e) => AbortReason::ClockFault { message: e.to_string() },
        }),
    }
}

fn bound_command(target: Pose, context: &PourContext) -> Result<Pose, Fault> {
    if target.to_array().iter().any(|v| !v.is_finite()) {
        return Err(controller_fault(ControlError::NotFinite(format!("pose target {target:?}"))));
    }
    let start = context.start_pose;
    let mut pose = target;
    pose.roll_deg = pose.roll_deg.max(0.0);
    let offset_mm = [pose.x_mm - start.x_mm, pose.y_mm - start.y_mm, pose.z_mm - start.z_mm];
    let distance_mm = offset_mm.iter().map(|d| d * d).sum::<f64>().sqrt();
    if distance_mm > context.envelope_mm {
        let k = context.envelope_mm / distance_mm;
        pose.x_mm = start.x_mm + offset_mm[0] * k;
        pose.y_mm = start.y_mm + offset_mm[1] * k;
        pose.z_mm = start.z_mm + offset_mm[2] * k;
    }
    if pose.tilt_deg() <= context.max_tilt_deg {
        return Ok(pose);
    }
    if pose.pitch_deg == 0.0 && start.roll_deg == 0.0 {
        // Roll alone tilts: cut it to the limit exactly.
        pose.roll_deg = pose.roll_deg.min(context.max_tilt_deg);
        return Ok(pose);
    }
    let scaled = |k: f64| Pose {
        roll_deg: start.roll_deg + (pose.roll_deg - start.roll_deg) * k,
        pitch_deg: start.pitch_deg + (pose.pitch_deg - start.pitch_deg) * k,
        ..pose
    };
    // The tilt is continuous in k and within the limit at k = 0 (upright); bisect for the
    // largest k the limit allows, keeping the bound that is inside it.
    let (mut inside, mut outside) = (0.0, 1.0);
    for _ in 0..60 {
        let k = 0.5 * (inside + outside);
        if scaled(k).tilt_deg() <= context.max_tilt_deg {
            inside = k;
        } else {
            outside = k;
        }
    }
    Ok(scaled(inside))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::control::pd::PdController;
    use crate::run::sim_station::single_source;
    use async_trait::async_trait;
    use quama_sim::{
        ContainerGeometry, LiquidPhysics, MaterialPhysics, SimConfig, SourceContainer,
    };
    use quama_station::{ClockError, Scale, ScaleError, ScaleReading, StationClock};

    /// A simulated station holding container A with 200 g of water, and its pour pose.
    async fn water_cup() -> (crate::run::sim_station::SimHandle, Station, Pose) {
        let config = SimConfig::default();
        let pour_pose = config.home_pose;
        let source = SourceContainer {
            geometry: ContainerGeometry::cup_70mm(),
            material: MaterialPhysics::Liquid(LiquidPhysics::water()),
            fill_g: 200.0,
        };
        let (sim, mut station) = single_source(config, source).unwrap();
        station.sources.pick("A").await.unwrap();
        (sim, station, pour_pose)
    }

    fn water_pour(target_g: f64, tolerance_g: f64, pour_pose: Pose, baseline_g: f64) -> PourSpec {
        let library = crate::ProfileLibrary::builtin().unwrap();
        let mut container = library.container("A").unwrap().clone();
        container.max_safe_tilt_deg = 90.0;
        PourSpec {
            target_g,
            tolerance_g,
            pour_pose,
            material: library.material("water").unwrap().clone(),
            container,
            fill_g: 200.0,
            time_budget_s: None,
            already_dispensed_g: 0.0,
            baseline_g,
        }
    }

    /// A controller that replays fixed commands (or fails at a tick), keeping what it saw.
    struct Scripted {
        command: Pose,
        fail_at_tick: Option<usize>,
        contexts: Vec<PourContext>,
        observations: Vec<Observation>,
    }

    impl Scripted {
        fn new(command: Pose) -> Self {
            Scripted { command, fail_at_tick: None, contexts: Vec::new(), observations: Vec::new() }
        }
    }

    impl Controller for Scripted {
        fn name(&self) -> &str {
            "scripted"
        }

        fn provenance(&self) -> crate::run::control::Provenance {
            crate::run::control::Provenance {
                name: "scripted".into(),
                version: "test".into(),
                parameters: serde_json::Value::Null,
                weights: Vec::new(),
            }
        }

        fn reset(&mut self, context: &PourContext) -> Result<(), ControlError> {
            self.contexts.push(context.clone());
            Ok(())
        }

        fn act(
            &mut self,
            history: &PourHistory,
            _context: &PourContext,
        ) -> Result<Decision, ControlError> {
            self.observations.extend(history.latest().copied());
            if Some(history.observations.len()) == self.fail_at_tick {
                return Err(ControlError::Model("the network returned nothing".into()));
            }
            Ok(Decision::Move(self.command))
        }
    }

    /// Every pose the simulated arm reached, from the executor's ticks.
    fn poses(ticks: &[TickRecord]) -> impl Iterator<Item = Pose> + '_ {
        ticks.iter().map(|t| t.pose)
    }

    #[tokio::test]
    async fn the_context_carries_the_profiles_the_fill_the_budget_and_the_balance() {
        let (sim, mut station, pour_pose) = water_cup().await;
        // Ticks a few ms after the balance's frames: each reading is older than its tick.
        station.clock = Box::new(LateClock(Box::new(sim.sim.clock())));
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let mut spec = water_pour(5.0, 1.0, pour_pose, baseline_g);
        spec.already_dispensed_g = 1.5;
        spec.time_budget_s = Some(3.0);
        let mut controller = Scripted::new(pour_pose.with_roll_deg(20.0));
        controller.fail_at_tick = Some(3);
        executor.pour(&spec, &mut controller, &mut NoObserver).await;
        let context = &controller.contexts[0];
        assert_eq!((context.material.id.as_str(), context.container.id.as_str()), ("water", "A"));
        assert_eq!((context.fill_g, context.time_budget_s), (198.5, 3.0));
        assert_eq!(context.max_tilt_deg, 90.0);
        assert!(!context.granular());
        // The built-in station's balance is the 0.01 g lab balance at 10 frames/s.
        assert_eq!(context.scale.resolution_g, Some(0.01));
        assert_eq!(context.scale.update_hz, Some(10.0));
        assert!(context.scale.lag_s.is_some_and(|lag| lag > 0.0), "{:?}", context.scale);
        // Readings carry their own sample time: a frame is never newer than the tick.
        let newest_s = controller
            .observations
            .iter()
            .map(|o| o.reading_time_s - o.time_s)
            .fold(f64::MIN, f64::max);
        assert!(newest_s <= 1e-9, "a reading {newest_s} s newer than its tick");
        assert!(
            controller.observations.iter().all(|o| o.reading_time_s < o.time_s - 1e-3),
            "{:?}",
            controller.observations
        );
    }

    #[tokio::test]
    async fn a_controller_error_aborts_the_step_and_the_container_is_righted() {
        let (sim, mut station, pour_pose) = water_cup().await;
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        // A pour, not a dump, towards a target 4 s cannot pass: the monitor stays quiet.
        let spec = water_pour(150.0, 0.5, pour_pose, baseline_g);
        let mut controller = Scripted::new(pour_pose.with_roll_deg(45.0));
        controller.fail_at_tick = Some(40);
        let result = executor.pour(&spec, &mut controller, &mut NoObserver).await;
        let PourOutcome::Aborted { reason: AbortReason::ControllerFault { message } } =
            &result.outcome
        else {
            panic!("{result:?}")
        };
        assert!(message.contains("the network returned nothing"), "{message}");
        assert!(sim.sim.truth().tilt_deg <= 0.5, "left tilted: {:?}", sim.sim.truth());
        assert!(result.final_g > 0.0, "poured nothing before the fault: {result:?}");
    }

    #[tokio::test]
    async fn a_non_finite_command_aborts_the_step() {
        let (sim, mut station, pour_pose) = water_cup().await;
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let spec = water_pour(20.0, 0.5, pour_pose, baseline_g);
        let mut controller = Scripted::new(pour_pose.with_roll_deg(f64::NAN));
        let result = executor.pour(&spec, &mut controller, &mut NoObserver).await;
        assert!(
            matches!(
                &result.outcome,
                PourOutcome::Aborted { reason: AbortReason::ControllerFault { message } }
                    if message.contains("non-finite")
            ),
            "{result:?}"
        );
        assert!(sim.sim.truth().tilt_deg <= 0.5);
    }

    #[tokio::test]
    async fn pitch_and_yaw_cannot_tip_the_container_past_its_safe_tilt_or_off_the_vessel() {
        let (sim, mut station, pour_pose) = water_cup().await;
        let config = ExecutorConfig::default();
        let mut executor = Executor::new(&mut station, config);
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let mut spec = water_pour(500.0, 0.5, pour_pose, baseline_g);
        spec.container.max_safe_tilt_deg = 60.0;
        spec.time_budget_s = Some(6.0);
        // Roll 55 alone is within the limit; with pitch 50 the axis is 68 deg from vertical.
        let mut command = pour_pose;
        command.roll_deg = 55.0;
        command.pitch_deg = 50.0;
        command.yaw_deg = 30.0;
        command.x_mm += 400.0;
        command.z_mm -= 300.0;
        let mut controller = Scripted::new(command);
        let mut ticks: Vec<TickRecord> = Vec::new();
        let mut max_truth_tilt_deg: f64 = 0.0;
        let mut keep = |t: &TickRecord| {
            ticks.push(*t);
            max_truth_tilt_deg = max_truth_tilt_deg.max(sim.sim.truth().tilt_deg);
        };
        let result = executor.pour(&spec, &mut controller, &mut keep).await;
        assert!(
            matches!(result.outcome, PourOutcome::BudgetReached { within_tolerance: false }),
            "{result:?}"
        );
        let pour_actions: Vec<Pose> =
            ticks.iter().filter(|t| t.phase == Phase::Pour).filter_map(|t| t.action).collect();
        assert!(!pour_actions.is_empty());
        for action in &pour_actions {
            assert!(action.tilt_deg() <= 60.0 + 1e-9, "commanded {action:?}");
            let (distance_mm, _) = action.distance(&pour_pose);
            assert!(distance_mm <= config.envelope_mm + 1e-9, "commanded {action:?}");
        }
        // The bound keeps the command's direction: the container did tip, by the limit. (The
        // very last action is the executor's own righting at the budget.)
        let last = pour_actions.iter().rev().nth(1).unwrap();
        assert!(last.tilt_deg() > 59.0, "{last:?}");
        assert!(last.pitch_deg > 0.0 && last.yaw_deg == 30.0, "{last:?}");
        assert!(max_truth_tilt_deg <= 60.5, "the container reached {max_truth_tilt_deg} deg");
        for pose in poses(&ticks) {
            let (distance_mm, _) = pose.distance(&pour_pose);
            // Largest per-axis offset within the sphere's radius.
            assert!(distance_mm <= config.envelope_mm + config.arrive_mm, "at {pose:?}");
        }
    }

    /// The simulator's clock, but every sleep overshoots by a few milliseconds, as a wall
    /// clock's does under I/O latency.
    struct LateClock(Box<dyn StationClock>);

    #[async_trait]
    impl StationClock for LateClock {
        fn now_s(&self) -> f64 {
            self.0.now_s()
        }

        async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError> {
            self.0.sleep_until(t_s + 0.0037).await
        }
    }

    #[tokio::test]
    async fn settles_on_a_clock_whose_ticks_run_late() {
        let (sim, mut station, pour_pose) = water_cup().await;
        station.clock = Box::new(LateClock(Box::new(sim.sim.clock())));
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let spec = water_pour(5.0, 1.0, pour_pose, baseline_g);
        let result = executor.pour(&spec, &mut PdController::default(), &mut NoObserver).await;
        assert!(result.settled, "never settled: {result:?}");
        // The pour ended on the controller's stop or its budget and then settled (its
        // accuracy is not this test's business).
        assert!(!matches!(result.outcome, PourOutcome::Aborted { .. }), "{result:?}");
    }

    #[tokio::test]
    async fn a_resumed_remainder_of_under_a_gram_is_poured_within_the_budget() {
        let (_sim, mut station, pour_pose) = water_cup().await;
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let mut spec = water_pour(10.0, 1.0, pour_pose, baseline_g);
        spec.already_dispensed_g = 9.1;
        spec.time_budget_s = Some(15.0);
        let result = executor.pour(&spec, &mut PdController::default(), &mut NoObserver).await;
        assert!(
            matches!(result.outcome, PourOutcome::WithinTolerance | PourOutcome::OutOfTolerance),
            "{result:?}"
        );
        assert!(result.final_g > 9.2 && result.pour_s < 15.0, "{result:?}");
    }

    #[tokio::test]
    async fn a_pour_out_of_time_is_righted_and_ends_as_budget_reached() {
        let (sim, mut station, pour_pose) = water_cup().await;
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let mut spec = water_pour(150.0, 1.0, pour_pose, baseline_g);
        spec.time_budget_s = Some(3.0);
        let mut last_pour_tick_s = 0.0;
        let mut first_pour_tick_s = None;
        let mut observer = |t: &TickRecord| {
            if t.phase == Phase::Pour {
                first_pour_tick_s.get_or_insert(t.time_s);
                last_pour_tick_s = t.time_s;
            }
        };
        let mut tilted = Scripted::new(pour_pose.with_roll_deg(60.0));
        let result = executor.pour(&spec, &mut tilted, &mut observer).await;
        let budgets: Vec<f64> = tilted.contexts.iter().map(|c| c.time_budget_s).collect();
        assert_eq!(budgets, [3.0], "the controller was not told the budget");
        assert!(
            matches!(result.outcome, PourOutcome::BudgetReached { within_tolerance: false }),
            "{result:?}"
        );
        let poured_s = last_pour_tick_s - first_pour_tick_s.unwrap();
        assert!((poured_s - 3.0).abs() < 1e-6, "poured for {poured_s} s");
        assert!(result.settled && result.final_g > 1.0, "{result:?}");
        assert!((result.signed_error_g - (result.final_g - 150.0)).abs() < 1e-12);
        assert!(sim.sim.truth().tilt_deg <= 0.5, "left tilted: {:?}", sim.sim.truth());
    }

    /// How a [`FailingScale`] fails once it has read more than its threshold.
    #[derive(Clone, Copy)]
    enum Failure {
        /// Every read fails: the balance went away.
        Disconnected,
        /// Every read times out (the driver's own timeout).
        TimesOut,
        /// No read ever answers.
        Silent,
    }

    /// The simulator's balance, failing once it has read more than `fail_above_g`; counts
    /// the reads it is asked for after that.
    struct FailingScale {
        inner: Box<dyn Scale>,
        fail_above_g: f64,
        failure: Failure,
        failed: bool,
        reads_after_failure: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    }

    impl FailingScale {
        fn boxed(sim: &crate::run::sim_station::SimHandle, failure: Failure) -> Box<Self> {
            Box::new(FailingScale {
                inner: Box::new(sim.sim.scale()),
                fail_above_g: 2.0,
                failure,
                failed: false,
                reads_after_failure: Default::default(),
            })
        }
    }

    #[async_trait]
    impl Scale for FailingScale {
        fn info(&self) -> quama_station::ScaleInfo {
            self.inner.info()
        }

        async fn read(&mut self) -> Result<ScaleReading, ScaleError> {
            if self.failed {
                self.reads_after_failure.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                match self.failure {
                    Failure::Disconnected => {
                        return Err(ScaleError::Disconnected("the balance went away".into()))
                    }
                    Failure::TimesOut => {
                        return Err(ScaleError::Timeout { what: "SI".into(), timeout_ms: 2000 })
                    }
                    Failure::Silent => std::future::pending::<()>().await,
                }
            }
            let reading = self.inner.read().await?;
            self.failed = reading.grams > self.fail_above_g;
            Ok(reading)
        }

        async fn tare(&mut self) -> Result<(), ScaleError> {
            self.inner.tare().await
        }

        async fn zero(&mut self) -> Result<(), ScaleError> {
            self.inner.zero().await
        }
    }

    #[tokio::test]
    async fn righting_after_a_balance_fault_never_waits_on_the_balance() {
        let (sim, mut station, pour_pose) = water_cup().await;
        let scale = FailingScale::boxed(&sim, Failure::TimesOut);
        let reads = scale.reads_after_failure.clone();
        station.scale = scale;
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let spec = water_pour(10.0, 0.5, pour_pose, baseline_g);
        let result = executor.pour(&spec, &mut PdController::default(), &mut NoObserver).await;
        assert!(
            matches!(&result.outcome, PourOutcome::Aborted { reason } if reason.kind() == "scale_fault")
        );
        // One read found it dead (the trip); righting asked it nothing more.
        assert_eq!(reads.load(std::sync::atomic::Ordering::SeqCst), 1);
        let trip = result.trip.expect("a trip");
        assert!(trip.righting.righted && trip.righting.upright_after_s.unwrap() < 1.5, "{trip:?}");
        assert!(sim.sim.truth().tilt_deg <= 0.5);
    }

    #[tokio::test]
    async fn a_stop_rights_then_settles_and_a_second_stop_skips_the_settle_wait() {
        use crate::run::stop::{StopRequest, StopSignal};
        for urgent in [false, true] {
            let (sim, mut station, pour_pose) = water_cup().await;
            let stop = StopRequest::new();
            let mut executor =
                Executor::new(&mut station, ExecutorConfig::default()).with_interrupt(&stop);
            let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
            let spec = water_pour(50.0, 0.5, pour_pose, baseline_g);
            let mut settle_ticks = 0;
            let mut observer = |t: &TickRecord| {
                if t.phase == Phase::Pour && t.quantity_g > 3.0 && stop.signal().is_none() {
                    stop.request(StopSignal::Terminate);
                    if urgent {
                        stop.request(StopSignal::Interrupt);
                    }
                }
                if t.phase == Phase::Settle {
                    settle_ticks += 1;
                }
            };
            let result = executor.pour(&spec, &mut PdController::default(), &mut observer).await;
            assert!(
                matches!(&result.outcome, PourOutcome::Aborted { reason } if reason.kind() == "stopped"),
                "{result:?}"
            );
            assert!(result.trip.as_ref().is_some_and(|t| t.righting.righted), "{result:?}");
            assert!(sim.sim.truth().tilt_deg <= 0.5);
            if urgent {
                assert_eq!(settle_ticks, 0, "a second stop still waited for the balance");
            } else {
                assert!(settle_ticks >= 10 && result.settled, "{settle_ticks} {result:?}");
            }
        }
    }

    #[tokio::test]
    async fn a_balance_lost_mid_pour_aborts_and_the_container_is_righted() {
        let (sim, mut station, pour_pose) = water_cup().await;
        station.scale = FailingScale::boxed(&sim, Failure::Disconnected);
        let mut executor = Executor::new(&mut station, ExecutorConfig::default());
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let spec = water_pour(10.0, 0.5, pour_pose, baseline_g);
        let result = executor.pour(&spec, &mut PdController::default(), &mut NoObserver).await;
        assert!(
            matches!(
                result.outcome,
                PourOutcome::Aborted { reason: AbortReason::ScaleFault { .. } }
            ),
            "{result:?}"
        );
        let pose = sim.sim.with_world(|w| w.arm().pose());
        assert!(pose.roll_deg.abs() <= 0.5, "left tilted: {pose:?}");
        assert!(sim.sim.truth().tilt_deg <= 0.5, "{:?}", sim.sim.truth());
        assert!(result.final_g <= sim.sim.truth().landed_g + 0.05, "reported more than landed");
    }

    #[tokio::test]
    async fn a_silent_balance_trips_at_the_reply_deadline_not_the_drivers_timeout() {
        let (sim, mut station, pour_pose) = water_cup().await;
        station.scale = FailingScale::boxed(&sim, Failure::Silent);
        let config = ExecutorConfig::default();
        let mut executor = Executor::new(&mut station, config);
        let baseline_g = executor.take_baseline(&mut NoObserver).await.unwrap().grams;
        let spec = water_pour(20.0, 0.5, pour_pose, baseline_g);
        let mut last_tick_s = 0.0;
        let mut observer = |t: &TickRecord| {
            if t.phase == Phase::Pour {
                last_tick_s = t.time_s;
            }
        };
        let result = executor.pour(&spec, &mut PdController::default(), &mut observer).await;
        let PourOutcome::Aborted { reason } = &result.outcome else { panic!("{result:?}") };
        assert_eq!(reason.kind(), "scale_silent", "{reason}");
        let trip = result.trip.as_ref().expect("a trip");
        // The trip comes one reply deadline after the last tick that was answered.
        let waited_s = trip.time_s - last_tick_s;
        assert!(
            waited_s <= config.period_s + config.safety.max_reply_s + 1e-6,
            "tripped {waited_s:.3} s after the last answered tick"
        );
        assert!(trip.righting.righted, "{trip:?}");
        assert!(sim.sim.truth().tilt_deg <= 0.5, "{:?}", sim.sim.truth());
    }
}
