//! `quama-dose report`: one self-contained HTML file whose plots a real browser renders.
//!
//! The rendering check runs Debian's headless Chromium (`apt-get install -y chromium`; or
//! set `QUAMA_CHROMIUM` to a Chromium binary). A small script, added to a copy of the report
//! only for the test, measures every plot and its polylines after layout and writes the
//! numbers into the DOM, which Chromium dumps.

mod audit_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use audit_support::*;
use quama_engine::records::audit::{AuditWriter, RunEnd, RunOutcome};

const TICKS: usize = 30;

/// `$QUAMA_CHROMIUM`, else `chromium` or `chromium-browser` on PATH (Debian and Ubuntu name
/// the package differently).
fn chromium() -> PathBuf {
    if let Some(path) = std::env::var_os("QUAMA_CHROMIUM") {
        return PathBuf::from(path);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    let found = ["chromium", "chromium-browser"].iter().find_map(|name| {
        std::env::split_paths(&path).map(|dir| dir.join(name)).find(|p| p.is_file())
    });
    found.unwrap_or_else(|| {
        panic!(
            "headless Chromium not found: neither chromium nor chromium-browser is on PATH; \
             install it (`sudo apt-get install -y chromium`, or tests/run-all does it) or set \
             QUAMA_CHROMIUM"
        )
    })
}

fn report(audit: &Path, out: &Path) -> std::process::Output {
    Command::new(bin())
        .args(["report", audit.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .output()
        .unwrap()
}

const PROBE: &str = r#"<script>
(function () {
  var lines = [];
  document.querySelectorAll('svg.plot').forEach(function (svg) {
    var r = svg.getBoundingClientRect();
    var series = [];
    svg.querySelectorAll('polyline.series').forEach(function (p) {
      var b = p.getBBox();
      series.push(b.width.toFixed(1) + 'x' + b.height.toFixed(1) + 'x' + p.points.numberOfItems);
    });
    var band = svg.querySelector('rect.band');
    var target = svg.querySelector('line.target');
    lines.push([svg.getAttribute('class'), r.width.toFixed(0) + 'x' + r.height.toFixed(0),
      series.join(';'), band ? band.getBBox().height.toFixed(1) : '-',
      target ? target.getBBox().width.toFixed(1) : '-'].join('|'));
  });
  var pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = lines.join('\n');
  document.body.appendChild(pre);
})();
</script>"#;

/// Waits for a child, killing it (and failing) if it runs past `limit`: a hung browser must
/// not hang the test suite. Its output is read on threads so a full pipe cannot block it.
fn wait_or_kill(mut child: Child, limit: Duration) -> Output {
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let read_out = std::thread::spawn(move || {
        let mut buf = Vec::new();
        std::io::Read::read_to_end(&mut stdout, &mut buf).map(|_| buf)
    });
    let read_err = std::thread::spawn(move || {
        let mut buf = Vec::new();
        std::io::Read::read_to_end(&mut stderr, &mut buf).map(|_| buf)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > limit {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("headless Chromium did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Output {
        status,
        stdout: read_out.join().unwrap().unwrap(),
        stderr: read_err.join().unwrap().unwrap(),
    }
}

/// Renders `html` in headless Chromium with the probe and returns the probe's lines.
fn render_probe(html: &str, work: &Path) -> Vec<String> {
    let page = work.join("probe.html");
    std::fs::write(&page, html.replace("</body>", &format!("{PROBE}</body>"))).unwrap();
    let profile = work.join("chromium-profile");
    let out = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_or_kill(out, Duration::from_secs(120));
    let dom = String::from_utf8_lossy(&out.stdout).into_owned();
    let start = dom.find("<pre id=\"probe\">").unwrap_or_else(|| {
        panic!(
            "no probe output in Chromium's DOM dump; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let body = &dom[start + "<pre id=\"probe\">".len()..];
    body[..body.find("</pre>").unwrap()].lines().map(str::to_string).collect()
}

#[test]
fn the_report_is_self_contained_and_chromium_renders_every_plot() {
    let dir = tempfile::tempdir().unwrap();
    let audit = closed_run(dir.path(), "html", 3, TICKS);
    let out = dir.path().join("report.html");
    let result = report(&audit, &out);
    assert_eq!(result.status.code(), Some(0), "{}", String::from_utf8_lossy(&result.stderr));
    let html = std::fs::read_to_string(&out).unwrap();

    // Self-contained: no scripts, stylesheets, images or frames fetched from anywhere.
    for forbidden in ["<script", "<link", "<img", "<iframe", "src=", "href=", "url("] {
        assert!(!html.contains(forbidden), "report contains {forbidden}");
    }
    assert!(html.contains("<table class=\"summary\">"));
    assert_eq!(html.matches("<tr class=").count(), 3, "one summary row per step");
    assert!(html.contains("id=\"verdict\">intact: 8 records"));
    // Steps are numbered from 1, as `run` and `audit show` number them.
    assert!(html.contains("<h2>Step 1: pour 15.00 g water from A</h2>"));
    assert!(html.contains("<h2>Step 2: pour 5.00 g water from A</h2>"));

    let probe = render_probe(&html, dir.path());
    assert_eq!(probe.len(), 6, "two plots per step: {probe:?}");
    for (i, line) in probe.iter().enumerate() {
        let cols: Vec<&str> = line.split('|').collect();
        let kind = if i % 2 == 0 { "plot quantity" } else { "plot tilt" };
        assert_eq!(cols[0], kind, "{line}");
        assert_eq!(cols[1], "640x260", "{line}");
        let dims: Vec<f64> = cols[2].split('x').map(|v| v.parse().unwrap()).collect();
        assert_eq!(dims[2], TICKS as f64, "one polyline point per tick: {line}");
        assert!(dims[0] > 500.0, "the line spans the time axis: {line}");
        assert!(dims[1] > 100.0, "the line rises through the plot: {line}");
        if kind == "plot quantity" {
            let band: f64 = cols[3].parse().unwrap();
            let target: f64 = cols[4].parse().unwrap();
            assert!(band > 1.0, "tolerance band drawn: {line}");
            assert!(target > 500.0, "target line drawn across: {line}");
        } else {
            assert_eq!((cols[3], cols[4]), ("-", "-"), "{line}");
        }
    }
}

#[test]
fn an_interrupted_and_resumed_step_is_plotted_as_one_continuing_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = AuditWriter::create(dir.path(), run_start("res"), at(0.0)).unwrap();
    let (target_g, over_g) = target(0);
    w.step_start(step(0, target_g), at(1.0)).unwrap();
    let mut last = 0.0;
    for i in 0..15 {
        let t = tick(0, i, TICKS, target_g, over_g);
        last = t.reading_g;
        w.tick(&t).unwrap();
    }
    let path = w.audit_path().to_path_buf();
    drop(w);
    let ctx = quama_engine::records::audit::ResumeContext {
        operator: "bob".into(),
        host: "lab-3".into(),
        software_version: "quama-dose 0.1.0".into(),
    };
    let (mut w, _) = AuditWriter::reopen_for_resume(&path, ctx, at(20.0)).unwrap();
    let mut again = step(0, target_g);
    again.prior_dispensed_g = last;
    w.step_start(again, at(21.0)).unwrap();
    for i in 15..TICKS {
        let mut t = tick(0, i, TICKS, target_g, over_g);
        t.reading_g -= last; // tared after the restart
        w.tick(&t).unwrap();
    }
    let end = quama_engine::records::audit::StepEnd::measured(
        0,
        target_g,
        target_g + over_g,
        Some(0.5),
        3.0,
        "pd",
    );
    w.step_end(end, at(22.0)).unwrap();
    w.run_end(RunEnd { outcome: RunOutcome::Completed, steps_completed: 1 }, at(23.0)).unwrap();

    let log = quama_engine::records::audit::AuditLog::read(&path).unwrap();
    let traces = quama_engine::records::report::step_traces(&log);
    assert_eq!(traces.len(), 1);
    let q = &traces[0].quantity;
    assert_eq!(q.len(), TICKS);
    assert!(q.windows(2).all(|w| w[1].0 > w[0].0), "time keeps increasing across the resume");
    assert!(q.windows(2).all(|w| w[1].1 >= w[0].1 - 1e-9), "dispensed mass continues, not reset");
    assert!((q[TICKS - 1].1 - (target_g + over_g)).abs() < 1e-9);
    assert_eq!(traces[0].resumes_s, vec![q[14].0]);

    let out = dir.path().join("res.html");
    assert_eq!(report(&path, &out).status.code(), Some(0));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("(2 attempts)"));
    assert_eq!(html.matches("class=\"resume\"").count(), 2, "a resume marker in both plots");
}

#[test]
fn a_tampered_run_still_gets_a_report_with_the_verdict_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let audit = closed_run(dir.path(), "bad", 2, 10);
    let mut lines = read_lines(&audit);
    lines.remove(2);
    write_lines(&audit, &lines);
    let out = dir.path().join("bad.html");
    let result = report(&audit, &out);
    assert_eq!(result.status.code(), Some(1));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("<div class=\"verdict tampered\" id=\"verdict\">TAMPERED: "));
}
