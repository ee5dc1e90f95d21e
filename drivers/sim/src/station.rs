//! The simulated station: one [`World`] behind a cheap, cloneable handle, and the
//! [`Arm`], [`Scale`] and [`StationClock`] views of it that the run loop drives.
//!
//! The clock is the only thing that moves time: `sleep_until` steps the world to the
//! requested virtual time at once (no sleeping), so a control loop of any rate runs as fast
//! as the physics allows and is repeatable. Reading the scale or the arm never advances
//! time. The handle can save the whole world as JSON and restore it, so a crashed
//! evaluation resumes from the same state.

use std::sync::{Arc, Mutex, MutexGuard};

use async_trait::async_trait;

use super::fault::{FaultKind, FaultSpec, Injector, WorldView};
use super::world::{SimTruth, World};
use super::{SimConfig, SimError, SourceContainer};
use quama_station::arm::{Arm, ArmError};
use quama_station::clock::{ClockError, StationClock};
use quama_station::pose::Pose;
use quama_station::scale::{Scale, ScaleError, ScaleInfo, ScaleReading};

/// The built-in simulated station; clones share one world (and its injected faults).
#[derive(Debug, Clone)]
pub struct SimStation {
    world: Arc<Mutex<World>>,
    faults: Arc<Mutex<Vec<ActiveFault>>>,
}

/// An injected fault and what it remembers.
#[derive(Debug, Clone)]
struct ActiveFault {
    injector: Injector,
    /// The balance reading when it struck.
    at_fire: Option<ScaleReading>,
    /// An arm error cleared by `recover`.
    cleared: bool,
}

/// What the faults make of one handle call.
#[derive(Debug, Clone, Copy, Default)]
struct ArmFaults {
    error: Option<u8>,
    disconnected: bool,
    stalled: bool,
    roll_offset_deg: f64,
}

impl SimStation {
    /// A station at time 0, the arm at the home pose, nothing held, the balance zeroed.
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        Ok(SimStation {
            world: Arc::new(Mutex::new(World::new(cfg)?)),
            faults: Arc::new(Mutex::new(Vec::new())),
        })
    }

    /// Injects a fault: from when its trigger fires, the handles misbehave as it says.
    /// Faults are not part of the saved state (a resumed run finds the station healthy).
    pub fn inject(&self, spec: FaultSpec) {
        self.lock_faults().push(ActiveFault {
            injector: Injector::new(spec),
            at_fire: None,
            cleared: false,
        });
    }

    /// When each injected fault struck (station time), in injection order.
    pub fn faults_fired_at_s(&self) -> Vec<(FaultSpec, Option<f64>)> {
        self.lock_faults().iter().map(|f| (f.injector.spec, f.injector.fired_at_s())).collect()
    }

    fn lock_faults(&self) -> MutexGuard<'_, Vec<ActiveFault>> {
        self.faults.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Updates every trigger with the world now; returns the world's time.
    fn update_faults(&self) -> f64 {
        let (view, reading) = {
            let world = self.lock();
            let truth = world.truth();
            let view = WorldView {
                time_s: world.time_s(),
                tilt_deg: truth.tilt_deg,
                target_tilt_deg: world.arm().target().tilt_deg(),
                landed_g: truth.landed_g,
            };
            (view, world.balance().latest())
        };
        let mut faults = self.lock_faults();
        for fault in faults.iter_mut() {
            let before = fault.injector.fired_at_s();
            if fault.injector.update(&view).is_some() && before.is_none() {
                fault.at_fire = Some(reading);
                match fault.injector.spec.kind {
                    // A stalled arm stops where it is.
                    FaultKind::Stall { .. } => self.lock().arm_mut().stop(),
                    FaultKind::Slow { fraction } => self.lock().arm_mut().slow_to(fraction),
                    _ => {}
                }
            }
        }
        view.time_s
    }

    fn arm_faults(&self) -> ArmFaults {
        let now_s = self.update_faults();
        let mut out = ArmFaults::default();
        for fault in self.lock_faults().iter() {
            if !fault.injector.active_at(now_s) {
                continue;
            }
            match fault.injector.spec.kind {
                FaultKind::ArmError { code } if !fault.cleared => out.error = Some(code),
                FaultKind::Disconnect { .. } => out.disconnected = true,
                FaultKind::Stall { .. } => out.stalled = true,
                FaultKind::PoseError { roll_offset_deg } => out.roll_offset_deg += roll_offset_deg,
                _ => {}
            }
        }
        out
    }

    /// The balance's reading through the active faults.
    fn faulty_reading(&self) -> ScaleReading {
        let now_s = self.update_faults();
        let mut reading = self.reading();
        for fault in self.lock_faults().iter() {
            let (Some(t0), Some(at_fire)) = (fault.injector.fired_at_s(), fault.at_fire) else {
                continue;
            };
            if fault.injector.spec.kind.is_balance() {
                reading = fault.injector.spec.kind.apply_to_reading(reading, at_fire, now_s - t0);
            }
        }
        reading
    }

    fn lock(&self) -> MutexGuard<'_, World> {
        // A panic elsewhere cannot leave the world half-stepped: steps are not unwound.
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `f` on the world (for tests and tools that need more than the handles).
    pub fn with_world<R>(&self, f: impl FnOnce(&mut World) -> R) -> R {
        f(&mut self.lock())
    }

    pub fn config(&self) -> SimConfig {
        self.lock().config().clone()
    }

    /// Puts a container in the gripper.
    pub fn hold(&self, source: SourceContainer) -> Result<(), SimError> {
        self.lock().hold(source)
    }

    /// Takes the container out of the gripper with its remaining contents.
    pub fn release(&self) -> Option<SourceContainer> {
        self.lock().release()
    }

    pub fn arm(&self) -> SimArm {
        SimArm { station: self.clone() }
    }

    pub fn scale(&self) -> SimScale {
        SimScale { station: self.clone() }
    }

    pub fn clock(&self) -> SimClock {
        SimClock { station: self.clone() }
    }

    pub fn now_s(&self) -> f64 {
        self.lock().time_s()
    }

    /// Steps the world to virtual time `t_s` (no-op if already there).
    pub fn advance_to(&self, t_s: f64) {
        self.lock().advance_to(t_s);
    }

    pub fn truth(&self) -> SimTruth {
        self.lock().truth()
    }

    /// The latest balance frame.
    pub fn reading(&self) -> ScaleReading {
        self.lock().balance().latest()
    }

    /// The whole world as JSON.
    pub fn save_json(&self) -> Result<String, SimError> {
        serde_json::to_string(&*self.lock()).map_err(|e| SimError::State(e.to_string()))
    }

    /// Replaces this station's world (seen by every handle) with a saved one.
    pub fn restore_json(&self, json: &str) -> Result<(), SimError> {
        let world: World =
            serde_json::from_str(json).map_err(|e| SimError::State(e.to_string()))?;
        world.config().validate()?;
        *self.lock() = world;
        Ok(())
    }

    /// A new station from a saved world.
    pub fn from_json(json: &str) -> Result<Self, SimError> {
        let world: World =
            serde_json::from_str(json).map_err(|e| SimError::State(e.to_string()))?;
        world.config().validate()?;
        Ok(SimStation {
            world: Arc::new(Mutex::new(world)),
            faults: Arc::new(Mutex::new(Vec::new())),
        })
    }
}

/// The station's arm.
#[derive(Debug, Clone)]
pub struct SimArm {
    station: SimStation,
}

#[async_trait]
impl Arm for SimArm {
    async fn pose(&mut self) -> Result<Pose, ArmError> {
        let faults = self.station.arm_faults();
        faults.check()?;
        let mut pose = self.station.lock().arm().pose();
        pose.roll_deg += faults.roll_offset_deg;
        Ok(pose)
    }

    async fn command_pose(&mut self, target: Pose) -> Result<(), ArmError> {
        let faults = self.station.arm_faults();
        faults.check()?;
        if faults.stalled {
            // A stalled arm takes the command and does not move.
            return Ok(());
        }
        self.station.lock().arm_mut().set_target(target)
    }

    async fn stop(&mut self) -> Result<(), ArmError> {
        if self.station.arm_faults().disconnected {
            return Err(ArmError::Disconnected("injected disconnection".into()));
        }
        self.station.lock().arm_mut().stop();
        Ok(())
    }

    async fn recover(&mut self) -> Result<(), ArmError> {
        if self.station.arm_faults().disconnected {
            return Err(ArmError::Disconnected("injected disconnection".into()));
        }
        for fault in self.station.lock_faults().iter_mut() {
            fault.cleared = true;
        }
        Ok(())
    }
}

impl ArmFaults {
    fn check(&self) -> Result<(), ArmError> {
        if self.disconnected {
            return Err(ArmError::Disconnected("injected disconnection".into()));
        }
        if let Some(code) = self.error {
            return Err(ArmError::Controller { code, meaning: "injected controller error".into() });
        }
        Ok(())
    }
}

/// The station's balance.
#[derive(Debug, Clone)]
pub struct SimScale {
    station: SimStation,
}

#[async_trait]
impl Scale for SimScale {
    fn info(&self) -> ScaleInfo {
        let model = *self.station.lock().balance().model();
        ScaleInfo {
            resolution_g: Some(model.resolution_g),
            update_hz: Some(model.update_hz),
            // A first-order lag delays by its time constant, a moving average by half its
            // window.
            lag_s: Some(model.time_constant_s + model.filter_window_s / 2.0),
            capacity_g: Some(model.capacity_g),
        }
    }

    async fn read(&mut self) -> Result<ScaleReading, ScaleError> {
        Ok(self.station.faulty_reading())
    }

    async fn tare(&mut self) -> Result<(), ScaleError> {
        self.station.lock().balance_mut().tare();
        Ok(())
    }

    async fn zero(&mut self) -> Result<(), ScaleError> {
        self.station.lock().balance_mut().zero();
        Ok(())
    }
}

/// The station's virtual clock.
#[derive(Debug, Clone)]
pub struct SimClock {
    station: SimStation,
}

#[async_trait]
impl StationClock for SimClock {
    fn now_s(&self) -> f64 {
        self.station.now_s()
    }

    async fn sleep_until(&mut self, t_s: f64) -> Result<(), ClockError> {
        if !t_s.is_finite() {
            return Err(ClockError::Stopped(format!("cannot sleep until {t_s} s")));
        }
        self.station.advance_to(t_s);
        Ok(())
    }
}
