//! A user-described layout: a glob for depth files, depth scale and invalid codes,
//! near/far limits, intrinsics as numbers, as a FOV, or from a per-frame or per-folder file,
//! and an optional colour path pattern. Most users' own RGB-D data fits this.
//!
//! Path patterns may use `{root}` (the source root), `{dir}` (the depth file's folder) and
//! `{stem}` (its file name without extension), e.g. `{dir}/../rgb/{stem}.jpg`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::decode;
use super::{FrameRef, Source, SourceError};
use crate::geometry::camera::Intrinsics;
use crate::sources::frame::{Frame, FrameError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CustomConfig {
    pub path: PathBuf,
    #[serde(default = "default_name")]
    pub name: String,
    /// Glob of depth files relative to `path` (16-bit PNG or EXR), e.g. "**/depth/*.png".
    pub depth_glob: String,
    /// Metres per depth unit.
    #[serde(default = "default_scale")]
    pub depth_scale: f64,
    /// Raw depth values that mean "no data".
    #[serde(default = "default_invalid")]
    pub invalid_values: Vec<f64>,
    #[serde(default)]
    pub near_m: f64,
    #[serde(default = "default_far")]
    pub far_m: f64,
    /// Intrinsics as [fx, fy, cx, cy] in pixels...
    #[serde(default)]
    pub intrinsics: Option<[f64; 4]>,
    /// ...or a FOV in degrees across `fov_axis` (principal point at the centre)...
    #[serde(default)]
    pub fov_deg: Option<f64>,
    #[serde(default = "default_axis")]
    pub fov_axis: FovAxis,
    /// ...or a file (pattern): a 3x3 or 4x4 matrix as text, or JSON with fx, fy, cx, cy.
    #[serde(default)]
    pub intrinsics_file: Option<String>,
    /// Colour image path pattern (optional).
    #[serde(default)]
    pub rgb: Option<String>,
}

fn default_name() -> String {
    "custom".into()
}
fn default_scale() -> f64 {
    0.001
}
fn default_invalid() -> Vec<f64> {
    vec![0.0]
}
fn default_far() -> f64 {
    1000.0
}
fn default_axis() -> FovAxis {
    FovAxis::Horizontal
}

/// The side of the image a `fov_deg` spans.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FovAxis {
    Horizontal,
    Vertical,
}

pub struct Custom {
    cfg: CustomConfig,
}

impl Custom {
    pub fn new(cfg: CustomConfig) -> Self {
        Self { cfg }
    }

    fn expand(&self, pattern: &str, depth: &Path) -> PathBuf {
        let dir = depth.parent().unwrap_or(Path::new("."));
        let stem = depth.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        PathBuf::from(pattern.replace("{root}", &self.cfg.path.to_string_lossy()).replace("{dir}", &dir.to_string_lossy()).replace("{stem}", stem))
    }

    fn intrinsics(&self, depth: &Path, w: usize, h: usize) -> Result<Intrinsics, FrameError> {
        let c = &self.cfg;
        if let Some([fx, fy, cx, cy]) = c.intrinsics {
            return Ok(Intrinsics { fx, fy, cx, cy });
        }
        if let Some(fov) = c.fov_deg {
            let side = if c.fov_axis == FovAxis::Vertical { h } else { w };
            return Ok(Intrinsics::from_fov(fov, side, w, h));
        }
        let pattern = c.intrinsics_file.as_deref().expect("validated: one intrinsics option");
        let path = self.expand(pattern, depth);
        let bytes = decode::read_file(&path)?;
        if path.extension().is_some_and(|e| e == "json") {
            let v = decode::json(&bytes, &path)?;
            let n = |k: &str| decode::json_number(&v, k, &path);
            return Ok(Intrinsics { fx: n("fx")?, fy: n("fy")?, cx: n("cx")?, cy: n("cy")? });
        }
        let text = String::from_utf8(bytes).map_err(|_| FrameError::new(&path, "not text"))?;
        let rows = text.lines().filter(|l| !l.trim().is_empty()).count();
        let m = decode::matrix(&text, if rows == 4 { 4 } else { 3 }, if rows == 4 { 4 } else { 3 }, &path)?;
        decode::intrinsics_from_matrix(&m, &path)
    }
}

impl Source for Custom {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn looks_for(&self) -> Option<(PathBuf, String)> {
        Some((self.cfg.path.clone(), format!("files matching depth_glob '{}'", self.cfg.depth_glob)))
    }

    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        let c = &self.cfg;
        let given = [c.intrinsics.is_some(), c.fov_deg.is_some(), c.intrinsics_file.is_some()].iter().filter(|&&b| b).count();
        if given != 1 {
            return Err(SourceError::Config(format!("custom source '{}': give exactly one of intrinsics, fov_deg, intrinsics_file", c.name)));
        }
        if !c.path.is_dir() {
            return Err(SourceError::Missing(c.path.clone()));
        }
        let pattern = c.path.join(&c.depth_glob).to_string_lossy().to_string();
        let paths = glob::glob(&pattern).map_err(|e| SourceError::Config(format!("bad depth_glob '{}': {e}", c.depth_glob)))?;
        let mut frames = Vec::new();
        for p in paths {
            let p = p.map_err(|e| SourceError::Io { path: c.path.clone(), reason: e.to_string() })?;
            seen.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if p.is_file() {
                let id = super::relative_id(&c.path, &p);
                let id = id.rsplit_once('.').map_or(id.clone(), |(a, _)| a.to_string());
                frames.push(FrameRef { id, path: p, offset: 0 });
            }
        }
        frames.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(frames)
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let c = &self.cfg;
        let path = &frame.path;
        let bytes = decode::read_file(path)?;
        let is_exr = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        let (w, h, raw): (usize, usize, Vec<f32>) = if is_exr {
            let p = decode::depth_exr(&bytes, path)?;
            (p.width, p.height, p.data)
        } else {
            let p = decode::depth_png16(&bytes, path)?;
            (p.width, p.height, p.data.iter().map(|&v| v as f32).collect())
        };
        let invalid: Vec<f32> = c.invalid_values.iter().map(|&v| v as f32).collect();
        let s = c.depth_scale as f32;
        let depth = raw.iter().map(|&r| if invalid.contains(&r) { 0.0 } else { r * s }).collect();
        let k = self.intrinsics(path, w, h)?;
        let mut f = Frame::from_depth(&c.name, &frame.id, w, h, depth, k, c.near_m as f32, c.far_m as f32, path)?;
        if let Some(pattern) = &c.rgb {
            let rgb = self.expand(pattern, path);
            if with_rgb {
                f.rgb = Some(super::kenburns::load_rgb(&rgb, w, h)?);
            } else if rgb.is_file() {
                let (iw, ih) = decode::image_size(&rgb)?;
                if (iw, ih) != (w, h) {
                    return Err(FrameError::new(path, format!("depth is {w}x{h} but its colour image is {iw}x{ih}")));
                }
            }
        }
        Ok(f)
    }
}
