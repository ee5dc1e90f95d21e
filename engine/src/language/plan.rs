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
use crate::language::profile::{
    normalize_name, ContainerProfile, MaterialKind, MaterialProfile, ProfileLibrary,
};
use crate::language::recipe::units::{Dimension, Quantity, Term};
use crate::language::recipe::{read_recipe, Named, PourDecl, Recipe, SourceDecl, Step};
use crate::language::station_file::{
    default_tolerance_g, SimBalanceProfile, SlotConfig, StationFile, Vessel,
};
use crate::language::yaml::{detect_kind, parse_text, read_text, DocKind};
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
    /// What each source container holds at the start, and who said so.
    pub sources: Vec<PlannedSource>,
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
    // As `validate` reads it: by its kind first, so that both say the same of a bad file.
    match detect_kind(&root) {
        Ok(DocKind::Recipe) => {}
        Ok(kind) => return Err(source.diagnostics(vec![not_a_recipe(kind, &root)])),
        Err(issue) => return Err(source.diagnostics(vec![issue])),
    }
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

/// A station or profile file given where a recipe was expected: what it is and where it goes.
fn not_a_recipe(kind: DocKind, root: &crate::language::yaml::Node) -> Issue {
    let help = match kind {
        DocKind::Station => "a station file is given with --station FILE",
        _ => "profiles are given as a folder with --profiles DIR (or a station file's `profiles:`)",
    };
    Issue::new("not-a-recipe", format!("this is a {} file, not a recipe", kind.name()))
        .at(root.span)
        .help(help)
}

/// Resolves a parsed recipe for a station; `source_path` and `content_sha256` are left
/// empty. On a simulated station the sources hold what the recipe says (see
/// [`PlannedSource`]); on a hardware station they hold what the station file says, and a
/// recipe that disagrees is refused here, before anything moves.
pub fn resolve(
    recipe: &Recipe,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
    station: &StationFile,
) -> Result<Plan, Vec<Issue>> {
    let (steps, sources, parameters, out) = resolve_on(recipe, overrides, library, Some(station));
    if out.is_empty() {
        Ok(Plan {
            recipe_name: recipe.name.clone(),
            source_path: PathBuf::new(),
            content_sha256: String::new(),
            parameters,
            sources,
            steps,
        })
    } else {
        Err(out)
    }
}

/// Checks a recipe on its own, for no particular station: materials and containers exist
/// (a `from` names a container profile by id or alias), amounts and fills have units and fit
/// the container, granules pass its opening, tolerances are no finer than the finest
/// balance reads. A recipe that passes is right for some station.
pub fn check_standalone(
    recipe: &Recipe,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
) -> Vec<Issue> {
    resolve_on(recipe, overrides, library, None).3
}

type Resolved = (Vec<PlanStep>, Vec<PlannedSource>, BTreeMap<String, f64>, Vec<Issue>);

fn resolve_on(
    recipe: &Recipe,
    overrides: &[(String, String)],
    library: &ProfileLibrary,
    station: Option<&StationFile>,
) -> Resolved {
    let mut out = Vec::new();
    let parameters = parameter_values(recipe, overrides, &mut out);
    let mut r = Resolver {
        library,
        station,
        parameters: &parameters,
        vessel: station.and_then(|s| s.vessel(library)),
        sources: BTreeMap::new(),
        remaining_g: HashMap::new(),
        total_g: 0.0,
        out,
    };
    let drafts = r.bind(recipe);
    let mut steps = Vec::new();
    let mut drafts = drafts.into_iter();
    for (index, step) in &recipe.steps {
        let path = format!("steps[{index}]");
        let step = match step {
            Step::Tare { .. } => Some(PlanStep::Tare),
            Step::Wait { duration, .. } => wait_seconds(duration, &parameters, &path, &mut r.out)
                .map(|seconds| PlanStep::Wait { seconds }),
            Step::Pour(p) => match drafts.next() {
                Some(d) => r.pour(*index, p, &path, d).map(PlanStep::Pour),
                None => None,
            },
        };
        steps.extend(step);
    }
    let sources = std::mem::take(&mut r.sources).into_values().map(|b| b.planned).collect();
    let out = std::mem::take(&mut r.out);
    (steps, sources, parameters, out)
}

/// Extra fill a default gives over what the recipe pours from a source, as a factor.
pub const DEFAULT_FILL_MARGIN: f64 = 1.5;

/// The fill of a simulated source the recipe does not declare: half the container, or the
/// recipe's pours from it with margin where that is more, and never more than it holds.
pub fn default_fill_g(full_g: f64, poured_g: f64) -> f64 {
    (0.5 * full_g).max(DEFAULT_FILL_MARGIN * poured_g).ceil().min(full_g.floor())
}

/// Who said what a source holds at the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FillOrigin {
    /// The recipe's `sources:`.
    Recipe,
    /// The station file's slot (a hardware station's, or a simulated one's matching default).
    Station,
    /// Not declared anywhere: the material of the first pour, at [`default_fill_g`].
    Default,
}

/// What a source container holds when the run starts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedSource {
    /// The station slot (without a station: the container's id).
    pub slot: String,
    pub container: String,
    pub material: String,
    pub fill_g: f64,
    pub origin: FillOrigin,
    /// What the recipe pours from it in all, g.
    pub poured_g: f64,
}

impl PlannedSource {
    /// One line for the run's output: what stands where and why.
    pub fn describe(&self) -> String {
        let why = match self.origin {
            FillOrigin::Recipe => "as the recipe declares".to_string(),
            FillOrigin::Station => "as the station file says".to_string(),
            FillOrigin::Default => format!(
                "not declared: the recipe's {:.1} g from it with margin, at least half full",
                self.poured_g
            ),
        };
        format!(
            "source {}: {:.1} g {} in container {} ({why})",
            self.slot, self.fill_g, self.material, self.container
        )
    }
}

/// The state of resolving one recipe: what each source holds and still holds, what the
/// vessel holds, and the problems found so far.
struct Resolver<'a> {
    library: &'a ProfileLibrary,
    station: Option<&'a StationFile>,
    parameters: &'a BTreeMap<String, f64>,
    vessel: Option<Vessel>,
    sources: BTreeMap<String, Bound<'a>>,
    remaining_g: HashMap<String, f64>,
    total_g: f64,
    out: Vec<Issue>,
}

/// A source name found on the station (a slot) or, without one, in the library.
#[derive(Clone)]
struct Site<'a> {
    key: String,
    container: &'a ContainerProfile,
    slot: Option<&'a SlotConfig>,
}

/// A source with its contents decided.
struct Bound<'a> {
    material: &'a MaterialProfile,
    planned: PlannedSource,
}

/// A pour's names, found before its amounts are checked.
struct Draft<'a> {
    material: Option<&'a MaterialProfile>,
    site: Option<Site<'a>>,
    amount_g: Option<f64>,
}

impl<'a> Resolver<'a> {
    /// Simulated stations (and no station) are built from the recipe; hardware is as it is.
    fn world_from_recipe(&self) -> bool {
        self.station.is_none_or(|s| !s.is_hardware())
    }

    /// Finds every pour's material and source, and decides what each source holds: the
    /// recipe's declaration, the hardware station's slot, or the first pour's material.
    fn bind(&mut self, recipe: &Recipe) -> Vec<Draft<'a>> {
        let mut drafts = Vec::new();
        for (index, step) in &recipe.steps {
            let Step::Pour(p) = step else { continue };
            let path = format!("steps[{index}]");
            let material = self.material(&p.material, &format!("{path}.material"));
            let site = self.site(&p.from, &format!("{path}.from"));
            self.check_into(p, &path);
            let amount = quantity_value(&p.amount, self.parameters, &path, "pour", &mut Vec::new());
            let amount_g = match (amount, material) {
                (Some(v), Some(m)) => Some(grams(&p.amount, v, m)),
                _ => None,
            };
            drafts.push(Draft { material, site, amount_g });
        }
        let mut declared: BTreeMap<String, &SourceDecl> = BTreeMap::new();
        for decl in &recipe.sources {
            let path = format!("sources.{}", decl.name.text);
            let (Some(site), Some(material)) = (
                self.site(&decl.name, &path),
                self.material(&decl.material, &format!("{path}.material")),
            ) else {
                continue;
            };
            if declared.insert(site.key.clone(), decl).is_some() {
                self.out.push(
                    Issue::new(
                        "duplicate-source",
                        format!("source {} is declared twice", site.key),
                    )
                    .at(decl.name.span)
                    .at_path(path),
                );
                continue;
            }
            let poured_g = poured_from(&drafts, &site.key);
            let full_g = site.container.capacity_ml * material.density_g_per_ml();
            let fill_g = match &decl.fill {
                Some(q) => {
                    let Some(v) = quantity_value(q, self.parameters, &path, "fill", &mut self.out)
                    else {
                        continue;
                    };
                    let fill_g = grams(q, v, material);
                    if fill_g > full_g + 1e-9 {
                        let m = format!(
                            "{fill_g:.1} g of {} do not fit in container {} ({:.0} ml holds {full_g:.0} g)",
                            material.id, site.container.id, site.container.capacity_ml
                        );
                        self.out.push(
                            Issue::new("over-capacity", m)
                                .at(q.span)
                                .at_path(format!("{path}.fill")),
                        );
                        continue;
                    }
                    fill_g
                }
                None => default_fill_g(full_g, poured_g),
            };
            if !self.world_from_recipe() {
                self.check_loaded(&site, material, decl);
            }
            let fill_g =
                match (self.world_from_recipe(), site.slot.and_then(|s| s.contents.as_ref())) {
                    (false, Some(c)) => c.fill_g,
                    _ => fill_g,
                };
            let planned = PlannedSource {
                slot: site.key.clone(),
                container: site.container.id.clone(),
                material: material.id.clone(),
                fill_g,
                origin: if self.world_from_recipe() {
                    FillOrigin::Recipe
                } else {
                    FillOrigin::Station
                },
                poured_g,
            };
            self.sources.insert(site.key.clone(), Bound { material, planned });
        }
        // Undeclared sources: the station's contents on hardware, else the first pour's.
        for (d, (_, p)) in drafts.iter().zip(pours(recipe)) {
            let (Some(site), Some(material)) = (&d.site, d.material) else { continue };
            if self.sources.contains_key(&site.key) {
                continue;
            }
            let poured_g = poured_from(&drafts, &site.key);
            let full_g = site.container.capacity_ml * material.density_g_per_ml();
            let station_contents = site.slot.and_then(|s| s.contents.as_ref());
            let (material, fill_g, origin) = if self.world_from_recipe() {
                let same = station_contents.filter(|c| {
                    self.library.material(&c.material).is_some_and(|m| m.id == material.id)
                        && c.fill_g >= DEFAULT_FILL_MARGIN * poured_g
                });
                match same {
                    Some(c) => (material, c.fill_g, FillOrigin::Station),
                    None => (material, default_fill_g(full_g, poured_g), FillOrigin::Default),
                }
            } else {
                let station = self.station.map_or("", |s| s.station.as_str());
                let held = station_contents.and_then(|c| self.library.material(&c.material));
                match (station_contents, held) {
                    (Some(c), Some(m)) => (m, c.fill_g, FillOrigin::Station),
                    _ => {
                        let m = format!(
                            "slot {} of station '{station}' declares no contents",
                            site.key
                        );
                        self.out.push(
                            Issue::new("empty-slot", m)
                                .at(p.from.span)
                                .at_path(format!("{}.from", step_path(recipe, p)))
                                .help(format!(
                                    "load {} into slot {} and give it `contents: {{material: {}, fill_g: ...}}` in the station file",
                                    material.id, site.key, material.id
                                )),
                        );
                        continue;
                    }
                }
            };
            let planned = PlannedSource {
                slot: site.key.clone(),
                container: site.container.id.clone(),
                material: material.id.clone(),
                fill_g,
                origin,
                poured_g,
            };
            self.sources.insert(site.key.clone(), Bound { material, planned });
        }
        drafts
    }

    /// On hardware a declared source must be what the station file says stands there.
    fn check_loaded(&mut self, site: &Site<'_>, material: &MaterialProfile, decl: &SourceDecl) {
        let station = self.station.map_or("", |s| s.station.as_str());
        let there = site
            .slot
            .and_then(|s| s.contents.as_ref())
            .and_then(|c| self.library.material(&c.material));
        if there.is_some_and(|m| m.id == material.id) {
            return;
        }
        let what = there.map_or("nothing".to_string(), |m| m.id.clone());
        self.out.push(
            Issue::new(
                "source-mismatch",
                format!(
                    "the recipe declares {} in {}, but station '{station}' has {what} there",
                    material.id, site.key
                ),
            )
            .at(decl.material.span)
            .at_path(format!("sources.{}.material", decl.name.text))
            .help(format!(
                "load {} into slot {} (container {}) and record it in the station file's `contents`",
                material.id, site.key, site.container.id
            )),
        );
    }

    fn material(&mut self, name: &Named, path: &str) -> Option<&'a MaterialProfile> {
        let library = self.library;
        let material = library.material(&name.text);
        if material.is_none() {
            let help = library.suggest_material(&name.text).map(|s| format!("did you mean '{s}'?"));
            self.out.push(
                Issue::new("unknown-material", format!("unknown material '{}'", name.text))
                    .at(name.span)
                    .at_path(path.to_string())
                    .help_opt(help),
            );
        }
        material
    }

    /// A source name: a slot of the station (by its name, or by its container's id or
    /// alias), or without a station a container of the library.
    fn site(&mut self, name: &Named, path: &str) -> Option<Site<'a>> {
        let library = self.library;
        let Some(station) = self.station else {
            let Some(container) = library.container(&name.text) else {
                let help = library
                    .suggest_container(&name.text)
                    .map(|s| format!("did you mean '{s}'?"))
                    .unwrap_or_else(|| {
                        let ids: Vec<&str> =
                            library.containers().iter().map(|c| c.id.as_str()).collect();
                        format!(
                            "known containers: {}; or check against a station with --station FILE",
                            ids.join(", ")
                        )
                    });
                self.out.push(
                    Issue::new("unknown-container", format!("unknown container '{}'", name.text))
                        .at(name.span)
                        .at_path(path.to_string())
                        .help(help),
                );
                return None;
            };
            return Some(Site { key: container.id.clone(), container, slot: None });
        };
        let found = match station.slot(&name.text) {
            Some(found) => Some(found),
            None => {
                // `from the jug`: the slot whose container is called that.
                let wanted = library.container(&name.text).map(|c| c.id.as_str());
                let named = |c: &ContainerProfile| {
                    Some(c.id.as_str()) == wanted
                        || normalize_name(&c.id) == normalize_name(&name.text)
                        || c.aliases.iter().any(|a| normalize_name(a) == normalize_name(&name.text))
                };
                let matches: Vec<(&str, &SlotConfig)> = station
                    .slots
                    .iter()
                    .filter(|(_, s)| station.container(&s.container, library).is_some_and(named))
                    .map(|(k, v)| (k.as_str(), v))
                    .collect();
                if matches.len() > 1 {
                    let names: Vec<&str> = matches.iter().map(|(k, _)| *k).collect();
                    self.out.push(
                        Issue::new(
                            "ambiguous-source",
                            format!(
                                "'{}' is the container of slots {} of station '{}'",
                                name.text,
                                names.join(" and "),
                                station.station
                            ),
                        )
                        .at(name.span)
                        .at_path(path.to_string())
                        .help("name the slot"),
                    );
                    return None;
                }
                matches.into_iter().next()
            }
        };
        let Some((slot_name, slot)) = found else {
            let names: Vec<&str> = station.slots.keys().map(String::as_str).collect();
            let help = did_you_mean(&name.text, names.iter().copied())
                .unwrap_or_else(|| format!("its slots are {}", names.join(", ")));
            let message = format!("station '{}' has no slot '{}'", station.station, name.text);
            self.out.push(
                Issue::new("unknown-slot", message)
                    .at(name.span)
                    .at_path(path.to_string())
                    .help(help),
            );
            return None;
        };
        let container = station.container(&slot.container, library)?;
        Some(Site { key: slot_name.to_string(), container, slot: Some(slot) })
    }

    /// `into` names the station's vessel: by its name, its container, or just `vessel`.
    fn check_into(&mut self, p: &PourDecl, path: &str) {
        let (Some(into), Some(station), Some(vessel)) = (&p.into, self.station, &self.vessel)
        else {
            return;
        };
        let n = normalize_name(&into.text);
        let c = &vessel.container;
        let known = into.text.eq_ignore_ascii_case(&station.vessel.name)
            || n == "vessel"
            || n == normalize_name(&c.id)
            || c.aliases.iter().any(|a| normalize_name(a) == n);
        if !known {
            let message = format!("station '{}' has no vessel '{}'", station.station, into.text);
            self.out.push(
                Issue::new("unknown-vessel", message)
                    .at(into.span)
                    .at_path(format!("{path}.into"))
                    .help(format!("its receiving vessel is '{}'", station.vessel.name)),
            );
        }
    }

    fn resolution_g(&self) -> f64 {
        match self.station {
            Some(s) => s.resolution_g(),
            // The finest balance any station may have.
            None => SimBalanceProfile::Lab0001g.resolution_g(),
        }
    }

    fn pour(&mut self, index: usize, p: &PourDecl, path: &str, d: Draft<'a>) -> Option<PourStep> {
        let errors_before = self.out.len();
        let amount = quantity_value(&p.amount, self.parameters, path, "pour", &mut self.out);
        let tolerance = p
            .tolerance
            .as_ref()
            .and_then(|t| quantity_value(t, self.parameters, path, "tolerance", &mut self.out));
        let time_limit_s = p
            .time_limit
            .as_ref()
            .and_then(|q| time_limit_seconds(q, self.parameters, path, &mut self.out));
        let (Some(material), Some(site), Some(_)) = (d.material, d.site, amount) else {
            return None;
        };
        let bound = self.sources.get(&site.key)?;
        if self.out.len() > errors_before {
            return None;
        }
        if bound.material.id != material.id {
            self.wrong_material(&site, material, p, path);
            return None;
        }
        let fill_g = bound.planned.fill_g;
        let target_g = d.amount_g?;
        let tolerance_g = match (&p.tolerance, tolerance) {
            (Some(q), Some(v)) => grams(q, v, material),
            _ => default_tolerance_g(self.resolution_g()),
        };
        let source_fill_g = *self.remaining_g.entry(site.key.clone()).or_insert(fill_g);
        self.check_amount(&site, material, p, path, target_g, fill_g);
        if let Some(q) = &p.tolerance {
            self.check_tolerance(q, path, tolerance_g, target_g);
        }
        self.check_opening(&site, material, p, path);
        self.check_minimum(material, p, path, target_g);
        let time_limit_s = time_limit_s
            .or(self.station.and_then(|s| s.pour_time_limit_s))
            .unwrap_or_else(|| budget::default_time_limit_s(target_g));
        let (vessel, slot) = (self.vessel.clone()?, site.slot?);
        Some(PourStep {
            index,
            target_g,
            tolerance_g,
            material: material.clone(),
            source_slot: site.key.clone(),
            source: site.container.clone(),
            source_pose: Pose::from_array(slot.pose),
            source_fill_g,
            vessel,
            line: p.span.line,
            time_limit_s,
        })
    }

    /// A pour of a material its source does not hold, with what to do about it.
    fn wrong_material(
        &mut self,
        site: &Site<'_>,
        material: &MaterialProfile,
        p: &PourDecl,
        path: &str,
    ) {
        let Some(bound) = self.sources.get(&site.key) else { return };
        let holds = &bound.material.id;
        let undeclared = self.world_from_recipe() && bound.planned.origin != FillOrigin::Recipe;
        let (message, help) = match (bound.planned.origin, self.station) {
            (FillOrigin::Recipe, _) => (
                format!("source {} holds {holds} (declared in 'sources:'), not {}", site.key, material.id),
                "pour it from another container, or declare that one".to_string(),
            ),
            _ if undeclared => (
                format!(
                    "source {} is not declared and the recipe pours both {holds} and {} from it; a container holds one material",
                    site.key, material.id
                ),
                format!("pour {} from another container, or declare the sources under 'sources:'", material.id),
            ),
            (FillOrigin::Station, Some(station)) => {
                let elsewhere = station.slots.iter().find(|(_, s)| {
                    s.contents.as_ref().and_then(|c| self.library.material(&c.material)).is_some_and(|m| m.id == material.id)
                });
                (
                    format!("slot {} of station '{}' holds {holds}, not {}", site.key, station.station, material.id),
                    match elsewhere {
                        Some((slot, _)) => format!("slot {slot} holds {}: pour from {slot}", material.id),
                        None => format!(
                            "load {} into slot {} (container {}) and record it in the station file's `contents`",
                            material.id, site.key, site.container.id
                        ),
                    },
                )
            }
            (FillOrigin::Station | FillOrigin::Default, None) | (FillOrigin::Default, _) => return,
        };
        let code = if undeclared { "two-materials" } else { "wrong-material" };
        self.out.push(
            Issue::new(code, message)
                .at(p.material.span)
                .at_path(format!("{path}.material"))
                .help(help),
        );
    }

    /// The amount fits the source (full, and what is left of it) and the vessel and balance.
    fn check_amount(
        &mut self,
        site: &Site<'_>,
        material: &MaterialProfile,
        p: &PourDecl,
        path: &str,
        target_g: f64,
        fill_g: f64,
    ) {
        let at = |code, message: String| {
            Issue::new(code, message).at(p.amount.span).at_path(format!("{path}.pour"))
        };
        let (id, slot) = (&material.id, site.key.as_str());
        let full_g = site.container.capacity_ml * material.density_g_per_ml();
        let left = self.remaining_g.entry(slot.to_string()).or_insert(fill_g);
        let word = if site.slot.is_some() { "slot" } else { "container" };
        if target_g > full_g {
            let m = format!(
                "{target_g:.1} g of {id} is more than container {} holds when full ({full_g:.0} g)",
                site.container.id
            );
            self.out.push(at("over-capacity", m));
        } else if target_g > *left + 1e-9 {
            let m = format!(
                "{target_g:.1} g of {id} is more than {word} {slot} still holds ({:.1} g of the {fill_g} g it started with)",
                *left
            );
            self.out.push(at("not-enough", m));
        }
        *left = (*left - target_g).max(0.0);
        self.total_g += target_g;
        let (Some(station), Some(vessel)) = (self.station, &self.vessel) else { return };
        let total_g = self.total_g;
        let on_balance_g = total_g + vessel.empty_g;
        let balance_g = station.capacity_g();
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
        let resolution_g = self.resolution_g();
        let at = |code, message: String| {
            Issue::new(code, message).at(q.span).at_path(format!("{path}.tolerance"))
        };
        if tolerance_g + 1e-12 < resolution_g {
            let m = match self.station {
                Some(_) => format!(
                    "tolerance {tolerance_g} g is finer than the balance reads ({resolution_g} g)"
                ),
                None => format!(
                    "tolerance {tolerance_g} g is finer than any balance reads ({resolution_g} g)"
                ),
            };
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
    fn check_minimum(
        &mut self,
        material: &MaterialProfile,
        p: &PourDecl,
        path: &str,
        target_g: f64,
    ) {
        let (minimum_g, why) = match &material.kind {
            MaterialKind::Granular(g) => {
                (g.particle_mass_mean_g.value, format!("one {} particle", material.id))
            }
            MaterialKind::Liquid(_) => {
                (10.0 * self.resolution_g(), "ten steps of the balance's readability".into())
            }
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
    fn check_opening(
        &mut self,
        site: &Site<'_>,
        material: &MaterialProfile,
        p: &PourDecl,
        path: &str,
    ) {
        let Some(size) = material.particle_size_mm() else { return };
        let needed = MIN_OPENING_PARTICLE_DIAMETERS * size;
        if site.container.opening_diameter_mm < needed {
            let m = format!(
                "{} ({size} mm particles) jams in the {} mm opening of container {}; granules need at least {needed:.1} mm",
                material.id, site.container.opening_diameter_mm, site.container.id
            );
            self.out.push(
                Issue::new("opening-too-narrow", m).at(p.from.span).at_path(format!("{path}.from")),
            );
        }
    }
}

/// A quantity's value in grams: volumes through the material's density.
fn grams(q: &Quantity, v: f64, material: &MaterialProfile) -> f64 {
    match q.unit.dimension {
        Dimension::Volume => v * material.density_g_per_ml(),
        _ => v,
    }
}

/// What the recipe pours from one source in all.
fn poured_from(drafts: &[Draft<'_>], key: &str) -> f64 {
    drafts
        .iter()
        .filter(|d| d.site.as_ref().is_some_and(|s| s.key == key))
        .filter_map(|d| d.amount_g)
        .sum()
}

/// The recipe's pours with their list positions.
fn pours(recipe: &Recipe) -> impl Iterator<Item = (usize, &PourDecl)> {
    recipe.steps.iter().filter_map(|(i, s)| match s {
        Step::Pour(p) => Some((*i, p)),
        _ => None,
    })
}

fn step_path(recipe: &Recipe, p: &PourDecl) -> String {
    let index = pours(recipe).find(|(_, q)| std::ptr::eq(*q, p)).map_or(0, |(i, _)| i);
    format!("steps[{index}]")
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

    fn recipe(text: &str) -> Recipe {
        let root = crate::language::yaml::parse_document(text).unwrap();
        let lib = ProfileLibrary::builtin().unwrap();
        read_recipe(&root, &|m| lib.material(m).is_some()).0.unwrap()
    }

    fn codes(issues: &[Issue]) -> Vec<&'static str> {
        issues.iter().map(|i| i.code).collect()
    }

    #[test]
    fn the_simulated_world_is_built_from_the_recipe() {
        let (lib, station) = setup();
        // The default station's A holds water: coix from A gets a default fill instead.
        let plan = resolve(
            &recipe("recipe: t\nsteps:\n  - pour 20 g coix from A\n  - pour 10 g oil from C\n"),
            &[],
            &lib,
            &station,
        )
        .unwrap();
        let a = &plan.sources[0];
        assert_eq!(
            (a.slot.as_str(), a.material.as_str(), a.origin),
            ("A", "coix", FillOrigin::Default)
        );
        let coix_full_g = 340.0 * lib.material("coix").unwrap().density_g_per_ml();
        assert_eq!(a.fill_g, (coix_full_g / 2.0).ceil(), "half full covers 20 g with margin");
        assert!(a.describe().contains("not declared"), "{}", a.describe());
        // C holds oil on the station already, enough of it: the station's fill stays.
        assert_eq!((plan.sources[1].fill_g, plan.sources[1].origin), (400.0, FillOrigin::Station));
        // A big pour raises the default fill above half the container.
        let plan = resolve(
            &recipe("recipe: t\nsteps:\n  - pour 150 g coix from A\n"),
            &[],
            &lib,
            &station,
        )
        .unwrap();
        assert_eq!(plan.sources[0].fill_g, 225.0);
        // Declared sources win, in any unit; the fill must fit the container.
        let plan = resolve(&recipe("recipe: t\nsources:\n  C: {material: milk, fill: 0.3 l}\nsteps:\n  - pour 15 g milk from container C\n"), &[], &lib, &station).unwrap();
        let c = &plan.sources[0];
        assert_eq!((c.origin, c.material.as_str()), (FillOrigin::Recipe, "milk"));
        assert!((c.fill_g - 300.0 * lib.material("milk").unwrap().density_g_per_ml()).abs() < 1e-9);
        let built = crate::run::sim_station::with_plan_sources(&station, &plan);
        assert_eq!(built.slots["C"].contents.as_ref().unwrap().material, "milk");
        let e = resolve(&recipe("recipe: t\nsources:\n  C: {material: milk, fill: 2 kg}\nsteps:\n  - pour 15 g milk from C\n"), &[], &lib, &station).unwrap_err();
        assert_eq!(codes(&e), ["over-capacity"]);
        assert_eq!(e[0].path.as_deref(), Some("sources.C.fill"));
    }

    #[test]
    fn one_undeclared_container_cannot_pour_two_materials() {
        let (lib, station) = setup();
        let text = "recipe: t\nsteps:\n  - pour 10 g water from A\n  - pour 10 g coix from A\n";
        let e = resolve(&recipe(text), &[], &lib, &station).unwrap_err();
        assert_eq!(codes(&e), ["two-materials"]);
        assert!(e[0].message.contains("both water and coix"), "{}", e[0].message);
        assert_eq!(codes(&check_standalone(&recipe(text), &[], &lib)), ["two-materials"]);
        // A declared source says what it holds.
        let text =
            "recipe: t\nsources: {A: {material: water}}\nsteps:\n  - pour 10 g coix from A\n";
        let e = resolve(&recipe(text), &[], &lib, &station).unwrap_err();
        assert_eq!(codes(&e), ["wrong-material"]);
        assert!(e[0].message.contains("declared in 'sources:'"), "{}", e[0].message);
    }

    #[test]
    fn a_hardware_station_says_what_is_where_and_a_disagreeing_recipe_is_refused() {
        let lib = ProfileLibrary::builtin().unwrap();
        let station = StationFile::load(&recipe_path("stations/lab-bench.yaml")).unwrap();
        // lab-bench: A water, B glycerol, C red beans (container E), D green beans.
        let ok = resolve(
            &recipe("recipe: t\nsteps:\n  - pour 20 g red beans from C\n"),
            &[],
            &lib,
            &station,
        )
        .unwrap();
        assert_eq!((ok.sources[0].fill_g, ok.sources[0].container.as_str()), (200.0, "E"));
        let e = resolve(
            &recipe(
                "recipe: t\nsteps:\n  - pour 20 g milk from A\n  - pour 5 g green beans from A\n",
            ),
            &[],
            &lib,
            &station,
        )
        .unwrap_err();
        assert_eq!(codes(&e), ["wrong-material", "wrong-material"]);
        assert!(e[0].help.as_deref().unwrap().contains("load milk into slot A"), "{:?}", e[0].help);
        assert_eq!(e[1].help.as_deref(), Some("slot D holds green-beans: pour from D"));
        let e = resolve(&recipe("recipe: t\nsources: {B: {material: milk, fill: 200 g}}\nsteps:\n  - pour 20 g milk from B\n"), &[], &lib, &station).unwrap_err();
        assert_eq!(codes(&e)[0], "source-mismatch");
        assert!(e[0].message.contains("has glycerol there"), "{}", e[0].message);
    }

    #[test]
    fn a_source_is_named_by_slot_container_or_alias_in_natural_words() {
        let (lib, station) = setup();
        let plan = resolve(&recipe("recipe: t\nsteps:\n  - POUR 10 g oil From The Jug Into The Vessel\n  - pour: 5 g\n    material: oil\n    from: container c\n    into: vessel V\n"), &[], &lib, &station).unwrap();
        assert!(pours(&plan).iter().all(|p| p.source_slot == "C"));
        let e = resolve(
            &recipe("recipe: t\nsteps:\n  - pour 10 g oil from the bucket\n"),
            &[],
            &lib,
            &station,
        )
        .unwrap_err();
        assert_eq!(codes(&e), ["unknown-slot"]);
    }

    #[test]
    fn standalone_checks_pass_what_some_station_can_pour() {
        let lib = ProfileLibrary::builtin().unwrap();
        let (_, sim) = setup();
        // Finer than the default station's balance, fine for an analytical one.
        let fine = recipe("recipe: t\nsteps:\n  - pour 10 g coix from A within 0.005 g\n  - pour 10 g red beans from B\n");
        assert_eq!(check_standalone(&fine, &[], &lib), []);
        assert_eq!(codes(&resolve(&fine, &[], &lib, &sim).unwrap_err()), ["tolerance-too-fine"]);
        let bad = recipe("recipe: t\nsteps:\n  - pour 10 g water from Q\n  - pour 400 g water from A within 0.0001 g\n");
        let issues = check_standalone(&bad, &[], &lib);
        assert_eq!(codes(&issues), ["unknown-container", "over-capacity", "tolerance-too-fine"]);
        assert!(issues[0].help.as_deref().unwrap().contains("--station"));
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
