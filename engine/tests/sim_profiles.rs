//! The simulator on the shipped profiles (recipes/containers, recipes/materials), as `eval`
//! uses them: the tables of docs/SIMULATOR.md, and where PD's granules land. Prints with
//!
//! `cargo test -p quama-engine --release --test sim_profiles -- --nocapture --test-threads 1`

use quama_engine::run::control::pd::PdController;
use quama_engine::run::eval::{
    baseline_trials, run_trial, run_trials, summarize_by_kind, with_budget, Trial,
};
use quama_engine::run::executor::{ExecutorConfig, NoObserver};
use quama_engine::run::sim_station::{container_geometry, material_physics};
use quama_engine::ProfileLibrary;
use quama_sim::liquid::{levelling_s, slosh_omega_rad_per_s, LiquidState, LowFlow};
use quama_sim::{MaterialPhysics, SimConfig, SimStation, SourceContainer};

const CONTAINERS: [&str; 6] = ["A", "B", "C", "D", "E", "F"];

fn library() -> ProfileLibrary {
    ProfileLibrary::builtin().unwrap()
}

fn source(lib: &ProfileLibrary, material: &str, container: &str, fraction: f64) -> SourceContainer {
    let m = lib.material(material).unwrap();
    let c = lib.container(container).unwrap();
    SourceContainer {
        geometry: container_geometry(c),
        material: material_physics(m),
        fill_g: fraction * c.capacity_ml * m.density_g_per_ml(),
    }
}

/// Tilt at which the source first loses mass under a 2 deg/s ramp.
fn ramp_onset_deg(src: SourceContainer) -> f64 {
    let station = SimStation::new(SimConfig::default()).unwrap();
    let fill = src.fill_g;
    station.hold(src).unwrap();
    let home = station.config().home_pose;
    let mut t = 0.0;
    while t < 85.0 {
        t += 0.002;
        station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(2.0 * t))).unwrap();
        station.advance_to(t);
        if station.truth().source_g < fill - 1e-9 {
            return station.truth().tilt_deg;
        }
    }
    f64::NAN
}

#[test]
fn tables_from_the_shipped_profiles() {
    let lib = library();
    println!("containers (shipped profiles), water at 60 % fill:");
    println!("| container | capacity ml | geometric onset 30/60/90 % deg | slosh mode Hz | water drop g | drips below g/s | dribbles below g/s |");
    println!("|---|---|---|---|---|---|---|");
    for id in CONTAINERS {
        let c = lib.container(id).unwrap();
        let g = container_geometry(c);
        let table = g.lip_table();
        let onsets: Vec<String> = [0.3, 0.6, 0.9]
            .iter()
            .map(|f| format!("{:.1}", table.onset_tilt_deg(c.capacity_ml * f)))
            .collect();
        let r = g.lip_radius_mm();
        let depth = 0.6 * c.capacity_ml * 1000.0 / (std::f64::consts::PI * r * r);
        let hz = slosh_omega_rad_per_s(r, depth) / (2.0 * std::f64::consts::PI);
        let MaterialPhysics::Liquid(water) = material_physics(lib.material("water").unwrap())
        else {
            panic!("water is a liquid")
        };
        let low = LowFlow::of(&water, &g);
        println!(
            "| {id} | {:.0} | {} | {hz:.2} | {:.3} | {:.2} | {:.2} |",
            c.capacity_ml,
            onsets.join(" / "),
            low.drop_g,
            low.jet_g_per_s,
            low.separation_g_per_s
        );
    }

    println!("\nliquids in container A: drop, thresholds, levelling at 45 deg");
    println!("| liquid | drop g | drips below g/s | dribbles below g/s | levelling s |");
    println!("|---|---|---|---|---|");
    let a = container_geometry(lib.container("A").unwrap());
    let liquids: Vec<_> = lib
        .materials()
        .iter()
        .filter_map(|m| match material_physics(m) {
            MaterialPhysics::Liquid(l) => Some((m.id.clone(), l)),
            MaterialPhysics::Granular(_) => None,
        })
        .collect();
    for (id, l) in &liquids {
        let low = LowFlow::of(l, &a);
        let thread = if low.pinch_s > 0.17 { " (unbroken thread)" } else { "" };
        println!(
            "| {id} | {:.3} | {:.2}{thread} | {:.2} | {:.3} |",
            low.drop_g,
            low.jet_g_per_s,
            low.separation_g_per_s,
            levelling_s(l, a.lip_radius_mm(), 45.0)
        );
    }

    println!(
        "\nflow-onset tilt (deg) in container A under a 2 deg/s ramp (geometric onset in brackets)"
    );
    println!("| material | 30 % | 60 % | 90 % |");
    println!("|---|---|---|---|");
    let table = a.lip_table();
    let cap = lib.container("A").unwrap().capacity_ml;
    for m in ["water", "honey", "glycerol", "coix"] {
        let cells: Vec<String> = [0.3, 0.6, 0.9]
            .iter()
            .map(|f| {
                format!(
                    "{:.1} ({:.1})",
                    ramp_onset_deg(source(&lib, m, "A", *f)),
                    table.onset_tilt_deg(cap * f)
                )
            })
            .collect();
        println!("| {m} | {} |", cells.join(" | "));
    }

    println!("\nsteady flow (g/s) in container A at the geometric onset + 1/3/6/10/20 deg (surface levelled)");
    println!("| liquid | fill | +1 | +3 | +6 | +10 | +20 |");
    println!("|---|---|---|---|---|---|---|");
    let mut at60 = std::collections::BTreeMap::new();
    for (id, l) in &liquids {
        for f in [0.3, 0.6, 0.9] {
            let onset = table.onset_tilt_deg(cap * f);
            let state = LiquidState::new(*l);
            let fill_g = cap * f * l.density_g_per_ml;
            let row: Vec<f64> = [1.0, 3.0, 6.0, 10.0, 20.0]
                .iter()
                .map(|d| state.steady_flow_g_per_s(&a, &table, onset + d, fill_g))
                .collect();
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.2}")).collect();
            println!("| {id} | {:.0} % | {} |", f * 100.0, cells.join(" | "));
            if f == 0.6 {
                at60.insert(id.clone(), row);
            }
        }
    }
    // Levelling and the supply limit: at +20 deg glycerol clearly below water (the issue
    // measured 98 % of it), honey within a jar's 0.5 to 5 g/s at +6 to +10 deg.
    assert!(at60["glycerol"][4] < 0.7 * at60["water"][4]);
    assert!(at60["honey"][2] > 0.2 && at60["honey"][3] < 8.0, "{:?}", at60["honey"]);
}

#[tokio::test]
async fn granules_poured_by_pd_land_in_the_vessel() {
    // Every shipped granule, poured by PD from each of containers A to E (10 g, 60 % fill):
    // at least 95 % of what leaves the container lands in the vessel.
    let lib = library();
    let granules: Vec<String> =
        lib.materials().iter().filter(|m| m.is_granular()).map(|m| m.id.clone()).collect();
    println!("PD, 10 g from 60 % fill: landed in the vessel / left the container (final error)");
    println!("| granule | {} |", CONTAINERS[..5].join(" | "));
    println!("|---|{}", "---|".repeat(5));
    let mut worst: f64 = 1.0;
    for g in &granules {
        let mut cells = Vec::new();
        for c in &CONTAINERS[..5] {
            let trial = Trial {
                material: g.clone(),
                container: c.to_string(),
                target_g: 10.0,
                fill_fraction: 0.6,
                seed: 5,
                time_limit_s: quama_engine::language::budget::default_time_limit_s(10.0),
            };
            let mut pd = PdController::default();
            let r = run_trial(
                &lib,
                &trial,
                &SimConfig::default(),
                ExecutorConfig::default(),
                &mut pd,
                &mut NoObserver,
            )
            .await
            .unwrap();
            let out = r.landed_g + r.spilled_g;
            let share = if out > 0.0 { r.landed_g / out } else { f64::NAN };
            if out > 0.0 {
                worst = worst.min(share);
            }
            cells.push(format!("{:.0} % ({:+.2} g)", share * 100.0, r.result.signed_error_g));
        }
        println!("| {g} | {} |", cells.join(" | "));
    }
    assert!(worst >= 0.95, "worst share in the vessel {worst}");
}

#[tokio::test]
async fn pd_at_the_protocol_budget_and_a_20_s_limit() {
    // PD on the baseline protocol, each pour under the protocol's budget and then cut at 20 s.
    let lib = library();
    let budgeted = baseline_trials(10, 1);
    let make = |_: &Trial| -> Box<dyn quama_engine::run::control::Controller> {
        Box::new(PdController::default())
    };
    for (name, trials) in
        [("the protocol budget", budgeted.clone()), ("20 s", with_budget(&budgeted, 20.0))]
    {
        let results =
            run_trials(&lib, &trials, &SimConfig::default(), ExecutorConfig::default(), &make)
                .await
                .unwrap();
        let water: Vec<f64> = results
            .iter()
            .filter(|r| r.trial.material == "water")
            .map(|r| r.result.signed_error_g)
            .collect();
        let water_mae = water.iter().map(|e| e.abs()).sum::<f64>() / water.len() as f64;
        let (liq, gran) = summarize_by_kind(&results);
        let (liq, gran) = (liq.unwrap(), gran.unwrap());
        let n = results.len() as f64;
        let mean_pour = results.iter().map(|r| r.result.pour_s).sum::<f64>() / n;
        let spilled = results.iter().map(|r| r.spilled_g).sum::<f64>() / n;
        println!(
            "PD, {name}, seed 1: water MAE {water_mae:.3} g; liquids MAE {:.3} g (over {:.3}, under {:.3}); granules MAE {:.3} g (over {:.3}, under {:.3}); mean pour {mean_pour:.1} s; mean spilled {spilled:.3} g",
            liq.mae_g, liq.overshoot_g, liq.undershoot_g, gran.mae_g, gran.overshoot_g, gran.undershoot_g
        );
        assert!(
            results.iter().all(|r| r.result.pour_s <= r.trial.time_limit_s + 0.5),
            "a pour overran its budget"
        );
    }
}
