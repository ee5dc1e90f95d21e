//! Demonstration records: the frames a learned skill policy and a quantity prediction model
//! train on, laid out as LeRobot's dataset features so they can be written in its format
//! (see [`crate::dataset`]).
//!
//! One [`Frame`] per control tick: `observation.state` is the end-effector pose (6) and the
//! poured quantity, `observation.environment_state` the quantity and the target, `action`
//! the 6D pose target commanded after the observation. Plain numbers only: this crate knows
//! nothing of robots, so the engine fills the arrays.

use serde::{Deserialize, Serialize};

/// One tick of a demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Seconds from the start of the episode, as measured by the run loop. LeRobot's own
    /// `timestamp` column is `frame_index / fps`; this measured time is kept beside it
    /// (`quama.time_s`) so tick jitter stays visible.
    pub timestamp_s: f32,
    /// x, y, z (mm), roll, pitch, yaw (deg), then the poured quantity (g).
    pub state: [f32; 7],
    /// Poured quantity (g) and target (g).
    pub environment_state: [f32; 2],
    /// Commanded x, y, z (mm), roll, pitch, yaw (deg).
    pub action: [f32; 6],
    /// The tilt at which the flow should start (deg): where the level surface of what is
    /// left in the container (the fill less the poured quantity) reaches the lip, plus a
    /// granule's angle of repose. The engine knows it from the container's shape and the
    /// declared fill, and so does the demonstrator, so the policy is given it too: without
    /// it no observation says where the flow will begin. Non-observation column
    /// `quama.onset_tilt_deg`; 0 in records made before it was kept.
    #[serde(default)]
    pub onset_tilt_deg: f32,
}

/// One demonstrated pour with what it was a pour of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// A task string such as "pour 20 g water from A".
    pub task: String,
    pub material: String,
    pub container: String,
    pub target_g: f64,
    pub final_g: f64,
    /// Control rate, frames per second.
    pub fps: f64,
    /// Seed of the simulated run that produced the episode, so a demonstration can be
    /// replayed and a dataset's episodes traced back to their runs. 0 in records made
    /// before seeds were kept.
    #[serde(default)]
    pub seed: u64,
    pub frames: Vec<Frame>,
}

impl Episode {
    /// The upright pose where the pour began, the origin of the episode's pour frame (see
    /// [`to_pour_frame`]): the position the first frame commands (the pour pose, which the
    /// approach moves to and every pour tick keeps) with the first frame's angles (upright).
    /// The engine's origin is the same pose (its pour context's start pose). The first
    /// frame's own position is not it: a recorded episode begins with the approach tick,
    /// read before the arm reached the pour pose.
    pub fn pour_origin(&self) -> [f32; 6] {
        let mut origin = [0.0; 6];
        if let Some(first) = self.frames.first() {
            origin[..3].copy_from_slice(&first.action[..3]);
            origin[3..].copy_from_slice(&first.state[3..6]);
        }
        origin
    }

    /// Holds every pose and command at the pour origin's height: a demonstration shaken
    /// along z, seen as the tilt alone, for a policy whose controller adds the shake back
    /// (the engine's `granule_shake.json`). A periodic shake sampled tick by tick is what a
    /// per-tick policy draw does not reproduce.
    pub fn hold_z_at_origin(&mut self) {
        let z_mm = self.pour_origin()[2];
        for frame in &mut self.frames {
            frame.state[2] = z_mm;
            frame.action[2] = z_mm;
        }
    }

    /// The quantity of each frame, grams.
    pub fn quantities_g(&self) -> impl Iterator<Item = f32> + '_ {
        self.frames.iter().map(|f| f.state[6])
    }
}

/// A pose in the pour frame: position (mm) and angles (deg, wrapped to [-180, 180))
/// relative to `origin`, the pose where the pour began. The networks see and propose poses
/// in this frame, so what they learned at one station's pour pose (the vessel's place, the
/// height the simulator's throw chose) holds at another's.
pub fn to_pour_frame(pose: &[f32; 6], origin: &[f32; 6]) -> [f32; 6] {
    std::array::from_fn(|d| {
        let delta = pose[d] - origin[d];
        if d >= 3 {
            wrap_deg(delta)
        } else {
            delta
        }
    })
}

/// The inverse of [`to_pour_frame`]: a pour-frame pose back at the station.
pub fn from_pour_frame(relative: &[f32; 6], origin: &[f32; 6]) -> [f32; 6] {
    std::array::from_fn(|d| {
        let absolute = relative[d] + origin[d];
        if d >= 3 {
            wrap_deg(absolute)
        } else {
            absolute
        }
    })
}

/// Wraps an angle difference into [-180, 180) degrees, so a yaw near +-180 does not read as
/// a 360-degree turn. Angles already in range are returned unchanged (bit for bit).
pub(crate) fn wrap_deg(a: f32) -> f32 {
    if (-180.0..180.0).contains(&a) {
        a
    } else {
        (a + 180.0).rem_euclid(360.0) - 180.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pour_frame_is_relative_to_the_origin_and_round_trips() {
        let origin = [400.0, 12.5, 140.0, 0.0, 0.0, 170.0];
        let pose = [401.0, 12.5, 139.0, 35.0, -2.0, -175.0];
        let rel = to_pour_frame(&pose, &origin);
        assert_eq!(rel[..5], [1.0, 0.0, -1.0, 35.0, -2.0]);
        assert!((rel[5] - 15.0).abs() < 1e-4, "yaw wraps: {}", rel[5]);
        let back = from_pour_frame(&rel, &origin);
        assert!(back.iter().zip(&pose).all(|(a, b)| (a - b).abs() < 1e-4), "{back:?}");
    }

    #[test]
    fn the_pour_origin_is_the_commanded_pour_position_upright() {
        let frame = |state: [f32; 7], action: [f32; 6]| Frame {
            timestamp_s: 0.0,
            state,
            environment_state: [state[6], 20.0],
            action,
            onset_tilt_deg: 40.0,
        };
        let episode = Episode {
            task: "pour 20 g water from A".into(),
            material: "water".into(),
            container: "A".into(),
            target_g: 20.0,
            final_g: 20.0,
            fps: 10.0,
            seed: 1,
            frames: vec![
                // The approach tick: read at the slot, commanding the pour pose.
                frame([400.0, 0.0, 140.0, 0.0, 0.0, 0.0, 0.0], [400.0, 4.2, 140.0, 0.0, 0.0, 0.0]),
                frame([400.0, 4.2, 140.0, 0.0, 0.0, 0.0, 0.0], [400.0, 4.2, 140.0, 1.5, 0.0, 0.0]),
            ],
        };
        assert_eq!(episode.pour_origin(), [400.0, 4.2, 140.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn holding_z_at_the_origin_keeps_the_tilt_and_drops_the_shake() {
        let frame = |z_mm: f32, roll_deg: f32| Frame {
            timestamp_s: 0.0,
            state: [400.0, 0.0, z_mm, roll_deg, 0.0, 0.0, 1.0],
            environment_state: [1.0, 20.0],
            action: [400.0, 0.0, z_mm + 1.0, roll_deg + 0.5, 0.0, 0.0],
            onset_tilt_deg: 40.0,
        };
        let mut episode = Episode {
            task: "pour 20 g coix from A".into(),
            material: "coix".into(),
            container: "A".into(),
            target_g: 20.0,
            final_g: 20.0,
            fps: 10.0,
            seed: 1,
            frames: vec![frame(139.0, 0.0), frame(146.0, 40.0), frame(134.0, 41.0)],
        };
        let origin_z_mm = episode.pour_origin()[2];
        let before = episode.clone();
        episode.hold_z_at_origin();
        for (held, was) in episode.frames.iter().zip(&before.frames) {
            assert_eq!((held.state[2], held.action[2]), (origin_z_mm, origin_z_mm));
            assert_eq!((held.state[3], held.action[3]), (was.state[3], was.action[3]));
            assert_eq!(held.state[6], was.state[6]);
        }
        assert_eq!(episode.pour_origin(), before.pour_origin());
    }

    #[test]
    fn angle_differences_wrap() {
        assert_eq!(wrap_deg(350.0), -10.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(12.5), 12.5);
    }

    #[test]
    fn episodes_recorded_before_seeds_read_with_seed_zero() {
        let json = r#"{"task": "pour 20 g water from A", "material": "water", "container": "A",
            "target_g": 20.0, "final_g": 20.4, "fps": 10.0,
            "frames": [{"timestamp_s": 0.1, "state": [300, 0, 200, 12.5, 0, 0, 3.25],
                        "environment_state": [3.25, 20], "action": [300, 0, 200, 13, 0, 0]}]}"#;
        let episode: Episode = serde_json::from_str(json).unwrap();
        assert_eq!(episode.seed, 0);
        assert_eq!(episode.quantities_g().collect::<Vec<_>>(), [3.25]);
        let again: Episode =
            serde_json::from_str(&serde_json::to_string(&Episode { seed: 7, ..episode }).unwrap())
                .unwrap();
        assert_eq!(again.seed, 7);
    }
}
