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
//!
//! The free surface lags the container (LOW_FLOW_PHYSICS.md, "Sloshing" and "Levelling"):
//!
//! - sloshing: the surface's tilt relative to the container is the first antisymmetric mode
//!   of an upright cylinder, omega^2 = g (xi / R) tanh(xi h / R), xi = 1.841, driven towards
//!   the apparent gravity (gravity less the container's acceleration) and damped relative to
//!   the container (a contact-line floor, the Stokes boundary layer and bulk viscosity). Water
//!   rings for many periods, so righting quickly throws a surge over the lip; honey moves with
//!   the container.
//! - levelling: the head at the lip follows the geometric head with the time a gravity film
//!   of [`LEVELLING_LAYER_MM`] takes to cross the lip radius, tau = 3 nu R / (g h^2 sin theta),
//!   and the lip region (a quarter of the surface) is fed at (h_geo - h_lip) A / (4 tau): the
//!   supply limit that keeps glycerol well below water at steep tilt and holds honey to a few
//!   g/s. Water's tau is a fraction of a millisecond, so it is inertial as before.
//!
//! What leaves the lip film is then sorted by flow rate q (LOW_FLOW_PHYSICS.md, "Drops" and
//! "The teapot effect"):
//!
//! - below the separation flow q_sep = rho l_c sqrt(gamma (1 + cos theta_c) r_lip / rho) (the
//!   flow's inertia against the capillary pull around a lip of roundness r_lip; about 1 g/s for
//!   water on a rounded rim, less on a sharp or poorly wetted lip) a fraction
//!   (1 - q / q_sep)^2 runs down the outside wall: dribbled, spilled;
//! - below the break-up flow (a Weber number rho v^2 r / gamma of 1 through a half-jet of the
//!   drop radius r: about 1.2 g/s for water) the rest gathers in a pendant drop that falls
//!   when it reaches Tate's weight 2 pi r gamma / g, shedding the Harkins-Brown fraction
//!   (Lando and Oakley's fit) and keeping the rest on the lip: 0.06 g for water. A viscous
//!   thread whose pinch-off time 3 mu r / gamma outlasts the fall (honey) lands unbroken;
//! - above it the stream is continuous.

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
/// Thickness of the layer that flows towards the lip as a viscous surface levels
/// (LOW_FLOW_PHYSICS.md takes 1 cm).
pub const LEVELLING_LAYER_MM: f64 = 10.0;
/// First zero of J1': the first antisymmetric sloshing mode of a cylinder.
pub const SLOSH_XI: f64 = 1.841;
/// Damping ratio a smooth cup gives water through its moving contact line (a few per cent of
/// critical: LOW_FLOW_PHYSICS.md).
pub const SLOSH_ZETA_FLOOR: f64 = 0.02;
/// Weber number rho v^2 r / gamma at which dripping turns into a stream.
pub const WEBER_JET: f64 = 1.0;

/// Harkins-Brown correction of Tate's law, f = 1 / (2 pi F) with Lando and Oakley's fit
/// F = 0.14782 + 0.27896 psi - 0.166 psi^2 of psi = r / V^(1/3) (valid 0.3 to 1.2).
pub fn harkins_brown(psi: f64) -> f64 {
    let p = psi.clamp(0.3, 1.2);
    1.0 / (2.0 * std::f64::consts::PI * (0.14782 + 0.27896 * p - 0.166 * p * p))
}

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
    /// Head at the lip as the surface levels (lags the geometric head).
    #[serde(default)]
    lip_head_mm: Option<f64>,
    /// Tilt of the free surface relative to the container (sloshing), and its rate.
    #[serde(default)]
    surface_tilt_deg: Option<f64>,
    #[serde(default)]
    surface_rate_deg_per_s: f64,
    #[serde(default)]
    last_tilt_deg: Option<f64>,
    /// The drop hanging from the lip.
    #[serde(default)]
    pendant_g: f64,
    #[serde(default)]
    drops: u64,
    /// Constants of this liquid in this container, computed once (the held container does
    /// not change while its contents live): low-flow thresholds, the sloshing damping's
    /// floor-plus-Stokes-layer part and its nu k^2.
    #[serde(skip)]
    consts: Option<(LowFlow, f64, f64)>,
    /// Volume outflow over the lip at the last step.
    #[serde(default)]
    last_q_mm3_per_s: f64,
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
    /// A drop that fell from the lip this step (it leaves with no horizontal speed).
    pub drop_g: f64,
    /// Ran down the outside wall this step: lost beside the vessel.
    pub dribble_g: f64,
}

/// The lip's low-flow thresholds for a liquid and container.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowFlow {
    /// Below this the stream follows the outside wall (g/s).
    pub separation_g_per_s: f64,
    /// Below this the lip drips (g/s).
    pub jet_g_per_s: f64,
    /// Radius of the wetted edge a drop hangs from (mm).
    pub drop_radius_mm: f64,
    /// Mass of a falling drop: Tate's law with the Harkins-Brown correction (g).
    pub drop_g: f64,
    /// Mass left on the lip when a drop falls (g).
    pub residual_g: f64,
    /// Time a viscous thread takes to pinch off, 3 mu r / gamma (s).
    pub pinch_s: f64,
}

impl LowFlow {
    pub fn of(physics: &LiquidPhysics, geometry: &ContainerGeometry) -> Self {
        let rho = physics.density_g_per_ml / 1000.0; // g/mm^3
        let gamma = physics.surface_tension_mn_per_m; // mN/m = g/s^2
        let l_c = physics.capillary_length_mm();
        let cos_c = physics.contact_angle_deg.to_radians().cos();
        let r_lip = geometry.lip_roundness_mm.max(0.05);
        let separation = rho * l_c * (gamma * (1.0 + cos_c) * r_lip / rho).sqrt();
        // A drop hangs from the lip's wetted rim, its thickness and rounded edge (a spout's
        // notch at most half its width), never wider than a capillary length.
        let rim = geometry.lip_thickness_mm + geometry.lip_roundness_mm;
        let edge = geometry.spout.map_or(rim, |s| rim.min(0.5 * s.width_mm));
        let r = edge.max(0.5).min(l_c);
        let jet_speed = (WEBER_JET * gamma / (rho * r)).sqrt();
        let jet = rho * std::f64::consts::PI * r * r / 2.0 * jet_speed;
        let ideal_g = 2.0 * std::f64::consts::PI * r * gamma / G_MM_PER_S2;
        // Harkins-Brown: psi depends on the drop's own volume; three fixed-point passes.
        let mut drop_g = 0.6 * ideal_g;
        for _ in 0..3 {
            let v_mm3 = drop_g / rho;
            drop_g = harkins_brown(r / v_mm3.cbrt()) * ideal_g;
        }
        let pinch_s = 3.0 * physics.viscosity_mpa_s * 1e-3 * r / gamma;
        LowFlow {
            separation_g_per_s: separation,
            jet_g_per_s: jet,
            drop_radius_mm: r,
            drop_g,
            residual_g: (ideal_g - drop_g).max(0.0),
            pinch_s,
        }
    }

    /// Share of a flow q that follows the outside wall.
    pub fn dribble_fraction(&self, q_g_per_s: f64) -> f64 {
        if q_g_per_s >= self.separation_g_per_s || self.separation_g_per_s <= 0.0 {
            0.0
        } else {
            (1.0 - q_g_per_s / self.separation_g_per_s).powi(2)
        }
    }
}

/// Angular frequency (rad/s) of the first antisymmetric sloshing mode of a fill of depth
/// `depth_mm` in a cylinder of radius `radius_mm`.
pub fn slosh_omega_rad_per_s(radius_mm: f64, depth_mm: f64) -> f64 {
    let k = SLOSH_XI / radius_mm.max(1.0);
    (G_MM_PER_S2 * k * (k * depth_mm.max(0.1)).tanh()).sqrt()
}

/// Damping ratio of that mode: the contact-line floor, the Stokes boundary layer
/// (0.83 sqrt(nu) / (R^3/4 g^1/4), Miles 1967) and bulk viscous decay nu k^2 / omega.
pub fn slosh_zeta(physics: &LiquidPhysics, radius_mm: f64, omega: f64) -> f64 {
    let nu = physics.kinematic_viscosity_mm2_per_s();
    let r = radius_mm.max(1.0);
    let k = SLOSH_XI / r;
    SLOSH_ZETA_FLOOR
        + 0.83 * nu.sqrt() / (r.powf(0.75) * G_MM_PER_S2.powf(0.25))
        + nu * k * k / omega.max(1e-6)
}

/// Levelling time (s) of a viscous surface in a container of lip radius `radius_mm` at a
/// tilt: the time a film of [`LEVELLING_LAYER_MM`] takes to run the radius.
pub fn levelling_s(physics: &LiquidPhysics, radius_mm: f64, tilt_deg: f64) -> f64 {
    let nu = physics.kinematic_viscosity_mm2_per_s();
    let sin_t = tilt_deg.to_radians().sin().abs().max(0.05);
    3.0 * nu * radius_mm / (G_MM_PER_S2 * LEVELLING_LAYER_MM * LEVELLING_LAYER_MM * sin_t)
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
            lip_head_mm: None,
            surface_tilt_deg: None,
            surface_rate_deg_per_s: 0.0,
            last_tilt_deg: None,
            pendant_g: 0.0,
            drops: 0,
            consts: None,
            last_q_mm3_per_s: 0.0,
        }
    }

    fn consts(&mut self, geometry: &ContainerGeometry) -> (LowFlow, f64, f64) {
        let physics = self.physics;
        *self.consts.get_or_insert_with(|| {
            let r = geometry.lip_radius_mm().max(1.0);
            let nu = physics.kinematic_viscosity_mm2_per_s();
            let k = SLOSH_XI / r;
            let zeta0 =
                SLOSH_ZETA_FLOOR + 0.83 * nu.sqrt() / (r.powf(0.75) * G_MM_PER_S2.powf(0.25));
            (LowFlow::of(&physics, geometry), zeta0, nu * k * k)
        })
    }

    /// Tilt of the free surface relative to the container (the container's tilt once it
    /// has levelled); none before the first step.
    pub fn surface_tilt_deg(&self) -> Option<f64> {
        self.surface_tilt_deg
    }

    /// Drops that have fallen from the lip.
    pub fn drops(&self) -> u64 {
        self.drops
    }

    /// The drop hanging from the lip.
    pub fn pendant_g(&self) -> f64 {
        self.pendant_g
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

    /// Mass of the film on the lip, the hanging drop included.
    pub fn film_g(&self, geometry: &ContainerGeometry) -> f64 {
        self.pendant_g
            + self.film_thickness_mm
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

    /// Steady flow (g/s) of a running pour at this tilt and source mass, once the surface
    /// has levelled: the blended weir/film law at the lip head, where the lip head sits below
    /// the geometric head by what the levelling supply needs to carry the flow (zero below
    /// the stop head).
    pub fn steady_flow_g_per_s(
        &self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
        source_g: f64,
    ) -> f64 {
        let head = table.head_mm(tilt_deg, source_g / self.physics.density_g_per_ml);
        let stop = self.stop_head_mm();
        let q = |h: f64| {
            let (qi, qv) = self.flow_limits_mm3_per_s(geometry, tilt_deg, h - stop);
            if qi > 0.0 && qv > 0.0 {
                qi * qv / (qi + qv)
            } else {
                0.0
            }
        };
        let supply = self.supply_mm2_per_s(geometry, table, tilt_deg);
        // Bisection on the lip head: q(h) = supply (head - h), q increasing in h.
        let (mut lo, mut hi) = (stop.min(head), head);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if q(mid) > supply * (head - mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        q(lo) * self.physics.density_g_per_ml / 1000.0
    }

    /// Conductance (mm^2/s) of the levelling supply to the lip region: a quarter of the
    /// surface over the levelling time.
    pub fn supply_mm2_per_s(
        &self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
    ) -> f64 {
        let tau = levelling_s(&self.physics, geometry.lip_radius_mm(), tilt_deg);
        0.25 * table.area_mm2(tilt_deg) / tau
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

    /// Mean horizontal speed (mm/s) of the stream leaving the lip at an effective head.
    pub fn exit_speed_mm_per_s(
        &self,
        geometry: &ContainerGeometry,
        tilt_deg: f64,
        head_eff_mm: f64,
    ) -> f64 {
        if head_eff_mm <= 0.0 {
            return 0.0;
        }
        let (qi, qv) = self.flow_limits_mm3_per_s(geometry, tilt_deg, head_eff_mm);
        let q = if qi > 0.0 && qv > 0.0 { qi * qv / (qi + qv) } else { 0.0 };
        let w = Self::wetted_width_mm(geometry, tilt_deg, head_eff_mm);
        (q / (w * head_eff_mm).max(1e-6)).min(3000.0)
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

    /// Steps the free surface's tilt relative to the container: a damped oscillator at the
    /// sloshing mode, pulled towards `apparent_tilt_deg` (the tilt against gravity less the
    /// container's acceleration), damped relative to the container (implicit in the damping,
    /// so honey's heavy damping is stable at any step).
    fn step_surface(
        &mut self,
        geometry: &ContainerGeometry,
        fill_ml: f64,
        tilt_deg: f64,
        apparent_tilt_deg: f64,
        dt_s: f64,
    ) -> f64 {
        let last = self.last_tilt_deg.unwrap_or(tilt_deg);
        let container_rate = (tilt_deg - last) / dt_s;
        self.last_tilt_deg = Some(tilt_deg);
        let Some(theta) = self.surface_tilt_deg else {
            self.surface_tilt_deg = Some(apparent_tilt_deg);
            return apparent_tilt_deg;
        };
        let r = geometry.lip_radius_mm();
        let depth = fill_ml * 1000.0 / (std::f64::consts::PI * r * r);
        let omega = slosh_omega_rad_per_s(r, depth);
        // 2 zeta omega, zeta as in `slosh_zeta` (its constant parts cached).
        let (_, zeta0, nu_k2) = self.consts(geometry);
        let c = 2.0 * (zeta0 * omega + nu_k2);
        let v = self.surface_rate_deg_per_s;
        let v = (v + dt_s * (-omega * omega * (theta - apparent_tilt_deg) + c * container_rate))
            / (1.0 + c * dt_s);
        self.surface_rate_deg_per_s = v;
        // Signed: past upright the surface leans the other way (the head uses |tilt|).
        let theta = (theta + v * dt_s).clamp(-180.0, 180.0);
        self.surface_tilt_deg = Some(theta);
        theta
    }

    /// One physics step: takes what flows out of `source_g` into the film and returns it
    /// with what the film sheds, sorted into stream, drops and dribble. `apparent_tilt_deg`
    /// is the tilt of the container against the apparent gravity (gravity less its
    /// acceleration); `fall_s` the time from the lip to the vessel.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        geometry: &ContainerGeometry,
        table: &LipTable,
        tilt_deg: f64,
        apparent_tilt_deg: f64,
        fall_s: f64,
        source_g: &mut f64,
        dt_s: f64,
    ) -> LipOutflow {
        let rho_g_per_mm3 = self.physics.density_g_per_ml / 1000.0;
        let volume_ml = *source_g / self.physics.density_g_per_ml;
        let surface_tilt =
            self.step_surface(geometry, volume_ml, tilt_deg, apparent_tilt_deg, dt_s);
        let head_geo = table.head_mm(surface_tilt, volume_ml);
        let stop = self.stop_head_mm();
        // Levelling: the lip head relaxes to the geometric head with the levelling time and
        // is drawn down by the outflow from a quarter of the surface; linearised implicit
        // step (water's levelling time is far below the physics step).
        let area = table.area_mm2(surface_tilt);
        let lip_area = 0.25 * area;
        let tau = levelling_s(&self.physics, geometry.lip_radius_mm(), surface_tilt);
        let head_lip_old = self.lip_head_mm.unwrap_or(head_geo);
        // The outflow at the old lip head is the last step's (one flow evaluation a step).
        let (q_old, dq) = if self.flowing {
            let q = self.last_q_mm3_per_s;
            (q, 2.0 * q / (head_lip_old - stop).max(0.01))
        } else {
            (0.0, 0.0)
        };
        let head = (head_lip_old
            + dt_s * (head_geo / tau + (dq * head_lip_old - q_old) / lip_area))
            / (1.0 + dt_s / tau + dt_s * dq / lip_area);
        let head = head.min(head_geo.max(head_lip_old));
        self.lip_head_mm = Some(head);
        self.head_mm = Some(head);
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
            let (qi, qv) = self.flow_limits_mm3_per_s(geometry, surface_tilt, h_eff);
            q_mm3 = if qi > 0.0 && qv > 0.0 { qi * qv / (qi + qv) } else { 0.0 };
            // Never drain below the stop head within one step.
            let excess_g = (head_geo - stop).max(0.0) * area * rho_g_per_mm3;
            from_source_g = (q_mm3 * rho_g_per_mm3 * dt_s).min(excess_g).min(*source_g).max(0.0);
            *source_g -= from_source_g;
            // A wetted lip stays wet: the film spreads over the widest wetted width so far
            // and keeps its volume (it does not gather into the narrowing last trickle).
            let w = Self::wetted_width_mm(geometry, surface_tilt, h_eff).max(self.film_width_mm);
            self.film_thickness_mm *= self.film_width_mm / w;
            self.film_width_mm = w;
        }
        self.last_q_mm3_per_s = q_mm3;
        self.outflow_g_per_s = from_source_g / dt_s;
        let shed_g = self.step_film(geometry, from_source_g, dt_s);
        let exit_speed =
            if h_eff > 0.0 { q_mm3 / (self.film_width_mm * h_eff).max(1e-6) } else { 0.0 };
        let (stream_g, drop_g, dribble_g) = self.sort_low_flow(geometry, shed_g, fall_s, dt_s);
        LipOutflow {
            from_source_g,
            stream_g,
            exit_speed_mm_per_s: exit_speed.min(3000.0),
            drop_g,
            dribble_g,
        }
    }

    /// Splits what the film sheds in a step into (stream, drop, dribble).
    fn sort_low_flow(
        &mut self,
        geometry: &ContainerGeometry,
        shed_g: f64,
        fall_s: f64,
        dt_s: f64,
    ) -> (f64, f64, f64) {
        if shed_g <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let (low, _, _) = self.consts(geometry);
        let q = shed_g / dt_s;
        let dribble_g = shed_g * low.dribble_fraction(q);
        let rest_g = shed_g - dribble_g;
        if q >= low.jet_g_per_s || low.pinch_s > fall_s {
            // A stream (or a viscous thread that reaches the vessel unbroken) carries the
            // hanging drop with it.
            let stream_g = rest_g + self.pendant_g;
            self.pendant_g = 0.0;
            return (stream_g, 0.0, dribble_g);
        }
        self.pendant_g += rest_g;
        let mut drop_g = 0.0;
        if self.pendant_g >= low.drop_g + low.residual_g {
            drop_g = low.drop_g;
            self.pendant_g -= drop_g;
            self.drops += 1;
        }
        (0.0, drop_g, dribble_g)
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
/// Upper end of the far table.
const LIP_U_FAR: f64 = 200.0;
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
        if u >= LIP_U_FAR {
            return lip_integrals_direct(u);
        }
        // A deeply submerged lip (a viscous pour whose surface has not levelled stands far
        // above it): a second, coarser table, so such steps cost no more than others.
        static FAR: std::sync::OnceLock<Vec<(f64, f64)>> = std::sync::OnceLock::new();
        let far = FAR.get_or_init(|| {
            (0..=LIP_U_STEPS)
                .map(|i| {
                    lip_integrals_direct(
                        LIP_U_MAX + i as f64 * (LIP_U_FAR - LIP_U_MAX) / LIP_U_STEPS as f64,
                    )
                })
                .collect()
        });
        let x = (u - LIP_U_MAX) / (LIP_U_FAR - LIP_U_MAX) * LIP_U_STEPS as f64;
        let i = (x.floor() as usize).min(LIP_U_STEPS - 1);
        let f = x - i as f64;
        let (a, b) = (far[i], far[i + 1]);
        return (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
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

/// The lip integrals by quadrature over the wetted arc (what the tables hold).
pub fn lip_integrals_direct(u: f64) -> (f64, f64) {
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
