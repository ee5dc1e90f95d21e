//! `quama-dose sim-xarm`: a simulated xArm controller speaking the vendor protocol on TCP
//! and on the Unix sockets the vendor SDK looks for, until Ctrl-C, SIGTERM or (with
//! `--exit-on-stdin-eof`) the end of standard input.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use quama_drivers::xarm::{
    ControllerConfig, FollowerConfig, KinematicFollower, ReportKind, ServerConfig, SimController,
    SimXArmServer,
};
use quama_drivers::Pose;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TCP address of the command channel.
    #[arg(long, default_value = "127.0.0.1:18502")]
    tcp: SocketAddr,
    /// TCP address of the rich report stream (the SDK's default, 30002 on hardware).
    #[arg(long, default_value = "127.0.0.1:18512")]
    rich_tcp: SocketAddr,
    /// TCP address of the normal report stream (30001 on hardware).
    #[arg(long, default_value = "127.0.0.1:18511")]
    normal_tcp: SocketAddr,
    /// TCP address of the real-time report stream (30003 on hardware).
    #[arg(long, default_value = "127.0.0.1:18513")]
    real_tcp: SocketAddr,
    /// Listen on no TCP address at all.
    #[arg(long)]
    no_tcp: bool,
    /// Directory of the Unix sockets `xarmcontroller_uds_<port>` (the SDK looks in /tmp).
    #[arg(long, default_value = "/tmp")]
    uds_dir: PathBuf,
    /// Listen on no Unix socket.
    #[arg(long)]
    no_uds: bool,
    /// Start pose: x,y,z (mm), roll,pitch,yaw (deg).
    #[arg(long, default_value = "300,0,300,180,0,0", value_parser = parse_pose)]
    start_pose: Pose,
    /// Exit when standard input closes (lets a parent process stop the server by dying).
    #[arg(long)]
    exit_on_stdin_eof: bool,
}

fn parse_pose(s: &str) -> Result<Pose, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| format!("{p:?} is not a number")))
        .collect::<Result<_, _>>()?;
    let arr: [f64; 6] =
        v.try_into().map_err(|_| "expected six numbers: x,y,z,roll,pitch,yaw".to_string())?;
    Ok(Pose::from_array(arr))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(serve(args))
}

async fn serve(args: Args) -> anyhow::Result<ExitCode> {
    let mut config = ServerConfig::default();
    if !args.no_tcp {
        config.command_tcp = Some(args.tcp);
        config.report_tcp = vec![
            (ReportKind::Rich, args.rich_tcp),
            (ReportKind::Normal, args.normal_tcp),
            (ReportKind::Real, args.real_tcp),
        ];
    }
    if !args.no_uds {
        config.uds_dir = Some(args.uds_dir.clone());
    }
    let controller_config = ControllerConfig { start_pose: args.start_pose, ..Default::default() };
    let backend = KinematicFollower::new(args.start_pose, FollowerConfig::default());
    let controller = SimController::new(controller_config, Box::new(backend));
    let server = SimXArmServer::start(config, controller)
        .await
        .context("starting the simulated xArm controller")?;
    announce(&server)?;
    wait_for_exit(args.exit_on_stdin_eof).await?;
    server.shutdown();
    Ok(ExitCode::SUCCESS)
}

fn announce(server: &SimXArmServer) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if let Some(addr) = server.command_tcp_addr() {
        writeln!(out, "sim-xarm: command tcp {addr}")?;
    }
    for kind in ReportKind::ALL {
        if let Some(addr) = server.report_tcp_addr(kind) {
            writeln!(out, "sim-xarm: {} report tcp {addr}", kind.name())?;
        }
    }
    for path in server.uds_paths() {
        writeln!(out, "sim-xarm: unix {}", path.display())?;
    }
    writeln!(out, "sim-xarm: ready")?;
    out.flush()?;
    Ok(())
}

async fn wait_for_exit(on_stdin_eof: bool) -> anyhow::Result<()> {
    use tokio::io::AsyncReadExt;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let stdin_closed = async {
        if !on_stdin_eof {
            return std::future::pending::<()>().await;
        }
        let mut stdin = tokio::io::stdin();
        let mut buf = [0u8; 256];
        while matches!(stdin.read(&mut buf).await, Ok(n) if n > 0) {}
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = stdin_closed => {}
    }
    Ok(())
}
