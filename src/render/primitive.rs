//! Ray casts against the shapes the scene generators build, in the shape's own frame:
//! boxes, balls, Y-axis cylinders and cones, rounded boxes and triangle meshes. Closed-form
//! slab and quadric tests replace parry's generic support-map (GJK) casts, which dominated
//! renders of furnished rooms; anything else, and the rare degenerate case, goes to parry.
//!
//! Every cast follows parry's non-solid convention: the first boundary point at t >= 0 (the
//! exit point when the origin is inside), with t in units of the ray's direction (camera
//! rays have z = 1, so t is depth). Normals are unoriented and not normalised.

use parry3d::math::Vector;
use parry3d::shape::SharedShape;

/// What a cast tests against, chosen once per object.
pub enum Primitive {
    Cuboid {
        half: Vector,
    },
    Ball {
        radius: f32,
    },
    /// Axis Y, from -half_height to +half_height.
    Cylinder {
        half_height: f32,
        radius: f32,
    },
    /// Axis Y, base of `radius` at -half_height, apex at +half_height.
    Cone {
        half_height: f32,
        radius: f32,
    },
    /// The box of `half` grown by a ball of `radius` (parry's RoundCuboid).
    RoundCuboid {
        half: Vector,
        radius: f32,
    },
    Mesh(MeshBvh),
    /// Cast through parry.
    Other,
}

/// The analytic test cannot decide (degenerate ray or origin inside a rounded box): ask parry.
#[derive(Debug, PartialEq)]
pub struct Undecided;

/// A convex shape's stretch of the ray: entry and exit parameters with their normals.
#[derive(Clone, Copy, Debug)]
struct Span {
    t_in: f32,
    n_in: Vector,
    t_out: f32,
    n_out: Vector,
}

impl Span {
    /// parry's non-solid cast: the entry, or the exit when the origin is inside.
    fn first(self, max_t: f32) -> Option<(f32, Vector)> {
        let (t, n) = if self.t_in >= 0.0 { (self.t_in, self.n_in) } else { (self.t_out, self.n_out) };
        (t >= 0.0 && t <= max_t).then_some((t, n))
    }

    /// The part of this span inside `other` as well (both convex).
    fn and(self, other: Span) -> Option<Span> {
        let (t_in, n_in) = if other.t_in > self.t_in { (other.t_in, other.n_in) } else { (self.t_in, self.n_in) };
        let (t_out, n_out) = if other.t_out < self.t_out { (other.t_out, other.n_out) } else { (self.t_out, self.n_out) };
        (t_in <= t_out).then_some(Span { t_in, n_in, t_out, n_out })
    }
}

const ALL: Span = Span { t_in: f32::NEG_INFINITY, n_in: Vector::ZERO, t_out: f32::INFINITY, n_out: Vector::ZERO };

fn axis(k: usize) -> Vector {
    let mut v = Vector::ZERO;
    v[k] = 1.0;
    v
}

/// The slab |p_k| <= half along axis k.
fn slab(o: Vector, d: Vector, k: usize, half: f32) -> Option<Span> {
    if d[k] == 0.0 {
        return (o[k].abs() <= half).then_some(ALL);
    }
    let inv = 1.0 / d[k];
    let (a, b) = ((-half - o[k]) * inv, (half - o[k]) * inv);
    let (a, b) = if a <= b { (a, b) } else { (b, a) };
    Some(Span { t_in: a, n_in: axis(k), t_out: b, n_out: axis(k) })
}

fn cuboid(o: Vector, d: Vector, half: Vector) -> Option<Span> {
    slab(o, d, 0, half.x)?.and(slab(o, d, 1, half.y)?)?.and(slab(o, d, 2, half.z)?)
}

fn ball(o: Vector, d: Vector, radius: f32) -> Option<Span> {
    let (a, b, c) = (d.dot(d), o.dot(d), o.dot(o) - radius * radius);
    let disc = b * b - a * c;
    if disc < 0.0 || a == 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let (t0, t1) = ((-b - s) / a, (-b + s) / a);
    Some(Span { t_in: t0, n_in: o + d * t0, t_out: t1, n_out: o + d * t1 })
}

/// The infinite cylinder x^2 + z^2 <= r^2.
fn tube(o: Vector, d: Vector, radius: f32) -> Option<Span> {
    let a = d.x * d.x + d.z * d.z;
    let b = o.x * d.x + o.z * d.z;
    let c = o.x * o.x + o.z * o.z - radius * radius;
    if a <= 1e-12 * d.dot(d) {
        return (c <= 0.0).then_some(ALL);
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let (t0, t1) = ((-b - s) / a, (-b + s) / a);
    let side = |t: f32| {
        let p = o + d * t;
        Vector::new(p.x, 0.0, p.z)
    };
    Some(Span { t_in: t0, n_in: side(t0), t_out: t1, n_out: side(t1) })
}

fn cylinder(o: Vector, d: Vector, half_height: f32, radius: f32) -> Option<Span> {
    tube(o, d, radius)?.and(slab(o, d, 1, half_height)?)
}

/// The cone's single nappe below the apex, x^2 + z^2 <= k^2 (h - y)^2 with y <= h, cut by the
/// slab |y| <= h.
fn cone(o: Vector, d: Vector, half_height: f32, radius: f32) -> Result<Option<Span>, Undecided> {
    let k2 = (radius / (2.0 * half_height)).powi(2);
    // In Y = h - y, height below the apex.
    let (oy, dy) = (half_height - o.y, -d.y);
    let a = d.x * d.x + d.z * d.z - k2 * dy * dy;
    let b = o.x * d.x + o.z * d.z - k2 * oy * dy;
    let c = o.x * o.x + o.z * o.z - k2 * oy * oy;
    if a.abs() <= 1e-9 * d.dot(d) {
        // Parallel to a generator line: one root, rare enough to leave to parry.
        return Err(Undecided);
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        // a > 0: the line misses the double cone; a < 0: it would lie inside both nappes.
        return if a > 0.0 { Ok(None) } else { Err(Undecided) };
    }
    let s = disc.sqrt();
    let (t0, t1) = {
        let (u, v) = ((-b - s) / a, (-b + s) / a);
        if u <= v {
            (u, v)
        } else {
            (v, u)
        }
    };
    let side = |t: f32| {
        let p = o + d * t;
        Vector::new(p.x, k2 * (half_height - p.y), p.z)
    };
    let nappe = if a > 0.0 {
        // Inside between the roots, on one nappe or the other.
        if oy + dy * 0.5 * (t0 + t1) < 0.0 {
            return Ok(None);
        }
        Span { t_in: t0, n_in: side(t0), t_out: t1, n_out: side(t1) }
    } else if dy > 0.0 {
        // Inside outside the roots: the unbounded part that goes down the lower nappe.
        Span { t_in: t1, n_in: side(t1), t_out: f32::INFINITY, n_out: Vector::ZERO }
    } else {
        Span { t_in: f32::NEG_INFINITY, n_in: Vector::ZERO, t_out: t0, n_out: side(t0) }
    };
    Ok(slab(o, d, 1, half_height).and_then(|s| nappe.and(s)))
}

/// Swaps axis `a` with Y (its own inverse), so a Y-axis test serves every axis.
fn to_y(v: Vector, a: usize) -> Vector {
    match a {
        0 => Vector::new(v.y, v.x, v.z),
        2 => Vector::new(v.x, v.z, v.y),
        _ => v,
    }
}

/// A rounded box is the union of three boxes grown along one axis each, a ball at each
/// corner and a cylinder along each edge; from outside, its entry is the nearest entry of
/// those pieces. Most hits land on a flat face of the grown box and need none of them.
fn round_cuboid(o: Vector, d: Vector, half: Vector, radius: f32, max_t: f32) -> Result<Option<(f32, Vector)>, Undecided> {
    let Some(outer) = cuboid(o, d, half + Vector::splat(radius)) else { return Ok(None) };
    if outer.t_in < 0.0 {
        return if outer.t_out < 0.0 { Ok(None) } else { Err(Undecided) };
    }
    if outer.t_in > max_t {
        return Ok(None);
    }
    let p = o + d * outer.t_in;
    let face = (0..3).max_by(|&i, &j| outer.n_in[i].abs().total_cmp(&outer.n_in[j].abs())).unwrap_or(0);
    if (0..3).all(|k| k == face || p[k].abs() <= half[k]) {
        return Ok(Some((outer.t_in, outer.n_in)));
    }
    let mut best: Option<(f32, Vector)> = None;
    let mut take = |s: Option<Span>| {
        if let Some(s) = s {
            if s.t_in >= 0.0 && s.t_in <= max_t && best.is_none_or(|b| s.t_in < b.0) {
                best = Some((s.t_in, s.n_in));
            }
        }
    };
    for k in 0..3 {
        take(cuboid(o, d, half + axis(k) * radius));
    }
    for corner in 0..8 {
        let c = Vector::new(
            if corner & 1 == 0 { -half.x } else { half.x },
            if corner & 2 == 0 { -half.y } else { half.y },
            if corner & 4 == 0 { -half.z } else { half.z },
        );
        take(ball(o - c, d, radius));
    }
    for a in 0..3 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        for edge in 0..4 {
            let mut c = Vector::ZERO;
            c[u] = if edge & 1 == 0 { -half[u] } else { half[u] };
            c[v] = if edge & 2 == 0 { -half[v] } else { half[v] };
            let s = cylinder(to_y(o - c, a), to_y(d, a), half[a], radius);
            take(s.map(|s| Span { n_in: to_y(s.n_in, a), n_out: to_y(s.n_out, a), ..s }));
        }
    }
    Ok(best)
}

impl Primitive {
    pub fn of(shape: &SharedShape) -> Self {
        if let Some(c) = shape.as_cuboid() {
            Self::Cuboid { half: c.half_extents }
        } else if let Some(b) = shape.as_ball() {
            Self::Ball { radius: b.radius }
        } else if let Some(c) = shape.as_cylinder() {
            Self::Cylinder { half_height: c.half_height, radius: c.radius }
        } else if let Some(c) = shape.as_cone() {
            Self::Cone { half_height: c.half_height, radius: c.radius }
        } else if let Some(r) = shape.as_round_cuboid() {
            Self::RoundCuboid { half: r.inner_shape.half_extents, radius: r.border_radius }
        } else if let Some(m) = shape.as_trimesh() {
            Self::Mesh(MeshBvh::new(m.vertices(), m.indices()))
        } else {
            Self::Other
        }
    }

    /// First boundary hit within `max_t` in the shape's frame: (t, unoriented normal).
    #[inline]
    pub fn cast_local(&self, o: Vector, d: Vector, max_t: f32) -> Result<Option<(f32, Vector)>, Undecided> {
        Ok(match self {
            Self::Cuboid { half } => cuboid(o, d, *half).and_then(|s| s.first(max_t)),
            Self::Ball { radius } => ball(o, d, *radius).and_then(|s| s.first(max_t)),
            Self::Cylinder { half_height, radius } => cylinder(o, d, *half_height, *radius).and_then(|s| s.first(max_t)),
            Self::Cone { half_height, radius } => cone(o, d, *half_height, *radius)?.and_then(|s| s.first(max_t)),
            Self::RoundCuboid { half, radius } => round_cuboid(o, d, *half, *radius, max_t)?,
            Self::Mesh(m) => m.cast(o, d, max_t).map(|(tri, t)| (t, m.normal(tri))),
            Self::Other => return Err(Undecided),
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::math::Pose;
    use parry3d::query::Ray;
    use rand::{RngExt, SeedableRng};

    /// Rays from random points around each shape towards random points near it, against
    /// parry's own cast: same hit or miss, exact hits near parry's, the same normal line.
    #[test]
    fn every_analytic_cast_agrees_with_parry() {
        let shapes = [
            SharedShape::cuboid(0.4, 0.1, 0.7),
            SharedShape::ball(0.3),
            SharedShape::cylinder(0.5, 0.2),
            SharedShape::cone(0.3, 0.25),
            SharedShape::round_cuboid(0.3, 0.2, 0.1, 0.06),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for shape in &shapes {
            let prim = Primitive::of(shape);
            assert!(!matches!(prim, Primitive::Other));
            let (mut hits, mut undecided) = (0, 0);
            for _ in 0..20_000 {
                let dir0 = Vector::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let origin = dir0.normalize_or_zero() * rng.random_range(1.0f32..3.0);
                let aim = Vector::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8));
                let d = (aim - origin) * rng.random_range(0.5f32..2.0);
                let ours = match prim.cast_local(origin, d, 10.0) {
                    Ok(h) => h,
                    Err(Undecided) => {
                        undecided += 1;
                        continue;
                    }
                };
                let theirs = shape.cast_ray_and_get_normal(&Pose::IDENTITY, &Ray::new(origin, d), 10.0, false);
                match (ours, theirs) {
                    (Some((t, n)), Some(h)) => {
                        hits += 1;
                        let len = d.length();
                        // parry's support-map casts can stop centimetres off grazed surfaces; ours are exact:
                        // on the boundary, nothing of the shape just before, and near parry's.
                        let p = origin + d * t;
                        let on = signed_distance(shape, p).abs();
                        let before = signed_distance(shape, p - d * (1e-3 / len)) < 0.0;
                        assert!(on < 1e-4 && !before, "{shape:?}: from {origin} along {d}: hit {p} is {on} m off the surface");
                        assert!((t - h.time_of_impact).abs() * len < 5e-2, "{shape:?}: t {t} vs parry {} from {origin} along {d}", h.time_of_impact);
                        let n = n.normalize();
                        if let Some(truth) = exact_normal(shape, p) {
                            assert!(n.dot(truth).abs() > 0.999, "{shape:?}: normal {n} vs {truth} at {p}");
                        }
                    }
                    (None, None) => {}
                    (a, b) => {
                        // Grazing rays may disagree by a hair: the hit must then be at the silhouette.
                        let t = a.map(|h| h.0).or(b.map(|h| h.time_of_impact)).unwrap();
                        let p = origin + d * t;
                        let nearest = shape.project_point(&Pose::IDENTITY, p + d.normalize() * 2e-3, true);
                        assert!(!nearest.is_inside, "{shape:?}: ours {a:?}, parry {b:?}");
                    }
                }
            }
            assert!(hits > 1_000, "{shape:?}: {hits} hits");
            assert!(undecided < 20, "{shape:?}: {undecided} undecided");
        }
    }

    /// Signed distance to the surface (negative inside): exact for rounded boxes, whose parry
    /// projection is itself iterative.
    fn signed_distance(shape: &SharedShape, p: Vector) -> f32 {
        if let Some(r) = shape.as_round_cuboid() {
            let h = r.inner_shape.half_extents;
            let q = p.abs() - h;
            let outside = q.max(Vector::ZERO).length();
            return outside + q.max_element().min(0.0) - r.border_radius;
        }
        let proj = shape.project_point(&Pose::IDENTITY, p, true);
        let d = proj.point.distance(p);
        if proj.is_inside {
            -shape.project_point(&Pose::IDENTITY, p, false).point.distance(p)
        } else {
            d
        }
    }

    /// The surface normal at a boundary point, none on edges and apexes (no single normal).
    fn exact_normal(shape: &SharedShape, p: Vector) -> Option<Vector> {
        const E: f32 = 1e-4;
        let on = |faces: &[(bool, Vector)]| {
            let mut it = faces.iter().filter(|f| f.0);
            let first = it.next()?;
            it.next().is_none().then_some(first.1.normalize())
        };
        let radial = (p.x * p.x + p.z * p.z).sqrt();
        if shape.as_ball().is_some() {
            Some(p.normalize())
        } else if let Some(r) = shape.as_round_cuboid() {
            let h = r.inner_shape.half_extents;
            Some((p - p.clamp(-h, h)).normalize())
        } else if let Some(c) = shape.as_cuboid() {
            let h = c.half_extents;
            on(&[0, 1, 2].map(|k| ((p[k].abs() - h[k]).abs() < E, axis(k))))
        } else if let Some(c) = shape.as_cylinder() {
            on(&[((p.y.abs() - c.half_height).abs() < E, Vector::Y), ((radial - c.radius).abs() < E, Vector::new(p.x, 0.0, p.z))])
        } else if let Some(c) = shape.as_cone() {
            let (h, k2) = (c.half_height, (c.radius / (2.0 * c.half_height)).powi(2));
            let apex = (p - Vector::new(0.0, h, 0.0)).length() < 1e-2;
            let side = (radial - c.radius * (h - p.y) / (2.0 * h)).abs() < E;
            if apex {
                None
            } else {
                on(&[((p.y + h).abs() < E, Vector::Y), (side, Vector::new(p.x, k2 * (h - p.y), p.z))])
            }
        } else {
            None
        }
    }

    #[test]
    fn a_ray_from_inside_leaves_through_the_wall() {
        let prim = Primitive::Cylinder { half_height: 1.0, radius: 0.5 };
        let (t, n) = prim.cast_local(Vector::ZERO, Vector::new(1.0, 0.0, 0.0), 10.0).unwrap().unwrap();
        assert!((t - 0.5).abs() < 1e-6 && (n.normalize() - Vector::X).length() < 1e-6);
        let cone = Primitive::Cone { half_height: 1.0, radius: 1.0 };
        // Down the axis from above the apex: enters at the apex, y = 1, t = 1.
        let (t, _) = cone.cast_local(Vector::new(0.0, 2.0, 0.0), Vector::new(0.0, -1.0, 0.0), 10.0).unwrap().unwrap();
        assert!((t - 1.0).abs() < 1e-5, "{t}");
        // Up from below the base: enters the base disc at y = -1.
        let (t, n) = cone.cast_local(Vector::new(0.2, -3.0, 0.0), Vector::new(0.0, 1.0, 0.0), 10.0).unwrap().unwrap();
        assert!((t - 2.0).abs() < 1e-6 && n.normalize().y.abs() > 0.999, "{t} {n}");
        assert_eq!(cone.cast_local(Vector::new(0.2, -3.0, 0.0), Vector::new(0.0, 1.0, 0.0), 1.5), Ok(None));
    }
}
