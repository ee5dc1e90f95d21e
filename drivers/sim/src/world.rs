//! The simulated world: arm, held container, stream, vessel and balance, stepped together
//! at a fixed physics step in virtual time.
//!
//! Frame: the arm's base frame, millimetres, z up; the balance pan (the vessel's floor) is
//! the plane z = 0 and the vessel stands centred at `VesselModel::center_xy_mm`. The held
//! container's base centre is at TCP + R * grasp_offset, its axis is R * z_tool; with roll
//! about the tool x axis a positive roll tips the container's top towards -y_tool, and the
//! pouring lip is the rim point that is then lowest. The built-in container profiles put
//! the TCP at that lip, so a gripper above the vessel pours into it at any tilt. Tilt is the
//! angle between the container axis and the vertical (pitch and yaw included); the stream
//! leaves from the lowest lip point whichever way the container leans.
//!
//! One step: the arm moves; agitation (RMS container acceleration) updates; the contents
//! shed mass over the lip; parcels launch and land; the pan load (contents + impact) steps
//! the balance. Mass is only ever moved between accounts (source, film, in flight, landed,
//! spilled), so conservation holds to rounding.

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::arm::ArmSim;
use super::balance::BalanceSim;
use super::geometry::LipTable;
use super::granular::GranularState;
use super::liquid::LiquidState;
use super::material::{MaterialPhysics, SourceContainer, G_MM_PER_S2};
use super::stream::{Release, Stream};
use super::{SimConfig, SimError};
use quama_station::pose::Pose;

/// Time over which agitation is averaged.
const AGITATION_WINDOW_S: f64 = 0.25;
/// Accelerations slower than this (a tilt ramp starting or stopping) are not agitation:
/// the acceleration is high-passed with this time constant (about 2 Hz) first.
const AGITATION_HIGH_PASS_S: f64 = 0.08;

/// Ground truth the real station could not report: where every gram is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimTruth {
    pub time_s: f64,
    /// Mass still in the held container (0 when none is held).
    pub source_g: f64,
    pub in_flight_g: f64,
    /// Film on the lip of the held container.
    pub film_g: f64,
    /// In the vessel, on the pan.
    pub landed_g: f64,
    /// Fell outside the vessel (or overflowed it).
    pub spilled_g: f64,
    /// Angle of the container axis from vertical.
    pub tilt_deg: f64,
    /// Rate at which the source is losing mass.
    pub flow_g_per_s: f64,
    /// Force on the pan, grams-force: contents plus stream impact.
    pub pan_load_g: f64,
    /// Everything that has left any held source since the world began.
    pub source_lost_g: f64,
    /// Liquid head above the lowest lip point (mm); none for granules or nothing held.
    pub head_mm: Option<f64>,
    /// Container RMS acceleration, g.
    pub agitation_g: f64,
    /// Tilt of a liquid's free surface relative to the container (lags it: sloshing).
    #[serde(default)]
    pub surface_tilt_deg: Option<f64>,
    /// Liquid that ran down the outside of the lip (part of `spilled_g`).
    #[serde(default)]
    pub dribbled_g: f64,
    /// Drops that have fallen from the held container's lip.
    #[serde(default)]
    pub drops: u64,
    /// The drop hanging from the lip (part of `film_g`).
    #[serde(default)]
    pub pendant_g: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
enum Contents {
    Liquid(LiquidState),
    Granular(GranularState),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Held {
    source: SourceContainer,
    contents: Contents,
    #[serde(skip)]
    table: Option<Arc<LipTable>>,
}

impl Held {
    fn table(&mut self) -> Arc<LipTable> {
        self.table.get_or_insert_with(|| self.source.geometry.lip_table()).clone()
    }

    fn mass_g(&self) -> f64 {
        match &self.contents {
            Contents::Liquid(_) => self.source.fill_g,
            Contents::Granular(g) => g.mass_g(),
        }
    }

    fn film_g(&self) -> f64 {
        match &self.contents {
            Contents::Liquid(l) => l.film_g(&self.source.geometry),
            Contents::Granular(_) => 0.0,
        }
    }
}

/// Everything in the simulation; serialisable as a whole.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct World {
    cfg: SimConfig,
    steps: u64,
    arm: ArmSim,
    balance: BalanceSim,
    held: Option<Held>,
    stream: Stream,
    rng: ChaCha8Rng,
    agitation_sq: f64,
    accel_slow_mm_per_s2: [f64; 4],
    pan_load_g: f64,
    flow_g_per_s: f64,
    source_lost_g: f64,
    /// Container centre positions at the last two steps (mm), for its acceleration.
    #[serde(default)]
    centre_mm: Option<[[f64; 3]; 2]>,
    #[serde(default)]
    dribbled_g: f64,
}

impl World {
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        cfg.validate()?;
        Ok(World {
            arm: ArmSim::new(cfg.arm, cfg.home_pose),
            balance: BalanceSim::new(cfg.balance, cfg.seed),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            cfg,
            steps: 0,
            held: None,
            stream: Stream::default(),
            agitation_sq: 0.0,
            accel_slow_mm_per_s2: [0.0; 4],
            pan_load_g: 0.0,
            flow_g_per_s: 0.0,
            source_lost_g: 0.0,
            centre_mm: None,
            dribbled_g: 0.0,
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.cfg.physics_dt_s
    }

    pub fn arm(&self) -> &ArmSim {
        &self.arm
    }

    pub fn arm_mut(&mut self) -> &mut ArmSim {
        &mut self.arm
    }

    pub fn balance(&self) -> &BalanceSim {
        &self.balance
    }

    pub fn balance_mut(&mut self) -> &mut BalanceSim {
        &mut self.balance
    }

    /// Puts a container in the gripper.
    pub fn hold(&mut self, source: SourceContainer) -> Result<(), SimError> {
        if self.held.is_some() {
            return Err(SimError::AlreadyHolding);
        }
        source.geometry.validate()?;
        source.material.validate()?;
        let capacity_g = source.geometry.capacity_ml() * source.material.density_g_per_ml();
        if !(source.fill_g.is_finite()
            && source.fill_g >= 0.0
            && source.fill_g <= capacity_g * 1.0001)
        {
            return Err(SimError::Config(format!(
                "fill {} g outside 0..{capacity_g:.1} g (the container's capacity)",
                source.fill_g
            )));
        }
        let contents = match source.material {
            MaterialPhysics::Liquid(l) => Contents::Liquid(LiquidState::new(l)),
            MaterialPhysics::Granular(g) => {
                Contents::Granular(GranularState::new(g, source.fill_g, &mut self.rng))
            }
        };
        let mut held = Held { source, contents, table: None };
        if let Contents::Granular(g) = &held.contents {
            held.source.fill_g = g.mass_g();
        }
        held.table();
        self.held = Some(held);
        self.centre_mm = None;
        Ok(())
    }

    /// Takes the container out of the gripper with what it still holds (its lip film
    /// included; the stream already in the air still lands).
    pub fn release(&mut self) -> Option<SourceContainer> {
        let held = self.held.take()?;
        let mut source = held.source.clone();
        let film = held.film_g();
        source.fill_g = held.mass_g() + film;
        // The film goes back with the container: it never left the source's books.
        self.source_lost_g -= film;
        Some(source)
    }

    /// Steps until virtual time reaches `t_s` (never backwards).
    pub fn advance_to(&mut self, t_s: f64) {
        let dt = self.cfg.physics_dt_s;
        let target = (t_s / dt + 1e-9).floor();
        if !target.is_finite() {
            return;
        }
        while (self.steps as f64) < target {
            self.step();
        }
    }

    /// One physics step.
    pub fn step(&mut self) {
        let dt = self.cfg.physics_dt_s;
        self.arm.step(dt);
        let t_end = (self.steps + 1) as f64 * dt;
        let pose = self.arm.pose();
        let rot = UnitQuaternion::from_euler_angles(
            pose.roll_deg.to_radians(),
            pose.pitch_deg.to_radians(),
            pose.yaw_deg.to_radians(),
        );
        self.update_agitation(&rot, dt);
        let agitation_g = self.agitation_sq.sqrt() / G_MM_PER_S2;
        let axis = rot * Vector3::z();
        let tilt_deg = axis.z.clamp(-1.0, 1.0).acos().to_degrees();
        self.flow_g_per_s = 0.0;
        if let Some(held) = self.held.as_mut() {
            let table = held.table();
            let release = lip_release(&pose, &rot, &axis, &held.source.geometry);
            match &mut held.contents {
                Contents::Liquid(liq) => {
                    // The surface levels against gravity less the acceleration of the
                    // liquid's centre (finite differences of its path).
                    let g = held.source.geometry.grasp_offset_mm;
                    let tcp = Vector3::new(pose.x_mm, pose.y_mm, pose.z_mm);
                    let c = tcp
                        + rot
                            * Vector3::new(
                                g[0],
                                g[1],
                                g[2] + 0.5 * held.source.geometry.height_mm(),
                            );
                    let c = [c.x, c.y, c.z];
                    let accel = match self.centre_mm {
                        Some([c1, c2]) => {
                            Vector3::from_fn(|i, _| (c[i] - 2.0 * c1[i] + c2[i]) / (dt * dt))
                        }
                        None => Vector3::zeros(),
                    };
                    self.centre_mm = Some([c, self.centre_mm.map_or(c, |h| h[0])]);
                    let up = Vector3::new(0.0, 0.0, G_MM_PER_S2) + accel;
                    let apparent_deg = if up.norm() > 1e-9 {
                        (axis.dot(&up) / up.norm()).clamp(-1.0, 1.0).acos().to_degrees()
                    } else {
                        tilt_deg
                    };
                    let fall_s = (2.0 * release.lip_mm[2].max(0.0) / G_MM_PER_S2).sqrt();
                    let out = liq.step(
                        &held.source.geometry,
                        &table,
                        tilt_deg,
                        apparent_deg,
                        fall_s,
                        &mut held.source.fill_g,
                        dt,
                    );
                    self.source_lost_g += out.from_source_g;
                    self.flow_g_per_s = out.from_source_g / dt;
                    let r = Release { exit_speed_mm_per_s: out.exit_speed_mm_per_s, ..release };
                    self.stream.launch(t_end, out.stream_g, r, &self.cfg.vessel);
                    let d = Release { exit_speed_mm_per_s: 0.0, ..release };
                    self.stream.launch(t_end, out.drop_g, d, &self.cfg.vessel);
                    self.stream.spill(out.dribble_g);
                    self.dribbled_g += out.dribble_g;
                }
                Contents::Granular(gran) => {
                    let stream = &mut self.stream;
                    let vessel = &self.cfg.vessel;
                    let mut lost = 0.0;
                    let exit = granular_exit_speed_mm_per_s(gran.physics());
                    let r = Release { exit_speed_mm_per_s: exit, ..release };
                    gran.step(
                        &held.source.geometry,
                        &table,
                        tilt_deg,
                        agitation_g,
                        dt,
                        &mut self.rng,
                        &mut |m| {
                            lost += m;
                            stream.launch(t_end, m, r, vessel);
                        },
                    );
                    held.source.fill_g = gran.mass_g();
                    self.source_lost_g += lost;
                    self.flow_g_per_s = lost / dt;
                }
            }
        }
        let landing = self.stream.land_until(t_end, dt, &self.cfg.vessel);
        self.pan_load_g = self.stream.landed_g() + landing.impact_g;
        self.balance.step(dt, self.pan_load_g);
        self.steps += 1;
    }

    /// Exponential average of the squared, high-passed acceleration of the container's
    /// centre: the linear acceleration plus the angular one times the lever from the TCP
    /// (a tangential component, taken apart from the linear ones).
    fn update_agitation(&mut self, rot: &UnitQuaternion<f64>, dt: f64) {
        let a = self.arm.acceleration();
        let lever_mm = self.held.as_ref().map_or(0.0, |h| {
            let g = h.source.geometry.grasp_offset_mm;
            let centre = rot * Vector3::new(g[0], g[1], g[2] + 0.5 * h.source.geometry.height_mm());
            centre.norm()
        });
        let ang = Vector3::new(a[3], a[4], a[5]).norm().to_radians() * lever_mm;
        let total = [a[0], a[1], a[2], ang];
        let k_hp = 1.0 - (-dt / AGITATION_HIGH_PASS_S).exp();
        let mut sq = 0.0;
        for (slow, now) in self.accel_slow_mm_per_s2.iter_mut().zip(total) {
            *slow += (now - *slow) * k_hp;
            sq += (now - *slow).powi(2);
        }
        let k = 1.0 - (-dt / AGITATION_WINDOW_S).exp();
        self.agitation_sq += (sq - self.agitation_sq) * k;
    }

    pub fn truth(&self) -> SimTruth {
        let pose = self.arm.pose();
        let rot = UnitQuaternion::from_euler_angles(
            pose.roll_deg.to_radians(),
            pose.pitch_deg.to_radians(),
            pose.yaw_deg.to_radians(),
        );
        let tilt_deg = (rot * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees();
        let (source_g, film_g, head_mm, surface_tilt_deg, drops, pendant_g) =
            self.held.as_ref().map_or((0.0, 0.0, None, None, 0, 0.0), |h| {
                let (head, surface, drops, pendant) = match &h.contents {
                    Contents::Liquid(l) => {
                        (l.head_mm(), l.surface_tilt_deg(), l.drops(), l.pendant_g())
                    }
                    Contents::Granular(_) => (None, None, 0, 0.0),
                };
                (h.mass_g(), h.film_g(), head, surface, drops, pendant)
            });
        SimTruth {
            time_s: self.time_s(),
            source_g,
            in_flight_g: self.stream.in_flight_g(),
            film_g,
            landed_g: self.stream.landed_g(),
            spilled_g: self.stream.spilled_g(),
            tilt_deg,
            flow_g_per_s: self.flow_g_per_s,
            pan_load_g: self.pan_load_g,
            source_lost_g: self.source_lost_g,
            head_mm,
            agitation_g: self.agitation_sq.sqrt() / G_MM_PER_S2,
            surface_tilt_deg,
            dribbled_g: self.dribbled_g,
            drops,
            pendant_g,
        }
    }

    /// Whether the held granules are clogged in the opening.
    pub fn is_jammed(&self) -> bool {
        matches!(self.held.as_ref().map(|h| &h.contents), Some(Contents::Granular(g)) if g.is_jammed())
    }
}

/// Speed at which grains leave the lip: of order sqrt(g d) (LOW_FLOW_PHYSICS.md, 0.2 to
/// 0.5 m/s for beans and peanuts).
pub fn granular_exit_speed_mm_per_s(physics: &super::GranularPhysics) -> f64 {
    (G_MM_PER_S2 * physics.particle_size_mm).sqrt()
}

/// The pour pose for a source on a station: the upright gripper pose from which, once the
/// container is tilted to where its fill starts to pour, the stream lands on the vessel's
/// centre. From the geometry and that tilt come the lip's position and the direction of
/// throw; from the material the exit speed (grains at sqrt(g d); a liquid between its drops,
/// which fall straight down, and its stream three degrees past onset); from the lip's height
/// the fall time. The home pose's height and yaw are kept.
pub fn pour_pose(cfg: &SimConfig, source: &SourceContainer) -> Pose {
    let home = cfg.home_pose;
    let geometry = &source.geometry;
    let table = geometry.lip_table();
    let fill_ml = source.fill_g / source.material.density_g_per_ml().max(1e-9);
    let (onset_deg, speed) = match source.material {
        MaterialPhysics::Granular(g) => {
            // The pile starts to move once its surface passes the static angle.
            let rel = table.onset_tilt_deg(fill_ml);
            ((rel + g.static_repose_deg).min(150.0), granular_exit_speed_mm_per_s(&g))
        }
        MaterialPhysics::Liquid(l) => {
            let onset = table.onset_tilt_deg(fill_ml);
            let state = LiquidState::new(l);
            let tilt = (onset + 3.0).min(150.0);
            let head = table.head_mm(tilt, fill_ml) - state.stop_head_mm();
            (tilt, 0.5 * state.exit_speed_mm_per_s(geometry, tilt, head))
        }
    };
    let pose = home.with_roll_deg(onset_deg);
    let rot = UnitQuaternion::from_euler_angles(
        pose.roll_deg.to_radians(),
        pose.pitch_deg.to_radians(),
        pose.yaw_deg.to_radians(),
    );
    let axis = rot * Vector3::z();
    let release = lip_release(&pose, &rot, &axis, geometry);
    let fall_s = (2.0 * release.lip_mm[2].max(0.0) / G_MM_PER_S2).sqrt();
    let throw = speed * fall_s;
    let land = [
        release.lip_mm[0] + release.direction_xy[0] * throw,
        release.lip_mm[1] + release.direction_xy[1] * throw,
    ];
    let c = cfg.vessel.center_xy_mm;
    Pose { x_mm: home.x_mm + c[0] - land[0], y_mm: home.y_mm + c[1] - land[1], ..home }
}

/// The lowest lip point in the world and the horizontal direction the stream is thrown.
fn lip_release(
    pose: &Pose,
    rot: &UnitQuaternion<f64>,
    axis: &Vector3<f64>,
    geometry: &super::ContainerGeometry,
) -> Release {
    let g = geometry.grasp_offset_mm;
    let tcp = Vector3::new(pose.x_mm, pose.y_mm, pose.z_mm);
    let base = tcp + rot * Vector3::new(g[0], g[1], g[2]);
    // Down, made perpendicular to the axis: towards the lowest rim point.
    let down = -Vector3::z() + *axis * axis.z;
    let radial = if down.norm() > 1e-9 { down.normalize() } else { rot * -Vector3::y() };
    let lip = base + *axis * geometry.pour_point_height_mm() + radial * geometry.lip_radius_mm();
    // What leaves moves out of the mouth, along the axis: thrown the way the axis leans
    // (the lowest rim point's own direction turns back once the container is past 90 deg).
    let horiz = Vector3::new(axis.x, axis.y, 0.0);
    let dir = if horiz.norm() > 1e-9 { horiz.normalize() } else { Vector3::zeros() };
    Release {
        lip_mm: [lip.x, lip.y, lip.z],
        direction_xy: [dir.x, dir.y],
        exit_speed_mm_per_s: 0.0,
    }
}
