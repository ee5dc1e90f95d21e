//! MPAR on the shipped defaults (QPM d = 32, 1 block, 4 heads, ReLU; 3^8 = 6561 roll
//! candidates, 2 threads): the naive candle batch against the tree search. Criterion's
//! estimates, then median and p99 over a fixed number of timed runs each, because the
//! control loop's budget is about the tail, not the mean.
//!
//! `QPM_BENCH_LAYERS=2` (or `_D_MODEL`, `_HISTORY`, `_ACT=gelu|silu|relu`, `_THREADS`) times
//! another size (`train --qpm-history` trains other histories).

#[path = "../tests/qpm_support/mod.rs"]
mod qpm_support;

use std::time::{Duration, Instant};

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use quama_models::mpar::{MparConfig, MparQuery, NaiveMpar, TreeMpar};
use quama_models::qpm::{Activation, Qpm, QpmConfig, QpmHistory};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

struct Setup {
    qpm: Qpm,
    mpar: MparConfig,
    history: QpmHistory,
    proposal: Vec<[f32; 6]>,
    target_g: f32,
}

fn setup() -> Setup {
    let activation = match std::env::var("QPM_BENCH_ACT").as_deref() {
        Ok("gelu") => Activation::Gelu,
        Ok("silu") => Activation::Silu,
        _ => Activation::Relu,
    };
    let cfg = QpmConfig {
        layers: env_usize("QPM_BENCH_LAYERS", 1),
        d_model: env_usize("QPM_BENCH_D_MODEL", 32),
        history: env_usize("QPM_BENCH_HISTORY", QpmConfig::default().history),
        activation,
        ..QpmConfig::default()
    };
    let mpar = MparConfig { threads: env_usize("QPM_BENCH_THREADS", 2), ..MparConfig::default() };
    let episodes = qpm_support::synthetic_episodes(4, 1);
    let samples = qpm_support::windows(&episodes, &cfg);
    let (qpm, varmap) = qpm_support::new_model(&cfg, &samples);
    qpm_support::randomize(&varmap, 2);
    let e = &episodes[1];
    let t = 30;
    let previous: Vec<[f32; 6]> = (0..=t).map(|s| e.actions[s.max(1) - 1]).collect();
    let history =
        QpmHistory::from_recent(&e.quantities_g[..=t], &previous, cfg.history).expect("history");
    let proposal = e.actions[t..t + cfg.horizon].to_vec();
    Setup { qpm, mpar, history, proposal, target_g: e.target_g }
}

/// CPU time of this process so far (user + system, all threads), from /proc; `None`
/// where there is no /proc. Under a loaded machine the wall-clock figures include waiting
/// for a core; CPU time per refinement is the cost the search itself puts on the cores.
fn process_cpu() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(Duration::from_millis(ticks * 10))
}

fn percentiles(mut times: Vec<Duration>) -> (f64, f64) {
    if times.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    times.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let p99 = ((times.len() as f64 * 0.99).ceil() as usize).clamp(1, times.len()) - 1;
    (ms(times[times.len() / 2]), ms(times[p99]))
}

fn bench(c: &mut Criterion) {
    let s = setup();
    let query = MparQuery { history: &s.history, proposal: &s.proposal, target_g: s.target_g };
    let naive = NaiveMpar::new(s.qpm.clone(), s.mpar.clone(), Device::Cpu).expect("naive");
    let weights = s.qpm.export_weights().expect("export");
    let mut tree = TreeMpar::new(&weights, s.mpar.clone()).expect("tree");
    let cfg = s.qpm.config();
    eprintln!(
        "mpar bench: d_model {} layers {} heads {} history {} {:?}, {} candidates, {} threads",
        cfg.d_model,
        cfg.layers,
        cfg.heads,
        cfg.history,
        cfg.activation,
        s.mpar.candidates().unwrap_or(0),
        s.mpar.threads
    );

    let mut group = c.benchmark_group("mpar");
    group.sample_size(10).measurement_time(Duration::from_secs(8));
    group.bench_function("naive", |b| b.iter(|| naive.refine(&query).expect("naive")));
    group.sample_size(100).measurement_time(Duration::from_secs(5));
    group.bench_function("tree", |b| b.iter(|| tree.refine(&query).expect("tree")));
    group.finish();

    let runs_naive = env_usize("QPM_BENCH_NAIVE_RUNS", 50);
    let runs_tree = env_usize("QPM_BENCH_TREE_RUNS", 300);
    let time = |f: &mut dyn FnMut(), n: usize| -> Vec<Duration> {
        (0..n)
            .map(|_| {
                let t0 = Instant::now();
                f();
                t0.elapsed()
            })
            .collect()
    };
    let cpu0 = process_cpu();
    let naive_times = time(&mut || drop(naive.refine(&query).expect("naive")), runs_naive);
    let cpu1 = process_cpu();
    let tree_times = time(&mut || drop(tree.refine(&query).expect("tree")), runs_tree);
    let cpu2 = process_cpu();
    let per_run = |a: Option<Duration>, b: Option<Duration>, n: usize| match (a, b) {
        (Some(a), Some(b)) if n > 0 => format!("{:.2} ms", (b - a).as_secs_f64() * 1e3 / n as f64),
        _ => "n/a".to_string(),
    };
    let (nm, np) = percentiles(naive_times);
    let (tm, tp) = percentiles(tree_times);
    let (nc, tc) = (per_run(cpu0, cpu1, runs_naive), per_run(cpu1, cpu2, runs_tree));
    println!(
        "mpar naive: median {nm:.2} ms, p99 {np:.2} ms over {runs_naive} runs; CPU {nc} a run"
    );
    println!("mpar tree:  median {tm:.2} ms, p99 {tp:.2} ms over {runs_tree} runs; CPU {tc} a run");
    let a = naive.refine(&query).expect("naive");
    let b = tree.refine(&query).expect("tree");
    println!(
        "same choice: {} (naive {} -> {:.4} g, tree {} -> {:.4} g)",
        a.candidate == b.candidate,
        a.candidate,
        a.predicted_final_g,
        b.candidate,
        b.predicted_final_g
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
