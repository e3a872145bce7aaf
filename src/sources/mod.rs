//! RGB-D sources: one reader per on-disk format, all producing [`Frame`]s.
//!
//! A source lists its frames cheaply (file names only, sorted, so every run sees the same
//! order) and decodes one frame on demand, so a build streams through any number of frames.

pub mod custom;
pub mod decode;
pub mod frame;
pub mod kenburns;
mod plane;
mod png16;
pub mod scannet;
pub mod sensor;
pub mod taskonomy;
pub mod threedmatch;

use std::path::{Path, PathBuf};

use crate::sources::frame::{Frame, FrameError};

/// One frame of a source, as listed (nothing decoded yet).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameRef {
    /// Stable id within the source (relative path stem), used for seeds and reports.
    pub id: String,
    /// The frame's main file (its depth map, or the container holding it); empty for
    /// generated sources.
    pub path: PathBuf,
    /// Byte offset of the frame inside a container file (ScanNet .sens); 0 otherwise.
    pub offset: u64,
}

/// What a source can do. Readers are `Sync`: the build calls `read` from many threads.
pub trait Source: Send + Sync {
    /// The source's name in reports and in the store (its kind unless configured).
    fn name(&self) -> &str;
    /// All frames, sorted by id.
    fn list(&self) -> Result<Vec<FrameRef>, SourceError> {
        self.list_counting(&std::sync::atomic::AtomicU64::new(0))
    }
    /// [`Source::list`], adding every file the listing walks past to `seen` as it goes (a
    /// progress display reads it from another thread while a big folder is walked).
    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError>;
    /// Decodes one frame; `with_rgb` also loads its colour image when it has one.
    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError>;
    /// For sources that read files: the folder and the file names a listing looks for (what
    /// the error says when it finds none). Generated sources return None.
    fn looks_for(&self) -> Option<(PathBuf, String)> {
        None
    }
}

/// A source that cannot be listed at all (as opposed to one bad frame).
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("source folder does not exist: {}", .0.display())]
    Missing(PathBuf),
    #[error("cannot list ({reason}): {}", path.display())]
    Io { path: PathBuf, reason: String },
    #[error("{0}")]
    Config(String),
    #[error("source '{source_name}' lists no frames: no {names} under {} (links followed)", path.display())]
    Empty { source_name: String, path: PathBuf, names: String },
}

/// Files under `root` (recursively, following links: datasets laid out by git-annex, DataLad
/// or DVC are links; a link back up the tree is skipped) whose name satisfies `keep`, sorted
/// by path. Only names are read, never contents; every entry walked past is counted in `seen`.
pub(crate) fn walk_sorted(root: &Path, seen: &std::sync::atomic::AtomicU64, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>, SourceError> {
    if !root.is_dir() {
        return Err(SourceError::Missing(root.to_path_buf()));
    }
    let mut out = Vec::new();
    for entry in walkdir::WalkDir::new(root).follow_links(true).sort_by_file_name() {
        let entry = match entry {
            Ok(e) => e,
            Err(e) if e.loop_ancestor().is_some() => continue,
            Err(e) => return Err(SourceError::Io { path: e.path().unwrap_or(root).to_path_buf(), reason: crate::sources::frame::one_line(&e.to_string()) }),
        };
        seen.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if entry.file_type().is_file() && entry.file_name().to_str().is_some_and(&keep) {
            out.push(entry.into_path());
        }
    }
    Ok(out)
}

/// `path` relative to `root` with '/' separators, for ids.
pub(crate) fn relative_id(root: &Path, path: &Path) -> String {
    let rel = path.strip_prefix(root).unwrap_or(path);
    rel.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/")
}
