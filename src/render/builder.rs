//! What every scene generator builds with: a [`Builder`] that collects objects and
//! materials, and the random draws the generators share (a value from a range, a count, a
//! yaw, a material). The bottom of `render/`: it imports only the world and the shading.

use parry3d::math::{Pose, Rot3, Vector};
use parry3d::shape::SharedShape;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::shade::{Material, Pattern};
use super::world::{Object, World};

type R2 = [f32; 2];

/// Collects objects and materials while a generator runs.
#[derive(Default)]
pub(super) struct Builder {
    pub objects: Vec<Object>,
    pub materials: Vec<Material>,
    /// Where cameras may stand (its y ignored).
    pub region: (Vector, Vector),
    pub targets: Vec<Vector>,
}

impl Builder {
    pub(super) fn material(&mut self, m: Material) -> u16 {
        self.materials.push(m);
        (self.materials.len() - 1) as u16
    }

    /// An axis-aligned box from its corners, in the frame `world_from_local`.
    pub(super) fn cuboid_in(&mut self, world_from_local: Pose, lo: Vector, hi: Vector, material: u16) {
        let half = (hi - lo) * 0.5;
        if half.min_element() <= 0.0 {
            return;
        }
        let centre = (lo + hi) * 0.5;
        self.objects.push(Object {
            shape: SharedShape::cuboid(half.x, half.y, half.z),
            world_from_object: world_from_local * Pose::from_translation(centre),
            material,
        });
    }

    pub(super) fn cuboid(&mut self, lo: Vector, hi: Vector, material: u16) {
        self.cuboid_in(Pose::IDENTITY, lo, hi, material);
    }

    /// A Y-aligned cylinder standing on `base` (local frame).
    pub(super) fn cylinder_in(&mut self, world_from_local: Pose, base: Vector, radius: f32, height: f32, material: u16) {
        self.objects.push(Object {
            shape: SharedShape::cylinder(height / 2.0, radius),
            world_from_object: world_from_local * Pose::from_translation(base + Vector::new(0.0, height / 2.0, 0.0)),
            material,
        });
    }
}

pub(super) fn r(rng: &mut ChaCha8Rng, range: R2) -> f32 {
    if range[0] >= range[1] {
        range[0]
    } else {
        rng.random_range(range[0]..range[1])
    }
}

pub(super) fn n(rng: &mut ChaCha8Rng, range: [usize; 2]) -> usize {
    if range[0] >= range[1] {
        range[0]
    } else {
        rng.random_range(range[0]..=range[1])
    }
}

pub(super) fn yaw(rad: f32) -> Rot3 {
    Rot3::from_rotation_y(rad)
}

pub(super) fn random_material(rng: &mut ChaCha8Rng) -> Material {
    let c = [r(rng, [0.1, 0.9]), r(rng, [0.1, 0.9]), r(rng, [0.1, 0.9])];
    let pattern = match rng.random_range(0..4) {
        0 => Pattern::Solid,
        1 => Pattern::Checker { period_m: r(rng, [0.1, 0.6]) },
        2 => Pattern::Stripes { period_m: r(rng, [0.05, 0.4]) },
        _ => Pattern::Noise { scale_m: r(rng, [0.1, 1.0]) },
    };
    Material::new(c, pattern)
}

/// One generated member of a scene family.
pub struct SceneInstance {
    pub world: World,
    pub materials: Vec<Material>,
    /// Where cameras may stand (eye positions are drawn inside, then checked for clearance).
    pub camera_region: (Vector, Vector),
    /// Floor height under the camera region (camera height is measured from it).
    pub floor_y: f32,
    /// Points the camera should look at (placed meshes, or furniture pieces with
    /// `room.look_at_furniture`); with `camera.aim_chance` a view aims at a random one, its
    /// yaw and pitch offsets from the direction to it.
    pub look_targets: Vec<Vector>,
}
