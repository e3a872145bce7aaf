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
    /// Fast BVHs of the triangle-mesh objects (by object index).
    meshes: Vec<Option<MeshBvh>>,
    bvh: Bvh,
}

impl World {
    pub fn new(objects: Vec<Object>) -> Self {
        let aabbs: Vec<Aabb> = objects.iter().map(|o| o.shape.compute_aabb(&o.world_from_object)).collect();
        // PLOC builds better trees for ray casting than binned SAH on scenes of mixed sizes.
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Ploc, &aabbs);
        let meshes = objects.iter().map(|o| o.shape.as_trimesh().map(|m| MeshBvh::new(m.vertices(), m.indices()))).collect();
        Self { objects, meshes, bvh }
    }

    /// One object's nearest hit: (ray parameter, unoriented world normal).
    #[inline]
    fn cast_object(&self, i: u32, ray: &Ray, max_t: f32, want_normal: bool) -> Option<(f32, Vector)> {
        let o = &self.objects[i as usize];
        if let Some(m) = &self.meshes[i as usize] {
            let pose = &o.world_from_object;
            let (t, tri) = m.cast(pose.inverse_transform_point(ray.origin), pose.inverse_transform_vector(ray.dir), max_t).map(|(tri, t)| (t, tri))?;
            let n = if want_normal { pose.transform_vector(m.normal(tri)) } else { Vector::ZERO };
            return Some((t, n));
        }
        if want_normal {
            o.shape.cast_ray_and_get_normal(&o.world_from_object, ray, max_t, false).map(|h| (h.time_of_impact, h.normal))
        } else {
            o.shape.cast_ray(&o.world_from_object, ray, max_t, false).map(|t| (t, Vector::ZERO))
        }
    }

    /// Nearest surface hit along the ray within `max_t`. Casts are not solid: open meshes
    /// (a Cornell box has no front) have no inside, and cameras keep clear of every shape.
    pub fn cast(&self, ray: &Ray, max_t: f32) -> Option<Hit> {
        // Leaf checks only ever succeed with a closer hit, so the last success is the winner.
        let last = std::cell::Cell::new((u32::MAX, Vector::ZERO));
        let (object, t) = self.bvh.cast_ray(ray, max_t, |i, best_t| {
            let (t, n) = self.cast_object(i, ray, best_t, true)?;
            last.set((i, n));
            Some(t)
        })?;
        let (winner, mut normal) = last.get();
        if winner != object {
            normal = self.cast_object(object, ray, t * 1.001 + 1e-4, true).map_or(-ray.dir, |h| h.1);
        }
        if normal.dot(ray.dir) > 0.0 {
            normal = -normal;
        }
        Some(Hit { t, normal: normal.normalize_or_zero(), object })
    }

    /// Nearest hit distance only (no normal): the fast path for depth-only renders.
    pub fn cast_depth(&self, ray: &Ray, max_t: f32) -> Option<(u32, f32)> {
        self.bvh.cast_ray(ray, max_t, |i, best_t| self.cast_object(i, ray, best_t, false).map(|h| h.0))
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
        self.objects.iter().map(|o| o.shape.project_point(&o.world_from_object, p, false).point.distance(p)).fold(f32::INFINITY, f32::min)
    }
}

/// A triangle mesh in a compressed wide BVH (obvhs CWBVH, SIMD node tests) for fast
/// casts; parry's TriMesh cast is about a third as fast from this crate (see `pcmf
/// bench-render`). Local frame, both faces.
pub struct MeshBvh {
    /// Triangles in BVH primitive order (no index indirection while casting).
    tris: Vec<obvhs::triangle::Triangle>,
    /// Original triangle index of each entry of `tris`, and the inverse permutation.
    original: Vec<u32>,
    position: Vec<u32>,
    bvh: obvhs::cwbvh::CwBvh,
}

impl MeshBvh {
    pub fn new(vertices: &[Vector], triangles: &[[u32; 3]]) -> Self {
        let v = |i: u32| parry3d::math::Vec3A::from(vertices[i as usize]);
        let tris: Vec<obvhs::triangle::Triangle> = triangles.iter().map(|t| obvhs::triangle::Triangle { v0: v(t[0]), v1: v(t[1]), v2: v(t[2]) }).collect();
        let bvh = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, obvhs::BvhBuildParams::slow_build(), &mut std::time::Duration::default());
        let original = bvh.primitive_indices.clone();
        let mut position = vec![0u32; tris.len()];
        for (k, &o) in original.iter().enumerate() {
            position[o as usize] = k as u32;
        }
        let tris = original.iter().map(|&i| tris[i as usize]).collect();
        Self { tris, original, position, bvh }
    }

    /// Nearest hit (original triangle index, ray parameter) within `max_t`.
    #[inline]
    pub fn cast(&self, origin: Vector, dir: Vector, max_t: f32) -> Option<(u32, f32)> {
        let ray = obvhs::ray::Ray::new(origin.into(), dir.into(), 0.0, max_t);
        let mut hit = obvhs::ray::RayHit::none();
        if self.bvh.ray_traverse(ray, &mut hit, |r, i| moller_trumbore(&self.tris[i], r)) {
            Some((self.original[hit.primitive_id as usize], hit.t))
        } else {
            None
        }
    }

    /// Unit normal of an original triangle (not oriented).
    pub fn normal(&self, original: u32) -> Vector {
        let t = &self.tris[self.position[original as usize] as usize];
        Vector::from((t.v1 - t.v0).cross(t.v2 - t.v0).normalize_or_zero())
    }
}

/// Ray-triangle intersection (Moller & Trumbore 1997), both faces: the ray parameter in
/// (tmin, tmax), or infinity. A little slack on the barycentric bounds closes the cracks
/// along shared edges (obvhs' own test lets about 0.2 % of rays through a 50K-triangle grid).
#[inline]
fn moller_trumbore(tri: &obvhs::triangle::Triangle, ray: &obvhs::ray::Ray) -> f32 {
    const EPS: f32 = 1e-5;
    let (ab, ac) = (tri.v1 - tri.v0, tri.v2 - tri.v0);
    let p = ray.direction.cross(ac);
    let det = ab.dot(p);
    if det.abs() < 1e-12 {
        return f32::INFINITY;
    }
    let inv = 1.0 / det;
    let s = ray.origin - tri.v0;
    let u = s.dot(p) * inv;
    if !(-EPS..=1.0 + EPS).contains(&u) {
        return f32::INFINITY;
    }
    let q = s.cross(ab);
    let v = ray.direction.dot(q) * inv;
    if v < -EPS || u + v > 1.0 + EPS {
        return f32::INFINITY;
    }
    let t = ac.dot(q) * inv;
    if t > ray.tmin && t < ray.tmax {
        t
    } else {
        f32::INFINITY
    }
}
