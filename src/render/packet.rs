//! Coherent ray packets: 64 rays from one eye (a pinhole camera's rays through an 8x8 tile)
//! traversed together through a triangle mesh's binary BVH.
//!
//! Inner nodes are culled for the whole packet at once by interval arithmetic over the
//! packet's inverse directions (one scalar test per node instead of one per ray), nearer child
//! first; leaves test every lane against their triangles in straight-line code over the 64
//! lanes, which the compiler turns into 8-wide vector instructions (AVX2, chosen at run time).
//! Because the rays share the origin, the parts of the Moller-Trumbore test that depend only on
//! the origin and the triangle are computed once per triangle. Every lane computes the same
//! operations in the same order as [`super::primitive::MeshBvh::cast`], so the hits are the same
//! to the bit.

use parry3d::math::Vector;

/// Rays per packet.
pub const LANES: usize = 64;
const EPS: f32 = 1e-5;

/// 64 rays sharing one origin. A lane whose `t` is not positive is inactive (never hits and
/// does not widen the packet's bounds): tiles at the image edge leave lanes unused that way.
#[derive(Clone)]
pub struct Packet {
    pub origin: Vector,
    /// Directions, one row per axis: `dir[axis][lane]`.
    pub dir: [[f32; LANES]; 3],
    /// In: the largest ray parameter per lane; out: the nearest hit's parameter (unchanged
    /// where nothing is hit).
    pub t: [f32; LANES],
    /// Out: the original index of the triangle hit, `u32::MAX` where none.
    pub hit: [u32; LANES],
}

impl Packet {
    /// A packet with every lane inactive.
    pub fn new(origin: Vector) -> Self {
        Self { origin, dir: [[0.0; LANES]; 3], t: [0.0; LANES], hit: [u32::MAX; LANES] }
    }

    /// Makes `lane` a ray along `dir` up to `max_t`.
    pub fn set(&mut self, lane: usize, dir: Vector, max_t: f32) {
        for a in 0..3 {
            self.dir[a][lane] = dir[a];
        }
        self.t[lane] = max_t;
        self.hit[lane] = u32::MAX;
    }
}

/// A node of a binary BVH: leaves hold `count > 0` primitives from `first`; inner nodes
/// have their children at `first` and `first + 1`.
#[derive(Clone, Copy, Debug)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    first: u32,
    count: u32,
}

/// A binary BVH (obvhs' PLOC build) walked by whole packets: the mesh's triangles here, the
/// world's objects in `world`.
pub(super) struct PacketTree {
    nodes: Vec<Node>,
}

impl PacketTree {
    /// The tree of an obvhs BVH2; leaf ranges index its `primitive_indices`.
    pub(super) fn new(bvh: &obvhs::bvh2::Bvh2) -> Self {
        let nodes =
            bvh.nodes.iter().map(|n| Node { min: n.aabb.min.to_array(), max: n.aabb.max.to_array(), first: n.first_index, count: n.prim_count }).collect();
        Self { nodes }
    }

    /// Visits, nearest first along the packet's mean direction, every leaf whose box some
    /// active lane may meet before its `t`; `leaf(first, count, packet)` tests the lanes and
    /// shortens their `t`.
    #[inline(always)]
    pub(super) fn traverse(&self, p: &mut Packet, mut leaf: impl FnMut(u32, u32, &mut Packet)) {
        let o = p.origin.to_array();
        // Bounds of each axis' inverse direction over the active lanes; an axis whose
        // directions change sign (or reach zero) does not bound the packet.
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        let mut any = false;
        for l in 0..LANES {
            if p.t[l] > 0.0 {
                any = true;
                for a in 0..3 {
                    let inv = 1.0 / p.dir[a][l];
                    lo[a] = lo[a].min(inv);
                    hi[a] = hi[a].max(inv);
                }
            }
        }
        if !any || self.nodes.is_empty() {
            return;
        }
        let bounded = [0, 1, 2].map(|a| lo[a].is_finite() && hi[a].is_finite() && (lo[a] > 0.0) == (hi[a] > 0.0) && lo[a] != 0.0);
        let mid = [0, 1, 2].map(|a| p.dir[a].iter().sum::<f32>());
        let mut t_far = p.t.iter().fold(0f32, |m, &t| m.max(t));

        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            // Interval test: no lane can meet the box if the latest entry over the axes is
            // past the earliest exit, or the box lies behind or beyond every lane.
            let (mut enter, mut exit) = (0f32, t_far);
            for a in 0..3 {
                if bounded[a] {
                    let (d0, d1) = (node.min[a] - o[a], node.max[a] - o[a]);
                    let c = [d0 * lo[a], d0 * hi[a], d1 * lo[a], d1 * hi[a]];
                    enter = enter.max(c[0].min(c[1]).min(c[2]).min(c[3]));
                    exit = exit.min(c[0].max(c[1]).max(c[2]).max(c[3]));
                }
            }
            // (With a little slack: the leaves' own tests round differently at grazing hits.)
            if enter > exit + 1e-5 * exit.abs() {
                continue;
            }
            if node.count == 0 {
                let (a, b) = (&self.nodes[node.first as usize], &self.nodes[node.first as usize + 1]);
                // Nearer child (along the packet's mean direction) on top of the stack.
                let along = (0..3).map(|k| (b.min[k] + b.max[k] - a.min[k] - a.max[k]) * mid[k]).sum::<f32>();
                let (near, far) = if along >= 0.0 { (node.first, node.first + 1) } else { (node.first + 1, node.first) };
                if top + 2 > stack.len() {
                    // Deeper than any PLOC tree of a real scene; stay correct anyway.
                    self.every_leaf(far, p, &mut leaf);
                    stack[top] = near;
                    top += 1;
                } else {
                    stack[top] = far;
                    stack[top + 1] = near;
                    top += 2;
                }
            } else {
                leaf(node.first, node.count, p);
                t_far = p.t.iter().fold(0f32, |m, &t| m.max(t));
            }
        }
    }

    /// The rare overflow path: every leaf of the subtree at `node`.
    fn every_leaf(&self, node: u32, p: &mut Packet, leaf: &mut impl FnMut(u32, u32, &mut Packet)) {
        let n = self.nodes[node as usize];
        if n.count == 0 {
            self.every_leaf(n.first, p, leaf);
            self.every_leaf(n.first + 1, p, leaf);
        } else {
            leaf(n.first, n.count, p);
        }
    }
}

/// A triangle as the intersection test uses it: the first vertex and the two edges from it.
#[derive(Clone, Copy, Debug)]
struct Tri {
    v0: [f32; 3],
    ab: [f32; 3],
    ac: [f32; 3],
}

/// A triangle mesh's BVH (leaves of up to 4 triangles) for packets.
pub struct PacketBvh {
    tree: PacketTree,
    /// Triangles in leaf order (a triangle split across leaves appears in each).
    tris: Vec<Tri>,
    original: Vec<u32>,
}

impl PacketBvh {
    pub fn new(vertices: &[Vector], triangles: &[[u32; 3]]) -> Self {
        let v = |i: u32| parry3d::math::Vec3A::from(vertices[i as usize]);
        let input: Vec<obvhs::triangle::Triangle> = triangles.iter().map(|t| obvhs::triangle::Triangle { v0: v(t[0]), v1: v(t[1]), v2: v(t[2]) }).collect();
        let params = obvhs::BvhBuildParams { max_prims_per_leaf: 4, collapse_traversal_cost: 1.0, ..obvhs::BvhBuildParams::slow_build() };
        let bvh = obvhs::bvh2::builder::build_bvh2_from_tris(&input, params, &mut std::time::Duration::default());
        // The same subtractions as MeshBvh's test, so the edges are the same floats.
        let tris = bvh
            .primitive_indices
            .iter()
            .map(|&i| {
                let t = &input[i as usize];
                Tri { v0: t.v0.to_array(), ab: (t.v1 - t.v0).to_array(), ac: (t.v2 - t.v0).to_array() }
            })
            .collect();
        Self { tree: PacketTree::new(&bvh), tris, original: bvh.primitive_indices }
    }

    /// Finds every lane's nearest hit (see [`Packet`]).
    pub fn cast(&self, p: &mut Packet) {
        crate::util::simd::with_avx2(
            #[inline(always)]
            || {
                let o = p.origin.to_array();
                self.tree.traverse(
                    p,
                    #[inline(always)]
                    |first, count, p| {
                        for k in first..first + count {
                            self.intersect(k as usize, &o, p);
                        }
                    },
                )
            },
        )
    }

    /// Moller-Trumbore for every lane against triangle `k`, with MeshBvh's operations and
    /// their order; the origin-only parts (s, q, ac . q) once.
    #[inline(always)]
    // Non-short-circuit `&` over plain comparisons keeps the lane loop branch-free.
    #[allow(clippy::manual_range_contains)]
    fn intersect(&self, k: usize, o: &[f32; 3], p: &mut Packet) {
        let Tri { v0, ab, ac } = self.tris[k];
        let s = [o[0] - v0[0], o[1] - v0[1], o[2] - v0[2]];
        let q = [s[1] * ab[2] - s[2] * ab[1], s[2] * ab[0] - s[0] * ab[2], s[0] * ab[1] - s[1] * ab[0]];
        let tq = ac[0] * q[0] + ac[1] * q[1] + ac[2] * q[2];
        let prim = self.original[k];
        let [dx, dy, dz] = &p.dir;
        for l in 0..LANES {
            let (x, y, z) = (dx[l], dy[l], dz[l]);
            let px = y * ac[2] - z * ac[1];
            let py = z * ac[0] - x * ac[2];
            let pz = x * ac[1] - y * ac[0];
            let det = ab[0] * px + ab[1] * py + ab[2] * pz;
            let inv = 1.0 / det;
            let u = (s[0] * px + s[1] * py + s[2] * pz) * inv;
            let v = (x * q[0] + y * q[1] + z * q[2]) * inv;
            let t = tq * inv;
            let ok = !(det.abs() < 1e-12) & (u >= -EPS) & (u <= 1.0 + EPS) & !(v < -EPS) & !(u + v > 1.0 + EPS) & (t > 0.0) & (t < p.t[l]);
            p.t[l] = if ok { t } else { p.t[l] };
            p.hit[l] = if ok { prim } else { p.hit[l] };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::primitive::MeshBvh;
    use rand::{RngExt, SeedableRng};

    /// A bumpy grid with holes (every 7th quad left out), so packets see hits, misses and
    /// silhouettes.
    fn grid() -> (Vec<Vector>, Vec<[u32; 3]>) {
        let side = 60;
        let n = side + 1;
        let mut vertices = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f32 / side as f32 * 3.0 - 1.5, j as f32 / side as f32 * 3.0 - 1.5);
                vertices.push(Vector::new(x, y, 2.0 + 0.3 * (x * 5.0).sin() * (y * 4.0).cos()));
            }
        }
        let mut idx = Vec::new();
        for j in 0..side {
            for i in 0..side {
                if (i + j * side) % 7 == 3 {
                    continue;
                }
                let a = (j * n + i) as u32;
                idx.push([a, a + 1, a + n as u32 + 1]);
                idx.push([a, a + n as u32 + 1, a + n as u32]);
            }
        }
        (vertices, idx)
    }

    /// Every lane finds the single-ray cast's hit: the same parameter to the bit and the same
    /// triangle, for packets from eyes all around the mesh (inside its box too), with
    /// directions of mixed signs, shortened rays and inactive lanes.
    #[test]
    fn packets_find_the_single_ray_hits() {
        let (vertices, idx) = grid();
        let single = MeshBvh::new(&vertices, &idx);
        let packets = PacketBvh::new(&vertices, &idx);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut hits, mut misses, mut lanes) = (0, 0, 0);
        for case in 0..400 {
            let eye = Vector::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-2.0..4.5));
            let aim = Vector::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), 2.0) - eye;
            // A tile's spread of directions around the aim: narrow (a tile) or wide.
            let spread = if case % 4 == 0 { 0.5 } else { 0.02 };
            let mut p = Packet::new(eye);
            let mut want = Vec::new();
            for l in 0..LANES {
                if case % 5 == 1 && l % 9 == 4 {
                    continue; // inactive lane
                }
                let d = (aim.normalize()
                    + Vector::new(rng.random_range(-spread..spread), rng.random_range(-spread..spread), rng.random_range(-spread..spread)))
                    * rng.random_range(0.5f32..2.0);
                let max_t = if case % 3 == 2 { rng.random_range(0.5..3.0) } else { f32::INFINITY };
                p.set(l, d, max_t);
                want.push((l, single.cast(eye, d, max_t), max_t));
            }
            packets.cast(&mut p);
            for (l, w, max_t) in want {
                lanes += 1;
                match w {
                    Some((tri, t)) => {
                        hits += 1;
                        assert_eq!((p.hit[l], p.t[l].to_bits()), (tri, t.to_bits()), "case {case} lane {l}: {} vs {t}", p.t[l]);
                    }
                    None => {
                        misses += 1;
                        assert_eq!((p.hit[l], p.t[l].to_bits()), (u32::MAX, max_t.to_bits()), "case {case} lane {l}");
                    }
                }
            }
            for l in 0..LANES {
                if p.t[l] <= 0.0 {
                    assert_eq!(p.hit[l], u32::MAX, "an inactive lane hit");
                }
            }
        }
        assert!(hits > 5000 && misses > 2000, "{hits} hits, {misses} misses of {lanes}");
    }
}
