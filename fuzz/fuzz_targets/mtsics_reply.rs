//! Fuzzes the MT-SICS line decoder and reply parser: any bytes, split anywhere, must give
//! lines or typed errors, never a panic, and every parsed weight must be finite.
//!
//! `cargo +nightly fuzz run mtsics_reply` from the repository root.

#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_hardware::mtsics::codec::LineDecoder;
use quama_hardware::mtsics::reply::{parse_reply, Body, Reply};

fuzz_target!(|data: &[u8]| {
    // The first byte chooses where the input is split, to exercise partial lines.
    let (split, bytes) = match data.split_first() {
        Some((&split, rest)) => (usize::from(split), rest),
        None => return,
    };
    let mut decoder = LineDecoder::new();
    let cut = split.min(bytes.len());
    for chunk in [&bytes[..cut], &bytes[cut..]] {
        decoder.push(chunk);
        loop {
            match decoder.next_line() {
                Ok(Some(line)) => {
                    if let Ok(Reply::Response { body: Body::Weight { value, .. }, .. }) = parse_reply(&line) {
                        assert!(value.is_finite());
                    }
                }
                Ok(None) => break,
                Err(_) => {}
            }
        }
    }
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = parse_reply(text);
    }
});
