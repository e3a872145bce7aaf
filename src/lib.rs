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

/// A script of the project's `tools/` folder: under `$PCMF_TOOLS`, else `tools/` of the
/// current folder, else `tools/` two levels above the running binary (`target/release/pcmf`
/// in a checkout). Looked up at run time, so an installed binary finds a checkout's tools.
pub fn tool_script(name: &str) -> Result<std::path::PathBuf, String> {
    let mut places: Vec<std::path::PathBuf> = Vec::new();
    if let Some(d) = std::env::var_os("PCMF_TOOLS") {
        places.push(d.into());
    }
    places.push("tools".into());
    if let Some(root) = std::env::current_exe().ok().and_then(|e| e.parent()?.parent()?.parent().map(|p| p.to_path_buf())) {
        places.push(root.join("tools"));
    }
    places
        .iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| format!("cannot find tools/{name}: run from the project's folder or set PCMF_TOOLS to its tools/ folder"))
}

/// The Python of the project's venv (`tools/setup-python.sh`: zarr-python and torch):
/// `$PCMF_PY_VENV/bin/python`, by default under `$HOME/.cache/pcm-factory/py-venv`.
pub fn venv_python() -> std::path::PathBuf {
    let venv = match std::env::var_os("PCMF_PY_VENV") {
        Some(v) => std::path::PathBuf::from(v),
        None => std::path::PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/pcm-factory/py-venv"),
    };
    venv.join("bin/python")
}
