//! N seeded pours by the scripted demonstrator, each on a fresh simulated station, with every
//! tick kept: how demonstrations are recorded programmatically.
//!
//! `cargo run -p quama-engine --example teleop_pours -- water 20 10` pours 20 g of water
//! from container A ten times (seeds 0 to 9) at the protocol's budget and prints each pour.
//! `POUR_CONTROLLER=bc|bc-vanilla|quama|quama-vanilla` pours with a learned controller
//! instead (weights from `POUR_WEIGHTS`, default the shipped ones), `TELEOP_TRACE=1`
//! prints every pour tick, `TELEOP_FIRST=N` starts at seed N (a trial's seed from an
//! evaluation's JSON replays it, with `TELEOP_FILL` its fill fraction, default 0.6) and
//! `TELEOP_SETTINGS` (a JSON object) overrides the demonstrator's settings.

use quama_engine::language::budget::default_time_limit_s;
use quama_engine::run::control::bc::BcController;
use quama_engine::run::control::learned::{default_weights_dir, PolicyVariant};
use quama_engine::run::control::quama::{QuamaController, QuamaModels};
use quama_engine::run::control::teleop::{TeleopController, TeleopSettings};
use quama_engine::run::control::Controller;
use quama_engine::run::eval::{run_trial, Trial};
use quama_engine::run::executor::{ExecutorConfig, Phase, TickRecord};
use quama_engine::ProfileLibrary;
use quama_models::qpm::QpmVariant;
use quama_sim::SimConfig;

/// The default demonstrator's settings with the fields `TELEOP_SETTINGS` (a JSON object)
/// names replaced.
fn teleop_settings() -> Result<TeleopSettings, Box<dyn std::error::Error>> {
    let mut settings = serde_json::to_value(TeleopSettings::default())?;
    if let Ok(text) = std::env::var("TELEOP_SETTINGS") {
        let overrides: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text)?;
        for (key, value) in overrides {
            match settings.get_mut(&key) {
                Some(slot) => *slot = value,
                None => return Err(format!("TELEOP_SETTINGS: no setting `{key}`").into()),
            }
        }
    }
    Ok(serde_json::from_value(settings)?)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let material = args.first().map_or("water", String::as_str).to_string();
    let target_g: f64 = args.get(1).map_or(Ok(20.0), |a| a.parse())?;
    let pours: u64 = args.get(2).map_or(Ok(10), |a| a.parse())?;
    let first: u64 = std::env::var("TELEOP_FIRST").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let container = args.get(3).map_or("A", String::as_str).to_string();
    let library = ProfileLibrary::builtin().map_err(|d| d.to_string())?;
    let runtime = tokio::runtime::Builder::new_current_thread().build()?;
    let mut errors = Vec::new();
    for seed in first..first + pours {
        let trial = Trial {
            material: material.clone(),
            container: container.clone(),
            target_g,
            fill_fraction: std::env::var("TELEOP_FILL")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0.6),
            seed,
            time_limit_s: default_time_limit_s(target_g),
        };
        // The demonstrator's own seed (reaction times, onset guess) is the trial's.
        let mut teleop: Box<dyn Controller> = match std::env::var("POUR_CONTROLLER").as_deref() {
            Ok("bc") => Box::new(BcController::load(
                &std::env::var_os("POUR_WEIGHTS")
                    .map_or_else(default_weights_dir, std::path::PathBuf::from),
                PolicyVariant::Weighted,
                seed,
            )?),
            Ok("bc-vanilla") => Box::new(BcController::load(
                &std::env::var_os("POUR_WEIGHTS")
                    .map_or_else(default_weights_dir, std::path::PathBuf::from),
                PolicyVariant::Vanilla,
                seed,
            )?),
            Ok(q @ ("quama" | "quama-vanilla")) => {
                // `quama` takes the policies its configuration names.
                let variant = (q == "quama-vanilla").then_some(PolicyVariant::Vanilla);
                let models = QuamaModels::load_variant(
                    &std::env::var_os("POUR_WEIGHTS")
                        .map_or_else(default_weights_dir, std::path::PathBuf::from),
                    variant,
                    QpmVariant::Delta,
                )?;
                Box::new(QuamaController::with_models(std::sync::Arc::new(models), seed)?)
            }
            _ => Box::new(TeleopController::with_settings(teleop_settings()?, seed)),
        };
        let mut ticks: Vec<TickRecord> = Vec::new();
        let mut keep = |t: &TickRecord| ticks.push(*t);
        let r = runtime.block_on(run_trial(
            &library,
            &trial,
            &SimConfig::default(),
            ExecutorConfig::default(),
            teleop.as_mut(),
            &mut keep,
        ))?;
        if std::env::var_os("TELEOP_TRACE").is_some() {
            let trial_z_mm = ticks.first().map_or(0.0, |t| t.pose.z_mm);
            for t in ticks.iter().filter(|t| t.phase == Phase::Pour) {
                let a = t.action.unwrap_or(t.pose);
                println!(
                    "  t {:6.2} q {:7.3} roll {:5.1} -> {:5.1} pitch {:+4.1} z {:+5.1}",
                    t.time_s,
                    t.quantity_g,
                    t.pose.roll_deg,
                    a.roll_deg,
                    a.pitch_deg,
                    a.z_mm - trial_z_mm
                );
            }
        }
        let pour_ticks = ticks.iter().filter(|t| t.phase == Phase::Pour).count();
        let max_pitch =
            ticks.iter().filter_map(|t| t.action).map(|a| a.pitch_deg.abs()).fold(0.0, f64::max);
        println!(
            "seed {seed}: {:.2} g ({:+.2} g) in {:.1} s, {pour_ticks} pour ticks, spilled {:.2} g, max pitch {max_pitch:.1} deg, {:?}",
            r.result.final_g, r.result.signed_error_g, r.result.pour_s, r.spilled_g, r.result.outcome
        );
        errors.push(r.result.signed_error_g);
    }
    let mae = errors.iter().map(|e| e.abs()).sum::<f64>() / errors.len().max(1) as f64;
    println!("MAE {mae:.3} g over {} pours", errors.len());
    Ok(())
}
