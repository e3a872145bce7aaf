//! The PCM regressor: a PVCNN backbone built from a block list, a global pool and an MLP head
//! to one scalar (the shift D, or the focal ratio a).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Kind, Tensor};

use super::layers::{PvConv, SharedMlp};
use super::voxel_ops::VoxelIndex;
use crate::sample::Task;

/// A model config that cannot be built: the reason names the key.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ModelError(pub String);

/// Global pooling of the backbone's last features before the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pool {
    Max,
    /// Max and mean, concatenated.
    MaxMean,
}

/// The network's shape; saved with every checkpoint, checked when one is loaded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// (out_channels, num_blocks, voxel_resolution) per stage; resolution 0 = point-only
    /// shared MLP, as the reference's `None`.
    pub blocks: Vec<[i64; 3]>,
    /// Multiplies every block's channels (the reference's width_multiplier).
    pub width: f64,
    /// Multiplies every block's voxel resolution (the reference's voxel_resolution_multiplier).
    pub resolution_multiplier: f64,
    pub squeeze_excitation: bool,
    /// Global pooling of the last features.
    pub pool: Pool,
    /// Hidden sizes of the MLP head (Linear -> BatchNorm1d -> ReLU each), then Linear to 1.
    pub head: Vec<i64>,
    /// k > 0: each point's surface normal, from its k nearest drawn points, joins its
    /// features (3 channels; [`normals`]); 0: none, as in the paper. Angles between surfaces
    /// are what a wrong focal distorts, and a point network otherwise has to learn them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub normals: i64,
    /// r > 0: each point's surface normal from the occupied voxels within r voxels of it in
    /// the whole cloud it was drawn from ([`crate::geometry::normals`]), handed in by the
    /// loader and the inference passes as rows 3-5 of the input (`[B, 6, N]`), joins its
    /// features (3 channels); 0: none. Finer than `normals`, whose neighbours are the few
    /// drawn points.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub voxel_normals: i64,
    /// What the focal network's scalar means ([`FocalOutput`]); the shift network's is its
    /// shift either way.
    #[serde(default, skip_serializing_if = "FocalOutput::is_ratio")]
    pub focal_output: FocalOutput,
}

fn is_zero(k: &i64) -> bool {
    *k == 0
}

/// What the focal network's scalar y means. Either way the network is trained against, and
/// answers, the focal ratio a = f_input / f_true; what differs is who knows the input focal.
///
/// A cloud shows the FOV it was unprojected with (its x/z and y/z span tan(fov_input / 2)),
/// and in training that FOV is the true one divided by a*, so a network that outputs a can
/// lower its loss by reading a* off that span through the training set's prior of true FOVs:
/// on the mixed job's focal samples the input FOV alone predicts a* with 0.82 of the mean
/// predictor's held-out error (`docs/training.md`). At inference that part is a constant FOV.
/// `TrueFov` hands the network the input FOV exactly, so its output is about the scene alone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FocalOutput {
    /// y = a (the paper's).
    #[default]
    Ratio,
    /// y = ln a: a is never negative, and a log loss is defined from the start.
    LogRatio,
    /// y = ln tan(vfov_true / 2), and a = exp(y) / tan(vfov_input / 2) ([`focal_ratio`]): the
    /// network estimates the true FOV from the scene's shape, a constant output is a constant FOV.
    TrueFov,
}

impl FocalOutput {
    fn is_ratio(&self) -> bool {
        *self == FocalOutput::Ratio
    }
}

/// The focal ratio a from the focal network's outputs y `[B]` and the tangents tan(vfov_input / 2)
/// of the views the clouds were unprojected with `[B]` ([`FocalOutput`]).
pub fn focal_ratio(output: FocalOutput, y: &Tensor, view: &Tensor) -> Tensor {
    match output {
        FocalOutput::Ratio => y.shallow_clone(),
        FocalOutput::LogRatio => y.exp(),
        FocalOutput::TrueFov => y.exp() / view,
    }
}

/// [`focal_ratio`] for one output (inference).
pub fn focal_ratio_of(output: FocalOutput, y: f64, view: f64) -> f64 {
    match output {
        FocalOutput::Ratio => y,
        FocalOutput::LogRatio => y.exp(),
        FocalOutput::TrueFov => y.exp() / view,
    }
}

/// Input channels of each task's network (`docs/network.md`): shift xyz; focal xyz, x/z, y/z;
/// either with the normals (3 more) when `normals` or `voxel_normals` is > 0.
pub fn in_channels(task: Task, config: &ModelConfig) -> i64 {
    let base = match task {
        Task::Shift => 3,
        Task::Focal => 5,
    };
    if config.normals > 0 || config.voxel_normals > 0 {
        base + 3
    } else {
        base
    }
}

impl ModelConfig {
    /// Rows of the network's input per point: xyz, then the voxel normals when it takes them.
    pub fn input_rows(&self) -> usize {
        if self.voxel_normals > 0 {
            6
        } else {
            3
        }
    }
}

/// Smallest depth the focal network divides by (normalised-depth units).
pub const MIN_Z: f64 = 1e-3;

/// The features a task's network sees: xyz [B, 3, N] -> [B, C, N] (then the normals from
/// `normals` neighbours, when > 0).
pub fn input_features(task: Task, xyz: &Tensor, normals: i64) -> Tensor {
    let f = match task {
        Task::Shift => xyz.shallow_clone(),
        Task::Focal => {
            // Voxel centres can sit at z = 0 (a point within half a voxel of the camera,
            // e.g. after a large shift): keep the ratios finite.
            let z = xyz.narrow(1, 2, 1).clamp_min(MIN_Z);
            Tensor::cat(&[xyz.shallow_clone(), xyz.narrow(1, 0, 2) / z], 1)
        }
    };
    if normals > 0 {
        Tensor::cat(&[f, self::normals(xyz, normals)], 1)
    } else {
        f
    }
}

/// The unit eigenvector of the smallest eigenvalue of each symmetric 3x3 matrix [R, 3, 3] ->
/// [R, 3], in closed form (the trigonometric solution of the characteristic cubic, then the
/// longest cross product of two rows of C - lambda I): elementwise tensor work, where
/// LAPACK's batched eigh costs several times a whole tiny training step. An isotropic
/// neighbourhood (no direction of least spread) gives the optical axis (0, 0, 1).
pub fn least_spread_direction(cov: &Tensor) -> Tensor {
    let e = |i: i64, j: i64| cov.select(1, i).select(1, j); // [R]
    let (c00, c11, c22, c01, c02, c12) = (e(0, 0), e(1, 1), e(2, 2), e(0, 1), e(0, 2), e(1, 2));
    let q = (&c00 + &c11 + &c22) / 3.0;
    let p1 = c01.square() + c02.square() + c12.square();
    let p2 = (&c00 - &q).square() + (&c11 - &q).square() + (&c22 - &q).square() + &p1 * 2.0;
    let p = (p2 / 6.0).sqrt().clamp_min(1e-30);
    // B = (C - q I) / p; r = det(B) / 2 in [-1, 1].
    let (b00, b11, b22, b01, b02, b12) = ((&c00 - &q) / &p, (&c11 - &q) / &p, (&c22 - &q) / &p, &c01 / &p, &c02 / &p, &c12 / &p);
    let det = &b00 * (&b11 * &b22 - b12.square()) - &b01 * (&b01 * &b22 - &b12 * &b02) + &b02 * (&b01 * &b12 - &b11 * &b02);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let lambda = &q + &p * 2.0 * (phi + 2.0 * std::f64::consts::PI / 3.0).cos(); // the smallest
    let eye = Tensor::eye(3, (Kind::Float, cov.device()));
    let m = cov - lambda.view([-1, 1, 1]) * eye; // [R, 3, 3], rank <= 2
    let rows = |i: i64| m.select(1, i); // [R, 3]
    let crosses = Tensor::stack(&[rows(0).cross(&rows(1), 1), rows(0).cross(&rows(2), 1), rows(1).cross(&rows(2), 1)], 1); // [R, 3, 3]
    let norms = crosses.square().sum_dim_intlist(2, false, Kind::Float); // [R, 3]
    let best = norms.argmax(1, true); // [R, 1]
    let v = crosses.gather(1, &best.unsqueeze(2).expand([-1, 1, 3], false), false).squeeze_dim(1); // [R, 3]
    let len = v.square().sum_dim_intlist(1, true, Kind::Float).sqrt();
    let axis = Tensor::from_slice(&[0f32, 0.0, 1.0]).to_device(cov.device()).view([1, 3]).expand_as(&v);
    // The cross products scale as the square of C: shorter than 1e-8 trace^2 is no direction.
    let ok = len.gt_tensor(&((&q * 3.0).square().view([-1, 1]) * 1e-8 + 1e-30)); // [R, 1]
    (v / len.clamp_min(1e-30)).where_self(&ok, &axis)
}

/// Rows of the distance matrix computed at once (bounds the memory of a 20,000-point cloud).
const NORMAL_ROWS: i64 = 2048;

/// Each point's unit surface normal [B, 3, N] from xyz [B, 3, N]: the direction of least
/// spread of its k nearest points (itself included), turned towards the camera (n . p <= 0).
/// Computed from the drawn points themselves, after any augmentation, so training and
/// inference make them by the same code from what the network sees; no gradient flows.
pub fn normals(xyz: &Tensor, k: i64) -> Tensor {
    tch::no_grad(|| {
        let (b, n) = (xyz.size()[0], xyz.size()[2]);
        let k = k.min(n);
        let p = xyz.transpose(1, 2).contiguous(); // [B, N, 3]
        let mut out = Vec::with_capacity(b as usize);
        for i in 0..b {
            let pi = p.get(i); // [N, 3]
            let mut rows = Vec::new();
            let mut start = 0;
            while start < n {
                let len = NORMAL_ROWS.min(n - start);
                let q = pi.narrow(0, start, len); // [R, 3]
                                                  // Squared distances |q|^2 + |p|^2 - 2 q.p, [R, N]; the k smallest.
                let d2 = q.square().sum_dim_intlist(1, true, Kind::Float) + pi.square().sum_dim_intlist(1, true, Kind::Float).transpose(0, 1)
                    - q.matmul(&pi.transpose(0, 1)) * 2.0;
                let (_, idx) = d2.topk(k, 1, false, false); // [R, k]
                let nb = pi.index_select(0, &idx.reshape([-1])).reshape([len, k, 3]); // [R, k, 3]
                let c = &nb - nb.mean_dim(1, true, Kind::Float);
                let cov = c.transpose(1, 2).matmul(&c); // [R, 3, 3]
                let nrm = least_spread_direction(&cov); // [R, 3]
                let facing = (&nrm * &q).sum_dim_intlist(1, true, Kind::Float).gt(0.0); // [R, 1]
                let sign = facing.to_kind(Kind::Float) * -2.0 + 1.0;
                rows.push(nrm * sign);
                start += len;
            }
            out.push(Tensor::cat(&rows, 0)); // [N, 3]
        }
        Tensor::stack(&out, 0).transpose(1, 2).contiguous() // [B, 3, N]
    })
}

enum Layer {
    // Boxed: the layers are a few hundred bytes each and built once.
    Pv(Box<PvConv>),
    Mlp(Box<SharedMlp>),
}

struct HeadLayer {
    fc: nn::Linear,
    bn: nn::BatchNorm,
}

/// PVCNN regressor: xyz `[B, 3, N]` -> prediction `[B]`.
pub struct Pvcnn {
    pub task: Task,
    pub config: ModelConfig,
    layers: Vec<Layer>,
    head: Vec<HeadLayer>,
    out: nn::Linear,
    max_mean: bool,
}

impl Pvcnn {
    pub fn new(vs: &nn::Path, task: Task, config: &ModelConfig) -> Result<Self, ModelError> {
        config.validate()?;
        let mut layers = Vec::new();
        let mut c = in_channels(task, config);
        let root = vs / "layers";
        for (&[out, n, _], res) in config.blocks.iter().zip(config.voxel_grids()) {
            let out = ((out as f64 * config.width) as i64).max(1);
            for _ in 0..n {
                let p = &root / layers.len();
                layers.push(if res > 0 {
                    Layer::Pv(Box::new(PvConv::new(&p, c, out, res, config.squeeze_excitation)))
                } else {
                    Layer::Mlp(Box::new(SharedMlp::new(&p, c, out)))
                });
                c = out;
            }
        }
        let max_mean = config.pool == Pool::MaxMean;
        let mut width = if max_mean { 2 * c } else { c };
        let mut head = Vec::new();
        for (j, &h) in config.head.iter().enumerate() {
            let p = vs / "head" / j;
            let bn = nn::BatchNormConfig { ws_init: nn::Init::Const(1.0), ..Default::default() };
            head.push(HeadLayer { fc: nn::linear(&p / "fc", width, h, Default::default()), bn: nn::batch_norm1d(&p / "bn", h, bn) });
            width = h;
        }
        let out = nn::linear(vs / "out", width, 1, Default::default());
        Ok(Self { task, config: config.clone(), layers, head, out, max_mean })
    }

    /// What the scalar means: the focal network's [`FocalOutput`]; the shift network's is
    /// always the shift (`Ratio`, the identity).
    pub fn output(&self) -> FocalOutput {
        match self.task {
            Task::Shift => FocalOutput::Ratio,
            Task::Focal => self.config.focal_output,
        }
    }

    /// Sets the output layer's bias to `y`, so that a fresh network starts at that output
    /// (for `TrueFov`, a constant FOV) instead of at 0.
    pub fn start_at(&self, y: f64) {
        if let Some(b) = &self.out.bs {
            let _ = tch::no_grad(|| b.shallow_clone().fill_(y));
        }
    }

    /// The target's prediction `[B]`: the shift, or the focal ratio from [`Pvcnn::forward_t`]'s
    /// output and the tangents tan(vfov_input / 2) of the clouds' views `[B]`.
    pub fn predict_t(&self, xyz: &Tensor, view: &Tensor, train: bool) -> Tensor {
        focal_ratio(self.output(), &self.forward_t(xyz, train), view)
    }

    /// input `[B, 3, N]` (xyz), or `[B, 6, N]` (xyz, then the voxel normals) when the config
    /// has `voxel_normals` -> `[B]`.
    pub fn forward_t(&self, input: &Tensor, train: bool) -> Tensor {
        let xyz = &input.narrow(1, 0, 3); // [B, 3, N]
        let mut x = input_features(self.task, xyz, self.config.normals); // [B, C_in, N]
        if self.config.voxel_normals > 0 {
            x = Tensor::cat(&[x, input.narrow(1, 3, 3)], 1);
        }
        let mut grids: BTreeMap<i64, VoxelIndex> = BTreeMap::new();
        for layer in &self.layers {
            x = match layer {
                Layer::Pv(pv) => {
                    let idx = grids.entry(pv.resolution).or_insert_with(|| VoxelIndex::new(xyz, pv.resolution));
                    pv.forward_t(&x, idx, train) // [B, C_out, N]
                }
                Layer::Mlp(m) => m.forward_t(&x, train),
            };
        }
        let mut h = x.amax(2, false); // [B, C]
        if self.max_mean {
            h = Tensor::cat(&[h, x.mean_dim(2, false, Kind::Float)], 1); // [B, 2C]
        }
        for l in &self.head {
            h = h.apply(&l.fc).apply_t(&l.bn, train).relu();
        }
        h.apply(&self.out).squeeze_dim(1) // [B]
    }
}

impl ModelConfig {
    /// Each stage's voxel grid (voxels a side) once the multiplier is applied, at least 2;
    /// 0 for a point-only stage.
    pub fn voxel_grids(&self) -> impl Iterator<Item = i64> + '_ {
        self.blocks.iter().map(|b| match (b[2] as f64 * self.resolution_multiplier) as i64 {
            r if r > 0 => r.max(2),
            _ => 0,
        })
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        self.check().map_err(ModelError)
    }

    fn check(&self) -> Result<(), String> {
        if self.blocks.is_empty() {
            return Err("model.blocks is empty".into());
        }
        for b in &self.blocks {
            if b[0] <= 0 || b[1] <= 0 || b[2] < 0 {
                return Err(format!("model.blocks entry {b:?}: channels and count must be positive, resolution >= 0"));
            }
        }
        if !(self.width > 0.0 && self.resolution_multiplier > 0.0) {
            return Err("model.width and model.resolution_multiplier must be positive".into());
        }
        if self.head.iter().any(|&h| h <= 0) {
            return Err("model.head sizes must be positive".into());
        }
        if self.normals == 1 || self.normals == 2 || self.normals < 0 {
            return Err(format!("model.normals {}: a normal needs at least 3 neighbours (0 turns them off)", self.normals));
        }
        let most = crate::geometry::normals::MAX_RADIUS as i64;
        if !(0..=most).contains(&self.voxel_normals) {
            return Err(format!("model.voxel_normals {}: a radius in voxels from 1 to {most} (0 turns them off)", self.voxel_normals));
        }
        if self.normals > 0 && self.voxel_normals > 0 {
            return Err("model.normals and model.voxel_normals are two kinds of normal: use one".into());
        }
        Ok(())
    }
}

/// Trainable parameters in a var store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form finds the smallest eigenvalue's direction of any symmetric 3x3 matrix:
    /// checked against matrices R diag(l) R^T built with a known direction, and an isotropic one.
    #[test]
    fn the_least_spread_direction_is_the_smallest_eigenvectors() {
        let mut mats = Vec::new();
        let mut want = Vec::new();
        for (i, l) in [[3.0f64, 1.0, 2.0], [1e-4, 5e-3, 2e-3], [1.0, 1.0, 0.5], [2.0, 0.0, 2.0]].iter().enumerate() {
            // A rotation about an axis through (1, 2, 3) by angle i.
            let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 2.0, 3.0)), 0.7 * i as f64);
            let c = r.matrix() * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(*l)) * r.matrix().transpose();
            mats.extend(c.transpose().iter().map(|&v| v as f32)); // row-major
            let k = (0..3).min_by(|&a, &b| l[a].total_cmp(&l[b])).unwrap();
            want.push(r.matrix().column(k).into_owned());
        }
        let got = least_spread_direction(&Tensor::from_slice(&mats).view([-1, 3, 3]));
        let g: Vec<f32> = Vec::try_from(got.reshape([-1])).unwrap();
        for (i, w) in want.iter().enumerate() {
            let dot: f64 = (0..3).map(|a| g[3 * i + a] as f64 * w[a]).sum();
            assert!(dot.abs() > 0.9999, "matrix {i}: {:?} against {w:?}", &g[3 * i..3 * i + 3]);
        }
        let iso = least_spread_direction(&(Tensor::eye(3, (Kind::Float, tch::Device::Cpu)) * 2.0).view([1, 3, 3]));
        assert_eq!(Vec::<f32>::try_from(iso.reshape([-1])).unwrap(), [0.0, 0.0, 1.0]);
    }

    /// Points on a floor (y = -1) and a back wall (z = 3): away from the edge, each normal is
    /// the plane's, turned towards the camera at the origin, and a rotated cloud gives rotated
    /// normals.
    #[test]
    fn normals_are_the_planes_turned_to_the_camera() {
        let mut pts: Vec<[f32; 3]> = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (a, b) = (-1.0 + 0.1 * i as f32, 0.1 * j as f32);
                pts.push([a, -1.0, 1.0 + b]); // floor, z in 1 .. 2.9
                pts.push([a, -1.0 + 0.1 + b, 3.0]); // wall, y in -0.9 .. 1
            }
        }
        let n = pts.len() as i64;
        let flat: Vec<f32> = (0..3).flat_map(|a| pts.iter().map(move |p| p[a])).collect();
        let xyz = Tensor::from_slice(&flat).view([1, 3, n]);
        let nrm = normals(&xyz, 8);
        assert_eq!(nrm.size(), [1, 3, n]);
        let v: Vec<f32> = Vec::try_from(nrm.reshape([-1])).unwrap();
        let at = |i: usize| [v[i], v[n as usize + i], v[2 * n as usize + i]];
        let mut inner_points = Vec::new();
        for (i, p) in pts.iter().enumerate() {
            // Two points' spacing away from the edge (y = -1, z = 3) and from the sides.
            let inner = p[0].abs() < 0.75 && if p[1] == -1.0 { p[2] < 2.6 && p[2] > 1.2 } else { p[1] > -0.6 && p[1] < 0.8 };
            if !inner {
                continue;
            }
            let want = if p[1] == -1.0 { [0.0, 1.0, 0.0] } else { [0.0, 0.0, -1.0] };
            let got = at(i);
            let dot: f32 = (0..3).map(|a| got[a] * want[a]).sum();
            assert!(dot > 0.999, "point {p:?}: normal {got:?}, want {want:?}");
            inner_points.push(i as i64);
        }
        assert!(inner_points.len() > 300, "{}", inner_points.len());
        // A roll of 90 degrees about z (x -> y, y -> -x) rolls the normals with it.
        let rolled = Tensor::cat(&[xyz.narrow(1, 1, 1) * -1.0, xyz.narrow(1, 0, 1), xyz.narrow(1, 2, 1)], 1);
        let r = normals(&rolled, 8);
        let want = Tensor::cat(&[nrm.narrow(1, 1, 1) * -1.0, nrm.narrow(1, 0, 1), nrm.narrow(1, 2, 1)], 1);
        // (On the edge, equidistant neighbours can be picked otherwise after the rounding of
        // the rotation; inside, every neighbour lies on the point's own plane.)
        let inner = Tensor::from_slice(&inner_points);
        let diff = (r - want).index_select(2, &inner).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "{diff}");
        // The features: focal xyz, x/z, y/z and the normals; the model takes them.
        assert_eq!(input_features(Task::Focal, &xyz, 8).size(), [1, 8, n]);
        let cfg = ModelConfig {
            blocks: vec![[8, 1, 4]],
            width: 1.0,
            resolution_multiplier: 1.0,
            squeeze_excitation: false,
            pool: Pool::Max,
            head: vec![],
            normals: 8,
            voxel_normals: 0,
            focal_output: Default::default(),
        };
        assert!(cfg.validate().is_ok() && ModelConfig { normals: 2, ..cfg.clone() }.validate().is_err());
        assert_eq!(in_channels(Task::Focal, &cfg), 8);
        let voxel = ModelConfig { normals: 0, voxel_normals: 3, ..cfg.clone() };
        assert!(voxel.validate().is_ok() && voxel.input_rows() == 6 && in_channels(Task::Shift, &voxel) == 6);
        assert!(ModelConfig { voxel_normals: 3, ..cfg.clone() }.validate().unwrap_err().0.contains("use one"));
        assert!(ModelConfig { normals: 0, voxel_normals: 7, ..cfg }.validate().unwrap_err().0.contains("voxel_normals 7"));
    }
}
