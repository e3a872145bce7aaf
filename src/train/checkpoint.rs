//! Checkpoints: safetensors weights (names as the PyTorch module's state dict) plus a JSON
//! with the model config, the training config, the store's build config, the epoch and its
//! metrics. A checkpoint is loaded only into the architecture it was saved from.

use std::path::{Path, PathBuf};

use super::Result;
use serde::{Deserialize, Serialize};
use tch::{nn, Device};

use super::config::TrainConfig;
use crate::model::{ModelConfig, Pvcnn};
use crate::sample::Task;

pub const FORMAT: &str = "pcm-factory-checkpoint";
/// Version 2: trained on a contract-v2 store (`docs/contract.md`). Version 1 checkpoints
/// learnt targets that inference cannot reproduce and are refused.
pub const FORMAT_VERSION: u64 = 2;

/// Why a checkpoint cannot be loaded, by kind; each message names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file is missing or cannot be read (`what`: checkpoint, weights, optimizer state).
    #[error("cannot read {what} ({reason}): {}", path.display())]
    Unreadable { what: &'static str, path: PathBuf, reason: String },
    /// Not a pcm-factory checkpoint's JSON.
    #[error("not a checkpoint ({reason}): {}", path.display())]
    Format { path: PathBuf, reason: String },
    /// A checkpoint of another format version; version 1 (contract v1) says how to rebuild.
    #[error("{}: {}", version_text(format, *version, task.as_deref()), path.display())]
    Version { path: PathBuf, format: String, version: u64, task: Option<String> },
    /// Weights (or optimizer state) of another network than the config builds.
    #[error("{reason}: {}", path.display())]
    Architecture { path: PathBuf, reason: String },
    /// A checkpoint to resume from that was saved without its optimizer state.
    #[error("checkpoint has no optimizer state: {}", path.display())]
    NoOptimizer { path: PathBuf },
}

fn version_text(format: &str, version: u64, task: Option<&str>) -> String {
    if format == FORMAT && version == 1 {
        format!(
            "checkpoint format version 1 (trained on a contract-v1 store), this tool reads version {FORMAT_VERSION}; rebuild the store with `pcmf build` and retrain with `pcmf train --task {} --store <new store> --out <new folder>`",
            task.unwrap_or("shift|focal")
        )
    } else {
        format!("checkpoint format {format} v{version}, this tool reads {FORMAT} v{FORMAT_VERSION}")
    }
}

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
    /// Focal: held-out mean |a_c - target| of the best constant FOV of the training samples
    /// (a_c = tan(c / 2) / tan(vfov_input / 2)): the constant a focal network must beat.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_constant_fov: Option<f64>,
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
    /// Whether training `task` with `config` on a store built from `build_config` continues
    /// this run: the same task, the same config but for the planned epochs, the same store
    /// build (what `train --resume` accepts, and what `pcmf demo` and `pcmf study` reuse).
    pub fn continued_by(&self, task: Task, config: &TrainConfig, build_config: &serde_json::Value) -> bool {
        self.task == task && config.continues(&self.train) && self.store.build_config == *build_config
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| CheckpointError::Unreadable { what: "checkpoint", path: path.to_path_buf(), reason: e.to_string() })?;
        let format_error = |e: serde_json::Error| CheckpointError::Format { path: path.to_path_buf(), reason: e.to_string() };
        let head: serde_json::Value = serde_json::from_str(&text).map_err(format_error)?;
        // The version before the fields: another version's fields may differ.
        let (format, version) = (head.get("format").and_then(|v| v.as_str()), head.get("format_version").and_then(|v| v.as_u64()));
        if let (Some(format), Some(version)) = (format, version) {
            if format != FORMAT || version != FORMAT_VERSION {
                let task = head.get("task").and_then(|v| v.as_str()).map(str::to_string);
                return Err(CheckpointError::Version { path: path.to_path_buf(), format: format.to_string(), version, task }.into());
            }
        }
        let meta: CheckpointMeta = serde_json::from_value(head).map_err(format_error)?;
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
    let model = Pvcnn::new(&vs.root(), meta.task, &meta.model).map_err(|e| CheckpointError::Architecture { path: json.clone(), reason: e.to_string() })?;
    let weights = json.with_file_name(&meta.weights);
    load_weights(&mut vs, &weights)?;
    Ok(Loaded { meta, model, vs })
}

/// Loads weights into a var store, with a clear error when the architecture differs.
pub fn load_weights(vs: &mut nn::VarStore, weights: &Path) -> Result<()> {
    let tensors = tch::Tensor::read_safetensors(weights).map_err(|e| CheckpointError::Unreadable {
        what: "weights",
        path: weights.to_path_buf(),
        reason: crate::util::one_line(&e.to_string()),
    })?;
    let architecture = |reason: String| CheckpointError::Architecture { path: weights.to_path_buf(), reason };
    let have: std::collections::HashMap<String, tch::Tensor> = tensors.into_iter().collect();
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in names {
        let dst = &vars[name];
        let Some(src) = have.get(name) else {
            return Err(architecture(format!("checkpoint of another architecture (no '{name}')")).into());
        };
        if src.size() != dst.size() {
            return Err(architecture(format!("checkpoint of another architecture ('{name}' is {:?}, the model has {:?})", src.size(), dst.size())).into());
        }
        let _no_grad = tch::no_grad_guard();
        dst.shallow_clone().copy_(src);
    }
    if have.len() != vars.len() {
        return Err(architecture(format!("checkpoint of another architecture ({} tensors, the model has {})", have.len(), vars.len())).into());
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
