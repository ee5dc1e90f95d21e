//! Difficulty as a physics check (not a controller of the product): pour from container A
//! at a steady rate, read the balance at 10 Hz like a control loop, and right the container
//! at full arm speed the moment the READING reaches the target. The overshoot is what the
//! physics adds on its own: the balance's lag and frame age, the control period, the
//! righting time, the mass in flight and the lip film's drain-down. The paper's PD baseline
//! overshot liquids by about 0.6 g (all overshoot) and granules by several grams; these
//! sizes must make that plausible. Prints a breakdown:
//!
//! `cargo test -p quama-sim --release --test sim_difficulty -- --nocapture`

use quama_sim::*;

struct Outcome {
    overshoot_g: f64,
    flow_at_stop_g_per_s: f64,
    /// Out of the source beyond the target when the reading got there (lag, frame age, tick).
    out_at_command_g: f64,
    /// Left the source after the righting command.
    after_command_g: f64,
    /// Film and stream still to land when the source stopped.
    film_and_air_at_source_stop_g: f64,
    righting_s: f64,
}

/// Pours `target_g`: tilts at 10 deg/s to flow onset, then steers the tilt (from ground
/// truth, as a rig would be tuned by hand) to hold `flow_g_per_s`; for granules, a steady
/// ramp of 1 deg/s instead. Rights at full speed once the 10 Hz reading reaches the target.
fn pour(
    material: MaterialPhysics,
    fill_fraction: f64,
    target_g: f64,
    flow_g_per_s: f64,
    seed: u64,
) -> Outcome {
    let station = SimStation::new(SimConfig { seed, ..SimConfig::default() }).unwrap();
    let geometry = ContainerGeometry::cup_70mm();
    let fill_g = geometry.capacity_ml() * material.density_g_per_ml() * fill_fraction;
    station.hold(SourceContainer { geometry, material, fill_g }).unwrap();
    let home = station.config().home_pose;
    let granular = matches!(material, MaterialPhysics::Granular(_));
    let (mut t, mut tilt, mut flowing) = (0.0, 0.0, false);
    let mut smoothed_flow = 0.0;
    loop {
        // 10 Hz control period; inside it the tilt target moves smoothly at 1 ms steps.
        let reading = station.reading();
        if reading.grams >= target_g {
            break;
        }
        for _ in 0..100 {
            let truth = station.truth();
            smoothed_flow += (truth.flow_g_per_s - smoothed_flow) * 0.01;
            flowing |= truth.source_g < fill_g - 1e-9;
            let rate = if granular {
                if flowing {
                    1.0
                } else {
                    10.0
                }
            } else if !flowing {
                10.0
            } else {
                (2.0 * (flow_g_per_s - smoothed_flow)).clamp(-5.0, 5.0)
            };
            tilt += rate * 0.001;
            station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(tilt))).unwrap();
            t += 0.001;
            station.advance_to(t);
        }
        assert!(t < 120.0, "pour never reached the target");
    }
    let at_cmd = station.truth();
    station.with_world(|w| w.arm_mut().set_target(home)).unwrap();
    let (mut source_stop, mut righted) = (None, None);
    let t_cmd = t;
    while t < t_cmd + 10.0 {
        t += 0.001;
        station.advance_to(t);
        let truth = station.truth();
        if source_stop.is_none() && truth.flow_g_per_s == 0.0 && truth.time_s > t_cmd + 0.002 {
            source_stop = Some(truth);
        }
        if righted.is_none() && truth.tilt_deg < 0.5 {
            righted = Some(truth.time_s - t_cmd);
        }
    }
    let end = station.truth();
    let stop = source_stop.unwrap_or(end);
    Outcome {
        overshoot_g: end.landed_g - target_g,
        flow_at_stop_g_per_s: smoothed_flow,
        out_at_command_g: at_cmd.source_lost_g - target_g,
        after_command_g: end.source_lost_g - at_cmd.source_lost_g,
        film_and_air_at_source_stop_g: stop.film_g + stop.in_flight_g,
        righting_s: righted.unwrap_or(f64::NAN),
    }
}

fn summary(name: &str, runs: &[Outcome]) -> f64 {
    let n = runs.len() as f64;
    let mean = |f: &dyn Fn(&Outcome) -> f64| runs.iter().map(f).sum::<f64>() / n;
    let over = mean(&|o| o.overshoot_g);
    println!(
        "| {name} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.2} | {}/{} |",
        mean(&|o| o.flow_at_stop_g_per_s),
        over,
        mean(&|o| o.out_at_command_g),
        mean(&|o| o.after_command_g),
        mean(&|o| o.film_and_air_at_source_stop_g),
        mean(&|o| o.righting_s),
        runs.iter().filter(|o| o.overshoot_g > 0.0).count(),
        runs.len()
    );
    over
}

#[test]
fn stopping_on_the_reading_overshoots_by_physical_amounts() {
    println!("naive stop on the reading, container A, lab balance (0.01 g, tau 0.16 s), xArm 6 at full speed");
    println!("| material | flow at stop g/s | mean overshoot g | out at command g | after command g | film+air at source stop g | righting s | overshoots |");
    let mut cases = Vec::new();
    for (name, m, flow) in [
        ("water", MaterialPhysics::Liquid(LiquidPhysics::water()), 3.0),
        ("honey", MaterialPhysics::Liquid(LiquidPhysics::honey()), 1.5),
        ("coix", MaterialPhysics::Granular(GranularPhysics::coix()), 0.0),
    ] {
        let mut runs = Vec::new();
        for (i, target) in [10.0, 20.0, 30.0].into_iter().enumerate() {
            for (j, fill) in [0.45, 0.65, 0.85].into_iter().enumerate() {
                runs.push(pour(m, fill, target, flow, (i * 3 + j) as u64));
            }
        }
        cases.push((name, summary(name, &runs), runs));
    }
    for (name, over, runs) in &cases {
        match *name {
            "water" => {
                assert!(runs.iter().all(|o| o.overshoot_g > 0.0), "water always overshoots");
                assert!(*over > 0.3 && *over < 2.5, "water overshoot {over} g at a few g/s");
            }
            "honey" => assert!(*over > 0.3 && *over < 6.0, "honey overshoot {over} g"),
            _ => assert!(*over > 2.0 && *over < 20.0, "coix overshoot {over} g (several grams)"),
        }
    }
}
