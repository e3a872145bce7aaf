//! Using the trained PCM: read a depth (or inverse-depth) map, recover its focal length and
//! depth shift with the two networks (focal and shift passes until the focal settles, or the
//! reference's single focal, shift, focal), the plane solver ([`planes`]) or both, and
//! write the corrected point cloud.
//!
//! The clouds the networks see are made by the functions the factory makes training samples
//! with ([`crate::sample::network_map`], [`crate::sample::network_cloud`]; contract v2,
//! `docs/contract.md`), with the normalisation, voxel sizes and voxel cap recorded in the
//! checkpoints, so inference sees what training saw.
//!
//! - [`depth_map`]: reading a user's map (PNG, EXR, NPY);
//! - [`planes`]: the plane solver (focal and shift from the geometry alone);
//! - [`models`]: which networks a run folder's PCM is made of (`models.json`);
//! - `pcm`: the networks ([`Pcm`]), `recover`: who decides ([`Pcm::recover`]), `output`:
//!   the corrected cloud, PLY and JSON (`pcmf infer`);
//! - [`preview`]: pictures of a cloud before and after recovery;
//! - [`passes`]: many recoveries at once with their network passes batched (`pcmf eval`).

pub mod depth_map;
pub mod models;
pub mod planes;
pub mod preview;

#[cfg(feature = "train")]
mod output;
#[cfg(feature = "train")]
pub mod passes;
#[cfg(feature = "train")]
mod pcm;
#[cfg(feature = "train")]
mod recover;

pub use crate::sample::MapKind;
pub use depth_map::read_map;
pub use models::{ModelSet, MODELS_FILE};
#[cfg(feature = "train")]
pub use output::{cloud_of, corrected_points, expand_inputs, infer_paths, output_paths, points_at, preview_cloud, write_ply, InferOptions, InferOutput};
#[cfg(feature = "train")]
pub(crate) use pcm::summarise;
#[cfg(feature = "train")]
pub use pcm::{PassError, Pcm, DEFAULT_TRUST_FOCAL, NEAREST_KEPT};
#[cfg(feature = "train")]
pub use recover::{Decision, FocalMethod, Order, PassFn, RecoverOptions, Recovery, Step};

/// What can stop inference; every message names the file or setting at fault.
#[cfg(feature = "train")]
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// A checkpoint or training store that cannot be used.
    #[error(transparent)]
    Train(#[from] crate::train::TrainError),
    #[error(transparent)]
    Source(#[from] crate::sources::SourceError),
    /// A file that cannot be used: a map, a colour image, a list of inputs.
    #[error(transparent)]
    Path(#[from] crate::util::PathError),
    #[error(transparent)]
    Write(#[from] crate::util::atomic::WriteError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A network pass that gave no answer.
    #[error(transparent)]
    Pass(#[from] PassError),
    /// Networks that do not belong together or do not fit the maps (task, map kind,
    /// normalisation); the message names the checkpoints.
    #[error("{0}")]
    Networks(String),
    /// An option value that names no choice; the message lists the choices.
    #[error("{0}")]
    Usage(String),
    /// The inputs named hold no depth map.
    #[error("no input maps found")]
    NoMaps,
    /// The recovery of one input map failed: the reason and the map.
    #[error("{source}: {}", path.display())]
    Map { path: std::path::PathBuf, source: Box<InferError> },
}

#[cfg(feature = "train")]
pub type Result<T, E = InferError> = std::result::Result<T, E>;
