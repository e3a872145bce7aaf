//! PVCNN (Liu et al., NeurIPS 2019) with plain libtorch ops, as the PCM's two regressors.
//!
//! [`voxel_ops`] moves features between points and voxel grids (`fused`: the same for
//! inference on the CPU, in one pass), [`layers`] holds PVConv and
//! its parts, [`pvcnn`] assembles the regressor from a block list. Shapes are in comments:
//! B batch, C channels, N points, r voxel resolution.

pub mod fused;
pub mod layers;
pub mod pvcnn;
pub mod voxel_ops;

pub use pvcnn::{focal_ratio, focal_ratio_of, in_channels, input_features, parameter_count, FocalOutput, ModelConfig, ModelError, Pool, Pvcnn};
