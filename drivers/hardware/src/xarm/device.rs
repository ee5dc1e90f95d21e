//! [`XArm`]: the [`Arm`] trait on a real (or simulated) xArm controller, over TCP or a Unix
//! socket.
//!
//! Connecting enables the motors, picks the motion mode of the configured
//! [`CommandStyle`] and starts the controller (set-state 0), after cleaning a stale warning
//! as the vendor SDK does; a present error is reported, never cleaned behind the
//! operator's back. Units: the wire carries mm and radians, [`Pose`] mm and degrees.
//!
//! Command styles: `OnlineCartesian` (mode 7, the default) replans a straight move from
//! wherever the arm is at each command, under the configured speed and acceleration, which
//! suits the 10 Hz control loop and large moves alike. `Servo` (mode 1) streams servo
//! Cartesian targets; the controller jumps to each at once, so the driver limits each step
//! to `max_step_mm` / `max_step_deg` from the previous target: a far target is then reached
//! over several commands instead of in one violent jump. After [`Arm::stop`] (set-state 4)
//! the next command restarts the controller first, so a safety monitor can right the
//! container after stopping.

use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncWrite};

use super::client::{ClientConfig, XArmClient};
use super::codes::{mode, set_state};
use super::error::XArmError;
use super::frame::FrameError;
use super::params::{MoveLine, ServoCartesian, VersionInfo, WirePose};
use quama_station::arm::{Arm, ArmError};
use quama_station::config::XarmConfig as XarmSection;
use quama_station::pose::Pose;

/// A byte stream to a controller.
pub trait Transport: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> Transport for T {}

/// Where the controller's command channel is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum XArmAddress {
    /// `host:port` (a bare host means port 502).
    Tcp(String),
    /// A Unix socket, e.g. `/tmp/xarmcontroller_uds_502`.
    Unix(PathBuf),
}

impl FromStr for XArmAddress {
    type Err = XArmError;

    /// `unix:PATH` or an absolute path is a Unix socket; anything else is TCP.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.is_empty() {
            return Err(XArmError::InvalidArgument("empty xArm address".into()));
        }
        if let Some(path) = s.strip_prefix("unix:") {
            return Ok(XArmAddress::Unix(PathBuf::from(path)));
        }
        if s.starts_with('/') {
            return Ok(XArmAddress::Unix(PathBuf::from(s)));
        }
        let has_port =
            s.rsplit_once(':').is_some_and(|(_, p)| p.parse::<u16>().is_ok()) && !s.ends_with(']');
        Ok(XArmAddress::Tcp(if has_port { s.to_string() } else { format!("{s}:502") }))
    }
}

impl std::fmt::Display for XArmAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            XArmAddress::Tcp(a) => write!(f, "{a}"),
            XArmAddress::Unix(p) => write!(f, "unix:{}", p.display()),
        }
    }
}

/// How [`XArm::command_pose`] sends targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandStyle {
    /// Mode 7: move line, replanned from the present motion at each command.
    OnlineCartesian,
    /// Mode 1: servo Cartesian, each target reached at once; steps are limited.
    Servo,
}

/// Settings of an [`XArm`].
#[derive(Debug, Clone, PartialEq)]
pub struct XArmConfig {
    pub address: XArmAddress,
    pub speed_mm_s: f64,
    pub acc_mm_s2: f64,
    pub style: CommandStyle,
    /// Largest position change per servo command.
    pub max_step_mm: f64,
    /// Largest angle change per servo command.
    pub max_step_deg: f64,
    pub connect_timeout: Duration,
    pub client: ClientConfig,
}

impl XArmConfig {
    /// The driver's configuration of a station file's xArm section: its address and
    /// motion limits, the driver's defaults for the rest.
    pub fn from_station(section: &XarmSection) -> Result<Self, XArmError> {
        Ok(XArmConfig {
            speed_mm_s: section.speed_mm_s,
            acc_mm_s2: section.accel_mm_s2,
            ..XArmConfig::new(section.address.parse()?)
        })
    }

    pub fn new(address: XArmAddress) -> Self {
        XArmConfig {
            address,
            speed_mm_s: 100.0,
            acc_mm_s2: 2000.0,
            style: CommandStyle::OnlineCartesian,
            max_step_mm: 10.0,
            max_step_deg: 3.0,
            connect_timeout: Duration::from_secs(2),
            client: ClientConfig::default(),
        }
    }

    fn mode(&self) -> u8 {
        match self.style {
            CommandStyle::OnlineCartesian => mode::ONLINE_CARTESIAN,
            CommandStyle::Servo => mode::SERVO,
        }
    }
}

/// An xArm as a station's arm.
pub struct XArm {
    client: XArmClient<Box<dyn Transport>>,
    config: XArmConfig,
    version: VersionInfo,
    last_target: Option<Pose>,
    needs_restart: bool,
}

async fn open(config: &XArmConfig) -> Result<Box<dyn Transport>, XArmError> {
    let what = format!("connecting to {}", config.address);
    let connect = async {
        match &config.address {
            XArmAddress::Tcp(addr) => {
                let s = tokio::net::TcpStream::connect(addr.as_str()).await?;
                s.set_nodelay(true)?;
                Ok::<Box<dyn Transport>, std::io::Error>(Box::new(s))
            }
            XArmAddress::Unix(path) => {
                let s = tokio::net::UnixStream::connect(path).await?;
                Ok::<Box<dyn Transport>, std::io::Error>(Box::new(s))
            }
        }
    };
    match tokio::time::timeout(config.connect_timeout, connect).await {
        Ok(Ok(stream)) => Ok(stream),
        Ok(Err(e)) => Err(XArmError::io(what, &e)),
        Err(_) => Err(XArmError::Disconnected(format!(
            "{what}: no answer within {} ms",
            config.connect_timeout.as_millis()
        ))),
    }
}

/// The version, asked again while the controller answers an empty or partial string (as
/// the SDK does right after boot).
async fn read_version(
    client: &mut XArmClient<Box<dyn Transport>>,
) -> Result<VersionInfo, XArmError> {
    let mut attempts = 0;
    loop {
        match client.version().await {
            // A first reply that is not even framed as the xArm's is another server (HTTP,
            // Modbus, SSH...), not a controller still booting: say so in one sentence.
            Err(XArmError::Frame(
                e @ (FrameError::BadLength { .. }
                | FrameError::BadProtocol { .. }
                | FrameError::UnexpectedProtocol { .. }),
            )) if attempts == 0 => {
                tracing::debug!("xArm: the first reply is not an xArm frame: {e}");
                return Err(XArmError::NotAnXArm);
            }
            Err(XArmError::Frame(e)) if attempts < 10 => {
                tracing::debug!("xArm: version not readable yet: {e}");
                attempts += 1;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            other => return other,
        }
    }
}

impl XArm {
    /// Connects, enables and starts the arm.
    pub async fn connect(config: XArmConfig) -> Result<Self, XArmError> {
        let io = open(&config).await?;
        Self::start(io, config).await
    }

    /// As [`XArm::connect`] over an already open stream.
    pub async fn start(io: Box<dyn Transport>, config: XArmConfig) -> Result<Self, XArmError> {
        let mut client = XArmClient::new(io, config.client);
        let version = read_version(&mut client).await?;
        let (error, warning) = client.error_warning().await?;
        if error != 0 {
            return Err(XArmError::controller(error));
        }
        if warning != 0 {
            tracing::info!(warning, "xArm: cleaning a warning present at connect");
            client.clean_warning().await?;
        }
        let mut arm = XArm { client, config, version, last_target: None, needs_restart: true };
        arm.restart().await?;
        Ok(arm)
    }

    /// Enable, mode, start: what a stopped arm needs before it moves again.
    async fn restart(&mut self) -> Result<(), XArmError> {
        self.client.motion_enable(true).await?;
        self.client.set_mode(self.config.mode()).await?;
        self.client.set_state(set_state::START).await?;
        self.needs_restart = false;
        self.last_target = None;
        Ok(())
    }

    pub fn version(&self) -> &VersionInfo {
        &self.version
    }

    /// The underlying client, for requests the trait does not cover.
    pub fn client(&mut self) -> &mut XArmClient<Box<dyn Transport>> {
        &mut self.client
    }

    async fn read_pose(&mut self) -> Result<Pose, XArmError> {
        Ok(self.client.tcp_pose().await?.to_pose())
    }

    /// `target`, moved at most one servo step from the previous target.
    fn limit_step(&self, from: &Pose, target: &Pose) -> Pose {
        let (a, b) = (from.to_array(), target.to_array());
        let mut out = b;
        for i in 0..6 {
            let max = if i < 3 { self.config.max_step_mm } else { self.config.max_step_deg };
            let d =
                if i < 3 { b[i] - a[i] } else { (b[i] - a[i] + 180.0).rem_euclid(360.0) - 180.0 };
            out[i] = a[i] + d.clamp(-max, max);
        }
        Pose::from_array(out)
    }

    async fn send(&mut self, target: Pose) -> Result<(), XArmError> {
        if target.to_array().iter().any(|v| !v.is_finite()) {
            return Err(XArmError::InvalidArgument(format!(
                "pose target {target:?} is not finite"
            )));
        }
        if self.needs_restart {
            self.restart().await?;
        }
        let (speed, acc) = (self.config.speed_mm_s as f32, self.config.acc_mm_s2 as f32);
        match self.config.style {
            CommandStyle::OnlineCartesian => {
                let ml = MoveLine::to(WirePose::from_pose(&target), speed, acc);
                self.client.move_line(&ml).await?;
                self.last_target = Some(target);
            }
            CommandStyle::Servo => {
                let from = match self.last_target {
                    Some(p) => p,
                    None => self.read_pose().await?,
                };
                let step = self.limit_step(&from, &target);
                let sc = ServoCartesian {
                    pose: WirePose::from_pose(&step),
                    speed_mm_s: speed,
                    acc_mm_s2: acc,
                    tool_frame: false,
                };
                self.client.servo_cartesian(&sc).await?;
                self.last_target = Some(step);
            }
        }
        Ok(())
    }
}

#[async_trait]
impl Arm for XArm {
    async fn pose(&mut self) -> Result<Pose, ArmError> {
        Ok(self.read_pose().await?)
    }

    async fn command_pose(&mut self, target: Pose) -> Result<(), ArmError> {
        Ok(self.send(target).await?)
    }

    async fn stop(&mut self) -> Result<(), ArmError> {
        self.needs_restart = true;
        Ok(self.client.emergency_stop().await?)
    }

    async fn recover(&mut self) -> Result<(), ArmError> {
        // A connection that went away is opened again (the controller may be fine); an
        // error state refuses motion until cleaned, then enable, mode and start again.
        if self.client.clean_error().await.is_err() {
            let io = open(&self.config).await?;
            self.client = XArmClient::new(io, self.config.client);
            self.client.clean_error().await?;
        }
        self.client.clean_warning().await?;
        self.needs_restart = true;
        self.last_target = None;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse() {
        assert_eq!(
            "192.168.1.200".parse::<XArmAddress>().unwrap(),
            XArmAddress::Tcp("192.168.1.200:502".into())
        );
        assert_eq!(
            "localhost:18502".parse::<XArmAddress>().unwrap(),
            XArmAddress::Tcp("localhost:18502".into())
        );
        assert_eq!(
            "/tmp/xarmcontroller_uds_502".parse::<XArmAddress>().unwrap(),
            XArmAddress::Unix("/tmp/xarmcontroller_uds_502".into())
        );
        assert_eq!(
            "unix:rel/sock".parse::<XArmAddress>().unwrap(),
            XArmAddress::Unix("rel/sock".into())
        );
        assert!("  ".parse::<XArmAddress>().is_err());
    }

    #[test]
    fn a_station_files_section_gives_the_address_and_limits() {
        let section = XarmSection {
            address: "192.168.1.200".into(),
            speed_mm_s: 150.0,
            accel_mm_s2: 800.0,
            tool_offset_mm: [0.0, 0.0, 120.0],
            held: Some("A".into()),
        };
        let config = XArmConfig::from_station(&section).unwrap();
        assert_eq!(config.address, XArmAddress::Tcp("192.168.1.200:502".into()));
        assert_eq!((config.speed_mm_s, config.acc_mm_s2), (150.0, 800.0));
        let defaults = XArmConfig::new(config.address.clone());
        assert_eq!(
            (config.max_step_mm, config.max_step_deg),
            (defaults.max_step_mm, defaults.max_step_deg)
        );
        assert!(XArmConfig::from_station(&XarmSection { address: " ".into(), ..section }).is_err());
    }

    #[tokio::test]
    async fn a_peer_that_is_not_an_xarm_is_named_in_one_sentence() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let (ours, mut theirs) = tokio::io::duplex(4096);
        let peer = tokio::spawn(async move {
            let mut request = [0u8; 64];
            let _ = theirs.read(&mut request).await;
            theirs.write_all(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n").await.ok();
            theirs
        });
        let config = XArmConfig::new("127.0.0.1:1".parse().unwrap());
        let err = match XArm::start(Box::new(ours), config).await {
            Err(e) => e,
            Ok(_) => panic!("an HTTP server is not an xArm"),
        };
        assert_eq!(err, XArmError::NotAnXArm);
        let message = err.to_string();
        assert!(message.contains("not an xArm controller") && !message.contains("frame length"));
        drop(peer.await);
    }
}
