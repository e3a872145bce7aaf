//! Whole runs over the library: the paper's evaluations through the user's path ([`eval`]),
//! augmentation-range studies ([`study`]), the demo ([`demo`]), and the statistics of frames
//! that decide what the networks learn ([`stats`]).

#[cfg(feature = "train")]
pub mod demo;
#[cfg(feature = "train")]
pub mod eval;
pub mod stats;

/// What can stop an evaluation, a study or the demo; every message names the file or
/// setting at fault.
#[cfg(feature = "train")]
#[derive(Debug, thiserror::Error)]
pub enum WorkflowError {
    /// Inference: the networks, the plane solver, a map.
    #[error(transparent)]
    Infer(#[from] crate::infer::InferError),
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
    /// Options (or a study's settings) that cannot be used together; the message names them.
    #[error("{0}")]
    Usage(String),
    /// Every frame of an evaluation was skipped.
    #[error("no frame could be evaluated ({skipped} skipped)")]
    NothingEvaluated { skipped: usize },
    /// One job of a study failed: its label and why.
    #[error("{label}: {source}")]
    Job { label: String, source: Box<WorkflowError> },
}

#[cfg(feature = "train")]
pub type Result<T, E = WorkflowError> = std::result::Result<T, E>;
#[cfg(feature = "train")]
pub mod study;
