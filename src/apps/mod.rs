//! What users run on the trained networks: reading their depth maps ([`depth_map`]),
//! recovering focal and shift ([`infer`], with the plane solver [`planes`]), the paper's
//! evaluations ([`eval`]), augmentation-range studies ([`study`]), the demo ([`demo`]), and the statistics of
//! frames that decide what the networks learn ([`stats`]).

#[cfg(feature = "train")]
pub mod demo;
pub mod depth_map;
#[cfg(feature = "train")]
pub mod eval;
#[cfg(feature = "train")]
pub mod infer;
#[cfg(feature = "train")]
pub mod passes;
pub mod planes;
pub mod stats;

/// What can stop inference, evaluation, a study or the demo; every message names the file or
/// setting at fault.
#[cfg(feature = "train")]
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Train(#[from] crate::train::TrainError),
    #[error(transparent)]
    Build(#[from] crate::factory::BuildError),
    #[error(transparent)]
    Source(#[from] crate::sources::SourceError),
    /// A file that cannot be used: a frame, the store, a scene.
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
    #[error("{0}")]
    Toml(#[from] toml::ser::Error),
    /// A network pass that gave no answer.
    #[error(transparent)]
    Pass(#[from] infer::PassError),
    /// Networks that do not belong together or do not fit the maps (task, map kind,
    /// normalisation); the message names the checkpoints.
    #[error("{0}")]
    Networks(String),
    /// Options (or a study's settings) that cannot be used together; the message names them.
    #[error("{0}")]
    Usage(String),
    /// The inputs named hold no depth map.
    #[error("no input maps found")]
    NoMaps,
    /// Every frame of an evaluation was skipped.
    #[error("no frame could be evaluated ({skipped} skipped)")]
    NothingEvaluated { skipped: usize },
    /// The recovery of one input map failed: the reason and the map.
    #[error("{source}: {}", path.display())]
    Map { path: std::path::PathBuf, source: Box<AppError> },
    /// One job of a study failed: its label and why.
    #[error("{label}: {source}")]
    Job { label: String, source: Box<AppError> },
}

#[cfg(feature = "train")]
pub type Result<T, E = AppError> = std::result::Result<T, E>;
#[cfg(feature = "train")]
pub mod study;
