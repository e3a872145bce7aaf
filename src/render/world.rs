//! The ray-cast world: parry3d shapes with poses in one BVH over their world AABBs, each
//! cast in its own frame by a closed-form test (`primitive`).

use parry3d::bounding_volume::Aabb;
use parry3d::math::{Pose, Vector};
use parry3d::query::Ray;
use parry3d::shape::SharedShape;

use super::packet::{Packet, PacketTree, LANES};
use super::primitive::{Primitive, Undecided};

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
    /// The closed-form test of each object (by object index).
    prims: Vec<Primitive>,
    /// World AABBs of the objects, for point queries.
    aabbs: Vec<Aabb>,
    /// A compressed wide BVH (obvhs CWBVH) over the objects' world AABBs; none when empty.
    bvh: Option<obvhs::cwbvh::CwBvh>,
    /// The same boxes in a binary BVH for packets of camera rays, with the object of each
    /// leaf entry; none when empty.
    tree: Option<(PacketTree, Vec<u32>)>,
}

impl World {
    pub fn new(objects: Vec<Object>) -> Self {
        let aabbs: Vec<Aabb> = objects.iter().map(|o| o.shape.compute_aabb(&o.world_from_object)).collect();
        let boxes: Vec<obvhs::aabb::Aabb> = aabbs.iter().map(|a| obvhs::aabb::Aabb { min: a.mins.into(), max: a.maxs.into() }).collect();
        let bvh =
            (!boxes.is_empty()).then(|| obvhs::cwbvh::builder::build_cwbvh(&boxes, obvhs::BvhBuildParams::slow_build(), &mut std::time::Duration::default()));
        let tree = (!boxes.is_empty()).then(|| {
            let params = obvhs::BvhBuildParams { max_prims_per_leaf: 1, ..obvhs::BvhBuildParams::slow_build() };
            let b = obvhs::bvh2::builder::build_bvh2(&boxes, params, &mut std::time::Duration::default());
            (PacketTree::new(&b), b.primitive_indices)
        });
        let prims = objects.iter().map(|o| Primitive::of(&o.shape)).collect();
        Self { objects, prims, aabbs, bvh, tree }
    }

    /// One object's nearest hit: (ray parameter, unoriented world normal).
    #[inline]
    fn cast_object(&self, i: u32, ray: &Ray, max_t: f32, want_normal: bool) -> Option<(f32, Vector)> {
        let o = &self.objects[i as usize];
        let pose = &o.world_from_object;
        match self.prims[i as usize].cast_local(pose.inverse_transform_point(ray.origin), pose.inverse_transform_vector(ray.dir), max_t) {
            Ok(hit) => hit.map(|(t, n)| (t, if want_normal { pose.transform_vector(n) } else { Vector::ZERO })),
            Err(Undecided) if want_normal => o.shape.cast_ray_and_get_normal(pose, ray, max_t, false).map(|h| (h.time_of_impact, h.normal)),
            Err(Undecided) => o.shape.cast_ray(pose, ray, max_t, false).map(|t| (t, Vector::ZERO)),
        }
    }

    /// Nearest hit through the object BVH: (object, t, unoriented normal).
    #[inline]
    fn nearest(&self, ray: &Ray, max_t: f32, want_normal: bool) -> Option<(u32, f32, Vector)> {
        let bvh = self.bvh.as_ref()?;
        let mut best: Option<(u32, f32, Vector)> = None;
        let r = obvhs::ray::Ray::new(ray.origin.into(), ray.dir.into(), 0.0, max_t);
        let mut hit = obvhs::ray::RayHit::none();
        // The traversal shortens the ray to every accepted hit, so the last one is the nearest.
        bvh.ray_traverse(r, &mut hit, |r, k| {
            let i = bvh.primitive_indices[k];
            match self.cast_object(i, ray, r.tmax, want_normal) {
                Some((t, n)) if closer(t, i, r.tmax, best.map_or(u32::MAX, |b| b.0)) => {
                    best = Some((i, t, n));
                    t
                }
                _ => f32::INFINITY,
            }
        });
        best
    }

    /// Nearest surface hit along the ray within `max_t`. Casts are not solid: open meshes
    /// (a Cornell box has no front) have no inside, and cameras keep clear of every shape.
    pub fn cast(&self, ray: &Ray, max_t: f32) -> Option<Hit> {
        let (object, t, mut normal) = self.nearest(ray, max_t, true)?;
        if normal.dot(ray.dir) > 0.0 {
            normal = -normal;
        }
        Some(Hit { t, normal: normal.normalize_or_zero(), object })
    }

    /// [`World::cast`] for every lane of a packet of rays from one eye (a camera's tile):
    /// the same hits to the bit. In: each lane's `max_t` in `p.t`; out: `p.t` and `p.hit`
    /// (the object) where something is hit, and `normal`, facing the ray, unit (zero where
    /// nothing is hit).
    pub fn cast_packet(&self, p: &mut Packet, normal: &mut [Vector; LANES]) {
        *normal = [Vector::ZERO; LANES];
        let Some((tree, order)) = &self.tree else { return };
        let o = p.origin;
        tree.traverse(p, |first, count, p| {
            for k in first..first + count {
                let i = order[k as usize];
                let a = &self.aabbs[i as usize];
                for (l, nl) in normal.iter_mut().enumerate() {
                    let d = Vector::new(p.dir[0][l], p.dir[1][l], p.dir[2][l]);
                    // Only the lanes that meet the object's box before their nearest hit.
                    if !(p.t[l] > 0.0) || !meets_box(a, o, d, p.t[l]) {
                        continue;
                    }
                    if let Some((t, n)) = self.cast_object(i, &Ray::new(o, d), p.t[l], true) {
                        if closer(t, i, p.t[l], p.hit[l]) {
                            (p.t[l], p.hit[l], *nl) = (t, i, n);
                        }
                    }
                }
            }
        });
        for (l, n) in normal.iter_mut().enumerate() {
            if p.hit[l] != u32::MAX {
                let d = Vector::new(p.dir[0][l], p.dir[1][l], p.dir[2][l]);
                *n = if n.dot(d) > 0.0 { -*n } else { *n }.normalize_or_zero();
            }
        }
    }

    /// Nearest hit distance only (no normal): the fast path for depth-only renders.
    pub fn cast_depth(&self, ray: &Ray, max_t: f32) -> Option<(u32, f32)> {
        self.nearest(ray, max_t, false).map(|(i, t, _)| (i, t))
    }

    /// Whether a point lies inside (or within `margin` of) any object.
    pub fn is_near_or_inside(&self, p: Vector, margin: f32) -> bool {
        // Objects whose box is further than the margin can be neither: skip their exact query.
        self.objects.iter().zip(&self.aabbs).any(|(o, a)| {
            p.distance(p.clamp(a.mins, a.maxs)) < margin && {
                let proj = o.shape.project_point(&o.world_from_object, p, true);
                proj.is_inside || proj.point.distance(p) < margin
            }
        })
    }

    /// Distance from a point to the nearest surface (tests, checks).
    pub fn distance_to_surface(&self, p: Vector) -> f32 {
        self.objects.iter().map(|o| o.shape.project_point(&o.world_from_object, p, false).point.distance(p)).fold(f32::INFINITY, f32::min)
    }
}

/// Whether a hit of object `i` at `t` replaces the best so far (`best_t`, `best`, `u32::MAX`
/// when none): nearer, or as near from an object of lower index, so that the result does not
/// depend on the order in which a traversal meets the objects.
#[inline]
fn closer(t: f32, i: u32, best_t: f32, best: u32) -> bool {
    t < best_t || (t == best_t && best != u32::MAX && i < best)
}

/// Whether the ray meets the box before `max_t` (a conservative slab test: true whenever the
/// object inside could be hit).
#[inline]
fn meets_box(a: &Aabb, o: Vector, d: Vector, max_t: f32) -> bool {
    let inv = d.recip();
    let (t0, t1) = ((a.mins - o) * inv, (a.maxs - o) * inv);
    let (near, far) = (t0.min(t1), t0.max(t1));
    let (enter, exit) = (near.max_element().max(0.0), far.min_element().min(max_t));
    // A little slack, since the shape's own test rounds differently at grazing hits; NaN (a
    // zero direction component on a slab's plane) falls through as a meet.
    !(enter > exit + 1e-5 * exit.abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::math::Rot3;
    use rand::{RngExt, SeedableRng};

    /// A few hundred shapes of every kind in random poses.
    fn random_world(rng: &mut rand_chacha::ChaCha8Rng) -> World {
        let mut objects = Vec::new();
        for i in 0..300 {
            let s = |rng: &mut rand_chacha::ChaCha8Rng| rng.random_range(0.05f32..0.4);
            let shape = match i % 5 {
                0 => SharedShape::cuboid(s(rng), s(rng), s(rng)),
                1 => SharedShape::ball(s(rng)),
                2 => SharedShape::cylinder(s(rng), s(rng)),
                3 => SharedShape::cone(s(rng), s(rng)),
                _ => SharedShape::round_cuboid(s(rng), s(rng), s(rng), 0.03),
            };
            let at = Vector::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
            let axis = Vector::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 1.0).normalize();
            let rot = Rot3::from_axis_angle(axis, rng.random_range(0.0..6.0));
            objects.push(Object { shape, world_from_object: Pose::from_parts(at, rot), material: 0 });
        }
        World::new(objects)
    }

    /// The object BVH finds what a loop over every object finds: the same object at the
    /// same parameter.
    #[test]
    fn the_object_bvh_finds_the_nearest_object() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let world = random_world(&mut rng);
        let mut hits = 0;
        for _ in 0..3000 {
            let origin = Vector::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0), -6.0);
            let dir = Vector::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6), 1.0);
            let ray = Ray::new(origin, dir);
            let brute =
                (0..world.objects.len() as u32).filter_map(|i| world.cast_object(i, &ray, 20.0, false).map(|(t, _)| (i, t))).min_by(|a, b| a.1.total_cmp(&b.1));
            assert_eq!(world.cast_depth(&ray, 20.0), brute, "ray from {origin} along {dir}");
            hits += brute.is_some() as usize;
        }
        assert!(hits > 500, "{hits} hits");
        assert!(World::new(Vec::new()).cast(&Ray::new(Vector::ZERO, Vector::Z), 10.0).is_none());
    }

    /// Packets of rays from one eye find what single rays find: the same object, parameter
    /// and normal to the bit, for tile-like and wide spreads of directions, shortened rays
    /// and inactive lanes.
    #[test]
    fn packets_find_the_single_ray_hits() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let world = random_world(&mut rng);
        let (mut hits, mut misses) = (0, 0);
        let mut normals = [Vector::ZERO; LANES];
        for case in 0..300 {
            let eye = Vector::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0), rng.random_range(-7.0..-4.0));
            let aim = Vector::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6), 1.0);
            let spread = if case % 4 == 0 { 0.4 } else { 0.01 };
            let mut p = Packet::new(eye);
            let mut want = Vec::new();
            for l in 0..LANES {
                if case % 5 == 1 && l % 9 == 4 {
                    continue;
                }
                let d = aim + Vector::new(rng.random_range(-spread..spread), rng.random_range(-spread..spread), 0.0);
                let max_t = if case % 3 == 2 { rng.random_range(2.0..12.0) } else { 20.0 };
                p.set(l, d, max_t);
                want.push((l, world.cast(&Ray::new(eye, d), max_t), max_t));
            }
            world.cast_packet(&mut p, &mut normals);
            for (l, w, max_t) in want {
                let got = (p.hit[l] != u32::MAX).then(|| Hit { t: p.t[l], normal: normals[l], object: p.hit[l] });
                match w {
                    Some(w) => {
                        hits += 1;
                        let g = got.unwrap_or_else(|| panic!("case {case} lane {l}: missed {w:?}"));
                        assert_eq!(
                            (g.object, g.t.to_bits(), g.normal.to_array().map(f32::to_bits)),
                            (w.object, w.t.to_bits(), w.normal.to_array().map(f32::to_bits)),
                            "case {case} lane {l}"
                        );
                    }
                    None => {
                        misses += 1;
                        assert!(got.is_none() && p.t[l] == max_t, "case {case} lane {l}: {got:?}");
                    }
                }
            }
        }
        assert!(hits > 3000 && misses > 3000, "{hits} hits, {misses} misses");
    }
}
