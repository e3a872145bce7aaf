//! PNG line plots (plotters) for results people would rather see than read: loss and
//! validation curves, error curves. The font is compiled in (no system fonts needed).

use crate::util::atomic::WriteError;
use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// One named line of (x, y) points.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points }
    }
}

pub struct LinePlot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Series>,
    /// Logarithmic y axis (losses).
    pub log_y: bool,
}

/// Short tick labels: 0.3 rather than 0.30000000000000004.
fn format_tick(v: f64) -> String {
    let s = if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) { format!("{v:.1e}") } else { format!("{v:.4}") };
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A compiled-in, valid TTF: registration cannot fail.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

const COLOURS: [RGBColor; 6] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];

impl LinePlot<'_> {
    /// Writes the plot as an 900x560 PNG (through a temporary name, `util::atomic`).
    pub fn write_png(&self, path: &Path) -> Result<(), WriteError> {
        crate::util::atomic::write_via(path, |tmp| self.draw_png(tmp))
    }

    fn draw_png(&self, path: &Path) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        register_font();
        let pts = self.series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite() && (!self.log_y || p.1 > 0.0));
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.1, 1.0);
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            (y0, y1) = (y0 - 0.5 * y0.abs().max(1e-3), y1 + 0.5 * y1.abs().max(1e-3));
        }
        {
            let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
            root.fill(&WHITE)?;
            let mut b = ChartBuilder::on(&root);
            b.caption(self.title, ("sans-serif", 24)).margin(16).x_label_area_size(44).y_label_area_size(80);
            macro_rules! draw {
                ($chart:expr) => {{
                    let mut chart = $chart;
                    chart
                        .configure_mesh()
                        .x_desc(self.x_label)
                        .y_desc(self.y_label)
                        .y_label_formatter(&|v| format_tick(*v))
                        .x_label_formatter(&|v| format_tick(*v))
                        .light_line_style(WHITE.mix(0.0))
                        .label_style(("sans-serif", 15))
                        .draw()?;
                    for (k, s) in self.series.iter().enumerate() {
                        let c = COLOURS[k % COLOURS.len()];
                        let line: Vec<(f64, f64)> = s.points.iter().copied().filter(|p| p.1.is_finite() && (!self.log_y || p.1 > 0.0)).collect();
                        chart
                            .draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))?
                            .label(s.name.as_str())
                            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                        chart.draw_series(line.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
                    }
                    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 15)).draw()?;
                }};
            }
            // Within a decade a log axis gets no labelled ticks: plot linearly then.
            if self.log_y && y1 / y0 > 8.0 {
                draw!(b.build_cartesian_2d(x0..x1, (y0 * 0.9..y1 * 1.1).log_scale())?);
            } else {
                let pad = 0.05 * (y1 - y0);
                draw!(b.build_cartesian_2d(x0..x1, y0 - pad..y1 + pad)?);
            }
            root.present()?;
        }
        Ok(())
    }
}

/// One column of a [`StripPlot`]: a group's values (one point each) and the interval drawn
/// over them (mean, lo, hi; NaN bounds: the mean alone).
pub struct Strip {
    pub name: String,
    pub values: Vec<f64>,
    pub interval: (f64, f64, f64),
}

/// Groups side by side, each value a point and each group's mean and interval a bar: the
/// seeds of every variant of a study, for one figure.
pub struct StripPlot<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub strips: Vec<Strip>,
}

impl StripPlot<'_> {
    /// Writes the plot as an 900x560 PNG (through a temporary name, `util::atomic`).
    pub fn write_png(&self, path: &Path) -> Result<(), WriteError> {
        crate::util::atomic::write_via(path, |tmp| self.draw_png(tmp))
    }

    fn draw_png(&self, path: &Path) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        register_font();
        let ys = self.strips.iter().flat_map(|s| s.values.iter().copied().chain([s.interval.1, s.interval.2])).filter(|y| y.is_finite());
        let (mut y0, mut y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
        if y0 > y1 {
            (y0, y1) = (0.0, 1.0);
        }
        if y1 - y0 < 1e-12 {
            (y0, y1) = (y0 - 0.5 * y0.abs().max(1e-3), y1 + 0.5 * y1.abs().max(1e-3));
        }
        let pad = 0.08 * (y1 - y0);
        let n = self.strips.len().max(1);
        {
            let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
            root.fill(&WHITE)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(self.title, ("sans-serif", 24))
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(80)
                .build_cartesian_2d(-0.5..n as f64 - 0.5, y0 - pad..y1 + pad)?;
            // Ticks at the columns only, labelled with the group names.
            let name = |v: &f64| {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 {
                    self.strips.get(i as usize).map_or(String::new(), |s| s.name.clone())
                } else {
                    String::new()
                }
            };
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(2 * n + 1)
                .x_label_formatter(&name)
                .y_desc(self.y_label)
                .y_label_formatter(&|v| format_tick(*v))
                .light_line_style(WHITE.mix(0.0))
                .label_style(("sans-serif", 15))
                .draw()?;
            for (k, s) in self.strips.iter().enumerate() {
                let (c, x) = (COLOURS[k % COLOURS.len()], k as f64);
                let m = s.values.len().max(1);
                // Seeds spread across the column so equal values stay visible.
                let points = s.values.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(i, &v)| (x - 0.2 + 0.4 * (i as f64 + 0.5) / m as f64, v));
                chart.draw_series(points.map(|p| Circle::new(p, 5, c.filled())))?;
                let (mean, lo, hi) = s.interval;
                if mean.is_finite() {
                    chart.draw_series(std::iter::once(PathElement::new(vec![(x - 0.3, mean), (x + 0.3, mean)], BLACK.stroke_width(3))))?;
                }
                if lo.is_finite() && hi.is_finite() {
                    chart.draw_series(std::iter::once(PathElement::new(vec![(x, lo), (x, hi)], BLACK.stroke_width(2))))?;
                    for y in [lo, hi] {
                        chart.draw_series(std::iter::once(PathElement::new(vec![(x - 0.08, y), (x + 0.08, y)], BLACK.stroke_width(2))))?;
                    }
                }
            }
            root.present()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_lines_and_text() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        LinePlot {
            title: "loss",
            x_label: "epoch",
            y_label: "L1",
            series: vec![Series::new("train", (1..=10).map(|e| (e as f64, 1.0 / e as f64)).collect()), Series::new("val", vec![(1.0, 0.9), (10.0, 0.2)])],
            log_y: true,
        }
        .write_png(&path)
        .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (900, 560));
        // Both line colours and dark text pixels are present.
        let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
        assert!(has([31, 119, 180]) && has([255, 127, 14]));
        assert!(img.pixels().filter(|p| p.0.iter().all(|&v| v < 60)).count() > 500);
    }

    #[test]
    fn strip_plots_draw_every_group_in_its_colour() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("strips.png");
        let strip = |name: &str, v: Vec<f64>| {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            Strip { name: name.into(), values: v, interval: (mean, mean - 0.5, mean + 0.5) }
        };
        StripPlot { title: "AbsRel", y_label: "%", strips: vec![strip("paper", vec![5.0, 5.5, 6.0]), strip("narrow", vec![7.0, 6.5, 7.2])] }
            .write_png(&path)
            .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
        assert!(has([31, 119, 180]) && has([255, 127, 14]));
    }
}
