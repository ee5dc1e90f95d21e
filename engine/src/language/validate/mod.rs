//! `validate`: checks recipe, profile and station files and reports every problem of every
//! file.
//!
//! A file's kind comes from its first identifying key: `recipe:`, `material:`, `container:`
//! or `station:`. Each file is read with guards against hostile input ([`read_text`]: at most
//! [`MAX_FILE_BYTES`], UTF-8 only), parsed once into the span-keeping tree ([`yaml`]), read
//! into typed values (recipes by [`crate::language::recipe`], the others through [`de`]), then checked
//! against the profile library. A recipe is judged on its own ([`check_standalone`]: right
//! for some station) unless a station is given; then it is resolved exactly as `run` would
//! resolve it on that station, with its parameters' defaults.

pub mod schema;

use std::path::{Path, PathBuf};

use crate::language::diagnostic::{Diagnostic, Issue, Source};
use crate::language::plan::{check_standalone, resolve};
use crate::language::profile::ProfileLibrary;
use crate::language::recipe::read_recipe;
use crate::language::station_file::StationFile;
use crate::language::yaml::{
    collect_yaml_files, detect_kind, parse_text, read_text, DocKind, InputError,
};

/// What `validate` checks each recipe against.
pub struct ValidateContext<'a> {
    pub library: &'a ProfileLibrary,
    /// The station recipes are bound to; `None` judges each recipe on its own.
    pub station: Option<&'a StationFile>,
}

/// The outcome for one file.
#[derive(Debug, Clone)]
pub struct FileReport {
    pub path: PathBuf,
    pub kind: Option<DocKind>,
    pub diagnostics: Vec<Diagnostic>,
}

impl FileReport {
    /// The file could not be read at all (exit status 2, not 1).
    pub fn io_failed(&self) -> bool {
        self.diagnostics.iter().any(|d| d.issue.code == "io-error")
    }
}

/// The outcome for all files.
#[derive(Debug, Clone, Default)]
pub struct ValidationReport {
    pub files: Vec<FileReport>,
}

impl ValidationReport {
    pub fn invalid_files(&self) -> usize {
        self.files.iter().filter(|f| !f.diagnostics.is_empty()).count()
    }

    pub fn diagnostics(&self) -> impl Iterator<Item = &Diagnostic> {
        self.files.iter().flat_map(|f| f.diagnostics.iter())
    }

    /// 0 when every file is valid, 1 when some file is invalid, 2 when one could not be read.
    pub fn exit_code(&self) -> u8 {
        if self.files.iter().any(FileReport::io_failed) {
            2
        } else if self.invalid_files() > 0 {
            1
        } else {
            0
        }
    }
}

/// Validates every file under `paths`.
pub fn validate_paths(
    paths: &[PathBuf],
    ctx: &ValidateContext<'_>,
) -> Result<ValidationReport, InputError> {
    let files = collect_yaml_files(paths)?;
    tracing::debug!(files = files.len(), "validating");
    let mut report = ValidationReport::default();
    for path in files {
        let file = match read_text(&path) {
            Ok(text) => validate_text(&path, &text, ctx),
            Err(d) => FileReport { path: path.clone(), kind: None, diagnostics: d.0 },
        };
        report.files.push(file);
    }
    Ok(report)
}

/// Validates one file's text.
pub fn validate_text(path: &Path, text: &str, ctx: &ValidateContext<'_>) -> FileReport {
    let source = Source { path, text };
    let (kind, issues) = check_document(text, ctx);
    FileReport { path: path.to_path_buf(), kind, diagnostics: source.diagnostics(issues).0 }
}

fn check_document(text: &str, ctx: &ValidateContext<'_>) -> (Option<DocKind>, Vec<Issue>) {
    let root = match parse_text(text) {
        Ok(r) => r,
        Err(i) => return (None, vec![i]),
    };
    let kind = match detect_kind(&root) {
        Ok(k) => k,
        Err(i) => return (None, vec![i]),
    };
    let issues = match kind {
        DocKind::Recipe => {
            let is_material = |m: &str| ctx.library.material(m).is_some();
            let (recipe, mut issues) = read_recipe(&root, &is_material);
            if let Some(recipe) = recipe {
                issues.extend(match ctx.station {
                    Some(station) => {
                        resolve(&recipe, &[], ctx.library, station).err().unwrap_or_default()
                    }
                    None => check_standalone(&recipe, &[], ctx.library),
                });
            }
            issues
        }
        DocKind::Material => ProfileLibrary::check_material_node(&root).err().unwrap_or_default(),
        DocKind::Container => ProfileLibrary::check_container_node(&root).err().unwrap_or_default(),
        DocKind::Station => match StationFile::read_node(&root) {
            Ok((s, mut issues)) => {
                issues.extend(s.check(&root, ctx.library).err().unwrap_or_default());
                issues
            }
            Err(i) => i,
        },
    };
    (Some(kind), issues)
}
