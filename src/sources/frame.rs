//! A ground-truth RGB-D frame: metric planar depth with a validity mask and its intrinsics.
//! Every source reader produces this; the sample maker consumes it.

use std::path::Path;

use crate::geometry::camera::Intrinsics;

/// One RGB-D frame as the factory sees it.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Source name (its kind, e.g. `taskonomy`) and the frame's id within the source.
    pub source: String,
    pub id: String,
    pub width: usize,
    pub height: usize,
    /// Row-major planar z-depth in metres; 0 where `valid` is false.
    pub depth_m: Vec<f32>,
    pub valid: Vec<bool>,
    pub intrinsics: Intrinsics,
    /// 8-bit RGB, row-major, when the reader was asked for it.
    pub rgb: Option<Vec<[u8; 3]>>,
}

/// A frame that cannot be used, with the file to blame (one line: `reason: path`).
pub type FrameError = crate::util::PathError;

pub use crate::util::one_line;

impl Frame {
    /// Builds a frame from raw metric depth: pixels that are not finite-positive or lie
    /// outside (near, far) are invalid. NaN or infinite values are an error (they are not a
    /// "no data" code in any supported format); so is a frame without a valid pixel.
    #[allow(clippy::too_many_arguments)]
    pub fn from_depth(
        source: &str,
        id: &str,
        width: usize,
        height: usize,
        mut depth_m: Vec<f32>,
        intrinsics: Intrinsics,
        near_m: f32,
        far_m: f32,
        path: &Path,
    ) -> Result<Self, FrameError> {
        if depth_m.len() != width * height {
            return Err(FrameError::new(path, format!("depth has {} values, expected {width}x{height}", depth_m.len())));
        }
        if !intrinsics.is_finite_positive() {
            return Err(FrameError::new(path, format!("bad intrinsics {intrinsics:?}")));
        }
        // One pass: count non-finite values, mark and zero the invalid pixels.
        // Selects, not branches, so the loop vectorises.
        let mut valid = vec![false; depth_m.len()];
        let (mut n_valid, mut non_finite) = (0u32, 0u32);
        for (d, ok) in depth_m.iter_mut().zip(valid.iter_mut()) {
            let x = *d;
            non_finite += (x.to_bits() & 0x7f80_0000 == 0x7f80_0000) as u32;
            let good = x > near_m && x > 0.0 && x < far_m;
            *ok = good;
            n_valid += good as u32;
            *d = if good { x } else { 0.0 };
        }
        if non_finite > 0 {
            return Err(FrameError::new(path, format!("depth has {non_finite} NaN/inf values")));
        }
        if n_valid == 0 {
            return Err(FrameError::new(path, "depth has no valid pixel"));
        }
        Ok(Self { source: source.to_string(), id: id.to_string(), width, height, depth_m, valid, intrinsics, rgb: None })
    }

    /// The window (left, top, width, height; inside the frame) as a frame of its own: the
    /// same focal over fewer pixels, so a narrower FOV, with the principal point moved.
    pub fn cropped(&self, x: usize, y: usize, w: usize, h: usize) -> Frame {
        assert!(w > 0 && h > 0 && x + w <= self.width && y + h <= self.height, "crop window outside the frame");
        let rows = |v: &[f32]| -> Vec<f32> { (y..y + h).flat_map(|r| v[r * self.width + x..r * self.width + x + w].iter().copied()).collect() };
        let depth_m = rows(&self.depth_m);
        let valid = (y..y + h).flat_map(|r| self.valid[r * self.width + x..r * self.width + x + w].iter().copied()).collect();
        let rgb = self.rgb.as_ref().map(|c| (y..y + h).flat_map(|r| c[r * self.width + x..r * self.width + x + w].iter().copied()).collect());
        let k = self.intrinsics;
        Frame {
            source: self.source.clone(),
            id: self.id.clone(),
            width: w,
            height: h,
            depth_m,
            valid,
            intrinsics: Intrinsics { cx: k.cx - x as f64, cy: k.cy - y as f64, ..k },
            rgb,
        }
    }
}
