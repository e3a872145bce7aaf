//! The point <-> voxel transfers for inference on the CPU, each in one pass.
//!
//! The autograd ops of [`super::voxel_ops`] build tensors of 8 corners per point and channel
//! ([B, C, 8N]: the gather, then the weighted copy, then the sum) and a scattered sum over
//! fresh zeros: on a CPU those passes over memory took a third of a forward of the `tiny`
//! networks at 32 rows. With no gradient to record, the same arithmetic runs here in one pass
//! each, in the same order: every product rounded on its own (Rust never fuses a multiply
//! and an add), the eight corners summed as libtorch's `sum` adds them ([`sum_block`]), a
//! voxel's points summed from zero in point order, then one division by the count. So the
//! outputs are the autograd ops' bits (tested in `voxel_ops`), and a forward through either
//! gives the same prediction (`examples/bench_forward.rs` checks it and times both).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::LazyLock;

use tch::{Device, Kind, Tensor};

/// Whether `t` can take the fused path: a float tensor on the CPU that needs no gradient,
/// unless `PCMF_FUSED_TRANSFERS=0` (the autograd ops everywhere: to compare the two).
pub fn applies(t: &Tensor) -> bool {
    enabled() && t.device() == Device::Cpu && t.kind() == Kind::Float && !t.requires_grad()
}

static ENABLED: LazyLock<AtomicBool> = LazyLock::new(|| AtomicBool::new(std::env::var("PCMF_FUSED_TRANSFERS").map_or(true, |v| v != "0")));

/// Whether the fused transfers are on (`PCMF_FUSED_TRANSFERS=0` turns them off).
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Turns the fused transfers on or off for the whole process (benchmarks compare the two).
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// The values of a contiguous CPU tensor of kind `T` (see [`Tensor::contiguous`]).
fn values<T: tch::kind::Element>(t: &Tensor) -> &[T] {
    assert!(t.kind() == T::KIND && t.device() == Device::Cpu && t.is_contiguous(), "a contiguous CPU tensor of {:?}", T::KIND);
    // SAFETY: `t` is contiguous, of kind T, on the CPU, and holds numel() elements; the
    // slice borrows `t`, which keeps the storage alive.
    unsafe { std::slice::from_raw_parts(t.data_ptr() as *const T, t.numel()) }
}

/// A fresh float tensor of `shape` filled by `fill`, which writes every element.
fn filled(shape: &[i64], fill: impl FnOnce(&mut [f32])) -> Tensor {
    let t = Tensor::empty(shape, (Kind::Float, Device::Cpu));
    let n = t.numel();
    // SAFETY: `t` is a fresh contiguous float tensor of n elements that nothing else sees yet.
    fill(unsafe { std::slice::from_raw_parts_mut(t.data_ptr() as *mut f32, n) });
    t
}

/// How libtorch sums the 8 corners of a point (`sum` over a middle dimension, the points
/// contiguous): the points in blocks of four of its CPU vectors, each corner added in turn
/// from zero; the points past the last whole block one at a time in four partial sums
/// (corners k and k + 4), added in order. The block is four vectors of the CPU capability
/// libtorch chose at run time (32 floats for AVX2, 64 for AVX-512), so it is measured once
/// on a probe; `None` (another order) leaves devoxelisation to the autograd ops.
fn sum_block() -> Option<usize> {
    static BLOCK: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    *BLOCK.get_or_init(|| {
        let _no_grad = tch::no_grad_guard();
        // Corners (1, 2^24, 0, 0, -2^24, 0, 0, 0) sum to 0 in turn (1 + 2^24 rounds to
        // 2^24) and to 1 in partial sums: each point of the probe says which order it took.
        const N: usize = 255; // a different last block for every candidate
        let corner = [1.0f32, 16_777_216.0, 0.0, 0.0, -16_777_216.0, 0.0, 0.0, 0.0];
        let probe: Vec<f32> = corner.iter().flat_map(|&v| std::iter::repeat_n(v, N)).collect();
        let sums = Vec::<f32>::try_from(Tensor::from_slice(&probe).view([1, 1, 8, N as i64]).sum_dim_intlist(2, false, Kind::Float).flatten(0, -1)).ok()?;
        [8usize, 16, 32, 64, 128].into_iter().find(|&block| sums.iter().enumerate().all(|(p, &s)| s == if p < N - N % block { 0.0 } else { 1.0 }))
    })
}

/// Trilinear devoxelisation by gather: voxels [B, C, r^3], index [B, 1, 8N] (corner k of
/// point n at k N + n, Int64), weight [B, 1, 8, N] -> [B, C, N], as
/// `(voxels.gather(index) * weight).sum(corners)`; `None` where libtorch's order of that
/// sum is not known here (see [`sum_block`]).
pub fn devoxelize(voxels: &Tensor, index: &Tensor, weight: &Tensor) -> Option<Tensor> {
    let (b, c, r3) = voxels.size3().expect("voxels are [B, C, r^3]");
    let n = weight.size()[3];
    let block = sum_block()?;
    // Below a block of points, or with fewer rows than threads, libtorch's sum takes other
    // paths.
    if (n as usize) < block || b * c < tch::get_num_threads() as i64 {
        return None;
    }
    let (voxels, index, weight) = (voxels.contiguous(), index.contiguous(), weight.contiguous());
    let (vox, idx, w) = (values::<f32>(&voxels), values::<i64>(&index), values::<f32>(&weight));
    let (b, c, r3, n) = (b as usize, c as usize, r3 as usize, n as usize);
    let blocked = n - n % block;
    Some(filled(&[b as i64, c as i64, n as i64], |out| {
        // Voxels and outputs channels-last, buffers shared by the batch's rows.
        let (mut vt, mut ot) = (vec![0f32; r3 * c], vec![0f32; n * c]);
        for (bi, out) in out.chunks_mut(c * n).enumerate() {
            let at = |len: usize| bi * len..(bi + 1) * len;
            crate::util::simd::with_avx2(
                #[inline(always)]
                || {
                    transpose_into(&vox[at(c * r3)], c, r3, &mut vt);
                    devoxelize_row(&vt, &idx[at(8 * n)], &w[at(8 * n)], c, blocked, &mut ot);
                    transpose_into(&ot, n, c, out);
                },
            );
        }
    }))
}

/// One row of [`devoxelize`], channels-last: `vt` [r^3, C] -> `ot` [N, C].
#[inline(always)]
fn devoxelize_row(vt: &[f32], idx: &[i64], w: &[f32], c: usize, blocked: usize, ot: &mut [f32]) {
    let n = w.len() / 8;
    let mut part = vec![[0f32; 4]; c];
    for (p, acc) in ot.chunks_exact_mut(c).enumerate() {
        let corner = |k: usize| (&vt[idx[k * n + p] as usize * c..][..c], w[k * n + p]);
        if p < blocked {
            acc.fill(0.0);
            for k in 0..8 {
                let (v, wk) = corner(k);
                for (a, &x) in acc.iter_mut().zip(v) {
                    *a += x * wk;
                }
            }
        } else {
            part.fill([0.0; 4]);
            for k in 0..8 {
                let (v, wk) = corner(k);
                for (s, &x) in part.iter_mut().zip(v) {
                    s[k % 4] += x * wk;
                }
            }
            for (a, s) in acc.iter_mut().zip(&part) {
                *a = ((s[0] + s[1]) + s[2]) + s[3];
            }
        }
    }
}

/// `dst` [cols, rows] = `src` [rows, cols] transposed, in tiles of 16 columns (the 16
/// destination lines a tile writes stay in cache).
#[inline(always)]
fn transpose_into(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    for j0 in (0..cols).step_by(16) {
        let j1 = (j0 + 16).min(cols);
        for i in 0..rows {
            for (j, &x) in (j0..j1).zip(&src[i * cols + j0..i * cols + j1]) {
                dst[j * rows + i] = x;
            }
        }
    }
}

/// Average voxelisation: features [B, C, N], flat voxel of each point [B, N] (Int64), points
/// per voxel [B, 1, r^3] (at least 1) -> [B, C, r^3], as
/// `zeros.scatter_add(flat, features) / count`.
pub fn voxelize(features: &Tensor, flat: &Tensor, count: &Tensor) -> Tensor {
    let (b, c, n) = features.size3().expect("features are [B, C, N]");
    let r3 = count.size()[2];
    let (features, flat, count) = (features.contiguous(), flat.contiguous(), count.contiguous());
    let (f, idx, cnt) = (values::<f32>(&features), values::<i64>(&flat), values::<f32>(&count));
    let (b, c, n, r3) = (b as usize, c as usize, n as usize, r3 as usize);
    filled(&[b as i64, c as i64, r3 as i64], |out| {
        for (bi, out) in out.chunks_mut(c * r3).enumerate() {
            let at = |len: usize| bi * len..(bi + 1) * len;
            let (f, idx, cnt) = (&f[at(c * n)], &idx[at(n)], &cnt[at(r3)]);
            crate::util::simd::with_avx2(
                #[inline(always)]
                || {
                    // A channel's voxels at a time (a few kilobytes, in cache), its points
                    // added in point order, then divided by the counts.
                    for (row, f) in out.chunks_exact_mut(r3).zip(f.chunks_exact(n)) {
                        row.fill(0.0);
                        for (&v, &x) in idx.iter().zip(f) {
                            row[v as usize] += x;
                        }
                        for (o, &k) in row.iter_mut().zip(cnt) {
                            *o /= k;
                        }
                    }
                },
            );
        }
    })
}
