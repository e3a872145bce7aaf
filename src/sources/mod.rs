//! RGB-D sources: one reader per on-disk format, all producing [`Frame`]s.
//!
//! A source lists its frames cheaply (file names only, sorted, so every run sees the same
//! order) and decodes one frame on demand, so a build streams through any number of frames.

pub mod custom;
pub mod decode;
pub mod frame;
pub mod kenburns;
pub mod png16;
pub mod rendered;
pub mod scannet;
pub mod sensor;
pub mod taskonomy;
pub mod threedmatch;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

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
    fn list(&self) -> Result<Vec<FrameRef>, SourceError>;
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

/// A source as written in a build config (`[[sources]]` tables) or on the command line
/// (`--source KIND:PATH`, every other key at its default).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SourceConfig {
    Taskonomy(taskonomy::TaskonomyConfig),
    Kenburns(kenburns::KenBurnsConfig),
    Boxrooms(crate::render::boxrooms::BoxRoomsConfig),
    /// A scene file rendered in memory.
    Scene(rendered::SceneSourceConfig),
    /// ScanNet: a SensReader export folder, a .sens file, or a folder of either.
    Scannet(scannet::ScanNetConfig),
    /// 3DMatch / 7-Scenes / SUN3D `frame-XXXXXX.*` layout.
    #[serde(rename = "3dmatch")]
    ThreeDMatch(threedmatch::ThreeDMatchConfig),
    /// A layout described in the config (globs, scale, intrinsics).
    Custom(custom::CustomConfig),
}

impl SourceConfig {
    /// Parses `KIND:PATH` (for `boxrooms`, PATH is the frame count; for `scene`, a scene
    /// file with an optional `#COUNT`, e.g. `scene:scenes/indoor-room.toml#500`).
    pub fn parse_cli(spec: &str) -> Result<Self, SourceError> {
        let (kind, path) = spec.split_once(':').ok_or_else(|| SourceError::Config(format!("--source wants KIND:PATH, got '{spec}'")))?;
        let mut table = toml::Table::new();
        table.insert("kind".into(), kind.into());
        if kind == "boxrooms" {
            let count: i64 = path.parse().map_err(|_| SourceError::Config(format!("--source boxrooms:N wants a frame count, got '{path}'")))?;
            table.insert("count".into(), count.into());
        } else if kind == "scene" {
            let (file, count) = path.split_once('#').unwrap_or((path, "100"));
            let count: i64 = count.parse().map_err(|_| SourceError::Config(format!("--source scene:FILE#N wants a frame count, got '{count}'")))?;
            table.insert("path".into(), file.into());
            table.insert("count".into(), count.into());
        } else {
            table.insert("path".into(), path.into());
        }
        toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| SourceError::Config(format!("--source {spec}: {}", e.message())))
    }

    /// Opens the reader this config describes.
    pub fn open(&self) -> Box<dyn Source> {
        match self {
            SourceConfig::Taskonomy(c) => Box::new(taskonomy::Taskonomy::new(c.clone())),
            SourceConfig::Kenburns(c) => Box::new(kenburns::KenBurns::new(c.clone())),
            SourceConfig::Boxrooms(c) => Box::new(crate::render::boxrooms::BoxRooms::new(c.clone())),
            SourceConfig::Scene(c) => Box::new(rendered::SceneSource::new(c.clone())),
            SourceConfig::Scannet(c) => Box::new(scannet::ScanNet::new(c.clone())),
            SourceConfig::ThreeDMatch(c) => Box::new(threedmatch::ThreeDMatch::new(c.clone())),
            SourceConfig::Custom(c) => Box::new(custom::Custom::new(c.clone())),
        }
    }
}

/// Files seen by listings so far in this process (for progress displays while listing).
pub static FILES_SEEN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Files under `root` (recursively, following links: datasets laid out by git-annex, DataLad
/// or DVC are links; a link back up the tree is skipped) whose name satisfies `keep`, sorted
/// by path. Only names are read, never contents.
pub(crate) fn walk_sorted(root: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>, SourceError> {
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
        FILES_SEEN.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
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
