//! The simulated sections of a station file, `arm: {sim: ...}` and `balance: {sim: ...}`:
//! the simulator's own configuration types, which the engine's station files embed, and how
//! each applies to a [`SimConfig`](crate::SimConfig).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::arm::ArmModel;
use crate::balance::BalancePreset;

/// Optional limits of the simulated arm (the simulator's defaults otherwise).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimArmConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed_mm_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_accel_mm_s2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_roll_rate_deg_s: Option<f64>,
}

impl SimArmConfig {
    /// The limits given that are not positive, by field name.
    pub fn nonpositive_fields(&self) -> Vec<&'static str> {
        [
            ("max_speed_mm_s", self.max_speed_mm_s),
            ("max_accel_mm_s2", self.max_accel_mm_s2),
            ("max_roll_rate_deg_s", self.max_roll_rate_deg_s),
        ]
        .into_iter()
        .filter(|(_, v)| v.is_some_and(|v| v <= 0.0))
        .map(|(name, _)| name)
        .collect()
    }

    /// Replaces the arm model's limits with those given (the same on x, y and z).
    pub fn apply(&self, arm: &mut ArmModel) {
        if let Some(v) = self.max_speed_mm_s {
            arm.max_speed_mm_per_s = [v; 3];
        }
        if let Some(a) = self.max_accel_mm_s2 {
            arm.max_accel_mm_per_s2 = [a; 3];
        }
        if let Some(r) = self.max_roll_rate_deg_s {
            arm.max_speed_deg_per_s[0] = r;
        }
    }
}

/// A simulated balance: one of the simulator's balance presets, whose resolution and
/// capacity live in that one table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimBalanceConfig {
    pub profile: BalancePreset,
}
