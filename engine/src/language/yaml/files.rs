//! Reading a quama-dose file: a size-guarded read ([`read_text`]: at most [`MAX_FILE_BYTES`],
//! UTF-8 only), the folder walk `validate` uses, and what kind of document a tree holds.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::{parse_document, Node, NodeKind};
use crate::language::diagnostic::{closest, Diagnostic, Diagnostics, Issue, Source, Span};

/// Largest file accepted: recipes and profiles are a few kilobytes.
pub const MAX_FILE_BYTES: u64 = 1024 * 1024;

/// What a file describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DocKind {
    Recipe,
    Material,
    Container,
    Station,
}

const KIND_KEYS: &[(&str, DocKind)] = &[
    ("recipe", DocKind::Recipe),
    ("material", DocKind::Material),
    ("container", DocKind::Container),
    ("station", DocKind::Station),
];

impl DocKind {
    pub fn name(self) -> &'static str {
        match self {
            DocKind::Recipe => "recipe",
            DocKind::Material => "material",
            DocKind::Container => "container",
            DocKind::Station => "station",
        }
    }
}

/// Reading a path failed: the path is missing or unreadable (a usage or I/O error).
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct InputError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

impl From<InputError> for Diagnostics {
    fn from(e: InputError) -> Diagnostics {
        Diagnostics(vec![Diagnostic::file_level(
            &e.path,
            Issue::new("io-error", e.source.to_string()),
        )])
    }
}

/// The `*.yaml` and `*.yml` files of `paths`: files as given, folders recursively, each
/// folder's entries sorted by name so reports are stable. Symbolic links to folders are not
/// followed (no cycles).
pub fn collect_yaml_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, InputError> {
    let mut out = Vec::new();
    for p in paths {
        let meta = std::fs::metadata(p).map_err(|source| InputError { path: p.clone(), source })?;
        if meta.is_dir() {
            walk(p, &mut out)?;
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), InputError> {
    let err = |source| InputError { path: dir.to_path_buf(), source };
    let mut entries: Vec<_> =
        std::fs::read_dir(dir).map_err(err)?.collect::<Result<_, _>>().map_err(err)?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let path = e.path();
        let ty = e.file_type().map_err(|source| InputError { path: path.clone(), source })?;
        if ty.is_dir() {
            walk(&path, out)?;
        } else if matches!(path.extension().and_then(|x| x.to_str()), Some("yaml" | "yml")) {
            out.push(path);
        }
    }
    Ok(())
}

/// Reads a file as UTF-8 text of at most [`MAX_FILE_BYTES`]. Failing to read is an
/// `io-error` diagnostic; too large or not UTF-8 are problems of the file.
pub fn read_text(path: &Path) -> Result<String, Diagnostics> {
    let io = |e: std::io::Error| {
        Diagnostics::one(Diagnostic::file_level(
            path,
            Issue::new("io-error", format!("cannot read the file: {e}")),
        ))
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    decode(path, bytes)
}

/// Bytes to text, with the size and UTF-8 checks of [`read_text`].
pub fn decode(path: &Path, bytes: Vec<u8>) -> Result<String, Diagnostics> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(Diagnostics::one(Diagnostic::file_level(
            path,
            Issue::new(
                "file-too-large",
                format!(
                    "the file is larger than {} KiB; recipes and profiles are far smaller",
                    MAX_FILE_BYTES / 1024
                ),
            ),
        )));
    }
    let bytes = match bytes.strip_prefix(b"\xEF\xBB\xBF") {
        Some(rest) => rest.to_vec(),
        None => bytes,
    };
    String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let before = String::from_utf8_lossy(valid);
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        let text = String::from_utf8_lossy(e.as_bytes());
        let source = Source { path, text: &text };
        Diagnostics::one(
            source.diagnostic(
                Issue::new(
                    "not-utf8",
                    format!(
                        "the file is not UTF-8 text (invalid byte 0x{:02X})",
                        e.as_bytes()[valid.len()]
                    ),
                )
                .at(Span::new(line, column, 1))
                .help("save the file as UTF-8"),
            ),
        )
    })
}

/// Parses one YAML document into the span-keeping tree.
pub fn parse_text(text: &str) -> Result<Node, Issue> {
    parse_document(text)
}

/// The kind of document a tree holds, from its identifying key.
pub fn detect_kind(root: &Node) -> Result<DocKind, Issue> {
    let NodeKind::Map(entries) = &root.kind else {
        return Err(Issue::new("unknown-kind", format!("expected a mapping with 'recipe:', 'material:', 'container:' or 'station:', found {}", root.describe()))
            .at(root.span));
    };
    for (k, _) in entries {
        if let Some((_, kind)) = KIND_KEYS.iter().find(|(name, _)| *name == k.text) {
            return Ok(*kind);
        }
    }
    let names: Vec<&str> = KIND_KEYS.iter().map(|(n, _)| *n).collect();
    let near =
        entries.iter().find_map(|(k, _)| closest(&k.text, names.iter().copied()).map(|n| (k, n)));
    let issue = Issue::new("unknown-kind", "not a quama-dose file: it has none of the keys 'recipe', 'material', 'container', 'station'");
    Err(match near {
        Some((k, n)) => issue.at(k.span).help(format!("did you mean '{n}'?")),
        None => issue.at(root.span),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_utf8_is_located_at_the_bad_byte() {
        let d = decode(Path::new("x.yaml"), b"recipe: t\nsteps: [caf\xE9]\n".to_vec())
            .unwrap_err()
            .0
            .remove(0);
        assert_eq!(d.issue.code, "not-utf8");
        assert_eq!(d.issue.span.map(|s| (s.line, s.column)), Some((2, 12)));
    }

    #[test]
    fn large_files_are_refused_before_parsing() {
        let big = vec![b'#'; MAX_FILE_BYTES as usize + 1];
        assert_eq!(decode(Path::new("x.yaml"), big).unwrap_err().0[0].issue.code, "file-too-large");
    }

    #[test]
    fn kind_comes_from_the_identifying_key() {
        let kind = |t: &str| detect_kind(&parse_text(t).unwrap());
        assert_eq!(kind("recipe: x\nsteps: []\n"), Ok(DocKind::Recipe));
        assert_eq!(kind("container: A\n"), Ok(DocKind::Container));
        let e = kind("recpie: x\n").unwrap_err();
        assert_eq!(e.help.as_deref(), Some("did you mean 'recipe'?"));
    }
}
