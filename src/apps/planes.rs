//! Focal and shift from the geometry alone: no training, no network.
//!
//! Rooms, streets and furniture are mostly planes at right angles. A wrong depth shift
//! bends planes (a plane's points r (z + e) no longer lie on one plane unless e = 0, for rays
//! r), while a wrong focal keeps them planar but changes the angles between them: unprojecting
//! with f0 instead of the true f scales x and y by k = f0 / f against z, so a true normal n
//! appears as n' ~ (k nx, k ny, nz), and two planes that are orthogonal in the truth satisfy
//! (n1x n2x + n1y n2y) / k^2 + n1z n2z = 0 in the wrong cloud's normals. So:
//!
//! 1. planes are found by RANSAC on a subsampled cloud (local three-point samples, then a
//!    least-squares refit of each plane's inliers);
//! 2. the shift is the one that makes those regions flattest (their summed squared
//!    thickness, relative to their depth, over a grid and then a golden-section search;
//!    the planes are found again at the new shift, a few rounds);
//! 3. the focal ratio k = f_input / f_true solves the orthogonality equation for each pair of
//!    plane orientations (fragments of one plane and parallel planes vote once), and the
//!    value that makes the most (area-weighted) pairs orthogonal wins; pairs whose angle
//!    barely moves with k (both planes parallel to the optical axis, or facing the camera)
//!    do not vote.
//!
//! The solver gives up ([`Solution::focal_ok`] false) when no well-conditioned pair agrees:
//! one wall, a floor alone, a top-down view of a table.

use nalgebra::{Matrix3, Vector3};
use rand::RngExt;
use serde::Serialize;

use crate::geometry::camera::Intrinsics;
use crate::sample::NetworkMap;

/// Settings of the solver; the defaults suit maps of any size (they are subsampled).
#[derive(Clone, Debug)]
pub struct PlaneOptions {
    /// Samples along the longer image side (the map is subsampled to this grid).
    pub grid: usize,
    /// Planes looked for at most, largest first.
    pub max_planes: usize,
    /// A plane must hold at least this share of the samples.
    pub min_share: f64,
    /// Inlier distance, relative to the point's depth, at first; it halves each round down
    /// to `min_tolerance` (real sensors' noise: a tighter one breaks a noisy plane into
    /// fragments).
    pub tolerance: f64,
    pub min_tolerance: f64,
    /// Three-point hypotheses per plane.
    pub hypotheses: usize,
    /// Shift / plane rounds.
    pub rounds: usize,
    /// Angles within this many degrees of 90 count as orthogonal.
    pub angle_tolerance_deg: f64,
    /// A pair votes only if its angle changes by at least this many degrees when k changes
    /// by 10 % (otherwise its equation says little about k).
    pub min_sensitivity_deg: f64,
    /// Orientation pairs that must agree for the focal to be trusted (a room corner seen
    /// with its floor gives one: the floor is often too level to vote).
    pub min_pairs: usize,
    /// Seed of the RANSAC draws (the same map gives the same answer).
    pub seed: u64,
}

impl Default for PlaneOptions {
    fn default() -> Self {
        Self {
            grid: 96,
            max_planes: 8,
            min_share: 0.02,
            tolerance: 0.02,
            min_tolerance: 0.004,
            hypotheses: 300,
            rounds: 5,
            angle_tolerance_deg: 3.0,
            min_sensitivity_deg: 1.0,
            min_pairs: 1,
            seed: 0,
        }
    }
}

/// A plane found in the cloud: unit normal n and offset d (n . x = d), the samples on it.
#[derive(Clone, Debug, Serialize)]
pub struct FoundPlane {
    pub normal: [f64; 3],
    pub offset: f64,
    /// Share of the samples.
    pub share: f64,
    /// RMS distance of its samples to the plane, relative to their mean depth.
    pub thickness: f64,
    #[serde(skip)]
    members: Vec<u32>,
    /// Variance of the members' normalised depth (plus a floor: a wall facing the camera
    /// has none), the scale of `flatness`.
    #[serde(skip)]
    depth_variance: f64,
}

/// What the solver found.
#[derive(Clone, Debug, Serialize)]
pub struct Solution {
    /// The shift T in normalised-depth units (subtracted: d = N(p) - T).
    pub shift: f64,
    /// k = f_input / f_true (the focal network's convention: the focal divides by it).
    pub focal_ratio: f64,
    /// Whether enough plane pairs agree on `focal_ratio`.
    pub focal_ok: bool,
    /// Whether the planes constrain the shift (some plane is oblique enough to bend).
    pub shift_ok: bool,
    /// Pairs of plane orientations that agree on the chosen focal, and how many voted at all.
    pub agreeing_pairs: usize,
    pub voting_pairs: usize,
    pub planes: Vec<FoundPlane>,
}

/// The subsampled map: each sample's ray (with the initial focal) and normalised depth.
struct Samples {
    rays: Vec<Vector3<f64>>,
    dn: Vec<f64>,
    /// Grid position of each sample, for local hypotheses.
    cell: Vec<(i32, i32)>,
    /// Sample index by grid cell (u32::MAX: none).
    grid: Vec<u32>,
    gw: i32,
    gh: i32,
}

impl Samples {
    fn of(map: &NetworkMap, k0: &Intrinsics, grid: usize) -> Self {
        let step = (map.width.max(map.height) / grid.max(1)).max(1);
        let (gw, gh) = (map.width.div_ceil(step) as i32, map.height.div_ceil(step) as i32);
        let mut s = Samples { rays: Vec::new(), dn: Vec::new(), cell: Vec::new(), grid: vec![u32::MAX; (gw * gh) as usize], gw, gh };
        for gy in 0..gh {
            for gx in 0..gw {
                let (u, v) = (gx as usize * step, gy as usize * step);
                let z = map.dn[v * map.width + u];
                if z.is_finite() {
                    s.grid[(gy * gw + gx) as usize] = s.rays.len() as u32;
                    s.rays.push(Vector3::new((u as f64 - k0.cx) / k0.fx, (v as f64 - k0.cy) / k0.fy, 1.0));
                    s.dn.push(z as f64);
                    s.cell.push((gx, gy));
                }
            }
        }
        s
    }

    fn point(&self, i: usize, t: f64) -> Vector3<f64> {
        self.rays[i] * (self.dn[i] - t)
    }
}

/// Least-squares plane of points (centroid and the covariance's smallest eigenvector): the
/// normal (towards the camera), offset, and mean squared distance.
fn fit_plane(points: impl Iterator<Item = Vector3<f64>>) -> Option<(Vector3<f64>, f64, f64, f64)> {
    let (mut sum, mut outer, mut n) = (Vector3::zeros(), Matrix3::zeros(), 0usize);
    let mut zsum = 0.0;
    for p in points {
        sum += p;
        outer += p * p.transpose();
        zsum += p.z;
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let c = sum / n as f64;
    let cov = outer / n as f64 - c * c.transpose();
    let eig = cov.symmetric_eigen();
    let i = eig.eigenvalues.imin();
    let mut normal: Vector3<f64> = eig.eigenvectors.column(i).into_owned();
    if normal.dot(&c) > 0.0 {
        normal = -normal;
    }
    Some((normal, normal.dot(&c), eig.eigenvalues[i].max(0.0), zsum / n as f64))
}

/// Sequential RANSAC at shift `t`: the largest planes, each refit to its inliers.
fn find_planes(s: &Samples, t: f64, o: &PlaneOptions, rng: &mut impl rand::Rng) -> Vec<FoundPlane> {
    let n = s.rays.len();
    let pts: Vec<Vector3<f64>> = (0..n).map(|i| s.point(i, t)).collect();
    let mut free: Vec<bool> = pts.iter().map(|p| p.z > 0.0).collect();
    let min_count = ((o.min_share * n as f64).ceil() as usize).max(12);
    let reach = (s.gw.max(s.gh) / 12).max(3);
    let inliers = |normal: &Vector3<f64>, d: f64, free: &[bool], tol: f64| -> Vec<u32> {
        (0..n).filter(|&i| free[i] && (normal.dot(&pts[i]) - d).abs() < tol * pts[i].z).map(|i| i as u32).collect()
    };
    let mut planes = Vec::new();
    for _ in 0..o.max_planes {
        let candidates: Vec<usize> = (0..n).filter(|&i| free[i]).collect();
        if candidates.len() < min_count {
            break;
        }
        let mut best: Option<(usize, Vector3<f64>, f64)> = None;
        for _ in 0..o.hypotheses {
            let a = candidates[rng.random_range(0..candidates.len())];
            let (ax, ay) = s.cell[a];
            let mut pick = || {
                for _ in 0..8 {
                    let (x, y) = (ax + rng.random_range(-reach..=reach), ay + rng.random_range(-reach..=reach));
                    if x >= 0 && y >= 0 && x < s.gw && y < s.gh {
                        let j = s.grid[(y * s.gw + x) as usize];
                        if j != u32::MAX && free[j as usize] && j as usize != a {
                            return Some(j as usize);
                        }
                    }
                }
                None
            };
            let (Some(b), Some(c)) = (pick(), pick()) else { continue };
            let normal = (pts[b] - pts[a]).cross(&(pts[c] - pts[a]));
            let len = normal.norm();
            if len < 1e-12 || b == c {
                continue;
            }
            let normal = normal / len;
            let d = normal.dot(&pts[a]);
            let count = (0..n).filter(|&i| free[i] && (normal.dot(&pts[i]) - d).abs() < o.tolerance * pts[i].z).count();
            if best.as_ref().is_none_or(|b| count > b.0) {
                best = Some((count, normal, d));
            }
        }
        let Some((count, normal, d)) = best else { break };
        if count < min_count {
            break;
        }
        // Refit to the inliers, then take the inliers of the refit plane, twice.
        let (mut normal, mut d) = (normal, d);
        let mut members = inliers(&normal, d, &free, o.tolerance);
        for _ in 0..2 {
            let Some((nn, dd, _, _)) = fit_plane(members.iter().map(|&i| pts[i as usize])) else { break };
            normal = nn;
            d = dd;
            members = inliers(&normal, d, &free, o.tolerance);
        }
        if members.len() < min_count {
            break;
        }
        for &i in &members {
            free[i as usize] = false;
        }
        // The plane's core: members whose four grid neighbours are members too. Samples of
        // another surface near the line where it meets this plane lie within the tolerance
        // but not on the plane; they sit on the region's border.
        let on: std::collections::HashSet<u32> = members.iter().copied().collect();
        let core: Vec<u32> = members
            .iter()
            .copied()
            .filter(|&i| {
                let (x, y) = s.cell[i as usize];
                [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().all(|(dx, dy)| {
                    let (x, y) = (x + dx, y + dy);
                    x >= 0 && y >= 0 && x < s.gw && y < s.gh && on.contains(&s.grid[(y * s.gw + x) as usize])
                })
            })
            .collect();
        let members = if core.len() >= 12 { core } else { members };
        let (normal, d, msd, zmean) = fit_plane(members.iter().map(|&i| pts[i as usize])).expect("a plane has points");
        let m = members.len() as f64;
        let mean = members.iter().map(|&i| s.dn[i as usize]).sum::<f64>() / m;
        let var = members.iter().map(|&i| (s.dn[i as usize] - mean).powi(2)).sum::<f64>() / m;
        planes.push(FoundPlane {
            normal: [normal.x, normal.y, normal.z],
            offset: d,
            share: members.len() as f64 / n as f64,
            thickness: msd.sqrt() / zmean.abs().max(1e-12),
            members,
            depth_variance: var + 1e-4 * mean * mean,
        });
    }
    planes
}

/// How far the planes' member samples are from planar at shift `t`: per plane, the squared
/// thickness over the variance of its samples' normalised depth (which does not depend on
/// `t`), weighted by its size; infinite when a member falls behind the camera. Thickness
/// relative to the depth itself would not do: every region flattens onto z = const as
/// t -> -inf.
fn flatness(s: &Samples, planes: &[FoundPlane], t: f64) -> f64 {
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
fn flattest_shift(s: &Samples, planes: &[FoundPlane], lo: f64, hi: f64) -> f64 {
    const STEPS: usize = 48;
    let at = |i: usize| lo + (hi - lo) * i as f64 / STEPS as f64;
    let best = (0..=STEPS).min_by(|&a, &b| flatness(s, planes, at(a)).total_cmp(&flatness(s, planes, at(b)))).unwrap_or(0);
    let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(STEPS)));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (flatness(s, planes, c), flatness(s, planes, d));
    for _ in 0..60 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = flatness(s, planes, c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = flatness(s, planes, d);
        }
    }
    0.5 * (a + b)
}

/// The angle (degrees) between two wrong-focal normals once x and y are divided by k.
fn true_angle(n1: &[f64; 3], n2: &[f64; 3], k: f64) -> f64 {
    let a = Vector3::new(n1[0] / k, n1[1] / k, n1[2]).normalize();
    let b = Vector3::new(n2[0] / k, n2[1] / k, n2[2]).normalize();
    a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Planes grouped by orientation (normals within `angle_deg`, either sign): parallel planes
/// and fragments of one plane say the same about the focal, so they vote once, with their
/// summed share. Returns each group's share-weighted mean normal and share.
fn orientation_groups(planes: &[FoundPlane], angle_deg: f64) -> Vec<([f64; 3], f64)> {
    let cos = angle_deg.to_radians().cos();
    let mut groups: Vec<(Vector3<f64>, f64)> = Vec::new();
    let mut sorted: Vec<&FoundPlane> = planes.iter().collect();
    sorted.sort_by(|a, b| b.share.total_cmp(&a.share));
    for p in sorted {
        let n = Vector3::from(p.normal);
        match groups.iter_mut().find(|(g, _)| g.normalize().dot(&n).abs() > cos) {
            Some((g, share)) => {
                let n = if g.dot(&n) < 0.0 { -n } else { n };
                *g += n * p.share;
                *share += p.share;
            }
            None => groups.push((n * p.share, p.share)),
        }
    }
    groups
        .into_iter()
        .map(|(g, share)| {
            let g = g.normalize();
            ([g.x, g.y, g.z], share)
        })
        .collect()
}

/// The focal ratio k on which the most orientation pairs agree, with (agreeing, voting)
/// counts.
fn orthogonal_focal(planes: &[FoundPlane], o: &PlaneOptions) -> Option<(f64, usize, usize)> {
    let groups = orientation_groups(planes, 2.0 * o.angle_tolerance_deg);
    // (k, weight, pair) for every well-conditioned pair with a solution.
    let mut votes = Vec::new();
    for i in 0..groups.len() {
        for j in i + 1..groups.len() {
            let (a, b) = (&groups[i].0, &groups[j].0);
            let c = -(a[0] * b[0] + a[1] * b[1]) / (a[2] * b[2]);
            if !(c.is_finite() && c > 0.0) {
                continue;
            }
            let k = c.sqrt();
            if !(0.1..10.0).contains(&k) {
                continue;
            }
            let sensitivity = (true_angle(a, b, k * 1.1) - true_angle(a, b, k / 1.1)).abs();
            if sensitivity < o.min_sensitivity_deg {
                continue;
            }
            votes.push((k, groups[i].1.min(groups[j].1), (i, j)));
        }
    }
    if votes.is_empty() {
        return None;
    }
    let agreeing = |k: f64| -> Vec<usize> {
        (0..votes.len())
            .filter(|&v| {
                let (i, j) = votes[v].2;
                (true_angle(&groups[i].0, &groups[j].0, k) - 90.0).abs() < o.angle_tolerance_deg
            })
            .collect()
    };
    let score = |k: f64| agreeing(k).iter().map(|&v| votes[v].1).sum::<f64>();
    let best = votes.iter().map(|v| v.0).max_by(|a, b| score(*a).total_cmp(&score(*b)))?;
    // The weighted mean of log k over the agreeing pairs.
    let inl = agreeing(best);
    let (sw, swl) = inl.iter().fold((0.0, 0.0), |(sw, swl), &v| (sw + votes[v].1, swl + votes[v].1 * votes[v].0.ln()));
    Some(((swl / sw).exp(), inl.len(), votes.len()))
}

/// Solves a map's shift and focal ratio from its planes, seen with the initial intrinsics
/// `k0`, with shifts searched in `shift_bounds` (lowest, highest).
///
/// In exact arithmetic the answer does not depend on `k0` (a wrong focal maps planes to
/// planes), but the plane search measures distances in the distorted cloud, so its answer
/// would drift with the initial guess. It therefore always works in the cloud seen with a
/// 60-degree vertical FOV (`k0`'s principal point and aspect kept) and returns the ratio to
/// `k0`'s focal: the same focal from any initial guess.
pub fn solve(map: &NetworkMap, k0: &Intrinsics, shift_bounds: [f64; 2], o: &PlaneOptions) -> Solution {
    let f = crate::geometry::camera::focal_from_fov(REFERENCE_FOV_DEG, map.height);
    let k_ref = Intrinsics { fx: f * k0.fx / k0.fy, fy: f, ..*k0 };
    let sol = solve_once(map, &k_ref, shift_bounds, o);
    // Found focal: f / a_ref; its ratio to k0's: k0.fy / (f / a_ref).
    Solution { focal_ratio: if sol.focal_ok { sol.focal_ratio * k0.fy / f } else { 1.0 }, ..sol }
}

/// The vertical FOV of the cloud the solver searches (see [`solve`]).
pub const REFERENCE_FOV_DEG: f64 = 60.0;

fn solve_once(map: &NetworkMap, k0: &Intrinsics, shift_bounds: [f64; 2], o: &PlaneOptions) -> Solution {
    let s = Samples::of(map, k0, o.grid);
    let mut rng = crate::util::seed::rng(o.seed, &[b"planes"]);
    let [lo, hi] = shift_bounds;
    let mut t = 0.0f64.clamp(lo, hi);
    let mut planes = find_planes(&s, t, o, &mut rng);
    let mut shift_ok = false;
    for round in 0..o.rounds {
        if planes.is_empty() {
            break;
        }
        // The tolerance tightens as the shift settles (bent planes need a loose one).
        let tol = PlaneOptions { tolerance: (o.tolerance * 0.5f64.powi(round as i32 + 1)).max(o.min_tolerance), ..o.clone() };
        let t_new = flattest_shift(&s, &planes, lo, hi);
        // The shift is constrained when moving it by 0.1 (a tenth of the normalised depth
        // scale) makes the planes clearly less flat (on the sides inside the bounds).
        let f = flatness(&s, &planes, t_new);
        let side = |t: f64| if (lo..=hi).contains(&t) { flatness(&s, &planes, t) } else { f64::INFINITY };
        let near = side(t_new - 0.1).min(side(t_new + 0.1));
        shift_ok = near.is_finite() && near > 2.0 * f + 1e-12;
        let moved = (t_new - t).abs();
        t = t_new;
        let refit = find_planes(&s, t, &tol, &mut rng);
        if refit.len() < 2 && planes.len() >= 2 {
            break;
        }
        planes = refit;
        if moved < 1e-7 && round > 0 {
            break;
        }
    }
    let focal = orthogonal_focal(&planes, o);
    let (focal_ratio, agreeing, voting) = focal.unwrap_or((1.0, 0, 0));
    Solution { shift: t, focal_ratio, focal_ok: agreeing >= o.min_pairs, shift_ok, agreeing_pairs: agreeing, voting_pairs: voting, planes }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::boxrooms::{BoxRoomsConfig, RoomView};
    use crate::sample::network_map;

    /// A box room, its depth shifted by `shift` and seen with the focal scaled by k.
    fn case(index: usize, shift: f64, k: f64) -> (Solution, f64, f64) {
        let cfg = BoxRoomsConfig::default();
        let view = RoomView::generate(&cfg, index);
        let depth = view.render_depth();
        let p: Vec<f32> = depth.iter().map(|&d| (d as f64 + shift) as f32).collect();
        let map = network_map(&p, view.width, view.height, &crate::factory::config::BuildConfig::defaults().normalisation, 0.0).unwrap();
        let k0 = view.intrinsics.with_focal_scaled(k);
        let truth = map.norm.target_for(shift);
        let sol = solve(&map, &k0, [-2.0, 0.9 * map.range.0 as f64], &PlaneOptions::default());
        (sol, truth, k)
    }

    #[test]
    fn recovers_a_box_rooms_focal_and_shift() {
        let mut solved = 0;
        for (index, shift, k) in [(3, 1.5, 1.3), (7, -0.4, 0.7), (11, 0.8, 1.0), (19, 2.0, 1.6)] {
            let (sol, truth, k) = case(index, shift, k);
            if !sol.focal_ok {
                continue;
            }
            solved += 1;
            assert!((sol.shift - truth).abs() < 1e-3, "room {index}: shift {} vs {truth}", sol.shift);
            assert!((sol.focal_ratio / k - 1.0).abs() < 1e-3, "room {index}: k {} vs {k} ({} planes)", sol.focal_ratio, sol.planes.len());
        }
        assert!(solved >= 3, "only {solved} of 4 rooms solved");
    }

    #[test]
    fn declines_a_view_without_orthogonal_pairs() {
        // Room 7's view holds one wall and box faces parallel to it: no pair constrains k.
        let (sol, truth, _) = case(7, -0.4, 0.7);
        assert!(!sol.focal_ok && sol.agreeing_pairs == 0, "{sol:?}");
        assert_eq!(sol.focal_ratio, 1.0);
        // The shift still follows from the bent planes.
        assert!((sol.shift - truth).abs() < 1e-3, "{} vs {truth}", sol.shift);
    }

    #[test]
    fn orthogonality_equation() {
        // Two orthogonal planes (a room corner seen at 45 degrees), seen with k = 1.5: the
        // normals in the wrong cloud are (k nx, k ny, nz) normalised.
        let k = 1.5;
        let wrong = |n: [f64; 3]| {
            let v = Vector3::new(k * n[0], k * n[1], n[2]).normalize();
            FoundPlane { normal: [v.x, v.y, v.z], offset: 1.0, share: 0.4, thickness: 0.0, members: Vec::new(), depth_variance: 1.0 }
        };
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let planes = vec![wrong([s, 0.0, -s]), wrong([-s, 0.0, -s]), wrong([0.0, -1.0, 0.0])];
        let (found, agreeing, _) = orthogonal_focal(&planes, &PlaneOptions::default()).unwrap();
        assert!((found - k).abs() < 1e-9, "{found}");
        assert_eq!(agreeing, 1, "the floor pairs do not depend on k");
        assert!((true_angle(&planes[0].normal, &planes[1].normal, k) - 90.0).abs() < 1e-9);
    }
}
