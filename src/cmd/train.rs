//! `quama-dose train`: trains every shipped model from a demonstration dataset (LeRobot
//! v3.0, from `demos collect`) and writes safetensors and model cards to a weights folder
//! (the repository's `models/weights` by default).
//!
//! The models: the skill policy for liquids (ACT head) and for granules (diffusion head),
//! goal-weighted and vanilla (ablation); the delta QPM and the absolute QPM (ablation). All
//! train through `quama_models::train::fit` (seeded episode-level split, AdamW, early
//! stopping, a wall-clock budget per model). `--select-by pours` keeps the policy epoch that
//! pours best on the tuning trials (`quama_models::train::fit_judged`), because a policy's
//! validation loss does not tell whether it stalls. `--evaluate` instead measures the QPMs in
//! the weights folder on a dataset (1-step and K-step error by target).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use candle_nn::VarMap;
use indicatif::{ProgressBar, ProgressStyle};
use quama_engine::run::control::learned::{
    default_weights_dir, policy_file, qpm_file, LoadedQpm, MaterialKind, PolicyVariant,
    PolicyVariants,
};
use quama_engine::run::control::liquid_tilt::LIQUID_TILT_FILE;
use quama_engine::run::control::quama::{QuamaConfig, CONFIG_FILE as QUAMA_CONFIG_FILE};
use quama_engine::run::control::shake::GRANULE_SHAKE_FILE;
use quama_engine::run::eval::Trial;
use quama_engine::run::experiments::tuning::{closed_loop_mae_g, tuning_trials, TUNING_SEED};
use quama_engine::run::experiments::Method;
use quama_engine::ProfileLibrary;
use quama_models::dataset::read_dataset;
use quama_models::demo::Episode;
use quama_models::policy::{
    train_policy, train_policy_judged, JudgeError, PolicyConfig, SkillPolicy, Weighting,
};
use quama_models::qpm::{episode_windows, evaluate_qpm, train_qpm, QpmConfig, QpmVariant};
use quama_models::train::{EpochProgress, FitConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset folders (LeRobot v3.0), comma-separated or repeated; their episodes are
    /// trained on together, in the order given.
    #[arg(long, required = true, value_delimiter = ',')]
    data: Vec<PathBuf>,
    /// Where weights and cards go (default: the repository's models/weights).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which models, comma-separated (default: all six).
    #[arg(long, value_enum, value_delimiter = ',')]
    models: Vec<ModelName>,
    /// Largest number of epochs per model.
    #[arg(long, default_value_t = 40)]
    max_epochs: usize,
    /// Wall-clock budget per model, seconds (training stops after the epoch it runs out in).
    #[arg(long, default_value_t = 130.0)]
    budget_s: f64,
    /// Epochs without improvement before stopping.
    #[arg(long, default_value_t = 6)]
    patience: usize,
    /// Samples per training step.
    #[arg(long, default_value_t = 256)]
    batch_size: usize,
    /// Fraction of episodes held out for validation (episode-level split).
    #[arg(long, default_value_t = 0.2)]
    validation: f64,
    /// Seeds the split, initial weights, shuffling and diffusion noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hold the granule episodes' poses and commands at the pour's height before training:
    /// for demonstrations shaken along z (`demos collect --teleop-shake`) whose shake BC
    /// and QuaMa add back (`granule_shake.json` beside the weights).
    #[arg(long)]
    hold_granule_z: bool,
    /// Validate, judge and keep an exponential moving average of the weights with this decay
    /// per optimiser step (e.g. 0.995) instead of the last step's weights.
    #[arg(long)]
    ema_decay: Option<f64>,
    /// The QPMs' history H, control ticks (the paper's 10: one second at 10 Hz). The
    /// weights carry it, so the controller that loads them conditions on as many.
    #[arg(long, default_value_t = QpmConfig::default().history as u64, value_parser = clap::value_parser!(u64).range(1..=100))]
    qpm_history: u64,
    /// Tiny networks (width 16, one layer), for tests and smoke runs.
    #[arg(long)]
    tiny: bool,
    /// How each policy's kept epoch is chosen: the lowest validation loss, or the lowest
    /// closed-loop MAE on the tuning trials (`eval tune-pd`'s seeds, not the evaluation's),
    /// poured after every epoch (see `--select-under`). The QPMs
    /// always keep their lowest validation loss.
    #[arg(long, value_enum, default_value_t = Selection::Validation)]
    select_by: Selection,
    /// With `--select-by pours`: tuning pours per material and target (10, 20, 30 g).
    #[arg(long, default_value_t = 2)]
    select_pours: usize,
    /// With `--select-by pours`: the first epoch to pour with (earlier ones are not kept).
    #[arg(long, default_value_t = 1)]
    select_from_epoch: usize,
    /// With `--select-by pours`: where the other models the pours need come from (the other
    /// material's policy, the delta QPM); default the repository's models/weights.
    #[arg(long)]
    select_with: Option<PathBuf>,
    /// With `--select-by pours`: worker threads for the tuning pours.
    #[arg(long, default_value_t = 1)]
    select_threads: usize,
    /// With `--select-by pours`: the controller that pours with each epoch (default QuaMa
    /// for a weighted policy, BC for a vanilla one). QuaMa pours with the judged policy
    /// proposing, whichever policies `quama.json` names.
    #[arg(long, value_enum)]
    select_under: Option<Judging>,
    /// Measure the QPMs already in the weights folder on --data instead of training.
    #[arg(long)]
    evaluate: bool,
    /// No progress bars.
    #[arg(long, short)]
    quiet: bool,
}

/// How a policy's kept epoch is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Selection {
    Validation,
    Pours,
}

/// The controller that pours a judged epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Judging {
    Quama,
    Bc,
}

/// A shipped model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelName {
    PolicyLiquid,
    PolicyGranule,
    PolicyLiquidVanilla,
    PolicyGranuleVanilla,
    QpmDelta,
    QpmAbsolute,
}

const ALL: [ModelName; 6] = [
    ModelName::PolicyLiquid,
    ModelName::PolicyGranule,
    ModelName::PolicyLiquidVanilla,
    ModelName::PolicyGranuleVanilla,
    ModelName::QpmDelta,
    ModelName::QpmAbsolute,
];

impl ModelName {
    fn file(self) -> &'static str {
        use ModelName::*;
        match self {
            PolicyLiquid => policy_file(MaterialKind::Liquid, PolicyVariant::Weighted),
            PolicyGranule => policy_file(MaterialKind::Granule, PolicyVariant::Weighted),
            PolicyLiquidVanilla => policy_file(MaterialKind::Liquid, PolicyVariant::Vanilla),
            PolicyGranuleVanilla => policy_file(MaterialKind::Granule, PolicyVariant::Vanilla),
            QpmDelta => qpm_file(QpmVariant::Delta),
            QpmAbsolute => qpm_file(QpmVariant::Absolute),
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let out = args.out.clone().unwrap_or_else(default_weights_dir);
    let mut episodes = Vec::new();
    for dir in &args.data {
        episodes.extend(
            read_dataset(dir)
                .with_context(|| format!("cannot read the dataset {}", dir.display()))?,
        );
    }
    if args.evaluate {
        return evaluate(&out, &episodes);
    }
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let library = ProfileLibrary::builtin().map_err(|d| anyhow::anyhow!("{d}"))?;
    let granular = |e: &Episode| library.material(&e.material).is_some_and(|m| m.is_granular());
    let liquids: Vec<Episode> = episodes.iter().filter(|e| !granular(e)).cloned().collect();
    let mut granules: Vec<Episode> = episodes.iter().filter(|e| granular(e)).cloned().collect();
    if args.hold_granule_z {
        granules.iter_mut().for_each(Episode::hold_z_at_origin);
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let fit = FitConfig {
        max_epochs: args.max_epochs,
        batch_size: args.batch_size,
        patience: args.patience,
        budget_s: Some(args.budget_s),
        seed: args.seed,
        ema_decay: args.ema_decay,
        ..FitConfig::default()
    };
    let models = if args.models.is_empty() { ALL.to_vec() } else { args.models.clone() };
    let all_start = Instant::now();
    for model in models {
        let path = out.join(model.file());
        let bar = progress_bar(args.quiet, model, fit.max_epochs);
        let on_epoch = |p: &EpochProgress| {
            bar.set_position(p.epoch as u64);
            bar.set_message(format!(
                "train {:.4} val {} pours {} best @{}",
                p.train_loss,
                fmt_loss(p.validation_loss),
                fmt_grams(p.judged_score),
                p.best_epoch
            ));
        };
        let summary = match model {
            ModelName::PolicyLiquid
            | ModelName::PolicyGranule
            | ModelName::PolicyLiquidVanilla
            | ModelName::PolicyGranuleVanilla => {
                let liquid =
                    matches!(model, ModelName::PolicyLiquid | ModelName::PolicyLiquidVanilla);
                let vanilla = matches!(
                    model,
                    ModelName::PolicyLiquidVanilla | ModelName::PolicyGranuleVanilla
                );
                let data = if liquid { &liquids } else { &granules };
                if data.is_empty() {
                    bar.finish_and_clear();
                    eprintln!(
                        "skipping {}: the dataset has no {} episodes",
                        model.file(),
                        if liquid { "liquid" } else { "granule" }
                    );
                    continue;
                }
                let mut cfg = if liquid { PolicyConfig::act() } else { PolicyConfig::diffusion() };
                if vanilla {
                    cfg.weighting = Weighting::Vanilla;
                }
                if args.tiny {
                    cfg.d_model = 16;
                    cfg.layers = 1;
                    cfg.heads = 2;
                    cfg.diffusion.train_steps = 20;
                    cfg.diffusion.inference_steps = 4;
                }
                let kind = if liquid { MaterialKind::Liquid } else { MaterialKind::Granule };
                let variant =
                    if vanilla { PolicyVariant::Vanilla } else { PolicyVariant::Weighted };
                let trained = match args.select_by {
                    Selection::Validation => {
                        train_policy(data, cfg, &fit, args.validation, &command, on_epoch)
                    }
                    Selection::Pours => {
                        let judge = PourJudge::new(&args, &library, kind, variant)?;
                        train_policy_judged(
                            data,
                            cfg,
                            &fit,
                            args.validation,
                            &command,
                            |policy, varmap, epoch| judge.score(policy, varmap, epoch),
                            on_epoch,
                        )
                    }
                }
                .with_context(|| format!("training {}", model.file()))?;
                trained.save(&path).with_context(|| format!("saving {}", path.display()))?;
                format!(
                    "{} episodes, best epoch {}/{} ({:?}), val loss {}, tuning MAE {}, roll MAE \
                     {:.2} deg (near goal {}), {:.0} s",
                    data.len(),
                    trained.report.best_epoch,
                    trained.report.epochs_run,
                    trained.report.stop,
                    fmt_loss(trained.report.best_validation_loss),
                    fmt_grams(trained.report.best_judged_score),
                    trained.metrics.roll_mae_deg,
                    trained
                        .metrics
                        .near_goal_roll_mae_deg
                        .map_or("-".into(), |v| format!("{v:.2} deg")),
                    trained.report.training_time_s
                )
            }
            ModelName::QpmDelta | ModelName::QpmAbsolute => {
                let variant = if model == ModelName::QpmDelta {
                    QpmVariant::Delta
                } else {
                    QpmVariant::Absolute
                };
                let mut cfg = QpmConfig {
                    variant,
                    history: args.qpm_history as usize,
                    ..QpmConfig::default()
                };
                if args.tiny {
                    cfg.d_model = 16;
                    cfg.heads = 2;
                }
                let trained = train_qpm(&episodes, cfg, &fit, args.validation, &command, on_epoch)
                    .with_context(|| format!("training {}", model.file()))?;
                trained.save(&path).with_context(|| format!("saving {}", path.display()))?;
                format!(
                    "{} episodes, best epoch {}/{} ({:?}), val 1-step {:.3} g, K-step {:.3} g, \
                     {:.0} s",
                    episodes.len(),
                    trained.report.best_epoch,
                    trained.report.epochs_run,
                    trained.report.stop,
                    trained.metrics.one_step_mae_g,
                    trained.metrics.k_step_mae_g,
                    trained.report.training_time_s
                )
            }
        };
        bar.finish_and_clear();
        println!("{}: {summary}", path.display());
    }
    println!("trained in {:.0} s", all_start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

/// Scores a policy's epochs by pouring with them on the tuning trials: each epoch's weights
/// go into a scratch folder beside copies of the other models the controller needs.
struct PourJudge<'a> {
    library: &'a ProfileLibrary,
    /// Removed when the judge is dropped, whether training succeeded or not.
    scratch: tempfile::TempDir,
    file: &'static str,
    method: Method,
    trials: Vec<Trial>,
    from_epoch: usize,
    threads: usize,
    quiet: bool,
}

impl<'a> PourJudge<'a> {
    fn new(
        args: &Args,
        library: &'a ProfileLibrary,
        kind: MaterialKind,
        variant: PolicyVariant,
    ) -> anyhow::Result<Self> {
        let file = policy_file(kind, variant);
        let scratch = tempfile::Builder::new()
            .prefix("quama-select-")
            .tempdir()
            .context("cannot create a scratch folder for the tuning pours")?;
        let with = args.select_with.clone().unwrap_or_else(default_weights_dir);
        let other = match kind {
            MaterialKind::Liquid => MaterialKind::Granule,
            MaterialKind::Granule => MaterialKind::Liquid,
        };
        for companion in [policy_file(other, variant), qpm_file(QpmVariant::Delta)] {
            let from = with.join(companion);
            std::fs::copy(&from, scratch.path().join(companion)).with_context(|| {
                format!(
                    "--select-by pours needs {} (point --select-with at a folder holding it)",
                    from.display()
                )
            })?;
        }
        // The bounds BC and QuaMa put on what they execute come along when there are any,
        // so the epochs are judged as they will pour.
        for bounds in [GRANULE_SHAKE_FILE, LIQUID_TILT_FILE] {
            match std::fs::copy(with.join(bounds), scratch.path().join(bounds)) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e)
                        .with_context(|| format!("cannot copy {}", with.join(bounds).display()))
                }
            }
        }
        // QuaMa's configuration comes along, but its proposals must be the policy judged,
        // whichever ones the shipped configuration names.
        let (mut config, _) =
            QuamaConfig::load_beside(&with).map_err(|e| anyhow::anyhow!("{e}"))?;
        config.policies = PolicyVariants::both(variant);
        std::fs::write(scratch.path().join(QUAMA_CONFIG_FILE), serde_json::to_string(&config)?)
            .context("cannot write QuaMa's configuration into the scratch folder")?;
        let method = match (args.select_under, variant) {
            (Some(Judging::Quama), _) | (None, PolicyVariant::Weighted) => Method::Quama,
            (Some(Judging::Bc), PolicyVariant::Weighted) => Method::Bc,
            (Some(Judging::Bc), PolicyVariant::Vanilla) | (None, PolicyVariant::Vanilla) => {
                Method::BcVanilla
            }
        };
        Ok(PourJudge {
            library,
            scratch,
            file,
            method,
            trials: tuning_trials(library, kind, args.select_pours, TUNING_SEED),
            from_epoch: args.select_from_epoch,
            threads: args.select_threads,
            quiet: args.quiet,
        })
    }

    fn score(
        &self,
        policy: &SkillPolicy,
        varmap: &VarMap,
        epoch: usize,
    ) -> Result<Option<f64>, JudgeError> {
        if epoch < self.from_epoch {
            return Ok(None);
        }
        policy.save(varmap, &self.scratch.path().join(self.file))?;
        let mae_g = closed_loop_mae_g(
            self.library,
            self.scratch.path(),
            self.method,
            &self.trials,
            self.threads,
        )?;
        if self.quiet {
            eprintln!(
                "{} epoch {epoch}: {} MAE {mae_g:.3} g on {} tuning pours",
                self.file,
                self.method.name(),
                self.trials.len()
            );
        }
        Ok(Some(mae_g))
    }
}

fn fmt_loss(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.4}"))
}

fn fmt_grams(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3} g"))
}

fn progress_bar(quiet: bool, model: ModelName, max_epochs: usize) -> ProgressBar {
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(max_epochs as u64) };
    bar.set_style(
        ProgressStyle::with_template("{prefix:28} {bar:20} epoch {pos}/{len} {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix(model.file());
    bar
}

/// QPM errors on every window of `episodes`, by target and overall.
fn evaluate(dir: &Path, episodes: &[Episode]) -> anyhow::Result<ExitCode> {
    let mut targets: Vec<f64> = episodes.iter().map(|e| e.target_g).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    println!("| QPM | target g | windows | 1-step MAE g | K-step MAE g | mean MAE g |");
    println!("|---|---|---|---|---|---|");
    for variant in [QpmVariant::Delta, QpmVariant::Absolute] {
        let loaded = LoadedQpm::load(dir, variant).map_err(|e| anyhow::anyhow!("{e}"))?;
        let cfg = loaded.qpm.config().clone();
        let mut groups: Vec<(String, Vec<usize>)> = targets
            .iter()
            .map(|&t| {
                let idx = (0..episodes.len()).filter(|&i| episodes[i].target_g == t).collect();
                (format!("{t}"), idx)
            })
            .collect();
        groups.push(("all".into(), (0..episodes.len()).collect()));
        for (label, indices) in groups {
            let windows = episode_windows(episodes, indices, &cfg)?;
            let m = evaluate_qpm(&loaded.qpm, &windows, &candle_core::Device::Cpu)?;
            println!(
                "| {} | {label} | {} | {:.3} | {:.3} | {:.3} |",
                qpm_file(variant),
                m.windows,
                m.one_step_mae_g,
                m.k_step_mae_g,
                m.mean_mae_g
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
