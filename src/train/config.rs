//! Training configuration (TOML). A file names a `preset` (`tiny` or `paper`) and only the
//! keys it changes; every key and its default is in `configs/train/reference.toml`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::factory::config::ConfigError;
use crate::model::ModelConfig;

/// The `tiny` preset, with every key: trains on 2 CPU cores in minutes.
pub const TINY: &str = r#"
preset = "tiny"
# Seeds the weights' initialisation, the batch order and the point draws.
seed = 0

[model]
# (out_channels, num_blocks, voxel_resolution) per stage; resolution 0 = point-only MLP.
blocks = [[64, 1, 32], [128, 2, 16], [256, 1, 8], [1024, 1, 0]]
# Channel and voxel-resolution multipliers (the reference's width / resolution multipliers).
width = 0.25
resolution_multiplier = 0.5
squeeze_excitation = false
# Global pooling before the head: max, or max-mean (both, concatenated).
pool = "max-mean"
# Hidden sizes of the MLP head (Linear -> BatchNorm1d -> ReLU), then Linear to one scalar.
head = [128, 64]
# k > 0: each point's surface normal from its k nearest drawn points joins its features
# (3 more input channels); 0: none (the paper's).
normals = 0
# r > 0: each point's surface normal from the occupied voxels within r voxels of it in the
# sample's whole cloud (not the drawn points), the same at inference; 3 more input channels.
# 0: none. Use one of normals and voxel_normals.
voxel_normals = 0
# The focal network's scalar: "ratio" (a = f_input / f_true itself, the paper's), "log-ratio"
# (ln a) or "true-fov" (ln tan(vfov_true / 2), turned into a with the input view's FOV, which
# the network is handed instead of reading it off the cloud; docs/network.md). Either way the
# network answers the ratio. The shift network ignores it.
focal_output = "ratio"

[data]
# Points drawn per sample and epoch (with replacement when a sample has fewer).
points = 2048
batch_size = 16
# Micro-batches per SGD step: a batch goes through the network in this many parts, their
# gradients summed before the step, so a step needs the activations of one part only. Batch
# norm then normalises each part by its own statistics (as in data-parallel training without
# synchronised batch norm) and updates its running statistics once per part. 1: the whole
# batch at once.
accumulate = 1
# Background threads that read and draw batches, and how many batches each prepares ahead.
loader_threads = 1
prefetch_batches = 4
# Training-time augmentation that keeps both targets: camera roll from U(-deg, deg) about the
# optical axis, and a left-right mirror with probability 1/2.
augment_roll_deg = 15.0
augment_mirror = true
# Focal network only: draw a fresh focal scale for every sample and epoch from the store's
# [focal] distribution and rescale the cloud's x and y to it (every view, a new focal error).
augment_focal_redraw = false
# Focal network only: weight each training sample's loss so that, over the weighted set, a*
# is independent of the FOV the cloud shows (which otherwise predicts it through the training
# set's prior of true FOVs; docs/training.md, "The input FOV as a shortcut").
balance_fov = false

[optim]
epochs = 40
# SGD with momentum and weight decay (the paper: batch 40, lr 0.24, decay 0.1).
lr = 0.05
momentum = 0.9
weight_decay = 0.0001
# constant, step (lr * gamma every step_epochs) or cosine (from lr to lr * gamma).
schedule = "cosine"
gamma = 0.01
step_epochs = 10
# Linear warm-up from lr / 10 over the first epochs.
warmup_epochs = 1
# Validate and checkpoint an exponential moving average of the weights and batch-norm
# statistics (decay per SGD step, e.g. 0.998: about the last 500 steps); 0 = the raw weights.
ema_decay = 0.0
# "l1" (the paper's) or "log-l1": |ln prediction - ln target|, for the focal network with
# [model] focal_output = "log-ratio" or "true-fov" (docs/network.md).
loss = "l1"

[checkpoints]
# Per-epoch checkpoints kept besides the best one (by validation error).
keep_last = 2
"#;

/// Merged over [`TINY`]: the paper-sized network (about 5.3 M parameters) and the paper's
/// optimiser settings.
pub const PAPER: &str = r#"
preset = "paper"
[model]
blocks = [[64, 1, 32], [128, 2, 16], [256, 1, 8], [1024, 1, 0]]
width = 1.0
resolution_multiplier = 1.0
pool = "max"
head = [512, 256]
[data]
points = 20000
batch_size = 40
accumulate = 4
loader_threads = 4
[optim]
epochs = 50
lr = 0.24
schedule = "step"
gamma = 0.1
step_epochs = 20
warmup_epochs = 2
"#;

/// A built-in starting point of a training config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// [`TINY`]: 2 CPU cores, minutes.
    Tiny,
    /// [`PAPER`]: the paper's network and optimiser.
    Paper,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Tiny => "tiny",
            Preset::Paper => "paper",
        }
    }
}

/// The learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    Constant,
    /// lr * gamma every `step_epochs`.
    Step,
    /// From lr to lr * gamma over the planned epochs.
    Cosine,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub preset: Preset,
    pub seed: u64,
    pub model: ModelConfig,
    pub data: DataConfig,
    pub optim: OptimConfig,
    pub checkpoints: CheckpointConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub points: usize,
    pub batch_size: usize,
    /// Micro-batches per SGD step (gradient accumulation); default 1 keeps older
    /// checkpoints readable.
    #[serde(default = "one")]
    pub accumulate: usize,
    pub loader_threads: usize,
    pub prefetch_batches: usize,
    // Defaults keep checkpoints written before these keys existed readable (no augmentation).
    #[serde(default)]
    pub augment_roll_deg: f64,
    #[serde(default)]
    pub augment_mirror: bool,
    #[serde(default)]
    pub augment_focal_redraw: bool,
    /// Focal only: loss weights that make a* independent of the input FOV ([`super::balance`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub balance_fov: bool,
}

fn one() -> usize {
    1
}

impl DataConfig {
    /// The augmentations for a task; `focal` is the store's `[focal]` build config, which
    /// `augment_focal_redraw` draws from.
    pub fn augment(&self, focal: Option<crate::sample::TaskConfig>) -> crate::store::loader::Augment {
        crate::store::loader::Augment {
            roll_deg: self.augment_roll_deg,
            mirror: self.augment_mirror,
            focal_redraw: if self.augment_focal_redraw { focal } else { None },
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    pub epochs: u64,
    pub lr: f64,
    pub momentum: f64,
    pub weight_decay: f64,
    pub schedule: Schedule,
    pub gamma: f64,
    pub step_epochs: u64,
    pub warmup_epochs: u64,
    // Default keeps checkpoints written before this key existed readable (no averaging).
    #[serde(default)]
    pub ema_decay: f64,
    /// The training loss ([`Loss`]); held-out errors are the L1 of the target either way.
    #[serde(default, skip_serializing_if = "Loss::is_l1")]
    pub loss: Loss,
}

/// The training loss of a batch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Loss {
    /// mean |prediction - target| (the paper's).
    #[default]
    L1,
    /// mean |ln prediction - ln target|: a focal ratio too high by a factor costs what one too
    /// low by that factor does. Focal network only, with an output that cannot be negative
    /// (`[model] focal_output = "log-ratio"` or `"true-fov"`).
    LogL1,
}

impl Loss {
    fn is_l1(&self) -> bool {
        *self == Loss::L1
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointConfig {
    pub keep_last: usize,
}

impl TrainConfig {
    /// Whether a run saved with `saved` is a training of this config: the same in everything
    /// but the planned epochs (extending a run is allowed; nothing else may change).
    pub fn continues(&self, saved: &TrainConfig) -> bool {
        let mut saved = saved.clone();
        saved.optim.epochs = self.optim.epochs;
        saved == *self
    }

    pub fn preset(preset: Preset) -> Result<Self, ConfigError> {
        Self::from_toml(&format!("preset = {:?}", preset.name()), &format!("<preset {}>", preset.name()))
    }

    /// Parses TOML merged over its preset; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let err = |reason: String| ConfigError::new(origin, reason);
        let user: toml::Table = text.parse().map_err(|e: toml::de::Error| err(format!("bad TOML ({})", e.message().trim())))?;
        let mut base: toml::Table = TINY.parse().expect("built-in preset parses");
        match user.get("preset").and_then(|p| p.as_str()).unwrap_or("tiny") {
            "tiny" => {}
            "paper" => crate::factory::config::merge(&mut base, PAPER.parse().expect("built-in preset parses")),
            other => return Err(err(format!("unknown preset '{other}' (tiny or paper)"))),
        }
        crate::factory::config::merge(&mut base, user);
        let cfg: TrainConfig = toml::Value::Table(base).try_into().map_err(|e: toml::de::Error| err(format!("bad config ({})", e.message().trim())))?;
        cfg.validate().map_err(err)?;
        Ok(cfg)
    }

    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::new(path, format!("cannot read config ({})", e.kind())))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    fn validate(&self) -> Result<(), String> {
        self.model.validate().map_err(|e| e.0)?;
        let d = &self.data;
        if d.points == 0 || d.batch_size < 2 || d.loader_threads == 0 {
            return Err("data.points and data.loader_threads must be positive and data.batch_size at least 2 (batch norm)".into());
        }
        if d.accumulate == 0 || d.batch_size < 2 * d.accumulate {
            return Err(format!(
                "data.accumulate = {} needs data.batch_size >= {} (at least 2 samples a micro-batch, for batch norm)",
                d.accumulate,
                2 * d.accumulate.max(1)
            ));
        }
        let o = &self.optim;
        if o.epochs == 0 || !(o.lr > 0.0) || !(0.0..1.0).contains(&o.momentum) || o.weight_decay < 0.0 {
            return Err("optim: epochs and lr must be positive, momentum in [0, 1), weight_decay >= 0".into());
        }
        if !(0.0..1.0).contains(&o.ema_decay) {
            return Err(format!("optim.ema_decay {} must lie in [0, 1) (0 = no averaging)", o.ema_decay));
        }
        if o.schedule == Schedule::Step && o.step_epochs == 0 {
            return Err("optim.step_epochs must be positive for the step schedule".into());
        }
        Ok(())
    }

    /// Learning rate for a step, `t` = epochs done as a fraction (epoch + batch / batches).
    pub fn lr_at(&self, t: f64) -> f64 {
        let o = &self.optim;
        let base = match o.schedule {
            Schedule::Step => o.lr * o.gamma.powi((t / o.step_epochs as f64).floor() as i32),
            Schedule::Cosine => {
                let end = o.lr * o.gamma;
                end + 0.5 * (o.lr - end) * (1.0 + (std::f64::consts::PI * (t / o.epochs as f64).min(1.0)).cos())
            }
            Schedule::Constant => o.lr,
        };
        if t < o.warmup_epochs as f64 {
            base * (0.1 + 0.9 * t / o.warmup_epochs as f64)
        } else {
            base
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_overrides() {
        let tiny = TrainConfig::preset(Preset::Tiny).unwrap();
        assert_eq!(tiny.model.width, 0.25);
        let paper = TrainConfig::preset(Preset::Paper).unwrap();
        assert_eq!((paper.data.batch_size, paper.optim.lr, paper.optim.gamma), (40, 0.24, 0.1));
        let c = TrainConfig::from_toml("preset = \"paper\"\n[data]\npoints = 4096", "x.toml").unwrap();
        assert_eq!((c.data.points, c.data.batch_size), (4096, 40));
        let e = TrainConfig::from_toml("[optim]\nlr_typo = 1", "x.toml").unwrap_err().to_string();
        assert!(e.contains("lr_typo") && e.ends_with("x.toml"), "{e}");
        assert!(TrainConfig::from_toml("preset = \"huge\"", "x.toml").is_err());
        let e = TrainConfig::from_toml("[optim]\nschedule = \"linear\"", "x.toml").unwrap_err().to_string();
        assert!(e.contains("linear") && e.contains("cosine") && e.ends_with("x.toml"), "{e}");
        let e = TrainConfig::from_toml("[model]\npool = \"mean\"", "x.toml").unwrap_err().to_string();
        assert!(e.contains("mean") && e.contains("max-mean") && e.ends_with("x.toml"), "{e}");
    }

    #[test]
    fn schedules() {
        let mut c = TrainConfig::preset(Preset::Paper).unwrap();
        c.optim.warmup_epochs = 0;
        assert_eq!(c.lr_at(0.0), 0.24);
        assert!((c.lr_at(20.0) - 0.024).abs() < 1e-12);
        c.optim.schedule = Schedule::Cosine;
        assert!((c.lr_at(50.0) - 0.024).abs() < 1e-12);
        assert!((c.lr_at(25.0) - 0.132).abs() < 1e-12);
        c.optim.warmup_epochs = 2;
        assert!((c.lr_at(0.0) - c.lr_at(2.0) * 0.1).abs() < 0.01);
    }
}
