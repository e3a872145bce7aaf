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

/// Linear colour to 8-bit gamma 2.2, the same bytes as [`to_srgb8_exact`] without a `powf`
/// per channel (a few per cent of a render): a table indexed by the value's exponent and top
/// mantissa bits gives the code at the start of the value's bin, and the bins are narrow
/// enough (1/128 relative) that at most one code step falls inside, checked against it.
pub fn to_srgb8(c: [f32; 3]) -> [u8; 3] {
    let t = srgb_table();
    c.map(|v| {
        // A NaN encodes to 0, as in the reference.
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        let bin = (v.to_bits() >> 16).saturating_sub(SRGB_FIRST_BIN) as usize;
        let code = t.code[bin.min(t.code.len() - 1)];
        code + (code < 255 && v >= t.steps[code as usize]) as u8
    })
}

/// Values below 2^-20 (bin of the bit pattern's top 16 bits) all encode to 0.
const SRGB_FIRST_BIN: u32 = (127 - 20) << 7;

struct SrgbTable {
    /// Code at the start of each bin, from 2^-20 to 1.
    code: Vec<u8>,
    /// `steps[k]`: the smallest value whose code is above k.
    steps: [f32; 255],
}

/// The reference encoding: `round(clamp(v)^(1/2.2) * 255)`.
pub fn to_srgb8_exact(v: f32) -> u8 {
    (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8
}

/// The steps are found by bisection over the bit patterns of [0, 1] (ordered like the values;
/// the encoding is monotone).
fn srgb_table() -> &'static SrgbTable {
    static TABLE: std::sync::OnceLock<SrgbTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let steps = std::array::from_fn(|k| {
            let code = k as u8 + 1;
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if to_srgb8_exact(f32::from_bits(mid)) >= code {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            f32::from_bits(lo)
        });
        let code = (SRGB_FIRST_BIN..=(1.0f32.to_bits() >> 16)).map(|b| to_srgb8_exact(f32::from_bits(b << 16))).collect();
        SrgbTable { code, steps }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_encoding_gives_the_reference_bytes() {
        let t = srgb_table();
        for (k, &s) in t.steps.iter().enumerate() {
            let below = f32::from_bits(s.to_bits() - 1);
            assert_eq!((to_srgb8_exact(below), to_srgb8_exact(s)), (k as u8, k as u8 + 1), "step {k} at {s}");
        }
        // At most one step inside each bin, so one comparison finds the code.
        for (b, &c) in t.code.iter().enumerate() {
            let last = f32::from_bits(((SRGB_FIRST_BIN + b as u32 + 1) << 16) - 1).min(1.0);
            assert!(u16::from(to_srgb8_exact(last)) <= u16::from(c) + 1, "bin {b}");
        }
        assert_eq!(to_srgb8_exact(f32::from_bits((SRGB_FIRST_BIN << 16) - 1)), 0);
        // Every 997th bit pattern of [0, 1], and the values around it.
        for bits in (0..=1.0f32.to_bits()).step_by(997) {
            let v = f32::from_bits(bits);
            assert_eq!(to_srgb8([v, -v, v * 1.5])[0], to_srgb8_exact(v), "{v}");
        }
        assert_eq!(to_srgb8([f32::NAN, -1.0, 7.0]), [0, 0, 255]);
    }
}
