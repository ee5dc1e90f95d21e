//! Mass between the lip and the pan: the falling stream, where it lands, and how hard.
//!
//! Whatever leaves the lip becomes a parcel (one per physics step for a liquid, one per
//! particle for granules) with a landing time from ballistic fall (exit speed horizontal,
//! then gravity) to the vessel floor, a landing point, and an impact speed. Parcels that
//! land inside the vessel opening add to its contents and, during the step in which they
//! land, push on the pan with their momentum (force = mass flow x impact speed): that is
//! why a balance under a falling stream reads ahead of the mass that has landed. Parcels
//! landing outside the opening, or beyond the vessel's capacity, are spilled.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::material::G_MM_PER_S2;

/// A parcel of mass in free fall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Parcel {
    pub land_s: f64,
    pub mass_g: f64,
    pub impact_speed_mm_per_s: f64,
    /// Lands inside the vessel opening.
    pub inside: bool,
}

/// Where a parcel leaves the lip, and how fast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    pub lip_mm: [f64; 3],
    /// Unit horizontal direction the stream is thrown towards.
    pub direction_xy: [f64; 2],
    pub exit_speed_mm_per_s: f64,
}

/// The receiving vessel and what fell into or beside it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stream {
    parcels: VecDeque<Parcel>,
    in_flight_g: f64,
    landed_g: f64,
    spilled_g: f64,
}

/// What landed during one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Landing {
    pub landed_g: f64,
    /// Impact force during the step, grams-force.
    pub impact_g: f64,
}

impl Default for Stream {
    fn default() -> Self {
        Stream { parcels: VecDeque::new(), in_flight_g: 0.0, landed_g: 0.0, spilled_g: 0.0 }
    }
}

impl Stream {
    pub fn in_flight_g(&self) -> f64 {
        self.in_flight_g
    }

    pub fn landed_g(&self) -> f64 {
        self.landed_g
    }

    pub fn spilled_g(&self) -> f64 {
        self.spilled_g
    }

    pub fn parcels(&self) -> usize {
        self.parcels.len()
    }

    /// Launches a parcel at time `t_s` towards a vessel whose floor is z = 0.
    pub fn launch(&mut self, t_s: f64, mass_g: f64, release: Release, vessel: &super::VesselModel) {
        if mass_g <= 0.0 {
            return;
        }
        let drop_mm = release.lip_mm[2].max(0.0);
        let fall_s = (2.0 * drop_mm / G_MM_PER_S2).sqrt();
        let impact = (2.0 * G_MM_PER_S2 * drop_mm + release.exit_speed_mm_per_s.powi(2)).sqrt();
        let throw = release.exit_speed_mm_per_s * fall_s;
        let x = release.lip_mm[0] + release.direction_xy[0] * throw;
        let y = release.lip_mm[1] + release.direction_xy[1] * throw;
        let (dx, dy) = (x - vessel.center_xy_mm[0], y - vessel.center_xy_mm[1]);
        let inside = dx * dx + dy * dy <= vessel.opening_radius_mm.powi(2);
        let parcel = Parcel { land_s: t_s + fall_s, mass_g, impact_speed_mm_per_s: impact, inside };
        // Keep landing order: parcels arrive nearly sorted, so search from the back.
        let mut i = self.parcels.len();
        while i > 0 && self.parcels[i - 1].land_s > parcel.land_s {
            i -= 1;
        }
        self.parcels.insert(i, parcel);
        self.in_flight_g += mass_g;
    }

    /// Mass lost beside the vessel without falling through the air (liquid running down
    /// the outside of the source container).
    pub fn spill(&mut self, mass_g: f64) {
        if mass_g > 0.0 {
            self.spilled_g += mass_g;
        }
    }

    /// Lands every parcel due by `t_s`; returns what reached the pan and its impact force
    /// averaged over the step `dt_s`.
    pub fn land_until(&mut self, t_s: f64, dt_s: f64, vessel: &super::VesselModel) -> Landing {
        let mut out = Landing::default();
        while let Some(p) = self.parcels.front().copied() {
            if p.land_s > t_s + 1e-12 {
                break;
            }
            self.parcels.pop_front();
            self.in_flight_g -= p.mass_g;
            let room = (vessel.capacity_g - self.landed_g).max(0.0);
            let kept = if p.inside { p.mass_g.min(room) } else { 0.0 };
            self.landed_g += kept;
            self.spilled_g += p.mass_g - kept;
            out.landed_g += kept;
            out.impact_g += kept * p.impact_speed_mm_per_s / (G_MM_PER_S2 * dt_s);
        }
        if self.parcels.is_empty() {
            self.in_flight_g = 0.0;
        }
        out
    }
}
