//! `quama-dose sim-xarm`: a simulated xArm controller speaking the vendor protocol on TCP
//! and on the Unix sockets the vendor SDK looks for, until Ctrl-C, SIGTERM or (with
//! `--exit-on-stdin-eof`) the end of standard input.
//!
//! Two backends: a plain kinematic follower (the default), or with `--world` (implied by
//! `--station`, `--slot`, `--container`, `--feed-listen`) the pouring simulator's whole
//! world: the vessel of the built-in station or of `--station FILE`, and a container in the
//! gripper (`--slot A` from the station file, or `--container A --material water --fill-g
//! 250`). `--feed-listen` then publishes the pan load as `<time_s> <pan_load_g>` lines, which
//! `sim-balance --feed` weighs.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use quama_engine::run::sim_station;
use quama_engine::{ProfileLibrary, StationFile};
use quama_hardware::xarm::{
    Boundary, ControllerConfig, FollowerConfig, KinematicFollower, ReportKind, ServerConfig,
    SimController, SimXArmServer, WorldArm,
};
use quama_sim::{SimStation, SourceContainer};
use quama_station::Pose;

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
    /// Drive the pouring simulator's world (arm, held container, stream, vessel) instead of
    /// the plain follower; the arm starts upright above the vessel (--start-pose ignored).
    #[arg(long)]
    world: bool,
    /// Take the world's vessel (and with --slot its source container) from this station
    /// file; the built-in simulated station otherwise.
    #[arg(long, value_name = "FILE")]
    station: Option<PathBuf>,
    /// Put this slot's container, with the contents the station file gives it, in the
    /// gripper.
    #[arg(long, value_name = "SLOT", conflicts_with = "container")]
    slot: Option<String>,
    /// Put this container profile in the gripper (with --material and --fill-g).
    #[arg(long, value_name = "ID", requires_all = ["material", "fill_g"])]
    container: Option<String>,
    /// Material profile in the --container.
    #[arg(long, value_name = "ID", requires = "container")]
    material: Option<String>,
    /// Mass of material in the --container, grams.
    #[arg(long, requires = "container", value_parser = super::numbers::grams)]
    fill_g: Option<f64>,
    /// A directory of extra material and container profiles.
    #[arg(long, value_name = "DIR")]
    profiles: Option<PathBuf>,
    /// Seed of the world.
    #[arg(long, default_value_t = 0, value_parser = super::numbers::seed)]
    seed: u64,
    /// Publish the pan load, `<time_s> <pan_load_g> <tilt_deg> <target_tilt_deg>` lines at
    /// about 100 Hz, to every client of this TCP address (port 0 picks a free one).
    #[arg(long, value_name = "ADDR")]
    feed_listen: Option<SocketAddr>,
    /// Inject a fault (world mode): FAULT[=VALUE]@WHEN, e.g. error=31@pour, stall@righting,
    /// disconnect=2@5g, pose=40@3s, drop@pour, garbage@pour, silence@pour (repeatable).
    /// WHEN: seconds after the first tilt (3s), grams landed (5g), pour, righting, settle.
    #[arg(long, value_name = "FAULT@WHEN", value_parser = parse_arm_fault, requires = "feed_listen")]
    inject: Vec<quama_sim::FaultSpec>,
}

/// An arm or wire fault (a balance fault belongs to `sim-balance --inject`).
fn parse_arm_fault(s: &str) -> Result<quama_sim::FaultSpec, String> {
    let spec = s.parse::<quama_sim::FaultSpec>().map_err(|e| e.to_string())?;
    if spec.kind.is_balance() {
        return Err(format!("'{s}' is a balance fault: give it to `sim-balance --inject`"));
    }
    Ok(spec)
}

impl Args {
    fn wants_world(&self) -> bool {
        self.world
            || self.station.is_some()
            || self.slot.is_some()
            || self.container.is_some()
            || self.feed_listen.is_some()
    }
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
    let mut stall_flag = None;
    let (controller, world) = if args.wants_world() {
        let station = world(&args)?;
        let arm = station.config().arm;
        let controller_config = ControllerConfig {
            start_pose: station.config().home_pose,
            // The world's arm refuses what lies outside its workspace; the controller says so
            // first, with the error code a real controller gives.
            boundary: Boundary { min_mm: arm.workspace_min_mm, max_mm: arm.workspace_max_mm },
            ..Default::default()
        };
        let backend = WorldArm::new(station.clone());
        stall_flag = Some(backend.stall_flag());
        (SimController::new(controller_config, Box::new(backend)), Some(station))
    } else {
        let controller_config =
            ControllerConfig { start_pose: args.start_pose, ..Default::default() };
        let backend = KinematicFollower::new(args.start_pose, FollowerConfig::default());
        (SimController::new(controller_config, Box::new(backend)), None)
    };
    let server = SimXArmServer::start(config, controller)
        .await
        .context("starting the simulated xArm controller")?;
    let server = std::sync::Arc::new(server);
    if let (Some(station), Some(stall)) = (&world, &stall_flag) {
        if !args.inject.is_empty() {
            tokio::spawn(inject_faults(
                args.inject.clone(),
                station.clone(),
                server.clone(),
                stall.clone(),
            ));
        }
    }
    let feed = match (&args.feed_listen, world) {
        (Some(address), Some(station)) => {
            let listener = tokio::net::TcpListener::bind(address)
                .await
                .with_context(|| format!("binding the pan-load feed on {address}"))?;
            let bound = listener.local_addr()?;
            tokio::spawn(publish_pan_load(listener, station));
            Some(bound)
        }
        _ => None,
    };
    announce(&server, feed)?;
    wait_for_exit(args.exit_on_stdin_eof).await?;
    match std::sync::Arc::try_unwrap(server) {
        Ok(server) => server.shutdown(),
        // The fault task still holds it: dropping the last handle stops it the same way.
        Err(shared) => drop(shared),
    }
    Ok(ExitCode::SUCCESS)
}

/// Watches the world for each fault's trigger and plays the fault on the controller or the
/// command channel: an error code until cleaned, a stall or a disconnection for its
/// duration, a reported roll error for a second, a wire fault from then on.
async fn inject_faults(
    specs: Vec<quama_sim::FaultSpec>,
    station: SimStation,
    server: std::sync::Arc<SimXArmServer>,
    stall: std::sync::Arc<std::sync::atomic::AtomicBool>,
) {
    use quama_sim::{FaultKind, Injector, WorldView};
    use std::sync::atomic::Ordering;
    let mut injectors: Vec<Injector> = specs.into_iter().map(Injector::new).collect();
    let mut fired = vec![false; injectors.len()];
    let mut ticks = tokio::time::interval(std::time::Duration::from_millis(10));
    loop {
        ticks.tick().await;
        let truth = station.truth();
        let view = WorldView {
            time_s: truth.time_s,
            tilt_deg: truth.tilt_deg,
            target_tilt_deg: station.with_world(|w| w.arm().target().tilt_deg()),
            landed_g: truth.landed_g,
        };
        let mut wire = None;
        let (mut stalled, mut offset_deg) = (false, 0.0);
        for (injector, fired) in injectors.iter_mut().zip(fired.iter_mut()) {
            if injector.update(&view).is_none() {
                continue;
            }
            let first = !*fired;
            *fired = true;
            if first {
                eprintln!(
                    "sim-xarm: injected fault {} strikes at {:.2} s",
                    injector.spec, view.time_s
                );
            }
            let active = injector.active_at(view.time_s);
            let since_s = injector.fired_at_s().map_or(0.0, |t| view.time_s - t);
            match injector.spec.kind {
                FaultKind::ArmError { code } if first => {
                    server.with_controller(|c| c.inject_error(code));
                }
                FaultKind::Stall { .. } if active => stalled = true,
                FaultKind::Slow { fraction } if first => {
                    station.with_world(|w| w.arm_mut().slow_to(fraction));
                }
                FaultKind::PoseError { roll_offset_deg } if active => offset_deg += roll_offset_deg,
                kind @ FaultKind::Disconnect { .. } if active => wire = Some(kind),
                // A drop closes the connections it finds; the client may connect again.
                FaultKind::Drop if since_s < 0.2 => wire = Some(FaultKind::Drop),
                kind @ (FaultKind::Garbage | FaultKind::Silence) => wire = Some(kind),
                _ => {}
            }
        }
        if stalled && !stall.load(Ordering::SeqCst) {
            station.with_world(|w| w.arm_mut().stop());
        }
        stall.store(stalled, Ordering::SeqCst);
        server.with_controller(|c| c.set_reported_roll_offset_deg(offset_deg));
        server.set_wire_fault(wire);
    }
}

/// The simulated world of the options, with its container in the gripper.
fn world(args: &Args) -> anyhow::Result<SimStation> {
    let mut library = ProfileLibrary::builtin().map_err(|d| anyhow!("{d:?}"))?;
    if let Some(dir) = &args.profiles {
        library = library.with_dir(dir).map_err(|d| anyhow!("{}: {d:?}", dir.display()))?;
    }
    let (station_file, library) = match &args.station {
        Some(path) => StationFile::load_with_library(path, library).map_err(|d| {
            let lines: Vec<String> = d.iter().map(|x| x.render_human()).collect();
            anyhow!("{}:\n{}", path.display(), lines.join("\n"))
        })?,
        None => (StationFile::builtin_default().map_err(|d| anyhow!("{d:?}"))?, library),
    };
    let config = sim_station::world_config(&station_file, &library, args.seed)?;
    let station = SimStation::new(config).context("building the simulated world")?;
    let source = match (&args.slot, &args.container) {
        (Some(slot), _) => {
            Some(sim_station::slot_source(&station_file, &library, slot).with_context(|| {
                format!(
                    "station '{}' has no slot {slot} with a known container and contents",
                    station_file.station
                )
            })?)
        }
        (None, Some(container)) => {
            let profile = library
                .container(container)
                .with_context(|| format!("unknown container profile '{container}'"))?;
            let material = args.material.as_deref().unwrap_or_default();
            let material_profile = library
                .material(material)
                .with_context(|| format!("unknown material profile '{material}'"))?;
            Some(SourceContainer {
                geometry: sim_station::container_geometry(profile),
                material: sim_station::material_physics(material_profile),
                fill_g: args.fill_g.unwrap_or_default(),
            })
        }
        (None, None) => None,
    };
    if let Some(source) = source {
        station.hold(source).context("putting the container in the gripper")?;
    }
    Ok(station)
}

/// Period of the pan-load feed (about 100 Hz).
const FEED_PERIOD: std::time::Duration = std::time::Duration::from_millis(10);

/// Serves the pan-load feed: every client gets a line per period until it goes away.
async fn publish_pan_load(listener: tokio::net::TcpListener, station: SimStation) {
    loop {
        let Ok((stream, peer)) = listener.accept().await else { continue };
        let _ = stream.set_nodelay(true);
        let station = station.clone();
        tokio::spawn(async move {
            use tokio::io::AsyncWriteExt;
            let mut stream = stream;
            let mut ticks = tokio::time::interval(FEED_PERIOD);
            ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                ticks.tick().await;
                let truth = station.truth();
                let target_deg = station.with_world(|w| w.arm().target().tilt_deg());
                let line =
                    feed_line_with_arm(truth.time_s, truth.pan_load_g, truth.tilt_deg, target_deg);
                if stream.write_all(line.as_bytes()).await.is_err() {
                    tracing::debug!(%peer, "pan-load feed client left");
                    return;
                }
            }
        });
    }
}

/// One feed line, as `sim-balance --feed` parses it.
#[cfg(test)]
fn feed_line(time_s: f64, pan_load_g: f64) -> String {
    format!("{time_s:.4} {pan_load_g:.5}\n")
}

/// One feed line with the arm's tilt and commanded tilt (what fault triggers follow).
fn feed_line_with_arm(time_s: f64, pan_load_g: f64, tilt_deg: f64, target_deg: f64) -> String {
    format!("{time_s:.4} {pan_load_g:.5} {tilt_deg:.3} {target_deg:.3}\n")
}

fn announce(server: &SimXArmServer, feed: Option<SocketAddr>) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if let Some(addr) = feed {
        writeln!(out, "sim-xarm: feed tcp {addr}")?;
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use quama_hardware::mtsics::feed::parse_feed_line;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn args(line: &[&str]) -> Args {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("sim-xarm").chain(line.iter().copied()))
            .expect("valid options")
            .args
    }

    fn station_file() -> String {
        concat!(env!("CARGO_MANIFEST_DIR"), "/recipes/stations/sim-default.yaml").to_string()
    }

    #[test]
    fn the_world_holds_the_container_the_options_name() {
        let plain = args(&[]);
        assert!(!plain.wants_world());

        let station = world(&args(&["--container", "A", "--material", "water", "--fill-g", "250"]))
            .expect("a world");
        assert!((station.truth().source_g - 250.0).abs() < 1e-9, "{:?}", station.truth());
        assert_eq!(station.config().home_pose, Pose::new(400.0, 0.0, 180.0, 0.0, 0.0, 0.0));

        let file = station_file();
        let station = world(&args(&["--station", &file, "--slot", "b"])).expect("a world");
        // Slot B of the built-in station: 300 g of milk.
        assert!((station.truth().source_g - 300.0).abs() < 1e-9, "{:?}", station.truth());

        let empty = world(&args(&["--world"])).expect("a world");
        assert_eq!(empty.truth().source_g, 0.0);
    }

    #[test]
    fn unknown_slots_and_profiles_are_clear_errors() {
        let file = station_file();
        let error = world(&args(&["--station", &file, "--slot", "Q"])).unwrap_err();
        assert!(error.to_string().contains("no slot Q"), "{error:#}");
        let error = world(&args(&["--container", "A", "--material", "lava", "--fill-g", "10"]))
            .unwrap_err();
        assert!(error.to_string().contains("unknown material profile 'lava'"), "{error:#}");
        // Within the option's range (0 to 100 kg), beyond what container A holds.
        let error = world(&args(&["--container", "A", "--material", "water", "--fill-g", "5000"]))
            .unwrap_err();
        assert!(format!("{error:#}").contains("capacity"), "{error:#}");
        // Beyond the range the option itself refuses the number.
        use clap::Parser;
        let refused = Cli::try_parse_from(["sim-xarm", "--container", "A", "--fill-g", "1e6"]);
        assert!(refused.is_err_and(|e| e.to_string().contains("outside 0 to 100000 g")));
    }

    #[test]
    fn feed_lines_parse_as_sim_balance_reads_them() {
        assert_eq!(parse_feed_line(feed_line(12.345, 7.25).trim_end()), Ok((12.345, 7.25)));
        assert_eq!(parse_feed_line(feed_line(0.0, -0.001).trim_end()), Ok((0.0, -0.001)));
    }
}
