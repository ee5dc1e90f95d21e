//! Demonstration records: the frames a learned skill policy and a quantity prediction model
//! train on, laid out as LeRobot's dataset features so they can be written in its format.
//!
//! One [`Frame`] per control tick: `observation.state` is the end-effector pose (6) and the
//! poured quantity, `observation.environment_state` the quantity and the target, `action`
//! the 6D pose target commanded after the observation. Plain numbers only: this crate knows
//! nothing of robots, so the engine fills the arrays.

use serde::{Deserialize, Serialize};

/// One tick of a demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Seconds from the start of the episode.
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
    pub frames: Vec<Frame>,
}

impl Episode {
    /// The quantity of each frame, grams.
    pub fn quantities_g(&self) -> impl Iterator<Item = f32> + '_ {
        self.frames.iter().map(|f| f.state[6])
    }

    /// Writes the episode as one JSON line.
    pub fn write_jsonl(&self, out: &mut impl std::io::Write) -> Result<(), DemoError> {
        serde_json::to_writer(&mut *out, self).map_err(DemoError::Encode)?;
        out.write_all(b"\n").map_err(DemoError::Io)
    }

    /// Reads episodes written by [`Episode::write_jsonl`], one per line.
    pub fn read_jsonl(input: impl std::io::BufRead) -> Result<Vec<Episode>, DemoError> {
        let mut episodes = Vec::new();
        for (index, line) in input.lines().enumerate() {
            let line = line.map_err(DemoError::Io)?;
            if line.trim().is_empty() {
                continue;
            }
            let episode = serde_json::from_str(&line)
                .map_err(|source| DemoError::Decode { line: index + 1, source })?;
            episodes.push(episode);
        }
        Ok(episodes)
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DemoError {
    #[error("cannot encode a demonstration: {0}")]
    Encode(serde_json::Error),
    #[error("demonstration line {line}: {source}")]
    Decode { line: usize, source: serde_json::Error },
    #[error("demonstration I/O: {0}")]
    Io(std::io::Error),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_round_trip_through_json_lines() {
        let episode = Episode {
            task: "pour 20 g water from A".into(),
            material: "water".into(),
            container: "A".into(),
            target_g: 20.0,
            final_g: 20.4,
            fps: 10.0,
            frames: vec![Frame {
                timestamp_s: 0.1,
                state: [300.0, 0.0, 200.0, 12.5, 0.0, 0.0, 3.25],
                environment_state: [3.25, 20.0],
                action: [300.0, 0.0, 200.0, 13.0, 0.0, 0.0],
            }],
        };
        let mut bytes = Vec::new();
        episode.write_jsonl(&mut bytes).unwrap();
        episode.write_jsonl(&mut bytes).unwrap();
        let back = Episode::read_jsonl(&bytes[..]).unwrap();
        assert_eq!(back, vec![episode.clone(), episode]);
        assert!(matches!(
            Episode::read_jsonl(&b"{\"task\": 3}\n"[..]),
            Err(DemoError::Decode { line: 1, .. })
        ));
    }
}
