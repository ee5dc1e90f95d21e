//! What the simulated controller moves: the [`ArmBackend`] trait, and [`KinematicFollower`],
//! a small stand-in that follows pose targets under speed and acceleration limits.
//!
//! The controller ([`super::controller`]) speaks the protocol and keeps the controller's
//! state; the backend only knows where the tool is and where it is going. Keeping the two
//! apart lets the pouring simulator's arm replace the follower without touching the
//! protocol code. Time is passed in (`advance_to`), never read.

use quama_station::pose::Pose;

/// Speed and acceleration of a commanded motion, as the move carries them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    pub speed_mm_s: f64,
    pub acc_mm_s2: f64,
}

/// An arm the simulated controller drives.
pub trait ArmBackend: Send {
    /// Starts moving towards `target` under `limits`; replaces any earlier target.
    fn set_target(&mut self, target: Pose, limits: MotionLimits);
    /// Halts where the arm is now.
    fn stop(&mut self);
    /// Advances the arm's motion to time `t_s` (seconds; never goes back).
    fn advance_to(&mut self, t_s: f64);
    fn pose(&self) -> Pose;
    fn is_moving(&self) -> bool;
}

/// Angular limits of the follower; the wire gives only linear speed and acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerConfig {
    pub rotation_speed_deg_s: f64,
    pub rotation_acc_deg_s2: f64,
    /// Integration step.
    pub step_s: f64,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        FollowerConfig { rotation_speed_deg_s: 180.0, rotation_acc_deg_s2: 1800.0, step_s: 0.001 }
    }
}

/// Each axis independently follows its target time-optimally: accelerate at the limit, cruise
/// at the speed limit, brake so as to stop on the target.
#[derive(Debug, Clone)]
pub struct KinematicFollower {
    config: FollowerConfig,
    pos: [f64; 6],
    vel: [f64; 6],
    target: [f64; 6],
    limits: MotionLimits,
    t_s: f64,
}

/// Shortest signed angle from `from` to `to`, degrees.
fn angle_diff_deg(from: f64, to: f64) -> f64 {
    (to - from + 180.0).rem_euclid(360.0) - 180.0
}

/// An angle in (-180, 180].
fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

impl KinematicFollower {
    pub fn new(start: Pose, config: FollowerConfig) -> Self {
        let pos = start.to_array();
        KinematicFollower {
            config,
            pos,
            vel: [0.0; 6],
            target: pos,
            limits: MotionLimits { speed_mm_s: 100.0, acc_mm_s2: 2000.0 },
            t_s: 0.0,
        }
    }

    fn axis_limits(&self, axis: usize) -> (f64, f64) {
        if axis < 3 {
            (self.limits.speed_mm_s, self.limits.acc_mm_s2)
        } else {
            (self.config.rotation_speed_deg_s, self.config.rotation_acc_deg_s2)
        }
    }

    fn error(&self, axis: usize) -> f64 {
        if axis < 3 {
            self.target[axis] - self.pos[axis]
        } else {
            angle_diff_deg(self.pos[axis], self.target[axis])
        }
    }

    fn step(&mut self, dt: f64) {
        for axis in 0..6 {
            let (vmax, acc) = self.axis_limits(axis);
            let e = self.error(axis);
            let v = self.vel[axis];
            // Close enough to land this step at a speed the brakes absorb in one step.
            if e.abs() <= (v.abs() * dt).max(1e-9) && v.abs() <= 2.0 * acc * dt {
                self.pos[axis] += e;
                self.vel[axis] = 0.0;
                continue;
            }
            let v_want = e.signum() * vmax.min((2.0 * acc * e.abs()).sqrt());
            let dv = (v_want - v).clamp(-acc * dt, acc * dt);
            self.vel[axis] = v + dv;
            self.pos[axis] += self.vel[axis] * dt;
        }
    }
}

impl ArmBackend for KinematicFollower {
    fn set_target(&mut self, target: Pose, limits: MotionLimits) {
        self.target = target.to_array();
        self.limits = MotionLimits {
            speed_mm_s: limits.speed_mm_s.max(1e-3),
            acc_mm_s2: limits.acc_mm_s2.max(1e-3),
        };
    }

    fn stop(&mut self) {
        self.target = self.pos;
        self.vel = [0.0; 6];
    }

    fn advance_to(&mut self, t_s: f64) {
        let dt_max = self.config.step_s.max(1e-5);
        while self.t_s < t_s {
            let dt = (t_s - self.t_s).min(dt_max);
            self.step(dt);
            self.t_s += dt;
        }
    }

    fn pose(&self) -> Pose {
        let p = self.pos;
        Pose::new(p[0], p[1], p[2], wrap_deg(p[3]), wrap_deg(p[4]), wrap_deg(p[5]))
    }

    fn is_moving(&self) -> bool {
        (0..6).any(|axis| self.vel[axis] != 0.0 || self.error(axis).abs() > 1e-9)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: MotionLimits = MotionLimits { speed_mm_s: 100.0, acc_mm_s2: 1000.0 };

    #[test]
    fn reaches_target_in_trapezoid_time() {
        let mut arm = KinematicFollower::new(Pose::default(), FollowerConfig::default());
        arm.set_target(Pose::new(100.0, 0.0, 0.0, 0.0, 0.0, 0.0), LIMITS);
        // Trapezoid: 0.1 s up, 0.9 s cruise, 0.1 s down = 1.1 s.
        arm.advance_to(1.0);
        assert!(arm.is_moving());
        let x = arm.pose().x_mm;
        assert!(x > 90.0 && x < 100.0, "x at 1.0 s: {x}");
        arm.advance_to(1.15);
        assert!(!arm.is_moving());
        assert_eq!(arm.pose().x_mm, 100.0);
    }

    #[test]
    fn speed_never_exceeds_the_limit() {
        let mut arm = KinematicFollower::new(Pose::default(), FollowerConfig::default());
        arm.set_target(Pose::new(0.0, 50.0, -50.0, 0.0, 0.0, 0.0), LIMITS);
        let mut last = arm.pose();
        for i in 1..=100 {
            arm.advance_to(f64::from(i) * 0.01);
            let now = arm.pose();
            assert!((now.y_mm - last.y_mm).abs() <= 100.0 * 0.01 + 1e-9);
            last = now;
        }
    }

    #[test]
    fn angles_take_the_short_way_round() {
        let mut arm = KinematicFollower::new(
            Pose::new(0.0, 0.0, 0.0, 170.0, 0.0, 0.0),
            FollowerConfig::default(),
        );
        arm.set_target(Pose::new(0.0, 0.0, 0.0, -170.0, 0.0, 0.0), LIMITS);
        arm.advance_to(0.5);
        assert!(!arm.is_moving());
        assert!((arm.pose().roll_deg - -170.0).abs() < 1e-6, "{:?}", arm.pose());
    }

    #[test]
    fn stop_halts_in_place() {
        let mut arm = KinematicFollower::new(Pose::default(), FollowerConfig::default());
        arm.set_target(Pose::new(100.0, 0.0, 0.0, 0.0, 0.0, 0.0), LIMITS);
        arm.advance_to(0.5);
        arm.stop();
        let here = arm.pose();
        arm.advance_to(1.0);
        assert_eq!(arm.pose(), here);
        assert!(!arm.is_moving());
    }
}
