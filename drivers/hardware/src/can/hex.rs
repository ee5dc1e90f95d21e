//! Small ASCII hex helpers shared by the text codecs (slcan, socketcand, candump).
//! Data bytes are the `hex` crate's (`::hex::decode`, `::hex::encode_upper`); what is here
//! it lacks: an id of 1 to 8 digits (`u32::from_str_radix` would also take a `+` sign).
//!
//! They work on bytes, not `str`, so that garbage input (non-UTF-8, non-hex) is an error
//! value and never a panic from slicing inside a multi-byte character.

/// The value of one ASCII hex digit.
pub(crate) fn digit(byte: u8) -> Option<u8> {
    match byte {
        b'0'..=b'9' => Some(byte - b'0'),
        b'a'..=b'f' => Some(byte - b'a' + 10),
        b'A'..=b'F' => Some(byte - b'A' + 10),
        _ => None,
    }
}

/// A number written as 1 to 8 hex digits.
pub(crate) fn number(digits: &[u8]) -> Option<u32> {
    if digits.is_empty() || digits.len() > 8 {
        return None;
    }
    digits.iter().try_fold(0u32, |acc, &b| Some((acc << 4) | u32::from(digit(b)?)))
}

/// A short printable rendering of raw input for error messages (at most 40 characters).
pub(crate) fn excerpt(raw: &[u8]) -> String {
    let text: String = String::from_utf8_lossy(raw).chars().take(40).collect();
    format!("{text:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(number(b"1fF"), Some(0x1FF));
        assert_eq!(number(b""), None);
        assert_eq!(number(b"123456789"), None);
        assert_eq!(number(b"12g"), None);
        // The data-byte behaviour the codecs rely on, from the `hex` crate.
        assert_eq!(::hex::decode(b"0a1B").ok(), Some(vec![0x0A, 0x1B]));
        assert_eq!(::hex::decode(b"0a1").ok(), None);
        assert_eq!(::hex::decode("é0".as_bytes()).ok(), None);
        assert_eq!(::hex::encode_upper([0x0A, 0xFF]), "0AFF");
    }
}
