//! The two networks loaded as one PCM ([`Pcm`]): the checkpoints, the clouds their passes
//! see and the passes themselves.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::{InferError, Result};
use tch::{Device, Tensor};

use crate::factory::config::BuildConfig;
use crate::geometry::camera::Intrinsics;
use crate::sample::{network_cloud, network_map, NetworkMap, Normalisation, Task};
use crate::sources::decode::Plane;
use crate::sources::frame::FrameError;
use crate::store::loader::{draw_picks, gather};
use crate::train::checkpoint::{self, Loaded};

use crate::sample::MapKind;

/// The solver's focal confidence from which the auto recovery uses its focal
/// (`docs/focal.md`, "Which method decides").
pub const DEFAULT_TRUST_FOCAL: f64 = 0.5;

/// The share of the nearest surface's normalised depth that a recovered shift keeps (the
/// shift is capped at (1 - NEAREST_KEPT) min N(p), see [`Pcm::recover`]).
pub const NEAREST_KEPT: f64 = 0.1;

/// The two trained networks and the sample settings they were trained with. Each network
/// may be an ensemble: several trainings of one task (e.g. other seeds) whose outputs are
/// averaged row by row, which averages out what differs between trainings
/// (`docs/focal.md`, "An ensemble of focal networks", measures what that buys).
pub struct Pcm {
    shift: TaskNet,
    focal: TaskNet,
    device: Device,
    pub normalisation: Normalisation,
    max_voxels: usize,
    /// The ranges of the targets the networks were trained on; their outputs are clamped
    /// to them (a network says nothing reliable outside its training range, and a focal
    /// ratio <= 0 from a poorly trained network would be meaningless).
    pub shift_range: [f64; 2],
    pub focal_range: [f64; 2],
    /// The mean training targets: the constant predictors of the evaluation.
    pub shift_mean: f64,
    pub focal_mean: f64,
    /// The shift distribution of the shift network's store (D*, before normalisation).
    pub shift_draws: crate::sample::TaskConfig,
    /// Views averaged per prediction (test-time augmentation): view v draws its own points
    /// and is mirrored when v is odd. 1 (the default) is a single draw, as in training.
    pub views: usize,
}

/// One task's networks (an ensemble of one or more) and the cloud they were trained on:
/// every member sees the same cloud, so one draw answers them all.
struct TaskNet {
    members: Vec<Mutex<Loaded>>,
    /// The store's voxel size for the task's clouds.
    voxel: f32,
    /// Points drawn per pass.
    points: usize,
    /// The radius of the points' voxel normals ([`crate::model::ModelConfig::voxel_normals`]; 0: none).
    normals: usize,
    /// Rows of the network input per point ([`crate::model::ModelConfig::input_rows`]).
    rows: usize,
}

/// The members of one task's ensemble and the first one's build config; every member must
/// be a network of `task` made on the same samples' settings.
fn load_members(task: Task, flag: &str, paths: &[PathBuf], device: Device) -> Result<(TaskNet, BuildConfig)> {
    let Some(first) = paths.first() else {
        return Err(InferError::Networks(format!("{flag} names no checkpoint")));
    };
    let voxel = |c: &BuildConfig| match task {
        Task::Shift => c.shift.voxel_size,
        Task::Focal => c.focal.voxel_size,
    };
    let mut members = Vec::with_capacity(paths.len());
    let mut config: Option<(BuildConfig, usize, i64)> = None;
    for path in paths {
        let l = checkpoint::load(path, device)?;
        if l.meta.task != task {
            return Err(InferError::Networks(format!("{flag} is a {} network: {}", l.meta.task.name(), path.display())));
        }
        let c = build_config_of(&l, path)?;
        let points = l.meta.train.data.points;
        let normals = l.model.config.voxel_normals;
        if let Some((c0, p0, n0)) = &config {
            if c.normalisation != c0.normalisation || voxel(&c) != voxel(c0) || points != *p0 || normals != *n0 {
                return Err(InferError::Networks(format!(
                    "the {} networks of an ensemble must see the same clouds (normalisation, voxel size, points, voxel normals): {} and {}",
                    task.name(),
                    first.display(),
                    path.display()
                )));
            }
        } else {
            config = Some((c, points, normals));
        }
        members.push(Mutex::new(l));
    }
    let (c, points, normals) = config.expect("one member at least");
    // The rows follow from the model config, which the members share in what sets them
    // (voxel normals checked above).
    let rows = members[0].lock().expect("network lock").model.config.input_rows();
    Ok((TaskNet { members, voxel: voxel(&c), points, normals: normals as usize, rows }, c))
}

fn build_config_of(l: &Loaded, path: &Path) -> Result<BuildConfig> {
    let mut v = l.meta.store.build_config.clone();
    if let Some(o) = v.as_object_mut() {
        o.remove("sources");
    }
    let text = toml::to_string(&v).map_err(|e| crate::util::PathError::new(path, format!("checkpoint's build config is not TOML-shaped ({e})")))?;
    BuildConfig::from_toml(&text, &path.display().to_string()).map_err(InferError::from)
}

impl Pcm {
    /// One shift and one focal network.
    pub fn load(shift_ckpt: &Path, focal_ckpt: &Path, device: Device) -> Result<Self> {
        Self::load_ensembles(&[shift_ckpt.to_path_buf()], &[focal_ckpt.to_path_buf()], device)
    }

    /// Ensembles of shift and focal networks (one or more checkpoints each). The members of
    /// one task must have been trained on the same samples' settings (normalisation, voxel
    /// size, points); their training ranges and mean targets are the first member's.
    pub fn load_ensembles(shift_ckpts: &[PathBuf], focal_ckpts: &[PathBuf], device: Device) -> Result<Self> {
        let (shift, sc) = load_members(Task::Shift, "--shift-model", shift_ckpts, device)?;
        let (focal, fc) = load_members(Task::Focal, "--focal-model", focal_ckpts, device)?;
        let (shift_ckpt, focal_ckpt) = (&shift_ckpts[0], &focal_ckpts[0]);
        let (s0, f0) = (shift.members[0].lock().expect("network lock"), focal.members[0].lock().expect("network lock"));
        let (shift_range, focal_range) = (s0.meta.store.target_range, f0.meta.store.target_range);
        let (shift_mean, focal_mean) = (s0.meta.store.target_mean, f0.meta.store.target_mean);
        drop((s0, f0));
        if sc.normalisation.map != fc.normalisation.map {
            return Err(InferError::Networks(format!(
                "the shift network was trained on {} maps, the focal network on {} maps: {} and {}",
                sc.normalisation.map,
                fc.normalisation.map,
                shift_ckpt.display(),
                focal_ckpt.display()
            )));
        }
        if sc.normalisation != fc.normalisation {
            return Err(InferError::Networks(format!(
                "the networks were trained on differently normalised depth ({:?} vs {:?}): {} and {}",
                sc.normalisation,
                fc.normalisation,
                shift_ckpt.display(),
                focal_ckpt.display()
            )));
        }
        Ok(Self {
            shift,
            focal,
            device,
            normalisation: sc.normalisation,
            max_voxels: sc.max_voxels.max(fc.max_voxels),
            shift_range,
            focal_range,
            shift_mean,
            focal_mean,
            shift_draws: sc.shift,
            views: 1,
        })
    }

    /// How many networks answer each task's passes.
    pub fn members(&self, task: Task) -> usize {
        self.net(task).members.len()
    }

    fn net(&self, task: Task) -> &TaskNet {
        match task {
            Task::Shift => &self.shift,
            Task::Focal => &self.focal,
        }
    }

    /// The kind of map the networks were trained on: depth or disparity.
    pub fn map_kind(&self) -> MapKind {
        self.normalisation.map
    }

    /// Refuses maps of another kind than the networks': a depth shift cannot undo a
    /// disparity shift, nor the other way round.
    pub fn accepts(&self, kind: MapKind) -> Result<()> {
        if kind == self.map_kind() {
            return Ok(());
        }
        Err(InferError::Networks(format!("the networks were trained on {} maps and the input maps are {} maps", self.map_kind(), kind)))
    }

    /// The networks' view of a map: the inference normalisation the training samples went
    /// through ([`network_map`]).
    pub fn prepare(&self, depth: &Plane<f32>, path: &Path) -> Result<NetworkMap, FrameError> {
        network_map(&depth.data, depth.width, depth.height, &self.normalisation, 0.0).map_err(|e| FrameError::new(path, e.to_string()))
    }

    /// One network's output for the cloud of N(p) - `correction` seen with `k` (the mean over
    /// [`Pcm::views`]), with the points it saw.
    pub fn predict(&self, task: Task, p: &NetworkMap, correction: f32, k: &Intrinsics) -> Result<(f64, usize)> {
        let (mean, _, n) = self.predict_views(task, p, correction, k, self.views)?;
        Ok((mean, n))
    }

    /// [`Pcm::predict`] over `views` views: the mean, the standard deviation over the views,
    /// and the points seen.
    pub fn predict_views(&self, task: Task, p: &NetworkMap, correction: f32, k: &Intrinsics, views: usize) -> Result<(f64, f64, usize)> {
        let (rows, n) = self.pass_points(task, p, correction, k, views)?;
        let view = crate::geometry::camera::view_tangent(p.height as f64, k.fy);
        // pass_points draws max(views, 1) rows, all of the same view.
        let outs = self.forward_rows(task, &rows, &vec![view; views.max(1)])?;
        let (mean, spread) = summarise(task, &outs)?;
        Ok((mean, spread, n))
    }

    /// What one network pass sees: `views` draws of the network's fixed number of points
    /// (odd ones mirrored) from the cloud of N(p) - `correction` seen with `k`, as
    /// [views, 3, points] flattened ([views, 6, points] with the points' voxel normals when
    /// the network takes them, as the trainer's loader draws them), and the cloud's size
    /// (voxels).
    pub(crate) fn pass_points(&self, task: Task, p: &NetworkMap, correction: f32, k: &Intrinsics, views: usize) -> Result<(Vec<f32>, usize), PassError> {
        let &TaskNet { voxel, points, normals: radius, rows, .. } = self.net(task);
        // Fixed seeds: the same map always gives the same answer.
        let mut rng = crate::util::seed::rng(0, &[b"infer", task.name().as_bytes()]);
        let (cloud, _) =
            network_cloud(p, correction, k, voxel, self.max_voxels, &mut rng).map_err(|e| PassError::Cloud { task: task.name(), reason: e.to_string() })?;
        if cloud.is_empty() {
            return Err(PassError::NoPoints { task: task.name() });
        }
        let xyz = cloud.xyz();
        let views = views.max(1);
        let index = (radius > 0).then(|| crate::geometry::normals::VoxelKeys::new(&cloud));
        let mut drawn = vec![0f32; views * rows * points];
        for (v, view) in drawn.chunks_exact_mut(rows * points).enumerate() {
            let picks = draw_picks(cloud.len(), points, &crate::util::seed::Stream::new(0, &[b"infer", task.name().as_bytes(), &(v as u64).to_le_bytes()]));
            let (at, normals) = view.split_at_mut(3 * points);
            gather(&xyz, &picks, at);
            if let Some(index) = &index {
                crate::geometry::normals::voxel_normals(&cloud, index, &picks, radius, normals);
            }
            if v % 2 == 1 {
                crate::store::loader::mirror_x(at);
                if radius > 0 {
                    crate::store::loader::mirror_x(normals);
                }
            }
        }
        Ok((drawn, cloud.len()))
    }

    /// The networks' answer (the shift, or the focal ratio) for each row of `rows` ([rows, 3,
    /// points] flattened), seen with views of tan(vfov / 2) `views` (one per row), in one
    /// forward pass per member (batch norm in inference mode: rows do not see each other);
    /// an ensemble's is the mean of its members' answers, summed in member order.
    pub(crate) fn forward_rows(&self, task: Task, rows: &[f32], views: &[f64]) -> Result<Vec<f64>, PassError> {
        let TaskNet { points, members: nets, rows: channels, .. } = self.net(task);
        let t = Tensor::from_slice(rows).view([-1, *channels as i64, *points as i64]).to_device(self.device);
        let mut sum: Vec<f64> = Vec::new();
        for net in nets {
            let net = net.lock().expect("network lock");
            let raw: Vec<f64> = tch::no_grad(|| net.model.forward_t(&t, false))
                .to_kind(tch::Kind::Double)
                .view([-1])
                .try_into()
                .map_err(|e: tch::TchError| PassError::Output { task: task.name(), reason: e.to_string() })?;
            let output = net.model.output();
            let out: Vec<f64> = raw.iter().zip(views).map(|(&y, &v)| crate::model::focal_ratio_of(output, y, v)).collect();
            if sum.is_empty() {
                sum = out;
            } else {
                sum.iter_mut().zip(&out).for_each(|(s, o)| *s += o);
            }
        }
        if nets.len() > 1 {
            let n = nets.len() as f64;
            sum.iter_mut().for_each(|s| *s /= n);
        }
        Ok(sum)
    }

    /// The plane solver's answer for a map (seen from the initial focal `k0.fy`), searched
    /// in the shifts the networks' cap admits.
    pub fn solve_planes(&self, p: &NetworkMap, k0: &Intrinsics, o: &crate::infer::planes::PlaneOptions) -> crate::infer::planes::Solution {
        // Disparity shifts beyond -1 (median units) would leave half the map without depth.
        let lowest = match p.kind {
            MapKind::Depth => -2.0,
            MapKind::Disparity => -1.0,
        };
        crate::infer::planes::solve(p, k0, [lowest, self.shift_cap(p)], o)
    }

    /// The largest shift a map admits: `NEAREST_KEPT` of its nearest normalised depth stays
    /// (disparity maps: of the disparity of its farthest 2 %, so that a shift leaves
    /// the far surfaces at a finite depth).
    pub fn shift_cap(&self, p: &NetworkMap) -> f64 {
        match p.kind {
            MapKind::Depth => (1.0 - NEAREST_KEPT) * p.range.0 as f64,
            MapKind::Disparity => (1.0 - NEAREST_KEPT) * p.low as f64,
        }
    }

    /// A shift output as used: clamped to the range the network was trained on, and below
    /// the nearest surface: the true correction keeps every valid depth positive (N(p) - T
    /// is proportional to the true depth, so T < min N(p)), and a larger output would only
    /// push the nearest surfaces behind the camera.
    pub fn clamp_shift(&self, p: &NetworkMap, d: f64) -> f64 {
        d.clamp(self.shift_range[0], self.shift_range[1]).min(self.shift_cap(p))
    }
}

/// Why a network pass gave no answer (cloneable: a pass shared by several recoveries
/// answers each of them).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PassError {
    #[error("cannot make the {task} cloud ({reason})")]
    Cloud { task: &'static str, reason: String },
    #[error("no points left for the {task} network")]
    NoPoints { task: &'static str },
    #[error("the {task} network's output ({reason})")]
    Output { task: &'static str, reason: String },
    /// A broken network.
    #[error("the {task} network's output is not finite ({value})")]
    NotFinite { task: &'static str, value: f64 },
    /// The forward thread of a batched evaluation is gone.
    #[error("the forward pass stopped")]
    Stopped,
}

/// The mean and the standard deviation of a pass's outputs over its views; a non-finite
/// mean is an error (a broken network).
pub(crate) fn summarise(task: Task, outs: &[f64]) -> Result<(f64, f64), PassError> {
    let mean = outs.iter().sum::<f64>() / outs.len() as f64;
    if !mean.is_finite() {
        return Err(PassError::NotFinite { task: task.name(), value: mean });
    }
    let spread = (outs.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / outs.len() as f64).sqrt();
    Ok((mean, spread))
}
