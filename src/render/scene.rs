//! Scene files (`scenes/*.toml`, their tables in `scene_file`) and the generators of rooms,
//! corridors and placed meshes (streets: `street`). A scene file describes a family of
//! scenes; (file, seed, index) picks one member exactly.
//!
//! Coordinates: metres, world Y up, the floor/ground at y = 0.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use parry3d::math::{Pose, Vector};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

pub use super::builder::SceneInstance;
use super::builder::{n, r, random_material, yaw, Builder};
pub use super::scene_file::*;
use super::shade::{Material, Pattern};
use super::world::{Object, World};

/// A scene file (or a mesh it names) that cannot be used (one line: `reason: path`).
pub type SceneError = crate::util::PathError;

/// A loaded scene file, with its meshes read once.
pub struct Scene {
    pub file: SceneFile,
    pub path: PathBuf,
    pub name: String,
    meshes: Vec<Arc<super::mesh::Mesh>>,
    /// The room generator's clutter assets, read once.
    assets: Vec<Arc<super::mesh::Mesh>>,
}

impl Scene {
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let err = |reason: String| SceneError { reason, path: path.to_path_buf() };
        let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read scene ({})", e.kind())))?;
        let file: SceneFile = toml::from_str(&text).map_err(|e| err(format!("bad scene ({})", e.message().trim())))?;
        file.camera.validate().map_err(&err)?;
        file.room.validate().map_err(&err)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut meshes = Vec::new();
        if file.generator == Generator::Meshes {
            if file.meshes.items.is_empty() {
                return Err(err("meshes generator without [[meshes.items]]".into()));
            }
            for item in &file.meshes.items {
                meshes.push(Arc::new(super::mesh::Mesh::load(&dir.join(&item.path))?));
            }
        }
        let mut assets = Vec::new();
        for item in &file.room.assets {
            assets.push(Arc::new(super::mesh::Mesh::load(&dir.join(&item.path))?));
        }
        let name = path.file_stem().map_or("scene".into(), |s| s.to_string_lossy().to_string());
        Ok(Self { file, path: path.to_path_buf(), name, meshes, assets })
    }

    /// Builds member `index` of the family for `seed`.
    pub fn instance(&self, rng: &mut ChaCha8Rng) -> SceneInstance {
        let mut b = Builder::default();
        let f = &self.file;
        match f.generator {
            Generator::Room => {
                let mut floor = room(&mut b, &f.room, true, rng);
                super::furniture::scatter_assets(&mut b, &mut floor, &f.room.assets, &self.assets, rng);
            }
            Generator::Corridor => corridor(&mut b, &f.corridor, rng),
            Generator::Street => super::street::street(&mut b, &f.street, rng),
            Generator::Meshes => {
                if f.meshes.base == "ground" {
                    super::street::ground(&mut b, 60.0, rng);
                    b.region = (Vector::new(-8.0, 0.0, -8.0), Vector::new(8.0, 0.0, 8.0));
                } else {
                    room(&mut b, &RoomParams { furniture: [0, 0], ..f.room.clone() }, false, rng);
                }
                place_meshes(&mut b, &f.meshes.items, &self.meshes, rng);
            }
        }
        SceneInstance { world: World::new(b.objects), materials: b.materials, camera_region: b.region, floor_y: 0.0, look_targets: b.targets }
    }
}

const WALL: f32 = 0.12;

/// A wall in the plane of one room side, with rectangular openings, built from slabs.
/// `along` is the wall's length; openings are (start, end, bottom, top) along it.
fn wall_with_openings(b: &mut Builder, frame: Pose, along: f32, height: f32, openings: &[(f32, f32, f32, f32)], material: u16) {
    let mut cuts: Vec<(f32, f32, f32, f32)> = openings.to_vec();
    cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut x = -WALL;
    for &(s, e, bot, top) in &cuts {
        b.cuboid_in(frame, Vector::new(x, 0.0, 0.0), Vector::new(s, height, WALL), material);
        b.cuboid_in(frame, Vector::new(s, 0.0, 0.0), Vector::new(e, bot, WALL), material);
        b.cuboid_in(frame, Vector::new(s, top, 0.0), Vector::new(e, height, WALL), material);
        x = e;
    }
    b.cuboid_in(frame, Vector::new(x, 0.0, 0.0), Vector::new(along + WALL, height, WALL), material);
}

fn wall_material(rng: &mut ChaCha8Rng) -> Material {
    let base = r(rng, [0.55, 0.9]);
    let tint = [base, base * r(rng, [0.9, 1.0]), base * r(rng, [0.8, 1.0])];
    Material::new(tint, if rng.random_bool(0.3) { Pattern::Stripes { period_m: r(rng, [0.1, 0.5]) } } else { Pattern::Noise { scale_m: 0.5 } })
}

/// A box room with its corner at the origin: floor, ceiling, four walls with openings, a
/// far enclosure behind the openings, and (optionally) furniture. Returns its floor (what
/// stands on it), for what is placed after furnishing.
fn room(b: &mut Builder, p: &RoomParams, furnish: bool, rng: &mut ChaCha8Rng) -> super::furniture::Floor {
    let (w, d, h) = (r(rng, p.width_m), r(rng, p.depth_m), r(rng, p.height_m));
    let floor = b.material(Material::new([r(rng, [0.3, 0.7]), r(rng, [0.25, 0.5]), r(rng, [0.15, 0.4])], Pattern::Checker { period_m: r(rng, [0.3, 1.0]) }));
    let ceiling = b.material(Material::new([0.9, 0.9, 0.88], Pattern::Solid));
    let walls = b.material(wall_material(rng));
    b.cuboid(Vector::new(-WALL, -WALL, -WALL), Vector::new(w + WALL, 0.0, d + WALL), floor);
    b.cuboid(Vector::new(-WALL, h, -WALL), Vector::new(w + WALL, h + WALL, d + WALL), ceiling);
    // Four walls: each local frame has x along the wall and z into the room; the slab fills
    // z in [0, WALL], so the room side of the wall is at z = WALL.
    let sides = [
        (Pose::from_parts(Vector::new(0.0, 0.0, -WALL), yaw(0.0)), w),
        (Pose::from_parts(Vector::new(w, 0.0, d + WALL), yaw(std::f32::consts::PI)), w),
        (Pose::from_parts(Vector::new(-WALL, 0.0, d), yaw(std::f32::consts::FRAC_PI_2)), d),
        (Pose::from_parts(Vector::new(w + WALL, 0.0, 0.0), yaw(-std::f32::consts::FRAC_PI_2)), d),
    ];
    let mut openings: Vec<Vec<(f32, f32, f32, f32)>> = vec![Vec::new(); 4];
    let mut add_opening = |rng: &mut ChaCha8Rng, width: f32, bottom: f32, top: f32| {
        let side = rng.random_range(0..4);
        let len = sides[side].1;
        if len < width + 0.6 {
            return;
        }
        let s = r(rng, [0.3, len - width - 0.3]);
        if openings[side].iter().all(|o| s + width < o.0 - 0.2 || s > o.1 + 0.2) {
            openings[side].push((s, s + width, bottom, top.min(h - 0.1)));
        }
    };
    for _ in 0..n(rng, p.doors) {
        add_opening(rng, 0.9, 0.0, 2.05);
    }
    for _ in 0..n(rng, p.windows) {
        let (width, sill) = (r(rng, [0.6, 1.8]), r(rng, [0.7, 1.1]));
        let top = sill + r(rng, [0.8, 1.4]);
        add_opening(rng, width, sill, top);
    }
    // A second room behind the back wall (side 0, z < 0), seen through its own door.
    let second = p.second_room_chance > 0.0 && w > 1.6 && rng.random_bool(p.second_room_chance as f64);
    if second {
        let s = r(rng, [0.3, w - 1.2]);
        openings[0].retain(|o| s + 1.2 < o.0 - 0.2 || s > o.1 + 0.2);
        openings[0].push((s, s + r(rng, [0.8, 1.2]).min(w - 0.3 - s), 0.0, 2.05f32.min(h - 0.1)));
    }
    for (i, (frame, len)) in sides.iter().enumerate() {
        wall_with_openings(b, *frame, *len, h, &openings[i], walls);
    }
    // What the openings look onto: a distant enclosure (the room is never open to the void).
    let far = b.material(Material::new([0.55, 0.7, 0.85], Pattern::Noise { scale_m: 4.0 }));
    let m = r(rng, [15.0, 40.0]);
    b.cuboid(Vector::new(-m, -1.0, -m - 1.0), Vector::new(w + m, h + m, -m), far);
    b.cuboid(Vector::new(-m, -1.0, d + m), Vector::new(w + m, h + m, d + m + 1.0), far);
    b.cuboid(Vector::new(-m - 1.0, -1.0, -m), Vector::new(-m, h + m, d + m), far);
    b.cuboid(Vector::new(w + m, -1.0, -m), Vector::new(w + m + 1.0, h + m, d + m), far);
    b.cuboid(Vector::new(-m, -1.0, -m), Vector::new(w + m, -WALL - 0.01, d + m), far);
    b.cuboid(Vector::new(-m, h + m - 1.0, -m), Vector::new(w + m, h + m, d + m), far);
    if second {
        second_room(b, p, w, h, walls, rng);
    }
    let mut floor = super::furniture::Floor::new([0.0, 0.0], [w, d], h);
    if p.l_shape_chance > 0.0 && rng.random_bool(p.l_shape_chance as f64) {
        // An L: a solid block (walls all round) fills the corner far from the back wall.
        let (bw, bd) = (w * r(rng, [0.3, 0.55]), d * r(rng, [0.3, 0.55]));
        let (x0, z0) = if rng.random_bool(0.5) { (0.0, d - bd) } else { (w - bw, d - bd) };
        b.cuboid(Vector::new(x0, 0.0, z0), Vector::new(x0 + bw, h, z0 + bd), walls);
        floor.block([x0, z0], [x0 + bw, z0 + bd]);
    }
    if furnish && (p.door_leaf_chance > 0.0 || p.window_fittings || p.wall_items[1] > 0 || p.pendants[1] > 0) {
        let walls: Vec<_> = sides
            .iter()
            .zip(&openings)
            .map(|((frame, len), o)| super::fittings::Wall { inner: *frame * Pose::from_translation(Vector::new(0.0, 0.0, WALL)), len: *len, openings: o })
            .collect();
        let over = (Vector::new(0.5, 0.0, 0.5), Vector::new(w - 0.5, 0.0, d - 0.5));
        super::fittings::fit(b, &walls, h, over, &mut floor, p, rng);
    }
    if furnish {
        match p.style {
            FurnitureStyle::Boxes => {
                for _ in 0..n(rng, p.furniture) {
                    furniture(b, w, d, h, rng);
                }
            }
            FurnitureStyle::Families => {
                let f = super::furniture::Furnishing {
                    pieces: n(rng, p.furniture),
                    objects_per_surface: p.objects_per_surface,
                    clutter: p.floor_clutter,
                    dark_chance: p.dark_chance,
                    targets: p.look_at_furniture,
                };
                super::furniture::furnish(b, &mut floor, &f, rng)
            }
        }
    }
    b.region = (Vector::new(0.3, 0.0, 0.3), Vector::new(w - 0.3, 0.0, d - 0.3));
    floor
}

/// A furnished room of the same width behind the back wall (world z < -WALL).
fn second_room(b: &mut Builder, p: &RoomParams, w: f32, h: f32, walls: u16, rng: &mut ChaCha8Rng) {
    let d2 = r(rng, p.second_room_depth_m);
    let (z0, z1) = (-WALL - d2, -WALL);
    let floor_m = b.material(Material::new([r(rng, [0.3, 0.7]), r(rng, [0.25, 0.5]), r(rng, [0.15, 0.4])], Pattern::Noise { scale_m: 0.3 }));
    b.cuboid(Vector::new(-WALL, -WALL, z0 - WALL), Vector::new(w + WALL, 0.0, z1), floor_m);
    b.cuboid(Vector::new(-WALL, h, z0 - WALL), Vector::new(w + WALL, h + WALL, z1), walls);
    b.cuboid(Vector::new(-WALL, 0.0, z0 - WALL), Vector::new(w + WALL, h, z0), walls);
    b.cuboid(Vector::new(-WALL, 0.0, z0), Vector::new(0.0, h, z1), walls);
    b.cuboid(Vector::new(w, 0.0, z0), Vector::new(w + WALL, h, z1), walls);
    let mut floor = super::furniture::Floor::new([0.0, z0], [w, z1 - 0.05], h);
    let f = super::furniture::Furnishing {
        pieces: n(rng, p.furniture).div_ceil(2),
        objects_per_surface: p.objects_per_surface,
        clutter: [p.floor_clutter[0] / 2, p.floor_clutter[1] / 2],
        dark_chance: p.dark_chance,
        targets: false,
    };
    super::furniture::furnish(b, &mut floor, &f, rng);
}

/// One piece of furniture somewhere on the floor of a w x d x h room.
fn furniture(b: &mut Builder, w: f32, d: f32, h: f32, rng: &mut ChaCha8Rng) {
    let m = b.material(random_material(rng));
    let (x, z) = (r(rng, [0.2, (w - 0.2).max(0.21)]), r(rng, [0.2, (d - 0.2).max(0.21)]));
    let at = Pose::from_parts(Vector::new(x, 0.0, z), yaw(r(rng, [0.0, std::f32::consts::TAU])));
    match rng.random_range(0..4) {
        0 => {
            // Cabinet / box.
            let (sx, sy, sz) = (r(rng, [0.3, 1.6]), r(rng, [0.3, 1.9]), r(rng, [0.3, 0.9]));
            b.cuboid_in(at, Vector::new(-sx / 2.0, 0.0, -sz / 2.0), Vector::new(sx / 2.0, sy.min(h - 0.1), sz / 2.0), m);
        }
        1 => {
            // Table: top and four legs.
            let (sx, sz, top) = (r(rng, [0.6, 2.0]), r(rng, [0.5, 1.2]), r(rng, [0.65, 0.8]));
            b.cuboid_in(at, Vector::new(-sx / 2.0, top - 0.04, -sz / 2.0), Vector::new(sx / 2.0, top, sz / 2.0), m);
            for (i, j) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let c = Vector::new(i * (sx / 2.0 - 0.06), 0.0, j * (sz / 2.0 - 0.06));
                b.cuboid_in(at, c - Vector::new(0.03, 0.0, 0.03), c + Vector::new(0.03, top - 0.04, 0.03), m);
            }
        }
        2 => {
            // Shelf: sides, back, planks.
            let (sx, sy, sz) = (r(rng, [0.6, 1.8]), r(rng, [1.0, 2.2]).min(h - 0.1), r(rng, [0.25, 0.45]));
            b.cuboid_in(at, Vector::new(-sx / 2.0, 0.0, -sz / 2.0), Vector::new(-sx / 2.0 + 0.03, sy, sz / 2.0), m);
            b.cuboid_in(at, Vector::new(sx / 2.0 - 0.03, 0.0, -sz / 2.0), Vector::new(sx / 2.0, sy, sz / 2.0), m);
            b.cuboid_in(at, Vector::new(-sx / 2.0, 0.0, sz / 2.0 - 0.02), Vector::new(sx / 2.0, sy, sz / 2.0), m);
            let planks = rng.random_range(3..7);
            for k in 0..planks {
                let y = sy * k as f32 / (planks - 1) as f32;
                b.cuboid_in(at, Vector::new(-sx / 2.0, (y - 0.03).max(0.0), -sz / 2.0), Vector::new(sx / 2.0, y.max(0.03), sz / 2.0), m);
            }
        }
        _ => {
            // Pillar or barrel.
            let pillar = rng.random_bool(0.4);
            let (rad, ht) = if pillar { (r(rng, [0.1, 0.35]), h) } else { (r(rng, [0.15, 0.4]), r(rng, [0.4, 1.2])) };
            b.cylinder_in(at, Vector::ZERO, rad, ht, m);
        }
    }
}

fn corridor(b: &mut Builder, p: &CorridorParams, rng: &mut ChaCha8Rng) {
    let (w, len, h) = (r(rng, p.width_m), r(rng, p.length_m), r(rng, p.height_m));
    // Reuse the room builder for the shell (with doors along the long walls), no furniture.
    room(
        b,
        &RoomParams { width_m: [w, w], depth_m: [len, len], height_m: [h, h], doors: [1, 4], windows: [0, 2], furniture: [0, 0], ..RoomParams::default() },
        false,
        rng,
    );
    let steps = n(rng, p.steps);
    let (rise, run) = (r(rng, p.step_rise_m), r(rng, p.step_run_m));
    let start = r(rng, [len * 0.35, len * 0.6]);
    let m = b.material(random_material(rng));
    for k in 0..steps {
        let z0 = start + k as f32 * run;
        if z0 + run > len {
            break;
        }
        b.cuboid(Vector::new(0.0, 0.0, z0), Vector::new(w, (k + 1) as f32 * rise, len), m);
    }
    for _ in 0..n(rng, p.clutter) {
        let m = b.material(random_material(rng));
        let (sx, sy, sz) = (r(rng, [0.2, 0.6]), r(rng, [0.3, 1.2]), r(rng, [0.2, 0.8]));
        let side = if rng.random_bool(0.5) { 0.0 } else { w - sx };
        let z = r(rng, [0.5, start.max(0.6)]);
        b.cuboid(Vector::new(side, 0.0, z), Vector::new(side + sx, sy, z + sz), m);
    }
    b.region = (Vector::new(0.3, 0.0, 0.3), Vector::new(w - 0.3, 0.0, (start - 0.5).max(0.4)));
}

fn place_meshes(b: &mut Builder, items: &[MeshItem], meshes: &[Arc<super::mesh::Mesh>], rng: &mut ChaCha8Rng) {
    let (lo, hi) = b.region;
    for (item, mesh) in items.iter().zip(meshes) {
        for _ in 0..n(rng, item.count) {
            let s = r(rng, item.scale);
            let m = b.material(random_material(rng));
            let pos = Vector::new(r(rng, [lo.x, hi.x.max(lo.x + 0.01)]), r(rng, item.lift_m), r(rng, [lo.z, hi.z.max(lo.z + 0.01)]));
            let at = Pose::from_parts(pos, yaw(r(rng, item.yaw_deg).to_radians()));
            let shape = mesh.scaled_shape(s);
            b.targets.push(at * shape.compute_local_aabb().center());
            b.objects.push(Object { shape, world_from_object: at, material: m });
        }
    }
}
