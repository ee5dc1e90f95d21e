//! MT-SICS line framing: commands out as `<text>\r\n`, reply lines in.
//!
//! [`LineDecoder`] buffers bytes as they come and hands out one line at a time. It accepts
//! CR LF (the standard), and also a lone CR or a lone LF as a terminator, because some
//! balances and emulators end lines with CR only; the empty "line" between the CR and the LF
//! of a CR LF split across reads is skipped. A line is capped at [`MAX_LINE_BYTES`] so a
//! peer that never ends its line cannot exhaust memory; bytes outside printable ASCII are an
//! error naming the byte, since MT-SICS is plain ASCII and such bytes mean line noise or a
//! wrong baud rate.

use super::error::MtSicsError;

/// Longest line accepted, terminator excluded. Real replies are under 80 characters.
pub const MAX_LINE_BYTES: usize = 256;

/// Encodes one command line: the command text plus CR LF.
pub fn encode_command(command: &str) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(command.len() + 2);
    bytes.extend_from_slice(command.as_bytes());
    bytes.extend_from_slice(b"\r\n");
    bytes
}

/// Splits a byte stream into MT-SICS lines.
#[derive(Debug, Default, Clone)]
pub struct LineDecoder {
    buffer: Vec<u8>,
    /// Set after an over-long line: bytes are dropped until the next terminator.
    discarding: bool,
}

impl LineDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Whether bytes of an unfinished line are buffered.
    pub fn has_partial(&self) -> bool {
        self.buffer.iter().any(|&b| b != b'\r' && b != b'\n')
    }

    /// The next complete, non-empty line, `Ok(None)` until one is there.
    ///
    /// An over-long or non-ASCII line is consumed and reported as an error, so the next call
    /// goes on with the line after it.
    pub fn next_line(&mut self) -> Result<Option<String>, MtSicsError> {
        loop {
            let Some(end) = self.buffer.iter().position(|&b| b == b'\r' || b == b'\n') else {
                if self.buffer.len() > MAX_LINE_BYTES {
                    let length = self.buffer.len();
                    self.buffer.clear();
                    self.discarding = true;
                    return Err(MtSicsError::LineTooLong { length });
                }
                return Ok(None);
            };
            let line: Vec<u8> = self.buffer.drain(..=end).take(end).collect();
            if std::mem::take(&mut self.discarding) || line.is_empty() {
                continue;
            }
            if line.len() > MAX_LINE_BYTES {
                return Err(MtSicsError::LineTooLong { length: line.len() });
            }
            if let Some(&byte) = line.iter().find(|&&b| !(b == b'\t' || (0x20..0x7f).contains(&b)))
            {
                return Err(MtSicsError::BadByte {
                    byte,
                    line: String::from_utf8_lossy(&line).into(),
                });
            }
            // Checked above: every byte is printable ASCII.
            return Ok(Some(line.into_iter().map(char::from).collect()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(decoder: &mut LineDecoder) -> Vec<Result<String, MtSicsError>> {
        let mut out = Vec::new();
        loop {
            match decoder.next_line() {
                Ok(Some(line)) => out.push(Ok(line)),
                Ok(None) => return out,
                Err(e) => out.push(Err(e)),
            }
        }
    }

    #[test]
    fn encodes_with_crlf() {
        assert_eq!(encode_command("SI"), b"SI\r\n");
        assert_eq!(encode_command("@"), b"@\r\n");
    }

    #[test]
    fn splits_crlf_lines_and_waits_for_partial_ones() {
        let mut d = LineDecoder::new();
        d.push(b"S S      12.34 g\r\nS D    ");
        assert_eq!(d.next_line().unwrap().as_deref(), Some("S S      12.34 g"));
        assert_eq!(d.next_line().unwrap(), None);
        assert!(d.has_partial());
        d.push(b"  1.00 g\r\n");
        assert_eq!(d.next_line().unwrap().as_deref(), Some("S D      1.00 g"));
        assert!(!d.has_partial());
    }

    #[test]
    fn accepts_cr_only_lf_only_and_crlf_split_across_reads() {
        let mut d = LineDecoder::new();
        d.push(b"Z A\rT S 1.0 g\n");
        d.push(b"ZI D\r");
        d.push(b"\nI4 A \"B1\"\r\n");
        let got: Vec<String> = lines(&mut d).into_iter().map(|l| l.unwrap()).collect();
        assert_eq!(got, ["Z A", "T S 1.0 g", "ZI D", "I4 A \"B1\""]);
    }

    #[test]
    fn rejects_overlong_line_then_recovers() {
        let mut d = LineDecoder::new();
        d.push(&[b'9'; MAX_LINE_BYTES + 10]);
        assert!(matches!(d.next_line(), Err(MtSicsError::LineTooLong { .. })));
        d.push(b"999\r\nS S 1 g\r\n");
        assert_eq!(d.next_line().unwrap().as_deref(), Some("S S 1 g"));
    }

    #[test]
    fn rejects_non_ascii_bytes_and_goes_on() {
        let mut d = LineDecoder::new();
        d.push(b"S \xff\x00 1 g\r\nZ A\r\n");
        assert!(matches!(d.next_line(), Err(MtSicsError::BadByte { byte: 0xff, .. })));
        assert_eq!(d.next_line().unwrap().as_deref(), Some("Z A"));
    }
}
