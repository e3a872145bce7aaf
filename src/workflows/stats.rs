//! `pcmf stats`: the statistics of RGB-D frames that decide what the networks learn, per
//! source and side by side, so that a user can see whether synthetic frames look like their
//! real ones: the near/far depth ratio, the share of pixels on depth edges, the share without
//! depth (holes), how many edge pixels touch a hole and how many holes are single pixels,
//! the share of the largest planar region, and the vertical FOV.

use std::fmt::Write as _;
use std::path::Path;

use crate::factory::config::BuildConfig;
use crate::infer::planes::{solve, PlaneOptions};
use crate::sample::{network_map, percentile, MapKind, NormMode, Normalisation};
use crate::sources::frame::{Frame, FrameError};
use crate::util::atomic::WriteError;
use crate::util::plot::{LinePlot, Series};

/// Relative depth step between neighbouring pixels above which a pixel is on a depth edge.
pub const EDGE_STEP: f32 = 0.05;

/// One frame's statistics.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FrameStats {
    /// p2 / p98 of the valid depths: how near the nearest surface is relative to the rest.
    pub near_far: f64,
    /// Share of the valid pixels with a valid right or lower neighbour whose depth differs by
    /// more than [`EDGE_STEP`] of theirs.
    pub edges: f64,
    /// Share of the pixels without depth.
    pub holes: f64,
    /// Share of the edge pixels with a hole among their 8 neighbours: how much of a sensor's
    /// missing depth sits on the depth edges (NaN without edges).
    pub edges_at_holes: f64,
    /// Share of the pixels without depth whose 8 neighbours all have depth: random dropout,
    /// which a window-matching sensor hardly has (its neighbouring windows overlap).
    pub lone_holes: f64,
    /// Share of the (subsampled) valid pixels on the largest plane the plane solver finds.
    pub largest_plane: f64,
    pub vfov_deg: f64,
}

/// The statistics of one frame.
pub fn frame_stats(f: &Frame) -> FrameStats {
    let (w, h) = (f.width, f.height);
    let depth: Vec<f32> = f.depth_m.iter().zip(&f.valid).map(|(&d, &ok)| if ok && d > 0.0 { d } else { 0.0 }).collect();
    let valid = depth.iter().filter(|&&d| d > 0.0).count();
    let (mut edge, mut judged, mut at_hole, mut lone) = (0usize, 0usize, 0usize, 0usize);
    let hole_near = |x: usize, y: usize| crate::util::any_neighbour(w, h, x, y, |j| depth[j] <= 0.0);
    for y in 0..h {
        for x in 0..w {
            let d = depth[y * w + x];
            if d <= 0.0 {
                lone += !hole_near(x, y) as usize;
                continue;
            }
            let right = if x + 1 < w { depth[y * w + x + 1] } else { 0.0 };
            let below = if y + 1 < h { depth[(y + 1) * w + x] } else { 0.0 };
            let step = |n: f32| n > 0.0 && (n - d).abs() / d > EDGE_STEP;
            if right > 0.0 || below > 0.0 {
                judged += 1;
                if step(right) || step(below) {
                    edge += 1;
                    at_hole += hole_near(x, y) as usize;
                }
            }
        }
    }
    let near_far = if valid > 0 { percentile(&depth, 0.02) / percentile(&depth, 0.98) } else { f64::NAN };
    let normalisation = Normalisation { mode: NormMode::P98, offset: 0.0, map: MapKind::Depth };
    let largest_plane = match network_map(&depth, w, h, &normalisation, 0.0) {
        Ok(map) => solve(&map, &f.intrinsics, [-0.01, 0.01], &PlaneOptions::default()).planes.iter().map(|p| p.share).fold(0.0, f64::max),
        Err(_) => 0.0,
    };
    FrameStats {
        near_far,
        edges: edge as f64 / judged.max(1) as f64,
        holes: 1.0 - valid as f64 / (w * h).max(1) as f64,
        edges_at_holes: if edge > 0 { at_hole as f64 / edge as f64 } else { f64::NAN },
        lone_holes: lone as f64 / (w * h).max(1) as f64,
        largest_plane,
        vfov_deg: crate::geometry::camera::fov_from_focal(f.intrinsics.fy, h),
    }
}

/// The frames of one source, summarised.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SourceStats {
    pub source: String,
    pub frames: Vec<FrameStats>,
    /// Frames that could not be read, with their one-line reasons.
    pub skipped: Vec<String>,
}

/// The statistics, in display order, with the decimals the table gives them.
pub const STATISTICS: [(&str, fn(&FrameStats) -> f64, usize); 7] = [
    ("near/far depth ratio (p2 / p98)", |s| s.near_far, 3),
    ("pixels on depth edges", |s| s.edges, 4),
    ("pixels without depth (holes)", |s| s.holes, 3),
    ("edge pixels beside a hole", |s| s.edges_at_holes, 3),
    ("lone pixels without depth", |s| s.lone_holes, 5),
    ("largest planar region", |s| s.largest_plane, 3),
    ("vertical FOV (deg)", |s| s.vfov_deg, 1),
];

impl SourceStats {
    /// Median and quartiles of statistic `k` of [`STATISTICS`].
    pub fn quartiles(&self, k: usize) -> [f64; 3] {
        let mut v: Vec<f64> = self.frames.iter().map(STATISTICS[k].1).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return [f64::NAN; 3];
        }
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        [q(0.25), q(0.5), q(0.75)]
    }
}

/// Reads at most `max_frames` frames of every source of `cfg` (each source its own group).
pub fn source_stats(cfg: &BuildConfig, max_frames: Option<usize>, progress: bool) -> Result<Vec<SourceStats>, crate::factory::BuildError> {
    use rayon::prelude::*;
    let (sources, listed) = crate::factory::list_sources(cfg, progress)?;
    let mut out = Vec::new();
    for (i, s) in sources.iter().enumerate() {
        let mine: Vec<_> = listed.iter().filter(|l| l.source as usize == i).take(max_frames.unwrap_or(usize::MAX)).collect();
        let bar = crate::util::progress::bar(mine.len() as u64, progress);
        let read: Vec<Result<FrameStats, FrameError>> = mine
            .par_iter()
            .map(|l| {
                let r = s.read(&l.frame, false).map(|f| frame_stats(&f));
                bar.inc(1);
                r
            })
            .collect();
        bar.finish_and_clear();
        let (mut frames, mut skipped) = (Vec::new(), Vec::new());
        for r in read {
            match r {
                Ok(st) => frames.push(st),
                Err(e) => skipped.push(e.to_string()),
            }
        }
        out.push(SourceStats { source: s.name().to_string(), frames, skipped });
    }
    Ok(out)
}

/// The table: for each statistic, each source's median and quartiles.
pub fn markdown(groups: &[SourceStats]) -> String {
    let mut t = String::from("| statistic, median (quartiles) |");
    for g in groups {
        let _ = write!(t, " {} ({} frames) |", g.source, g.frames.len());
    }
    t.push_str("\n|---|");
    t.push_str(&"---|".repeat(groups.len()));
    for (k, &(name, _, d)) in STATISTICS.iter().enumerate() {
        let _ = write!(t, "\n| {name} |");
        for g in groups {
            let [a, m, b] = g.quartiles(k);
            let _ = write!(t, " {m:.d$} ({a:.d$}-{b:.d$}) |");
        }
    }
    t
}

/// One PNG histogram per statistic (`stats-<k>.png`, 20 bins over the range of every
/// source's values, each source's share of frames per bin).
pub fn write_histograms(groups: &[SourceStats], dir: &Path) -> Result<(), WriteError> {
    for (k, (name, f, _)) in STATISTICS.iter().enumerate() {
        let all: Vec<f64> = groups.iter().flat_map(|g| g.frames.iter().map(f)).filter(|x| x.is_finite()).collect();
        let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        if !(hi >= lo) {
            continue;
        }
        let width = ((hi - lo) / 20.0).max(1e-9);
        let series = groups
            .iter()
            .map(|g| {
                let mut counts = [0usize; 20];
                let v: Vec<f64> = g.frames.iter().map(f).filter(|x| x.is_finite()).collect();
                for x in &v {
                    counts[(((x - lo) / width) as usize).min(19)] += 1;
                }
                let pts = counts.iter().enumerate().map(|(b, &c)| (lo + (b as f64 + 0.5) * width, c as f64 / v.len().max(1) as f64)).collect();
                Series::new(&g.source, pts)
            })
            .collect();
        LinePlot { title: name, x_label: name, y_label: "share of frames", series, log_y: false }.write_png(&dir.join(format!("stats-{k}.png")))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::Intrinsics;

    #[test]
    fn a_step_with_holes_gives_its_ratio_edges_and_holes() {
        // 10 x 10: depth 1 on the left half, 2 on the right; the last row has no depth.
        let (w, h) = (10, 10);
        let depth: Vec<f32> = (0..w * h).map(|i| if i % w < 5 { 1.0 } else { 2.0 }).collect();
        let valid: Vec<bool> = (0..w * h).map(|i| i / w < 9).collect();
        let k = Intrinsics { fx: 5.0, fy: 5.0, cx: 4.5, cy: 4.5 };
        let f = Frame { source: "test".into(), id: "step".into(), width: w, height: h, depth_m: depth, valid, intrinsics: k, rgb: None };
        let s = frame_stats(&f);
        assert!((s.near_far - 0.5).abs() < 1e-9, "{s:?}");
        assert!((s.holes - 0.1).abs() < 1e-12);
        // Judged: the 90 valid pixels, less the last valid row's right-most pixel (no valid
        // neighbour right or below): 89; on the edge: column 4 of rows 0-8 (its right
        // neighbour is twice as deep).
        assert!((s.edges - 9.0 / 89.0).abs() < 1e-12, "{}", s.edges);
        // Of those 9, the one in row 8 touches the empty last row.
        assert!((s.edges_at_holes - 1.0 / 9.0).abs() < 1e-12, "{}", s.edges_at_holes);
        assert!((s.vfov_deg - 90.0).abs() < 1e-9, "{}", s.vfov_deg);
        assert_eq!(s.lone_holes, 0.0);
    }

    #[test]
    fn lone_holes_are_the_missing_pixels_with_every_neighbour_measured() {
        // 6 x 5 at 1 m: (1, 1) missing alone, (4, 2) and (4, 3) missing as a pair, (0, 4)
        // alone in the corner (its 3 neighbours measured).
        let (w, h) = (6, 5);
        let gone = [(1, 1), (4, 2), (4, 3), (0, 4)];
        let valid: Vec<bool> = (0..w * h).map(|i| !gone.contains(&(i % w, i / w))).collect();
        let k = Intrinsics { fx: 5.0, fy: 5.0, cx: 2.5, cy: 2.0 };
        let f = Frame { source: "test".into(), id: "lone".into(), width: w, height: h, depth_m: vec![1.0; w * h], valid, intrinsics: k, rgb: None };
        let s = frame_stats(&f);
        assert!((s.holes - 4.0 / 30.0).abs() < 1e-12 && (s.lone_holes - 2.0 / 30.0).abs() < 1e-12, "{s:?}");
    }
}
