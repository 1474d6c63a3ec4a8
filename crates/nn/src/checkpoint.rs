//! Checkpoint files: named tensors in safetensors and JSON beside them, written atomically.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync, rename,
/// fsync of the directory), with `nestdex-data`'s protocol: a crash leaves either the old file or
/// the new one, never a torn one.
/// The parent directory is created if missing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
    }
    nestdex_data::atomic::write_atomic(path, bytes).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Saves named tensors as safetensors, atomically.
pub fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let bytes = safetensors::serialize(tensors, None).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: format!("cannot serialise tensors: {e}"),
    })?;
    write_atomic(path, &bytes)
}

/// Loads every tensor of a safetensors file onto `device`.
pub fn load_tensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>> {
    let data = std::fs::read(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    tensors_from_bytes(&data, path, device)
}

/// Parses safetensors bytes (read from `path`) onto `device`.
pub(crate) fn tensors_from_bytes(
    data: &[u8],
    path: &Path,
    device: &Device,
) -> Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load_buffer(data, device).map_err(|e| Error::Checkpoint {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// The variables of `varmap` as named tensors.
pub fn varmap_tensors(varmap: &VarMap) -> HashMap<String, Tensor> {
    varmap
        .data()
        .lock()
        .map(|d| {
            d.iter()
                .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
                .collect()
        })
        .unwrap_or_default()
}

/// Copies `tensors` into the variables of `varmap`. Every variable must be present with its
/// exact shape; the error names the first tensor that is missing or mis-shaped, and the file.
pub fn load_into_varmap(
    varmap: &VarMap,
    tensors: &HashMap<String, Tensor>,
    source: &str,
) -> Result<()> {
    let data = varmap.data().lock().map_err(|_| Error::Checkpoint {
        path: source.to_string(),
        message: "parameter store lock poisoned".into(),
    })?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let want = var.as_tensor().shape();
        let Some(t) = tensors.get(name) else {
            return Err(Error::Checkpoint {
                path: source.to_string(),
                message: format!("missing tensor '{name}' (expected shape {want:?})"),
            });
        };
        if t.shape() != want {
            return Err(Error::Checkpoint {
                path: source.to_string(),
                message: format!(
                    "tensor '{name}' has shape {:?}, expected {want:?}",
                    t.shape()
                ),
            });
        }
        let t = t
            .to_device(var.as_tensor().device())
            .and_then(|t| t.to_dtype(var.as_tensor().dtype()))
            .map_err(|e| Error::Checkpoint {
                path: source.to_string(),
                message: format!("tensor '{name}': {e}"),
            })?;
        var.set(&t).map_err(|e| Error::Checkpoint {
            path: source.to_string(),
            message: format!("tensor '{name}': {e}"),
        })?;
    }
    Ok(())
}

/// Writes a value as pretty JSON, atomically.
pub fn save_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

/// Reads a JSON file; a parse error names the file and what serde reports.
pub fn load_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Checkpoint {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}
