//! A serde `Deserializer` over the span-keeping [`Node`] tree, so that serde-derived types
//! (material and container profiles, station files) get errors that name the field's path and
//! point at the offending node itself.
//!
//! Each error is located by the innermost node that raised it: a wrong type at the value, an
//! unknown field at its key (with a `did you mean` from strsim), a missing field at the
//! mapping that lacks it. Scalars are typed here with the strict rules of
//! [`super::yaml`]: `no` is not a boolean, `1e3` is refused as a number, and text that YAML
//! 1.1 would read as a boolean, null or number must be quoted. Types read this way must not
//! use `#[serde(flatten)]`, `untagged` or internally tagged enums: those buffer the input and
//! lose the node; externally tagged enums (a one-key mapping, or a bare name for a unit
//! variant) keep it.

use std::fmt;

use serde::de::{self, DeserializeOwned, DeserializeSeed, IntoDeserializer, Visitor};

use super::{scalar_number, yaml11_surprise, Key, Node, NodeKind, Scalar};
use crate::language::diagnostic::{did_you_mean, Issue, Span};

/// Reads a typed value from a node.
/// Reads a typed value from a node. Unknown fields are collected all over the document
/// (they are skipped, so reading goes on); any other error stops reading and comes last.
pub fn from_node<T: DeserializeOwned>(node: &Node) -> std::result::Result<T, Vec<Issue>> {
    let sink = Sink::default();
    let result = T::deserialize(De { node, path: &Seg::Root, sink: &sink });
    let mut issues = sink.into_inner();
    match result {
        Ok(v) if issues.is_empty() => Ok(v),
        Ok(_) => Err(issues),
        Err(e) => {
            issues.push(e.into_issue());
            Err(issues)
        }
    }
}

/// Problems that do not stop reading (unknown fields).
type Sink = std::cell::RefCell<Vec<Issue>>;

/// The path to a node, as a linked list on the stack: built for free while descending,
/// rendered only when an error needs it.
#[derive(Clone, Copy)]
enum Seg<'p> {
    Root,
    Key(&'p Seg<'p>, &'p str),
    Index(&'p Seg<'p>, usize),
}

impl Seg<'_> {
    fn render(&self) -> String {
        match self {
            Seg::Root => String::new(),
            Seg::Key(parent, key) => {
                let p = parent.render();
                if p.is_empty() {
                    key.to_string()
                } else {
                    format!("{p}.{key}")
                }
            }
            Seg::Index(parent, i) => format!("{}[{i}]", parent.render()),
        }
    }
}

/// A deserialisation error, located once by the innermost node that saw it.
#[derive(Debug)]
pub struct DeError(Issue);

impl DeError {
    fn locate(mut self, span: Span, path: &Seg<'_>) -> DeError {
        if self.0.span.is_none() {
            self.0.span = Some(span);
            let p = path.render();
            if !p.is_empty() {
                self.0.path = Some(p);
            }
        }
        self
    }

    fn into_issue(self) -> Issue {
        self.0
    }

    fn new(code: &'static str, message: impl Into<String>) -> DeError {
        DeError(Issue::new(code, message))
    }
}

impl fmt::Display for DeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0.message)
    }
}

impl std::error::Error for DeError {}

fn one_of(expected: &[&str]) -> String {
    let names: Vec<String> = expected.iter().map(|e| format!("'{e}'")).collect();
    format!("expected one of {}", names.join(", "))
}

impl de::Error for DeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        DeError::new("invalid-value", msg.to_string())
    }

    fn unknown_field(field: &str, expected: &'static [&'static str]) -> Self {
        let help =
            did_you_mean(field, expected.iter().copied()).unwrap_or_else(|| one_of(expected));
        DeError(Issue::new("unknown-field", format!("unknown field '{field}'")).help(help))
    }

    fn unknown_variant(variant: &str, expected: &'static [&'static str]) -> Self {
        let help =
            did_you_mean(variant, expected.iter().copied()).unwrap_or_else(|| one_of(expected));
        DeError(Issue::new("unknown-variant", format!("unknown kind '{variant}'")).help(help))
    }

    fn missing_field(field: &'static str) -> Self {
        DeError::new("missing-field", format!("missing field '{field}'"))
    }

    fn duplicate_field(field: &'static str) -> Self {
        DeError::new("duplicate-key", format!("duplicate key '{field}'"))
    }

    fn invalid_length(len: usize, exp: &dyn de::Expected) -> Self {
        DeError::new("invalid-length", format!("expected {exp}, found {len} items"))
    }

    fn invalid_type(unexp: de::Unexpected<'_>, exp: &dyn de::Expected) -> Self {
        DeError::new("invalid-type", format!("expected {exp}, found {unexp}"))
    }
}

type Result<T> = std::result::Result<T, DeError>;

struct De<'a, 'p> {
    node: &'a Node,
    path: &'p Seg<'p>,
    sink: &'p Sink,
}

impl<'a, 'p> De<'a, 'p> {
    fn fail(&self, code: &'static str, message: impl Into<String>) -> DeError {
        DeError::new(code, message).locate(self.node.span, self.path)
    }

    fn scalar(&self, what: &str) -> Result<&'a Scalar> {
        match &self.node.kind {
            NodeKind::Scalar(s) if !s.is_null() => Ok(s),
            _ => Err(self
                .fail("invalid-type", format!("expected {what}, found {}", self.node.describe()))),
        }
    }

    fn number(&self) -> Result<f64> {
        let s = self.scalar("a number")?;
        scalar_number(s).map_err(|m| self.fail("invalid-number", m.to_string()))
    }

    fn integer(&self) -> Result<f64> {
        let v = self.number()?;
        if v.fract() != 0.0 {
            return Err(self.fail("invalid-number", format!("expected a whole number, found {v}")));
        }
        Ok(v)
    }

    fn text(&self) -> Result<&'a str> {
        let s = self.scalar("text")?;
        if let Some(what) = yaml11_surprise(s) {
            return Err(self
                .fail(
                    "ambiguous-scalar",
                    format!(
                        "'{}' is read as {what} by some YAML tools and as text by others",
                        s.text
                    ),
                )
                .with_help(format!("quote it: \"{}\"", s.text)));
        }
        Ok(&s.text)
    }

    fn locate<T>(&self, r: Result<T>) -> Result<T> {
        r.map_err(|e| e.locate(self.node.span, self.path))
    }
}

impl DeError {
    fn with_help(mut self, help: String) -> DeError {
        self.0.help = Some(help);
        self
    }
}

macro_rules! deserialize_int {
    ($($method:ident => $visit:ident as $ty:ty),* $(,)?) => {$(
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
            let v = self.integer()?;
            if v < <$ty>::MIN as f64 || v > <$ty>::MAX as f64 {
                return Err(self.fail("invalid-number", format!("{v} is out of range")));
            }
            let r = visitor.$visit(v as $ty);
            self.locate(r)
        }
    )*};
}

impl<'de, 'a, 'p> de::Deserializer<'de> for De<'a, 'p> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let r = match &self.node.kind {
            NodeKind::Map(entries) => {
                visitor.visit_map(MapDe::new(entries.iter().collect(), self.path, self.sink))
            }
            NodeKind::Seq(items) => visitor.visit_seq(SeqDe::new(items, self.path, self.sink)),
            NodeKind::Scalar(s) if s.is_null() => visitor.visit_unit(),
            NodeKind::Scalar(s) => match scalar_number(s) {
                Ok(v) => visitor.visit_f64(v),
                Err(_)
                    if s.style == super::Style::Plain
                        && (s.text == "true" || s.text == "false") =>
                {
                    visitor.visit_bool(s.text == "true")
                }
                Err(_) => visitor.visit_str(&s.text),
            },
        };
        self.locate(r)
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let s = self.scalar("true or false")?;
        let value = match (s.style, s.text.as_str()) {
            (super::Style::Plain, "true") => true,
            (super::Style::Plain, "false") => false,
            _ => {
                let lower = s.text.to_ascii_lowercase();
                let help = match lower.as_str() {
                    "yes" | "y" | "on" | "true" => "write true (YAML 1.1 spellings are refused)",
                    "no" | "n" | "off" | "false" => "write false (YAML 1.1 spellings are refused)",
                    _ => "write true or false",
                };
                return Err(self
                    .fail("invalid-bool", format!("expected true or false, found '{}'", s.text))
                    .with_help(help.into()));
            }
        };
        let r = visitor.visit_bool(value);
        self.locate(r)
    }

    deserialize_int! {
        deserialize_i8 => visit_i8 as i8,
        deserialize_i16 => visit_i16 as i16,
        deserialize_i32 => visit_i32 as i32,
        deserialize_i64 => visit_i64 as i64,
        deserialize_u8 => visit_u8 as u8,
        deserialize_u16 => visit_u16 as u16,
        deserialize_u32 => visit_u32 as u32,
        deserialize_u64 => visit_u64 as u64,
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let v = self.number()?;
        let r = visitor.visit_f32(v as f32);
        self.locate(r)
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let v = self.number()?;
        let r = visitor.visit_f64(v);
        self.locate(r)
    }

    fn deserialize_char<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_str(visitor)
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let t = self.text()?;
        let r = visitor.visit_str(t);
        self.locate(r)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_str(visitor)
    }

    fn deserialize_bytes<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(self.fail("invalid-type", "binary data is not supported"))
    }

    fn deserialize_byte_buf<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_bytes(visitor)
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let r = match &self.node.kind {
            NodeKind::Scalar(s) if s.is_null() => visitor.visit_none(),
            _ => visitor.visit_some(De { node: self.node, path: self.path, sink: self.sink }),
        };
        self.locate(r)
    }

    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        match &self.node.kind {
            NodeKind::Scalar(s) if s.is_null() => {
                let r = visitor.visit_unit();
                self.locate(r)
            }
            NodeKind::Map(entries) if entries.is_empty() => {
                let r = visitor.visit_unit();
                self.locate(r)
            }
            _ => Err(self
                .fail("invalid-type", format!("expected nothing, found {}", self.node.describe()))),
        }
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_unit(visitor)
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value> {
        let r =
            visitor.visit_newtype_struct(De { node: self.node, path: self.path, sink: self.sink });
        self.locate(r)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let NodeKind::Seq(items) = &self.node.kind else {
            return Err(self
                .fail("invalid-type", format!("expected a list, found {}", self.node.describe())));
        };
        let r = visitor.visit_seq(SeqDe::new(items, self.path, self.sink));
        self.locate(r)
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, _len: usize, visitor: V) -> Result<V::Value> {
        self.deserialize_seq(visitor)
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _len: usize,
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_seq(visitor)
    }

    fn deserialize_map<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let NodeKind::Map(entries) = &self.node.kind else {
            return Err(self.fail(
                "invalid-type",
                format!("expected a mapping, found {}", self.node.describe()),
            ));
        };
        let r = visitor.visit_map(MapDe::new(entries.iter().collect(), self.path, self.sink));
        self.locate(r)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        let NodeKind::Map(entries) = &self.node.kind else {
            return Err(self.fail(
                "invalid-type",
                format!(
                    "expected a mapping with the fields {}, found {}",
                    fields.join(", "),
                    self.node.describe()
                ),
            ));
        };
        let mut known = Vec::with_capacity(entries.len());
        for entry in entries {
            if fields.contains(&entry.0.text.as_str()) {
                known.push(entry);
            } else {
                let seg = Seg::Key(self.path, &entry.0.text);
                let e = <DeError as de::Error>::unknown_field(&entry.0.text, fields);
                self.sink.borrow_mut().push(e.locate(entry.0.span, &seg).into_issue());
            }
        }
        let r = visitor.visit_map(MapDe::new(known, self.path, self.sink));
        self.locate(r)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        let r = match &self.node.kind {
            NodeKind::Scalar(s) if !s.is_null() => visitor.visit_enum(EnumDe {
                key: None,
                name: &s.text,
                span: self.node.span,
                value: None,
                path: self.path,
                sink: self.sink,
            }),
            NodeKind::Map(entries) if entries.len() == 1 => {
                let (key, value) = &entries[0];
                visitor.visit_enum(EnumDe {
                    key: Some(key),
                    name: &key.text,
                    span: key.span,
                    value: Some(value),
                    path: self.path,
                    sink: self.sink,
                })
            }
            _ => {
                return Err(self.fail(
                    "invalid-type",
                    format!(
                        "expected exactly one of {} (a mapping with one key), found {}",
                        variants.join(", "),
                        self.node.describe()
                    ),
                ))
            }
        };
        self.locate(r)
    }

    fn deserialize_identifier<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_str(visitor)
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_unit()
    }
}

struct SeqDe<'a, 'p> {
    items: std::iter::Enumerate<std::slice::Iter<'a, Node>>,
    path: &'p Seg<'p>,
    sink: &'p Sink,
}

impl<'a, 'p> SeqDe<'a, 'p> {
    fn new(items: &'a [Node], path: &'p Seg<'p>, sink: &'p Sink) -> Self {
        SeqDe { items: items.iter().enumerate(), path, sink }
    }
}

impl<'de> de::SeqAccess<'de> for SeqDe<'_, '_> {
    type Error = DeError;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>> {
        match self.items.next() {
            None => Ok(None),
            Some((i, node)) => {
                let seg = Seg::Index(self.path, i);
                seed.deserialize(De { node, path: &seg, sink: self.sink }).map(Some)
            }
        }
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

struct MapDe<'a, 'p> {
    entries: std::vec::IntoIter<&'a (Key, Node)>,
    current: Option<&'a (Key, Node)>,
    path: &'p Seg<'p>,
    sink: &'p Sink,
}

impl<'a, 'p> MapDe<'a, 'p> {
    fn new(entries: Vec<&'a (Key, Node)>, path: &'p Seg<'p>, sink: &'p Sink) -> Self {
        MapDe { entries: entries.into_iter(), current: None, path, sink }
    }
}

impl<'de> de::MapAccess<'de> for MapDe<'_, '_> {
    type Error = DeError;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>> {
        let Some(entry) = self.entries.next() else {
            return Ok(None);
        };
        self.current = Some(entry);
        let seg = Seg::Key(self.path, &entry.0.text);
        seed.deserialize(KeyDe { key: &entry.0 })
            .map(Some)
            .map_err(|e| e.locate(entry.0.span, &seg))
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value> {
        let Some((key, node)) = self.current.take() else {
            return Err(DeError::new("invalid-value", "value without a key"));
        };
        let seg = Seg::Key(self.path, &key.text);
        seed.deserialize(De { node, path: &seg, sink: self.sink })
    }
}

/// A mapping key as a deserializer: always text.
struct KeyDe<'a> {
    key: &'a Key,
}

impl<'de> de::Deserializer<'de> for KeyDe<'_> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_str(&self.key.text)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf option unit unit_struct newtype_struct seq tuple
        tuple_struct map struct enum identifier ignored_any
    }
}

struct EnumDe<'a, 'p> {
    sink: &'p Sink,
    key: Option<&'a Key>,
    name: &'a str,
    span: Span,
    value: Option<&'a Node>,
    path: &'p Seg<'p>,
}

impl<'de, 'a, 'p> de::EnumAccess<'de> for EnumDe<'a, 'p> {
    type Error = DeError;
    type Variant = VariantDe<'a, 'p>;

    fn variant_seed<V: DeserializeSeed<'de>>(self, seed: V) -> Result<(V::Value, Self::Variant)> {
        let name: de::value::StrDeserializer<'_, DeError> = self.name.into_deserializer();
        let v = seed.deserialize(name).map_err(|e| e.locate(self.span, self.path))?;
        let _ = self.key;
        Ok((
            v,
            VariantDe {
                name: self.name,
                span: self.span,
                value: self.value,
                path: self.path,
                sink: self.sink,
            },
        ))
    }
}

struct VariantDe<'a, 'p> {
    sink: &'p Sink,
    name: &'a str,
    span: Span,
    value: Option<&'a Node>,
    path: &'p Seg<'p>,
}

impl<'a, 'p> VariantDe<'a, 'p> {
    fn value(&self, what: &str) -> Result<&'a Node> {
        self.value.ok_or_else(|| {
            DeError::new(
                "invalid-type",
                format!("'{}' needs {what}: write '{}: ...'", self.name, self.name),
            )
            .locate(self.span, self.path)
        })
    }
}

impl<'de> de::VariantAccess<'de> for VariantDe<'_, '_> {
    type Error = DeError;

    fn unit_variant(self) -> Result<()> {
        match self.value {
            None => Ok(()),
            Some(node) => {
                let seg = Seg::Key(self.path, self.name);
                de::Deserializer::deserialize_unit(
                    De { node, path: &seg, sink: self.sink },
                    de::IgnoredAny,
                )
                .map(|_| ())
            }
        }
    }

    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value> {
        let node = self.value("a value")?;
        let seg = Seg::Key(self.path, self.name);
        seed.deserialize(De { node, path: &seg, sink: self.sink })
    }

    fn tuple_variant<V: Visitor<'de>>(self, _len: usize, visitor: V) -> Result<V::Value> {
        let node = self.value("a list")?;
        let seg = Seg::Key(self.path, self.name);
        de::Deserializer::deserialize_seq(De { node, path: &seg, sink: self.sink }, visitor)
    }

    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        let node = self.value("its fields")?;
        let seg = Seg::Key(self.path, self.name);
        de::Deserializer::deserialize_struct(
            De { node, path: &seg, sink: self.sink },
            "",
            fields,
            visitor,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::language::yaml::parse_document;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        kp: f64,
        #[serde(default)]
        enabled: bool,
        name: Option<String>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields, rename_all = "snake_case")]
    enum Backend {
        Socketcan,
        Tcp(String),
        Serial { port: String, baud: u32 },
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Doc {
        gains: Gains,
        backends: Vec<Backend>,
    }

    fn read(text: &str) -> std::result::Result<Doc, Issue> {
        from_node(&parse_document(text).unwrap()).map_err(|mut v| v.remove(0))
    }

    #[test]
    fn unknown_fields_are_all_reported_and_reading_goes_on() {
        let issues = from_node::<Doc>(
            &parse_document(
                "gains: {kpp: 1, kp: 2, colour: red}
backends: [socketcan]
extra: 1
",
            )
            .unwrap(),
        )
        .unwrap_err();
        let paths: Vec<_> = issues.iter().map(|i| i.path.as_deref().unwrap()).collect();
        assert_eq!(paths, ["extra", "gains.kpp", "gains.colour"]);
    }

    #[test]
    fn reads_structs_and_enums() {
        let doc = read(
            "gains: {kp: 2.5, enabled: true}\nbackends:\n  - socketcan\n  - tcp: \"host:4001\"\n  - serial: {port: /dev/ttyUSB0, baud: 9600}\n",
        )
        .unwrap();
        assert_eq!(doc.gains, Gains { kp: 2.5, enabled: true, name: None });
        assert_eq!(doc.backends[2], Backend::Serial { port: "/dev/ttyUSB0".into(), baud: 9600 });
    }

    #[test]
    fn wrong_type_points_at_the_value_inside_an_enum_variant() {
        let err = read("gains: {kp: 1}\nbackends:\n  - socketcan\n  - serial:\n      port: a\n      baud: fast\n").unwrap_err();
        assert_eq!(err.span.map(|s| (s.line, s.column)), Some((6, 13)));
        assert_eq!(err.path.as_deref(), Some("backends[1].serial.baud"));
        assert!(err.message.contains("'fast'"), "{}", err.message);
    }

    #[test]
    fn unknown_field_points_at_the_key_and_suggests() {
        let err = read("gains:\n  kpp: 1\nbackends: []\n").unwrap_err();
        assert_eq!(err.code, "unknown-field");
        assert_eq!(err.span.map(|s| (s.line, s.column)), Some((2, 3)));
        assert_eq!(err.help.as_deref(), Some("did you mean 'kp'?"));
        let err = read("gains: {kp: 1}\nbackends: [socketcann]\n").unwrap_err();
        assert_eq!(err.code, "unknown-variant");
        assert_eq!(err.help.as_deref(), Some("did you mean 'socketcan'?"));
    }

    #[test]
    fn missing_field_points_at_the_mapping() {
        let err = read("gains:\n  enabled: true\nbackends: []\n").unwrap_err();
        assert_eq!(err.code, "missing-field");
        assert_eq!(err.span.unwrap().line, 2);
        assert_eq!(err.path.as_deref(), Some("gains"));
    }

    #[test]
    fn yaml11_booleans_and_ambiguous_text_are_refused() {
        let err = read("gains: {kp: 1, enabled: yes}\nbackends: []\n").unwrap_err();
        assert_eq!(err.code, "invalid-bool");
        let err = read("gains: {kp: 1, name: no}\nbackends: []\n").unwrap_err();
        assert_eq!(err.code, "ambiguous-scalar");
        assert_eq!(err.help.as_deref(), Some("quote it: \"no\""));
        let err = read("gains: {kp: 1e3}\nbackends: []\n").unwrap_err();
        assert_eq!(err.code, "invalid-number");
        assert!(read("gains: {kp: 1, name: \"no\"}\nbackends: []\n").is_ok());
    }
}
