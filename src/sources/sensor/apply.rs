//! Applying a sensor model to a frame: the holes (projector shadow, grazing angles, dark
//! and bright misses, dropout, the dead band), lateral and axial noise and the steps, each
//! drawn from (seed, source, frame id).

use super::SensorModel;
use crate::sources::frame::Frame;
use crate::util::seed::Stream;

/// Applies the model to a frame in place; the draws come from (seed, source, frame id).
pub fn apply(m: &SensorModel, f: &mut Frame, seed: u64) {
    let mut rng = Stream::new(seed, &[b"sensor", f.source.as_bytes(), f.id.as_bytes()]);
    let (w, h) = (f.width, f.height);
    // The angle of incidence is a property of the surface, so it is judged on the clean
    // depth: normals from laterally jittered neighbours are noise, and would miss slanted
    // floors and walls far below the angle.
    let mut hole = if m.grazing_max_deg < 90.0 { grazing_misses(f, m.grazing_max_deg, m.edge_step) } else { vec![false; w * h] };
    // The shadow is geometry too: what the projector cannot light follows from the true
    // surfaces. Cast from jittered depth, every background pixel the jitter puts beside a
    // foreground one is shadowed, and the unshadowed side of each edge turns into holes.
    if m.projector_baseline_m != 0.0 {
        projector_shadow(&f.depth_m, &f.valid, w, h, f.intrinsics.fx as f32, m.projector_baseline_m, &mut hole);
    }
    // The lateral noise is the sensor's: measurements, missing ones included, come from
    // displaced pixels, so the holes' borders come out as ragged as the depth edges.
    if m.lateral_px > 0.0 {
        lateral_noise(f, &mut hole, m.lateral_px, &mut rng);
    }
    let truth = f.depth_m.clone();
    let edges = depth_edges(&truth, &f.valid, w, h, m.edge_step);
    if m.flying_pixels > 0.0 {
        for i in 0..w * h {
            if let Some(j) = edges[i] {
                if rng.next_unit() < m.flying_pixels as f64 {
                    let t = rng.next_unit() as f32;
                    f.depth_m[i] = truth[i] + t * (truth[j] - truth[i]);
                }
            }
        }
    }
    if m.edge_holes_px > 0 {
        let r = m.edge_holes_px as isize;
        for (i, e) in edges.iter().enumerate() {
            if e.is_some() {
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                for yy in (y - r + 1).max(0)..(y + r).min(h as isize) {
                    for xx in (x - r + 1).max(0)..(x + r).min(w as isize) {
                        hole[yy as usize * w + xx as usize] = true;
                    }
                }
            }
        }
    }
    if let Some(rgb) = f.rgb.as_ref().filter(|_| m.needs_rgb()) {
        let patches = (m.miss_patch_px > 0).then(|| patch_field(w, h, m.miss_patch_px as usize, &mut rng));
        let linear = srgb_to_linear_table();
        for (i, c) in rgb.iter().enumerate() {
            let lum = 0.2126 * linear[c[0] as usize] + 0.7152 * linear[c[1] as usize] + 0.0722 * linear[c[2] as usize];
            let u = match &patches {
                Some(p) => p[i],
                None => rng.next_unit() as f32,
            };
            if (lum < m.dark_below && u < m.dark_miss) || (lum > m.bright_above && u < m.bright_miss) {
                hole[i] = true;
            }
        }
    }
    let first_dead = w - ((m.dead_band_px as usize * w + 320) / 640).min(w);
    let lines: Option<Vec<bool>> = (m.scan_lines > 0).then(|| {
        let mut keep = vec![false; h];
        for k in 0..m.scan_lines as usize {
            keep[((k as f64 + 0.5) * h as f64 / m.scan_lines as f64) as usize % h.max(1)] = true;
        }
        keep
    });
    for (i, (gone, &z)) in hole.iter_mut().zip(&f.depth_m).enumerate() {
        *gone |= z < m.range_m[0] || z > m.range_m[1] || lines.as_ref().is_some_and(|l| !l[i / w]) || i % w >= first_dead;
    }
    if m.hole_edge_passes > 0 {
        clear_hole_edges(&f.depth_m, &f.valid, w, h, m.edge_step, m.hole_edge_passes, &mut hole);
    }
    for (i, &missed) in hole.iter().enumerate() {
        if !f.valid[i] {
            continue;
        }
        let mut z = f.depth_m[i];
        let mut gone = missed;
        if m.dropout > 0.0 && rng.next_unit() < m.dropout as f64 {
            gone = true;
        }
        if !gone {
            let s = m.sigma_m(z);
            if s > 0.0 {
                z += s * gaussian(&mut rng);
            }
            if m.inverse_depth_step > 0.0 {
                z = 1.0 / ((1.0 / z / m.inverse_depth_step).round().max(1.0) * m.inverse_depth_step);
            }
            if m.depth_step_m > 0.0 {
                z = (z / m.depth_step_m).round() * m.depth_step_m;
            }
            gone = !(z > 0.0 && z.is_finite());
        }
        f.valid[i] = !gone;
        f.depth_m[i] = if gone { 0.0 } else { z };
    }
}

/// Pixels whose surface is seen at more than `max_deg` from its normal (normal from the
/// 4-neighbours; pixels on or beside a depth edge or a hole are not judged).
pub(super) fn grazing_misses(f: &Frame, max_deg: f32, edge_step: f32) -> Vec<bool> {
    let (w, h) = (f.width, f.height);
    let (z, valid) = (&f.depth_m, &f.valid);
    let edges = depth_edges(z, valid, w, h, edge_step);
    let mut miss = vec![false; w * h];
    let cos_min = max_deg.to_radians().cos();
    let k = f.intrinsics;
    let p = |x: usize, y: usize| -> [f32; 3] {
        let z = z[y * w + x];
        [((x as f64 - k.cx) / k.fx) as f32 * z, ((y as f64 - k.cy) / k.fy) as f32 * z, z]
    };
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let near = [i - 1, i + 1, i - w, i + w];
            if !valid[i] || near.iter().any(|&j| !valid[j] || edges[j].is_some()) || edges[i].is_some() {
                continue;
            }
            let (a, b, c, d) = (p(x + 1, y), p(x - 1, y), p(x, y + 1), p(x, y - 1));
            let du = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
            let dv = [c[0] - d[0], c[1] - d[1], c[2] - d[2]];
            let n = [du[1] * dv[2] - du[2] * dv[1], du[2] * dv[0] - du[0] * dv[2], du[0] * dv[1] - du[1] * dv[0]];
            let q = p(x, y);
            let dot = (n[0] * q[0] + n[1] * q[1] + n[2] * q[2]).abs();
            let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() * (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            miss[i] = norm > 0.0 && dot < cos_min * norm;
        }
    }
    miss
}

/// Each pixel takes the depth, validity and hole mark of the pixel a Gaussian step of
/// `sigma` pixels away, inside the frame.
pub(super) fn lateral_noise(f: &mut Frame, hole: &mut [bool], sigma: f32, rng: &mut Stream) {
    let (w, h) = (f.width as isize, f.height as isize);
    let (z, valid, missed) = (f.depth_m.clone(), f.valid.clone(), hole.to_vec());
    for y in 0..h {
        for x in 0..w {
            let sx = (x + (sigma * gaussian(rng)).round() as isize).clamp(0, w - 1);
            let sy = (y + (sigma * gaussian(rng)).round() as isize).clamp(0, h - 1);
            let (i, j) = ((y * w + x) as usize, (sy * w + sx) as usize);
            f.depth_m[i] = z[j];
            f.valid[i] = valid[j];
            hole[i] = missed[j];
        }
    }
}

/// 8-bit gamma-2.2 codes to linear values.
pub(super) fn srgb_to_linear_table() -> [f32; 256] {
    std::array::from_fn(|k| (k as f32 / 255.0).powf(2.2))
}

/// A random field, uniform in [0, 1) at every pixel and smooth over about `cell` pixels:
/// Gaussian draws on a grid every `cell` pixels, interpolated bilinearly, divided by the
/// interpolation's own standard deviation (so every pixel is standard normal again) and
/// mapped through the normal CDF.
pub(super) fn patch_field(w: usize, h: usize, cell: usize, rng: &mut Stream) -> Vec<f32> {
    let (gw, gh) = (w / cell + 2, h / cell + 2);
    let grid: Vec<f32> = (0..gw * gh).map(|_| gaussian(rng)).collect();
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let (gy, ty) = (y / cell, (y % cell) as f32 / cell as f32);
        for x in 0..w {
            let (gx, tx) = (x / cell, (x % cell) as f32 / cell as f32);
            let wts = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
            let at = [gy * gw + gx, gy * gw + gx + 1, (gy + 1) * gw + gx, (gy + 1) * gw + gx + 1];
            let g: f32 = wts.iter().zip(at).map(|(k, j)| k * grid[j]).sum();
            let sd = wts.iter().map(|k| k * k).sum::<f32>().sqrt();
            out.push(normal_cdf(g / sd));
        }
    }
    out
}

/// The standard normal CDF, from erf (Abramowitz and Stegun 7.1.26, error below 1.5e-7).
pub(super) fn normal_cdf(x: f32) -> f32 {
    let z = (x as f64).abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    (0.5 * (1.0 + erf.copysign(x as f64))) as f32
}

/// A standard normal draw (Box-Muller on two uniforms).
pub(super) fn gaussian(rng: &mut Stream) -> f32 {
    let u = 1.0 - rng.next_unit(); // (0, 1]
    let v = rng.next_unit();
    ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
}

/// For each pixel on a depth edge (a valid 4-neighbour differs by more than `step` of the
/// nearer depth), the neighbour across the largest step.
pub(super) fn depth_edges(z: &[f32], valid: &[bool], w: usize, h: usize, step: f32) -> Vec<Option<usize>> {
    let mut out = vec![None; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !valid[i] {
                continue;
            }
            let mut best: Option<(f32, usize)> = None;
            let mut look = |j: usize| {
                if valid[j] {
                    let rel = (z[j] - z[i]).abs() / z[i].min(z[j]);
                    if rel > step && best.is_none_or(|(r, _)| rel > r) {
                        best = Some((rel, j));
                    }
                }
            };
            if x > 0 {
                look(i - 1);
            }
            if x + 1 < w {
                look(i + 1);
            }
            if y > 0 {
                look(i - w);
            }
            if y + 1 < h {
                look(i + w);
            }
            out[i] = best.map(|(_, j)| j);
        }
    }
    out
}

/// Marks as holes, `passes` times over, the measured pixels on a depth edge (against a
/// measured 4-neighbour) with a hole or an unmeasured pixel among their 8 neighbours.
pub(super) fn clear_hole_edges(z: &[f32], valid: &[bool], w: usize, h: usize, step: f32, passes: u32, hole: &mut [bool]) {
    for _ in 0..passes {
        let seen: Vec<bool> = valid.iter().zip(hole.iter()).map(|(&v, &o)| v && !o).collect();
        let edges = depth_edges(z, &seen, w, h, step);
        let mut cleared = false;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if edges[i].is_none() {
                    continue;
                }
                if crate::util::any_neighbour(w, h, x, y, |j| !seen[j]) {
                    hole[i] = true;
                    cleared = true;
                }
            }
        }
        if !cleared {
            break;
        }
    }
}

/// Marks what a projector `baseline` metres along the camera's +x axis cannot light. In a
/// row, a point at column x and depth z is seen by the projector at column x - f b / z
/// (rectified geometry, f in pixels); scanning from the projector's side, a point whose
/// projector column is not smaller than every column seen before it is hidden behind them.
pub(super) fn projector_shadow(z: &[f32], valid: &[bool], w: usize, h: usize, f: f32, baseline: f32, hole: &mut [bool]) {
    let fb = f * baseline.abs();
    for y in 0..h {
        let row = y * w;
        if baseline > 0.0 {
            let mut min_seen = f32::INFINITY;
            for x in (0..w).rev() {
                let i = row + x;
                if valid[i] {
                    let up = x as f32 - fb / z[i];
                    if up >= min_seen {
                        hole[i] = true;
                    } else {
                        min_seen = up;
                    }
                }
            }
        } else {
            let mut max_seen = f32::NEG_INFINITY;
            for x in 0..w {
                let i = row + x;
                if valid[i] {
                    let up = x as f32 + fb / z[i];
                    if up <= max_seen {
                        hole[i] = true;
                    } else {
                        max_seen = up;
                    }
                }
            }
        }
    }
}
