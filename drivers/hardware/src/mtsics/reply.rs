//! Parsing one MT-SICS reply line into a [`Reply`], as a pure function.
//!
//! A reply is `<id> <status> [body]`, or a bare whole-line error `ES`, `ET`, `EL`. Fields
//! are split on white space rather than by column, because the weight is right-aligned in a
//! field whose width varies by model. The body is a weight (`<value> <unit>`), quoted text
//! (`I2 A "XS204 Excellence 220.0090 g"`), bare tokens, or nothing (`Z A`). The parser knows
//! nothing of which command was sent: the client decides whether a reply fits its command,
//! which is where the deviations of emulators (`SI S ...` for `S S ...`) are tolerated.

use super::error::MtSicsError;

/// The status token of a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// `S`: stable weight, or a command executed under stable conditions.
    Stable,
    /// `D`: dynamic (not yet stable).
    Dynamic,
    /// `A`: command executed.
    Done,
    /// `B`: more lines follow.
    More,
    /// `I`: understood but not executable now.
    Busy,
    /// `L`: parameter rejected.
    BadParameter,
    /// `+`: overload (or above the zero range).
    Overload,
    /// `-`: underload (or below the zero range).
    Underload,
}

impl Status {
    fn from_token(token: &str) -> Option<Status> {
        Some(match token {
            "S" => Status::Stable,
            "D" => Status::Dynamic,
            "A" => Status::Done,
            "B" => Status::More,
            "I" => Status::Busy,
            "L" => Status::BadParameter,
            "+" => Status::Overload,
            "-" => Status::Underload,
            _ => return None,
        })
    }

    /// The letter on the wire.
    pub fn letter(self) -> char {
        match self {
            Status::Stable => 'S',
            Status::Dynamic => 'D',
            Status::Done => 'A',
            Status::More => 'B',
            Status::Busy => 'I',
            Status::BadParameter => 'L',
            Status::Overload => '+',
            Status::Underload => '-',
        }
    }
}

/// A whole-line error reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineError {
    /// `ES`: syntax error, command not recognised.
    Syntax,
    /// `ET`: transmission error.
    Transmission,
    /// `EL`: logical error.
    Logical,
}

/// What follows the status token.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    Empty,
    /// A number and its unit, as sent (not yet converted).
    Weight {
        value: f64,
        unit: String,
    },
    /// Quoted strings without their quotes, or bare tokens when nothing is quoted.
    Text(Vec<String>),
}

/// One parsed reply line.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    Error(LineError),
    Response { id: String, status: Status, body: Body },
}

/// Parses one line (terminator already removed).
pub fn parse_reply(line: &str) -> Result<Reply, MtSicsError> {
    let malformed =
        |reason: &str| MtSicsError::Malformed { line: line.into(), reason: reason.into() };
    let trimmed = line.trim();
    let (id, rest) = split_token(trimmed);
    match id {
        "" => return Err(malformed("empty line")),
        "ES" | "ET" | "EL" if rest.is_empty() => {
            return Ok(Reply::Error(match id {
                "ES" => LineError::Syntax,
                "ET" => LineError::Transmission,
                _ => LineError::Logical,
            }))
        }
        _ => {}
    }
    if !is_identifier(id) {
        return Err(malformed("reply identifier is not a command name"));
    }
    let (status_token, rest) = split_token(rest);
    if status_token.is_empty() {
        return Err(malformed("no status after the identifier"));
    }
    let status = Status::from_token(status_token).ok_or_else(|| malformed("unknown status"))?;
    let body = parse_body(rest).map_err(|reason| malformed(&reason.to_string()))?;
    if matches!(status, Status::Stable | Status::Dynamic) && matches!(body, Body::Text(_)) {
        return Err(malformed("a stable or dynamic reply carries a weight or nothing"));
    }
    Ok(Reply::Response { id: id.to_string(), status, body })
}

/// Converts a weight in `unit` to grams; `None` for a unit this client does not know.
pub fn to_grams(value: f64, unit: &str) -> Option<f64> {
    let grams_per_unit = match unit {
        "g" => 1.0,
        "mg" => 1e-3,
        "kg" => 1e3,
        "ct" => 0.2,
        "lb" => 453.592_37,
        "oz" => 28.349_523_125,
        _ => return None,
    };
    Some(value * grams_per_unit)
}

fn split_token(text: &str) -> (&str, &str) {
    let text = text.trim_start();
    match text.find(char::is_whitespace) {
        Some(end) => (&text[..end], text[end..].trim_start()),
        None => (text, ""),
    }
}

fn is_identifier(token: &str) -> bool {
    token == "@"
        || (token.len() <= 8
            && token.starts_with(|c: char| c.is_ascii_uppercase())
            && token.chars().all(|c| c.is_ascii_uppercase() || c.is_ascii_digit()))
}

/// Why a reply's body is not one a balance would send; becomes [`MtSicsError::Malformed`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum BodyError {
    #[error("a weight needs exactly a value and a unit")]
    WeightShape,
    #[error("{0:?} is not a number")]
    NotANumber(String),
    #[error("{0:?} is not a finite weight")]
    NotFinite(String),
    #[error("{0:?} is not a unit")]
    NotAUnit(String),
    #[error("text outside quotes")]
    TextOutsideQuotes,
    #[error("unterminated quoted text")]
    UnterminatedQuote,
}

fn parse_body(rest: &str) -> Result<Body, BodyError> {
    if rest.is_empty() {
        return Ok(Body::Empty);
    }
    if rest.starts_with('"') {
        return parse_quoted(rest).map(Body::Text);
    }
    if let Some(weight) = parse_weight(rest)? {
        return Ok(weight);
    }
    Ok(Body::Text(rest.split_whitespace().map(str::to_string).collect()))
}

/// `Some` when `rest` reads as a weight; an error when it starts like a number but is not
/// one a balance would send (a weight garbled in transit should not pass as text).
fn parse_weight(rest: &str) -> Result<Option<Body>, BodyError> {
    let mut tokens: Vec<&str> = rest.split_whitespace().collect();
    // Some balances send the sign apart from the digits: `S S -   1.23 g`.
    let joined;
    if tokens.len() == 3 && (tokens[0] == "-" || tokens[0] == "+") {
        joined = format!("{}{}", tokens[0], tokens[1]);
        tokens = vec![joined.as_str(), tokens[2]];
    }
    let starts_numeric = tokens.first().is_some_and(|t| {
        t.starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '.'))
    });
    if !starts_numeric {
        return Ok(None);
    }
    let [number, unit] = tokens[..] else {
        return Err(BodyError::WeightShape);
    };
    let value: f64 = number.parse().map_err(|_| BodyError::NotANumber(number.to_string()))?;
    if !value.is_finite() {
        return Err(BodyError::NotFinite(number.to_string()));
    }
    if unit.is_empty() || !unit.chars().all(|c| c.is_ascii_alphabetic() || c == '/') {
        return Err(BodyError::NotAUnit(unit.to_string()));
    }
    Ok(Some(Body::Weight { value, unit: unit.to_string() }))
}

fn parse_quoted(rest: &str) -> Result<Vec<String>, BodyError> {
    let mut fields = Vec::new();
    let mut remaining = rest.trim();
    while !remaining.is_empty() {
        let Some(after_open) = remaining.strip_prefix('"') else {
            return Err(BodyError::TextOutsideQuotes);
        };
        let Some(close) = after_open.find('"') else {
            return Err(BodyError::UnterminatedQuote);
        };
        fields.push(after_open[..close].to_string());
        remaining = after_open[close + 1..].trim_start();
    }
    Ok(fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weight(id: &str, status: Status, value: f64, unit: &str) -> Reply {
        Reply::Response { id: id.into(), status, body: Body::Weight { value, unit: unit.into() } }
    }

    fn bare(id: &str, status: Status) -> Reply {
        Reply::Response { id: id.into(), status, body: Body::Empty }
    }

    #[test]
    fn parses_weights_with_any_spacing() {
        assert_eq!(
            parse_reply("S S      12.34 g").unwrap(),
            weight("S", Status::Stable, 12.34, "g")
        );
        assert_eq!(
            parse_reply("S D -0.0012 g").unwrap(),
            weight("S", Status::Dynamic, -0.0012, "g")
        );
        assert_eq!(parse_reply("SI S 1.5 kg").unwrap(), weight("SI", Status::Stable, 1.5, "kg"));
        assert_eq!(parse_reply("T S   100.00 g").unwrap(), weight("T", Status::Stable, 100.0, "g"));
        assert_eq!(
            parse_reply("S S  -   1.23 g").unwrap(),
            weight("S", Status::Stable, -1.23, "g")
        );
    }

    #[test]
    fn parses_status_only_replies() {
        assert_eq!(parse_reply("Z A").unwrap(), bare("Z", Status::Done));
        assert_eq!(parse_reply("S I").unwrap(), bare("S", Status::Busy));
        assert_eq!(parse_reply("S +").unwrap(), bare("S", Status::Overload));
        assert_eq!(parse_reply("S -").unwrap(), bare("S", Status::Underload));
        assert_eq!(parse_reply("ZI D").unwrap(), bare("ZI", Status::Dynamic));
        assert_eq!(parse_reply("X L").unwrap(), bare("X", Status::BadParameter));
        assert_eq!(parse_reply("I0 B").unwrap(), bare("I0", Status::More));
    }

    #[test]
    fn parses_line_errors() {
        assert_eq!(parse_reply("ES").unwrap(), Reply::Error(LineError::Syntax));
        assert_eq!(parse_reply("ET").unwrap(), Reply::Error(LineError::Transmission));
        assert_eq!(parse_reply(" EL ").unwrap(), Reply::Error(LineError::Logical));
    }

    #[test]
    fn parses_quoted_and_bare_text() {
        assert_eq!(
            parse_reply("I2 A \"XS204 Excellence 220.0090 g\"").unwrap(),
            Reply::Response {
                id: "I2".into(),
                status: Status::Done,
                body: Body::Text(vec!["XS204 Excellence 220.0090 g".into()])
            }
        );
        assert_eq!(
            parse_reply("I1 A \"0123\" \"2.30\" \"\"").unwrap(),
            Reply::Response {
                id: "I1".into(),
                status: Status::Done,
                body: Body::Text(vec!["0123".into(), "2.30".into(), "".into()])
            }
        );
        assert_eq!(
            parse_reply("@ A B123").unwrap(),
            Reply::Response {
                id: "@".into(),
                status: Status::Done,
                body: Body::Text(vec!["B123".into()])
            }
        );
    }

    #[test]
    fn rejects_malformed_lines() {
        for line in [
            "",
            "S",
            "S Q 1 g",
            "s S 1 g",
            "S S 1.2.3 g",
            "S S 12",
            "S S 1 g extra",
            "S S nan g",
            "S S inf g",
            "S S 1 9",
            "I4 A \"open",
            "I4 A \"a\" b",
            "ESX 1",
            "S SS 1 g",
            "!! A",
        ] {
            assert!(
                matches!(parse_reply(line), Err(MtSicsError::Malformed { .. })),
                "{line:?} parsed as {:?}",
                parse_reply(line)
            );
        }
    }

    #[test]
    fn converts_units_to_grams() {
        assert_eq!(to_grams(1.5, "kg"), Some(1500.0));
        assert_eq!(to_grams(250.0, "mg"), Some(0.25));
        assert_eq!(to_grams(2.0, "g"), Some(2.0));
        assert_eq!(to_grams(1.0, "furlong"), None);
    }
}
