//! `quama-dose demos collect`: demonstrations on fresh seeded simulated stations, written in
//! LeRobot's dataset format v3.0 for `quama-dose train` (and lerobot).
//!
//! By default the paper's training set (container A; water, honey, coix; 10, 20 and 30 g;
//! 30 pours each, fills varied) poured by the scripted demonstrator `teleop` under the
//! protocol's time budget. The trial seeds come from `--seed`; the default stream is not
//! the evaluation's (`eval baseline --seed 1`), so nothing is trained on judged pours.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use quama_engine::records::demo_noise::ActionNoise;
use quama_engine::records::demo_record::{collect_noisy_episode, DemoGrid};
use quama_engine::run::control::registry::{ControllerSetup, ControllerSpec};
use quama_engine::run::control::teleop::{
    GranuleAgitation, TeleopController, TeleopPaceSpread, TeleopSettings,
};
use quama_engine::run::control::Controller;
use quama_engine::run::executor::ExecutorConfig;
use quama_engine::ProfileLibrary;
use quama_models::dataset::{DatasetInfo, LeRobotWriter};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Record demonstrations into a new LeRobot v3.0 dataset folder.
    Collect(CollectArgs),
}

#[derive(Debug, clap::Args)]
struct CollectArgs {
    /// The dataset folder to create (must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
    /// Materials, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = ["water".to_string(), "honey".into(), "coix".into()])]
    materials: Vec<String>,
    /// Source containers, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = ["A".to_string()])]
    containers: Vec<String>,
    /// Targets in grams, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [10.0, 20.0, 30.0])]
    targets: Vec<f64>,
    /// Pours per material, container and target.
    #[arg(long, default_value_t = 30)]
    count: usize,
    /// Lowest initial fill, a fraction of the container's capacity.
    #[arg(long, default_value_t = 0.3)]
    fill_min: f64,
    /// Highest initial fill, a fraction of the container's capacity.
    #[arg(long, default_value_t = 0.9)]
    fill_max: f64,
    /// Who pours. The QPMs model what any command does, so pours by a learned controller
    /// (QuaMa's own, with the commands it really gives) are training data for them too.
    #[arg(long, default_value = "teleop", value_parser = super::run::controller_names())]
    controller: String,
    /// The learned controllers' weights folder (default: the repository's models/weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// With `--controller teleop`: each pour's bulk-flow cap is drawn from this range, g/s,
    /// LOW,HIGH (default the careful person's 4). Fast pours show the QPMs what lands after
    /// a stop from a strong flow.
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "G_PER_S")]
    teleop_flow: Option<Vec<f64>>,
    /// With `--controller teleop`: each pour's largest tilt rate while pouring is drawn from
    /// this range, deg/s, LOW,HIGH (default 2): faster tipping raises the flow more steeply.
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "DEG_PER_S")]
    teleop_tilt_rate: Option<Vec<f64>>,
    /// With `--controller teleop`: the demonstrator shakes granules up and down instead of
    /// wobbling them in pitch and yaw (the wobble stirs the simulated pile too little to
    /// meter it; the shipped weights learned from it).
    #[arg(long)]
    teleop_shake: bool,
    /// Seed of the trial set (fills, simulator noise, the demonstrator's habits).
    #[arg(long, default_value_t = 2026, value_parser = super::numbers::seed)]
    seed: u64,
    /// DART-style noise injection: the standard deviation (degrees) of a slowly wandering
    /// offset added to the executed tilt, the recorded action staying the demonstrator's
    /// intended one (0: no noise).
    #[arg(long, default_value_t = 0.0)]
    noise_deg: f64,
    /// With noise: holds (the executed pose freezes for 0.5 to 2 s while the demonstrator's
    /// intention goes on) start at this rate per second of pour.
    #[arg(long, default_value_t = 0.1)]
    noise_hold_rate: f64,
    /// With noise: the fraction of episodes poured without it.
    #[arg(long, default_value_t = 0.25)]
    noise_clean: f64,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

impl CollectArgs {
    /// The demonstrator the `--teleop-*` options ask for, `None` for the default person
    /// (or none asked for). They set the scripted demonstrator, so they need `--controller
    /// teleop`.
    fn demonstrator(&self) -> anyhow::Result<Option<Demonstrator>> {
        let spread_asked = self.teleop_flow.is_some() || self.teleop_tilt_rate.is_some();
        if !spread_asked && !self.teleop_shake {
            return Ok(None);
        }
        if self.controller != ControllerSpec::Teleop.name() {
            anyhow::bail!(
                "--teleop-flow, --teleop-tilt-rate and --teleop-shake set the scripted \
                 demonstrator; they need --controller teleop, not {}",
                self.controller
            );
        }
        let pace = if spread_asked { Some(self.pace_spread()?) } else { None };
        Ok(Some(Demonstrator { pace, shake: self.teleop_shake }))
    }

    /// The demonstrators' pace spread `--teleop-flow` and `--teleop-tilt-rate` give.
    fn pace_spread(&self) -> anyhow::Result<TeleopPaceSpread> {
        let range = |values: &Option<Vec<f64>>, default: (f64, f64)| match values.as_deref() {
            None => default,
            Some([v]) => (*v, *v),
            Some([lo, hi, ..]) => (*lo, *hi),
            Some([]) => default,
        };
        let none = TeleopPaceSpread::none();
        let spread = TeleopPaceSpread {
            max_flow_g_per_s: range(&self.teleop_flow, none.max_flow_g_per_s),
            max_pour_rate_deg_per_s: range(&self.teleop_tilt_rate, none.max_pour_rate_deg_per_s),
        };
        spread.validate().map_err(|e| {
            anyhow::anyhow!("--teleop-flow / --teleop-tilt-rate: {e} (give LOW,HIGH, e.g. 2,12)")
        })?;
        Ok(spread)
    }

    /// The perturbation the options ask for.
    fn noise(&self) -> ActionNoise {
        // The holds come with the tilt noise: `--noise-deg 0` (the default) is a clean set.
        if self.noise_deg <= 0.0 {
            return ActionNoise::NONE;
        }
        ActionNoise {
            hold_rate_per_s: self.noise_hold_rate,
            clean_fraction: self.noise_clean,
            ..ActionNoise::with_tilt_sd(self.noise_deg)
        }
    }
}

/// The scripted demonstrator as the `--teleop-*` options change it from the default person.
#[derive(Debug, Clone, Copy)]
struct Demonstrator {
    pace: Option<TeleopPaceSpread>,
    shake: bool,
}

impl Demonstrator {
    /// The person pouring with `seed`.
    fn settings_for(&self, seed: u64) -> TeleopSettings {
        let mut settings = self.pace.map_or_else(TeleopSettings::default, |p| p.settings_for(seed));
        if self.shake {
            settings.granule_agitation = GranuleAgitation::Shake;
        }
        settings
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    match args.what {
        What::Collect(a) => runtime.block_on(collect(a)),
    }
}

async fn collect(args: CollectArgs) -> anyhow::Result<ExitCode> {
    if !(0.0..=1.0).contains(&args.fill_min)
        || !(0.0..=1.0).contains(&args.fill_max)
        || args.fill_min > args.fill_max
    {
        anyhow::bail!(
            "--fill-min {} and --fill-max {} must be fractions of capacity with min <= max",
            args.fill_min,
            args.fill_max
        );
    }
    if let Some(t) = args.targets.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        anyhow::bail!("--targets: {t} is not a positive number of grams");
    }
    if args.count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let noise = args.noise();
    noise.validate().context("--noise-deg, --noise-hold-rate, --noise-clean")?;
    let library = ProfileLibrary::builtin().map_err(|d| anyhow::anyhow!("{d}"))?;
    for m in &args.materials {
        library.material(m).with_context(|| format!("--materials: unknown material '{m}'"))?;
    }
    for c in &args.containers {
        library.container(c).with_context(|| format!("--containers: unknown container '{c}'"))?;
    }
    let grid = DemoGrid {
        materials: args.materials.clone(),
        containers: args.containers.clone(),
        targets_g: args.targets.clone(),
        per_cell: args.count,
        fill_range: (args.fill_min, args.fill_max),
        seed: args.seed,
    };
    let spec: ControllerSpec = args.controller.parse()?;
    let demonstrator = args.demonstrator()?;
    let trials = grid.trials();
    let executor = ExecutorConfig::default();
    let fps_hz = (1.0 / executor.period_s).round() as u32;
    let mut writer = LeRobotWriter::create(&args.out, DatasetInfo::new("xarm6", fps_hz))
        .with_context(|| format!("cannot create the dataset {}", args.out.display()))?;

    let bar =
        if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(trials.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut abs_sum_g = 0.0;
    let mut within_1g = 0usize;
    // Per material: (sum of |error|, pours within 1 g, pours).
    let mut by_material: std::collections::BTreeMap<String, (f64, usize, usize)> =
        std::collections::BTreeMap::new();
    for (i, trial) in trials.iter().enumerate() {
        // The controller's own randomness (the demonstrator's habits, a policy's sampling)
        // follows the trial seed.
        let setup = ControllerSetup::new(trial.seed).with_weights_dir(args.weights.clone());
        let controller: Box<dyn Controller> = match demonstrator {
            Some(d) => {
                Box::new(TeleopController::with_settings(d.settings_for(trial.seed), trial.seed))
            }
            None => spec.build(&setup).with_context(|| format!("--controller {spec}"))?,
        };
        let (episode, result) = collect_noisy_episode(&library, trial, executor, controller, noise)
            .await
            .with_context(|| {
                format!(
                    "trial {i} ({} {} g from {})",
                    trial.material, trial.target_g, trial.container
                )
            })?;
        writer.push(&episode).with_context(|| format!("cannot write episode {i}"))?;
        let error_g = result.result.abs_error_g();
        abs_sum_g += error_g;
        within_1g += usize::from(error_g <= 1.0);
        let cell = by_material.entry(trial.material.clone()).or_default();
        *cell = (cell.0 + error_g, cell.1 + usize::from(error_g <= 1.0), cell.2 + 1);
        bar.set_message(format!(
            "{} MAE {:.3} g, Succ@1g {:.0}%",
            spec.name(),
            abs_sum_g / (i + 1) as f64,
            100.0 * within_1g as f64 / (i + 1) as f64
        ));
        bar.inc(1);
    }
    bar.finish();
    let summary = writer.finish().context("cannot finish the dataset")?;
    let n = trials.len() as f64;
    println!(
        "{} episodes, {} frames by {} (seed {}) in {}: expert MAE {:.3} g, Succ@1g {:.1}%",
        summary.total_episodes,
        summary.total_frames,
        spec.name(),
        args.seed,
        args.out.display(),
        abs_sum_g / n,
        100.0 * within_1g as f64 / n
    );
    for (material, (sum_g, within, count)) in &by_material {
        println!(
            "  {material}: {count} pours, MAE {:.3} g, Succ@1g {:.1}%",
            sum_g / *count as f64,
            100.0 * *within as f64 / *count as f64
        );
    }
    Ok(ExitCode::SUCCESS)
}
