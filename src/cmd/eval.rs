//! `quama-dose eval`: the paper's evaluation protocol on the simulator.
//!
//! `eval baseline` runs Table I's in-distribution protocol (container A; water, honey,
//! coix; 10/20/30 g; random fill levels) under the PD baseline and the scripted
//! demonstrator, every pour held to the protocol's time budget (15 s up to 30 g plus 0.25 s
//! a gram above), and prints the metrics beside the paper's, with pour times and spilled
//! mass per cell. With `--out DIR` it also sweeps the budget (5, 10, 15, 20, 30 s) and
//! writes the accuracy-speed frontier as a Markdown table and an SVG plot. `eval tune-pd`
//! grid-searches the PD gains under the same budget on trials seeded apart from the
//! evaluation's, which is how the PD default was chosen; its flags narrow the materials and
//! widen the grid.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use quama_engine::language::budget;
use quama_engine::records::metrics::Summary;
use quama_engine::records::plot::{line_plot_svg, LinePlot, Series};
use quama_engine::run::control::bc::BcController;
use quama_engine::run::control::learned::{default_weights_dir, LearnedPolicies, PolicyVariant};
use quama_engine::run::control::pd::{PdController, PdGains};
use quama_engine::run::control::teleop::TeleopController;
use quama_engine::run::control::Controller;
use quama_engine::run::eval::{
    baseline_trials, cells, run_trials, summarize_by_kind, with_budget, Trial, TrialResult,
};
use quama_engine::run::executor::ExecutorConfig;
use quama_engine::run::experiments::tuning::{best_finishing, of_materials, GainScore, PdGrid};
use quama_engine::ProfileLibrary;
use quama_sim::SimConfig;

use super::experiments::Experiment;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Table I's in-distribution protocol under PD and the scripted demonstrator.
    Baseline(BaselineArgs),
    /// Grid search of the PD gains on tuning trials (seeded apart from `baseline`'s), under
    /// the protocol's budget.
    TunePd(TuneArgs),
    /// Table I: container A; water, honey, coix; 10/20/30 g; PD, BC and QuaMa.
    Table1(super::experiments::Table2Args),
    /// Table II: QuaMa zero-shot over containers A to F and 14 materials, targets 20/15/40 g.
    Table2(super::experiments::Table2Args),
    /// Fig. 5: error against target, 10 to 50 g, per controller.
    Fig5(super::experiments::Table2Args),
    /// Fig. 7: QPM prediction error, delta against absolute, by target.
    Fig7(super::experiments::Table2Args),
    /// Fig. 8: action against quantity at 20 g, weighted against vanilla BC.
    Fig8(super::experiments::Table2Args),
    /// Error against time budget for PD, teleop, BC and QuaMa.
    Frontier(super::experiments::Table2Args),
    /// Every experiment above, one after another.
    All(super::experiments::Table2Args),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Which {
    Pd,
    Teleop,
    /// The goal-weighted skill policy alone (the paper's BC), from --weights.
    Bc,
    /// The vanilla (unweighted) skill policy alone, the weighting's ablation.
    BcVanilla,
}

impl Which {
    fn name(self) -> &'static str {
        match self {
            Which::Pd => "pd",
            Which::Teleop => "teleop",
            Which::Bc => "bc",
            Which::BcVanilla => "bc-vanilla",
        }
    }
}

#[derive(Debug, clap::Args)]
struct BaselineArgs {
    /// Trials per material and target.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Seed of the trial set (fill levels, simulator noise, the demonstrator's reactions).
    #[arg(long, default_value_t = 1, value_parser = super::numbers::seed)]
    seed: u64,
    /// Controllers to evaluate (repeat the flag; default both).
    #[arg(long, value_enum)]
    controller: Vec<Which>,
    #[command(flatten)]
    gains: GainArgs,
    /// The learned controllers' weights folder (default: the repository's models/weights).
    #[arg(long, value_name = "DIR")]
    weights: Option<PathBuf>,
    /// Also sweep the time budget and write tables, JSON and the SVG frontier here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Budgets of the sweep, seconds (with --out).
    #[arg(long, value_delimiter = ',', default_value = "5,10,15,20,30", value_parser = super::numbers::budget_s)]
    sweep: Vec<f64>,
    /// Print every trial too.
    #[arg(long)]
    verbose: bool,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Markdown)]
    format: Format,
}

#[derive(Debug, clap::Args)]
struct TuneArgs {
    /// Trials per material and target for each gain setting.
    #[arg(long, default_value_t = 3)]
    trials: usize,
    /// Seed of the tuning trials (apart from `baseline`'s, so tuning does not see them).
    #[arg(long, default_value_t = 1000, value_parser = super::numbers::seed)]
    seed: u64,
    /// Tune on these materials of the protocol only (water, honey, coix; comma-separated;
    /// default all three), pouring the same trials the whole search pours of them.
    #[arg(long, value_delimiter = ',')]
    materials: Vec<String>,
    /// The grid: proportional gains, deg/s per g (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "0.25,0.5,1,2", value_parser = super::numbers::positive)]
    kp: Vec<f64>,
    /// Derivative gains, deg/s per g/s.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,2,4", value_parser = super::numbers::non_negative)]
    kd: Vec<f64>,
    /// Approach rates (the least tilt rate while no flow is seen), deg/s.
    #[arg(long, value_delimiter = ',', default_value = "5,10", value_parser = super::numbers::positive)]
    approach_rate: Vec<f64>,
    /// Largest tilt rates, deg/s.
    #[arg(long, value_delimiter = ',', default_value = "20", value_parser = super::numbers::positive)]
    max_rate: Vec<f64>,
}

#[derive(Debug, clap::Args)]
struct GainArgs {
    /// PD proportional gain, deg/s per g of error (default: the tuned one).
    #[arg(long, value_parser = super::numbers::positive)]
    kp: Option<f64>,
    /// PD derivative gain, deg/s per g/s of error rate.
    #[arg(long, value_parser = super::numbers::non_negative)]
    kd: Option<f64>,
    /// Largest tilt rate the PD controller commands, deg/s.
    #[arg(long, value_parser = super::numbers::positive)]
    max_rate: Option<f64>,
    /// Smallest tilt rate of PD while no flow is seen, deg/s.
    #[arg(long, value_parser = super::numbers::positive)]
    approach_rate: Option<f64>,
}

impl GainArgs {
    fn gains(&self) -> PdGains {
        let d = PdGains::default();
        PdGains {
            kp_deg_per_s_per_g: self.kp.unwrap_or(d.kp_deg_per_s_per_g),
            kd_deg_per_g: self.kd.unwrap_or(d.kd_deg_per_g),
            max_rate_deg_per_s: self.max_rate.unwrap_or(d.max_rate_deg_per_s),
            approach_rate_deg_per_s: self.approach_rate.unwrap_or(d.approach_rate_deg_per_s),
            ..d
        }
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Format {
    Markdown,
    Json,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let library = ProfileLibrary::builtin().map_err(|d| anyhow::anyhow!("{d}"))?;
    let runtime = tokio::runtime::Builder::new_current_thread().build()?;
    match args.what {
        What::Baseline(a) => runtime.block_on(baseline(&library, a)),
        What::TunePd(a) => runtime.block_on(tune(&library, a)),
        What::Table1(a) => super::experiments::run(Some(Experiment::Table1), a),
        What::Table2(a) => super::experiments::run(Some(Experiment::Table2), a),
        What::Fig5(a) => super::experiments::run(Some(Experiment::Fig5), a),
        What::Fig7(a) => super::experiments::run(Some(Experiment::Fig7), a),
        What::Fig8(a) => super::experiments::run(Some(Experiment::Fig8), a),
        What::Frontier(a) => super::experiments::run(Some(Experiment::Frontier), a),
        What::All(a) => super::experiments::run(None, a),
    }
}

/// Runs `trials` under one controller: PD with `gains`, or the demonstrator seeded by each
/// trial's seed (so every trial can be rerun alone).
async fn evaluate(
    library: &ProfileLibrary,
    trials: &[Trial],
    which: Which,
    gains: PdGains,
    weights: Option<&Path>,
) -> anyhow::Result<Vec<TrialResult>> {
    let dir = weights.map_or_else(default_weights_dir, Path::to_path_buf);
    // The learned policies are loaded once; each trial gets a fresh controller over them.
    let policies = match which {
        Which::Bc | Which::BcVanilla => {
            let variant =
                if which == Which::Bc { PolicyVariant::Weighted } else { PolicyVariant::Vanilla };
            Some(Arc::new(
                LearnedPolicies::load(&dir, variant).map_err(|e| anyhow::anyhow!("{e}"))?,
            ))
        }
        Which::Pd | Which::Teleop => None,
    };
    let make = move |trial: &Trial| -> Box<dyn Controller> {
        match (which, &policies) {
            (Which::Bc | Which::BcVanilla, Some(p)) => {
                Box::new(BcController::with_policies(p.clone(), &dir, trial.seed))
            }
            (Which::Teleop, _) => Box::new(TeleopController::shaking(trial.seed)),
            _ => Box::new(PdController::new(gains)),
        }
    };
    run_trials(library, trials, &SimConfig::default(), ExecutorConfig::default(), &make)
        .await
        .context("evaluation failed")
}

const BUDGET_RULE: &str = "15 s of pouring up to 30 g, plus 0.25 s a gram above";

async fn baseline(library: &ProfileLibrary, args: BaselineArgs) -> anyhow::Result<ExitCode> {
    let gains = args.gains.gains();
    let which = if args.controller.is_empty() {
        vec![Which::Pd, Which::Teleop]
    } else {
        args.controller.clone()
    };
    let trials = baseline_trials(args.trials, args.seed);
    let mut runs = Vec::new();
    for &w in &which {
        runs.push((w, evaluate(library, &trials, w, gains, args.weights.as_deref()).await?));
    }
    let report = match args.format {
        Format::Json => {
            let out = serde_json::json!({
                "protocol": "table-1-in-distribution",
                "budget": BUDGET_RULE,
                "gains": gains,
                "seed": args.seed,
                "controllers": runs.iter().map(|(w, results)| {
                    let (liquids, granules) = summarize_by_kind(results);
                    serde_json::json!({
                        "controller": w.name(),
                        "liquids": liquids,
                        "granules": granules,
                        "cells": cells(results),
                        "trials": results,
                    })
                }).collect::<Vec<_>>(),
            });
            serde_json::to_string_pretty(&out)?
        }
        Format::Markdown => markdown(&args, gains, &runs),
    };
    println!("{report}");
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write(dir, "baseline.md", &markdown(&args, gains, &runs))?;
        let sweep =
            sweep(library, &trials, &which, gains, &args.sweep, args.weights.as_deref()).await?;
        write(dir, "frontier.md", &sweep_markdown(&args, &sweep))?;
        write(dir, "frontier.svg", &sweep_svg(&sweep)?)?;
        eprintln!("wrote {} (baseline.md, frontier.md, frontier.svg)", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn write(dir: &Path, name: &str, text: &str) -> anyhow::Result<()> {
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn markdown(args: &BaselineArgs, gains: PdGains, runs: &[(Which, Vec<TrialResult>)]) -> String {
    let mut out = format!(
        "Baselines on the simulator: container A, {} trials per material and target \
         (10/20/30 g), seed {}, time budget {BUDGET_RULE}\n",
        args.trials, args.seed
    );
    out += &format!(
        "PD gains: kp {} deg/s per g, kd {} deg/s per g/s, max rate {} deg/s, approach rate {} deg/s\n\n",
        gains.kp_deg_per_s_per_g,
        gains.kd_deg_per_g,
        gains.max_rate_deg_per_s,
        gains.approach_rate_deg_per_s
    );
    out += "| controller | group | trials | MAE g | Succ@1g | over g | under g | max g | paper MAE | paper over / under |\n";
    out += "|---|---|---|---|---|---|---|---|---|---|\n";
    for (w, results) in runs {
        let (liquids, granules) = summarize_by_kind(results);
        out += &group_row(w.name(), "liquids (water, honey)", liquids, "0.643", "0.643 / 0.000");
        out += &group_row(w.name(), "granules (coix)", granules, "7.984", "7.170 / 0.814");
    }
    out += "\n| controller | material | target g | MAE g | over g | under g | mean pour s | p90 pour s | spilled g | budget reached |\n";
    out += "|---|---|---|---|---|---|---|---|---|---|\n";
    for (w, results) in runs {
        for c in cells(results) {
            out += &format!(
                "| {} | {} | {:.0} | {:.3} | {:.3} | {:.3} | {:.1} | {:.1} | {:.3} | {}/{} |\n",
                w.name(),
                c.material,
                c.target_g,
                c.summary.mae_g,
                c.summary.overshoot_g,
                c.summary.undershoot_g,
                c.mean_pour_s,
                c.p90_pour_s,
                c.mean_spilled_g,
                c.budget_reached,
                c.summary.trials
            );
        }
    }
    if args.verbose {
        out += "\n| controller | material | target g | fill | budget s | final g | error g | pour s | spilled g | outcome |\n";
        out += "|---|---|---|---|---|---|---|---|---|---|\n";
        for (w, results) in runs {
            for r in results {
                out += &format!(
                    "| {} | {} | {:.0} | {:.0}% | {:.1} | {:.3} | {:+.3} | {:.1} | {:.3} | {:?} |\n",
                    w.name(),
                    r.trial.material,
                    r.trial.target_g,
                    100.0 * r.trial.fill_fraction,
                    r.trial.time_limit_s,
                    r.result.final_g,
                    r.result.signed_error_g,
                    r.result.pour_s,
                    r.spilled_g,
                    r.result.outcome
                );
            }
        }
    }
    out
}

fn group_row(
    controller: &str,
    group: &str,
    s: Option<Summary>,
    paper_mae: &str,
    paper_split: &str,
) -> String {
    match s {
        Some(s) => format!(
            "| {controller} | {group} | {} | {:.3} | {:.1}% | {:.3} | {:.3} | {:.3} | {paper_mae} | {paper_split} |\n",
            s.trials,
            s.mae_g,
            100.0 * s.success_at_1g,
            s.overshoot_g,
            s.undershoot_g,
            s.max_error_g
        ),
        None => String::new(),
    }
}

/// One point of the accuracy-speed frontier.
struct SweepPoint {
    controller: Which,
    budget_s: f64,
    liquids: Option<Summary>,
    granules: Option<Summary>,
    mean_pour_s: f64,
}

async fn sweep(
    library: &ProfileLibrary,
    trials: &[Trial],
    which: &[Which],
    gains: PdGains,
    budgets_s: &[f64],
    weights: Option<&Path>,
) -> anyhow::Result<Vec<SweepPoint>> {
    let mut points = Vec::new();
    for &w in which {
        for &budget_s in budgets_s {
            anyhow::ensure!(
                budget_s > 0.0 && budget_s <= budget::MAX_TIME_LIMIT_S,
                "a sweep budget must be more than 0 and at most {} s, found {budget_s}",
                budget::MAX_TIME_LIMIT_S
            );
            let results =
                evaluate(library, &with_budget(trials, budget_s), w, gains, weights).await?;
            let (liquids, granules) = summarize_by_kind(&results);
            let mean_pour_s =
                results.iter().map(|r| r.result.pour_s).sum::<f64>() / results.len().max(1) as f64;
            points.push(SweepPoint { controller: w, budget_s, liquids, granules, mean_pour_s });
        }
    }
    Ok(points)
}

fn sweep_markdown(args: &BaselineArgs, points: &[SweepPoint]) -> String {
    let mut out = format!(
        "Accuracy against the time budget: container A, water, honey and coix at 10/20/30 g, \
         {} trials per cell, seed {}; every pour held to the budget in the first column\n\n",
        args.trials, args.seed
    );
    out += "| controller | budget s | liquids MAE g | liquids over g | granules MAE g | granules over g | mean pour s |\n";
    out += "|---|---|---|---|---|---|---|\n";
    let f = |s: Option<Summary>, over: bool| {
        s.map_or("-".to_string(), |s| format!("{:.3}", if over { s.overshoot_g } else { s.mae_g }))
    };
    for p in points {
        out += &format!(
            "| {} | {:.0} | {} | {} | {} | {} | {:.1} |\n",
            p.controller.name(),
            p.budget_s,
            f(p.liquids, false),
            f(p.liquids, true),
            f(p.granules, false),
            f(p.granules, true),
            p.mean_pour_s
        );
    }
    out
}

fn sweep_svg(points: &[SweepPoint]) -> anyhow::Result<String> {
    let mut series = Vec::new();
    let mut controllers: Vec<Which> = points.iter().map(|p| p.controller).collect();
    controllers.dedup();
    for w in controllers {
        for (kind, pick) in [
            ("liquids", (|p: &SweepPoint| p.liquids) as fn(&SweepPoint) -> Option<Summary>),
            ("granules", |p: &SweepPoint| p.granules),
        ] {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.controller == w)
                .filter_map(|p| pick(p).map(|s| (p.budget_s, s.mae_g)))
                .collect();
            if !pts.is_empty() {
                series.push(Series { label: format!("{} {kind}", w.name()), points: pts });
            }
        }
    }
    let plot = LinePlot {
        title: "Accuracy against the time budget (container A)",
        x_label: "time budget per pour, s",
        y_label: "mean absolute error, g",
        width_px: 720,
        height_px: 440,
    };
    Ok(line_plot_svg(&plot, &series)?)
}

async fn tune(library: &ProfileLibrary, args: TuneArgs) -> anyhow::Result<ExitCode> {
    let all = baseline_trials(args.trials, args.seed);
    let trials = of_materials(&all, &args.materials).map_err(|missing| {
        anyhow::anyhow!(
            "--materials: '{missing}' is not a material of the tuning trials; \
             pick from water, honey, coix"
        )
    })?;
    let names = if args.materials.is_empty() {
        "water, honey, coix".to_string()
    } else {
        args.materials.join(", ")
    };
    println!(
        "PD gain search: container A, {names} at 10/20/30 g, {} trials per cell, seed {} (the \
         evaluation uses seed 1), time budget {BUDGET_RULE}\n",
        args.trials, args.seed
    );
    println!(
        "| kp | kd | approach rate | max rate | liquid MAE g | granule MAE g | mean MAE g | budget reached |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let grid = PdGrid {
        kp_deg_per_s_per_g: args.kp,
        kd_deg_per_g: args.kd,
        approach_rate_deg_per_s: args.approach_rate,
        max_rate_deg_per_s: args.max_rate,
    };
    let mae = |v: Option<f64>| v.map_or("-".to_string(), |g| format!("{g:.3}"));
    let mut scores = Vec::new();
    for gains in grid.settings() {
        let results = evaluate(library, &trials, Which::Pd, gains, None).await?;
        let score = GainScore::of(gains, &results);
        println!(
            "| {} | {} | {} | {} | {} | {} | {:.3} | {}/{} |",
            gains.kp_deg_per_s_per_g,
            gains.kd_deg_per_g,
            gains.approach_rate_deg_per_s,
            gains.max_rate_deg_per_s,
            mae(score.liquid_mae_g),
            mae(score.granule_mae_g),
            score.mean_mae_g(),
            score.budget_reached,
            score.pours
        );
        scores.push(score);
    }
    let describe = |s: &GainScore| {
        format!(
            "kp {} kd {} approach rate {} max rate {} (mean MAE {:.3} g, {}/{} on the budget)",
            s.gains.kp_deg_per_s_per_g,
            s.gains.kd_deg_per_g,
            s.gains.approach_rate_deg_per_s,
            s.gains.max_rate_deg_per_s,
            s.mean_mae_g(),
            s.budget_reached,
            s.pours
        )
    };
    match best_finishing(&scores) {
        Some(best) => {
            println!(
                "\nbest of those ending at most 1 pour in 10 on the budget: {}",
                describe(best)
            )
        }
        None => println!("\nno setting ends at most 1 pour in 10 on the budget"),
    }
    // The lowest error of any setting, for comparison: one that runs out of time scores
    // by stopping short, so it is not chosen.
    if let Some(lowest) = scores.iter().min_by(|a, b| a.mean_mae_g().total_cmp(&b.mean_mae_g())) {
        println!("lowest error of any setting: {}", describe(lowest));
    }
    Ok(ExitCode::SUCCESS)
}
