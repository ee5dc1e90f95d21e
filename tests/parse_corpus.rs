//! The fuzz targets' corpus on stable Rust (`fuzz/fuzz_targets/recipe_parse.rs`,
//! `station_parse.rs`): every recipe and station file the repository holds (examples,
//! fixtures), and deterministic mutations of each (truncated at every 7th byte, one byte
//! flipped, a line repeated, a number replaced by a hostile one), must give a plan, a
//! station or diagnostics, never a panic. The test prints how many inputs it ran.

use std::path::{Path, PathBuf};

use quama_engine::language::plan::plan_from_text;
use quama_engine::{PlanStep, ProfileLibrary, StationFile};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn yaml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.filter_map(Result::ok) {
        let p = e.path();
        if p.is_dir() {
            yaml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "yaml") {
            out.push(p);
        }
    }
}

/// The seed and its mutations.
fn mutations(text: &str) -> Vec<String> {
    let mut out = vec![text.to_string()];
    let bytes = text.as_bytes();
    for cut in (0..bytes.len()).step_by(7) {
        out.push(String::from_utf8_lossy(&bytes[..cut]).into_owned());
    }
    for (i, flip) in [
        (0usize, b'{'),
        (bytes.len() / 3, b':'),
        (bytes.len() / 2, b'-'),
        (bytes.len().saturating_sub(2), b'['),
    ] {
        let mut b = bytes.to_vec();
        if let Some(x) = b.get_mut(i) {
            *x = flip;
        }
        out.push(String::from_utf8_lossy(&b).into_owned());
    }
    let lines: Vec<&str> = text.lines().collect();
    for i in 0..lines.len() {
        let mut l = lines.clone();
        l.insert(i, lines[i]);
        out.push(l.join("\n"));
    }
    for hostile in ["1e308", "-1e308", "nan", ".inf", "0", "-0", "18446744073709551616", "1e-320"] {
        let mut s = String::new();
        let mut chars = text.chars().peekable();
        let mut replaced = false;
        while let Some(c) = chars.next() {
            if !replaced && c.is_ascii_digit() {
                while chars.peek().is_some_and(|c| c.is_ascii_digit() || *c == '.') {
                    chars.next();
                }
                s.push_str(hostile);
                replaced = true;
            } else {
                s.push(c);
            }
        }
        out.push(s);
    }
    out
}

#[test]
fn the_corpus_and_its_mutations_parse_or_fail_cleanly() {
    let library = ProfileLibrary::builtin().unwrap();
    let station = StationFile::builtin_default().unwrap();
    let mut files = Vec::new();
    yaml_files(&root().join("recipes"), &mut files);
    yaml_files(&root().join("tests/fixtures"), &mut files);
    files.sort();
    assert!(files.len() > 20, "{files:?}");
    let mut runs = 0usize;
    for file in &files {
        let Ok(text) = std::fs::read_to_string(file) else { continue };
        for input in mutations(&text) {
            runs += 1;
            let outcome = std::panic::catch_unwind(|| {
                if let Ok(plan) =
                    plan_from_text(Path::new("corpus.yaml"), &input, &[], &library, &station)
                {
                    for step in &plan.steps {
                        if let PlanStep::Pour(p) = step {
                            assert!(p.target_g.is_finite() && p.target_g > 0.0, "{p:?}");
                        }
                    }
                }
                if let Ok(s) = StationFile::parse(Path::new("corpus.yaml"), &input) {
                    let _ = s.check_file(&library);
                }
            });
            assert!(outcome.is_ok(), "{} (mutated) panicked:\n{input}", file.display());
        }
    }
    println!("{runs} inputs from {} files", files.len());
}
