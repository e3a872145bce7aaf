//! The figures of one map and of a set of maps: scale-aligned AbsRel, the focal AUC, means,
//! medians and the best constant FOV.

use super::results::FrameResult;
use crate::sample::{MapKind, NetworkMap};

/// AbsRel of `pred` after the least-squares scale s = <pred, gt> / <pred, pred>.
pub fn absrel_scale_aligned(pred: &[f64], gt: &[f64]) -> f64 {
    let (pg, pp) = pred.iter().zip(gt).fold((0.0, 0.0), |(pg, pp), (p, g)| (pg + p * g, pp + p * p));
    let s = if pp > 0.0 { pg / pp } else { 0.0 };
    pred.iter().zip(gt).map(|(p, g)| (s * p - g).abs() / g).sum::<f64>() / gt.len().max(1) as f64
}

/// Scale-aligned AbsRel of the corrected map N(p) - `t` against `truth`, over the pixels
/// where both the map `p` and the truth have data. N(p) is recomputed in f64 from `p`
/// and the map's normalisation, so the true target scores 0 to rounding. For a disparity
/// map the depth 1 / (N(q) - t) is scored; a pixel the correction sends to infinite or
/// negative depth scores 1 (as a depth of 0) and stays out of the scale fit.
pub fn absrel_of_correction(p: &[f32], map: &NetworkMap, t: f64, truth: &[f32]) -> f64 {
    let (o, s) = (map.norm.offset, map.norm.scale);
    absrel_of_depth(p, truth, map.kind, |v| (v - o) / s - t)
}

/// [`absrel_of_correction`] for each shift of `ts`, as [shift, AbsRel]: a depth map's pixels
/// with data are picked and normalised once for all shifts (the same values, so the same
/// bits); a disparity map goes the way of [`absrel_of_correction`] for each.
pub fn absrel_of_corrections(p: &[f32], map: &NetworkMap, ts: impl Iterator<Item = f64>, truth: &[f32]) -> Vec<[f64; 2]> {
    if map.kind != MapKind::Depth {
        return ts.map(|t| [t, absrel_of_correction(p, map, t, truth)]).collect();
    }
    let (o, s) = (map.norm.offset, map.norm.scale);
    let (base, gt): (Vec<f64>, Vec<f64>) = p.iter().zip(truth).filter(|(&p, &g)| p > 0.0 && g > 0.0).map(|(&p, &g)| ((p as f64 - o) / s, g as f64)).unzip();
    let mut pred = vec![0.0; base.len()];
    ts.map(|t| {
        if base.is_empty() {
            return [t, 0.0];
        }
        pred.iter_mut().zip(&base).for_each(|(q, b)| *q = b - t);
        [t, absrel_scale_aligned(&pred, &gt)]
    })
    .collect()
}

/// Scale-aligned AbsRel of the map `p` itself: as a depth map, or for a disparity map its
/// plain inversion 1 / q.
pub fn absrel_of_map(p: &[f32], kind: MapKind, truth: &[f32]) -> f64 {
    absrel_of_depth(p, truth, kind, |v| v)
}

/// AbsRel of the depth that `kind` reads off `value(p)` at each pixel with data.
fn absrel_of_depth(p: &[f32], truth: &[f32], kind: MapKind, value: impl Fn(f64) -> f64) -> f64 {
    let (mut pred, mut gt, mut lost) = (Vec::new(), Vec::new(), 0usize);
    for (&p, &g) in p.iter().zip(truth).filter(|(&p, &g)| p > 0.0 && g > 0.0) {
        match kind {
            // Depth maps as they always were: a corrected depth below 0 is scored as it is.
            MapKind::Depth => {
                pred.push(value(p as f64));
                gt.push(g as f64);
            }
            MapKind::Disparity => {
                let z = kind.depth_of(value(p as f64), 0.0);
                if z.is_finite() && z > 0.0 {
                    pred.push(z);
                    gt.push(g as f64);
                } else {
                    lost += 1;
                }
            }
        }
    }
    let n = pred.len() + lost;
    if n == 0 {
        return 0.0;
    }
    (absrel_scale_aligned(&pred, &gt) * pred.len() as f64 + lost as f64) / n as f64
}

/// AUC of the error curve up to `t`: the mean of max(0, 1 - e / t).
pub fn auc(errors: &[f64], t: f64) -> f64 {
    mean(errors.iter().map(|e| (1.0 - e / t).max(0.0)))
}

pub(crate) fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub(crate) fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The constant vertical FOV (0.25-degree steps, 5-150) with the lowest mean |FOV error|.
pub(crate) fn best_constant_fov(results: &[FrameResult]) -> f64 {
    (20..=600)
        .map(|i| i as f64 * 0.25)
        .min_by(|a, b| {
            let cost = |c: f64| mean(results.iter().map(|r| (c - r.true_fov_deg).abs()));
            cost(*a).total_cmp(&cost(*b))
        })
        .unwrap_or(60.0)
}
