//! Surface normals of a voxelised cloud, from its occupied voxels.
//!
//! A wrong focal changes the angles between surfaces (walls stop being perpendicular), so a
//! point's surface normal is a feature the focal network can read those angles from. A
//! normal from the few points a network draws spans a patch several centimetres wide of a
//! cluttered scene; this one is from the whole cloud the points were drawn from: the
//! occupied voxels within `radius` voxels of the point, which the factory's store holds and
//! every inference pass has, so training and inference make it by the same function from
//! the same cloud.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::voxel::VoxelCloud;

/// The largest neighbourhood radius, in voxels (a radius r visits (2r + 1)^2 rows).
pub const MAX_RADIUS: usize = 6;

/// A cloud's voxels as sorted keys z << 32 | y << 16 | x (the order [`VoxelCloud`] keeps them
/// in), for range look-ups along x.
pub struct VoxelKeys {
    keys: Vec<u64>,
}

fn key(x: u64, y: u64, z: u64) -> u64 {
    (z << 32) | (y << 16) | x
}

impl VoxelKeys {
    pub fn new(cloud: &VoxelCloud) -> Self {
        let [x, y, z] = &cloud.coords;
        let mut keys: Vec<u64> = (0..cloud.len()).map(|i| key(x[i] as u64, y[i] as u64, z[i] as u64)).collect();
        // The voxeliser's clouds come sorted; a cloud built otherwise is sorted here.
        if !keys.is_sorted() {
            keys.sort_unstable();
        }
        Self { keys }
    }

    /// Every occupied voxel with coordinates (x0..=x1, y, z), as (x, y, z).
    fn row(&self, x0: i64, x1: i64, y: i64, z: i64) -> impl Iterator<Item = [i64; 3]> + '_ {
        let (x0, x1) = (x0.max(0), x1.min(u16::MAX as i64));
        let ok = (0..=u16::MAX as i64).contains(&y) && (0..=u16::MAX as i64).contains(&z) && x0 <= x1;
        let (lo, hi) = if ok { (key(x0 as u64, y as u64, z as u64), key(x1 as u64, y as u64, z as u64)) } else { (1, 0) };
        let start = self.keys.partition_point(|&k| k < lo);
        self.keys[start..].iter().take_while(move |&&k| k <= hi).map(move |&k| [(k & 0xffff) as i64, y, z])
    }
}

/// Writes the unit surface normals of the voxels `picks` of `cloud` to `out`, component-major
/// (`[x row, y row, z row]`, each `picks.len()` long, as the drawn points): the direction of least spread of the
/// occupied voxels within a ball of `radius` voxels around each, turned towards the camera
/// (n . p <= 0 for the voxel centre p; the camera sits at the origin). A voxel whose
/// neighbourhood is no surface (fewer than 3 voxels, or all on a line) gets (0, 0, 0): no
/// direction, which the network can tell apart from every unit normal.
pub fn voxel_normals(cloud: &VoxelCloud, index: &VoxelKeys, picks: &[usize], radius: usize, out: &mut [f32]) {
    let (r, m) = (radius.min(MAX_RADIUS) as i64, picks.len());
    assert_eq!(out.len(), 3 * m);
    for (j, &i) in picks.iter().enumerate() {
        let c = [cloud.coords[0][i] as i64, cloud.coords[1][i] as i64, cloud.coords[2][i] as i64];
        let n = normal_at(index, c, r).map(|n| {
            // The voxel centre in voxel units from the camera: origin + coords.
            let p = Vector3::from_fn(|a, _| (cloud.origin[a] as i64 + c[a]) as f64);
            if n.dot(&p) > 0.0 {
                -n
            } else {
                n
            }
        });
        let n = n.unwrap_or_else(Vector3::zeros);
        for a in 0..3 {
            out[a * m + j] = n[a] as f32;
        }
    }
}

/// The direction of least spread of the occupied voxels within `r` of `c`, if they span a
/// surface.
fn normal_at(index: &VoxelKeys, c: [i64; 3], r: i64) -> Option<Vector3<f64>> {
    let (mut n, mut s1, mut s2) = (0u32, [0i64; 3], [[0i64; 3]; 3]);
    for dz in -r..=r {
        for dy in -r..=r {
            let left = r * r - dz * dz - dy * dy;
            if left < 0 {
                continue;
            }
            let dx = (left as f64).sqrt() as i64;
            for v in index.row(c[0] - dx, c[0] + dx, c[1] + dy, c[2] + dz) {
                // Offsets from the centre voxel: small integers, so the sums are exact.
                let d = [v[0] - c[0], v[1] - c[1], v[2] - c[2]];
                n += 1;
                for a in 0..3 {
                    s1[a] += d[a];
                    for b in a..3 {
                        s2[a][b] += d[a] * d[b];
                    }
                }
            }
        }
    }
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let cov = Matrix3::from_fn(|a, b| {
        let (a, b) = (a.min(b), a.max(b));
        s2[a][b] as f64 / nf - (s1[a] as f64 / nf) * (s1[b] as f64 / nf)
    });
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    // A line (or a point) has two vanishing spreads: no plane through it is preferred.
    if eig.eigenvalues[order[1]] <= 1e-9 * eig.eigenvalues[order[2]].max(1e-30) {
        return None;
    }
    let v: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
    Some(v / v.norm())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::voxel::voxelise;
    use rand_chacha::rand_core::SeedableRng;

    /// Points of the plane n . p = d, densely sampled over a patch around `centre`.
    fn plane(n: [f64; 3], centre: [f64; 3], half: f64, step: f64) -> Vec<[f32; 3]> {
        let n = Vector3::from(n).normalize();
        let t = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let (u, v) = (n.cross(&t).normalize(), n.cross(&n.cross(&t)).normalize());
        let k = (half / step) as i64;
        let c = Vector3::from(centre);
        let mut pts = Vec::new();
        for i in -k..=k {
            for j in -k..=k {
                let p = c + u * (i as f64 * step) + v * (j as f64 * step);
                pts.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        pts
    }

    /// The cloud of `pts` and every voxel's normal.
    fn normals_of(pts: &[[f32; 3]], voxel: f32, radius: usize) -> (VoxelCloud, Vec<[f32; 3]>) {
        let cloud = voxelise(pts, voxel, usize::MAX, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).unwrap();
        let idx = VoxelKeys::new(&cloud);
        let picks: Vec<usize> = (0..cloud.len()).collect();
        let mut n = vec![0f32; 3 * picks.len()];
        voxel_normals(&cloud, &idx, &picks, radius, &mut n);
        let m = picks.len();
        (cloud, (0..m).map(|i| [n[i], n[m + i], n[2 * m + i]]).collect())
    }

    /// The angle in degrees between two directions, sign ignored.
    fn angle(a: [f32; 3], b: Vector3<f64>) -> f64 {
        let a = Vector3::new(a[0] as f64, a[1] as f64, a[2] as f64);
        (a.dot(&b).abs() / (a.norm() * b.norm())).min(1.0).acos().to_degrees()
    }

    #[test]
    fn a_voxelised_plane_gives_its_normal_turned_to_the_camera() {
        // Tilted planes in front of the camera, voxelised at 0.01; away from the patch's
        // edges the median error is a few degrees (the voxel quantisation's).
        for (n, r) in [([0.0, 0.0, 1.0], 2), ([0.3, -0.5, 1.0], 3), ([1.0, 0.2, 0.4], 3), ([0.0, 1.0, 0.05], 3)] {
            let want = Vector3::from(n).normalize();
            let (cloud, got) = normals_of(&plane(n, [0.1, 0.05, 1.0], 0.3, 0.002), 0.01, r);
            let mut errs: Vec<f64> = (0..cloud.len())
                .filter(|&i| {
                    let p = cloud.point(i);
                    (p[0] - 0.1).hypot(p[1] - 0.05).hypot(p[2] - 1.0) < 0.2
                })
                .map(|i| angle(got[i], want))
                .collect();
            errs.sort_by(f64::total_cmp);
            let median = errs[errs.len() / 2];
            assert!(median < 4.0, "plane {n:?}, radius {r}: median error {median:.2} degrees");
            // Every normal faces the camera and is a unit vector.
            for (i, &g) in got.iter().enumerate() {
                let p = cloud.point(i);
                let dot: f32 = (0..3).map(|a| g[a] * p[a]).sum();
                let len: f32 = g.iter().map(|v| v * v).sum::<f32>().sqrt();
                assert!(dot <= 0.0 && (len - 1.0).abs() < 1e-5, "{g:?} at {p:?}");
            }
        }
    }

    #[test]
    fn two_perpendicular_walls_keep_their_angle_and_a_line_has_no_normal() {
        // A corner: x = 0.3 and y = -0.2, both in front of the camera.
        let mut pts = Vec::new();
        for i in 0..150 {
            for j in 0..150 {
                let (a, b) = (i as f32 * 0.004, 0.8 + j as f32 * 0.004);
                pts.push([0.3, -0.2 + a, b]);
                pts.push([0.3 - a, -0.2, b]);
            }
        }
        let (cloud, got) = normals_of(&pts, 0.01, 3);
        let far = |i: usize, axis: usize, v: f32| (cloud.point(i)[axis] - v).abs() > 0.05;
        for (i, &g) in got.iter().enumerate() {
            let p = cloud.point(i);
            if (p[0] - 0.3).abs() < 0.006 && far(i, 1, -0.2) && p[2] > 0.85 && p[2] < 1.3 {
                assert!(angle(g, Vector3::x()) < 1.0, "wall x: {g:?}");
                assert!(g[0] < 0.0, "faces the camera: {g:?}");
            }
            if (p[1] + 0.2).abs() < 0.006 && far(i, 0, 0.3) && p[2] > 0.85 && p[2] < 1.3 {
                assert!(angle(g, Vector3::y()) < 1.0 && g[1] > 0.0, "wall y: {g:?}");
            }
        }
        // A lone line of voxels and a lone voxel have no surface.
        let line: Vec<[f32; 3]> = (0..50).map(|i| [0.0, 0.0, 1.0 + i as f32 * 0.01]).collect();
        let (_, got) = normals_of(&line, 0.01, 3);
        assert!(got.iter().all(|g| *g == [0.0; 3]));
        let (_, got) = normals_of(&[[0.0, 0.0, 1.0]], 0.01, 3);
        assert_eq!(got, vec![[0.0; 3]]);
    }
}
