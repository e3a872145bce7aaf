//! Checkpoints: safetensors weights (names as the PyTorch module's state dict) plus a JSON
//! with the model config, the training config, the store's build config, the epoch and its
//! metrics. A checkpoint is loaded only into the architecture it was saved from.

use std::path::{Path, PathBuf};

use super::{Result, TrainError};
use serde::{Deserialize, Serialize};
use tch::{nn, Device};

use super::config::TrainConfig;
use crate::model::{ModelConfig, Pvcnn};
use crate::sample::Task;

pub const FORMAT: &str = "pcm-factory-checkpoint";
/// Version 2: trained on a contract-v2 store (`docs/contract.md`). Version 1 checkpoints
/// learnt targets that inference cannot reproduce and are refused.
pub const FORMAT_VERSION: u64 = 2;

/// One epoch's figures (a line of metrics.jsonl).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epochs completed (1 = after the first).
    pub epoch: u64,
    pub train_loss: f64,
    /// Held-out mean |prediction - target|.
    pub val_l1: f64,
    /// Held-out mean |mean training target - target|: the always-the-mean predictor.
    pub val_baseline: f64,
    /// val_l1 / val_baseline (below 1 = better than the mean).
    pub val_ratio: f64,
    pub lr: f64,
    pub seconds: f64,
    pub samples_per_s: f64,
    /// Seconds of the epoch's training the network waited for the loader's next batch (the
    /// rest is compute): above 0 the loader is the bottleneck.
    #[serde(default)]
    pub data_wait_s: f64,
}

/// What the store behind a training run was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoreInfo {
    pub path: String,
    pub build_config: serde_json::Value,
    pub train_samples: usize,
    pub val_samples: usize,
    /// The mean training target: the constant predictor every figure is compared with.
    pub target_mean: f64,
    /// The smallest and largest training target (inference clamps the output to them).
    pub target_range: [f64; 2],
    /// The sample contract of the store.
    pub contract: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: String,
    pub format_version: u64,
    pub task: Task,
    pub model: ModelConfig,
    pub parameters: i64,
    pub train: TrainConfig,
    pub store: StoreInfo,
    pub metrics: EpochMetrics,
    /// The weights file, beside this JSON.
    pub weights: String,
    /// The optimizer state file (momentum buffers), beside this JSON; absent for exports.
    pub optimizer: Option<String>,
    /// The raw SGD weights, beside this JSON, when `weights` are their moving average
    /// (`optim.ema_decay` > 0); `--resume` continues from them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_weights: Option<String>,
}

impl CheckpointMeta {
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::Run(format!("cannot read checkpoint ({e}): {}", path.display())))?;
        let head: serde_json::Value = serde_json::from_str(&text).map_err(|e| TrainError::Run(format!("not a checkpoint ({e}): {}", path.display())))?;
        if head.get("format").and_then(|v| v.as_str()) == Some(FORMAT) && head.get("format_version").and_then(|v| v.as_u64()) == Some(1) {
            return Err(TrainError::Run(format!(
                "checkpoint format version 1 (trained on a contract-v1 store), this tool reads version {FORMAT_VERSION}; rebuild the store with `pcmf build` and retrain with `pcmf train --task {} --store <new store> --out <new folder>`: {}",
                head.get("task").and_then(|v| v.as_str()).unwrap_or("shift|focal"),
                path.display()
            )));
        }
        let meta: CheckpointMeta = serde_json::from_value(head).map_err(|e| TrainError::Run(format!("not a checkpoint ({e}): {}", path.display())))?;
        if meta.format != FORMAT || meta.format_version != FORMAT_VERSION {
            return Err(TrainError::Run(format!(
                "checkpoint format {} v{}, this tool reads {FORMAT} v{FORMAT_VERSION}: {}",
                meta.format,
                meta.format_version,
                path.display()
            )));
        }
        Ok(meta)
    }
}

/// Accepts a checkpoint's JSON, its weights file, or a training folder (its best checkpoint).
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join("best.json")
    } else if path.extension().is_some_and(|e| e == "safetensors") {
        path.with_extension("json")
    } else {
        path.to_path_buf()
    }
}

/// A trained network ready to predict.
pub struct Loaded {
    pub meta: CheckpointMeta,
    pub model: Pvcnn,
    pub vs: nn::VarStore,
}

/// Loads a checkpoint (see [`resolve`]) onto a device.
pub fn load(path: &Path, device: Device) -> Result<Loaded> {
    let json = resolve(path);
    let meta = CheckpointMeta::read(&json)?;
    let mut vs = nn::VarStore::new(device);
    let model = Pvcnn::new(&vs.root(), meta.task, &meta.model).map_err(|e| TrainError::Run(format!("{e}: {}", json.display())))?;
    let weights = json.with_file_name(&meta.weights);
    load_weights(&mut vs, &weights)?;
    Ok(Loaded { meta, model, vs })
}

/// Loads weights into a var store, with a clear error when the architecture differs.
pub fn load_weights(vs: &mut nn::VarStore, weights: &Path) -> Result<()> {
    let tensors = tch::Tensor::read_safetensors(weights).map_err(|e| TrainError::Run(format!("cannot read weights ({e}): {}", weights.display())))?;
    let have: std::collections::HashMap<String, tch::Tensor> = tensors.into_iter().collect();
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in names {
        let dst = &vars[name];
        let Some(src) = have.get(name) else {
            return Err(TrainError::Run(format!("checkpoint of another architecture (no '{name}'): {}", weights.display())));
        };
        if src.size() != dst.size() {
            return Err(TrainError::Run(format!(
                "checkpoint of another architecture ('{name}' is {:?}, the model has {:?}): {}",
                src.size(),
                dst.size(),
                weights.display()
            )));
        }
        let _no_grad = tch::no_grad_guard();
        dst.shallow_clone().copy_(src);
    }
    if have.len() != vars.len() {
        return Err(TrainError::Run(format!(
            "checkpoint of another architecture ({} tensors, the model has {}): {}",
            have.len(),
            vars.len(),
            weights.display()
        )));
    }
    Ok(())
}

/// Writes the weights through a temporary name in the same folder (`util::atomic`).
pub fn save_weights(vs: &nn::VarStore, dest: &Path) -> Result<()> {
    Ok(crate::util::atomic::write_via(dest, |tmp| vs.save(tmp))?)
}

pub fn write_json(dest: &Path, value: &impl Serialize) -> Result<()> {
    Ok(crate::util::atomic::write_bytes(dest, (serde_json::to_string_pretty(value)? + "\n").as_bytes())?)
}
