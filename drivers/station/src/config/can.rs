//! The CAN load cell section of a station file.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::{positive, ConfigProblem};
use crate::ScaleInfo;

/// How a CAN load cell is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CanBackend {
    /// Linux SocketCAN: needs `interface`.
    Socketcan,
    /// A serial-line CAN adapter (Lawicel SLCAN): needs `port` and `bitrate`.
    Slcan,
    /// A socketcand daemon over TCP: needs `address` and `channel`.
    Socketcand,
}

/// A CAN load cell sending its weight in a TPDO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    pub backend: CanBackend,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub port: Option<String>,
    /// `"host:port"` of socketcand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub address: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bitrate: Option<u32>,
    /// CANopen node id, 1 to 127.
    pub node_id: u8,
    /// Raw counts per gram (give this or `scale_g_per_count`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_gram: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_g_per_count: Option<f64>,
    /// Decimal digits the cell reports (display precision).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decimal_digits: Option<u8>,
    /// Maximum load, g.
    pub capacity_g: f64,
    /// Readability, g; by default one count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution_g: Option<f64>,
}

/// A CAN section's link, with the fields its backend needs: the one place they are
/// required (the station check reports a missing one; the hardware crate opens the bus
/// from this).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanLink {
    Socketcan { interface: String },
    Slcan { port: String, bitrate: u32 },
    Socketcand { address: String, channel: String },
}

/// A CAN backend without a field it needs.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the {backend} backend needs '{field}'")]
pub struct MissingLinkField {
    pub backend: &'static str,
    pub field: &'static str,
}

impl CanConfig {
    /// The link this section describes, or the first field its backend lacks.
    pub fn link(&self) -> Result<CanLink, MissingLinkField> {
        let need = |backend: &'static str, field: &'static str, v: &Option<String>| {
            v.clone().ok_or(MissingLinkField { backend, field })
        };
        Ok(match self.backend {
            CanBackend::Socketcan => {
                CanLink::Socketcan { interface: need("socketcan", "interface", &self.interface)? }
            }
            CanBackend::Slcan => CanLink::Slcan {
                port: need("slcan", "port", &self.port)?,
                bitrate: self
                    .bitrate
                    .ok_or(MissingLinkField { backend: "slcan", field: "bitrate" })?,
            },
            CanBackend::Socketcand => CanLink::Socketcand {
                address: need("socketcand", "address", &self.address)?,
                channel: need("socketcand", "channel", &self.channel)?,
            },
        })
    }

    /// Grams per raw count, from whichever of the two was given.
    pub fn grams_per_count(&self) -> Option<f64> {
        self.scale_g_per_count.or(self.counts_per_gram.map(|c| 1.0 / c))
    }

    /// Readability in grams: as given, or one count.
    pub fn readability_g(&self) -> Option<f64> {
        self.resolution_g.or(self.grams_per_count())
    }

    /// The problems of the link, the count scale, the node id and the capacity.
    pub fn problems(&self) -> Vec<ConfigProblem> {
        let mut out = Vec::new();
        if let Err(missing) = self.link() {
            out.push(ConfigProblem::new(Some("backend"), "missing-field", missing.to_string()));
        }
        if self.counts_per_gram.is_some() == self.scale_g_per_count.is_some() {
            out.push(ConfigProblem::new(
                None,
                "invalid-scale",
                "give exactly one of 'counts_per_gram' and 'scale_g_per_count'".into(),
            ));
        }
        if self.grams_per_count().is_some_and(|g| !(g > 0.0 && g.is_finite())) {
            out.push(ConfigProblem::new(
                None,
                "invalid-scale",
                "the count scale must be positive".into(),
            ));
        }
        if !(1..=127).contains(&self.node_id) {
            out.push(ConfigProblem::new(
                Some("node_id"),
                "out-of-range",
                format!("node id {} is outside 1 to 127", self.node_id),
            ));
        }
        if !positive(self.capacity_g) {
            out.push(ConfigProblem::new(
                Some("capacity_g"),
                "out-of-range",
                "capacity must be positive".into(),
            ));
        }
        out
    }

    /// What the section declares about the cell's readings.
    pub fn scale_info(&self) -> ScaleInfo {
        ScaleInfo {
            resolution_g: self.resolution_g,
            capacity_g: Some(self.capacity_g),
            ..ScaleInfo::UNDECLARED
        }
    }
}
