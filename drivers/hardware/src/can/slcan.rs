//! slcan (Lawicel ASCII) codec: the line protocol of USB-CAN adapters on a serial port.
//!
//! Lines end in CR. Frames: `t<id:3><dlc><data>` (standard), `T<id:8><dlc><data>` (extended),
//! `r<id:3><dlc>` / `R<id:8><dlc>` (remote), each optionally followed by a 4-hex-digit
//! millisecond timestamp (adapters with `Z1`). Setup commands: `S0`..`S8` (bitrate), `O`
//! open, `C` close, `L` listen only. Replies: an empty line (CR) is OK, BEL (0x07) is an
//! error, `z`/`Z` acknowledge a transmission.
//!
//! [`decode`] consumes exactly one line from the front of a buffer and returns `Ok(None)`
//! until a whole line is there; a line with no terminator within [`MAX_LINE_LEN`] bytes is an
//! error, so a babbling port cannot grow the buffer without bound. A peer's setup commands
//! (two hosts on a pty pair both send `S6`, `O`) decode as [`SlcanMessage::Command`] so a
//! transport can ignore them. CAN FD lines (`d`, `D`, `b`, `B`) are reported as unsupported.

use super::frame::{CanFrame, CanId, FrameError};
use super::hex;

/// Longest line accepted: `T` + 8 id + 1 dlc + 16 data + 4 timestamp = 30, with margin.
pub const MAX_LINE_LEN: usize = 64;

const CR: u8 = b'\r';
const BEL: u8 = 0x07;

/// One decoded slcan line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SlcanMessage {
    /// A received frame, with the adapter's millisecond timestamp when it sends one.
    Frame { frame: CanFrame, timestamp_ms: Option<u16> },
    /// An empty line, or `z` / `Z` (transmission acknowledged).
    Ack,
    /// BEL: the adapter refused the last command.
    Nack,
    /// Any other printable line, such as a peer's `S6`, `O`, `C`, or a version reply.
    Command(String),
}

/// Setup commands sent to an adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanCommand {
    Close,
    Open,
    ListenOnly,
    Bitrate(SlcanBitrate),
}

/// The standard bitrates of the `Sn` command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlcanBitrate {
    code: u8,
}

const BITRATES_BPS: [u32; 9] =
    [10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000];

impl SlcanBitrate {
    /// The `Sn` code of a bitrate in bit/s; only the nine standard rates exist.
    pub fn from_bits_per_s(bitrate_bps: u32) -> Result<Self, SlcanError> {
        BITRATES_BPS
            .iter()
            .position(|&b| b == bitrate_bps)
            .map(|code| SlcanBitrate { code: code as u8 })
            .ok_or(SlcanError::UnsupportedBitrate { bitrate_bps })
    }

    pub fn bits_per_s(&self) -> u32 {
        BITRATES_BPS[usize::from(self.code)]
    }
}

/// Input that is not valid slcan.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SlcanError {
    #[error("slcan line longer than {max} bytes without a CR terminator ({len} buffered)")]
    LineTooLong { len: usize, max: usize },
    #[error("bad slcan line {line}: {reason}")]
    BadLine { line: String, reason: &'static str },
    #[error("slcan CAN FD line {line} not supported (classic CAN only)")]
    FdUnsupported { line: String },
    #[error("slcan adapter refused a command (BEL)")]
    Refused,
    #[error("slcan frame with an invalid id or length: {0}")]
    Frame(#[from] FrameError),
    #[error("bitrate {bitrate_bps} bit/s has no slcan code (10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M)")]
    UnsupportedBitrate { bitrate_bps: u32 },
}

/// Decodes the first line of `buf`, removing it. `Ok(None)`: no whole line yet.
///
/// A bad line is removed too, so the next call continues with the line after it.
pub fn decode(buf: &mut Vec<u8>) -> Result<Option<SlcanMessage>, SlcanError> {
    // Some adapters end lines in CR LF: a leading LF belongs to the previous line.
    let skip = buf.iter().take_while(|&&b| b == b'\n').count();
    buf.drain(..skip);
    let Some(end) = buf.iter().position(|&b| b == CR || b == BEL) else {
        if buf.len() > MAX_LINE_LEN {
            let len = buf.len();
            buf.clear();
            return Err(SlcanError::LineTooLong { len, max: MAX_LINE_LEN });
        }
        return Ok(None);
    };
    let line: Vec<u8> = buf.drain(..=end).collect();
    let (body, terminator) = line.split_at(end);
    if terminator == [BEL] {
        return Ok(Some(SlcanMessage::Nack));
    }
    if body.len() > MAX_LINE_LEN {
        return Err(SlcanError::LineTooLong { len: body.len(), max: MAX_LINE_LEN });
    }
    parse_line(body).map(Some)
}

fn parse_line(body: &[u8]) -> Result<SlcanMessage, SlcanError> {
    let Some((&kind, rest)) = body.split_first() else {
        return Ok(SlcanMessage::Ack);
    };
    match kind {
        b't' => parse_frame(body, rest, 3, false),
        b'T' => parse_frame(body, rest, 8, false),
        b'r' => parse_frame(body, rest, 3, true),
        b'R' => parse_frame(body, rest, 8, true),
        b'z' | b'Z' if rest.is_empty() => Ok(SlcanMessage::Ack),
        b'd' | b'D' | b'b' | b'B' => Err(SlcanError::FdUnsupported { line: hex::excerpt(body) }),
        _ if body.iter().all(|b| b.is_ascii_graphic() || *b == b' ') => {
            Ok(SlcanMessage::Command(String::from_utf8_lossy(body).into_owned()))
        }
        _ => Err(bad(body, "not a printable slcan line")),
    }
}

fn bad(body: &[u8], reason: &'static str) -> SlcanError {
    SlcanError::BadLine { line: hex::excerpt(body), reason }
}

fn parse_frame(
    body: &[u8],
    rest: &[u8],
    id_digits: usize,
    remote: bool,
) -> Result<SlcanMessage, SlcanError> {
    if rest.len() < id_digits + 1 {
        return Err(bad(body, "shorter than id and length code"));
    }
    let (id_hex, rest) = rest.split_at(id_digits);
    let raw_id = hex::number(id_hex).ok_or_else(|| bad(body, "id is not hex"))?;
    let id =
        if id_digits == 3 { CanId::standard(raw_id as u16)? } else { CanId::extended(raw_id)? };
    let dlc = match rest[0] {
        d @ b'0'..=b'8' => d - b'0',
        _ => return Err(bad(body, "length code is not a digit 0 to 8")),
    };
    let rest = &rest[1..];
    let data_digits = if remote { 0 } else { 2 * usize::from(dlc) };
    if rest.len() != data_digits && rest.len() != data_digits + 4 {
        return Err(bad(body, "data length does not match the length code"));
    }
    let (data_hex, stamp_hex) = rest.split_at(data_digits);
    let timestamp_ms = if stamp_hex.is_empty() {
        None
    } else {
        Some(hex::number(stamp_hex).ok_or_else(|| bad(body, "timestamp is not hex"))? as u16)
    };
    let frame = if remote {
        CanFrame::remote(id, dlc)?
    } else {
        let data = ::hex::decode(data_hex).map_err(|_| bad(body, "data is not hex"))?;
        CanFrame::new(id, &data)?
    };
    Ok(SlcanMessage::Frame { frame, timestamp_ms })
}

/// The line that transmits `frame`, CR included.
pub fn encode_frame(frame: &CanFrame) -> Vec<u8> {
    let kind = match (frame.id().is_extended(), frame.is_remote()) {
        (false, false) => 't',
        (true, false) => 'T',
        (false, true) => 'r',
        (true, true) => 'R',
    };
    let line =
        format!("{kind}{}{}{}\r", frame.id(), frame.dlc(), ::hex::encode_upper(frame.data()));
    line.into_bytes()
}

/// The line of a setup command, CR included.
pub fn encode_command(command: SlcanCommand) -> Vec<u8> {
    match command {
        SlcanCommand::Close => b"C\r".to_vec(),
        SlcanCommand::Open => b"O\r".to_vec(),
        SlcanCommand::ListenOnly => b"L\r".to_vec(),
        SlcanCommand::Bitrate(rate) => format!("S{}\r", rate.code).into_bytes(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(input: &[u8]) -> Result<Option<SlcanMessage>, SlcanError> {
        let mut buf = input.to_vec();
        decode(&mut buf)
    }

    fn frame(id: CanId, data: &[u8]) -> SlcanMessage {
        SlcanMessage::Frame { frame: CanFrame::new(id, data).unwrap(), timestamp_ms: None }
    }

    #[test]
    fn decodes_standard_extended_remote_and_timestamp() {
        let std_id = CanId::standard(0x181).unwrap();
        assert_eq!(
            one(b"t18153AE2010000\r").unwrap(),
            Some(frame(std_id, &[0x3A, 0xE2, 0x01, 0x00, 0x00]))
        );
        let ext = CanId::extended(0x1234ABCD).unwrap();
        assert_eq!(one(b"T1234abcd20102\r").unwrap(), Some(frame(ext, &[0x01, 0x02])));
        assert_eq!(
            one(b"r6010\r").unwrap(),
            Some(SlcanMessage::Frame {
                frame: CanFrame::remote(CanId::standard(0x601).unwrap(), 0).unwrap(),
                timestamp_ms: None
            })
        );
        assert_eq!(
            one(b"t1811FF1A2B\r").unwrap(),
            Some(SlcanMessage::Frame {
                frame: CanFrame::new(std_id, &[0xFF]).unwrap(),
                timestamp_ms: Some(0x1A2B)
            })
        );
    }

    #[test]
    fn decodes_replies_and_peer_commands() {
        assert_eq!(one(b"\r").unwrap(), Some(SlcanMessage::Ack));
        assert_eq!(one(b"z\r").unwrap(), Some(SlcanMessage::Ack));
        assert_eq!(one(b"\x07").unwrap(), Some(SlcanMessage::Nack));
        assert_eq!(one(b"S6\r").unwrap(), Some(SlcanMessage::Command("S6".into())));
        assert_eq!(one(b"\nO\r").unwrap(), Some(SlcanMessage::Command("O".into())));
    }

    #[test]
    fn waits_for_a_whole_line_and_consumes_exactly_one() {
        let mut buf = b"t1810".to_vec();
        assert_eq!(decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b"\rt182111\rt18");
        let id = CanId::standard(0x181).unwrap();
        assert_eq!(decode(&mut buf).unwrap(), Some(frame(id, &[])));
        let id = CanId::standard(0x182).unwrap();
        assert_eq!(decode(&mut buf).unwrap(), Some(frame(id, &[0x11])));
        assert_eq!(buf, b"t18");
    }

    #[test]
    fn rejects_malformed_lines_and_keeps_going() {
        let cases: [(&[u8], &str); 6] = [
            (b"t18\r", "short"),
            (b"t18G0\r", "hex id"),
            (b"t1819\r", "dlc 9"),
            (b"t181201\r", "odd data"),
            (b"t1812zz11\r", "hex data"),
            (b"\xff\xfe\r", "garbage"),
        ];
        for (input, what) in cases {
            assert!(matches!(one(input), Err(SlcanError::BadLine { .. })), "{what}");
        }
        assert!(matches!(one(b"T200000000\r"), Err(SlcanError::Frame(_))));
        assert!(matches!(one(b"d1810\r"), Err(SlcanError::FdUnsupported { .. })));
        let mut buf = b"t18G0\rt1810\r".to_vec();
        assert!(decode(&mut buf).is_err());
        assert!(matches!(decode(&mut buf), Ok(Some(SlcanMessage::Frame { .. }))));
    }

    #[test]
    fn caps_unterminated_input() {
        let mut buf = vec![b'x'; MAX_LINE_LEN + 1];
        assert!(matches!(decode(&mut buf), Err(SlcanError::LineTooLong { .. })));
        assert!(buf.is_empty());
        assert_eq!(decode(&mut vec![b'x'; MAX_LINE_LEN]).unwrap(), None);
    }

    #[test]
    fn encodes_frames_and_commands() {
        let id = CanId::standard(0x601).unwrap();
        let sdo = CanFrame::new(id, &[0x23, 0x39, 0x61, 0x00, 0x74, 0x61, 0x72, 0x61]).unwrap();
        assert_eq!(encode_frame(&sdo), b"t60182339610074617261\r");
        let ext = CanFrame::remote(CanId::extended(0xABC).unwrap(), 2).unwrap();
        assert_eq!(encode_frame(&ext), b"R00000ABC2\r");
        let rate = SlcanBitrate::from_bits_per_s(500_000).unwrap();
        assert_eq!(encode_command(SlcanCommand::Bitrate(rate)), b"S6\r");
        assert_eq!(encode_command(SlcanCommand::Open), b"O\r");
        assert!(SlcanBitrate::from_bits_per_s(333_000).is_err());
    }

    #[test]
    fn encoded_frames_decode_back() {
        let frames = [
            CanFrame::new(CanId::standard(0x7FF).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            CanFrame::new(CanId::extended(0x1FFF_FFFF).unwrap(), &[]).unwrap(),
            CanFrame::remote(CanId::standard(0).unwrap(), 8).unwrap(),
        ];
        for frame in frames {
            let mut buf = encode_frame(&frame);
            assert_eq!(
                decode(&mut buf).unwrap(),
                Some(SlcanMessage::Frame { frame, timestamp_ms: None })
            );
        }
    }
}
