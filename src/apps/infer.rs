//! Using the trained PCM: read a depth (or inverse-depth) map, recover its focal length and
//! depth shift with the two networks (focal and shift passes until the focal settles, or the
//! reference's single focal, shift, focal), the plane solver ([`crate::apps::planes`]) or both, and
//! write the corrected point cloud.
//!
//! The clouds the networks see are made by the functions the factory makes training samples
//! with ([`crate::sample::network_map`], [`crate::sample::network_cloud`]; contract v2,
//! `docs/contract.md`), with the normalisation, voxel sizes and voxel cap recorded in the
//! checkpoints, so inference sees what training saw.

use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

use super::{AppError, Result};
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::factory::config::BuildConfig;
use crate::geometry::camera::{fov_from_focal, Intrinsics};
use crate::sample::{network_cloud, network_map, NetworkMap, Normalisation, Task};
use crate::sources::decode::{self, Plane};
use crate::sources::frame::FrameError;
use crate::store::loader::draw_points;
use crate::train::checkpoint::{self, Loaded};

pub use crate::apps::depth_map::read_map;
pub use crate::sample::MapKind;

/// The solver's focal confidence from which the auto recovery uses its focal
/// (`docs/focal.md`, "Which method decides").
pub const DEFAULT_TRUST_FOCAL: f64 = 0.5;

/// The share of the nearest surface's normalised depth that a recovered shift keeps (the
/// shift is capped at (1 - NEAREST_KEPT) min N(p), see [`Pcm::recover`]).
pub const NEAREST_KEPT: f64 = 0.1;

/// The two trained networks and the sample settings they were trained with.
pub struct Pcm {
    shift: Mutex<Loaded>,
    focal: Mutex<Loaded>,
    device: Device,
    pub normalisation: Normalisation,
    shift_voxel: f32,
    focal_voxel: f32,
    max_voxels: usize,
    shift_points: usize,
    focal_points: usize,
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

/// One pass of a recovery: a network's or the plane solver's.
#[derive(Clone, Debug, Serialize)]
pub struct Step {
    /// `focal`, `shift` (the networks) or `planes` (the solver; `voxels` is then 0).
    pub network: &'static str,
    /// The raw output: the focal ratio a (focal, planes) or the shift D (shift).
    pub output: f64,
    /// The output as used: clamped to the range the network was trained on.
    pub used: f64,
    pub focal_px: f64,
    pub shift: f64,
    /// Points the network saw (voxels, before drawing its fixed number of points).
    pub voxels: usize,
    /// The standard deviation of the output over the views (0 with one view).
    pub spread: f64,
}

/// Who decided each unknown of a recovery, and how sure it was.
#[derive(Clone, Debug, Serialize)]
pub struct Decision {
    /// `planes` (the solver's focal), `networks` (the focal passes) or `guess` (nothing
    /// moved it: the initial focal).
    pub focal: &'static str,
    /// `planes` (the shift the planes justify, 0 for a map as flat as given, or 0 where they
    /// turned the shift network's down), `networks` (the shift network's, shrunk by its
    /// spread) or `none`.
    pub shift: &'static str,
    /// The solver's confidences ([`crate::apps::planes::Solution::focal_confidence`],
    /// [`crate::apps::planes::Solution::shift_confidence`]); 0 where it did not run.
    pub focal_confidence: f64,
    pub shift_confidence: f64,
    /// The last shift-network pass's output and its spread over views, where it ran.
    pub network_shift: Option<f64>,
    pub network_shift_spread: Option<f64>,
    /// Why the networks were not asked (auto), e.g. a map too sparse for them.
    pub declined: Option<String>,
}

/// What the PCM recovered for one map.
#[derive(Clone, Debug, Serialize)]
pub struct Recovery {
    /// The kind of map: depth (the shift is a depth shift) or disparity (a disparity shift).
    pub map: MapKind,
    pub width: usize,
    pub height: usize,
    pub method: FocalMethod,
    pub order: Order,
    /// The last focal pass changed the focal by less than the tolerance (networks), or the
    /// solver's planes agreed (planes); the reference order counts as converged.
    pub converged: bool,
    pub initial_focal_px: f64,
    pub initial_fov_deg: f64,
    /// Every pass, in order.
    pub steps: Vec<Step>,
    /// Who decided the focal and the shift, and how sure it was.
    pub decision: Decision,
    /// The plane solver's answer, when it ran.
    pub planes: Option<crate::apps::planes::Solution>,
    /// The recovered shift T in normalised units (subtracted: N(p) - T; for a disparity
    /// map a disparity shift).
    pub shift: f64,
    /// The same shift in the input's units: depth d = p - shift_input_units, or for a
    /// disparity map corrected q = q - shift_input_units and depth = 1 / corrected q.
    pub shift_input_units: f64,
    pub focal_px: f64,
    pub fov_vertical_deg: f64,
    pub fov_horizontal_deg: f64,
    /// N(p) = (p - offset) / scale.
    pub norm_offset: f64,
    pub norm_scale: f64,
    /// Pixels pushed to non-positive depth by the shift (dropped, never set to 0).
    pub dropped_pixels: usize,
}

fn build_config_of(l: &Loaded, path: &Path) -> Result<BuildConfig> {
    let mut v = l.meta.store.build_config.clone();
    if let Some(o) = v.as_object_mut() {
        o.remove("sources");
    }
    let text = toml::to_string(&v).map_err(|e| AppError::Run(format!("checkpoint's build config is not TOML-shaped ({e}): {}", path.display())))?;
    BuildConfig::from_toml(&text, &path.display().to_string()).map_err(AppError::from)
}

impl Pcm {
    pub fn load(shift_ckpt: &Path, focal_ckpt: &Path, device: Device) -> Result<Self> {
        let shift = checkpoint::load(shift_ckpt, device)?;
        let focal = checkpoint::load(focal_ckpt, device)?;
        if shift.meta.task != Task::Shift {
            return Err(AppError::Run(format!("--shift-model is a {} network: {}", shift.meta.task.name(), shift_ckpt.display())));
        }
        if focal.meta.task != Task::Focal {
            return Err(AppError::Run(format!("--focal-model is a {} network: {}", focal.meta.task.name(), focal_ckpt.display())));
        }
        let (sc, fc) = (build_config_of(&shift, shift_ckpt)?, build_config_of(&focal, focal_ckpt)?);
        let (shift_range, focal_range) = (shift.meta.store.target_range, focal.meta.store.target_range);
        let (shift_mean, focal_mean) = (shift.meta.store.target_mean, focal.meta.store.target_mean);
        if sc.normalisation.map != fc.normalisation.map {
            return Err(AppError::Run(format!(
                "the shift network was trained on {} maps, the focal network on {} maps: {} and {}",
                sc.normalisation.map,
                fc.normalisation.map,
                shift_ckpt.display(),
                focal_ckpt.display()
            )));
        }
        if sc.normalisation != fc.normalisation {
            return Err(AppError::Run(format!(
                "the networks were trained on differently normalised depth ({:?} vs {:?}): {} and {}",
                sc.normalisation,
                fc.normalisation,
                shift_ckpt.display(),
                focal_ckpt.display()
            )));
        }
        Ok(Self {
            shift_points: shift.meta.train.data.points,
            focal_points: focal.meta.train.data.points,
            shift: Mutex::new(shift),
            focal: Mutex::new(focal),
            device,
            normalisation: sc.normalisation,
            shift_voxel: sc.shift.voxel_size,
            focal_voxel: fc.focal.voxel_size,
            max_voxels: sc.max_voxels.max(fc.max_voxels),
            shift_range,
            focal_range,
            shift_mean,
            focal_mean,
            shift_draws: sc.shift,
            views: 1,
        })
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
        Err(AppError::Run(format!("the networks were trained on {} maps and the input maps are {} maps", self.map_kind(), kind)))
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
        let outs = self.forward_rows(task, &rows)?;
        let (mean, spread) = summarise(task, &outs)?;
        Ok((mean, spread, n))
    }

    /// What one network pass sees: `views` draws of the network's fixed number of points
    /// (odd ones mirrored) from the cloud of N(p) - `correction` seen with `k`, as
    /// [views, 3, points] flattened, and the cloud's size (voxels).
    pub(crate) fn pass_points(&self, task: Task, p: &NetworkMap, correction: f32, k: &Intrinsics, views: usize) -> Result<(Vec<f32>, usize)> {
        let (voxel, points) = match task {
            Task::Shift => (self.shift_voxel, self.shift_points),
            Task::Focal => (self.focal_voxel, self.focal_points),
        };
        // Fixed seeds: the same map always gives the same answer.
        let mut rng = crate::util::seed::rng(0, &[b"infer", task.name().as_bytes()]);
        let mut keys = crate::geometry::voxel::KeyBuffers::default();
        let (cloud, _) = network_cloud(p, correction, k, voxel, self.max_voxels, &mut rng, &mut keys)
            .map_err(|e| AppError::Run(format!("cannot make the {} cloud ({e})", task.name())))?;
        if cloud.is_empty() {
            return Err(AppError::Run(format!("no points left for the {} network", task.name())));
        }
        let xyz = cloud.xyz();
        let views = views.max(1);
        let mut drawn = vec![0f32; views * 3 * points];
        for (v, view) in drawn.chunks_exact_mut(3 * points).enumerate() {
            draw_points(&xyz, points, &crate::util::seed::Stream::new(0, &[b"infer", task.name().as_bytes(), &(v as u64).to_le_bytes()]), view);
            if v % 2 == 1 {
                crate::store::loader::mirror_x(view);
            }
        }
        Ok((drawn, cloud.len()))
    }

    /// The network's output for each row of `rows` ([rows, 3, points] flattened), in one
    /// forward pass (batch norm in inference mode: rows do not see each other).
    pub(crate) fn forward_rows(&self, task: Task, rows: &[f32]) -> Result<Vec<f64>> {
        let (points, net) = match task {
            Task::Shift => (self.shift_points, &self.shift),
            Task::Focal => (self.focal_points, &self.focal),
        };
        let t = Tensor::from_slice(rows).view([-1, 3, points as i64]).to_device(self.device);
        let net = net.lock().expect("network lock");
        tch::no_grad(|| net.model.forward_t(&t, false))
            .to_kind(tch::Kind::Double)
            .view([-1])
            .try_into()
            .map_err(|e| AppError::Run(format!("network output ({e})")))
    }

    /// The plane solver's answer for a map (seen from the initial focal `k0.fy`), searched
    /// in the shifts the networks' cap admits.
    pub fn solve_planes(&self, p: &NetworkMap, k0: &Intrinsics, o: &crate::apps::planes::PlaneOptions) -> crate::apps::planes::Solution {
        // Disparity shifts beyond -1 (median units) would leave half the map without depth.
        let lowest = match p.kind {
            MapKind::Depth => -2.0,
            MapKind::Disparity => -1.0,
        };
        crate::apps::planes::solve(p, k0, [lowest, self.shift_cap(p)], o)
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

    /// Recovers the focal and shift of a map from the initial intrinsics `k0`, by the
    /// method and order of `o` (see [`RecoverOptions`]).
    pub fn recover(&self, p: &NetworkMap, k0: &Intrinsics, o: &RecoverOptions) -> Result<Recovery> {
        self.recover_with(p, k0, o, None)
    }

    /// [`Pcm::recover`] with the plane solver's answer already known (`planes`, from
    /// [`Pcm::solve_planes`] with `o.planes`, seen from any initial focal): the solver does
    /// not depend on the initial guess, so an evaluation solves each map once.
    pub fn recover_with(&self, p: &NetworkMap, k0: &Intrinsics, o: &RecoverOptions, planes: Option<&crate::apps::planes::Solution>) -> Result<Recovery> {
        self.recover_using(p, k0, o, planes, &|task, correction, k, views| self.predict_views(task, p, correction, k, views))
    }

    /// [`Pcm::recover_with`] with the network passes answered by `passes` (task, correction,
    /// focal, views -> mean, spread, points): [`Pcm::predict_views`] on this map, or a
    /// [`crate::apps::passes`] round that batches the passes of many recoveries.
    pub fn recover_using(
        &self,
        p: &NetworkMap,
        k0: &Intrinsics,
        o: &RecoverOptions,
        planes: Option<&crate::apps::planes::Solution>,
        passes: &PassFn<'_>,
    ) -> Result<Recovery> {
        let mut steps = Vec::new();
        let uses_solver = o.focal_method != FocalMethod::Net;
        let sol = uses_solver.then(|| match planes {
            Some(s) => s.seen_from(k0.fy),
            None => self.solve_planes(p, k0, &o.planes),
        });
        let (mut k, mut shift, mut converged) = (*k0, 0.0, false);
        let mut decision = Decision {
            focal: "guess",
            shift: "none",
            focal_confidence: sol.as_ref().map_or(0.0, |s| s.focal_confidence),
            shift_confidence: sol.as_ref().map_or(0.0, |s| s.shift_confidence),
            network_shift: None,
            network_shift_spread: None,
            declined: None,
        };
        // What the solver settles before any network runs: (focal, shift) each when trusted.
        let (mut focal_fixed, mut shift_fixed) = (false, false);
        if let Some(sol) = &sol {
            let (trust_focal, trust_shift, shift_value) = match o.focal_method {
                FocalMethod::Net => unreachable!("the solver runs for the other methods"),
                // Its answers as they are: the focal where a pair agrees, the shift where the
                // planes constrain it (else the initial focal and no shift).
                FocalMethod::Planes => (sol.focal_ok, true, if sol.shift_ok { sol.shift } else { 0.0 }),
                FocalMethod::Both => (sol.focal_ok, sol.focal_ok && sol.shift_ok, sol.shift),
                // The focal where the solver is sure enough; the shift wherever the planes
                // can judge it, as much of it as they justify (none for a map as flat as given).
                FocalMethod::Auto => (sol.focal_ok && sol.focal_confidence >= o.trust_focal, sol.shift_ok, sol.shift_justified),
            };
            if trust_focal {
                k = scale_k(k0, sol.focal_ratio);
                focal_fixed = true;
                decision.focal = "planes";
            }
            if trust_shift {
                shift = shift_value.min(self.shift_cap(p));
                shift_fixed = true;
                decision.shift = if sol.shift_ok { "planes" } else { "none" };
            }
            steps.push(Step {
                network: "planes",
                output: sol.focal_ratio,
                used: if trust_focal { sol.focal_ratio } else { 1.0 },
                focal_px: k.fy,
                shift,
                voxels: 0,
                spread: 0.0,
            });
            // The solver's answer counts as converged where its focal is used.
            converged = focal_fixed;
        }
        let mut networks = match o.focal_method {
            FocalMethod::Planes => false,
            FocalMethod::Net => true,
            FocalMethod::Both | FocalMethod::Auto => !focal_fixed || !shift_fixed,
        };
        // The networks learnt from maps with depth nearly everywhere; a map with depth on a
        // small share of its pixels (a LiDAR scan) is not one they can judge.
        let valid_share = p.valid_pixels as f64 / (p.width * p.height).max(1) as f64;
        if networks && o.focal_method == FocalMethod::Auto && valid_share < o.min_network_valid {
            networks = false;
            decision.declined = Some(format!("depth on {:.1} % of the pixels, the networks want {:.0} %", 100.0 * valid_share, 100.0 * o.min_network_valid));
        }
        // The auto recovery judges the shift network by its spread over several views, and
        // averages the focal network's over several (one draw's points leave the focal noisy).
        let auto = o.focal_method == FocalMethod::Auto;
        let shift_views = if auto { self.views.max(o.shift_views) } else { self.views };
        let focal_views = if auto { self.views.max(o.focal_views) } else { self.views };
        let shift_pass = |k: &Intrinsics, steps: &mut Vec<Step>, decision: &mut Decision| -> Result<f64> {
            let (d, sd, n) = passes(Task::Shift, 0.0, k, shift_views)?;
            let mut t = self.clamp_shift(p, d);
            decision.shift = "networks";
            if auto {
                // Shrink toward 0 (the map as given) as the views disagree: t^2 / (t^2 + sd^2).
                t *= t * t / (t * t + sd * sd).max(1e-300);
                decision.network_shift = Some(d);
                decision.network_shift_spread = Some(sd);
                // Where the map shows planes, they judge the proposal even if they cannot fix
                // the shift themselves: a shift that does not flatten them clearly is not taken.
                if let Some(sol) = &sol {
                    if let (Some(f0), Some(ft)) = (sol.flatness_at(0.0), sol.flatness_at(t)) {
                        if !(f0 >= o.min_gain * ft) {
                            t = 0.0;
                            decision.shift = "planes";
                        }
                    }
                }
            }
            steps.push(Step { network: "shift", output: d, used: t, focal_px: k.fy, shift: t, voxels: n, spread: sd });
            Ok(t)
        };
        if networks && focal_fixed {
            // The solver's focal, the shift network's shift.
            shift = shift_pass(&k, &mut steps, &mut decision)?;
        } else if networks {
            // Focal, then shift, then focal again, ... (the reference stops after the second
            // focal pass); converged once a focal pass after a shift pass changes the focal by
            // less than the tolerance. A shift the solver fixed stays.
            let focal_passes = match o.order {
                Order::Reference => 2,
                Order::Converge => o.max_passes.max(2),
            };
            decision.focal = "networks";
            for pass in 0..focal_passes {
                // Focal: the output is f_input / f_true, so it divides.
                let (a, sd, n) = passes(Task::Focal, shift as f32, &k, focal_views)?;
                let a_used = a.clamp(self.focal_range[0], self.focal_range[1]);
                k = scale_k(&k, a_used);
                steps.push(Step { network: "focal", output: a, used: a_used, focal_px: k.fy, shift, voxels: n, spread: sd });
                if pass > 0 && (a_used - 1.0).abs() < o.tolerance {
                    converged = true;
                    break;
                }
                if pass + 1 == focal_passes {
                    converged = o.order == Order::Reference;
                    break;
                }
                if shift_fixed {
                    // Only the focal is left to settle; a second pass with the same shift is
                    // a plain repeat, so pass on to the next focal pass.
                    continue;
                }
                // Shift: the network sees the uncorrected map under the current focal.
                shift = shift_pass(&k, &mut steps, &mut decision)?;
            }
        }
        let dropped = p.dn.iter().filter(|&&z| z.is_finite() && z - (shift as f32) <= 0.0).count();
        Ok(Recovery {
            map: p.kind,
            width: p.width,
            height: p.height,
            method: o.focal_method,
            order: o.order,
            converged,
            initial_focal_px: k0.fy,
            initial_fov_deg: fov_from_focal(k0.fy, p.height),
            steps,
            decision,
            planes: sol,
            shift,
            shift_input_units: shift * p.norm.scale + p.norm.offset,
            focal_px: k.fy,
            fov_vertical_deg: fov_from_focal(k.fy, p.height),
            fov_horizontal_deg: fov_from_focal(k.fx, p.width),
            norm_offset: p.norm.offset,
            norm_scale: p.norm.scale,
            dropped_pixels: dropped,
        })
    }

    /// A shift output as used: clamped to the range the network was trained on, and below
    /// the nearest surface: the true correction keeps every valid depth positive (N(p) - T
    /// is proportional to the true depth, so T < min N(p)), and a larger output would only
    /// push the nearest surfaces behind the camera.
    pub fn clamp_shift(&self, p: &NetworkMap, d: f64) -> f64 {
        d.clamp(self.shift_range[0], self.shift_range[1]).min(self.shift_cap(p))
    }
}

/// The mean and the standard deviation of a pass's outputs over its views; a non-finite
/// mean is an error (a broken network).
pub(crate) fn summarise(task: Task, outs: &[f64]) -> Result<(f64, f64)> {
    let mean = outs.iter().sum::<f64>() / outs.len() as f64;
    if !mean.is_finite() {
        return Err(AppError::Run(format!("the {} network's output is not finite ({mean})", task.name())));
    }
    let spread = (outs.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / outs.len() as f64).sqrt();
    Ok((mean, spread))
}

/// A recovery's network passes: (task, correction, focal, views) -> (mean output, spread
/// over the views, points seen), as [`Pcm::predict_views`] answers them for one map.
pub type PassFn<'a> = dyn Fn(Task, f32, &Intrinsics, usize) -> Result<(f64, f64, usize)> + Sync + 'a;

/// Both focal lengths divided by the focal ratio a = f_input / f_true.
fn scale_k(k: &Intrinsics, a: f64) -> Intrinsics {
    Intrinsics { fx: k.fx / a, fy: k.fy / a, ..*k }
}

/// What recovers the focal (`pcmf infer --focal-method`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FocalMethod {
    /// The networks (focal and shift passes, see [`Order`]).
    Net,
    /// The plane solver ([`crate::apps::planes`]): focal and shift from the geometry alone; where
    /// it finds no agreeing orthogonal planes the initial focal stays.
    Planes,
    /// The solver's focal where it finds agreeing planes (with its shift, or the shift
    /// network's where the planes do not fix it), the networks elsewhere.
    Both,
    /// The default: each unknown from whoever can answer it. The focal from the solver where
    /// its confidence reaches `--trust-focal`, else the networks' passes; the shift from the
    /// planes wherever they constrain it, as much of it as their bend justifies (a map that
    /// is as flat as given keeps its depth), else the shift network's, shrunk toward 0 as its
    /// views disagree.
    Auto,
}

/// The order of the network passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// Focal, shift, focal: the reference's single round.
    Reference,
    /// Focal and shift passes until a focal pass changes the focal by less than the
    /// tolerance (or the pass limit): one focal pass corrects at most the training range of
    /// a*, so a far initial guess needs several.
    Converge,
}

/// A lower-case choice by its serde name, or a one-line error listing the choices.
fn parse_choice<T: serde::de::DeserializeOwned>(s: &str, what: &str, choices: &str) -> Result<T> {
    serde_json::from_value(serde_json::Value::String(s.into())).map_err(|_| AppError::Run(format!("{what} '{s}': want {choices}")))
}

impl std::str::FromStr for FocalMethod {
    type Err = AppError;
    fn from_str(s: &str) -> Result<Self> {
        parse_choice(s, "focal method", "auto, net, planes or both")
    }
}

impl std::str::FromStr for Order {
    type Err = AppError;
    fn from_str(s: &str) -> Result<Self> {
        parse_choice(s, "order", "reference or converge")
    }
}

/// How [`Pcm::recover`] works.
#[derive(Clone, Debug)]
pub struct RecoverOptions {
    pub focal_method: FocalMethod,
    pub order: Order,
    /// Converged when a focal pass's |a - 1| is below this.
    pub tolerance: f64,
    /// Focal passes at most (`Order::Converge`).
    pub max_passes: usize,
    pub planes: crate::apps::planes::PlaneOptions,
    /// `Auto`: the solver's focal is used from this confidence up.
    pub trust_focal: f64,
    /// `Auto`: views the shift network's spread is measured over (at least).
    pub shift_views: usize,
    /// `Auto`: views each focal pass averages over (at least).
    pub focal_views: usize,
    /// `Auto`: the networks are asked only about maps with depth on at least this share of
    /// the pixels (the training frames have it nearly everywhere; the rest is left to the
    /// solver, or left as given).
    pub min_network_valid: f64,
    /// `Auto`: where the map shows planes, the shift network's shift is taken only if it
    /// makes them this much flatter than the map as given (flatness unshifted over flatness
    /// at the shift); else the map keeps its depth.
    pub min_gain: f64,
}

impl Default for RecoverOptions {
    /// The auto recovery; its network passes converge to 1 % or 10 focal passes (enough to
    /// go from 20 to 70 degrees with a* clamped to 1.25 per pass).
    fn default() -> Self {
        Self {
            focal_method: FocalMethod::Auto,
            order: Order::Converge,
            tolerance: 0.01,
            max_passes: 10,
            planes: Default::default(),
            trust_focal: DEFAULT_TRUST_FOCAL,
            shift_views: 4,
            focal_views: 4,
            min_network_valid: 0.3,
            min_gain: 1.0,
        }
    }
}

impl RecoverOptions {
    /// The networks alone, focal, shift, focal: the reference's.
    pub fn reference() -> Self {
        Self { focal_method: FocalMethod::Net, order: Order::Reference, ..Self::default() }
    }

    pub fn with_method(method: FocalMethod) -> Self {
        Self { focal_method: method, ..Self::default() }
    }
}

/// The corrected cloud: depth (N(p) - T) * scale = p - (T scale + offset) (for a disparity
/// map the depth 1 / (q - T scale) it implies, up to [`crate::sample::FARTHEST_IMPLIED`]
/// times its median), unprojected with the recovered focal; pixels without positive
/// corrected depth are left out.
pub fn corrected_points(p: &NetworkMap, r: &Recovery, k0: &Intrinsics) -> Vec<([f32; 3], usize)> {
    let k = Intrinsics { fx: r.focal_px * k0.fx / k0.fy, fy: r.focal_px, ..*k0 };
    let far = match p.kind {
        MapKind::Depth => f64::INFINITY,
        MapKind::Disparity => crate::sample::FARTHEST_IMPLIED as f64 / ((p.median as f64 - r.shift) * p.norm.scale),
    };
    let mut out = Vec::new();
    for v in 0..p.height {
        for u in 0..p.width {
            let i = v * p.width + u;
            let z = p.corrected_depth(i, r.shift);
            if z.is_finite() && z > 0.0 && z <= far {
                let q = k.unproject(u as f64, v as f64, z);
                out.push(([q[0] as f32, q[1] as f32, q[2] as f32], i));
            }
        }
    }
    out
}

/// Writes a binary little-endian PLY (x, y, z float; red, green, blue uchar when colours
/// are given), through a temporary name.
pub fn write_ply(path: &Path, points: &[([f32; 3], usize)], rgb: Option<&[[u8; 3]]>) -> Result<()> {
    crate::util::atomic::write_via(path, |tmp| -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(tmp)?);
        write!(w, "ply\nformat binary_little_endian 1.0\ncomment pcm-factory: PCM-corrected point cloud\nelement vertex {}\n", points.len())?;
        write!(w, "property float x\nproperty float y\nproperty float z\n")?;
        if rgb.is_some() {
            write!(w, "property uchar red\nproperty uchar green\nproperty uchar blue\n")?;
        }
        writeln!(w, "end_header")?;
        for (p, i) in points {
            // Camera frame (x right, y down, z forward) to the viewers' y-up: flip y and z.
            for c in [p[0], -p[1], -p[2]] {
                w.write_all(&c.to_le_bytes())?;
            }
            if let Some(rgb) = rgb {
                w.write_all(&rgb[*i])?;
            }
        }
        w.flush()
    })?;
    Ok(())
}

/// How `pcmf infer` reads its inputs and where it writes.
pub struct InferOptions {
    pub kind: MapKind,
    /// Multiplies the stored values (e.g. 0.001 for millimetre PNGs; any scale works).
    pub scale: f64,
    /// Initial vertical FOV in degrees (the reference's 60 by default) or focal in pixels.
    pub fov_deg: f64,
    pub focal_px: Option<f64>,
    /// Colour image (one input) or a folder of colour images named like the inputs.
    pub rgb: Option<std::path::PathBuf>,
    /// One input: the PLY path (the JSON goes beside it). Several: a folder.
    pub out: Option<std::path::PathBuf>,
    pub recover: RecoverOptions,
    pub progress: bool,
}

/// Expands the inputs: files as given, folders to their .png/.exr/.npy files (sorted), and
/// .txt files to the paths they list (one per line, relative to the list).
pub fn expand_inputs(inputs: &[std::path::PathBuf]) -> Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut v: Vec<_> = std::fs::read_dir(p)
                .map_err(|e| AppError::Run(format!("cannot list ({e}): {}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().and_then(|e| e.to_str()).is_some_and(|e| ["png", "exr", "npy"].contains(&e.to_ascii_lowercase().as_str())))
                .filter(|f| !f.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.contains("-image.")))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.extension().is_some_and(|e| e == "txt") {
            let text = std::fs::read_to_string(p).map_err(|e| AppError::Run(format!("cannot read list ({e}): {}", p.display())))?;
            let base = p.parent().unwrap_or(Path::new("."));
            out.extend(text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(|l| base.join(l)));
        } else {
            out.push(p.clone());
        }
    }
    if out.is_empty() {
        return Err(AppError::Run("no input maps found".to_string()));
    }
    Ok(out)
}

/// One input's result: where its JSON and PLY went.
pub struct InferOutput {
    pub input: std::path::PathBuf,
    pub json: std::path::PathBuf,
    pub ply: std::path::PathBuf,
    pub recovery: Recovery,
}

impl std::fmt::Display for InferOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.recovery;
        write!(
            f,
            "{}: shift {:.4} (normalised; {:.4} in input units), focal {:.1} px, FOV {:.1} deg vertical / {:.1} horizontal -> {}",
            self.input.display(),
            r.shift,
            r.shift_input_units,
            r.focal_px,
            r.fov_vertical_deg,
            r.fov_horizontal_deg,
            self.ply.display()
        )
    }
}

fn colour_for(input: &Path, rgb: Option<&Path>, single: bool) -> Option<std::path::PathBuf> {
    let rgb = rgb?;
    if single && rgb.is_file() {
        return Some(rgb.to_path_buf());
    }
    let stem = input.file_stem()?.to_str()?;
    let stem = stem.strip_suffix("-depth").unwrap_or(stem);
    ["png", "jpg", "jpeg"].iter().flat_map(|e| [rgb.join(format!("{stem}.{e}")), rgb.join(format!("{stem}-image.{e}"))]).find(|p| p.is_file())
}

/// Runs the PCM on every input (in parallel; the networks one pass at a time) and writes
/// `<stem>.json` and `<stem>.ply` for each. A bad input fails alone, with its reason.
pub fn infer_paths(pcm: &Pcm, inputs: &[std::path::PathBuf], opts: &InferOptions) -> Vec<Result<InferOutput>> {
    use rayon::prelude::*;
    let single = inputs.len() == 1;
    let pb = crate::util::progress::bar(inputs.len() as u64, opts.progress && !single);
    pb.set_style(indicatif::ProgressStyle::with_template("infer [{bar:30}] {pos}/{len} maps ({per_sec}, eta {eta})").unwrap().progress_chars("=> "));
    let results = inputs
        .par_iter()
        .map(|input| {
            let r = (|| -> Result<InferOutput> {
                pcm.accepts(opts.kind)?;
                let depth = read_map(input, opts.scale)?;
                let p = pcm.prepare(&depth, input)?;
                let f0 = opts.focal_px.unwrap_or_else(|| crate::geometry::camera::focal_from_fov(opts.fov_deg, depth.height));
                let k0 = Intrinsics::centred(f0, f0, depth.width, depth.height);
                let recovery = pcm.recover(&p, &k0, &opts.recover).map_err(|e| AppError::Run(format!("{e}: {}", input.display())))?;
                let ply = match &opts.out {
                    Some(o) if single && o.extension().is_some_and(|e| e == "ply") => o.clone(),
                    Some(dir) => dir.join(format!("{}.ply", input.file_stem().and_then(|s| s.to_str()).unwrap_or("cloud"))),
                    None => input.with_extension("pcm.ply"),
                };
                if let Some(d) = ply.parent() {
                    std::fs::create_dir_all(d).map_err(|e| AppError::Run(format!("cannot create ({e}): {}", d.display())))?;
                }
                let colours = match colour_for(input, opts.rgb.as_deref(), single) {
                    Some(c) => {
                        let img = decode::rgb8(&c)?;
                        if (img.width, img.height) != (depth.width, depth.height) {
                            return Err(AppError::Run(format!(
                                "colour image is {}x{}, the depth map {}x{}: {}",
                                img.width,
                                img.height,
                                depth.width,
                                depth.height,
                                c.display()
                            )));
                        }
                        Some(img.data)
                    }
                    None => None,
                };
                let points = corrected_points(&p, &recovery, &k0);
                write_ply(&ply, &points, colours.as_deref())?;
                let json = ply.with_extension("json");
                let doc = serde_json::json!({"input": input.display().to_string(), "ply": ply.display().to_string(), "kind": opts.kind, "recovery": recovery});
                crate::util::atomic::write_bytes(&json, (serde_json::to_string_pretty(&doc)? + "\n").as_bytes())?;
                Ok(InferOutput { input: input.clone(), json, ply, recovery })
            })();
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    results
}
