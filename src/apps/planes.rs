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
use crate::sample::{MapKind, NetworkMap};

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
    /// Inliers lie within this many standard deviations of the map's own depth noise at
    /// their depth (estimated from the map, [`Noise`]), when that is wider than the relative
    /// tolerance: a sensor's noise grows with depth (Kinect-class: with its square), so a
    /// fixed relative floor breaks far planes into fragments.
    pub noise_sigmas: f64,
    /// The bend ratio (flatness of the planes unshifted over their flatness at the found
    /// shift) at which the found shift is applied in full; at 1 (the map is as flat as
    /// given) none of it is, in between a share (see [`Solution::shift_confidence`]).
    pub full_bend: f64,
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
            noise_sigmas: 3.0,
            full_bend: 2.0,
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
    /// The focal found, in pixels of the map (the ratio to any initial focal f0 is
    /// f0 / focal_px); the reference cloud's focal when `focal_ok` is false.
    pub focal_px: f64,
    /// How sure the solver is of its focal, in [0, 1]: the product of the share of the voting
    /// weight that agrees (`agreement`), the margin over the best rival focal more than 15 %
    /// away (`margin`), the agreeing planes' area (`agreeing_area`, saturating at a quarter of
    /// the map) and the independent confirmations (1 - 2^-pairs: one pair always agrees with
    /// itself). 0 when no pair agrees.
    pub focal_confidence: f64,
    pub agreement: f64,
    pub margin: f64,
    pub agreeing_area: f64,
    /// How much flatter the planes are at the found shift than unshifted (flatness at 0 over
    /// flatness at `shift`; 1: the map is as flat as given).
    pub bend: f64,
    /// How sure the solver is that the map needs its shift, in [0, 1]: 0 where the shift is
    /// not constrained (`shift_ok` false) or the map is as flat as given, rising linearly
    /// with the bend ratio to 1 at [`PlaneOptions::full_bend`].
    pub shift_confidence: f64,
    /// The shift the planes justify: `shift` times `shift_confidence` (a map whose planes are
    /// as flat unshifted keeps its depth).
    pub shift_justified: f64,
    /// The map's relative depth noise (sd over depth) at its median depth, as estimated.
    pub noise_rel: f64,
    pub planes: Vec<FoundPlane>,
    /// The final planes' flatness over the searched shifts, (shift, flatness) in increasing
    /// shift: how any proposed shift (a network's) bends or flattens them. Empty without
    /// planes.
    #[serde(skip)]
    pub profile: Vec<[f64; 2]>,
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
    /// Each sample's noise (sd, in the map's normalised units), from the map's [`Noise`].
    sigma: Vec<f64>,
    noise: Noise,
    /// For a disparity map, its median N(q): a sample's point at shift t is its ray times
    /// the depth (median - t) / (N(q) - t) that the shifted disparity implies, as the
    /// networks' clouds (`crate::sample::network_cloud`). None for a depth map.
    disparity_median: Option<f64>,
}

/// The depth noise of a map as a function of its depth, estimated from the map itself: the
/// median absolute second difference of depth over `h` pixels (rows and columns; zero on a
/// plane up to its tiny perspective curvature, sqrt(6) sigma for independent noise), in four
/// depth quartiles, interpolated between them. Medians ignore the depth edges. Any sensor's
/// own noise model (Kinect-class ~ z^2, stereo, LiDAR) is read off the data, not assumed.
#[derive(Clone, Debug, Default)]
pub struct Noise {
    /// Bin centres (median normalised depth) and the sd there.
    depth: Vec<f64>,
    sigma: Vec<f64>,
}

impl Noise {
    pub fn of(map: &NetworkMap, h: usize) -> Self {
        let (w, hgt) = (map.width, map.height);
        let h = h.max(1);
        if w <= 2 * h || hgt <= 2 * h {
            return Self::default();
        }
        let at = |u: usize, v: usize| map.dn[v * w + u] as f64;
        // (depth, |second difference|) on a sparse lattice: enough for medians, cheap.
        let stride = (w.max(hgt) / 160).max(1);
        let mut obs: Vec<(f64, f64)> = Vec::new();
        for v in (h..hgt - h).step_by(stride) {
            for u in (h..w - h).step_by(stride) {
                let z = at(u, v);
                if !z.is_finite() {
                    continue;
                }
                for (a, b) in [(at(u - h, v), at(u + h, v)), (at(u, v - h), at(u, v + h))] {
                    if a.is_finite() && b.is_finite() {
                        obs.push((z, (a - 2.0 * z + b).abs()));
                    }
                }
            }
        }
        if obs.len() < 40 {
            return Self::default();
        }
        obs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let bins = 4;
        let (mut depth, mut sigma) = (Vec::new(), Vec::new());
        for b in 0..bins {
            let part = &obs[b * obs.len() / bins..(b + 1) * obs.len() / bins];
            let mut d: Vec<f64> = part.iter().map(|o| o.1).collect();
            d.sort_by(f64::total_cmp);
            depth.push(part[part.len() / 2].0);
            // median |N(0, 6 sigma^2)| = 0.6745 sqrt(6) sigma.
            sigma.push(d[d.len() / 2] / (0.6745 * 6f64.sqrt()));
        }
        Self { depth, sigma }
    }

    /// The noise sd at normalised depth `z` (0 when unknown).
    pub fn at(&self, z: f64) -> f64 {
        let (d, s) = (&self.depth, &self.sigma);
        if d.is_empty() {
            return 0.0;
        }
        if z <= d[0] {
            return s[0];
        }
        for i in 1..d.len() {
            if z <= d[i] {
                let f = if d[i] > d[i - 1] { (z - d[i - 1]) / (d[i] - d[i - 1]) } else { 1.0 };
                return s[i - 1] + f * (s[i] - s[i - 1]);
            }
        }
        s[s.len() - 1]
    }

    /// Relative noise (sd / depth) at the median depth.
    pub fn relative(&self) -> f64 {
        if self.depth.len() < 2 {
            return 0.0;
        }
        let m = self.depth.len() / 2;
        self.sigma[m] / self.depth[m].abs().max(1e-12)
    }
}

impl Samples {
    fn of(map: &NetworkMap, k0: &Intrinsics, grid: usize) -> Self {
        let step = (map.width.max(map.height) / grid.max(1)).max(1);
        let (gw, gh) = (map.width.div_ceil(step) as i32, map.height.div_ceil(step) as i32);
        // Noise at half the sample spacing: the scale the plane fits see.
        let noise = Noise::of(map, step.div_ceil(2));
        let mut s = Samples {
            rays: Vec::new(),
            dn: Vec::new(),
            cell: Vec::new(),
            grid: vec![u32::MAX; (gw * gh) as usize],
            gw,
            gh,
            sigma: Vec::new(),
            noise: Noise::default(),
            disparity_median: (map.kind == MapKind::Disparity).then_some(map.median as f64),
        };
        // A disparity map's farthest 2 % are left out: the shifts searched (up to 0.9 of
        // their disparity, `Pcm::shift_cap`) keep every other sample at a finite depth.
        let nearest_kept = if map.kind == MapKind::Disparity { map.low } else { f32::NEG_INFINITY };
        for gy in 0..gh {
            for gx in 0..gw {
                let (u, v) = (gx as usize * step, gy as usize * step);
                let z = map.dn[v * map.width + u];
                if z.is_finite() && z >= nearest_kept {
                    s.grid[(gy * gw + gx) as usize] = s.rays.len() as u32;
                    s.rays.push(Vector3::new((u as f64 - k0.cx) / k0.fx, (v as f64 - k0.cy) / k0.fy, 1.0));
                    s.dn.push(z as f64);
                    s.sigma.push(noise.at(z as f64));
                    s.cell.push((gx, gy));
                }
            }
        }
        s.noise = noise;
        s
    }

    /// Whether sample `i`'s point `q` lies on the plane (normal, d): within the relative
    /// tolerance of its depth, or within `sigmas` of its depth noise seen along the normal.
    fn on_plane(&self, i: usize, q: &Vector3<f64>, normal: &Vector3<f64>, d: f64, tol: f64, sigmas: f64, t: f64) -> bool {
        let noise = sigmas * self.depth_sigma(i, t, q.z) * normal.dot(&self.rays[i]).abs();
        (normal.dot(q) - d).abs() < (tol * q.z).max(noise)
    }

    /// Sample `i`'s depth noise at shift `t`, its point's depth being `z`: the map's own for
    /// depth; for disparity, carried through z = (m - t) / (q - t): dz = z dq / (q - t).
    fn depth_sigma(&self, i: usize, t: f64, z: f64) -> f64 {
        match self.disparity_median {
            None => self.sigma[i],
            Some(_) => self.sigma[i] * z / (self.dn[i] - t),
        }
    }

    fn point(&self, i: usize, t: f64) -> Vector3<f64> {
        match self.disparity_median {
            None => self.rays[i] * (self.dn[i] - t),
            Some(m) => self.rays[i] * ((m - t) / (self.dn[i] - t)),
        }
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
        (0..n).filter(|&i| free[i] && s.on_plane(i, &pts[i], normal, d, tol, o.noise_sigmas, t)).map(|i| i as u32).collect()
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
            let count = (0..n).filter(|&i| free[i] && s.on_plane(i, &pts[i], &normal, d, o.tolerance, o.noise_sigmas, t)).count();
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
        // A depth map's normalised depths do not move with t; a disparity map's implied
        // depths do (all tend to one depth as t -> -inf), so theirs is taken at t.
        let variance = match s.disparity_median {
            None => p.depth_variance,
            Some(_) => {
                let z: Vec<f64> = p.members.iter().map(|&i| s.point(i as usize, t).z).collect();
                let mean = z.iter().sum::<f64>() / z.len() as f64;
                z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / z.len() as f64 + 1e-12 * mean * mean
            }
        };
        total += p.share * msd / variance;
    }
    total
}

/// The shift in [lo, hi] that flattens `planes` most: a grid, then golden-section search
/// around its best point.
fn flattest_shift(s: &Samples, planes: &[FoundPlane], lo: f64, hi: f64) -> f64 {
    const STEPS: usize = 48;
    let at = |i: usize| lo + (hi - lo) * i as f64 / STEPS as f64;
    let best = (0..=STEPS).min_by(|&a, &b| flatness(s, planes, at(a)).total_cmp(&flatness(s, planes, at(b)))).unwrap_or(0);
    golden_min(&|t| flatness(s, planes, t), at(best.saturating_sub(1)), at((best + 1).min(STEPS)))
}

/// The minimum of `f` in [a, b] by golden-section search (60 steps).
fn golden_min(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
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

/// What the orientation pairs say about the focal ratio.
struct FocalVote {
    k: f64,
    agreeing: usize,
    voting: usize,
    /// Agreeing weight over voting weight.
    agreement: f64,
    /// 1 - (the best rival's weight, k more than 15 % away) / (the winner's weight).
    margin: f64,
    /// Share of the samples on the orientation groups of the agreeing pairs.
    area: f64,
}

/// The focal ratio k on which the most orientation pairs agree, with how strongly.
fn orthogonal_focal(planes: &[FoundPlane], o: &PlaneOptions) -> Option<FocalVote> {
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
    let k = (swl / sw).exp();
    let total: f64 = votes.iter().map(|v| v.1).sum();
    let rival = votes.iter().map(|v| v.0).filter(|r| (r / k).ln().abs() > 1.15f64.ln()).map(score).fold(0.0, f64::max);
    let mut on: Vec<usize> = inl.iter().flat_map(|&v| [votes[v].2 .0, votes[v].2 .1]).collect();
    on.sort_unstable();
    on.dedup();
    Some(FocalVote {
        k,
        agreeing: inl.len(),
        voting: votes.len(),
        agreement: sw / total,
        margin: (1.0 - rival / sw).max(0.0),
        area: on.iter().map(|&g| groups[g].1).sum(),
    })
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
    let focal_px = f / sol.focal_ratio;
    Solution { focal_ratio: if sol.focal_ok { k0.fy / focal_px } else { 1.0 }, focal_px, ..sol }
}

impl Solution {
    /// The planes' flatness at shift `t` (interpolated in [`Solution::profile`]; None without
    /// planes or outside the searched shifts).
    pub fn flatness_at(&self, t: f64) -> Option<f64> {
        profile_at(&self.profile, t)
    }

    /// The same answer seen from another initial focal `f0` (pixels): the solver works in
    /// its reference cloud, so only the ratio changes.
    pub fn seen_from(&self, f0: f64) -> Solution {
        Solution { focal_ratio: if self.focal_ok { f0 / self.focal_px } else { 1.0 }, ..self.clone() }
    }
}

/// A flatness profile's value at `t`: exact at its points, linear between them; None without
/// points or outside them.
fn profile_at(profile: &[[f64; 2]], t: f64) -> Option<f64> {
    let i = profile.partition_point(|q| q[0] < t);
    if i == profile.len() {
        return None;
    }
    let b = profile[i];
    if b[0] == t || i == 0 {
        return (b[0] == t).then_some(b[1]);
    }
    let a = profile[i - 1];
    let f = (t - a[0]) / (b[0] - a[0]);
    Some(if a[1].is_finite() && b[1].is_finite() { a[1] + f * (b[1] - a[1]) } else { f64::INFINITY })
}

/// A depth map's shift: the one that makes its planes flattest (planes found again at the
/// new shift with a tightening tolerance, a few rounds); with the final planes, whether
/// the shift is constrained, and their flatness over the searched shifts.
fn flattest_planes(s: &Samples, [lo, hi]: [f64; 2], o: &PlaneOptions, rng: &mut impl rand::Rng) -> (f64, Vec<FoundPlane>, bool, Vec<[f64; 2]>) {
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
fn profile_of(planes: &[FoundPlane], lo: f64, hi: f64, t: f64, cost: impl Fn(f64) -> f64) -> Vec<[f64; 2]> {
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
fn planes_at(s: &Samples, planes: &[FoundPlane], t: f64) -> Vec<FoundPlane> {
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
fn manhattan_cost(planes: &[FoundPlane], k: f64, cap_deg: f64) -> f64 {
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
fn manhattan_at(planes: &[FoundPlane]) -> f64 {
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
fn squarest_planes(s: &Samples, [lo, hi]: [f64; 2], o: &PlaneOptions, rng: &mut impl rand::Rng) -> (f64, Vec<FoundPlane>, bool, Vec<[f64; 2]>) {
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

/// The vertical FOV of the cloud the solver searches (see [`solve`]).
pub const REFERENCE_FOV_DEG: f64 = 60.0;

fn solve_once(map: &NetworkMap, k0: &Intrinsics, shift_bounds: [f64; 2], o: &PlaneOptions) -> Solution {
    let s = Samples::of(map, k0, o.grid);
    let mut rng = crate::util::seed::rng(o.seed, &[b"planes"]);
    let (t, planes, shift_ok, profile) = match s.disparity_median {
        None => flattest_planes(&s, shift_bounds, o, &mut rng),
        Some(_) => squarest_planes(&s, shift_bounds, o, &mut rng),
    };
    let vote = orthogonal_focal(&planes, o).unwrap_or(FocalVote { k: 1.0, agreeing: 0, voting: 0, agreement: 0.0, margin: 0.0, area: 0.0 });
    let focal_ok = vote.agreeing >= o.min_pairs;
    let focal_confidence = if focal_ok { vote.agreement * vote.margin * (vote.area / 0.25).min(1.0) * (1.0 - 0.5f64.powi(vote.agreeing as i32)) } else { 0.0 };
    // Do no harm: how much flatter the shift makes the planes than the map as given.
    let bend = match (profile_at(&profile, 0.0), profile_at(&profile, t)) {
        // A floor far below any sensor's noise (thickness 3e-5 of the planes' depth spread)
        // keeps rounding on noise-free planes from reading as a bend.
        (Some(f0), Some(ft)) => ((f0 + 1e-9) / (ft + 1e-9)).max(1.0),
        _ => f64::INFINITY,
    };
    let shift_confidence = if shift_ok { ((bend - 1.0) / (o.full_bend - 1.0).max(1e-9)).clamp(0.0, 1.0) } else { 0.0 };
    Solution {
        shift: t,
        focal_ratio: vote.k,
        focal_ok,
        shift_ok,
        agreeing_pairs: vote.agreeing,
        voting_pairs: vote.voting,
        focal_px: k0.fy,
        focal_confidence,
        agreement: vote.agreement,
        margin: vote.margin,
        agreeing_area: vote.area,
        bend,
        shift_confidence,
        shift_justified: t * shift_confidence,
        noise_rel: s.noise.relative(),
        planes,
        profile,
    }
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
            assert!(sol.focal_confidence > 0.0 && sol.focal_confidence <= 1.0, "room {index}: {}", sol.focal_confidence);
            // The same answer from another initial focal: only the ratio moves.
            let other = sol.seen_from(2.0 * sol.focal_px);
            assert!((other.focal_ratio - 2.0).abs() < 1e-12);
        }
        assert!(solved >= 3, "only {solved} of 4 rooms solved");
    }

    #[test]
    fn recovers_a_box_rooms_focal_and_disparity_shift() {
        // The room's disparity q = 1 / d + c, seen with the focal scaled by k: the solver
        // searches the depth the shifted disparity implies and finds c and k.
        let mut normalisation = crate::factory::config::BuildConfig::defaults().normalisation;
        (normalisation.map, normalisation.mode) = (MapKind::Disparity, crate::sample::NormMode::Median);
        let mut solved = 0;
        for (index, share, k) in [(3, 0.5, 1.3), (7, -0.2, 0.7), (11, 0.9, 1.0), (19, 0.3, 1.2), (5, 0.6, 0.8), (11, 0.0, 1.1)] {
            let view = RoomView::generate(&BoxRoomsConfig::default(), index);
            let q: Vec<f32> = view.render_depth().iter().map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 }).collect();
            let c = share * crate::sample::percentile(&q, 0.5);
            let q: Vec<f32> = q.iter().map(|&v| if v > 0.0 && v as f64 + c > 0.0 { (v as f64 + c) as f32 } else { 0.0 }).collect();
            let map = network_map(&q, view.width, view.height, &normalisation, 0.0).unwrap();
            let truth = map.norm.target_for(c);
            let sol = solve(&map, &view.intrinsics.with_focal_scaled(k), [-1.0, 0.9 * map.low as f64], &PlaneOptions::default());
            if !sol.shift_ok {
                assert!(sol.shift_justified == 0.0, "room {index}: an unconstrained shift is not applied");
                continue;
            }
            solved += 1;
            assert!((sol.shift - truth).abs() < 1e-3, "room {index}: shift {} vs {truth}", sol.shift);
            assert!(sol.shift_confidence > 0.9, "room {index}: bend {}", sol.bend);
            // The focal follows the found shift, whose small error the tilt amplifies.
            assert!(sol.focal_ok && (sol.focal_ratio / k - 1.0).abs() < 5e-3, "room {index}: k {} vs {k}", sol.focal_ratio);
        }
        assert!(solved >= 4, "only {solved} of 6 rooms solved");
    }

    #[test]
    fn a_map_that_needs_no_shift_keeps_its_depth() {
        // Unshifted, the planes are as flat as given: no confidence in a shift, none applied.
        // Shifted, the bend is large: the whole shift is justified.
        let mut judged = 0;
        for index in [3, 11, 19] {
            let (sol, truth, _) = case(index, 0.0, 1.0);
            assert!(sol.bend < 1.05, "room {index}: bend {} at b = 0", sol.bend);
            assert!(sol.shift_justified.abs() < 1e-3, "room {index}: {} (truth {truth})", sol.shift_justified);
            let (sol, truth, _) = case(index, 1.5, 1.0);
            if sol.shift_ok {
                judged += 1;
                assert_eq!(sol.shift_confidence, 1.0, "room {index}: bend {}", sol.bend);
                assert!((sol.shift_justified - truth).abs() < 1e-3, "room {index}: {} vs {truth}", sol.shift_justified);
            }
        }
        assert!(judged >= 2, "the planes constrained the shift in {judged} of 3 rooms");
    }

    #[test]
    fn noise_is_read_off_the_map_and_grows_with_depth() {
        // A fronto-parallel ramp of depths 1..3 with noise of sd 0.002 z^2 (Kinect-like):
        // the estimate follows the square law within 20 % at each quartile.
        let (w, h) = (200, 200);
        let mut rng = crate::util::seed::rng(7, &[b"noise"]);
        let mut dn = Vec::with_capacity(w * h);
        for v in 0..h {
            for _ in 0..w {
                let z = 1.0 + 2.0 * v as f64 / h as f64;
                // A sum of 12 uniforms: close to normal, sd 1.
                let g: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
                dn.push((z + 0.002 * z * z * g) as f32);
            }
        }
        let map = NetworkMap { width: w, height: h, dn, range: (1.0, 3.0), ..Default::default() };
        let noise = Noise::of(&map, 2);
        for z in [1.3, 2.0, 2.7] {
            let (got, want) = (noise.at(z), 0.002 * z * z);
            assert!((got / want - 1.0).abs() < 0.2, "sd at {z}: {got} vs {want}");
        }
        assert!((noise.relative() / (0.002 * noise.depth[2]) - 1.0).abs() < 0.2, "{}", noise.relative());
        // A noise-free plane has none.
        let flat = NetworkMap { width: w, height: h, dn: vec![2.0; w * h], range: (2.0, 2.0), ..Default::default() };
        assert_eq!(Noise::of(&flat, 2).at(2.0), 0.0);
    }

    #[test]
    fn declines_a_view_without_orthogonal_pairs() {
        // Room 7's view holds one wall and box faces parallel to it: no pair constrains k.
        let (sol, truth, _) = case(7, -0.4, 0.7);
        assert!(!sol.focal_ok && sol.agreeing_pairs == 0, "{sol:?}");
        assert_eq!((sol.focal_ratio, sol.focal_confidence), (1.0, 0.0));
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
        let vote = orthogonal_focal(&planes, &PlaneOptions::default()).unwrap();
        assert!((vote.k - k).abs() < 1e-9, "{}", vote.k);
        assert_eq!(vote.agreeing, 1, "the floor pairs do not depend on k");
        assert_eq!((vote.agreement, vote.margin), (1.0, 1.0), "one voting pair, no rival");
        assert!((vote.area - 0.8).abs() < 1e-12, "the two walls: {}", vote.area);
        assert!((true_angle(&planes[0].normal, &planes[1].normal, k) - 90.0).abs() < 1e-9);
    }
}
