//! Random and mutated bytes into every xArm decoder and into the simulated controller: they
//! must return `Ok` or a typed error, never panic, and never claim more bytes than given.
//! (The `fuzz/` crate runs the same decoders under libFuzzer for longer campaigns.)

use quama_hardware::xarm::frame::{decode_inbound, decode_request, Request};
use quama_hardware::xarm::params::{MoveLine, ServoCartesian, VersionInfo, WirePose};
use quama_hardware::xarm::report::{Report, ReportDecoder, ReportKind};
use quama_hardware::xarm::{ControllerConfig, FollowerConfig, KinematicFollower, SimController};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CASES: usize = 20_000;

fn random_bytes(rng: &mut ChaCha8Rng, max: usize) -> Vec<u8> {
    let n = rng.gen_range(0..=max);
    (0..n).map(|_| rng.gen()).collect()
}

/// A valid frame with a few bytes flipped, truncated or extended: closer to what a
/// corrupted stream looks like than uniform noise.
fn mutate(rng: &mut ChaCha8Rng, mut bytes: Vec<u8>) -> Vec<u8> {
    for _ in 0..rng.gen_range(0..4) {
        if bytes.is_empty() {
            break;
        }
        let i = rng.gen_range(0..bytes.len());
        bytes[i] = rng.gen();
    }
    match rng.gen_range(0..3) {
        0 => bytes.truncate(rng.gen_range(0..=bytes.len())),
        1 => bytes.extend(random_bytes(rng, 16)),
        _ => {}
    }
    bytes
}

fn valid_samples() -> Vec<Vec<u8>> {
    let ml = MoveLine::to(WirePose([300.0, 0.0, 200.0, 3.0, 0.0, 0.0]), 100.0, 2000.0);
    vec![
        Request { tid: 3, pid: 2, reg: 21, params: ml.encode() }.encode(),
        Request { tid: 4, pid: 3, reg: 11, params: vec![8, 1] }.encode(),
        vec![0, 0, 0, 1, 0, 2, 0, 0],
        vec![0, 9, 0, 3, 0, 15, 0xFF, 0, 2, 21, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 9],
        vec![0, 5, 0, 2, 0, 3, 13, 0, 2],
    ]
}

#[test]
fn command_frame_decoders_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let samples = valid_samples();
    for i in 0..CASES {
        let bytes = if i % 2 == 0 {
            random_bytes(&mut rng, 64)
        } else {
            mutate(&mut rng, samples[i % samples.len()].clone())
        };
        if let Ok(Some((_, used))) = decode_request(&bytes) {
            assert!(used <= bytes.len() && used >= 7);
        }
        if let Ok(Some((_, used))) = decode_inbound(&bytes) {
            assert!(used <= bytes.len() && used >= 8);
        }
        let _ = MoveLine::decode(&bytes);
        let _ = ServoCartesian::decode(&bytes);
        let _ = VersionInfo::decode(&bytes);
    }
}

#[test]
fn report_decoder_never_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xfeed);
    for i in 0..CASES / 4 {
        let kind = ReportKind::ALL[i % 3];
        let bytes = if i % 2 == 0 {
            let mut b = random_bytes(&mut rng, 700);
            // Give many cases a plausible length field so that the parser is reached.
            if b.len() >= 4 && rng.gen_bool(0.5) {
                b[..4].copy_from_slice(&(kind.packet_len() as u32).to_be_bytes());
            }
            b
        } else {
            mutate(&mut rng, Report::default().encode(kind))
        };
        let mut dec = ReportDecoder::new(kind);
        if let Ok(Some((_, used))) = dec.decode(&bytes) {
            assert!(used <= bytes.len());
        }
    }
}

#[test]
fn simulated_controller_answers_any_request() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xc0de);
    let config = ControllerConfig::default();
    let backend = KinematicFollower::new(config.start_pose, FollowerConfig::default());
    let mut controller = SimController::new(config, Box::new(backend));
    let regs = [1u8, 2, 11, 12, 13, 14, 15, 16, 17, 19, 21, 25, 30, 41, 42, 91, 254, 77];
    for i in 0..CASES / 4 {
        let reg = regs[rng.gen_range(0..regs.len())];
        // Mostly well-sized parameters with random contents, some of any size.
        let params = match (reg, i % 3) {
            (11 | 19, 0) => vec![rng.gen_range(0..10), rng.gen_range(0..3)],
            (12 | 254, 0) => vec![rng.gen_range(0..8)],
            (21, 0) => (0..43).map(|_| rng.gen()).collect(),
            (30, 0) => (0..36).map(|_| rng.gen()).collect(),
            _ => random_bytes(&mut rng, 50),
        };
        let req = Request { tid: i as u16, pid: 2, reg, params };
        let reply = controller.handle(1, &req, i as f64 * 0.01).expect("a reply");
        assert_eq!((reply.tid, reply.reg), (req.tid, reg));
        let pose = controller.pose().to_array();
        assert!(pose.iter().all(|v| v.is_finite()), "{pose:?}");
    }
}
