//! The PCM regressor: a PVCNN backbone built from a block list, a global pool and an MLP head
//! to one scalar (the shift D, or the focal ratio a).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Kind, Tensor};

use super::layers::{PvConv, SharedMlp};
use super::voxel_ops::VoxelIndex;
use crate::sample::Task;

/// A model config that cannot be built: the reason names the key.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ModelError(pub String);

/// Global pooling of the backbone's last features before the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pool {
    Max,
    /// Max and mean, concatenated.
    MaxMean,
}

/// The network's shape; saved with every checkpoint, checked when one is loaded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// (out_channels, num_blocks, voxel_resolution) per stage; resolution 0 = point-only
    /// shared MLP, as the reference's `None`.
    pub blocks: Vec<[i64; 3]>,
    /// Multiplies every block's channels (the reference's width_multiplier).
    pub width: f64,
    /// Multiplies every block's voxel resolution (the reference's voxel_resolution_multiplier).
    pub resolution_multiplier: f64,
    pub squeeze_excitation: bool,
    /// Global pooling of the last features.
    pub pool: Pool,
    /// Hidden sizes of the MLP head (Linear -> BatchNorm1d -> ReLU each), then Linear to 1.
    pub head: Vec<i64>,
}

/// Input channels of each task's network (`docs/network.md`): shift xyz; focal xyz, x/z, y/z.
pub fn in_channels(task: Task) -> i64 {
    match task {
        Task::Shift => 3,
        Task::Focal => 5,
    }
}

/// Smallest depth the focal network divides by (normalised-depth units).
pub const MIN_Z: f64 = 1e-3;

/// The features a task's network sees: xyz [B, 3, N] -> [B, C, N].
pub fn input_features(task: Task, xyz: &Tensor) -> Tensor {
    match task {
        Task::Shift => xyz.shallow_clone(),
        Task::Focal => {
            // Voxel centres can sit at z = 0 (a point within half a voxel of the camera,
            // e.g. after a large shift): keep the ratios finite.
            let z = xyz.narrow(1, 2, 1).clamp_min(MIN_Z);
            Tensor::cat(&[xyz.shallow_clone(), xyz.narrow(1, 0, 2) / z], 1)
        }
    }
}

enum Layer {
    // Boxed: the layers are a few hundred bytes each and built once.
    Pv(Box<PvConv>),
    Mlp(Box<SharedMlp>),
}

struct HeadLayer {
    fc: nn::Linear,
    bn: nn::BatchNorm,
}

/// PVCNN regressor: xyz `[B, 3, N]` -> prediction `[B]`.
pub struct Pvcnn {
    pub task: Task,
    pub config: ModelConfig,
    layers: Vec<Layer>,
    head: Vec<HeadLayer>,
    out: nn::Linear,
    max_mean: bool,
}

impl Pvcnn {
    pub fn new(vs: &nn::Path, task: Task, config: &ModelConfig) -> Result<Self, ModelError> {
        config.validate()?;
        let mut layers = Vec::new();
        let mut c = in_channels(task);
        let root = vs / "layers";
        for (&[out, n, _], res) in config.blocks.iter().zip(config.voxel_grids()) {
            let out = ((out as f64 * config.width) as i64).max(1);
            for _ in 0..n {
                let p = &root / layers.len();
                layers.push(if res > 0 {
                    Layer::Pv(Box::new(PvConv::new(&p, c, out, res, config.squeeze_excitation)))
                } else {
                    Layer::Mlp(Box::new(SharedMlp::new(&p, c, out)))
                });
                c = out;
            }
        }
        let max_mean = config.pool == Pool::MaxMean;
        let mut width = if max_mean { 2 * c } else { c };
        let mut head = Vec::new();
        for (j, &h) in config.head.iter().enumerate() {
            let p = vs / "head" / j;
            let bn = nn::BatchNormConfig { ws_init: nn::Init::Const(1.0), ..Default::default() };
            head.push(HeadLayer { fc: nn::linear(&p / "fc", width, h, Default::default()), bn: nn::batch_norm1d(&p / "bn", h, bn) });
            width = h;
        }
        let out = nn::linear(vs / "out", width, 1, Default::default());
        Ok(Self { task, config: config.clone(), layers, head, out, max_mean })
    }

    pub fn forward_t(&self, xyz: &Tensor, train: bool) -> Tensor {
        let mut x = input_features(self.task, xyz); // [B, C_in, N]
        let mut grids: BTreeMap<i64, VoxelIndex> = BTreeMap::new();
        for layer in &self.layers {
            x = match layer {
                Layer::Pv(pv) => {
                    let idx = grids.entry(pv.resolution).or_insert_with(|| VoxelIndex::new(xyz, pv.resolution));
                    pv.forward_t(&x, idx, train) // [B, C_out, N]
                }
                Layer::Mlp(m) => m.forward_t(&x, train),
            };
        }
        let mut h = x.amax(2, false); // [B, C]
        if self.max_mean {
            h = Tensor::cat(&[h, x.mean_dim(2, false, Kind::Float)], 1); // [B, 2C]
        }
        for l in &self.head {
            h = h.apply(&l.fc).apply_t(&l.bn, train).relu();
        }
        h.apply(&self.out).squeeze_dim(1) // [B]
    }
}

impl ModelConfig {
    /// Each stage's voxel grid (voxels a side) once the multiplier is applied, at least 2;
    /// 0 for a point-only stage.
    pub fn voxel_grids(&self) -> impl Iterator<Item = i64> + '_ {
        self.blocks.iter().map(|b| match (b[2] as f64 * self.resolution_multiplier) as i64 {
            r if r > 0 => r.max(2),
            _ => 0,
        })
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        self.check().map_err(ModelError)
    }

    fn check(&self) -> Result<(), String> {
        if self.blocks.is_empty() {
            return Err("model.blocks is empty".into());
        }
        for b in &self.blocks {
            if b[0] <= 0 || b[1] <= 0 || b[2] < 0 {
                return Err(format!("model.blocks entry {b:?}: channels and count must be positive, resolution >= 0"));
            }
        }
        if !(self.width > 0.0 && self.resolution_multiplier > 0.0) {
            return Err("model.width and model.resolution_multiplier must be positive".into());
        }
        if self.head.iter().any(|&h| h <= 0) {
            return Err("model.head sizes must be positive".into());
        }
        Ok(())
    }
}

/// Trainable parameters in a var store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}
