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

use quama_station::Pose;
use serde::Serialize;
use sha2::Digest;

use crate::language::budget;
use crate::language::diagnostic::{did_you_mean, Diagnostics, Issue, Source};
use crate::language::profile::{ContainerProfile, MaterialKind, MaterialProfile, ProfileLibrary};
use crate::language::recipe::units::{Dimension, Quantity, Term};
use crate::language::recipe::{read_recipe, PourSpec, Recipe, Step};
use crate::language::station_file::{default_tolerance_g, SlotConfig, StationFile, Vessel};
use crate::language::yaml::{parse_text, read_text};
use crate::language::yaml::{scalar_number, Scalar, Style};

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
    /// The pour's time budget, seconds: its own, the station's default, or the protocol
    /// rule ([`crate::language::budget`]).
    pub time_limit_s: f64,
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
    let mut r = Resolver {
        library,
        station,
        parameters: &parameters,
        vessel: station.vessel(library),
        remaining_g: HashMap::new(),
        total_g: 0.0,
        out,
    };
    let mut steps = Vec::new();
    for (index, step) in &recipe.steps {
        let path = format!("steps[{index}]");
        let step = match step {
            Step::Tare { .. } => Some(PlanStep::Tare),
            Step::Wait { duration, .. } => wait_seconds(duration, &parameters, &path, &mut r.out)
                .map(|seconds| PlanStep::Wait { seconds }),
            Step::Pour(p) => r.pour(*index, p, &path).map(PlanStep::Pour),
        };
        steps.extend(step);
    }
    if r.out.is_empty() {
        Ok(Plan {
            recipe_name: recipe.name.clone(),
            source_path: PathBuf::new(),
            content_sha256: String::new(),
            parameters,
            steps,
        })
    } else {
        Err(r.out)
    }
}

/// The state of resolving one recipe: what each slot still holds, what the vessel holds,
/// and the problems found so far.
struct Resolver<'a> {
    library: &'a ProfileLibrary,
    station: &'a StationFile,
    parameters: &'a BTreeMap<String, f64>,
    vessel: Option<Vessel>,
    remaining_g: HashMap<String, f64>,
    total_g: f64,
    out: Vec<Issue>,
}

/// A pour's names, found in the library and the station.
struct Found<'a> {
    material: &'a MaterialProfile,
    slot_name: &'a str,
    slot: &'a SlotConfig,
    source: &'a ContainerProfile,
}

impl<'a> Resolver<'a> {
    fn pour(&mut self, index: usize, p: &PourSpec, path: &str) -> Option<PourStep> {
        let errors_before = self.out.len();
        let found = self.find(p, path);
        let amount = quantity_value(&p.amount, self.parameters, path, "pour", &mut self.out);
        let tolerance = p
            .tolerance
            .as_ref()
            .and_then(|t| quantity_value(t, self.parameters, path, "tolerance", &mut self.out));
        let time_limit_s = p
            .time_limit
            .as_ref()
            .and_then(|q| time_limit_seconds(q, self.parameters, path, &mut self.out));
        let (found, amount, vessel) = (found?, amount?, self.vessel.clone()?);
        if self.out.len() > errors_before {
            return None;
        }
        let fill_g = self.contents_g(&found, p, path)?;
        let density = found.material.density_g_per_ml();
        let to_g = |q: &Quantity, v: f64| match q.unit.dimension {
            Dimension::Volume => v * density,
            _ => v,
        };
        let target_g = to_g(&p.amount, amount);
        let tolerance_g = match (&p.tolerance, tolerance) {
            (Some(q), Some(v)) => to_g(q, v),
            _ => default_tolerance_g(self.station.resolution_g()),
        };
        let source_fill_g = *self.remaining_g.entry(found.slot_name.to_string()).or_insert(fill_g);
        self.check_amount(&found, p, path, target_g, fill_g, &vessel);
        if let Some(q) = &p.tolerance {
            self.check_tolerance(q, path, tolerance_g, target_g);
        }
        self.check_opening(&found, p, path);
        self.check_minimum(&found, p, path, target_g);
        let time_limit_s = time_limit_s
            .or(self.station.pour_time_limit_s)
            .unwrap_or_else(|| budget::default_time_limit_s(target_g));
        Some(PourStep {
            index,
            target_g,
            tolerance_g,
            material: found.material.clone(),
            source_slot: found.slot_name.to_string(),
            source: found.source.clone(),
            source_pose: Pose::from_array(found.slot.pose),
            source_fill_g,
            vessel,
            line: p.span.line,
            time_limit_s,
        })
    }

    /// Looks up the material, the slot and its container, and the vessel named by `into`.
    fn find(&mut self, p: &PourSpec, path: &str) -> Option<Found<'a>> {
        let (library, station) = (self.library, self.station);
        let material = library.material(&p.material.text);
        if material.is_none() {
            let help =
                library.suggest_material(&p.material.text).map(|s| format!("did you mean '{s}'?"));
            self.out.push(
                Issue::new("unknown-material", format!("unknown material '{}'", p.material.text))
                    .at(p.material.span)
                    .at_path(format!("{path}.material"))
                    .help_opt(help),
            );
        }
        let slot = station.slot(&p.from.text);
        if slot.is_none() {
            let names: Vec<&str> = station.slots.keys().map(String::as_str).collect();
            let help = did_you_mean(&p.from.text, names.iter().copied())
                .unwrap_or_else(|| format!("its slots are {}", names.join(", ")));
            let message = format!("station '{}' has no slot '{}'", station.station, p.from.text);
            self.out.push(
                Issue::new("unknown-slot", message)
                    .at(p.from.span)
                    .at_path(format!("{path}.from"))
                    .help(help),
            );
        }
        if let Some(into) =
            p.into.as_ref().filter(|i| !i.text.eq_ignore_ascii_case(&station.vessel.name))
        {
            let message = format!("station '{}' has no vessel '{}'", station.station, into.text);
            self.out.push(
                Issue::new("unknown-vessel", message)
                    .at(into.span)
                    .at_path(format!("{path}.into"))
                    .help(format!("its receiving vessel is '{}'", station.vessel.name)),
            );
        }
        let (slot_name, slot) = slot?;
        let source = station.container(&slot.container, library)?;
        Some(Found { material: material?, slot_name, slot, source })
    }

    /// What the slot held at the start; a recipe pours only what the station says is there.
    fn contents_g(&mut self, f: &Found<'_>, p: &PourSpec, path: &str) -> Option<f64> {
        let station = &self.station.station;
        let Some(c) = &f.slot.contents else {
            let message =
                format!("slot {} of station '{station}' declares no contents", f.slot_name);
            self.out.push(
                Issue::new("empty-slot", message).at(p.from.span).at_path(format!("{path}.from")),
            );
            return None;
        };
        let holds = self.library.material(&c.material).map(|m| m.id.as_str());
        if holds != Some(f.material.id.as_str()) {
            let message = format!(
                "slot {} of station '{station}' holds {}, not {}",
                f.slot_name, c.material, f.material.id
            );
            self.out.push(
                Issue::new("wrong-material", message)
                    .at(p.material.span)
                    .at_path(format!("{path}.material")),
            );
            return None;
        }
        Some(c.fill_g)
    }

    /// The amount fits the source (full, and what is left of it) and the vessel and balance.
    fn check_amount(
        &mut self,
        f: &Found<'_>,
        p: &PourSpec,
        path: &str,
        target_g: f64,
        fill_g: f64,
        vessel: &Vessel,
    ) {
        let at = |code, message: String| {
            Issue::new(code, message).at(p.amount.span).at_path(format!("{path}.pour"))
        };
        let (id, slot) = (&f.material.id, f.slot_name);
        let full_g = f.source.capacity_ml * f.material.density_g_per_ml();
        let left = self.remaining_g.entry(slot.to_string()).or_insert(fill_g);
        if target_g > full_g {
            let m = format!(
                "{target_g:.1} g of {id} is more than container {} holds when full ({full_g:.0} g)",
                f.source.id
            );
            self.out.push(at("over-capacity", m));
        } else if target_g > *left + 1e-9 {
            let m = format!(
                "{target_g:.1} g of {id} is more than slot {slot} still holds ({:.1} g of the {fill_g} g it started with)",
                *left
            );
            self.out.push(at("not-enough", m));
        }
        *left = (*left - target_g).max(0.0);
        self.total_g += target_g;
        let total_g = self.total_g;
        let on_balance_g = total_g + vessel.empty_g;
        let balance_g = self.station.capacity_g();
        if total_g > vessel.capacity_g {
            let m = format!(
                "after this pour the vessel would hold {total_g:.1} g, above its capacity {} g",
                vessel.capacity_g
            );
            self.out.push(at("vessel-full", m));
        } else if on_balance_g > balance_g {
            let m = format!("after this pour the balance would carry {on_balance_g:.1} g, above its capacity {balance_g} g");
            self.out.push(at("balance-overload", m));
        }
    }

    /// A tolerance no finer than the balance reads, and smaller than the amount.
    fn check_tolerance(&mut self, q: &Quantity, path: &str, tolerance_g: f64, target_g: f64) {
        let resolution_g = self.station.resolution_g();
        let at = |code, message: String| {
            Issue::new(code, message).at(q.span).at_path(format!("{path}.tolerance"))
        };
        if tolerance_g + 1e-12 < resolution_g {
            let m = format!(
                "tolerance {tolerance_g} g is finer than the balance reads ({resolution_g} g)"
            );
            self.out.push(at("tolerance-too-fine", m));
        } else if tolerance_g >= target_g {
            let m =
                format!("tolerance {tolerance_g} g is not smaller than the amount {target_g} g");
            self.out.push(at("tolerance-too-coarse", m));
        }
    }

    /// The target is no less than the station can pour: one particle of a granule (a pour
    /// lands whole particles), or for a liquid ten steps of the balance's readability (the
    /// reading it stops on is the only measure of the pour).
    fn check_minimum(&mut self, f: &Found<'_>, p: &PourSpec, path: &str, target_g: f64) {
        let (minimum_g, why) = match &f.material.kind {
            MaterialKind::Granular(g) => {
                (g.particle_mass_mean_g.value, format!("one {} particle", f.material.id))
            }
            MaterialKind::Liquid(_) => (
                10.0 * self.station.resolution_g(),
                "ten steps of the balance's readability".into(),
            ),
        };
        if target_g + 1e-12 < minimum_g {
            let m =
                format!("{target_g} g is below what the station can pour: {why} is {minimum_g} g");
            self.out.push(
                Issue::new("below-minimum-pour", m)
                    .at(p.amount.span)
                    .at_path(format!("{path}.pour"))
                    .help(format!("pour at least {minimum_g} g")),
            );
        }
    }

    /// Granules pass the source's opening without jamming.
    fn check_opening(&mut self, f: &Found<'_>, p: &PourSpec, path: &str) {
        let Some(size) = f.material.particle_size_mm() else { return };
        let needed = MIN_OPENING_PARTICLE_DIAMETERS * size;
        if f.source.opening_diameter_mm < needed {
            let m = format!(
                "{} ({size} mm particles) jams in the {} mm opening of container {}; granules need at least {needed:.1} mm",
                f.material.id, f.source.opening_diameter_mm, f.source.id
            );
            self.out.push(
                Issue::new("opening-too-narrow", m).at(p.from.span).at_path(format!("{path}.from")),
            );
        }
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
    if field != "wait" && field != "time_limit" && q.unit.dimension == Dimension::Time {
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

/// A pour's time limit: a time, positive, at most [`budget::MAX_TIME_LIMIT_S`].
fn time_limit_seconds(
    q: &Quantity,
    params: &BTreeMap<String, f64>,
    path: &str,
    out: &mut Vec<Issue>,
) -> Option<f64> {
    let at = format!("{path}.time_limit");
    if q.unit.dimension != Dimension::Time {
        out.push(
            Issue::new(
                "wrong-unit",
                format!("'{}' is not a time; a time limit takes s, ms or min", q.unit.name),
            )
            .at(q.span)
            .at_path(at),
        );
        return None;
    }
    let s = quantity_value(q, params, path, "time_limit", out)?;
    if s > budget::MAX_TIME_LIMIT_S {
        out.push(
            Issue::new(
                "time-limit-too-long",
                format!(
                    "a time limit of {s} s is longer than the limit of {} s",
                    budget::MAX_TIME_LIMIT_S
                ),
            )
            .at(q.span)
            .at_path(at),
        );
        return None;
    }
    Some(s)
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

    fn plan_of(text: &str, station: &StationFile) -> Result<Plan, Diagnostics> {
        let lib = ProfileLibrary::builtin().unwrap();
        plan_from_text(Path::new("t.yaml"), text, &[], &lib, station)
    }

    #[test]
    fn time_limits_come_from_the_step_the_station_or_the_protocol_rule() {
        let (_, mut station) = setup();
        let text = "recipe: t\nsteps:\n  - pour 10 g water from A in 0.5 min\n  - pour 10 g water from A\n  - pour 70 g water from A\n";
        let limits = |plan: &Plan| pours(plan).iter().map(|p| p.time_limit_s).collect::<Vec<_>>();
        assert_eq!(limits(&plan_of(text, &station).unwrap()), [30.0, 15.0, 25.0]);
        station.pour_time_limit_s = Some(40.0);
        assert_eq!(limits(&plan_of(text, &station).unwrap()), [30.0, 40.0, 40.0]);
        let code = |t: &str| {
            let e = plan_of(&format!("recipe: t\nsteps:\n  - {t}\n"), &station).unwrap_err();
            (e.0[0].issue.code, e.0[0].issue.path.clone())
        };
        let at = Some("steps[0].time_limit".to_string());
        assert_eq!(code("pour 10 g water from A in 5 g"), ("wrong-unit", at.clone()));
        assert_eq!(code("pour 10 g water from A in 11 min"), ("time-limit-too-long", at.clone()));
        assert_eq!(code("pour 10 g water from A in 0 s"), ("not-positive", at));
    }

    #[test]
    fn a_target_below_what_the_station_can_pour_is_refused() {
        let (_, station) = setup();
        let e = plan_of("recipe: t\nsteps:\n  - pour 0.05 g water from A\n", &station).unwrap_err();
        assert_eq!(e.0[0].issue.code, "below-minimum-pour");
        assert_eq!(e.0[0].issue.help.as_deref(), Some("pour at least 0.1 g"));
        let e = plan_of("recipe: t\nsteps:\n  - pour 0.02 g coix from E\n", &station).unwrap_err();
        assert_eq!(e.0[0].issue.code, "below-minimum-pour", "{e}");
        assert!(plan_of("recipe: t\nsteps:\n  - pour 0.5 g water from A\n", &station).is_ok());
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
