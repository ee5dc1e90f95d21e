//! The pouring simulator: the built-in station (DESIGN.md section 5).
//!
//! A reduced-order model, not a particle solver: the arm, the held container's contents,
//! the falling stream, the vessel and the balance share one [`world::World`] stepped at a
//! fixed physics step (1 ms by default) in virtual time. Everything is seeded; the same
//! seed and the same commands give the same trajectory, bit for bit.
//!
//! - [`geometry`]: container profiles and the exact volume under a tilted plane (tables).
//! - [`material`]: liquid and granular constants with sourced presets.
//! - [`liquid`]: weir and film flow over the lip, capillary hysteresis, drain-down film.
//! - [`granular`]: repose hysteresis, avalanches, agitation, Beverloo discharge, clogging.
//! - [`stream`]: parcels in free fall, landing, spill, impact force.
//! - [`balance`]: the balance model, usable alone ([`BalanceSim`]).
//! - [`arm`]: the arm model, usable alone ([`ArmSim`]).
//! - [`world`]: one physics step over all of them, and the ground truth.
//! - [`station`]: [`SimStation`] and its [`quama_station::Arm`], [`quama_station::Scale`] and
//!   [`quama_station::StationClock`] handles.
//!
//! Frame (see [`world`]): the arm's base frame in mm, z up, the balance pan at z = 0; roll is
//! the pouring tilt; the built-in containers are held with the TCP at the pouring lip.
//!
//! ```
//! use quama_sim::*;
//! let station = SimStation::new(SimConfig::default()).unwrap();
//! station
//!     .hold(SourceContainer {
//!         geometry: ContainerGeometry::cup_70mm(),
//!         material: MaterialPhysics::Liquid(LiquidPhysics::water()),
//!         fill_g: 200.0,
//!     })
//!     .unwrap();
//! let home = station.config().home_pose;
//! station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(60.0))).unwrap();
//! station.advance_to(3.0);
//! let t = station.truth();
//! assert!(t.landed_g > 5.0);
//! ```

#![forbid(unsafe_code)]

pub mod arm;
pub mod balance;
pub mod config;
pub mod fault;
pub mod geometry;
pub mod granular;
pub mod liquid;
pub mod material;
pub mod station;
pub mod stream;
pub mod world;

use serde::{Deserialize, Serialize};

pub use arm::{ArmModel, ArmSim};
pub use balance::{BalanceModel, BalancePreset, BalanceSim};
pub use config::{SimArmConfig, SimBalanceConfig};
pub use fault::{FaultKind, FaultParseError, FaultSpec, Injector, When, WorldView};
pub use geometry::{ContainerGeometry, LipTable, Spout, WallPoint};
pub use material::{GranularPhysics, LiquidPhysics, MaterialPhysics, SourceContainer};
pub use station::{SimArm, SimClock, SimScale, SimStation};
pub use world::{granular_exit_speed_mm_per_s, pour_pose, SimTruth, World};

use quama_station::pose::Pose;

/// Why the simulator refused a configuration, container or saved state.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("invalid container geometry: {0}")]
    Geometry(String),
    #[error("invalid material: {0}")]
    Material(String),
    #[error("invalid simulator configuration: {0}")]
    Config(String),
    #[error("the gripper already holds a container; release it first")]
    AlreadyHolding,
    #[error("cannot save or restore the simulator state: {0}")]
    State(String),
}

/// The receiving vessel on the balance pan. Its floor is the pan, z = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VesselModel {
    pub rim_height_mm: f64,
    pub center_xy_mm: [f64; 2],
    pub opening_radius_mm: f64,
    /// What it holds before it overflows (overflow is spilled).
    pub capacity_g: f64,
}

impl Default for VesselModel {
    /// A 100 mm beaker, 80 mm tall, at x = 400 mm in front of the arm.
    fn default() -> Self {
        VesselModel {
            rim_height_mm: 80.0,
            center_xy_mm: [400.0, 0.0],
            opening_radius_mm: 50.0,
            capacity_g: 500.0,
        }
    }
}

/// Everything that defines a simulated station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    pub seed: u64,
    pub physics_dt_s: f64,
    pub balance: BalanceModel,
    pub arm: ArmModel,
    pub vessel: VesselModel,
    /// Where the arm starts: the TCP (the lip) above the vessel centre, upright.
    pub home_pose: Pose,
}

impl Default for SimConfig {
    /// Seed 0, 1 ms physics, the 0.01 g lab balance, an xArm 6, the lip 60 mm above the rim
    /// of the vessel's centre.
    fn default() -> Self {
        let vessel = VesselModel::default();
        SimConfig {
            seed: 0,
            physics_dt_s: 0.001,
            balance: BalanceModel::lab_0_01g(),
            arm: ArmModel::default(),
            home_pose: Pose::new(
                vessel.center_xy_mm[0],
                vessel.center_xy_mm[1],
                vessel.rim_height_mm + 60.0,
                0.0,
                0.0,
                0.0,
            ),
            vessel,
        }
    }
}

impl SimConfig {
    /// Checks the step, balance, vessel and home pose.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |s: String| Err(SimError::Config(s));
        if !(self.physics_dt_s > 0.0 && self.physics_dt_s <= 0.01) {
            return bad(format!("physics_dt_s {} must be in (0, 0.01]", self.physics_dt_s));
        }
        let b = &self.balance;
        for (name, v) in [
            ("balance.resolution_g", b.resolution_g),
            ("balance.update_hz", b.update_hz),
            ("balance.time_constant_s", b.time_constant_s),
            ("balance.capacity_g", b.capacity_g),
            ("balance.stable_window_s", b.stable_window_s),
            ("balance.noise_corr_s", b.noise_corr_s),
            ("vessel.opening_radius_mm", self.vessel.opening_radius_mm),
            ("vessel.capacity_g", self.vessel.capacity_g),
            ("arm.servo_lag_s", self.arm.servo_lag_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be positive, got {v}"));
            }
        }
        if !(b.noise_sd_g.is_finite() && b.noise_sd_g >= 0.0 && b.stable_band_g >= 0.0) {
            return bad("balance noise and stable band must be >= 0".into());
        }
        if !(b.filter_window_s.is_finite() && (0.0..=10.0).contains(&b.filter_window_s)) {
            return bad(format!(
                "balance.filter_window_s {} must be in [0, 10]",
                b.filter_window_s
            ));
        }
        self.arm.check(&self.home_pose).map_err(|e| SimError::Config(format!("home pose: {e}")))
    }
}
