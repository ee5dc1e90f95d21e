//! The HTML run report: one self-contained file (inline CSS and SVG, no scripts, no external
//! assets) with the run's identity, the verification verdict, the summary table of steps
//! and, per step, plots of quantity against time (with target and tolerance band) and of
//! tilt against time, drawn from the trace sidecar.
//!
//! It reads only the audit trail ([`crate::records::audit::AuditLog`]), so a report can be made
//! months later from the archived files, and a trail that does not verify still gets a
//! report - with the verdict at the top in red.

pub mod svg;

use std::fmt::Write;

use crate::records::audit::{
    step_rows, AuditLog, RecordBody, StepKind, StepRow, StepStatus, Verdict,
};
use svg::{escape, HLine, Plot, Series};

/// The ticks of one step as plot points, time from the start of the step's first attempt.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepTrace {
    pub index: usize,
    /// (s, g dispensed).
    pub quantity: Vec<(f64, f64)>,
    /// (s, deg).
    pub tilt: Vec<(f64, f64)>,
    /// Times at which a later attempt (after a resume) began.
    pub resumes_s: Vec<f64>,
}

struct Attempt {
    index: usize,
    trace_from: u64,
    prior_g: f64,
    zero_g: f64,
    start_s: f64,
}

/// Per step, its ticks mapped to dispensed mass and tilt. Attempts after a resume continue
/// the time axis where the previous one stopped.
pub fn step_traces(log: &AuditLog) -> Vec<StepTrace> {
    let attempts: Vec<Attempt> = log
        .records
        .iter()
        .filter_map(|(_, r)| match &r.body {
            RecordBody::StepStart(s) => Some(Attempt {
                index: s.index,
                trace_from: r.trace.bytes,
                prior_g: s.prior_dispensed_g,
                zero_g: s.scale_zero_g,
                start_s: s.start_time_s,
            }),
            _ => None,
        })
        .collect();
    // Per step: its trace, and the attempt of its last tick with that attempt's time base.
    let mut by_step: Vec<(StepTrace, usize, f64)> = Vec::new();
    for entry in log.ticks() {
        let step = entry.line.step;
        let Some((n, attempt)) = attempts
            .iter()
            .enumerate()
            .rfind(|(_, a)| a.index == step && a.trace_from <= entry.offset)
        else {
            continue;
        };
        let i = match by_step.iter().position(|(t, _, _)| t.index == step) {
            Some(i) => i,
            None => {
                by_step.push((StepTrace { index: step, ..StepTrace::default() }, n, 0.0));
                by_step.len() - 1
            }
        };
        let (trace, current, base_s) = &mut by_step[i];
        if *current != n {
            // A new attempt: continue from the last time of the previous one.
            *base_s = trace.quantity.last().map_or(0.0, |p| p.0);
            *current = n;
            trace.resumes_s.push(*base_s);
        }
        let t = *base_s + entry.line.tick.time_s - attempt.start_s;
        let dispensed = attempt.prior_g + entry.line.tick.reading_g - attempt.zero_g;
        trace.quantity.push((t, dispensed));
        trace.tilt.push((t, entry.line.tick.tilt_deg));
    }
    by_step.into_iter().map(|(t, _, _)| t).collect()
}

const STYLE: &str = r#"
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 75em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; }
th { background: #f2f2f2; } td.text { text-align: left; }
dl.run { display: grid; grid-template-columns: max-content auto; gap: 0.2em 1em; }
dl.run dt { font-weight: 600; } dl.run dd { margin: 0; font-family: monospace; word-break: break-all; }
.verdict { padding: 0.6em 1em; border-radius: 4px; white-space: pre-wrap; }
.verdict.intact { background: #e6f4ea; } .verdict.open, .verdict.torn_tail { background: #fff4d6; }
.verdict.tampered { background: #fde2e1; color: #8a1c14; font-weight: 600; }
tr.within_tolerance td.outcome { color: #1e7b34; } tr.out_of_tolerance td.outcome { color: #b35c00; }
tr.aborted td.outcome, tr.interrupted td.outcome { color: #b3261e; }
.plots { display: flex; flex-wrap: wrap; gap: 1em; }
svg.plot { background: #fff; }
svg.plot .title { font-size: 13px; font-weight: 600; }
svg.plot .tick, svg.plot .axis { font-size: 11px; fill: #444; }
svg.plot .frame { fill: none; stroke: #888; }
svg.plot .grid { stroke: #eee; }
svg.plot .band { fill: #2e7d32; fill-opacity: 0.15; }
svg.plot .target { stroke: #2e7d32; stroke-width: 1.5; stroke-dasharray: 6 4; }
svg.plot .resume { stroke: #b3261e; stroke-dasharray: 3 3; }
svg.plot .series { fill: none; stroke-width: 2; }
svg.plot .quantity-line { stroke: #1565c0; } svg.plot .tilt-line { stroke: #6a1b9a; }
"#;

fn num(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "&ndash;".to_string(), |v| format!("{v:.decimals$}"))
}

fn summary_table(rows: &[StepRow]) -> String {
    let mut s = String::from(
        "<table class=\"summary\"><thead><tr><th>step</th><th>kind</th><th>material</th><th>from</th>\
         <th>target (g)</th><th>tolerance (g)</th><th>final (g)</th><th>error (g)</th>\
         <th>overshoot (g)</th><th>undershoot (g)</th><th>duration (s)</th><th>controller</th>\
         <th>outcome</th></tr></thead><tbody>",
    );
    for r in rows {
        let final_g = match (r.final_g, r.dispensed_g) {
            (Some(f), _) => format!("{f:.2}"),
            (None, Some(d)) => format!("({d:.2} so far)"),
            (None, None) => "&ndash;".into(),
        };
        let mut outcome = escape(r.status.as_str());
        if r.attempts > 1 {
            let _ = write!(outcome, " ({} attempts)", r.attempts);
        }
        if let Some(reason) = &r.abort_reason {
            let _ = write!(outcome, ": {}", escape(reason));
        }
        let _ = write!(
            s,
            "<tr class=\"{}\"><td>{}</td><td class=\"text\">{}</td><td class=\"text\">{}</td>\
             <td class=\"text\">{}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td class=\"text\">{}</td><td class=\"text outcome\">{}</td></tr>",
            r.status.as_str(),
            r.step,
            escape(r.kind.as_str()),
            escape(r.material.as_deref().unwrap_or("")),
            escape(r.source.as_deref().unwrap_or("")),
            r.target_g,
            num(r.tolerance_g, 2),
            final_g,
            num(r.error_g, 2),
            num(r.overshoot_g, 2),
            num(r.undershoot_g, 2),
            num(r.duration_s, 1),
            escape(r.controller.as_deref().unwrap_or("")),
            outcome
        );
    }
    s.push_str("</tbody></table>");
    s
}

fn step_plots(row: &StepRow, trace: &StepTrace) -> String {
    let mut hlines = Vec::new();
    if row.target_g != 0.0 || row.kind == StepKind::Pour {
        hlines.push(HLine {
            label: format!("target {:.2} g", row.target_g),
            class: "target",
            y: row.target_g,
        });
    }
    let quantity = Plot {
        title: format!("step {}: quantity against time", row.step),
        class: "quantity",
        x_label: "time (s)".into(),
        y_label: "dispensed (g)".into(),
        series: vec![Series {
            label: "dispensed (g)".into(),
            class: "quantity-line",
            points: trace.quantity.clone(),
        }],
        hlines,
        band: row.tolerance_g.map(|tol| (row.target_g - tol, row.target_g + tol)),
        vlines: trace.resumes_s.clone(),
    };
    let tilt = Plot {
        title: format!("step {}: tilt against time", row.step),
        class: "tilt",
        x_label: "time (s)".into(),
        y_label: "tilt (deg)".into(),
        series: vec![Series {
            label: "tilt (deg)".into(),
            class: "tilt-line",
            points: trace.tilt.clone(),
        }],
        vlines: trace.resumes_s.clone(),
        ..Plot::default()
    };
    format!("<div class=\"plots\">{}{}</div>", quantity.to_svg(), tilt.to_svg())
}

/// The whole report page.
pub fn render_html(log: &AuditLog) -> String {
    let rows = step_rows(log);
    let traces = step_traces(log);
    let report = &log.report;
    let run = log.run_start();
    let run_id = run.map_or("(no run_start)", |r| r.run_id.as_str());
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>quama-dose run {}</title><style>{STYLE}</style></head><body>",
        escape(run_id)
    );
    let _ = write!(s, "<h1>quama-dose run {}</h1>", escape(run_id));
    let verdict_class = match report.verdict {
        Verdict::Intact => "intact",
        Verdict::Open => "open",
        Verdict::TornTail => "torn_tail",
        Verdict::Tampered => "tampered",
    };
    let _ = write!(
        s,
        "<div class=\"verdict {verdict_class}\" id=\"verdict\">{}</div>",
        escape(&report.summary())
    );
    if let Some(run) = run {
        let started = log.records.first().map(|(_, r)| r.time.to_string()).unwrap_or_default();
        let mut files: Vec<String> = Vec::new();
        for f in run.profiles.iter().chain(&run.model_weights).chain(run.station.file.as_ref()) {
            files.push(format!("{} {}", escape(&f.path), escape(&f.sha256)));
        }
        let _ = write!(
            s,
            "<dl class=\"run\"><dt>started</dt><dd>{}</dd><dt>operator</dt><dd>{}</dd><dt>host</dt><dd>{}</dd>\
             <dt>recipe</dt><dd>{} (sha256 {})</dd><dt>station</dt><dd>{}</dd><dt>software</dt><dd>{}</dd>\
             <dt>files</dt><dd>{}</dd><dt>parameters</dt><dd>{}</dd><dt>chain head</dt><dd>{}</dd></dl>",
            escape(&started),
            escape(&run.operator),
            escape(&run.host),
            escape(&run.recipe.path),
            escape(&run.recipe.sha256),
            escape(&run.station.description),
            escape(&run.software_version),
            if files.is_empty() { "&ndash;".to_string() } else { files.join("<br>") },
            escape(&run.parameters.to_string()),
            escape(report.head_sha256.as_deref().unwrap_or("-")),
        );
    }
    s.push_str("<h2>Steps</h2>");
    s.push_str(&summary_table(&rows));
    for row in &rows {
        let mut heading = format!("Step {}: {}", row.step, row.kind);
        if row.target_g > 0.0 {
            heading.push_str(&format!(" {:.2} g", row.target_g));
        }
        for (word, value) in [("", &row.material), (" from", &row.source)] {
            if let Some(v) = value {
                heading.push_str(&format!("{word} {v}"));
            }
        }
        let _ = write!(
            s,
            "<section class=\"step\" id=\"step-{}\"><h2>{}</h2>",
            row.index,
            escape(&heading)
        );
        match traces.iter().find(|t| t.index == row.index) {
            Some(trace) if !trace.quantity.is_empty() => s.push_str(&step_plots(row, trace)),
            _ => s.push_str("<p>No ticks recorded for this step.</p>"),
        }
        if row.status == StepStatus::Interrupted {
            s.push_str("<p>The run stopped during this step; it has no end record.</p>");
        }
        s.push_str("</section>");
    }
    s.push_str("</body></html>\n");
    s
}
