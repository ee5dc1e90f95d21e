//! The recipe file's shape for JSON Schema (editor completion, independent validation).
//!
//! The recipe reader in [`super`] does not use these types: it reads the span-keeping tree so
//! that errors point into compact steps. These types exist so that schemars can describe
//! both spellings of a step; a test checks that their field names are exactly the reader's
//! field lists, so the two cannot drift apart.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::Serialize;

/// A number and a unit, optionally times parameters: `15 g`, `0.5 tbsp`, `15 * servings g`.
pub const QUANTITY_PATTERN: &str = concat!(
    r"^\s*(([0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?|[a-z_][a-z0-9_]*)\s*\*\s*)*",
    r"([0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?\s*|[a-z_][a-z0-9_]*\s+)[A-Za-z]+\s*$"
);
/// `pour <amount> <material> from <source> [into <vessel>] [within <tolerance>] [in
/// <time>]`, `wait <time>` or `tare`, keywords in any case (the reader checks the clauses).
pub const COMPACT_STEP_PATTERN: &str = r"^\s*([Pp][Oo][Uu][Rr]\s+\S.*\s+[Ff][Rr][Oo][Mm]\s+\S.*|[Ww][Aa][Ii][Tt]\s+\S.*|[Tt][Aa][Rr][Ee])\s*$";

/// A quantity with its unit.
#[derive(Serialize, JsonSchema)]
#[schemars(transform = quantity_pattern)]
pub struct QuantityText(pub String);

fn quantity_pattern(schema: &mut schemars::Schema) {
    schema.insert("pattern".into(), QUANTITY_PATTERN.into());
}

/// The compact spelling of a step: `pour 15 g milk from B`, `wait 2 s`, `tare`.
#[derive(Serialize, JsonSchema)]
#[schemars(transform = compact_pattern)]
pub struct CompactStep(pub String);

fn compact_pattern(schema: &mut schemars::Schema) {
    schema.insert("pattern".into(), COMPACT_STEP_PATTERN.into());
}

/// The structured spelling of a pour.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PourDoc {
    /// The amount: mass (g, mg, kg) or volume (ml, l, tsp, tbsp, cup; through the density).
    pub pour: QuantityText,
    /// Material id or alias, case-insensitive.
    pub material: String,
    /// The source: a station slot, or a container's id or alias (`C`, `container C`, `the
    /// jug`).
    pub from: String,
    /// The receiving vessel (the station's vessel; default `V`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub into: Option<String>,
    /// How far from the target the result may be (mass or volume); default from the balance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<QuantityText>,
    /// The pour's time budget (s, ms, min): when it runs out the container is righted and
    /// the step ends with its error as `budget_reached`. Default: the station's
    /// `pour_time_limit_s`, else 15 s up to 30 g plus 0.25 s a gram above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_limit: Option<QuantityText>,
}

/// The structured spelling of a wait.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WaitDoc {
    /// How long: s, ms or min; at most an hour.
    pub wait: QuantityText,
}

/// The structured spelling of a tare: `tare:` with nothing after it.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TareDoc {
    pub tare: Option<BTreeMap<String, ()>>,
}

/// One step, in either spelling.
#[derive(Serialize, JsonSchema)]
#[serde(untagged)]
pub enum StepDoc {
    Compact(CompactStep),
    Pour(PourDoc),
    Wait(WaitDoc),
    Tare(TareDoc),
}

/// A named number a recipe's quantities may use, overridden with `--set name=value`.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParameterDoc {
    pub default: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
}

/// What a source container holds when the recipe starts.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SourceDoc {
    /// Material id or alias, case-insensitive.
    pub material: String,
    /// How much it holds (mass or volume, e.g. `300 g`); checked against the container's
    /// capacity. Default: enough for the recipe's pours with margin.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fill: Option<QuantityText>,
}

/// A quantity-dose recipe.
#[derive(Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "quama-dose recipe", transform = parameter_names)]
pub struct RecipeDoc {
    /// The recipe's name.
    pub recipe: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parameters: Option<BTreeMap<String, ParameterDoc>>,
    /// The source containers (by slot or container name) and what they hold. On the
    /// simulated station the world is built from them; on a hardware station they must
    /// match the station file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sources: Option<BTreeMap<String, SourceDoc>>,
    /// The steps, in order.
    #[schemars(length(min = 1))]
    pub steps: Vec<StepDoc>,
}

fn parameter_names(schema: &mut schemars::Schema) {
    if let Some(params) = schema.get_mut("properties").and_then(|p| p.get_mut("parameters")) {
        if let Some(obj) = params.as_object_mut() {
            obj.insert(
                "propertyNames".into(),
                serde_json::json!({"pattern": "^[a-z_][a-z0-9_]*$"}),
            );
        }
    }
}
