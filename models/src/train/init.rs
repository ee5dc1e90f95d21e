//! Seeded parameter initialisation.
//!
//! candle draws initial weights on the CPU from an unseeded thread RNG
//! (`Device::set_seed` is refused there), so two trainings with the same seed would start
//! from different weights. This backend for `VarBuilder` creates each missing variable in
//! the given `VarMap` with the distribution candle asked for, drawn from a ChaCha8 stream
//! seeded by the training seed and the variable's name: the same seed and model give the
//! same initial weights whatever order the layers are built in.

use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::init::{Init, NormalOrUniform};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use sha2::{Digest, Sha256};

struct SeededVarMap {
    varmap: VarMap,
    seed: u64,
}

/// A `VarBuilder` that creates missing variables in `varmap` from a seeded generator and
/// returns existing ones unchanged (so it also rebuilds a model over loaded weights).
pub fn seeded_var_builder(varmap: &VarMap, seed: u64, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_backend(
        Box::new(SeededVarMap { varmap: varmap.clone(), seed }),
        DType::F32,
        device.clone(),
    )
}

fn poisoned() -> candle_core::Error {
    candle_core::Error::Msg("the VarMap lock was poisoned".into())
}

fn draw(init: Init, shape: &Shape, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = shape.elem_count();
    let normal = |rng: &mut ChaCha8Rng, mean: f64, std: f64| {
        let z: f64 = rng.sample(StandardNormal);
        (mean + std * z) as f32
    };
    match init {
        Init::Const(c) => vec![c as f32; n],
        Init::Randn { mean, stdev } => (0..n).map(|_| normal(rng, mean, stdev)).collect(),
        Init::Uniform { lo, up } => (0..n).map(|_| rng.gen_range(lo..up) as f32).collect(),
        Init::Kaiming { dist, fan, non_linearity } => {
            let std = non_linearity.gain() / (fan.for_shape(shape).max(1) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    (0..n).map(|_| rng.gen_range(-bound..bound) as f32).collect()
                }
                NormalOrUniform::Normal => (0..n).map(|_| normal(rng, 0.0, std)).collect(),
            }
        }
    }
}

impl SimpleBackend for SeededVarMap {
    fn get(
        &self,
        s: Shape,
        name: &str,
        h: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut data = self.varmap.data().lock().map_err(|_| poisoned())?;
        if let Some(var) = data.get(name) {
            if var.shape() != &s {
                candle_core::bail!("shape mismatch on {name}: {s:?} <> {:?}", var.shape())
            }
            return Ok(var.as_tensor().clone());
        }
        let digest =
            Sha256::new().chain_update(self.seed.to_le_bytes()).chain_update(name).finalize();
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&digest);
        let values = draw(h, &s, &mut ChaCha8Rng::from_seed(seed));
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let tensor = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(tensor)
    }

    fn get_unchecked(
        &self,
        name: &str,
        _dtype: DType,
        _dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let data = self.varmap.data().lock().map_err(|_| poisoned())?;
        match data.get(name) {
            Some(var) => Ok(var.as_tensor().clone()),
            None => candle_core::bail!("no variable {name} in the VarMap"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().map(|d| d.contains_key(name)).unwrap_or(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let build = |seed| {
            let varmap = VarMap::new();
            let vb = seeded_var_builder(&varmap, seed, &Device::Cpu);
            let layer = candle_nn::linear(5, 7, vb.pp("l")).unwrap();
            layer.weight().flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        assert_eq!(build(3), build(3));
        assert_ne!(build(3), build(4));
        // Kaiming normal, fan-in 5, ReLU gain: std = sqrt(2/5) ~ 0.63.
        let w = build(3);
        let var = w.iter().map(|x| x * x).sum::<f32>() / w.len() as f32;
        assert!((0.1..1.0).contains(&var), "variance {var}");
    }
}
