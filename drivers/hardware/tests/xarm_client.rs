//! The xArm client and driver against the simulated controller server, in process, over
//! TCP and Unix sockets.

use std::time::Duration;

use quama_hardware::xarm::codes::{feedback, mode, set_state, ArmState};
use quama_hardware::xarm::frame::FeedbackKind;
use quama_hardware::xarm::params::{MoveLine, ServoCartesian, WirePose};
use quama_hardware::xarm::{
    ClientConfig, CommandStyle, ControllerConfig, FollowerConfig, KinematicFollower, ReportKind,
    ReportReader, ServerConfig, SimController, SimXArmServer, XArm, XArmAddress, XArmClient,
    XArmConfig, XArmError,
};
use quama_station::{Arm, ArmError, Pose};
use tokio::net::TcpStream;

const START: Pose = Pose::new(300.0, 0.0, 300.0, 180.0, 0.0, 0.0);

fn controller() -> SimController {
    let config = ControllerConfig { start_pose: START, ..ControllerConfig::default() };
    SimController::new(config, Box::new(KinematicFollower::new(START, FollowerConfig::default())))
}

async fn tcp_server() -> SimXArmServer {
    let local = "127.0.0.1:0".parse().unwrap();
    let config = ServerConfig {
        command_tcp: Some(local),
        report_tcp: ReportKind::ALL.iter().map(|k| (*k, local)).collect(),
        ..ServerConfig::default()
    };
    SimXArmServer::start(config, controller()).await.unwrap()
}

async fn tcp_client(server: &SimXArmServer) -> XArmClient<TcpStream> {
    let stream = TcpStream::connect(server.command_tcp_addr().unwrap()).await.unwrap();
    XArmClient::new(stream, ClientConfig::default())
}

fn wire(x: f32, y: f32, z: f32) -> WirePose {
    WirePose([x, y, z, std::f32::consts::PI, 0.0, 0.0])
}

fn close(a: &Pose, b: &Pose) -> bool {
    let (lin, _) = a.distance(b);
    let ang = (0..3)
        .map(|i| {
            let d = a.to_array()[3 + i] - b.to_array()[3 + i];
            ((d + 180.0).rem_euclid(360.0) - 180.0).abs()
        })
        .fold(0.0, f64::max);
    lin < 0.01 && ang < 0.01
}

#[tokio::test]
async fn client_enables_moves_and_reads_back_the_pose() {
    let server = tcp_server().await;
    let mut arm = tcp_client(&server).await;
    let version = arm.version().await.unwrap();
    assert_eq!((version.axis, version.firmware), (6, (2, 5, 0)));
    assert_eq!(arm.state().await.unwrap(), ArmState::Stopped);
    arm.motion_enable(true).await.unwrap();
    arm.set_mode(mode::POSITION).await.unwrap();
    arm.set_state(set_state::START).await.unwrap();
    assert_eq!(arm.state().await.unwrap(), ArmState::Ready);
    arm.set_feedback_type(feedback::MOTION_FINISH).await.unwrap();

    let tid = arm.move_line(&MoveLine::to(wire(350.0, 40.0, 250.0), 300.0, 3000.0)).await.unwrap();
    assert_eq!(arm.cmd_count().await.unwrap(), 1);
    arm.wait_until_ready(Duration::from_secs(5)).await.unwrap();
    let pose = arm.tcp_pose().await.unwrap().to_pose();
    assert!(close(&pose, &Pose::new(350.0, 40.0, 250.0, 180.0, 0.0, 0.0)), "{pose:?}");
    assert_eq!(arm.error_warning().await.unwrap(), (0, 0));
    // The finish push names the move's tid; it may arrive with any later reply.
    arm.state().await.unwrap();
    let pushes = arm.take_feedback();
    assert!(
        pushes.iter().any(|p| p.tid == tid && p.kind == FeedbackKind::Finished && p.code == 0),
        "{pushes:?}"
    );
}

#[tokio::test]
async fn errors_and_warnings_come_back_typed_with_meaning() {
    let server = tcp_server().await;
    let mut arm = tcp_client(&server).await;
    arm.motion_enable(true).await.unwrap();
    arm.set_mode(mode::POSITION).await.unwrap();
    arm.set_state(set_state::START).await.unwrap();

    // Outside the safety boundary: error 35.
    let err = arm.move_line(&MoveLine::to(wire(5000.0, 0.0, 300.0), 100.0, 2000.0)).await;
    let Err(XArmError::Controller { code: 35, meaning }) = err else { panic!("{err:?}") };
    assert!(meaning.contains("boundary"));
    let arm_err = ArmError::from(XArmError::controller(35));
    assert!(matches!(arm_err, ArmError::Controller { code: 35, .. }), "{arm_err}");
    // Starting with the error present fails with the error, cleaning it lets it start.
    let err = arm.set_state(set_state::START).await.unwrap_err();
    assert!(matches!(err, XArmError::Controller { code: 35, .. }), "{err}");
    arm.clean_error().await.unwrap();
    arm.set_state(set_state::START).await.unwrap();

    // Servo Cartesian in position mode is refused; it leaves warning 12.
    let sc = ServoCartesian {
        pose: wire(300.0, 0.0, 300.0),
        speed_mm_s: 100.0,
        acc_mm_s2: 1000.0,
        tool_frame: false,
    };
    let err = arm.servo_cartesian(&sc).await.unwrap_err();
    assert!(matches!(err, XArmError::Rejected { reg: 30, .. }), "{err}");
    let err = arm.check().await.unwrap_err();
    assert_eq!(err.to_string(), "xArm controller warning 12: bad command parameter");
    // A command with the warning still present is refused with that warning.
    let err = arm.set_mode(mode::POSITION).await.unwrap_err();
    assert!(matches!(err, XArmError::Warning { code: 12, .. }), "{err}");
    arm.clean_warning().await.unwrap();
    arm.check().await.unwrap();

    // Client-side refusal of NaN.
    let mut bad = wire(1.0, 2.0, 3.0);
    bad.0[1] = f32::NAN;
    let err = arm.move_line(&MoveLine::to(bad, 100.0, 2000.0)).await.unwrap_err();
    assert!(matches!(err, XArmError::InvalidArgument(_)), "{err}");
}

#[tokio::test]
async fn stop_leaves_moves_not_ready_until_started() {
    let server = tcp_server().await;
    let mut arm = tcp_client(&server).await;
    arm.motion_enable(true).await.unwrap();
    arm.set_mode(mode::POSITION).await.unwrap();
    arm.set_state(set_state::START).await.unwrap();
    arm.move_line(&MoveLine::to(wire(500.0, 0.0, 300.0), 50.0, 500.0)).await.unwrap();
    arm.emergency_stop().await.unwrap();
    assert_eq!(arm.state().await.unwrap(), ArmState::Stopped);
    let err = arm.move_line(&MoveLine::to(wire(310.0, 0.0, 300.0), 50.0, 500.0)).await;
    assert!(matches!(err, Err(XArmError::NotReady { .. })), "{err:?}");
    arm.set_state(set_state::START).await.unwrap();
    arm.move_line(&MoveLine::to(wire(310.0, 0.0, 300.0), 50.0, 500.0)).await.unwrap();
}

#[tokio::test]
async fn report_streams_carry_state_and_pose() {
    let server = tcp_server().await;
    server.with_controller(|c| {
        let req =
            quama_hardware::xarm::frame::Request { tid: 1, pid: 2, reg: 11, params: vec![8, 1] };
        c.handle(99, &req, c.now_s());
    });
    for kind in ReportKind::ALL {
        let stream = TcpStream::connect(server.report_tcp_addr(kind).unwrap()).await.unwrap();
        let mut reports = ReportReader::new(stream, kind, Duration::from_secs(2));
        for _ in 0..2 {
            let r = reports.next().await.unwrap();
            assert_eq!((r.state, r.mode), (4, 0), "{kind:?}");
            assert!(close(&r.tcp_pose.to_pose(), &START), "{kind:?} {:?}", r.tcp_pose);
            if kind != ReportKind::Real {
                assert_eq!(r.enable_bits, 0x3F, "{kind:?}");
            }
            assert_eq!(r.rich.is_some(), kind == ReportKind::Rich);
        }
    }
}

#[tokio::test]
async fn pose_watch_follows_the_arm() {
    let server = tcp_server().await;
    let mut watch = server.pose_watch();
    let mut arm = tcp_client(&server).await;
    arm.motion_enable(true).await.unwrap();
    arm.set_mode(mode::POSITION).await.unwrap();
    arm.set_state(set_state::START).await.unwrap();
    arm.move_line(&MoveLine::to(wire(320.0, 0.0, 300.0), 500.0, 5000.0)).await.unwrap();
    let sample = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            watch.changed().await.unwrap();
            let s = *watch.borrow();
            if s.state == 2 && (s.pose.x_mm - 320.0).abs() < 1e-6 {
                return s;
            }
        }
    })
    .await
    .expect("the watch reaches the target");
    assert!(sample.t_s > 0.0);
}

async fn uds_server(dir: &std::path::Path) -> SimXArmServer {
    let config = ServerConfig { uds_dir: Some(dir.to_path_buf()), ..ServerConfig::default() };
    SimXArmServer::start(config, controller()).await.unwrap()
}

async fn wait_for(arm: &mut XArm, target: &Pose) -> Pose {
    for _ in 0..200 {
        let pose = arm.pose().await.unwrap();
        if close(&pose, target) {
            return pose;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("the arm did not reach {target:?}");
}

#[tokio::test]
async fn xarm_driver_over_a_unix_socket_follows_and_restarts_after_stop() {
    let dir = tempfile::tempdir().unwrap();
    let server = uds_server(dir.path()).await;
    assert!(server.uds_paths().iter().any(|p| p.ends_with("xarmcontroller_uds_502")));
    let address = XArmAddress::Unix(dir.path().join("xarmcontroller_uds_502"));
    let mut config = XArmConfig::new(address);
    config.speed_mm_s = 400.0;
    config.acc_mm_s2 = 5000.0;
    let mut arm = XArm::connect(config).await.unwrap();
    assert!(close(&arm.pose().await.unwrap(), &START));

    // Stream a moving target at the control rate; the last one is where it ends.
    for i in 1..=10 {
        let target = Pose::new(300.0 + f64::from(i), 0.0, 300.0, 180.0 - f64::from(i), 0.0, 0.0);
        arm.command_pose(target).await.unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let end = Pose::new(310.0, 0.0, 300.0, 170.0, 0.0, 0.0);
    wait_for(&mut arm, &end).await;

    arm.stop().await.unwrap();
    assert_eq!(server.with_controller(|c| c.state()), 4);
    let next = Pose::new(305.0, 5.0, 300.0, 175.0, 0.0, 0.0);
    arm.command_pose(next).await.unwrap();
    wait_for(&mut arm, &next).await;
}

#[tokio::test]
async fn servo_style_limits_each_step() {
    let server = tcp_server().await;
    let address = XArmAddress::Tcp(server.command_tcp_addr().unwrap().to_string());
    let mut config = XArmConfig::new(address);
    config.style = CommandStyle::Servo;
    config.max_step_mm = 10.0;
    let mut arm = XArm::connect(config).await.unwrap();
    let far = Pose::new(400.0, 0.0, 300.0, 180.0, 0.0, 0.0);
    arm.command_pose(far).await.unwrap();
    // One command moves one step only, however far the target.
    wait_for(&mut arm, &Pose::new(310.0, 0.0, 300.0, 180.0, 0.0, 0.0)).await;
    for _ in 0..9 {
        arm.command_pose(far).await.unwrap();
    }
    wait_for(&mut arm, &far).await;
    let err = arm.command_pose(Pose::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0)).await.unwrap_err();
    assert!(matches!(err, ArmError::Workspace(_)), "{err}");
}

#[tokio::test]
async fn connecting_to_nothing_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let address = XArmAddress::Unix(dir.path().join("absent"));
    let err = XArm::connect(XArmConfig::new(address)).await.err().expect("no controller there");
    assert!(matches!(err, XArmError::Io { .. }), "{err}");
    assert!(err.to_string().contains("absent"), "{err}");
}

#[tokio::test]
async fn a_second_server_refuses_a_live_socket() {
    let dir = tempfile::tempdir().unwrap();
    let _first = uds_server(dir.path()).await;
    let config =
        ServerConfig { uds_dir: Some(dir.path().to_path_buf()), ..ServerConfig::default() };
    let err = SimXArmServer::start(config, controller()).await.err().expect("refused");
    assert_eq!(err.kind(), std::io::ErrorKind::AddrInUse, "{err}");
}

#[tokio::test]
async fn a_stale_socket_file_is_replaced_and_removed_on_shutdown() {
    let dir = tempfile::tempdir().unwrap();
    let stale = dir.path().join("xarmcontroller_uds_502");
    // A socket nobody listens on any more, as a killed server leaves it.
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    assert!(stale.exists());
    let server = uds_server(dir.path()).await;
    let paths = server.uds_paths().to_vec();
    assert_eq!(paths.len(), 4);
    server.shutdown();
    assert!(paths.iter().all(|p| !p.exists()), "{paths:?}");
}

#[tokio::test]
async fn a_plain_file_in_the_way_is_not_removed() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("xarmcontroller_uds_502");
    std::fs::write(&file, b"not a socket").unwrap();
    let err = uds_server_result(dir.path()).await.err().expect("refused");
    assert!(err.to_string().contains("not a socket"), "{err}");
    assert_eq!(std::fs::read(&file).unwrap(), b"not a socket");
}

async fn uds_server_result(dir: &std::path::Path) -> std::io::Result<SimXArmServer> {
    let config = ServerConfig { uds_dir: Some(dir.to_path_buf()), ..ServerConfig::default() };
    SimXArmServer::start(config, controller()).await
}
