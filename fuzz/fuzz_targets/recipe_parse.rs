//! Fuzzes recipe reading: any bytes, as a recipe bound to the built-in station, must give
//! a plan or diagnostics, never a panic; every planned pour has a finite, positive target.
//!
//! `cargo +nightly fuzz run recipe_parse` from the repository root.

#![no_main]

use libfuzzer_sys::fuzz_target;
use quama_engine::language::plan::plan_from_text;
use quama_engine::{ProfileLibrary, StationFile};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let (Ok(library), Ok(station)) = (ProfileLibrary::builtin(), StationFile::builtin_default())
    else {
        return;
    };
    if let Ok(plan) = plan_from_text(std::path::Path::new("fuzz.yaml"), text, &[], &library, &station)
    {
        for step in &plan.steps {
            if let quama_engine::PlanStep::Pour(p) = step {
                assert!(p.target_g.is_finite() && p.target_g > 0.0);
            }
        }
    }
});
