//! Camera sampling: an eye in the scene's free space, yaw/pitch/roll and FOV from ranges,
//! and rejection of degenerate views (mostly sky, mostly one surface, too close), judged on
//! a small probe render, so the PCM's known failure cases are a setting, not an accident.

use parry3d::math::{Mat3, Vector};
use parry3d::query::Ray;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::builder::SceneInstance;
use crate::geometry::camera::Intrinsics;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraParams {
    /// Eye height above the floor, metres.
    pub height_m: [f32; 2],
    pub yaw_deg: [f32; 2],
    /// Positive looks up. (With look targets, yaw and pitch are offsets from the target.)
    pub pitch_deg: [f32; 2],
    pub roll_deg: [f32; 2],
    /// Horizontal FOV (the Ken Burns `fltFov` convention), degrees; square pixels. Drawn
    /// from this range by `fov_distribution`, unless `fov_list_deg` is given.
    pub fov_deg: [f32; 2],
    /// `uniform` (the default: the scene files span phone, dataset and wide-angle cameras
    /// evenly, and narrower views are better made by cropping, `crop` in a build config)
    /// or `log-uniform` (as many views between 20 and 40 degrees as between 40 and 80).
    pub fov_distribution: FovDistribution,
    /// Horizontal FOVs to draw from with equal chance instead of the range (e.g. the
    /// cameras of a real dataset); empty: the range.
    pub fov_list_deg: Vec<f32>,
    pub width: usize,
    pub height: usize,
    /// Reject views with more sky (misses) than this fraction.
    pub max_sky_fraction: f32,
    /// Reject views where one object covers more than this fraction (mostly a wall).
    pub max_single_surface_fraction: f32,
    /// Reject views with any surface nearer than this (metres).
    pub min_depth_m: f32,
    /// Keep the eye at least this far from every surface.
    pub clearance_m: f32,
    /// Reject views whose near/far depth ratio (2nd over 98th percentile of the probe's
    /// depths) is below this: one near surface in front of a far background. 0 = off.
    pub min_near_far_ratio: f32,
    /// Reject views whose median depth lies outside this range (metres): how far people
    /// stand from what they photograph.
    pub median_depth_m: [f32; 2],
    /// Where a scene has look targets (meshes, or furniture with `room.look_at_furniture`):
    /// the chance that a view aims at one; the rest look along `yaw_deg` and `pitch_deg`.
    pub aim_chance: f32,
    /// Yaw and pitch offsets (degrees) from the direction to the target for aimed views;
    /// absent: `yaw_deg` and `pitch_deg` are the offsets.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub aim_yaw_deg: Option<[f32; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub aim_pitch_deg: Option<[f32; 2]>,
    pub max_tries: usize,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            height_m: [1.0, 1.8],
            yaw_deg: [0.0, 360.0],
            pitch_deg: [-20.0, 15.0],
            roll_deg: [-5.0, 5.0],
            fov_deg: [35.0, 100.0],
            fov_distribution: FovDistribution::Uniform,
            fov_list_deg: Vec::new(),
            width: 512,
            height: 512,
            max_sky_fraction: 0.6,
            max_single_surface_fraction: 0.7,
            min_depth_m: 0.2,
            clearance_m: 0.25,
            min_near_far_ratio: 0.0,
            median_depth_m: [0.0, 1.0e9],
            aim_chance: 1.0,
            aim_yaw_deg: None,
            aim_pitch_deg: None,
            max_tries: 200,
        }
    }
}

impl CameraParams {
    pub(crate) fn validate(&self) -> Result<(), String> {
        if !(self.fov_deg[0] > 0.0 && self.fov_deg[1] < 180.0 && self.fov_deg[0] <= self.fov_deg[1]) {
            return Err(format!("camera.fov_deg {:?} must lie in (0, 180)", self.fov_deg));
        }
        if let Some(f) = self.fov_list_deg.iter().find(|f| !(**f > 0.0 && **f < 180.0)) {
            return Err(format!("camera.fov_list_deg holds {f}, outside (0, 180)"));
        }
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(format!("camera size {}x{} out of range", self.width, self.height));
        }
        if !(0.0..=1.0).contains(&self.aim_chance) {
            return Err(format!("camera.aim_chance {} must lie in [0, 1]", self.aim_chance));
        }
        if self.max_tries == 0 {
            return Err("camera.max_tries must be positive".into());
        }
        Ok(())
    }
}

/// How the camera's FOV is drawn from its range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FovDistribution {
    #[default]
    Uniform,
    LogUniform,
}

impl CameraParams {
    /// One horizontal FOV (degrees).
    pub fn draw_fov(&self, rng: &mut ChaCha8Rng) -> f32 {
        if !self.fov_list_deg.is_empty() {
            return self.fov_list_deg[rng.random_range(0..self.fov_list_deg.len())];
        }
        match self.fov_distribution {
            FovDistribution::Uniform => r(rng, self.fov_deg),
            FovDistribution::LogUniform => r(rng, [self.fov_deg[0].ln(), self.fov_deg[1].ln()]).exp(),
        }
    }
}

/// A sampled camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub eye: Vector,
    /// Columns: camera x (right), y (down), z (forward) in world coordinates.
    pub world_from_camera: Mat3,
    pub intrinsics: Intrinsics,
    pub width: usize,
    pub height: usize,
    pub fov_deg: f32,
}

impl Camera {
    /// Looking along `yaw` (about world up, 0 = +z), `pitch` up, `roll` about the view axis.
    pub fn new(eye: Vector, yaw_deg: f32, pitch_deg: f32, roll_deg: f32, fov_deg: f32, width: usize, height: usize) -> Self {
        // Base: camera z = world +z, camera y (down) = world -y, camera x = y x z = world -x.
        let base = Mat3::from_cols(Vector::new(-1.0, 0.0, 0.0), Vector::new(0.0, -1.0, 0.0), Vector::new(0.0, 0.0, 1.0));
        let r = Mat3::from_rotation_y(yaw_deg.to_radians()) * Mat3::from_rotation_x(-pitch_deg.to_radians()) * Mat3::from_rotation_z(roll_deg.to_radians());
        let intrinsics = Intrinsics::from_fov(fov_deg as f64, width, width, height);
        Self { eye, world_from_camera: r * base, intrinsics, width, height, fov_deg }
    }

    /// The ray through pixel (u, v); its direction has camera-z component 1, so the ray
    /// parameter of a hit is its planar depth.
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> Ray {
        let k = &self.intrinsics;
        let d = Vector::new(((u as f64 - k.cx) / k.fx) as f32, ((v as f64 - k.cy) / k.fy) as f32, 1.0);
        Ray::new(self.eye, self.world_from_camera * d)
    }

    /// The same view at another resolution (same FOV).
    pub fn resized(&self, width: usize, height: usize) -> Self {
        Self { intrinsics: Intrinsics::from_fov(self.fov_deg as f64, width, width, height), width, height, ..self.clone() }
    }
}

fn r(rng: &mut ChaCha8Rng, range: [f32; 2]) -> f32 {
    if range[0] >= range[1] {
        range[0]
    } else {
        rng.random_range(range[0]..range[1])
    }
}

/// Why a view was rejected (counted for the error message).
#[derive(Default, Debug)]
struct Rejections {
    clearance: usize,
    sky: usize,
    single: usize,
    near: usize,
    depth_spread: usize,
}

/// Draws cameras until one passes the checks.
pub(crate) fn sample_camera(inst: &SceneInstance, p: &CameraParams, far_m: f32, rng: &mut ChaCha8Rng) -> Result<Camera, String> {
    let (lo, hi) = inst.camera_region;
    let mut why = Rejections::default();
    for _ in 0..p.max_tries {
        let eye = Vector::new(r(rng, [lo.x, hi.x]), inst.floor_y + r(rng, p.height_m), r(rng, [lo.z, hi.z]));
        let (mut yaw, mut pitch) = (r(rng, p.yaw_deg), r(rng, p.pitch_deg));
        let aim = !inst.look_targets.is_empty() && (p.aim_chance >= 1.0 || rng.random_bool(p.aim_chance.max(0.0) as f64));
        if aim {
            let d = inst.look_targets[rng.random_range(0..inst.look_targets.len())] - eye;
            if let Some(y) = p.aim_yaw_deg {
                yaw = r(rng, y);
            }
            if let Some(q) = p.aim_pitch_deg {
                pitch = r(rng, q);
            }
            yaw += d.x.atan2(d.z).to_degrees();
            pitch += d.y.atan2((d.x * d.x + d.z * d.z).sqrt()).to_degrees();
        }
        let roll = r(rng, p.roll_deg);
        let cam = Camera::new(eye, yaw, pitch, roll, p.draw_fov(rng), p.width, p.height);
        if inst.world.is_near_or_inside(eye, p.clearance_m) {
            why.clearance += 1;
            continue;
        }
        let probe = cam.resized(24, (24 * p.height / p.width).max(8));
        let (mut sky, mut near) = (0usize, false);
        let mut counts = std::collections::HashMap::new();
        let mut depths = Vec::with_capacity(probe.width * probe.height);
        for v in 0..probe.height {
            for u in 0..probe.width {
                match inst.world.cast_depth(&probe.ray(u as f32, v as f32), far_m) {
                    Some((id, t)) => {
                        *counts.entry(id).or_insert(0usize) += 1;
                        near |= t < p.min_depth_m;
                        depths.push(t);
                    }
                    None => sky += 1,
                }
            }
        }
        let total = (probe.width * probe.height) as f32;
        let largest = counts.values().copied().max().unwrap_or(0) as f32;
        if sky as f32 / total > p.max_sky_fraction {
            why.sky += 1;
        } else if largest / total > p.max_single_surface_fraction {
            why.single += 1;
        } else if near {
            why.near += 1;
        } else if !depth_spread_ok(&mut depths, p) {
            why.depth_spread += 1;
        } else {
            return Ok(cam);
        }
    }
    Err(format!(
        "no acceptable camera in {} tries (rejected: {} too close to a surface, {} mostly sky, {} mostly one surface, {} nearer than min_depth_m, {} outside min_near_far_ratio or median_depth_m)",
        p.max_tries, why.clearance, why.sky, why.single, why.near, why.depth_spread
    ))
}

/// The probe's near/far ratio and median depth against the limits (no limits: no sort).
fn depth_spread_ok(depths: &mut [f32], p: &CameraParams) -> bool {
    if depths.is_empty() || (p.min_near_far_ratio <= 0.0 && p.median_depth_m[0] <= 0.0 && p.median_depth_m[1] >= 1.0e9) {
        return true;
    }
    depths.sort_unstable_by(f32::total_cmp);
    let at = |q: f64| depths[((depths.len() - 1) as f64 * q).round() as usize];
    let median = at(0.5);
    at(0.02) >= p.min_near_far_ratio * at(0.98) && (p.median_depth_m[0]..=p.median_depth_m[1]).contains(&median)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fovs_follow_the_chosen_distribution() {
        let mut rng = crate::util::seed::rng(0, &[b"fov"]);
        let draw = |p: &CameraParams, rng: &mut ChaCha8Rng| -> Vec<f32> { (0..4000).map(|_| p.draw_fov(rng)).collect() };
        let below = |v: &[f32], x: f32| v.iter().filter(|&&f| f < x).count() as f64 / v.len() as f64;
        let uniform = CameraParams { fov_deg: [20.0, 80.0], ..Default::default() };
        let u = draw(&uniform, &mut rng);
        assert!(u.iter().all(|f| (20.0..80.0).contains(f)));
        // Uniform: a quarter below 35; log-uniform: half below the geometric mean 40.
        assert!((below(&u, 35.0) - 0.25).abs() < 0.03, "{}", below(&u, 35.0));
        let log = CameraParams { fov_distribution: FovDistribution::LogUniform, ..uniform.clone() };
        let l = draw(&log, &mut rng);
        assert!(l.iter().all(|f| (19.999..80.001).contains(f)));
        assert!((below(&l, 40.0) - 0.5).abs() < 0.03, "{}", below(&l, 40.0));
        let list = CameraParams { fov_list_deg: vec![58.0, 63.5, 90.0], ..uniform.clone() };
        let d = draw(&list, &mut rng);
        for f in [58.0, 63.5, 90.0] {
            let share = d.iter().filter(|&&x| x == f).count() as f64 / d.len() as f64;
            assert!((share - 1.0 / 3.0).abs() < 0.03, "{f}: {share}");
        }
        assert!(CameraParams { fov_list_deg: vec![200.0], ..uniform }.validate().unwrap_err().contains("fov_list_deg"));
    }
}
