//! Fuzzes station-file reading: any bytes must give a station or diagnostics, never a
//! panic, and a station that reads must survive the library check too.
//!
//! `cargo +nightly fuzz run station_parse` from the repository root.

#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_engine::{ProfileLibrary, StationFile};

/// The built-in library, read once (per input it dominated the run time).
fn library() -> Option<&'static ProfileLibrary> {
    static LIBRARY: std::sync::OnceLock<Option<ProfileLibrary>> = std::sync::OnceLock::new();
    LIBRARY.get_or_init(|| ProfileLibrary::builtin().ok()).as_ref()
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(station) = StationFile::parse(std::path::Path::new("fuzz.yaml"), text) {
        if let Some(library) = library() {
            let _ = station.check_file(library);
        }
    }
});
