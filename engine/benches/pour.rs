//! A 20 s simulated pour under the PD controller, end to end through the executor: the
//! issue's speed target is at most 50 ms of wall time on one core.
//!
//! The target is out of reach and the pour's time budget is 20 s, so the pouring phase
//! lasts exactly 20 s of station time (200 control ticks, 20,000 physics steps), then the
//! container is righted and the balance settles.

use criterion::{criterion_group, criterion_main, Criterion};
use quama_engine::run::control::pd::PdController;
use quama_engine::run::eval::{run_trial, Trial};
use quama_engine::run::executor::{ExecutorConfig, NoObserver};
use quama_engine::ProfileLibrary;
use quama_sim::SimConfig;

fn twenty_second_pour(c: &mut Criterion) {
    let library = ProfileLibrary::builtin().expect("built-in profiles");
    let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
    let executor = ExecutorConfig::default();
    let mut group = c.benchmark_group("pour_20s_pd");
    group.sample_size(20);
    for material in ["water", "honey", "coix"] {
        let trial = Trial {
            material: material.into(),
            container: "A".into(),
            target_g: 250.0,
            fill_fraction: 0.8,
            seed: 7,
            time_limit_s: 20.0,
        };
        let once = runtime.block_on(async {
            let mut pd = PdController::default();
            let sim = SimConfig::default();
            run_trial(&library, &trial, &sim, executor, &mut pd, &mut NoObserver).await
        });
        let once = once.expect("trial runs").result;
        eprintln!(
            "{material}: poured {:.1} s of station time, {:.1} g, whole step {:.1} s",
            once.pour_s, once.final_g, once.duration_s
        );
        group.bench_function(material, |b| {
            b.iter(|| {
                runtime.block_on(async {
                    let mut pd = PdController::default();
                    run_trial(
                        &library,
                        &trial,
                        &SimConfig::default(),
                        executor,
                        &mut pd,
                        &mut NoObserver,
                    )
                    .await
                    .expect("trial runs")
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, twenty_second_pour);
criterion_main!(benches);
