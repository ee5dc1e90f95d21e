//! The end of a pour (reference LOW_FLOW_PHYSICS.md): drops, the teapot effect, sloshing and
//! levelling, each against a published magnitude. Prints its figures with
//!
//! `cargo test -p quama-sim --release --test sim_low_flow -- --nocapture`

use quama_sim::liquid::{levelling_s, slosh_omega_rad_per_s, LiquidState, LowFlow};
use quama_sim::*;

fn station_with(source: SourceContainer) -> SimStation {
    let station = SimStation::new(SimConfig::default()).unwrap();
    station.hold(source).unwrap();
    station
}

fn cup(liquid: LiquidPhysics, fraction: f64) -> SourceContainer {
    let geometry = ContainerGeometry::cup_70mm();
    let fill_g = geometry.capacity_ml() * liquid.density_g_per_ml * fraction;
    SourceContainer { geometry, material: MaterialPhysics::Liquid(liquid), fill_g }
}

fn set_roll(station: &SimStation, roll: f64) {
    let home = station.config().home_pose;
    station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(roll))).unwrap();
}

/// Tilts at 10 deg/s until the source first loses mass, then holds that tilt plus `past`.
fn tilt_to_onset(station: &SimStation, past_deg: f64) -> f64 {
    let (mut t, mut roll) = (station.now_s(), 0.0);
    let fill = station.truth().source_g;
    while station.truth().source_g > fill - 1e-9 {
        roll += 0.01;
        t += 0.001;
        set_roll(station, roll);
        station.advance_to(t);
        assert!(roll < 150.0, "never flowed");
    }
    set_roll(station, roll + past_deg);
    roll + past_deg
}

/// Landed mass sampled every millisecond for `seconds`.
fn landed_trace(station: &SimStation, seconds: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let t0 = station.now_s();
    let mut i = 0;
    while station.now_s() < t0 + seconds - 1e-9 {
        i += 1;
        station.advance_to(t0 + i as f64 * 0.001);
        out.push(station.truth().landed_g);
    }
    out
}

/// The increments of a landed trace grouped into arrivals (consecutive non-zero ms).
fn arrivals(trace: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    let mut current = 0.0;
    for w in trace.windows(2) {
        let d = w[1] - w[0];
        if d > 1e-9 {
            current += d;
        } else if current > 0.0 {
            out.push(current);
            current = 0.0;
        }
    }
    if current > 0.0 {
        out.push(current);
    }
    out
}

#[test]
fn drop_mass_follows_tate_with_harkins_brown() {
    let a = ContainerGeometry::cup_70mm();
    let water = LowFlow::of(&LiquidPhysics::water(), &a);
    let glycerol = LowFlow::of(&LiquidPhysics::glycerol(), &a);
    let ethanol70 = LiquidPhysics {
        density_g_per_ml: 0.885,
        viscosity_mpa_s: 2.4,
        surface_tension_mn_per_m: 26.0,
        contact_angle_deg: 5.0,
    };
    let ethanol = LowFlow::of(&ethanol70, &a);
    println!(
        "drop g: water {:.3}, glycerol {:.3}, 70% ethanol {:.3}; water jet above {:.2} g/s, separates above {:.2} g/s",
        water.drop_g, glycerol.drop_g, ethanol.drop_g, water.jet_g_per_s, water.separation_g_per_s
    );
    // LOW_FLOW_PHYSICS.md: water 0.05 to 0.08 g from r = 2 to 3 mm, ethanol about 0.02 g,
    // glycerol 0.05 to 0.1 g; dripping below a few tenths to about 1 g/s; water dribbles
    // from a rounded cup rim below roughly 1 g/s.
    assert!((0.05..0.08).contains(&water.drop_g), "water drop {}", water.drop_g);
    assert!((0.015..0.03).contains(&ethanol.drop_g), "ethanol drop {}", ethanol.drop_g);
    assert!((0.05..0.1).contains(&glycerol.drop_g), "glycerol drop {}", glycerol.drop_g);
    assert!((0.3..2.0).contains(&water.jet_g_per_s), "jet threshold {}", water.jet_g_per_s);
    assert!((0.5..2.0).contains(&water.separation_g_per_s), "{}", water.separation_g_per_s);
}

#[test]
fn sharp_or_unwettable_lips_dribble_less() {
    let rounded = ContainerGeometry::cup_70mm();
    let sharp = ContainerGeometry { lip_roundness_mm: 0.1, ..rounded.clone() };
    let water = LiquidPhysics::water();
    let hydrophobic = LiquidPhysics { contact_angle_deg: 150.0, ..water };
    let q = 0.5;
    let f_round = LowFlow::of(&water, &rounded).dribble_fraction(q);
    let f_sharp = LowFlow::of(&water, &sharp).dribble_fraction(q);
    let f_phobic = LowFlow::of(&hydrophobic, &rounded).dribble_fraction(q);
    println!("dribbled share at 0.5 g/s: rounded {f_round:.2}, sharp {f_sharp:.2}, hydrophobic {f_phobic:.2}");
    assert!(f_round > 0.1 && f_sharp < 0.5 * f_round && f_phobic < 0.01);
}

#[test]
fn water_held_just_past_onset_lands_as_discrete_drops() {
    let station = station_with(cup(LiquidPhysics::water(), 0.6));
    tilt_to_onset(&station, 0.5);
    // The first seconds carry the onset's short stream.
    landed_trace(&station, 3.0);
    let trace = landed_trace(&station, 30.0);
    let t = station.truth();
    let drops = arrivals(&trace);
    let body = &drops[..];
    println!(
        "water at onset + 0.5 deg for 30 s: {} arrivals, masses {:.3?}; dribbled {:.3} g, landed {:.3} g",
        drops.len(),
        &body[..body.len().min(8)],
        t.dribbled_g,
        t.landed_g
    );
    assert!(body.len() >= 3, "drops keep falling: {drops:?}");
    for m in body {
        assert!((0.03..=0.1).contains(m), "a drop of {m} g");
    }
    assert!(t.dribbled_g > 0.0, "a slow flow over a rounded lip dribbles");
    let books = t.source_g + t.film_g + t.in_flight_g + t.landed_g + t.spilled_g;
    let fill = cup(LiquidPhysics::water(), 0.6).fill_g;
    assert!((books - fill).abs() < 1e-9, "mass books {books} vs {fill}");
}

#[test]
fn no_water_flow_below_the_drip_threshold_lands_continuously() {
    let station = station_with(cup(LiquidPhysics::water(), 0.6));
    let low = LowFlow::of(&LiquidPhysics::water(), &ContainerGeometry::cup_70mm());
    let roll = tilt_to_onset(&station, 0.0);
    // Servo the tilt (on ground truth) to hold a flow far below the break-up flow.
    let mut tilt = roll;
    let (mut slow_ms, mut landing_ms) = (0, 0);
    let mut last_landed = station.truth().landed_g;
    let t0 = station.now_s();
    let mut smoothed = 0.0;
    for i in 1..=40_000 {
        let truth = station.truth();
        smoothed += (truth.flow_g_per_s - smoothed) * 0.002;
        tilt += (0.2 * (0.1 - smoothed)).clamp(-2.0, 2.0) * 0.001;
        set_roll(&station, tilt);
        station.advance_to(t0 + i as f64 * 0.001);
        let t = station.truth();
        if i > 10_000 && smoothed < 0.5 * low.jet_g_per_s {
            slow_ms += 1;
            if t.landed_g > last_landed + 1e-9 {
                landing_ms += 1;
            }
        }
        last_landed = t.landed_g;
    }
    println!(
        "servoed at 0.1 g/s: landing in {landing_ms} of {slow_ms} slow milliseconds, {} drops",
        station.truth().drops
    );
    assert!(slow_ms > 10_000, "the servo held a slow flow");
    // A drop falls within a few milliseconds; a continuous trickle would land every one.
    assert!((landing_ms as f64) < 0.02 * slow_ms as f64, "landing {landing_ms} of {slow_ms} ms");
}

#[test]
fn sloshing_mode_matches_the_cylinder_formula_and_a_mug() {
    // LOW_FLOW_PHYSICS.md: R = 40 mm, h = 60 mm gives about 3.4 Hz; a mug sloshes near 4 Hz.
    let f = slosh_omega_rad_per_s(40.0, 60.0) / (2.0 * std::f64::consts::PI);
    assert!((f - 3.4).abs() < 0.15, "{f} Hz");
    // The simulated surface rings at that frequency after a sudden stop.
    let station = station_with(cup(LiquidPhysics::water(), 0.5));
    set_roll(&station, 30.0);
    station.advance_to(1.5);
    set_roll(&station, 15.0);
    let mut trace = Vec::new();
    for i in 1..=1500 {
        station.advance_to(1.5 + i as f64 * 0.001);
        let t = station.truth();
        trace.push((t.time_s, t.surface_tilt_deg.unwrap() - 15.0));
    }
    // Zero crossings of the lag after the container has stopped moving (arm settled).
    let settled: Vec<_> = trace.iter().filter(|(t, _)| *t > 1.75).collect();
    let crossings: Vec<f64> =
        settled.windows(2).filter(|w| w[0].1.signum() != w[1].1.signum()).map(|w| w[1].0).collect();
    let a = ContainerGeometry::cup_70mm();
    let depth = a.capacity_ml() * 0.5 * 1000.0 / (std::f64::consts::PI * 35.0 * 35.0);
    let expected_hz = slosh_omega_rad_per_s(35.0, depth) / (2.0 * std::f64::consts::PI);
    let measured_hz = (crossings.len() as f64 - 1.0)
        / (2.0 * (crossings.last().unwrap() - crossings.first().unwrap()));
    let peak = settled.iter().map(|(_, d)| d.abs()).fold(0.0, f64::max);
    println!("container A half full: mode {expected_hz:.2} Hz, rings at {measured_hz:.2} Hz, {peak:.2} deg");
    assert!((measured_hz - expected_hz).abs() < 0.1 * expected_hz);
    assert!(peak > 0.5, "a quick stop leaves the surface ringing ({peak} deg)");
}

/// Tilts water from upright to 3 degrees past its onset at `rate` deg/s and holds: (grams
/// that left the source in the 0.6 s after arriving, grams a surface level at every
/// instant would have let out).
fn arrival_g(rate_deg_per_s: f64) -> (f64, f64) {
    let mut arm = ArmModel::default();
    arm.max_speed_deg_per_s[0] = rate_deg_per_s;
    let station = SimStation::new(SimConfig { arm, ..SimConfig::default() }).unwrap();
    let source = cup(LiquidPhysics::water(), 0.6);
    let (geometry, table) = (source.geometry.clone(), source.geometry.lip_table());
    let target = table.onset_tilt_deg(geometry.capacity_ml() * 0.6) + 3.0;
    station.hold(source).unwrap();
    set_roll(&station, target);
    let mut t = 0.0;
    while station.truth().tilt_deg < target - 0.05 {
        t += 0.001;
        station.advance_to(t);
    }
    let before = station.truth().source_lost_g;
    let state = LiquidState::new(LiquidPhysics::water());
    let mut quasi_static = 0.0;
    for i in 1..=600 {
        let truth = station.truth();
        quasi_static +=
            state.steady_flow_g_per_s(&geometry, &table, truth.tilt_deg, truth.source_g) * 0.001;
        station.advance_to(t + i as f64 * 0.001);
    }
    (station.truth().source_lost_g - before, quasi_static)
}

#[test]
fn an_abrupt_stop_sends_a_surge_over_the_lip() {
    // LOW_FLOW_PHYSICS.md: the way a controller stops changes the error. Tilted at full
    // speed and stopped, the surface swings on past the container (the mode rings at about
    // 3.5 Hz with a few per cent of damping) and a surge leaves over the lip; tilted slowly,
    // the surface keeps level with it.
    let (fast, fast_static) = arrival_g(180.0);
    let (slow, slow_static) = arrival_g(5.0);
    println!(
        "water tilted to onset + 3 deg and held 0.6 s: at 180 deg/s {fast:.2} g leave (a level surface: {fast_static:.2} g), at 5 deg/s {slow:.2} g ({slow_static:.2} g)"
    );
    assert!(fast > 1.5 * fast_static, "a surge: {fast} g vs {fast_static} g");
    assert!((slow - slow_static).abs() < 0.3 * slow_static, "{slow} vs {slow_static}");
}

#[test]
fn viscous_surfaces_level_slowly_so_their_flow_lags_the_tilt() {
    // LOW_FLOW_PHYSICS.md: honey (10 to 20 Pa s) takes seconds to cross a cup, glycerol
    // tenths of a second, water is inertial (under 0.2 s).
    let honey = levelling_s(&LiquidPhysics::honey(), 35.0, 45.0);
    let glycerol = levelling_s(&LiquidPhysics::glycerol(), 35.0, 45.0);
    let water = levelling_s(&LiquidPhysics::water(), 35.0, 45.0);
    println!("levelling at 45 deg in container A: honey {honey:.2} s, glycerol {glycerol:.3} s, water {water:.5} s");
    assert!((1.0..10.0).contains(&honey));
    assert!((0.05..0.5).contains(&glycerol));
    assert!(water < 0.01);
    // Steady flow at onset + 20 deg: glycerol well below water (98 % of it when the
    // surface levelled at once), honey far below.
    let a = ContainerGeometry::cup_70mm();
    let table = a.lip_table();
    let onset = table.onset_tilt_deg(a.capacity_ml() * 0.6);
    let steady = |l: LiquidPhysics| {
        LiquidState::new(l).steady_flow_g_per_s(
            &a,
            &table,
            onset + 20.0,
            a.capacity_ml() * 0.6 * l.density_g_per_ml,
        )
    };
    let (w, g, h) = (
        steady(LiquidPhysics::water()),
        steady(LiquidPhysics::glycerol()),
        steady(LiquidPhysics::honey()),
    );
    // After a tilt step to onset + 10 deg: time until the flow first reaches half its
    // steady value (the lag a tilt-only controller does not see).
    let lag = |l: LiquidPhysics| {
        let station = station_with(cup(l, 0.6));
        let target = onset + 10.0;
        let half = 0.5
            * LiquidState::new(l).steady_flow_g_per_s(
                &a,
                &table,
                target,
                a.capacity_ml() * 0.6 * l.density_g_per_ml,
            );
        set_roll(&station, target);
        let mut t = 0.0;
        let mut arrived = None;
        while t < 20.0 {
            t += 0.001;
            station.advance_to(t);
            let truth = station.truth();
            if arrived.is_none() && truth.tilt_deg > target - 0.05 {
                arrived = Some(t);
            }
            if let Some(t_arrived) = arrived {
                if truth.flow_g_per_s > half {
                    return t - t_arrived;
                }
            }
        }
        f64::INFINITY
    };
    let (lw, lg, lh) =
        (lag(LiquidPhysics::water()), lag(LiquidPhysics::glycerol()), lag(LiquidPhysics::honey()));
    println!(
        "steady g/s at onset + 20 deg, 60 % fill: water {w:.0}, glycerol {g:.0}, honey {h:.1}"
    );
    println!("to half the steady flow after a step to onset + 10 deg: water {lw:.3} s, glycerol {lg:.3} s, honey {lh:.2} s");
    assert!(g < 0.7 * w, "glycerol {g} vs water {w}");
    assert!(h < 0.3 * g, "honey {h} vs glycerol {g}");
    assert!(lw < 0.1, "water levels at once: {lw} s");
    assert!(lg > lw && lg < 1.0, "glycerol lags tenths of a second: {lg} s");
    assert!(lh > 1.0 && lh < 15.0, "honey lags seconds: {lh} s");
}

#[test]
fn honey_steady_flow_stays_within_a_jar_pour_at_pouring_tilts() {
    // MATERIALS.md: honey from a jar 0.5 to 5 g/s at the tilts a pour uses.
    let a = ContainerGeometry::cup_70mm();
    let table = a.lip_table();
    let honey = LiquidPhysics::honey();
    let state = LiquidState::new(honey);
    let fill_g = a.capacity_ml() * 0.6 * honey.density_g_per_ml;
    let onset = table.onset_tilt_deg(a.capacity_ml() * 0.6);
    let flows: Vec<f64> = [3.0, 6.0, 10.0, 20.0]
        .iter()
        .map(|d| state.steady_flow_g_per_s(&a, &table, onset + d, fill_g))
        .collect();
    println!("honey, 60 % fill, steady g/s at onset +3/+6/+10/+20: {flows:.2?}");
    assert!(flows[1] > 0.2 && flows[2] < 8.0, "{flows:?}");
    assert!(flows[3] < 40.0, "no longer 70 to 89 g/s at +20 deg: {flows:?}");
}

#[test]
fn lip_integral_tables_match_the_quadrature() {
    // The tables (near and far, for a deeply submerged viscous lip) against the integral.
    use quama_sim::liquid::{lip_integrals, lip_integrals_direct};
    for u in [0.01, 0.3, 1.0, 1.9, 3.99, 4.01, 7.3, 25.0, 120.0, 199.0] {
        let (f, g) = lip_integrals(u);
        let (fd, gd) = lip_integrals_direct(u);
        assert!(
            (f / fd - 1.0).abs() < 2e-3 && (g / gd - 1.0).abs() < 2e-3,
            "u {u}: {f} {fd} {g} {gd}"
        );
    }
}
