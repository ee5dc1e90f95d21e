//! How long `validate` takes on a folder of 1,000 recipes (the bound: under a second
//! in release). The folder holds the shipped example recipes copied under new names, so the
//! mix of compact and structured steps, parameters and unit conversions is the real one;
//! each iteration reads, parses, resolves and checks every file, as the CLI does.
//!
//! Run: `cargo bench -p quama-engine --bench validate`.

use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, Criterion};
use quama_engine::language::validate::{validate_paths, ValidateContext};
use quama_engine::{ProfileLibrary, StationFile};

fn recipe_folder(n: usize) -> tempfile::TempDir {
    let recipes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recipes");
    let mut examples: Vec<String> = std::fs::read_dir(&recipes)
        .expect("recipes/ exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .map(|p| std::fs::read_to_string(p).expect("example recipe reads"))
        .collect();
    examples.sort();
    let dir = tempfile::tempdir().expect("temporary folder");
    for i in 0..n {
        let text = &examples[i % examples.len()];
        std::fs::write(dir.path().join(format!("recipe-{i:04}.yaml")), text).expect("write recipe");
    }
    dir
}

fn bench(c: &mut Criterion) {
    let library = ProfileLibrary::builtin().expect("built-in profiles load");
    let station = StationFile::builtin_default().expect("default station loads");
    let ctx = ValidateContext { library: &library, station: Some(&station) };
    let dir = recipe_folder(1000);
    let paths: Vec<PathBuf> = vec![dir.path().to_path_buf()];
    let report = validate_paths(&paths, &ctx).expect("folder reads");
    assert_eq!(report.files.len(), 1000);
    assert_eq!(report.invalid_files(), 0, "the copies are valid");
    let mut group = c.benchmark_group("validate");
    group.sample_size(20);
    group.bench_function("1000 recipes", |b| {
        b.iter(|| validate_paths(&paths, &ctx).expect("folder reads"))
    });
    group.bench_function("built-in library load", |b| b.iter(ProfileLibrary::builtin));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
