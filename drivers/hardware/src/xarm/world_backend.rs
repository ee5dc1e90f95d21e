//! The pouring simulator's whole world behind the simulated xArm controller: [`WorldArm`]
//! implements [`ArmBackend`] over a [`SimStation`], so `quama-dose sim-xarm` moves the
//! world's arm, and whatever container the world's gripper holds pours as it tilts.
//!
//! The controller keeps the protocol and its clock; this backend only forwards targets and
//! time to the world. The wire's speed and acceleration are not applied: the world's arm has
//! its own limits ([`quama_sim::ArmModel`]), the same as in the in-process station, so a
//! pour over the wire moves as it would in process. A target the world's arm refuses
//! (outside its workspace or tilt range) stops the arm where it is, as the firmware halts
//! on a bad target.

use super::backend::{ArmBackend, MotionLimits};
use quama_sim::SimStation;
use quama_station::pose::Pose;

/// Distance from the target below which the arm counts as arrived (mm and deg).
const ARRIVED: f64 = 1e-3;
/// Axis speed below which the arm counts as still (mm/s and deg/s).
const STILL: f64 = 1e-3;

/// The world's arm as a controller backend; the station handle is shared, so the caller
/// can read ground truth (the pan load) while the controller drives.
#[derive(Debug, Clone)]
pub struct WorldArm {
    station: SimStation,
    /// Set while an injected stall holds the arm (`sim-xarm --inject stall`).
    stalled: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl WorldArm {
    pub fn new(station: SimStation) -> Self {
        WorldArm { station, stalled: Default::default() }
    }

    /// The flag that, while set, makes the arm ignore its targets (a stall).
    pub fn stall_flag(&self) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
        self.stalled.clone()
    }

    pub fn station(&self) -> &SimStation {
        &self.station
    }
}

impl ArmBackend for WorldArm {
    fn set_target(&mut self, target: Pose, _limits: MotionLimits) {
        if self.stalled.load(std::sync::atomic::Ordering::SeqCst) {
            return;
        }
        let refused = self.station.with_world(|w| w.arm_mut().set_target(target).err());
        if let Some(error) = refused {
            tracing::warn!(%error, "world arm refused a target; stopping");
            self.stop();
        }
    }

    fn stop(&mut self) {
        self.station.with_world(|w| w.arm_mut().stop());
    }

    fn advance_to(&mut self, t_s: f64) {
        self.station.advance_to(t_s);
    }

    fn pose(&self) -> Pose {
        self.station.with_world(|w| w.arm().pose())
    }

    fn is_moving(&self) -> bool {
        self.station.with_world(|w| {
            let arm = w.arm();
            let (pose, target) = (arm.pose().to_array(), arm.target().to_array());
            arm.velocity().iter().any(|v| v.abs() > STILL)
                || pose.iter().zip(target).any(|(p, t)| (p - t).abs() > ARRIVED)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quama_sim::{
        ContainerGeometry, LiquidPhysics, MaterialPhysics, SimConfig, SourceContainer,
    };

    const LIMITS: MotionLimits = MotionLimits { speed_mm_s: 100.0, acc_mm_s2: 1000.0 };

    fn world_with_water() -> WorldArm {
        let station = SimStation::new(SimConfig::default()).unwrap();
        station
            .hold(SourceContainer {
                geometry: ContainerGeometry::cup_70mm(),
                material: MaterialPhysics::Liquid(LiquidPhysics::water()),
                fill_g: 200.0,
            })
            .unwrap();
        WorldArm::new(station)
    }

    #[test]
    fn tilting_through_the_backend_pours_into_the_world() {
        let mut arm = world_with_water();
        let home = arm.station().config().home_pose;
        assert!(!arm.is_moving());
        arm.set_target(home.with_roll_deg(60.0), LIMITS);
        assert!(arm.is_moving());
        arm.advance_to(3.0);
        assert!(!arm.is_moving());
        assert!((arm.pose().roll_deg - 60.0).abs() < 0.01, "{:?}", arm.pose());
        let truth = arm.station().truth();
        assert_eq!(truth.time_s, arm.station().now_s());
        assert!(truth.landed_g > 5.0, "{truth:?}");
        assert!(truth.pan_load_g > 5.0, "{truth:?}");
    }

    #[test]
    fn a_refused_target_stops_the_arm() {
        let mut arm = world_with_water();
        let home = arm.station().config().home_pose;
        arm.set_target(home.with_roll_deg(30.0), LIMITS);
        arm.advance_to(0.05);
        arm.set_target(Pose { z_mm: -50.0, ..home }, LIMITS);
        arm.advance_to(1.0);
        assert!(!arm.is_moving());
        let pose = arm.pose();
        assert!(pose.z_mm > 0.0 && pose.roll_deg < 30.0, "{pose:?}");
    }
}
