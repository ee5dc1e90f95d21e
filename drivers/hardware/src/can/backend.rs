//! [`CanBackend`]: which bus a load cell is on, as a station file names it, and
//! [`open_bus`], which opens it (optionally recording its traffic as a candump log).

use std::path::{Path, PathBuf};
use std::time::Duration;

use quama_station::config::CanLink;
use serde::{Deserialize, Serialize};

use super::bus::CanBus;
use super::error::{CanError, ConfigError};
use super::recorder::RecordingBus;
use super::replay::{Pacing, ReplayBus};
use super::slcan::SlcanBitrate;
use super::slcan_bus::{SlcanBus, SlcanSetup};
use super::socketcan_bus::SocketCanBus;
use super::socketcand_bus::SocketcandBus;

/// A CAN bus to open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "backend", rename_all = "snake_case", deny_unknown_fields)]
pub enum CanBackend {
    /// Linux SocketCAN; the bitrate is set on the interface (`ip link set can0 type can
    /// bitrate 500000`), not here.
    Socketcan { interface: String },
    /// An slcan adapter on a serial port or pty.
    Slcan {
        port: String,
        bitrate_bps: u32,
        #[serde(default = "default_tty_baud")]
        tty_baud: u32,
        #[serde(default)]
        listen_only: bool,
    },
    /// A socketcand server, `host:port`, and the channel it serves.
    Socketcand {
        address: String,
        channel: String,
        #[serde(default = "default_connect_timeout_s")]
        connect_timeout_s: f64,
    },
    /// A candump log played back.
    Replay {
        path: PathBuf,
        #[serde(default)]
        channel: Option<String>,
        #[serde(default = "default_pacing")]
        pacing: Pacing,
    },
}

fn default_tty_baud() -> u32 {
    115_200
}
fn default_connect_timeout_s() -> f64 {
    5.0
}
fn default_pacing() -> Pacing {
    Pacing::RealTime
}

/// The bus a station file's CAN section names; the section's own check required the
/// fields, and the knobs a station file does not give take their defaults.
impl From<CanLink> for CanBackend {
    fn from(link: CanLink) -> Self {
        match link {
            CanLink::Socketcan { interface } => CanBackend::Socketcan { interface },
            CanLink::Slcan { port, bitrate } => CanBackend::Slcan {
                port,
                bitrate_bps: bitrate,
                tty_baud: default_tty_baud(),
                listen_only: false,
            },
            CanLink::Socketcand { address, channel } => CanBackend::Socketcand {
                address,
                channel,
                connect_timeout_s: default_connect_timeout_s(),
            },
        }
    }
}

impl CanBackend {
    /// The channel name candump lines of this bus carry.
    pub fn channel_name(&self) -> String {
        match self {
            CanBackend::Socketcan { interface } => interface.clone(),
            CanBackend::Slcan { .. } => "slcan0".into(),
            CanBackend::Socketcand { channel, .. } => channel.clone(),
            CanBackend::Replay { channel, .. } => channel.clone().unwrap_or_else(|| "can0".into()),
        }
    }
}

/// Opens `backend`; with `record_to`, every frame in and out is also written to that log.
pub async fn open_bus(
    backend: &CanBackend,
    record_to: Option<&Path>,
) -> Result<Box<dyn CanBus>, CanError> {
    let bus: Box<dyn CanBus> = match backend {
        CanBackend::Socketcan { interface } => Box::new(SocketCanBus::open(interface)?),
        CanBackend::Slcan { port, bitrate_bps, tty_baud, listen_only } => {
            let setup = SlcanSetup {
                bitrate: SlcanBitrate::from_bits_per_s(*bitrate_bps)?,
                listen_only: *listen_only,
            };
            Box::new(SlcanBus::open_serial(port, *tty_baud, setup).await?)
        }
        CanBackend::Socketcand { address, channel, connect_timeout_s } => {
            let timeout = Duration::try_from_secs_f64(*connect_timeout_s).map_err(|_| {
                ConfigError::Duration { field: "connect_timeout_s", value_s: *connect_timeout_s }
            })?;
            Box::new(SocketcandBus::connect(address, channel, timeout).await?)
        }
        CanBackend::Replay { path, channel, pacing } => {
            Box::new(ReplayBus::open(path, channel.as_deref(), *pacing)?)
        }
    };
    let Some(path) = record_to else { return Ok(bus) };
    let file = std::fs::File::create(path)
        .map_err(|e| CanError::io(format!("creating log {}", path.display()), e))?;
    Ok(Box::new(RecordingBus::new(bus, std::io::BufWriter::new(file), &backend.channel_name())))
}
