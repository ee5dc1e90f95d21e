//! Mettler Toledo MT-SICS balances over serial ports and TCP, and a simulated balance that
//! speaks MT-SICS.
//!
//! Layers, each usable on its own:
//!
//! - [`codec`]: line framing (bytes in, lines out; commands to bytes), pure.
//! - [`reply`]: one reply line to a typed [`Reply`], pure.
//! - [`client`]: [`MtSicsClient`], commands and replies over any `AsyncRead + AsyncWrite`,
//!   tolerant of the deviations of emulators, with deadlines on every read.
//! - [`balance`]: [`MtSicsBalance`], the client behind the station's [`quama_station::Scale`] trait.
//! - [`transport`]: TCP, serial ports (`serialport`) and pseudo-terminals as byte streams.
//! - [`backend`], [`server`], [`feed`]: the simulated balance (`quama-dose sim-balance`):
//!   weighing physics behind a trait, a spec-conformant MT-SICS server, and the pan-load
//!   feed and control port through which other processes put weight on its pan;
//!   [`sim_backend`] puts the pouring simulator's balance behind that server.
//!
//! ```no_run
//! # async fn demo() -> Result<(), quama_hardware::mtsics::MtSicsError> {
//! use quama_hardware::mtsics::{connect, ClientConfig, Endpoint};
//! let mut client = connect(&Endpoint::Tcp("192.168.1.20:8001".into()), ClientConfig::default()).await?;
//! let weighing = client.weight_now().await?;
//! # let _ = weighing; Ok(()) }
//! ```

pub mod backend;
pub mod balance;
pub mod client;
pub mod codec;
pub mod error;
pub mod feed;
pub mod reply;
pub mod server;
pub mod sim_backend;
pub mod transport;

pub use backend::{BalanceBackend, LagBalance, LagBalanceConfig};
pub use balance::{connect, Endpoint, Link, MtSicsBalance, ReadMode};
pub use client::{ClientConfig, MtSicsClient, Weighing};
pub use error::MtSicsError;
/// The station file's MT-SICS section, this backend's configuration (kept with the station
/// traits so the engine can read station files without linking this crate).
pub use quama_station::config::mtsics as station;
pub use reply::{parse_reply, Reply};
pub use server::{serve_connection, serve_tcp, ServerConfig, SharedBalance};
pub use sim_backend::SimBalanceBackend;
pub use transport::{open_pty, open_serial, SerialSettings};
