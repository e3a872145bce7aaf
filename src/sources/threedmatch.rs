//! 3DMatch / 7-Scenes / SUN3D frame layout: `frame-XXXXXX.depth.png` (16-bit, millimetres,
//! 0 and 65535 = no data), `frame-XXXXXX.color.jpg|png`, `frame-XXXXXX.pose.txt`, and one
//! `camera-intrinsics.txt` (3x3) in the sequence folder or a folder above it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::decode;
use super::{FrameRef, Source, SourceError};
use crate::sources::frame::{Frame, FrameError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ThreeDMatchConfig {
    pub path: PathBuf,
    #[serde(default = "default_name")]
    pub name: String,
    /// Metres per depth unit.
    #[serde(default = "default_scale")]
    pub depth_scale: f64,
    /// Depth at or beyond this (metres) is no data (Kinect v1 range).
    #[serde(default = "default_far")]
    pub far_m: f64,
    #[serde(default)]
    pub near_m: f64,
}

fn default_name() -> String {
    "3dmatch".into()
}
fn default_scale() -> f64 {
    0.001
}
fn default_far() -> f64 {
    10.0
}

pub struct ThreeDMatch {
    cfg: ThreeDMatchConfig,
    intrinsics: decode::IntrinsicsCache,
}

impl ThreeDMatch {
    pub fn new(cfg: ThreeDMatchConfig) -> Self {
        Self { cfg, intrinsics: decode::IntrinsicsCache::default() }
    }

    /// `camera-intrinsics.txt` in the frame's folder or the nearest folder above it
    /// (within the source root).
    fn intrinsics_file(&self, depth: &Path) -> Option<PathBuf> {
        let mut dir = depth.parent();
        while let Some(d) = dir {
            let f = d.join("camera-intrinsics.txt");
            if f.is_file() {
                return Some(f);
            }
            if d == self.cfg.path {
                break;
            }
            dir = d.parent();
        }
        None
    }
}

impl Source for ThreeDMatch {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn looks_for(&self) -> Option<(PathBuf, String)> {
        Some((self.cfg.path.clone(), "files named frame-*.depth.png".into()))
    }

    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        let root = &self.cfg.path;
        let files = super::walk_sorted(root, seen, |n| n.starts_with("frame-") && n.ends_with(".depth.png"))?;
        let mut frames: Vec<FrameRef> = files
            .into_iter()
            .map(|path| {
                let id = super::relative_id(root, &path);
                FrameRef { id: id.strip_suffix(".depth.png").unwrap_or(&id).to_string(), path, offset: 0 }
            })
            .collect();
        frames.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(frames)
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let path = &frame.path;
        let kpath = self.intrinsics_file(path).ok_or_else(|| FrameError::new(path, "no camera-intrinsics.txt beside or above the frame"))?;
        let k = self.intrinsics.matrix_file(&kpath, 3)?;
        let png = decode::depth_png16(&decode::read_file(path)?, path)?;
        let (w, h) = (png.width, png.height);
        let depth = decode::png16_to_metres(&png, self.cfg.depth_scale, &[0, u16::MAX]);
        let mut f = Frame::from_depth(&self.cfg.name, &frame.id, w, h, depth, k, self.cfg.near_m as f32, self.cfg.far_m as f32, path)?;
        let stem = path.to_string_lossy().strip_suffix(".depth.png").unwrap_or_default().to_string();
        let colour = [format!("{stem}.color.jpg"), format!("{stem}.color.png")].into_iter().map(PathBuf::from).find(|p| p.is_file());
        if let Some(c) = colour {
            let (cw, ch) = decode::image_size(&c)?;
            if (cw, ch) != (w, h) {
                return Err(FrameError::new(path, format!("depth is {w}x{h} but its colour image is {cw}x{ch}")));
            }
            if with_rgb {
                f.rgb = Some(super::kenburns::load_rgb(&c, w, h)?);
            }
        }
        Ok(f)
    }
}
