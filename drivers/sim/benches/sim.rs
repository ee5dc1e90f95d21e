//! 20 s of pouring physics (1 ms steps: 20,000 world steps with arm, contents, stream and
//! balance) for water, honey and coix from container A, driven by a 10 Hz tilt schedule
//! like a controller's. The lead's end-to-end benchmark (PD controller, 50 ms budget) sits
//! on top of this.
//!
//! `cargo bench -p quama-sim --bench sim`

use criterion::{criterion_group, criterion_main, Criterion};
use quama_sim::*;

fn pour_20_s(material: MaterialPhysics, fill_g: f64) -> f64 {
    let station = SimStation::new(SimConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    station
        .hold(SourceContainer { geometry: ContainerGeometry::cup_70mm(), material, fill_g })
        .unwrap_or_else(|e| panic!("{e}"));
    let home = station.config().home_pose;
    // A slow ramp through onset and on, righting at 18 s: flow throughout the pour.
    for tick in 1..=200 {
        let t = tick as f64 * 0.1;
        let roll = if t < 18.0 { (40.0 + 2.5 * t).min(100.0) } else { 0.0 };
        station
            .with_world(|w| w.arm_mut().set_target(home.with_roll_deg(roll)))
            .unwrap_or_else(|e| panic!("{e}"));
        station.advance_to(t);
    }
    station.truth().landed_g
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim_20s_pour");
    group.sample_size(30);
    group.bench_function("water", |b| {
        b.iter(|| pour_20_s(MaterialPhysics::Liquid(LiquidPhysics::water()), 200.0))
    });
    group.bench_function("honey", |b| {
        b.iter(|| pour_20_s(MaterialPhysics::Liquid(LiquidPhysics::honey()), 280.0))
    });
    group.bench_function("coix", |b| {
        b.iter(|| pour_20_s(MaterialPhysics::Granular(GranularPhysics::coix()), 150.0))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
