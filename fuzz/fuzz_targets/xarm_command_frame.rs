//! Arbitrary bytes into the xArm command-channel decoders (both directions) and the
//! register payload decoders: no panic, and a decoded frame never claims more bytes than
//! it was given.
#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_hardware::xarm::frame::{decode_inbound, decode_request};
use quama_hardware::xarm::params::{MoveLine, ServoCartesian, VersionInfo};

fuzz_target!(|data: &[u8]| {
    let mut rest = data;
    while let Ok(Some((_, used))) = decode_request(rest) {
        assert!(used > 0 && used <= rest.len());
        rest = &rest[used..];
    }
    let mut rest = data;
    while let Ok(Some((_, used))) = decode_inbound(rest) {
        assert!(used > 0 && used <= rest.len());
        rest = &rest[used..];
    }
    let _ = MoveLine::decode(data);
    let _ = ServoCartesian::decode(data);
    let _ = VersionInfo::decode(data);
});
