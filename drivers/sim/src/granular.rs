//! Granules leaving a tilted container: a pile with static and dynamic angles of repose,
//! avalanches, agitation, discharge limits and clogging, shed as discrete particles.
//!
//! The pile's surface is a plane at angle beta to the horizontal (down towards the lip).
//! Relative to the container it sits at `rel = tilt - beta`, so the geometry's lip table
//! (built for a horizontal liquid surface at tilt `rel`) gives how much bulk volume the
//! container holds below the lip; whatever exceeds it spills over the lip.
//!
//! - Quiet pile: the surface turns with the container (rel fixed) until beta reaches the
//!   static angle; then an avalanche runs the surface down to the dynamic angle at a finite
//!   rate, and stops. Under a slow tilt ramp the flow comes in bursts; tilt control alone
//!   overshoots by about an avalanche.
//! - Agitation (the RMS acceleration of the container in g, Gamma) lowers both angles and
//!   narrows their gap, and makes the surface creep slowly towards a lower angle: shaking
//!   gives a trickle of single particles below the static angle.
//! - Discharge is capped by Beverloo's law through the opening, and every particle passing
//!   an opening of D/d particle diameters clogs it with probability exp(-0.42 (D/d)^2)
//!   (clogs grow exponentially rarer with the opening, with no sharp cutoff); a clog holds
//!   until agitation breaks the arch or the pile falls back from the lip.
//!
//! Particles are drawn from the material's mass distribution when the container is filled
//! and leave one by one, so the mass dispensed is always a sum of whole particles.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::geometry::{ContainerGeometry, LipTable};
use super::material::{GranularPhysics, G_MM_PER_S2};

/// Speed at which an avalanche runs the surface angle down.
pub const AVALANCHE_RATE_DEG_PER_S: f64 = 20.0;
/// Agitation below this (in g) does not disturb the pile.
pub const AGITATION_THRESHOLD_G: f64 = 0.05;
/// Lowering of the static repose angle per g of agitation.
pub const AGITATION_DROP_DEG_PER_G: f64 = 8.0;
/// Agitation at which the static/dynamic gap has closed (the bed flows like a fluid).
pub const AGITATION_FLUID_G: f64 = 1.0;
/// How far below the dynamic angle an agitated surface creeps, per g.
pub const CREEP_FLOOR_DEG_PER_G: f64 = 30.0;
/// Creep rate of an agitated surface, per g, per degree above its floor (1/s/g).
pub const CREEP_RATE_PER_S_PER_G: f64 = 1.0;
/// Time for grains above the lip to slide off.
pub const SPILL_TIME_S: f64 = 0.05;
/// Beverloo constants.
pub const BEVERLOO_C: f64 = 0.58;
pub const BEVERLOO_K: f64 = 1.4;
/// Clog rate exponent: mean particles between clogs is exp(this * (D/d)^2).
pub const CLOG_EXPONENT: f64 = 0.42;
/// Unjamming rate per second per g of agitation.
pub const UNJAM_RATE_PER_S_PER_G: f64 = 6.0;

/// The state of a granular fill in the held container.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GranularState {
    physics: GranularPhysics,
    /// Remaining particle masses; the last one leaves next.
    masses_g: Vec<f64>,
    total_g: f64,
    /// Surface angle relative to the container's cross-section (tilt - beta).
    rel_tilt_deg: f64,
    /// +1 avalanche towards the lip, -1 away from it, 0 at rest.
    avalanche: i8,
    credit_g: f64,
    jammed: bool,
    outflow_g_per_s: f64,
}

impl GranularState {
    /// Fills with particles drawn from the mass distribution, scaled so they sum to `fill_g`.
    pub fn new(physics: GranularPhysics, fill_g: f64, rng: &mut ChaCha8Rng) -> Self {
        let mean = physics.particle_mass_mean_g;
        let n = ((fill_g / mean).round() as usize).max(usize::from(fill_g > 0.0));
        let dist = Normal::new(mean, physics.particle_mass_sd_g.max(0.0)).ok();
        let mut masses_g: Vec<f64> = (0..n)
            .map(|_| dist.map_or(mean, |d| d.sample(rng)).clamp(0.3 * mean, 3.0 * mean))
            .collect();
        let sum: f64 = masses_g.iter().sum();
        if sum > 0.0 {
            let k = fill_g / sum;
            masses_g.iter_mut().for_each(|m| *m *= k);
        }
        let total_g = masses_g.iter().sum();
        GranularState {
            physics,
            masses_g,
            total_g,
            rel_tilt_deg: 0.0,
            avalanche: 0,
            credit_g: 0.0,
            jammed: false,
            outflow_g_per_s: 0.0,
        }
    }

    pub fn physics(&self) -> &GranularPhysics {
        &self.physics
    }

    pub fn mass_g(&self) -> f64 {
        self.total_g
    }

    pub fn particles_left(&self) -> usize {
        self.masses_g.len()
    }

    pub fn is_jammed(&self) -> bool {
        self.jammed
    }

    pub fn is_avalanching(&self) -> bool {
        self.avalanche != 0
    }

    /// Surface angle to the horizontal for a container tilt.
    pub fn surface_angle_deg(&self, tilt_deg: f64) -> f64 {
        tilt_deg - self.rel_tilt_deg
    }

    pub fn outflow_g_per_s(&self) -> f64 {
        self.outflow_g_per_s
    }

    /// Beverloo discharge (g/s) through the opening; zero when particles cannot pass.
    pub fn beverloo_g_per_s(&self, geometry: &ContainerGeometry) -> f64 {
        let free = geometry.opening_diameter_mm - BEVERLOO_K * self.physics.particle_size_mm;
        if free <= 0.0 {
            return 0.0;
        }
        BEVERLOO_C * self.physics.bulk_density_g_per_ml / 1000.0
            * G_MM_PER_S2.sqrt()
            * free.powf(2.5)
    }

    /// Probability that one particle passing the opening clogs it.
    pub fn clog_probability(&self, geometry: &ContainerGeometry) -> f64 {
        let ratio = geometry.opening_diameter_mm / self.physics.particle_size_mm;
        (-CLOG_EXPONENT * ratio * ratio).exp()
    }

    /// One physics step. `agitation_g` is the container's RMS acceleration in g. Each
    /// particle that leaves is passed to `emit`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
        agitation_g: f64,
        dt_s: f64,
        rng: &mut ChaCha8Rng,
        emit: &mut dyn FnMut(f64),
    ) {
        self.relax_surface(tilt_deg, agitation_g, dt_s);
        self.outflow_g_per_s = 0.0;
        let bulk = self.physics.bulk_density_g_per_ml;
        let rel = self.rel_tilt_deg;
        let cap_ml =
            if rel > 0.0 && tilt_deg > 0.0 { table.cap_ml(rel) } else { geometry.capacity_ml() };
        let excess_g = self.total_g - cap_ml * bulk;
        if excess_g <= 0.0 {
            // The pile has fallen back from the lip: nothing presses on an arch.
            self.credit_g = 0.0;
            self.jammed = false;
            return;
        }
        let gamma = (agitation_g - AGITATION_THRESHOLD_G).max(0.0);
        if self.jammed {
            if rng.gen::<f64>() < UNJAM_RATE_PER_S_PER_G * gamma * dt_s {
                self.jammed = false;
            } else {
                return;
            }
        }
        let rate = (excess_g / SPILL_TIME_S).min(self.beverloo_g_per_s(geometry));
        self.credit_g += rate * dt_s;
        let p_clog = self.clog_probability(geometry);
        let mut out_g = 0.0;
        while let Some(&m) = self.masses_g.last() {
            if self.credit_g < m {
                break;
            }
            self.masses_g.pop();
            self.credit_g -= m;
            self.total_g = (self.total_g - m).max(0.0);
            out_g += m;
            emit(m);
            if rng.gen::<f64>() < p_clog {
                self.jammed = true;
                self.credit_g = 0.0;
                break;
            }
        }
        if self.masses_g.is_empty() {
            self.total_g = 0.0;
        }
        self.outflow_g_per_s = out_g / dt_s;
    }

    /// Avalanches and agitated creep of the surface angle.
    fn relax_surface(&mut self, tilt_deg: f64, agitation_g: f64, dt_s: f64) {
        let p = self.physics;
        let gamma = (agitation_g - AGITATION_THRESHOLD_G).max(0.0);
        let static_eff = (p.static_repose_deg - AGITATION_DROP_DEG_PER_G * gamma).max(1.0);
        let gap = (p.static_repose_deg - p.dynamic_repose_deg)
            * (1.0 - gamma / AGITATION_FLUID_G).max(0.0);
        let dynamic_eff = (static_eff - gap).max(0.5);
        let beta = tilt_deg - self.rel_tilt_deg;
        if self.avalanche == 0 {
            if beta > static_eff {
                self.avalanche = 1;
            } else if beta < -static_eff {
                self.avalanche = -1;
            }
        }
        let step = AVALANCHE_RATE_DEG_PER_S * dt_s;
        match self.avalanche {
            1 => {
                self.rel_tilt_deg = self.rel_tilt_deg.max(tilt_deg - static_eff) + step;
                if tilt_deg - self.rel_tilt_deg <= dynamic_eff {
                    self.rel_tilt_deg = tilt_deg - dynamic_eff;
                    self.avalanche = 0;
                }
            }
            -1 => {
                self.rel_tilt_deg = self.rel_tilt_deg.min(tilt_deg + static_eff) - step;
                if tilt_deg - self.rel_tilt_deg >= -dynamic_eff {
                    self.rel_tilt_deg = tilt_deg + dynamic_eff;
                    self.avalanche = 0;
                }
            }
            _ => {
                // Agitated creep towards a floor below the dynamic angle.
                let floor = dynamic_eff - CREEP_FLOOR_DEG_PER_G * gamma;
                if gamma > 0.0 && beta > floor {
                    self.rel_tilt_deg += CREEP_RATE_PER_S_PER_G * gamma * (beta - floor) * dt_s;
                }
            }
        }
    }
}
