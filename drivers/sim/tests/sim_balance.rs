//! The simulated balance alone: readability, update rate, lag, noise, stable flag, tare,
//! zero, capacity and overload; and its calibration against a real capture.
//!
//! Calibration: the A&D capture in tests/data (5 g set on and lifted off ten times) is
//! replayed through `BalanceModel::and_0_1mg()`. Each step's time is aligned by least
//! squares on a noise-free copy of the model; then the noisy model runs the whole session
//! and is read at the capture's frame times. Reported (with `-- --nocapture`) and bounded:
//! frame RMSE over the additions and over everything (removals are distorted by the hand
//! pressing the pan, so their bound is loose), the fitted first-order time constant, the
//! settle time to 2 mg and the stable-flag latency, capture against model.

use quama_sim::{BalanceModel, BalanceSim};
use quama_station::WeightStatus;

const CAPTURE: &str = include_str!("data/balance_capture_5g_10d.csv");
const DT_S: f64 = 0.001;

#[derive(Debug, Clone, Copy)]
struct Frame {
    t_s: f64,
    grams: f64,
    stable: bool,
}

fn capture() -> Vec<Frame> {
    CAPTURE
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.trim().split(',').collect();
            if f.len() != 4 || f[0] != "D" {
                return None;
            }
            Some(Frame {
                t_s: f[1].parse::<f64>().ok()? / 1000.0,
                grams: f[2].parse().ok()?,
                stable: f[3] == "S",
            })
        })
        .collect()
}

/// One load change seen in the capture: index of the first frame that moved.
#[derive(Debug, Clone, Copy)]
struct Event {
    first: usize,
    load_after_g: f64,
}

fn events(frames: &[Frame], plateau_g: f64) -> Vec<Event> {
    let mut out = Vec::new();
    let mut on = false;
    for i in 1..frames.len() {
        let g = frames[i].grams;
        if !on && g > plateau_g / 2.0 {
            let mut j = i;
            while j > 0 && frames[j - 1].grams > 0.01 {
                j -= 1;
            }
            out.push(Event { first: j, load_after_g: plateau_g });
            on = true;
        } else if on && g < plateau_g / 2.0 {
            let mut j = i;
            while j > 0 && (frames[j - 1].grams - plateau_g).abs() > 0.01 {
                j -= 1;
            }
            out.push(Event { first: j, load_after_g: 0.0 });
            on = false;
        }
    }
    out
}

/// Runs a balance over a load schedule [(t, load)], returning the latest frame at each
/// query time.
fn replay(
    model: BalanceModel,
    seed: u64,
    schedule: &[(f64, f64)],
    queries: &[f64],
) -> Vec<(f64, bool)> {
    let mut sim = BalanceSim::new(model, seed);
    let mut out = Vec::with_capacity(queries.len());
    let mut k = 0;
    let mut load = 0.0;
    for &q in queries {
        while sim.time_s() < q - 1e-9 {
            while k < schedule.len() && schedule[k].0 <= sim.time_s() + 1e-12 {
                load = schedule[k].1;
                k += 1;
            }
            sim.step(DT_S, load);
        }
        let r = sim.reading(q);
        out.push((r.grams, r.status == WeightStatus::Stable));
    }
    out
}

/// Least-squares time of one step, on the noise-free model, over its first 1.5 s.
fn align(model: BalanceModel, frames: &[Frame], ev: Event, before_g: f64) -> f64 {
    let quiet = BalanceModel { noise_sd_g: 0.0, ..model };
    let lo = frames[ev.first - 1].t_s - 0.25;
    let hi = frames[ev.first].t_s + 0.1;
    let window: Vec<&Frame> =
        frames[ev.first - 1..].iter().take_while(|f| f.t_s < frames[ev.first].t_s + 1.5).collect();
    let mut best = (f64::INFINITY, lo);
    let mut t = lo;
    while t <= hi {
        // Start about 2 s early at the old load so the filter is settled, on the frame grid
        // of the full replay so that frames fall at the same instants.
        let period = 1.0 / model.update_hz;
        let start = ((window[0].t_s - 2.0) / period).floor() * period;
        let sched = [(0.0, before_g), (t - start, ev.load_after_g)];
        let q: Vec<f64> = window.iter().map(|f| f.t_s - start).collect();
        let sim = replay(quiet, 0, &sched, &q);
        let err: f64 = sim.iter().zip(&window).map(|(s, f)| (s.0 - f.grams).powi(2)).sum();
        if err < best.0 {
            best = (err, t);
        }
        t += 0.005;
    }
    best.1
}

/// First-order-plus-delay fit y = A (1 - exp(-(t - t0)/tau)) over a rise; returns tau.
fn fit_tau(points: &[(f64, f64)], final_g: f64) -> f64 {
    let mut best = (f64::INFINITY, 0.0);
    let t_first = points[0].0;
    for i in 0..300 {
        let t0 = t_first - 0.1 + i as f64 * 0.002;
        for j in 1..200 {
            let tau = j as f64 * 0.002;
            let err: f64 = points
                .iter()
                .map(|&(t, g)| {
                    let m = if t > t0 { final_g * (1.0 - (-(t - t0) / tau).exp()) } else { 0.0 };
                    (m - g).powi(2)
                })
                .sum();
            if err < best.0 {
                best = (err, tau);
            }
        }
    }
    best.1
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Settle (to 2 mg for two frames) and stable latency after each addition's first frame.
fn settle_and_latency(
    series: &[(f64, f64, bool)],
    adds: &[(usize, usize)],
    plateau_g: f64,
) -> (Vec<f64>, Vec<f64>) {
    let (mut settle, mut latency) = (Vec::new(), Vec::new());
    for &(first, end) in adds {
        let t0 = series[first].0;
        if let Some(k) = (first..end.saturating_sub(1))
            .find(|&k| (k..k + 2).all(|m| (series[m].1 - plateau_g).abs() < 0.002))
        {
            settle.push(series[k].0 - t0);
        }
        if let Some(k) = (first..end).find(|&k| series[k].2) {
            latency.push(series[k].0 - t0);
        }
    }
    (settle, latency)
}

#[test]
fn calibrated_against_the_captured_a_and_d_balance() {
    let frames = capture();
    assert!(frames.len() > 200, "capture parsed: {} frames", frames.len());
    // The mean response; its step-to-step spread is the next test's.
    let model = BalanceModel { lag_spread: 0.0, ..BalanceModel::and_0_1mg() };
    let plateau_g = 5.0067;
    let evs = events(&frames, plateau_g);
    assert_eq!(evs.len(), 20, "ten additions and ten removals");
    let schedule = |model: BalanceModel| {
        let mut schedule = vec![(0.0, 0.0)];
        let mut before = 0.0;
        for ev in &evs {
            schedule.push((align(model, &frames, *ev, before), ev.load_after_g));
            before = ev.load_after_g;
        }
        schedule
    };
    let queries: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    let sim = replay(model, 3, &schedule(model), &queries);
    // The same model with a frame at every millisecond: its value at the capture's frame
    // instants is the shape of the response without the frame-phase error (the real
    // balance's frame instants are only known through the capture's timestamps).
    let dense_model = BalanceModel { update_hz: 1000.0, ..model };
    let dense = replay(dense_model, 3, &schedule(dense_model), &queries);

    // Additions: from the frame before each addition to the frame before its removal.
    let adds: Vec<(usize, usize)> =
        evs.chunks(2).filter(|c| c.len() == 2).map(|c| (c[0].first, c[1].first)).collect();
    let rmse_over_adds = |series: &[(f64, bool)]| {
        let sq: Vec<f64> = adds
            .iter()
            .flat_map(|&(a, r)| (a - 1..r).map(|k| (series[k].0 - frames[k].grams).powi(2)))
            .collect();
        ((sq.iter().sum::<f64>() / sq.len() as f64).sqrt(), sq.len())
    };
    let (rmse_add, n_add) = rmse_over_adds(&sim);
    if std::env::var("QUAMA_DEBUG_BALANCE").is_ok() {
        for &(a, r) in &adds {
            for k in a - 1..r.min(a + 8) {
                println!(
                    "{:.3} cap {:.4} grid {:.4} dense {:.4}",
                    frames[k].t_s, frames[k].grams, sim[k].0, dense[k].0
                );
            }
        }
    }
    let (rmse_shape, _) = rmse_over_adds(&dense);
    let rmse_all = (sim.iter().zip(&frames).map(|(s, f)| (s.0 - f.grams).powi(2)).sum::<f64>()
        / frames.len() as f64)
        .sqrt();

    let rise = |pick: &dyn Fn(usize) -> f64, first: usize| -> Vec<(f64, f64)> {
        (first - 1..first + 5).map(|k| (frames[k].t_s, pick(k))).collect()
    };
    let tau_cap = median(
        adds.iter().map(|&(a, _)| fit_tau(&rise(&|k| frames[k].grams, a), plateau_g)).collect(),
    );
    let tau_sim =
        median(adds.iter().map(|&(a, _)| fit_tau(&rise(&|k| sim[k].0, a), plateau_g)).collect());

    let cap_series: Vec<(f64, f64, bool)> =
        frames.iter().map(|f| (f.t_s, f.grams, f.stable)).collect();
    let sim_series: Vec<(f64, f64, bool)> =
        frames.iter().zip(&sim).map(|(f, s)| (f.t_s, s.0, s.1)).collect();
    let (settle_cap, lat_cap) = settle_and_latency(&cap_series, &adds, plateau_g);
    let (settle_sim, lat_sim) = settle_and_latency(&sim_series, &adds, plateau_g);
    let (settle_cap, settle_sim) = (median(settle_cap), median(settle_sim));
    let (n_lat_cap, n_lat_sim) = (lat_cap.len(), lat_sim.len());
    let (lat_cap, lat_sim) = (median(lat_cap), median(lat_sim));

    // Quiet noise: frame-to-frame spread on the plateaus, once settled (1.3 s after onset).
    let frame_noise = |series: &[(f64, f64, bool)]| {
        let d: Vec<f64> = adds
            .iter()
            .flat_map(|&(a, r)| {
                let t0 = series[a].0 + 1.3;
                (a..r - 1).filter(move |&k| series[k].0 > t0).map(|k| series[k + 1].1 - series[k].1)
            })
            .collect();
        (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64 / 2.0).sqrt()
    };
    let (noise_cap, noise_sim) = (frame_noise(&cap_series), frame_noise(&sim_series));

    println!("balance calibration, A&D capture vs BalanceModel::and_0_1mg():");
    println!(
        "  quiet frame noise           capture {:.2} mg, model {:.2} mg",
        noise_cap * 1000.0,
        noise_sim * 1000.0
    );
    println!(
        "  frame RMSE over additions   {:.1} mg ({n_add} frames; 5.2 Hz frame grid)",
        rmse_add * 1000.0
    );
    println!(
        "  shape RMSE over additions   {:.1} mg (model sampled at the capture's instants)",
        rmse_shape * 1000.0
    );
    println!(
        "  frame RMSE over all frames  {:.1} mg (removals distorted by the hand)",
        rmse_all * 1000.0
    );
    println!("  fitted time constant        capture {tau_cap:.3} s, model {tau_sim:.3} s");
    println!("  settle to 2 mg              capture {settle_cap:.2} s, model {settle_sim:.2} s (medians)");
    println!(
        "  stable-flag latency         capture {lat_cap:.2} s ({n_lat_cap}/10 steps), model {lat_sim:.2} s ({n_lat_sim}/10)"
    );
    assert!(rmse_add < 0.1, "addition RMSE {rmse_add} g");
    assert!(rmse_shape < 0.06, "addition shape RMSE {rmse_shape} g");
    assert!(rmse_all < 1.6, "overall RMSE {rmse_all} g");
    assert!((tau_sim / tau_cap - 1.0).abs() < 0.2, "tau {tau_sim} vs {tau_cap}");
    assert!((settle_sim - settle_cap).abs() < 0.25, "settle {settle_sim} vs {settle_cap}");
    assert!((lat_sim - lat_cap).abs() < 0.4, "stable latency {lat_sim} vs {lat_cap}");
    assert!(n_lat_sim >= 5, "the model should flag most plateaus stable");
    // The capture's plateaus also creep and ring after the impact, which the model leaves
    // out; its own noise is a slow drift that keeps the stable flag as the capture's does.
    assert!(
        noise_sim > noise_cap / 4.0 && noise_sim < noise_cap * 2.0,
        "noise {noise_sim} vs {noise_cap}"
    );
}

fn cv(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (mean, sd / mean)
}

#[test]
fn lag_varies_from_step_to_step_as_in_the_capture() {
    // Each of the capture's ten additions gets its own first-order fit; the model, with
    // its seeded step-to-step spread, is replayed over the same schedule (aligned on the
    // mean model) and fitted the same way, over several seeds.
    let frames = capture();
    let plateau_g = 5.0067;
    let evs = events(&frames, plateau_g);
    let mean_model = BalanceModel { lag_spread: 0.0, ..BalanceModel::and_0_1mg() };
    let mut schedule = vec![(0.0, 0.0)];
    let mut before = 0.0;
    for ev in &evs {
        schedule.push((align(mean_model, &frames, *ev, before), ev.load_after_g));
        before = ev.load_after_g;
    }
    let adds: Vec<usize> = evs.iter().filter(|e| e.load_after_g > 0.0).map(|e| e.first).collect();
    let rise = |series: &dyn Fn(usize) -> f64, first: usize| -> Vec<(f64, f64)> {
        (first - 1..first + 5).map(|k| (frames[k].t_s, series(k))).collect()
    };
    let taus_cap: Vec<f64> =
        adds.iter().map(|&a| fit_tau(&rise(&|k| frames[k].grams, a), plateau_g)).collect();
    let (tau_cap, cv_cap) = cv(&taus_cap);
    let queries: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    let spread_of = |model: BalanceModel| {
        let mut cvs = Vec::new();
        for seed in 0..4 {
            let sim = replay(model, seed, &schedule, &queries);
            let taus: Vec<f64> =
                adds.iter().map(|&a| fit_tau(&rise(&|k| sim[k].0, a), plateau_g)).collect();
            cvs.push(cv(&taus).1);
        }
        cvs.iter().sum::<f64>() / cvs.len() as f64
    };
    let cv_model = spread_of(BalanceModel::and_0_1mg());
    let cv_fixed = spread_of(mean_model);
    println!(
        "per-addition time constant: capture mean {tau_cap:.3} s, CV {:.0} %; model CV {:.0} % (lag_spread {}), {:.0} % without it (frame phase alone)",
        cv_cap * 100.0,
        cv_model * 100.0,
        BalanceModel::and_0_1mg().lag_spread,
        cv_fixed * 100.0
    );
    assert!(cv_model > 0.6 * cv_cap && cv_model < 1.6 * cv_cap, "{cv_model} vs {cv_cap}");
    assert!(cv_fixed < cv_model, "the spread comes from the model, not the frame grid");
}

fn run_constant(
    model: BalanceModel,
    load_g: f64,
    seconds: f64,
) -> (BalanceSim, Vec<quama_station::ScaleReading>) {
    let mut sim = BalanceSim::new(model, 11);
    let mut frames = Vec::new();
    let mut last_t = -1.0;
    while sim.time_s() < seconds {
        sim.step(DT_S, load_g);
        let r = sim.latest();
        if r.time_s > last_t {
            frames.push(r);
            last_t = r.time_s;
        }
    }
    (sim, frames)
}

#[test]
fn frames_come_at_the_update_rate_rounded_to_the_readability() {
    let (_, frames) = run_constant(BalanceModel::kitchen_0_1g(), 123.456, 10.0);
    let n = frames.len() as f64;
    assert!((n / 10.0 - 5.0).abs() < 0.2, "5 frames/s, got {}", n / 10.0);
    for f in &frames[20..] {
        let d = f.grams / 0.1;
        assert!((d - d.round()).abs() < 1e-6, "rounded to 0.1 g: {}", f.grams);
        assert!((f.grams - 123.456).abs() < 0.25);
    }
}

#[test]
fn first_order_lag_reaches_63_percent_at_the_time_constant() {
    let model = BalanceModel {
        noise_sd_g: 0.0,
        update_hz: 1000.0,
        lag_spread: 0.0,
        ..BalanceModel::lab_0_01g()
    };
    let mut sim = BalanceSim::new(model, 1);
    while sim.time_s() < model.time_constant_s - 1e-9 {
        sim.step(DT_S, 100.0);
    }
    let g = sim.latest().grams;
    assert!((g - 63.21).abs() < 0.3, "at tau the reading is {g} of 100 g");
}

#[test]
fn noise_has_the_configured_spread_and_the_flag_follows_settling() {
    let model = BalanceModel::lab_0_01g();
    let (_, frames) = run_constant(BalanceModel { resolution_g: 1e-6, ..model }, 50.0, 60.0);
    let tail: Vec<f64> = frames[20..].iter().map(|f| f.grams).collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    let sd = (tail.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    assert!(sd > 0.5 * model.noise_sd_g && sd < 1.5 * model.noise_sd_g, "noise sd {sd}");
    // Stable flag: absent during the rise, present once settled.
    let (_, frames) = run_constant(model, 50.0, 5.0);
    assert!(frames
        .iter()
        .take_while(|f| f.time_s < 0.5)
        .all(|f| f.status == WeightStatus::Dynamic));
    let stable = frames.iter().filter(|f| f.time_s > 3.0).filter(|f| f.is_stable()).count();
    let late = frames.iter().filter(|f| f.time_s > 3.0).count();
    assert!(stable * 10 >= late * 8, "{stable}/{late} late frames stable");
    let first_stable = frames.iter().find(|f| f.is_stable()).map(|f| f.time_s).unwrap_or(f64::NAN);
    assert!(first_stable > 1.0 && first_stable < 3.0, "stable after {first_stable} s");
}

#[test]
fn tare_zero_and_overload() {
    let model = BalanceModel { noise_sd_g: 0.0, ..BalanceModel::lab_0_01g() };
    let mut sim = BalanceSim::new(model, 2);
    let step_for = |sim: &mut BalanceSim, s: f64, load: f64| {
        let end = sim.time_s() + s;
        while sim.time_s() < end {
            sim.step(DT_S, load);
        }
    };
    step_for(&mut sim, 3.0, 80.0);
    assert!((sim.latest().grams - 80.0).abs() < 0.011);
    sim.tare();
    step_for(&mut sim, 0.5, 80.0);
    assert!(sim.latest().grams.abs() < 0.011, "tared: {}", sim.latest().grams);
    assert!(sim.latest().is_stable(), "a tare keeps the balance stable");
    step_for(&mut sim, 3.0, 100.0);
    assert!((sim.latest().grams - 20.0).abs() < 0.011);
    step_for(&mut sim, 3.0, 0.0);
    sim.zero();
    step_for(&mut sim, 3.0, 30.0);
    assert!((sim.latest().grams - 30.0).abs() < 0.011, "zero clears the tare");
    step_for(&mut sim, 3.0, model.capacity_g + 1.0);
    assert_eq!(sim.latest().status, WeightStatus::Overload);
    step_for(&mut sim, 3.0, model.capacity_g - 1.0);
    assert!(sim.latest().has_weight());
    // Reading at an earlier time gives the frame then, not a later one.
    let r = sim.reading(sim.time_s() - 0.35);
    assert!(r.time_s <= sim.time_s() - 0.35 + 1e-9 || r.time_s == sim.latest().time_s);
}

#[test]
fn and_preset_step_response_is_s_shaped_and_settles() {
    let model = BalanceModel { noise_sd_g: 0.0, ..BalanceModel::and_0_1mg() };
    let (_, frames) = run_constant(model, 5.0, 3.0);
    let at = |t: f64| frames.iter().rev().find(|f| f.time_s <= t).map_or(0.0, |f| f.grams);
    assert!(at(0.1) < 0.5, "slow start: {}", at(0.1));
    assert!(at(0.8) > 4.95 && (at(1.5) - 5.0).abs() < 0.0002, "{} {}", at(0.8), at(1.5));
}
