//! Source-container geometry: an axisymmetric wall profile r(z) from base to lip, and the
//! exact volume held under a tilted plane.
//!
//! [`ContainerGeometry`] is the serialisable description (profile, lip, spout, neck, grasp
//! offset). [`LipTable`] is derived from it once: for tilts from 0 to 180 degrees it holds
//! the volume below the plane through the lowest lip point ([`LipTable::cap_ml`]) and that
//! plane's wetted area (dV/ds). At run time the liquid model inverts it: the head above the
//! lip is the excess volume over the cap divided by the surface area, and the flow-onset tilt
//! of a fill is where the cap falls to the fill. Tables are cached per geometry because the
//! integral is the expensive part and every station of an evaluation holds the same cups.
//!
//! Container frame: z along the container axis from the base (z = 0) to the lip (z = H);
//! the pouring lip, the lowest rim point once tilted, is at +x in this module's integrals.
//! A tilt `theta` means the world's up direction is u = (-sin theta, 0, cos theta) here.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

use serde::{Deserialize, Serialize};

use super::SimError;

/// One point of the inner wall profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallPoint {
    /// Height above the inner base along the axis.
    pub height_mm: f64,
    /// Inner radius at that height.
    pub radius_mm: f64,
}

/// A pouring spout at the lip: it channels the stream into a notch of this width, cut
/// `depth_mm` below the rim, so that it is the container's lowest pouring point and the
/// pour starts there (it faces the pouring direction, as a jug is held).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spout {
    pub width_mm: f64,
    #[serde(default)]
    pub depth_mm: f64,
}

/// An axisymmetric source container as the gripper holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContainerGeometry {
    /// Inner wall profile from the base (first point, height 0) to the lip (last point),
    /// heights strictly increasing, linear between points.
    pub wall: Vec<WallPoint>,
    /// Thickness (and so roundness) of the lip: the length over which a film wets it.
    pub lip_thickness_mm: f64,
    /// Radius of the rounded lip edge: the rounder, the more a slow stream follows the
    /// outside wall instead of separating (the teapot effect).
    #[serde(default = "default_lip_roundness_mm")]
    pub lip_roundness_mm: f64,
    pub spout: Option<Spout>,
    /// Narrowest clear passage on the way out (a bottle's neck; the lip for a cup). Granules
    /// discharge and jam through this.
    pub opening_diameter_mm: f64,
    /// From the tool centre point to the centre of the container's inner base, in the tool
    /// frame (mm). The built-in profiles put the TCP at the pouring lip, as pouring rigs do,
    /// so that tilting pivots about the lip.
    pub grasp_offset_mm: [f64; 3],
}

fn default_lip_roundness_mm() -> f64 {
    1.0
}

impl ContainerGeometry {
    /// Container A of the paper's protocol: a ~70 mm plastic cup, 90 mm deep, slightly
    /// tapered (64 mm at the base), thin rounded lip, no spout. About 317 ml.
    pub fn cup_70mm() -> Self {
        Self::tapered(32.0, 35.0, 90.0, 1.5, None)
    }

    /// A straight cylinder of inner radius `radius_mm` and depth `height_mm`.
    pub fn cylinder(radius_mm: f64, height_mm: f64) -> Self {
        Self::tapered(radius_mm, radius_mm, height_mm, 1.5, None)
    }

    /// A jug with a 12 mm spout: 90 mm wide, 120 mm deep.
    pub fn spouted_jug() -> Self {
        Self::tapered(42.0, 45.0, 120.0, 2.0, Some(Spout { width_mm: 12.0, depth_mm: 4.0 }))
    }

    /// A bottle: 60 mm body, shoulder, and a neck of `neck_diameter_mm`.
    pub fn bottle(neck_diameter_mm: f64) -> Self {
        let rn = neck_diameter_mm / 2.0;
        let wall = vec![
            WallPoint { height_mm: 0.0, radius_mm: 30.0 },
            WallPoint { height_mm: 110.0, radius_mm: 30.0 },
            WallPoint { height_mm: 140.0, radius_mm: rn },
            WallPoint { height_mm: 170.0, radius_mm: rn },
        ];
        ContainerGeometry {
            wall,
            lip_thickness_mm: 2.0,
            lip_roundness_mm: 1.0,
            spout: None,
            opening_diameter_mm: neck_diameter_mm,
            grasp_offset_mm: [0.0, rn, -170.0],
        }
    }

    fn tapered(
        base_radius_mm: f64,
        lip_radius_mm: f64,
        height_mm: f64,
        lip_thickness_mm: f64,
        spout: Option<Spout>,
    ) -> Self {
        ContainerGeometry {
            wall: vec![
                WallPoint { height_mm: 0.0, radius_mm: base_radius_mm },
                WallPoint { height_mm, radius_mm: lip_radius_mm },
            ],
            lip_thickness_mm,
            lip_roundness_mm: lip_thickness_mm / 2.0,
            spout,
            opening_diameter_mm: 2.0 * lip_radius_mm,
            grasp_offset_mm: [0.0, lip_radius_mm, -height_mm],
        }
    }

    /// Checks the profile: at least two points, starts at 0, heights increasing, radii
    /// positive, neck no wider than the lip, finite numbers.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |why: String| Err(SimError::Geometry(why));
        if self.wall.len() < 2 {
            return bad(format!("wall profile needs at least 2 points, got {}", self.wall.len()));
        }
        if self.wall[0].height_mm != 0.0 {
            return bad(format!(
                "wall profile must start at height 0, starts at {}",
                self.wall[0].height_mm
            ));
        }
        for (i, p) in self.wall.iter().enumerate() {
            if !(p.radius_mm.is_finite() && p.radius_mm > 0.0 && p.height_mm.is_finite()) {
                return bad(format!(
                    "wall point {i}: radius {} mm, height {} mm",
                    p.radius_mm, p.height_mm
                ));
            }
            if i > 0 && p.height_mm <= self.wall[i - 1].height_mm {
                return bad(format!(
                    "wall point {i}: heights must increase ({} after {})",
                    p.height_mm,
                    self.wall[i - 1].height_mm
                ));
            }
        }
        if !(self.lip_thickness_mm.is_finite() && self.lip_thickness_mm >= 0.0) {
            return bad(format!("lip thickness {} mm", self.lip_thickness_mm));
        }
        let lip_d = 2.0 * self.lip_radius_mm();
        if !(self.opening_diameter_mm > 0.0 && self.opening_diameter_mm <= lip_d + 1e-9) {
            return bad(format!(
                "opening diameter {} mm must be in (0, lip diameter {lip_d} mm]",
                self.opening_diameter_mm
            ));
        }
        if let Some(s) = self.spout {
            if !(s.width_mm > 0.0 && s.width_mm <= lip_d) {
                return bad(format!("spout width {} mm must be in (0, {lip_d}] mm", s.width_mm));
            }
            if !(s.depth_mm >= 0.0 && s.depth_mm < 0.5 * self.height_mm()) {
                return bad(format!(
                    "spout depth {} mm must be in [0, half the height {} mm)",
                    s.depth_mm,
                    self.height_mm()
                ));
            }
        }
        if !(self.lip_roundness_mm.is_finite() && self.lip_roundness_mm >= 0.0) {
            return bad(format!("lip roundness {} mm", self.lip_roundness_mm));
        }
        if self.grasp_offset_mm.iter().any(|v| !v.is_finite()) {
            return bad("grasp offset is not finite".into());
        }
        Ok(())
    }

    pub fn height_mm(&self) -> f64 {
        self.wall.last().map_or(0.0, |p| p.height_mm)
    }

    pub fn lip_radius_mm(&self) -> f64 {
        self.wall.last().map_or(0.0, |p| p.radius_mm)
    }

    /// Inner radius at height `z_mm` (linear between profile points, clamped at the ends).
    pub fn radius_at_mm(&self, z_mm: f64) -> f64 {
        let w = &self.wall;
        if z_mm <= w[0].height_mm {
            return w[0].radius_mm;
        }
        for pair in w.windows(2) {
            if z_mm <= pair[1].height_mm {
                let f = (z_mm - pair[0].height_mm) / (pair[1].height_mm - pair[0].height_mm);
                return pair[0].radius_mm + f * (pair[1].radius_mm - pair[0].radius_mm);
            }
        }
        self.lip_radius_mm()
    }

    /// Brim-full volume (frusta between profile points), millilitres.
    pub fn capacity_ml(&self) -> f64 {
        let mm3: f64 = self
            .wall
            .windows(2)
            .map(|p| {
                let (r1, r2) = (p[0].radius_mm, p[1].radius_mm);
                PI * (p[1].height_mm - p[0].height_mm) * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0
            })
            .sum();
        mm3 / 1000.0
    }

    /// Height of the pouring point above the inner base along the axis: the rim, or the
    /// bottom of the spout's notch.
    pub fn pour_point_height_mm(&self) -> f64 {
        self.height_mm() - self.spout.map_or(0.0, |s| s.depth_mm)
    }

    /// Height of the lowest pouring point (the spout where there is one) along world up,
    /// for a tilt, in container coordinates.
    pub fn lip_level_mm(&self, tilt_deg: f64) -> f64 {
        let t = tilt_deg.to_radians();
        -self.lip_radius_mm() * t.sin() + self.pour_point_height_mm() * t.cos()
    }

    /// Exact volume (ml) inside the container below the plane {p : p.u <= s}, for a tilt, and
    /// the plane's wetted area dV/ds (mm^2). The integral over z of circular-segment areas is
    /// taken with a fine midpoint rule (error far below a millilitre).
    pub fn volume_under_plane(&self, tilt_deg: f64, level_mm: f64) -> (f64, f64) {
        let t = tilt_deg.to_radians();
        let (sin_t, cos_t) = (t.sin(), t.cos());
        let h = self.height_mm();
        if sin_t.abs() < 1e-9 {
            // Upright (or upside down): horizontal slices.
            let top = if cos_t > 0.0 { (level_mm / cos_t).clamp(0.0, h) } else { h };
            let vol = self.volume_below_height_ml(top);
            let area = if top > 0.0 && top < h { PI * self.radius_at_mm(top).powi(2) } else { 0.0 };
            return (vol, area);
        }
        const SLICES: usize = 600;
        let dz = h / SLICES as f64;
        let (mut vol, mut area) = (0.0, 0.0);
        for i in 0..SLICES {
            let z = (i as f64 + 0.5) * dz;
            let r = self.radius_at_mm(z);
            let a = (z * cos_t - level_mm) / sin_t;
            if a >= r {
                continue;
            }
            if a <= -r {
                vol += PI * r * r * dz;
                continue;
            }
            let root = (r * r - a * a).sqrt();
            vol += (r * r * (a / r).acos() - a * root) * dz;
            area += 2.0 * root * dz / sin_t.abs();
        }
        (vol / 1000.0, area)
    }

    fn volume_below_height_ml(&self, z_mm: f64) -> f64 {
        let mut mm3 = 0.0;
        for p in self.wall.windows(2) {
            if z_mm <= p[0].height_mm {
                break;
            }
            let z2 = z_mm.min(p[1].height_mm);
            let (r1, r2) = (p[0].radius_mm, self.radius_at_mm(z2));
            mm3 += PI * (z2 - p[0].height_mm) * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0;
        }
        mm3 / 1000.0
    }

    /// The lip table, built once per distinct geometry and shared.
    pub fn lip_table(&self) -> Arc<LipTable> {
        static CACHE: OnceLock<Mutex<HashMap<String, Arc<LipTable>>>> = OnceLock::new();
        let key = serde_json::to_string(self).unwrap_or_default();
        let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
        if let Some(t) = cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return t;
        }
        let table = Arc::new(LipTable::build(self));
        if let Ok(mut c) = cache.lock() {
            if c.len() > 256 {
                c.clear();
            }
            c.insert(key, table.clone());
        }
        table
    }
}

/// Volume held below the lip and the surface area at lip level, tabulated over tilt.
#[derive(Debug, Clone)]
pub struct LipTable {
    step_deg: f64,
    cap_ml: Vec<f64>,
    area_mm2: Vec<f64>,
}

impl LipTable {
    /// Table step in degrees of tilt.
    pub const STEP_DEG: f64 = 0.25;

    fn build(g: &ContainerGeometry) -> Self {
        let n = (180.0 / Self::STEP_DEG).round() as usize + 1;
        let mut cap_ml = Vec::with_capacity(n);
        let mut area_mm2 = Vec::with_capacity(n);
        for i in 0..n {
            let tilt = i as f64 * Self::STEP_DEG;
            let (v, a) = g.volume_under_plane(tilt, g.lip_level_mm(tilt));
            cap_ml.push(v);
            area_mm2.push(a);
        }
        // Upright the lip plane is the brim: its area is the lip disc.
        area_mm2[0] = PI * g.lip_radius_mm().powi(2);
        LipTable { step_deg: Self::STEP_DEG, cap_ml, area_mm2 }
    }

    fn interp(&self, v: &[f64], tilt_deg: f64) -> f64 {
        let x = (tilt_deg.abs().min(180.0)) / self.step_deg;
        let i = (x.floor() as usize).min(v.len() - 2);
        let f = x - i as f64;
        v[i] + f * (v[i + 1] - v[i])
    }

    /// Volume (ml) the container holds below its lowest lip point at this tilt.
    pub fn cap_ml(&self, tilt_deg: f64) -> f64 {
        self.interp(&self.cap_ml, tilt_deg)
    }

    /// Free-surface area (mm^2) of a fill standing at lip level at this tilt.
    pub fn area_mm2(&self, tilt_deg: f64) -> f64 {
        self.interp(&self.area_mm2, tilt_deg).max(1.0)
    }

    /// Head (mm) of a volume above the lowest lip point: negative while it is below.
    pub fn head_mm(&self, tilt_deg: f64, volume_ml: f64) -> f64 {
        (volume_ml - self.cap_ml(tilt_deg)) * 1000.0 / self.area_mm2(tilt_deg)
    }

    /// The smallest tilt (deg) at which a fill of `volume_ml` reaches the lip: the table
    /// inverted (a scan to the first crossing, then linear interpolation).
    pub fn onset_tilt_deg(&self, volume_ml: f64) -> f64 {
        for i in 1..self.cap_ml.len() {
            let (a, b) = (self.cap_ml[i - 1], self.cap_ml[i]);
            if b <= volume_ml {
                let f = if a > b { ((a - volume_ml) / (a - b)).clamp(0.0, 1.0) } else { 0.0 };
                return (i as f64 - 1.0 + f) * self.step_deg;
            }
        }
        180.0
    }
}
