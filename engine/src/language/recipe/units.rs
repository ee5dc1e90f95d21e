//! Units and quantities of the recipe language.
//!
//! A quantity is a product of numbers and parameter names followed by a unit: `15 g`,
//! `0.5 tbsp`, `15 * servings g`, `pause_s s`. Mass units (g, mg, kg) are exact; volume
//! units (ml, l, tsp, tbsp, cup) become grams through the material's density when the plan is
//! resolved; time units (s, ms, min) serve `wait`. Kitchen measures are the US customary
//! ones: tsp 4.92892 ml, tbsp 14.7868 ml, cup 236.588 ml.

use crate::language::diagnostic::{did_you_mean, Issue, Span};

/// What a unit measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Mass,
    Volume,
    Time,
}

/// A unit and its size in the base unit of its dimension (g, ml or s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unit {
    /// Canonical spelling.
    pub name: &'static str,
    pub dimension: Dimension,
    pub to_base: f64,
}

/// Every accepted spelling, with its unit. Spellings are case-sensitive except `L`/`l`
/// (`mg` and `Mg` differ by a factor of a billion; nobody means the second).
const UNITS: &[(&str, Unit)] = &[
    ("g", Unit { name: "g", dimension: Dimension::Mass, to_base: 1.0 }),
    ("gram", Unit { name: "g", dimension: Dimension::Mass, to_base: 1.0 }),
    ("grams", Unit { name: "g", dimension: Dimension::Mass, to_base: 1.0 }),
    ("mg", Unit { name: "mg", dimension: Dimension::Mass, to_base: 0.001 }),
    ("kg", Unit { name: "kg", dimension: Dimension::Mass, to_base: 1000.0 }),
    ("ml", Unit { name: "ml", dimension: Dimension::Volume, to_base: 1.0 }),
    ("mL", Unit { name: "ml", dimension: Dimension::Volume, to_base: 1.0 }),
    ("l", Unit { name: "l", dimension: Dimension::Volume, to_base: 1000.0 }),
    ("L", Unit { name: "l", dimension: Dimension::Volume, to_base: 1000.0 }),
    ("tsp", Unit { name: "tsp", dimension: Dimension::Volume, to_base: 4.928_92 }),
    ("tbsp", Unit { name: "tbsp", dimension: Dimension::Volume, to_base: 14.786_8 }),
    ("cup", Unit { name: "cup", dimension: Dimension::Volume, to_base: 236.588 }),
    ("cups", Unit { name: "cup", dimension: Dimension::Volume, to_base: 236.588 }),
    ("s", Unit { name: "s", dimension: Dimension::Time, to_base: 1.0 }),
    ("ms", Unit { name: "ms", dimension: Dimension::Time, to_base: 0.001 }),
    ("min", Unit { name: "min", dimension: Dimension::Time, to_base: 60.0 }),
];

pub fn unit(name: &str) -> Option<Unit> {
    UNITS.iter().find(|(n, _)| *n == name).map(|(_, u)| *u)
}

/// Every accepted unit spelling.
pub fn unit_names() -> impl Iterator<Item = &'static str> {
    UNITS.iter().map(|(n, _)| *n)
}

/// One factor of a quantity.
#[derive(Debug, Clone, PartialEq)]
pub enum Term {
    Number(f64),
    /// A parameter's name, resolved when the plan is built.
    Param {
        name: String,
        span: Span,
    },
}

/// A parsed quantity: factors times a unit.
#[derive(Debug, Clone, PartialEq)]
pub struct Quantity {
    pub terms: Vec<Term>,
    pub unit: Unit,
    /// The whole quantity in the file.
    pub span: Span,
}

impl Quantity {
    /// The value in the base unit (g, ml, s) given each parameter's value.
    pub fn evaluate(&self, param: impl Fn(&str) -> Option<f64>) -> Option<f64> {
        let mut v = self.unit.to_base;
        for t in &self.terms {
            v *= match t {
                Term::Number(n) => *n,
                Term::Param { name, .. } => param(name)?,
            };
        }
        Some(v)
    }
}

/// A word of a compact step or quantity, with its offset in characters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Token<'a> {
    pub text: &'a str,
    pub offset: usize,
}

impl Token<'_> {
    pub fn len(&self) -> usize {
        self.text.chars().count()
    }

    pub fn is_empty(&self) -> bool {
        self.text.is_empty()
    }
}

/// Splits on white space; `*` is a word of its own, and a number glued to a unit (`15g`)
/// becomes two words.
pub fn tokenize<'a>(text: &'a str) -> Vec<Token<'a>> {
    let mut out = Vec::new();
    let mut start: Option<(usize, usize)> = None; // (byte, char) of the word's start
    let flush = |out: &mut Vec<Token<'a>>, s: Option<(usize, usize)>, end: usize| {
        if let Some((b, c)) = s {
            split_glued(&text[b..end], c, out);
        }
    };
    for (chars, (byte, ch)) in text.char_indices().enumerate() {
        if ch.is_whitespace() || ch == '*' {
            flush(&mut out, start.take(), byte);
            if ch == '*' {
                out.push(Token { text: &text[byte..byte + 1], offset: chars });
            }
        } else if start.is_none() {
            start = Some((byte, chars));
        }
    }
    flush(&mut out, start, text.len());
    out
}

fn split_glued<'a>(word: &'a str, offset: usize, out: &mut Vec<Token<'a>>) {
    let numeric_end = word.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(word.len());
    let starts_numeric = word.starts_with(|c: char| c.is_ascii_digit() || c == '.');
    let rest = &word[numeric_end..];
    if starts_numeric
        && numeric_end > 0
        && !rest.is_empty()
        && rest.chars().all(|c| c.is_ascii_alphabetic())
    {
        out.push(Token { text: &word[..numeric_end], offset });
        out.push(Token { text: rest, offset: offset + numeric_end });
    } else {
        out.push(Token { text: word, offset });
    }
}

/// Turns token offsets into file spans: exact inside a one-line plain or quoted scalar,
/// the whole scalar otherwise.
#[derive(Debug, Clone, Copy)]
pub struct Locator {
    pub scalar: Span,
    /// Characters between the scalar's start and its text (1 for a quote), or `None` when
    /// offsets cannot be mapped (block scalars, escapes, several lines).
    pub shift: Option<usize>,
}

impl Locator {
    pub fn span(&self, offset: usize, len: usize) -> Span {
        match self.shift {
            Some(s) => self.scalar.sub(s + offset, len),
            None => self.scalar,
        }
    }

    pub fn token(&self, t: &Token<'_>) -> Span {
        self.span(t.offset, t.len())
    }

    /// Just past the last token (for "expected ... here").
    pub fn end(&self, tokens: &[Token<'_>]) -> Span {
        match tokens.last() {
            Some(t) => self.span(t.offset + t.len(), 1),
            None => self.scalar,
        }
    }
}

/// Whether a word could be a number (starts with a digit or a point).
fn numeric(t: &str) -> bool {
    t.starts_with(|c: char| c.is_ascii_digit() || c == '.')
}

fn parse_number(t: &Token<'_>, loc: &Locator) -> Result<f64, Issue> {
    let bad =
        || Issue::new("invalid-number", format!("'{}' is not a number", t.text)).at(loc.token(t));
    let v: f64 = t.text.parse().map_err(|_| bad())?;
    if !v.is_finite() {
        return Err(bad());
    }
    Ok(v)
}

/// Reads a quantity from `tokens[*pos..]`, leaving `*pos` after its unit. `is_param` says
/// which words are parameter names; `is_material` lets a missing unit be named as such.
pub fn parse_quantity(
    tokens: &[Token<'_>],
    pos: &mut usize,
    loc: &Locator,
    is_param: &dyn Fn(&str) -> bool,
    params: &[&str],
    is_material: &dyn Fn(&str) -> bool,
    what: &str,
) -> Result<Quantity, Issue> {
    let start = *pos;
    let mut terms = Vec::new();
    loop {
        let Some(t) = tokens.get(*pos) else {
            return Err(Issue::new(
                "missing-amount",
                format!("expected {what} (a number and a unit, e.g. '15 g')"),
            )
            .at(loc.end(tokens)));
        };
        if t.text.len() > 1 && t.text.starts_with('-') && numeric(&t.text[1..]) {
            return Err(Issue::new(
                "not-positive",
                format!("{what} must be positive, found '{}'", t.text),
            )
            .at(loc.token(t)));
        }
        if numeric(t.text) {
            terms.push(Term::Number(parse_number(t, loc)?));
        } else if is_param(t.text) {
            terms.push(Term::Param { name: t.text.to_string(), span: loc.token(t) });
        } else if terms.is_empty() {
            let mut issue =
                Issue::new("missing-amount", format!("expected {what}, found '{}'", t.text))
                    .at(loc.token(t));
            if let Some(h) = did_you_mean(t.text, params.iter().copied()) {
                issue = issue.help(format!("{h} (a parameter)"));
            } else {
                issue = issue.help("write a number and a unit, e.g. '15 g'");
            }
            return Err(issue);
        } else {
            return Err(Issue::new(
                "invalid-amount",
                format!("expected a number or parameter after '*', found '{}'", t.text),
            )
            .at(loc.token(t))
            .help_opt(did_you_mean(t.text, params.iter().copied())));
        }
        *pos += 1;
        match tokens.get(*pos) {
            Some(t) if t.text == "*" => *pos += 1,
            _ => break,
        }
    }
    let Some(u) = tokens.get(*pos) else {
        return Err(Issue::new("missing-unit", format!("{what} has no unit"))
            .at(loc.end(tokens))
            .help("add one of g, mg, kg, ml, l, tsp, tbsp, cup (or s, ms, min for a wait)"));
    };
    let Some(unit) = unit(u.text) else {
        let issue = if is_material(u.text) {
            Issue::new(
                "missing-unit",
                format!("{what} has no unit before the material '{}'", u.text),
            )
            .at(loc.token(u))
            .help("write e.g. '15 g milk'")
        } else {
            Issue::new("unknown-unit", format!("unknown unit '{}'", u.text)).at(loc.token(u)).help(
                did_you_mean(u.text, unit_names()).unwrap_or_else(|| {
                    "units are g, mg, kg, ml, l, tsp, tbsp, cup; s, ms, min".to_string()
                }),
            )
        };
        return Err(issue);
    };
    *pos += 1;
    let first = &tokens[start];
    let end = u.offset + u.len();
    Ok(Quantity { terms, unit, span: loc.span(first.offset, end - first.offset) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loc() -> Locator {
        Locator { scalar: Span::new(4, 5, 20), shift: Some(0) }
    }

    fn q(text: &str) -> Result<Quantity, Issue> {
        let tokens = tokenize(text);
        let mut pos = 0;
        parse_quantity(
            &tokens,
            &mut pos,
            &loc(),
            &|p| p == "servings",
            &["servings"],
            &|m| m == "milk",
            "an amount",
        )
    }

    #[test]
    fn tokens_split_on_space_star_and_glued_units() {
        let t: Vec<&str> = tokenize("pour 15g  milk*2").iter().map(|t| t.text).collect();
        assert_eq!(t, ["pour", "15", "g", "milk", "*", "2"]);
        assert_eq!(tokenize("pour 15g")[2].offset, 7);
    }

    #[test]
    fn quantities_with_parameters_and_units() {
        let v = q("15 * servings g").unwrap();
        assert_eq!(v.evaluate(|_| Some(2.0)), Some(30.0));
        assert_eq!(q("2 tbsp").unwrap().evaluate(|_| None), Some(2.0 * 14.7868));
        assert_eq!(q("500 mg").unwrap().unit.dimension, Dimension::Mass);
        assert_eq!(q("1.5 min").unwrap().evaluate(|_| None), Some(90.0));
    }

    #[test]
    fn unit_errors_point_at_the_unit_and_suggest() {
        let e = q("15 gr").unwrap_err();
        assert_eq!(e.code, "unknown-unit");
        assert_eq!(e.span.map(|s| s.column), Some(8));
        assert_eq!(e.help.as_deref(), Some("did you mean 'g'?"));
        assert_eq!(q("15 milk").unwrap_err().code, "missing-unit");
        assert_eq!(q("15").unwrap_err().code, "missing-unit");
        assert_eq!(
            q("servigns g").unwrap_err().help.as_deref(),
            Some("did you mean 'servings'? (a parameter)")
        );
        assert_eq!(q("1.2.3 g").unwrap_err().code, "invalid-number");
    }
}
