//! Tables I and II of the paper, measured on the simulator.

use std::collections::BTreeSet;

use super::{grid_trials, jobs, metrics, ExperimentError, Job, Method, Metrics, Output, Run};
use crate::language::profile::ProfileLibrary;
use crate::run::eval::{baseline_trials, Trial, BASELINE_MATERIALS};

/// Table I's controllers.
pub const TABLE1_METHODS: [Method; 3] = [Method::Pd, Method::Bc, Method::Quama];

/// The paper's Table I: (method, liquids MAE, Succ@1g, over, under, granules MAE, Succ@1g,
/// over, under).
const PAPER_TABLE1: [(Method, [f64; 8]); 3] = [
    (Method::Pd, [0.643, 71.4, 0.643, 0.000, 7.984, 0.0, 7.170, 0.814]),
    (Method::Bc, [0.508, 87.5, 0.255, 0.253, 1.075, 52.5, 0.785, 0.290]),
    (Method::Quama, [0.170, 100.0, 0.095, 0.075, 0.248, 100.0, 0.080, 0.168]),
];

/// Table I's pours: container A; water, honey, coix; 10, 20, 30 g; `per_cell` each. Given
/// `materials`, only theirs: the same trials (fills and seeds) as in the whole table.
pub fn table1_jobs(
    methods: &[Method],
    per_cell: usize,
    seed: u64,
    materials: &[String],
) -> Result<Vec<Job>, ExperimentError> {
    if let Some(m) = materials.iter().find(|m| !BASELINE_MATERIALS.contains(&m.as_str())) {
        return Err(ExperimentError::Invalid(format!(
            "Table I pours {}; it has no `{m}` (Table II takes any material)",
            BASELINE_MATERIALS.join(", ")
        )));
    }
    let trials: Vec<Trial> = baseline_trials(per_cell, seed)
        .into_iter()
        .filter(|t| materials.is_empty() || materials.contains(&t.material))
        .collect();
    Ok(jobs(methods, &trials))
}

fn group_row(method: Method, group: &str, m: Option<Metrics>, paper: Option<[f64; 4]>) -> String {
    let Some(m) = m else { return String::new() };
    let s = &m.summary;
    let paper = paper.map_or("-".to_string(), |p| {
        format!("{:.3} / {:.1}% / {:.3} / {:.3}", p[0], p[1], p[2], p[3])
    });
    format!(
        "| {} | {group} | {} | {:.3} | {:.1}% | {:.3} / {:.3} | {:.3} | {:.1} | {:.3} | {} | {} | {paper} |\n",
        method.label(),
        s.trials,
        s.mae_g,
        100.0 * s.success_at_1g,
        s.overshoot_g,
        s.undershoot_g,
        s.max_error_g,
        m.mean_pour_s,
        m.mean_spilled_g,
        m.budget_reached,
        m.late_ticks,
    )
}

/// Table I as Markdown (and the runs as JSON).
pub fn table1(runs: &[Run], per_cell: usize, seed: u64) -> Result<Vec<Output>, ExperimentError> {
    let mut md = format!(
        "# Table I (simulator): in-distribution, container A\n\n\
         Water and honey (liquids), coix (granules); targets 10, 20, 30 g; {per_cell} trials \
         per material and target; seed {seed}; every pour at the protocol's time budget \
         (15 s up to 30 g); an aborted pour judged by what landed. Paper columns: MAE / \
         Succ@1g / over / under on the real robot.\n\n\
         | method | group | trials | MAE g | Succ@1g | over / under g | max g | mean pour s | spilled g | budget reached | late ticks | paper |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let methods: Vec<Method> = unique_methods(runs);
    for &method in &methods {
        let paper = PAPER_TABLE1.iter().find(|(m, _)| *m == method).map(|(_, p)| *p);
        let of = |granular: bool| {
            metrics(runs.iter().filter(|r| r.method == method && r.result.granular == granular))
        };
        md += &group_row(method, "liquids", of(false), paper.map(|p| [p[0], p[1], p[2], p[3]]));
        md += &group_row(method, "granules", of(true), paper.map(|p| [p[4], p[5], p[6], p[7]]));
    }
    md += "\n## Per material and target\n\n| method | material | target g | MAE g | Succ@1g | over / under g | mean pour s | spilled g |\n|---|---|---|---|---|---|---|---|\n";
    for &method in &methods {
        for material in BASELINE_MATERIALS {
            for target in [10.0, 20.0, 30.0] {
                let m = metrics(runs.iter().filter(|r| {
                    r.method == method
                        && r.result.trial.material == material
                        && r.result.trial.target_g == target
                }));
                if let Some(m) = m {
                    md += &format!(
                        "| {} | {material} | {target:.0} | {:.3} | {:.0}% | {:.3} / {:.3} | {:.1} | {:.3} |\n",
                        method.label(),
                        m.summary.mae_g,
                        100.0 * m.summary.success_at_1g,
                        m.summary.overshoot_g,
                        m.summary.undershoot_g,
                        m.mean_pour_s,
                        m.mean_spilled_g
                    );
                }
            }
        }
    }
    Ok(vec![Output::new("table1.md", md), Output::new("table1.json", json(runs)?)])
}

/// The grid of Table II: chosen containers and materials (in the given order), targets 20,
/// 15 and 40 g, `reps` repetitions, QuaMa only.
pub fn table2_jobs(
    library: &ProfileLibrary,
    containers: &[String],
    materials: &[String],
    targets_g: &[f64],
    reps: usize,
    seed: u64,
) -> Result<Vec<Job>, ExperimentError> {
    let trials = grid_trials(library, containers, materials, targets_g, reps, seed)?;
    Ok(jobs(&[Method::Quama], &trials))
}

/// The paper's Table II averages, for the comparison line.
const PAPER_TABLE2: (f64, f64, f64) = (0.49, 0.63, 1.31);

/// Table II laid out as the paper's: a row per container, liquids then granules with their
/// averages (L-Avg, G-Avg), and a bottom row of per-material averages. A cell is the MAE
/// over its targets and repetitions.
pub fn table2(
    library: &ProfileLibrary,
    runs: &[Run],
    containers: &[String],
    materials: &[String],
    targets_g: &[f64],
    reps: usize,
    seed: u64,
) -> Result<Vec<Output>, ExperimentError> {
    let granular = |m: &str| library.material(m).is_some_and(|p| p.is_granular());
    let liquids: Vec<&String> = materials.iter().filter(|m| !granular(m)).collect();
    let granules: Vec<&String> = materials.iter().filter(|m| granular(m)).collect();
    let cell = |c: &str, m: &str| {
        metrics(
            runs.iter().filter(|r| r.result.trial.container == c && r.result.trial.material == *m),
        )
        .map(|x| x.summary.mae_g)
    };
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let targets: Vec<String> = targets_g.iter().map(|t| format!("{t}")).collect();
    let mut md = format!(
        "# Table II (simulator): zero-shot across containers and materials, QuaMa\n\n\
         A cell is the MAE (g) of {} pours: targets {} g x {reps} repetitions (seed {seed}), \
         fill 30 to 90 %, the protocol's time budget; an aborted pour judged by what landed. \
         Trained on container A with water, honey and coix only.\n\n| container |",
        targets_g.len() * reps,
        targets.join(", ")
    );
    for m in &liquids {
        md += &format!(" {m} |");
    }
    md += " L-Avg |";
    for m in &granules {
        md += &format!(" {m} |");
    }
    md += " G-Avg |\n|---|";
    md += &"---|".repeat(liquids.len() + granules.len() + 2);
    md += "\n";
    let mut all_cells = Vec::new();
    let (mut l_all, mut g_all) = (Vec::new(), Vec::new());
    for c in containers {
        md += &format!("| {c} |");
        for (group, avg_into) in [(&liquids, &mut l_all), (&granules, &mut g_all)] {
            let mut row = Vec::new();
            for m in group.iter() {
                let v = cell(c, m);
                if let Some(v) = v {
                    row.push(v);
                    all_cells.push((c.clone(), (*m).clone(), v));
                }
                md += &format!(" {} |", fmt(v));
            }
            md += &format!(" {} |", fmt(mean(&row)));
            avg_into.extend(row);
        }
        md += "\n";
    }
    md += "| Average |";
    for group in [&liquids, &granules] {
        let mut row = Vec::new();
        for m in group.iter() {
            let v: Vec<f64> = containers.iter().filter_map(|c| cell(c, m)).collect();
            let avg = mean(&v);
            row.extend(avg);
            md += &format!(" {} |", fmt(avg));
        }
        md += &format!(" {} |", fmt(mean(&row)));
    }
    md += "\n\n";
    let worst = all_cells.iter().max_by(|a, b| a.2.total_cmp(&b.2));
    let liquid_runs = metrics(runs.iter().filter(|r| !r.result.granular));
    let granule_runs = metrics(runs.iter().filter(|r| r.result.granular));
    md += &format!(
        "Averages of the cells: liquids {} g, granules {} g (paper: {:.2} and {:.2}); worst \
         cell {} (paper: none above {:.2} g).\n",
        fmt(mean(&l_all)),
        fmt(mean(&g_all)),
        PAPER_TABLE2.0,
        PAPER_TABLE2.1,
        worst.map_or("-".into(), |(c, m, v)| format!("{c} {m} {v:.2} g")),
        PAPER_TABLE2.2
    );
    for (name, m) in [("liquids", liquid_runs), ("granules", granule_runs)] {
        if let Some(m) = m {
            md += &format!(
                "All {name} pours: {} pours, MAE {:.3} g, Succ@1g {:.1}%, over / under {:.3} / {:.3} g, mean pour {:.1} s, spilled {:.3} g, budget reached {}, late ticks {}.\n",
                m.summary.trials,
                m.summary.mae_g,
                100.0 * m.summary.success_at_1g,
                m.summary.overshoot_g,
                m.summary.undershoot_g,
                m.mean_pour_s,
                m.mean_spilled_g,
                m.budget_reached,
                m.late_ticks
            );
        }
    }
    md += "\n## By target\n\n| target g | role | MAE g | Succ@1g | over / under g |\n|---|---|---|---|---|\n";
    for &t in targets_g {
        let role = match t {
            t if [10.0, 20.0, 30.0].contains(&t) => "in distribution",
            t if t < 30.0 => "interpolation",
            _ => "extrapolation",
        };
        if let Some(m) = metrics(runs.iter().filter(|r| r.result.trial.target_g == t)) {
            md += &format!(
                "| {t} | {role} | {:.3} | {:.1}% | {:.3} / {:.3} |\n",
                m.summary.mae_g,
                100.0 * m.summary.success_at_1g,
                m.summary.overshoot_g,
                m.summary.undershoot_g
            );
        }
    }
    Ok(vec![Output::new("table2.md", md), Output::new("table2.json", json(runs)?)])
}

/// The methods of `runs` in first-seen order.
pub(super) fn unique_methods(runs: &[Run]) -> Vec<Method> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for r in runs {
        if seen.insert(r.method.name()) {
            out.push(r.method);
        }
    }
    out
}

/// The runs as JSON (trials, results, controllers).
pub(super) fn json(runs: &[Run]) -> Result<String, ExperimentError> {
    serde_json::to_string_pretty(runs).map_err(|e| ExperimentError::Invalid(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_for_some_materials_pours_the_same_trials_as_the_whole_table() {
        let all = table1_jobs(&[Method::Quama], 2, 7, &[]).unwrap();
        let coix = table1_jobs(&[Method::Quama], 2, 7, &["coix".to_string()]).unwrap();
        assert_eq!(all.len(), 18);
        let coix_in_all: Vec<&Trial> =
            all.iter().map(|j| &j.trial).filter(|t| t.material == "coix").collect();
        assert_eq!(coix.iter().map(|j| &j.trial).collect::<Vec<_>>(), coix_in_all);
        let e = table1_jobs(&[Method::Quama], 2, 7, &["oat".to_string()]).unwrap_err();
        assert!(e.to_string().contains("no `oat`"), "{e}");
    }
}
