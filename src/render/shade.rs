//! Simple shading so renders look like scenes, not masks: albedo with a procedural
//! pattern, one or two directional lights plus ambient, a sky gradient for misses.

use parry3d::math::Vector;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    Checker { period_m: f32 },
    Stripes { period_m: f32 },
    Noise { scale_m: f32 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    pub albedo: [f32; 3],
    pub pattern: Pattern,
}

impl Material {
    pub fn new(albedo: [f32; 3], pattern: Pattern) -> Self {
        Self { albedo, pattern }
    }

    /// Albedo at a world point (patterns are solid textures, so no UVs are needed).
    pub fn albedo_at(&self, p: Vector) -> [f32; 3] {
        let k = match self.pattern {
            Pattern::Solid => 1.0,
            Pattern::Checker { period_m } => {
                let c = (p / period_m).floor();
                if (c.x + c.y + c.z).rem_euclid(2.0) < 1.0 {
                    1.0
                } else {
                    0.6
                }
            }
            Pattern::Stripes { period_m } => {
                if ((p.x + p.z) / period_m).rem_euclid(1.0) < 0.5 {
                    1.0
                } else {
                    0.75
                }
            }
            Pattern::Noise { scale_m } => 0.75 + 0.25 * value_noise(p / scale_m),
        };
        self.albedo.map(|a| a * k)
    }
}

/// Smooth value noise in [0, 1] from a lattice hash.
fn value_noise(p: Vector) -> f32 {
    let f = p.floor();
    let t = p - f;
    let s = t * t * (Vector::splat(3.0) - 2.0 * t);
    let h = |dx: f32, dy: f32, dz: f32| {
        let q = f + Vector::new(dx, dy, dz);
        let mut x =
            (q.x as i32 as u32).wrapping_mul(0x8da6_b343) ^ (q.y as i32 as u32).wrapping_mul(0xd816_3841) ^ (q.z as i32 as u32).wrapping_mul(0xcb1a_b31f);
        x ^= x >> 13;
        x = x.wrapping_mul(0x5bd1_e995);
        (x >> 8) as f32 / (1u32 << 24) as f32
    };
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(h(0.0, 0.0, 0.0), h(1.0, 0.0, 0.0), s.x);
    let x10 = lerp(h(0.0, 1.0, 0.0), h(1.0, 1.0, 0.0), s.x);
    let x01 = lerp(h(0.0, 0.0, 1.0), h(1.0, 0.0, 1.0), s.x);
    let x11 = lerp(h(0.0, 1.0, 1.0), h(1.0, 1.0, 1.0), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Render settings of a scene file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderParams {
    /// Depth written where a ray hits nothing (sky), metres; recorded as `depth_far`.
    pub far_m: f32,
    /// Colour rays per pixel (jittered); depth, normals and ids always come from the
    /// pixel-centre ray, so depth stays exact.
    pub samples_per_pixel: usize,
    /// Directional lights (1 or 2), with random directions from above.
    pub lights: usize,
    pub ambient: f32,
    /// Also write `<n>-normal.png` and `<n>-id.png`.
    pub write_normals: bool,
    pub write_ids: bool,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self { far_m: 1000.0, samples_per_pixel: 1, lights: 2, ambient: 0.3, write_normals: false, write_ids: false }
    }
}

/// Lights of one frame.
#[derive(Clone, Debug)]
pub struct Lighting {
    /// (direction towards the light, intensity).
    pub lights: Vec<(Vector, f32)>,
    pub ambient: f32,
}

impl Lighting {
    pub fn shade(&self, albedo: [f32; 3], normal: Vector) -> [f32; 3] {
        let diffuse: f32 = self.lights.iter().map(|(l, i)| i * normal.dot(*l).max(0.0)).sum();
        albedo.map(|a| a * (self.ambient + diffuse))
    }

    pub fn sky(dir: Vector) -> [f32; 3] {
        let t = (dir.normalize_or_zero().y * 0.5 + 0.5).clamp(0.0, 1.0);
        [0.85 - 0.4 * t, 0.9 - 0.25 * t, 1.0 - 0.05 * t]
    }
}

pub fn to_srgb8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8)
}
