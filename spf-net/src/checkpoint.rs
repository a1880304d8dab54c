//! Model folders and checkpoints (safetensors, written atomically: temporary file + rename).
//!
//! A model folder holds `config.json` ([`crate::config::SpfConfig`]),
//! `checkpoint.safetensors` (weights, batch-norm statistics, AdamW moments
//! `NAME.adam_m`/`NAME.adam_v`; metadata `step`, `seed`, `config`), `best.safetensors` (weights
//! of the best validation step; metadata `step`, `val_rmse_m`), `model.safetensors` (weights
//! after the last step), `train_log.csv` and `summary.json`. The random stream needs no saving:
//! every batch's sample order and augmentation are derived from (seed, step), so a resumed run
//! draws exactly what the uninterrupted one would have.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::config::SpfConfig;
use crate::error::{CandleContext, NetError, Result};
use crate::model::SpfNet;
use crate::params::ParamStore;

/// Format tag in every checkpoint's metadata.
pub const CHECKPOINT_FORMAT: &str = "spf-checkpoint/1";

fn file_err(path: &Path) -> impl FnOnce(std::io::Error) -> NetError + '_ {
    move |source| NetError::File {
        path: path.to_owned(),
        source,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> NetError {
    NetError::BadCheckpoint {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

/// Write `tensors` (f32) with `metadata` to `path` atomically.
pub fn save(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> Result<()> {
    let mut bufs = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let v: Vec<f32> = t
            .to_dtype(DType::F32)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1())
            .ctx("checkpoint save")?;
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        bufs.push((name.clone(), t.dims().to_vec(), bytes));
    }
    let views = bufs
        .iter()
        .map(|(n, shape, b)| {
            TensorView::new(Dtype::F32, shape.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| bad(path, e.to_string()))
        })
        .collect::<Result<Vec<_>>>()?;
    let tmp = path.with_extension("safetensors.tmp");
    // Sorted header: the same weights and metadata give the same file.
    let bytes = safetensors::serialize(views, Some(metadata))
        .map_err(|e| e.to_string())
        .and_then(spf_dataset::canonical_header)
        .map_err(|e| bad(&tmp, e))?;
    std::fs::write(&tmp, bytes).map_err(file_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(file_err(path))
}

/// Tensors and metadata of a safetensors file.
pub fn load(
    path: &Path,
    device: &Device,
) -> Result<(HashMap<String, Tensor>, HashMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(file_err(path))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(path, format!("not a safetensors file: {e}")))?;
    let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(path, e.to_string()))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(
                path,
                format!("tensor `{name}` is {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let t = Tensor::from_vec(data, view.shape(), device).ctx("checkpoint load")?;
        out.insert(name, t);
    }
    Ok((out, meta.metadata().clone().unwrap_or_default()))
}

/// Which weights of a model folder to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weights {
    /// `best.safetensors` when present, else `model.safetensors`.
    Best,
    /// `model.safetensors` (after the last step).
    Last,
}

/// A trained model loaded from its folder.
#[derive(Debug)]
pub struct LoadedModel {
    /// The network (eval mode is the caller's `forward_t(x, false)`).
    pub net: SpfNet,
    /// Its configuration.
    pub config: SpfConfig,
    /// The weights file used.
    pub weights_path: PathBuf,
    /// Step the weights are from.
    pub step: usize,
}

/// Read `DIR/config.json`.
pub fn read_config(dir: &Path) -> Result<SpfConfig> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(file_err(&path))?;
    let cfg: SpfConfig = serde_json::from_str(&text).map_err(|e| bad(&path, e.to_string()))?;
    cfg.validate()?;
    Ok(cfg)
}

/// Write `DIR/config.json`.
pub fn write_config(dir: &Path, cfg: &SpfConfig) -> Result<()> {
    let path = dir.join("config.json");
    let text = serde_json::to_string_pretty(cfg).expect("config serialises");
    std::fs::write(&path, text).map_err(file_err(&path))
}

/// Load a trained model from `dir`.
pub fn load_model(dir: &Path, which: Weights, device: &Device) -> Result<LoadedModel> {
    let config = read_config(dir)?;
    let path = match which {
        Weights::Best if dir.join("best.safetensors").exists() => dir.join("best.safetensors"),
        _ => dir.join("model.safetensors"),
    };
    let (tensors, meta) = load(&path, device)?;
    let params = ParamStore::new(config.train.seed);
    let net = SpfNet::new(&config.model, config.train.ablation, &params, device)?;
    params.load_from(&tensors, &path)?;
    let step = meta.get("step").and_then(|s| s.parse().ok()).unwrap_or(0);
    Ok(LoadedModel {
        net,
        config,
        weights_path: path,
        step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same tensors and metadata give the same file, whatever order the metadata map
    /// iterates in, and load back unchanged.
    #[test]
    fn saves_are_byte_identical_and_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let dev = Device::Cpu;
        let w = Tensor::from_slice(&[1f32, -2.5, 3.25, 0.0, 7.0, -1.0], (2, 3), &dev).unwrap();
        let b = Tensor::from_slice(&[0.5f32, 1.5], 2, &dev).unwrap();
        let tensors = vec![("w".to_owned(), w), ("b".to_owned(), b)];
        let files: Vec<Vec<u8>> = (0..6)
            .map(|i| {
                let meta: HashMap<String, String> = (0..5)
                    .map(|k| (format!("key{k}"), format!("value {k}")))
                    .collect();
                let p = dir.path().join(format!("c{i}.safetensors"));
                save(&p, &tensors, meta).unwrap();
                let (t, m) = load(&p, &dev).unwrap();
                assert_eq!(m["key3"], "value 3");
                assert_eq!(
                    t["w"].flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                    [1.0, -2.5, 3.25, 0.0, 7.0, -1.0]
                );
                std::fs::read(&p).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]));
    }
}
