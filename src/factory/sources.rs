//! The source kinds a build config names: every reader of `sources` and the generated
//! sources of `render`, with their settings. Above both, so neither imports the other's
//! kinds.

use serde::{Deserialize, Serialize};

use crate::sources::{Source, SourceError};

/// A source as written in a build config (`[[sources]]` tables) or on the command line
/// (`--source KIND:PATH`, every other key at its default).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SourceConfig {
    Taskonomy(crate::sources::taskonomy::TaskonomyConfig),
    Kenburns(crate::sources::kenburns::KenBurnsConfig),
    Boxrooms(crate::render::boxrooms::BoxRoomsConfig),
    /// A scene file rendered in memory.
    Scene(crate::render::source::SceneSourceConfig),
    /// ScanNet: a SensReader export folder, a .sens file, or a folder of either.
    Scannet(crate::sources::scannet::ScanNetConfig),
    /// 3DMatch / 7-Scenes / SUN3D `frame-XXXXXX.*` layout.
    #[serde(rename = "3dmatch")]
    ThreeDMatch(crate::sources::threedmatch::ThreeDMatchConfig),
    /// A layout described in the config (globs, scale, intrinsics).
    Custom(crate::sources::custom::CustomConfig),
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

    /// Whether the source renders its frames (scene files, box rooms) rather than reading
    /// recorded ones.
    pub fn is_rendered(&self) -> bool {
        matches!(self, SourceConfig::Scene(_) | SourceConfig::Boxrooms(_))
    }

    /// Opens the reader this config describes.
    pub fn open(&self) -> Box<dyn Source> {
        match self {
            SourceConfig::Taskonomy(c) => Box::new(crate::sources::taskonomy::Taskonomy::new(c.clone())),
            SourceConfig::Kenburns(c) => Box::new(crate::sources::kenburns::KenBurns::new(c.clone())),
            SourceConfig::Boxrooms(c) => Box::new(crate::render::boxrooms::BoxRooms::new(c.clone())),
            SourceConfig::Scene(c) => Box::new(crate::render::source::SceneSource::new(c.clone())),
            SourceConfig::Scannet(c) => Box::new(crate::sources::scannet::ScanNet::new(c.clone())),
            SourceConfig::ThreeDMatch(c) => Box::new(crate::sources::threedmatch::ThreeDMatch::new(c.clone())),
            SourceConfig::Custom(c) => Box::new(crate::sources::custom::Custom::new(c.clone())),
        }
    }
}
