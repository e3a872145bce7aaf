//! pcm-factory: training data for, and training of, the point cloud module (PCM) of
//! single-image 3D scene shape recovery (Yin et al., CVPR 2021).
//!
//! The data flow, one folder per stage:
//! - [`sources`]: list and decode RGB-D data into [`sources::frame::Frame`]s (one reader per
//!   format); [`render`] makes synthetic frames by ray casting scene files;
//! - [`sample`]: the sample contract: perturb, normalise, unproject and voxelise a frame into
//!   training samples (with [`geometry`]: the camera and the voxeliser);
//! - [`store`]: the sharded zarr v3 store, its summary ([`store::inspect`]) and the training
//!   batches read back from it ([`store::loader`]);
//! - [`factory`]: the build config with the source kinds it names, the frame selection and
//!   the parallel, resumable pipeline from sources to a store;
//! - with the `train` feature (libtorch): [`model`], the PVCNN, and [`train`], its trainer;
//! - [`infer`]: what a user's map goes through: the networks and the plane solver
//!   ([`infer::planes`]) recovering its focal and shift, the corrected cloud;
//! - [`workflows`]: whole runs on top: evaluation, augmentation-range studies, the demo and
//!   frame statistics;
//! - [`util`]: seeds, SIMD dispatch, plots, atomic writes and the project's tool paths.
//!
//! Each stage imports only the stages below it (`docs/architecture.md`). The `pcmf` binary (`src/main.rs`, `src/cli/`) is a thin layer over these.

pub mod factory;
pub mod geometry;
pub mod infer;
#[cfg(feature = "train")]
pub mod model;
pub mod render;
pub mod sample;
pub mod sources;
pub mod store;
#[cfg(feature = "train")]
pub mod train;
pub mod util;
pub mod workflows;
