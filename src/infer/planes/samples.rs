//! The subsampled map the solver works on, and the planes found in it (sequential RANSAC).

use nalgebra::{Matrix3, Vector3};
use rand::RngExt;

use super::{FoundPlane, Noise, PlaneOptions};
use crate::geometry::camera::Intrinsics;
use crate::sample::{MapKind, NetworkMap};

/// The subsampled map: each sample's ray (with the initial focal) and normalised depth.
pub(super) struct Samples {
    pub(super) rays: Vec<Vector3<f64>>,
    pub(super) dn: Vec<f64>,
    /// Grid position of each sample, for local hypotheses.
    pub(super) cell: Vec<(i32, i32)>,
    /// Sample index by grid cell (u32::MAX: none).
    pub(super) grid: Vec<u32>,
    pub(super) gw: i32,
    pub(super) gh: i32,
    /// Each sample's noise (sd, in the map's normalised units), from the map's [`Noise`].
    pub(super) sigma: Vec<f64>,
    pub(super) noise: Noise,
    /// For a disparity map, its median N(q): a sample's point at shift t is its ray times
    /// the depth (median - t) / (N(q) - t) that the shifted disparity implies, as the
    /// networks' clouds (`crate::sample::network_cloud`). None for a depth map.
    pub(super) disparity_median: Option<f64>,
}

impl Samples {
    pub(super) fn of(map: &NetworkMap, k0: &Intrinsics, grid: usize) -> Self {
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
    pub(super) fn on_plane(&self, i: usize, q: &Vector3<f64>, (normal, d): (&Vector3<f64>, f64), tol: f64, sigmas: f64, t: f64) -> bool {
        let noise = sigmas * self.depth_sigma(i, t, q.z) * normal.dot(&self.rays[i]).abs();
        (normal.dot(q) - d).abs() < (tol * q.z).max(noise)
    }

    /// Sample `i`'s depth noise at shift `t`, its point's depth being `z`: the map's own for
    /// depth; for disparity, carried through z = (m - t) / (q - t): dz = z dq / (q - t).
    pub(super) fn depth_sigma(&self, i: usize, t: f64, z: f64) -> f64 {
        match self.disparity_median {
            None => self.sigma[i],
            Some(_) => self.sigma[i] * z / (self.dn[i] - t),
        }
    }

    pub(super) fn point(&self, i: usize, t: f64) -> Vector3<f64> {
        match self.disparity_median {
            None => self.rays[i] * (self.dn[i] - t),
            Some(m) => self.rays[i] * ((m - t) / (self.dn[i] - t)),
        }
    }
}

/// Least-squares plane of points (centroid and the covariance's smallest eigenvector): the
/// normal (towards the camera), offset, and mean squared distance.
pub(super) fn fit_plane(points: impl Iterator<Item = Vector3<f64>>) -> Option<(Vector3<f64>, f64, f64, f64)> {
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
pub(super) fn find_planes(s: &Samples, t: f64, o: &PlaneOptions, rng: &mut impl rand::Rng) -> Vec<FoundPlane> {
    let n = s.rays.len();
    let pts: Vec<Vector3<f64>> = (0..n).map(|i| s.point(i, t)).collect();
    let mut free: Vec<bool> = pts.iter().map(|p| p.z > 0.0).collect();
    let min_count = ((o.min_share * n as f64).ceil() as usize).max(12);
    let reach = (s.gw.max(s.gh) / 12).max(3);
    let inliers = |normal: &Vector3<f64>, d: f64, free: &[bool], tol: f64| -> Vec<u32> {
        (0..n).filter(|&i| free[i] && s.on_plane(i, &pts[i], (normal, d), tol, o.noise_sigmas, t)).map(|i| i as u32).collect()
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
            let count = (0..n).filter(|&i| free[i] && s.on_plane(i, &pts[i], (&normal, d), o.tolerance, o.noise_sigmas, t)).count();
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
