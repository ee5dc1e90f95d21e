//! Plausibility of the simulator's magnitudes: flow rates of water, honey and coix from
//! container A (the 70 mm cup) at several tilts and fills, and the flow-onset tilt at 30, 60
//! and 90 % fill, measured under a slow tilt ramp. Prints the table:
//!
//! `cargo test -p quama-sim --release --test sim_plausibility -- --nocapture`
//!
//! The assertions pin the orders of magnitude in reference/MATERIALS.md: a cup into a glass
//! 20 to 80 ml/s when poured freely, honey from a jar 0.5 to 5 g/s, precise pours a few g/s.

use quama_sim::liquid::LiquidState;
use quama_sim::*;

fn materials() -> [(&'static str, MaterialPhysics); 3] {
    [
        ("water", MaterialPhysics::Liquid(LiquidPhysics::water())),
        ("honey", MaterialPhysics::Liquid(LiquidPhysics::honey())),
        ("coix", MaterialPhysics::Granular(GranularPhysics::coix())),
    ]
}

fn fill_g(material: &MaterialPhysics, fraction: f64) -> f64 {
    ContainerGeometry::cup_70mm().capacity_ml() * material.density_g_per_ml() * fraction
}

/// Tilt at which the source first loses mass under a ramp of `rate_deg_per_s`.
fn onset_tilt_deg(material: MaterialPhysics, fraction: f64, rate_deg_per_s: f64) -> f64 {
    let station = SimStation::new(SimConfig::default()).unwrap();
    let fill = fill_g(&material, fraction);
    station
        .hold(SourceContainer { geometry: ContainerGeometry::cup_70mm(), material, fill_g: fill })
        .unwrap();
    let home = station.config().home_pose;
    let mut t = 0.0;
    while t < 170.0 / rate_deg_per_s {
        t += 0.002;
        station
            .with_world(|w| w.arm_mut().set_target(home.with_roll_deg(t * rate_deg_per_s)))
            .unwrap();
        station.advance_to(t);
        let truth = station.truth();
        if truth.source_g < fill - 1e-6 {
            return truth.tilt_deg;
        }
    }
    f64::NAN
}

/// Granules run only while the tilt grows (at a fixed tilt an avalanche runs out and
/// stops): the mean flow (g/s) over 5 s of a steady ramp at `rate` deg/s from the onset,
/// and the largest mass leaving within any 0.25 s (the avalanche size).
fn granular_ramp_flow(material: MaterialPhysics, fraction: f64, rate: f64) -> (f64, f64) {
    let station = SimStation::new(SimConfig::default()).unwrap();
    let fill = fill_g(&material, fraction);
    station
        .hold(SourceContainer { geometry: ContainerGeometry::cup_70mm(), material, fill_g: fill })
        .unwrap();
    let home = station.config().home_pose;
    let (mut t, mut tilt) = (0.0, 0.0);
    let mut onset_t = None;
    let mut trace = Vec::new();
    while t < 200.0 {
        t += 0.005;
        let speed = if onset_t.is_some() { rate } else { 20.0 };
        tilt = (tilt + speed * 0.005_f64).min(170.0);
        station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(tilt))).unwrap();
        station.advance_to(t);
        let truth = station.truth();
        if onset_t.is_none() && truth.source_g < fill - 1e-9 {
            // Back to just below the onset, then ramp slowly.
            tilt -= 3.0;
            onset_t = Some(t);
        }
        if let Some(t0) = onset_t {
            trace.push(truth.source_g);
            if t > t0 + 5.0 {
                break;
            }
        }
    }
    let mean = (trace[0] - trace[trace.len() - 1]) / 5.0;
    let burst = trace.windows(50).map(|w| w[0] - w[49]).fold(0.0, f64::max);
    (mean, burst)
}

/// Steady flow at a tilt for a liquid (a running pour on a wet lip).
fn coix() -> MaterialPhysics {
    MaterialPhysics::Granular(GranularPhysics::coix())
}

fn steady_flow_g_per_s(liquid: LiquidPhysics, fraction: f64, tilt: f64) -> f64 {
    let g = ContainerGeometry::cup_70mm();
    let state = LiquidState::new(liquid);
    state.steady_flow_g_per_s(
        &g,
        &g.lip_table(),
        tilt,
        fill_g(&MaterialPhysics::Liquid(liquid), fraction),
    )
}

#[test]
fn plausibility_table() {
    let geometry = ContainerGeometry::cup_70mm();
    let table = geometry.lip_table();
    println!("container A: 70 mm cup, {:.0} ml", geometry.capacity_ml());
    println!("\nflow-onset tilt (deg) under a 2 deg/s ramp (geometric onset, no capillarity, in brackets)");
    println!("| material | 30 % | 60 % | 90 % |");
    let mut onsets = Vec::new();
    for (name, m) in materials() {
        let row: Vec<f64> = [0.3, 0.6, 0.9].iter().map(|f| onset_tilt_deg(m, *f, 2.0)).collect();
        let geo: Vec<f64> = [0.3, 0.6, 0.9]
            .iter()
            .map(|f| table.onset_tilt_deg(geometry.capacity_ml() * f))
            .collect();
        println!(
            "| {name} | {:.1} ({:.1}) | {:.1} ({:.1}) | {:.1} ({:.1}) |",
            row[0], geo[0], row[1], geo[1], row[2], geo[2]
        );
        onsets.push((name, row, geo));
    }
    println!("\nliquid flow rate (g/s), steady pour at the geometric onset tilt + dtilt");
    println!("| material | fill | +1 deg | +3 deg | +6 deg | +10 deg | +20 deg |");
    let mut rates = Vec::new();
    for (name, m) in materials() {
        let MaterialPhysics::Liquid(l) = m else { continue };
        for fraction in [0.3, 0.6, 0.9] {
            let onset = table.onset_tilt_deg(geometry.capacity_ml() * fraction);
            let row: Vec<f64> = [1.0, 3.0, 6.0, 10.0, 20.0]
                .iter()
                .map(|d| steady_flow_g_per_s(l, fraction, onset + d))
                .collect();
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.2}")).collect();
            println!("| {name} | {:.0} % | {} |", fraction * 100.0, cells.join(" | "));
            rates.push((name, fraction, row));
        }
    }
    println!("\ncoix: mean flow (g/s) over 5 s of a steady tilt ramp from the onset [largest 0.25 s burst, g]");
    println!("| fill | 0.5 deg/s | 1 deg/s | 2 deg/s | 5 deg/s |");
    let mut granular = Vec::new();
    for fraction in [0.3, 0.6, 0.9] {
        let row: Vec<(f64, f64)> =
            [0.5, 1.0, 2.0, 5.0].iter().map(|r| granular_ramp_flow(coix(), fraction, *r)).collect();
        let cells: Vec<String> = row.iter().map(|(m, b)| format!("{m:.2} [{b:.1}]")).collect();
        println!("| {:.0} % | {} |", fraction * 100.0, cells.join(" | "));
        granular.push(row);
    }
    // Onsets: later for lower fills; liquids just past the geometric onset (capillary head),
    // granules about a static repose angle later.
    for (name, row, geo) in &onsets {
        assert!(row[0] > row[1] && row[1] > row[2], "{name}: onset must fall with fill: {row:?}");
        for (r, g) in row.iter().zip(geo) {
            if *name == "coix" {
                assert!((r - g - 31.0).abs() < 8.0, "coix onset {r} vs geometric {g}");
            } else if *name == "honey" {
                // Honey's surface levels over seconds: under a 2 deg/s ramp it reaches the
                // lip several levelling times (2 deg each) past the geometric onset.
                let tau = quama_sim::liquid::levelling_s(&LiquidPhysics::honey(), 35.0, *g);
                assert!(*r > *g && *r < g + 6.0 + 2.0 * 3.0 * tau, "honey onset {r} vs {g}");
            } else {
                assert!(*r > *g && *r < g + 6.0, "{name} onset {r} vs geometric {g}");
            }
        }
    }
    for (name, fraction, row) in &rates {
        assert!(
            row.windows(2).all(|w| w[1] > w[0]),
            "{name} {fraction}: flow should grow with tilt {row:?}"
        );
        match *name {
            "water" => {
                assert!(row[1] > 0.5 && row[1] < 15.0, "water: a few g/s just past onset {row:?}");
                assert!(
                    row[3] > 10.0 && row[3] < 150.0,
                    "water: a cup into a glass 20-80 ml/s {row:?}"
                );
            }
            _ => assert!(row[3] > 0.2 && row[3] < 20.0, "honey: 0.5-5 g/s from a jar {row:?}"),
        }
    }
    for row in &granular {
        assert!(row[0].0 < row[3].0, "faster ramps pour faster: {row:?}");
        for (mean, burst) in row {
            assert!(*mean > 0.1 && *mean < 60.0, "coix mean {mean}");
            assert!(*burst > 1.0, "avalanches of grams: {burst}");
        }
    }
}
