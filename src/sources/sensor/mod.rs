//! Sensor models: what a depth camera does to a perfect depth map. A build applies one per
//! source (`sensor = "kinect-v1"` in its `[[sources]]` table) to the frames as they are
//! read, so clean renders and clean synthetic datasets show the holes, noise and steps of
//! the maps users will feed the networks. Every draw comes from (dataset seed, source,
//! frame id), so a frame's corrupted depth is as reproducible as the frame.
//!
//! The effects, in the order they are applied (each off at its neutral value): first what
//! the true surfaces decide, grazing-angle misses and the projector's shadow (structured
//! light and active stereo see only what the projector lights); then lateral noise, which
//! moves depths and misses alike; flying pixels at depth edges (time of flight mixes the
//! two surfaces), a hole band along depth edges, dark and bright (specular) misses, range
//! limits, scan lines, a dead band of columns at the right edge; then the depth steps that
//! touch a hole are cleared (a matcher's window over a step and a hole finds no match);
//! last dropout, depth-dependent noise, disparity and linear quantisation.
//! The presets and the facts behind them are in docs/sensors.md.

use serde::{Deserialize, Serialize};

use super::frame::{Frame, FrameError};
use super::{FrameRef, Source, SourceError};

mod apply;
pub use apply::apply;

/// Every parameter of a sensor model; a preset is one such set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorModel {
    /// The preset the parameters started from (reports only).
    pub preset: String,
    /// Depth outside [near, far] metres is not measured.
    pub range_m: [f32; 2],
    /// Projector-to-camera baseline along the camera's +x axis, metres (negative: to the
    /// left); what the projector cannot light is a hole. 0 = no projector shadow.
    pub projector_baseline_m: f32,
    /// Lateral noise, pixels (sigma): each pixel reads the depth of a neighbour displaced by
    /// a Gaussian draw, so depth edges come out ragged as a real sensor's. 0 = off.
    pub lateral_px: f32,
    /// Relative depth step between neighbours (|dz| / z) that marks a depth edge.
    pub edge_step: f32,
    /// Depth-edge pixels (on both sides of the step) and those less than this many pixels
    /// from one become holes (1 = the edge pixels only; 0 = none).
    pub edge_holes_px: u32,
    /// Chance that an edge pixel takes a depth between its two surfaces (time-of-flight
    /// mixed pixels).
    pub flying_pixels: f32,
    /// Surfaces seen at a larger angle of incidence than this (degrees) are not measured
    /// (90 = every surface).
    pub grazing_max_deg: f32,
    /// Pixels darker than this linear luminance (0-1, the 8-bit colour decoded with gamma
    /// 2.2: reflected light is linear in it) are missed with `dark_miss` chance (black
    /// surfaces return too little light). Needs the colour image; 0 = off.
    pub dark_below: f32,
    pub dark_miss: f32,
    /// Pixels brighter than this linear luminance are missed with `bright_miss` chance
    /// (specular highlights saturate the sensor). 1 = off.
    pub bright_above: f32,
    pub bright_miss: f32,
    /// Dark and bright misses come in patches about this many pixels across: one smooth
    /// random field decides them, so a black surface loses whole patches where the matcher
    /// found too little pattern, not every other pixel. 0 = each pixel on its own.
    #[serde(default)]
    pub miss_patch_px: u32,
    /// Axial noise sigma = c0 + c1 z + c2 z^2 metres (z in metres), Gaussian.
    pub noise_m: [f32; 3],
    /// Inverse depth is quantised to steps of this many 1/m, so depth steps grow with z^2
    /// (a disparity sensor: step = z^2 * this). 0 = off.
    pub inverse_depth_step: f32,
    /// Depth is stored in steps of this many metres (0.001 for millimetre PNGs). 0 = off.
    pub depth_step_m: f32,
    /// Keep only this many evenly spaced image rows (a scanning lidar's lines). 0 = all.
    pub scan_lines: u32,
    /// Chance that any other pixel is missed.
    pub dropout: f32,
    /// Columns at the image's right edge without depth, counted at a 640-pixel width and
    /// scaled to the frame's (the Kinect v1 leaves its last 8 columns empty: the matching
    /// window runs off the pattern there). 0 = none.
    #[serde(default)]
    pub dead_band_px: u32,
    /// Edge pixels touching a hole (8-neighbours) become holes, this many times over: a
    /// matching window that spans a depth step beside an unlit or unmatched region finds no
    /// match, so a structured-light sensor's holes end where the surfaces are smooth, not on
    /// a step. 0 = off.
    #[serde(default)]
    pub hole_edge_passes: u32,
}

impl SensorModel {
    /// A perfect sensor: every frame as it is.
    pub fn none() -> Self {
        Self {
            preset: "none".into(),
            range_m: [0.0, 1.0e9],
            projector_baseline_m: 0.0,
            lateral_px: 0.0,
            edge_step: 0.05,
            edge_holes_px: 0,
            flying_pixels: 0.0,
            grazing_max_deg: 90.0,
            dark_below: 0.0,
            dark_miss: 0.0,
            bright_above: 1.0,
            bright_miss: 0.0,
            miss_patch_px: 0,
            noise_m: [0.0; 3],
            inverse_depth_step: 0.0,
            depth_step_m: 0.0,
            scan_lines: 0,
            dropout: 0.0,
            dead_band_px: 0,
            hole_edge_passes: 0,
        }
    }

    /// The named presets (docs/sensors.md gives the facts each is based on).
    pub const PRESETS: [&'static str; 5] = ["none", "kinect-v1", "kinect-v2", "realsense-d435", "lidar"];

    pub fn preset(name: &str) -> Option<Self> {
        let base = Self { preset: name.to_string(), ..Self::none() };
        Some(match name {
            "none" => Self::none(),
            // Structured light: 7.5 cm projector baseline, 0.8-5 m, disparity in 1/8 pixel
            // at f = 580 px (step 0.125 / (580 * 0.075) = 2.87e-3 / m), axial noise of
            // Nguyen et al. 2012, 0.0012 + 0.0019 (z - 0.4)^2, and their 0.8 px lateral
            // noise; millimetre PNGs.
            "kinect-v1" => Self {
                range_m: [0.8, 5.0],
                projector_baseline_m: 0.075,
                lateral_px: 0.8,
                grazing_max_deg: 75.0,
                dark_below: 0.03,
                dark_miss: 0.5,
                bright_above: 0.95,
                bright_miss: 0.5,
                miss_patch_px: 8,
                noise_m: [0.001504, -0.00152, 0.0019],
                inverse_depth_step: 0.002_873_563_2, // 0.125 / (580 * 0.075)
                depth_step_m: 0.001,
                dropout: 0.002,
                dead_band_px: 8,
                ..base
            },
            // Time of flight: 0.5-4.5 m, flying pixels at edges, misses on dark (low IR
            // reflectance) and grazing surfaces, noise of a few millimetres.
            "kinect-v2" => Self {
                range_m: [0.5, 4.5],
                flying_pixels: 0.5,
                grazing_max_deg: 80.0,
                dark_below: 0.04,
                dark_miss: 0.7,
                noise_m: [0.0015, 0.0, 0.0005],
                depth_step_m: 0.001,
                dropout: 0.001,
                ..base
            },
            // Active IR stereo: 50 mm baseline, 0.3-10 m, 0.08 px subpixel at f = 640 px
            // (RMS z^2 * 0.08 / (640 * 0.05) = 2.5e-3 z^2), holes beside edges; depth in mm.
            "realsense-d435" => Self {
                range_m: [0.3, 10.0],
                projector_baseline_m: 0.05,
                edge_holes_px: 2,
                grazing_max_deg: 78.0,
                noise_m: [0.0, 0.0, 0.0025],
                depth_step_m: 0.001,
                dropout: 0.005,
                ..base
            },
            // A 64-line spinning lidar: 1-120 m, +-2 cm, every surface it sweeps measured,
            // no colour dependence; the lines are the gaps.
            "lidar" => Self { range_m: [1.0, 120.0], noise_m: [0.02, 0.0, 0.0], depth_step_m: 0.002, scan_lines: 64, ..base },
            _ => return None,
        })
    }

    fn validate(&self) -> Result<(), String> {
        let p = &self.preset;
        if !(self.range_m[0] >= 0.0 && self.range_m[0] < self.range_m[1]) {
            return Err(format!("sensor '{p}': range_m {:?} must satisfy 0 <= near < far", self.range_m));
        }
        for (name, v) in [("flying_pixels", self.flying_pixels), ("dark_miss", self.dark_miss), ("bright_miss", self.bright_miss), ("dropout", self.dropout)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("sensor '{p}': {name} {v} is not a probability"));
            }
        }
        if !(self.grazing_max_deg > 0.0 && self.grazing_max_deg <= 90.0) {
            return Err(format!("sensor '{p}': grazing_max_deg {} is not in (0, 90]", self.grazing_max_deg));
        }
        if !(self.edge_step > 0.0) || self.inverse_depth_step < 0.0 || self.depth_step_m < 0.0 || self.noise_m.iter().any(|c| !c.is_finite()) {
            return Err(format!("sensor '{p}': edge_step must be positive, steps non-negative, noise_m finite"));
        }
        Ok(())
    }

    pub fn is_none(&self) -> bool {
        *self == Self { preset: self.preset.clone(), ..Self::none() }
    }

    /// Whether the model reads the colour image (dark and bright misses).
    pub fn needs_rgb(&self) -> bool {
        (self.dark_below > 0.0 && self.dark_miss > 0.0) || (self.bright_above < 1.0 && self.bright_miss > 0.0)
    }

    /// Axial noise sigma at depth z, metres (never negative).
    pub fn sigma_m(&self, z: f32) -> f32 {
        let [c0, c1, c2] = self.noise_m;
        (c0 + c1 * z + c2 * z * z).max(0.0)
    }
}

/// A `sensor` key of a `[[sources]]` table: a preset name, or a table with `preset` and
/// any parameters to change (`sensor = { preset = "kinect-v1", range_m = [0.5, 3.0] }`).
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSpec(pub SensorModel);

impl Default for SensorSpec {
    fn default() -> Self {
        Self(SensorModel::none())
    }
}

impl SensorSpec {
    pub fn parse(value: toml::Value) -> Result<Self, String> {
        let unknown = |name: &str| format!("unknown sensor preset '{name}' (presets: {})", SensorModel::PRESETS.join(", "));
        let model = match value {
            toml::Value::String(name) => SensorModel::preset(&name).ok_or_else(|| unknown(&name))?,
            toml::Value::Table(mut t) => {
                let name = match t.remove("preset") {
                    Some(toml::Value::String(s)) => s,
                    None => "none".to_string(),
                    Some(_) => return Err("sensor.preset must be a preset name".into()),
                };
                let base = SensorModel::preset(&name).ok_or_else(|| unknown(&name))?;
                let mut full = toml::Table::try_from(&base).expect("a sensor model is a table");
                full.extend(t);
                toml::Value::Table(full).try_into().map_err(|e: toml::de::Error| format!("bad sensor ({})", e.message().trim()))?
            }
            _ => return Err("sensor must be a preset name or a table".into()),
        };
        model.validate()?;
        Ok(Self(model))
    }
}

impl Serialize for SensorSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        // The full model, so a store's recorded config says exactly what was applied.
        self.0.serialize(s)
    }
}

/// A source seen through a sensor model.
pub struct SensorSource {
    inner: Box<dyn Source>,
    model: SensorModel,
    seed: u64,
}

/// `source` as it is, or seen through `model` when the model does anything.
pub fn wrap(source: Box<dyn Source>, model: &SensorModel, seed: u64) -> Box<dyn Source> {
    if model.is_none() {
        source
    } else {
        Box::new(SensorSource { inner: source, model: model.clone(), seed })
    }
}

impl Source for SensorSource {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        self.inner.list_counting(seen)
    }
    fn looks_for(&self) -> Option<(std::path::PathBuf, String)> {
        self.inner.looks_for()
    }
    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let mut f = self.inner.read(frame, with_rgb || self.model.needs_rgb())?;
        apply(&self.model, &mut f, self.seed);
        if !with_rgb {
            f.rgb = None;
        }
        if !f.valid.iter().any(|&v| v) {
            let at = if frame.path.as_os_str().is_empty() { std::path::PathBuf::from(format!("{}/{}", self.name(), frame.id)) } else { frame.path.clone() };
            return Err(FrameError::new(at, format!("no valid pixel left by sensor '{}'", self.model.preset)));
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::apply::*;
    use super::*;
    use crate::geometry::camera::Intrinsics;
    use crate::util::seed::Stream;

    fn frame(w: usize, h: usize, depth: impl Fn(usize, usize) -> f32, fx: f64) -> Frame {
        let d: Vec<f32> = (0..w * h).map(|i| depth(i % w, i / w)).collect();
        let k = Intrinsics { fx, fy: fx, cx: w as f64 / 2.0 - 0.5, cy: h as f64 / 2.0 - 0.5 };
        Frame::from_depth("test", "f0", w, h, d, k, 0.0, 1e6, std::path::Path::new("t")).unwrap()
    }

    fn only(edit: impl FnOnce(&mut SensorModel)) -> SensorModel {
        let mut m = SensorModel::none();
        edit(&mut m);
        m
    }

    #[test]
    fn the_projector_shadow_has_the_width_of_the_disparity_step() {
        // Background at 3 m, a foreground strip at 1 m over columns 100..150, f = 500 px,
        // baseline 7.5 cm: the shadow is f b (1/1 - 1/3) = 25 px wide, left of the strip.
        let mut f = frame(300, 4, |x, _| if (100..150).contains(&x) { 1.0 } else { 3.0 }, 500.0);
        apply(&only(|m| m.projector_baseline_m = 0.075), &mut f, 0);
        let holes: Vec<usize> = (0..300).filter(|&x| !f.valid[x]).collect();
        assert_eq!(holes, (75..100).collect::<Vec<_>>());
        // The projector on the other side: the shadow moves to the strip's right.
        let mut f = frame(300, 4, |x, _| if (100..150).contains(&x) { 1.0 } else { 3.0 }, 500.0);
        apply(&only(|m| m.projector_baseline_m = -0.075), &mut f, 0);
        assert_eq!((0..300).filter(|&x| !f.valid[x]).collect::<Vec<_>>(), (150..175).collect::<Vec<_>>());
    }

    #[test]
    fn hole_edge_passes_clear_the_steps_beside_holes_one_pixel_per_pass() {
        // Background at 3 m, a block at 1 m over columns 4..8, and no depth in column 3 of
        // rows 0..4. Above row 4 the block's left column faces the hole, not a step. Pass 1
        // clears the step's two pixels in row 4 (they touch the hole, one diagonally); each
        // further pass creeps one row down the step. The block's right edge, away from any
        // hole, stays.
        let depth = |x: usize, y: usize| {
            if x == 3 && y < 4 {
                0.0
            } else if (4..8).contains(&x) {
                1.0
            } else {
                3.0
            }
        };
        let cleared = |passes: u32| {
            let mut f = frame(12, 8, depth, 500.0);
            let before = f.valid.clone();
            apply(&only(|m| m.hole_edge_passes = passes), &mut f, 0);
            let mut c: Vec<(usize, usize)> = (0..96).filter(|&i| before[i] && !f.valid[i]).map(|i| (i % 12, i / 12)).collect();
            c.sort();
            c
        };
        assert_eq!(cleared(1), vec![(3, 4), (4, 4)]);
        assert_eq!(cleared(2), vec![(3, 4), (3, 5), (4, 4), (4, 5)]);
        // Enough passes clear the whole left step and nothing else; the statistic the pass
        // count is tuned by, edge pixels beside a hole, is then zero.
        let all = cleared(20);
        assert_eq!(all, (3..5).flat_map(|x| (4..8).map(move |y| (x, y))).collect::<Vec<_>>());
        let mut f = frame(12, 8, depth, 500.0);
        apply(&only(|m| m.hole_edge_passes = 20), &mut f, 0);
        let s = crate::workflows::stats::frame_stats(&f);
        assert!(s.edges > 0.0 && s.edges_at_holes == 0.0, "{s:?}");
    }

    #[test]
    fn the_shadow_falls_on_one_side_of_an_edge_under_lateral_noise() {
        // The strip above through 0.8 px lateral noise. The shadow is cast by the true
        // surfaces and then read through the noise: still about 25 px a row, left of the
        // strip, and the strip's right side keeps its step between two measured surfaces in
        // every row, with no hole beside it. Cast from the jittered depth, it also shadowed
        // background pixels the noise put beside the strip's right side (10 holes in 40 rows).
        let (w, h) = (300, 40);
        let mut f = frame(w, h, |x, _| if (100..150).contains(&x) { 1.0 } else { 3.0 }, 500.0);
        apply(&only(|m| (m.projector_baseline_m, m.lateral_px) = (0.075, 0.8)), &mut f, 3);
        let holes = |cols: std::ops::Range<usize>| (0..h).flat_map(|y| cols.clone().map(move |x| y * w + x)).filter(|&i| !f.valid[i]).count();
        let per_row = holes(0..w) as f64 / h as f64;
        assert!((per_row - 25.0).abs() < 1.0, "{per_row} holes a row");
        assert_eq!(holes(110..w), 0);
        let kept = (0..h)
            .filter(|&y| (140..160).any(|x| f.valid[y * w + x] && f.valid[y * w + x + 1] && f.depth_m[y * w + x + 1] - f.depth_m[y * w + x] > 1.0))
            .count();
        assert_eq!(kept, h);
    }

    #[test]
    fn range_limits_and_scan_lines_remove_exactly_their_pixels() {
        let mut f = frame(10, 10, |x, _| 0.5 + x as f32, 10.0);
        apply(&only(|m| m.range_m = [1.0, 5.0]), &mut f, 0);
        for x in 0..10 {
            assert_eq!(f.valid[x], (1.0..=5.0).contains(&(0.5 + x as f32)), "column {x}");
        }
        let mut f = frame(8, 100, |_, _| 2.0, 10.0);
        apply(&only(|m| m.scan_lines = 4), &mut f, 0);
        let rows: Vec<usize> = (0..100).filter(|&y| f.valid[y * 8]).collect();
        assert_eq!(rows, vec![12, 37, 62, 87]);
    }

    #[test]
    fn noise_has_the_modelled_sigma_and_quantisation_its_grid() {
        let kinect = SensorModel::preset("kinect-v1").unwrap();
        // Nguyen et al.'s sigma at 2 m: 0.0012 + 0.0019 * 1.6^2.
        assert!((kinect.sigma_m(2.0) - (0.0012 + 0.0019 * 2.56)).abs() < 1e-6);
        let mut f = frame(200, 200, |_, _| 2.0, 150.0);
        apply(&only(|m| m.noise_m = kinect.noise_m), &mut f, 7);
        let n = f.depth_m.len() as f64;
        let mean = f.depth_m.iter().map(|&z| z as f64).sum::<f64>() / n;
        let sd = (f.depth_m.iter().map(|&z| (z as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 2.0).abs() < 1e-3, "{mean}");
        assert!((sd / kinect.sigma_m(2.0) as f64 - 1.0).abs() < 0.02, "{sd}");
        // Inverse-depth steps: every depth is 1 / (k q); at 3 m the step is q z^2.
        let q = kinect.inverse_depth_step;
        let mut f = frame(50, 1, |x, _| 3.0 + 0.001 * x as f32, 40.0);
        apply(&only(|m| m.inverse_depth_step = q), &mut f, 0);
        for &z in &f.depth_m {
            let k = 1.0 / (z * q);
            assert!((k - k.round()).abs() < 1e-3, "{z}");
        }
        let levels: std::collections::BTreeSet<u32> = f.depth_m.iter().map(|z| z.to_bits()).collect();
        let expected = (0.05 / (q * 9.0)).round() as usize;
        assert!(levels.len().abs_diff(expected) <= 1, "{} levels, expected about {expected}", levels.len());
    }

    #[test]
    fn grazing_surfaces_are_missed_beyond_the_angle() {
        // A plane z = 2 + t x_world seen head on: incidence at the centre is atan(t).
        for (tilt_deg, kept) in [(50.0f32, true), (70.0, false)] {
            let t = tilt_deg.to_radians().tan();
            let fx = 400.0;
            // Planar depth of the plane z = 2 + t x: z = 2 / (1 - t (u - cx) / fx).
            let mut f = frame(21, 21, |x, _| 2.0 / (1.0 - t * (x as f32 - 10.0) / fx as f32), fx);
            apply(&only(|m| m.grazing_max_deg = 60.0), &mut f, 0);
            assert_eq!(f.valid[10 * 21 + 10], kept, "tilt {tilt_deg}");
        }
    }

    #[test]
    fn lateral_noise_does_not_make_surfaces_grazing() {
        // The 50-degree plane above, read through 0.8 px lateral noise: its angle is still 50
        // degrees, so a 60-degree limit misses none of it (normals from the jittered depth
        // would put most pixels past 60).
        let (t, fx) = (50f32.to_radians().tan(), 400.0);
        let mut f = frame(41, 41, |x, _| 2.0 / (1.0 - t * (x as f32 - 20.0) / fx as f32), fx);
        apply(&only(|m| (m.grazing_max_deg, m.lateral_px) = (60.0, 0.8)), &mut f, 5);
        assert_eq!(f.valid.iter().filter(|&&v| !v).count(), 0);
        let mut g = frame(41, 41, |x, _| 2.0 / (1.0 - t * (x as f32 - 20.0) / fx as f32), fx);
        apply(&only(|m| (m.grazing_max_deg, m.lateral_px) = (45.0, 0.8)), &mut g, 5);
        assert!(g.valid[41 + 1..41 * 40 - 1].iter().filter(|&&v| v).count() < 41 * 3, "a 45-degree limit misses the plane");
    }

    #[test]
    fn flying_pixels_lie_between_the_two_surfaces_and_the_draws_are_reproducible() {
        let step = |x: usize, _| if x < 20 { 1.0 } else { 4.0 };
        let mut f = frame(40, 30, step, 30.0);
        let m = only(|m| m.flying_pixels = 1.0);
        apply(&m, &mut f, 3);
        for y in 0..30 {
            for x in [19, 20] {
                let z = f.depth_m[y * 40 + x];
                assert!((1.0..=4.0).contains(&z), "{z}");
            }
            assert!(f.depth_m[y * 40 + 19] != 1.0 || f.depth_m[y * 40 + 20] != 4.0);
            assert_eq!(f.depth_m[y * 40 + 5], 1.0);
        }
        let mut again = frame(40, 30, step, 30.0);
        apply(&m, &mut again, 3);
        assert_eq!(f.depth_m, again.depth_m);
        let mut other = frame(40, 30, step, 30.0);
        other.id = "f1".into();
        apply(&m, &mut other, 3);
        assert_ne!(f.depth_m, other.depth_m);
    }

    #[test]
    fn lateral_noise_moves_values_not_levels() {
        // Two planes: every pixel keeps one of the two depths, the step's pixels change
        // side about as often as a 0.8 px draw crosses half a pixel, far pixels never.
        let mut f = frame(40, 40, |x, _| if x < 20 { 1.0 } else { 2.0 }, 30.0);
        apply(&only(|m| m.lateral_px = 0.8), &mut f, 1);
        assert!(f.depth_m.iter().all(|&z| z == 1.0 || z == 2.0));
        let moved = |x: usize| (0..40).filter(|&y| f.depth_m[y * 40 + x] != if x < 20 { 1.0 } else { 2.0 }).count();
        // P(round(0.8 N) >= 1) = P(N >= 0.625) = 0.266 for the pixel beside the step.
        assert!((5..=17).contains(&moved(19)) && (5..=17).contains(&moved(20)), "{} {}", moved(19), moved(20));
        assert_eq!(moved(5) + moved(35), 0);
    }

    #[test]
    fn dark_pixels_are_missed_only_with_a_colour_image() {
        let mut f = frame(10, 10, |_, _| 2.0, 10.0);
        f.rgb = Some((0..100).map(|i| if i < 50 { [0, 0, 0] } else { [128, 128, 128] }).collect());
        apply(&only(|m| (m.dark_below, m.dark_miss) = (0.05, 1.0)), &mut f, 0);
        assert_eq!(f.valid.iter().filter(|&&v| !v).count(), 50);
        assert!(f.valid[50..].iter().all(|&v| v));
    }

    #[test]
    fn the_dead_band_is_eight_columns_at_640_pixels_and_scales_with_the_width() {
        for (w, band) in [(640, 8), (320, 4), (512, 6)] {
            let mut f = frame(w, 4, |_, _| 2.0, 60.0);
            apply(&only(|m| m.dead_band_px = 8), &mut f, 0);
            for y in 0..4 {
                let row = &f.valid[y * w..(y + 1) * w];
                assert!(row[..w - band].iter().all(|&v| v) && row[w - band..].iter().all(|&v| !v), "{w}");
            }
        }
    }

    #[test]
    fn patchy_misses_keep_their_chance_and_come_in_patches() {
        // A black 64 x 64 frame, half of it missed in 8 px patches.
        let mut f = frame(64, 64, |_, _| 2.0, 10.0);
        f.rgb = Some(vec![[10, 10, 10]; 64 * 64]);
        apply(&only(|m| (m.dark_below, m.dark_miss, m.miss_patch_px) = (0.03, 0.5, 8)), &mut f, 3);
        let missed = f.valid.iter().filter(|&&v| !v).count() as f64 / (64.0 * 64.0);
        assert!((0.3..0.7).contains(&missed), "{missed}");
        // Patches: a missed pixel's right neighbour is missed far more often than half the
        // time (independent misses: 0.5).
        let (mut pairs, mut both) = (0, 0);
        for y in 0..64 {
            for x in 0..63 {
                if !f.valid[y * 64 + x] {
                    pairs += 1;
                    both += !f.valid[y * 64 + x + 1] as usize;
                }
            }
        }
        assert!(both as f64 / pairs as f64 > 0.85, "{both} / {pairs}");
        // Over many pixels the field is uniform: a tenth of them lie below 0.1.
        let mut rng = Stream::new(1, &[b"patch"]);
        let p = patch_field(400, 400, 8, &mut rng);
        let below = p.iter().filter(|&&u| u < 0.1).count() as f64 / p.len() as f64;
        assert!((0.07..0.13).contains(&below), "{below}");
        assert!((normal_cdf(1.959_964) - 0.975).abs() < 1e-6 && (normal_cdf(-1.0) - 0.158_655_25).abs() < 1e-6);
    }

    #[test]
    fn specs_take_a_preset_or_a_table_and_name_what_is_wrong() {
        assert_eq!(SensorSpec::parse("kinect-v1".into()).unwrap().0, SensorModel::preset("kinect-v1").unwrap());
        let t: toml::Value = toml::from_str::<toml::Table>("preset = 'kinect-v1'\nrange_m = [0.5, 3.0]").unwrap().into();
        let s = SensorSpec::parse(t).unwrap().0;
        assert_eq!((s.range_m, s.projector_baseline_m), ([0.5, 3.0], 0.075));
        let e = SensorSpec::parse("kinect-v9".into()).unwrap_err();
        assert!(e.contains("kinect-v9") && e.contains("realsense-d435"), "{e}");
        let t: toml::Value = toml::from_str::<toml::Table>("preset = 'lidar'\nrnage_m = [0.5, 3.0]").unwrap().into();
        assert!(SensorSpec::parse(t).unwrap_err().contains("rnage_m"));
        let t: toml::Value = toml::from_str::<toml::Table>("dropout = 1.5").unwrap().into();
        assert!(SensorSpec::parse(t).unwrap_err().contains("dropout"));
        assert!(SensorModel::none().is_none() && !SensorModel::preset("lidar").unwrap().is_none());
        for p in SensorModel::PRESETS {
            SensorModel::preset(p).unwrap().validate().unwrap();
        }
    }
}
