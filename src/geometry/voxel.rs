//! Voxel-grid downsampling: quantise a cloud to a grid (round half to even, as numpy's
//! `np.round` in the reference), keep one point per occupied voxel, sorted by voxel
//! (z, y, x), and cap the count with a reproducible random subset.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Largest |voxel index| supported on each axis.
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

    /// Every point's coordinates, axis by axis ([x, y, z], cloud units); the same values as
    /// [`VoxelCloud::point`].
    pub fn xyz(&self) -> [Vec<f32>; 3] {
        std::array::from_fn(|a| self.coords[a].iter().map(|&c| (self.origin[a] as f32 + c as f32) * self.voxel_size).collect())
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

const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23

/// Rounds half to even, to an integer, for |x| < 2^22: after adding 1.5 * 2^23 the rounded
/// value sits in the low mantissa bits, so neither a libm call nor a float-to-int
/// conversion is needed.
#[inline]
fn round_even_i32(x: f32) -> i32 {
    (x + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32
}

/// An integer voxel key: u32 when the grid fits in 31 bits (the usual case, half the
/// memory traffic and sort passes), else u64.
pub trait Key: Copy + Eq + radsort::Key + Default + std::ops::Shl<u32, Output = Self> + std::ops::BitOr<Output = Self> {
    const SENTINEL: Self;
    const BITS: u32;
    fn from_u32(v: u32) -> Self;
    fn from_u64(v: u64) -> Self;
    fn to_u64(self) -> u64;

    /// Writes the keys of one image row that differ from their left and upper neighbour
    /// and from the sentinel to `dst`, in order, and returns how many. `keep` is scratch
    /// of the row's length.
    #[inline(always)]
    fn compact_row(row: &[Self], up: &[Self], keep: &mut [u8], dst: &mut [Self]) -> usize {
        compact_row_scalar(row, up, keep, dst)
    }

    /// Sorts keys ascending; `tmp` is scratch kept between clouds.
    fn sort(keys: &mut [Self], _tmp: &mut Vec<u32>) {
        radsort::sort(keys);
    }
}

/// Moves the distinct values of a sorted slice to its front, branch-free (a slice: the
/// caller's buffer keeps its length); returns how many.
#[inline(always)]
fn dedup_in_place<K: Key>(keys: &mut [K]) -> usize {
    let mut n = 0usize;
    let mut last = K::SENTINEL;
    for i in 0..keys.len() {
        let k = keys[i];
        keys[n] = k;
        n += (n == 0 || k != last) as usize;
        last = k;
    }
    n
}

/// [`Key::compact_row`] without special instructions: a vectorisable keep mask, then a
/// branch-free compaction (every key is stored, the cursor moves past kept ones).
#[inline(always)]
fn compact_row_scalar<K: Key>(row: &[K], up: &[K], keep: &mut [u8], dst: &mut [K]) -> usize {
    let w = row.len();
    keep[0] = (row[0] != up[0] && row[0] != K::SENTINEL) as u8;
    for (((m, &k), &left), &u) in keep[1..].iter_mut().zip(&row[1..]).zip(&row[..w - 1]).zip(&up[1..]) {
        *m = (k != left && k != u && k != K::SENTINEL) as u8;
    }
    let dst = &mut dst[..w];
    let mut j = 0usize;
    for (&k, &m) in row.iter().zip(&keep[..w]) {
        // SAFETY: j counts kept keys of this row, so j <= the column index < w = dst.len().
        unsafe { *dst.get_unchecked_mut(j) = k };
        j += m as usize;
    }
    j
}

/// The same for u32 keys with AVX-512: 16 keys per step, the keep mask straight from three
/// compares and the kept keys stored with one compress instruction. Same keys, same order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn compact_row_avx512(row: &[u32], up: &[u32], dst: &mut [u32]) -> usize {
    use std::arch::x86_64::*;
    let w = row.len();
    assert!(up.len() == w && dst.len() >= w && w > 0);
    let sentinel = _mm512_set1_epi32(-1);
    let mut j = (row[0] != up[0] && row[0] != u32::MAX) as usize;
    dst[0] = row[0];
    let mut i = 1usize;
    while i + 16 <= w {
        // SAFETY: i - 1 >= 0 and i + 16 <= w bound every load; the store writes 16 keys at
        // j, and j <= i (kept keys never outrun the column), so j + 16 <= w <= dst.len().
        let k = _mm512_loadu_si512(row.as_ptr().add(i) as *const _);
        let left = _mm512_loadu_si512(row.as_ptr().add(i - 1) as *const _);
        let u = _mm512_loadu_si512(up.as_ptr().add(i) as *const _);
        let m = _mm512_cmpneq_epu32_mask(k, left) & _mm512_cmpneq_epu32_mask(k, u) & _mm512_cmpneq_epu32_mask(k, sentinel);
        // Compress in a register, then one full store: a compressing store to memory is
        // microcoded and slow on some CPUs (AMD Zen 4); the lanes past the kept ones are
        // overwritten by the next step or lie past the returned count.
        _mm512_storeu_si512(dst.as_mut_ptr().add(j) as *mut _, _mm512_maskz_compress_epi32(m, k));
        j += m.count_ones() as usize;
        i += 16;
    }
    for i in i..w {
        let k = row[i];
        dst[j] = k;
        j += (k != row[i - 1] && k != up[i] && k != u32::MAX) as usize;
    }
    j
}

impl Key for u32 {
    const SENTINEL: Self = u32::MAX;
    const BITS: u32 = 32;
    #[inline(always)]
    fn compact_row(row: &[Self], up: &[Self], keep: &mut [u8], dst: &mut [Self]) -> usize {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { compact_row_avx512(row, up, dst) };
        }
        compact_row_scalar(row, up, keep, dst)
    }
    fn sort(keys: &mut [Self], tmp: &mut Vec<u32>) {
        crate::util::radix::sort_by_33_bits(keys, tmp, |&k| k as u64);
    }
    fn from_u32(v: u32) -> Self {
        v
    }
    fn from_u64(v: u64) -> Self {
        v as u32
    }
    fn to_u64(self) -> u64 {
        self as u64
    }
}

impl Key for u64 {
    const SENTINEL: Self = u64::MAX;
    const BITS: u32 = 64;
    fn from_u32(v: u32) -> Self {
        v as u64
    }
    fn from_u64(v: u64) -> Self {
        v
    }
    fn to_u64(self) -> u64 {
        self
    }
}

/// A voxel grid covering a known extent: keys pack (z, y, x) relative to its low corner
/// with as few bits as the extent needs, so they sort in (z, y, x) order and the radix sort
/// skips constant high bytes.
#[derive(Clone, Copy, Debug)]
pub struct Grid {
    lo: [i32; 3],
    shift_y: u32,
    shift_z: u32,
    bits: u32,
}

impl Grid {
    /// `lo` and `hi` bound every point that will be keyed, in voxel units (a margin of two
    /// voxels is added for rounding).
    pub fn new(lo: [f32; 3], hi: [f32; 3]) -> Result<Self, VoxelError> {
        let mut lo_i = [0i32; 3];
        let mut bits = [0u32; 3];
        for a in 0..3 {
            let (l, h) = (lo[a].floor() as f64 - 2.0, hi[a].ceil() as f64 + 2.0);
            if !(l.is_finite() && h.is_finite()) || l.abs() > MAX_INDEX as f64 || h.abs() > MAX_INDEX as f64 {
                let worst = if l.is_finite() && h.is_finite() { l.abs().max(h.abs()) as i64 } else { i64::MAX };
                return Err(VoxelError::OutOfRange(worst));
            }
            lo_i[a] = l as i32;
            bits[a] = 64 - ((h - l) as u64 + 1).leading_zeros();
        }
        let total: u32 = bits.iter().sum();
        if total > 63 {
            return Err(VoxelError::TooWide(1 << bits.iter().max().copied().unwrap_or(0)));
        }
        Ok(Self { lo: lo_i, shift_y: bits[0], shift_z: bits[0] + bits[1], bits: total })
    }

    /// The key of a point in voxel units inside the grid (garbage, never UB, outside it).
    #[inline(always)]
    fn key<K: Key>(&self, x: f32, y: f32, z: f32) -> K {
        // Computed in K's width so the u32 case vectorises.
        let rel = |v: f32, lo: i32| K::from_u32(round_even_i32(v).wrapping_sub(lo) as u32);
        (rel(z, self.lo[2]) << self.shift_z) | (rel(y, self.lo[1]) << self.shift_y) | rel(x, self.lo[0])
    }

    fn fits<K: Key>(&self) -> bool {
        self.bits < K::BITS
    }
}

/// An image-shaped cloud: planar depth per pixel (not positive = no point) and per-column /
/// per-row factors, in voxel units: point = `(a[u] z, b[v] z, z / voxel_size)`.
pub struct ImageCloud<'a> {
    pub depth: &'a [f32],
    pub shift: f32,
    pub a: &'a [f32],
    pub b: &'a [f32],
    pub inv_voxel: f32,
}

/// Key buffers kept between clouds, one set per thread (a fresh megabyte-sized buffer per
/// cloud costs page faults on every factory sample and every inference pass).
#[derive(Default)]
struct KeyBuffers {
    k32: Vec<u32>,
    k64: Vec<u64>,
    scratch: Scratch,
}

/// Scratch of [`finish`]: the sort's buffer, the cap's indices and marks.
#[derive(Default)]
struct Scratch {
    picks: Vec<u32>,
    chosen: Vec<bool>,
    sort: Vec<u32>,
}

thread_local! {
    static BUFFERS: std::cell::RefCell<KeyBuffers> = std::cell::RefCell::new(KeyBuffers::default());
}

/// Voxelises an image-shaped cloud. Returns the cloud and the number of pixels whose
/// shifted depth was not positive (invalid pixels included).
pub fn voxelise_image(grid: &Grid, img: &ImageCloud, voxel_size: f32, cap: usize, rng: &mut ChaCha8Rng) -> Result<(VoxelCloud, u64), VoxelError> {
    BUFFERS.with(|b| {
        let buffers = &mut *b.borrow_mut();
        if grid.fits::<u32>() {
            voxelise_image_with::<u32>(grid, img, voxel_size, cap, rng, &mut buffers.k32, &mut buffers.scratch)
        } else {
            voxelise_image_with::<u64>(grid, img, voxel_size, cap, rng, &mut buffers.k64, &mut buffers.scratch)
        }
    })
}

fn voxelise_image_with<K: Key>(
    grid: &Grid,
    img: &ImageCloud,
    voxel_size: f32,
    cap: usize,
    rng: &mut ChaCha8Rng,
    keys: &mut Vec<K>,
    scratch: &mut Scratch,
) -> Result<(VoxelCloud, u64), VoxelError> {
    // Grown, never cleared: every slot below the returned count is written before use.
    if keys.len() < img.depth.len() {
        keys.resize(img.depth.len(), K::default());
    }
    let (n, non_positive) = crate::util::simd::with_avx2(
        #[inline(always)]
        || image_keys(grid, img, keys),
    );
    Ok((finish(grid, &mut keys[..n], voxel_size, cap, rng, scratch)?, non_positive))
}

/// Writes the keys of the image's points to `keys`, dropping each that equals its left or
/// upper neighbour's (same voxel: most of them, at usual voxel sizes), and returns how many
/// were written and how many pixels had no point.
#[inline(always)]
fn image_keys<K: Key>(grid: &Grid, img: &ImageCloud, keys: &mut [K]) -> (usize, u64) {
    let w = img.a.len();
    let mut n = 0usize;
    let mut row_keys = vec![K::SENTINEL; w];
    let mut up = vec![K::SENTINEL; w];
    let mut keep = vec![0u8; w];
    let mut non_positive = 0u64;
    for (row, &bv) in img.depth.chunks_exact(w).zip(img.b) {
        // Branch-free key computation (vectorises); pixels without a point get the sentinel.
        let mut np = 0u32;
        for ((k, &d), &au) in row_keys.iter_mut().zip(row).zip(img.a) {
            let z = d + img.shift;
            let pos = z > 0.0;
            np += !pos as u32;
            let key = grid.key::<K>(au * z, bv * z, z * img.inv_voxel);
            *k = if pos { key } else { K::SENTINEL };
        }
        non_positive += np as u64;
        n += K::compact_row(&row_keys, &up, &mut keep, &mut keys[n..n + w]);
        std::mem::swap(&mut row_keys, &mut up);
    }
    (n, non_positive)
}

/// Unique voxels, sorted by (z, y, x); at most `cap` of them, chosen uniformly without
/// replacement.
fn finish<K: Key>(grid: &Grid, keys: &mut [K], voxel_size: f32, cap: usize, rng: &mut ChaCha8Rng, scratch: &mut Scratch) -> Result<VoxelCloud, VoxelError> {
    K::sort(keys, &mut scratch.sort);
    let n = dedup_in_place(keys);
    let mut keys = &mut keys[..n];
    if keys.is_empty() {
        return Err(VoxelError::Empty);
    }
    let before_cap = keys.len();
    if keys.len() > cap {
        // Partial Fisher-Yates over the indices: the first `cap` slots become a uniform
        // random subset. Keeping the marked keys in place keeps them sorted (no second sort).
        let (n, picks, chosen) = (keys.len(), &mut scratch.picks, &mut scratch.chosen);
        picks.clear();
        picks.extend(0..n as u32);
        for i in 0..cap {
            let j = rng.random_range(i..n);
            picks.swap(i, j);
        }
        chosen.clear();
        chosen.resize(n, false);
        for &p in &picks[..cap] {
            chosen[p as usize] = true;
        }
        let mut m = 0usize;
        for i in 0..n {
            keys[m] = keys[i];
            m += chosen[i] as usize;
        }
        keys = &mut keys[..cap];
    }
    let keys = &*keys;
    // (shift, mask) of each axis's field of the key (its index relative to the grid's low
    // corner). The keys are sorted by z, so z's range is the first and last key's; x and y
    // take one pass for both.
    let fields = [(0, (1u64 << grid.shift_y) - 1), (grid.shift_y, (1u64 << (grid.shift_z - grid.shift_y)) - 1), (grid.shift_z, u64::MAX)];
    let field = |k: K, a: usize| (k.to_u64() >> fields[a].0) & fields[a].1;
    let (mut lo, mut hi) = ([u64::MAX; 3], [0u64; 3]);
    for &k in keys {
        let (x, y) = (field(k, 0), field(k, 1));
        (lo[0], hi[0]) = (lo[0].min(x), hi[0].max(x));
        (lo[1], hi[1]) = (lo[1].min(y), hi[1].max(y));
    }
    (lo[2], hi[2]) = (field(keys[0], 2), field(keys[keys.len() - 1], 2));
    for a in 0..3 {
        if hi[a] - lo[a] > u16::MAX as u64 {
            return Err(VoxelError::TooWide((hi[a] - lo[a] + 1) as i64));
        }
    }
    // The three coordinate rows in one pass.
    let mut coords: [Vec<u16>; 3] = std::array::from_fn(|_| vec![0u16; keys.len()]);
    let [cx, cy, cz] = &mut coords;
    for (((&k, x), y), z) in keys.iter().zip(cx.iter_mut()).zip(cy.iter_mut()).zip(cz.iter_mut()) {
        *x = (field(k, 0) - lo[0]) as u16;
        *y = (field(k, 1) - lo[1]) as u16;
        *z = (field(k, 2) - lo[2]) as u16;
    }
    Ok(VoxelCloud { voxel_size, origin: std::array::from_fn(|a| grid.lo[a] + lo[a] as i32), coords, before_cap })
}

/// Voxelises an explicit point list (tests, tools, other layouts).
pub fn voxelise(points: &[[f32; 3]], voxel_size: f32, cap: usize, rng: &mut ChaCha8Rng) -> Result<VoxelCloud, VoxelError> {
    if points.is_empty() {
        return Err(VoxelError::Empty);
    }
    let inv = 1.0 / voxel_size;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            let v = p[a] * inv;
            if !v.is_finite() {
                return Err(VoxelError::OutOfRange(i64::MAX));
            }
            lo[a] = lo[a].min(v);
            hi[a] = hi[a].max(v);
        }
    }
    let grid = Grid::new(lo, hi)?;
    let mut keys: Vec<u64> = points.iter().map(|p| grid.key::<u64>(p[0] * inv, p[1] * inv, p[2] * inv)).collect();
    finish(&grid, &mut keys, voxel_size, cap, rng, &mut Scratch::default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn row_compaction_is_the_same_with_and_without_avx512() {
        let mut rng = crate::util::seed::rng(12, &[]);
        for w in [1usize, 2, 15, 16, 17, 33, 512] {
            for _ in 0..20 {
                // Runs of equal keys, some sentinels, an upper row sharing some keys.
                let row: Vec<u32> = (0..w).map(|i| if rng.random_bool(0.1) { u32::MAX } else { (i as u32 / rng.random_range(1..4)) % 9 }).collect();
                let up: Vec<u32> = (0..w).map(|i| if rng.random_bool(0.5) { row[i] } else { rng.random_range(0..9) }).collect();
                let (mut a, mut b, mut keep) = (vec![0u32; w], vec![0u32; w], vec![0u8; w]);
                let na = compact_row_scalar(&row, &up, &mut keep, &mut a);
                let nb = <u32 as Key>::compact_row(&row, &up, &mut keep, &mut b);
                assert_eq!(&a[..na], &b[..nb], "w {w}");
                let want: Vec<u32> = (0..w).filter(|&i| row[i] != u32::MAX && row[i] != up[i] && (i == 0 || row[i] != row[i - 1])).map(|i| row[i]).collect();
                assert_eq!(&a[..na], &want[..]);
            }
        }
    }

    #[test]
    fn round_even_matches_ties_to_even() {
        for x in [-2.5f32, -1.5, -0.5, 0.5, 1.5, 2.5, 3.49, -3.51, 1234.5, 0.0, 7.0, -4_000_000.5, 4_194_303.0] {
            assert_eq!(round_even_i32(x), x.round_ties_even() as i32, "{x}");
        }
    }

    #[test]
    fn matches_a_naive_set_of_rounded_points() {
        let mut rng = crate::util::seed::rng(7, &[b"t"]);
        let pts: Vec<[f32; 3]> = (0..5000).map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.1..2.0)]).collect();
        let vs = 0.05;
        let naive: BTreeSet<(i64, i64, i64)> =
            pts.iter().map(|p| ((p[2] / vs).round_ties_even() as i64, (p[1] / vs).round_ties_even() as i64, (p[0] / vs).round_ties_even() as i64)).collect();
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
        assert_eq!(cloud.xyz().map(|v| v[0]), p);
        assert!(p[2] >= 0.1 - vs / 2.0 - 1e-6);
    }

    #[test]
    fn the_image_voxeliser_matches_the_naive_one_on_the_same_points() {
        use rand::RngExt;
        use std::collections::BTreeSet;
        // An image-shaped cloud with invalid pixels and depths that a shift pushes behind the
        // camera, at voxel sizes from coarse to small enough to need 64-bit keys.
        let (w, h) = (37usize, 23usize);
        let mut rng = crate::util::seed::rng(9, &[]);
        let depth: Vec<f32> = (0..w * h).map(|i| if i % 11 == 0 { 0.0 } else { rng.random_range(-0.2f32..4.0) }).collect();
        let mut widths = BTreeSet::new();
        for (vs, shift) in [(0.05f32, 0.1f32), (0.004, 0.0), (0.0002, 0.3)] {
            let inv = 1.0 / vs;
            let a: Vec<f32> = (0..w).map(|u| (u as f32 - 18.0) / 30.0 * inv).collect();
            let b: Vec<f32> = (0..h).map(|v| (v as f32 - 11.0) / 30.0 * inv).collect();
            let img = ImageCloud { depth: &depth, shift, a: &a, b: &b, inv_voxel: inv };
            // Naive: every point (a[u] z, b[v] z, z / vs) in voxel units, rounded half to even.
            let vox: Vec<[f32; 3]> = (0..w * h)
                .filter(|&i| depth[i] + shift > 0.0)
                .map(|i| {
                    let z = depth[i] + shift;
                    [a[i % w] * z, b[i / w] * z, z * inv]
                })
                .collect();
            let naive: BTreeSet<(i64, i64, i64)> =
                vox.iter().map(|p| (p[2].round_ties_even() as i64, p[1].round_ties_even() as i64, p[0].round_ties_even() as i64)).collect();
            let bound = |k: usize, f: fn(f32, f32) -> f32, init: f32| vox.iter().map(|p| p[k]).fold(init, f);
            let grid = Grid::new(
                [bound(0, f32::min, f32::INFINITY), bound(1, f32::min, f32::INFINITY), bound(2, f32::min, f32::INFINITY)],
                [bound(0, f32::max, f32::NEG_INFINITY), bound(1, f32::max, f32::NEG_INFINITY), bound(2, f32::max, f32::NEG_INFINITY)],
            )
            .unwrap();
            widths.insert(grid.fits::<u32>());
            let (cloud, non_positive) = voxelise_image(&grid, &img, vs, usize::MAX, &mut crate::util::seed::rng(1, &[])).unwrap();
            assert_eq!(non_positive as usize, w * h - vox.len(), "voxel size {vs}");
            let got: Vec<(i64, i64, i64)> = (0..cloud.len())
                .map(|i| {
                    let c = |k: usize| cloud.origin[k] as i64 + cloud.coords[k][i] as i64;
                    (c(2), c(1), c(0))
                })
                .collect();
            assert_eq!(got, naive.into_iter().collect::<Vec<_>>(), "voxel size {vs}: the same voxels, sorted by (z, y, x)");
            assert_eq!(cloud.before_cap, cloud.len());
        }
        assert_eq!(widths.len(), 2, "both key widths (u32 and u64) are tested");
    }

    #[test]
    fn cap_keeps_a_reproducible_sorted_subset() {
        let pts: Vec<[f32; 3]> = (0..1000).map(|i| [i as f32, 0.0, 1.0]).collect();
        let a = voxelise(&pts, 1.0, 100, &mut crate::util::seed::rng(1, &[])).unwrap();
        let b = voxelise(&pts, 1.0, 100, &mut crate::util::seed::rng(1, &[])).unwrap();
        let c = voxelise(&pts, 1.0, 100, &mut crate::util::seed::rng(2, &[])).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.coords, c.coords);
        assert_eq!((a.len(), a.before_cap), (100, 1000));
        let xs: Vec<i64> = (0..100).map(|i| a.origin[0] as i64 + a.coords[0][i] as i64).collect();
        assert!(xs.windows(2).all(|w| w[0] < w[1]));
        assert!(xs.iter().all(|&x| (0..1000).contains(&x)));
    }

    #[test]
    fn rejects_out_of_range_and_too_wide() {
        let mut rng = crate::util::seed::rng(0, &[]);
        assert!(matches!(voxelise(&[[f32::NAN, 0.0, 1.0]], 1.0, 10, &mut rng), Err(VoxelError::OutOfRange(_))));
        assert!(matches!(voxelise(&[[0.0, 0.0, 1.0], [70000.0, 0.0, 1.0]], 1.0, 10, &mut rng), Err(VoxelError::TooWide(_))));
        assert_eq!(voxelise(&[], 1.0, 10, &mut rng), Err(VoxelError::Empty));
    }
}
