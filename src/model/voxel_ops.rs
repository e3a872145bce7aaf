//! Point <-> voxel transfers of PVConv with plain libtorch ops (`docs/network.md`), so
//! the same code runs on CPU and CUDA without the reference's CUDA-only extensions.

use tch::{Kind, Tensor};

/// Keeps the normalisation finite for a cloud of identical points (radius 0).
pub const NORM_EPS: f64 = 1e-8;

/// Largest dense devoxelisation matrix ([B, r^3, N] floats) built per batch and resolution.
pub const DENSE_LIMIT_BYTES: i64 = 64 << 20;

/// How trilinear devoxelisation is computed; both give the same values (up to rounding).
///
/// grid_sampler_3d was the first choice, but on CPU its backward is a serial scatter that took
/// 10-30 ms per layer (a third of a `tiny` training step). Trilinear weights never change
/// through the network, so they are computed once per resolution and batch and the transfer
/// becomes a plain gather (large grids) or one batched matrix product (small grids, where the
/// gather's backward scatter collides on few voxels and a dense r^3 x N matrix is cheap).
pub enum Devoxelizer {
    /// index [B, 1, 8N] (corner k of point n at k * N + n), weight [B, 1, 8, N].
    Gather { index: Tensor, weight: Tensor },
    /// matrix [B, r^3, N]: column n holds point n's 8 corner weights.
    Dense { matrix: Tensor },
}

/// Which [`Devoxelizer`] to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DevoxMethod {
    /// Dense for r <= 8 when the matrix fits in [`DENSE_LIMIT_BYTES`], else gather.
    Auto,
    Gather,
    Dense,
}

/// Where each point falls in an r^3 grid. Coordinates never change through the network, so
/// this is computed once per resolution per batch and shared by every PVConv at that
/// resolution (the reference recomputes it in each layer).
pub struct VoxelIndex {
    pub resolution: i64,
    /// [B, N] flat voxel of each point, x * r^2 + y * r + z (Int64).
    pub flat: Tensor,
    /// [B, 1, r^3] points per voxel, at least 1 (the divisor of the average).
    pub count: Tensor,
    /// The trilinear weights of every point's 8 surrounding voxel centres.
    pub devox: Devoxelizer,
}

impl VoxelIndex {
    /// xyz: [B, 3, N] point coordinates.
    pub fn new(xyz: &Tensor, resolution: i64) -> Self {
        Self::with_method(xyz, resolution, DevoxMethod::Auto)
    }

    /// The same with a chosen devoxelisation method (the tests compare them).
    pub fn with_method(xyz: &Tensor, resolution: i64, method: DevoxMethod) -> Self {
        assert!(resolution >= 2, "voxel resolution {resolution} must be at least 2");
        let _no_grad = tch::no_grad_guard();
        let (b, _, n) = xyz.size3().expect("xyz is [B, 3, N]");
        let r = resolution;
        // Centre, then fit the bounding sphere in [0, 1]^3.
        let p = xyz - xyz.mean_dim(2, true, Kind::Float);
        let radius = (&p * &p).sum_dim_intlist(1, true, Kind::Float).sqrt().amax(2, true); // [B, 1, 1]
        let u = p / (radius * 2.0 + NORM_EPS) + 0.5;
        let coords = (u * r as f64).clamp(0.0, (r - 1) as f64);
        let v = coords.round().to_kind(Kind::Int64); // half to even, as the reference kernel
        let flat = v.select(1, 0) * (r * r) + v.select(1, 1) * r + v.select(1, 2); // [B, N]
        let ones = Tensor::ones([b, 1, n], (Kind::Float, xyz.device()));
        let count = Tensor::zeros([b, 1, r * r * r], (Kind::Float, xyz.device())).scatter_add(2, &flat.unsqueeze(1), &ones).clamp_min(1.0);
        let dense = match method {
            DevoxMethod::Auto => r <= 8 && b * r * r * r * n * 4 <= DENSE_LIMIT_BYTES,
            DevoxMethod::Gather => false,
            DevoxMethod::Dense => true,
        };
        let (index, weight) = trilinear_corners(&coords, r); // [B, 8, N] each
        let devox = if dense {
            let matrix = Tensor::zeros([b, r * r * r, n], (Kind::Float, xyz.device())).scatter_add(1, &index, &weight);
            Devoxelizer::Dense { matrix }
        } else {
            Devoxelizer::Gather { index: index.view([b, 1, 8 * n]), weight: weight.unsqueeze(1) }
        };
        Self { resolution, flat, count, devox }
    }
}

/// The 8 voxel centres around each grid coordinate and their trilinear weights, the +1
/// corner clamped to r - 1 (border padding): coords [B, 3, N] -> (flat index Int64 [B, 8, N],
/// weight [B, 8, N]); corner k takes the upper neighbour along axis a when bit a of k is set.
fn trilinear_corners(coords: &Tensor, r: i64) -> (Tensor, Tensor) {
    let lo = coords.floor().clamp(0.0, (r - 1) as f64);
    let frac = coords - &lo; // [B, 3, N] in [0, 1]
    let lo = lo.to_kind(Kind::Int64);
    let hi = (&lo + 1).clamp_max(r - 1);
    let (mut index, mut weight) = (Vec::with_capacity(8), Vec::with_capacity(8));
    for k in 0..8i64 {
        // Axis a's voxel index and weight for corner k: [B, N] each.
        let axis = |a: i64| {
            let f = frac.select(1, a);
            if (k >> a) & 1 == 1 {
                (hi.select(1, a), f)
            } else {
                (lo.select(1, a), 1.0 - f)
            }
        };
        let ((ix, wx), (iy, wy), (iz, wz)) = (axis(0), axis(1), axis(2));
        index.push(ix * (r * r) + iy * r + iz);
        weight.push(wx * wy * wz);
    }
    (Tensor::stack(&index, 1), Tensor::stack(&weight, 1))
}

/// Average voxelisation: features [B, C, N] -> voxels [B, C, r, r, r], each voxel the mean of
/// its points' features, empty voxels 0.
pub fn avg_voxelize(features: &Tensor, idx: &VoxelIndex) -> Tensor {
    let (b, c, n) = features.size3().expect("features are [B, C, N]");
    let r = idx.resolution;
    if super::fused::applies(features) {
        return super::fused::voxelize(features, &idx.flat, &idx.count).view([b, c, r, r, r]);
    }
    let index = idx.flat.unsqueeze(1).expand([b, c, n], false);
    let sums = Tensor::zeros([b, c, r * r * r], (features.kind(), features.device())).scatter_add(2, &index, features);
    (sums / &idx.count).view([b, c, r, r, r])
}

/// Trilinear devoxelisation: voxels [B, C, r, r, r] -> features [B, C, N] at the unrounded
/// grid coordinates (the +1 corner clamped to r - 1: border padding).
pub fn trilinear_devoxelize(voxels: &Tensor, idx: &VoxelIndex) -> Tensor {
    let (b, c) = (voxels.size()[0], voxels.size()[1]);
    let r3 = idx.resolution.pow(3);
    let flat = voxels.reshape([b, c, r3]);
    match &idx.devox {
        Devoxelizer::Dense { matrix } => flat.bmm(matrix), // [B, C, r^3] x [B, r^3, N]
        Devoxelizer::Gather { index, weight } => {
            if super::fused::applies(&flat) {
                if let Some(out) = super::fused::devoxelize(&flat, index, weight) {
                    return out;
                }
            }
            let n = weight.size()[3];
            let corners = flat.gather(2, &index.expand([b, c, 8 * n], false), false).view([b, c, 8, n]);
            (corners * weight).sum_dim_intlist(2, false, Kind::Float) // [B, C, N]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(b: i64, n: i64, seed: i64) -> Tensor {
        tch::manual_seed(seed);
        Tensor::rand([b, 3, n], (Kind::Float, tch::Device::Cpu)) * 3.0 - 1.0
    }

    /// The grid coordinates as the spec writes them, one point at a time.
    fn naive_coords(x: &[Vec<f32>; 3], r: i64) -> Vec<[f64; 3]> {
        let n = x[0].len();
        let mean: Vec<f64> = (0..3).map(|a| x[a].iter().map(|&v| v as f64).sum::<f64>() / n as f64).collect();
        let rad = (0..n).map(|i| (0..3).map(|a| (x[a][i] as f64 - mean[a]).powi(2)).sum::<f64>().sqrt()).fold(0.0, f64::max);
        (0..n).map(|i| std::array::from_fn(|a| (((x[a][i] as f64 - mean[a]) / (2.0 * rad + NORM_EPS) + 0.5) * r as f64).clamp(0.0, (r - 1) as f64))).collect()
    }

    fn rows(t: &Tensor, b: i64) -> [Vec<f32>; 3] {
        std::array::from_fn(|a| Vec::<f32>::try_from(t.get(b).get(a as i64)).unwrap())
    }

    #[test]
    fn voxelisation_matches_a_naive_loop() {
        let (b, n, c, r) = (2, 300, 4, 6);
        let xyz = cloud(b, n, 1);
        let feats = Tensor::randn([b, c, n], (Kind::Float, tch::Device::Cpu));
        let idx = VoxelIndex::new(&xyz, r);
        let vox = avg_voxelize(&feats, &idx);
        assert_eq!(vox.size(), [b, c, r, r, r]);
        for bi in 0..b {
            let coords = naive_coords(&rows(&xyz, bi), r);
            let mut sum = vec![0f64; (c * r * r * r) as usize];
            let mut cnt = vec![0f64; (r * r * r) as usize];
            for (i, cc) in coords.iter().enumerate() {
                let v = cc.map(|x| x.round_ties_even() as i64);
                let flat = (v[0] * r * r + v[1] * r + v[2]) as usize;
                cnt[flat] += 1.0;
                for ch in 0..c {
                    sum[ch as usize * (r * r * r) as usize + flat] += feats.double_value(&[bi, ch, i as i64]);
                }
            }
            let got = Vec::<f32>::try_from(vox.get(bi).flatten(0, -1)).unwrap();
            for (k, g) in got.iter().enumerate() {
                let want = sum[k] / cnt[k % (r * r * r) as usize].max(1.0);
                assert!((*g as f64 - want).abs() < 1e-5, "voxel {k}: {g} vs {want}");
            }
        }
    }

    #[test]
    fn devoxelisation_matches_trilinear_by_hand() {
        let (b, n, c, r) = (2, 200, 3, 5);
        let xyz = cloud(b, n, 2);
        let vox = Tensor::randn([b, c, r, r, r], (Kind::Float, tch::Device::Cpu));
        for method in [DevoxMethod::Gather, DevoxMethod::Dense] {
            let out = trilinear_devoxelize(&vox, &VoxelIndex::with_method(&xyz, r, method));
            for bi in 0..b {
                for (i, cc) in naive_coords(&rows(&xyz, bi), r).iter().enumerate() {
                    let lo = cc.map(|x| x.floor() as i64);
                    for ch in 0..c {
                        let mut want = 0.0;
                        for corner in 0..8 {
                            let mut w = 1.0;
                            let mut at = [0i64; 3];
                            for a in 0..3 {
                                let up = (corner >> a) & 1 == 1;
                                let f = cc[a] - lo[a] as f64;
                                w *= if up { f } else { 1.0 - f };
                                at[a] = if up { (lo[a] + 1).min(r - 1) } else { lo[a] };
                            }
                            want += w * vox.double_value(&[bi, ch, at[0], at[1], at[2]]);
                        }
                        let got = out.double_value(&[bi, ch, i as i64]);
                        assert!((got - want).abs() < 1e-5, "{method:?} point {i} channel {ch}: {got} vs {want}");
                    }
                }
            }
        }
    }

    /// The two methods are one linear map, so their backward passes agree too; and a point
    /// exactly on the last voxel centre takes that centre's value (the clamped corner).
    #[test]
    fn devoxelisation_methods_agree_in_gradient_and_at_the_border() {
        let (b, n, c, r) = (2, 500, 3, 6);
        let xyz = cloud(b, n, 3);
        let seed = Tensor::randn([b, c, r, r, r], (Kind::Float, tch::Device::Cpu));
        let gout = Tensor::randn([b, c, n], (Kind::Float, tch::Device::Cpu));
        let grads: Vec<Tensor> = [DevoxMethod::Gather, DevoxMethod::Dense]
            .into_iter()
            .map(|m| {
                let vox = seed.copy().set_requires_grad(true);
                let out = trilinear_devoxelize(&vox, &VoxelIndex::with_method(&xyz, r, m));
                (out * &gout).sum(Kind::Float).backward();
                vox.grad()
            })
            .collect();
        let diff = (&grads[0] - &grads[1]).abs().max().double_value(&[]);
        assert!(diff < 1e-5, "gradients differ by {diff}");
        assert!(grads[0].abs().sum(Kind::Float).double_value(&[]) > 1.0);

        // Two points on the x axis: grid coordinates (0, r/2, r/2) and (r - 1, r/2, r/2) (the
        // far one clamped from r), both exactly on voxel centres.
        let xyz = Tensor::from_slice(&[0f32, 1.0, 0.0, 0.0, 0.0, 0.0]).view([1, 3, 2]);
        let vox = Tensor::arange(r * r * r, (Kind::Float, tch::Device::Cpu)).view([1, 1, r, r, r]);
        for m in [DevoxMethod::Gather, DevoxMethod::Dense] {
            let out = trilinear_devoxelize(&vox, &VoxelIndex::with_method(&xyz, r, m));
            for (p, c) in naive_coords(&rows(&xyz, 0), r).iter().enumerate() {
                assert!(c.iter().all(|&x| (x - x.round()).abs() < 1e-6), "test points sit on voxel centres: {c:?}");
                let c = c.map(f64::round);
                let want = c[0] * (r * r) as f64 + c[1] * r as f64 + c[2];
                assert_eq!(out.double_value(&[0, 0, p as i64]), want, "{m:?} point {p}");
            }
        }
    }

    /// How many values of `a` and `b` differ in any bit.
    fn differing(a: &Tensor, b: &Tensor) -> usize {
        let bits = |t: &Tensor| Vec::<f32>::try_from(t.flatten(0, -1)).unwrap().into_iter().map(f32::to_bits).collect::<Vec<_>>();
        let (a, b) = (bits(a), bits(b));
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).filter(|(x, y)| x != y).count()
    }

    /// Inference on the CPU takes the fused transfers (their inputs need no gradient); the
    /// autograd ops run when they do. Both give the same bits, so a forward's prediction does
    /// not depend on which ran: random features with exact zeros and negative values, grids
    /// whose border corners have zero weight, shapes of the `tiny` and `paper` networks.
    #[test]
    fn the_fused_transfers_give_the_autograd_ops_bits() {
        for (seed, (b, n, c, r)) in [(3, 700, 5, 6), (1, 2048, 16, 16), (4, 2048, 32, 8), (2, 20000, 64, 32), (5, 50, 1, 2)].into_iter().enumerate() {
            let xyz = cloud(b, n, 10 + seed as i64);
            let idx = VoxelIndex::with_method(&xyz, r, DevoxMethod::Gather);
            let feats = Tensor::randn([b, c, n], (Kind::Float, tch::Device::Cpu)).relu() - 0.3;
            let fused = avg_voxelize(&feats, &idx);
            let autograd = avg_voxelize(&feats.copy().set_requires_grad(true), &idx);
            assert!(autograd.requires_grad() && !fused.requires_grad());
            let direct = super::super::fused::voxelize(&feats, &idx.flat, &idx.count).view([b, c, r, r, r]);
            assert_eq!(differing(&fused, &direct), 0, "avg_voxelize took the fused path");
            assert_eq!(differing(&fused, &autograd), 0, "voxelisation, shape {:?}: values that differ", (b, n, c, r));
            let vox = Tensor::randn([b, c, r, r, r], (Kind::Float, tch::Device::Cpu)).relu() - 0.5;
            let fused = trilinear_devoxelize(&vox, &idx);
            let autograd = trilinear_devoxelize(&vox.copy().set_requires_grad(true), &idx);
            assert!(autograd.requires_grad() && !fused.requires_grad());
            let Devoxelizer::Gather { index, weight } = &idx.devox else { unreachable!("built with the gather") };
            let direct = super::super::fused::devoxelize(&vox.reshape([b, c, r * r * r]), index, weight).expect("the fused path applies to this shape");
            assert_eq!(differing(&fused, &direct), 0, "trilinear_devoxelize took the fused path");
            assert_eq!(differing(&fused, &autograd), 0, "devoxelisation, shape {:?}: values that differ", (b, n, c, r));
        }
    }

    #[test]
    fn identical_points_stay_finite() {
        let xyz = Tensor::ones([1, 3, 16], (Kind::Float, tch::Device::Cpu));
        let idx = VoxelIndex::new(&xyz, 4);
        let v = avg_voxelize(&xyz, &idx);
        let d = trilinear_devoxelize(&v, &idx);
        assert!(bool::try_from(d.isfinite().all()).unwrap());
        assert!((d.double_value(&[0, 0, 0]) - 1.0).abs() < 1e-6);
    }
}
