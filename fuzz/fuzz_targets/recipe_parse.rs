//! Fuzzes recipe reading: any bytes, as a recipe bound to the built-in station, must give
//! a plan or diagnostics, never a panic; every planned pour has a finite, positive target.
//!
//! `cargo +nightly fuzz run recipe_parse` from the repository root.

#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_engine::language::plan::plan_from_text;
use quama_engine::{ProfileLibrary, StationFile};

/// The built-in library and station, read once: reading them per input made the target
/// run at about 20 inputs a second.
fn world() -> &'static Option<(ProfileLibrary, StationFile)> {
    static WORLD: std::sync::OnceLock<Option<(ProfileLibrary, StationFile)>> =
        std::sync::OnceLock::new();
    WORLD.get_or_init(|| {
        Some((ProfileLibrary::builtin().ok()?, StationFile::builtin_default().ok()?))
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Some((library, station)) = world() else { return };
    if let Ok(plan) = plan_from_text(std::path::Path::new("fuzz.yaml"), text, &[], library, station)
    {
        for step in &plan.steps {
            if let quama_engine::PlanStep::Pour(p) = step {
                assert!(p.target_g.is_finite() && p.target_g > 0.0);
            }
        }
    }
});
