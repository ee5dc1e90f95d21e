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
    let bytes = with_sorted_header(&bytes)?;
    let tmp = path.with_extension("safetensors.partial");
    std::fs::write(&tmp, &bytes).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

/// `bytes`, a safetensors file, with its header's keys in sorted order. safetensors writes
/// the metadata from a `HashMap`, whose order changes from one map to the next, so the same
/// weights would otherwise give a different file, and sha256 in the model card, at every
/// save.
fn with_sorted_header(bytes: &[u8]) -> Result<Vec<u8>, TrainError> {
    let malformed = || TrainError::Safetensors(safetensors::SafeTensorError::InvalidHeaderLength);
    let len_bytes: [u8; 8] =
        bytes.get(..8).and_then(|b| b.try_into().ok()).ok_or_else(malformed)?;
    let header_len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|_| malformed())?;
    let header_end =
        8usize.checked_add(header_len).filter(|&e| e <= bytes.len()).ok_or_else(malformed)?;
    let json_err = |source| TrainError::Json { what: "the weight file's header", source };
    let mut header: std::collections::BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(bytes[8..header_end].trim_ascii_end()).map_err(json_err)?;
    if let Some(metadata) = header.get_mut("__metadata__") {
        let sorted: std::collections::BTreeMap<String, String> =
            serde_json::from_value(metadata.take()).map_err(json_err)?;
        *metadata = serde_json::to_value(sorted).map_err(json_err)?;
    }
    let mut json = serde_json::to_vec(&header).map_err(json_err)?;
    // The tensor data starts 8-byte aligned, as safetensors writes it.
    json.resize(json.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - header_end);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[header_end..]);
    Ok(out)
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

#[cfg(test)]
mod tests {
    use candle_core::DType;
    use candle_nn::Init;

    use super::*;

    fn varmap() -> VarMap {
        let varmap = VarMap::new();
        for (name, dims) in [("b.weight", (3, 2)), ("a.bias", (1, 5))] {
            varmap.get(dims, name, Init::Const(0.25), DType::F32, &Device::Cpu).unwrap();
        }
        varmap
    }

    #[test]
    fn a_save_writes_its_header_keys_sorted_and_loads_back() {
        let dir = tempfile::tempdir().unwrap();
        let meta = WeightsMeta {
            kind: "qpm".into(),
            config: serde_json::json!({"d_model": 32, "activation": "relu"}),
            normalisation: serde_json::json!({"scale": 2.0}),
        };
        let path = dir.path().join("w.safetensors");
        save_weights(&varmap(), &meta, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(header_len % 8, 0, "the data must start 8-byte aligned");
        let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap();
        let at = |key: &str| header.find(key).unwrap_or_else(|| panic!("{key} in {header}"));
        // Sorted: the metadata's keys, and the metadata before the tensors.
        assert!(at("quama.config") < at("quama.format"), "{header}");
        assert!(at("quama.format") < at("quama.kind"), "{header}");
        assert!(at("quama.kind") < at("quama.normalisation"), "{header}");
        assert!(at("__metadata__") < at("a.bias") && at("a.bias") < at("b.weight"), "{header}");

        let (read, tensors) = read_weights(&path, &Device::Cpu).unwrap();
        assert_eq!(read, meta);
        let loaded = varmap();
        load_into_varmap(&loaded, tensors).unwrap();
        let again = dir.path().join("again.safetensors");
        save_weights(&loaded, &meta, &again).unwrap();
        assert_eq!(std::fs::read(&again).unwrap(), bytes, "the same weights, the same file");
    }
}
