//! UFACTORY xArm over the controller's own protocol: the command channel (TCP 502) and the
//! report streams (30001 to 30003), as the vendor SDK speaks them.
//!
//! Layers, bottom up:
//! - [`codes`]: registers, status bits, states, modes, error and warning meanings.
//! - [`frame`], [`params`], [`report`]: pure byte codecs (requests, replies, feedback pushes;
//!   register payloads; report packets), tested with byte literals.
//! - [`client`]: [`XArmClient`] over any `AsyncRead + AsyncWrite`, and [`ReportReader`].
//! - [`device`]: [`XArm`], the [`quama_station::Arm`] trait over TCP or a Unix socket.
//! - [`controller`], [`backend`], [`server`]: the simulated controller behind `quama-dose
//!   sim-xarm`: protocol logic with the time passed in, a swappable [`ArmBackend`] (a small
//!   kinematic follower, or [`WorldArm`]: the pouring simulator's whole world) and the
//!   socket server that paces both in real time.
//!
//! Every figure of the protocol comes from the SDK `xarm-python-sdk` 1.18.4; see
//! `shared/reference/XARM_PROTOCOL.md`.

pub mod backend;
pub mod client;
pub mod codes;
pub mod controller;
pub mod device;
pub mod error;
pub mod frame;
pub mod params;
pub mod report;
pub mod server;
pub mod world_backend;

pub use backend::{ArmBackend, FollowerConfig, KinematicFollower, MotionLimits};
pub use client::{ClientConfig, ReportReader, Timeouts, XArmClient};
pub use controller::{Boundary, ControllerConfig, SimController};
pub use device::{CommandStyle, XArm, XArmAddress, XArmConfig};
pub use error::XArmError;
/// The station file's xArm section, this backend's configuration (kept with the station
/// traits so the engine can read station files without linking this crate).
pub use quama_station::config::xarm as station;
pub use report::{Report, ReportKind};
pub use server::{PoseSample, ServerConfig, SimXArmServer};
pub use world_backend::WorldArm;
