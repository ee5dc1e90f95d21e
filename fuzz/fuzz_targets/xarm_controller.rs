//! A byte stream of requests into the simulated xArm controller: every decodable request
//! gets an answer and the arm's pose stays finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_hardware::xarm::frame::decode_request;
use quama_hardware::xarm::{ControllerConfig, FollowerConfig, KinematicFollower, SimController};

fuzz_target!(|data: &[u8]| {
    let config = ControllerConfig::default();
    let backend = KinematicFollower::new(config.start_pose, FollowerConfig::default());
    let mut controller = SimController::new(config, Box::new(backend));
    let mut rest = data;
    let mut t_s = 0.0;
    while let Ok(Some((req, used))) = decode_request(rest) {
        rest = &rest[used..];
        t_s += 0.05;
        let reply = controller.handle(1, &req, t_s);
        assert_eq!(reply.is_none(), req.is_heartbeat());
        assert!(controller.pose().to_array().iter().all(|v| v.is_finite()));
    }
});
