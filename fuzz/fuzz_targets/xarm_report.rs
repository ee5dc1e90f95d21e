//! Arbitrary bytes into the xArm report decoder of each kind, as a stream of packets.
#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_hardware::xarm::report::{ReportDecoder, ReportKind};

fuzz_target!(|data: &[u8]| {
    for kind in ReportKind::ALL {
        let mut decoder = ReportDecoder::new(kind);
        let mut rest = data;
        while let Ok(Some((_, used))) = decoder.decode(rest) {
            assert!(used > 0 && used <= rest.len());
            rest = &rest[used..];
        }
    }
});
