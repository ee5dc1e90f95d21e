//! DART-style noise injection for demonstration collection (Laskey et al., "DART: Noise
//! Injection for Robust Imitation Learning", 2017): the demonstrator decides as usual and its
//! intended command is what the episode records, but a perturbed command is what the arm
//! executes. The recorded states then drift off the demonstrator's own path the way a
//! learned policy's do (a tilt a degree or two off, a hand that pauses short of the flow),
//! and the recorded actions are the demonstrator's answers there: the recoveries a policy
//! trained on clean pours never sees.
//!
//! Two perturbations of the executed roll, both seeded:
//!
//! - an offset that wanders (an Ornstein-Uhlenbeck process with a stationary standard
//!   deviation `tilt_sd_deg` and correlation time `tilt_tau_s`): a hand that is steadily a
//!   little off, as the policy's own tilt error is (its validation roll error on liquids
//!   is about 1.3 degrees);
//! - holds: now and then the executed pose freezes for a while (the arm pauses) while the
//!   demonstrator's intention goes on, as a policy's does when it stalls short of the flow.
//!
//! A fraction of the episodes (`clean_fraction`) is poured without noise, so the data keeps
//! the demonstrator's own path too. Only the pour phase's commands are perturbed; the
//! executor's own moves (approach, righting) are not the controller's and stay as they are.
//!
//! The demonstrator itself is untouched: `run --controller teleop` and `eval baseline` pour
//! without any of this. The perturbation reacts to nothing the demonstrator does, so the
//! demonstrator's randomness and the noise's are separate streams of the trial seed.

use std::sync::{Arc, Mutex};

use quama_station::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::run::control::{
    ControlError, Controller, Decision, PourContext, PourHistory, Provenance,
};

/// Mixed into the trial seed for the noise's stream, so it is not the demonstrator's.
const NOISE_STREAM: u64 = 0xDA27_0000_5EED_0001;

/// Why noise settings are refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid action noise: {0}")]
pub struct InvalidNoise(pub String);

/// How the executed command is perturbed during collection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionNoise {
    /// Stationary standard deviation of the roll offset, degrees (0: no offset).
    pub tilt_sd_deg: f64,
    /// Correlation time of the roll offset, seconds.
    pub tilt_tau_s: f64,
    /// Holds start at this rate per second of pour (0: none).
    pub hold_rate_per_s: f64,
    /// A hold lasts a duration drawn uniformly from this range, seconds.
    pub hold_min_s: f64,
    pub hold_max_s: f64,
    /// Fraction of the episodes poured without noise.
    pub clean_fraction: f64,
}

impl ActionNoise {
    /// No perturbation at all: the demonstrator's command is executed.
    pub const NONE: ActionNoise = ActionNoise {
        tilt_sd_deg: 0.0,
        tilt_tau_s: 1.0,
        hold_rate_per_s: 0.0,
        hold_min_s: 0.5,
        hold_max_s: 2.0,
        clean_fraction: 1.0,
    };

    /// The collection's default perturbation for a roll offset of `tilt_sd_deg`: offsets
    /// correlated over a second, about one hold of 0.5 to 2 s per ten seconds of pour, and a
    /// quarter of the episodes clean.
    pub fn with_tilt_sd(tilt_sd_deg: f64) -> Self {
        if tilt_sd_deg <= 0.0 {
            return Self::NONE;
        }
        ActionNoise {
            tilt_sd_deg,
            tilt_tau_s: 1.0,
            hold_rate_per_s: 0.1,
            hold_min_s: 0.5,
            hold_max_s: 2.0,
            clean_fraction: 0.25,
        }
    }

    /// Whether it perturbs nothing.
    pub fn is_none(&self) -> bool {
        self.clean_fraction >= 1.0 || (self.tilt_sd_deg <= 0.0 && self.hold_rate_per_s <= 0.0)
    }

    /// Checks the settings, naming the first bad one.
    pub fn validate(&self) -> Result<(), InvalidNoise> {
        let finite_non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !finite_non_negative(self.tilt_sd_deg) {
            return Err(InvalidNoise(format!("tilt noise {} deg must be >= 0", self.tilt_sd_deg)));
        }
        if !(self.tilt_tau_s.is_finite() && self.tilt_tau_s > 0.0) {
            return Err(InvalidNoise(format!("tilt noise time {} s must be > 0", self.tilt_tau_s)));
        }
        if !finite_non_negative(self.hold_rate_per_s) {
            return Err(InvalidNoise(format!(
                "hold rate {} /s must be >= 0",
                self.hold_rate_per_s
            )));
        }
        if !(finite_non_negative(self.hold_min_s)
            && self.hold_min_s <= self.hold_max_s
            && self.hold_max_s.is_finite())
        {
            return Err(InvalidNoise(format!(
                "hold durations {} to {} s must satisfy 0 <= min <= max",
                self.hold_min_s, self.hold_max_s
            )));
        }
        if !(0.0..=1.0).contains(&self.clean_fraction) {
            return Err(InvalidNoise(format!(
                "clean fraction {} must lie in [0, 1]",
                self.clean_fraction
            )));
        }
        Ok(())
    }
}

/// Where the noisy demonstrator leaves its intended command for the recorder: set at every
/// pour tick it perturbed, cleared when it executed its own command or stopped.
pub type IntendedSlot = Arc<Mutex<Option<Pose>>>;

/// A demonstrator whose commands are perturbed before execution, its intentions kept for
/// the record (see the module documentation).
pub struct NoisyDemonstrator {
    inner: Box<dyn Controller>,
    noise: ActionNoise,
    seed: u64,
    rng: ChaCha8Rng,
    /// Whether this episode is perturbed (drawn at reset against `clean_fraction`).
    active: bool,
    offset_deg: f64,
    hold_left_s: f64,
    last_executed: Option<Pose>,
    intended: IntendedSlot,
}

impl NoisyDemonstrator {
    /// Wraps `inner`; the noise's stream follows `seed` (the trial's).
    pub fn new(inner: Box<dyn Controller>, noise: ActionNoise, seed: u64) -> Self {
        NoisyDemonstrator {
            inner,
            noise,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed ^ NOISE_STREAM),
            active: false,
            offset_deg: 0.0,
            hold_left_s: 0.0,
            last_executed: None,
            intended: Arc::new(Mutex::new(None)),
        }
    }

    /// The slot the recorder reads the intended command from.
    pub fn intended_slot(&self) -> IntendedSlot {
        Arc::clone(&self.intended)
    }

    /// Whether the current episode is perturbed.
    pub fn is_active(&self) -> bool {
        self.active
    }

    fn set_intended(&self, pose: Option<Pose>) {
        // A poisoned slot only means a recorder panicked; the value is still a pose.
        *self.intended.lock().unwrap_or_else(|e| e.into_inner()) = pose;
    }

    /// The command to execute for the demonstrator's `intended` one.
    fn perturb(&mut self, intended: Pose, context: &PourContext) -> Pose {
        let n = self.noise;
        let dt = context.period_s;
        let a = (-dt / n.tilt_tau_s).exp();
        self.offset_deg =
            a * self.offset_deg + n.tilt_sd_deg * (1.0 - a * a).sqrt() * normal(&mut self.rng);
        if self.hold_left_s <= 0.0
            && n.hold_rate_per_s > 0.0
            && self.rng.gen::<f64>() < n.hold_rate_per_s * dt
        {
            self.hold_left_s = if n.hold_max_s > n.hold_min_s {
                self.rng.gen_range(n.hold_min_s..n.hold_max_s)
            } else {
                n.hold_min_s
            };
        }
        let executed = match self.last_executed {
            Some(held) if self.hold_left_s > 0.0 => {
                self.hold_left_s -= dt;
                held
            }
            _ => {
                self.hold_left_s = 0.0;
                let roll = (intended.roll_deg + self.offset_deg).clamp(0.0, context.max_tilt_deg);
                intended.with_roll_deg(roll)
            }
        };
        self.last_executed = Some(executed);
        executed
    }
}

impl Controller for NoisyDemonstrator {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn provenance(&self) -> Provenance {
        let mut p = self.inner.provenance();
        p.parameters = serde_json::json!({
            "demonstrator": p.parameters,
            "action_noise": self.noise,
            "noise_seed": self.seed,
        });
        p
    }

    fn reset(&mut self, context: &PourContext) -> Result<(), ControlError> {
        self.inner.reset(context)?;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed ^ NOISE_STREAM);
        self.active = !self.noise.is_none() && self.rng.gen::<f64>() >= self.noise.clean_fraction;
        self.offset_deg = 0.0;
        self.hold_left_s = 0.0;
        self.last_executed = None;
        self.set_intended(None);
        Ok(())
    }

    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError> {
        let decision = self.inner.act(history, context)?;
        match decision {
            Decision::Move(intended) if self.active => {
                let executed = self.perturb(intended, context);
                self.set_intended(Some(intended));
                Ok(Decision::Move(executed))
            }
            other => {
                self.set_intended(None);
                Ok(other)
            }
        }
    }
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::demo_record::{collect_episode, collect_noisy_episode, DemoRecorder};
    use crate::run::control::teleop::TeleopController;
    use crate::run::eval::{run_trial, Trial};
    use crate::run::executor::{ExecutorConfig, ObserverError, Phase, StepObserver, TickRecord};
    use crate::ProfileLibrary;
    use quama_sim::SimConfig;

    /// Tilts 1.5 degrees a tick up to 40 degrees, then stops after 60 ticks: its intention
    /// at each tick is known without running it.
    struct Ramp {
        ticks: usize,
    }

    fn ramp_roll(tick: usize) -> f64 {
        (1.5 * tick as f64).min(40.0)
    }

    impl Controller for Ramp {
        fn name(&self) -> &str {
            "ramp"
        }
        fn provenance(&self) -> Provenance {
            Provenance::built_in("ramp", serde_json::Value::Null, Vec::new())
        }
        fn reset(&mut self, _context: &PourContext) -> Result<(), ControlError> {
            self.ticks = 0;
            Ok(())
        }
        fn act(
            &mut self,
            _history: &PourHistory,
            context: &PourContext,
        ) -> Result<Decision, ControlError> {
            self.ticks += 1;
            if self.ticks > 60 {
                return Ok(Decision::Stop);
            }
            Ok(Decision::Move(context.start_pose.with_roll_deg(ramp_roll(self.ticks))))
        }
    }

    /// The recorder, and every tick as the executor saw it.
    struct Both {
        recorder: DemoRecorder,
        ticks: Vec<TickRecord>,
    }

    impl StepObserver for Both {
        fn on_tick(&mut self, tick: &TickRecord) -> Result<(), ObserverError> {
            self.recorder.on_tick(tick)?;
            if tick.phase != Phase::Baseline {
                self.ticks.push(*tick);
            }
            Ok(())
        }
    }

    fn trial(material: &str, seed: u64) -> Trial {
        Trial {
            material: material.into(),
            container: "A".into(),
            target_g: 20.0,
            fill_fraction: 0.6,
            seed,
            time_limit_s: 15.0,
        }
    }

    fn always(noise: ActionNoise) -> ActionNoise {
        ActionNoise { clean_fraction: 0.0, ..noise }
    }

    #[tokio::test]
    async fn the_intended_command_is_recorded_and_a_perturbed_one_executed() {
        let library = ProfileLibrary::builtin().unwrap();
        let trial = trial("water", 5);
        let noise = always(ActionNoise { hold_rate_per_s: 0.5, ..ActionNoise::with_tilt_sd(2.0) });
        let mut noisy = NoisyDemonstrator::new(Box::new(Ramp { ticks: 0 }), noise, trial.seed);
        let recorder = DemoRecorder::new(trial.target_g, trial.source(&library).unwrap())
            .with_intended(noisy.intended_slot());
        let mut both = Both { recorder, ticks: Vec::new() };
        let config = ExecutorConfig::default();
        let r = run_trial(&library, &trial, &SimConfig::default(), config, &mut noisy, &mut both)
            .await
            .unwrap();
        assert!(noisy.is_active());
        let Both { recorder, ticks } = both;
        let episode = recorder.finish(String::new(), "water", "A", &r.result, 10.0, 5);
        assert_eq!(episode.frames.len(), ticks.len());
        let mut pour_tick = 0;
        let mut moved = 0;
        for (frame, tick) in episode.frames.iter().zip(&ticks) {
            let executed = tick.action.unwrap_or(tick.pose);
            let recorded = frame.action[3];
            if tick.phase == Phase::Pour && pour_tick < 60 {
                pour_tick += 1;
                // The record is the ramp's intention, whatever was executed.
                let intended = ramp_roll(pour_tick);
                assert!((f64::from(recorded) - intended).abs() < 1e-4, "tick {pour_tick}");
                if (executed.roll_deg - intended).abs() > 0.05 {
                    moved += 1;
                }
            } else {
                // The executor's own moves and the righting are recorded as executed.
                assert!((f64::from(recorded) - executed.roll_deg).abs() < 1e-4);
            }
        }
        assert_eq!(pour_tick, 60);
        assert!(moved > 30, "only {moved} of 60 commands perturbed");
        // Holds: the executed tilt stands still while the ramp climbs.
        let pour: Vec<f64> = ticks
            .iter()
            .filter(|t| t.phase == Phase::Pour)
            .take(26)
            .map(|t| t.action.unwrap().roll_deg)
            .collect();
        let held = pour.windows(2).filter(|w| w[1] == w[0] && w[1] > 0.0).count();
        assert!(held > 0, "no hold in the first 26 ticks at 0.5 holds a second");
    }

    #[tokio::test]
    async fn noisy_collection_is_seeded_and_without_noise_is_the_plain_one() {
        let library = ProfileLibrary::builtin().unwrap();
        let config = ExecutorConfig::default();
        let noise = always(ActionNoise::with_tilt_sd(1.5));
        let collect = |seed: u64, noise: ActionNoise| {
            let library = &library;
            async move {
                let t = trial("water", seed);
                let teleop = Box::new(TeleopController::new(seed));
                collect_noisy_episode(library, &t, config, teleop, noise).await.unwrap().0
            }
        };
        let a = collect(3, noise).await;
        assert_eq!(a, collect(3, noise).await, "the same seed, the same noisy episode");
        assert_ne!(a, collect(4, noise).await);
        let clean = collect(3, ActionNoise::NONE).await;
        assert_ne!(a, clean, "the noise changed nothing");
        let mut teleop = TeleopController::new(3);
        let (plain, _) =
            collect_episode(&library, &trial("water", 3), config, &mut teleop).await.unwrap();
        assert_eq!(clean, plain, "no noise must collect exactly as before");
    }

    #[test]
    fn the_clean_fraction_of_episodes_is_poured_without_noise() {
        let library = ProfileLibrary::builtin().unwrap();
        let source = trial("water", 0).source(&library).unwrap();
        let context = PourContext {
            material: source.material.clone(),
            container: source.container.clone(),
            fill_g: source.fill_g,
            ..crate::run::control::test_context("water")
        };
        let noise = ActionNoise::with_tilt_sd(1.5);
        let active = (0..400u64)
            .filter(|&seed| {
                let mut n = NoisyDemonstrator::new(Box::new(Ramp { ticks: 0 }), noise, seed);
                n.reset(&context).unwrap();
                n.is_active()
            })
            .count();
        assert!((260..=340).contains(&active), "{active} of 400 perturbed, 300 expected");
        let mut none = NoisyDemonstrator::new(Box::new(Ramp { ticks: 0 }), ActionNoise::NONE, 1);
        none.reset(&context).unwrap();
        assert!(!none.is_active());
        assert!(ActionNoise::NONE.validate().is_ok() && noise.validate().is_ok());
        assert!(ActionNoise { clean_fraction: 1.5, ..noise }.validate().is_err());
        assert!(ActionNoise { tilt_sd_deg: -1.0, ..noise }.validate().is_err());
    }
}
