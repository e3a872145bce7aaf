//! The outdoor generator: a street or plaza of box buildings, poles and cars on flat ground.

use parry3d::math::{Pose, Rot3, Vector};
use parry3d::shape::SharedShape;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::builder::{n, r, random_material, yaw, Builder};
use super::scene_file::{StreetLayout, StreetParams};
use super::shade::{Material, Pattern};
use super::world::Object;

/// Flat ground of half-width `half` around the origin.
pub(super) fn ground(b: &mut Builder, half: f32, rng: &mut ChaCha8Rng) {
    let m = b.material(Material::new([r(rng, [0.3, 0.5]), r(rng, [0.3, 0.45]), r(rng, [0.25, 0.4])], Pattern::Noise { scale_m: 2.0 }));
    b.cuboid(Vector::new(-half, -0.5, -half), Vector::new(half, 0.0, half), m);
}

fn car(b: &mut Builder, at: Pose, rng: &mut ChaCha8Rng) {
    let body = b.material(Material::new([r(rng, [0.05, 0.9]), r(rng, [0.05, 0.9]), r(rng, [0.05, 0.9])], Pattern::Solid));
    let dark = b.material(Material::new([0.08, 0.08, 0.1], Pattern::Solid));
    let (l, w) = (r(rng, [3.8, 4.8]), r(rng, [1.6, 1.9]));
    b.cuboid_in(at, Vector::new(-w / 2.0, 0.3, -l / 2.0), Vector::new(w / 2.0, 1.0, l / 2.0), body);
    b.cuboid_in(at, Vector::new(-w / 2.0 + 0.1, 1.0, -l / 4.0), Vector::new(w / 2.0 - 0.1, r(rng, [1.4, 1.6]), l / 4.0), dark);
    // Wheels: Y-aligned cylinders turned onto the x axis.
    let wheel = at * Pose::from_rotation(Rot3::from_rotation_z(std::f32::consts::FRAC_PI_2));
    for (x, z) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let c = Vector::new(0.35, -x * (w / 2.0 - 0.1), z * (l / 2.0 - 0.7));
        b.objects.push(Object { shape: SharedShape::cylinder(0.12, 0.33), world_from_object: wheel * Pose::from_translation(c), material: dark });
    }
}

/// A street (a road between rows of buildings) or a plaza, with poles and cars.
pub(super) fn street(b: &mut Builder, p: &StreetParams, rng: &mut ChaCha8Rng) {
    ground(b, 400.0, rng);
    let road = r(rng, p.road_width_m);
    let asphalt = b.material(Material::new([0.2, 0.2, 0.22], Pattern::Stripes { period_m: 3.0 }));
    let plaza = p.layout == StreetLayout::Plaza;
    let extent = if plaza { road * 1.5 } else { 150.0 };
    b.cuboid(Vector::new(-road / 2.0, 0.0, -extent), Vector::new(road / 2.0, 0.01, extent), asphalt);
    let sides: Vec<(Pose, f32)> = if plaza {
        (0..4).map(|k| (Pose::from_parts(Vector::ZERO, yaw(k as f32 * std::f32::consts::FRAC_PI_2)), road * 1.5)).collect()
    } else {
        vec![(Pose::IDENTITY, road / 2.0 + 2.5), (Pose::from_rotation(yaw(std::f32::consts::PI)), road / 2.0 + 2.5)]
    };
    for (frame, offset) in &sides {
        let mut z = -extent;
        for _ in 0..n(rng, p.buildings_per_side) * if plaza { 1 } else { 3 } {
            let (wz, dx, hy) = (r(rng, [6.0, 25.0]), r(rng, [8.0, 20.0]), r(rng, p.building_height_m));
            let gap = r(rng, [0.0, 6.0]);
            if z + wz > extent {
                break;
            }
            let m = b.material(random_material(rng));
            let x0 = offset + r(rng, [0.0, 3.0]);
            b.cuboid_in(*frame, Vector::new(x0, 0.0, z), Vector::new(x0 + dx, hy, z + wz), m);
            z += wz + gap;
        }
    }
    let pole = b.material(Material::new([0.35, 0.35, 0.38], Pattern::Solid));
    for _ in 0..n(rng, p.poles) {
        let x = if rng.random_bool(0.5) { road / 2.0 + 0.5 } else { -road / 2.0 - 0.5 };
        let z = r(rng, [-40.0, 40.0]);
        b.cylinder_in(Pose::IDENTITY, Vector::new(x, 0.0, z), 0.08, r(rng, [3.0, 8.0]), pole);
    }
    for _ in 0..n(rng, p.cars) {
        let x = r(rng, [-road / 2.0 + 1.2, road / 2.0 - 1.2]);
        let z = r(rng, [-40.0, 40.0]);
        let heading = if rng.random_bool(0.8) { 0.0 } else { r(rng, [0.0, std::f32::consts::TAU]) };
        car(b, Pose::from_parts(Vector::new(x, 0.0, z), yaw(heading)), rng);
    }
    b.region = (Vector::new(-road / 2.0 + 0.5, 0.0, -30.0), Vector::new(road / 2.0 - 0.5, 0.0, 30.0));
}
