//! The fault-injection matrix (issue 12): every fault, on a liquid (water) and a granule
//! (coix), in each phase it can strike (pour, righting, settle), on the built-in station
//! (`run --inject`) and, each fault at least once, on the wire station (`sim-balance
//! --inject`, `sim-xarm --inject`, separate processes).
//!
//! Each case asserts: the run stops with the documented exit status (3, a step aborted);
//! the audit's abort names the expected reason and says the container was righted, within
//! a bound of the detection; the grams that landed after the trip are bounded by what was
//! in flight (the flow before the balance last changed, over the time from then to upright
//! and the balance's lag); and `run --resume` finishes the step (exit 0 or 1) pouring only
//! its remainder. A case whose fault cannot harm that phase (an arm stall once the
//! container is upright) must instead finish the step normally. An arm fault that lasts
//! (`stall=3600`, `disconnect=3600`) cannot be righted: the abort must say so with the
//! problem, the run must tell the operator to right the container by hand, and a resume
//! against the same dead arm must not finish the step.
//!
//! The measured outcomes are printed as a table (`--nocapture`) and written to
//! `fault-matrix.md` in the test's temporary target folder.

mod peer_process;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use peer_process::Peer;
use quama_engine::records::audit::{AuditLog, RecordBody, StepOutcome};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_quama-dose")
}

/// Seconds from detection to upright allowed: the righting move itself is well under a
/// second at the arm's speed; a stalled arm (3 s) or a disconnected one (1 s) first has to
/// come back, and on the wire every request costs a round trip.
const UPRIGHT_BOUND_S: f64 = 5.0;
/// An arm fault that lasts longer than the run (an hour): the arm never comes back.
fn persistent(fault: &str) -> bool {
    fault.ends_with("=3600")
}

/// Seconds from detection to upright allowed for `fault`: a degraded arm (`slow=F`) rights
/// at F of its 180 deg/s, from up to the 120 degrees a pour may reach.
fn upright_bound_s(fault: &str) -> f64 {
    match fault.strip_prefix("slow=").and_then(|f| f.parse::<f64>().ok()) {
        Some(fraction) => UPRIGHT_BOUND_S + 120.0 / (180.0 * fraction),
        None => UPRIGHT_BOUND_S,
    }
}

/// Grams every bound allows beyond the flow estimate (drain-down off the lip, a last
/// avalanche of particles).
const LANDING_SLACK_G: f64 = 3.0;
/// What a resumed attempt may add beyond the remainder and the PD baseline's own overshoot
/// on the material (measured by a run without a fault).
const RESUME_SLACK_G: f64 = 3.0;
/// The controller of the built-in matrix: its cases inject each fault in a phase
/// (pour, righting, settle) at times set for the PD baseline's repeatable pours, and cap a
/// resume by PD's own overshoot. The righting, the record and the resume are the
/// executor's, whatever the controller; the wire matrix and the signal tests run `run`'s
/// default, QuaMa.
const BUILT_IN_CONTROLLER: &str = "pd";
/// Degrees of commanded roll or pitch that still count as upright.
const UPRIGHT_COMMAND_DEG: f64 = 1.0;

/// Held by the tests that pour in real time (the wire station, paced runs) and by the one that loads
/// both cores (the built-in matrix's two workers): beside it, the real-time pours' ticks
/// come late and a granule's avalanche lands more between two of them.
static CORES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn cores() -> std::sync::MutexGuard<'static, ()> {
    // A failed test poisons the lock; the next one still needs the cores to itself.
    CORES.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Station {
    BuiltIn,
    Wire,
}

/// One case of the matrix.
#[derive(Debug, Clone)]
struct Case {
    fault: &'static str,
    material: &'static str,
    when: &'static str,
    station: Station,
}

/// What a case measured.
#[derive(Debug, Clone)]
struct Outcome {
    case: Case,
    exit: Option<i32>,
    reason: Option<String>,
    phase: Option<String>,
    upright_after_s: Option<f64>,
    righted: Option<bool>,
    grams_after_trip: Option<f64>,
    bound_g: Option<f64>,
    resume_exit: Option<i32>,
    final_g: Option<f64>,
}

/// The reasons a fault may be caught by, per phase.
fn expected(fault: &str, when: &str) -> &'static [&'static str] {
    let name = fault.split('=').next().unwrap_or(fault);
    match (name, when) {
        ("freeze", "pour") => &["frozen_scale", "overdispensed", "unsettled"],
        // Upright, a frozen balance is caught when it never settles (or it froze settled,
        // which no check can tell from a settled one: then the step ends normally).
        ("freeze", _) => &["unsettled", "none"],
        ("dropout", _) => &["stale_scale", "scale_fault", "scale_silent"],
        ("spike", _) => &["scale_jump"],
        ("drift", _) => &["scale_impossible"],
        ("negative", _) => &["scale_jump", "scale_impossible"],
        ("overload", _) => &["scale_range"],
        ("error", _) => &["arm_fault"],
        ("stall" | "slow", "settle") => &["none"],
        ("stall", _) => &["arm_stall", "arm_fault"],
        ("slow", _) => &["arm_tracking", "arm_stall"],
        ("disconnect", _) => &["arm_fault", "arm_silent"],
        ("pose", _) => &["arm_pose_jump", "arm_tilt"],
        ("drop" | "garbage" | "silence", _) => &["scale_fault", "scale_silent"],
        _ => &[],
    }
}

fn write_recipe(dir: &Path, material: &str, target_g: f64) -> PathBuf {
    let fill = if material == "water" { 250 } else { 200 };
    let path = dir.join("one-pour.yaml");
    let text = format!(
        "recipe: one {material} pour\nsources:\n  A: {{material: {material}, fill: {fill} g}}\n\
         steps:\n  - pour {target_g} g {material} from A within 2 g\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn audit_in(dir: &Path) -> PathBuf {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().ends_with(".audit.jsonl"))
        .unwrap_or_else(|| panic!("no audit trail in {}", dir.display()))
}

fn run(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(bin()).args(args).output().expect("quama-dose runs")
}

/// Measures a case from its audit trail once the run and the resume are done.
fn measure(case: &Case, audit: &Path, exit: Option<i32>, resume_exit: Option<i32>) -> Outcome {
    let log = AuditLog::read(audit).unwrap();
    let ticks = log.ticks();
    let mut out = Outcome {
        case: case.clone(),
        exit,
        reason: None,
        phase: None,
        upright_after_s: None,
        righted: None,
        grams_after_trip: None,
        bound_g: None,
        resume_exit,
        final_g: None,
    };
    // The attempts' trace offsets and the abort.
    let mut starts: Vec<(u64, f64, f64)> = Vec::new();
    let mut first_zero_g = 0.0;
    let mut abort = None;
    for (_, rec) in &log.records {
        match &rec.body {
            RecordBody::StepStart(s) => {
                if starts.is_empty() {
                    first_zero_g = s.scale_zero_g;
                }
                starts.push((rec.trace.bytes, s.scale_zero_g, s.prior_dispensed_g))
            }
            RecordBody::Abort(a) if abort.is_none() => abort = Some(a.clone()),
            RecordBody::StepEnd(e) if e.index == 0 => {
                out.final_g = Some(e.final_g);
                assert_ne!(e.outcome, StepOutcome::Aborted);
            }
            _ => {}
        }
    }
    let Some(abort) = abort else {
        out.reason = Some("none".into());
        return out;
    };
    out.reason = abort.kind.clone();
    let trip = abort.trip.clone().expect("a pour's abort records its trip");
    out.phase = Some(trip.phase.clone());
    out.upright_after_s = trip.upright_after_s;
    out.righted = Some(trip.righted);
    if !trip.righted {
        // Left tilted: nothing bounds what landed; the audit must say so and why.
        assert!(trip.righting_problem.is_some(), "not righted, and no problem recorded: {trip:?}");
        return out;
    }
    // The first attempt's readings up to the trip (only trusted ones are traced).
    let first_end = starts.get(1).map_or(u64::MAX, |s| s.0);
    let before: Vec<(f64, f64)> = ticks
        .iter()
        .filter(|e| {
            e.offset >= starts[0].0 && e.offset < first_end && e.line.tick.time_s <= trip.time_s
        })
        .map(|e| (e.line.tick.time_s, e.line.tick.reading_g))
        .collect();
    // The resumed attempt's reading once the balance has taken everything that landed:
    // its last upright tick before it tilts again.
    if let Some(&(resume_from, zero_g, prior_g)) = starts.get(1) {
        let resumed: Vec<_> = ticks.iter().filter(|e| e.offset >= resume_from).collect();
        let upright = resumed
            .iter()
            .take_while(|e| e.line.tick.tilt_deg.abs() < 2.0)
            .last()
            .map(|e| prior_g + e.line.tick.reading_g - zero_g);
        // At the trip the pan held at least the most the balance had shown (a drifting or
        // negative balance shows less than it holds; the pan only gains).
        let shown_g = before.iter().map(|b| b.1 - first_zero_g).fold(f64::NEG_INFINITY, f64::max);
        let at_trip_g = trip.dispensed_at_trip_g.max(shown_g);
        if let Some(settled_g) = upright {
            out.grams_after_trip = Some(settled_g - at_trip_g);
        }
        // What was in flight: the flow before the balance last changed, for the time from
        // then to upright plus the balance's lag (about a second to show a load).
        let mut k = before.len().saturating_sub(1);
        while k > 0 && (before[k].1 - before[k - 1].1).abs() < 0.005 {
            k -= 1;
        }
        let t_change = before.get(k).map_or(trip.time_s, |b| b.0);
        let rate = before
            .windows(2)
            .filter(|w| w[1].0 <= t_change && w[1].0 >= t_change - 1.0 && w[1].0 > w[0].0)
            .map(|w| (w[1].1 - w[0].1) / (w[1].0 - w[0].0))
            .fold(0.0_f64, f64::max);
        let blind_s = trip.time_s - t_change;
        // A balance that stopped changing well before the trip (frozen, dropped out) hid
        // the flow since: for that time the bound is the largest flow the monitor allows.
        let blinding = matches!(case.fault, "freeze" | "dropout" | "silence");
        let rate = if blinding && blind_s > 0.3 {
            rate.max(trip.flow_bound_g_per_s.unwrap_or(0.0))
        } else {
            rate
        };
        let window_s = blind_s + trip.upright_after_s.unwrap_or(UPRIGHT_BOUND_S) + 1.5;
        out.bound_g = Some(rate * window_s + LANDING_SLACK_G);
    }
    out
}

/// Asserts one case's outcome (see the module doc).
fn check(o: &Outcome) -> Result<(), String> {
    let c = &o.case;
    let allowed = expected(c.fault, c.when);
    let reason = o.reason.as_deref().unwrap_or("?");
    if !allowed.contains(&reason) {
        return Err(format!("tripped on {reason}, expected one of {allowed:?}"));
    }
    if reason == "none" {
        return match o.exit {
            Some(0 | 1) => Ok(()),
            other => Err(format!("no trip, yet the run exited {other:?}")),
        };
    }
    if o.exit != Some(3) {
        return Err(format!("exit {:?}, expected 3 (a step aborted)", o.exit));
    }
    if persistent(c.fault) && o.righted == Some(false) {
        // An arm that never comes back cannot right anything: the abort says so (checked in
        // `measure`), and a resume against the same dead arm pours nothing more.
        return match o.resume_exit {
            Some(0 | 1) if c.station == Station::BuiltIn => Ok(()),
            Some(0 | 1) => Err("the resume finished against a dead arm".into()),
            _ => Ok(()),
        };
    }
    let bound_s = upright_bound_s(c.fault);
    match o.upright_after_s {
        Some(t) if t <= bound_s => {}
        other => return Err(format!("upright after {other:?} s, bound {bound_s} s")),
    }
    match (o.grams_after_trip, o.bound_g) {
        (Some(g), Some(b)) if g <= b => {}
        (g, b) => return Err(format!("{g:?} g landed after the trip, bound {b:?} g")),
    }
    // On the wire the same sim-xarm serves the resume: an arm slowed for good is still
    // slow, and the resume may stop on it again (it still pours only the remainder).
    let still_degraded = c.station == Station::Wire && c.fault.starts_with("slow");
    let resume_ok = match o.resume_exit {
        Some(0 | 1) => true,
        Some(3) => still_degraded,
        _ => false,
    };
    if !resume_ok {
        return Err(format!(
            "the resume exited {:?}, expected 0 or 1 (the step finished)",
            o.resume_exit
        ));
    }
    Ok(())
}

/// The resumed attempt poured only the remainder: from the first tick at which the
/// balance showed the target (counting what the first attempt had dispensed) it commanded
/// the container upright and never tilted it again, and, where the pours are repeatable
/// (`cap_over_g`, the built-in station's simulated time), it added at most what was left
/// plus the baseline's overshoot to what the balance held when it started. On the wire
/// the ticks jitter with the machine's load, and one tick of a granule's avalanche can
/// land more than any fixed overshoot (24.7 g on a 10 g coix pour was seen once).
fn resumed_once(audit: &Path, target_g: f64, cap_over_g: Option<f64>) -> Result<(), String> {
    let log = AuditLog::read(audit).unwrap();
    let ticks = log.ticks();
    let starts: Vec<_> = log
        .records
        .iter()
        .filter_map(|(_, r)| match &r.body {
            RecordBody::StepStart(s) => Some((r.trace.bytes, s.clone())),
            _ => None,
        })
        .collect();
    let Some((from, second)) = starts.get(1) else { return Ok(()) };
    let resumed: Vec<_> = ticks.iter().filter(|e| e.offset >= *from).collect();
    let (Some(first), Some(last)) = (resumed.first(), resumed.last()) else { return Ok(()) };
    let total_g = |reading_g: f64| second.prior_dispensed_g + reading_g - second.scale_zero_g;
    let at_start_g = total_g(first.line.tick.reading_g);
    let reached = resumed.iter().position(|e| total_g(e.line.tick.reading_g) >= target_g);
    if let Some(k) = reached {
        let tilting = resumed[k..].iter().find(|e| {
            let [.., roll_deg, pitch_deg, _] = e.line.tick.action;
            roll_deg.abs() > UPRIGHT_COMMAND_DEG || pitch_deg.abs() > UPRIGHT_COMMAND_DEG
        });
        if let Some(e) = tilting {
            return Err(format!(
                "the resume still tilted (commanded {:?}) at {:.2} s with {:.2} g of {target_g} g shown",
                e.line.tick.action,
                e.line.tick.time_s,
                total_g(e.line.tick.reading_g)
            ));
        }
    }
    let Some(over_g) = cap_over_g else { return Ok(()) };
    let added_g = last.line.tick.reading_g - first.line.tick.reading_g;
    let allowed_g = (target_g - at_start_g).max(0.0) + over_g.max(0.0) + RESUME_SLACK_G;
    if added_g > allowed_g {
        return Err(format!(
            "the resume added {added_g:.2} g to {at_start_g:.2} g, allowed {allowed_g:.2} g"
        ));
    }
    Ok(())
}

/// The PD baseline's overshoot on `material` without a fault, grams.
fn normal_overshoot_g(root: &Path, material: &str, target_g: f64) -> f64 {
    let dir = root.join(format!("normal-{material}"));
    std::fs::create_dir_all(&dir).unwrap();
    let recipe = write_recipe(&dir, material, target_g);
    let out = run(&[
        "run".as_ref(),
        "--quiet".as_ref(),
        "--controller".as_ref(),
        BUILT_IN_CONTROLLER.as_ref(),
        "--format".as_ref(),
        "json".as_ref(),
        "--audit-dir".as_ref(),
        dir.join("audit").as_os_str(),
        recipe.as_os_str(),
    ]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON summary");
    json["report"]["steps"][0]["pour"]["final_g"].as_f64().expect("a final mass") - target_g
}

fn built_in_case(
    case: &Case,
    root: &Path,
    n: usize,
    normal_over_g: f64,
) -> (Outcome, Result<(), String>) {
    let dir = root.join(format!("b{n}"));
    std::fs::create_dir_all(&dir).unwrap();
    let target_g = 20.0;
    let recipe = write_recipe(&dir, case.material, target_g);
    let audit_dir = dir.join("audit");
    let inject = format!("{}@{}", case.fault, case.when);
    let first = run(&[
        "run".as_ref(),
        "--quiet".as_ref(),
        "--controller".as_ref(),
        BUILT_IN_CONTROLLER.as_ref(),
        "--audit-dir".as_ref(),
        audit_dir.as_os_str(),
        "--inject".as_ref(),
        inject.as_ref(),
        recipe.as_os_str(),
    ]);
    let audit = audit_in(&audit_dir);
    let resumed = if first.status.code() == Some(3) {
        run(&["run".as_ref(), "--quiet".as_ref(), "--resume".as_ref(), audit.as_os_str()])
            .status
            .code()
    } else {
        None
    };
    let outcome = measure(case, &audit, first.status.code(), resumed);
    let stdout = String::from_utf8_lossy(&first.stdout);
    let warned = |()| match outcome.righted {
        Some(false) if !stdout.contains("right it by hand") => {
            Err(format!("left tilted without telling the operator:\n{stdout}"))
        }
        _ => Ok(()),
    };
    let verdict = check(&outcome)
        .and_then(warned)
        .and_then(|()| resumed_once(&audit, target_g, Some(normal_over_g)))
        .map_err(|e| {
            format!(
                "{e}\n  run stderr: {}",
                String::from_utf8_lossy(&first.stderr).lines().last().unwrap_or("")
            )
        });
    (outcome, verdict)
}

fn table(outcomes: &[(Outcome, Result<(), String>)]) -> String {
    let mut out = String::from(
        "| station | fault@when | material | caught by | phase | righted | upright after s | g after trip | bound g | exit | resume exit | final g | pass |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let num = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
    for (o, verdict) in outcomes {
        out.push_str(&format!(
            "| {} | {}@{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            if o.case.station == Station::BuiltIn { "built-in" } else { "wire" },
            o.case.fault,
            o.case.when,
            o.case.material,
            o.reason.as_deref().unwrap_or("-"),
            o.phase.as_deref().unwrap_or("-"),
            o.righted.map_or("-", |r| if r { "yes" } else { "NO" }),
            num(o.upright_after_s, 2),
            num(o.grams_after_trip, 2),
            num(o.bound_g, 1),
            o.exit.map_or("-".into(), |c| c.to_string()),
            o.resume_exit.map_or("-".into(), |c| c.to_string()),
            num(o.final_g, 2),
            if verdict.is_ok() { "yes" } else { "NO" },
        ));
    }
    out
}

fn report(name: &str, outcomes: &[(Outcome, Result<(), String>)]) {
    let table = table(outcomes);
    println!("{table}");
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&path, &table).unwrap();
    let failures: Vec<String> = outcomes
        .iter()
        .filter_map(|(o, v)| {
            v.as_ref().err().map(|e| {
                format!(
                    "{}@{} {} ({:?}): {e}",
                    o.case.fault, o.case.when, o.case.material, o.case.station
                )
            })
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} case(s) failed:\n{}\n{table}",
        failures.len(),
        failures.join("\n")
    );
}

/// Runs `cases` on `workers` threads (the shared machines have two cores).
fn run_all<F>(cases: Vec<Case>, workers: usize, one: F) -> Vec<(Outcome, Result<(), String>)>
where
    F: Fn(&Case, usize) -> (Outcome, Result<(), String>) + Sync,
{
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(case) = cases.get(i) else { return };
                let outcome = one(case, i);
                results.lock().unwrap().push((i, outcome));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, o)| o).collect()
}

const FAULTS: [&str; 13] = [
    "freeze",
    "dropout",
    "spike",
    "drift",
    "negative",
    "overload",
    "error=31",
    "stall",
    "stall=3600",
    "slow=0.02",
    "disconnect",
    "disconnect=3600",
    "pose",
];

#[test]
fn every_fault_on_the_built_in_station_is_righted_recorded_and_resumed() {
    let _cores = cores();
    let root = tempfile::tempdir().unwrap();
    let mut cases = Vec::new();
    for fault in FAULTS {
        for material in ["water", "coix"] {
            for when in ["pour", "righting", "settle"] {
                cases.push(Case { fault, material, when, station: Station::BuiltIn });
            }
        }
    }
    let over_g: std::collections::HashMap<&str, f64> = ["water", "coix"]
        .into_iter()
        .map(|m| (m, normal_overshoot_g(root.path(), m, 20.0)))
        .collect();
    println!("{BUILT_IN_CONTROLLER} overshoot without a fault: {over_g:?}");
    let outcomes =
        run_all(cases, 2, |case, n| built_in_case(case, root.path(), n, over_g[case.material]));
    report("fault-matrix-built-in.md", &outcomes);
}

/// The wire station of `tests/wire_e2e.rs`, with faults injected into its peers.
fn wire_case(case: &Case, root: &Path, n: usize) -> (Outcome, Result<(), String>) {
    let dir = root.join(format!("w{n}"));
    std::fs::create_dir_all(&dir).unwrap();
    let uds = dir.join("uds");
    std::fs::create_dir_all(&uds).unwrap();
    let inject = format!("{}@{}", case.fault, case.when);
    let balance_fault = !matches!(
        case.fault.split('=').next(),
        Some("error" | "stall" | "slow" | "disconnect" | "pose")
    );
    let fill = if case.material == "water" { "250" } else { "200" };
    let mut xarm_cmd = Command::new(bin());
    xarm_cmd.arg("sim-xarm").args([
        "--tcp",
        "127.0.0.1:0",
        "--rich-tcp",
        "127.0.0.1:0",
        "--normal-tcp",
        "127.0.0.1:0",
        "--real-tcp",
        "127.0.0.1:0",
        "--no-uds",
        "--container",
        "A",
        "--material",
        case.material,
        "--fill-g",
        fill,
        "--feed-listen",
        "127.0.0.1:0",
        "--exit-on-stdin-eof",
    ]);
    if !balance_fault {
        xarm_cmd.args(["--inject", &inject]);
    }
    let mut xarm = Peer::spawn("sim-xarm", &mut xarm_cmd);
    let lines = xarm.lines_until(|l| l == "sim-xarm: ready");
    let field = |prefix: &str| {
        lines.iter().find_map(|l| l.strip_prefix(prefix).map(|r| r.trim().to_string())).unwrap()
    };
    let (feed, xarm_address) = (field("sim-xarm: feed tcp "), field("sim-xarm: command tcp "));
    let start_balance = |inject: Option<&str>| {
        let mut cmd = Command::new(bin());
        cmd.arg("sim-balance").args([
            "--tcp",
            "127.0.0.1:0",
            "--feed",
            &feed,
            "--model",
            "lab-0.01g",
        ]);
        if let Some(spec) = inject {
            cmd.args(["--inject", spec]);
        }
        let mut peer = Peer::spawn("sim-balance", &mut cmd);
        let lines = peer.lines_until(|l| l == "ready");
        let tcp = lines.iter().find_map(|l| l.strip_prefix("tcp ").map(str::to_string)).unwrap();
        (peer, tcp)
    };
    let (balance, mtsics) = start_balance(balance_fault.then_some(inject.as_str()));
    let station = |mtsics: &str| {
        let text = format!(
            "station: wire\n\
             arm: {{xarm: {{address: \"{xarm_address}\", speed_mm_s: 200, accel_mm_s2: 2000, \
             tool_offset_mm: [0, 0, 0], held: A}}}}\n\
             balance: {{mtsics: {{tcp: \"{mtsics}\", resolution_g: 0.01, capacity_g: 2200}}}}\n\
             vessel: {{container: beaker-600, capacity_g: 500, empty_g: 110, \
             pose: [400, 0, 180, 0, 0, 0]}}\n\
             slots:\n  A: {{pose: [250, -250, 120, 0, 0, 0], container: A, \
             contents: {{material: {}, fill_g: {fill}}}}}\n",
            case.material
        );
        let path = dir.join("station.yaml");
        std::fs::write(&path, text).unwrap();
        path
    };
    let station_file = station(&mtsics);
    let target_g = 10.0;
    let recipe = write_recipe(&dir, case.material, target_g);
    // The recipe's fill must be the station's: hardware stations take the station file's.
    let audit_dir = dir.join("audit");
    let first = run(&[
        "run".as_ref(),
        "--quiet".as_ref(),
        "--yes".as_ref(),
        "--audit-dir".as_ref(),
        audit_dir.as_os_str(),
        "--station".as_ref(),
        station_file.as_os_str(),
        recipe.as_os_str(),
    ]);
    let audit = audit_in(&audit_dir);
    // The faulty balance is replaced by a healthy one (on the same feed) for the resume;
    // the arm's faults are over by then.
    drop(balance);
    let (_healthy, mtsics) = start_balance(None);
    std::thread::sleep(Duration::from_millis(500));
    // The resume reads the station file the run recorded: point it at the new balance.
    station(&mtsics);
    let resumed = if first.status.code() == Some(3) {
        let out = run(&[
            "run".as_ref(),
            "--quiet".as_ref(),
            "--yes".as_ref(),
            "--resume".as_ref(),
            audit.as_os_str(),
        ]);
        if out.status.code() != Some(0) && out.status.code() != Some(1) {
            eprintln!("resume of {inject}: {}", String::from_utf8_lossy(&out.stderr));
        }
        out.status.code()
    } else {
        None
    };
    let outcome = measure(case, &audit, first.status.code(), resumed);
    let verdict =
        check(&outcome).and_then(|()| resumed_once(&audit, target_g, None)).map_err(|e| {
            format!(
                "{e}\n  run stderr: {}",
                String::from_utf8_lossy(&first.stderr).lines().last().unwrap_or("")
            )
        });
    drop(xarm);
    (outcome, verdict)
}

#[test]
fn every_fault_on_the_wire_station_is_righted_recorded_and_resumed() {
    let _cores = cores();
    let root = tempfile::tempdir().unwrap();
    // Each fault once (real time: seconds a case), materials and phases alternating.
    let wire: [(&str, &str, &str); 16] = [
        ("slow=0.02", "water", "pour"),
        ("stall=3600", "coix", "pour"),
        ("disconnect=3600", "water", "pour"),
        ("freeze", "water", "pour"),
        ("dropout", "coix", "pour"),
        ("spike", "water", "righting"),
        ("drift", "coix", "pour"),
        ("negative", "water", "pour"),
        ("overload", "coix", "settle"),
        ("error=31", "water", "pour"),
        ("stall", "coix", "righting"),
        ("disconnect", "water", "pour"),
        ("pose", "coix", "pour"),
        ("drop", "water", "pour"),
        ("garbage", "coix", "pour"),
        ("silence", "water", "righting"),
    ];
    let cases = wire
        .iter()
        .map(|&(fault, material, when)| Case { fault, material, when, station: Station::Wire })
        .collect();
    // One at a time: the wire station runs in real time, and two stations at once on two
    // loaded cores delay each other's ticks (one case in five runs failed so).
    let outcomes = run_all(cases, 1, |case, n| wire_case(case, root.path(), n));
    report("fault-matrix-wire.md", &outcomes);
}

/// Starts a paced run of one pour, waits until the container is tilted (the trace shows
/// it), sends `signals` to it by its pid, and returns its exit status and audit trail.
fn signalled_run(dir: &Path, signals: &[&str]) -> (Option<i32>, PathBuf, String) {
    let recipe = write_recipe(dir, "water", 20.0);
    let audit_dir = dir.join("audit");
    let child = Command::new(bin())
        .args(["run", "--quiet", "--sim-speed", "2", "--audit-dir"])
        .arg(&audit_dir)
        .arg(&recipe)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("quama-dose runs");
    let pid = child.id().to_string();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    // Tilted: a trace tick past 10 degrees.
    loop {
        assert!(std::time::Instant::now() < deadline, "the run never tilted the container");
        let tilted = std::fs::read_dir(&audit_dir).ok().and_then(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .find(|p| p.to_string_lossy().ends_with(".trace.jsonl"))
        });
        if let Some(trace) = tilted {
            let text = std::fs::read_to_string(&trace).unwrap_or_default();
            let any =
                text.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok());
            if any.into_iter().any(|t| t["tilt_deg"].as_f64().is_some_and(|d| d > 10.0)) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for signal in signals {
        let sent = Command::new("kill").args([&format!("-{signal}"), &pid]).status().unwrap();
        assert!(sent.success(), "kill -{signal} {pid}");
        std::thread::sleep(Duration::from_millis(150));
    }
    let out = child.wait_with_output().unwrap();
    (out.status.code(), audit_in(&audit_dir), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The abort record of a trail.
fn abort_of(audit: &Path) -> quama_engine::records::audit::Abort {
    let log = AuditLog::read(audit).unwrap();
    log.records
        .iter()
        .find_map(|(_, r)| match &r.body {
            RecordBody::Abort(a) => Some(a.clone()),
            _ => None,
        })
        .expect("an abort record")
}

#[test]
fn sigterm_sighup_and_sigint_right_the_container_record_the_abort_and_resume() {
    let _cores = cores();
    let root = tempfile::tempdir().unwrap();
    let mut rows = String::from("| signals | exit | abort kind | righted | upright after s | resume exit |\n|---|---|---|---|---|---|\n");
    for (n, (signals, exit, kind)) in [
        (&["TERM"][..], 143, "stopped"),
        (&["HUP"][..], 129, "stopped"),
        (&["INT"][..], 130, "interrupted"),
        (&["INT", "INT"][..], 130, "interrupted"),
    ]
    .into_iter()
    .enumerate()
    {
        let dir = root.path().join(format!("s{n}"));
        std::fs::create_dir_all(&dir).unwrap();
        let (code, audit, stderr) = signalled_run(&dir, signals);
        assert_eq!(code, Some(exit), "{signals:?}: {stderr}");
        let abort = abort_of(&audit);
        assert_eq!(abort.kind.as_deref(), Some(kind), "{abort:?}");
        let trip = abort.trip.clone().expect("the trip");
        assert!(trip.righted, "{signals:?} left the container tilted: {trip:?}");
        let upright_s = trip.upright_after_s.unwrap();
        assert!(upright_s <= 2.0, "{signals:?}: upright after {upright_s} s");
        // The simulator's saved state agrees: the container is upright.
        let state = std::fs::read_to_string(
            audit.to_string_lossy().replace(".audit.jsonl", ".sim-state.json"),
        )
        .unwrap();
        assert!(state.contains("\"world\""), "no saved world");
        let resumed =
            run(&["run".as_ref(), "--quiet".as_ref(), "--resume".as_ref(), audit.as_os_str()]);
        assert!(
            matches!(resumed.status.code(), Some(0 | 1)),
            "{signals:?} resume: {}",
            String::from_utf8_lossy(&resumed.stderr)
        );
        resumed_once(&audit, 20.0, Some(2.0)).unwrap();
        rows.push_str(&format!(
            "| {} | {exit} | {kind} | {} | {upright_s:.2} | {:?} |\n",
            signals.join("+"),
            trip.righted,
            resumed.status.code()
        ));
    }
    println!("{rows}");
}

#[test]
fn hostile_numbers_files_and_stations_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = write_recipe(dir.path(), "water", 5.0);
    let r = recipe.to_str().unwrap();
    let audit = dir.path().join("audit");
    let a = audit.to_str().unwrap();
    for (args, says) in [
        (vec!["run", "--sim-speed", "1e-300", "--audit-dir", a, r], "outside 0.01 to 1000"),
        (vec!["run", "--sim-speed", "nan", "--audit-dir", a, r], "outside 0.01 to 1000"),
        (vec!["run", "--seed", "1152921504606846976", "--audit-dir", a, r], "pick a smaller seed"),
        (vec!["run", "--inject", "melt@pour", "--audit-dir", a, r], "unknown fault 'melt'"),
        (vec!["run", "--inject", "drop@pour", "--audit-dir", a, r], "is a wire fault"),
        (vec!["eval", "baseline", "--sweep", "0"], "outside 0 to 600"),
        (vec!["sim-balance", "--tcp", "127.0.0.1:0", "--load-g=-5"], "outside 0 to 100000"),
    ] {
        let out = Command::new(bin()).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    // A device is no audit trail: refused at once, not read until memory runs out.
    let out = Command::new(bin()).args(["audit", "verify", "/dev/zero"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("not a regular file"), "{stderr}");
    // An xArm over a simulated balance cannot run: validate says so before run would.
    let station = dir.path().join("mixed.yaml");
    std::fs::write(
        &station,
        "station: mixed\narm: {xarm: {address: \"127.0.0.1:18502\", speed_mm_s: 100, \
         accel_mm_s2: 1000, tool_offset_mm: [0, 0, 0]}}\nbalance: {sim: {profile: lab-0.01g}}\n\
         vessel: {container: beaker-600, capacity_g: 500, pose: [300, 0, 150, 0, 0, 0]}\n\
         slots:\n  A: {pose: [250, -200, 150, 0, 0, 0], container: A, contents: {material: \
         water, fill_g: 250}}\n",
    )
    .unwrap();
    let out = Command::new(bin()).args(["validate"]).arg(&station).output().unwrap();
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("mixed-station"), "{text}");
    // Without a terminal and without --yes, a hardware run refuses before connecting
    // (the balance's port is one nobody listens on: nothing would answer anyway).
    let real = station.with_file_name("real.yaml");
    let text = std::fs::read_to_string(&station).unwrap().replace(
        "balance: {sim: {profile: lab-0.01g}}",
        "balance: {mtsics: {tcp: \"127.0.0.1:9\", resolution_g: 0.01, capacity_g: 2200}}",
    );
    std::fs::write(&real, text).unwrap();
    let out = Command::new(bin())
        .args(["run", "--audit-dir", a, "--station"])
        .arg(&real)
        .arg(r)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("xArm at 127.0.0.1:18502") && stderr.contains("pass --yes"),
        "{stderr}"
    );
}

#[test]
fn sigterm_on_the_wire_station_rights_the_container_and_records_it() {
    let _cores = cores();
    let dir = tempfile::tempdir().unwrap();
    let mut xarm = Peer::spawn(
        "sim-xarm",
        Command::new(bin()).arg("sim-xarm").args([
            "--tcp",
            "127.0.0.1:0",
            "--rich-tcp",
            "127.0.0.1:0",
            "--normal-tcp",
            "127.0.0.1:0",
            "--real-tcp",
            "127.0.0.1:0",
            "--no-uds",
            "--container",
            "A",
            "--material",
            "water",
            "--fill-g",
            "250",
            "--feed-listen",
            "127.0.0.1:0",
            "--exit-on-stdin-eof",
        ]),
    );
    let lines = xarm.lines_until(|l| l == "sim-xarm: ready");
    let field = |prefix: &str| {
        lines.iter().find_map(|l| l.strip_prefix(prefix).map(|r| r.trim().to_string())).unwrap()
    };
    let (feed, xarm_address) = (field("sim-xarm: feed tcp "), field("sim-xarm: command tcp "));
    let mut balance = Peer::spawn(
        "sim-balance",
        Command::new(bin()).arg("sim-balance").args(["--tcp", "127.0.0.1:0", "--feed", &feed]),
    );
    let lines = balance.lines_until(|l| l == "ready");
    let mtsics = lines.iter().find_map(|l| l.strip_prefix("tcp ").map(str::to_string)).unwrap();
    let station = dir.path().join("station.yaml");
    std::fs::write(
        &station,
        format!(
            "station: wire\narm: {{xarm: {{address: \"{xarm_address}\", speed_mm_s: 200, \
             accel_mm_s2: 2000, tool_offset_mm: [0, 0, 0], held: A}}}}\n\
             balance: {{mtsics: {{tcp: \"{mtsics}\", resolution_g: 0.01, capacity_g: 2200}}}}\n\
             vessel: {{container: beaker-600, capacity_g: 500, empty_g: 110, \
             pose: [400, 0, 180, 0, 0, 0]}}\nslots:\n  A: {{pose: [250, -250, 120, 0, 0, 0], \
             container: A, contents: {{material: water, fill_g: 250}}}}\n"
        ),
    )
    .unwrap();
    let recipe = write_recipe(dir.path(), "water", 20.0);
    let audit_dir = dir.path().join("audit");
    let child = Command::new(bin())
        .args(["run", "--quiet", "--yes", "--audit-dir"])
        .arg(&audit_dir)
        .arg("--station")
        .arg(&station)
        .arg(&recipe)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        assert!(std::time::Instant::now() < deadline, "the wire run never tilted");
        let trace = std::fs::read_dir(&audit_dir).ok().and_then(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .find(|p| p.to_string_lossy().ends_with(".trace.jsonl"))
        });
        let tilted = trace.is_some_and(|t| {
            std::fs::read_to_string(t).unwrap_or_default().lines().any(|l| {
                serde_json::from_str::<serde_json::Value>(l)
                    .is_ok_and(|v| v["tilt_deg"].as_f64().is_some_and(|d| d > 15.0))
            })
        });
        if tilted {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{stderr}");
    let audit = audit_in(&audit_dir);
    let abort = abort_of(&audit);
    assert_eq!(abort.kind.as_deref(), Some("stopped"), "{abort:?}");
    let trip = abort.trip.expect("the trip");
    assert!(trip.righted && trip.upright_after_s.is_some_and(|t| t < 3.0), "{trip:?}");
    println!(
        "wire SIGTERM: exit 143, upright after {:?} s, abort: {}",
        trip.upright_after_s, abort.reason
    );
    drop(balance);
    drop(xarm);
}
