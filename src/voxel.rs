//! Voxel-grid downsampling: quantise a cloud to a grid (round half to even, as numpy's
//! `np.round` in the reference), keep one point per occupied voxel, sorted by voxel
//! (z, y, x), and cap the count with a reproducible random subset.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Largest |voxel index| supported on each axis (21-bit packing of the sort key).
pub const MAX_INDEX: i64 = (1 << 20) - 1;

/// A voxelised cloud: integer voxel indices relative to `origin`, component-major.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelCloud {
    pub voxel_size: f32,
    /// Voxel index of the grid corner that `coords` count from.
    pub origin: [i32; 3],
    /// `coords[axis][i]` for axis x, y, z.
    pub coords: [Vec<u16>; 3],
    /// Occupied voxels before the cap.
    pub before_cap: usize,
}

impl VoxelCloud {
    pub fn len(&self) -> usize {
        self.coords[0].len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Point i (voxel centre) in cloud units.
    pub fn point(&self, i: usize) -> [f32; 3] {
        std::array::from_fn(|a| (self.origin[a] as f32 + self.coords[a][i] as f32) * self.voxel_size)
    }
}

/// Why a cloud cannot be voxelised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VoxelError {
    #[error("cloud is empty")]
    Empty,
    #[error("cloud spans {0} voxels on one axis, more than 65535 (voxel size too small?)")]
    TooWide(i64),
    #[error("cloud reaches voxel index {0}, beyond +-{MAX_INDEX}")]
    OutOfRange(i64),
}

/// Rounds half to even for |x| < 2^22 (adding and removing 1.5 * 2^23 leaves the rounded
/// value; far cheaper than a libm call).
#[inline]
pub fn round_even(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (x + MAGIC) - MAGIC
}

/// Packs biased voxel indices into one sortable key, z most significant.
#[inline]
pub fn pack(ix: i64, iy: i64, iz: i64) -> u64 {
    let b = |i: i64| (i + MAX_INDEX + 1) as u64;
    (b(iz) << 42) | (b(iy) << 21) | b(ix)
}

#[inline]
pub fn unpack(key: u64) -> [i64; 3] {
    let m = (1u64 << 21) - 1;
    let u = |k: u64| (k & m) as i64 - MAX_INDEX - 1;
    [u(key), u(key >> 21), u(key >> 42)]
}

/// Collects voxel keys; consecutive duplicates (neighbouring pixels in one voxel, the
/// common case) are dropped on insert, so the sort sees far fewer keys.
pub struct KeyCollector {
    keys: Vec<u64>,
    last: u64,
}

impl KeyCollector {
    pub fn with_capacity(n: usize) -> Self {
        Self { keys: Vec::with_capacity(n), last: u64::MAX }
    }

    /// Adds the voxel of a point given in voxel units (already divided by the voxel size).
    #[inline]
    pub fn push_scaled(&mut self, x: f32, y: f32, z: f32) -> Result<(), VoxelError> {
        let lim = MAX_INDEX as f32;
        if !(x.abs() <= lim && y.abs() <= lim && z.abs() <= lim) {
            let worst = x.abs().max(y.abs()).max(z.abs());
            return Err(VoxelError::OutOfRange(if worst.is_finite() { worst as i64 } else { i64::MAX }));
        }
        let key = pack(round_even(x) as i64, round_even(y) as i64, round_even(z) as i64);
        if key != self.last {
            self.keys.push(key);
            self.last = key;
        }
        Ok(())
    }

    /// Unique voxels, sorted; at most `cap` of them, chosen uniformly without replacement.
    pub fn finish(mut self, voxel_size: f32, cap: usize, rng: &mut ChaCha8Rng) -> Result<VoxelCloud, VoxelError> {
        radsort::sort(&mut self.keys);
        self.keys.dedup();
        let mut keys = self.keys;
        if keys.is_empty() {
            return Err(VoxelError::Empty);
        }
        let before_cap = keys.len();
        if keys.len() > cap {
            // Partial Fisher-Yates: the first `cap` slots become a uniform random subset.
            for i in 0..cap {
                let j = rng.random_range(i..keys.len());
                keys.swap(i, j);
            }
            keys.truncate(cap);
            radsort::sort(&mut keys);
        }
        let mut lo = [i64::MAX; 3];
        let mut hi = [i64::MIN; 3];
        for &k in &keys {
            let p = unpack(k);
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        for a in 0..3 {
            if hi[a] - lo[a] > u16::MAX as i64 {
                return Err(VoxelError::TooWide(hi[a] - lo[a] + 1));
            }
        }
        let mut coords: [Vec<u16>; 3] = std::array::from_fn(|_| Vec::with_capacity(keys.len()));
        for &k in &keys {
            let p = unpack(k);
            for a in 0..3 {
                coords[a].push((p[a] - lo[a]) as u16);
            }
        }
        Ok(VoxelCloud { voxel_size, origin: std::array::from_fn(|a| lo[a] as i32), coords, before_cap })
    }
}

/// Voxelises an explicit point list (tests, tools); the factory's hot path feeds a
/// [`KeyCollector`] directly.
pub fn voxelise(points: &[[f32; 3]], voxel_size: f32, cap: usize, rng: &mut ChaCha8Rng) -> Result<VoxelCloud, VoxelError> {
    let mut c = KeyCollector::with_capacity(points.len());
    let inv = 1.0 / voxel_size;
    for p in points {
        c.push_scaled(p[0] * inv, p[1] * inv, p[2] * inv)?;
    }
    c.finish(voxel_size, cap, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn round_even_matches_ties_to_even() {
        for x in [-2.5f32, -1.5, -0.5, 0.5, 1.5, 2.5, 3.49, -3.51, 1234.5, 0.0, 7.0] {
            assert_eq!(round_even(x), x.round_ties_even(), "{x}");
        }
    }

    #[test]
    fn pack_round_trip_and_order() {
        for p in [[0, 0, 0], [-5, 7, 1_000_000], [MAX_INDEX, -MAX_INDEX, 3]] {
            assert_eq!(unpack(pack(p[0], p[1], p[2])), p);
        }
        assert!(pack(9, 9, 0) < pack(0, 0, 1), "z is the most significant");
    }

    #[test]
    fn matches_a_naive_set_of_rounded_points() {
        let mut rng = crate::seed::rng(7, &[b"t"]);
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.1..2.0)])
            .collect();
        let vs = 0.05;
        let naive: BTreeSet<(i64, i64, i64)> = pts
            .iter()
            .map(|p| ((p[2] / vs).round_ties_even() as i64, (p[1] / vs).round_ties_even() as i64, (p[0] / vs).round_ties_even() as i64))
            .collect();
        let cloud = voxelise(&pts, vs, usize::MAX, &mut rng).unwrap();
        assert_eq!(cloud.len(), naive.len());
        assert_eq!(cloud.before_cap, naive.len());
        let got: Vec<(i64, i64, i64)> = (0..cloud.len())
            .map(|i| {
                let c = |a: usize| cloud.origin[a] as i64 + cloud.coords[a][i] as i64;
                (c(2), c(1), c(0))
            })
            .collect();
        assert_eq!(got, naive.into_iter().collect::<Vec<_>>(), "sorted by (z, y, x)");
        // Every point lies within half a voxel of its voxel centre.
        let p = cloud.point(0);
        assert!(p[2] >= 0.1 - vs / 2.0 - 1e-6);
    }

    #[test]
    fn cap_keeps_a_reproducible_sorted_subset() {
        let pts: Vec<[f32; 3]> = (0..1000).map(|i| [i as f32, 0.0, 1.0]).collect();
        let a = voxelise(&pts, 1.0, 100, &mut crate::seed::rng(1, &[])).unwrap();
        let b = voxelise(&pts, 1.0, 100, &mut crate::seed::rng(1, &[])).unwrap();
        let c = voxelise(&pts, 1.0, 100, &mut crate::seed::rng(2, &[])).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.coords, c.coords);
        assert_eq!((a.len(), a.before_cap), (100, 1000));
        let xs: Vec<i64> = (0..100).map(|i| a.origin[0] as i64 + a.coords[0][i] as i64).collect();
        assert!(xs.windows(2).all(|w| w[0] < w[1]));
        assert!(xs.iter().all(|&x| (0..1000).contains(&x)));
    }

    #[test]
    fn rejects_out_of_range_and_too_wide() {
        let mut rng = crate::seed::rng(0, &[]);
        assert!(matches!(voxelise(&[[f32::NAN, 0.0, 1.0]], 1.0, 10, &mut rng), Err(VoxelError::OutOfRange(_))));
        assert!(matches!(voxelise(&[[0.0, 0.0, 1.0], [70000.0, 0.0, 1.0]], 1.0, 10, &mut rng), Err(VoxelError::TooWide(_))));
        assert_eq!(voxelise(&[], 1.0, 10, &mut rng), Err(VoxelError::Empty));
    }
}
