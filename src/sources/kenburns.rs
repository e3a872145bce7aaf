//! 3D Ken Burns layout (also this project's renders): `<NNNNN>-<view>-image.png`,
//! `<NNNNN>-<view>-depth.exr` (channel `Y`, planar z) and `<NNNNN>-meta.json` with `fltFov`
//! (renders of this project have no view: `<NNNNN>-image.png`, `<NNNNN>-depth.exr`)
//! (horizontal = vertical FOV). Depth sits beside the images or in a sibling
//! `<folder>-depth/`. Renders of this project add `fx, fy, cx, cy`, `depth_unit_m` and
//! `depth_far` to the meta; those win over the config's defaults for the real dataset.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::decode;
use super::{FrameRef, Source, SourceError};
use crate::geometry::camera::Intrinsics;
use crate::sources::frame::{Frame, FrameError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct KenBurnsConfig {
    pub path: PathBuf,
    #[serde(default = "default_name")]
    pub name: String,
    /// Metres per depth unit when the meta does not say (the dataset's unit is
    /// undocumented; 0.01, centimetres, is the likely one).
    #[serde(default = "default_scale")]
    pub depth_scale: f64,
    /// Raw depth at or beyond this is no data (sky is written as about 65000; the LeReS
    /// loader uses 47000) when the meta does not give `depth_far`.
    #[serde(default = "default_far")]
    pub far_raw: f64,
}

fn default_name() -> String {
    "kenburns".into()
}
fn default_scale() -> f64 {
    0.01
}
fn default_far() -> f64 {
    47000.0
}

pub struct KenBurns {
    cfg: KenBurnsConfig,
}

impl KenBurns {
    pub fn new(cfg: KenBurnsConfig) -> Self {
        Self { cfg }
    }
}

/// Splits `00001-tl-depth.exr` into ("00001", "tl-"), and this project's `00001-depth.exr`
/// into ("00001", ""): the view (a letters-only part) is optional.
fn parse_depth_name(name: &str) -> Option<(&str, String)> {
    let stem = name.strip_suffix("-depth.exr")?;
    match stem.rsplit_once('-') {
        Some((sample, view)) if !view.is_empty() && view.chars().all(|c| c.is_ascii_alphabetic()) => Some((sample, format!("{view}-"))),
        _ if !stem.is_empty() => Some((stem, String::new())),
        _ => None,
    }
}

/// The folder holding the images and meta of a depth file.
fn image_dir(depth_path: &Path, sample: &str) -> PathBuf {
    let dir = depth_path.parent().unwrap_or(Path::new(""));
    if dir.join(format!("{sample}-meta.json")).is_file() {
        return dir.to_path_buf();
    }
    match dir.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix("-depth")) {
        Some(base) => dir.with_file_name(base),
        None => dir.to_path_buf(),
    }
}

pub(crate) fn load_rgb(path: &Path, w: usize, h: usize) -> Result<Vec<[u8; 3]>, FrameError> {
    let rgb = decode::rgb8(path)?;
    if (rgb.width, rgb.height) != (w, h) {
        return Err(FrameError::new(path, format!("image is {}x{}, depth is {w}x{h}", rgb.width, rgb.height)));
    }
    Ok(rgb.data)
}

impl Source for KenBurns {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn looks_for(&self) -> Option<(PathBuf, String)> {
        Some((self.cfg.path.clone(), "files named *-depth.exr".into()))
    }

    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        let root = &self.cfg.path;
        let files = super::walk_sorted(root, seen, |n| parse_depth_name(n).is_some())?;
        let mut frames: Vec<FrameRef> = files
            .into_iter()
            .map(|path| {
                let id = super::relative_id(root, &path);
                let id = id.strip_suffix("-depth.exr").unwrap_or(&id).to_string();
                FrameRef { id, path, offset: 0 }
            })
            .collect();
        frames.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(frames)
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let path = &frame.path;
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let (sample, view) = parse_depth_name(name).ok_or_else(|| FrameError::new(path, "not a Ken Burns depth file name"))?;
        let dir = image_dir(path, sample);
        let meta_path = dir.join(format!("{sample}-meta.json"));
        let meta = decode::json(&decode::read_file(&meta_path)?, &meta_path)?;
        let exr = decode::depth_exr(&decode::read_file(path)?, path)?;
        let (w, h) = (exr.width, exr.height);
        let k = match (meta.get("fx"), meta.get("fy"), meta.get("cx"), meta.get("cy")) {
            (Some(_), Some(_), Some(_), Some(_)) => Intrinsics {
                fx: decode::json_number(&meta, "fx", &meta_path)?,
                fy: decode::json_number(&meta, "fy", &meta_path)?,
                cx: decode::json_number(&meta, "cx", &meta_path)?,
                cy: decode::json_number(&meta, "cy", &meta_path)?,
            },
            _ => {
                let fov = decode::json_number(&meta, "fltFov", &meta_path)?;
                if fov >= 180.0 {
                    return Err(FrameError::new(&meta_path, format!("fltFov {fov} is not below 180")));
                }
                Intrinsics::from_fov(fov, w, w, h)
            }
        };
        let unit = meta.get("depth_unit_m").and_then(|x| x.as_f64()).unwrap_or(self.cfg.depth_scale);
        let far_raw = meta.get("depth_far").and_then(|x| x.as_f64()).unwrap_or(self.cfg.far_raw);
        let image_path = dir.join(format!("{sample}-{view}image.png"));
        if image_path.is_file() {
            let (iw, ih) = decode::image_size(&image_path)?;
            if (iw, ih) != (w, h) {
                return Err(FrameError::new(path, format!("depth is {w}x{h} but its image is {iw}x{ih}")));
            }
        }
        let depth: Vec<f32> = exr.data.iter().map(|&d| d * unit as f32).collect();
        let mut f = Frame::from_depth(&self.cfg.name, &frame.id, w, h, depth, k, 0.0, (far_raw * unit) as f32, path)?;
        if with_rgb && image_path.is_file() {
            f.rgb = Some(load_rgb(&image_path, w, h)?);
        }
        Ok(f)
    }
}
