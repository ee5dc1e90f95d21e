//! Figures 5, 7 and 8 of the paper and the accuracy-speed frontier, as Markdown tables and
//! SVG plots (the shared plot layer, [`crate::records::plot`]).

use candle_core::Device;
use quama_models::demo::to_pour_frame;
use quama_models::qpm::{QpmBatch, QpmSample};

use super::tables::{json, unique_methods};
use super::{grid_trials, jobs, metrics, ExperimentError, Job, Method, Output, Run};
use crate::language::profile::ProfileLibrary;
use crate::records::plot::{line_plot_svg, LinePlot, Series};
use crate::run::control::learned::{pose_f32, LoadedQpm};
use crate::run::eval::{baseline_trials, with_budget};
use crate::run::executor::TickRecord;

fn plot(title: &str, x: &str, y: &str, series: &[Series]) -> Result<String, ExperimentError> {
    let p = LinePlot { title, x_label: x, y_label: y, width_px: 720, height_px: 420 };
    Ok(line_plot_svg(&p, series)?)
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Fig. 5's targets: 10 to 50 g in steps of 5.
pub fn fig5_targets(quick: bool) -> Vec<f64> {
    if quick {
        vec![10.0, 25.0, 40.0, 50.0]
    } else {
        (2..=10).map(|i| 5.0 * f64::from(i)).collect()
    }
}

/// Fig. 5: water, honey and coix from container A at each target, `reps` each.
pub fn fig5_jobs(
    library: &ProfileLibrary,
    methods: &[Method],
    targets_g: &[f64],
    reps: usize,
    seed: u64,
) -> Result<Vec<Job>, ExperimentError> {
    let trials = grid_trials(
        library,
        &strings(&["A"]),
        &strings(&["water", "honey", "coix"]),
        targets_g,
        reps,
        seed,
    )?;
    Ok(jobs(methods, &trials))
}

fn role(t: f64) -> &'static str {
    if [10.0, 20.0, 30.0].contains(&t) {
        "ID"
    } else if t < 30.0 {
        "interp."
    } else {
        "extrap."
    }
}

/// Fig. 5: final error against target, per controller.
pub fn fig5(runs: &[Run], targets_g: &[f64], reps: usize) -> Result<Vec<Output>, ExperimentError> {
    let methods = unique_methods(runs);
    let mut md = format!(
        "# Fig. 5 (simulator): error against target quantity\n\nContainer A; water, honey \
         and coix; {reps} pour(s) per material and target; MAE (g). 10, 20, 30 g are in \
         distribution, 15 and 25 g interpolation, 35 to 50 g extrapolation.\n\n| target g | role |"
    );
    for m in &methods {
        md += &format!(" {} |", m.label());
    }
    md += "\n|---|---|";
    md += &"---|".repeat(methods.len());
    md += "\n";
    let mut series: Vec<Series> =
        methods.iter().map(|m| Series { label: m.label().into(), points: vec![] }).collect();
    for &t in targets_g {
        md += &format!("| {t} | {} |", role(t));
        for (i, &m) in methods.iter().enumerate() {
            let x = metrics(runs.iter().filter(|r| r.method == m && r.result.trial.target_g == t));
            match x {
                Some(x) => {
                    md += &format!(" {:.3} |", x.summary.mae_g);
                    series[i].points.push((t, x.summary.mae_g));
                }
                None => md += " - |",
            }
        }
        md += "\n";
    }
    let svg = plot("Error against target quantity", "target (g)", "MAE (g)", &series)?;
    Ok(vec![
        Output::new("fig5.md", md),
        Output::new("fig5.svg", svg),
        Output::new("fig5.json", json(runs)?),
    ])
}

/// One recorded pour as QPM windows (what the controller saw and commanded), the actions in
/// the pour frame of its first tick, as the QPM was trained. A shaken pour's commands are
/// held at that tick's height, as the controller showed them to the QPM
/// (`control::shake::without_shake`).
fn windows(run: &Run, horizon_cfg: &quama_models::qpm::QpmConfig, shaken: bool) -> Vec<QpmSample> {
    let q: Vec<f32> = run.ticks.iter().map(|t| t.quantity_g as f32).collect();
    let Some(origin) = run.ticks.first().map(|t| pose_f32(&t.pose)) else { return Vec::new() };
    let command = |t: &TickRecord| to_pour_frame(&pose_f32(&t.action.unwrap_or(t.pose)), &origin);
    let held_z_mm = (shaken && run.result.granular).then(|| command(&run.ticks[0])[2]);
    let a: Vec<[f32; 6]> = run
        .ticks
        .iter()
        .map(|t| {
            let mut a = command(t);
            a[2] = held_z_mm.unwrap_or(a[2]);
            a
        })
        .collect();
    QpmSample::windows(&q, &a, run.result.trial.target_g as f32, horizon_cfg).unwrap_or_default()
}

/// Mean absolute K-step prediction error of `qpm` over `samples`, grams.
fn k_step_error_g(qpm: &LoadedQpm, samples: &[QpmSample]) -> Result<Option<f64>, ExperimentError> {
    if samples.is_empty() {
        return Ok(None);
    }
    let model = |e: candle_core::Error| ExperimentError::Invalid(format!("QPM: {e}"));
    let mut total = 0.0;
    for chunk in samples.chunks(512) {
        let batch = QpmBatch::from_samples(chunk, &Device::Cpu)
            .map_err(|e| ExperimentError::Invalid(e.to_string()))?;
        let pred =
            qpm.qpm.predict_quantity_g(&batch).and_then(|t| t.to_vec2::<f32>()).map_err(model)?;
        for (row, s) in pred.iter().zip(chunk) {
            let (Some(p), Some(dq)) = (row.last(), s.future_dq_g.last()) else { continue };
            total += f64::from((p - (s.q_now_g + dq)).abs());
        }
    }
    Ok(Some(total / samples.len() as f64))
}

/// Fig. 7: QPM prediction error, delta against absolute, by target, on QuaMa's own pours
/// (the paper records online rollouts of its method, then evaluates both QPMs on them).
pub fn fig7(
    runs: &[Run],
    delta: &LoadedQpm,
    absolute: &LoadedQpm,
    targets_g: &[f64],
    shaken: bool,
) -> Result<Vec<Output>, ExperimentError> {
    let cfg = delta.qpm.config().clone();
    let mut md = "# Fig. 7 (simulator): QPM prediction error, delta against absolute\n\n\
         QuaMa's pours (container A; water, honey, coix) at each target; every window of \
         every pour; mean |q_hat(t+K) - q(t+K)| (g), K = 8 ticks ahead.\n\n\
         | target g | role | windows | delta g | absolute g |\n|---|---|---|---|---|\n"
        .to_string();
    let mut series = vec![
        Series { label: "delta QPM".into(), points: vec![] },
        Series { label: "absolute QPM".into(), points: vec![] },
    ];
    for &t in targets_g {
        let samples: Vec<QpmSample> = runs
            .iter()
            .filter(|r| r.result.trial.target_g == t)
            .flat_map(|r| windows(r, &cfg, shaken))
            .collect();
        let d = k_step_error_g(delta, &samples)?;
        let a = k_step_error_g(absolute, &samples)?;
        let fmt = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
        md += &format!("| {t} | {} | {} | {} | {} |\n", role(t), samples.len(), fmt(d), fmt(a));
        if let Some(d) = d {
            series[0].points.push((t, d));
        }
        if let Some(a) = a {
            series[1].points.push((t, a));
        }
    }
    let svg = plot("QPM prediction error by target", "target (g)", "K-step error (g)", &series)?;
    Ok(vec![Output::new("fig7.md", md), Output::new("fig7.svg", svg)])
}

/// Fig. 8: weighted against vanilla BC at 20 g on water and coix, `reps` pours each.
pub fn fig8_jobs(
    library: &ProfileLibrary,
    reps: usize,
    seed: u64,
) -> Result<Vec<Job>, ExperimentError> {
    let trials =
        grid_trials(library, &strings(&["A"]), &strings(&["water", "coix"]), &[20.0], reps, seed)?;
    Ok(jobs(&[Method::Bc, Method::BcVanilla], &trials))
}

/// Fig. 8: the commanded tilt against the poured quantity for the first pour of each
/// variant and material, and where each variant starts to take the tilt back.
pub fn fig8(runs: &[Run]) -> Result<Vec<Output>, ExperimentError> {
    let mut md = "# Fig. 8 (simulator): weighted against vanilla BC at 20 g\n\n\
         Container A. \"Back-off at\" is the quantity when the commanded tilt first falls 2 deg \
         below its running peak (the start of the stopping action), mean over pours; \"stop at\" \
         the quantity read when the pour ended.\n\n\
         | policy | material | pours | MAE g | over / under g | back-off at g | stop at g |\n|---|---|---|---|---|---|---|\n"
        .to_string();
    let mut series = Vec::new();
    for method in [Method::Bc, Method::BcVanilla] {
        for material in ["water", "coix"] {
            let sel: Vec<&Run> = runs
                .iter()
                .filter(|r| r.method == method && r.result.trial.material == material)
                .collect();
            let Some(m) = metrics(sel.iter().copied()) else { continue };
            let backoffs: Vec<f64> = sel.iter().filter_map(|r| back_off_g(r)).collect();
            let stops: Vec<f64> =
                sel.iter().filter_map(|r| r.ticks.last().map(|t| t.quantity_g)).collect();
            let mean = |v: &[f64]| {
                if v.is_empty() {
                    "-".to_string()
                } else {
                    format!("{:.2}", v.iter().sum::<f64>() / v.len() as f64)
                }
            };
            md += &format!(
                "| {} | {material} | {} | {:.3} | {:.3} / {:.3} | {} | {} |\n",
                method.label(),
                m.summary.trials,
                m.summary.mae_g,
                m.summary.overshoot_g,
                m.summary.undershoot_g,
                mean(&backoffs),
                mean(&stops)
            );
            if let Some(first) = sel.first() {
                let points = first
                    .ticks
                    .iter()
                    .map(|t| (t.quantity_g, t.action.unwrap_or(t.pose).roll_deg))
                    .collect();
                series.push(Series { label: format!("{} {material}", method.label()), points });
            }
        }
    }
    let svg = plot(
        "Action against quantity, target 20 g",
        "quantity (g)",
        "commanded tilt (deg)",
        &series,
    )?;
    Ok(vec![Output::new("fig8.md", md), Output::new("fig8.svg", svg)])
}

/// The quantity when the commanded tilt first falls 2 deg below its running peak.
fn back_off_g(run: &Run) -> Option<f64> {
    let mut peak = f64::MIN;
    for t in &run.ticks {
        let roll = t.action.unwrap_or(t.pose).roll_deg;
        peak = peak.max(roll);
        if peak > 5.0 && roll < peak - 2.0 {
            return Some(t.quantity_g);
        }
    }
    None
}

/// The frontier's controllers.
pub const FRONTIER_METHODS: [Method; 4] = [Method::Pd, Method::Teleop, Method::Bc, Method::Quama];

/// The frontier: Table I's trials under each budget.
pub fn frontier_jobs(
    methods: &[Method],
    budgets_s: &[f64],
    per_cell: usize,
    seed: u64,
) -> Vec<Job> {
    let trials = baseline_trials(per_cell, seed);
    budgets_s.iter().flat_map(|&b| jobs(methods, &with_budget(&trials, b))).collect()
}

/// Error against time budget per controller.
pub fn frontier(
    runs: &[Run],
    budgets_s: &[f64],
    per_cell: usize,
) -> Result<Vec<Output>, ExperimentError> {
    let methods = unique_methods(runs);
    let mut md = format!(
        "# Accuracy against time budget (simulator)\n\nTable I's trials (container A; water, \
         honey, coix; 10/20/30 g; {per_cell} per cell) with every pour's budget set to each \
         value. MAE (g) over all pours / mean pour time (s).\n\n| budget s |"
    );
    for m in &methods {
        md += &format!(" {} |", m.label());
    }
    md += "\n|---|";
    md += &"---|".repeat(methods.len());
    md += "\n";
    let mut series: Vec<Series> =
        methods.iter().map(|m| Series { label: m.label().into(), points: vec![] }).collect();
    for &b in budgets_s {
        md += &format!("| {b} |");
        for (i, &m) in methods.iter().enumerate() {
            match metrics(runs.iter().filter(|r| r.method == m && r.result.trial.time_limit_s == b))
            {
                Some(x) => {
                    md += &format!(" {:.3} / {:.1} |", x.summary.mae_g, x.mean_pour_s);
                    series[i].points.push((b, x.summary.mae_g));
                }
                None => md += " - |",
            }
        }
        md += "\n";
    }
    let svg = plot("Error against time budget", "time budget (s)", "MAE (g)", &series)?;
    Ok(vec![Output::new("frontier.md", md), Output::new("frontier.svg", svg)])
}
