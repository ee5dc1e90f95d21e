//! The plan: a recipe resolved against the profile library and a station, every amount in
//! grams, every name a profile, every check done. It is what the run loop executes.
//!
//! [`load_plan`] reads, parses and resolves in one call and returns every problem as
//! [`Diagnostics`]. Resolution ([`resolve`]) applies `--set` overrides, evaluates each
//! quantity, converts volumes through the material's density, and checks what a schema
//! cannot: the material and slot exist and agree with the station, the amount fits what the
//! source holds (cumulatively over the recipe), the total fits the vessel and the balance,
//! the tolerance is no finer than the balance reads, granules fit through the opening, and
//! waits are finite and bounded.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use quama_drivers::Pose;
use serde::Serialize;
use sha2::Digest;

use crate::diagnostic::{did_you_mean, Diagnostics, Issue, Source};
use crate::profile::{ContainerProfile, MaterialProfile, ProfileLibrary};
use crate::recipe::units::{Dimension, Quantity, Term};
use crate::recipe::{read_recipe, Recipe, Step};
use crate::station_file::{default_tolerance_g, StationFile, Vessel};
use crate::validate::yaml::{scalar_number, Scalar, Style};
use crate::validate::{parse_text, read_text};

/// Longest wait a recipe may ask for.
pub const MAX_WAIT_S: f64 = 3600.0;
/// Granules flow through an opening of at least this many particle diameters; narrower ones
/// jam (clogging sets in at 4 to 5 diameters, reference/MATERIALS.md).
pub const MIN_OPENING_PARTICLE_DIAMETERS: f64 = 5.0;

/// One pour, ready to execute.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourStep {
    /// Position of the step in the recipe's list, from 0.
    pub index: usize,
    pub target_g: f64,
    /// The result counts as on target within target_g plus or minus this.
    pub tolerance_g: f64,
    pub material: MaterialProfile,
    /// The station slot poured from, as the station names it.
    pub source_slot: String,
    pub source: ContainerProfile,
    /// Where the source container stands.
    pub source_pose: Pose,
    /// What the source holds before this pour, g (its fill less earlier pours from it).
    pub source_fill_g: f64,
    pub vessel: Vessel,
    /// Line of the step in the recipe file (1-based), for messages and the audit trail.
    pub line: usize,
}

// Pours dominate a plan; boxing them would only add indirection to the run loop's match.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum PlanStep {
    Pour(PourStep),
    Wait { seconds: f64 },
    Tare,
}

/// A recipe resolved for a station.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub recipe_name: String,
    pub source_path: PathBuf,
    /// SHA-256 of the recipe file's bytes, hex.
    pub content_sha256: String,
    /// Every parameter's value after `--set` overrides.
    pub parameters: BTreeMap<String, f64>,
    pub steps: Vec<PlanStep>,
}

/// Reads the recipe at `recipe_path` and resolves it; `overrides` are `--set name=value`
/// pairs.
pub fn load_plan(
    recipe_path: &Path,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
    station: &StationFile,
) -> Result<Plan, Diagnostics> {
    let text = read_text(recipe_path)?;
    plan_from_text(recipe_path, &text, overrides, library, station)
}

/// [`load_plan`] for text already read.
pub fn plan_from_text(
    path: &Path,
    text: &str,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
    station: &StationFile,
) -> Result<Plan, Diagnostics> {
    let source = Source { path, text };
    let root = parse_text(text).map_err(|i| source.diagnostics(vec![i]))?;
    let is_material = |m: &str| library.material(m).is_some();
    let (recipe, mut issues) = read_recipe(&root, &is_material);
    let Some(recipe) = recipe else { return Err(source.diagnostics(issues)) };
    let mut plan = match resolve(&recipe, overrides, library, station) {
        Ok(plan) if issues.is_empty() => plan,
        Ok(_) => return Err(source.diagnostics(issues)),
        Err(more) => {
            issues.extend(more);
            return Err(source.diagnostics(issues));
        }
    };
    plan.source_path = path.to_path_buf();
    plan.content_sha256 = hex::encode(sha2::Sha256::digest(text.as_bytes()));
    Ok(plan)
}

/// Resolves a parsed recipe; `source_path` and `content_sha256` are left empty.
pub fn resolve(
    recipe: &Recipe,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
    station: &StationFile,
) -> Result<Plan, Vec<Issue>> {
    let mut out = Vec::new();
    let parameters = parameter_values(recipe, overrides, &mut out);
    let resolution_g = station.resolution_g();
    let vessel = station.vessel(library);
    let mut remaining_g: HashMap<String, f64> = HashMap::new();
    let mut total_g = 0.0;
    let mut steps = Vec::new();
    for (index, step) in &recipe.steps {
        let index = *index;
        let path = format!("steps[{index}]");
        let step = match step {
            Step::Tare { .. } => Some(PlanStep::Tare),
            Step::Wait { duration, .. } => wait_seconds(duration, &parameters, &path, &mut out)
                .map(|seconds| PlanStep::Wait { seconds }),
            Step::Pour(p) => {
                let n = out.len();
                let material = library.material(&p.material.text);
                if material.is_none() {
                    out.push(
                        Issue::new(
                            "unknown-material",
                            format!("unknown material '{}'", p.material.text),
                        )
                        .at(p.material.span)
                        .at_path(format!("{path}.material"))
                        .help_opt(
                            library
                                .suggest_material(&p.material.text)
                                .map(|s| format!("did you mean '{s}'?")),
                        ),
                    );
                }
                let slot = station.slot(&p.from.text);
                if slot.is_none() {
                    let names: Vec<&str> = station.slots.keys().map(String::as_str).collect();
                    out.push(
                        Issue::new(
                            "unknown-slot",
                            format!("station '{}' has no slot '{}'", station.station, p.from.text),
                        )
                        .at(p.from.span)
                        .at_path(format!("{path}.from"))
                        .help(
                            did_you_mean(&p.from.text, names.iter().copied())
                                .unwrap_or_else(|| format!("its slots are {}", names.join(", "))),
                        ),
                    );
                }
                if let Some(into) = &p.into {
                    if !into.text.eq_ignore_ascii_case(&station.vessel.name) {
                        out.push(
                            Issue::new(
                                "unknown-vessel",
                                format!(
                                    "station '{}' has no vessel '{}'",
                                    station.station, into.text
                                ),
                            )
                            .at(into.span)
                            .at_path(format!("{path}.into"))
                            .help(format!("its receiving vessel is '{}'", station.vessel.name)),
                        );
                    }
                }
                let amount = quantity_value(&p.amount, &parameters, &path, "pour", &mut out);
                let tolerance = p
                    .tolerance
                    .as_ref()
                    .and_then(|t| quantity_value(t, &parameters, &path, "tolerance", &mut out));
                let (Some(material), Some((slot_name, slot)), Some(vessel), Some(amount)) =
                    (material, slot, vessel.as_ref(), amount)
                else {
                    continue;
                };
                if out.len() > n {
                    continue;
                }
                let Some(source) = station.container(&slot.container, library) else { continue };
                let density = material.density_g_per_ml();
                let to_g = |q: &Quantity, v: f64| {
                    if q.unit.dimension == Dimension::Volume {
                        v * density
                    } else {
                        v
                    }
                };
                let target_g = to_g(&p.amount, amount);
                let tolerance_g = match (&p.tolerance, tolerance) {
                    (Some(q), Some(v)) => to_g(q, v),
                    _ => default_tolerance_g(resolution_g),
                };
                let at_amount = |i: Issue| i.at(p.amount.span).at_path(format!("{path}.pour"));
                // The slot's contents: a recipe pours what the station says is there.
                let fill_g = match &slot.contents {
                    Some(c) => {
                        let holds = library.material(&c.material).map(|m| m.id.as_str());
                        if holds != Some(material.id.as_str()) {
                            out.push(
                                Issue::new(
                                    "wrong-material",
                                    format!(
                                        "slot {slot_name} of station '{}' holds {}, not {}",
                                        station.station, c.material, material.id
                                    ),
                                )
                                .at(p.material.span)
                                .at_path(format!("{path}.material")),
                            );
                            continue;
                        }
                        c.fill_g
                    }
                    None => {
                        out.push(
                            Issue::new(
                                "empty-slot",
                                format!(
                                    "slot {slot_name} of station '{}' declares no contents",
                                    station.station
                                ),
                            )
                            .at(p.from.span)
                            .at_path(format!("{path}.from")),
                        );
                        continue;
                    }
                };
                let left = remaining_g.entry(slot_name.to_string()).or_insert(fill_g);
                let source_fill_g = *left;
                let full_g = source.capacity_ml * density;
                if target_g > full_g {
                    out.push(at_amount(Issue::new(
                        "over-capacity",
                        format!("{target_g:.1} g of {} is more than container {} holds when full ({full_g:.0} g)", material.id, source.id),
                    )));
                } else if target_g > *left + 1e-9 {
                    out.push(at_amount(Issue::new(
                        "not-enough",
                        format!("{target_g:.1} g of {} is more than slot {slot_name} still holds ({:.1} g of the {fill_g} g it started with)", material.id, *left),
                    )));
                }
                *left = (*left - target_g).max(0.0);
                total_g += target_g;
                if total_g > vessel.capacity_g {
                    out.push(at_amount(Issue::new(
                        "vessel-full",
                        format!("after this pour the vessel would hold {total_g:.1} g, above its capacity {} g", vessel.capacity_g),
                    )));
                } else if total_g + vessel.empty_g > station.capacity_g() {
                    out.push(at_amount(Issue::new(
                        "balance-overload",
                        format!("after this pour the balance would carry {:.1} g, above its capacity {} g", total_g + vessel.empty_g, station.capacity_g()),
                    )));
                }
                if let Some(q) = &p.tolerance {
                    let at_tol = |i: Issue| i.at(q.span).at_path(format!("{path}.tolerance"));
                    if tolerance_g + 1e-12 < resolution_g {
                        out.push(at_tol(Issue::new(
                            "tolerance-too-fine",
                            format!("tolerance {tolerance_g} g is finer than the balance reads ({resolution_g} g)"),
                        )));
                    } else if tolerance_g >= target_g {
                        out.push(at_tol(Issue::new(
                            "tolerance-too-coarse",
                            format!("tolerance {tolerance_g} g is not smaller than the amount {target_g} g"),
                        )));
                    }
                }
                if let Some(size) = material.particle_size_mm() {
                    let needed = MIN_OPENING_PARTICLE_DIAMETERS * size;
                    if source.opening_diameter_mm < needed {
                        out.push(
                            Issue::new(
                                "opening-too-narrow",
                                format!(
                                    "{} ({size} mm particles) jams in the {} mm opening of container {}; granules need at least {needed:.1} mm",
                                    material.id, source.opening_diameter_mm, source.id
                                ),
                            )
                            .at(p.from.span)
                            .at_path(format!("{path}.from")),
                        );
                    }
                }
                Some(PlanStep::Pour(PourStep {
                    index,
                    target_g,
                    tolerance_g,
                    material: material.clone(),
                    source_slot: slot_name.to_string(),
                    source: source.clone(),
                    source_pose: Pose::from_array(slot.pose),
                    source_fill_g,
                    vessel: vessel.clone(),
                    line: p.span.line,
                }))
            }
        };
        steps.extend(step);
    }
    if out.is_empty() {
        Ok(Plan {
            recipe_name: recipe.name.clone(),
            source_path: PathBuf::new(),
            content_sha256: String::new(),
            parameters,
            steps,
        })
    } else {
        Err(out)
    }
}

/// Defaults, then `--set` overrides, each checked against the declared range.
fn parameter_values(
    recipe: &Recipe,
    overrides: &[(String, String)],
    out: &mut Vec<Issue>,
) -> BTreeMap<String, f64> {
    let mut values: BTreeMap<String, f64> =
        recipe.parameters.iter().map(|p| (p.name.clone(), p.default)).collect();
    for (name, text) in overrides {
        let Some(p) = recipe.parameter(name) else {
            let names: Vec<&str> = recipe.parameters.iter().map(|p| p.name.as_str()).collect();
            let help = did_you_mean(name, names.iter().copied()).unwrap_or_else(|| {
                if names.is_empty() {
                    "this recipe declares no parameters".into()
                } else {
                    format!("its parameters are {}", names.join(", "))
                }
            });
            out.push(
                Issue::new(
                    "unknown-parameter",
                    format!("--set {name}: the recipe has no parameter '{name}'"),
                )
                .help(help),
            );
            continue;
        };
        let scalar = Scalar { text: text.trim().to_string(), style: Style::Plain };
        let v = match scalar_number(&scalar) {
            Ok(v) => v,
            Err(m) => {
                out.push(
                    Issue::new("invalid-number", format!("--set {name}={text}: {m}")).at(p.span),
                );
                continue;
            }
        };
        if p.min.is_some_and(|lo| v < lo) || p.max.is_some_and(|hi| v > hi) {
            let range = format!(
                "{} to {}",
                p.min.map_or("-".into(), |v| v.to_string()),
                p.max.map_or("-".into(), |v| v.to_string())
            );
            out.push(
                Issue::new(
                    "out-of-range",
                    format!("--set {name}={text}: outside the declared range {range}"),
                )
                .at(p.span)
                .at_path(format!("parameters.{name}")),
            );
            continue;
        }
        values.insert(name.clone(), v);
    }
    values
}

/// The value of a quantity in its base unit (g, ml, s): positive and finite.
fn quantity_value(
    q: &Quantity,
    params: &BTreeMap<String, f64>,
    path: &str,
    field: &str,
    out: &mut Vec<Issue>,
) -> Option<f64> {
    let at = format!("{path}.{field}");
    if field != "wait" && q.unit.dimension == Dimension::Time {
        out.push(
            Issue::new(
                "wrong-unit",
                format!("'{}' is a time; a {field} is a mass or a volume", q.unit.name),
            )
            .at(q.span)
            .at_path(at),
        );
        return None;
    }
    for t in &q.terms {
        if let Term::Param { name, span } = t {
            if !params.contains_key(name) {
                out.push(
                    Issue::new("unknown-parameter", format!("unknown parameter '{name}'"))
                        .at(*span)
                        .at_path(at.clone()),
                );
                return None;
            }
        }
    }
    let v = q.evaluate(|n| params.get(n).copied())?;
    if !(v.is_finite() && v > 0.0) {
        out.push(
            Issue::new(
                "not-positive",
                format!("the {field} must be positive and finite, found {v}"),
            )
            .at(q.span)
            .at_path(at),
        );
        return None;
    }
    Some(v)
}

fn wait_seconds(
    q: &Quantity,
    params: &BTreeMap<String, f64>,
    path: &str,
    out: &mut Vec<Issue>,
) -> Option<f64> {
    if q.unit.dimension != Dimension::Time {
        out.push(
            Issue::new(
                "wrong-unit",
                format!("'{}' is not a time; wait takes s, ms or min", q.unit.name),
            )
            .at(q.span)
            .at_path(format!("{path}.wait")),
        );
        return None;
    }
    let s = quantity_value(q, params, path, "wait", out)?;
    if s > MAX_WAIT_S {
        out.push(
            Issue::new(
                "wait-too-long",
                format!("a wait of {s} s is longer than the limit of {MAX_WAIT_S} s"),
            )
            .at(q.span)
            .at_path(format!("{path}.wait")),
        );
        return None;
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (ProfileLibrary, StationFile) {
        (ProfileLibrary::builtin().unwrap(), StationFile::builtin_default().unwrap())
    }

    fn recipe_path(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../recipes").join(name)
    }

    fn pours(plan: &Plan) -> Vec<&PourStep> {
        plan.steps
            .iter()
            .filter_map(|s| match s {
                PlanStep::Pour(p) => Some(p),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn overrides_scale_amounts_and_volumes_go_through_density() {
        let (lib, station) = setup();
        let overrides = [("servings".to_string(), "2".to_string())];
        let plan = load_plan(&recipe_path("vinaigrette.yaml"), &overrides, &lib, &station).unwrap();
        assert_eq!(plan.parameters["servings"], 2.0);
        let p = pours(&plan);
        assert_eq!(
            (p[0].target_g, p[0].source_slot.as_str(), p[0].source.id.as_str()),
            (60.0, "C", "C")
        );
        assert_eq!(p[0].tolerance_g, 1.0, "default tolerance on a 0.01 g balance");
        assert_eq!(p[1].tolerance_g, 0.5);
        assert!((p[2].target_g - 2.0 * 14.7868 * 1.42).abs() < 1e-9);
        assert!((p[3].target_g - 30.0 * 0.9982).abs() < 1e-9);
        assert_eq!(p[3].vessel.name, "V");
        assert_eq!(p[0].line, 9);
        assert_eq!(p[0].index, 0);
        assert!(matches!(plan.steps[3], PlanStep::Wait { seconds } if seconds == 3.0));
        assert_eq!(plan.content_sha256.len(), 64);
        assert_eq!(plan.recipe_name, "soy vinaigrette");
    }

    #[test]
    fn repeated_pours_draw_down_the_source() {
        let (lib, station) = setup();
        let plan = load_plan(&recipe_path("calibration-series.yaml"), &[], &lib, &station).unwrap();
        let fills: Vec<f64> = pours(&plan).iter().map(|p| p.source_fill_g).collect();
        assert_eq!(fills, [250.0, 240.0, 220.0]);
    }

    #[test]
    fn bad_overrides_are_reported_with_suggestions() {
        let (lib, station) = setup();
        let path = recipe_path("vinaigrette.yaml");
        let e = load_plan(&path, &[("serving".into(), "2".into())], &lib, &station).unwrap_err();
        assert_eq!(e.0[0].issue.code, "unknown-parameter");
        assert_eq!(e.0[0].issue.help.as_deref(), Some("did you mean 'servings'?"));
        let e = load_plan(&path, &[("servings".into(), "9".into())], &lib, &station).unwrap_err();
        assert_eq!(e.0[0].issue.code, "out-of-range");
        assert_eq!(e.0[0].issue.span.map(|s| s.line), Some(7));
        let e = load_plan(&path, &[("servings".into(), "two".into())], &lib, &station).unwrap_err();
        assert_eq!(e.0[0].issue.code, "invalid-number");
    }

    #[test]
    fn every_shipped_recipe_resolves_on_the_default_station() {
        let (lib, station) = setup();
        for e in std::fs::read_dir(recipe_path("")).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "yaml") {
                let plan = load_plan(&p, &[], &lib, &station).unwrap_or_else(|d| panic!("{d}"));
                assert!(!pours(&plan).is_empty(), "{}", p.display());
            }
        }
    }
}
