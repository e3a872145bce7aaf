//! Training samples from a frame, contract v2 (`docs/contract.md`): make the truth
//! scale-free, perturb it as a depth model errs, pass it through the very normalisation
//! `pcmf infer` applies to a user's map ([`network_map`]), unproject and voxelise
//! ([`network_cloud`]).
//!
//! - shift: input F(f*, N(p)) with p = d*_n + D*, target T with N(p) - T proportional to d*;
//! - focal: input F(a* f*, N(d*_n) - T0) (the true shape), target a*.
//!
//! Points whose depth is not positive cannot be unprojected; they are dropped and counted.
//!
//! A map is depth or disparity ([`MapKind`], `[normalisation] map`): for disparity maps
//! (q = a / d + c, as affine-invariant depth models give) the same steps run on the truth's
//! disparity, the correction is a disparity shift, and the networks see the cloud of the
//! depth the corrected disparity implies (`docs/contract.md`, "Disparity maps").

use crate::geometry::camera::Intrinsics;
use crate::geometry::voxel::{voxelise_image, Grid, ImageCloud, VoxelCloud, VoxelError};
use crate::sources::frame::Frame;

mod map;
use map::{shifted_network_map_into, TruthOrder};
pub mod stats;
pub mod task;

pub use map::{network_map, network_map_into, MapKind, NetworkMap, NormMode, NormParams, Normalisation, FARTHEST_IMPLIED};
pub use stats::{percentile, percentile_in, positive_stats, PositiveStats};
pub use task::{Distribution, Task, TaskConfig};

/// One training sample before it is stored.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub task: Task,
    /// Index within the frame's samples of this task.
    pub index: usize,
    /// What was drawn: D* (shift, in units of the scale-free truth) or a* (focal).
    pub draw: f32,
    /// The network's target: T = (D* - offset) / scale after the inference normalisation
    /// (shift), or a* (focal).
    pub target: f32,
    /// The inference normalisation N of the sample's map.
    pub norm: NormParams,
    /// The intrinsics the cloud was unprojected with (a* f* for focal samples).
    pub intrinsics: Intrinsics,
    pub cloud: VoxelCloud,
    /// Valid pixels of the frame without a point: pushed to non-positive depth by D*.
    pub dropped: u32,
}

/// Everything one frame contributes.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSamples {
    /// The scale that made the truth scale-free: d*_n = d* / scale (offset 0).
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

/// The statistics of a map's valid (positive) values, or why it has too few: the rule by
/// which the factory skips a frame, inference refuses a map and an evaluation skips a test
/// frame (`min_valid_fraction` of the pixels, and at least one).
pub fn valid_stats(depth: &[f32], min_valid_fraction: f64) -> Result<PositiveStats, SampleError> {
    let st = positive_stats(depth);
    let frac = st.n as f64 / depth.len().max(1) as f64;
    if st.n == 0 || frac < min_valid_fraction {
        return Err(SampleError::TooFewValid(100.0 * frac));
    }
    Ok(st)
}

/// Makes all samples of one frame (contract v2, `docs/contract.md`). Draws come from
/// seeds of (dataset seed, source, frame id, task, sample index), so they do not depend on
/// which thread runs or in what order.
pub fn make_samples<'a>(frame: &Frame, settings: impl Into<SampleSettings<'a>>) -> Result<FrameSamples, SampleError> {
    let cfg = settings.into();
    SCRATCH.with(|s| make_samples_in(frame, &cfg, &mut s.borrow_mut()))
}

/// What making a frame's samples reads of a build config: the sample contract, without the
/// rest of the build (sources, split, store). A `&BuildConfig` converts into it.
#[derive(Clone, Copy, Debug)]
pub struct SampleSettings<'a> {
    /// The dataset seed every draw is derived from.
    pub seed: u64,
    pub normalisation: &'a Normalisation,
    /// Frames with a smaller share of valid pixels are skipped.
    pub min_valid_fraction: f64,
    /// Voxels kept per cloud.
    pub max_voxels: usize,
    pub shift: &'a TaskConfig,
    pub focal: &'a TaskConfig,
}

/// Per-thread buffers reused from frame to frame.
#[derive(Default)]
struct Scratch {
    select: Vec<f32>,
    truth: Vec<f32>,
    perturbed: Vec<f32>,
    map: NetworkMap,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

fn make_samples_in(frame: &Frame, cfg: &SampleSettings, scratch: &mut Scratch) -> Result<FrameSamples, SampleError> {
    let (w, h) = (frame.width, frame.height);
    let Scratch { select, truth, perturbed, map } = scratch;
    // 1. The scale-free truth d*_n = d* / s (0 where invalid); for disparity maps the truth's
    // disparity 1 / d* made scale-free the same way.
    let seen = cfg.normalisation.map.of_depth(&frame.depth_m);
    let (truth_norm, order) = scale_free_truth_in(&seen, cfg.normalisation, cfg.min_valid_fraction, select, truth)?;
    let valid = truth_norm.1;
    // N(d*_n + D): from the truth's order statistics where no pixel is dropped, else the
    // long way (p, its statistics, its percentile), as inference makes it; the same bits.
    let mut shifted_map = |shift: f32, perturbed: &mut Vec<f32>, map: &mut NetworkMap| -> Result<(), SampleError> {
        if let Some(order) = &order {
            if shifted_network_map_into(truth, order, shift, w, h, cfg.normalisation, map) {
                return Ok(());
            }
        }
        perturb_into(truth, shift, perturbed);
        network_map_into(perturbed, w, h, cfg.normalisation, 0.0, select, map)
    };

    let mut samples = Vec::new();
    for task in Task::ALL {
        let tc = match task {
            Task::Shift => cfg.shift,
            Task::Focal => cfg.focal,
        };
        for index in 0..tc.per_frame() {
            let mut rng =
                crate::util::seed::rng(cfg.seed, &[frame.source.as_bytes(), frame.id.as_bytes(), task.name().as_bytes(), &(index as u64).to_le_bytes()]);
            let draw = tc.draw_sample(if task == Task::Shift { 0.0 } else { 1.0 }, &mut rng);
            let voxel_err = |err| SampleError::Voxel { task: task.name(), index, err };
            let jitter = tc.draw_jitter(if task == Task::Shift { 1.0 } else { 0.0 }, &mut rng);
            let (target, k, correction) = match task {
                // 2. p = d*_n + D* (a depth model's kind of error), then N(p), as at inference.
                Task::Shift => {
                    shifted_map(draw as f32, perturbed, map)?;
                    (map.norm.target_for(draw), frame.intrinsics.with_focal_scaled(jitter), 0.0)
                }
                // 3. N(d*_n) with its true correction (the true shape, as the second focal
                // pass sees it after a right shift), unprojected with a* f*; with a shift
                // jitter, N(d*_n + D) uncorrected (as the first pass sees a shifted map).
                Task::Focal => {
                    let k = frame.intrinsics.with_focal_scaled(draw);
                    if jitter == 0.0 {
                        // The truth itself (d + 0 is d, so the shifted path gives its bits).
                        shifted_map(0.0, perturbed, map)?;
                        (draw, k, map.norm.target_for(0.0) as f32)
                    } else {
                        shifted_map(jitter as f32, perturbed, map)?;
                        (draw, k, 0.0)
                    }
                }
            };
            let (cloud, _) = network_cloud(map, correction, &k, tc.voxel_size, cfg.max_voxels, &mut rng).map_err(voxel_err)?;
            let dropped = (valid - map.valid_pixels) as u32;
            samples.push(Sample { task, index, draw: draw as f32, target: target as f32, norm: map.norm, intrinsics: k, cloud, dropped });
        }
    }
    Ok(FrameSamples { norm: truth_norm.0, valid_pixels: valid, samples })
}

/// Step 1 of the contract: `out` = d* / s, with s the scale statistic of `mode` (0 where
/// invalid). Returns (0, s) as normalisation parameters and the number of valid pixels.
pub fn scale_free_truth(
    depth: &[f32],
    mode: NormMode,
    min_valid_fraction: f64,
    select: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> Result<(NormParams, usize), SampleError> {
    let normalisation = Normalisation { mode, offset: 0.0, map: MapKind::Depth };
    Ok(scale_free_truth_in(depth, &normalisation, min_valid_fraction, select, out)?.0)
}

/// [`scale_free_truth`], with the truth's [`TruthOrder`] where the normalisation's
/// percentile is the truth's own quantile: the order statistics of d*_n are those of d*
/// times 1 / s (a positive scale keeps the order), so no map made from the truth by a
/// shift needs a selection of its own.
fn scale_free_truth_in(
    depth: &[f32],
    normalisation: &Normalisation,
    min_valid_fraction: f64,
    select: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> Result<((NormParams, usize), Option<TruthOrder>), SampleError> {
    let mode = normalisation.mode;
    let st = valid_stats(depth, min_valid_fraction)?;
    let q = stats::quantile_in(depth, &st, mode.truth_quantile(), select).ok_or(SampleError::Flat)?;
    let s = q.value();
    if !(s > 0.0 && s.is_finite()) {
        return Err(SampleError::Flat);
    }
    let inv = (1.0 / s) as f32;
    out.clear();
    out.extend(depth.iter().map(|&d| if d > 0.0 { d * inv } else { 0.0 }));
    let scaled = PositiveStats { n: st.n, min: st.min * inv, max: st.max * inv };
    // (A positive value scaled to 0 would leave the truth's count; then the long way.)
    let order = (normalisation.shiftable_quantile() == Some(mode.truth_quantile()) && scaled.min > 0.0)
        .then(|| TruthOrder { st: scaled, quantile: q.mapped(|v| v * inv) });
    Ok(((NormParams { offset: 0.0, scale: s }, st.n), order))
}

/// `out` = `truth` + `shift` where the truth is valid; pixels that end up not positive
/// are no data (0), as in a user's map.
pub fn perturb_into(truth: &[f32], shift: f32, out: &mut Vec<f32>) {
    out.clear();
    out.extend(truth.iter().map(|&d| perturbed(d, shift)));
}

/// One pixel of [`perturb_into`]'s map.
#[inline(always)]
fn perturbed(d: f32, shift: f32) -> f32 {
    let p = d + shift;
    if d > 0.0 && p > 0.0 {
        p
    } else {
        0.0
    }
}

/// The cloud a network sees: N(p) - `correction` unprojected with `k` and voxelised (at
/// most `cap` voxels, one point per voxel); for a disparity map, the depth that N(q) -
/// `correction` implies, its median at 1 (see `NetworkMap::implied_depth`). The factory's
/// samples and every pass of `pcmf infer` are made by this function. Returns the cloud and
/// the pixels without a point (no data, or no positive depth once corrected).
pub fn network_cloud(
    map: &NetworkMap,
    correction: f32,
    k: &Intrinsics,
    voxel_size: f32,
    cap: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<(VoxelCloud, u64), VoxelError> {
    match map.kind {
        MapKind::Depth => cloud_of(&map.dn, map.range, map.width, map.height, -correction, k, voxel_size, cap, rng),
        MapKind::Disparity => {
            let mut z = Vec::new();
            let range = map.implied_depth(correction, &mut z);
            cloud_of(&z, range, map.width, map.height, 0.0, k, voxel_size, cap, rng)
        }
    }
}

/// Unprojects a normalised depth map (shifted by `shift`) with intrinsics `k` and voxelises
/// it: at most `cap` voxels, one point per voxel. `dn_range` bounds the valid depths.
/// Returns the cloud and the pixels without a point (invalid or not positive once shifted).
#[allow(clippy::too_many_arguments)]
fn cloud_of(
    dn: &[f32],
    dn_range: (f32, f32),
    w: usize,
    h: usize,
    shift: f32,
    k: &Intrinsics,
    voxel_size: f32,
    cap: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<(VoxelCloud, u64), VoxelError> {
    let vs = voxel_size;
    let inv_vs = 1.0 / vs;
    // Per-column and per-row factors in voxel units: x / vs = a[u] * z.
    let a: Vec<f32> = (0..w).map(|u| ((u as f64 - k.cx) / (k.fx * vs as f64)) as f32).collect();
    let b: Vec<f32> = (0..h).map(|v| ((v as f64 - k.cy) / (k.fy * vs as f64)) as f32).collect();
    // Bounds of every kept point (a and b are monotonic, z > 0).
    let (z_lo, z_hi) = ((dn_range.0 + shift).max(0.0), (dn_range.1 + shift).max(0.0));
    let span = |f0: f32, f1: f32| {
        let c = [f0 * z_lo, f0 * z_hi, f1 * z_lo, f1 * z_hi];
        (c.iter().copied().fold(f32::INFINITY, f32::min), c.iter().copied().fold(f32::NEG_INFINITY, f32::max))
    };
    let (x0, x1) = span(a[0], a[w - 1]);
    let (y0, y1) = span(b[0], b[h - 1]);
    let grid = Grid::new([x0, y0, z_lo * inv_vs], [x1, y1, z_hi * inv_vs])?;
    let img = ImageCloud { depth: dn, shift, a: &a, b: &b, inv_voxel: inv_vs };
    voxelise_image(&grid, &img, vs, cap, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factory::config::BuildConfig;
    use crate::geometry::camera::Intrinsics;

    fn plane_frame(z: f32, w: usize, h: usize) -> Frame {
        let k = Intrinsics::centred(50.0, 50.0, w, h);
        // A fronto-parallel plane plus a step, so normalisation has some spread.
        let depth: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { z } else { 2.0 * z }).collect();
        Frame::from_depth("test", "plane", w, h, depth, k, 0.0, f32::INFINITY, std::path::Path::new("mem")).unwrap()
    }

    /// The defaults with `max` normalisation (N(p) = p / max p: exact expected depths).
    fn max_mode_config() -> BuildConfig {
        let mut cfg = BuildConfig::defaults();
        cfg.normalisation = Normalisation { mode: NormMode::Max, offset: 0.0, map: MapKind::Depth };
        cfg
    }

    /// The smallest and largest coordinate `axis` of a cloud.
    fn extent(cloud: &VoxelCloud, axis: usize) -> (f32, f32) {
        (0..cloud.len()).map(|i| cloud.point(i)[axis]).fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }

    #[test]
    fn percentile_matches_numpy_linear() {
        let v: Vec<f32> = (1..=10).rev().map(|x| x as f32).collect();
        // np.percentile(range(1, 11), 98) = 9.82; 50 -> 5.5; 0 and 100 -> the ends.
        assert!((percentile(&v, 0.98) - 9.82).abs() < 1e-5);
        assert!((percentile(&v, 0.5) - 5.5).abs() < 1e-6);
        assert_eq!((percentile(&v, 0.0), percentile(&v, 1.0)), (1.0, 10.0));
        // Against a sort (numpy's formula), on values spread over many histogram bins and
        // within one, with no-data values mixed in.
        let mut rng = crate::util::seed::rng(3, &[]);
        for spread in [1e-4f32, 1.0, 50.0, 1e6] {
            let mut v: Vec<f32> = (0..10_001).map(|_| 1.0 + spread * rand::RngExt::random_range(&mut rng, 0.0f32..1.0)).collect();
            let mut with_gaps = v.clone();
            for i in (0..with_gaps.len()).step_by(7) {
                with_gaps.insert(i, if i % 2 == 0 { 0.0 } else { -3.0 });
            }
            v.sort_by(f32::total_cmp);
            for q in [0.98, 0.5, 0.0, 1.0, 0.123] {
                let pos = q * (v.len() - 1) as f64;
                let (i, frac) = (pos.floor() as usize, pos - pos.floor());
                let want = if frac == 0.0 { v[i] as f64 } else { v[i] as f64 + frac * (v[i + 1] as f64 - v[i] as f64) };
                assert_eq!(percentile(&with_gaps, q), want, "spread {spread} q {q}");
            }
        }
    }

    #[test]
    fn percentile_is_exact_when_a_strided_sample_misleads() {
        // 200,000 values: a strided sample sees only every 24th, which here are all 1.0
        // (so its bounds miss the true ranks and the histogram path must answer), and a
        // plain random map (the sampled bounds answer).
        let mut rng = crate::util::seed::rng(4, &[]);
        let random: Vec<f32> = (0..200_000).map(|_| rand::RngExt::random_range(&mut rng, 0.5f32..20.0)).collect();
        let periodic: Vec<f32> = random.iter().enumerate().map(|(i, &x)| if i % 24 == 0 { 1.0 } else { x }).collect();
        for v in [random, periodic] {
            let mut sorted = v.clone();
            sorted.sort_by(f32::total_cmp);
            for q in [0.98, 0.5, 0.02] {
                let pos = q * (sorted.len() - 1) as f64;
                let (i, frac) = (pos.floor() as usize, pos - pos.floor());
                let want = sorted[i] as f64 + frac * (sorted[i + 1] as f64 - sorted[i] as f64);
                assert_eq!(percentile(&v, q), want, "q {q}");
            }
        }
    }

    #[test]
    fn normalisation_modes() {
        // No-data values (0, negative, NaN) are ignored.
        let v = [0.0f32, 2.0, -1.0, 4.0, f32::NAN, 6.0];
        let st = positive_stats(&v);
        assert_eq!(st, PositiveStats { n: 3, min: 2.0, max: 6.0 });
        let buf = &mut Vec::new();
        let n = Normalisation { mode: NormMode::Minmax, offset: 0.5, map: MapKind::Depth }.params(&v, &st, buf);
        assert_eq!((n.offset, n.scale), (2.0, 4.0));
        let n = Normalisation { mode: NormMode::Max, offset: 0.5, map: MapKind::Depth }.params(&v, &st, buf);
        assert_eq!((n.offset, n.scale), (0.0, 6.0));
        let n = Normalisation { mode: NormMode::Median, offset: 0.5, map: MapKind::Depth }.params(&v, &st, buf);
        assert_eq!((n.offset, n.scale), (0.0, 4.0));
        let n = Normalisation { mode: NormMode::Reference, offset: 0.5, map: MapKind::Depth }.params(&v, &st, buf);
        // (d - 2 + 0.5) / p98(d - 2 + 0.5): p98 of [2,4,6] = 5.92, so scale = 5.92 - 1.5.
        assert!((n.offset - 1.5).abs() < 1e-9 && (n.scale - (5.92 - 1.5)).abs() < 1e-5);
    }

    #[test]
    fn shift_sample_is_the_normalised_shifted_plane_and_focal_sample_is_rescaled() {
        let mut cfg = max_mode_config();
        let frame = plane_frame(1.0, 64, 48);
        let s = make_samples(&frame, &cfg).unwrap();
        assert_eq!(s.norm.scale, 2.0);
        assert_eq!(s.samples.len(), 2);
        let shift = &s.samples[0];
        assert_eq!(shift.task, Task::Shift);
        assert!((-0.25..0.8).contains(&shift.draw));
        // The truth is 0.5 and 1.0 after step 1; p = those + D*, then N(p) = p / max(p):
        // every voxel z is (0.5 + D*) / (1 + D*) or 1, and T = D* / (1 + D*).
        let d = shift.draw;
        assert!((shift.target - d / (1.0 + d)).abs() < 1e-6);
        assert!((shift.norm.scale as f32 - (1.0 + d)).abs() < 1e-6);
        let vs = cfg.shift.voxel_size;
        let want: Vec<f32> = [(0.5 + d) / (1.0 + d), 1.0].iter().map(|z| (z / vs).round_ties_even() * vs).collect();
        for i in 0..shift.cloud.len() {
            let z = shift.cloud.point(i)[2];
            assert!(want.iter().any(|w| (w - z).abs() < 1e-4), "z {z} not in {want:?}");
        }
        // Focal sample: true shape, focal scaled by a*; left edge x = (0 - cx) / (a* f) * z.
        let focal = &s.samples[1];
        assert_eq!(focal.task, Task::Focal);
        assert_eq!(focal.target, focal.draw);
        assert!((focal.intrinsics.fx / 50.0 - focal.target as f64).abs() < 1e-6);
        let xmin = extent(&focal.cloud, 0).0;
        let expect = (-31.5 / (50.0 * focal.target as f64) * 0.5) as f32;
        assert!((xmin - expect).abs() <= cfg.focal.voxel_size, "{xmin} vs {expect}");
        // Same seed, same samples; another seed, other draws.
        assert_eq!(make_samples(&frame, &cfg).unwrap(), s);
        cfg.seed = 1;
        assert_ne!(make_samples(&frame, &cfg).unwrap().samples[0].target, shift.target);
    }

    /// A slanted floor-and-wall frame with depths spread over a range.
    fn slanted_frame(w: usize, h: usize) -> Frame {
        let k = Intrinsics::centred(40.0, 40.0, w, h);
        let depth: Vec<f32> = (0..w * h).map(|i| 1.5 + 3.0 * (i / w) as f32 / h as f32 + 0.4 * ((i % w) as f32 / w as f32)).collect();
        Frame::from_depth("test", "slanted", w, h, depth, k, 0.0, f32::INFINITY, std::path::Path::new("mem")).unwrap()
    }

    #[test]
    fn the_true_target_reconstructs_the_truth_in_every_mode() {
        // (a) For every normalisation, N(p) - T is proportional to the true depth, pixel by
        // pixel, with T the sample's stored target and N(p) made by network_map.
        let frame = slanted_frame(40, 30);
        for mode in [NormMode::P98, NormMode::Reference, NormMode::Minmax, NormMode::Max, NormMode::Median] {
            let mut cfg = BuildConfig::defaults();
            cfg.normalisation = Normalisation { mode, offset: 0.5, map: MapKind::Depth };
            cfg.shift.samples_per_frame = 6;
            let s = make_samples(&frame, &cfg).unwrap();
            for smp in s.samples.iter().filter(|x| x.task == Task::Shift) {
                let truth: Vec<f32> = frame.depth_m.iter().map(|&d| (d as f64 / s.norm.scale) as f32).collect();
                let mut p = Vec::new();
                perturb_into(&truth, smp.draw, &mut p);
                let map = network_map(&p, frame.width, frame.height, &cfg.normalisation, 0.0).unwrap();
                assert_eq!(map.norm, smp.norm, "{mode:?}: the sample's normalisation is network_map's");
                assert!((map.norm.target_for(smp.draw as f64) as f32 - smp.target).abs() < 1e-7);
                let ratios: Vec<f64> = map.dn.iter().zip(&frame.depth_m).map(|(&z, &d)| (z as f64 - smp.target as f64) / d as f64).collect();
                let r0 = ratios[0];
                assert!(ratios.iter().all(|r| ((r - r0) / r0).abs() < 1e-5), "{mode:?} D* {}: ratios vary", smp.draw);
            }
        }
    }

    #[test]
    fn disparity_samples_reconstruct_the_truth_and_show_no_size_cue() {
        // q = 1 / d*_n + C*: N(q) - T is proportional to the true disparity (I2), the median
        // of N(q) is 1 whatever C* was (I3), the cloud is the depth the uncorrected N(q)
        // implies, its median pixel at 1, and its shape changes with C* (I4).
        let frame = slanted_frame(40, 30);
        let mut cfg = BuildConfig::defaults();
        cfg.normalisation = Normalisation { mode: NormMode::Median, offset: 0.0, map: MapKind::Disparity };
        cfg.shift.samples_per_frame = 8;
        cfg.shift.range = [-0.25, 1.0];
        cfg.focal.enabled = false;
        let s = make_samples(&frame, &cfg).unwrap();
        let disparity = MapKind::Disparity.of_depth(&frame.depth_m);
        assert!((s.norm.scale - percentile(&disparity, 0.5)).abs() < 1e-12, "the truth is scale-free in disparity");
        let mut near_far = Vec::new();
        for smp in &s.samples {
            let truth: Vec<f32> = disparity.iter().map(|&q| (q as f64 / s.norm.scale) as f32).collect();
            let mut q = Vec::new();
            perturb_into(&truth, smp.draw, &mut q);
            let map = network_map(&q, frame.width, frame.height, &cfg.normalisation, 0.0).unwrap();
            assert_eq!((map.kind, map.norm), (MapKind::Disparity, smp.norm));
            assert!((percentile(&map.dn, 0.5) - 1.0).abs() < 1e-6 && (map.median - 1.0).abs() < 1e-6);
            // The true target gives back the truth's depth up to one scale, every pixel.
            let ratios: Vec<f64> = (0..map.dn.len()).map(|i| map.corrected_depth(i, smp.target as f64) / frame.depth_m[i] as f64).collect();
            assert!(ratios.iter().all(|r| ((r - ratios[0]) / ratios[0]).abs() < 1e-4), "C* {}: ratios vary", smp.draw);
            // Every cloud point's depth is one of the implied depths 1 / N(q) (median 1),
            // to a voxel.
            let vs = cfg.shift.voxel_size;
            let implied: Vec<f32> = map.dn.iter().map(|&v| 1.0 / v).collect();
            for i in 0..smp.cloud.len() {
                let z = smp.cloud.point(i)[2];
                assert!(implied.iter().any(|w| (w - z).abs() <= vs), "z {z}");
            }
            near_far.push(map.range.0 / map.range.1);
        }
        let spread = near_far.iter().copied().fold(f32::NEG_INFINITY, f32::max) - near_far.iter().copied().fold(f32::INFINITY, f32::min);
        assert!(spread > 0.05, "the disparity shift is visible in the shape, spread {spread}");
        // A correction that leaves a pixel's disparity at or below 0 leaves it without depth.
        assert!(MapKind::Disparity.depth_of(0.3, 0.3) < 0.0 && MapKind::Disparity.depth_of(0.5, 0.25) == 4.0);
    }

    #[test]
    fn shift_samples_carry_no_size_cue_of_the_shift() {
        // (b) Under a scale-only N, the scale statistic of N(p) is 1 whatever D* was drawn
        // (contract v1 left p98 = 1 + D*), while the shape still changes with D* (I4).
        let frame = slanted_frame(40, 30);
        for (mode, q) in [(NormMode::P98, 0.98), (NormMode::Max, 1.0), (NormMode::Median, 0.5)] {
            let mut cfg = BuildConfig::defaults();
            cfg.normalisation = Normalisation { mode, offset: 0.0, map: MapKind::Depth };
            cfg.shift.samples_per_frame = 8;
            cfg.focal.enabled = false;
            let s = make_samples(&frame, &cfg).unwrap();
            let truth: Vec<f32> = frame.depth_m.iter().map(|&d| (d as f64 / s.norm.scale) as f32).collect();
            let (mut stats, mut near) = (Vec::new(), Vec::new());
            for smp in &s.samples {
                let mut p = Vec::new();
                perturb_into(&truth, smp.draw, &mut p);
                let map = network_map(&p, frame.width, frame.height, &cfg.normalisation, 0.0).unwrap();
                stats.push(percentile(&map.dn, q));
                near.push(map.range.0);
                // The cloud the network gets has the same extent in z, up to a voxel.
                let zmax = extent(&smp.cloud, 2).1;
                if mode == NormMode::Max {
                    assert!((zmax - 1.0).abs() <= cfg.shift.voxel_size, "{zmax}");
                }
            }
            assert!(stats.iter().all(|&x| (x - 1.0).abs() < 1e-6), "{mode:?}: {stats:?}");
            let spread = near.iter().copied().fold(f32::NEG_INFINITY, f32::max) - near.iter().copied().fold(f32::INFINITY, f32::min);
            assert!(spread > 0.1, "{mode:?}: the shift is visible in the shape (near/far), spread {spread}");
        }
    }

    #[test]
    fn jitter_unprojects_shift_samples_with_another_focal_and_shifts_focal_samples() {
        let mut cfg = max_mode_config();
        let frame = plane_frame(1.0, 64, 48);
        let clean = make_samples(&frame, &cfg).unwrap();
        cfg.shift.jitter = [0.8, 0.8];
        cfg.focal.jitter = [0.3, 0.3];
        let s = make_samples(&frame, &cfg).unwrap();
        let (shift, focal) = (&s.samples[0], &s.samples[1]);
        // Shift: same draw and target, the cloud seen with 0.8 f.
        assert_eq!((shift.draw, shift.target), (clean.samples[0].draw, clean.samples[0].target));
        assert!((shift.intrinsics.fx - 0.8 * 50.0).abs() < 1e-9);
        // Focal: same a*, the map N(d*_n + 0.3) = (0.5 + 0.3) / 1.3 or 1, uncorrected.
        assert_eq!(focal.target, clean.samples[1].target);
        let zmin = extent(&focal.cloud, 2).0;
        assert!((zmin - 0.8 / 1.3).abs() <= cfg.focal.voxel_size, "{zmin}");
        let zmin_clean = extent(&clean.samples[1].cloud, 2).0;
        assert!((zmin_clean - 0.5).abs() <= cfg.focal.voxel_size, "{zmin_clean}");
    }

    /// The shifted fast path writes the bits of the long way (perturb, statistics,
    /// percentile, normalise) for every shift that drops nothing, declines the others, and
    /// is not offered for a normalisation whose percentile is not the truth's.
    #[test]
    fn a_shifted_map_without_selection_has_the_long_ways_bits() {
        let mut rng = crate::util::seed::rng(7, &[b"shifted fast path"]);
        let (w, h) = (97, 61);
        let depth: Vec<f32> = (0..w * h)
            .map(|i| {
                if i % 13 == 0 {
                    0.0
                } else if i % 29 == 0 {
                    f32::NAN
                } else {
                    rand::RngExt::random_range(&mut rng, 0.3f32..9.0)
                }
            })
            .collect();
        let (mut select, mut truth, mut perturbed) = (Vec::new(), Vec::new(), Vec::new());
        for mode in [NormMode::P98, NormMode::Median] {
            let norm = Normalisation { mode, offset: 0.0, map: MapKind::Depth };
            let (_, order) = scale_free_truth_in(&depth, &norm, 0.0, &mut select, &mut truth).unwrap();
            let order = order.expect("p98 and median depth maps have a truth order");
            let (mut fast, mut slow) = (NetworkMap::default(), NetworkMap::default());
            let mut taken = 0;
            for shift in [0.0f32, 1e-7, 0.013, 0.25, 0.8, -0.01, -0.03, -0.2, -0.25] {
                perturb_into(&truth, shift, &mut perturbed);
                network_map_into(&perturbed, w, h, &norm, 0.0, &mut select, &mut slow).unwrap();
                if shifted_network_map_into(&truth, &order, shift, w, h, &norm, &mut fast) {
                    taken += 1;
                    assert_eq!(fast.norm, slow.norm, "{mode:?} shift {shift}");
                    assert_eq!((fast.range, fast.valid_pixels, fast.kind), (slow.range, slow.valid_pixels, slow.kind), "{mode:?} shift {shift}");
                    assert!(fast.dn.iter().zip(&slow.dn).all(|(a, b)| a.to_bits() == b.to_bits()), "{mode:?} shift {shift}");
                } else {
                    // Declined only where the shift pushes the nearest pixel to 0 or below.
                    assert!(order.st.min + shift <= 0.0, "{mode:?} shift {shift} declined");
                }
            }
            assert!(taken >= 6, "{mode:?}: {taken}");
        }
        let minmax = Normalisation { mode: NormMode::Minmax, offset: 0.0, map: MapKind::Depth };
        assert!(scale_free_truth_in(&depth, &minmax, 0.0, &mut select, &mut truth).unwrap().1.is_none());
        let disparity = Normalisation { mode: NormMode::P98, offset: 0.0, map: MapKind::Disparity };
        assert!(scale_free_truth_in(&depth, &disparity, 0.0, &mut select, &mut truth).unwrap().1.is_none());
    }

    #[test]
    fn non_positive_points_are_dropped_and_counted() {
        let mut cfg = max_mode_config();
        cfg.shift.range = [-0.75, -0.75]; // depths 0.5 -> -0.25 (dropped), 1.0 -> 0.25 (kept)
        cfg.focal.enabled = false;
        let frame = plane_frame(1.0, 64, 48);
        let s = make_samples(&frame, &cfg).unwrap();
        assert_eq!(s.samples.len(), 1);
        assert_eq!(s.samples[0].dropped as usize, 32 * 48);
        // What is left is normalised again: 0.25 / max = 1.
        let z = s.samples[0].cloud.point(0)[2];
        assert!((z - 1.0).abs() < 0.006);
    }
}
