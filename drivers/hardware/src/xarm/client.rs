//! [`XArmClient`]: the xArm command channel over any `AsyncRead + AsyncWrite` stream (TCP,
//! a Unix socket, an in-memory pipe in tests), and [`ReportReader`] for the report stream.
//!
//! One request is in flight at a time (methods take `&mut self`); tids count 1..65535 and
//! wrap to 1; a reply with another tid is a late answer to an earlier, timed-out request and
//! is skipped, as the vendor SDK does. Each request has its register's timeout (2 s, 5 s for
//! motion enable, 10 s for moves), so a stalled controller ends in [`XArmError::Timeout`]
//! and a closed one in [`XArmError::Disconnected`], never a hang. A malformed frame means
//! the stream can no longer be trusted: the client refuses further requests.
//!
//! Status bits become typed errors: for commands, "error present" and "warning present"
//! are looked up with register 15 and returned with their meaning; for motion commands
//! "not ready" too; for queries the data is returned and the bits kept in
//! [`XArmClient::last_status`].

use std::collections::VecDeque;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::codes::{pid, reg, reg_name, set_state, status, ArmState};
use super::error::XArmError;
use super::frame::{decode_inbound, FeedbackPush, Inbound, Reply, Request};
use super::params::{MoveLine, ServoCartesian, VersionInfo, WirePose};
use super::report::{Report, ReportDecoder, ReportKind};

/// How long to wait for a reply, by kind of register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    pub default: Duration,
    pub motion_enable: Duration,
    pub moves: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            default: Duration::from_secs(2),
            motion_enable: Duration::from_secs(5),
            moves: Duration::from_secs(10),
        }
    }
}

impl Timeouts {
    pub fn for_register(&self, r: u8) -> Duration {
        match r {
            reg::MOTION_ENABLE => self.motion_enable,
            reg::MOVE_LINE | reg::MOVE_JOINTS | reg::MOVE_HOME => self.moves,
            _ => self.default,
        }
    }
}

/// Settings of a client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientConfig {
    pub timeouts: Timeouts,
    /// Protocol id of requests: 2, or 3 as the SDK uses with firmware 1.8.6+.
    pub pid: u16,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig { timeouts: Timeouts::default(), pid: pid::PRIVATE }
    }
}

/// How a method treats the status bits of its reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Policy {
    /// Data is returned whatever the error and warning bits say.
    Query,
    /// An error or warning present fails the call with its code.
    Command,
    /// As `Command`, and "not ready to move" fails it too.
    Motion,
}

/// Pushes kept for [`XArmClient::take_feedback`]; older ones are dropped.
const FEEDBACK_KEPT: usize = 256;
/// How often get-state is polled while waiting for a state.
const POLL: Duration = Duration::from_millis(50);

/// A client of the command channel.
pub struct XArmClient<S> {
    io: S,
    buf: Vec<u8>,
    next_tid: u16,
    config: ClientConfig,
    broken: Option<XArmError>,
    /// A request's frame is being written: set before the write and cleared after, so a
    /// caller that dropped the request half-way (its own deadline) leaves the stream known
    /// to be cut mid-frame.
    writing: bool,
    feedback: VecDeque<FeedbackPush>,
    last_status: u8,
}

impl<S: AsyncRead + AsyncWrite + Unpin> XArmClient<S> {
    pub fn new(io: S, config: ClientConfig) -> Self {
        XArmClient {
            io,
            buf: Vec::with_capacity(256),
            next_tid: 1,
            config,
            broken: None,
            writing: false,
            feedback: VecDeque::new(),
            last_status: 0,
        }
    }

    /// The status byte of the latest reply.
    pub fn last_status(&self) -> u8 {
        self.last_status
    }

    /// Motion feedback pushes received so far, oldest first.
    pub fn take_feedback(&mut self) -> Vec<FeedbackPush> {
        self.feedback.drain(..).collect()
    }

    fn take_tid(&mut self) -> u16 {
        let tid = self.next_tid;
        self.next_tid = if tid == u16::MAX { 1 } else { tid + 1 };
        tid
    }

    /// Sends one request and returns its reply, status bits untouched.
    pub async fn request(&mut self, r: u8, params: Vec<u8>) -> Result<Reply, XArmError> {
        if self.writing {
            self.broken =
                Some(XArmError::Disconnected("a request was abandoned half-written".into()));
        }
        if let Some(err) = &self.broken {
            return Err(XArmError::Disconnected(format!("an earlier failure: {err}")));
        }
        let req = Request { tid: self.take_tid(), pid: self.config.pid, reg: r, params };
        let timeout = self.config.timeouts.for_register(r);
        let result = self.exchange(&req, timeout).await;
        if let Err(err) = &result {
            if err.is_fatal() {
                self.broken = Some(err.clone());
            }
        }
        let reply = result?;
        self.last_status = reply.status;
        Ok(reply)
    }

    async fn exchange(&mut self, req: &Request, timeout: Duration) -> Result<Reply, XArmError> {
        let deadline = tokio::time::Instant::now() + timeout;
        let bytes = req.encode();
        // A write cut off half-way leaves the stream unusable: that counts as lost.
        self.writing = true;
        let written = tokio::time::timeout_at(deadline, self.io.write_all(&bytes)).await;
        self.writing = false;
        match written {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return Err(XArmError::Disconnected(format!("sending {}: {e}", reg_name(req.reg))))
            }
            Err(_) => {
                return Err(XArmError::Disconnected(format!(
                    "sending {} stalled for {} ms",
                    reg_name(req.reg),
                    timeout.as_millis()
                )))
            }
        }
        match tokio::time::timeout_at(deadline, self.read_reply(req)).await {
            Ok(result) => result,
            Err(_) => Err(XArmError::timeout(req.reg, timeout)),
        }
    }

    async fn read_reply(&mut self, req: &Request) -> Result<Reply, XArmError> {
        let mut chunk = [0u8; 1024];
        loop {
            while let Some((inbound, used)) = decode_inbound(&self.buf)? {
                self.buf.drain(..used);
                match inbound {
                    Inbound::Feedback(push) => {
                        if self.feedback.len() == FEEDBACK_KEPT {
                            self.feedback.pop_front();
                        }
                        self.feedback.push_back(push);
                    }
                    Inbound::Reply(reply) if reply.tid == req.tid => {
                        reply.check_answers(req)?;
                        return Ok(reply);
                    }
                    Inbound::Reply(late) => {
                        tracing::debug!(tid = late.tid, "xArm: skipping a late reply");
                    }
                }
            }
            let n = self.io.read(&mut chunk).await.map_err(|e| {
                XArmError::Disconnected(format!("reading the reply to {}: {e}", reg_name(req.reg)))
            })?;
            if n == 0 {
                return Err(XArmError::Disconnected(format!(
                    "controller closed the connection before answering {}",
                    reg_name(req.reg)
                )));
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    async fn call(&mut self, r: u8, params: Vec<u8>, policy: Policy) -> Result<Reply, XArmError> {
        let reply = self.request(r, params).await?;
        if reply.status & status::INVALID != 0 {
            return Err(XArmError::Rejected { reg: r, what: reg_name(r) });
        }
        if policy == Policy::Query {
            return Ok(reply);
        }
        if reply.status & (status::ERROR | status::WARNING) != 0 {
            let (error, warning) = self.error_warning().await?;
            if error != 0 {
                return Err(XArmError::controller(error));
            }
            if warning != 0 {
                return Err(XArmError::warning(warning));
            }
        }
        if policy == Policy::Motion && reply.status & status::NOT_READY != 0 {
            return Err(XArmError::NotReady { what: reg_name(r) });
        }
        Ok(reply)
    }

    /// The version string, parsed.
    pub async fn version(&mut self) -> Result<VersionInfo, XArmError> {
        let reply = self.call(reg::GET_VERSION, Vec::new(), Policy::Query).await?;
        Ok(VersionInfo::decode(&reply.data)?)
    }

    /// Enables (or disables) all axes.
    pub async fn motion_enable(&mut self, on: bool) -> Result<(), XArmError> {
        let params = vec![super::codes::ALL_SERVOS, u8::from(on)];
        self.call(reg::MOTION_ENABLE, params, Policy::Command).await.map(drop)
    }

    /// Sets the motion mode (0 position, 1 servo, 7 online Cartesian).
    pub async fn set_mode(&mut self, m: u8) -> Result<(), XArmError> {
        self.call(reg::SET_MODE, vec![m], Policy::Command).await.map(drop)
    }

    /// Sets the state (0 start, 3 pause, 4 stop).
    pub async fn set_state(&mut self, s: u8) -> Result<(), XArmError> {
        let policy = if s == set_state::START { Policy::Command } else { Policy::Query };
        self.call(reg::SET_STATE, vec![s], policy).await.map(drop)
    }

    pub async fn state(&mut self) -> Result<ArmState, XArmError> {
        let reply = self.call(reg::GET_STATE, Vec::new(), Policy::Query).await?;
        Ok(ArmState::from_code(reply.data_exact(1)?[0]))
    }

    /// Motions queued in the controller.
    pub async fn cmd_count(&mut self) -> Result<u16, XArmError> {
        let reply = self.call(reg::GET_CMD_COUNT, Vec::new(), Policy::Query).await?;
        let d = reply.data_exact(2)?;
        Ok(u16::from_be_bytes([d[0], d[1]]))
    }

    /// The present error and warning codes (0 for none).
    pub async fn error_warning(&mut self) -> Result<(u8, u8), XArmError> {
        let reply = self.request(reg::GET_ERROR_WARNING, Vec::new()).await?;
        let d = reply.data_exact(2)?;
        Ok((d[0], d[1]))
    }

    /// The present error and warning as typed errors; `Ok` if there are none.
    pub async fn check(&mut self) -> Result<(), XArmError> {
        match self.error_warning().await? {
            (0, 0) => Ok(()),
            (0, w) => Err(XArmError::warning(w)),
            (e, _) => Err(XArmError::controller(e)),
        }
    }

    pub async fn clean_error(&mut self) -> Result<(), XArmError> {
        self.call(reg::CLEAN_ERROR, Vec::new(), Policy::Query).await.map(drop)
    }

    pub async fn clean_warning(&mut self) -> Result<(), XArmError> {
        self.call(reg::CLEAN_WARNING, Vec::new(), Policy::Query).await.map(drop)
    }

    /// Which motion feedback pushes the controller sends (bits of `codes::feedback`).
    pub async fn set_feedback_type(&mut self, mask: u8) -> Result<(), XArmError> {
        self.call(reg::SET_FEEDBACK_TYPE, vec![mask], Policy::Command).await.map(drop)
    }

    /// Queues a straight move (mode 0) or replans to it (mode 7); returns at once. The tid
    /// returned names the motion in feedback pushes.
    pub async fn move_line(&mut self, ml: &MoveLine) -> Result<u16, XArmError> {
        check_finite_or_keep(&ml.pose)?;
        let reply = self.call(reg::MOVE_LINE, ml.encode(), Policy::Motion).await?;
        Ok(reply.tid)
    }

    /// Streams one servo Cartesian target (mode 1).
    pub async fn servo_cartesian(&mut self, sc: &ServoCartesian) -> Result<(), XArmError> {
        check_finite_or_keep(&sc.pose)?;
        self.call(reg::SERVO_CARTESIAN, sc.encode(), Policy::Motion).await.map(drop)
    }

    /// The TCP pose (mm, rad).
    pub async fn tcp_pose(&mut self) -> Result<WirePose, XArmError> {
        let reply = self.call(reg::GET_TCP_POSE, Vec::new(), Policy::Query).await?;
        Ok(WirePose::decode(reg::GET_TCP_POSE, reply.data_exact(24)?)?)
    }

    /// Stops as the SDK's emergency stop does: set-state 4 repeated until the state reads 4,
    /// for up to 3 s.
    pub async fn emergency_stop(&mut self) -> Result<(), XArmError> {
        let limit = Duration::from_secs(3);
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            self.set_state(set_state::STOP).await?;
            let state = self.state().await?;
            if state == ArmState::Stopped {
                return Ok(());
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(XArmError::StateTimeout {
                    wanted: 4,
                    state: state.code(),
                    timeout_ms: limit.as_millis() as u64,
                });
            }
            tokio::time::sleep(POLL).await;
        }
    }

    /// Polls get-state until the arm is ready (2), failing on a stop or an error.
    pub async fn wait_until_ready(&mut self, limit: Duration) -> Result<(), XArmError> {
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            let state = self.state().await?;
            match state {
                ArmState::Ready => return Ok(()),
                ArmState::Stopped | ArmState::NotReady => {
                    self.check().await?;
                    return Err(XArmError::NotReady { what: "waiting for the motion to finish" });
                }
                _ => {}
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(XArmError::StateTimeout {
                    wanted: 2,
                    state: state.code(),
                    timeout_ms: limit.as_millis() as u64,
                });
            }
            tokio::time::sleep(POLL).await;
        }
    }
}

/// NaN and -inf are never meaningful; +inf means "keep this axis".
fn check_finite_or_keep(pose: &WirePose) -> Result<(), XArmError> {
    if pose.0.iter().any(|v| v.is_nan() || *v == f32::NEG_INFINITY) {
        return Err(XArmError::InvalidArgument(format!("pose {:?} has NaN or -inf", pose.0)));
    }
    Ok(())
}

/// Reads packets from a report stream, each within a timeout.
pub struct ReportReader<R> {
    io: R,
    decoder: ReportDecoder,
    buf: Vec<u8>,
    timeout: Duration,
}

impl<R: AsyncRead + Unpin> ReportReader<R> {
    /// `timeout` bounds the wait for each packet (the SDK gives up after four 1 s waits).
    pub fn new(io: R, kind: ReportKind, timeout: Duration) -> Self {
        ReportReader {
            io,
            decoder: ReportDecoder::new(kind),
            buf: Vec::with_capacity(1024),
            timeout,
        }
    }

    /// The next packet.
    pub async fn next(&mut self) -> Result<Report, XArmError> {
        let kind = self.decoder.kind().name();
        match tokio::time::timeout(self.timeout, self.read_packet()).await {
            Ok(result) => result,
            Err(_) => Err(XArmError::Disconnected(format!(
                "no {kind} report packet for {} ms",
                self.timeout.as_millis()
            ))),
        }
    }

    async fn read_packet(&mut self) -> Result<Report, XArmError> {
        let mut chunk = [0u8; 2048];
        loop {
            if let Some((report, used)) = self.decoder.decode(&self.buf)? {
                self.buf.drain(..used);
                return Ok(report);
            }
            let n =
                self.io.read(&mut chunk).await.map_err(|e| {
                    XArmError::Disconnected(format!("reading the report stream: {e}"))
                })?;
            if n == 0 {
                return Err(XArmError::Disconnected("the report stream was closed".into()));
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeouts_follow_the_register() {
        let t = Timeouts::default();
        assert_eq!(t.for_register(reg::GET_STATE), Duration::from_secs(2));
        assert_eq!(t.for_register(reg::MOTION_ENABLE), Duration::from_secs(5));
        assert_eq!(t.for_register(reg::MOVE_LINE), Duration::from_secs(10));
        assert_eq!(t.for_register(reg::SERVO_CARTESIAN), Duration::from_secs(2));
    }

    #[tokio::test]
    async fn tids_count_from_1_and_wrap_past_65535_to_1() {
        let (ours, _theirs) = tokio::io::duplex(64);
        let mut client = XArmClient::new(ours, ClientConfig::default());
        assert_eq!(client.take_tid(), 1);
        client.next_tid = u16::MAX;
        assert_eq!(client.take_tid(), u16::MAX);
        assert_eq!(client.take_tid(), 1);
    }
}
