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
    /// The quantity of each frame, grams.
    pub fn quantities_g(&self) -> impl Iterator<Item = f32> + '_ {
        self.frames.iter().map(|f| f.state[6])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
