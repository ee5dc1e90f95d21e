//! Liquid leaving a tilted container: head above the lip, weir and film flow, capillary
//! hysteresis, and the film that keeps draining after the pour stops.
//!
//! Each physics step the head h above the lowest lip point comes from the geometry's lip
//! table (excess volume over the cap, over the surface area). The lip is a circle of radius
//! R tilted by theta, so near its lowest point it is a parabola of radius rho = R sin(theta)
//! and the wetted width grows like sqrt(h); over it two limits:
//!
//! - inertial (weir): Q_i = Cd 2/3 sqrt(2g) integral(d^1.5) = Cd 2/3 sqrt(2g) 3pi/8 sqrt(2 rho) h^2
//!   (h^1.5 over a rectangular spout);
//! - viscous (film): Q_v = g sin(theta) / (3 nu) integral(d^3) = g sin(theta)/(3 nu) 32/35 sqrt(2 rho) h^3.5
//!   (w h^3 over a spout);
//!
//! blended as 1/Q = 1/Q_i + 1/Q_v, so water runs inertial and honey viscous. The head counts
//! above the capillary stop head: flow starts only once h passes an onset head (larger on a
//! dry lip than on a wetted one, in capillary lengths) and stops below the smaller stop head.
//!
//! What leaves the container first wets the lip as a Nusselt film of thickness delta over the
//! wetted width and the lip's length; the film feeds the stream at w g delta^3 / (3 nu). It is
//! stepped implicitly (stiff for water), and after righting it drains as delta ~ t^-1/2:
//! milliseconds for water, seconds for honey.

use serde::{Deserialize, Serialize};

use super::geometry::{ContainerGeometry, LipTable};
use super::material::{LiquidPhysics, G_MM_PER_S2};

/// Weir discharge coefficient of a sharp lip.
pub const WEIR_CD: f64 = 0.62;
/// Onset head on a dry lip, in capillary lengths: l_c sqrt(2 (1 - cos 35 deg)).
pub const DRY_ONSET_HEADS: f64 = 0.6;
/// Onset head once the lip is wet.
pub const WET_ONSET_HEADS: f64 = 0.3;
/// Head at which a running stream breaks off.
pub const STOP_HEADS: f64 = 0.1;
/// Length of outer wall below the lip that the film covers besides the lip itself.
pub const FILM_RUN_MM: f64 = 5.0;

/// The state of a liquid in the held container.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LiquidState {
    physics: LiquidPhysics,
    flowing: bool,
    lip_wet: bool,
    film_thickness_mm: f64,
    film_width_mm: f64,
    head_mm: Option<f64>,
    outflow_g_per_s: f64,
}

/// What left the lip during one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LipOutflow {
    /// Mass leaving the source into the film.
    pub from_source_g: f64,
    /// Mass leaving the film as a falling stream.
    pub stream_g: f64,
    /// Mean horizontal speed of the stream as it leaves the lip.
    pub exit_speed_mm_per_s: f64,
}

impl LiquidState {
    pub fn new(physics: LiquidPhysics) -> Self {
        LiquidState {
            physics,
            flowing: false,
            lip_wet: false,
            film_thickness_mm: 0.0,
            film_width_mm: 1.0,
            head_mm: None,
            outflow_g_per_s: 0.0,
        }
    }

    pub fn physics(&self) -> &LiquidPhysics {
        &self.physics
    }

    pub fn is_flowing(&self) -> bool {
        self.flowing
    }

    /// Head above the lowest lip point at the last step (negative below it; none before
    /// the first step).
    pub fn head_mm(&self) -> Option<f64> {
        self.head_mm
    }

    /// Rate at which the source lost mass at the last step.
    pub fn outflow_g_per_s(&self) -> f64 {
        self.outflow_g_per_s
    }

    /// Mass of the film on the lip.
    pub fn film_g(&self, geometry: &ContainerGeometry) -> f64 {
        self.film_thickness_mm
            * self.film_width_mm
            * film_length_mm(geometry)
            * self.physics.density_g_per_ml
            / 1000.0
    }

    /// Onset head (mm) for the lip's present wetting.
    pub fn onset_head_mm(&self) -> f64 {
        let k = if self.lip_wet { WET_ONSET_HEADS } else { DRY_ONSET_HEADS };
        k * self.physics.capillary_length_mm()
    }

    pub fn stop_head_mm(&self) -> f64 {
        STOP_HEADS * self.physics.capillary_length_mm()
    }

    /// Steady flow (g/s) of a running pour at this tilt and source mass: the blended
    /// weir/film law at the head above the stop head (zero below it).
    pub fn steady_flow_g_per_s(
        &self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
        source_g: f64,
    ) -> f64 {
        let head = table.head_mm(tilt_deg, source_g / self.physics.density_g_per_ml);
        let (qi, qv) = self.flow_limits_mm3_per_s(geometry, tilt_deg, head - self.stop_head_mm());
        if qi > 0.0 && qv > 0.0 {
            qi * qv / (qi + qv) * self.physics.density_g_per_ml / 1000.0
        } else {
            0.0
        }
    }

    /// Inertial and viscous volume flows (mm^3/s) over the lip for an effective head.
    pub fn flow_limits_mm3_per_s(
        &self,
        geometry: &ContainerGeometry,
        tilt_deg: f64,
        head_eff_mm: f64,
    ) -> (f64, f64) {
        let h = head_eff_mm.max(0.0);
        let sin_t = tilt_deg.to_radians().sin().abs().max(0.02);
        let nu = self.physics.kinematic_viscosity_mm2_per_s();
        let sqrt_2g = (2.0 * G_MM_PER_S2).sqrt();
        match geometry.spout {
            Some(s) => {
                let qi = WEIR_CD * 2.0 / 3.0 * sqrt_2g * s.width_mm * h.powf(1.5);
                let qv = G_MM_PER_S2 * sin_t / (3.0 * nu) * s.width_mm * h.powi(3);
                (qi, qv)
            }
            None => {
                // Lip points sit rho (1 - cos phi) above the lowest one, rho = R sin(theta).
                let r = geometry.lip_radius_mm();
                let rho = r * sin_t;
                let (f, g) = lip_integrals(h / rho);
                let qi = WEIR_CD * 2.0 / 3.0 * sqrt_2g * r * rho.powf(1.5) * f;
                let qv = G_MM_PER_S2 * sin_t / (3.0 * nu) * r * rho.powi(3) * g;
                (qi, qv)
            }
        }
    }

    fn wetted_width_mm(geometry: &ContainerGeometry, tilt_deg: f64, head_eff_mm: f64) -> f64 {
        match geometry.spout {
            Some(s) => s.width_mm,
            None => {
                // The arc where the lip is under the surface: cos(phi_w) = 1 - h / rho.
                let r = geometry.lip_radius_mm();
                let rho = r * tilt_deg.to_radians().sin().abs().max(0.02);
                let u = (head_eff_mm.max(0.0) / rho).min(2.0);
                (2.0 * r * (1.0 - u).acos()).max(1.0)
            }
        }
    }

    /// One physics step: takes what flows out of `source_g` into the film and returns it
    /// with what the film sheds into the stream.
    pub fn step(
        &mut self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
        source_g: &mut f64,
        dt_s: f64,
    ) -> LipOutflow {
        let rho_g_per_mm3 = self.physics.density_g_per_ml / 1000.0;
        let volume_ml = *source_g / self.physics.density_g_per_ml;
        let head = table.head_mm(tilt_deg, volume_ml);
        self.head_mm = Some(head);
        let stop = self.stop_head_mm();
        if !self.flowing && head > self.onset_head_mm() && *source_g > 0.0 {
            self.flowing = true;
            self.lip_wet = true;
        } else if self.flowing && (head < stop || *source_g <= 0.0) {
            self.flowing = false;
        }
        let mut from_source_g = 0.0;
        let mut q_mm3 = 0.0;
        let mut h_eff = 0.0;
        if self.flowing {
            h_eff = head - stop;
            let (qi, qv) = self.flow_limits_mm3_per_s(geometry, tilt_deg, h_eff);
            q_mm3 = if qi > 0.0 && qv > 0.0 { qi * qv / (qi + qv) } else { 0.0 };
            // Never drain below the stop head within one step.
            let excess_g = h_eff * table.area_mm2(tilt_deg) * rho_g_per_mm3;
            from_source_g = (q_mm3 * rho_g_per_mm3 * dt_s).min(excess_g).min(*source_g).max(0.0);
            *source_g -= from_source_g;
            // A wetted lip stays wet: the film spreads over the widest wetted width so far
            // and keeps its volume (it does not gather into the narrowing last trickle).
            let w = Self::wetted_width_mm(geometry, tilt_deg, h_eff).max(self.film_width_mm);
            self.film_thickness_mm *= self.film_width_mm / w;
            self.film_width_mm = w;
        }
        self.outflow_g_per_s = from_source_g / dt_s;
        let stream_g = self.step_film(geometry, from_source_g, dt_s);
        let exit_speed =
            if h_eff > 0.0 { q_mm3 / (self.film_width_mm * h_eff).max(1e-6) } else { 0.0 };
        LipOutflow { from_source_g, stream_g, exit_speed_mm_per_s: exit_speed.min(3000.0) }
    }

    /// Implicit Euler on the film volume w L delta: d(w L delta)/dt = Q_in - w g delta^3/(3 nu).
    fn step_film(&mut self, geometry: &ContainerGeometry, in_g: f64, dt_s: f64) -> f64 {
        let rho_g_per_mm3 = self.physics.density_g_per_ml / 1000.0;
        let (w, l) = (self.film_width_mm, film_length_mm(geometry));
        let k = G_MM_PER_S2 / (3.0 * self.physics.kinematic_viscosity_mm2_per_s());
        let explicit = self.film_thickness_mm + in_g / rho_g_per_mm3 / (w * l);
        if explicit <= 0.0 {
            return 0.0;
        }
        let c = dt_s * k / l;
        // f(d) = d + c d^3 - explicit is increasing and convex: Newton from above converges.
        let mut d = explicit;
        for _ in 0..8 {
            let f = d + c * d * d * d - explicit;
            let step = f / (1.0 + 3.0 * c * d * d);
            d -= step;
            if step.abs() < 1e-12 * explicit {
                break;
            }
        }
        let d = d.clamp(0.0, explicit);
        self.film_thickness_mm = d;
        (explicit - d) * w * l * rho_g_per_mm3
    }
}

/// Largest u = h / rho tabulated; beyond it the integrals are taken directly.
const LIP_U_MAX: f64 = 4.0;
const LIP_U_STEPS: usize = 2000;
/// Below this u the closed forms of the parabolic lip are exact to 0.1 %.
const LIP_U_SMALL: f64 = 0.005;

/// F(u) = integral over the lip angle of (u - 1 + cos phi)^1.5 and G(u) the same with
/// exponent 3 (positive part): the weir and film integrals over a tilted circular lip in
/// units of rho. Small u: the parabolic closed forms sqrt(2) 3pi/8 u^2 and
/// sqrt(2) 32/35 u^3.5; otherwise a table built once.
pub fn lip_integrals(u: f64) -> (f64, f64) {
    if u <= 0.0 {
        return (0.0, 0.0);
    }
    if u < LIP_U_SMALL {
        let s2 = std::f64::consts::SQRT_2;
        return (s2 * 3.0 * std::f64::consts::PI / 8.0 * u * u, s2 * 32.0 / 35.0 * u.powf(3.5));
    }
    if u >= LIP_U_MAX {
        return lip_integrals_direct(u);
    }
    static TABLE: std::sync::OnceLock<Vec<(f64, f64)>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        (0..=LIP_U_STEPS)
            .map(|i| lip_integrals_direct(i as f64 * LIP_U_MAX / LIP_U_STEPS as f64))
            .collect()
    });
    let x = u / LIP_U_MAX * LIP_U_STEPS as f64;
    let i = (x.floor() as usize).min(LIP_U_STEPS - 1);
    let f = x - i as f64;
    let (a, b) = (table[i], table[i + 1]);
    (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1))
}

fn lip_integrals_direct(u: f64) -> (f64, f64) {
    // Integrate over the wetted arc only, where the integrand is smooth.
    let phi_w = if u >= 2.0 { std::f64::consts::PI } else { (1.0 - u).acos() };
    const N: usize = 400;
    let d_phi = 2.0 * phi_w / N as f64;
    let (mut f, mut g) = (0.0, 0.0);
    for k in 0..N {
        let phi = -phi_w + (k as f64 + 0.5) * d_phi;
        let d = (u - 1.0 + phi.cos()).max(0.0);
        f += d.powf(1.5) * d_phi;
        g += d * d * d * d_phi;
    }
    (f, g)
}

fn film_length_mm(geometry: &ContainerGeometry) -> f64 {
    geometry.lip_thickness_mm + FILM_RUN_MM
}
