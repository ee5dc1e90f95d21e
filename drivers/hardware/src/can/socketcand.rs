//! socketcand codec: CAN over TCP as `< ... >` messages (both directions, raw mode).
//!
//! The handshake: the server says `< hi >`; the client sends `< open can0 >` and
//! `< rawmode >`, each answered `< ok >` (or `< error ... >`). Then the client sends
//! `< send 181 5 3a e2 1 0 1 >` (id, dlc, one hex token per byte) and the server forwards
//! bus traffic as `< frame 181 1700000000.000000 3AE2010001 >` (id, seconds.microseconds,
//! data as one hex string; some servers separate bytes with spaces, which is accepted too).
//! A 3-digit id is standard, a longer one extended, as python-can reads it.
//!
//! [`decode`] consumes one message from the front of a buffer, `Ok(None)` until a whole one is
//! there; bytes before a `<` are garbage and reported; a message without `>` within
//! [`MAX_MESSAGE_LEN`] bytes is an error. Both directions are here because the tests run a
//! small socketcand-protocol hub (no real socketcand server is installable here).

use super::frame::{CanFrame, CanId, FrameError};
use super::hex;

/// Longest message accepted, `<` to `>`.
pub const MAX_MESSAGE_LEN: usize = 256;

/// One socketcand message.
#[derive(Debug, Clone, PartialEq)]
pub enum SocketcandMessage {
    Hi,
    Ok,
    Error(String),
    /// A frame from the bus, with the server's receive time (seconds since the Unix epoch).
    Frame {
        frame: CanFrame,
        timestamp_s: f64,
    },
    /// A client's request to transmit.
    Send(CanFrame),
    Open(String),
    RawMode,
    /// Any other well-formed message (`echo`, `bcmmode`, ...), its words joined by spaces.
    Other(String),
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SocketcandError {
    #[error("socketcand: {len} bytes without a closing '>' (at most {max})")]
    MessageTooLong { len: usize, max: usize },
    #[error("socketcand: garbage outside < >: {0}")]
    Garbage(String),
    #[error("bad socketcand message {message}: {reason}")]
    BadMessage { message: String, reason: &'static str },
    #[error("socketcand frame with an invalid id or length: {0}")]
    Frame(#[from] FrameError),
    #[error("socketcand server error: {0}")]
    Server(String),
    #[error("socketcand raw mode cannot send remote frames")]
    RemoteUnsupported,
    #[error("socketcand server answered {got} where {expected} was expected")]
    Handshake { expected: &'static str, got: String },
}

/// Decodes the first message of `buf`, removing it (and any garbage before it).
pub fn decode(buf: &mut Vec<u8>) -> Result<Option<SocketcandMessage>, SocketcandError> {
    let skip = buf.iter().take_while(|b| b.is_ascii_whitespace()).count();
    buf.drain(..skip);
    if buf.is_empty() {
        return Ok(None);
    }
    if buf[0] != b'<' {
        let end = buf.iter().position(|&b| b == b'<').unwrap_or(buf.len());
        let junk: Vec<u8> = buf.drain(..end).collect();
        return Err(SocketcandError::Garbage(hex::excerpt(&junk)));
    }
    let Some(end) = buf.iter().position(|&b| b == b'>') else {
        if buf.len() > MAX_MESSAGE_LEN {
            let len = buf.len();
            buf.clear();
            return Err(SocketcandError::MessageTooLong { len, max: MAX_MESSAGE_LEN });
        }
        return Ok(None);
    };
    let message: Vec<u8> = buf.drain(..=end).collect();
    if message.len() > MAX_MESSAGE_LEN {
        return Err(SocketcandError::MessageTooLong { len: message.len(), max: MAX_MESSAGE_LEN });
    }
    parse(&message).map(Some)
}

fn bad(message: &[u8], reason: &'static str) -> SocketcandError {
    SocketcandError::BadMessage { message: hex::excerpt(message), reason }
}

fn parse(message: &[u8]) -> Result<SocketcandMessage, SocketcandError> {
    let inner = &message[1..message.len() - 1];
    if inner.contains(&b'<') {
        return Err(bad(message, "'<' inside a message"));
    }
    let words: Vec<&[u8]> =
        inner.split(|b| b.is_ascii_whitespace()).filter(|w| !w.is_empty()).collect();
    if !words.iter().all(|w| w.iter().all(u8::is_ascii_graphic)) {
        return Err(bad(message, "not printable ASCII"));
    }
    let text = |w: &[u8]| String::from_utf8_lossy(w).into_owned();
    let Some((&verb, args)) = words.split_first() else {
        return Err(bad(message, "empty message"));
    };
    Ok(match (verb, args.len()) {
        (b"hi", 0) => SocketcandMessage::Hi,
        (b"ok", 0) => SocketcandMessage::Ok,
        (b"rawmode", 0) => SocketcandMessage::RawMode,
        (b"open", 1) => SocketcandMessage::Open(text(args[0])),
        (b"error", _) => {
            SocketcandMessage::Error(args.iter().map(|w| text(w)).collect::<Vec<_>>().join(" "))
        }
        (b"frame", n) if n >= 2 => parse_frame(message, args)?,
        (b"frame", _) => return Err(bad(message, "frame needs an id and a timestamp")),
        (b"send", n) if n >= 2 => parse_send(message, args)?,
        (b"send", _) => return Err(bad(message, "send needs an id and a length")),
        _ => SocketcandMessage::Other(words.iter().map(|w| text(w)).collect::<Vec<_>>().join(" ")),
    })
}

fn parse_id(message: &[u8], word: &[u8]) -> Result<CanId, SocketcandError> {
    let raw = hex::number(word).ok_or_else(|| bad(message, "id is not 1 to 8 hex digits"))?;
    if word.len() == 3 {
        Ok(CanId::standard(u16::try_from(raw).map_err(|_| bad(message, "id too large"))?)?)
    } else {
        Ok(CanId::extended(raw)?)
    }
}

/// One byte per word, each one or two hex digits.
fn byte_words(message: &[u8], words: &[&[u8]]) -> Result<Vec<u8>, SocketcandError> {
    words
        .iter()
        .map(|w| match w.len() {
            1 | 2 => hex::number(w).map(|v| v as u8).ok_or_else(|| bad(message, "data is not hex")),
            _ => Err(bad(message, "data byte with more than two hex digits")),
        })
        .collect()
}

fn parse_frame(message: &[u8], args: &[&[u8]]) -> Result<SocketcandMessage, SocketcandError> {
    let id = parse_id(message, args[0])?;
    let stamp = args[1];
    if !stamp.iter().all(|b| b.is_ascii_digit() || *b == b'.') {
        return Err(bad(message, "timestamp is not seconds.microseconds"));
    }
    let timestamp_s: f64 = std::str::from_utf8(stamp)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| bad(message, "timestamp is not seconds.microseconds"))?;
    let data = match &args[2..] {
        [] => Vec::new(),
        [joined] => ::hex::decode(joined).map_err(|_| bad(message, "data is not hex pairs"))?,
        separate => byte_words(message, separate)?,
    };
    Ok(SocketcandMessage::Frame { frame: CanFrame::new(id, &data)?, timestamp_s })
}

fn parse_send(message: &[u8], args: &[&[u8]]) -> Result<SocketcandMessage, SocketcandError> {
    let id = parse_id(message, args[0])?;
    let dlc = hex::number(args[1]).ok_or_else(|| bad(message, "length is not hex"))?;
    let data = byte_words(message, &args[2..])?;
    if dlc as usize != data.len() {
        return Err(bad(message, "length does not match the data bytes"));
    }
    Ok(SocketcandMessage::Send(CanFrame::new(id, &data)?))
}

/// `< hi >`, `< ok >`, `< rawmode >`, `< open CH >`, `< error TEXT >`.
pub fn encode_simple(message: &SimpleMessage<'_>) -> Vec<u8> {
    match message {
        SimpleMessage::Hi => b"< hi >".to_vec(),
        SimpleMessage::Ok => b"< ok >".to_vec(),
        SimpleMessage::RawMode => b"< rawmode >".to_vec(),
        SimpleMessage::Open(channel) => format!("< open {channel} >").into_bytes(),
        SimpleMessage::Error(text) => format!("< error {text} >").into_bytes(),
    }
}

/// The messages without a frame, for [`encode_simple`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimpleMessage<'a> {
    Hi,
    Ok,
    RawMode,
    Open(&'a str),
    Error(&'a str),
}

/// A client's `< send ... >` for a data frame.
pub fn encode_send(frame: &CanFrame) -> Result<Vec<u8>, SocketcandError> {
    if frame.is_remote() {
        return Err(SocketcandError::RemoteUnsupported);
    }
    let mut out = format!("< send {} {:X} ", frame.id(), frame.dlc());
    for byte in frame.data() {
        out.push_str(&format!("{byte:02X} "));
    }
    out.push('>');
    Ok(out.into_bytes())
}

/// A server's `< frame ... >` for a data frame received at `timestamp_us` (Unix microseconds).
pub fn encode_frame(frame: &CanFrame, timestamp_us: u64) -> Result<Vec<u8>, SocketcandError> {
    if frame.is_remote() {
        return Err(SocketcandError::RemoteUnsupported);
    }
    let (secs, micros) = (timestamp_us / 1_000_000, timestamp_us % 1_000_000);
    let data = ::hex::encode_upper(frame.data());
    Ok(format!("< frame {} {secs}.{micros:06} {data} >", frame.id()).into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(input: &[u8]) -> Result<Option<SocketcandMessage>, SocketcandError> {
        decode(&mut input.to_vec())
    }

    fn std_frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::standard(id).unwrap(), data).unwrap()
    }

    #[test]
    fn decodes_handshake_and_frames() {
        assert_eq!(one(b"< hi >").unwrap(), Some(SocketcandMessage::Hi));
        assert_eq!(one(b"  < ok >").unwrap(), Some(SocketcandMessage::Ok));
        assert_eq!(
            one(b"< error could not open bus >").unwrap(),
            Some(SocketcandMessage::Error("could not open bus".into()))
        );
        assert_eq!(
            one(b"< frame 181 1700000000.250000 3AE2010001 >").unwrap(),
            Some(SocketcandMessage::Frame {
                frame: std_frame(0x181, &[0x3A, 0xE2, 0x01, 0x00, 0x01]),
                timestamp_s: 1_700_000_000.25
            })
        );
        assert_eq!(
            one(b"< frame 00000181 23.424242 11 22 3 >").unwrap(),
            Some(SocketcandMessage::Frame {
                frame: CanFrame::new(CanId::extended(0x181).unwrap(), &[0x11, 0x22, 0x03]).unwrap(),
                timestamp_s: 23.424242
            })
        );
        assert_eq!(
            one(b"< frame 701 1.000000 >").unwrap(),
            Some(SocketcandMessage::Frame { frame: std_frame(0x701, &[]), timestamp_s: 1.0 })
        );
    }

    #[test]
    fn decodes_client_messages() {
        assert_eq!(one(b"< open can0 >").unwrap(), Some(SocketcandMessage::Open("can0".into())));
        assert_eq!(one(b"< rawmode >").unwrap(), Some(SocketcandMessage::RawMode));
        assert_eq!(
            one(b"< send 181 5 3a e2 1 0 1 >").unwrap(),
            Some(SocketcandMessage::Send(std_frame(0x181, &[0x3A, 0xE2, 0x01, 0x00, 0x01])))
        );
        assert_eq!(one(b"< echo >").unwrap(), Some(SocketcandMessage::Other("echo".into())));
    }

    #[test]
    fn consumes_one_message_and_waits_for_the_rest() {
        let mut buf = b"< hi >< ok >< fra".to_vec();
        assert_eq!(decode(&mut buf).unwrap(), Some(SocketcandMessage::Hi));
        assert_eq!(decode(&mut buf).unwrap(), Some(SocketcandMessage::Ok));
        assert_eq!(decode(&mut buf).unwrap(), None);
        assert_eq!(buf, b"< fra");
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(one(b"junk< hi >"), Err(SocketcandError::Garbage(_))));
        let mut buf = b"junk< hi >".to_vec();
        assert!(decode(&mut buf).is_err());
        assert_eq!(decode(&mut buf).unwrap(), Some(SocketcandMessage::Hi));
        for input in [
            &b"< >"[..],
            b"< frame 181 >",
            b"< frame 18G 1.0 00 >",
            b"< frame 181 1.0e3 00 >",
            b"< frame 181 nan 00 >",
            b"< frame 181 1.0 ABC >",
            b"< send 181 2 01 >",
            b"< send 181 1 123 >",
            b"< frame 181 1.0 \xff >",
            b"< hi < ok >",
        ] {
            assert!(
                matches!(one(input), Err(SocketcandError::BadMessage { .. })),
                "{:?}",
                String::from_utf8_lossy(input)
            );
        }
        assert!(matches!(one(b"< frame 800 1.0 00 >"), Err(SocketcandError::Frame(_))));
        assert!(matches!(
            one(b"< frame 181 1.0 000000000000000000 >"),
            Err(SocketcandError::Frame(_))
        ));
        let mut long = b"< frame ".to_vec();
        long.extend(std::iter::repeat_n(b'0', MAX_MESSAGE_LEN));
        assert!(matches!(decode(&mut long), Err(SocketcandError::MessageTooLong { .. })));
    }

    #[test]
    fn encodes_both_directions() {
        let frame = std_frame(0x181, &[0x3A, 0xE2, 0x01, 0x00, 0x01]);
        assert_eq!(encode_send(&frame).unwrap(), b"< send 181 5 3A E2 01 00 01 >");
        assert_eq!(
            encode_frame(&frame, 1_700_000_000_000_001).unwrap(),
            b"< frame 181 1700000000.000001 3AE2010001 >"
        );
        assert_eq!(encode_simple(&SimpleMessage::Open("can0")), b"< open can0 >");
        let rtr = CanFrame::remote(CanId::standard(0x181).unwrap(), 0).unwrap();
        assert_eq!(encode_send(&rtr), Err(SocketcandError::RemoteUnsupported));
        let mut buf = encode_send(&frame).unwrap();
        assert_eq!(decode(&mut buf).unwrap(), Some(SocketcandMessage::Send(frame)));
    }
}
