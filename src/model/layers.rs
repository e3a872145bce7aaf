//! The building blocks of PVCNN: a point-wise shared MLP, the voxel branch, squeeze-
//! excitation, and PVConv (voxel branch + point branch, fused by addition).
//!
//! Variable names follow the PyTorch module in `tools/pvcnn.py`, so a checkpoint's
//! state dict loads there as is.

use tch::nn;
use tch::Tensor;

use super::voxel_ops::{avg_voxelize, trilinear_devoxelize, VoxelIndex};

/// PyTorch initialises batch-norm weights to 1 (tch's default is Uniform(0, 1)).
fn batch_norm_config(eps: f64) -> nn::BatchNormConfig {
    nn::BatchNormConfig { eps, ws_init: nn::Init::Const(1.0), ..Default::default() }
}

/// LeakyReLU with slope 0.1. tch's leaky_relu has a fixed 0.01, and x.maximum(0.1 x) costs
/// 1.7x a whole training step (its backward is eq + where + masked_fill); PReLU with a
/// constant weight is the same function with one fused kernel each way.
fn leaky_relu_01(x: &Tensor) -> Tensor {
    x.prelu(&Tensor::from_slice(&[0.1f32]).to_device(x.device()))
}

/// Conv1d(k = 1) -> BatchNorm1d -> ReLU: [B, C_in, N] -> [B, C_out, N].
#[derive(Debug)]
pub struct SharedMlp {
    conv: nn::Conv1D,
    bn: nn::BatchNorm,
}

impl SharedMlp {
    pub fn new(vs: &nn::Path, c_in: i64, c_out: i64) -> Self {
        Self { conv: nn::conv1d(vs / "conv", c_in, c_out, 1, Default::default()), bn: nn::batch_norm1d(vs / "bn", c_out, batch_norm_config(1e-5)) }
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv).apply_t(&self.bn, train).relu()
    }
}

/// Squeeze-excitation over a voxel grid: [B, C, r, r, r] -> same, channels reweighted.
#[derive(Debug)]
pub struct SqueezeExcitation {
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl SqueezeExcitation {
    pub fn new(vs: &nn::Path, c: i64, reduction: i64) -> Self {
        let hidden = (c / reduction).max(1);
        let cfg = nn::LinearConfig { bias: false, ..Default::default() };
        Self { fc1: nn::linear(vs / "fc1", c, hidden, cfg), fc2: nn::linear(vs / "fc2", hidden, c, cfg) }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let (b, c) = (x.size()[0], x.size()[1]);
        let w = x.mean_dim([2i64, 3, 4].as_slice(), false, x.kind()).apply(&self.fc1).relu().apply(&self.fc2).sigmoid(); // [B, C]
        x * w.view([b, c, 1, 1, 1])
    }
}

/// The voxel branch: (Conv3d 3x3x3 -> BatchNorm3d(eps 1e-4) -> LeakyReLU(0.1)) twice, then
/// optional squeeze-excitation. [B, C_in, r, r, r] -> [B, C_out, r, r, r].
#[derive(Debug)]
pub struct VoxelConv {
    conv1: nn::Conv3D,
    bn1: nn::BatchNorm,
    conv2: nn::Conv3D,
    bn2: nn::BatchNorm,
    se: Option<SqueezeExcitation>,
}

impl VoxelConv {
    pub fn new(vs: &nn::Path, c_in: i64, c_out: i64, with_se: bool) -> Self {
        let cfg = nn::ConvConfig { padding: 1, ..Default::default() };
        Self {
            conv1: nn::conv3d(vs / "conv1", c_in, c_out, 3, cfg),
            bn1: nn::batch_norm3d(vs / "bn1", c_out, batch_norm_config(1e-4)),
            conv2: nn::conv3d(vs / "conv2", c_out, c_out, 3, cfg),
            bn2: nn::batch_norm3d(vs / "bn2", c_out, batch_norm_config(1e-4)),
            se: with_se.then(|| SqueezeExcitation::new(&(vs / "se"), c_out, 8)),
        }
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let x = leaky_relu_01(&x.apply(&self.conv1).apply_t(&self.bn1, train));
        let x = leaky_relu_01(&x.apply(&self.conv2).apply_t(&self.bn2, train));
        match &self.se {
            Some(se) => se.forward(&x),
            None => x,
        }
    }
}

/// PVConv: features [B, C_in, N] (+ the points' voxel index at this resolution) ->
/// [B, C_out, N] = devoxelised voxel branch + point branch.
#[derive(Debug)]
pub struct PvConv {
    pub resolution: i64,
    voxel: VoxelConv,
    point: SharedMlp,
}

impl PvConv {
    pub fn new(vs: &nn::Path, c_in: i64, c_out: i64, resolution: i64, with_se: bool) -> Self {
        Self { resolution, voxel: VoxelConv::new(&(vs / "voxel"), c_in, c_out, with_se), point: SharedMlp::new(&(vs / "point"), c_in, c_out) }
    }

    pub fn forward_t(&self, features: &Tensor, idx: &VoxelIndex, train: bool) -> Tensor {
        debug_assert_eq!(idx.resolution, self.resolution);
        let voxels = self.voxel.forward_t(&avg_voxelize(features, idx), train);
        trilinear_devoxelize(&voxels, idx) + self.point.forward_t(features, train)
    }
}
