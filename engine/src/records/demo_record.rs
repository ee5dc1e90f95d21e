//! Recording demonstrations from the run loop: a [`StepObserver`] that turns the executor's
//! per-tick records into [`quama_models::demo`] frames, so any controller (the PD baseline,
//! a scripted teleoperator, a learned policy) produces training data through the same loop
//! that pours for real.
//!
//! Frames are kept for the approach, pour, right and settle phases (baseline ticks carry no
//! action): one frame per control tick, the action being the commanded pose (or the pose
//! itself when nothing was commanded, as a policy that holds still would output).

use quama_models::demo::{Episode, Frame};

use crate::run::executor::{ObserverError, Phase, PourResult, StepObserver, TickRecord};

/// Collects the frames of one pour.
#[derive(Debug, Clone, Default)]
pub struct DemoRecorder {
    frames: Vec<Frame>,
    start_s: Option<f64>,
    target_g: f64,
}

impl DemoRecorder {
    pub fn new(target_g: f64) -> Self {
        DemoRecorder { frames: Vec::new(), start_s: None, target_g }
    }

    /// The episode, once the pour is over.
    pub fn finish(
        self,
        task: String,
        material: &str,
        container: &str,
        result: &PourResult,
        fps: f64,
        seed: u64,
    ) -> Episode {
        Episode {
            task,
            material: material.to_string(),
            container: container.to_string(),
            target_g: result.target_g,
            final_g: result.final_g,
            fps,
            seed,
            frames: self.frames,
        }
    }
}

impl StepObserver for DemoRecorder {
    fn on_tick(&mut self, tick: &TickRecord) -> Result<(), ObserverError> {
        if tick.phase == Phase::Baseline {
            return Ok(());
        }
        let start_s = *self.start_s.get_or_insert(tick.time_s);
        let pose = tick.pose.to_array();
        let action = tick.action.map_or(pose, |a| a.to_array());
        let q = tick.quantity_g as f32;
        self.frames.push(Frame {
            timestamp_s: (tick.time_s - start_s) as f32,
            state: [
                pose[0] as f32,
                pose[1] as f32,
                pose[2] as f32,
                pose[3] as f32,
                pose[4] as f32,
                pose[5] as f32,
                q,
            ],
            environment_state: [q, self.target_g as f32],
            action: action.map(|v| v as f32),
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use quama_sim::SimConfig;

    use super::*;
    use crate::language::profile::ProfileLibrary;
    use crate::run::control::pd::PdController;
    use crate::run::eval::{run_trial, Trial};
    use crate::run::executor::ExecutorConfig;

    #[tokio::test]
    async fn a_pd_pour_becomes_an_episode_with_one_frame_per_tick() {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: "water".into(),
            container: "A".into(),
            target_g: 10.0,
            fill_fraction: 0.6,
            seed: 3,
        };
        let mut recorder = DemoRecorder::new(trial.target_g);
        let mut pd = PdController::default();
        let result = run_trial(
            &library,
            &trial,
            &SimConfig::default(),
            ExecutorConfig::default(),
            &mut pd,
            &mut recorder,
        )
        .await
        .unwrap();
        let episode =
            recorder.finish("pour 10 g water from A".into(), "water", "A", &result.result, 10.0, 7);
        assert!(episode.frames.len() > 50, "only {} frames", episode.frames.len());
        // Ticks are 0.1 s apart and time only moves forward.
        assert!(episode.frames.windows(2).all(|w| w[1].timestamp_s > w[0].timestamp_s));
        // The pour tilted the container, and the quantity ends where the result says.
        assert!(episode.frames.iter().any(|f| f.action[3] > 10.0));
        let last = episode.frames.last().unwrap();
        assert!((f64::from(last.state[6]) - result.result.final_g).abs() < 0.05);
        assert_eq!(last.environment_state[1], 10.0);
    }
}
