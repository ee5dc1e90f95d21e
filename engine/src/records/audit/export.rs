//! Text forms of a trail: the step table of `audit show`, and `audit export` as CSV or JSON.

use serde::Serialize;

use super::steps::{step_rows, StepRow};
use super::verify::{AuditLog, VerifyReport};
use super::RunStart;

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.decimals$}"))
}

fn text(v: &Option<String>) -> &str {
    v.as_deref().unwrap_or("-")
}

/// The steps as an aligned text table.
pub fn steps_table(rows: &[StepRow]) -> String {
    let header = [
        "step",
        "kind",
        "material",
        "from",
        "target_g",
        "final_g",
        "error_g",
        "over_g",
        "under_g",
        "duration_s",
        "controller",
        "outcome",
    ];
    let mut cells: Vec<Vec<String>> = vec![header.iter().map(|h| h.to_string()).collect()];
    for r in rows {
        let final_g = match (r.final_g, r.dispensed_g) {
            (Some(f), _) => format!("{f:.2}"),
            (None, Some(d)) => format!("({d:.2})"),
            (None, None) => "-".into(),
        };
        let mut outcome = r.status.as_str().to_string();
        if r.attempts > 1 {
            outcome.push_str(&format!(" ({} attempts)", r.attempts));
        }
        if let Some(reason) = &r.abort_reason {
            outcome.push_str(&format!(": {reason}"));
        }
        cells.push(vec![
            r.step.to_string(),
            r.kind.to_string(),
            text(&r.material).to_string(),
            text(&r.source).to_string(),
            format!("{:.2}", r.target_g),
            final_g,
            opt(r.error_g, 2),
            opt(r.overshoot_g, 2),
            opt(r.undershoot_g, 2),
            opt(r.duration_s, 1),
            text(&r.controller).to_string(),
            outcome,
        ]);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| cells.iter().map(|row| row[c].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in &cells {
        let line: Vec<String> =
            row.iter().zip(&widths).map(|(cell, w)| format!("{cell:<w$}")).collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// `audit show`: the run, the steps and the verdict.
pub fn show(log: &AuditLog) -> String {
    let mut out = String::new();
    if let Some(run) = log.run_start() {
        let started = log.records.first().map(|(_, r)| r.time.to_string()).unwrap_or_default();
        out.push_str(&format!(
            "run {}  started {started}  operator {}  host {}\nrecipe {} (sha256 {})\nstation {}\nsoftware {}\n\n",
            run.run_id, run.operator, run.host, run.recipe.path, run.recipe.sha256, run.station.description, run.software_version
        ));
    }
    out.push_str(&steps_table(&step_rows(log)));
    out.push('\n');
    out.push_str(&log.report.summary());
    out.push('\n');
    out
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Decimals that show a balance's readability: 2 for 0.01 g, 0 for 1 g.
pub fn decimals_of(resolution_g: f64) -> usize {
    if !(resolution_g.is_finite() && resolution_g > 0.0) {
        return 3;
    }
    (-resolution_g.log10() - 1e-9).ceil().clamp(0.0, 6.0) as usize
}

/// One CSV row per step (RFC 4180 quoting; empty cells where a step has no value), masses
/// rounded to what the balance reads (`resolution_g`; 0.001 g when the trail does not say)
/// and durations to 0.1 s: more digits would be noise.
pub fn steps_csv(rows: &[StepRow], resolution_g: Option<f64>) -> String {
    let grams = decimals_of(resolution_g.unwrap_or(0.001));
    let mass = |v: Option<f64>| v.map(|v| format!("{v:.grams$}")).unwrap_or_default();
    let csv_num = mass;
    let mut out = String::from(
        "step,kind,material,source,target_g,tolerance_g,final_g,error_g,overshoot_g,undershoot_g,duration_s,controller,outcome,attempts,started,dispensed_g,abort_reason\n",
    );
    for r in rows {
        let cells = [
            r.step.to_string(),
            csv_field(r.kind.as_str()),
            csv_field(r.material.as_deref().unwrap_or("")),
            csv_field(r.source.as_deref().unwrap_or("")),
            mass(Some(r.target_g)),
            csv_num(r.tolerance_g),
            csv_num(r.final_g),
            csv_num(r.error_g),
            csv_num(r.overshoot_g),
            csv_num(r.undershoot_g),
            r.duration_s.map(|v| format!("{v:.1}")).unwrap_or_default(),
            csv_field(r.controller.as_deref().unwrap_or("")),
            r.status.as_str().to_string(),
            r.attempts.to_string(),
            r.started.to_string(),
            csv_num(r.dispensed_g),
            csv_field(r.abort_reason.as_deref().unwrap_or("")),
        ];
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

#[derive(Serialize)]
struct Export<'a> {
    run: Option<&'a RunStart>,
    verification: &'a VerifyReport,
    steps: Vec<StepRow>,
}

/// The run, its verification and its steps as one JSON document.
pub fn export_json(log: &AuditLog) -> Result<String, serde_json::Error> {
    serde_json::to_string_pretty(&Export {
        run: log.run_start(),
        verification: &log.report,
        steps: step_rows(log),
    })
}
