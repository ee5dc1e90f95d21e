//! Records the pour ticks of real simulated pours (PD and the scripted demonstrator on
//! water, honey and coix from container A at 10, 20 and 30 g) as the fixture the MPAR
//! equivalence test replays: `models/tests/fixtures/recorded_pours.json`.
//!
//! `cargo run -p quama-engine --example record_mpar_histories -- models/tests/fixtures/recorded_pours.json`
//!
//! Per pour: the quantity the controller saw at each pour tick, the pose the arm reported
//! and the pose commanded after it, so that a test can rebuild the QPM history exactly as
//! the QuaMa controller does (first frame: the pose held; frame s: the command after s-1).

use quama_engine::language::budget::default_time_limit_s;
use quama_engine::run::control::pd::PdController;
use quama_engine::run::control::teleop::TeleopController;
use quama_engine::run::control::Controller;
use quama_engine::run::eval::{run_trial, Trial};
use quama_engine::run::executor::{ExecutorConfig, Phase, TickRecord};
use quama_engine::ProfileLibrary;
use quama_sim::SimConfig;

fn f32s(pose: &quama_station::Pose) -> [f32; 6] {
    pose.to_array().map(|v| v as f32)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).ok_or("usage: record_mpar_histories OUT.json")?;
    let library = ProfileLibrary::builtin().map_err(|d| d.to_string())?;
    let runtime = tokio::runtime::Builder::new_current_thread().build()?;
    let mut pours = Vec::new();
    for (i, (material, target_g)) in [
        ("water", 10.0),
        ("water", 20.0),
        ("honey", 20.0),
        ("honey", 30.0),
        ("coix", 10.0),
        ("coix", 30.0),
    ]
    .into_iter()
    .enumerate()
    {
        for who in ["pd", "teleop"] {
            let seed = 100 + i as u64;
            let trial = Trial {
                material: material.into(),
                container: "A".into(),
                target_g,
                fill_fraction: 0.6,
                seed,
                time_limit_s: default_time_limit_s(target_g),
            };
            let mut controller: Box<dyn Controller> = match who {
                "pd" => Box::new(PdController::default()),
                _ => Box::new(TeleopController::new(seed)),
            };
            let mut ticks: Vec<TickRecord> = Vec::new();
            let mut keep = |t: &TickRecord| ticks.push(*t);
            let r = runtime.block_on(run_trial(
                &library,
                &trial,
                &SimConfig::default(),
                ExecutorConfig::default(),
                controller.as_mut(),
                &mut keep,
            ))?;
            let pour: Vec<&TickRecord> = ticks.iter().filter(|t| t.phase == Phase::Pour).collect();
            println!(
                "{who} {material} {target_g} g: {} pour ticks, final {:.2} g",
                pour.len(),
                r.result.final_g
            );
            pours.push(serde_json::json!({
                "controller": who,
                "material": material,
                "container": "A",
                "target_g": target_g,
                "seed": seed,
                "quantities_g": pour.iter().map(|t| t.quantity_g as f32).collect::<Vec<_>>(),
                "poses": pour.iter().map(|t| f32s(&t.pose)).collect::<Vec<_>>(),
                "actions": pour.iter().map(|t| f32s(&t.action.unwrap_or(t.pose))).collect::<Vec<_>>(),
            }));
        }
    }
    let doc = serde_json::json!({
        "about": "pour ticks of simulated pours, recorded by engine/examples/record_mpar_histories.rs",
        "pours": pours,
    });
    std::fs::write(&out, serde_json::to_string(&doc)?)?;
    println!("wrote {out}");
    Ok(())
}
