//! pcm-factory: training data for, and training of, the point cloud module (PCM) of
//! single-image 3D scene shape recovery (Yin et al., CVPR 2021).
//!
//! Data flow, one module per stage: [`sources`] list and decode RGB-D data into
//! [`frame::Frame`]s; [`sample`] perturbs, unprojects and voxelises ([`voxel`]) them into
//! training samples; [`store`] writes those to a sharded zarr v3 store; [`build`] runs the
//! whole pipeline in parallel, resumably; [`inspect`] summarises a store. [`loader`] reads a
//! store back as training batches; with the `train` feature (libtorch), [`pvcnn`] is the
//! network and [`train`] fits it.

pub mod build;
pub mod camera;
pub mod config;
pub mod depth_map;
#[cfg(feature = "train")]
pub mod eval;
pub mod frame;
#[cfg(feature = "train")]
pub mod infer;
pub mod inspect;
pub mod loader;
#[cfg(feature = "train")]
pub mod pvcnn;
pub mod planes;
pub mod plot;
pub mod render;
pub mod sample;
pub mod seed;
pub mod select;
pub mod simd;
pub mod sources;
pub mod store;
#[cfg(feature = "train")]
pub mod study;
#[cfg(feature = "train")]
pub mod train;
pub mod voxel;

/// The Python of the project's venv (`tools/setup-python.sh`: zarr-python and torch):
/// `$PCMF_PY_VENV/bin/python`, by default under `$HOME/.cache/pcm-factory/py-venv`.
pub fn venv_python() -> std::path::PathBuf {
    let venv = match std::env::var_os("PCMF_PY_VENV") {
        Some(v) => std::path::PathBuf::from(v),
        None => std::path::PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/pcm-factory/py-venv"),
    };
    venv.join("bin/python")
}
