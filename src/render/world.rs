//! The ray-cast world: parry3d shapes with poses in one BVH over their world AABBs.

use parry3d::bounding_volume::Aabb;
use parry3d::math::{Pose, Vector};
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::Ray;
use parry3d::shape::SharedShape;

/// One object of a scene.
#[derive(Clone)]
pub struct Object {
    pub shape: SharedShape,
    pub world_from_object: Pose,
    /// Index into the scene's materials.
    pub material: u16,
}

/// A hit: ray parameter, world-frame unit normal (facing the ray), object index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub normal: Vector,
    pub object: u32,
}

pub struct World {
    pub objects: Vec<Object>,
    bvh: Bvh,
}

impl World {
    pub fn new(objects: Vec<Object>) -> Self {
        let aabbs: Vec<Aabb> = objects.iter().map(|o| o.shape.compute_aabb(&o.world_from_object)).collect();
        // PLOC builds better trees for ray casting than binned SAH on scenes of mixed sizes.
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Ploc, &aabbs);
        Self { objects, bvh }
    }

    /// Nearest surface hit along the ray within `max_t`. Casts are not solid: open meshes
    /// (a Cornell box has no front) have no inside, and cameras keep clear of every shape.
    pub fn cast(&self, ray: &Ray, max_t: f32) -> Option<Hit> {
        // Leaf checks only ever succeed with a closer hit, so the last success is the winner.
        let last = std::cell::Cell::new((u32::MAX, Vector::ZERO));
        let (object, t) = self.bvh.cast_ray(ray, max_t, |i, best_t| {
            let o = &self.objects[i as usize];
            let hit = o.shape.cast_ray_and_get_normal(&o.world_from_object, ray, best_t, false)?;
            last.set((i, hit.normal));
            Some(hit.time_of_impact)
        })?;
        let (winner, mut normal) = last.get();
        if winner != object {
            let o = &self.objects[object as usize];
            normal = o.shape.cast_ray_and_get_normal(&o.world_from_object, ray, t * 1.001 + 1e-4, false).map_or(-ray.dir, |h| h.normal);
        }
        if normal.dot(ray.dir) > 0.0 {
            normal = -normal;
        }
        Some(Hit { t, normal: normal.normalize_or_zero(), object })
    }

    /// Nearest hit distance only (no normal): the fast path for depth-only renders.
    pub fn cast_depth(&self, ray: &Ray, max_t: f32) -> Option<(u32, f32)> {
        self.bvh.cast_ray(ray, max_t, |i, best_t| {
            let o = &self.objects[i as usize];
            o.shape.cast_ray(&o.world_from_object, ray, best_t, false)
        })
    }

    /// Whether a point lies inside (or within `margin` of) any object.
    pub fn is_near_or_inside(&self, p: Vector, margin: f32) -> bool {
        self.objects.iter().any(|o| {
            let proj = o.shape.project_point(&o.world_from_object, p, true);
            proj.is_inside || proj.point.distance(p) < margin
        })
    }

    /// Distance from a point to the nearest surface (tests, checks).
    pub fn distance_to_surface(&self, p: Vector) -> f32 {
        self.objects
            .iter()
            .map(|o| o.shape.project_point(&o.world_from_object, p, false).point.distance(p))
            .fold(f32::INFINITY, f32::min)
    }
}

