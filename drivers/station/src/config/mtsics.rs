//! The MT-SICS balance section of a station file.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::{valid_host_port, ConfigProblem};
use crate::ScaleInfo;

/// A Mettler Toledo balance speaking MT-SICS over serial or TCP (exactly one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(extend("oneOf" = [{"required": ["serial"]}, {"required": ["tcp"]}]))]
pub struct MtsicsConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial: Option<SerialLink>,
    /// `"host:port"` of a serial-to-Ethernet bridge or a balance with an Ethernet port.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tcp: Option<String>,
    /// Readability of the balance (from its plate), g.
    pub resolution_g: f64,
    /// Maximum load, g.
    pub capacity_g: f64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SerialLink {
    pub port: String,
    pub baud: u32,
}

/// How the balance is reached: the one of `serial` and `tcp` the section gives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MtsicsLink {
    Serial(SerialLink),
    Tcp(String),
}

impl MtsicsConfig {
    /// The link, or the problem when the section gives both or neither.
    pub fn link(&self) -> Result<MtsicsLink, ConfigProblem> {
        match (&self.serial, &self.tcp) {
            (Some(serial), None) => Ok(MtsicsLink::Serial(serial.clone())),
            (None, Some(tcp)) => Ok(MtsicsLink::Tcp(tcp.clone())),
            _ => Err(ConfigProblem::new(
                None,
                "invalid-link",
                "give exactly one of 'serial' and 'tcp'".into(),
            )),
        }
    }

    /// The problems of the link and the numbers.
    pub fn problems(&self) -> Vec<ConfigProblem> {
        let mut out = Vec::new();
        if let Err(p) = self.link() {
            out.push(p);
        }
        if let Some(t) = &self.tcp {
            if !valid_host_port(t) {
                out.push(ConfigProblem::new(
                    Some("tcp"),
                    "invalid-address",
                    format!("'{t}' is not host:port"),
                ));
            }
        }
        if !(self.resolution_g > 0.0 && self.resolution_g < self.capacity_g) {
            out.push(ConfigProblem::new(
                Some("resolution_g"),
                "out-of-range",
                "resolution must be positive and below the capacity".into(),
            ));
        }
        out
    }

    /// What the section declares about the balance's readings.
    pub fn scale_info(&self) -> ScaleInfo {
        ScaleInfo {
            resolution_g: Some(self.resolution_g),
            capacity_g: Some(self.capacity_g),
            ..ScaleInfo::UNDECLARED
        }
    }
}
