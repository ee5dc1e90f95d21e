//! `quama-dose eval`: the paper's evaluation protocol on the simulator.
//!
//! `eval baseline` runs Table I's in-distribution protocol (container A; water, honey,
//! coix; 10/20/30 g; random fill levels) under a controller and prints the metrics beside
//! the paper's; `eval tune-pd` grid-searches the PD gains on trials seeded apart from the
//! evaluation's, which is how the PD default was chosen.

use std::process::ExitCode;

use anyhow::Context;
use quama_engine::records::metrics::Summary;
use quama_engine::run::control::pd::{PdController, PdGains};
use quama_engine::run::control::Controller;
use quama_engine::run::eval::{baseline_trials, run_trials, summarize_by_kind, TrialResult};
use quama_engine::run::executor::ExecutorConfig;
use quama_engine::ProfileLibrary;
use quama_sim::SimConfig;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Table I's in-distribution protocol under the PD baseline.
    Baseline(BaselineArgs),
    /// Grid search of the PD gains on tuning trials (seeded apart from `baseline`'s).
    TunePd(TuneArgs),
}

#[derive(Debug, clap::Args)]
struct BaselineArgs {
    /// Trials per material and target.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Seed of the trial set (fill levels, simulator noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    gains: GainArgs,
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
    #[arg(long, default_value_t = 1000)]
    seed: u64,
}

#[derive(Debug, clap::Args)]
struct GainArgs {
    /// PD proportional gain, deg/s per g of error (default: the tuned one).
    #[arg(long)]
    kp: Option<f64>,
    /// PD derivative gain, deg/s per g/s of error rate.
    #[arg(long)]
    kd: Option<f64>,
    /// Largest tilt rate the PD controller commands, deg/s.
    #[arg(long)]
    max_rate: Option<f64>,
}

impl GainArgs {
    fn gains(&self) -> PdGains {
        let d = PdGains::default();
        PdGains {
            kp_deg_per_s_per_g: self.kp.unwrap_or(d.kp_deg_per_s_per_g),
            kd_deg_per_g: self.kd.unwrap_or(d.kd_deg_per_g),
            max_rate_deg_per_s: self.max_rate.unwrap_or(d.max_rate_deg_per_s),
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
    }
}

async fn evaluate(
    library: &ProfileLibrary,
    per_cell: usize,
    seed: u64,
    gains: PdGains,
) -> anyhow::Result<Vec<TrialResult>> {
    let trials = baseline_trials(per_cell, seed);
    let make = move || -> Box<dyn Controller> { Box::new(PdController::new(gains)) };
    run_trials(library, &trials, &SimConfig::default(), ExecutorConfig::default(), &make)
        .await
        .context("evaluation failed")
}

async fn baseline(library: &ProfileLibrary, args: BaselineArgs) -> anyhow::Result<ExitCode> {
    let gains = args.gains.gains();
    let results = evaluate(library, args.trials, args.seed, gains).await?;
    let (liquids, granules) = summarize_by_kind(&results);
    match args.format {
        Format::Json => {
            let out = serde_json::json!({
                "protocol": "table-1-in-distribution",
                "controller": "pd",
                "gains": gains,
                "seed": args.seed,
                "liquids": liquids,
                "granules": granules,
                "trials": results,
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
        }
        Format::Markdown => {
            println!(
                "PD baseline on the simulator: container A, {} trials per material and target \
                 (10/20/30 g), seed {}",
                args.trials, args.seed
            );
            println!(
                "gains: kp {} deg/s per g, kd {} deg/s per g/s, max rate {} deg/s\n",
                gains.kp_deg_per_s_per_g, gains.kd_deg_per_g, gains.max_rate_deg_per_s
            );
            println!("| group | trials | MAE g | Succ@1g | over g | under g | max g | paper MAE | paper over / under |");
            println!("|---|---|---|---|---|---|---|---|---|");
            print_row("liquids (water, honey)", liquids, "0.643", "0.643 / 0.000");
            print_row("granules (coix)", granules, "7.984", "7.170 / 0.814");
            println!();
            println!("| material | target g | MAE g | over g | under g | mean pour s |");
            println!("|---|---|---|---|---|---|");
            for material in ["water", "honey", "coix"] {
                for target in [10.0, 20.0, 30.0] {
                    let cell: Vec<&TrialResult> = results
                        .iter()
                        .filter(|r| r.trial.material == material && r.trial.target_g == target)
                        .collect();
                    let errors: Vec<f64> = cell.iter().map(|r| r.result.signed_error_g).collect();
                    if let Some(s) = Summary::of_signed_errors(&errors) {
                        let pour_s =
                            cell.iter().map(|r| r.result.pour_s).sum::<f64>() / cell.len() as f64;
                        println!(
                            "| {material} | {target:.0} | {:.3} | {:.3} | {:.3} | {pour_s:.1} |",
                            s.mae_g, s.overshoot_g, s.undershoot_g
                        );
                    }
                }
            }
            if args.verbose {
                println!("\n| material | target g | fill | final g | error g | pour s | outcome |");
                println!("|---|---|---|---|---|---|---|");
                for r in &results {
                    println!(
                        "| {} | {:.0} | {:.0}% | {:.3} | {:+.3} | {:.1} | {:?} |",
                        r.trial.material,
                        r.trial.target_g,
                        100.0 * r.trial.fill_fraction,
                        r.result.final_g,
                        r.result.signed_error_g,
                        r.result.pour_s,
                        r.result.outcome
                    );
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_row(group: &str, s: Option<Summary>, paper_mae: &str, paper_split: &str) {
    if let Some(s) = s {
        println!(
            "| {group} | {} | {:.3} | {:.1}% | {:.3} | {:.3} | {:.3} | {paper_mae} | {paper_split} |",
            s.trials,
            s.mae_g,
            100.0 * s.success_at_1g,
            s.overshoot_g,
            s.undershoot_g,
            s.max_error_g
        );
    }
}

async fn tune(library: &ProfileLibrary, args: TuneArgs) -> anyhow::Result<ExitCode> {
    println!("| kp | kd | max rate | liquid MAE g | granule MAE g | mean MAE g |");
    println!("|---|---|---|---|---|---|");
    let mut best: Option<(f64, PdGains)> = None;
    for kp in [0.5, 1.0, 2.0, 4.0] {
        for kd in [0.0, 0.5, 1.0, 2.0] {
            for max_rate in [10.0, 20.0, 40.0] {
                let gains = PdGains {
                    kp_deg_per_s_per_g: kp,
                    kd_deg_per_g: kd,
                    max_rate_deg_per_s: max_rate,
                };
                let results = evaluate(library, args.trials, args.seed, gains).await?;
                let (l, g) = summarize_by_kind(&results);
                let (l, g) = (l.map_or(f64::NAN, |s| s.mae_g), g.map_or(f64::NAN, |s| s.mae_g));
                let mean = (l + g) / 2.0;
                println!("| {kp} | {kd} | {max_rate} | {l:.3} | {g:.3} | {mean:.3} |");
                if best.is_none_or(|(b, _)| mean < b) {
                    best = Some((mean, gains));
                }
            }
        }
    }
    if let Some((mae, gains)) = best {
        println!(
            "\nbest: kp {} kd {} max rate {} (mean MAE {mae:.3} g)",
            gains.kp_deg_per_s_per_g, gains.kd_deg_per_g, gains.max_rate_deg_per_s
        );
    }
    Ok(ExitCode::SUCCESS)
}
