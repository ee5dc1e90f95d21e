//! The simulated xArm controller's logic: requests in, replies and feedback pushes out,
//! report packets on demand. No sockets and no clock: the server passes the time in.
//!
//! States follow what the SDK and the protocol notes expect: the controller boots stopped
//! (4); motion enable leaves the state as it is; set-state 0 makes it ready (2) once all
//! axes are enabled and no error is present; a move makes it moving (1) until the arm
//! arrives, then ready again; set-state 4 stops at once and moves answer "not ready" until
//! set-state 0. Mode 0 queues move-line targets (the command count is the queue length);
//! mode 1 streams servo Cartesian targets, each replacing the last; mode 7 replans each move
//! line from where the arm is. A target outside the configured boundary raises error 35;
//! malformed parameters raise warning 12 and unknown registers warning 13, as a real
//! controller would, so clients see the same status bits they would see on hardware.

use std::collections::VecDeque;

use nalgebra::UnitQuaternion;

use super::backend::{ArmBackend, MotionLimits};
use super::codes::{error_code, feedback, mode, reg, set_state, status, warning_code};
use super::frame::{FeedbackKind, FeedbackPush, Reply, Request};
use super::params::{put_f32s, MoveLine, ServoCartesian, VersionInfo, WirePose};
use super::report::{Report, RichInfo};
use quama_station::pose::Pose;

/// Longest step of the arm between checks for arrival.
const SLICE_S: f64 = 0.01;

/// A box the tool centre point must stay in (the controller's safety boundary), mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Boundary {
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
}

impl Boundary {
    pub fn contains(&self, pose: &Pose) -> bool {
        let p = [pose.x_mm, pose.y_mm, pose.z_mm];
        (0..3).all(|i| p[i] >= self.min_mm[i] && p[i] <= self.max_mm[i])
    }
}

/// What the simulated controller says it is and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub version: VersionInfo,
    pub start_pose: Pose,
    pub boundary: Boundary,
    /// Moves the controller queues in mode 0 before it warns "cache full".
    pub queue_capacity: usize,
    /// The SDK's clamps for Cartesian motion.
    pub max_speed_mm_s: f64,
    pub max_acc_mm_s2: f64,
    /// Used for go-home and for servo targets that give no speed.
    pub default_limits: MotionLimits,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            version: VersionInfo {
                axis: 6,
                arm_type: 3,
                robot_sn: "XS1305SIM0001".into(),
                box_sn: "XC1305SIM0001".into(),
                firmware: (2, 5, 0),
            },
            start_pose: Pose::new(300.0, 0.0, 300.0, 180.0, 0.0, 0.0),
            boundary: Boundary { min_mm: [-700.0, -700.0, -100.0], max_mm: [700.0, 700.0, 900.0] },
            queue_capacity: 256,
            max_speed_mm_s: 1000.0,
            max_acc_mm_s2: 50000.0,
            default_limits: MotionLimits { speed_mm_s: 100.0, acc_mm_s2: 2000.0 },
        }
    }
}

/// Who asked for a motion, so that its feedback goes back to the same connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Origin {
    conn: u64,
    tid: u16,
    pid: u16,
    reg: u8,
}

#[derive(Debug, Clone, Copy)]
struct Motion {
    target: Pose,
    limits: MotionLimits,
    origin: Origin,
}

/// A feedback push for one connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outgoing {
    pub conn: u64,
    pub push: FeedbackPush,
}

/// The simulated controller.
pub struct SimController {
    config: ControllerConfig,
    backend: Box<dyn ArmBackend>,
    state: u8,
    mode: u8,
    enable_bits: u8,
    error: u8,
    warning: u8,
    feedback_mask: u8,
    current: Option<Motion>,
    queue: VecDeque<Motion>,
    pushes: Vec<Outgoing>,
    now_s: f64,
    task_id: u16,
    counter: u32,
    /// An injected error in the reported roll (`sim-xarm --inject pose`), degrees.
    reported_roll_offset_deg: f64,
}

/// Why parameters were refused (becomes warning 12).
struct BadParams;

impl SimController {
    pub fn new(config: ControllerConfig, backend: Box<dyn ArmBackend>) -> Self {
        SimController {
            config,
            backend,
            state: 4,
            mode: mode::POSITION,
            enable_bits: 0,
            error: 0,
            warning: 0,
            feedback_mask: 0,
            current: None,
            queue: VecDeque::new(),
            pushes: Vec::new(),
            now_s: 0.0,
            task_id: 0,
            counter: 0,
            reported_roll_offset_deg: 0.0,
        }
    }

    fn all_axes(&self) -> u8 {
        let axis = self.config.version.axis.min(8);
        if axis >= 8 {
            0xFF
        } else {
            (1u8 << axis) - 1
        }
    }

    fn enabled(&self) -> bool {
        self.enable_bits & self.all_axes() == self.all_axes()
    }

    /// Ready to accept motion: enabled, no error, not stopped.
    fn ready(&self) -> bool {
        self.enabled() && self.error == 0 && self.state < 4
    }

    fn status_byte(&self) -> u8 {
        let mut s = 0;
        if self.error != 0 {
            s |= status::ERROR;
        }
        if self.warning != 0 {
            s |= status::WARNING;
        }
        if !self.ready() {
            s |= status::NOT_READY;
        }
        s
    }

    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    pub fn pose(&self) -> Pose {
        self.backend.pose()
    }

    /// The pose as reported on the wire (with an injected roll error, if any).
    fn reported_pose(&self) -> Pose {
        let mut pose = self.backend.pose();
        pose.roll_deg += self.reported_roll_offset_deg;
        pose
    }

    /// Injects a controller error, as a collision or a joint fault raises one: motion
    /// stops and the arm refuses to move until the error is cleaned.
    pub fn inject_error(&mut self, code: u8) {
        self.raise_error(code);
    }

    /// Injects an error of `offset_deg` into the reported roll (0 clears it).
    pub fn set_reported_roll_offset_deg(&mut self, offset_deg: f64) {
        self.reported_roll_offset_deg = if offset_deg.is_finite() { offset_deg } else { 0.0 };
    }

    pub fn state(&self) -> u8 {
        self.state
    }

    /// Advances the arm to `t_s` and finishes motions that have arrived.
    pub fn advance_to(&mut self, t_s: f64) {
        // In slices, so that a queued move starts soon after the one before arrives even
        // when the server is slow to call.
        while self.now_s < t_s {
            self.now_s = (self.now_s + SLICE_S).min(t_s);
            self.backend.advance_to(self.now_s);
            self.settle();
        }
        self.settle();
    }

    /// Updates the state and the motion queue to what the arm is doing now.
    fn settle(&mut self) {
        if self.state == 3 || self.state >= 4 {
            return;
        }
        if self.backend.is_moving() {
            self.state = 1;
            return;
        }
        if let Some(done) = self.current.take() {
            self.push(done.origin, FeedbackKind::Finished, 0);
        }
        if let Some(next) = self.queue.pop_front() {
            self.start(next);
        } else {
            self.state = 2;
        }
    }

    fn start(&mut self, motion: Motion) {
        self.backend.set_target(motion.target, motion.limits);
        self.push(motion.origin, FeedbackKind::Started, 0);
        self.current = Some(motion);
        self.state = 1;
    }

    fn push(&mut self, origin: Origin, kind: FeedbackKind, code: u8) {
        let wanted = match kind {
            FeedbackKind::Started => feedback::MOTION_START,
            FeedbackKind::Finished => feedback::MOTION_FINISH,
            FeedbackKind::Other(_) => return,
        };
        if self.feedback_mask & wanted == 0 {
            return;
        }
        self.task_id = self.task_id.wrapping_add(1);
        let push = FeedbackPush {
            tid: origin.tid,
            pid: origin.pid,
            status: self.status_byte(),
            kind,
            funcode: origin.reg,
            task_id: self.task_id,
            code,
            micros: (self.now_s * 1e6) as u64,
        };
        self.pushes.push(Outgoing { conn: origin.conn, push });
    }

    /// Feedback pushes produced since the last call.
    pub fn take_pushes(&mut self) -> Vec<Outgoing> {
        std::mem::take(&mut self.pushes)
    }

    /// Drops all motion: the current one and the queue, reporting them discarded.
    fn discard_motion(&mut self) {
        self.backend.stop();
        let dropped: Vec<Motion> =
            self.current.take().into_iter().chain(self.queue.drain(..)).collect();
        for m in dropped {
            self.push(m.origin, FeedbackKind::Finished, 2);
        }
    }

    fn raise_error(&mut self, code: u8) {
        self.error = code;
        self.discard_motion();
        self.state = 4;
    }

    /// Handles one request from connection `conn` at time `t_s`. `None` for a heartbeat.
    pub fn handle(&mut self, conn: u64, req: &Request, t_s: f64) -> Option<Reply> {
        self.advance_to(t_s);
        if req.is_heartbeat() {
            return None;
        }
        let origin = Origin { conn, tid: req.tid, pid: req.pid, reg: req.reg };
        let outcome = self.dispatch(origin, &req.params);
        tracing::trace!(
            conn,
            tid = req.tid,
            reg = req.reg,
            state = self.state,
            "simulated xArm request"
        );
        let (extra_status, data) = match outcome {
            Ok(data) => (0, data),
            Err(BadParams) => {
                self.warning = warning_code::BAD_PARAMETER;
                (status::INVALID, Vec::new())
            }
        };
        Some(Reply {
            tid: req.tid,
            pid: req.pid,
            reg: req.reg,
            status: self.status_byte() | extra_status,
            data,
        })
    }

    fn dispatch(&mut self, origin: Origin, p: &[u8]) -> Result<Vec<u8>, BadParams> {
        match origin.reg {
            reg::GET_VERSION => Ok(self.config.version.encode()),
            reg::GET_ROBOT_SN => {
                let v = &self.config.version;
                Ok(format!("{}\0{}\0", v.robot_sn, v.box_sn).into_bytes())
            }
            reg::MOTION_ENABLE => self.motion_enable(p).map(|_| Vec::new()),
            reg::SET_STATE => self.set_state(p).map(|_| Vec::new()),
            reg::GET_STATE => Ok(vec![self.state]),
            reg::GET_CMD_COUNT => Ok(self.cmd_count().to_be_bytes().to_vec()),
            reg::GET_ERROR_WARNING => Ok(vec![self.error, self.warning]),
            reg::CLEAN_ERROR => {
                self.error = 0;
                Ok(Vec::new())
            }
            reg::CLEAN_WARNING => {
                self.warning = 0;
                Ok(Vec::new())
            }
            reg::SET_MODE => self.set_mode(p).map(|_| Vec::new()),
            reg::MOVE_LINE => self.move_line(origin, p),
            reg::MOVE_HOME => self.go_home(origin).map(|_| Vec::new()),
            reg::SERVO_CARTESIAN => self.servo_cartesian(p).map(|_| Vec::new()),
            reg::GET_TCP_POSE => Ok(encode_pose(&self.reported_pose())),
            reg::GET_JOINT_ANGLES => Ok(vec![0; 28]),
            reg::GET_TCP_POSE_AA => Ok(encode_pose_aa(&self.reported_pose())),
            reg::SET_FEEDBACK_TYPE => {
                let [mask] = p else { return Err(BadParams) };
                self.feedback_mask = *mask;
                Ok(Vec::new())
            }
            other => {
                tracing::debug!(reg = other, "simulated xArm: unknown register");
                self.warning = warning_code::UNKNOWN_COMMAND;
                Ok(Vec::new())
            }
        }
    }

    fn cmd_count(&self) -> u16 {
        let n = self.queue.len() + usize::from(self.current.is_some());
        u16::try_from(n).unwrap_or(u16::MAX)
    }

    fn motion_enable(&mut self, p: &[u8]) -> Result<(), BadParams> {
        let [servo, on] = p else { return Err(BadParams) };
        let bits = match *servo {
            8 => self.all_axes(),
            id @ 1..=7 if id <= self.config.version.axis => 1 << (id - 1),
            _ => return Err(BadParams),
        };
        match on {
            1 => self.enable_bits |= bits,
            0 => {
                self.enable_bits &= !bits;
                self.discard_motion();
                self.state = 4;
            }
            _ => return Err(BadParams),
        }
        Ok(())
    }

    fn set_state(&mut self, p: &[u8]) -> Result<(), BadParams> {
        let [s] = p else { return Err(BadParams) };
        match *s {
            set_state::START => {
                if !self.enabled() || self.error != 0 {
                    return Ok(()); // stays as it is; the reply says "not ready"
                }
                if self.state == 3 {
                    if let Some(m) = self.current {
                        self.backend.set_target(m.target, m.limits);
                    }
                }
                self.state = if self.backend.is_moving() || self.current.is_some() { 1 } else { 2 };
                Ok(())
            }
            set_state::PAUSE => {
                if self.state < 4 {
                    self.backend.stop();
                    self.state = 3;
                }
                Ok(())
            }
            set_state::STOP | set_state::DECELERATE_STOP => {
                self.discard_motion();
                self.state = 4;
                Ok(())
            }
            _ => Err(BadParams),
        }
    }

    fn set_mode(&mut self, p: &[u8]) -> Result<(), BadParams> {
        let m = match p {
            [m] | [m, _] => *m,
            _ => return Err(BadParams),
        };
        if !matches!(m, mode::POSITION | mode::SERVO | mode::ONLINE_CARTESIAN) {
            return Err(BadParams);
        }
        if m != self.mode {
            self.discard_motion();
            self.mode = m;
        }
        Ok(())
    }

    /// The pose a new motion starts from: the last queued target, else where the arm is.
    fn reference_pose(&self) -> Pose {
        self.queue.back().or(self.current.as_ref()).map(|m| m.target).unwrap_or(self.backend.pose())
    }

    /// Resolves a wire target against `base`: +inf keeps an axis; NaN or -inf is refused.
    fn resolve(base: &Pose, wire: &WirePose) -> Result<Pose, BadParams> {
        let base_wire = WirePose::from_pose(base);
        let mut out = base_wire.0;
        for (o, v) in out.iter_mut().zip(wire.0) {
            if v == f32::INFINITY {
                continue;
            }
            if !v.is_finite() {
                return Err(BadParams);
            }
            *o = v;
        }
        let mut pose = WirePose(out).to_pose();
        // Keep unchanged axes exact rather than rounded through f32.
        let b = base.to_array();
        let mut a = pose.to_array();
        for i in 0..6 {
            if wire.0[i] == f32::INFINITY {
                a[i] = b[i];
            }
        }
        pose = Pose::from_array(a);
        Ok(pose)
    }

    fn limits(&self, speed: f32, acc: f32) -> Result<MotionLimits, BadParams> {
        if !(speed.is_finite() && acc.is_finite()) || speed <= 0.0 || acc <= 0.0 {
            return Err(BadParams);
        }
        Ok(MotionLimits {
            speed_mm_s: f64::from(speed).min(self.config.max_speed_mm_s),
            acc_mm_s2: f64::from(acc).min(self.config.max_acc_mm_s2),
        })
    }

    fn move_line(&mut self, origin: Origin, p: &[u8]) -> Result<Vec<u8>, BadParams> {
        let ml = MoveLine::decode(p).map_err(|_| BadParams)?;
        // The 10-float layout answers with 3 bytes (the check result is the last).
        let answer = if p.len() >= 43 { vec![0, 0, 0] } else { Vec::new() };
        if ml.coord != 0 || ml.is_axis_angle {
            return Err(BadParams); // tool-frame and axis-angle targets are not simulated
        }
        let target = Self::resolve(&self.reference_pose(), &ml.pose)?;
        let limits = self.limits(ml.speed_mm_s, ml.acc_mm_s2)?;
        if !matches!(self.mode, mode::POSITION | mode::ONLINE_CARTESIAN) {
            return Err(BadParams);
        }
        if !self.ready() {
            return Ok(answer);
        }
        if !self.config.boundary.contains(&target) {
            self.raise_error(error_code::SAFETY_BOUNDARY);
            return Ok(answer);
        }
        if ml.only_check > 0 {
            return Ok(answer);
        }
        let motion = Motion { target, limits, origin };
        self.enqueue(motion);
        Ok(answer)
    }

    fn enqueue(&mut self, motion: Motion) {
        if self.mode == mode::ONLINE_CARTESIAN {
            if let Some(old) = self.current.take() {
                self.push(old.origin, FeedbackKind::Finished, 2);
            }
            self.start(motion);
            return;
        }
        if self.current.is_none() {
            self.start(motion);
        } else if self.queue.len() + 1 >= self.config.queue_capacity {
            self.warning = warning_code::CACHE_FULL;
        } else {
            self.queue.push_back(motion);
        }
    }

    fn go_home(&mut self, origin: Origin) -> Result<(), BadParams> {
        if self.mode != mode::POSITION {
            return Err(BadParams);
        }
        if self.ready() {
            let motion = Motion {
                target: self.config.start_pose,
                limits: self.config.default_limits,
                origin,
            };
            self.enqueue(motion);
        }
        Ok(())
    }

    fn servo_cartesian(&mut self, p: &[u8]) -> Result<(), BadParams> {
        let sc = ServoCartesian::decode(p).map_err(|_| BadParams)?;
        if sc.tool_frame || self.mode != mode::SERVO {
            return Err(BadParams);
        }
        let target = Self::resolve(&self.backend.pose(), &sc.pose)?;
        let limits = if sc.speed_mm_s > 0.0 && sc.acc_mm_s2 > 0.0 {
            self.limits(sc.speed_mm_s, sc.acc_mm_s2)?
        } else {
            self.config.default_limits
        };
        if !self.ready() {
            return Ok(());
        }
        if !self.config.boundary.contains(&target) {
            self.raise_error(error_code::SAFETY_BOUNDARY);
            return Ok(());
        }
        self.backend.set_target(target, limits);
        self.state = 1;
        Ok(())
    }

    /// A report packet of the present state (encode it for the kind of stream).
    pub fn report(&mut self) -> Report {
        self.counter = self.counter.wrapping_add(1);
        let pose = self.reported_pose();
        let enabled = self.enable_bits;
        let v = &self.config.version;
        Report {
            state: self.state,
            mode: self.mode,
            cmd_count: self.cmd_count(),
            joints_rad: [0.0; 7],
            tcp_pose: WirePose::from_pose(&pose),
            torques: [0.0; 7],
            brake_bits: enabled,
            enable_bits: enabled,
            error_code: self.error,
            warning_code: self.warning,
            tcp_offset: [0.0; 6],
            payload: [0.0; 4],
            collision_sensitivity: 3,
            teach_sensitivity: 3,
            gravity: [0.0, 0.0, -1.0],
            rich: Some(RichInfo {
                arm_type: v.arm_type,
                axis: v.axis,
                version: {
                    let (a, b, c) = v.firmware;
                    format!("v{a}.{b}.{c}")
                },
                tcp_limits: [
                    0.0,
                    1.0,
                    self.config.max_acc_mm_s2 as f32,
                    0.1,
                    self.config.max_speed_mm_s as f32,
                ],
                joint_limits: [0.0, 0.01, 20.0, 0.01, std::f32::consts::PI],
                temperatures_c: [30; 7],
                speeds: [0.0; 8],
                counter: self.counter,
                world_offset: [0.0; 6],
                // The SDK skips motion enable on a "simulation robot": say hardware, so
                // that peers behave as they would with a real arm.
                is_simulation: false,
                orientation_aa: axis_angle(&pose),
            }),
        }
    }
}

fn encode_pose(pose: &Pose) -> Vec<u8> {
    let mut out = Vec::with_capacity(24);
    put_f32s(&mut out, &WirePose::from_pose(pose).0);
    out
}

fn axis_angle(pose: &Pose) -> [f32; 3] {
    let q = UnitQuaternion::from_euler_angles(
        pose.roll_deg.to_radians(),
        pose.pitch_deg.to_radians(),
        pose.yaw_deg.to_radians(),
    );
    let v = q.scaled_axis();
    [v.x as f32, v.y as f32, v.z as f32]
}

fn encode_pose_aa(pose: &Pose) -> Vec<u8> {
    let mut out = Vec::with_capacity(24);
    let aa = axis_angle(pose);
    put_f32s(
        &mut out,
        &[pose.x_mm as f32, pose.y_mm as f32, pose.z_mm as f32, aa[0], aa[1], aa[2]],
    );
    out
}

#[cfg(test)]
mod tests {
    use super::super::backend::{FollowerConfig, KinematicFollower};
    use super::*;

    fn controller() -> SimController {
        let config = ControllerConfig::default();
        let backend = KinematicFollower::new(config.start_pose, FollowerConfig::default());
        SimController::new(config, Box::new(backend))
    }

    fn ask(c: &mut SimController, tid: u16, reg: u8, params: &[u8], t_s: f64) -> Reply {
        let req = Request { tid, pid: 2, reg, params: params.to_vec() };
        c.handle(1, &req, t_s).expect("a reply")
    }

    fn move_to(x: f32, speed: f32) -> Vec<u8> {
        let pose = WirePose([x, 0.0, 300.0, std::f32::consts::PI, 0.0, 0.0]);
        MoveLine::to(pose, speed, 2000.0).encode()
    }

    fn make_ready(c: &mut SimController) {
        ask(c, 1, reg::MOTION_ENABLE, &[8, 1], 0.0);
        ask(c, 2, reg::SET_MODE, &[0], 0.0);
        ask(c, 3, reg::SET_STATE, &[0], 0.0);
    }

    #[test]
    fn boots_stopped_and_becomes_ready_after_enable_and_start() {
        let mut c = controller();
        let r = ask(&mut c, 1, reg::GET_STATE, &[], 0.0);
        assert_eq!((r.data.as_slice(), r.status), (&[4u8][..], status::NOT_READY));
        // set-state 0 before enabling leaves it stopped.
        ask(&mut c, 2, reg::SET_STATE, &[0], 0.0);
        assert_eq!(c.state(), 4);
        let r = ask(&mut c, 3, reg::MOTION_ENABLE, &[8, 1], 0.0);
        assert_eq!(c.state(), 4, "enable leaves the state");
        assert_eq!(r.status, status::NOT_READY);
        let r = ask(&mut c, 4, reg::SET_STATE, &[0], 0.0);
        assert_eq!((c.state(), r.status), (2, 0));
    }

    #[test]
    fn move_line_runs_to_the_target_and_reports_idle() {
        let mut c = controller();
        make_ready(&mut c);
        ask(&mut c, 4, reg::SET_FEEDBACK_TYPE, &[feedback::MOTION_FINISH], 0.0);
        let r = ask(&mut c, 5, reg::MOVE_LINE, &move_to(400.0, 100.0), 0.0);
        assert_eq!((r.status, r.data.len()), (0, 3));
        assert_eq!(ask(&mut c, 6, reg::GET_STATE, &[], 0.5).data, [1]);
        c.advance_to(1.2);
        assert_eq!(ask(&mut c, 7, reg::GET_STATE, &[], 1.2).data, [2]);
        let pose = WirePose::decode(41, &ask(&mut c, 8, reg::GET_TCP_POSE, &[], 1.2).data).unwrap();
        assert_eq!(pose.0[0], 400.0);
        let pushes = c.take_pushes();
        assert_eq!(pushes.len(), 1);
        assert_eq!(pushes[0].push.tid, 5);
        assert_eq!((pushes[0].push.kind, pushes[0].push.code), (FeedbackKind::Finished, 0));
    }

    #[test]
    fn infinite_axes_keep_their_value() {
        let mut c = controller();
        make_ready(&mut c);
        let inf = f32::INFINITY;
        let ml = MoveLine::to(WirePose([inf, 50.0, inf, inf, inf, inf]), 200.0, 2000.0);
        ask(&mut c, 4, reg::MOVE_LINE, &ml.encode(), 0.0);
        c.advance_to(2.0);
        let p = c.pose();
        assert_eq!((p.x_mm, p.y_mm, p.z_mm, p.roll_deg), (300.0, 50.0, 300.0, 180.0));
    }

    #[test]
    fn stop_makes_moves_not_ready_until_start() {
        let mut c = controller();
        make_ready(&mut c);
        ask(&mut c, 4, reg::MOVE_LINE, &move_to(500.0, 100.0), 0.0);
        c.advance_to(0.5);
        ask(&mut c, 5, reg::SET_STATE, &[4], 0.5);
        let here = c.pose();
        c.advance_to(1.0);
        assert_eq!(c.pose(), here);
        let r = ask(&mut c, 6, reg::MOVE_LINE, &move_to(350.0, 100.0), 1.0);
        assert_eq!(r.status & status::NOT_READY, status::NOT_READY);
        c.advance_to(2.0);
        assert_eq!(c.pose(), here, "a refused move does not move");
        ask(&mut c, 7, reg::SET_STATE, &[0], 2.0);
        let r = ask(&mut c, 8, reg::MOVE_LINE, &move_to(350.0, 100.0), 2.0);
        assert_eq!(r.status, 0);
    }

    #[test]
    fn target_outside_the_boundary_raises_error_35() {
        let mut c = controller();
        make_ready(&mut c);
        let r = ask(&mut c, 4, reg::MOVE_LINE, &move_to(5000.0, 100.0), 0.0);
        assert_eq!(r.status & status::ERROR, status::ERROR);
        assert_eq!(ask(&mut c, 5, reg::GET_ERROR_WARNING, &[], 0.0).data, [35, 0]);
        assert_eq!(c.state(), 4);
        ask(&mut c, 6, reg::CLEAN_ERROR, &[], 0.0);
        ask(&mut c, 7, reg::SET_STATE, &[0], 0.0);
        assert_eq!(ask(&mut c, 8, reg::GET_STATE, &[], 0.0).data, [2]);
    }

    #[test]
    fn bad_parameters_and_unknown_registers_warn() {
        let mut c = controller();
        let r = ask(&mut c, 1, reg::MOTION_ENABLE, &[8], 0.0);
        assert_eq!(
            r.status & (status::WARNING | status::INVALID),
            status::WARNING | status::INVALID
        );
        assert_eq!(ask(&mut c, 2, reg::GET_ERROR_WARNING, &[], 0.0).data, [0, 12]);
        ask(&mut c, 3, reg::CLEAN_WARNING, &[], 0.0);
        ask(&mut c, 4, 200, &[], 0.0);
        assert_eq!(ask(&mut c, 5, reg::GET_ERROR_WARNING, &[], 0.0).data, [0, 13]);
    }

    #[test]
    fn servo_targets_replace_each_other_in_mode_1() {
        let mut c = controller();
        ask(&mut c, 1, reg::MOTION_ENABLE, &[8, 1], 0.0);
        ask(&mut c, 2, reg::SET_MODE, &[1], 0.0);
        ask(&mut c, 3, reg::SET_STATE, &[0], 0.0);
        let pi = std::f32::consts::PI;
        for (i, x) in [310.0f32, 320.0, 330.0].iter().enumerate() {
            let sc = ServoCartesian {
                pose: WirePose([*x, 0.0, 300.0, pi, 0.0, 0.0]),
                speed_mm_s: 200.0,
                acc_mm_s2: 5000.0,
                tool_frame: false,
            };
            let r = ask(&mut c, 4 + i as u16, reg::SERVO_CARTESIAN, &sc.encode(), 0.01 * i as f64);
            assert_eq!(r.status, 0);
        }
        assert_eq!(ask(&mut c, 9, reg::GET_CMD_COUNT, &[], 0.03).data, [0, 0]);
        c.advance_to(1.0);
        assert!((c.pose().x_mm - 330.0).abs() < 1e-3);
        // Move line is refused in servo mode.
        let r = ask(&mut c, 10, reg::MOVE_LINE, &move_to(300.0, 100.0), 1.0);
        assert_eq!(r.status & status::INVALID, status::INVALID);
    }

    #[test]
    fn mode_0_queues_moves() {
        let mut c = controller();
        make_ready(&mut c);
        ask(&mut c, 4, reg::MOVE_LINE, &move_to(350.0, 500.0), 0.0);
        ask(&mut c, 5, reg::MOVE_LINE, &move_to(250.0, 500.0), 0.0);
        assert_eq!(ask(&mut c, 6, reg::GET_CMD_COUNT, &[], 0.0).data, [0, 2]);
        c.advance_to(3.0);
        assert!((c.pose().x_mm - 250.0).abs() < 1e-3);
        assert_eq!(c.state(), 2);
    }

    #[test]
    fn heartbeat_gets_no_reply() {
        let mut c = controller();
        let req = Request { tid: 0, pid: 1, reg: 0, params: vec![0] };
        assert!(c.handle(1, &req, 0.0).is_none());
    }

    #[test]
    fn report_reflects_state() {
        let mut c = controller();
        make_ready(&mut c);
        let r = c.report();
        assert_eq!((r.state, r.mode, r.enable_bits, r.brake_bits), (2, 0, 0x3F, 0x3F));
        assert!(r.is_ready(6));
        assert_eq!(r.tcp_pose.0[0], 300.0);
    }
}
