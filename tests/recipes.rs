//! End-to-end tests of `quama-dose validate` and `quama-dose schema`, driving the real binary.
//!
//! - Every bad fixture in `tests/fixtures/bad/*.yaml` is validated and its output compared
//!   with `<name>.expected` (exact text: messages, lines, carets, suggestions). A fixture's
//!   `# args: ...` line adds command-line arguments. `UPDATE_SNAPSHOTS=1 cargo test` rewrites
//!   the expected files; review the diff before committing.
//! - `recipes/` validates cleanly, and every file in it also passes the checked-in JSON
//!   Schemas under an independent validator (the `jsonschema` crate over serde_yaml's reading),
//!   while the schema-level bad fixtures fail there too.
//! - The checked-in schemas equal what `quama-dose schema` generates.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn quama(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quama-dose"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("the quama-dose binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn bad_fixtures() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("tests/fixtures/bad"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    v.sort();
    v
}

fn fixture_args(path: &Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .find_map(|l| l.strip_prefix("# args: "))
        .map(|a| a.split_whitespace().map(String::from).collect())
        .unwrap_or_default()
}

#[test]
fn bad_fixtures_give_their_exact_expected_messages() {
    let update = std::env::var_os("UPDATE_SNAPSHOTS").is_some();
    let fixtures = bad_fixtures();
    assert!(fixtures.len() >= 20, "fixtures went missing");
    let mut mismatches = Vec::new();
    for path in fixtures {
        let rel = path.strip_prefix(root()).unwrap().to_string_lossy().into_owned();
        let mut args = vec!["validate".to_string()];
        args.extend(fixture_args(&path));
        args.push(rel.clone());
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = quama(&argv);
        assert_eq!(out.status.code(), Some(1), "{rel} must be invalid (exit 1)\n{}", stdout(&out));
        let got = stdout(&out);
        assert!(got.contains("error["), "{rel}: no diagnostic");
        let expected_path = path.with_extension("expected");
        if update {
            std::fs::write(&expected_path, &got).unwrap();
            continue;
        }
        let expected = std::fs::read_to_string(&expected_path).unwrap_or_else(|_| {
            panic!("{} is missing; run with UPDATE_SNAPSHOTS=1", expected_path.display())
        });
        if got != expected {
            mismatches.push(format!("--- {rel}\nexpected:\n{expected}\ngot:\n{got}"));
        }
    }
    assert!(mismatches.is_empty(), "{}", mismatches.join("\n"));
}

#[test]
fn a_typo_points_at_the_typo_and_suggests_the_fix() {
    let out = quama(&["validate", "tests/fixtures/bad/unknown-material.yaml"]);
    let text = stdout(&out);
    assert!(text.contains("error[unknown-material]: unknown material 'mlik'"), "{text}");
    assert!(text.contains(" --> tests/fixtures/bad/unknown-material.yaml:4:16"), "{text}");
    assert!(text.contains("4 |   - pour 150 g mlik from B\n  |                ^^^^\n"), "{text}");
    assert!(text.contains("= help: did you mean 'milk'?"), "{text}");
}

#[test]
fn shipped_recipes_profiles_and_stations_are_valid() {
    let out = quama(&["validate", "recipes/"]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    let recipes = std::fs::read_dir(root().join("recipes"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "yaml"))
        .count();
    assert!(recipes >= 6, "at least six example recipes");
    assert!(text.contains(" checked, 0 invalid, 0 problems"), "{text}");
}

#[test]
fn every_shipped_recipe_names_its_schema_on_the_first_line() {
    for e in std::fs::read_dir(root().join("recipes")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "yaml") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(
                text.starts_with("# yaml-language-server: $schema=../schemas/recipe.schema.json\n"),
                "{}",
                p.display()
            );
        }
    }
}

#[test]
fn exit_codes_are_0_1_and_2() {
    assert_eq!(quama(&["validate", "recipes/vinaigrette.yaml"]).status.code(), Some(0));
    let mixed =
        quama(&["validate", "recipes/vinaigrette.yaml", "tests/fixtures/bad/unknown-unit.yaml"]);
    assert_eq!(mixed.status.code(), Some(1));
    assert!(
        stdout(&mixed).contains("2 files checked, 1 invalid, 3 problems"),
        "{}",
        stdout(&mixed)
    );
    let missing = quama(&["validate", "no/such/path.yaml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/path.yaml"));
    assert_eq!(quama(&["validate", "--format", "xml", "recipes/"]).status.code(), Some(2));
    assert_eq!(quama(&["validate"]).status.code(), Some(2));
    let empty = tempfile::tempdir().unwrap();
    assert_eq!(quama(&["validate", empty.path().to_str().unwrap()]).status.code(), Some(2));
    let broken_station =
        quama(&["validate", "--station", "tests/fixtures/bad/station.yaml", "recipes/"]);
    assert_eq!(broken_station.status.code(), Some(2));
}

#[test]
fn files_over_one_mebibyte_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.yaml");
    let mut text = String::from("recipe: huge\nsteps:\n");
    while text.len() <= 1024 * 1024 {
        text.push_str("  - pour 1 g water from A\n");
    }
    std::fs::write(&path, text).unwrap();
    let out = quama(&["validate", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stdout(&out).contains("error[file-too-large]"), "{}", stdout(&out));
}

#[test]
fn json_format_carries_every_field() {
    let out = quama(&["validate", "--format", "json", "tests/fixtures/bad/unknown-material.yaml"]);
    assert_eq!(out.status.code(), Some(1));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["files"], 1);
    assert_eq!(doc["invalid_files"], 1);
    let d = &doc["diagnostics"][0];
    assert_eq!(d["code"], "unknown-material");
    assert_eq!(d["line"], 4);
    assert_eq!(d["column"], 16);
    assert_eq!(d["length"], 4);
    assert_eq!(d["path"], "steps[0].material");
    assert_eq!(d["help"], "did you mean 'milk'?");
    assert_eq!(d["file"], "tests/fixtures/bad/unknown-material.yaml");
}

#[test]
fn github_format_is_workflow_annotations() {
    let out =
        quama(&["validate", "--format", "github", "tests/fixtures/bad/unknown-material.yaml"]);
    let text = stdout(&out);
    let first = text.lines().next().unwrap();
    assert_eq!(
        first,
        "::error file=tests/fixtures/bad/unknown-material.yaml,line=4,col=16,endColumn=20,\
         title=unknown-material::unknown material 'mlik' (did you mean 'milk'?)"
    );
}

#[test]
fn every_subcommand_has_help_and_the_binary_a_version() {
    for args in [&["--help"][..], &["validate", "--help"], &["schema", "--help"], &["--version"]] {
        let out = quama(args);
        assert_eq!(out.status.code(), Some(0), "{args:?}");
        assert!(!out.stdout.is_empty());
    }
}

#[test]
fn checked_in_schemas_are_current() {
    for (name, text) in quama_engine::language::validate::schema::all_schemas() {
        let path = root().join("schemas").join(name);
        let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(on_disk == text, "schemas/{name} is stale: run `quama-dose schema`");
    }
    assert_eq!(quama(&["schema", "--check"]).status.code(), Some(0));
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().to_str().unwrap();
    assert_eq!(quama(&["schema", "--check", "--out", out_dir]).status.code(), Some(1));
    assert_eq!(quama(&["schema", "--out", out_dir]).status.code(), Some(0));
    assert_eq!(quama(&["schema", "--check", "--out", out_dir]).status.code(), Some(0));
}

/// The schema a file should satisfy, from where it lies.
fn schema_for(path: &Path) -> &'static str {
    let parent = path.parent().and_then(|p| p.file_name()).and_then(|n| n.to_str());
    match parent {
        Some("materials") => "material.schema.json",
        Some("containers") => "container.schema.json",
        Some("stations") => "station.schema.json",
        _ => "recipe.schema.json",
    }
}

fn schema_errors(path: &Path, schema_name: &str) -> Vec<String> {
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("schemas").join(schema_name)).unwrap(),
    )
    .unwrap();
    let validator = jsonschema::validator_for(&schema).expect("the schema compiles");
    let text = String::from_utf8_lossy(&std::fs::read(path).unwrap()).into_owned();
    let doc: serde_json::Value = match serde_yaml::from_str(&text) {
        Ok(v) => v,
        Err(e) => return vec![format!("YAML: {e}")],
    };
    validator.iter_errors(&doc).map(|e| format!("{e} at {}", e.instance_path())).collect()
}

fn yaml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            yaml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "yaml") {
            out.push(p);
        }
    }
}

#[test]
fn shipped_files_pass_an_independent_json_schema_validator() {
    let mut files = Vec::new();
    yaml_files(&root().join("recipes"), &mut files);
    assert!(files.len() >= 27, "recipes, 14 materials, 7 containers, stations");
    for f in files {
        let errors = schema_errors(&f, schema_for(&f));
        assert!(errors.is_empty(), "{}: {errors:?}", f.display());
    }
}

#[test]
fn schema_level_bad_fixtures_fail_the_json_schema_too() {
    // Each of these breaks the file's shape, which a schema can see; fixtures with unknown
    // names or amounts that do not fit need the profiles and the station, which it cannot.
    let schema_bad = [
        ("unknown-field.yaml", "recipe.schema.json"),
        ("field-inside-step.yaml", "recipe.schema.json"),
        ("unknown-step.yaml", "recipe.schema.json"),
        ("yaml11-surprises.yaml", "recipe.schema.json"),
        ("not-a-recipe.yaml", "recipe.schema.json"),
        ("deep-nesting.yaml", "recipe.schema.json"),
        ("alias-bomb.yaml", "recipe.schema.json"),
        ("parameters.yaml", "recipe.schema.json"),
        ("profile-material.yaml", "material.schema.json"),
        ("station.yaml", "station.schema.json"),
    ];
    for (name, schema) in schema_bad {
        let path = root().join("tests/fixtures/bad").join(name);
        assert!(!schema_errors(&path, schema).is_empty(), "{name} passed {schema}");
    }
    // And the others pass it: a duplicate key is lost in the JSON data model, and unknown
    // names need the profile library. The schema alone is not enough.
    let path = root().join("tests/fixtures/bad/duplicate-key.yaml");
    assert!(schema_errors(&path, "recipe.schema.json").is_empty());
    let path = root().join("tests/fixtures/bad/unknown-material.yaml");
    assert!(schema_errors(&path, "recipe.schema.json").is_empty());
}

#[test]
fn held_out_style_recipes_validate_alone_and_run_on_the_built_in_station() {
    let audit = tempfile::tempdir().unwrap();
    for (recipe, stated) in [
        ("tests/fixtures/good/coix-from-a.yaml", Some("source A: 128.0 g coix in container A")),
        ("tests/fixtures/good/red-beans-from-b.yaml", None),
    ] {
        let out = quama(&["validate", recipe]);
        assert_eq!(out.status.code(), Some(0), "{recipe}\n{}", stdout(&out));
        let audit_dir = audit.path().to_str().unwrap();
        let out = quama(&["run", "--quiet", "--audit-dir", audit_dir, recipe]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        // It runs (a result per step, in tolerance or not), not refused as input.
        assert!(stdout(&out).contains("  1  pour"), "{recipe}\n{}{stderr}", stdout(&out));
        assert_ne!(out.status.code(), Some(2), "{recipe}: {stderr}");
        match stated {
            Some(line) => {
                assert!(stderr.contains(line), "{recipe}: the default fill is stated\n{stderr}")
            }
            None => assert!(!stderr.contains("not declared"), "{stderr}"),
        }
    }
    // Bound to the default station, the second pour of another material is refused.
    let dir = tempfile::tempdir().unwrap();
    let two = dir.path().join("two.yaml");
    std::fs::write(
        &two,
        "recipe: t\nsteps:\n  - pour 10 g water from A\n  - pour 10 g coix from A\n",
    )
    .unwrap();
    let out = quama(&["validate", two.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stdout(&out).contains("error[two-materials]"), "{}", stdout(&out));
}

/// The README's paragraph on examples that are out of tolerance by design.
fn readme_out_of_tolerance_paragraph() -> String {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme.find("Every example in `recipes/` runs").expect("the README says so");
    readme[start..].split("\n\n").next().unwrap().to_string()
}

#[test]
fn every_example_recipe_runs_on_the_built_in_station_and_the_readme_says_why_any_misses() {
    let audit = tempfile::tempdir().unwrap();
    let audit_dir = audit.path().to_str().unwrap();
    let why = readme_out_of_tolerance_paragraph();
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let example = readme
        .split("## Writing a recipe\n\n```yaml\n")
        .nth(1)
        .and_then(|r| r.split("```").next())
        .expect("the README's recipe example");
    let readme_recipe = audit.path().join("readme-example.yaml");
    std::fs::write(&readme_recipe, example).unwrap();
    let mut recipes: Vec<PathBuf> = std::fs::read_dir(root().join("recipes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    recipes.sort();
    assert!(recipes.len() >= 7);
    recipes.push(readme_recipe.clone());
    for recipe in recipes {
        let out = quama(&["run", "--quiet", "--audit-dir", audit_dir, recipe.to_str().unwrap()]);
        let name = recipe.file_name().unwrap().to_string_lossy().into_owned();
        let text = format!("{}{}", stdout(&out), String::from_utf8_lossy(&out.stderr));
        // A safety trip the README explains is the monitor doing its job; any other abort
        // is a defect.
        let abort_explained = why.contains(&format!("`{name}`, which ends aborted (exit 3)"));
        match out.status.code() {
            Some(0) => {}
            Some(1) if recipe != readme_recipe && why.contains(&format!("`{name}`")) => {}
            Some(1) if recipe == readme_recipe && why.contains("Writing a recipe") => {}
            Some(3) if abort_explained && text.contains("righting the container") => {}
            code => panic!("{name}: exit {code:?}, and the README does not say why\n{text}"),
        }
        if !abort_explained {
            assert!(!text.contains("aborted"), "{name}\n{text}");
        }
    }
}
