//! candump logs (`candump -L` format), as python-can's `CanutilsLogWriter` writes and reads.
//!
//! One frame per line: `(1700000000.000000) can0 181#0A1B2C3D00000000 R`: the receive time in
//! seconds since the Unix epoch, the channel, `ID#DATA`, and a direction (`R` received, `T`
//! sent) that older logs and python-can's reader do without. Remote frames are `601#R` with
//! an optional length digit (`601#R4`); a 3-digit id is standard, a longer one extended;
//! error frames carry the `0x20000000` flag in an 8-digit id; CAN FD (`ID##F...`) is
//! rejected as unsupported.
//!
//! [`parse_line`] and [`LogRecord`]'s `Display` are inverse: what the writer writes, the
//! reader reads back. [`LogReader`] caps each line at [`MAX_LINE_LEN`] bytes so a corrupt log
//! cannot exhaust memory, skips empty lines, and reports each bad line with its number while
//! carrying on with the next.

use std::fmt;
use std::io::{BufRead, Write};

use super::frame::{CanFrame, CanId, FrameError, MAX_EXTENDED_ID};
use super::hex;

/// Longest log line accepted, newline excluded.
pub const MAX_LINE_LEN: usize = 256;
/// The error-frame flag in a candump id (Linux `CAN_ERR_FLAG`).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// The extended-frame flag some writers keep in the id (Linux `CAN_EFF_FLAG`).
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const MAX_CHANNEL_LEN: usize = 32;

/// Whether a logged frame was received from or sent onto the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Rx,
    Tx,
}

/// What a log line carries.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LogFrame {
    Can(CanFrame),
    /// An error frame: the error class bits of the id (flag removed) and its data.
    Error {
        class: u32,
        data: Vec<u8>,
    },
}

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogRecord {
    /// Receive time, microseconds since the Unix epoch.
    pub timestamp_us: u64,
    pub channel: String,
    pub frame: LogFrame,
    pub direction: Option<Direction>,
}

impl LogRecord {
    pub fn timestamp_s(&self) -> f64 {
        self.timestamp_us as f64 / 1e6
    }
}

impl fmt::Display for LogRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (secs, micros) = (self.timestamp_us / 1_000_000, self.timestamp_us % 1_000_000);
        write!(f, "({secs}.{micros:06}) {} ", self.channel)?;
        match &self.frame {
            LogFrame::Can(frame) => write!(f, "{frame}")?,
            LogFrame::Error { class, data } => {
                write!(f, "{:08X}#{}", class | CAN_ERR_FLAG, ::hex::encode_upper(data))?
            }
        }
        match self.direction {
            Some(Direction::Rx) => f.write_str(" R"),
            Some(Direction::Tx) => f.write_str(" T"),
            None => Ok(()),
        }
    }
}

/// Why one line is not a candump record.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    #[error("{reason}: {text}")]
    Malformed { reason: &'static str, text: String },
    #[error("CAN FD frames are not supported (classic CAN only): {text}")]
    FdUnsupported { text: String },
    #[error("{0}")]
    Frame(#[from] FrameError),
}

/// A failure reading or writing a candump log.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    #[error("candump log line {line_no}: {source}")]
    Line {
        line_no: usize,
        #[source]
        source: LineError,
    },
    #[error("candump log line {line_no} longer than {max} bytes")]
    LineTooLong { line_no: usize, max: usize },
    #[error("candump log I/O error after line {line_no}: {message}")]
    Io { line_no: usize, message: String },
}

fn malformed(reason: &'static str, text: &[u8]) -> LineError {
    LineError::Malformed { reason, text: hex::excerpt(text) }
}

/// Parses one log line (without its newline).
pub fn parse_line(line: &[u8]) -> Result<LogRecord, LineError> {
    let words: Vec<&[u8]> =
        line.split(|b| b.is_ascii_whitespace()).filter(|w| !w.is_empty()).collect();
    let (stamp, channel, frame, direction) = match words[..] {
        [s, c, f] => (s, c, f, None),
        [s, c, f, d] => (s, c, f, Some(d)),
        _ => return Err(malformed("expected (time) channel ID#DATA [R|T]", line)),
    };
    let direction = match direction {
        None => None,
        Some(b"R" | b"r") => Some(Direction::Rx),
        Some(b"T" | b"t") => Some(Direction::Tx),
        Some(_) => return Err(malformed("direction is neither R nor T", line)),
    };
    if channel.len() > MAX_CHANNEL_LEN || !channel.iter().all(u8::is_ascii_graphic) {
        return Err(malformed("channel is not a short printable name", line));
    }
    Ok(LogRecord {
        timestamp_us: parse_timestamp(stamp)
            .ok_or_else(|| malformed("bad (seconds.fraction)", line))?,
        channel: String::from_utf8_lossy(channel).into_owned(),
        frame: parse_frame(frame, line)?,
        direction,
    })
}

/// `(secs.fraction)` to microseconds; digits beyond the sixth are truncated.
fn parse_timestamp(word: &[u8]) -> Option<u64> {
    let inner = word.strip_prefix(b"(")?.strip_suffix(b")")?;
    let (secs, fraction) = match inner.iter().position(|&b| b == b'.') {
        Some(dot) => (&inner[..dot], &inner[dot + 1..]),
        None => (inner, &b""[..]),
    };
    let all_digits = |d: &[u8]| d.iter().all(u8::is_ascii_digit);
    if secs.is_empty()
        || secs.len() > 12
        || fraction.len() > 9
        || !all_digits(secs)
        || !all_digits(fraction)
    {
        return None;
    }
    let secs: u64 = std::str::from_utf8(secs).ok()?.parse().ok()?;
    let micros = fraction
        .iter()
        .chain(std::iter::repeat(&b'0'))
        .take(6)
        .fold(0u64, |acc, d| acc * 10 + u64::from(d - b'0'));
    Some(secs * 1_000_000 + micros)
}

fn parse_frame(word: &[u8], line: &[u8]) -> Result<LogFrame, LineError> {
    let hash =
        word.iter().position(|&b| b == b'#').ok_or_else(|| malformed("no '#' in frame", line))?;
    let (id_hex, data) = (&word[..hash], &word[hash + 1..]);
    if data.first() == Some(&b'#') {
        return Err(LineError::FdUnsupported { text: hex::excerpt(line) });
    }
    let raw = hex::number(id_hex).ok_or_else(|| malformed("id is not 1 to 8 hex digits", line))?;
    if id_hex.len() > 3 && raw & CAN_ERR_FLAG != 0 {
        let data =
            ::hex::decode(data).map_err(|_| malformed("error data is not hex pairs", line))?;
        return Ok(LogFrame::Error { class: raw & !CAN_ERR_FLAG & MAX_EXTENDED_ID, data });
    }
    let id = if id_hex.len() > 3 {
        CanId::extended(raw & !CAN_EFF_FLAG)?
    } else {
        CanId::standard(raw as u16)?
    };
    let frame = match data {
        [b'R' | b'r'] => CanFrame::remote(id, 0)?,
        [b'R' | b'r', dlc @ b'0'..=b'8'] => CanFrame::remote(id, dlc - b'0')?,
        [b'R' | b'r', ..] => return Err(malformed("remote length is not one digit 0 to 8", line)),
        _ => {
            let bytes =
                ::hex::decode(data).map_err(|_| malformed("data is not hex pairs", line))?;
            CanFrame::new(id, &bytes)?
        }
    };
    Ok(LogFrame::Can(frame))
}

/// Reads records from a candump log, one line at a time, each capped at [`MAX_LINE_LEN`].
pub struct LogReader<R> {
    input: R,
    line_no: usize,
    line: Vec<u8>,
    failed: bool,
}

impl<R: BufRead> LogReader<R> {
    pub fn new(input: R) -> Self {
        LogReader { input, line_no: 0, line: Vec::new(), failed: false }
    }

    /// The number of the last line read (1-based).
    pub fn line_no(&self) -> usize {
        self.line_no
    }

    /// Reads the next line into `self.line`; `Ok(false)` at the end, `Ok(true)` with an
    /// over-long line already skipped to its end (the caller reports it).
    fn read_line(&mut self) -> Result<Option<bool>, std::io::Error> {
        self.line.clear();
        let mut too_long = false;
        let mut any = false;
        loop {
            let chunk = self.input.fill_buf()?;
            if chunk.is_empty() {
                return Ok(any.then_some(too_long));
            }
            any = true;
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (chunk.len(), false),
            };
            if !too_long {
                if self.line.len() + take > MAX_LINE_LEN {
                    too_long = true;
                    self.line.clear();
                } else {
                    self.line.extend_from_slice(&chunk[..take]);
                }
            }
            self.input.consume(if done { take + 1 } else { take });
            if done {
                return Ok(Some(too_long));
            }
        }
    }
}

impl<R: BufRead> Iterator for LogReader<R> {
    type Item = Result<LogRecord, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            let too_long = match self.read_line() {
                Ok(None) => return None,
                Ok(Some(too_long)) => too_long,
                Err(e) => {
                    // An I/O error ends the log: reading on would likely repeat it.
                    self.failed = true;
                    return Some(Err(LogError::Io {
                        line_no: self.line_no,
                        message: e.to_string(),
                    }));
                }
            };
            self.line_no += 1;
            if too_long {
                return Some(Err(LogError::LineTooLong {
                    line_no: self.line_no,
                    max: MAX_LINE_LEN,
                }));
            }
            if self.line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let line_no = self.line_no;
            return Some(
                parse_line(&self.line).map_err(|source| LogError::Line { line_no, source }),
            );
        }
    }
}

/// Writes records as candump lines, one `write` per line.
pub struct LogWriter<W> {
    output: W,
    lines: usize,
}

impl<W: Write> LogWriter<W> {
    pub fn new(output: W) -> Self {
        LogWriter { output, lines: 0 }
    }

    pub fn write(&mut self, record: &LogRecord) -> Result<(), LogError> {
        let line = format!("{record}\n");
        self.output.write_all(line.as_bytes()).map_err(|e| self.io_error(e))?;
        self.lines += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), LogError> {
        self.output.flush().map_err(|e| self.io_error(e))
    }

    fn io_error(&self, e: std::io::Error) -> LogError {
        LogError::Io { line_no: self.lines, message: e.to_string() }
    }

    pub fn into_inner(self) -> W {
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(line: &str) -> LogRecord {
        parse_line(line.as_bytes()).unwrap()
    }

    fn can(frame: &LogRecord) -> CanFrame {
        match &frame.frame {
            LogFrame::Can(f) => *f,
            other => panic!("not a CAN frame: {other:?}"),
        }
    }

    #[test]
    fn parses_python_can_lines() {
        let r = record("(1700000000.000000) can0 181#0A1B2C3D00000000 R");
        assert_eq!(r.timestamp_us, 1_700_000_000_000_000);
        assert_eq!(r.channel, "can0");
        assert_eq!(r.direction, Some(Direction::Rx));
        assert_eq!(can(&r).id(), CanId::Standard(0x181));
        assert_eq!(can(&r).data(), &[0x0A, 0x1B, 0x2C, 0x3D, 0, 0, 0, 0]);

        let r = record("(0.5) vcan0 001#8d00100100820100");
        assert_eq!((r.timestamp_us, r.direction), (500_000, None));
        let r = record("(12.1234567) can1 601#R T");
        assert_eq!(r.timestamp_us, 12_123_456);
        assert!(can(&r).is_remote());
        assert_eq!(can(&record("(1.0) can0 601#R4")).dlc(), 4);
        let ext = can(&record("(1.0) can0 1234ABCD#00 r"));
        assert_eq!(ext.id(), CanId::Extended(0x1234ABCD));
        assert_eq!(can(&record("(1.0) can0 00000181#")).id(), CanId::Extended(0x181));
        assert_eq!(
            record("(1.0) can0 20000080#0000000000000000").frame,
            LogFrame::Error { class: 0x80, data: vec![0; 8] }
        );
    }

    #[test]
    fn display_parses_back() {
        for line in [
            "(1700000000.000000) can0 181#0A1B2C3D00000000 R",
            "(1.000001) can0 601#R T",
            "(1.000001) can0 601#R8",
            "(3.141592) slcan0 1FFFFFFF#",
            "(0.000000) can0 20000080#00",
        ] {
            assert_eq!(record(line).to_string(), line);
        }
    }

    #[test]
    fn rejects_malformed_lines() {
        for line in [
            "181#00",
            "(1.0) can0",
            "(1.0) can0 18100",
            "(1.0 can0 181#00",
            "(-1.0) can0 181#00",
            "(1.0.0) can0 181#00",
            "(1.0) can0 18G#00",
            "(1.0) can0 181#0",
            "(1.0) can0 181#R9",
            "(1.0) can0 181#00 X",
            "(1.0) can0 181#00 R extra",
            "(1e3) can0 181#00",
        ] {
            assert!(
                matches!(parse_line(line.as_bytes()), Err(LineError::Malformed { .. })),
                "{line}"
            );
        }
        assert!(matches!(parse_line(b"(1.0) can0 800#00"), Err(LineError::Frame(_))));
        assert!(matches!(
            parse_line(b"(1.0) can0 181#000000000000000000"),
            Err(LineError::Frame(_))
        ));
        assert!(matches!(parse_line(b"(1.0) can0 181##100"), Err(LineError::FdUnsupported { .. })));
        assert!(parse_line(b"(1.0) \xff\xfe 181#00").is_err());
    }

    #[test]
    fn reader_numbers_lines_caps_length_and_carries_on() {
        let long = "x".repeat(MAX_LINE_LEN + 10);
        let log = format!("(1.0) can0 181#01 R\n\n{long}\ngarbage\n(2.0) can0 182#02");
        let results: Vec<_> = LogReader::new(log.as_bytes()).collect();
        assert_eq!(results.len(), 4);
        assert_eq!(can(results[0].as_ref().unwrap()).data(), &[1]);
        assert_eq!(results[1], Err(LogError::LineTooLong { line_no: 3, max: MAX_LINE_LEN }));
        assert!(matches!(results[2], Err(LogError::Line { line_no: 4, .. })));
        assert_eq!(can(results[3].as_ref().unwrap()).id(), CanId::Standard(0x182));
    }

    #[test]
    fn writer_writes_lines_the_reader_reads() {
        let frame = CanFrame::new(CanId::standard(0x181).unwrap(), &[1, 2]).unwrap();
        let rec = LogRecord {
            timestamp_us: 1_700_000_000_123_456,
            channel: "can0".into(),
            frame: LogFrame::Can(frame),
            direction: Some(Direction::Tx),
        };
        let mut writer = LogWriter::new(Vec::new());
        writer.write(&rec).unwrap();
        writer.write(&rec).unwrap();
        let bytes = writer.into_inner();
        assert_eq!(
            std::str::from_utf8(&bytes).unwrap(),
            "(1700000000.123456) can0 181#0102 T\n(1700000000.123456) can0 181#0102 T\n"
        );
        let back: Vec<_> = LogReader::new(&bytes[..]).map(Result::unwrap).collect();
        assert_eq!(back, vec![rec.clone(), rec]);
    }
}
