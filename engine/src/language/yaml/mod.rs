//! A span-keeping YAML reader: one document in, a [`Node`] tree out, every node with the line
//! and column where it starts.
//!
//! serde_yaml loses positions inside tagged enums and gives none for duplicate keys, so files
//! are read once with `saphyr-parser` (an event parser that reports a [`Span`] for every
//! event) into this small tree, and everything after works on the tree. The builder is an
//! explicit stack, never recursive, so hostile input is bounded by the limits below rather than
//! by the thread's stack:
//!
//! - nesting deeper than [`MAX_DEPTH`] is an error;
//! - aliases are expanded, but the whole tree may hold at most [`MAX_NODES`] nodes after
//!   expansion, so an alias bomb ("billion laughs") stops after a few levels with an error;
//! - duplicate keys, non-scalar keys, YAML 1.1 merge keys (`<<`) and tags other than `!!str`
//!   are errors; so is a second document in the stream.
//!
//! Scalars stay text: what a scalar means (number, boolean, name) is decided by whoever reads
//! the field, with the strict rules of [`scalar_number`] and [`yaml11_surprise`], so a plain
//! `no` never silently becomes `false` and `1e3` never silently becomes a string.

pub mod de;
mod files;

pub use files::{
    collect_yaml_files, decode, detect_kind, parse_text, read_text, DocKind, InputError,
    MAX_FILE_BYTES,
};

use saphyr_parser::{Event, Parser, ScalarStyle, Span as YSpan};

use crate::language::diagnostic::{Issue, Span};

/// Deepest nesting of mappings and sequences a file may have.
pub const MAX_DEPTH: usize = 64;
/// Most nodes a document may expand to, aliases included.
pub const MAX_NODES: usize = 100_000;

/// How a scalar was written; quoted scalars are never read as numbers or booleans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    Plain,
    Quoted,
    Block,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scalar {
    pub text: String,
    pub style: Style,
}

impl Scalar {
    /// Plain `~`, `null` or nothing at all: YAML's null.
    pub fn is_null(&self) -> bool {
        self.style == Style::Plain
            && matches!(self.text.as_str(), "" | "~" | "null" | "Null" | "NULL")
    }
}

/// A mapping key: always a scalar, kept as text.
#[derive(Debug, Clone, PartialEq)]
pub struct Key {
    pub text: String,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum NodeKind {
    Scalar(Scalar),
    Seq(Vec<Node>),
    Map(Vec<(Key, Node)>),
}

/// One YAML node and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub span: Span,
    pub kind: NodeKind,
}

impl Node {
    /// The value under `key` of a mapping node, with its key.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.kind {
            NodeKind::Map(entries) => entries.iter().find(|(k, _)| k.text == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The key node named `key` of a mapping.
    pub fn key(&self, key: &str) -> Option<&Key> {
        match &self.kind {
            NodeKind::Map(entries) => entries.iter().find(|(k, _)| k.text == key).map(|(k, _)| k),
            _ => None,
        }
    }

    /// Follows a path of mapping keys and sequence indices (as decimal text).
    pub fn lookup(&self, path: &[&str]) -> Option<&Node> {
        let mut node = self;
        for part in path {
            node = match &node.kind {
                NodeKind::Map(_) => node.get(part)?,
                NodeKind::Seq(items) => items.get(part.parse::<usize>().ok()?)?,
                NodeKind::Scalar(_) => return None,
            };
        }
        Some(node)
    }

    pub fn as_scalar(&self) -> Option<&Scalar> {
        match &self.kind {
            NodeKind::Scalar(s) => Some(s),
            _ => None,
        }
    }

    /// "a mapping", "a list", "text 'x'": for messages.
    pub fn describe(&self) -> String {
        match &self.kind {
            NodeKind::Map(_) => "a mapping".into(),
            NodeKind::Seq(_) => "a list".into(),
            NodeKind::Scalar(s) if s.is_null() => "nothing (null)".into(),
            NodeKind::Scalar(s) => format!("'{}'", s.text),
        }
    }

    fn count(&self) -> usize {
        match &self.kind {
            NodeKind::Scalar(_) => 1,
            NodeKind::Seq(items) => 1 + items.iter().map(Node::count).sum::<usize>(),
            NodeKind::Map(entries) => 1 + entries.iter().map(|(_, v)| 1 + v.count()).sum::<usize>(),
        }
    }
}

fn span_of(span: &YSpan) -> Span {
    let start = span.start;
    let end = span.end;
    let len = if end.line() == start.line() && end.col() > start.col() {
        end.col() - start.col()
    } else {
        1
    };
    Span::new(start.line(), start.col() + 1, len)
}

fn issue(span: Span, code: &'static str, message: impl Into<String>) -> Issue {
    Issue::new(code, message).at(span)
}

/// A container being built.
enum Open {
    Seq { span: Span, items: Vec<Node>, anchor: usize },
    Map { span: Span, entries: Vec<(Key, Node)>, pending_key: Option<Key>, anchor: usize },
}

struct Builder {
    stack: Vec<Open>,
    anchors: Vec<(usize, Node)>,
    nodes: usize,
    root: Option<Node>,
}

impl Builder {
    /// Adds a finished node to the innermost open container (or makes it the root).
    fn push(&mut self, node: Node, anchor: usize) -> Result<(), Issue> {
        if anchor != 0 {
            self.anchors.push((anchor, node.clone()));
        }
        match self.stack.last_mut() {
            None => {
                self.root = Some(node);
                Ok(())
            }
            Some(Open::Seq { items, .. }) => {
                items.push(node);
                Ok(())
            }
            Some(Open::Map { entries, pending_key, .. }) => match pending_key.take() {
                Some(key) => {
                    entries.push((key, node));
                    Ok(())
                }
                None => {
                    let NodeKind::Scalar(s) = node.kind else {
                        return Err(issue(
                            node.span,
                            "complex-key",
                            "a mapping key must be plain text, not a list or mapping",
                        ));
                    };
                    if s.text == "<<" && s.style == Style::Plain {
                        return Err(issue(
                            node.span,
                            "merge-key",
                            "merge keys ('<<') are a YAML 1.1 feature and are not supported; \
                             write the fields out",
                        ));
                    }
                    if let Some((first, _)) = entries.iter().find(|(k, _)| k.text == s.text) {
                        return Err(issue(
                            node.span,
                            "duplicate-key",
                            format!(
                                "duplicate key '{}' (first given at line {}, column {})",
                                s.text, first.span.line, first.span.column
                            ),
                        ));
                    }
                    *pending_key = Some(Key { text: s.text, span: node.span });
                    Ok(())
                }
            },
        }
    }

    fn count(&mut self, n: usize, span: Span) -> Result<(), Issue> {
        self.nodes += n;
        if self.nodes > MAX_NODES {
            return Err(issue(
                span,
                "too-many-nodes",
                format!(
                    "the document expands to more than {MAX_NODES} nodes (an alias expansion \
                     bomb?); recipes and profiles are far smaller"
                ),
            ));
        }
        Ok(())
    }

    fn open(&mut self, open: Open, span: Span) -> Result<(), Issue> {
        if self.stack.len() >= MAX_DEPTH {
            return Err(issue(
                span,
                "too-deep",
                format!("nesting deeper than {MAX_DEPTH} levels; recipes and profiles are flat"),
            ));
        }
        self.count(1, span)?;
        self.stack.push(open);
        Ok(())
    }
}

/// Reads one YAML document into a [`Node`] tree.
pub fn parse_document(text: &str) -> Result<Node, Issue> {
    let mut b = Builder { stack: Vec::new(), anchors: Vec::new(), nodes: 0, root: None };
    let mut documents = 0usize;
    for event in Parser::new_from_str(text) {
        let (event, yspan) = event.map_err(|e| {
            let m = e.marker();
            if e.info().contains("recursion limit") {
                return issue(
                    Span::new(m.line(), m.col() + 1, 1),
                    "too-deep",
                    format!(
                        "nesting deeper than {MAX_DEPTH} levels; recipes and profiles are flat"
                    ),
                );
            }
            issue(
                Span::new(m.line(), m.col() + 1, 1),
                "yaml-syntax",
                format!("YAML syntax error: {}", e.info()),
            )
        })?;
        let span = span_of(&yspan);
        match event {
            Event::DocumentStart(_) => {
                documents += 1;
                if documents > 1 {
                    return Err(issue(
                        span,
                        "multiple-documents",
                        "a second YAML document ('---'); put one recipe or profile in each file",
                    ));
                }
            }
            Event::Scalar(value, style, anchor, tag) => {
                let style = match style {
                    ScalarStyle::Plain => Style::Plain,
                    ScalarStyle::SingleQuoted | ScalarStyle::DoubleQuoted => Style::Quoted,
                    _ => Style::Block,
                };
                let style = match tag {
                    None => style,
                    Some(tag) if tag.handle == "tag:yaml.org,2002:" && tag.suffix == "str" => {
                        Style::Quoted
                    }
                    Some(tag) => {
                        return Err(issue(
                            span,
                            "yaml-tag",
                            format!(
                                "YAML tag '{}{}' is not supported; write the value plainly \
                                 (quote it to make it text)",
                                tag.handle, tag.suffix
                            ),
                        ))
                    }
                };
                b.count(1, span)?;
                let node = Node {
                    span,
                    kind: NodeKind::Scalar(Scalar { text: value.into_owned(), style }),
                };
                b.push(node, anchor)?;
            }
            Event::SequenceStart(anchor, tag) => {
                reject_tag(tag.is_some(), span)?;
                b.open(Open::Seq { span, items: Vec::new(), anchor }, span)?;
            }
            Event::MappingStart(anchor, tag) => {
                reject_tag(tag.is_some(), span)?;
                b.open(Open::Map { span, entries: Vec::new(), pending_key: None, anchor }, span)?;
            }
            Event::SequenceEnd | Event::MappingEnd => {
                let (node, anchor) = match b.stack.pop() {
                    Some(Open::Seq { span, items, anchor }) => {
                        (Node { span, kind: NodeKind::Seq(items) }, anchor)
                    }
                    Some(Open::Map { span, entries, anchor, .. }) => {
                        (Node { span, kind: NodeKind::Map(entries) }, anchor)
                    }
                    None => return Err(issue(span, "yaml-syntax", "unbalanced YAML structure")),
                };
                b.push(node, anchor)?;
            }
            Event::Alias(id) => {
                let Some(target) = b.anchors.iter().rev().find(|(a, _)| *a == id).map(|(_, n)| n)
                else {
                    return Err(issue(span, "yaml-alias", "alias to an unknown anchor"));
                };
                let n = target.count();
                let node = if b.nodes + n <= MAX_NODES { Some(target.clone()) } else { None };
                b.count(n, span)?;
                let Some(node) = node else {
                    return Err(issue(span, "too-many-nodes", "alias expansion too large"));
                };
                b.push(node, 0)?;
            }
            Event::StreamStart | Event::StreamEnd | Event::DocumentEnd | Event::Nothing => {}
        }
    }
    b.root.ok_or_else(|| issue(Span::new(1, 1, 1), "empty-file", "the file holds no YAML document"))
}

fn reject_tag(tagged: bool, span: Span) -> Result<(), Issue> {
    if tagged {
        return Err(issue(span, "yaml-tag", "YAML tags on lists and mappings are not supported"));
    }
    Ok(())
}

/// Why a plain scalar must be quoted: YAML 1.1 tools (PyYAML, older serde_yaml) read it as a
/// boolean, null or number where YAML 1.2 tools read text, or the other way round. `None`
/// when the scalar means the same everywhere.
pub fn yaml11_surprise(s: &Scalar) -> Option<&'static str> {
    if s.style != Style::Plain {
        return None;
    }
    let t = s.text.as_str();
    let lower = t.to_ascii_lowercase();
    if matches!(lower.as_str(), "y" | "n" | "yes" | "no" | "on" | "off" | "true" | "false") {
        return Some("a boolean");
    }
    if matches!(lower.as_str(), "~" | "null" | "") {
        return Some("null");
    }
    if looks_numeric(t) {
        return Some("a number");
    }
    None
}

/// Whether YAML 1.1 or 1.2 reads the plain text as a number (ints with `_`, hex, octal,
/// sexagesimal `1:30`, floats with or without exponent, `.inf`, `.nan`).
fn looks_numeric(t: &str) -> bool {
    let body = t.strip_prefix(['+', '-']).unwrap_or(t);
    if !body.starts_with(|c: char| c.is_ascii_digit() || c == '.') {
        return false;
    }
    let lower = body.to_ascii_lowercase();
    if matches!(lower.as_str(), ".inf" | ".nan") {
        return true;
    }
    let digits_in =
        |x: &str, radix: u32| !x.is_empty() && x.chars().all(|c| c.is_digit(radix) || c == '_');
    if let Some(h) = lower.strip_prefix("0x") {
        return digits_in(h, 16);
    }
    if let Some(o) = lower.strip_prefix("0o") {
        return digits_in(o, 8);
    }
    if let Some(b) = lower.strip_prefix("0b") {
        return digits_in(b, 2);
    }
    if body.contains(':') {
        return body.split(':').all(|p| {
            !p.is_empty() && p.chars().all(|c| c.is_ascii_digit() || c == '.' || c == '_')
        });
    }
    let cleaned: String = body.chars().filter(|&c| c != '_').collect();
    cleaned.chars().all(|c| c.is_ascii_digit() || ".eE+-".contains(c))
        && cleaned.parse::<f64>().is_ok()
}

/// Why a scalar is not a number; the message says how to write it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum NumberError {
    #[error("expected a number, found the quoted text '{text}'; remove the quotes")]
    Quoted { text: String },
    #[error("'{text}' is not a finite number")]
    NotFinite { text: String },
    #[error("expected a number, found {}", describe_text(.text))]
    NotANumber { text: String },
    #[error("'{text}' has a leading zero, which YAML 1.1 reads as octal; write it without")]
    LeadingZero { text: String },
    #[error(
        "'{text}' is a number in YAML 1.2 but text in YAML 1.1; write it with a decimal \
         point ('{int}.0e{exp}') or in full"
    )]
    Yaml11Exponent { text: String, int: String, exp: String },
}

/// Why a scalar is not a number under the strict rules: decimal digits with an optional
/// fraction, and an exponent only after a fraction (`1.5e3`), because `1e3` is a number to
/// YAML 1.2 but text to YAML 1.1. Octal, hex, `1_000`, `.inf` and `.nan` are refused.
pub fn scalar_number(s: &Scalar) -> Result<f64, NumberError> {
    let t = s.text.trim();
    if s.style == Style::Quoted {
        return Err(NumberError::Quoted { text: t.to_string() });
    }
    let lower = t.to_ascii_lowercase();
    if matches!(lower.trim_start_matches(['+', '-']), ".inf" | ".nan") {
        return Err(NumberError::NotFinite { text: t.to_string() });
    }
    let body = t.strip_prefix(['+', '-']).unwrap_or(t);
    let (mantissa, exponent) = match body.find(['e', 'E']) {
        Some(i) => (&body[..i], Some(&body[i + 1..])),
        None => (body, None),
    };
    let (int, frac) = match mantissa.split_once('.') {
        Some((i, f)) => (i, Some(f)),
        None => (mantissa, None),
    };
    let digits = |x: &str| !x.is_empty() && x.bytes().all(|c| c.is_ascii_digit());
    let int_ok = digits(int) || (int.is_empty() && frac.is_some_and(digits));
    let frac_ok = frac.is_none_or(|f| f.is_empty() || digits(f));
    if !int_ok || !frac_ok {
        return Err(NumberError::NotANumber { text: t.to_string() });
    }
    if int.len() > 1 && int.starts_with('0') {
        return Err(NumberError::LeadingZero { text: t.to_string() });
    }
    if let Some(exp) = exponent {
        let exp_digits = exp.strip_prefix(['+', '-']).unwrap_or(exp);
        if !digits(exp_digits) {
            return Err(NumberError::NotANumber { text: t.to_string() });
        }
        if frac.is_none() {
            return Err(NumberError::Yaml11Exponent {
                text: t.to_string(),
                int: int.to_string(),
                exp: exp.to_string(),
            });
        }
    }
    let value: f64 = t.parse().map_err(|_| NumberError::NotANumber { text: t.to_string() })?;
    if !value.is_finite() {
        return Err(NumberError::NotFinite { text: t.to_string() });
    }
    Ok(value)
}

fn describe_text(t: &str) -> String {
    if t.is_empty() {
        "nothing".into()
    } else {
        format!("'{t}'")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain(t: &str) -> Scalar {
        Scalar { text: t.into(), style: Style::Plain }
    }

    #[test]
    fn keeps_line_and_column_of_each_node() {
        let doc = parse_document("a: 1\nlist:\n  - x\n  - {k: v}\n").unwrap();
        let x = doc.lookup(&["list", "0"]).unwrap();
        assert_eq!((x.span.line, x.span.column), (3, 5));
        let v = doc.lookup(&["list", "1", "k"]).unwrap();
        assert_eq!((v.span.line, v.span.column), (4, 9));
        assert_eq!(doc.key("list").unwrap().span.line, 2);
    }

    #[test]
    fn duplicate_key_points_at_second_and_names_first() {
        let err = parse_document("a: 1\nb: 2\na: 3\n").unwrap_err();
        assert_eq!(err.code, "duplicate-key");
        assert_eq!(err.span.unwrap().line, 3);
        assert!(err.message.contains("line 1"), "{}", err.message);
    }

    #[test]
    fn alias_bomb_stops_with_an_error() {
        let mut text = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x]\n");
        for i in 1..12 {
            let p = i - 1;
            text.push_str(&format!(
                "a{i}: &a{i} [*a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}]\n"
            ));
        }
        let err = parse_document(&text).unwrap_err();
        assert_eq!(err.code, "too-many-nodes");
    }

    #[test]
    fn small_aliases_expand() {
        let doc = parse_document("base: &b {x: 1}\ncopy: *b\n").unwrap();
        assert_eq!(doc.lookup(&["copy", "x"]).unwrap().as_scalar().unwrap().text, "1");
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let text = "[".repeat(100_000);
        let err = parse_document(&text).unwrap_err();
        assert_eq!(err.code, "too-deep");
        let block: String = (0..200).map(|i| format!("{}k:\n", " ".repeat(i))).collect();
        assert_eq!(parse_document(&block).unwrap_err().code, "too-deep");
    }

    #[test]
    fn merge_keys_tags_and_second_documents_are_refused() {
        assert_eq!(parse_document("a: &x {b: 1}\nc: {<<: *x}\n").unwrap_err().code, "merge-key");
        assert_eq!(parse_document("a: !!int 3\n").unwrap_err().code, "yaml-tag");
        assert_eq!(parse_document("a: 1\n---\nb: 2\n").unwrap_err().code, "multiple-documents");
        assert_eq!(parse_document("").unwrap_err().code, "empty-file");
        assert_eq!(
            parse_document("a: !!str 3\n").unwrap().get("a").unwrap().as_scalar().unwrap().style,
            Style::Quoted
        );
    }

    #[test]
    fn strict_numbers() {
        assert_eq!(scalar_number(&plain("15")), Ok(15.0));
        assert_eq!(scalar_number(&plain("-0.25")), Ok(-0.25));
        assert_eq!(scalar_number(&plain(".5")), Ok(0.5));
        assert_eq!(scalar_number(&plain("1.5e3")), Ok(1500.0));
        assert!(scalar_number(&plain("1e3")).unwrap_err().to_string().contains("YAML 1.1"));
        assert!(scalar_number(&plain("012")).unwrap_err().to_string().contains("octal"));
        assert!(scalar_number(&plain(".inf")).unwrap_err().to_string().contains("finite"));
        assert!(scalar_number(&plain("0x1F")).is_err());
        assert!(scalar_number(&plain("1_000")).is_err());
        assert!(scalar_number(&plain("fast")).unwrap_err().to_string().contains("'fast'"));
        let quoted = Scalar { text: "3".into(), style: Style::Quoted };
        assert!(scalar_number(&quoted).is_err());
    }

    #[test]
    fn yaml11_surprises() {
        assert_eq!(yaml11_surprise(&plain("no")), Some("a boolean"));
        assert_eq!(yaml11_surprise(&plain("On")), Some("a boolean"));
        assert_eq!(yaml11_surprise(&plain("1e3")), Some("a number"));
        assert_eq!(yaml11_surprise(&plain("1:30")), Some("a number"));
        assert_eq!(yaml11_surprise(&plain("milk")), None);
        assert_eq!(yaml11_surprise(&plain("A")), None);
        assert_eq!(yaml11_surprise(&plain("192.168.1.200")), None);
        assert_eq!(yaml11_surprise(&plain("0x1F")), Some("a number"));
        assert_eq!(yaml11_surprise(&plain("1.10")), Some("a number"));
        assert_eq!(yaml11_surprise(&Scalar { text: "no".into(), style: Style::Quoted }), None);
    }
}
