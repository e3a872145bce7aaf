//! Analytic box rooms: a generated source that needs no files. Each frame is a camera
//! inside an axis-aligned room with a few axis-aligned boxes (furniture), ray cast exactly
//! (slab tests), so depth and intrinsics are known to float precision. It gives the project
//! data it can produce itself (tests, the default build, benchmarks) and is the cheap
//! baseline the PCM literature uses for shift/focal sanity checks.

use std::path::PathBuf;

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::geometry::camera::Intrinsics;
use crate::sources::frame::{Frame, FrameError};
use crate::sources::{FrameRef, Source, SourceError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxRoomsConfig {
    /// Number of frames.
    #[serde(default = "default_count")]
    pub count: usize,
    #[serde(default = "default_name")]
    pub name: String,
    /// Seed of the room and camera draws (independent of the dataset seed, so the same
    /// rooms can be perturbed differently).
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_side")]
    pub width: usize,
    #[serde(default = "default_side")]
    pub height: usize,
    /// Vertical FOV range in degrees, drawn uniformly.
    #[serde(default = "default_fov")]
    pub fov_deg: [f64; 2],
    /// Room width/depth range and height range in metres.
    #[serde(default = "default_room")]
    pub room_m: [f64; 2],
    #[serde(default = "default_room_height")]
    pub room_height_m: [f64; 2],
    /// At most this many boxes per room.
    #[serde(default = "default_boxes")]
    pub max_boxes: usize,
}

fn default_count() -> usize {
    200
}
fn default_name() -> String {
    "boxrooms".into()
}
fn default_side() -> usize {
    256
}
fn default_fov() -> [f64; 2] {
    [40.0, 100.0]
}
fn default_room() -> [f64; 2] {
    [3.0, 9.0]
}
fn default_room_height() -> [f64; 2] {
    [2.4, 3.5]
}
fn default_boxes() -> usize {
    5
}

impl Default for BoxRoomsConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// An axis-aligned box, world frame (Y up), metres.
#[derive(Clone, Copy, Debug)]
pub struct Aabb {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Aabb {
    /// Entry and exit ray parameters, if the ray's line meets the box.
    pub fn slab(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            let inv = 1.0 / d[a];
            let (mut ta, mut tb) = ((self.min[a] - o[a]) * inv, (self.max[a] - o[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

/// One generated view: the room, its boxes, and a camera.
#[derive(Clone, Debug)]
pub struct RoomView {
    pub room: Aabb,
    pub boxes: Vec<Aabb>,
    pub eye: [f64; 3],
    /// Columns: camera right, camera up, camera forward, in world coordinates.
    pub world_from_camera: [[f64; 3]; 3],
    pub intrinsics: Intrinsics,
    pub width: usize,
    pub height: usize,
}

impl RoomView {
    pub fn generate(cfg: &BoxRoomsConfig, index: usize) -> Self {
        let mut rng = crate::util::seed::rng(cfg.seed, &[b"boxrooms", &(index as u64).to_le_bytes()]);
        let (sx, sz) = (rng.random_range(cfg.room_m[0]..=cfg.room_m[1]), rng.random_range(cfg.room_m[0]..=cfg.room_m[1]));
        let sy = rng.random_range(cfg.room_height_m[0]..=cfg.room_height_m[1]);
        let room = Aabb { min: [0.0, 0.0, 0.0], max: [sx, sy, sz] };
        let n_boxes = rng.random_range(0..=cfg.max_boxes);
        let boxes = (0..n_boxes)
            .map(|_| {
                let (w, d, h): (f64, f64, f64) = (rng.random_range(0.3..1.5), rng.random_range(0.3..1.5), rng.random_range(0.3..1.8));
                let x = rng.random_range(0.0..(sx - w).max(0.01));
                let z = rng.random_range(0.0..(sz - d).max(0.01));
                Aabb { min: [x, 0.0, z], max: [x + w, h.min(sy - 0.2), z + d] }
            })
            .collect();
        let margin = 0.3;
        let eye = [rng.random_range(margin..sx - margin), rng.random_range(1.0..(sy - 0.3).max(1.01)), rng.random_range(margin..sz - margin)];
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        let pitch = rng.random_range(-20f64..20.0).to_radians();
        let roll = rng.random_range(-5f64..5.0).to_radians();
        let fov = rng.random_range(cfg.fov_deg[0]..=cfg.fov_deg[1]);
        let intrinsics = Intrinsics::from_fov(fov, cfg.height, cfg.width, cfg.height);
        Self { room, boxes, eye, world_from_camera: rotation(yaw, pitch, roll), intrinsics, width: cfg.width, height: cfg.height }
    }

    /// Planar depth of pixel (u, v): the nearest box in front, else the room's wall.
    pub fn depth_at(&self, u: f64, v: f64) -> f64 {
        let k = &self.intrinsics;
        // Camera frame with y up; the image's v axis points down. Forward component is 1,
        // so the ray parameter is the planar depth.
        let dc = [(u - k.cx) / k.fx, -(v - k.cy) / k.fy, 1.0];
        let r = &self.world_from_camera;
        let d = [
            r[0][0] * dc[0] + r[0][1] * dc[1] + r[0][2] * dc[2],
            r[1][0] * dc[0] + r[1][1] * dc[1] + r[1][2] * dc[2],
            r[2][0] * dc[0] + r[2][1] * dc[1] + r[2][2] * dc[2],
        ];
        let mut t = self.room.slab(self.eye, d).map_or(f64::INFINITY, |(_, t1)| t1);
        for b in &self.boxes {
            if let Some((t0, t1)) = b.slab(self.eye, d) {
                if t0 > 1e-9 && t0 < t && t0 <= t1 {
                    t = t0;
                }
            }
        }
        t
    }

    pub fn render_depth(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.width * self.height);
        for v in 0..self.height {
            for u in 0..self.width {
                out.push(self.depth_at(u as f64, v as f64) as f32);
            }
        }
        out
    }
}

/// world_from_camera for yaw about world up, then pitch, then roll (camera x right, y up,
/// z forward), as a row-major 3x3 matrix.
fn rotation(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]];
    let rz = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]];
    matmul(matmul(ry, rx), rz)
}

fn matmul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

pub struct BoxRooms {
    cfg: BoxRoomsConfig,
}

impl BoxRooms {
    pub fn new(cfg: BoxRoomsConfig) -> Self {
        Self { cfg }
    }
}

impl Source for BoxRooms {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn list_counting(&self, _seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        if self.cfg.fov_deg[0] <= 0.0 || self.cfg.fov_deg[1] >= 180.0 || self.cfg.fov_deg[0] > self.cfg.fov_deg[1] {
            return Err(SourceError::Config(format!("boxrooms: bad fov_deg {:?}", self.cfg.fov_deg)));
        }
        if self.cfg.room_m[0] < 1.0 || self.cfg.room_m[0] > self.cfg.room_m[1] || self.cfg.room_height_m[0] < 1.5 {
            return Err(SourceError::Config("boxrooms: rooms must be at least 1 m wide and 1.5 m high".into()));
        }
        let digits = self.cfg.count.max(1).to_string().len().max(6);
        Ok((0..self.cfg.count).map(|i| FrameRef { id: format!("room-{i:0digits$}"), path: PathBuf::new(), offset: 0 }).collect())
    }

    fn read(&self, frame: &FrameRef, _with_rgb: bool) -> Result<Frame, FrameError> {
        // Repeats in a mix carry a "#r<k>" suffix: same room, other perturbations.
        let index: usize = frame
            .id
            .split('#')
            .next()
            .unwrap_or_default()
            .strip_prefix("room-")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| FrameError::new(&frame.path, format!("not a boxrooms frame id '{}'", frame.id)))?;
        let view = RoomView::generate(&self.cfg, index);
        let depth = view.render_depth();
        Frame::from_depth(&self.cfg.name, &frame.id, view.width, view.height, depth, view.intrinsics, 0.0, f32::INFINITY, &frame.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_looking_at_a_wall_sees_a_plane_at_the_right_distance() {
        let view = RoomView {
            room: Aabb { min: [0.0; 3], max: [4.0, 3.0, 6.0] },
            boxes: vec![],
            eye: [2.0, 1.5, 1.0],
            world_from_camera: rotation(0.0, 0.0, 0.0), // looking along +z
            intrinsics: Intrinsics::centred(100.0, 100.0, 101, 101),
            width: 101,
            height: 101,
        };
        // The far wall is at z = 6: 5 m ahead. Every pixel hitting it has planar depth 5.
        assert!((view.depth_at(50.0, 50.0) - 5.0).abs() < 1e-12);
        assert!((view.depth_at(60.0, 40.0) - 5.0).abs() < 1e-12);
        // A pixel 100 px right of centre looks 45 degrees right: side wall x = 4 at 2 m.
        assert!((view.depth_at(150.0, 50.0) - 2.0).abs() < 1e-12);
        // A box in front of the wall occludes it.
        let mut v2 = view.clone();
        v2.boxes.push(Aabb { min: [1.5, 1.0, 3.0], max: [2.5, 2.0, 3.5] });
        assert!((v2.depth_at(50.0, 50.0) - 2.0).abs() < 1e-12);
    }
}
