//! What a furnished room has on its walls and ceiling besides furniture: door leaves standing
//! open, window frames with mullions and sills, radiators and curtains by the windows,
//! shelves, cabinets, TVs and pictures hung on the walls, and pendant lamps. They are what
//! gives a real room most of its depth edges above the floor.
//!
//! Each wall is handled in its inner frame: x along the wall (0 to its length), y up, z
//! into the room, the wall's face at z = 0. Fittings are placed before the furniture and
//! reserve the floor they stand on (or hang above), so no piece stands in a doorway or
//! reaches through a shelf.

use parry3d::math::{Pose, Vector};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::builder::{n, r, random_material, yaw, Builder};
use super::furniture::{ball, books, cone, cuboid, cylinder, piece_material, rounded, small_object, Floor, Surface};
use super::scene_file::RoomParams;
use super::shade::{Material, Pattern};

/// One wall: its inner frame, its length, and its openings (start, end, bottom, top).
pub(super) struct Wall<'a> {
    pub inner: Pose,
    pub len: f32,
    pub openings: &'a [(f32, f32, f32, f32)],
}

/// The pose, in world, of a point on a wall's inner frame.
fn on_wall(w: &Wall, x: f32, z: f32) -> Pose {
    w.inner * Pose::from_translation(Vector::new(x, 0.0, z))
}

/// Fits out the walls and ceiling of a `room_h` tall room whose floor is `floor`.
pub(super) fn fit(b: &mut Builder, walls: &[Wall], room_h: f32, centre: (Vector, Vector), floor: &mut Floor, f: &RoomParams, rng: &mut ChaCha8Rng) {
    // Stretches of each wall taken along x (openings with room for curtains, then hung items).
    let mut taken: Vec<Vec<(f32, f32)>> = walls.iter().map(|w| w.openings.iter().map(|o| (o.0 - 0.45, o.1 + 0.45)).collect()).collect();
    for w in walls {
        for &(s, e, bottom, top) in w.openings {
            if bottom <= 0.0 {
                door(b, w, s, e, top, floor, f, rng);
            } else if f.window_fittings {
                window(b, w, s, e, bottom, top, room_h, floor, rng);
            }
        }
    }
    for _ in 0..n(rng, f.wall_items) {
        for _ in 0..20 {
            let k = rng.random_range(0..walls.len());
            if wall_item(b, &walls[k], &mut taken[k], room_h, floor, f, rng) {
                break;
            }
        }
    }
    for _ in 0..n(rng, f.pendants) {
        pendant(b, room_h, centre, floor, rng);
    }
}

/// A doorway: the floor it sweeps is kept free, and with `door_leaf_chance` its leaf stands
/// open 10-95 degrees into the room, hinged on either side.
#[allow(clippy::too_many_arguments)]
fn door(b: &mut Builder, w: &Wall, s: f32, e: f32, top: f32, floor: &mut Floor, f: &RoomParams, rng: &mut ChaCha8Rng) {
    let width = e - s;
    let sweep = on_wall(w, (s + e) / 2.0, 0.01 + (width + 0.1) / 2.0);
    let lo = sweep * Vector::new(-width / 2.0 - 0.1, 0.0, -(width + 0.1) / 2.0);
    let hi = sweep * Vector::new(width / 2.0 + 0.1, 0.0, (width + 0.1) / 2.0);
    floor.block([lo.x.min(hi.x), lo.z.min(hi.z)], [lo.x.max(hi.x), lo.z.max(hi.z)]);
    if f.door_leaf_chance <= 0.0 || !rng.random_bool(f.door_leaf_chance as f64) {
        return;
    }
    let m = b.material(random_material(rng));
    let open = r(rng, [10.0, 95.0]).to_radians();
    let (leaf_w, leaf_h, t) = (width - 0.01, top - 0.01, 0.04);
    // Hinged at the start: the leaf runs along +x and turns its free end into the room (+z).
    let (hinge, turn, x0, x1) = if rng.random_bool(0.5) { (s, -open, 0.0, leaf_w) } else { (e, open, -leaf_w, 0.0) };
    let leaf = on_wall(w, hinge, 0.0) * Pose::from_parts(Vector::ZERO, yaw(turn));
    cuboid(b, &leaf, Vector::new(x0, 0.0, -t), Vector::new(x1, leaf_h, 0.0), m);
    // A handle on each face, near the free edge.
    let hx = if x0 < 0.0 { x0 + 0.07 } else { x1 - 0.07 };
    for (z0, z1) in [(0.0, 0.06), (-t - 0.06, -t)] {
        cuboid(b, &leaf, Vector::new(hx - 0.06, 0.98, z0), Vector::new(hx + 0.06, 1.01, z1), m);
    }
}

/// A window: frame and mullions in the opening, a sill, and either curtains either side or
/// now and then a radiator below it.
#[allow(clippy::too_many_arguments)]
fn window(b: &mut Builder, w: &Wall, s: f32, e: f32, bottom: f32, top: f32, room_h: f32, floor: &mut Floor, rng: &mut ChaCha8Rng) {
    let frame_m = b.material(Material::new([r(rng, [0.7, 0.95]); 3], Pattern::Solid));
    let at = on_wall(w, 0.0, 0.0);
    let (z0, z1) = (-0.08, -0.03);
    let bar = 0.05;
    cuboid(b, &at, Vector::new(s, bottom, z0), Vector::new(s + bar, top, z1), frame_m);
    cuboid(b, &at, Vector::new(e - bar, bottom, z0), Vector::new(e, top, z1), frame_m);
    cuboid(b, &at, Vector::new(s, bottom, z0), Vector::new(e, bottom + bar, z1), frame_m);
    cuboid(b, &at, Vector::new(s, top - bar, z0), Vector::new(e, top, z1), frame_m);
    let panes = ((e - s) / 0.7).floor().max(1.0) as usize;
    for k in 1..panes {
        let x = s + (e - s) * k as f32 / panes as f32;
        cuboid(b, &at, Vector::new(x - bar / 2.0, bottom, z0), Vector::new(x + bar / 2.0, top, z1), frame_m);
    }
    if rng.random_bool(0.5) {
        let y = bottom + (top - bottom) * r(rng, [0.6, 0.75]);
        cuboid(b, &at, Vector::new(s, y - bar / 2.0, z0), Vector::new(e, y + bar / 2.0, z1), frame_m);
    }
    // Curtains hang in front of the sill; without them the sill stands out into the room,
    // with a radiator below it now and then.
    if rng.random_bool(0.5) {
        cuboid(b, &at, Vector::new(s - 0.05, bottom - 0.03, -0.05), Vector::new(e + 0.05, bottom, 0.0), frame_m);
        curtains(b, w, s, e, bottom, top, room_h, frame_m, floor, rng);
        return;
    }
    let out = r(rng, [0.05, 0.2]);
    let sill_at = on_wall(w, (s + e) / 2.0, 0.01 + out / 2.0);
    let reach = if floor.hang(&sill_at, (e - s) / 2.0 + 0.05, out / 2.0, bottom - 0.03) { out } else { 0.0 };
    cuboid(b, &at, Vector::new(s - 0.05, bottom - 0.03, -0.05), Vector::new(e + 0.05, bottom, reach), frame_m);
    if bottom > 0.55 && e - s > 0.5 && rng.random_bool(0.5) {
        // A panel radiator on two pipes, 4 cm off the wall.
        let (y0, y1, depth) = (0.12, bottom - 0.12, r(rng, [0.06, 0.11]));
        let rad_at = on_wall(w, (s + e) / 2.0, 0.01 + (0.04 + depth) / 2.0);
        if floor.take(&rad_at, (e - s) / 2.0 - 0.05, (0.04 + depth) / 2.0, y1) {
            let m = b.material(Material::new([0.9, 0.9, 0.88], Pattern::Stripes { period_m: 0.05 }));
            cuboid(b, &at, Vector::new(s + 0.05, y0, 0.04), Vector::new(e - 0.05, y1, 0.04 + depth), m);
            for x in [s + 0.1, e - 0.1] {
                cylinder(b, &at, Vector::new(x, 0.0, 0.06), 0.012, y0, m);
            }
        }
    }
}

/// Curtains either side of a window, to the floor or to below the sill, in two or three
/// folds, on a rod above it.
#[allow(clippy::too_many_arguments)]
fn curtains(b: &mut Builder, w: &Wall, s: f32, e: f32, bottom: f32, top: f32, room_h: f32, rod_m: u16, floor: &mut Floor, rng: &mut ChaCha8Rng) {
    let at = on_wall(w, 0.0, 0.0);
    let m = b.material(random_material(rng));
    let y_top = (top + 0.15).min(room_h - 0.03);
    let long = rng.random_bool(0.6);
    let y_bot = if long { 0.02 } else { (bottom - 0.15).max(0.02) };
    let side_w = r(rng, [0.2, 0.4]);
    for (x0, x1) in [(s - side_w, s + 0.05), (e - 0.05, e + side_w)] {
        let depth = r(rng, [0.08, 0.16]);
        let c = on_wall(w, (x0 + x1) / 2.0, 0.02 + depth / 2.0);
        let free = if long { floor.take(&c, (x1 - x0) / 2.0, depth / 2.0, y_top) } else { floor.hang(&c, (x1 - x0) / 2.0, depth / 2.0, y_bot) };
        if !free {
            continue;
        }
        let folds = rng.random_range(2..=3);
        for k in 0..folds {
            let a = x0 + (x1 - x0) * k as f32 / folds as f32;
            let bx = x0 + (x1 - x0) * (k + 1) as f32 / folds as f32;
            let d = depth * r(rng, [0.5, 1.0]);
            rounded(b, &at, Vector::new(a, y_bot, 0.02), Vector::new(bx, y_top, 0.02 + d), 0.025, m);
        }
    }
    cuboid(b, &at, Vector::new(s - side_w - 0.05, y_top, 0.1), Vector::new(e + side_w + 0.05, y_top + 0.02, 0.12), rod_m);
}

/// One thing hung on a wall, at a free stretch of it: a shelf holding books or objects, a
/// cabinet, a TV or a picture. False when the drawn spot is not free.
fn wall_item(b: &mut Builder, w: &Wall, taken: &mut Vec<(f32, f32)>, room_h: f32, floor: &mut Floor, f: &RoomParams, rng: &mut ChaCha8Rng) -> bool {
    let kind = rng.random_range(0..7);
    // Width, depth, underside and height.
    let (width, depth, y0, height) = match kind {
        0..=2 => (r(rng, [0.5, 1.2]), r(rng, [0.18, 0.3]), r(rng, [1.0, 1.9]), 0.025),
        3 => (r(rng, [0.5, 1.4]), r(rng, [0.3, 0.38]), r(rng, [1.35, 1.6]), r(rng, [0.5, 0.8])),
        4 => {
            let tw = r(rng, [0.8, 1.4]);
            (tw, r(rng, [0.05, 0.08]), r(rng, [1.0, 1.5]) - tw * 9.0 / 32.0, tw * 9.0 / 16.0)
        }
        _ => (r(rng, [0.3, 1.0]), r(rng, [0.02, 0.05]), r(rng, [1.1, 1.6]), r(rng, [0.25, 0.7])),
    };
    let height = height.min(room_h - 0.05 - y0);
    if w.len < width + 0.2 || height < 0.02 {
        return false;
    }
    let x0 = r(rng, [0.1, w.len - width - 0.1]);
    let x1 = x0 + width;
    if taken.iter().any(|&(a, e)| x0 < e + 0.1 && a < x1 + 0.1) {
        return false;
    }
    let at = on_wall(w, (x0 + x1) / 2.0, 0.01 + depth / 2.0);
    if !floor.hang(&at, width / 2.0, depth / 2.0, y0) {
        return false;
    }
    taken.push((x0, x1));
    // The item's own frame: centred on its footprint, front towards the room.
    let (hx, hz) = (width / 2.0, depth / 2.0);
    match kind {
        0..=2 => {
            let m = piece_material(b, f.dark_chance, rng);
            cuboid(b, &at, Vector::new(-hx, y0, -hz), Vector::new(hx, y0 + height, hz), m);
            for x in [-hx + 0.1, hx - 0.1] {
                cuboid(b, &at, Vector::new(x - 0.01, y0 - 0.15, -hz), Vector::new(x + 0.01, y0, -hz + 0.12), m);
            }
            let top = y0 + height;
            if kind == 0 {
                books(b, &at, hx - 0.03, hz, top, r(rng, [0.2, 0.3]), rng);
            } else {
                let s = Surface { at, hx: hx - 0.05, hz: (hz - 0.04).max(0.02), y: top };
                for _ in 0..rng.random_range(1..=4) {
                    small_object(b, &s, rng);
                }
            }
        }
        3 => {
            let m = piece_material(b, f.dark_chance, rng);
            cuboid(b, &at, Vector::new(-hx, y0, -hz), Vector::new(hx, y0 + height, hz - 0.02), m);
            let doors = if width > 0.8 { 2 } else { 1 };
            for k in 0..doors {
                let a = -hx + width * k as f32 / doors as f32;
                let e = -hx + width * (k + 1) as f32 / doors as f32;
                cuboid(b, &at, Vector::new(a + 0.004, y0 + 0.01, hz - 0.02), Vector::new(e - 0.004, y0 + height - 0.01, hz), m);
                let hx_ = if k == 0 && doors == 2 { e - 0.05 } else { a + 0.05 };
                cuboid(b, &at, Vector::new(hx_ - 0.01, y0 + 0.05, hz), Vector::new(hx_ + 0.01, y0 + 0.2, hz + 0.025), m);
            }
        }
        4 => {
            let black = b.material(Material::new([0.02, 0.02, 0.025], Pattern::Solid));
            cuboid(b, &at, Vector::new(-hx, y0, -hz), Vector::new(hx, y0 + height, hz), black);
        }
        _ => {
            let frame = b.material(random_material(rng));
            let canvas = b.material(random_material(rng));
            cuboid(b, &at, Vector::new(-hx, y0, -hz), Vector::new(hx, y0 + height, hz - 0.005), frame);
            let inset = (width.min(height) * 0.12).min(0.06);
            cuboid(b, &at, Vector::new(-hx + inset, y0 + inset, -hz), Vector::new(hx - inset, y0 + height - inset, hz), canvas);
        }
    }
    true
}

/// A lamp hanging on a cord from the ceiling somewhere over the room, its shade at least
/// 1.8 m above the floor.
fn pendant(b: &mut Builder, room_h: f32, (lo, hi): (Vector, Vector), floor: &mut Floor, rng: &mut ChaCha8Rng) {
    let max_drop = (room_h - 1.8).min(1.0);
    if max_drop < 0.3 || hi.x <= lo.x || hi.z <= lo.z {
        return;
    }
    let drop = r(rng, [0.3, max_drop]);
    let at = Pose::from_translation(Vector::new(r(rng, [lo.x, hi.x]), 0.0, r(rng, [lo.z, hi.z])));
    let rad = r(rng, [0.12, 0.3]);
    if !floor.hang(&at, rad, rad, room_h - drop) {
        return;
    }
    let m = b.material(Material::new([r(rng, [0.6, 0.95]), r(rng, [0.55, 0.9]), r(rng, [0.5, 0.85])], Pattern::Solid));
    let shade_h = r(rng, [0.12, 0.3]).min(drop - 0.1);
    let y0 = room_h - drop;
    cylinder(b, &at, Vector::new(0.0, y0 + shade_h, 0.0), 0.006, drop - shade_h, m);
    match rng.random_range(0..3) {
        0 => cone(b, &at, Vector::new(0.0, y0, 0.0), rad, shade_h, m),
        1 => cylinder(b, &at, Vector::new(0.0, y0, 0.0), rad, shade_h, m),
        _ => ball(b, &at, Vector::new(0.0, y0 + shade_h / 2.0, 0.0), shade_h.min(rad) / 2.0 + 0.05, m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hung_things_keep_tall_pieces_away_and_let_low_ones_stand_under() {
        let mut floor = Floor::new([0.0, 0.0], [4.0, 3.0], 2.6);
        // A shelf 30 cm deep at 1.5 m on the low-z wall, from x = 1 to 2.
        let shelf = Pose::from_translation(Vector::new(1.5, 0.0, 0.16));
        assert!(floor.hang(&shelf, 0.5, 0.15, 1.5));
        // A second thing hung at the same spot is refused.
        assert!(!floor.hang(&shelf, 0.2, 0.1, 2.0));
        let under = Pose::from_translation(Vector::new(1.5, 0.0, 0.3));
        assert!(!floor.take(&under, 0.4, 0.25, 2.2), "a wardrobe under a shelf");
        assert!(floor.take(&under, 0.4, 0.25, 0.9), "a sofa under a shelf");
        // Beside the shelf a tall piece stands.
        let beside = Pose::from_translation(Vector::new(3.0, 0.0, 0.3));
        assert!(floor.take(&beside, 0.4, 0.25, 2.2));
    }
}
