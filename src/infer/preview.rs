//! Pictures of a recovered shape (`pcmf infer --preview`, the evaluation's gallery): each
//! cloud seen from above and from the side, orthographic, as in the paper's first figure. A
//! wall that a wrong shift or focal bent shows as a curve, the recovered wall as a straight
//! line.
//!
//! Every cloud gets one scale for both of its views, so it keeps its proportions; clouds
//! are scale-free, so each row of the picture fits its own.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use crate::util::atomic::WriteError;

/// Where a panel looks from. Points are in the camera frame: x right, y down, z forward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// From above: x to the right, z (away from the camera) upward.
    Above,
    /// From the right-hand side: z to the right, height (-y) upward.
    Side,
}

impl View {
    /// A point's (horizontal, vertical) coordinates in the view and its nearness to the
    /// viewer (nearer points are drawn over farther ones).
    fn axes(self, p: [f32; 3]) -> (f64, f64, f64) {
        let [x, y, z] = p.map(f64::from);
        match self {
            View::Above => (x, z, -y),
            View::Side => (z, -y, x),
        }
    }

    fn name(self) -> &'static str {
        match self {
            View::Above => "from above",
            View::Side => "from the side",
        }
    }
}

/// One cloud to draw: a label, its points and a colour per point.
pub struct Cloud {
    pub label: String,
    pub points: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
}

impl Cloud {
    /// A cloud coloured by `rgb` (one colour per point) or, without it, by depth: viridis
    /// over the 2nd to 98th percentile of z (near dark, far yellow).
    pub fn new(label: impl Into<String>, points: Vec<[f32; 3]>, rgb: Option<Vec<[u8; 3]>>) -> Self {
        let colours = match rgb {
            Some(c) => c,
            None => {
                let z: Vec<f64> = points.iter().map(|p| p[2] as f64).collect();
                let (lo, hi) = (quantile(&z, 0.02), quantile(&z, 0.98));
                z.iter()
                    .map(|&z| {
                        let c = ViridisRGB.get_color_normalized(z.clamp(lo, hi), lo, hi.max(lo + 1e-12));
                        [c.0, c.1, c.2]
                    })
                    .collect()
            }
        };
        Self { label: label.into(), points, colours }
    }
}

/// Pixels of one panel's drawing (below its caption).
pub const PANEL: (u32, u32) = (420, 300);
const CAPTION: u32 = 26;
/// Points drawn per cloud at most (an even stride through them): enough to fill a panel.
const MAX_POINTS: usize = 150_000;

/// The picture's size in pixels for `clouds` rows.
pub fn size(clouds: usize) -> (u32, u32) {
    (2 * PANEL.0, CAPTION + (PANEL.1 + CAPTION) * clouds.max(1) as u32)
}

/// The `q` quantile of `v` (NaN for none), by sorting a copy.
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// How a cloud maps to a panel's pixels: one scale for both views, the 1st to 99th
/// percentile box of its coordinates centred (a few stray points do not shrink the rest).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    scale: f64,
    centre: [f64; 3],
}

impl Fit {
    pub fn of(points: &[[f32; 3]]) -> Self {
        let axis = |a: usize| {
            let v: Vec<f64> = points.iter().map(|p| p[a] as f64).collect();
            (quantile(&v, 0.01), quantile(&v, 0.99))
        };
        let [x, y, z] = [axis(0), axis(1), axis(2)];
        let span = |(lo, hi): (f64, f64)| (hi - lo).max(1e-9);
        let (w, h) = (PANEL.0 as f64, PANEL.1 as f64);
        // Above: x across, z up; side: z across, y up. 8 % margin.
        let scale = 0.92 * (w / span(x)).min(h / span(z)).min(w / span(z)).min(h / span(y));
        let mid = |(lo, hi): (f64, f64)| if lo.is_finite() { 0.5 * (lo + hi) } else { 0.0 };
        Self { scale: if scale.is_finite() { scale } else { 1.0 }, centre: [mid(x), mid(y), mid(z)] }
    }

    /// A point's pixel (column, row; row 0 at the top) in a panel seen from `view`.
    pub fn pixel(&self, view: View, p: [f32; 3]) -> [f64; 2] {
        let (h, v, _) = view.axes(p);
        let c = self.centre.map(|c| c as f32);
        let (ch, cv, _) = view.axes(c);
        [0.5 * PANEL.0 as f64 + (h - ch) * self.scale, 0.5 * PANEL.1 as f64 - (v - cv) * self.scale]
    }
}

/// The picture: a row per cloud, from above on the left and from the side on the right,
/// under `title`.
pub fn draw(clouds: &[Cloud], title: &str) -> Result<image::RgbImage, Box<dyn std::error::Error + Send + Sync>> {
    crate::util::plot::register_font();
    let (width, height) = size(clouds.len());
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let root = root.titled(title, ("sans-serif", 18))?;
        let rows = root.split_evenly((clouds.len().max(1), 2));
        for (i, cloud) in clouds.iter().enumerate() {
            let fit = Fit::of(&cloud.points);
            let stride = cloud.points.len().div_ceil(MAX_POINTS).max(1);
            for (j, view) in [View::Above, View::Side].into_iter().enumerate() {
                let area = &rows[2 * i + j];
                let panel = area.titled(&format!("{}, {}", cloud.label, view.name()), ("sans-serif", 15))?;
                panel.draw(&Rectangle::new([(0, 0), (PANEL.0 as i32 - 1, PANEL.1 as i32 - 1)], BLACK.mix(0.25)))?;
                // Far points first, so nearer ones cover them.
                let mut order: Vec<(f64, usize)> = (0..cloud.points.len()).step_by(stride).map(|k| (view.axes(cloud.points[k]).2, k)).collect();
                order.sort_by(|a, b| a.0.total_cmp(&b.0));
                for (_, k) in order {
                    let [col, row] = fit.pixel(view, cloud.points[k]);
                    let (c, r) = (col.round() as i32, row.round() as i32);
                    if (0..PANEL.0 as i32).contains(&c) && (0..PANEL.1 as i32).contains(&r) {
                        let [red, green, blue] = cloud.colours[k];
                        panel.draw_pixel((c, r), &RGBColor(red, green, blue))?;
                    }
                }
            }
        }
        root.present()?;
    }
    image::RgbImage::from_raw(width, height, buf).ok_or_else(|| "preview buffer of the wrong size".into())
}

/// Writes [`draw`]'s picture as a PNG, through a temporary name.
pub fn write_png(path: &Path, clouds: &[Cloud], title: &str) -> Result<(), WriteError> {
    crate::util::atomic::write_via(path, |tmp| -> Result<(), String> {
        let img = draw(clouds, title).map_err(|e| e.to_string())?;
        img.save_with_format(tmp, image::ImageFormat::Png).map_err(|e| e.to_string())
    })
}

/// Writes an already drawn picture as a PNG, through a temporary name.
pub fn save_png(path: &Path, img: &image::RgbImage) -> Result<(), WriteError> {
    crate::util::atomic::write_via(path, |tmp| img.save_with_format(tmp, image::ImageFormat::Png))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box room seen from inside, analytically: the camera at the origin looking down +z,
    /// walls at x = +-2, floor and ceiling at y = +-1.5, the back wall at z = 5. The true
    /// z-depth of each pixel and which surface it sees (0 left, 1 right, 2 floor, 3
    /// ceiling, 4 back).
    fn box_room(w: usize, h: usize, f: f64) -> (Vec<f64>, Vec<u8>) {
        let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
        let mut depth = Vec::new();
        let mut surface = Vec::new();
        for v in 0..h {
            for u in 0..w {
                let (dx, dy) = ((u as f64 - cx) / f, (v as f64 - cy) / f);
                // z-depth along the ray (dx, dy, 1) to each plane it meets ahead.
                let hits = [(-2.0 / dx, 0), (2.0 / dx, 1), (1.5 / dy, 2), (-1.5 / dy, 3), (5.0, 4)];
                let (z, s) = hits.into_iter().filter(|(t, _)| *t > 0.0 && t.is_finite()).fold((f64::INFINITY, 4u8), |a, b| if b.0 < a.0 { b } else { a });
                depth.push(z);
                surface.push(s);
            }
        }
        (depth, surface)
    }

    fn unproject(depth: &[f64], w: usize, h: usize, f: f64, shift: f64) -> Vec<[f32; 3]> {
        let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
        depth
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let z = d + shift;
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                [((u - cx) / f * z) as f32, ((v - cy) / f * z) as f32, z as f32]
            })
            .collect()
    }

    /// The spread (max - min) of a pixel coordinate over the points of one surface.
    fn spread(points: &[[f32; 3]], surface: &[u8], s: u8, view: View, axis: usize) -> f64 {
        let fit = Fit::of(points);
        let v: Vec<f64> = points.iter().zip(surface).filter(|(_, &t)| t == s).map(|(p, _)| fit.pixel(view, *p)[axis]).collect();
        v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
    }

    #[test]
    fn a_recovered_box_rooms_walls_are_straight_lines_and_a_shifted_ones_are_bent() {
        let (w, h, f) = (160, 120, 110.0);
        let (depth, surface) = box_room(w, h, f);
        let truth = unproject(&depth, w, h, f, 0.0);
        // Seen with the right focal and shift, the side walls are vertical lines from above
        // (one column each) and the floor a horizontal line from the side (one row).
        for (s, view, axis) in [(0, View::Above, 0), (1, View::Above, 0), (2, View::Side, 1), (3, View::Side, 1)] {
            assert!(spread(&truth, &surface, s, view, axis) < 1e-3, "surface {s}");
        }
        // A depth shift of 2 and a focal 30 % short bend them by tens of pixels.
        let bent = unproject(&depth, w, h, 0.7 * f, 2.0);
        for (s, view, axis) in [(0, View::Above, 0), (1, View::Above, 0), (2, View::Side, 1)] {
            let px = spread(&bent, &surface, s, view, axis);
            assert!(px > 20.0, "surface {s}: {px} px");
        }
        // The scale is one for both views: the room's 4 m width and 5 m depth keep their ratio.
        let fit = Fit::of(&truth);
        let left = fit.pixel(View::Above, [-2.0, 0.0, 3.0]);
        let right = fit.pixel(View::Above, [2.0, 0.0, 3.0]);
        let near = fit.pixel(View::Side, [0.0, 0.0, 1.0]);
        let far = fit.pixel(View::Side, [0.0, 0.0, 5.0]);
        assert!(((right[0] - left[0]) / (far[0] - near[0]) - 4.0 / 4.0).abs() < 1e-9);
        // Far is up from above, height is up from the side.
        assert!(fit.pixel(View::Above, [0.0, 0.0, 5.0])[1] < fit.pixel(View::Above, [0.0, 0.0, 1.0])[1]);
        assert!(fit.pixel(View::Side, [0.0, -1.5, 3.0])[1] < fit.pixel(View::Side, [0.0, 1.5, 3.0])[1]);
    }

    #[test]
    fn the_picture_has_a_row_per_cloud_and_draws_each_clouds_points_in_its_colours() {
        let (w, h, f) = (64, 48, 44.0);
        let (depth, _) = box_room(w, h, f);
        let pts = unproject(&depth, w, h, f, 0.0);
        let red = Cloud::new("red", pts.clone(), Some(vec![[255, 0, 0]; pts.len()]));
        let by_depth = Cloud::new("by depth", pts.clone(), None);
        // Depth colours: the nearest and farthest ends of viridis.
        let near = pts.iter().enumerate().min_by(|a, b| a.1[2].total_cmp(&b.1[2])).unwrap().0;
        let far = pts.iter().enumerate().max_by(|a, b| a.1[2].total_cmp(&b.1[2])).unwrap().0;
        assert!(by_depth.colours[near][2] > by_depth.colours[near][1], "near is blue-purple: {:?}", by_depth.colours[near]);
        assert!(by_depth.colours[far][0] > 200 && by_depth.colours[far][1] > 200, "far is yellow: {:?}", by_depth.colours[far]);
        let img = draw(&[red, by_depth], "test").unwrap();
        assert_eq!(img.dimensions(), size(2));
        // The first row's panels hold pure red pixels, the second's none.
        let reds =
            |y0: u32, y1: u32| (y0..y1).flat_map(|y| (0..img.width()).map(move |x| (x, y))).filter(|&(x, y)| img.get_pixel(x, y).0 == [255, 0, 0]).count();
        let row = PANEL.1 + CAPTION;
        assert!(reds(CAPTION, CAPTION + row) > 500);
        assert_eq!(reds(CAPTION + row, CAPTION + 2 * row), 0);
    }
}
