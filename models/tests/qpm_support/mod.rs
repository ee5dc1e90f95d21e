//! Shared by the qpm_ and mpar_ tests: synthetic pour-like episodes, seeded weights and a
//! plain AdamW training loop.
#![allow(dead_code)]

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use quama_models::qpm::{Qpm, QpmBatch, QpmConfig, QpmNormalizer, QpmSample, NORMALIZER_PREFIX};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One synthetic pour: quantities (g), actions (x, y, z mm, roll, pitch, yaw deg), target.
pub struct SynthEpisode {
    pub quantities_g: Vec<f32>,
    pub actions: Vec<[f32; 6]>,
    pub target_g: f32,
}

/// Pour-like episodes: the commanded roll ramps up, the container follows with a lag, flow
/// starts past a threshold angle and grows with the excess tilt, and the roll is taken back
/// once most of the target is in, so the quantity keeps rising a little after the turn (the
/// delayed, nonlinear behaviour the QPM is for).
pub fn synthetic_episodes(n: usize, seed: u64) -> Vec<SynthEpisode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let target_g = [10.0f32, 20.0, 30.0][rng.gen_range(0..3)];
            let threshold_deg = rng.gen_range(25.0f32..35.0);
            let gain = rng.gen_range(0.03f32..0.06);
            let ramp_deg = rng.gen_range(1.5f32..3.0);
            let back_deg = rng.gen_range(2.0f32..4.0);
            let base = [
                rng.gen_range(200.0f32..260.0),
                rng.gen_range(-20.0f32..20.0),
                rng.gen_range(250.0f32..300.0),
            ];
            let (mut q, mut roll_cmd, mut roll_act) = (0f32, 0f32, 0f32);
            let mut turning_back = false;
            let mut quantities_g = Vec::new();
            let mut actions = Vec::new();
            for _ in 0..90 {
                quantities_g.push(q);
                if q >= 0.75 * target_g {
                    turning_back = true;
                }
                roll_cmd = if turning_back {
                    (roll_cmd - back_deg).max(0.0)
                } else {
                    (roll_cmd + ramp_deg).min(70.0)
                };
                actions.push([
                    base[0] + rng.gen_range(-0.2..0.2),
                    base[1] + rng.gen_range(-0.2..0.2),
                    base[2],
                    roll_cmd,
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-0.3..0.3),
                ]);
                roll_act += 0.5 * (roll_cmd - roll_act);
                let excess = (roll_act - threshold_deg).max(0.0);
                q += gain * excess.powf(1.5) * 0.1 + rng.gen_range(0.0..0.005);
            }
            SynthEpisode { quantities_g, actions, target_g }
        })
        .collect()
}

/// All windows of all episodes.
pub fn windows(episodes: &[SynthEpisode], cfg: &QpmConfig) -> Vec<QpmSample> {
    episodes
        .iter()
        .flat_map(|e| {
            QpmSample::windows(&e.quantities_g, &e.actions, e.target_g, cfg).expect("equal lengths")
        })
        .collect()
}

/// A fresh model with a normaliser fitted on `samples`.
pub fn new_model(cfg: &QpmConfig, samples: &[QpmSample]) -> (Qpm, VarMap) {
    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let qpm = Qpm::new(cfg.clone(), vb).expect("valid config");
    let norm = QpmNormalizer::fit(samples, cfg.variant).expect("samples");
    qpm.set_normalizer(&mut varmap, &norm).expect("normaliser");
    (qpm, varmap)
}

/// Overwrites every trainable variable with seeded random values: weights with a
/// 1/sqrt(fan-in) spread, and biases and LayerNorm shifts and scales visibly away from 0
/// and 1 so that no term of the computation is silently the identity.
pub fn randomize(varmap: &VarMap, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data = varmap.data().lock().expect("lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        if name.starts_with(NORMALIZER_PREFIX) {
            continue;
        }
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let fan_in = if dims.len() == 2 { dims[1] } else { 1 } as f32;
        let values: Vec<f32> = (0..n)
            .map(|_| {
                let u: f32 = rng.gen_range(-1.0..1.0);
                if name.ends_with("ln1.weight")
                    || name.ends_with("ln2.weight")
                    || name.ends_with("ln_f.weight")
                {
                    1.0 + 0.3 * u
                } else if dims.len() == 2 && !name.ends_with("pos") {
                    u * (3.0 / fan_in).sqrt()
                } else {
                    0.3 * u
                }
            })
            .collect();
        let t = Tensor::from_vec(values, dims.as_slice(), &Device::Cpu).expect("tensor");
        var.set(&t).expect("set");
    }
}

/// Plain AdamW over random minibatches; returns the full-set loss before and after.
pub fn train(
    qpm: &Qpm,
    varmap: &VarMap,
    samples: &[QpmSample],
    steps: usize,
    batch: usize,
    lr: f64,
    seed: u64,
) -> (f32, f32) {
    let dev = Device::Cpu;
    let full = QpmBatch::from_samples(samples, &dev).expect("batch");
    let eval = |q: &Qpm| q.loss(&full).and_then(|l| l.to_scalar::<f32>()).expect("loss");
    let before = eval(qpm);
    let params = ParamsAdamW { lr, weight_decay: 0.0, ..ParamsAdamW::default() };
    let mut opt = AdamW::new(Qpm::trainable_vars(varmap), params).expect("optimizer");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..steps {
        let picked: Vec<QpmSample> =
            (0..batch).map(|_| samples[rng.gen_range(0..samples.len())].clone()).collect();
        let b = QpmBatch::from_samples(&picked, &dev).expect("batch");
        let loss = qpm.loss(&b).expect("loss");
        opt.backward_step(&loss).expect("step");
    }
    (before, eval(qpm))
}
