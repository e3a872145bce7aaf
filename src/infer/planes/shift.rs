//! The shift: for a depth map the one that makes the planes flattest, for a disparity map
//! the one that makes them most square (a disparity shift keeps planes planar).

use super::focal::true_angle;
use super::samples::{find_planes, fit_plane, Samples};
use super::{FoundPlane, PlaneOptions};

/// How far the planes' member samples are from planar at shift `t`: per plane, the squared
/// thickness over the variance of its samples' normalised depth (which does not depend on
/// `t`), weighted by its size; infinite when a member falls behind the camera. Thickness
/// relative to the depth itself would not do: every region flattens onto z = const as
/// t -> -inf. Depth maps only: a disparity shift keeps planes flat ([`squarest_planes`]).
pub(super) fn flatness(s: &Samples, planes: &[FoundPlane], t: f64) -> f64 {
    let mut total = 0.0;
    for p in planes {
        if p.members.iter().any(|&i| s.dn[i as usize] - t <= 0.0) {
            return f64::INFINITY;
        }
        let Some((_, _, msd, _)) = fit_plane(p.members.iter().map(|&i| s.point(i as usize, t))) else { continue };
        total += p.share * msd / p.depth_variance;
    }
    total
}

/// The shift in [lo, hi] that flattens `planes` most: a grid, then golden-section search
/// around its best point.
pub(super) fn flattest_shift(s: &Samples, planes: &[FoundPlane], lo: f64, hi: f64) -> f64 {
    const STEPS: usize = 48;
    let at = |i: usize| lo + (hi - lo) * i as f64 / STEPS as f64;
    let best = (0..=STEPS).min_by(|&a, &b| flatness(s, planes, at(a)).total_cmp(&flatness(s, planes, at(b)))).unwrap_or(0);
    golden_min(&|t| flatness(s, planes, t), at(best.saturating_sub(1)), at((best + 1).min(STEPS)))
}

/// The minimum of `f` in [a, b] by golden-section search (60 steps).
pub(super) fn golden_min(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..60 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// A depth map's shift: the one that makes its planes flattest (planes found again at the
/// new shift with a tightening tolerance, a few rounds); with the final planes, whether
/// the shift is constrained, and their flatness over the searched shifts.
pub(super) fn flattest_planes(s: &Samples, [lo, hi]: [f64; 2], o: &PlaneOptions, rng: &mut impl rand::Rng) -> (f64, Vec<FoundPlane>, bool, Vec<[f64; 2]>) {
    let mut t = 0.0f64.clamp(lo, hi);
    let mut planes = find_planes(s, t, o, rng);
    let mut shift_ok = false;
    for round in 0..o.rounds {
        if planes.is_empty() {
            break;
        }
        // The tolerance tightens as the shift settles (bent planes need a loose one).
        let tol = PlaneOptions { tolerance: (o.tolerance * 0.5f64.powi(round as i32 + 1)).max(o.min_tolerance), ..o.clone() };
        let t_new = flattest_shift(s, &planes, lo, hi);
        // The shift is constrained when moving it by 0.1 (a tenth of the normalised depth
        // scale) makes the planes clearly less flat (on the sides inside the bounds).
        let f = flatness(s, &planes, t_new);
        let side = |t: f64| if (lo..=hi).contains(&t) { flatness(s, &planes, t) } else { f64::INFINITY };
        let near = side(t_new - 0.1).min(side(t_new + 0.1));
        shift_ok = near.is_finite() && near > 2.0 * f + 1e-12;
        let moved = (t_new - t).abs();
        t = t_new;
        let refit = find_planes(s, t, &tol, rng);
        if refit.len() < 2 && planes.len() >= 2 {
            break;
        }
        planes = refit;
        if moved < 1e-7 && round > 0 {
            break;
        }
    }
    // The final planes' flatness over the searched shifts, the found shift and 0 included.
    let profile = profile_of(&planes, lo, hi, t, |t| flatness(s, &planes, t));
    (t, planes, shift_ok, profile)
}

/// `cost` at 97 shifts over [lo, hi], the found shift `t` and 0 (empty without planes).
pub(super) fn profile_of(planes: &[FoundPlane], lo: f64, hi: f64, t: f64, cost: impl Fn(f64) -> f64) -> Vec<[f64; 2]> {
    if planes.is_empty() {
        return Vec::new();
    }
    const STEPS: usize = 96;
    let mut ts: Vec<f64> = (0..=STEPS).map(|i| lo + (hi - lo) * i as f64 / STEPS as f64).collect();
    ts.extend([t, 0.0f64.clamp(lo, hi)]);
    ts.sort_by(f64::total_cmp);
    ts.dedup();
    ts.into_iter().map(|t| [t, cost(t)]).collect()
}

/// The planes refit to their members' points at shift `t`.
pub(super) fn planes_at(s: &Samples, planes: &[FoundPlane], t: f64) -> Vec<FoundPlane> {
    planes
        .iter()
        .filter_map(|p| {
            let (normal, offset, msd, zmean) = fit_plane(p.members.iter().map(|&i| s.point(i as usize, t)))?;
            Some(FoundPlane { normal: [normal.x, normal.y, normal.z], offset, thickness: msd.sqrt() / zmean.abs().max(1e-12), ..p.clone() })
        })
        .collect()
}

/// How far planes are from a Manhattan world seen with focal ratio k: per pair of planes
/// (weighted by the smaller share), the squared angle to the nearer of parallel and
/// orthogonal, at most `cap_deg` (pairs at other angles then cost the same whatever the
/// shift), over the summed weight.
pub(super) fn manhattan_cost(planes: &[FoundPlane], k: f64, cap_deg: f64) -> f64 {
    let (mut cost, mut weight) = (0.0, 0.0);
    for i in 0..planes.len() {
        for j in i + 1..planes.len() {
            let angle = true_angle(&planes[i].normal, &planes[j].normal, k);
            let folded = if angle > 90.0 { 180.0 - angle } else { angle };
            let w = planes[i].share.min(planes[j].share);
            cost += w * folded.min(90.0 - folded).min(cap_deg).powi(2);
            weight += w;
        }
    }
    if weight > 0.0 {
        cost / weight
    } else {
        f64::INFINITY
    }
}

/// The lowest [`manhattan_cost`] over focal ratios 0.4-2.5 (a log grid, then a finer one
/// around its best point).
pub(super) fn manhattan_at(planes: &[FoundPlane]) -> f64 {
    const CAP_DEG: f64 = 10.0;
    const STEPS: i32 = 48;
    let (lo, hi) = (0.4f64.ln(), 2.5f64.ln());
    let k = |i: f64| (lo + (hi - lo) * i / STEPS as f64).exp();
    let best = (0..=STEPS).min_by(|&a, &b| manhattan_cost(planes, k(a as f64), CAP_DEG).total_cmp(&manhattan_cost(planes, k(b as f64), CAP_DEG))).unwrap_or(0);
    (0..=40).map(|i| k(best as f64 - 1.0 + i as f64 / 20.0)).map(|k| manhattan_cost(planes, k, CAP_DEG)).fold(f64::INFINITY, f64::min)
}

/// A disparity map's shift. A disparity shift keeps every plane a plane (a plane's inverse
/// depth is affine in the image, and so is the shifted one: the shift is a projective map
/// of space), so flatness cannot see it; it tilts each plane by an amount that grows with
/// its distance, which breaks right angles and parallels. The planes are found once and
/// the shift is the one at which they are closest to a Manhattan world (pairs parallel or
/// orthogonal for some focal: [`manhattan_at`]): a grid, then a finer grid around its best
/// point. Constrained when a shift 0.1 away on either side costs clearly more; the
/// profile holds that cost (lower is better, as flatness).
pub(super) fn squarest_planes(s: &Samples, [lo, hi]: [f64; 2], o: &PlaneOptions, rng: &mut impl rand::Rng) -> (f64, Vec<FoundPlane>, bool, Vec<[f64; 2]>) {
    let t0 = 0.0f64.clamp(lo, hi);
    let mut planes = find_planes(s, t0, o, rng);
    for round in 0..o.rounds.min(2) {
        let tol = PlaneOptions { tolerance: (o.tolerance * 0.25f64.powi(round as i32 + 1)).max(o.min_tolerance), ..o.clone() };
        let refit = find_planes(s, t0, &tol, rng);
        if refit.len() < 2 && planes.len() >= 2 {
            break;
        }
        planes = refit;
    }
    if planes.len() < 2 {
        return (t0, planes, false, Vec::new());
    }
    let cost = |t: f64| manhattan_at(&planes_at(s, &planes, t));
    const STEPS: usize = 64;
    let at = |i: usize| lo + (hi - lo) * i as f64 / STEPS as f64;
    let best = (0..=STEPS).min_by(|&a, &b| cost(at(a)).total_cmp(&cost(at(b)))).unwrap_or(0);
    let t = golden_min(&cost, at(best.saturating_sub(1)), at((best + 1).min(STEPS)));
    let c = cost(t);
    let side = |x: f64| if (lo..=hi).contains(&x) { cost(x) } else { f64::INFINITY };
    let near = side(t - 0.1).min(side(t + 0.1));
    let shift_ok = near.is_finite() && near > 2.0 * c + 1e-6;
    let profile = profile_of(&planes, lo, hi, t, cost);
    (t, planes_at(s, &planes, t), shift_ok, profile)
}
