//! Station files: which arm, which balance, which receiving vessel, and which source
//! container stands in which slot with what in it.
//!
//! ```yaml
//! station: lab-3
//! arm: {xarm: {address: "192.168.1.200", speed_mm_s: 100, accel_mm_s2: 500, tool_offset_mm: [0, 0, 120]}}
//! balance: {mtsics: {serial: {port: /dev/ttyUSB0, baud: 9600}, resolution_g: 0.01, capacity_g: 220}}
//! vessel: {container: beaker-600, capacity_g: 500, pose: [300, 0, 150, 0, 0, 0]}
//! slots:
//!   A: {pose: [250, -200, 150, 0, 0, 0], container: A, contents: {material: water, fill_g: 250}}
//! profiles: my-profiles    # optional, relative to this file
//! ```
//!
//! The types are read through the span-keeping deserializer, so a typo in a station file is
//! reported at its line like one in a recipe; [`StationFile::check`] adds what the schema
//! cannot say (containers and materials exist, fills fit, the vessel fits on the balance).
//! The device sections are the drivers' own configuration types (`quama_station::config`
//! for the hardware, `quama_sim::config` for the simulator), embedded here with their checks;
//! opening devices is the drivers' business.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use quama_station::Pose;
use schemars::JsonSchema;
use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

pub use quama_sim::config::{SimArmConfig, SimBalanceConfig};
use quama_station::config::{positive, ConfigProblem};
pub use quama_station::config::{
    CanBackend, CanConfig, CanLink, MissingLinkField, MtsicsConfig, MtsicsLink, SerialLink,
    XarmConfig,
};

use crate::language::diagnostic::{Diagnostics, Issue, Source};
use crate::language::profile::{check_container, issue_at, ContainerProfile, ProfileLibrary};
use crate::language::yaml::de::from_node;
use crate::language::yaml::Node;
use crate::language::yaml::{parse_text, read_text};

/// A station file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "quama-dose station")]
pub struct StationFile {
    /// The station's name.
    pub station: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub arm: ArmConfig,
    pub balance: BalanceConfig,
    pub vessel: VesselConfig,
    /// Source containers by slot name (what `from` in a recipe names).
    pub slots: BTreeMap<String, SlotConfig>,
    /// A directory of extra material and container profiles, relative to this file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profiles: Option<String>,
    /// The time budget of a pour that sets none, seconds (default: 15 s up to 30 g plus
    /// 0.25 s a gram above). At most 600 s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_time_limit_s: Option<f64>,
    /// Where the file was read from (not part of the file).
    #[serde(skip)]
    #[schemars(skip)]
    pub source_path: PathBuf,
    /// The file's text, for locating problems found later (not part of the file).
    #[serde(skip)]
    #[schemars(skip)]
    source_text: String,
}

/// The arm: the simulator's, or a UFACTORY xArm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ArmConfig {
    Sim(SimArmConfig),
    Xarm(XarmConfig),
}

/// The balance under the receiving vessel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BalanceConfig {
    Sim(SimBalanceConfig),
    Mtsics(MtsicsConfig),
    Can(CanConfig),
}

/// The simulated balances; their resolution and capacity live with the simulator's
/// models ([`quama_sim::balance::BalancePreset`]), the one table of them.
pub type SimBalanceProfile = quama_sim::balance::BalancePreset;

impl BalanceConfig {
    /// Readability in grams: the smallest change the balance reports.
    pub fn resolution_g(&self) -> f64 {
        match self {
            BalanceConfig::Sim(s) => s.profile.resolution_g(),
            BalanceConfig::Mtsics(m) => m.resolution_g,
            BalanceConfig::Can(c) => c.readability_g().unwrap_or(f64::NAN),
        }
    }

    /// Maximum load in grams.
    pub fn capacity_g(&self) -> f64 {
        match self {
            BalanceConfig::Sim(s) => s.profile.capacity_g(),
            BalanceConfig::Mtsics(m) => m.capacity_g,
            BalanceConfig::Can(c) => c.capacity_g,
        }
    }
}

/// A container named by id, or described in place.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum ContainerRef {
    Id(String),
    Inline(Box<ContainerProfile>),
}

impl<'de> Deserialize<'de> for ContainerRef {
    // By hand rather than `untagged`, which would buffer the input and lose positions.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ContainerRef;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a container id or a container profile")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ContainerRef, E> {
                Ok(ContainerRef::Id(v.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ContainerRef, E> {
                Err(E::custom(format!("expected a container id, found the number {v}; quote it")))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<ContainerRef, A::Error> {
                ContainerProfile::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(|c| ContainerRef::Inline(Box::new(c)))
            }
        }
        d.deserialize_any(V)
    }
}

/// The receiving vessel on the balance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VesselConfig {
    /// What `into` in a recipe names; `V` by default.
    #[serde(default = "default_vessel_name")]
    pub name: String,
    pub container: ContainerRef,
    /// Most mass the recipe may put into it.
    pub capacity_g: f64,
    /// Mass of the empty vessel on the balance (counts against the balance's capacity).
    #[serde(default)]
    pub empty_g: f64,
    /// Pose above which a source container pours: [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg].
    pub pose: [f64; 6],
}

fn default_vessel_name() -> String {
    "V".into()
}

/// What a slot's container holds at the start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Contents {
    pub material: String,
    pub fill_g: f64,
}

/// A source container's place on the station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlotConfig {
    /// Where the container is picked up: [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg].
    pub pose: [f64; 6],
    pub container: ContainerRef,
    /// What it holds; a recipe may pour only that, and at most `fill_g` in all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contents: Option<Contents>,
}

/// The receiving vessel, resolved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Vessel {
    pub name: String,
    pub container: ContainerProfile,
    pub capacity_g: f64,
    pub empty_g: f64,
    pub pose: Pose,
}

/// Tolerance of a pour that gives none: the paper's success criterion of 1 g on any balance
/// that reads 0.1 g or finer, ten readability steps on a coarser one.
pub fn default_tolerance_g(resolution_g: f64) -> f64 {
    (10.0 * resolution_g).max(1.0)
}

impl StationFile {
    /// The built-in simulated station (`recipes/stations/sim-default.yaml`).
    pub fn builtin_default() -> Result<StationFile, Diagnostics> {
        let (path, text) = crate::language::profile::builtin_default_station();
        StationFile::parse(Path::new(path), text)
    }

    /// Reads a station file (its structure only; see [`StationFile::check`]).
    pub fn load(path: &Path) -> Result<StationFile, Diagnostics> {
        let text = read_text(path)?;
        StationFile::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<StationFile, Diagnostics> {
        let source = Source { path, text };
        let root = parse_text(text).map_err(|i| source.diagnostics(vec![i]))?;
        let mut s = StationFile::from_node(&root).map_err(|i| source.diagnostics(i))?;
        s.source_path = path.to_path_buf();
        s.source_text = text.to_string();
        Ok(s)
    }

    pub(crate) fn from_node(root: &Node) -> Result<StationFile, Vec<Issue>> {
        match StationFile::read_node(root)? {
            (s, issues) if issues.is_empty() => Ok(s),
            (_, issues) => Err(issues),
        }
    }

    /// The station and the problems of its numbers and links; `Err` when it cannot be read.
    pub(crate) fn read_node(root: &Node) -> Result<(StationFile, Vec<Issue>), Vec<Issue>> {
        let s: StationFile = from_node(root)?;
        let mut out = Vec::new();
        s.check_structure(root, &mut out);
        Ok((s, out))
    }

    /// The profile directory named by the file, resolved against the file's folder.
    pub fn profiles_dir(&self) -> Option<PathBuf> {
        let dir = self.profiles.as_ref()?;
        let base = self.source_path.parent().unwrap_or(Path::new("."));
        Some(base.join(dir))
    }

    /// Loads a station file and the library it needs (`base` plus its `profiles:`), and
    /// checks the station against that library.
    pub fn load_with_library(
        path: &Path,
        base: ProfileLibrary,
    ) -> Result<(StationFile, ProfileLibrary), Diagnostics> {
        let station = StationFile::load(path)?;
        let library = match station.profiles_dir() {
            Some(dir) => base.with_dir(&dir)?,
            None => base,
        };
        station.check_file(&library)?;
        Ok((station, library))
    }

    /// [`StationFile::check`], with problems located in the text the station was read from.
    pub fn check_file(&self, library: &ProfileLibrary) -> Result<(), Diagnostics> {
        let source = Source { path: &self.source_path, text: &self.source_text };
        let root = parse_text(&self.source_text).map_err(|i| source.diagnostics(vec![i]))?;
        self.check(&root, library).map_err(|i| source.diagnostics(i))
    }

    pub fn resolution_g(&self) -> f64 {
        self.balance.resolution_g()
    }

    pub fn capacity_g(&self) -> f64 {
        self.balance.capacity_g()
    }

    /// Whether the arm or the balance is real hardware (then the station is not simulated).
    pub fn is_hardware(&self) -> bool {
        !matches!((&self.arm, &self.balance), (ArmConfig::Sim(_), BalanceConfig::Sim(_)))
    }

    /// The slot named `name` (case-insensitive), with its canonical name.
    pub fn slot(&self, name: &str) -> Option<(&str, &SlotConfig)> {
        self.slots.iter().find(|(k, _)| k.eq_ignore_ascii_case(name)).map(|(k, v)| (k.as_str(), v))
    }

    /// The container of a slot or the vessel, from the library or inline.
    pub fn container<'a>(
        &'a self,
        r: &'a ContainerRef,
        library: &'a ProfileLibrary,
    ) -> Option<&'a ContainerProfile> {
        match r {
            ContainerRef::Id(id) => library.container(id),
            ContainerRef::Inline(c) => Some(c),
        }
    }

    /// The receiving vessel with its container resolved.
    pub fn vessel(&self, library: &ProfileLibrary) -> Option<Vessel> {
        let c = self.container(&self.vessel.container, library)?;
        Some(Vessel {
            name: self.vessel.name.clone(),
            container: c.clone(),
            capacity_g: self.vessel.capacity_g,
            empty_g: self.vessel.empty_g,
            pose: Pose::from_array(self.vessel.pose),
        })
    }

    /// Checks that need no library: links, numbers, limits.
    fn check_structure(&self, root: &Node, out: &mut Vec<Issue>) {
        let mut bad = |path: &[&str], code: &'static str, msg: String| {
            out.push(issue_at(root, path, Issue::new(code, msg)))
        };
        if let Some(limit_s) = self.pour_time_limit_s {
            let max_s = crate::language::budget::MAX_TIME_LIMIT_S;
            if !(limit_s > 0.0 && limit_s <= max_s) {
                bad(
                    &["pour_time_limit_s"],
                    "out-of-range",
                    format!("pour time limit {limit_s} s is outside 0 to {max_s} s"),
                );
            }
        }
        // Each device section checks its own fields; the station adds where they sit.
        let arm = match &self.arm {
            ArmConfig::Xarm(x) => (["arm", "xarm"], x.problems()),
            ArmConfig::Sim(s) => (
                ["arm", "sim"],
                s.nonpositive_fields()
                    .into_iter()
                    .map(|name| {
                        ConfigProblem::new(
                            Some(name),
                            "out-of-range",
                            format!("{name} must be positive"),
                        )
                    })
                    .collect(),
            ),
        };
        let balance = match &self.balance {
            BalanceConfig::Sim(_) => (["balance", "sim"], Vec::new()),
            BalanceConfig::Mtsics(m) => (["balance", "mtsics"], m.problems()),
            BalanceConfig::Can(c) => (["balance", "can"], c.problems()),
        };
        // Which slot the arm holds is a fact of the whole station.
        let mut held = None;
        if let ArmConfig::Xarm(XarmConfig { held: Some(slot), .. }) = &self.arm {
            if self.slot(slot).is_none() {
                let known: Vec<&str> = self.slots.keys().map(String::as_str).collect();
                held = Some(ConfigProblem::new(
                    Some("held"),
                    "unknown-slot",
                    format!(
                        "held slot '{slot}' is not one of the station's slots ({})",
                        known.join(", ")
                    ),
                ));
            }
        }
        let (arm_at, mut arm_problems) = arm;
        arm_problems.extend(held);
        for (prefix, problems) in [(arm_at, arm_problems), balance] {
            for p in problems {
                let mut path = prefix.to_vec();
                path.extend(p.field);
                bad(&path, p.code, p.message);
            }
        }
        if let BalanceConfig::Mtsics(MtsicsConfig { serial: Some(link), .. }) = &self.balance {
            if !(300..=4_000_000).contains(&link.baud) {
                bad(
                    &["balance", "mtsics", "serial", "baud"],
                    "out-of-range",
                    format!(
                        "baud rate {} is outside 300 to 4000000 (MT-SICS balances use 9600 by \
                         default)",
                        link.baud
                    ),
                );
            }
        }
        // Every pose the arm is sent to must be inside its workspace (the simulator's arm
        // models the xArm's).
        let workspace = quama_sim::ArmModel::default();
        let outside = |pose: &[f64; 6]| {
            (0..3).any(|i| {
                !pose[i].is_finite()
                    || pose[i] < workspace.workspace_min_mm[i]
                    || pose[i] > workspace.workspace_max_mm[i]
            })
        };
        let describe = |pose: &[f64; 6]| {
            format!(
                "position ({}, {}, {}) mm is outside the arm's workspace (x and y {} to {} mm, z \
                 {} to {} mm)",
                pose[0],
                pose[1],
                pose[2],
                workspace.workspace_min_mm[0],
                workspace.workspace_max_mm[0],
                workspace.workspace_min_mm[2],
                workspace.workspace_max_mm[2]
            )
        };
        if outside(&self.vessel.pose) {
            bad(&["vessel", "pose"], "out-of-workspace", describe(&self.vessel.pose));
        }
        for (name, slot) in &self.slots {
            if outside(&slot.pose) {
                bad(&["slots", name.as_str(), "pose"], "out-of-workspace", describe(&slot.pose));
            }
        }
        if !positive(self.vessel.capacity_g) {
            bad(
                &["vessel", "capacity_g"],
                "out-of-range",
                "the vessel's capacity must be positive".into(),
            );
        }
        if self.vessel.empty_g < 0.0 {
            bad(
                &["vessel", "empty_g"],
                "out-of-range",
                "the empty vessel's mass cannot be negative".into(),
            );
        }
        if self.vessel.empty_g + self.vessel.capacity_g > self.capacity_g() {
            bad(
                &["vessel", "capacity_g"],
                "over-capacity",
                format!(
                    "vessel {} g plus its empty mass {} g exceed the balance's capacity {} g",
                    self.vessel.capacity_g,
                    self.vessel.empty_g,
                    self.capacity_g()
                ),
            );
        }
        for (name, slot) in &self.slots {
            if let Some(c) = &slot.contents {
                if !positive(c.fill_g) {
                    bad(
                        &["slots", name, "contents", "fill_g"],
                        "out-of-range",
                        "fill must be positive".into(),
                    );
                }
            }
        }
        let mut pose_check = |path: &[&str], p: &[f64; 6]| {
            if p[3..].iter().any(|a| a.abs() > 360.0) {
                bad(path, "out-of-range", "angles are degrees within -360 to 360".into());
            }
        };
        pose_check(&["vessel", "pose"], &self.vessel.pose);
        for (name, slot) in &self.slots {
            pose_check(&["slots", name, "pose"], &slot.pose);
        }
    }

    /// Checks the station against a profile library: every container and material exists,
    /// inline containers are sound, and each fill fits its container.
    pub fn check(&self, root: &Node, library: &ProfileLibrary) -> Result<(), Vec<Issue>> {
        let mut out = Vec::new();
        // A real arm pours onto the real pan; the simulator's balance weighs its own world,
        // so `run` could not pour on this (a simulated arm over a real balance is a bench
        // test of the balance's link, and runs).
        if let (ArmConfig::Xarm(_), BalanceConfig::Sim(_)) = (&self.arm, &self.balance) {
            out.push(issue_at(
                root,
                &["balance"],
                Issue::new(
                    "mixed-station",
                    "an xArm with a simulated balance cannot run: the simulated balance weighs \
                     the simulator's world, not the xArm's pan; give an mtsics or can balance, \
                     or use arm: {sim: {}}"
                        .to_string(),
                ),
            ));
        }
        let mut refs: Vec<(Vec<String>, &ContainerRef)> =
            vec![(vec!["vessel".into(), "container".into()], &self.vessel.container)];
        for (name, slot) in &self.slots {
            refs.push((vec!["slots".into(), name.clone(), "container".into()], &slot.container));
        }
        for (path, r) in &refs {
            let path: Vec<&str> = path.iter().map(String::as_str).collect();
            match r {
                ContainerRef::Id(id) if library.container(id).is_none() => out.push(issue_at(
                    root,
                    &path,
                    Issue::new("unknown-container", format!("unknown container '{id}'")).help_opt(
                        library.suggest_container(id).map(|s| format!("did you mean '{s}'?")),
                    ),
                )),
                ContainerRef::Inline(c) => {
                    if let Some(node) = root.lookup(&path) {
                        if let Err(issues) = check_container(node, c) {
                            out.extend(issues);
                        }
                    }
                }
                ContainerRef::Id(_) => {}
            }
        }
        for (name, slot) in &self.slots {
            let Some(contents) = &slot.contents else { continue };
            let Some(m) = library.material(&contents.material) else {
                out.push(issue_at(
                    root,
                    &["slots", name, "contents", "material"],
                    Issue::new(
                        "unknown-material",
                        format!("unknown material '{}'", contents.material),
                    )
                    .help_opt(
                        library
                            .suggest_material(&contents.material)
                            .map(|s| format!("did you mean '{s}'?")),
                    ),
                ));
                continue;
            };
            if let Some(c) = self.container(&slot.container, library) {
                let full_g = c.capacity_ml * m.density_g_per_ml();
                if contents.fill_g > full_g {
                    out.push(issue_at(
                        root,
                        &["slots", name, "contents", "fill_g"],
                        Issue::new(
                            "over-capacity",
                            format!("{} g of {} do not fit in container {} ({:.0} ml holds {full_g:.0} g)", contents.fill_g, m.id, c.id, c.capacity_ml),
                        ),
                    ));
                }
            }
        }
        if out.is_empty() {
            Ok(())
        } else {
            Err(out)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn station(text: &str) -> Result<StationFile, Diagnostics> {
        StationFile::parse(Path::new("s.yaml"), text)
    }

    const GOOD: &str = "station: t\narm: {sim: {}}\nbalance: {sim: {profile: lab-0.01g}}\nvessel: {container: beaker-600, capacity_g: 500, pose: [300, 0, 150, 0, 0, 0]}\nslots:\n  A: {pose: [250, -200, 150, 0, 0, 0], container: A, contents: {material: water, fill_g: 250}}\n";

    #[test]
    fn default_station_loads_and_checks() {
        let s = StationFile::builtin_default().unwrap_or_else(|d| panic!("{d}"));
        let lib = ProfileLibrary::builtin().unwrap();
        s.check_file(&lib).unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(s.slots.len(), 6);
        assert_eq!(s.resolution_g(), 0.01);
        assert_eq!(s.vessel(&lib).unwrap().name, "V");
    }

    #[test]
    fn a_station_brings_its_own_profile_directory() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("mine")).unwrap();
        let water = crate::language::profile::builtin::MATERIALS[0].1;
        assert!(water.contains("material: water"));
        let rain: Vec<String> = water
            .lines()
            .map(|l| {
                if l.starts_with("aliases:") {
                    "aliases: [rain]".into()
                } else {
                    l.replace("water", "rainwater")
                }
            })
            .collect();
        std::fs::write(dir.path().join("mine/rain.yaml"), rain.join("\n")).unwrap();
        let text = GOOD.replace("material: water", "material: rain") + "profiles: mine\n";
        let path = dir.path().join("station.yaml");
        std::fs::write(&path, &text).unwrap();
        let (s, lib) = StationFile::load_with_library(&path, ProfileLibrary::builtin().unwrap())
            .unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(lib.material("rain").unwrap().id, "rainwater");
        assert_eq!(s.profiles_dir(), Some(dir.path().join("mine")));
        // Without its profiles the same station names an unknown material.
        let bare = StationFile::parse(&path, &text).unwrap();
        let err = bare.check_file(&ProfileLibrary::builtin().unwrap()).unwrap_err();
        assert_eq!(err.0[0].issue.code, "unknown-material");
        assert_eq!(err.0[0].issue.span.map(|s| s.line), Some(6));
    }

    #[test]
    fn simulated_balance_numbers_are_the_simulators() {
        for preset in SimBalanceProfile::ALL {
            let text = GOOD.replace("lab-0.01g", preset.name());
            let s = station(&text.replace("capacity_g: 500", "capacity_g: 100")).unwrap();
            let model = crate::run::sim_station::balance_model(preset);
            assert_eq!((s.resolution_g(), s.capacity_g()), (model.resolution_g, model.capacity_g));
        }
        // The paper's 0.01 g balance carries what the simulated one weighs: 2200 g.
        assert_eq!(SimBalanceProfile::Lab001g.capacity_g(), 2200.0);
    }

    #[test]
    fn every_balance_and_arm_kind_reads() {
        let s = station(&GOOD.replace(
            "balance: {sim: {profile: lab-0.01g}}",
            "balance: {can: {backend: socketcand, address: \"127.0.0.1:29536\", channel: vcan0, node_id: 5, counts_per_gram: 100, capacity_g: 1000}}",
        ))
        .unwrap();
        assert_eq!(s.resolution_g(), 0.01);
        let s = station(&GOOD.replace("arm: {sim: {}}", "arm: {xarm: {address: \"unix:/tmp/xarm.sock\", speed_mm_s: 100, accel_mm_s2: 1000, tool_offset_mm: [0, 0, 100]}}")).unwrap();
        assert!(matches!(s.arm, ArmConfig::Xarm(_)));
        let held = |slot: &str| {
            GOOD.replace("arm: {sim: {}}", &format!("arm: {{xarm: {{address: \"127.0.0.1:502\", speed_mm_s: 100, accel_mm_s2: 1000, tool_offset_mm: [0, 0, 0], held: {slot}}}}}"))
        };
        let s = station(&held("A")).unwrap();
        assert!(matches!(&s.arm, ArmConfig::Xarm(x) if x.held.as_deref() == Some("A")));
        let e = station(&held("Q")).unwrap_err();
        assert!(e.iter().any(|d| d.issue.code == "unknown-slot"), "{e:?}");
        let s = station(&GOOD.replace(
            "{sim: {profile: lab-0.01g}}",
            "{mtsics: {tcp: \"10.0.0.5:4001\", resolution_g: 0.001, capacity_g: 620}}",
        ))
        .unwrap();
        assert_eq!(s.capacity_g(), 620.0);
    }

    #[test]
    fn station_errors_point_at_the_field() {
        let e = station(&GOOD.replace("lab-0.01g", "lab-001g")).unwrap_err();
        assert_eq!(e.0[0].issue.code, "unknown-variant");
        assert_eq!(e.0[0].issue.help.as_deref(), Some("did you mean 'lab-0.01g'?"));
        assert_eq!(e.0[0].issue.span.unwrap().line, 3);
        let can = "balance: {can: {backend: slcan, node_id: 200, scale_g_per_count: 0.01, \
                   capacity_g: 1000}}";
        let e = station(&GOOD.replace("balance: {sim: {profile: lab-0.01g}}", can)).unwrap_err();
        let codes: Vec<&str> = e.iter().map(|d| d.issue.code).collect();
        assert_eq!(codes, ["missing-field", "out-of-range"], "{e}");
        let xarm = "arm: {xarm: {address: \"nowhere\", speed_mm_s: 5000, accel_mm_s2: 1, \
                    tool_offset_mm: [0, 0, 0]}}";
        let e = station(&GOOD.replace("arm: {sim: {}}", xarm)).unwrap_err();
        let codes: Vec<&str> = e.iter().map(|d| d.issue.code).collect();
        assert_eq!(codes, ["invalid-address", "out-of-range"]);
    }

    #[test]
    fn a_mixed_station_a_zero_baud_and_a_pose_out_of_reach_are_refused() {
        let lib = ProfileLibrary::builtin().unwrap();
        let xarm = "arm: {xarm: {address: \"127.0.0.1:502\", speed_mm_s: 100, accel_mm_s2: 1000, \
                    tool_offset_mm: [0, 0, 0]}}";
        let mixed = station(&GOOD.replace("arm: {sim: {}}", xarm)).unwrap();
        let root = parse_text(&mixed.source_text).unwrap();
        let issues = mixed.check(&root, &lib).unwrap_err();
        assert!(issues.iter().any(|i| i.code == "mixed-station"), "{issues:?}");
        let serial =
            "balance: {mtsics: {serial: {port: /dev/ttyUSB0, baud: 0}, resolution_g: 0.01, \
                      capacity_g: 620}}";
        let e = station(&GOOD.replace("balance: {sim: {profile: lab-0.01g}}", serial)).unwrap_err();
        assert!(
            e.iter().any(|d| d.issue.code == "out-of-range" && d.issue.message.contains("baud")),
            "{e}"
        );
        let far =
            station(&GOOD.replace("pose: [300, 0, 150, 0, 0, 0]", "pose: [3000, 0, 150, 0, 0, 0]"))
                .unwrap_err();
        let d = far.iter().find(|d| d.issue.code == "out-of-workspace").expect("out of reach");
        assert!(d.issue.message.contains("3000"), "{far}");
        assert!(
            station(&GOOD.replace("[250, -200, 150,", "[250, -200, -50,")).is_err(),
            "a slot below the table"
        );
    }

    #[test]
    fn library_checks_find_unknown_names_and_overfull_slots() {
        let lib = ProfileLibrary::builtin().unwrap();
        let text = GOOD
            .replace("container: A,", "container: Q,")
            .replace("fill_g: 250", "fill_g: 2500")
            .replace("water", "watr");
        let root = parse_text(&text).unwrap();
        let s = StationFile::from_node(&root).unwrap();
        let issues = s.check(&root, &lib).unwrap_err();
        let codes: Vec<&str> = issues.iter().map(|i| i.code).collect();
        assert_eq!(codes, ["unknown-container", "unknown-material"]);
        assert_eq!(issues[1].help.as_deref(), Some("did you mean 'water'?"));
        let text = GOOD.replace("fill_g: 250", "fill_g: 2500");
        let root = parse_text(&text).unwrap();
        let issues = StationFile::from_node(&root).unwrap().check(&root, &lib).unwrap_err();
        assert_eq!(issues[0].code, "over-capacity");
        assert_eq!(issues[0].path.as_deref(), Some("slots.A.contents.fill_g"));
    }
}
