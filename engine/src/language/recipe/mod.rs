//! The recipe language: a YAML file with a name, an optional description, named numeric
//! parameters, and an ordered list of steps.
//!
//! ```yaml
//! # yaml-language-server: $schema=../schemas/recipe.schema.json
//! recipe: honey milk
//! parameters:
//!   servings: {default: 1, min: 1, max: 4}
//! steps:
//!   - pour 150 * servings g milk from B within 2 g   # compact: one line
//!   - pour: 1 * servings tbsp                       # structured: a mapping
//!     material: honey
//!     from: D
//!     time_limit: 20 s                              # the pour's time budget
//!   - pour 10 g water from A in 15 s                # compact: the same budget clause
//!   - wait 2 s
//!   - tare
//! ```
//!
//! Both spellings of a step produce the same [`PourDecl`]. Keywords are read in any case, and
//! the natural words are accepted around names: `from container C`, `from the jug` (a
//! container's alias), `into vessel V`, `into the vessel`. A recipe may declare what its
//! sources hold, as a protocol loads its labware:
//!
//! ```yaml
//! sources:
//!   C: {material: milk, fill: 300 g}
//! ``` The reader works on the
//! span-keeping tree, not through serde, so that every error points at the field (or the word
//! of a compact step) it is about, and reading goes on after an error to report every problem
//! of the file. This module only reads; [`crate::language::plan`] resolves names against the profile
//! library and the station and checks amounts.

pub mod schema;
pub mod units;

use crate::language::diagnostic::{did_you_mean, Issue, Span};
use crate::language::yaml::{scalar_number, yaml11_surprise, Node, NodeKind, Style};
use units::{parse_quantity, tokenize, unit, Locator, Quantity, Token};

/// Fields of a recipe file.
pub const RECIPE_FIELDS: &[&str] = &["recipe", "description", "parameters", "sources", "steps"];
/// Fields of a source declaration.
pub const SOURCE_FIELDS: &[&str] = &["material", "fill"];
/// Fields of a parameter declaration.
pub const PARAMETER_FIELDS: &[&str] = &["default", "min", "max", "description"];
/// Fields of a structured pour step.
pub const POUR_FIELDS: &[&str] = &["pour", "material", "from", "into", "tolerance", "time_limit"];
/// Step kinds, the first word of a compact step or the key of a structured one.
pub const STEP_KINDS: &[&str] = &["pour", "wait", "tare"];
/// Words of a compact pour after the source, each opening a clause (`in` the time budget).
const POUR_CLAUSES: &[&str] = &["into", "within", "in"];
/// Words that may stand before a source's or vessel's name and are not part of it.
const ARTICLES: &[&str] = &["the", "a"];

/// A name as written, with where it was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Named {
    pub text: String,
    pub span: Span,
}

/// A declared parameter: a number with a default and an optional allowed range.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    pub name: String,
    pub span: Span,
    pub default: f64,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub description: Option<String>,
}

/// A source container as the recipe declares it: what it holds and how much.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceDecl {
    /// The container or slot, as `from` names it.
    pub name: Named,
    pub material: Named,
    /// The fill (mass or volume); when absent, a default that covers the recipe's pours.
    pub fill: Option<Quantity>,
}

/// A pour as written: amount and tolerance are unevaluated quantities.
#[derive(Debug, Clone, PartialEq)]
pub struct PourDecl {
    /// The step as a whole (its list item).
    pub span: Span,
    pub amount: Quantity,
    pub material: Named,
    pub from: Named,
    pub into: Option<Named>,
    pub tolerance: Option<Quantity>,
    /// The pour's time budget (`in 15 s`, `time_limit: 15 s`); when absent, the station's
    /// or the built-in default ([`crate::language::budget`]).
    pub time_limit: Option<Quantity>,
}

// Pours dominate a recipe; boxing them would only add indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    Pour(PourDecl),
    Wait { span: Span, duration: Quantity },
    Tare { span: Span },
}

/// A recipe file as written.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub name: String,
    pub description: Option<String>,
    pub parameters: Vec<Parameter>,
    /// The declared sources, in the order written.
    pub sources: Vec<SourceDecl>,
    /// Each readable step with its position in the file's list (from 0); a step that could
    /// not be read is missing here and reported instead.
    pub steps: Vec<(usize, Step)>,
}

impl Recipe {
    pub fn parameter(&self, name: &str) -> Option<&Parameter> {
        self.parameters.iter().find(|p| p.name == name)
    }
}

/// Reads a recipe from its document tree; every problem found is returned, not only the
/// first. `is_material` names known materials, so that `pour 15 milk` is reported as a
/// missing unit rather than an unknown one.
pub fn parse_recipe(root: &Node, is_material: &dyn Fn(&str) -> bool) -> Result<Recipe, Vec<Issue>> {
    match read_recipe(root, is_material) {
        (Some(recipe), issues) if issues.is_empty() => Ok(recipe),
        (_, issues) => Err(issues),
    }
}

/// Reads as much of a recipe as is readable: the recipe with every step that could be read
/// (so that later checks still run on them), and every problem found. The recipe is `None`
/// only when the document is not a mapping at all.
pub fn read_recipe(
    root: &Node,
    is_material: &dyn Fn(&str) -> bool,
) -> (Option<Recipe>, Vec<Issue>) {
    let mut out = Vec::new();
    let NodeKind::Map(entries) = &root.kind else {
        let issue = Issue::new("invalid-type", "a recipe is a mapping with 'recipe:' and 'steps:'");
        return (None, vec![issue.at(root.span)]);
    };
    check_keys(entries, RECIPE_FIELDS, "", "", &mut out);
    let name = match root.get("recipe") {
        Some(n) => collect(text(n, "recipe"), &mut out).map(|n| n.text),
        None => {
            out.push(
                Issue::new("missing-field", "missing field 'recipe' (the recipe's name)")
                    .at(root.span),
            );
            None
        }
    };
    let description = root
        .get("description")
        .and_then(|n| collect(text(n, "description"), &mut out))
        .map(|n| n.text);
    let parameters = match root.get("parameters") {
        Some(n) => parse_parameters(n, &mut out),
        None => Vec::new(),
    };
    let param_names: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
    let ctx = StepContext { params: &param_names, is_material };
    let sources = match root.get("sources") {
        Some(n) => ctx.sources(n, &mut out),
        None => Vec::new(),
    };
    let steps = match root.get("steps") {
        Some(Node { kind: NodeKind::Seq(items), span }) => {
            if items.is_empty() {
                out.push(
                    Issue::new("no-steps", "a recipe needs at least one step")
                        .at(*span)
                        .at_path("steps"),
                );
            }
            items
                .iter()
                .enumerate()
                .filter_map(|(i, n)| collect(ctx.step(n, i), &mut out).map(|s| (i, s)))
                .collect()
        }
        Some(n) => {
            out.push(
                Issue::new(
                    "invalid-type",
                    format!("'steps' is a list of steps, found {}", n.describe()),
                )
                .at(n.span)
                .at_path("steps"),
            );
            Vec::new()
        }
        None => {
            out.push(Issue::new("missing-field", "missing field 'steps'").at(root.span));
            Vec::new()
        }
    };
    let recipe = Recipe { name: name.unwrap_or_default(), description, parameters, sources, steps };
    (Some(recipe), out)
}

/// Keeps the value, or records the issue.
fn collect<T>(r: Result<T, Issue>, out: &mut Vec<Issue>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(i) => {
            out.push(i);
            None
        }
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Reports every key not in `allowed`, at the key, with the nearest allowed one.
fn check_keys(
    entries: &[(crate::language::yaml::Key, Node)],
    allowed: &[&str],
    path: &str,
    context: &str,
    out: &mut Vec<Issue>,
) {
    for (k, _) in entries {
        if !allowed.contains(&k.text.as_str()) {
            let help = did_you_mean(&k.text, allowed.iter().copied())
                .unwrap_or_else(|| format!("known fields: {}", allowed.join(", ")));
            out.push(
                Issue::new("unknown-field", format!("unknown field '{}'{context}", k.text))
                    .at(k.span)
                    .at_path(join(path, &k.text))
                    .help(help),
            );
        }
    }
}

/// A text value; refuses plain scalars that YAML 1.1 would read as something else.
fn text(node: &Node, path: &str) -> Result<Named, Issue> {
    let at = |i: Issue| i.at(node.span).at_path(path.to_string());
    match &node.kind {
        NodeKind::Scalar(s) if s.is_null() => {
            Err(at(Issue::new("invalid-type", "expected text, found nothing")))
        }
        NodeKind::Scalar(s) => {
            if let Some(what) = yaml11_surprise(s) {
                return Err(at(Issue::new(
                    "ambiguous-scalar",
                    format!(
                        "'{}' is read as {what} by some YAML tools and as text by others",
                        s.text
                    ),
                )
                .help(format!("quote it: \"{}\"", s.text))));
            }
            Ok(Named { text: s.text.trim().to_string(), span: node.span })
        }
        _ => {
            Err(at(Issue::new("invalid-type", format!("expected text, found {}", node.describe()))))
        }
    }
}

fn number(node: &Node, path: &str) -> Result<f64, Issue> {
    match &node.kind {
        NodeKind::Scalar(s) if !s.is_null() => scalar_number(s).map_err(|m| {
            Issue::new("invalid-number", m.to_string()).at(node.span).at_path(path.to_string())
        }),
        _ => {
            Err(Issue::new("invalid-type", format!("expected a number, found {}", node.describe()))
                .at(node.span)
                .at_path(path.to_string()))
        }
    }
}

/// Maps character offsets of a scalar's text to file columns where that is exact.
fn locator(node: &Node) -> Locator {
    let shift = match &node.kind {
        NodeKind::Scalar(s) => {
            let chars = s.text.chars().count();
            match s.style {
                Style::Plain if node.span.length == chars => Some(0),
                Style::Quoted if node.span.length == chars + 2 => Some(1),
                _ => None,
            }
        }
        _ => None,
    };
    Locator { scalar: node.span, shift }
}

fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase() || c == '_')
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

fn parse_parameters(node: &Node, out: &mut Vec<Issue>) -> Vec<Parameter> {
    let NodeKind::Map(entries) = &node.kind else {
        out.push(
            Issue::new(
                "invalid-type",
                format!("'parameters' maps names to declarations, found {}", node.describe()),
            )
            .at(node.span)
            .at_path("parameters"),
        );
        return Vec::new();
    };
    let mut params = Vec::new();
    for (key, decl) in entries {
        let path = format!("parameters.{}", key.text);
        let name = key.text.as_str();
        if !is_identifier(name)
            || unit(name).is_some()
            || STEP_KINDS.contains(&name)
            || ["from", "into", "within", "in", "the", "container", "vessel"].contains(&name)
        {
            out.push(
                Issue::new(
                    "invalid-name",
                    format!("'{name}' cannot name a parameter: use lower-case letters, digits and '_', not a unit or keyword"),
                )
                .at(key.span)
                .at_path(path.clone()),
            );
            continue;
        }
        let NodeKind::Map(fields) = &decl.kind else {
            out.push(
                Issue::new(
                    "invalid-type",
                    format!(
                        "a parameter is declared as {{default: ..., min: ..., max: ...}}, found {}",
                        decl.describe()
                    ),
                )
                .at(decl.span)
                .at_path(path),
            );
            continue;
        };
        check_keys(fields, PARAMETER_FIELDS, &path, " in a parameter", out);
        let field = |f: &str, out: &mut Vec<Issue>| {
            decl.get(f).and_then(|n| collect(number(n, &join(&path, f)), out))
        };
        let default = field("default", out);
        let min = field("min", out);
        let max = field("max", out);
        let description = decl
            .get("description")
            .and_then(|n| collect(text(n, &join(&path, "description")), out))
            .map(|n| n.text);
        if decl.get("default").is_none() {
            out.push(
                Issue::new("missing-field", format!("parameter '{name}' needs a 'default'"))
                    .at(decl.span)
                    .at_path(path.clone()),
            );
        }
        if let (Some(lo), Some(hi)) = (min, max) {
            if lo > hi {
                out.push(
                    Issue::new("invalid-range", format!("min {lo} is above max {hi}"))
                        .at(decl.get("min").map_or(decl.span, |n| n.span))
                        .at_path(join(&path, "min")),
                );
            }
        }
        if let Some(d) = default {
            let outside = min.is_some_and(|lo| d < lo) || max.is_some_and(|hi| d > hi);
            if outside {
                out.push(
                    Issue::new(
                        "out-of-range",
                        format!("default {d} is outside the declared range"),
                    )
                    .at(decl.get("default").map_or(decl.span, |n| n.span))
                    .at_path(join(&path, "default")),
                );
            }
        }
        // Kept even when its numbers are wrong (already reported), so that uses of the
        // name still resolve and misspellings of it get a suggestion.
        {
            if let Some(default) = default {
                params.push(Parameter {
                    name: name.to_string(),
                    span: key.span,
                    default,
                    min,
                    max,
                    description,
                });
            }
        }
    }
    params
}

struct StepContext<'a> {
    params: &'a [&'a str],
    is_material: &'a dyn Fn(&str) -> bool,
}

impl StepContext<'_> {
    fn quantity(
        &self,
        tokens: &[Token<'_>],
        pos: &mut usize,
        loc: &Locator,
        what: &str,
    ) -> Result<Quantity, Issue> {
        let params = self.params;
        parse_quantity(tokens, pos, loc, &|w| params.contains(&w), params, self.is_material, what)
    }

    /// `sources: {C: {material: milk, fill: 300 g}}`.
    fn sources(&self, node: &Node, out: &mut Vec<Issue>) -> Vec<SourceDecl> {
        let NodeKind::Map(entries) = &node.kind else {
            out.push(
                Issue::new(
                    "invalid-type",
                    format!(
                        "'sources' maps containers to what they hold, e.g. {{C: {{material: milk, fill: 300 g}}}}, found {}",
                        node.describe()
                    ),
                )
                .at(node.span)
                .at_path("sources"),
            );
            return Vec::new();
        };
        let mut decls = Vec::new();
        for (key, decl) in entries {
            let path = format!("sources.{}", key.text);
            let NodeKind::Map(fields) = &decl.kind else {
                out.push(
                    Issue::new(
                        "invalid-type",
                        format!(
                            "a source is declared as {{material: ..., fill: ...}}, found {}",
                            decl.describe()
                        ),
                    )
                    .at(decl.span)
                    .at_path(path),
                );
                continue;
            };
            check_keys(fields, SOURCE_FIELDS, &path, " in a source", out);
            let material = match decl.get("material") {
                Some(n) => collect(text(n, &join(&path, "material")), out),
                None => {
                    out.push(
                        Issue::new(
                            "missing-field",
                            format!("source '{}' needs a 'material'", key.text),
                        )
                        .at(key.span)
                        .at_path(path.clone()),
                    );
                    None
                }
            };
            let fill = decl.get("fill").and_then(|n| {
                collect(self.quantity_field(n, &join(&path, "fill"), "the fill"), out)
            });
            if let Some(material) = material {
                let name = natural(Named { text: key.text.clone(), span: key.span }, "container");
                decls.push(SourceDecl { name, material, fill });
            }
        }
        decls
    }

    fn step(&self, node: &Node, index: usize) -> Result<Step, Issue> {
        let path = format!("steps[{index}]");
        let with_path = |i: Issue| if i.path.is_some() { i } else { i.at_path(path.clone()) };
        match &node.kind {
            NodeKind::Scalar(s) if !s.is_null() => self.compact(node, &s.text).map_err(with_path),
            NodeKind::Map(entries) => self.structured(node, entries, &path).map_err(with_path),
            _ => Err(with_path(
                Issue::new(
                    "invalid-step",
                    format!(
                        "a step is a line like 'pour 15 g milk from B' or a mapping, found {}",
                        node.describe()
                    ),
                )
                .at(node.span),
            )),
        }
    }

    fn compact(&self, node: &Node, text: &str) -> Result<Step, Issue> {
        let loc = locator(node);
        let tokens = tokenize(text);
        let Some(verb) = tokens.first() else {
            return Err(Issue::new("invalid-step", "empty step").at(node.span));
        };
        let mut pos = 1;
        let step = match verb.text.to_ascii_lowercase().as_str() {
            "pour" => Step::Pour(self.compact_pour(node, &tokens, &loc)?),
            "wait" => {
                let duration = self.quantity(&tokens, &mut pos, &loc, "the wait")?;
                expect_end(&tokens, pos, &loc)?;
                Step::Wait { span: node.span, duration }
            }
            "tare" => {
                expect_end(&tokens, pos, &loc)?;
                Step::Tare { span: node.span }
            }
            _ => {
                let other = verb.text;
                return Err(Issue::new("unknown-step", format!("unknown step '{other}'"))
                    .at(loc.token(verb))
                    .help(
                        did_you_mean(other, STEP_KINDS.iter().copied())
                            .unwrap_or_else(|| "steps are pour, wait and tare".into()),
                    ));
            }
        };
        Ok(step)
    }

    fn compact_pour(
        &self,
        node: &Node,
        tokens: &[Token<'_>],
        loc: &Locator,
    ) -> Result<PourDecl, Issue> {
        let mut pos = 1;
        let amount = self.quantity(tokens, &mut pos, loc, "the amount")?;
        let words_start = pos;
        while pos < tokens.len() && !is_word(&tokens[pos], "from") {
            pos += 1;
        }
        if pos == tokens.len() {
            return Err(Issue::new(
                "missing-source",
                "expected 'from <container>' after the material",
            )
            .at(loc.end(tokens))
            .help("e.g. 'pour 15 g milk from B'"));
        }
        if pos == words_start {
            return Err(Issue::new(
                "missing-material",
                "expected the material between the amount and 'from'",
            )
            .at(loc.token(&tokens[pos])));
        }
        let material = phrase(&tokens[words_start..pos], loc);
        pos += 1;
        let from = name_phrase(tokens, &mut pos, loc, "container").ok_or_else(|| {
            Issue::new("missing-source", "expected a container after 'from'")
                .at(loc.end(tokens))
                .help("e.g. 'from B', 'from container B' or 'from the jug'")
        })?;
        let (mut into, mut tolerance, mut time_limit) = (None, None, None);
        while let Some(word) = tokens.get(pos) {
            pos += 1;
            match word.text.to_ascii_lowercase().as_str() {
                "into" if into.is_none() => {
                    into = Some(name_phrase(tokens, &mut pos, loc, "vessel").ok_or_else(|| {
                        Issue::new("missing-vessel", "expected the receiving vessel after 'into'")
                            .at(loc.end(tokens))
                    })?);
                }
                "within" if tolerance.is_none() => {
                    tolerance = Some(self.quantity(tokens, &mut pos, loc, "the tolerance")?);
                }
                "in" if time_limit.is_none() => {
                    time_limit = Some(self.quantity(tokens, &mut pos, loc, "the time limit")?);
                }
                "into" | "within" | "in" => {
                    return Err(Issue::new(
                        "duplicate-key",
                        format!("'{}' is given twice", word.text),
                    )
                    .at(loc.token(word)))
                }
                _ => {
                    let other = word.text;
                    return Err(Issue::new(
                        "unexpected-word",
                        format!("unexpected '{other}' after the source"),
                    )
                    .at(loc.token(word))
                    .help(
                        did_you_mean(other, POUR_CLAUSES.iter().copied()).unwrap_or_else(|| {
                            "a pour may end with 'into <vessel>', 'within <tolerance>' and 'in <time limit>'".into()
                        }),
                    ));
                }
            }
        }
        Ok(PourDecl { span: node.span, amount, material, from, into, tolerance, time_limit })
    }

    fn structured(
        &self,
        node: &Node,
        entries: &[(crate::language::yaml::Key, Node)],
        path: &str,
    ) -> Result<Step, Issue> {
        let kinds: Vec<&str> =
            STEP_KINDS.iter().copied().filter(|k| node.get(k).is_some()).collect();
        match kinds.as_slice() {
            ["pour"] => {
                let mut issues = Vec::new();
                check_keys(entries, POUR_FIELDS, path, " in a pour step", &mut issues);
                if let Some(first) = issues.into_iter().next() {
                    return Err(first);
                }
                let amount_node = node
                    .get("pour")
                    .ok_or_else(|| Issue::new("missing-field", "pour").at(node.span))?;
                let amount = self.quantity_field(amount_node, &join(path, "pour"), "the amount")?;
                let required = |f: &str| {
                    node.get(f).ok_or_else(|| {
                        Issue::new("missing-field", format!("missing field '{f}'"))
                            .at(node.key("pour").map_or(node.span, |k| k.span))
                            .at_path(path.to_string())
                    })
                };
                let material = text(required("material")?, &join(path, "material"))?;
                let from = natural(text(required("from")?, &join(path, "from"))?, "container");
                let into = node
                    .get("into")
                    .map(|n| text(n, &join(path, "into")).map(|t| natural(t, "vessel")))
                    .transpose()?;
                let tolerance = node
                    .get("tolerance")
                    .map(|n| self.quantity_field(n, &join(path, "tolerance"), "the tolerance"))
                    .transpose()?;
                let time_limit = node
                    .get("time_limit")
                    .map(|n| self.quantity_field(n, &join(path, "time_limit"), "the time limit"))
                    .transpose()?;
                Ok(Step::Pour(PourDecl {
                    span: node.span,
                    amount,
                    material,
                    from,
                    into,
                    tolerance,
                    time_limit,
                }))
            }
            ["wait"] => {
                let mut issues = Vec::new();
                check_keys(entries, &["wait"], path, " in a wait step", &mut issues);
                if let Some(first) = issues.into_iter().next() {
                    return Err(first);
                }
                let n = node
                    .get("wait")
                    .ok_or_else(|| Issue::new("missing-field", "wait").at(node.span))?;
                Ok(Step::Wait {
                    span: node.span,
                    duration: self.quantity_field(n, &join(path, "wait"), "the wait")?,
                })
            }
            ["tare"] => {
                let v = node
                    .get("tare")
                    .ok_or_else(|| Issue::new("missing-field", "tare").at(node.span))?;
                let empty = matches!(&v.kind, NodeKind::Scalar(s) if s.is_null())
                    || matches!(&v.kind, NodeKind::Map(m) if m.is_empty());
                if entries.len() > 1 || !empty {
                    return Err(Issue::new(
                        "invalid-step",
                        "a tare step takes nothing: write '- tare'",
                    )
                    .at(node.span));
                }
                Ok(Step::Tare { span: node.span })
            }
            [] => {
                let Some((first, _)) = entries.first() else {
                    return Err(Issue::new("invalid-step", "an empty mapping is not a step")
                        .at(node.span)
                        .help("write e.g. '- pour 15 g milk from B'"));
                };
                let (span, name) = (first.span, first.text.clone());
                Err(Issue::new("unknown-step", format!("unknown step '{name}'")).at(span).help(
                    did_you_mean(&name, STEP_KINDS.iter().copied())
                        .unwrap_or_else(|| "steps are pour, wait and tare".into()),
                ))
            }
            _ => Err(Issue::new(
                "invalid-step",
                format!("one step cannot be both {}", kinds.join(" and ")),
            )
            .at(node.span)),
        }
    }

    /// A quantity written as a field value (`pour: 15 g`, `tolerance: 0.5 g`).
    fn quantity_field(&self, node: &Node, path: &str, what: &str) -> Result<Quantity, Issue> {
        let s = match &node.kind {
            NodeKind::Scalar(s) if !s.is_null() => s,
            _ => {
                return Err(Issue::new(
                    "invalid-type",
                    format!("expected {what} like '15 g', found {}", node.describe()),
                )
                .at(node.span)
                .at_path(path.to_string()))
            }
        };
        let loc = locator(node);
        let tokens = tokenize(&s.text);
        let mut pos = 0;
        let q = self
            .quantity(&tokens, &mut pos, &loc, what)
            .map_err(|i| i.at_path(path.to_string()))?;
        expect_end(&tokens, pos, &loc).map_err(|i| i.at_path(path.to_string()))?;
        Ok(q)
    }
}

/// A word compared case-insensitively.
fn is_word(t: &Token<'_>, word: &str) -> bool {
    t.text.eq_ignore_ascii_case(word)
}

/// Words as one name, with the span from the first to the last.
fn phrase(words: &[Token<'_>], loc: &Locator) -> Named {
    let (first, last) = (words[0], words[words.len() - 1]);
    Named {
        text: words.iter().map(|t| t.text).collect::<Vec<_>>().join(" "),
        span: loc.span(first.offset, last.offset + last.len() - first.offset),
    }
}

/// The name after `from` or `into`: an article and the kind word
/// (`the`, `container`, `vessel`) are dropped when a name follows them, so `from container
/// C`, `from the jug` and `into the vessel` name C, the jug and the vessel.
fn name_phrase(tokens: &[Token<'_>], pos: &mut usize, loc: &Locator, kind: &str) -> Option<Named> {
    let clause = |t: &Token<'_>| POUR_CLAUSES.iter().any(|c| is_word(t, c));
    let name_follows = |at: usize| tokens.get(at + 1).is_some_and(|t| !clause(t));
    if tokens.get(*pos).is_some_and(|t| ARTICLES.iter().any(|a| is_word(t, a)))
        && name_follows(*pos)
    {
        *pos += 1;
    }
    if tokens.get(*pos).is_some_and(|t| is_word(t, kind)) && name_follows(*pos) {
        *pos += 1;
    }
    // One word: a slot or a container's id or alias (`measuring-jug` for a longer one).
    let name = tokens.get(*pos).filter(|t| !clause(t))?;
    *pos += 1;
    Some(phrase(std::slice::from_ref(name), loc))
}

/// The same dropping for a structured step's `from:` or `into:` text (`from: container C`).
fn natural(named: Named, kind: &str) -> Named {
    let words: Vec<&str> = named.text.split_whitespace().collect();
    let mut rest = words.as_slice();
    if rest.len() > 1 && ARTICLES.iter().any(|a| rest[0].eq_ignore_ascii_case(a)) {
        rest = &rest[1..];
    }
    if rest.len() > 1 && rest[0].eq_ignore_ascii_case(kind) {
        rest = &rest[1..];
    }
    Named { text: rest.join(" "), span: named.span }
}

fn expect_end(tokens: &[Token<'_>], pos: usize, loc: &Locator) -> Result<(), Issue> {
    match tokens.get(pos) {
        None => Ok(()),
        Some(t) => {
            Err(Issue::new("unexpected-word", format!("unexpected '{}'", t.text)).at(loc.token(t)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::language::yaml::parse_document;

    fn parse(text: &str) -> Result<Recipe, Vec<Issue>> {
        parse_recipe(&parse_document(text).unwrap(), &|m| m == "milk")
    }

    #[test]
    fn both_spellings_give_the_same_pour() {
        let r = parse(
            "recipe: t\nsteps:\n  - pour 15 g dark soy sauce from B into V within 0.5 g\n  - pour: 15 g\n    material: dark soy sauce\n    from: B\n    into: V\n    tolerance: 0.5 g\n",
        )
        .unwrap();
        let ((_, Step::Pour(a)), (_, Step::Pour(b))) = (&r.steps[0], &r.steps[1]) else { panic!() };
        assert_eq!(a.material.text, b.material.text);
        assert_eq!(a.amount.evaluate(|_| None), b.amount.evaluate(|_| None));
        assert_eq!(a.tolerance.as_ref().unwrap().evaluate(|_| None), Some(0.5));
        assert_eq!(a.from.text, b.from.text);
        assert_eq!(a.into.as_ref().unwrap().text, "V");
        // The compact material's span covers its three words.
        assert_eq!(
            (a.material.span.line, a.material.span.column, a.material.span.length),
            (3, 15, 14)
        );
    }

    #[test]
    fn both_spellings_give_the_same_time_limit() {
        let r = parse(
            "recipe: t\nsteps:\n  - pour 15 g milk from B within 0.5 g in 12 s\n  - pour: 15 g\n    material: milk\n    from: B\n    time_limit: 12000 ms\n  - pour 15 g milk from B\n",
        )
        .unwrap();
        let limit = |i: usize| match &r.steps[i].1 {
            Step::Pour(p) => p.time_limit.as_ref().map(|q| q.evaluate(|_| None)),
            _ => panic!("not a pour"),
        };
        assert_eq!(limit(0), Some(Some(12.0)));
        assert_eq!(limit(1), Some(Some(12.0)));
        assert_eq!(limit(2), None);
        let code = |t: &str| parse(&format!("recipe: t\nsteps:\n  - {t}\n")).unwrap_err()[0].code;
        assert_eq!(code("pour 15 g milk from B in 5 s in 6 s"), "duplicate-key");
        assert_eq!(code("pour 15 g milk from B in"), "missing-amount");
    }

    #[test]
    fn field_errors_point_at_the_field_not_the_step() {
        let errs = parse("recipe: t\nsteps:\n  - pour: 15 g\n    material: milk\n    from: B\n    tolerance: soon\n").unwrap_err();
        assert_eq!(errs.len(), 1);
        let e = &errs[0];
        assert_eq!(e.path.as_deref(), Some("steps[0].tolerance"));
        assert_eq!(e.span.map(|s| (s.line, s.column)), Some((6, 16)));
    }

    #[test]
    fn every_problem_is_reported() {
        let errs = parse("recipe: t\ncolour: red\nsteps:\n  - pour 15 gr milk from B\n  - puor 3 g milk from B\n  - wait 2 parsecs\n").unwrap_err();
        let codes: Vec<&str> = errs.iter().map(|e| e.code).collect();
        assert_eq!(codes, ["unknown-field", "unknown-unit", "unknown-step", "unknown-unit"]);
        assert_eq!(errs[2].help.as_deref(), Some("did you mean 'pour'?"));
        assert_eq!(
            errs[0].help.as_deref(),
            Some("known fields: recipe, description, parameters, sources, steps")
        );
    }

    #[test]
    fn parameters_are_declared_and_range_checked() {
        let r = parse("recipe: t\nparameters:\n  servings: {default: 2, min: 1, max: 8}\nsteps:\n  - pour 15 * servings g milk from B\n").unwrap();
        assert_eq!(r.parameters[0].default, 2.0);
        let errs = parse("recipe: t\nparameters:\n  servings: {default: 9, max: 8}\n  g: {default: 1}\nsteps: [tare]\n").unwrap_err();
        let codes: Vec<&str> = errs.iter().map(|e| e.code).collect();
        assert_eq!(codes, ["out-of-range", "invalid-name"]);
    }

    #[test]
    fn compact_pour_grammar_errors() {
        let code = |t: &str| parse(&format!("recipe: t\nsteps:\n  - {t}\n")).unwrap_err()[0].code;
        assert_eq!(code("pour 15 g milk"), "missing-source");
        assert_eq!(code("pour 15 g from B"), "missing-material");
        assert_eq!(code("pour 15 g milk from B intoo V"), "unexpected-word");
        assert_eq!(code("pour 15 milk from B"), "missing-unit");
        assert_eq!(code("pour -5 g milk from B"), "not-positive");
        assert_eq!(code("tare now"), "unexpected-word");
        assert_eq!(code("{puor: 3 g}"), "unknown-step");
        assert_eq!(code("{pour: 3 g, material: milk}"), "missing-field");
        assert_eq!(code("{pour: 3, material: milk, from: B}"), "missing-unit");
    }

    #[test]
    fn natural_words_in_any_case() {
        let r = parse("recipe: t\nsources:\n  container C: {material: milk, fill: 300 g}\nsteps:\n  - Pour 15 g milk FROM container C Into Vessel V WITHIN 1 g\n  - pour 5 g milk from the measuring-jug into the vessel\n  - Tare\n  - WAIT 2 s\n").unwrap();
        let ((_, Step::Pour(a)), (_, Step::Pour(b))) = (&r.steps[0], &r.steps[1]) else { panic!() };
        assert_eq!((a.from.text.as_str(), a.into.as_ref().unwrap().text.as_str()), ("C", "V"));
        assert_eq!(a.from.span.column, 35, "the span is the name, not 'container'");
        assert_eq!(a.tolerance.as_ref().unwrap().evaluate(|_| None), Some(1.0));
        assert_eq!(b.from.text, "measuring-jug");
        assert_eq!(b.into.as_ref().unwrap().text, "vessel");
        assert_eq!(r.sources[0].name.text, "C");
        assert_eq!(r.sources[0].fill.as_ref().unwrap().evaluate(|_| None), Some(300.0));
        assert!(matches!(r.steps[2].1, Step::Tare { .. }));
    }

    #[test]
    fn source_declarations_are_checked_field_by_field() {
        let errs = parse("recipe: t\nsources:\n  A: {material: milk, fill: 300}\n  B: {fill: 3 g}\n  C: {material: milk, colour: red}\n  D: milk\nsteps: [tare]\n").unwrap_err();
        let codes: Vec<&str> = errs.iter().map(|e| e.code).collect();
        assert_eq!(codes, ["missing-unit", "missing-field", "unknown-field", "invalid-type"]);
        assert_eq!(errs[0].path.as_deref(), Some("sources.A.fill"));
    }

    #[test]
    fn quoted_compact_steps_map_columns_too() {
        let errs = parse("recipe: t\nsteps:\n  - \"pour 15 gr milk from B\"\n").unwrap_err();
        assert_eq!(errs[0].span.map(|s| (s.column, s.length)), Some((14, 2)));
    }
}
