//! Framing of the xArm command channel (TCP 502): requests, replies and motion feedback
//! pushes, as pure byte codecs.
//!
//! Every frame starts `tid:u16 | pid:u16 | len:u16` (big-endian) followed by `len` bytes: a
//! request carries `reg | params`, a reply `reg | status | data`, and a feedback push (byte 6
//! is `0xFF`) a fixed 15-byte body. The decoders return `Ok(None)` until a whole frame is
//! buffered, consume exactly one frame (they return how many bytes it took) and reject a
//! frame whose header cannot be right with an error that says what was expected and what
//! came, so a desynchronised stream is noticed at once instead of being misread.
//!
//! ```
//! use quama_hardware::xarm::frame::{decode_request, Request};
//! let bytes = Request { tid: 7, pid: 2, reg: 13, params: vec![] }.encode();
//! assert_eq!(bytes, [0, 7, 0, 2, 0, 1, 13]);
//! let (req, used) = decode_request(&bytes).unwrap().unwrap();
//! assert_eq!((req.reg, used), (13, 7));
//! ```

use super::codes::{pid, reg};

/// Bytes before the body: tid, pid, len.
pub const HEADER_LEN: usize = 6;
/// Largest `len` accepted. The longest body the SDK sends or expects is well under this; a
/// larger value means the stream is garbage, and waiting for 64 KiB of it would only stall.
pub const MAX_BODY_LEN: usize = 1024;
/// `len` of a motion feedback push.
pub const FEEDBACK_BODY_LEN: usize = 15;

/// Why bytes are not a frame of the command channel.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error("frame length field {found}: expected {expected}")]
    BadLength { expected: String, found: usize },
    #[error("protocol id {found}: expected {expected}")]
    BadProtocol { expected: String, found: u16 },
    #[error("reply to register {reg}: expected {expected} data bytes, got {found}")]
    DataLength { reg: u8, expected: String, found: usize },
    #[error("reply for register {found}: expected register {expected}")]
    UnexpectedRegister { expected: u8, found: u8 },
    #[error("reply with protocol id {found}: expected {expected} (the request's)")]
    UnexpectedProtocol { expected: u16, found: u16 },
    #[error("register {reg} parameters: {what}")]
    BadParameters { reg: u8, what: String },
}

/// A request from a client: `tid | pid | len | reg | params`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    pub tid: u16,
    pub pid: u16,
    pub reg: u8,
    pub params: Vec<u8>,
}

impl Request {
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 1 + self.params.len());
        put_header(&mut out, self.tid, self.pid, 1 + self.params.len());
        out.push(self.reg);
        out.extend_from_slice(&self.params);
        out
    }

    /// The SDK's heartbeat (`00 00 00 01 00 02 00 00`), which needs no reply.
    pub fn is_heartbeat(&self) -> bool {
        self.pid == pid::HEARTBEAT
    }
}

/// A reply from the controller: `tid | pid | len | reg | status | data`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    pub tid: u16,
    pub pid: u16,
    pub reg: u8,
    /// Bits of [`super::codes::status`].
    pub status: u8,
    pub data: Vec<u8>,
}

impl Reply {
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 2 + self.data.len());
        put_header(&mut out, self.tid, self.pid, 2 + self.data.len());
        out.push(self.reg);
        out.push(self.status);
        out.extend_from_slice(&self.data);
        out
    }

    /// Checks that this is the answer to `request` apart from the tid (a reply with another
    /// tid is a late answer to an earlier request and is skipped, as the SDK does).
    pub fn check_answers(&self, request: &Request) -> Result<(), FrameError> {
        if self.pid != request.pid {
            return Err(FrameError::UnexpectedProtocol { expected: request.pid, found: self.pid });
        }
        if self.reg != request.reg {
            return Err(FrameError::UnexpectedRegister { expected: request.reg, found: self.reg });
        }
        Ok(())
    }

    /// The data, which must be exactly `n` bytes long.
    pub fn data_exact(&self, n: usize) -> Result<&[u8], FrameError> {
        if self.data.len() != n {
            return Err(FrameError::DataLength {
                reg: self.reg,
                expected: n.to_string(),
                found: self.data.len(),
            });
        }
        Ok(&self.data)
    }
}

/// What a motion feedback push reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeedbackKind {
    Started,
    Finished,
    Other(u8),
}

impl FeedbackKind {
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => FeedbackKind::Started,
            2 => FeedbackKind::Finished,
            other => FeedbackKind::Other(other),
        }
    }

    pub fn code(self) -> u8 {
        match self {
            FeedbackKind::Started => 1,
            FeedbackKind::Finished => 2,
            FeedbackKind::Other(c) => c,
        }
    }
}

/// A motion feedback push: `tid-of-motion | pid | len=15 | 0xFF | status | type | funcode |
/// taskid:u16 | code | microseconds:u64`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedbackPush {
    /// The tid of the motion command this is about.
    pub tid: u16,
    pub pid: u16,
    pub status: u8,
    pub kind: FeedbackKind,
    /// The register of the motion command.
    pub funcode: u8,
    pub task_id: u16,
    /// 0 done, 2 discarded.
    pub code: u8,
    pub micros: u64,
}

impl FeedbackPush {
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + FEEDBACK_BODY_LEN);
        put_header(&mut out, self.tid, self.pid, FEEDBACK_BODY_LEN);
        out.push(reg::FEEDBACK_PUSH);
        out.push(self.status);
        out.push(self.kind.code());
        out.push(self.funcode);
        out.extend_from_slice(&self.task_id.to_be_bytes());
        out.push(self.code);
        out.extend_from_slice(&self.micros.to_be_bytes());
        out
    }
}

/// What a client reads from the command channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Inbound {
    Reply(Reply),
    Feedback(FeedbackPush),
}

fn put_header(out: &mut Vec<u8>, tid: u16, pid: u16, body_len: usize) {
    // Bodies are built from bounded parameter lists, far below u16::MAX.
    let len = u16::try_from(body_len).unwrap_or(u16::MAX);
    out.extend_from_slice(&tid.to_be_bytes());
    out.extend_from_slice(&pid.to_be_bytes());
    out.extend_from_slice(&len.to_be_bytes());
}

struct Header {
    tid: u16,
    pid: u16,
    body_len: usize,
}

/// Reads the header and checks that the whole frame is there; `None` if it is not yet.
fn split_frame(buf: &[u8], min_body: usize) -> Result<Option<(Header, &[u8])>, FrameError> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let header = Header {
        tid: u16::from_be_bytes([buf[0], buf[1]]),
        pid: u16::from_be_bytes([buf[2], buf[3]]),
        body_len: usize::from(u16::from_be_bytes([buf[4], buf[5]])),
    };
    if header.body_len < min_body || header.body_len > MAX_BODY_LEN {
        return Err(FrameError::BadLength {
            expected: format!("{min_body} to {MAX_BODY_LEN}"),
            found: header.body_len,
        });
    }
    let total = HEADER_LEN + header.body_len;
    if buf.len() < total {
        return Ok(None);
    }
    Ok(Some((header, &buf[HEADER_LEN..total])))
}

/// Decodes one request (as a controller reads it). Returns the request and the bytes used.
pub fn decode_request(buf: &[u8]) -> Result<Option<(Request, usize)>, FrameError> {
    let Some((header, body)) = split_frame(buf, 1)? else { return Ok(None) };
    if !matches!(header.pid, pid::HEARTBEAT | pid::PRIVATE | pid::PRIVATE_V3) {
        return Err(FrameError::BadProtocol {
            expected: "1 (heartbeat), 2 or 3".into(),
            found: header.pid,
        });
    }
    let request =
        Request { tid: header.tid, pid: header.pid, reg: body[0], params: body[1..].to_vec() };
    Ok(Some((request, HEADER_LEN + header.body_len)))
}

/// Decodes one reply or feedback push (as a client reads them). Returns it and the bytes
/// used.
pub fn decode_inbound(buf: &[u8]) -> Result<Option<(Inbound, usize)>, FrameError> {
    let Some((header, body)) = split_frame(buf, 2)? else { return Ok(None) };
    if !matches!(header.pid, pid::PRIVATE | pid::PRIVATE_V3) {
        return Err(FrameError::BadProtocol { expected: "2 or 3".into(), found: header.pid });
    }
    let used = HEADER_LEN + header.body_len;
    if body[0] == reg::FEEDBACK_PUSH {
        if header.body_len != FEEDBACK_BODY_LEN {
            return Err(FrameError::BadLength {
                expected: format!("{FEEDBACK_BODY_LEN} for a feedback push"),
                found: header.body_len,
            });
        }
        let push = FeedbackPush {
            tid: header.tid,
            pid: header.pid,
            status: body[1],
            kind: FeedbackKind::from_code(body[2]),
            funcode: body[3],
            task_id: u16::from_be_bytes([body[4], body[5]]),
            code: body[6],
            micros: u64::from_be_bytes([
                body[7], body[8], body[9], body[10], body[11], body[12], body[13], body[14],
            ]),
        };
        return Ok(Some((Inbound::Feedback(push), used)));
    }
    let reply = Reply {
        tid: header.tid,
        pid: header.pid,
        reg: body[0],
        status: body[1],
        data: body[2..].to_vec(),
    };
    Ok(Some((Inbound::Reply(reply), used)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_is_a_request_with_pid_1() {
        let bytes = [0, 0, 0, 1, 0, 2, 0, 0];
        let (req, used) = decode_request(&bytes).unwrap().unwrap();
        assert!(req.is_heartbeat());
        assert_eq!((used, req.reg, req.params.as_slice()), (8, 0, &[0u8][..]));
    }

    #[test]
    fn request_encodes_header_and_params() {
        let req = Request { tid: 0x0102, pid: 2, reg: 11, params: vec![8, 1] };
        assert_eq!(req.encode(), [1, 2, 0, 2, 0, 3, 11, 8, 1]);
    }

    #[test]
    fn partial_frames_wait_for_more() {
        let bytes = Request { tid: 1, pid: 2, reg: 11, params: vec![8, 1] }.encode();
        for cut in 0..bytes.len() {
            assert_eq!(decode_request(&bytes[..cut]), Ok(None), "cut at {cut}");
        }
        let reply = [0, 1, 0, 2, 0, 3, 13, 0, 2];
        for cut in 0..reply.len() {
            assert_eq!(decode_inbound(&reply[..cut]), Ok(None), "cut at {cut}");
        }
    }

    #[test]
    fn consumes_exactly_one_frame() {
        let mut bytes = vec![0, 5, 0, 3, 0, 3, 13, 0x20, 2];
        bytes.extend_from_slice(&[0, 6, 0, 3, 0, 2, 16, 0]);
        let (first, used) = decode_inbound(&bytes).unwrap().unwrap();
        assert_eq!(used, 9);
        assert_eq!(
            first,
            Inbound::Reply(Reply { tid: 5, pid: 3, reg: 13, status: 0x20, data: vec![2] })
        );
        let (second, used2) = decode_inbound(&bytes[used..]).unwrap().unwrap();
        assert_eq!(used2, 8);
        assert!(matches!(second, Inbound::Reply(Reply { tid: 6, reg: 16, .. })));
    }

    #[test]
    fn zero_or_huge_length_is_an_error_naming_both() {
        let err = decode_request(&[0, 1, 0, 2, 0, 0]).unwrap_err();
        assert_eq!(err, FrameError::BadLength { expected: "1 to 1024".into(), found: 0 });
        let err = decode_inbound(&[0, 1, 0, 2, 0xFF, 0xFF]).unwrap_err();
        assert!(err.to_string().contains("65535"), "{err}");
        assert!(err.to_string().contains("2 to 1024"), "{err}");
        // A reply needs reg and status.
        assert!(decode_inbound(&[0, 1, 0, 2, 0, 1, 13]).is_err());
    }

    #[test]
    fn unknown_protocol_id_is_an_error() {
        let err = decode_request(&[0, 1, 0, 7, 0, 1, 13]).unwrap_err();
        assert_eq!(
            err,
            FrameError::BadProtocol { expected: "1 (heartbeat), 2 or 3".into(), found: 7 }
        );
        assert!(decode_inbound(&[0, 1, 0, 1, 0, 2, 13, 0]).is_err());
    }

    #[test]
    fn feedback_push_round_trips_and_needs_len_15() {
        let push = FeedbackPush {
            tid: 9,
            pid: 3,
            status: 0,
            kind: FeedbackKind::Finished,
            funcode: 21,
            task_id: 0x0A0B,
            code: 0,
            micros: 1_000_001,
        };
        let bytes = push.encode();
        assert_eq!(
            bytes,
            [0, 9, 0, 3, 0, 15, 0xFF, 0, 2, 21, 0x0A, 0x0B, 0, 0, 0, 0, 0, 0, 0x0F, 0x42, 0x41]
        );
        let (decoded, used) = decode_inbound(&bytes).unwrap().unwrap();
        assert_eq!((decoded, used), (Inbound::Feedback(push), 21));
        let err = decode_inbound(&[0, 9, 0, 3, 0, 3, 0xFF, 0, 2]).unwrap_err();
        assert!(err.to_string().contains("15 for a feedback push"), "{err}");
    }

    #[test]
    fn reply_checks_pid_and_register_of_its_request() {
        let req = Request { tid: 4, pid: 3, reg: 41, params: vec![] };
        let reply = Reply { tid: 4, pid: 3, reg: 42, status: 0, data: vec![] };
        assert_eq!(
            reply.check_answers(&req),
            Err(FrameError::UnexpectedRegister { expected: 41, found: 42 })
        );
        let reply = Reply { tid: 4, pid: 2, reg: 41, status: 0, data: vec![] };
        assert_eq!(
            reply.check_answers(&req),
            Err(FrameError::UnexpectedProtocol { expected: 3, found: 2 })
        );
        let reply = Reply { tid: 4, pid: 3, reg: 41, status: 0, data: vec![0; 20] };
        assert!(reply.check_answers(&req).is_ok());
        let err = reply.data_exact(24).unwrap_err();
        assert_eq!(err.to_string(), "reply to register 41: expected 24 data bytes, got 20");
    }
}
