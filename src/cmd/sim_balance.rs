//! `quama-dose sim-balance`: a simulated balance speaking MT-SICS on TCP, on a
//! pseudo-terminal it opens, or on an existing serial device (such as a `socat` pty link).
//!
//! Prints one line per endpoint on stdout (`tcp ADDR`, `pty PATH`, `serial PATH`,
//! `control ADDR`), then `ready`, so a script or test can find them; runs until killed or
//! until a serial line closes.

use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use quama_engine::language::station_file::SimBalanceProfile;
use quama_engine::run::sim_station::balance_model;
use quama_hardware::mtsics::feed::{follow_feed, serve_control};
use quama_hardware::mtsics::server::run_physics;
use quama_hardware::mtsics::{
    open_pty, open_serial, serve_connection, serve_tcp, BalanceBackend, LagBalance,
    LagBalanceConfig, SerialSettings, ServerConfig, SharedBalance, SimBalanceBackend,
};
use quama_station::WallClock;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Listen for MT-SICS clients on this TCP address (port 0 picks a free one).
    #[arg(long, value_name = "ADDR")]
    tcp: Option<String>,
    /// Open a pseudo-terminal and serve MT-SICS on it; its path is printed.
    #[arg(long)]
    pty: bool,
    /// Serve MT-SICS on this existing serial device or pty (e.g. a socat link).
    #[arg(long, value_name = "PATH")]
    serial: Option<String>,
    /// Baud rate for --serial.
    #[arg(long, default_value_t = 9600)]
    baud: u32,
    /// Take the pan load from this TCP feed of `<time_s> <pan_load_g>` lines.
    #[arg(long, value_name = "HOST:PORT")]
    feed: Option<String>,
    /// Listen on this address for `load <grams>` and `status` lines.
    #[arg(long, value_name = "ADDR")]
    control: Option<String>,
    /// Pan load at start, grams.
    #[arg(long, default_value_t = 0.0, value_parser = super::numbers::grams)]
    load_g: f64,
    /// The simulator's balance model served (its lag, noise, frame rate, readability and
    /// stable flag): the station file's profile names.
    #[arg(long, default_value = "lab-0.01g", value_parser = parse_model)]
    model: SimBalanceProfile,
    /// Seed of the balance's noise.
    #[arg(long, default_value_t = 0, value_parser = super::numbers::seed)]
    seed: u64,
    /// Serve the noise-free first-order-lag balance instead of the simulator's (protocol
    /// tests that need exact numbers).
    #[arg(long)]
    lag: bool,
    /// Capacity of the --lag balance, grams.
    #[arg(long, default_value_t = 220.0, requires = "lag")]
    capacity_g: f64,
    /// Readability of the --lag balance, grams.
    #[arg(long, default_value_t = 0.01, requires = "lag")]
    resolution_g: f64,
    /// Time constant of the --lag balance's load cell, seconds.
    #[arg(long, default_value_t = 0.25, requires = "lag")]
    time_constant_s: f64,
    /// Interval of SIR lines, milliseconds.
    #[arg(long, default_value_t = 100)]
    stream_interval_ms: u64,
    /// How long S, T and Z wait for stability, milliseconds.
    #[arg(long, default_value_t = 5000)]
    stable_timeout_ms: u64,
    /// Inject a fault: FAULT[=VALUE]@WHEN (repeatable), e.g. freeze@3s, spike=500@pour,
    /// negative@5g, drift=-2@righting, overload@pour, dropout@settle, and on the wire
    /// drop@pour (close the connection), garbage@pour, silence@pour. WHEN follows the
    /// --feed (whose lines carry the arm's tilt): seconds after the first tilt (3s), grams
    /// on the pan (5g), pour, righting, settle.
    #[arg(long, value_name = "FAULT@WHEN", value_parser = parse_balance_fault, requires = "feed")]
    inject: Vec<quama_sim::FaultSpec>,
}

/// A balance or wire fault (an arm fault belongs to `sim-xarm --inject`).
fn parse_balance_fault(s: &str) -> Result<quama_sim::FaultSpec, String> {
    let spec = s.parse::<quama_sim::FaultSpec>().map_err(|e| e.to_string())?;
    if !spec.kind.is_balance() && !spec.kind.is_wire_only() {
        return Err(format!("'{s}' is an arm fault: give it to `sim-xarm --inject`"));
    }
    Ok(spec)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.tcp.is_none() && !args.pty && args.serial.is_none() {
        anyhow::bail!("sim-balance needs at least one of --tcp, --pty, --serial");
    }
    let valid = |v: f64| v.is_finite() && v > 0.0;
    if !valid(args.capacity_g) || !valid(args.resolution_g) || !valid(args.time_constant_s) {
        anyhow::bail!(
            "--capacity-g, --resolution-g and --time-constant-s must be positive numbers"
        );
    }
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(serve(args))
}

fn parse_model(name: &str) -> Result<SimBalanceProfile, String> {
    serde_json::from_value(serde_json::Value::String(name.into())).map_err(|_| {
        format!("unknown balance model {name:?}: lab-0.001g, lab-0.01g, kitchen-0.1g, kitchen-1g")
    })
}

fn backend(args: &Args) -> Box<dyn BalanceBackend> {
    if args.lag {
        return Box::new(LagBalance::new(LagBalanceConfig {
            capacity_g: args.capacity_g,
            resolution_g: args.resolution_g,
            time_constant_s: args.time_constant_s,
            ..LagBalanceConfig::default()
        }));
    }
    let name = serde_json::to_value(args.model)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    Box::new(SimBalanceBackend::new(balance_model(args.model), args.seed, format!("QD-SIM {name}")))
}

async fn serve(args: Args) -> anyhow::Result<ExitCode> {
    let balance = SharedBalance::new(backend(&args));
    balance.set_pan_load_g(args.load_g);
    for spec in &args.inject {
        balance.inject(*spec);
    }
    let config = ServerConfig {
        stable_timeout: Duration::from_millis(args.stable_timeout_ms),
        stream_interval: Duration::from_millis(args.stream_interval_ms.max(1)),
        ..ServerConfig::default()
    };
    tokio::spawn(run_physics(balance.clone(), WallClock::new(), Duration::from_millis(10)));
    let mut out = std::io::stdout();
    let mut endpoints: tokio::task::JoinSet<anyhow::Result<()>> = tokio::task::JoinSet::new();

    if let Some(address) = &args.tcp {
        let listener = tokio::net::TcpListener::bind(address)
            .await
            .with_context(|| format!("binding {address}"))?;
        writeln!(out, "tcp {}", listener.local_addr()?)?;
        let balance = balance.clone();
        endpoints.spawn(async move { Ok(serve_tcp(listener, balance, config).await?) });
    }
    if let Some(address) = &args.control {
        let listener = tokio::net::TcpListener::bind(address)
            .await
            .with_context(|| format!("binding {address}"))?;
        writeln!(out, "control {}", listener.local_addr()?)?;
        let balance = balance.clone();
        endpoints.spawn(async move { Ok(serve_control(listener, balance).await?) });
    }
    if args.pty {
        let pty = open_pty()?;
        writeln!(out, "pty {}", pty.slave_path().display())?;
        let balance = balance.clone();
        endpoints.spawn(async move {
            // The pty holds its slave open, so this serves until the process ends.
            serve_connection(pty, balance, config).await?;
            Ok(())
        });
    }
    if let Some(path) = &args.serial {
        let settings = SerialSettings { path: path.clone(), baud_rate: args.baud };
        let link = open_serial(&settings).await?;
        writeln!(out, "serial {path}")?;
        let balance = balance.clone();
        let path = path.clone();
        endpoints.spawn(async move {
            serve_connection(link, balance, config).await?;
            anyhow::bail!("serial line {path} closed")
        });
    }
    if let Some(address) = args.feed {
        tokio::spawn(follow_feed(address, balance.clone(), Duration::from_millis(200)));
    }
    writeln!(out, "ready")?;
    out.flush()?;

    // The first endpoint to end ends the simulator.
    if let Some(first) = endpoints.join_next().await {
        first.context("an endpoint task failed")??;
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn args(line: &[&str]) -> Result<Args, clap::Error> {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("sim-balance").chain(line.iter().copied()))
            .map(|c| c.args)
    }

    #[test]
    fn the_model_names_pick_the_simulators_balances() {
        let kitchen = backend(&args(&["--tcp", "x", "--model", "kitchen-0.1g"]).unwrap());
        assert_eq!(kitchen.identity().resolution_g, 0.1);
        assert_eq!(kitchen.identity().model, "QD-SIM kitchen-0.1g");
        let lab = backend(&args(&["--tcp", "x"]).unwrap());
        assert_eq!(lab.identity().resolution_g, 0.01);
        assert_eq!(lab.identity().capacity_g, 2200.0);
        let lag = backend(&args(&["--tcp", "x", "--lag", "--resolution-g", "0.1"]).unwrap());
        assert_eq!(lag.identity().model, "QD-SIM220 Simulated");
        assert_eq!(lag.identity().resolution_g, 0.1);
        let error = args(&["--tcp", "x", "--model", "lab-1kg"]).unwrap_err().to_string();
        assert!(error.contains("kitchen-0.1g"), "{error}");
        assert!(args(&["--tcp", "x", "--resolution-g", "0.1"]).is_err(), "needs --lag");
    }
}
