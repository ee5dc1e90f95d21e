//! The simulated station as a whole: determinism, mass conservation, save and restore,
//! the trait handles, the frame convention, and arm limits.

use quama_sim::*;
use quama_station::{Arm, Pose, Scale, StationClock};

fn water_cup(fill_g: f64) -> SourceContainer {
    SourceContainer {
        geometry: ContainerGeometry::cup_70mm(),
        material: MaterialPhysics::Liquid(LiquidPhysics::water()),
        fill_g,
    }
}

fn coix_cup(fill_g: f64) -> SourceContainer {
    SourceContainer {
        geometry: ContainerGeometry::cup_70mm(),
        material: MaterialPhysics::Granular(GranularPhysics::coix()),
        fill_g,
    }
}

/// Tilts to `roll` for `hold_s`, rights, waits 3 s; returns the truth trace every 10 ms.
fn pour(station: &SimStation, roll: f64, hold_s: f64) -> Vec<SimTruth> {
    let home = station.config().home_pose;
    let mut trace = Vec::new();
    station.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(roll))).unwrap();
    let t0 = station.now_s();
    let mut t = t0;
    while t < t0 + hold_s + 4.0 {
        if t >= t0 + hold_s {
            station.with_world(|w| w.arm_mut().set_target(home)).unwrap();
        }
        t += 0.01;
        station.advance_to(t);
        trace.push(station.truth());
    }
    trace
}

#[test]
fn same_seed_same_trajectory_other_seed_differs() {
    let run = |seed: u64, source: SourceContainer| {
        let station = SimStation::new(SimConfig { seed, ..SimConfig::default() }).unwrap();
        station.hold(source).unwrap();
        let trace = pour(&station, 75.0, 2.0);
        // Balance frames over the same run (their noise is seeded too).
        let frames: Vec<f64> = (0..200)
            .map(|_| {
                station.advance_to(station.now_s() + 0.1);
                station.reading().grams
            })
            .collect();
        (trace, frames)
    };
    for source in [water_cup(200.0), coix_cup(150.0)] {
        let (a, ra) = run(7, source.clone());
        let (b, rb) = run(7, source.clone());
        assert!(a == b, "same seed must give the same trajectory");
        assert_eq!(ra, rb);
        let (c, rc) = run(8, source);
        assert!(a != c || ra != rc, "another seed should change noise or particles");
    }
}

#[test]
fn mass_is_conserved_for_liquids_and_granules() {
    let honey = SourceContainer {
        geometry: ContainerGeometry::spouted_jug(),
        material: MaterialPhysics::Liquid(LiquidPhysics::honey()),
        fill_g: 500.0,
    };
    for source in [water_cup(220.0), coix_cup(150.0), honey] {
        let station = SimStation::new(SimConfig::default()).unwrap();
        let start = source.fill_g;
        station.hold(source).unwrap();
        // Honey's surface takes seconds to level before it pours.
        let trace = pour(&station, 80.0, 5.0);
        let mut moved = 0.0f64;
        for t in &trace {
            let accounted = t.landed_g + t.in_flight_g + t.film_g + t.spilled_g;
            assert!(
                (start - t.source_g - accounted).abs() < 1e-9,
                "lost {} vs {accounted}",
                start - t.source_g
            );
            assert!((t.source_lost_g - accounted).abs() < 1e-9);
            moved = moved.max(accounted);
        }
        assert!(moved > 5.0, "the pour should move mass, moved {moved} g");
        // Released, the container takes its lip film back; the books still balance.
        let back = station.release().unwrap();
        station.advance_to(station.now_s() + 2.0);
        let t = station.truth();
        assert!((start - back.fill_g - (t.landed_g + t.in_flight_g + t.spilled_g)).abs() < 1e-9);
    }
}

#[test]
fn save_and_restore_continue_identically() {
    let a = SimStation::new(SimConfig::default()).unwrap();
    a.hold(water_cup(200.0)).unwrap();
    let home = a.config().home_pose;
    a.with_world(|w| w.arm_mut().set_target(home.with_roll_deg(60.0))).unwrap();
    a.advance_to(1.5);
    let saved = a.save_json().unwrap();
    let b = SimStation::from_json(&saved).unwrap();
    a.advance_to(3.0);
    b.advance_to(3.0);
    assert_eq!(a.truth(), b.truth());
    assert_eq!(a.reading(), b.reading());
    let c = SimStation::new(SimConfig::default()).unwrap();
    c.restore_json(&saved).unwrap();
    c.advance_to(3.0);
    assert_eq!(a.truth(), c.truth());
    assert!(matches!(c.restore_json("{not json"), Err(SimError::State(_))));
}

#[tokio::test]
async fn handles_drive_the_world_in_virtual_time() {
    let station = SimStation::new(SimConfig::default()).unwrap();
    station.hold(water_cup(200.0)).unwrap();
    let (mut arm, mut scale, mut clock) = (station.arm(), station.scale(), station.clock());
    let home = arm.pose().await.unwrap();
    arm.command_pose(home.with_roll_deg(70.0)).await.unwrap();
    let mut t = 0.0;
    let mut max_read = 0.0f64;
    while t < 4.0 {
        t += 0.1;
        clock.sleep_until(t).await.unwrap();
        assert!((clock.now_s() - t).abs() < 1e-9);
        let r = scale.read().await.unwrap();
        assert!(r.time_s <= t + 1e-9);
        max_read = max_read.max(r.grams);
    }
    assert!(arm.pose().await.unwrap().roll_deg > 69.0);
    assert!(max_read > 10.0, "water should reach the scale, read {max_read}");
    scale.tare().await.unwrap();
    clock.sleep_until(t + 1.0).await.unwrap();
    let err = arm.command_pose(Pose::new(5000.0, 0.0, 100.0, 0.0, 0.0, 0.0)).await;
    assert!(err.is_err(), "a pose outside the workspace is refused");
    assert!(station.release().is_some());
    assert!(station.release().is_none());
}

#[test]
fn pouring_away_from_the_vessel_spills() {
    let station = SimStation::new(SimConfig::default()).unwrap();
    station.hold(water_cup(200.0)).unwrap();
    let away = station.config().home_pose;
    let away = Pose { x_mm: away.x_mm + 200.0, ..away };
    station.with_world(|w| w.arm_mut().set_target(away)).unwrap();
    station.advance_to(2.0);
    station.with_world(|w| w.arm_mut().set_target(away.with_roll_deg(70.0))).unwrap();
    station.advance_to(5.0);
    let t = station.truth();
    assert!(
        t.spilled_g > 10.0 && t.landed_g == 0.0,
        "spilled {} landed {}",
        t.spilled_g,
        t.landed_g
    );
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    assert!(matches!(
        SimStation::new(SimConfig { physics_dt_s: 0.0, ..SimConfig::default() }),
        Err(SimError::Config(_))
    ));
    let station = SimStation::new(SimConfig::default()).unwrap();
    assert!(matches!(station.hold(water_cup(1.0e6)), Err(SimError::Config(_))));
    let mut geometry = ContainerGeometry::cup_70mm();
    geometry.wall.truncate(1);
    let err = station.hold(SourceContainer { geometry, ..water_cup(10.0) }).unwrap_err();
    assert!(err.to_string().contains("at least 2 points"), "{err}");
    station.hold(water_cup(10.0)).unwrap();
    assert_eq!(station.hold(water_cup(10.0)), Err(SimError::AlreadyHolding));
}
