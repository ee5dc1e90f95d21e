//! Recording demonstrations from the run loop: a [`StepObserver`] that turns the executor's
//! per-tick records into [`quama_models::demo`] frames, so any controller (the PD baseline,
//! the scripted demonstrator `teleop`, a learned policy) produces training data through the
//! same loop that pours for real; [`collect_episode`] runs one [`Trial`] of the evaluation
//! harness on a fresh simulated station and returns its episode, which `quama-dose demos
//! collect` writes in LeRobot's format ([`quama_models::dataset::LeRobotWriter`]).
//!
//! Frames are kept for the approach, pour, right and settle phases (baseline ticks carry no
//! action): one frame per control tick, the action being the commanded pose (or the pose
//! itself when nothing was commanded, as a policy that holds still would output). The
//! righting after the demonstrator stops is kept: it is how a policy learns to stop.

use quama_models::demo::{Episode, Frame};
use quama_sim::SimConfig;
use rand::{Rng, SeedableRng};

use crate::language::budget;
use crate::language::profile::ProfileLibrary;
use crate::records::demo_noise::{ActionNoise, IntendedSlot, NoisyDemonstrator};
use crate::run::control::onset::flow_onset_tilt_deg;
use crate::run::control::Controller;
use crate::run::eval::{run_trial, EvalError, PourSource, Trial, TrialResult};
use crate::run::executor::{
    ExecutorConfig, ObserverError, Phase, PourResult, StepObserver, TickRecord,
};

/// What a demonstration set covers: every material x container x target, `per_cell` pours
/// each, the fill drawn uniformly in `fill_range` (fractions of capacity).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoGrid {
    pub materials: Vec<String>,
    pub containers: Vec<String>,
    pub targets_g: Vec<f64>,
    pub per_cell: usize,
    pub fill_range: (f64, f64),
    pub seed: u64,
}

impl DemoGrid {
    /// The paper's training set (Sec. V-A): container A; water, honey, coix; 10, 20 and
    /// 30 g; 30 pours each (270), fills from 30 to 90 % as in the evaluation protocol.
    pub fn paper(seed: u64) -> Self {
        DemoGrid {
            materials: vec!["water".into(), "honey".into(), "coix".into()],
            containers: vec!["A".into()],
            targets_g: vec![10.0, 20.0, 30.0],
            per_cell: 30,
            fill_range: (0.3, 0.9),
            seed,
        }
    }

    /// The trials, in grid order, each seeded from the grid's seed and timed by the
    /// protocol's budget for its target.
    pub fn trials(&self) -> Vec<Trial> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut trials = Vec::new();
        for material in &self.materials {
            for container in &self.containers {
                for &target_g in &self.targets_g {
                    for _ in 0..self.per_cell {
                        let (lo, hi) = self.fill_range;
                        let fill_fraction = if hi > lo { rng.gen_range(lo..hi) } else { lo };
                        trials.push(Trial {
                            material: material.clone(),
                            container: container.clone(),
                            target_g,
                            fill_fraction,
                            seed: rng.gen(),
                            time_limit_s: budget::default_time_limit_s(target_g),
                        });
                    }
                }
            }
        }
        trials
    }
}

/// The task string of a demonstration, as LeRobot's tasks table keeps it.
pub fn task_of(trial: &Trial) -> String {
    format!("pour {} g {} from {}", trial.target_g, trial.material, trial.container)
}

/// Runs `trial` on a fresh simulated station under `demonstrator` with its executed commands
/// perturbed by `noise` (DART, [`crate::records::demo_noise`]), recording the intended
/// commands as the episode's actions. With [`ActionNoise::NONE`] this is
/// [`collect_episode`].
pub async fn collect_noisy_episode(
    library: &ProfileLibrary,
    trial: &Trial,
    executor: ExecutorConfig,
    demonstrator: Box<dyn Controller>,
    noise: ActionNoise,
) -> Result<(Episode, TrialResult), EvalError> {
    let mut noisy = NoisyDemonstrator::new(demonstrator, noise, trial.seed);
    let recorder = DemoRecorder::new(trial.target_g, trial.source(library)?)
        .with_intended(noisy.intended_slot());
    record_trial(library, trial, executor, &mut noisy, recorder).await
}

/// Runs `trial` on a fresh simulated station under `controller` and records it.
pub async fn collect_episode(
    library: &ProfileLibrary,
    trial: &Trial,
    executor: ExecutorConfig,
    controller: &mut dyn Controller,
) -> Result<(Episode, TrialResult), EvalError> {
    let recorder = DemoRecorder::new(trial.target_g, trial.source(library)?);
    record_trial(library, trial, executor, controller, recorder).await
}

/// Runs `trial` on a fresh simulated station under `controller`, every tick into `recorder`.
async fn record_trial(
    library: &ProfileLibrary,
    trial: &Trial,
    executor: ExecutorConfig,
    controller: &mut dyn Controller,
    mut recorder: DemoRecorder,
) -> Result<(Episode, TrialResult), EvalError> {
    let result =
        run_trial(library, trial, &SimConfig::default(), executor, controller, &mut recorder)
            .await?;
    let episode = recorder.finish(
        task_of(trial),
        &trial.material,
        &trial.container,
        &result.result,
        1.0 / executor.period_s,
        trial.seed,
    );
    Ok((episode, result))
}

/// Collects the frames of one pour.
#[derive(Debug, Clone)]
pub struct DemoRecorder {
    frames: Vec<Frame>,
    start_s: Option<f64>,
    target_g: f64,
    source: PourSource,
    /// Where a noisy demonstrator leaves its intended command (the action recorded in place
    /// of the executed one when set).
    intended: Option<IntendedSlot>,
}

impl DemoRecorder {
    pub fn new(target_g: f64, source: PourSource) -> Self {
        DemoRecorder { frames: Vec::new(), start_s: None, target_g, source, intended: None }
    }

    /// Records the intended commands a [`NoisyDemonstrator`] leaves in `slot` instead of the
    /// executed ones, on the pour ticks it perturbed.
    pub fn with_intended(mut self, slot: IntendedSlot) -> Self {
        self.intended = Some(slot);
        self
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
        let intended = match (&self.intended, tick.phase) {
            (Some(slot), Phase::Pour) => slot.lock().unwrap_or_else(|e| e.into_inner()).take(),
            _ => None,
        };
        let action = intended.or(tick.action).map_or(pose, |a| a.to_array());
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
            onset_tilt_deg: flow_onset_tilt_deg(
                &self.source.material,
                &self.source.container,
                self.source.fill_g - tick.quantity_g,
            ) as f32,
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::control::pd::PdController;

    #[tokio::test]
    async fn a_pd_pour_becomes_an_episode_with_one_frame_per_tick() {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = Trial {
            material: "water".into(),
            container: "A".into(),
            target_g: 10.0,
            fill_fraction: 0.6,
            seed: 3,
            time_limit_s: 15.0,
        };
        let mut recorder = DemoRecorder::new(trial.target_g, trial.source(&library).unwrap());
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

    #[test]
    fn the_paper_grid_is_270_seeded_pours_with_varied_fills_under_the_budget() {
        let trials = DemoGrid::paper(11).trials();
        assert_eq!(trials.len(), 270);
        for material in ["water", "honey", "coix"] {
            for target in [10.0, 20.0, 30.0] {
                let cell: Vec<&Trial> = trials
                    .iter()
                    .filter(|t| t.material == material && t.target_g == target)
                    .collect();
                assert_eq!(cell.len(), 30, "{material} {target}");
                assert!(cell.iter().all(|t| t.container == "A"));
                assert!(cell
                    .iter()
                    .all(|t| t.time_limit_s == budget::default_time_limit_s(target)));
            }
        }
        assert!(trials.iter().all(|t| (0.3..0.9).contains(&t.fill_fraction)));
        let spread = trials.iter().map(|t| t.fill_fraction).fold(0.0f64, f64::max)
            - trials.iter().map(|t| t.fill_fraction).fold(1.0f64, f64::min);
        assert!(spread > 0.5, "fills vary across the range, spread {spread}");
        let seeds: std::collections::HashSet<u64> = trials.iter().map(|t| t.seed).collect();
        assert_eq!(seeds.len(), 270);
        assert_eq!(trials, DemoGrid::paper(11).trials(), "the same seed, the same trials");
        assert_ne!(trials, DemoGrid::paper(12).trials());
    }
}
