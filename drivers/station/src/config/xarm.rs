//! The xArm section of a station file.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::{valid_host_port, ConfigProblem};

/// A real xArm, driven over its controller's TCP protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct XarmConfig {
    /// `"192.168.1.200"` (port 502 implied), `"host:port"`, or `"unix:/path"` for a local
    /// simulated controller.
    pub address: String,
    pub speed_mm_s: f64,
    pub accel_mm_s2: f64,
    /// Tool centre point relative to the flange, mm.
    pub tool_offset_mm: [f64; 3],
    /// The slot whose container the operator has loaded into the gripper. The xArm has no
    /// gripper protocol here, so it holds one source container at a time: pours from any
    /// other slot stop and ask the operator to load that one (and change this field).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held: Option<String>,
}

/// The xArm's own speed limit, mm/s.
pub const MAX_SPEED_MM_S: f64 = 1000.0;
/// The largest acceleration a station file may ask for, mm/s².
pub const MAX_ACCEL_MM_S2: f64 = 50_000.0;

impl XarmConfig {
    /// The problems of the address and the motion limits (`held` names a slot, which only
    /// the whole station file can check).
    pub fn problems(&self) -> Vec<ConfigProblem> {
        let mut out = Vec::new();
        if !valid_address(&self.address) {
            out.push(ConfigProblem::new(
                Some("address"),
                "invalid-address",
                format!("'{}' is not an IPv4 address, host:port or unix:/path", self.address),
            ));
        }
        if !(self.speed_mm_s > 0.0 && self.speed_mm_s <= MAX_SPEED_MM_S) {
            out.push(ConfigProblem::new(
                Some("speed_mm_s"),
                "out-of-range",
                format!("speed {} mm/s is outside 0 to 1000 (the xArm's limit)", self.speed_mm_s),
            ));
        }
        if !(self.accel_mm_s2 > 0.0 && self.accel_mm_s2 <= MAX_ACCEL_MM_S2) {
            out.push(ConfigProblem::new(
                Some("accel_mm_s2"),
                "out-of-range",
                format!("acceleration {} mm/s2 is outside 0 to 50000", self.accel_mm_s2),
            ));
        }
        out
    }
}

fn valid_address(s: &str) -> bool {
    if let Some(path) = s.strip_prefix("unix:") {
        return path.starts_with('/') || path.starts_with('.');
    }
    s.parse::<std::net::Ipv4Addr>().is_ok() || valid_host_port(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_and_limits_are_checked() {
        let arm = |address: &str, speed_mm_s: f64| XarmConfig {
            address: address.into(),
            speed_mm_s,
            accel_mm_s2: 500.0,
            tool_offset_mm: [0.0; 3],
            held: None,
        };
        for good in ["192.168.1.200", "xarm.local:502", "unix:/tmp/x.sock"] {
            assert_eq!(arm(good, 100.0).problems(), [], "{good}");
        }
        let fields: Vec<_> =
            arm("192.168.1.300", 5000.0).problems().into_iter().map(|p| p.field).collect();
        assert_eq!(fields, [Some("address"), Some("speed_mm_s")]);
    }
}
