//! Diagnostics: what is wrong, in which file, at which line and column, with the offending
//! line, a caret under the field, and a suggestion.
//!
//! Readers of a document produce [`Issue`]s (a message and an optional [`Span`], no file);
//! [`Source::diagnostic`] turns them into [`Diagnostic`]s by adding the file's path and the
//! source line. Three renderings: [`Diagnostic::render_human`] (rustc-like, for people),
//! [`Diagnostic::to_json`] (for tools) and [`Diagnostic::render_github`] (GitHub Actions
//! workflow commands, so errors show up on the pull request's diff).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

/// A place in a file: 1-based line, 1-based column in characters, length in characters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Span {
    pub line: usize,
    pub column: usize,
    pub length: usize,
}

impl Span {
    pub fn new(line: usize, column: usize, length: usize) -> Span {
        Span { line: line.max(1), column: column.max(1), length: length.max(1) }
    }

    /// A span `offset` characters into this one, `length` long (inside a one-line scalar).
    pub fn sub(&self, offset: usize, length: usize) -> Span {
        Span::new(self.line, self.column + offset, length)
    }
}

/// A problem found in a document, before it is tied to a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    /// A stable kebab-case name for the kind of problem (`unknown-material`).
    pub code: &'static str,
    pub message: String,
    pub span: Option<Span>,
    /// The field's path in the document (`steps[2].material`).
    pub path: Option<String>,
    /// What to do about it (`did you mean 'milk'?`).
    pub help: Option<String>,
}

impl Issue {
    pub fn new(code: &'static str, message: impl Into<String>) -> Issue {
        Issue { code, message: message.into(), span: None, path: None, help: None }
    }

    pub fn at(mut self, span: Span) -> Issue {
        self.span = Some(span);
        self
    }

    pub fn at_path(mut self, path: impl Into<String>) -> Issue {
        self.path = Some(path.into());
        self
    }

    pub fn help(mut self, help: impl Into<String>) -> Issue {
        self.help = Some(help.into());
        self
    }

    pub fn help_opt(mut self, help: Option<String>) -> Issue {
        self.help = help;
        self
    }
}

/// `did you mean 'x'?` for the known name closest to `name`, if one is close enough.
pub fn did_you_mean<'a>(name: &str, known: impl IntoIterator<Item = &'a str>) -> Option<String> {
    closest(name, known).map(|k| format!("did you mean '{k}'?"))
}

/// The known name closest to `name` by normalised Damerau-Levenshtein similarity, when it is
/// similar enough to be a plausible typo (or one contains the other).
pub fn closest<'a>(name: &str, known: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let lower = name.to_lowercase();
    let mut best: Option<(&str, f64)> = None;
    for k in known {
        let kl = k.to_lowercase();
        let mut score = strsim::normalized_damerau_levenshtein(&lower, &kl);
        if lower.len() >= 3 && (kl.starts_with(&lower) || lower.starts_with(&kl)) {
            score = score.max(0.7);
        }
        if best.is_none_or(|(_, s)| score > s) {
            best = Some((k, score));
        }
    }
    best.filter(|(_, s)| *s >= 0.5).map(|(k, _)| k)
}

/// The text of a file being read, for turning [`Issue`]s into [`Diagnostic`]s.
pub struct Source<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Source<'_> {
    pub fn diagnostic(&self, issue: Issue) -> Diagnostic {
        let source_line = issue
            .span
            .and_then(|s| self.text.lines().nth(s.line - 1))
            .map(|l| l.trim_end_matches('\r').to_string());
        Diagnostic { file: self.path.to_path_buf(), issue, source_line }
    }

    /// Diagnostics for `issues`, in the order of their places in the file.
    pub fn diagnostics(&self, mut issues: Vec<Issue>) -> Diagnostics {
        issues.sort_by_key(|i| i.span.map(|s| (s.line, s.column)));
        Diagnostics(issues.into_iter().map(|i| self.diagnostic(i)).collect())
    }
}

/// One problem in one file.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    pub file: PathBuf,
    pub issue: Issue,
    /// The line the span points into, as written.
    pub source_line: Option<String>,
}

impl Diagnostic {
    /// A problem with a file as a whole (unreadable, too large, not UTF-8).
    pub fn file_level(file: &Path, issue: Issue) -> Diagnostic {
        Diagnostic { file: file.to_path_buf(), issue, source_line: None }
    }

    /// rustc-style text:
    ///
    /// ```text
    /// error[unknown-material]: unknown material 'mlik'
    ///   --> recipes/tea.yaml:5:16
    ///    |
    ///  5 |   - pour 15 g mlik from B
    ///    |               ^^^^
    ///    = help: did you mean 'milk'?
    /// ```
    pub fn render_human(&self) -> String {
        let i = &self.issue;
        let mut out = format!("error[{}]: {}\n", i.code, i.message);
        let file = self.file.display();
        match i.span {
            Some(s) => {
                let gutter = s.line.to_string().len();
                let pad = " ".repeat(gutter);
                out += &format!("{pad}--> {file}:{}:{}\n", s.line, s.column);
                if let Some(line) = &self.source_line {
                    let (shown, column) = window(&line.replace('\t', " "), s.column);
                    let width = shown.chars().count();
                    let start = (column - 1).min(width);
                    let len = s.length.min(width.saturating_sub(start)).max(1);
                    out += &format!("{pad} |\n{} | {shown}\n", s.line);
                    out += &format!("{pad} | {}{}\n", " ".repeat(start), "^".repeat(len));
                }
                if let Some(p) = &i.path {
                    out += &format!("{pad} = at: {p}\n");
                }
                if let Some(h) = &i.help {
                    out += &format!("{pad} = help: {h}\n");
                }
            }
            None => {
                out += &format!(" --> {file}\n");
                if let Some(p) = &i.path {
                    out += &format!("  = at: {p}\n");
                }
                if let Some(h) = &i.help {
                    out += &format!("  = help: {h}\n");
                }
            }
        }
        out
    }

    /// A GitHub Actions `::error` workflow command (one line).
    pub fn render_github(&self) -> String {
        let i = &self.issue;
        let mut props = format!("file={}", escape_property(&self.file.display().to_string()));
        if let Some(s) = i.span {
            props +=
                &format!(",line={},col={},endColumn={}", s.line, s.column, s.column + s.length);
        }
        props += &format!(",title={}", escape_property(i.code));
        let mut msg = i.message.clone();
        if let Some(h) = &i.help {
            msg += &format!(" ({h})");
        }
        format!("::error {props}::{}", escape_data(&msg))
    }

    pub fn to_json(&self) -> serde_json::Value {
        let i = &self.issue;
        serde_json::json!({
            "file": self.file.display().to_string(),
            "line": i.span.map(|s| s.line),
            "column": i.span.map(|s| s.column),
            "length": i.span.map(|s| s.length),
            "code": i.code,
            "message": i.message,
            "path": i.path,
            "help": i.help,
            "source_line": self.source_line,
        })
    }
}

/// Widest source line shown; longer ones are cut to a window around the column.
const MAX_SHOWN_CHARS: usize = 100;

/// The part of `line` to show and the column within it.
fn window(line: &str, column: usize) -> (String, usize) {
    let chars: Vec<char> = line.chars().collect();
    if chars.len() <= MAX_SHOWN_CHARS {
        return (line.to_string(), column);
    }
    let start = column.saturating_sub(MAX_SHOWN_CHARS / 2).min(chars.len() - MAX_SHOWN_CHARS);
    let mut shown: String = chars[start..start + MAX_SHOWN_CHARS].iter().collect();
    let mut column = column - start;
    if start > 0 {
        shown = format!("...{shown}");
        column += 3;
    }
    if start + MAX_SHOWN_CHARS < chars.len() {
        shown.push_str("...");
    }
    (shown, column)
}

fn escape_data(s: &str) -> String {
    s.replace('%', "%25").replace('\r', "%0D").replace('\n', "%0A")
}

fn escape_property(s: &str) -> String {
    escape_data(s).replace(':', "%3A").replace(',', "%2C")
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render_human())
    }
}

/// Every problem found, in file order; never empty when returned as an error.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Diagnostics(pub Vec<Diagnostic>);

impl Diagnostics {
    pub fn one(d: Diagnostic) -> Diagnostics {
        Diagnostics(vec![d])
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn iter(&self) -> std::slice::Iter<'_, Diagnostic> {
        self.0.iter()
    }

    pub fn extend(&mut self, other: Diagnostics) {
        self.0.extend(other.0);
    }
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (n, d) in self.0.iter().enumerate() {
            if n > 0 {
                writeln!(f)?;
            }
            f.write_str(&d.render_human())?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostics {}

impl IntoIterator for Diagnostics {
    type Item = Diagnostic;
    type IntoIter = std::vec::IntoIter<Diagnostic>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Diagnostic {
        let text = "recipe: tea\nsteps:\n  - pour 15 g mlik from B\n";
        let src = Source { path: Path::new("tea.yaml"), text };
        src.diagnostic(
            Issue::new("unknown-material", "unknown material 'mlik'")
                .at(Span::new(3, 15, 4))
                .at_path("steps[0]")
                .help("did you mean 'milk'?"),
        )
    }

    #[test]
    fn human_rendering_puts_the_caret_under_the_field() {
        let text = sample().render_human();
        let expected = "error[unknown-material]: unknown material 'mlik'\n\
                        \x20--> tea.yaml:3:15\n\
                        \x20 |\n\
                        3 |   - pour 15 g mlik from B\n\
                        \x20 |               ^^^^\n\
                        \x20 = at: steps[0]\n\
                        \x20 = help: did you mean 'milk'?\n";
        assert_eq!(text, expected);
    }

    #[test]
    fn github_rendering_escapes_and_names_the_place() {
        let mut d = sample();
        d.issue.message = "a,b: 50%\nnext".into();
        assert_eq!(
            d.render_github(),
            "::error file=tea.yaml,line=3,col=15,endColumn=19,title=unknown-material::\
             a,b: 50%25%0Anext (did you mean 'milk'?)"
        );
    }

    #[test]
    fn suggestions_find_typos_and_ignore_strangers() {
        let known = ["milk", "water", "honey", "dark-soy-sauce"];
        assert_eq!(closest("mlik", known), Some("milk"));
        assert_eq!(closest("watr", known), Some("water"));
        assert_eq!(closest("dark-soy", known), Some("dark-soy-sauce"));
        assert_eq!(closest("granite", known), None);
    }
}
