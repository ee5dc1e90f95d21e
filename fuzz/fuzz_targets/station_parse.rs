//! Fuzzes station-file reading: any bytes must give a station or diagnostics, never a
//! panic, and a station that reads must survive the library check too.
//!
//! `cargo +nightly fuzz run station_parse` from the repository root.

#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_engine::{ProfileLibrary, StationFile};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(station) = StationFile::parse(std::path::Path::new("fuzz.yaml"), text) {
        if let Ok(library) = ProfileLibrary::builtin() {
            let _ = station.check_file(&library);
        }
    }
});
