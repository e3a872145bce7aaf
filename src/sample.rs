//! Training samples from a frame (pcm.md, "Training samples"): normalise the depth, then
//! per task draw a perturbation, unproject with it, and voxelise.
//!
//! - shift: input F(u0, v0, f*, d*_n + D*), target D*;
//! - focal: input F(u0, v0, a* f*, d*_n), target a*.
//!
//! Points whose depth is not positive cannot be unprojected; they are dropped and counted.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::config::BuildConfig;
use crate::frame::Frame;
use crate::voxel::{KeyCollector, VoxelCloud, VoxelError};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    Shift,
    Focal,
}

impl Task {
    pub const ALL: [Task; 2] = [Task::Shift, Task::Focal];

    pub fn name(self) -> &'static str {
        match self {
            Task::Shift => "shift",
            Task::Focal => "focal",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Distribution {
    Uniform,
    LogUniform,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    pub enabled: bool,
    pub samples_per_frame: usize,
    pub distribution: Distribution,
    pub range: [f64; 2],
    pub voxel_size: f32,
}

impl TaskConfig {
    pub fn validate(&self, name: &str) -> Result<(), String> {
        let [lo, hi] = self.range;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(format!("{name}.range {:?} is not an interval", self.range));
        }
        if self.distribution == Distribution::LogUniform && lo <= 0.0 {
            return Err(format!("{name}.range {:?} must be positive for log-uniform", self.range));
        }
        if !(self.voxel_size > 0.0 && self.voxel_size.is_finite()) {
            return Err(format!("{name}.voxel_size {} must be positive", self.voxel_size));
        }
        if self.enabled && self.samples_per_frame == 0 {
            return Err(format!("{name}.samples_per_frame must be positive"));
        }
        Ok(())
    }

    /// Samples per frame in the store (0 when the task is disabled).
    pub fn per_frame(&self) -> usize {
        if self.enabled { self.samples_per_frame } else { 0 }
    }

    pub fn draw(&self, rng: &mut impl rand::Rng) -> f64 {
        let [lo, hi] = self.range;
        if lo == hi {
            return lo;
        }
        match self.distribution {
            Distribution::Uniform => rng.random_range(lo..hi),
            Distribution::LogUniform => rng.random_range(lo.ln()..hi.ln()).exp(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormMode {
    Reference,
    Minmax,
    Max,
    Median,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    pub mode: NormMode,
    /// Added after subtracting the minimum in `reference` mode (the reference uses 0.5).
    pub offset: f64,
}

/// d_n = (d - offset) / scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormParams {
    pub offset: f64,
    pub scale: f64,
}

/// Linear-interpolated percentile (numpy's default), `q` in [0, 1]; reorders `values`.
pub fn percentile(values: &mut [f32], q: f64) -> f64 {
    let pos = q * (values.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let (_, &mut a, rest) = values.select_nth_unstable_by(lo, |x, y| x.total_cmp(y));
    if frac == 0.0 || rest.is_empty() {
        return a as f64;
    }
    let b = rest.iter().copied().fold(f32::INFINITY, f32::min);
    a as f64 + frac * (b as f64 - a as f64)
}

impl Normalisation {
    /// Parameters for the valid depths of one frame (`valid` is reordered).
    pub fn params(&self, valid: &mut [f32]) -> NormParams {
        let min = valid.iter().copied().fold(f32::INFINITY, f32::min) as f64;
        let max = valid.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        match self.mode {
            NormMode::Reference => {
                let offset = min - self.offset;
                NormParams { offset, scale: percentile(valid, 0.98) - offset }
            }
            NormMode::Minmax => NormParams { offset: min, scale: max - min },
            NormMode::Max => NormParams { offset: 0.0, scale: max },
            NormMode::Median => NormParams { offset: 0.0, scale: percentile(valid, 0.5) },
        }
    }
}

/// One training sample before it is stored.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub task: Task,
    /// Index within the frame's samples of this task.
    pub index: usize,
    /// D* for shift, a* for focal.
    pub target: f32,
    /// The intrinsics the cloud was unprojected with (a* f* for focal samples).
    pub intrinsics: Intrinsics,
    pub cloud: VoxelCloud,
    /// Points dropped because their (shifted) depth was not positive.
    pub dropped: u32,
}

/// Everything one frame contributes.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSamples {
    pub norm: NormParams,
    pub valid_pixels: usize,
    /// Shift samples first, then focal, each in index order.
    pub samples: Vec<Sample>,
}

/// Why a frame gave no samples.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    #[error("only {0:.1} % of depth pixels are valid")]
    TooFewValid(f64),
    #[error("depth has no spread to normalise (all values equal)")]
    Flat,
    #[error("{task} sample {index}: {err}")]
    Voxel { task: &'static str, index: usize, err: VoxelError },
}

/// Makes all samples of one frame. Draws come from seeds of (dataset seed, source, frame
/// id, task, sample index), so they do not depend on which thread runs or in what order.
pub fn make_samples(frame: &Frame, cfg: &BuildConfig) -> Result<FrameSamples, SampleError> {
    let (w, h) = (frame.width, frame.height);
    // Valid pixels in row order (the order keeps neighbours adjacent for the key collector).
    let mut pix: Vec<(u16, u16)> = Vec::new();
    let mut depth: Vec<f32> = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if frame.valid[i] {
                pix.push((u as u16, v as u16));
                depth.push(frame.depth_m[i]);
            }
        }
    }
    let frac = pix.len() as f64 / (w * h).max(1) as f64;
    if pix.is_empty() || frac < cfg.min_valid_fraction {
        return Err(SampleError::TooFewValid(100.0 * frac));
    }
    let norm = {
        let mut scratch = depth.clone();
        cfg.normalisation.params(&mut scratch)
    };
    if !(norm.scale > 0.0 && norm.scale.is_finite()) {
        return Err(SampleError::Flat);
    }
    let inv_scale = (1.0 / norm.scale) as f32;
    let offset = norm.offset as f32;
    for d in depth.iter_mut() {
        *d = (*d - offset) * inv_scale;
    }

    let mut samples = Vec::new();
    for task in Task::ALL {
        let tc = match task {
            Task::Shift => &cfg.shift,
            Task::Focal => &cfg.focal,
        };
        for index in 0..tc.per_frame() {
            let mut rng = crate::seed::rng(
                cfg.seed,
                &[frame.source.as_bytes(), frame.id.as_bytes(), task.name().as_bytes(), &(index as u64).to_le_bytes()],
            );
            let target = tc.draw(&mut rng);
            let (shift, k) = match task {
                Task::Shift => (target as f32, frame.intrinsics),
                Task::Focal => (0.0, frame.intrinsics.with_focal_scaled(target)),
            };
            let vs = tc.voxel_size;
            // Per-column and per-row factors in voxel units: x / vs = a[u] * z.
            let a: Vec<f32> = (0..w).map(|u| ((u as f64 - k.cx) / (k.fx * vs as f64)) as f32).collect();
            let b: Vec<f32> = (0..h).map(|v| ((v as f64 - k.cy) / (k.fy * vs as f64)) as f32).collect();
            let inv_vs = 1.0 / vs;
            let mut keys = KeyCollector::with_capacity(pix.len() / 2);
            let mut dropped = 0u32;
            let voxel_err = |err| SampleError::Voxel { task: task.name(), index, err };
            for (&(u, v), &dn) in pix.iter().zip(&depth) {
                let z = dn + shift;
                if z <= 0.0 {
                    dropped += 1;
                    continue;
                }
                keys.push_scaled(a[u as usize] * z, b[v as usize] * z, z * inv_vs).map_err(voxel_err)?;
            }
            let cloud = keys.finish(vs, cfg.max_voxels, &mut rng).map_err(voxel_err)?;
            samples.push(Sample { task, index, target: target as f32, intrinsics: k, cloud, dropped });
        }
    }
    Ok(FrameSamples { norm, valid_pixels: pix.len(), samples })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn plane_frame(z: f32, w: usize, h: usize) -> Frame {
        let k = Intrinsics::centred(50.0, 50.0, w, h);
        // A fronto-parallel plane plus a step, so normalisation has some spread.
        let depth: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { z } else { 2.0 * z }).collect();
        Frame::from_depth("test", "plane", w, h, depth, k, 0.0, f32::INFINITY, std::path::Path::new("mem")).unwrap()
    }

    #[test]
    fn percentile_matches_numpy_linear() {
        let mut v: Vec<f32> = (1..=10).map(|x| x as f32).collect();
        // np.percentile(range(1, 11), 98) = 9.82; 50 -> 5.5
        assert!((percentile(&mut v, 0.98) - 9.82).abs() < 1e-5);
        assert!((percentile(&mut v, 0.5) - 5.5).abs() < 1e-6);
    }

    #[test]
    fn normalisation_modes() {
        let mut v = vec![2.0f32, 4.0, 6.0];
        let n = Normalisation { mode: NormMode::Minmax, offset: 0.5 }.params(&mut v);
        assert_eq!((n.offset, n.scale), (2.0, 4.0));
        let n = Normalisation { mode: NormMode::Max, offset: 0.5 }.params(&mut v);
        assert_eq!((n.offset, n.scale), (0.0, 6.0));
        let n = Normalisation { mode: NormMode::Reference, offset: 0.5 }.params(&mut v);
        // (d - 2 + 0.5) / p98(d - 2 + 0.5): p98 of [2,4,6] = 5.92, so scale = 5.92 - 1.5.
        assert!((n.offset - 1.5).abs() < 1e-9 && (n.scale - (5.92 - 1.5)).abs() < 1e-5);
    }

    #[test]
    fn shift_sample_is_the_shifted_plane_and_focal_sample_is_rescaled() {
        let mut cfg = BuildConfig::defaults();
        cfg.normalisation = Normalisation { mode: NormMode::Max, offset: 0.0 };
        let frame = plane_frame(1.0, 64, 48);
        let s = make_samples(&frame, &cfg).unwrap();
        assert_eq!(s.norm.scale, 2.0);
        assert_eq!(s.samples.len(), 2);
        let shift = &s.samples[0];
        assert_eq!(shift.task, Task::Shift);
        assert!((-0.25..0.8).contains(&shift.target));
        // Normalised depths are 0.5 and 1.0; shifted by D*, every voxel z is one of those.
        let vs = cfg.shift.voxel_size;
        let want: Vec<f32> = [0.5 + shift.target, 1.0 + shift.target].iter().map(|z| (z / vs).round_ties_even() * vs).collect();
        for i in 0..shift.cloud.len() {
            let z = shift.cloud.point(i)[2];
            assert!(want.iter().any(|w| (w - z).abs() < 1e-4), "z {z} not in {want:?}");
        }
        // Focal sample: true depth, focal scaled by a*; left edge x = (0 - cx) / (a* f) * z.
        let focal = &s.samples[1];
        assert_eq!(focal.task, Task::Focal);
        assert!((focal.intrinsics.fx / 50.0 - focal.target as f64).abs() < 1e-6);
        let xmin = (0..focal.cloud.len()).map(|i| focal.cloud.point(i)[0]).fold(f32::INFINITY, f32::min);
        let expect = (-31.5 / (50.0 * focal.target as f64) * 0.5) as f32;
        assert!((xmin - expect).abs() <= cfg.focal.voxel_size, "{xmin} vs {expect}");
        // Same seed, same samples; another seed, other draws.
        assert_eq!(make_samples(&frame, &cfg).unwrap(), s);
        cfg.seed = 1;
        assert_ne!(make_samples(&frame, &cfg).unwrap().samples[0].target, shift.target);
    }

    #[test]
    fn non_positive_points_are_dropped_and_counted() {
        let mut cfg = BuildConfig::defaults();
        cfg.normalisation = Normalisation { mode: NormMode::Max, offset: 0.0 };
        cfg.shift.range = [-0.75, -0.75]; // depths 0.5 -> -0.25 (dropped), 1.0 -> 0.25 (kept)
        cfg.focal.enabled = false;
        let frame = plane_frame(1.0, 64, 48);
        let s = make_samples(&frame, &cfg).unwrap();
        assert_eq!(s.samples.len(), 1);
        assert_eq!(s.samples[0].dropped as usize, 32 * 48);
        let z = s.samples[0].cloud.point(0)[2];
        assert!((z - 0.25).abs() < 0.006);
    }
}
