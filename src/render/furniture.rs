//! Furniture families for furnished rooms: each piece is several parts (boxes, rounded
//! boxes, cylinders, cones, balls) in the piece's own frame (floor at y = 0, front towards
//! +z, back at -z), placed against a wall or free-standing without overlapping others,
//! with small objects on its surfaces. Sizes are those of ordinary furniture (metres).

use std::sync::Arc;

use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::builder::{n, r, random_material, yaw, Builder};
use super::scene_file::MeshItem;
use super::world::Object;

/// The floor rectangle furniture may stand on (world x and z), and what already stands.
pub(super) struct Floor {
    pub lo: [f32; 2],
    pub hi: [f32; 2],
    pub height: f32,
    /// Footprints taken so far (world x/z boxes).
    taken: Vec<[f32; 4]>,
    /// Floor boxes under things hung on a wall, with the height of their underside: a
    /// piece may stand there only if it is lower.
    overhead: Vec<([f32; 4], f32)>,
}

/// Gap kept between footprints (metres).
const GAP: f32 = 0.05;

fn overlap(a: &[f32; 4], b: &[f32; 4]) -> bool {
    a[0] < b[2] + GAP && b[0] < a[2] + GAP && a[1] < b[3] + GAP && b[1] < a[3] + GAP
}

impl Floor {
    pub fn new(lo: [f32; 2], hi: [f32; 2], height: f32) -> Self {
        Self { lo, hi, height, taken: Vec::new(), overhead: Vec::new() }
    }

    /// Marks a world x/z box as taken (an L-shaped room's solid corner, a door's swing).
    pub fn block(&mut self, lo: [f32; 2], hi: [f32; 2]) {
        self.taken.push([lo[0], lo[1], hi[0], hi[1]]);
    }

    /// The world x/z box of a footprint with half sizes `hx`, `hz` at pose `at`.
    fn footprint_box(at: &Pose, hx: f32, hz: f32) -> [f32; 4] {
        let (c, s) = (at.rotation * Vector::X, at.rotation * Vector::Z);
        let ex = (c.x * hx).abs() + (s.x * hz).abs();
        let ez = (c.z * hx).abs() + (s.z * hz).abs();
        let p = at.translation;
        [p.x - ex, p.z - ez, p.x + ex, p.z + ez]
    }

    fn inside(&self, b: &[f32; 4]) -> bool {
        b[0] >= self.lo[0] && b[1] >= self.lo[1] && b[2] <= self.hi[0] && b[3] <= self.hi[1]
    }

    /// Takes the footprint (half sizes `hx`, `hz` in the piece's frame) at pose `at` for a
    /// piece `height` tall, if it is inside the floor, clear of every earlier footprint and
    /// below everything hung above it.
    pub(super) fn take(&mut self, at: &Pose, hx: f32, hz: f32, height: f32) -> bool {
        let b = Self::footprint_box(at, hx, hz);
        if !self.inside(&b) || self.taken.iter().any(|t| overlap(&b, t)) || self.overhead.iter().any(|(t, y)| height > *y && overlap(&b, t)) {
            return false;
        }
        self.taken.push(b);
        true
    }

    /// Reserves the floor under something hung on a wall (pose and half sizes as in
    /// [`Floor::take`]) whose underside is at `bottom`: refused where a footprint already
    /// stands or another hung thing is.
    pub(super) fn hang(&mut self, at: &Pose, hx: f32, hz: f32, bottom: f32) -> bool {
        let b = Self::footprint_box(at, hx, hz);
        if !self.inside(&b) || self.taken.iter().any(|t| overlap(&b, t)) || self.overhead.iter().any(|(t, _)| overlap(&b, t)) {
            return false;
        }
        self.overhead.push((b, bottom));
        true
    }
}

/// A horizontal surface objects can be put on: its frame, half sizes, height.
pub(super) struct Surface {
    pub at: Pose,
    pub hx: f32,
    pub hz: f32,
    pub y: f32,
}

/// Kinds of furniture, with their chance in a room.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Chair,
    Table,
    DiningSet,
    Sofa,
    Bed,
    Desk,
    Shelf,
    Wardrobe,
    Lamp,
    Plant,
}

const KINDS: [(Kind, u32); 10] = [
    (Kind::Chair, 3),
    (Kind::Table, 2),
    (Kind::DiningSet, 2),
    (Kind::Sofa, 2),
    (Kind::Bed, 1),
    (Kind::Desk, 2),
    (Kind::Shelf, 3),
    (Kind::Wardrobe, 1),
    (Kind::Lamp, 2),
    (Kind::Plant, 2),
];

fn draw_kind(rng: &mut ChaCha8Rng) -> Kind {
    let total: u32 = KINDS.iter().map(|k| k.1).sum();
    let mut x = rng.random_range(0..total);
    for (k, w) in KINDS {
        if x < w {
            return k;
        }
        x -= w;
    }
    Kind::Chair
}

/// Footprint half sizes, whether the piece stands against a wall, and the most it can
/// reach up (metres; nothing hung on a wall may be lower above it).
fn footprint(kind: Kind, rng: &mut ChaCha8Rng) -> (f32, f32, bool, f32) {
    match kind {
        Kind::Chair => (0.24, 0.26, false, 1.0),
        Kind::Table => (r(rng, [0.35, 0.9]), r(rng, [0.3, 0.5]), false, 0.8),
        Kind::DiningSet => (r(rng, [0.45, 0.8]), r(rng, [0.4, 0.5]), false, 1.0),
        Kind::Sofa => (r(rng, [0.8, 1.2]), r(rng, [0.42, 0.5]), true, 0.95),
        Kind::Bed => (r(rng, [0.45, 0.95]), r(rng, [0.98, 1.08]), true, 1.3),
        Kind::Desk => (r(rng, [0.5, 0.8]), r(rng, [0.3, 0.4]), true, 1.4),
        Kind::Shelf => (r(rng, [0.3, 0.9]), r(rng, [0.14, 0.22]), true, 2.2),
        Kind::Wardrobe => (r(rng, [0.45, 1.0]), r(rng, [0.28, 0.32]), true, 2.3),
        Kind::Lamp => (0.2, 0.2, false, 1.8),
        Kind::Plant => (0.2, 0.2, false, 1.0),
    }
}

/// What a room's furnishing draws from (the room file's keys).
pub(super) struct Furnishing {
    pub pieces: usize,
    pub objects_per_surface: [usize; 2],
    pub clutter: [usize; 2],
    pub dark_chance: f32,
    /// Each piece's middle is a look target for the cameras.
    pub targets: bool,
}

/// Places the pieces on the floor (fewer when the room is full), with objects on their
/// surfaces, then the clutter on the free floor.
pub(super) fn furnish(b: &mut Builder, floor: &mut Floor, f: &Furnishing, rng: &mut ChaCha8Rng) {
    let mut surfaces = Vec::new();
    for _ in 0..f.pieces {
        let kind = draw_kind(rng);
        let (hx, hz, at_wall, height) = footprint(kind, rng);
        let Some(at) = place(floor, hx, hz, at_wall, height, rng) else { continue };
        if f.targets {
            b.targets.push(at.translation + Vector::new(0.0, 0.5 * height.min(1.4), 0.0));
        }
        build(b, kind, &at, hx, hz, floor.height, f.dark_chance, &mut surfaces, rng);
    }
    for s in &surfaces {
        for _ in 0..n(rng, f.objects_per_surface) {
            small_object(b, s, rng);
        }
    }
    for _ in 0..n(rng, f.clutter) {
        floor_clutter(b, floor, f.dark_chance, rng);
    }
}

/// A piece's material: now and then near-black (leather, black plastic, a dark stain),
/// which a structured-light sensor partly fails to see.
pub(super) fn piece_material(b: &mut Builder, dark_chance: f32, rng: &mut ChaCha8Rng) -> u16 {
    if dark_chance > 0.0 && rng.random_bool(dark_chance as f64) {
        let v = r(rng, [0.015, 0.05]);
        return b.material(super::shade::Material::new([v, v * r(rng, [0.9, 1.1]), v * r(rng, [0.9, 1.2])], super::shade::Pattern::Solid));
    }
    b.material(random_material(rng))
}

/// A free spot for a footprint: against a wall (back to it, facing the room) or anywhere,
/// turned at random; None after a few tries.
fn place(floor: &mut Floor, hx: f32, hz: f32, at_wall: bool, height: f32, rng: &mut ChaCha8Rng) -> Option<Pose> {
    let ([x0, z0], [x1, z1]) = (floor.lo, floor.hi);
    for _ in 0..30 {
        let at = if at_wall {
            // Wall k: 0 = low z (facing +z), 1 = high z, 2 = low x, 3 = high x.
            let k = rng.random_range(0..4);
            let (along_lo, along_hi) = if k < 2 { (x0 + hx, x1 - hx) } else { (z0 + hx, z1 - hx) };
            if along_lo >= along_hi {
                continue;
            }
            let t = r(rng, [along_lo, along_hi]);
            let (pos, a) = match k {
                0 => (Vector::new(t, 0.0, z0 + hz + 0.01), 0.0),
                1 => (Vector::new(t, 0.0, z1 - hz - 0.01), std::f32::consts::PI),
                2 => (Vector::new(x0 + hz + 0.01, 0.0, t), std::f32::consts::FRAC_PI_2),
                _ => (Vector::new(x1 - hz - 0.01, 0.0, t), -std::f32::consts::FRAC_PI_2),
            };
            Pose::from_parts(pos, yaw(a))
        } else {
            let pos = Vector::new(r(rng, [x0, x1]), 0.0, r(rng, [z0, z1]));
            Pose::from_parts(pos, yaw(r(rng, [0.0, std::f32::consts::TAU])))
        };
        if floor.take(&at, hx, hz, height) {
            return Some(at);
        }
    }
    None
}

// Part builders in a piece's frame.
pub(super) fn cuboid(b: &mut Builder, at: &Pose, lo: Vector, hi: Vector, m: u16) {
    b.cuboid_in(*at, lo, hi, m);
}

pub(super) fn rounded(b: &mut Builder, at: &Pose, lo: Vector, hi: Vector, radius: f32, m: u16) {
    let half = (hi - lo) * 0.5 - Vector::splat(radius);
    if half.min_element() <= 0.0 {
        return cuboid(b, at, lo, hi, m);
    }
    b.objects.push(Object {
        shape: SharedShape::round_cuboid(half.x, half.y, half.z, radius),
        world_from_object: *at * Pose::from_translation((lo + hi) * 0.5),
        material: m,
    });
}

pub(super) fn cylinder(b: &mut Builder, at: &Pose, base: Vector, radius: f32, height: f32, m: u16) {
    b.cylinder_in(*at, base, radius, height, m);
}

pub(super) fn ball(b: &mut Builder, at: &Pose, centre: Vector, radius: f32, m: u16) {
    b.objects.push(Object { shape: SharedShape::ball(radius), world_from_object: *at * Pose::from_translation(centre), material: m });
}

pub(super) fn cone(b: &mut Builder, at: &Pose, base: Vector, radius: f32, height: f32, m: u16) {
    b.objects.push(Object {
        shape: SharedShape::cone(height / 2.0, radius),
        world_from_object: *at * Pose::from_translation(base + Vector::new(0.0, height / 2.0, 0.0)),
        material: m,
    });
}

fn legs(b: &mut Builder, at: &Pose, hx: f32, hz: f32, top: f32, round: bool, m: u16) {
    for (i, j) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let c = Vector::new(i * (hx - 0.04), 0.0, j * (hz - 0.04));
        if round {
            cylinder(b, at, c, 0.018, top, m);
        } else {
            cuboid(b, at, c - Vector::new(0.02, 0.0, 0.02), c + Vector::new(0.02, top, 0.02), m);
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn build(b: &mut Builder, kind: Kind, at: &Pose, hx: f32, hz: f32, room_h: f32, dark_chance: f32, surfaces: &mut Vec<Surface>, rng: &mut ChaCha8Rng) {
    let m = piece_material(b, dark_chance, rng);
    match kind {
        Kind::Chair => chair(b, at, m, rng),
        Kind::Table | Kind::DiningSet => {
            let top = r(rng, [0.72, 0.77]);
            if rng.random_bool(0.3) {
                // Round table on a pedestal.
                let rad = hx.min(hz + 0.1);
                cylinder(b, at, Vector::new(0.0, top - 0.035, 0.0), rad, 0.035, m);
                cylinder(b, at, Vector::ZERO, 0.05, top - 0.035, m);
                cylinder(b, at, Vector::ZERO, rad * 0.45, 0.03, m);
                surfaces.push(Surface { at: *at, hx: rad * 0.6, hz: rad * 0.6, y: top });
            } else {
                cuboid(b, at, Vector::new(-hx, top - 0.035, -hz), Vector::new(hx, top, hz), m);
                legs(b, at, hx, hz, top - 0.035, rng.random_bool(0.5), m);
                surfaces.push(Surface { at: *at, hx: hx - 0.05, hz: hz - 0.05, y: top });
            }
            if matches!(kind, Kind::DiningSet) {
                // Chairs around, pulled out a little, facing the table.
                let cm = piece_material(b, dark_chance, rng);
                let places = [
                    (0.0, hz + 0.3, std::f32::consts::PI),
                    (0.0, -hz - 0.3, 0.0),
                    (hx + 0.3, 0.0, -std::f32::consts::FRAC_PI_2),
                    (-hx - 0.3, 0.0, std::f32::consts::FRAC_PI_2),
                ];
                for (x, z, a) in places.into_iter().take(rng.random_range(2..=4)) {
                    let c = *at * Pose::from_parts(Vector::new(x, 0.0, z), yaw(a + r(rng, [-0.2, 0.2])));
                    chair(b, &c, cm, rng);
                }
            }
        }
        Kind::Sofa => {
            let (seat, back) = (r(rng, [0.38, 0.46]), r(rng, [0.75, 0.9]));
            let arm = r(rng, [0.12, 0.22]);
            rounded(b, at, Vector::new(-hx, 0.08, -hz), Vector::new(hx, seat - 0.1, hz), 0.04, m);
            rounded(b, at, Vector::new(-hx, 0.08, -hz), Vector::new(hx, back, -hz + 0.2), 0.06, m);
            for s in [-1.0, 1.0] {
                let x0 = s * hx;
                let x1 = s * (hx - arm);
                rounded(b, at, Vector::new(x0.min(x1), 0.08, -hz), Vector::new(x0.max(x1), seat + 0.2, hz), 0.05, m);
            }
            let cushions = rng.random_range(2..=3);
            let inner = hx - arm;
            for k in 0..cushions {
                let x0 = -inner + 2.0 * inner * k as f32 / cushions as f32;
                let x1 = -inner + 2.0 * inner * (k + 1) as f32 / cushions as f32;
                rounded(b, at, Vector::new(x0 + 0.01, seat - 0.1, -hz + 0.2), Vector::new(x1 - 0.01, seat, hz - 0.02), 0.05, m);
            }
            for foot in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                cylinder(b, at, Vector::new(foot.0 * (hx - 0.08), 0.0, foot.1 * (hz - 0.08)), 0.025, 0.08, m);
            }
        }
        Kind::Bed => {
            let frame_h = r(rng, [0.25, 0.4]);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz), Vector::new(hx, frame_h, hz), m);
            let sheet = b.material(random_material(rng));
            rounded(b, at, Vector::new(-hx + 0.03, frame_h, -hz + 0.05), Vector::new(hx - 0.03, frame_h + 0.22, hz - 0.02), 0.06, sheet);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz - 0.05), Vector::new(hx, r(rng, [0.9, 1.25]), -hz), m);
            let pillows = if hx > 0.65 { 2 } else { 1 };
            for k in 0..pillows {
                let cx = if pillows == 1 { 0.0 } else { (k as f32 - 0.5) * hx };
                rounded(b, at, Vector::new(cx - 0.3, frame_h + 0.2, -hz + 0.1), Vector::new(cx + 0.3, frame_h + 0.34, -hz + 0.5), 0.06, sheet);
            }
        }
        Kind::Desk => {
            let top = r(rng, [0.72, 0.76]);
            cuboid(b, at, Vector::new(-hx, top - 0.03, -hz), Vector::new(hx, top, hz), m);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz), Vector::new(-hx + 0.03, top - 0.03, hz), m);
            if rng.random_bool(0.5) {
                // A drawer block on the right.
                cuboid(b, at, Vector::new(hx - 0.42, 0.0, -hz + 0.02), Vector::new(hx, top - 0.03, hz - 0.02), m);
            } else {
                cuboid(b, at, Vector::new(hx - 0.03, 0.0, -hz), Vector::new(hx, top - 0.03, hz), m);
            }
            if rng.random_bool(0.7) {
                // A monitor on a stand.
                let dark = b.material(super::shade::Material::new([0.03, 0.03, 0.035], super::shade::Pattern::Solid));
                let (mw, mh) = (r(rng, [0.25, 0.35]), r(rng, [0.18, 0.25]));
                cylinder(b, at, Vector::new(0.0, top, -hz + 0.15), 0.08, 0.01, dark);
                cuboid(b, at, Vector::new(-0.02, top, -hz + 0.12), Vector::new(0.02, top + 0.15, -hz + 0.14), dark);
                cuboid(b, at, Vector::new(-mw, top + 0.1, -hz + 0.1), Vector::new(mw, top + 0.1 + 2.0 * mh, -hz + 0.13), dark);
            }
            chair(b, &(*at * Pose::from_parts(Vector::new(r(rng, [-0.2, 0.2]), 0.0, hz + 0.25), yaw(std::f32::consts::PI + r(rng, [-0.4, 0.4])))), m, rng);
            surfaces.push(Surface { at: *at * Pose::from_translation(Vector::new(0.0, 0.0, 0.1)), hx: hx - 0.1, hz: (hz - 0.15).max(0.05), y: top });
        }
        Kind::Shelf => {
            let sy = r(rng, [0.8, 2.2]).min(room_h - 0.1);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz), Vector::new(-hx + 0.03, sy, hz), m);
            cuboid(b, at, Vector::new(hx - 0.03, 0.0, -hz), Vector::new(hx, sy, hz), m);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz), Vector::new(hx, sy, -hz + 0.02), m);
            let planks = ((sy / 0.35) as usize).clamp(2, 7);
            for k in 0..planks {
                let y = sy * k as f32 / (planks - 1) as f32;
                cuboid(b, at, Vector::new(-hx, (y - 0.025).max(0.0), -hz), Vector::new(hx, y.max(0.025), hz), m);
                if k + 1 < planks {
                    books(b, at, hx - 0.04, hz, y.max(0.025), sy / (planks - 1) as f32 - 0.04, rng);
                }
            }
        }
        Kind::Wardrobe => {
            let sy = r(rng, [1.8, 2.3]).min(room_h - 0.05);
            cuboid(b, at, Vector::new(-hx, 0.0, -hz), Vector::new(hx, sy, hz), m);
            // Door fronts standing proud of the body, with handles.
            let doors = if hx > 0.6 { 3 } else { 2 };
            for k in 0..doors {
                let x0 = -hx + 2.0 * hx * k as f32 / doors as f32;
                let x1 = -hx + 2.0 * hx * (k + 1) as f32 / doors as f32;
                cuboid(b, at, Vector::new(x0 + 0.005, 0.05, hz), Vector::new(x1 - 0.005, sy - 0.03, hz + 0.02), m);
                cylinder(b, at, Vector::new(x1 - 0.05, 1.0, hz + 0.03), 0.01, 0.2, m);
            }
        }
        Kind::Lamp => {
            let h = r(rng, [1.3, 1.8]);
            cylinder(b, at, Vector::ZERO, 0.14, 0.03, m);
            cylinder(b, at, Vector::ZERO, 0.015, h, m);
            let shade = b.material(super::shade::Material::new([0.92, 0.88, 0.8], super::shade::Pattern::Solid));
            if rng.random_bool(0.5) {
                cone(b, at, Vector::new(0.0, h - 0.15, 0.0), 0.2, 0.3, shade);
            } else {
                cylinder(b, at, Vector::new(0.0, h - 0.12, 0.0), r(rng, [0.14, 0.22]), 0.25, shade);
            }
        }
        Kind::Plant => {
            let pot_h = r(rng, [0.25, 0.45]);
            cylinder(b, at, Vector::ZERO, r(rng, [0.12, 0.18]), pot_h, m);
            let leaves = b.material(super::shade::Material::new([0.15, r(rng, [0.3, 0.5]), 0.12], super::shade::Pattern::Noise { scale_m: 0.05 }));
            for _ in 0..rng.random_range(2..5) {
                let c = Vector::new(r(rng, [-0.08, 0.08]), pot_h + r(rng, [0.1, 0.5]), r(rng, [-0.08, 0.08]));
                ball(b, at, c, r(rng, [0.1, 0.2]), leaves);
            }
        }
    }
}

fn chair(b: &mut Builder, at: &Pose, m: u16, rng: &mut ChaCha8Rng) {
    let seat = r(rng, [0.43, 0.48]);
    let (hx, hz) = (0.22, 0.22);
    cuboid(b, at, Vector::new(-hx, seat - 0.04, -hz), Vector::new(hx, seat, hz), m);
    legs(b, at, hx, hz, seat - 0.04, rng.random_bool(0.5), m);
    let back = seat + r(rng, [0.35, 0.5]);
    if rng.random_bool(0.5) {
        cuboid(b, at, Vector::new(-hx, seat, -hz), Vector::new(hx, back, -hz + 0.03), m);
    } else {
        // Slatted back: two posts and a rail.
        for s in [-1.0, 1.0] {
            cuboid(b, at, Vector::new(s * hx - 0.02, seat, -hz), Vector::new(s * hx + 0.02, back, -hz + 0.03), m);
        }
        cuboid(b, at, Vector::new(-hx, back - 0.1, -hz), Vector::new(hx, back, -hz + 0.03), m);
    }
}

/// A row of books (and now and then a box) standing on a plank.
pub(super) fn books(b: &mut Builder, at: &Pose, hx: f32, hz: f32, y: f32, space: f32, rng: &mut ChaCha8Rng) {
    let mut x = -hx + r(rng, [0.0, 0.3]);
    let m = b.material(random_material(rng));
    while x < hx - 0.05 {
        if rng.random_bool(0.25) {
            x += r(rng, [0.05, 0.3]);
            continue;
        }
        let (t, hgt, dep) = (r(rng, [0.02, 0.06]), r(rng, [0.6, 0.95]) * space, r(rng, [0.6, 0.9]) * 2.0 * hz);
        let t = t.min(hx - x);
        cuboid(b, at, Vector::new(x, y, -hz + 0.02), Vector::new(x + t, y + hgt.max(0.05), -hz + 0.02 + dep), m);
        x += t + 0.002;
    }
}

/// A cup, bowl, bottle, book stack, box or ball on a surface.
pub(super) fn small_object(b: &mut Builder, s: &Surface, rng: &mut ChaCha8Rng) {
    let m = b.material(random_material(rng));
    let p = Vector::new(r(rng, [-s.hx, s.hx]), s.y, r(rng, [-s.hz, s.hz]));
    let at = s.at * Pose::from_parts(p, yaw(r(rng, [0.0, std::f32::consts::TAU])));
    match rng.random_range(0..6) {
        0 => cylinder(b, &at, Vector::ZERO, r(rng, [0.03, 0.05]), r(rng, [0.08, 0.12]), m),
        1 => cylinder(b, &at, Vector::ZERO, r(rng, [0.08, 0.15]), r(rng, [0.04, 0.08]), m),
        2 => {
            let h = r(rng, [0.18, 0.3]);
            cylinder(b, &at, Vector::ZERO, 0.035, h, m);
            cylinder(b, &at, Vector::new(0.0, h, 0.0), 0.012, 0.06, m);
        }
        3 => {
            let mut y = 0.0;
            for _ in 0..rng.random_range(1..5) {
                let t = r(rng, [0.02, 0.05]);
                cuboid(b, &at, Vector::new(-0.1, y, -0.14), Vector::new(0.1, y + t, 0.14), m);
                y += t;
            }
        }
        4 => {
            let (x, y, z) = (r(rng, [0.05, 0.2]), r(rng, [0.05, 0.25]), r(rng, [0.05, 0.2]));
            cuboid(b, &at, Vector::new(-x, 0.0, -z), Vector::new(x, y, z), m);
        }
        _ => {
            let rad = r(rng, [0.04, 0.12]);
            ball(b, &at, Vector::new(0.0, rad, 0.0), rad, m);
        }
    }
}

/// Something standing on the free floor, against a wall or in the open: a cardboard box
/// or a stack of them, a bin, a bag, a pair of shoes, a stool or a pouf.
fn floor_clutter(b: &mut Builder, floor: &mut Floor, dark_chance: f32, rng: &mut ChaCha8Rng) {
    let m = piece_material(b, dark_chance, rng);
    let kind = rng.random_range(0..6);
    let (hx, hz, height) = match kind {
        0 => (r(rng, [0.12, 0.35]), r(rng, [0.12, 0.3]), 0.8),
        1 => (0.18, 0.18, 0.5),
        2 => (r(rng, [0.15, 0.25]), r(rng, [0.1, 0.15]), 0.5),
        3 => (0.13, 0.16, 0.12),
        4 => (0.2, 0.2, 0.75),
        _ => (0.27, 0.27, 0.45),
    };
    let Some(at) = place(floor, hx, hz, rng.random_bool(0.5), height, rng) else { return };
    match kind {
        0 => {
            // One to three boxes, each smaller than the one below and turned a little.
            let mut y = 0.0;
            let (mut x, mut z) = (hx, hz);
            for _ in 0..rng.random_range(1..=3) {
                let t = r(rng, [0.12, 0.35]).min(0.8 - y);
                if t < 0.05 {
                    break;
                }
                let top = at * Pose::from_parts(Vector::new(0.0, y, 0.0), yaw(r(rng, [-0.2, 0.2])));
                cuboid(b, &top, Vector::new(-x, 0.0, -z), Vector::new(x, t, z), m);
                y += t;
                x *= r(rng, [0.6, 0.95]);
                z *= r(rng, [0.6, 0.95]);
            }
        }
        1 => {
            let rad = r(rng, [0.1, 0.17]);
            cylinder(b, &at, Vector::ZERO, rad, r(rng, [0.25, 0.5]), m);
        }
        2 => rounded(b, &at, Vector::new(-hx, 0.0, -hz), Vector::new(hx, r(rng, [0.2, 0.5]), hz), 0.05, m),
        3 => {
            for s in [-1.0, 1.0] {
                let c = Vector::new(s * 0.06, 0.0, r(rng, [-0.02, 0.02]));
                rounded(b, &at, c + Vector::new(-0.045, 0.0, -0.14), c + Vector::new(0.045, 0.09, 0.14), 0.03, m);
            }
        }
        4 => {
            let seat = r(rng, [0.45, 0.75]);
            cylinder(b, &at, Vector::new(0.0, seat - 0.04, 0.0), 0.17, 0.04, m);
            for k in 0..3 {
                let a = k as f32 * std::f32::consts::TAU / 3.0;
                cylinder(b, &at, Vector::new(0.12 * a.cos(), 0.0, 0.12 * a.sin()), 0.015, seat - 0.04, m);
            }
        }
        _ => cylinder(b, &at, Vector::ZERO, r(rng, [0.2, 0.27]), r(rng, [0.3, 0.45]), m),
    }
}

/// The user's OBJ/PLY assets scattered on the free floor as clutter.
pub(super) fn scatter_assets(b: &mut Builder, floor: &mut Floor, items: &[MeshItem], meshes: &[Arc<super::mesh::Mesh>], rng: &mut ChaCha8Rng) {
    for (item, mesh) in items.iter().zip(meshes) {
        for _ in 0..n(rng, item.count) {
            let s = r(rng, item.scale);
            let shape = mesh.scaled_shape(s);
            let bb = shape.compute_local_aabb();
            // A square footprint that holds the asset at any turn.
            let e = (bb.maxs.x - bb.mins.x).hypot(bb.maxs.z - bb.mins.z) / 2.0;
            let Some(at) = place(floor, e, e, false, bb.maxs.y - bb.mins.y + item.lift_m[1], rng) else { continue };
            let at = Pose::from_parts(at.translation + Vector::new(0.0, r(rng, item.lift_m), 0.0), yaw(r(rng, item.yaw_deg).to_radians()));
            let m = b.material(random_material(rng));
            b.objects.push(Object { shape, world_from_object: at, material: m });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn footprints_stay_on_the_floor_and_never_overlap() {
        let mut rng = crate::util::seed::rng(3, &[b"floor"]);
        let mut floor = Floor::new([0.0, -2.0], [5.0, 4.0], 2.6);
        floor.block([3.0, 2.0], [5.0, 4.0]);
        let mut placed = 0;
        for k in 0..300 {
            let (hx, hz) = (r(&mut rng, [0.1, 0.9]), r(&mut rng, [0.1, 0.6]));
            placed += place(&mut floor, hx, hz, k % 2 == 0, 1.0, &mut rng).is_some() as usize;
        }
        assert!(placed > 10, "{placed}");
        let t = &floor.taken;
        assert_eq!(t.len(), placed + 1);
        for (i, a) in t.iter().enumerate() {
            assert!(a[0] >= 0.0 && a[1] >= -2.0 && a[2] <= 5.0 && a[3] <= 4.0, "{a:?}");
            for b in &t[i + 1..] {
                let apart = a[2] + 0.05 <= b[0] || b[2] + 0.05 <= a[0] || a[3] + 0.05 <= b[1] || b[3] + 0.05 <= a[1];
                assert!(apart, "{a:?} overlaps {b:?}");
            }
        }
    }

    #[test]
    fn wall_pieces_stand_with_their_backs_to_a_wall() {
        let mut rng = crate::util::seed::rng(4, &[b"wall"]);
        for _ in 0..50 {
            let mut floor = Floor::new([0.0, 0.0], [4.0, 3.0], 2.6);
            let at = place(&mut floor, 0.6, 0.3, true, 1.0, &mut rng).unwrap();
            // The back (local -z) is 0.31 m behind the centre: on a wall to 1 cm.
            let back = at * Vector::new(0.0, 0.0, -0.3);
            let to_wall = [back.x, 4.0 - back.x, back.z, 3.0 - back.z].into_iter().fold(f32::INFINITY, f32::min);
            assert!(to_wall.abs() < 0.011, "{back:?}");
        }
    }
}
