//! `quama-dose eval table1|table2|fig5|fig7|fig8|frontier|all`: the paper's experiments on
//! the simulator, seeded, one pour per core at a time, each pour at the protocol's time
//! budget, written as Markdown tables, SVG plots and JSON into `--out DIR`. `--quick` runs a
//! reduced version of each (what CI runs).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use quama_engine::run::control::learned::default_weights_dir;
use quama_engine::run::experiments::figures::{self, FRONTIER_METHODS};
use quama_engine::run::experiments::tables::{self, TABLE1_METHODS};
use quama_engine::run::experiments::{
    run_jobs, Job, Method, Models, Output, Runner, TABLE2_CONTAINERS, TABLE2_GRANULES,
    TABLE2_LIQUIDS,
};
use quama_engine::ProfileLibrary;

#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// Where the tables, plots and JSON go.
    #[arg(long, value_name = "DIR", default_value = "eval-out")]
    out: PathBuf,
    /// A reduced version (fewer trials, targets and cells): minutes instead of tens.
    #[arg(long)]
    quick: bool,
    /// Seed of the trial set (fill levels, simulator noise, controllers' sampling).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The learned controllers' weights folder (default: the repository's models/weights).
    #[arg(long, value_name = "DIR")]
    weights: Option<PathBuf>,
    /// Pours run at once (one per core).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Trials per cell (default: the experiment's own, smaller with --quick).
    #[arg(long)]
    trials: Option<usize>,
    /// Extra material and container profiles (Table II's unseen ones).
    #[arg(long, value_name = "DIR")]
    profiles: Option<PathBuf>,
}

#[derive(Debug, Clone, clap::Args)]
pub struct Table2Args {
    #[command(flatten)]
    common: Common,
    /// Containers (default A to F).
    #[arg(long, value_delimiter = ',')]
    containers: Vec<String>,
    /// Materials (default the paper's 7 liquids and 7 granules; `table1`: some of water,
    /// honey and coix, the same trials as in the whole table).
    #[arg(long, value_delimiter = ',')]
    materials: Vec<String>,
}

/// Which experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Experiment {
    Table1,
    Table2,
    Fig5,
    Fig7,
    Fig8,
    Frontier,
}

const ALL: [Experiment; 6] = [
    Experiment::Table1,
    Experiment::Fig5,
    Experiment::Fig7,
    Experiment::Fig8,
    Experiment::Frontier,
    Experiment::Table2,
];

impl Experiment {
    fn name(self) -> &'static str {
        match self {
            Experiment::Table1 => "table1",
            Experiment::Table2 => "table2",
            Experiment::Fig5 => "fig5",
            Experiment::Fig7 => "fig7",
            Experiment::Fig8 => "fig8",
            Experiment::Frontier => "frontier",
        }
    }
}

/// Runs one experiment, or all of them (`None`).
pub fn run(which: Option<Experiment>, args: Table2Args) -> anyhow::Result<ExitCode> {
    let c = &args.common;
    let mut library = ProfileLibrary::builtin().map_err(|d| anyhow::anyhow!("{d}"))?;
    if let Some(dir) = &c.profiles {
        library = library.with_dir(dir).map_err(|d| anyhow::anyhow!("{d}"))?;
    }
    std::fs::create_dir_all(&c.out)
        .with_context(|| format!("cannot create {}", c.out.display()))?;
    let weights = c.weights.clone().unwrap_or_else(default_weights_dir);
    let list: Vec<Experiment> = which.map_or(ALL.to_vec(), |w| vec![w]);
    let all_methods = [Method::Pd, Method::Teleop, Method::Bc, Method::BcVanilla, Method::Quama];
    let models = Models::load(&weights, &all_methods)
        .with_context(|| format!("loading the models from {}", weights.display()))?;
    let started = Instant::now();
    for e in list {
        let t0 = Instant::now();
        let written = run_one(e, &args, &library, &models)?;
        eprintln!(
            "{}: {:.0} s, wrote {} in {}",
            e.name(),
            t0.elapsed().as_secs_f64(),
            written.join(", "),
            c.out.display()
        );
    }
    eprintln!("eval done in {:.0} s", started.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

fn run_one(
    e: Experiment,
    args: &Table2Args,
    library: &ProfileLibrary,
    models: &Models,
) -> anyhow::Result<Vec<String>> {
    let c = &args.common;
    let q = c.quick;
    let trials = |full: usize, quick: usize| c.trials.unwrap_or(if q { quick } else { full });
    let progress = |done: usize, total: usize| {
        if done.is_multiple_of(20) || done == total {
            eprintln!("  {} {done}/{total}", e.name());
        }
    };
    let runner = Runner {
        library,
        models,
        threads: c.threads,
        planning_clock: Some(crate::planning_clock()),
        progress: &progress,
    };
    let go = |jobs: Vec<Job>| run_jobs(&runner, &jobs).context("evaluation failed");
    let outputs: Vec<Output> = match e {
        Experiment::Table1 => {
            let n = trials(10, 2);
            let jobs = tables::table1_jobs(&TABLE1_METHODS, n, c.seed, &args.materials)?;
            let runs = go(jobs)?;
            tables::table1(&runs, n, c.seed)?
        }
        Experiment::Table2 => {
            let pick = |given: &[String], full: Vec<String>, quick: Vec<String>| {
                if !given.is_empty() {
                    given.to_vec()
                } else if q {
                    quick
                } else {
                    full
                }
            };
            let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
            let containers = pick(&args.containers, s(&TABLE2_CONTAINERS), s(&["B", "D", "F"]));
            let all: Vec<&str> = TABLE2_LIQUIDS.iter().chain(&TABLE2_GRANULES).copied().collect();
            let materials =
                pick(&args.materials, s(&all), s(&["milk", "oil", "red-beans", "peanuts"]));
            let targets: Vec<f64> = if q { vec![15.0, 40.0] } else { vec![20.0, 15.0, 40.0] };
            let reps = trials(3, 1);
            let jobs =
                tables::table2_jobs(library, &containers, &materials, &targets, reps, c.seed)?;
            let runs = go(jobs)?;
            tables::table2(library, &runs, &containers, &materials, &targets, reps, c.seed)?
        }
        Experiment::Fig5 => {
            let targets = figures::fig5_targets(q);
            let reps = trials(2, 1);
            let jobs = figures::fig5_jobs(library, &TABLE1_METHODS, &targets, reps, c.seed)?;
            figures::fig5(&go(jobs)?, &targets, reps)?
        }
        Experiment::Fig7 => {
            let targets = figures::fig5_targets(q);
            let jobs =
                figures::fig5_jobs(library, &[Method::Quama], &targets, trials(2, 1), c.seed)?;
            let (delta, absolute) = models.qpms()?;
            let shaken = models.granule_shake().is_some();
            figures::fig7(&go(jobs)?, &delta, &absolute, &targets, shaken)?
        }
        Experiment::Fig8 => {
            figures::fig8(&go(figures::fig8_jobs(library, trials(5, 2), c.seed)?)?)?
        }
        Experiment::Frontier => {
            let budgets: Vec<f64> =
                if q { vec![5.0, 15.0] } else { vec![5.0, 10.0, 15.0, 20.0, 30.0] };
            let n = trials(3, 1);
            let runs = go(figures::frontier_jobs(&FRONTIER_METHODS, &budgets, n, c.seed))?;
            figures::frontier(&runs, &budgets, n)?
        }
    };
    outputs.iter().map(|o| write(&c.out, o)).collect()
}

fn write(dir: &Path, o: &Output) -> anyhow::Result<String> {
    let path = dir.join(&o.name);
    std::fs::write(&path, &o.text).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(o.name.clone())
}
