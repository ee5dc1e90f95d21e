//! End-effector poses: position in millimetres, orientation as roll, pitch, yaw in degrees.
//!
//! Roll is the pouring tilt: the rotation about the tool's x axis that tips the held
//! container towards its lip. The paper's MPAR refines only this axis.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// A 6D end-effector pose in the arm's base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    /// Pouring tilt; 0 is upright.
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

impl Pose {
    pub const fn new(
        x_mm: f64,
        y_mm: f64,
        z_mm: f64,
        roll_deg: f64,
        pitch_deg: f64,
        yaw_deg: f64,
    ) -> Self {
        Pose { x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg }
    }

    /// The six components in the order x, y, z (mm), roll, pitch, yaw (deg).
    pub fn to_array(&self) -> [f64; 6] {
        [self.x_mm, self.y_mm, self.z_mm, self.roll_deg, self.pitch_deg, self.yaw_deg]
    }

    pub fn from_array(v: [f64; 6]) -> Self {
        Pose::new(v[0], v[1], v[2], v[3], v[4], v[5])
    }

    /// The same pose with another roll (tilt).
    pub fn with_roll_deg(mut self, roll_deg: f64) -> Self {
        self.roll_deg = roll_deg;
        self
    }

    /// The orientation as a rotation of the arm's base frame (roll about x, then pitch
    /// about y, then yaw about z, as the xArm and the simulator compose them).
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(
            self.roll_deg.to_radians(),
            self.pitch_deg.to_radians(),
            self.yaw_deg.to_radians(),
        )
    }

    /// The true tilt: the angle between the held container's axis (the tool's z) and the
    /// vertical, from all three rotations. Roll alone is the tilt only when pitch is 0.
    pub fn tilt_deg(&self) -> f64 {
        let axis = self.rotation() * nalgebra::Vector3::z();
        axis.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Rigid transform in metres, for geometry.
    pub fn to_isometry_m(&self) -> Isometry3<f64> {
        let rotation = self.rotation();
        Isometry3::from_parts(
            Translation3::new(self.x_mm / 1000.0, self.y_mm / 1000.0, self.z_mm / 1000.0),
            rotation,
        )
    }

    /// Largest absolute difference in position (mm) and in angle (deg) to another pose.
    pub fn distance(&self, other: &Pose) -> (f64, f64) {
        let a = self.to_array();
        let b = other.to_array();
        let lin = (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max);
        let ang = (3..6).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max);
        (lin, ang)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_counts_pitch_and_roll_but_not_yaw() {
        assert!((Pose::new(0.0, 0.0, 0.0, 30.0, 0.0, 0.0).tilt_deg() - 30.0).abs() < 1e-9);
        assert!((Pose::new(0.0, 0.0, 0.0, 0.0, -40.0, 0.0).tilt_deg() - 40.0).abs() < 1e-9);
        assert!((Pose::new(0.0, 0.0, 0.0, 0.0, 0.0, 170.0).tilt_deg()).abs() < 1e-9);
        // cos(tilt) = cos(roll) cos(pitch): 60 and 60 tip the axis 75.5 deg, past either.
        let both = Pose::new(0.0, 0.0, 0.0, 60.0, 60.0, 25.0).tilt_deg();
        assert!((both - 0.25f64.acos().to_degrees()).abs() < 1e-9, "{both}");
    }
}
