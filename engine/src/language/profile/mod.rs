//! Material and container profiles: the physical facts a pour depends on, each number with its
//! source, and the [`ProfileLibrary`] that finds them by case-insensitive id or alias.
//!
//! Profiles are YAML files (`recipes/materials/*.yaml`, `recipes/containers/*.yaml`, or a
//! user's directory), read through the span-keeping reader so that a mistake in a user's
//! profile is reported at its line like a mistake in a recipe. The types here are plain
//! numbers in named units, because the simulator consumes them directly:
//!
//! - [`MaterialProfile`]: a liquid (density, dynamic viscosity, surface tension) or a
//!   granular material (bulk density, particle mass mean and spread, particle size, static and
//!   dynamic angles of repose); every value is a [`Sourced`] with the reference or estimate.
//! - [`ContainerProfile`]: an axisymmetric inner wall profile (height, radius) from base to
//!   lip, lip shape, optional spout, narrowest opening, capacity, safe tilt, grasp offset.
//!
//! [`check_material`] and [`check_container`] add the plausibility checks a schema cannot
//! express (ranges, ordering, capacity against the wall profile's volume).

pub(crate) mod builtin;
mod library;

pub use library::{normalize_name, ProfileLibrary};

/// (path, text) of the built-in default station file.
pub(crate) fn builtin_default_station() -> (&'static str, &'static str) {
    builtin::DEFAULT_STATION
}

/// Every shipped station file, (path, text).
pub fn builtin_stations() -> &'static [(&'static str, &'static str)] {
    builtin::STATIONS
}

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::language::diagnostic::Issue;
use crate::language::yaml::Node;

/// A number with where it comes from: a reference, or `estimate: <reasoning>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sourced {
    pub value: f64,
    /// A citation, or "estimate: " followed by the reasoning.
    #[schemars(length(min = 3))]
    pub source: String,
}

/// Properties of a liquid at about 20 C.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LiquidProperties {
    pub density_g_per_ml: Sourced,
    /// Dynamic viscosity, mPa s (water: 1).
    pub viscosity_mpa_s: Sourced,
    /// Surface tension, mN/m (water: 72.7): sets the drop mass and the capillary heads.
    pub surface_tension_mn_per_m: Sourced,
    /// Static contact angle on glass or glaze, degrees (water 10 to 30): a well-wetting
    /// liquid follows a rounded lip down the outside at low flow (the teapot effect).
    pub contact_angle_deg: Sourced,
}

/// Properties of a granular material (discrete particles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GranularProperties {
    /// Mass of a loosely poured volume divided by that volume, g/ml.
    pub bulk_density_g_per_ml: Sourced,
    pub particle_mass_mean_g: Sourced,
    /// Standard deviation of the particle mass.
    pub particle_mass_sd_g: Sourced,
    /// Equivalent particle diameter (geometric mean of the three axes), mm.
    pub particle_size_mm: Sourced,
    /// Slope at which a heap starts to avalanche.
    pub static_repose_deg: Sourced,
    /// Slope the heap relaxes to after an avalanche; below the static angle.
    pub dynamic_repose_deg: Sourced,
}

/// A material profile file (`recipes/materials/*.yaml`): exactly one of `liquid` and
/// `granular`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "quama-dose material profile", transform = exactly_one_kind)]
pub struct MaterialFile {
    /// The id (lower case, hyphenated), e.g. `dark-soy-sauce`.
    pub material: String,
    /// Display name.
    pub name: String,
    /// Other names a recipe may use; case-insensitive, spaces and hyphens alike.
    #[serde(default)]
    pub aliases: Vec<String>,
    #[serde(default)]
    pub liquid: Option<LiquidProperties>,
    #[serde(default)]
    pub granular: Option<GranularProperties>,
    #[serde(default)]
    pub notes: Option<String>,
}

fn exactly_one_kind(schema: &mut schemars::Schema) {
    schema.insert(
        "oneOf".into(),
        serde_json::json!([{"required": ["liquid"]}, {"required": ["granular"]}]),
    );
}

/// Liquid or granular, with the kind's properties.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum MaterialKind {
    Liquid(LiquidProperties),
    Granular(GranularProperties),
}

/// A checked material profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MaterialProfile {
    pub id: String,
    pub name: String,
    pub aliases: Vec<String>,
    pub kind: MaterialKind,
    pub notes: Option<String>,
}

impl MaterialProfile {
    /// Mass per volume used to convert ml, l, tsp, tbsp and cup to grams: the density of a
    /// liquid, the bulk density of a granular material.
    pub fn density_g_per_ml(&self) -> f64 {
        match &self.kind {
            MaterialKind::Liquid(l) => l.density_g_per_ml.value,
            MaterialKind::Granular(g) => g.bulk_density_g_per_ml.value,
        }
    }

    pub fn is_granular(&self) -> bool {
        matches!(self.kind, MaterialKind::Granular(_))
    }

    /// Equivalent particle diameter of a granular material.
    pub fn particle_size_mm(&self) -> Option<f64> {
        match &self.kind {
            MaterialKind::Granular(g) => Some(g.particle_size_mm.value),
            MaterialKind::Liquid(_) => None,
        }
    }
}

/// The rim at the top of the wall profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Lip {
    /// Wall thickness at the rim.
    pub thickness_mm: f64,
    /// Radius of the rounded rim edge (0 for a sharp edge); sharper lips dribble less.
    pub roundness_mm: f64,
}

/// A pouring spout: a notch in the lip that narrows the stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Spout {
    /// Width of the notch, where the stream leaves.
    pub width_mm: f64,
    /// How far the notch dips below the rim: the spout is the lowest pouring point.
    #[serde(default)]
    pub depth_mm: f64,
}

/// A container profile file (`recipes/containers/*.yaml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "quama-dose container profile")]
pub struct ContainerProfile {
    /// The id, e.g. `A`.
    #[serde(rename = "container")]
    pub id: String,
    pub name: String,
    #[serde(default)]
    pub aliases: Vec<String>,
    /// Inner wall as `[height_mm, radius_mm]` pairs from the base (height 0) up to the lip,
    /// heights strictly increasing; the container is axisymmetric about its vertical axis.
    pub wall_profile_mm: Vec<(f64, f64)>,
    pub lip: Lip,
    #[serde(default)]
    pub spout: Option<Spout>,
    /// Diameter of the narrowest passage between the body and the lip (the neck of a bottle,
    /// the rim of a cup): what particles must pass through.
    pub opening_diameter_mm: f64,
    /// Nominal capacity; at most the wall profile's volume.
    pub capacity_ml: f64,
    /// Largest tilt (roll) at which the grasp holds and nothing but the contents leaves.
    pub max_safe_tilt_deg: f64,
    /// Grasp point relative to the centre of the container's base, in the container frame
    /// (z up the axis, x towards the lip point that pours), mm.
    pub grasp_offset_mm: [f64; 3],
    /// Where the dimensions come from (a datasheet, a measurement, or an estimate with why).
    pub source: String,
    #[serde(default)]
    pub notes: Option<String>,
}

impl ContainerProfile {
    /// Height of the lip above the inside of the base: the last point of the wall profile.
    pub fn lip_height_mm(&self) -> f64 {
        self.wall_profile_mm.last().map_or(0.0, |p| p.0)
    }

    /// Inner radius at the lip.
    pub fn lip_radius_mm(&self) -> f64 {
        self.wall_profile_mm.last().map_or(0.0, |p| p.1)
    }

    /// Volume enclosed by the wall profile up to the lip (frustum by frustum), ml.
    pub fn profile_volume_ml(&self) -> f64 {
        let mm3: f64 = self
            .wall_profile_mm
            .windows(2)
            .map(|w| {
                let (h0, r0) = w[0];
                let (h1, r1) = w[1];
                std::f64::consts::PI * (h1 - h0) * (r0 * r0 + r0 * r1 + r1 * r1) / 3.0
            })
            .sum();
        mm3 / 1000.0
    }
}

/// Where in the file a problem lies: the node at `path`, or the closest existing parent.
pub(crate) fn issue_at(root: &Node, path: &[&str], issue: Issue) -> Issue {
    let mut n = path.len();
    loop {
        if let Some(node) = root.lookup(&path[..n]) {
            let at = path.join(".");
            let issue = if at.is_empty() { issue } else { issue.at_path(at) };
            return issue.at(node.span);
        }
        if n == 0 {
            return issue;
        }
        n -= 1;
    }
}

/// Range check for one sourced value; `path` is the field's path in the file.
fn check_range(
    root: &Node,
    path: &[&str],
    v: &Sourced,
    min: f64,
    max: f64,
    unit: &str,
    out: &mut Vec<Issue>,
) {
    let mut value_path = path.to_vec();
    value_path.push("value");
    if !(min..=max).contains(&v.value) {
        out.push(issue_at(
            root,
            &value_path,
            Issue::new(
                "implausible-value",
                format!(
                    "{} = {} {unit} is outside the plausible range {min} to {max} {unit}",
                    path.join("."),
                    v.value
                ),
            ),
        ));
    }
    check_source(root, path, &v.source, out);
}

fn check_source(root: &Node, path: &[&str], source: &str, out: &mut Vec<Issue>) {
    let mut source_path = path.to_vec();
    source_path.push("source");
    let s = source.trim().to_lowercase();
    if s.is_empty() || s == "estimate" || s == "estimate:" {
        out.push(issue_at(
            root,
            &source_path,
            Issue::new(
                "missing-source",
                "a source must cite a reference or give the reasoning of an estimate",
            )
            .help("write e.g. 'estimate: proxy of black-eyed pea, doi:...' "),
        ));
    }
}

fn check_name_and_aliases(
    root: &Node,
    id: &str,
    key: &str,
    aliases: &[String],
    out: &mut Vec<Issue>,
) {
    if normalize_name(id).is_empty() {
        out.push(issue_at(root, &[key], Issue::new("invalid-name", "the id must not be empty")));
    }
    for (i, a) in aliases.iter().enumerate() {
        if normalize_name(a).is_empty() {
            let idx = i.to_string();
            out.push(issue_at(
                root,
                &["aliases", &idx],
                Issue::new("invalid-name", "an alias must not be empty"),
            ));
        }
    }
}

/// Checks a material file beyond its schema and turns it into a [`MaterialProfile`].
pub fn check_material(root: &Node, file: MaterialFile) -> Result<MaterialProfile, Vec<Issue>> {
    let mut out = Vec::new();
    check_name_and_aliases(root, &file.material, "material", &file.aliases, &mut out);
    let kind = match (file.liquid, file.granular) {
        (Some(l), None) => {
            check_range(
                root,
                &["liquid", "density_g_per_ml"],
                &l.density_g_per_ml,
                0.6,
                2.5,
                "g/ml",
                &mut out,
            );
            check_range(
                root,
                &["liquid", "viscosity_mpa_s"],
                &l.viscosity_mpa_s,
                0.2,
                1.0e6,
                "mPa s",
                &mut out,
            );
            check_range(
                root,
                &["liquid", "surface_tension_mn_per_m"],
                &l.surface_tension_mn_per_m,
                15.0,
                80.0,
                "mN/m",
                &mut out,
            );
            check_range(
                root,
                &["liquid", "contact_angle_deg"],
                &l.contact_angle_deg,
                0.0,
                150.0,
                "deg",
                &mut out,
            );
            MaterialKind::Liquid(l)
        }
        (None, Some(g)) => {
            let p = |f: &'static str| ["granular", f];
            check_range(
                root,
                &p("bulk_density_g_per_ml"),
                &g.bulk_density_g_per_ml,
                0.1,
                2.0,
                "g/ml",
                &mut out,
            );
            check_range(
                root,
                &p("particle_mass_mean_g"),
                &g.particle_mass_mean_g,
                1e-4,
                50.0,
                "g",
                &mut out,
            );
            check_range(
                root,
                &p("particle_mass_sd_g"),
                &g.particle_mass_sd_g,
                0.0,
                g.particle_mass_mean_g.value,
                "g",
                &mut out,
            );
            check_range(
                root,
                &p("particle_size_mm"),
                &g.particle_size_mm,
                0.05,
                60.0,
                "mm",
                &mut out,
            );
            check_range(
                root,
                &p("static_repose_deg"),
                &g.static_repose_deg,
                5.0,
                70.0,
                "deg",
                &mut out,
            );
            check_range(
                root,
                &p("dynamic_repose_deg"),
                &g.dynamic_repose_deg,
                1.0,
                g.static_repose_deg.value,
                "deg (at most the static angle)",
                &mut out,
            );
            MaterialKind::Granular(g)
        }
        (Some(_), Some(_)) => {
            out.push(issue_at(
                root,
                &["granular"],
                Issue::new("material-kind", "a material is either liquid or granular, not both"),
            ));
            return Err(out);
        }
        (None, None) => {
            out.push(issue_at(
                root,
                &[],
                Issue::new(
                    "material-kind",
                    "a material needs its properties under 'liquid:' or 'granular:'",
                ),
            ));
            return Err(out);
        }
    };
    if !out.is_empty() {
        return Err(out);
    }
    Ok(MaterialProfile {
        id: file.material,
        name: file.name,
        aliases: file.aliases,
        kind,
        notes: file.notes,
    })
}

/// Checks a container profile beyond its schema.
pub fn check_container(root: &Node, c: &ContainerProfile) -> Result<(), Vec<Issue>> {
    let mut out = Vec::new();
    check_name_and_aliases(root, &c.id, "container", &c.aliases, &mut out);
    check_source(root, &[], &c.source, &mut out);
    let wall = &c.wall_profile_mm;
    if wall.len() < 2 {
        out.push(issue_at(
            root,
            &["wall_profile_mm"],
            Issue::new(
                "wall-profile",
                "the wall profile needs at least two points: the base and the lip",
            ),
        ));
        return Err(out);
    }
    if wall[0].0 != 0.0 {
        out.push(issue_at(
            root,
            &["wall_profile_mm", "0", "0"],
            Issue::new("wall-profile", "the wall profile starts at the base: height 0"),
        ));
    }
    for (i, w) in wall.windows(2).enumerate() {
        if w[1].0 <= w[0].0 {
            let idx = (i + 1).to_string();
            out.push(issue_at(
                root,
                &["wall_profile_mm", &idx, "0"],
                Issue::new(
                    "wall-profile",
                    format!(
                        "heights must increase from base to lip ({} mm after {} mm)",
                        w[1].0, w[0].0
                    ),
                ),
            ));
        }
    }
    for (i, &(_, r)) in wall.iter().enumerate() {
        if !(0.5..=500.0).contains(&r) {
            let idx = i.to_string();
            out.push(issue_at(
                root,
                &["wall_profile_mm", &idx, "1"],
                Issue::new("wall-profile", format!("radius {r} mm is outside 0.5 to 500 mm")),
            ));
        }
    }
    let lip_d = 2.0 * c.lip_radius_mm();
    if !(c.opening_diameter_mm > 0.0 && c.opening_diameter_mm <= lip_d + 1e-9) {
        out.push(issue_at(
            root,
            &["opening_diameter_mm"],
            Issue::new(
                "opening",
                format!(
                    "opening {} mm must be positive and at most the lip's inner diameter {lip_d} mm",
                    c.opening_diameter_mm
                ),
            ),
        ));
    }
    let volume = c.profile_volume_ml();
    if !(c.capacity_ml > 0.0 && c.capacity_ml <= volume * 1.02) {
        out.push(issue_at(
            root,
            &["capacity_ml"],
            Issue::new(
                "capacity",
                format!(
                    "capacity {} ml must be positive and at most the wall profile's volume ({volume:.0} ml)",
                    c.capacity_ml
                ),
            ),
        ));
    }
    if !(10.0..=180.0).contains(&c.max_safe_tilt_deg) {
        out.push(issue_at(
            root,
            &["max_safe_tilt_deg"],
            Issue::new(
                "tilt",
                format!("max_safe_tilt_deg {} is outside 10 to 180", c.max_safe_tilt_deg),
            ),
        ));
    }
    if let Some(s) = &c.spout {
        if !(s.width_mm > 0.0 && s.width_mm <= lip_d) {
            out.push(issue_at(
                root,
                &["spout", "width_mm"],
                Issue::new(
                    "spout",
                    format!("spout width {} mm must be within the lip ({lip_d} mm)", s.width_mm),
                ),
            ));
        }
        if !(s.depth_mm >= 0.0 && s.depth_mm < 0.5 * c.lip_height_mm()) {
            out.push(issue_at(
                root,
                &["spout", "depth_mm"],
                Issue::new(
                    "spout",
                    format!(
                        "spout depth {} mm must be at least 0 and under half the height ({} mm)",
                        s.depth_mm,
                        0.5 * c.lip_height_mm()
                    ),
                ),
            ));
        }
    }
    if c.lip.thickness_mm < 0.0 || c.lip.roundness_mm < 0.0 {
        out.push(issue_at(
            root,
            &["lip"],
            Issue::new("lip", "lip dimensions must not be negative"),
        ));
    }
    if out.is_empty() {
        Ok(())
    } else {
        Err(out)
    }
}
