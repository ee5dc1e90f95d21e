//! What a source container holds: the physical constants the simulator needs of a liquid
//! or a granular material, with sourced presets (values from reference/MATERIALS.md).
//!
//! Only physics lives here: names, recipes and profiles are the engine's. The presets are
//! the paper's in-distribution materials (water, honey, coix) plus a few held-out ones.

use serde::{Deserialize, Serialize};

use super::SimError;

/// Gravity, mm/s^2.
pub const G_MM_PER_S2: f64 = 9806.65;

/// A Newtonian liquid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LiquidPhysics {
    pub density_g_per_ml: f64,
    /// Dynamic viscosity, mPa s (water 1).
    pub viscosity_mpa_s: f64,
    pub surface_tension_mn_per_m: f64,
    /// Static contact angle on the container wall (glass or glaze), degrees: how readily
    /// the liquid wets the lip and follows it down the outside (the teapot effect).
    #[serde(default = "default_contact_angle_deg")]
    pub contact_angle_deg: f64,
}

fn default_contact_angle_deg() -> f64 {
    20.0
}

impl LiquidPhysics {
    /// Water at 20 C: 0.9982 g/ml, 1.002 mPa s, 72.7 mN/m, 20 deg on glass (10 to 30).
    pub fn water() -> Self {
        LiquidPhysics {
            density_g_per_ml: 0.9982,
            viscosity_mpa_s: 1.002,
            surface_tension_mn_per_m: 72.7,
            contact_angle_deg: 20.0,
        }
    }

    /// Clover honey, 16% water, 20 C: 1.42 g/ml, 19 Pa s, 55 mN/m.
    pub fn honey() -> Self {
        LiquidPhysics {
            density_g_per_ml: 1.42,
            viscosity_mpa_s: 19_000.0,
            surface_tension_mn_per_m: 55.0,
            contact_angle_deg: 40.0,
        }
    }

    /// Whole milk, 20 C.
    pub fn milk() -> Self {
        LiquidPhysics {
            density_g_per_ml: 1.03,
            viscosity_mpa_s: 2.08,
            surface_tension_mn_per_m: 52.4,
            contact_angle_deg: 25.0,
        }
    }

    /// Soybean oil, 20 C.
    pub fn soybean_oil() -> Self {
        LiquidPhysics {
            density_g_per_ml: 0.919,
            viscosity_mpa_s: 63.0,
            surface_tension_mn_per_m: 32.0,
            contact_angle_deg: 15.0,
        }
    }

    /// Glycerol, 20 C.
    pub fn glycerol() -> Self {
        LiquidPhysics {
            density_g_per_ml: 1.26,
            viscosity_mpa_s: 1414.0,
            surface_tension_mn_per_m: 63.4,
            contact_angle_deg: 30.0,
        }
    }

    /// Capillary length sqrt(sigma / (rho g)), mm (water 2.7).
    pub fn capillary_length_mm(&self) -> f64 {
        // sigma in N/m, rho in kg/m^3, result in m -> mm.
        let sigma = self.surface_tension_mn_per_m * 1e-3;
        let rho = self.density_g_per_ml * 1000.0;
        (sigma / (rho * 9.80665)).sqrt() * 1000.0
    }

    /// Kinematic viscosity, mm^2/s (water about 1).
    pub fn kinematic_viscosity_mm2_per_s(&self) -> f64 {
        self.viscosity_mpa_s / self.density_g_per_ml
    }
}

/// A granular material of discrete particles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GranularPhysics {
    pub bulk_density_g_per_ml: f64,
    pub particle_mass_mean_g: f64,
    pub particle_mass_sd_g: f64,
    /// Characteristic particle diameter (the middle dimension), mm.
    pub particle_size_mm: f64,
    /// Surface angle at which an avalanche starts.
    pub static_repose_deg: f64,
    /// Surface angle at which a running avalanche stops.
    pub dynamic_repose_deg: f64,
}

impl GranularPhysics {
    /// Job's tears (coix): 0.084 g, about 5 mm, bulk 0.75 g/ml, static 31 / dynamic 27 deg.
    pub fn coix() -> Self {
        GranularPhysics {
            bulk_density_g_per_ml: 0.75,
            particle_mass_mean_g: 0.084,
            particle_mass_sd_g: 0.012,
            particle_size_mm: 5.0,
            static_repose_deg: 31.0,
            dynamic_repose_deg: 27.0,
        }
    }

    /// Mung beans: 0.049 g, 3.9 mm, bulk 0.81 g/ml, static 28 / dynamic 25 deg.
    pub fn mung() -> Self {
        GranularPhysics {
            bulk_density_g_per_ml: 0.81,
            particle_mass_mean_g: 0.049,
            particle_mass_sd_g: 0.005,
            particle_size_mm: 3.9,
            static_repose_deg: 28.0,
            dynamic_repose_deg: 25.0,
        }
    }

    /// Peanut kernels: 1.0 g, 11 mm, bulk 0.64 g/ml, static 28 / dynamic 24 deg.
    pub fn peanut() -> Self {
        GranularPhysics {
            bulk_density_g_per_ml: 0.64,
            particle_mass_mean_g: 1.0,
            particle_mass_sd_g: 0.12,
            particle_size_mm: 11.0,
            static_repose_deg: 28.0,
            dynamic_repose_deg: 24.0,
        }
    }
}

/// The contents' physics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MaterialPhysics {
    Liquid(LiquidPhysics),
    Granular(GranularPhysics),
}

impl MaterialPhysics {
    /// Mass per millilitre as it sits in the container (bulk density for granules).
    pub fn density_g_per_ml(&self) -> f64 {
        match self {
            MaterialPhysics::Liquid(l) => l.density_g_per_ml,
            MaterialPhysics::Granular(g) => g.bulk_density_g_per_ml,
        }
    }

    /// Rejects non-physical constants with the offending field named.
    pub fn validate(&self) -> Result<(), SimError> {
        let check = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::Material(format!("{name} must be positive and finite, got {v}")))
            }
        };
        match self {
            MaterialPhysics::Liquid(l) => {
                check("density_g_per_ml", l.density_g_per_ml)?;
                check("viscosity_mpa_s", l.viscosity_mpa_s)?;
                check("surface_tension_mn_per_m", l.surface_tension_mn_per_m)?;
                if !(l.contact_angle_deg.is_finite()
                    && (0.0..=180.0).contains(&l.contact_angle_deg))
                {
                    return Err(SimError::Material(format!(
                        "contact_angle_deg must be in 0..180, got {}",
                        l.contact_angle_deg
                    )));
                }
                Ok(())
            }
            MaterialPhysics::Granular(g) => {
                check("bulk_density_g_per_ml", g.bulk_density_g_per_ml)?;
                check("particle_mass_mean_g", g.particle_mass_mean_g)?;
                check("particle_size_mm", g.particle_size_mm)?;
                check("static_repose_deg", g.static_repose_deg)?;
                if !(g.particle_mass_sd_g.is_finite() && g.particle_mass_sd_g >= 0.0) {
                    return Err(SimError::Material(format!(
                        "particle_mass_sd_g must be >= 0, got {}",
                        g.particle_mass_sd_g
                    )));
                }
                if !(g.dynamic_repose_deg > 0.0
                    && g.dynamic_repose_deg <= g.static_repose_deg
                    && g.static_repose_deg < 90.0)
                {
                    return Err(SimError::Material(format!(
                        "repose angles must satisfy 0 < dynamic ({}) <= static ({}) < 90",
                        g.dynamic_repose_deg, g.static_repose_deg
                    )));
                }
                Ok(())
            }
        }
    }
}

/// A container in the gripper with its contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceContainer {
    pub geometry: super::ContainerGeometry,
    pub material: MaterialPhysics,
    pub fill_g: f64,
}
