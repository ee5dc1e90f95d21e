//! The simulated arm: how an end effector follows streamed pose targets.
//!
//! [`ArmSim`] models a servo-mode arm at the Cartesian level, which is what the run loop
//! commands: the target passes through a first-order servo lag (the controller's own
//! interpolation and tracking delay), then each of the six pose axes moves towards it under
//! its own velocity and acceleration limits, braking in time so it stops on the target.
//! Targets outside the workspace box or the tilt range are refused, as the xArm firmware
//! refuses them. Joint-space effects (singularities, elbow flips) are out of scope: the
//! pouring motions stay in a small, well-conditioned region.

use serde::{Deserialize, Serialize};

use quama_station::arm::ArmError;
use quama_station::pose::Pose;

/// Limits and lag of an arm, per pose axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmModel {
    /// x, y, z speed limits.
    pub max_speed_mm_per_s: [f64; 3],
    /// roll, pitch, yaw speed limits.
    pub max_speed_deg_per_s: [f64; 3],
    pub max_accel_mm_per_s2: [f64; 3],
    pub max_accel_deg_per_s2: [f64; 3],
    /// Time constant of the servo tracking lag.
    pub servo_lag_s: f64,
    /// Reachable box of the tool centre point in the base frame.
    pub workspace_min_mm: [f64; 3],
    pub workspace_max_mm: [f64; 3],
    /// Largest |roll|, |pitch| accepted.
    pub max_tilt_deg: f64,
}

impl Default for ArmModel {
    /// A UFACTORY xArm 6 in servo mode with pouring-safe limits: 250 mm/s and 2000 mm/s^2
    /// linear, 180 deg/s and 1200 deg/s^2 angular (the joint speed limit), 30 ms servo lag,
    /// a 700 mm reach box above the table.
    fn default() -> Self {
        ArmModel {
            max_speed_mm_per_s: [250.0; 3],
            max_speed_deg_per_s: [180.0; 3],
            max_accel_mm_per_s2: [2000.0; 3],
            max_accel_deg_per_s2: [1200.0; 3],
            servo_lag_s: 0.03,
            workspace_min_mm: [-700.0, -700.0, 0.0],
            workspace_max_mm: [700.0, 700.0, 900.0],
            max_tilt_deg: 175.0,
        }
    }
}

impl ArmModel {
    fn speed(&self, axis: usize) -> f64 {
        if axis < 3 {
            self.max_speed_mm_per_s[axis]
        } else {
            self.max_speed_deg_per_s[axis - 3]
        }
    }

    fn accel(&self, axis: usize) -> f64 {
        if axis < 3 {
            self.max_accel_mm_per_s2[axis]
        } else {
            self.max_accel_deg_per_s2[axis - 3]
        }
    }

    /// Refuses a pose outside the workspace or tilt range, naming the axis.
    pub fn check(&self, p: &Pose) -> Result<(), ArmError> {
        let pos = [p.x_mm, p.y_mm, p.z_mm];
        for (i, name) in ["x", "y", "z"].iter().enumerate() {
            if !pos[i].is_finite()
                || pos[i] < self.workspace_min_mm[i]
                || pos[i] > self.workspace_max_mm[i]
            {
                return Err(ArmError::Workspace(format!(
                    "{name} = {} mm outside [{}, {}] mm",
                    pos[i], self.workspace_min_mm[i], self.workspace_max_mm[i]
                )));
            }
        }
        for (v, name) in [(p.roll_deg, "roll"), (p.pitch_deg, "pitch")] {
            if !v.is_finite() || v.abs() > self.max_tilt_deg {
                return Err(ArmError::Workspace(format!(
                    "{name} = {v} deg beyond +-{} deg",
                    self.max_tilt_deg
                )));
            }
        }
        if !p.yaw_deg.is_finite() {
            return Err(ArmError::Workspace("yaw is not finite".into()));
        }
        Ok(())
    }
}

/// A running arm: its pose, velocities and the target it follows.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ArmSim {
    model: ArmModel,
    pos: [f64; 6],
    vel: [f64; 6],
    accel: [f64; 6],
    setpoint: [f64; 6],
    target: [f64; 6],
    /// A degraded servo moves at this fraction of the model's speeds
    /// (an injected fault; not saved with the world, so a restarted station is sound).
    #[serde(skip, default = "full_speed")]
    speed_fraction: f64,
}

fn full_speed() -> f64 {
    1.0
}

impl ArmSim {
    /// An arm at rest at `pose`, holding it.
    pub fn new(model: ArmModel, pose: Pose) -> Self {
        let p = pose.to_array();
        ArmSim {
            model,
            pos: p,
            vel: [0.0; 6],
            accel: [0.0; 6],
            setpoint: p,
            target: p,
            speed_fraction: 1.0,
        }
    }

    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    pub fn pose(&self) -> Pose {
        Pose::from_array(self.pos)
    }

    pub fn target(&self) -> Pose {
        Pose::from_array(self.target)
    }

    /// Axis velocities (mm/s, deg/s) in the order of [`Pose::to_array`].
    pub fn velocity(&self) -> [f64; 6] {
        self.vel
    }

    /// Axis accelerations over the last step (mm/s^2, deg/s^2).
    pub fn acceleration(&self) -> [f64; 6] {
        self.accel
    }

    /// Sets the pose to move towards; refused outside the workspace.
    pub fn set_target(&mut self, pose: Pose) -> Result<(), ArmError> {
        self.model.check(&pose)?;
        self.target = pose.to_array();
        Ok(())
    }

    /// Stops: the target becomes the nearest point each axis can brake to.
    /// From now on the arm moves at `fraction` (0 to 1) of its speed limits.
    pub fn slow_to(&mut self, fraction: f64) {
        self.speed_fraction = fraction.clamp(1e-3, 1.0);
    }

    pub fn stop(&mut self) {
        for i in 0..6 {
            let a = self.model.accel(i).max(1e-9);
            let stop_at = self.pos[i] + self.vel[i] * self.vel[i].abs() / (2.0 * a);
            self.target[i] = stop_at;
            self.setpoint[i] = stop_at;
        }
    }

    /// Advances by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let k = 1.0 - (-dt_s / self.model.servo_lag_s.max(1e-6)).exp();
        for i in 0..6 {
            self.setpoint[i] += (self.target[i] - self.setpoint[i]) * k;
            // A degraded servo is slower, and still brakes as hard (it stops where told).
            let (vmax, amax) = (self.model.speed(i) * self.speed_fraction, self.model.accel(i));
            let e = self.setpoint[i] - self.pos[i];
            // Fastest speed from which the axis can still brake onto the setpoint.
            let brake = (2.0 * amax * e.abs()).sqrt().min(vmax);
            let v_des = (e / dt_s).clamp(-brake, brake);
            let dv = (v_des - self.vel[i]).clamp(-amax * dt_s, amax * dt_s);
            self.vel[i] += dv;
            self.accel[i] = dv / dt_s;
            self.pos[i] += self.vel[i] * dt_s;
        }
    }
}
