//! Weight files: safetensors, with what a load needs in the header.
//!
//! The header's metadata holds the model kind, its config and its input/output
//! normalisation as JSON, so a weight file alone rebuilds the model that wrote it. Tensors
//! are stored as the raw little-endian bytes of the variables, so a save and a load give
//! the same bits.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;

use super::fit::sorted_vars;
use super::TrainError;

const FORMAT_KEY: &str = "quama.format";
const FORMAT: &str = "1";
const KIND_KEY: &str = "quama.kind";
const CONFIG_KEY: &str = "quama.config";
const NORMALISATION_KEY: &str = "quama.normalisation";

/// What a weight file says about the model it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightsMeta {
    /// The model family, e.g. `skill_policy` or `qpm`; checked on load.
    pub kind: String,
    pub config: serde_json::Value,
    pub normalisation: serde_json::Value,
}

/// Writes every variable of `varmap` and `meta` to `path` (through a temporary file in the
/// same folder and a rename, so a crash never leaves half a weight file under the name).
pub fn save_weights(varmap: &VarMap, meta: &WeightsMeta, path: &Path) -> Result<(), TrainError> {
    let vars = sorted_vars(varmap)?;
    let json = |what, value: &serde_json::Value| {
        serde_json::to_string(value).map_err(|source| TrainError::Json { what, source })
    };
    let header = HashMap::from([
        (FORMAT_KEY.to_string(), FORMAT.to_string()),
        (KIND_KEY.to_string(), meta.kind.clone()),
        (CONFIG_KEY.to_string(), json("the model config", &meta.config)?),
        (NORMALISATION_KEY.to_string(), json("the normalisation", &meta.normalisation)?),
    ]);
    let tensors: Vec<(String, Tensor)> =
        vars.iter().map(|(name, var)| (name.clone(), var.as_tensor().clone())).collect();
    let bytes =
        safetensors::tensor::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), Some(header))?;
    let tmp = path.with_extension("safetensors.partial");
    std::fs::write(&tmp, &bytes).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

/// Reads a weight file: its metadata and its tensors by name.
pub fn read_weights(
    path: &Path,
    device: &Device,
) -> Result<(WeightsMeta, HashMap<String, Tensor>), TrainError> {
    let bytes = crate::files::read_capped(path, crate::files::MAX_WEIGHTS_BYTES)?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let get = |key: &'static str| metadata.get(key).ok_or(TrainError::MissingMetadata(key));
    if get(FORMAT_KEY)? != FORMAT {
        return Err(TrainError::MissingMetadata(FORMAT_KEY));
    }
    let parse = |key: &'static str, what| {
        serde_json::from_str(get(key)?).map_err(|source| TrainError::Json { what, source })
    };
    let meta = WeightsMeta {
        kind: get(KIND_KEY)?.clone(),
        config: parse(CONFIG_KEY, "the model config")?,
        normalisation: parse(NORMALISATION_KEY, "the normalisation")?,
    };
    let tensors = candle_core::safetensors::load_buffer(&bytes, device)?;
    Ok((meta, tensors))
}

/// Sets every variable of `varmap` from `tensors`, which must hold exactly the same names
/// and shapes: a file from another model version fails here rather than running with
/// half its weights at their random initial values.
pub fn load_into_varmap(
    varmap: &VarMap,
    mut tensors: HashMap<String, Tensor>,
) -> Result<(), TrainError> {
    for (name, var) in sorted_vars(varmap)? {
        let tensor =
            tensors.remove(&name).ok_or_else(|| TrainError::MissingTensor(name.clone()))?;
        if tensor.dims() != var.dims() {
            return Err(TrainError::ShapeMismatch {
                name,
                expected: var.dims().to_vec(),
                found: tensor.dims().to_vec(),
            });
        }
        var.set(&tensor.to_dtype(var.dtype())?)?;
    }
    match tensors.into_keys().min() {
        Some(extra) => Err(TrainError::UnexpectedTensor(extra)),
        None => Ok(()),
    }
}
