//! Taskonomy (and omnidata's Taskonomy-encoded renders): 16-bit PNG depth at 1/512 m,
//! 65535 = no data, FOV in the `point_info` JSON. Three layouts are accepted (`docs/formats.md`):
//! omnidata (`<root>/<domain>/taskonomy/<building>/...`), per-building domain folders
//! (`<building>/<domain>/...`) and one flat folder holding every domain. In all three the
//! point_info file is found by replacing the domain in the depth file's path.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::decode;
use super::{FrameRef, Source, SourceError};
use crate::geometry::camera::Intrinsics;
use crate::sources::frame::{Frame, FrameError};

const ZBUFFER: &str = "depth_zbuffer";
const EUCLIDEAN: &str = "depth_euclidean";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TaskonomyConfig {
    /// Root folder, in any of the three layouts.
    pub path: PathBuf,
    /// Name in reports and in the store.
    #[serde(default = "default_name")]
    pub name: String,
    /// Metres per depth unit.
    #[serde(default = "default_scale")]
    pub depth_scale: f64,
    /// Depth at or beyond this (metres) is no data. Default 28000 / 512 m, as the LeReS
    /// training loader treats values >= 28000 as invalid.
    #[serde(default = "default_far")]
    pub far_m: f64,
    /// Depth at or below this (metres) is no data.
    #[serde(default)]
    pub near_m: f64,
}

fn default_name() -> String {
    "taskonomy".into()
}
fn default_scale() -> f64 {
    1.0 / 512.0
}
fn default_far() -> f64 {
    28000.0 / 512.0
}

pub struct Taskonomy {
    cfg: TaskonomyConfig,
}

impl Taskonomy {
    pub fn new(cfg: TaskonomyConfig) -> Self {
        Self { cfg }
    }
}

/// The path of the same point's file in another domain (and extension).
pub fn sibling(depth_path: &Path, from: &str, to: &str, ext: &str) -> PathBuf {
    let mut out = PathBuf::new();
    let n = depth_path.components().count();
    for (i, c) in depth_path.components().enumerate() {
        let s = c.as_os_str().to_string_lossy();
        if i + 1 == n {
            let stem = s.rsplit_once("_domain_").map_or(s.as_ref(), |(a, _)| a).to_string();
            out.push(format!("{stem}_domain_{to}.{ext}"));
        } else if s == from {
            out.push(to);
        } else {
            out.push(c.as_os_str());
        }
    }
    out
}

fn is_depth_name(name: &str, domain: &str) -> bool {
    name.starts_with("point_") && name.ends_with(&format!("_domain_{domain}.png"))
}

impl Source for Taskonomy {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn looks_for(&self) -> Option<(PathBuf, String)> {
        Some((self.cfg.path.clone(), format!("files named *_domain_{ZBUFFER}.png or *_domain_{EUCLIDEAN}.png")))
    }

    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        let root = &self.cfg.path;
        let files = super::walk_sorted(root, seen, |n| is_depth_name(n, ZBUFFER) || is_depth_name(n, EUCLIDEAN))?;
        let mut frames = Vec::new();
        for path in files {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            // Prefer z-buffer depth; a euclidean map is used only when its z-buffer is absent.
            if is_depth_name(name, EUCLIDEAN) && sibling(&path, EUCLIDEAN, ZBUFFER, "png").is_file() {
                continue;
            }
            let id = super::relative_id(root, &path);
            let id = id.rsplit_once("_domain_").map_or(id.clone(), |(a, _)| a.to_string());
            frames.push(FrameRef { id, path, offset: 0 });
        }
        frames.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(frames)
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let path = &frame.path;
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let domain = if is_depth_name(name, EUCLIDEAN) { EUCLIDEAN } else { ZBUFFER };
        // Omnidata's renders of other datasets (Replica, ...) name the same pose JSON
        // `fixatedpose`; a missing file is reported under the Taskonomy name.
        let mut info_path = sibling(path, domain, "point_info", "json");
        let fixated = sibling(path, domain, "fixatedpose", "json");
        if !info_path.is_file() && fixated.is_file() {
            info_path = fixated;
        }
        let info = decode::json(&decode::read_file(&info_path)?, &info_path)?;
        let fov_rad = decode::json_number(&info, "field_of_view_rads", &info_path)?;
        if fov_rad >= std::f64::consts::PI {
            return Err(FrameError::new(&info_path, format!("field_of_view_rads {fov_rad} is not below pi")));
        }
        let png = decode::depth_png16(&decode::read_file(path)?, path)?;
        let (w, h) = (png.width, png.height);
        if let Some(res) = info.get("resolution").and_then(|r| r.as_u64()) {
            if res as usize != w || res as usize != h {
                return Err(FrameError::new(path, format!("depth is {w}x{h} but point_info says resolution {res}")));
            }
        }
        // FOV is the full FOV of the square image.
        let k = Intrinsics::from_fov(fov_rad.to_degrees(), w, w, h);
        let scale = self.cfg.depth_scale as f32;
        // A plain loop over a sized buffer vectorises; the collect of a map did not.
        let mut depth = vec![0f32; png.data.len()];
        for (d, &r) in depth.iter_mut().zip(&png.data) {
            *d = if r == u16::MAX { 0.0 } else { r as f32 * scale };
        }
        if domain == EUCLIDEAN {
            ray_length_to_z(&mut depth, w, &k);
        }
        let mut f = Frame::from_depth(&self.cfg.name, &frame.id, w, h, depth, k, self.cfg.near_m as f32, self.cfg.far_m as f32, path)?;
        let rgb_path = sibling(path, domain, "rgb", "png");
        if with_rgb && rgb_path.is_file() {
            f.rgb = Some(super::kenburns::load_rgb(&rgb_path, w, h)?);
        }
        Ok(f)
    }
}

/// Converts distance along the ray to planar z: z = r / sqrt(1 + x'^2 + y'^2).
pub fn ray_length_to_z(depth: &mut [f32], width: usize, k: &Intrinsics) {
    for (i, d) in depth.iter_mut().enumerate() {
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        let (a, b) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
        *d = (*d as f64 / (1.0 + a * a + b * b).sqrt()) as f32;
    }
}
