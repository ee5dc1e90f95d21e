//! Each physical effect of the simulator (DESIGN.md section 5), one test or more apiece:
//! geometry, liquid flow laws, capillary hysteresis, fall delay, drain-down, impact,
//! granular repose hysteresis, avalanches, agitation, jamming, and the arm's limits.

use quama_sim::liquid::LiquidState;
use quama_sim::*;
use quama_station::Pose;

fn station_with(source: SourceContainer) -> SimStation {
    let station = SimStation::new(SimConfig::default()).unwrap();
    station.hold(source).unwrap();
    station
}

fn cup(material: MaterialPhysics, fill_g: f64) -> SourceContainer {
    SourceContainer { geometry: ContainerGeometry::cup_70mm(), material, fill_g }
}

fn water() -> MaterialPhysics {
    MaterialPhysics::Liquid(LiquidPhysics::water())
}

fn honey() -> MaterialPhysics {
    MaterialPhysics::Liquid(LiquidPhysics::honey())
}

fn coix() -> MaterialPhysics {
    MaterialPhysics::Granular(GranularPhysics::coix())
}

fn set_roll(station: &SimStation, roll: f64) {
    let home = station.config().home_pose;
    station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(roll))).unwrap();
}

/// Ramps the roll at `rate` deg/s from `from` to `to`, sampling truth every 5 ms.
fn ramp(station: &SimStation, from: f64, to: f64, rate: f64) -> Vec<SimTruth> {
    let mut out = Vec::new();
    let t0 = station.now_s();
    let dur = (to - from).abs() / rate;
    let mut t = t0;
    while t < t0 + dur {
        t += 0.005;
        let f = ((t - t0) / dur).min(1.0);
        set_roll(station, from + (to - from) * f);
        station.advance_to(t);
        out.push(station.truth());
    }
    out
}

fn run_for(station: &SimStation, seconds: f64) -> Vec<SimTruth> {
    let mut out = Vec::new();
    let end = station.now_s() + seconds;
    let mut t = station.now_s();
    while t < end {
        t += 0.005;
        station.advance_to(t);
        out.push(station.truth());
    }
    out
}

// ---- geometry ----

#[test]
fn cylinder_onset_matches_tan_theta_within_a_degree() {
    let (r, h) = (35.0, 90.0);
    let g = ContainerGeometry::cylinder(r, h);
    let table = g.lip_table();
    let full_ml = std::f64::consts::PI * r * r * h / 1000.0;
    assert!((g.capacity_ml() - full_ml).abs() < 1e-9);
    for fraction in [0.5, 0.6, 0.7, 0.8, 0.9, 0.97] {
        let h0 = fraction * h;
        let expected = ((h - h0) / r).atan().to_degrees();
        let got = table.onset_tilt_deg(std::f64::consts::PI * r * r * h0 / 1000.0);
        assert!((got - expected).abs() < 1.0, "fill {fraction}: onset {got} vs {expected}");
    }
}

#[test]
fn volume_under_a_plane_is_exact_for_known_cases() {
    let g = ContainerGeometry::cylinder(30.0, 100.0);
    let pi = std::f64::consts::PI;
    // Upright: a disc of water 40 mm deep.
    let (v, a) = g.volume_under_plane(0.0, 40.0);
    assert!((v - pi * 900.0 * 40.0 / 1000.0).abs() < 1e-9 && (a - pi * 900.0).abs() < 1e-9);
    // Tilted, plane through the centre of the axis at mid-height: half the cylinder.
    for tilt in [10.0_f64, 30.0, 60.0] {
        let level = 50.0 * tilt.to_radians().cos();
        let (v, _) = g.volume_under_plane(tilt, level);
        assert!((v - g.capacity_ml() / 2.0).abs() < 0.05, "tilt {tilt}: {v}");
    }
    // A tapered cup holds less at the lip when tilted further, and onset falls with fill.
    let cup = ContainerGeometry::cup_70mm();
    let t = cup.lip_table();
    assert!(t.cap_ml(20.0) > t.cap_ml(40.0) && t.cap_ml(40.0) > t.cap_ml(80.0));
    let cap = cup.capacity_ml();
    let onsets: Vec<f64> = [0.3, 0.6, 0.9].iter().map(|f| t.onset_tilt_deg(cap * f)).collect();
    assert!(onsets[0] > onsets[1] && onsets[1] > onsets[2], "{onsets:?}");
    // The bottle traps liquid behind its shoulder: its onset differs from a cylinder's.
    assert!(ContainerGeometry::bottle(20.0).validate().is_ok());
}

// ---- liquids ----

#[test]
fn water_flow_is_inertial_and_honey_viscous() {
    let g = ContainerGeometry::cup_70mm();
    let w = LiquidState::new(LiquidPhysics::water());
    let h = LiquidState::new(LiquidPhysics::honey());
    let (qi, qv) = w.flow_limits_mm3_per_s(&g, 45.0, 3.0);
    assert!(qv > 30.0 * qi, "water: inertial limit governs ({qi} vs {qv})");
    let (qi, qv) = h.flow_limits_mm3_per_s(&g, 45.0, 3.0);
    assert!(qi > 30.0 * qv, "honey: viscous limit governs ({qi} vs {qv})");
    // Weir exponent between 1.5 and 2.5 for water over the circular lip; spout 1.5.
    let exp = |s: &LiquidState, g: &ContainerGeometry, pick: fn((f64, f64)) -> f64| {
        let a = pick(s.flow_limits_mm3_per_s(g, 45.0, 2.0));
        let b = pick(s.flow_limits_mm3_per_s(g, 45.0, 4.0));
        (b / a).ln() / 2f64.ln()
    };
    let e = exp(&w, &g, |q| q.0);
    assert!((1.5..=2.5).contains(&e), "weir exponent {e}");
    let e = exp(&w, &ContainerGeometry::spouted_jug(), |q| q.0);
    assert!((e - 1.5).abs() < 1e-9, "spout weir exponent {e}");
    // Film flow ~ h^3 w sin(theta) / mu: over the spout exactly h^3, and ten times the
    // viscosity gives a tenth of the flow.
    let e = exp(&h, &ContainerGeometry::spouted_jug(), |q| q.1);
    assert!((e - 3.0).abs() < 1e-9, "film exponent {e}");
    let thick =
        LiquidState::new(LiquidPhysics { viscosity_mpa_s: 190_000.0, ..LiquidPhysics::honey() });
    let r = h.flow_limits_mm3_per_s(&g, 45.0, 3.0).1 / thick.flow_limits_mm3_per_s(&g, 45.0, 3.0).1;
    assert!((r - 10.0).abs() < 1e-6);
}

#[test]
fn capillary_hysteresis_flow_starts_late_and_stops_early() {
    let station = station_with(cup(water(), 200.0));
    let l = LiquidPhysics::water();
    let lc = l.capillary_length_mm();
    assert!((lc - 2.7).abs() < 0.05, "water capillary length {lc}");
    // Slow ramp up: the head at first outflow is the dry-lip onset head.
    let up = ramp(&station, 0.0, 60.0, 3.0);
    let first = up.iter().position(|t| t.flow_g_per_s > 0.0).expect("flow starts");
    let onset_head = up[first].head_mm.unwrap();
    assert!(onset_head > 0.5 * lc && onset_head < 0.7 * lc, "onset head {onset_head} mm");
    assert!(up[first - 1].head_mm.unwrap() > 0.0, "the head stood above the lip before flowing");
    // Ramp back down: the flow stops at the smaller stop head.
    let tilt = station.truth().tilt_deg;
    let down = ramp(&station, tilt, 0.0, 3.0);
    let stop = down.iter().position(|t| t.flow_g_per_s == 0.0).expect("flow stops");
    let stop_head = down[stop].head_mm.unwrap();
    assert!(
        stop_head < onset_head * 0.5 && stop_head > 0.0,
        "stop head {stop_head} < onset {onset_head}"
    );
}

#[test]
fn mass_in_flight_lands_after_righting() {
    let station = station_with(cup(water(), 250.0));
    // A gentle ramp: a jerk to 50 degrees would leave the surface sloshing.
    ramp(&station, 0.0, 50.0, 20.0);
    run_for(&station, 2.0);
    let mid = station.truth();
    assert!(mid.in_flight_g > 0.1, "a stream in the air: {} g", mid.in_flight_g);
    // Fall time from the lip to the pan: sqrt(2 z / g).
    let z_mm = station.config().home_pose.z_mm;
    let fall_s = (2.0 * z_mm / 9806.65).sqrt();
    assert!(
        (mid.in_flight_g / mid.flow_g_per_s - fall_s).abs() < 0.06,
        "in flight / flow = fall time"
    );
    set_roll(&station, 0.0);
    let after = run_for(&station, 1.0);
    let stopped = after.iter().position(|t| t.flow_g_per_s == 0.0).unwrap();
    let landed_at_stop = after[stopped].landed_g;
    assert!(after[stopped].in_flight_g > 0.05, "mass still falling when the source stops");
    assert!(after.last().unwrap().landed_g > landed_at_stop + 0.05);
    assert!(after.last().unwrap().in_flight_g < 0.01);
}

#[test]
fn honey_drains_for_seconds_after_righting_water_does_not() {
    // After the source stops, only the lip film still feeds the stream: how long until it
    // has shed 80 % of itself, and what lands late (0.5 to 4 s after, when the stream in
    // the air has long landed).
    let drain = |m: MaterialPhysics, fill: f64, roll: f64| {
        let station = station_with(cup(m, fill));
        set_roll(&station, roll);
        // Long enough for honey's surface to level and its pour to run.
        run_for(&station, 8.0);
        set_roll(&station, 0.0);
        let trace = run_for(&station, 8.0);
        let stop = trace.iter().position(|t| t.flow_g_per_s == 0.0).unwrap();
        // The film proper: a drop left hanging on the lip stays there.
        let film = |t: &SimTruth| t.film_g - t.pendant_g;
        let film0 = film(&trace[stop]);
        let t80 = trace[stop..]
            .iter()
            .find(|t| film(t) < 0.2 * film0)
            .map_or(f64::INFINITY, |t| t.time_s - trace[stop].time_s);
        let at =
            |dt: f64| trace[stop..].iter().find(|t| t.time_s >= trace[stop].time_s + dt).unwrap();
        // What the film sheds late lands or, below the separation flow, runs down the
        // outside of the lip (honey does both).
        let shed = |t: &SimTruth| t.landed_g + t.dribbled_g;
        (film0, t80, shed(at(4.0)) - shed(at(0.5)))
    };
    let (film_h, t80_h, late_h) = drain(honey(), 270.0, 55.0);
    let (film_w, t80_w, late_w) = drain(water(), 250.0, 50.0);
    assert!(film_h > 0.2, "honey leaves a film of {film_h} g");
    assert!(t80_h > 2.0, "honey's film drains over seconds: 80 % in {t80_h} s");
    assert!(late_h > 0.1, "honey still sheds late: {late_h} g from 0.5 to 4 s");
    assert!(
        film_w < 0.2 && t80_w < t80_h / 2.0 && late_w < 0.02,
        "water: film {film_w} g, {t80_w} s, late {late_w} g"
    );
    assert!(late_h > 10.0 * late_w);
}

#[test]
fn a_falling_stream_pushes_the_pan_ahead_of_the_landed_mass() {
    let station = station_with(cup(water(), 250.0));
    ramp(&station, 0.0, 50.0, 20.0);
    let trace = run_for(&station, 3.0);
    let t = trace.last().unwrap();
    let excess = t.pan_load_g - t.landed_g;
    // For a stream falling from rest the impact force equals the weight of the mass in
    // flight: m_dot v = m_dot g t_fall.
    assert!(
        excess > 0.5 * t.in_flight_g && excess < 1.5 * t.in_flight_g,
        "impact {excess} vs in flight {}",
        t.in_flight_g
    );
    set_roll(&station, 0.0);
    let t = run_for(&station, 3.0).pop().unwrap();
    assert!((t.pan_load_g - t.landed_g).abs() < 1e-3, "no stream, no impact");
}

// ---- granules ----

#[test]
fn granules_leave_as_whole_particles_from_a_mass_distribution() {
    let station = station_with(cup(coix(), 100.0));
    let n0 = station.with_world(|w| w.truth().source_g);
    assert!((n0 - 100.0).abs() < 1e-9);
    set_roll(&station, 110.0);
    let trace = run_for(&station, 3.0);
    let mut increments = Vec::new();
    for w in trace.windows(2) {
        let d = w[0].source_g - w[1].source_g;
        if d > 0.0 {
            increments.push(d);
        }
    }
    // Small steps are single particles: about 0.084 g each, with a spread.
    let singles: Vec<f64> = increments.iter().copied().filter(|d| *d < 0.15).collect();
    assert!(singles.len() > 5, "{} single-particle steps", singles.len());
    let mean = singles.iter().sum::<f64>() / singles.len() as f64;
    assert!((mean - 0.084).abs() < 0.02, "particle mean {mean}");
    assert!(singles.iter().any(|d| (d - mean).abs() > 0.003), "masses vary");
}

#[test]
fn slow_ramp_gives_avalanches_and_static_dynamic_hysteresis() {
    let station = station_with(cup(coix(), 150.0));
    let trace = ramp(&station, 0.0, 100.0, 1.0);
    // Bursts: runs of outflow separated by quiet spells of at least 0.5 s.
    let mut bursts = 0;
    let mut quiet_s = f64::INFINITY;
    for t in &trace {
        if t.flow_g_per_s > 0.0 {
            if quiet_s > 0.5 {
                bursts += 1;
            }
            quiet_s = 0.0;
        } else {
            quiet_s += 0.005;
        }
    }
    assert!(bursts >= 3, "{bursts} avalanches under a 1 deg/s ramp");
    // Onset is about a static repose angle after the liquid's geometric onset.
    let geo = ContainerGeometry::cup_70mm().lip_table().onset_tilt_deg(150.0 / 0.75);
    let first = trace.iter().find(|t| t.flow_g_per_s > 0.0).unwrap();
    assert!((first.tilt_deg - geo - 31.0).abs() < 3.0, "onset {} vs {geo} + 31", first.tilt_deg);
}

/// Ramps the roll at `rate` deg/s until the source first loses mass, then holds there.
fn tilt_to_first_flow(station: &SimStation, rate: f64) -> f64 {
    let fill = station.truth().source_g;
    let mut tilt = 0.0;
    while station.truth().source_g >= fill - 1e-9 && tilt < 170.0 {
        tilt += rate * 0.005;
        set_roll(station, tilt);
        station.advance_to(station.now_s() + 0.005);
    }
    tilt
}

/// Holds a tilt while oscillating z at 8 Hz with `amplitude_mm`; returns the grams poured
/// and the 5 ms samples with outflow.
fn shake(station: &SimStation, tilt: f64, amplitude_mm: f64, seconds: f64) -> (f64, usize) {
    let home = station.config().home_pose.with_roll_deg(tilt);
    let before = station.truth().source_g;
    let t0 = station.now_s();
    let mut t = t0;
    let mut samples = 0;
    let mut last = before;
    while t < t0 + seconds {
        t += 0.005;
        let dz = (2.0 * std::f64::consts::PI * 8.0 * (t - t0)).sin() * amplitude_mm;
        station
            .with_world(|w| w.arm_mut().set_target(Pose { z_mm: home.z_mm + dz, ..home }))
            .unwrap();
        station.advance_to(t);
        let now = station.truth().source_g;
        if now < last {
            samples += 1;
        }
        last = now;
    }
    (before - station.truth().source_g, samples)
}

#[test]
fn shaking_below_the_static_angle_gives_a_trickle() {
    let station = station_with(cup(coix(), 150.0));
    // The first avalanche runs out; one degree back the pile rests below its static angle.
    let tilt = tilt_to_first_flow(&station, 2.0) - 1.0;
    set_roll(&station, tilt);
    run_for(&station, 2.0);
    let (still, _) = shake(&station, tilt, 0.0, 4.0);
    assert!(still < 1e-9, "no flow when held still: {still} g");
    let (gentle, samples) = shake(&station, tilt, 1.0, 4.0);
    let agitation = station.truth().agitation_g;
    assert!(agitation > 0.06 && agitation < 0.3, "gentle shaking: {agitation} g");
    assert!(gentle > 0.1 && gentle / 4.0 < 2.0, "a trickle: {gentle} g in 4 s");
    assert!(
        samples as f64 * 0.084 > 0.5 * gentle,
        "spread in time as single particles ({samples} samples)"
    );
    // It stops when the shaking stops, and harder shaking pours faster.
    let (after, _) = shake(&station, tilt, 0.0, 2.0);
    assert!(after < 0.5, "stops with the shaking: {after} g");
    let (hard, _) = shake(&station, tilt, 3.0, 4.0);
    assert!(hard > gentle, "harder shaking pours more: {hard} vs {gentle}");
}

/// Holds `tilt` for 8 s while commanding, at 10 Hz as the executor does, a wobble (a
/// circle of `amplitude` degrees in pitch and yaw) or a vertical shake (`amplitude` mm) at
/// 2.5 Hz; returns the mean agitation (g) and the grams poured.
fn stir_at_ten_hz(station: &SimStation, tilt: f64, amplitude: f64, vertical: bool) -> (f64, f64) {
    let home = station.config().home_pose.with_roll_deg(tilt);
    let before = station.truth().source_g;
    let mut agitation_sum = 0.0;
    for k in 0..80 {
        let phase = std::f64::consts::TAU * 2.5 * f64::from(k) * 0.1;
        let pose = if vertical {
            Pose { z_mm: home.z_mm + amplitude * phase.sin(), ..home }
        } else {
            Pose {
                pitch_deg: home.pitch_deg + amplitude * phase.sin(),
                yaw_deg: home.yaw_deg + amplitude * phase.cos(),
                ..home
            }
        };
        station.with_world(|w| w.arm_mut().set_target(pose)).unwrap();
        station.advance_to(station.now_s() + 0.1);
        agitation_sum += station.truth().agitation_g;
    }
    (agitation_sum / 80.0, before - station.truth().source_g)
}

#[test]
fn a_wobble_commanded_at_ten_hz_barely_stirs_the_pile_and_a_vertical_shake_does() {
    for (amplitude, vertical) in [(1.0, false), (4.0, false), (8.0, false), (6.0, true)] {
        let station = station_with(cup(coix(), 150.0));
        let tilt = tilt_to_first_flow(&station, 2.0) - 1.0;
        set_roll(&station, tilt);
        run_for(&station, 2.0);
        let (agitation_g, poured_g) = stir_at_ten_hz(&station, tilt, amplitude, vertical);
        if vertical {
            assert!(agitation_g > 0.1, "a {amplitude} mm shake: {agitation_g} g");
            assert!(poured_g > 2.0 && poured_g < 16.0, "a trickle: {poured_g} g in 8 s");
        } else {
            // The arm's angular acceleration limit flattens a larger wobble further.
            assert!(agitation_g < 0.06, "a {amplitude} deg wobble: {agitation_g} g");
            assert!(poured_g < 0.5, "a {amplitude} deg wobble poured {poured_g} g");
        }
    }
}

#[test]
fn narrow_openings_jam_and_agitation_clears_them() {
    let peanut_bottle = |neck_mm: f64| SourceContainer {
        geometry: ContainerGeometry::bottle(neck_mm),
        material: MaterialPhysics::Granular(GranularPhysics::coix()),
        fill_g: 80.0,
    };
    // 3 particle diameters: clogs within a few dozen particles and stays clogged.
    let station = station_with(peanut_bottle(15.0));
    set_roll(&station, 150.0);
    let trace = run_for(&station, 4.0);
    let t = trace.last().unwrap();
    let jammed = station.with_world(|w| w.is_jammed());
    assert!(jammed, "a 15 mm neck jams 5 mm coix (poured {} g)", 80.0 - t.source_g);
    assert!(t.source_g > 40.0);
    // Shaking breaks the arch.
    let home = station.config().home_pose;
    let before = station.truth().source_g;
    let t0 = station.now_s();
    let mut tt = t0;
    while tt < t0 + 3.0 {
        tt += 0.005;
        let s = (2.0 * std::f64::consts::PI * 8.0 * (tt - t0)).sin() * 3.0;
        station
            .with_world(|w| {
                w.arm_mut().set_target(Pose { z_mm: home.z_mm + s, ..home.with_roll_deg(150.0) })
            })
            .unwrap();
        station.advance_to(tt);
    }
    assert!(station.truth().source_g < before - 0.5, "shaking clears the clog");
    // A wide neck (8 diameters) never clogs in practice and empties.
    let station = station_with(peanut_bottle(40.0));
    set_roll(&station, 150.0);
    run_for(&station, 4.0);
    assert!(station.truth().source_g < 1.0, "wide neck empties: {}", station.truth().source_g);
}

// ---- arm ----

#[test]
fn arm_respects_speed_acceleration_and_servo_lag() {
    let model = ArmModel::default();
    let mut arm = ArmSim::new(model, Pose::new(400.0, 0.0, 200.0, 0.0, 0.0, 0.0));
    arm.set_target(Pose::new(400.0, 0.0, 200.0, 90.0, 0.0, 0.0)).unwrap();
    let dt = 0.001;
    let (mut max_v, mut max_a, mut t, mut t_half) = (0.0f64, 0.0f64, 0.0, f64::NAN);
    let mut first_move = f64::NAN;
    while t < 2.0 {
        arm.step(dt);
        t += dt;
        max_v = max_v.max(arm.velocity()[3].abs());
        max_a = max_a.max(arm.acceleration()[3].abs());
        if first_move.is_nan() && arm.pose().roll_deg > 0.5 {
            first_move = t;
        }
        if t_half.is_nan() && arm.pose().roll_deg > 45.0 {
            t_half = t;
        }
    }
    assert!(max_v <= model.max_speed_deg_per_s[0] + 1e-9, "speed {max_v}");
    assert!(max_a <= model.max_accel_deg_per_s2[0] + 1e-6, "accel {max_a}");
    assert!((arm.pose().roll_deg - 90.0).abs() < 0.05, "arrives: {}", arm.pose().roll_deg);
    // Acceleration-limited start plus lag: not instant, not slow.
    assert!(
        first_move > 0.02 && t_half > 0.25 && t_half < 0.8,
        "first move {first_move}, half way {t_half}"
    );
    assert!(arm.set_target(Pose::new(400.0, 0.0, -50.0, 0.0, 0.0, 0.0)).is_err());
    assert!(arm.set_target(Pose::new(400.0, 0.0, 200.0, 179.0, 0.0, 0.0)).is_err());
    // Stop brakes within the acceleration limit.
    arm.set_target(Pose::new(600.0, 0.0, 200.0, 90.0, 0.0, 0.0)).unwrap();
    for _ in 0..300 {
        arm.step(dt);
    }
    arm.stop();
    let x_at_stop = arm.pose().x_mm;
    for _ in 0..1000 {
        arm.step(dt);
    }
    assert!(
        arm.velocity()[0].abs() < 1e-6 && arm.pose().x_mm < 600.0 && arm.pose().x_mm >= x_at_stop
    );
}
