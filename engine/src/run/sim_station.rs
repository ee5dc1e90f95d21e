//! The built-in simulated station, built from a station file and the profile library: the
//! mapping from profiles (what a recipe author edits) to the simulator's plain physical
//! numbers, and the [`SourceHandler`] that puts a slot's container in the simulated gripper.
//!
//! The simulator holds containers with the tool centre point at the pouring lip, so the
//! vessel's pose in the station file is where the lip hangs while pouring.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use async_trait::async_trait;
use quama_sim::{
    BalanceModel, ContainerGeometry, GranularPhysics, LiquidPhysics, MaterialPhysics, SimConfig,
    SimStation, SourceContainer, Spout, VesselModel, WallPoint,
};
use serde::{Deserialize, Serialize};

use crate::language::plan::Plan;
use crate::language::profile::{ContainerProfile, MaterialKind, MaterialProfile, ProfileLibrary};
use crate::language::station_file::{
    ArmConfig, BalanceConfig, Contents, SimBalanceProfile, StationFile,
};
use crate::run::station::{SourceError, SourceHandler, Station};

/// Why a simulated station could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimStationError {
    #[error("station '{station}' is not simulated: its {part} is real hardware")]
    NotSimulated { station: String, part: &'static str },
    #[error("station '{station}': {message}")]
    Invalid { station: String, message: String },
}

/// The simulator's geometry of a container profile.
pub fn container_geometry(profile: &ContainerProfile) -> ContainerGeometry {
    ContainerGeometry {
        wall: profile
            .wall_profile_mm
            .iter()
            .map(|&(height_mm, radius_mm)| WallPoint { height_mm, radius_mm })
            .collect(),
        lip_thickness_mm: profile.lip.thickness_mm,
        lip_roundness_mm: profile.lip.roundness_mm,
        spout: profile.spout.as_ref().map(|s| Spout { width_mm: s.width_mm, depth_mm: s.depth_mm }),
        opening_diameter_mm: profile.opening_diameter_mm,
        // TCP at the pouring lip (the simulator's convention), whatever the real grasp.
        grasp_offset_mm: [0.0, profile.lip_radius_mm(), -profile.lip_height_mm()],
    }
}

/// The simulator's physics of a material profile.
pub fn material_physics(profile: &MaterialProfile) -> MaterialPhysics {
    match &profile.kind {
        MaterialKind::Liquid(l) => MaterialPhysics::Liquid(LiquidPhysics {
            density_g_per_ml: l.density_g_per_ml.value,
            viscosity_mpa_s: l.viscosity_mpa_s.value,
            surface_tension_mn_per_m: l.surface_tension_mn_per_m.value,
            contact_angle_deg: l.contact_angle_deg.value,
        }),
        MaterialKind::Granular(g) => MaterialPhysics::Granular(GranularPhysics {
            bulk_density_g_per_ml: g.bulk_density_g_per_ml.value,
            particle_mass_mean_g: g.particle_mass_mean_g.value,
            particle_mass_sd_g: g.particle_mass_sd_g.value,
            particle_size_mm: g.particle_size_mm.value,
            static_repose_deg: g.static_repose_deg.value,
            dynamic_repose_deg: g.dynamic_repose_deg.value,
        }),
    }
}

/// The simulated balance of a station file's profile name.
pub fn balance_model(profile: SimBalanceProfile) -> BalanceModel {
    profile.model()
}

/// The simulator configuration of a simulated station file.
pub fn sim_config(
    station: &StationFile,
    library: &ProfileLibrary,
    seed: u64,
) -> Result<SimConfig, SimStationError> {
    let ArmConfig::Sim(_) = &station.arm else {
        return Err(SimStationError::NotSimulated {
            station: station.station.clone(),
            part: "arm",
        });
    };
    let BalanceConfig::Sim(_) = &station.balance else {
        return Err(SimStationError::NotSimulated {
            station: station.station.clone(),
            part: "balance",
        });
    };
    world_config(station, library, seed)
}

/// The simulated world of any station file, hardware or not: its vessel, and the arm's
/// limits and the balance model where the file gives simulated ones (the simulator's
/// defaults otherwise). `sim-xarm` uses it to stand in for a hardware station's bench.
pub fn world_config(
    station: &StationFile,
    library: &ProfileLibrary,
    seed: u64,
) -> Result<SimConfig, SimStationError> {
    let vessel = station.vessel(library).ok_or_else(|| SimStationError::Invalid {
        station: station.station.clone(),
        message: "its vessel names no known container".into(),
    })?;
    let mut config = SimConfig { seed, ..SimConfig::default() };
    if let BalanceConfig::Sim(balance) = &station.balance {
        config.balance = balance_model(balance.profile);
    }
    if let ArmConfig::Sim(arm) = &station.arm {
        arm.apply(&mut config.arm);
    }
    config.vessel = VesselModel {
        rim_height_mm: vessel.container.lip_height_mm(),
        center_xy_mm: [vessel.pose.x_mm, vessel.pose.y_mm],
        opening_radius_mm: vessel.container.lip_radius_mm(),
        capacity_g: vessel.capacity_g,
    };
    config.home_pose = vessel.pose.with_roll_deg(0.0);
    Ok(config)
}

/// The source container of a station file's slot, with its contents, as the simulator
/// holds it; `None` when the slot is unknown, empty, or names unknown profiles.
pub fn slot_source(
    station: &StationFile,
    library: &ProfileLibrary,
    slot: &str,
) -> Option<SourceContainer> {
    let (_, config) = station.slot(slot)?;
    let container = station.container(&config.container, library)?;
    let contents = config.contents.as_ref()?;
    let material = library.material(&contents.material)?;
    Some(SourceContainer {
        geometry: container_geometry(container),
        material: material_physics(material),
        fill_g: contents.fill_g,
    })
}

/// Builds the simulated station of a station file: the world, and every slot's container
/// with its contents, ready to be picked.
pub fn build(
    station: &StationFile,
    library: &ProfileLibrary,
    seed: u64,
) -> Result<(SimHandle, Station), SimStationError> {
    let config = sim_config(station, library, seed)?;
    let sim = SimStation::new(config).map_err(|e| SimStationError::Invalid {
        station: station.station.clone(),
        message: e.to_string(),
    })?;
    let slots = station
        .slots
        .keys()
        .filter_map(|name| Some((name.clone(), slot_source(station, library, name)?)))
        .collect();
    Ok(assemble(sim, slots))
}

/// Builds the simulated station for a plan: the station file's world, with each source
/// container holding what the plan says (the recipe's `sources:`, or the defaults the plan
/// chose), so that a recipe pouring coix from A runs though the file's A holds water.
pub fn build_for_plan(
    station: &StationFile,
    library: &ProfileLibrary,
    plan: &Plan,
    seed: u64,
) -> Result<(SimHandle, Station), SimStationError> {
    build(&with_plan_sources(station, plan), library, seed)
}

/// The station file with its slots' contents replaced by the plan's sources.
pub fn with_plan_sources(station: &StationFile, plan: &Plan) -> StationFile {
    let mut bound = station.clone();
    for source in &plan.sources {
        if let Some(slot) = bound.slots.get_mut(&source.slot) {
            slot.contents =
                Some(Contents { material: source.material.clone(), fill_g: source.fill_g });
        }
    }
    bound
}

/// A simulated station for a single pour: `source` in the gripper's reach as slot "A"
/// (used by evaluations, which vary fill levels freely).
pub fn single_source(
    config: SimConfig,
    source: SourceContainer,
) -> Result<(SimHandle, Station), quama_sim::SimError> {
    let sim = SimStation::new(config)?;
    Ok(assemble(sim, BTreeMap::from([("A".to_string(), source)])))
}

fn assemble(sim: SimStation, slots: BTreeMap<String, SourceContainer>) -> (SimHandle, Station) {
    let shelf = Arc::new(Mutex::new(Shelf { slots, held: None }));
    let handle = SimHandle { sim: sim.clone(), shelf: shelf.clone() };
    let station = Station {
        arm: Box::new(sim.arm()),
        scale: Box::new(sim.scale()),
        clock: Box::new(sim.clock()),
        sources: Box::new(SimSources { sim, shelf }),
        planning_clock: None,
    };
    (handle, station)
}

/// The containers standing in their slots, and which slot the gripper's came from.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Shelf {
    slots: BTreeMap<String, SourceContainer>,
    held: Option<String>,
}

/// The whole simulated station, as persisted between runs (a crash must not reset the
/// vessel, the balance or what the containers hold, as it would not on real hardware).
#[derive(Debug, Serialize, Deserialize)]
struct Snapshot {
    world: serde_json::Value,
    shelf: Shelf,
}

/// Access to a simulated station from outside the run loop: ground truth, and saving and
/// restoring its whole state.
#[derive(Debug, Clone)]
pub struct SimHandle {
    pub sim: SimStation,
    shelf: Arc<Mutex<Shelf>>,
}

impl SimHandle {
    fn shelf(&self) -> std::sync::MutexGuard<'_, Shelf> {
        self.shelf.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Writes the state to `path` atomically (a temporary file renamed over it).
    pub fn save(&self, path: &Path) -> Result<(), SimStateError> {
        let world = self.sim.save_json()?;
        let world: serde_json::Value = serde_json::from_str(&world)?;
        let snapshot = Snapshot { world, shelf: self.shelf().clone() };
        let bytes = serde_json::to_vec(&snapshot)?;
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, bytes)
            .map_err(|source| SimStateError::Io { path: tmp.clone(), source })?;
        std::fs::rename(&tmp, path)
            .map_err(|source| SimStateError::Io { path: path.to_path_buf(), source })
    }

    /// Replaces the state with the one saved at `path`.
    pub fn restore(&self, path: &Path) -> Result<(), SimStateError> {
        let bytes = crate::records::audit::read_capped(path, crate::records::audit::MAX_FILE_BYTES)
            .map_err(|e| SimStateError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
            })?;
        let snapshot: Snapshot = serde_json::from_slice(&bytes)
            .map_err(|source| SimStateError::Decode { path: path.to_path_buf(), source })?;
        self.sim.restore_json(&snapshot.world.to_string())?;
        *self.shelf() = snapshot.shelf;
        Ok(())
    }
}

/// Why the simulated station's state could not be saved or restored.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimStateError {
    #[error("{}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{}: {source}", path.display())]
    Decode { path: std::path::PathBuf, source: serde_json::Error },
    #[error("{0}")]
    Encode(#[from] serde_json::Error),
    #[error("{0}")]
    Sim(#[from] quama_sim::SimError),
}

/// Puts slot containers into the simulated gripper and takes them back with what is left.
struct SimSources {
    sim: SimStation,
    shelf: Arc<Mutex<Shelf>>,
}

#[async_trait]
impl SourceHandler for SimSources {
    async fn pick(&mut self, slot: &str) -> Result<(), SourceError> {
        let mut shelf = self.shelf.lock().unwrap_or_else(|e| e.into_inner());
        if shelf.held.as_deref() == Some(slot) {
            // Restored mid-pour: the container is still in the gripper.
            return Ok(());
        }
        let source = shelf
            .slots
            .remove(slot)
            .ok_or_else(|| SourceError::EmptySlot { slot: slot.to_string() })?;
        self.sim.hold(source).map_err(|e| SourceError::Gripper(e.to_string()))?;
        shelf.held = Some(slot.to_string());
        Ok(())
    }

    async fn put_back(&mut self) -> Result<(), SourceError> {
        let mut shelf = self.shelf.lock().unwrap_or_else(|e| e.into_inner());
        if let (Some(slot), Some(left)) = (shelf.held.take(), self.sim.release()) {
            shelf.slots.insert(slot, left);
        }
        Ok(())
    }
}
