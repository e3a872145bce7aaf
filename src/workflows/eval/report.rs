//! The report of an evaluation: rows by shift bin, crop and source, the focal rows and the
//! initial-FOV sweep, the reliability tables by the solver's confidence; markdown, JSON and
//! plots.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::metrics::{auc, mean, median};
use super::results::{FrameResult, MethodResult};
use super::TestShift;
use crate::util::plot::{LinePlot, Series};
use crate::workflows::Result;

/// A figure that may be NaN (a recovery that did not run, an empty bin): written as null
/// by serde_json, read back as NaN, so a report reads back as it was written.
fn nan_or<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Shift figures of a group of maps (all, a true-shift bin, a crop).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShiftRow {
    pub label: String,
    pub n: usize,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_input: f64,
    /// The default recovery's.
    #[serde(deserialize_with = "nan_or")]
    pub absrel_corrected: f64,
    /// The other recoveries': the reference order, the converged networks, the plane solver,
    /// both.
    #[serde(deserialize_with = "nan_or")]
    pub absrel_reference: f64,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_converge: f64,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_planes: f64,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_both: f64,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_constant: f64,
    #[serde(deserialize_with = "nan_or")]
    pub absrel_true_target: f64,
    /// Mean |T_hat - T| of the default recovery and of the constant predictor.
    #[serde(deserialize_with = "nan_or")]
    pub target_l1: f64,
    #[serde(deserialize_with = "nan_or")]
    pub target_l1_constant: f64,
}

impl ShiftRow {
    pub(crate) fn of(label: String, rs: &[&FrameResult]) -> Self {
        Self {
            label,
            n: rs.len(),
            absrel_input: mean(rs.iter().map(|r| r.absrel_input)),
            absrel_corrected: mean(rs.iter().map(|r| r.absrel_corrected)),
            absrel_reference: mean(rs.iter().filter_map(|r| r.method("reference")).map(|m| m.absrel)),
            absrel_converge: mean(rs.iter().filter_map(|r| r.method("converge")).map(|m| m.absrel)),
            absrel_planes: mean(rs.iter().filter_map(|r| r.method("planes")).map(|m| m.absrel)),
            absrel_both: mean(rs.iter().filter_map(|r| r.method("both")).map(|m| m.absrel)),
            absrel_constant: mean(rs.iter().map(|r| r.absrel_constant)),
            absrel_true_target: mean(rs.iter().map(|r| r.absrel_true_target)),
            target_l1: mean(rs.iter().map(|r| (r.predicted_target - r.true_target).abs())),
            target_l1_constant: mean(rs.iter().map(|r| (r.constant_target - r.true_target).abs())),
        }
    }

    /// How much of the input's AbsRel the network's correction removes.
    pub fn cut(&self) -> f64 {
        1.0 - self.absrel_corrected / self.absrel_input
    }

    pub fn cut_constant(&self) -> f64 {
        1.0 - self.absrel_constant / self.absrel_input
    }
}

/// Focal figures of one predictor: relative focal error, |vertical FOV error| (degrees),
/// and the area under the curve of the share of maps within x degrees, for x up to 1, 5
/// and 10 degrees (1 = every map exact; a common summary of focal estimators).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FocalRow {
    /// `reference`, `converge`, `planes`, `both` (see [`super::methods`]), `guess` or `constant`.
    pub key: String,
    pub label: String,
    #[serde(deserialize_with = "nan_or")]
    pub rel_mean: f64,
    #[serde(deserialize_with = "nan_or")]
    pub rel_median: f64,
    #[serde(deserialize_with = "nan_or")]
    pub fov_mean: f64,
    #[serde(deserialize_with = "nan_or")]
    pub fov_median: f64,
    pub auc: [f64; 3],
}

impl FocalRow {
    pub(crate) fn of(key: &str, label: String, rel: impl Iterator<Item = f64>, fov: impl Iterator<Item = f64>) -> Self {
        let (mut rel, mut fov): (Vec<f64>, Vec<f64>) = (rel.collect(), fov.collect());
        let auc = [auc(&fov, 1.0), auc(&fov, 5.0), auc(&fov, 10.0)];
        Self {
            key: key.into(),
            label,
            rel_mean: mean(rel.iter().copied()),
            rel_median: median(&mut rel),
            fov_mean: mean(fov.iter().copied()),
            fov_median: median(&mut fov),
            auc,
        }
    }
}

/// One bin of the plane solver's confidence: how large the errors are on the maps where the
/// solver is that sure. Focal table: median |vertical FOV error| (degrees) of the guess
/// (`input`), the solver, the converged networks and the auto recovery. Shift table: mean
/// scale-aligned AbsRel of the input and of the same three.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReliabilityRow {
    #[serde(deserialize_with = "nan_or")]
    pub lo: f64,
    #[serde(deserialize_with = "nan_or")]
    pub hi: f64,
    pub n: usize,
    #[serde(deserialize_with = "nan_or")]
    pub input: f64,
    #[serde(deserialize_with = "nan_or")]
    pub solver: f64,
    #[serde(deserialize_with = "nan_or")]
    pub networks: f64,
    #[serde(deserialize_with = "nan_or")]
    pub auto: f64,
}

/// The confidence bins of the reliability tables (the last edge takes in 1).
pub const CONFIDENCE_EDGES: [f64; 6] = [0.0, 0.01, 0.25, 0.5, 0.75, 1.0];

/// The rows of one reliability table: the focal's (`initial_fov` given: the guess's error is
/// the input's) or the shift's.
pub(crate) fn reliability(results: &[FrameResult], confidence: fn(&FrameResult) -> f64, initial_fov: Option<f64>) -> Vec<ReliabilityRow> {
    let focal = initial_fov.is_some();
    let error = |m: &MethodResult| if focal { m.fov_error_deg } else { m.absrel };
    CONFIDENCE_EDGES
        .windows(2)
        .enumerate()
        .map(|(b, e)| {
            let last = b + 2 == CONFIDENCE_EDGES.len();
            let inside: Vec<&FrameResult> =
                results.iter().filter(|r| confidence(r) >= e[0] && (confidence(r) < e[1] || last && confidence(r) <= e[1])).collect();
            // A recovery that did not run gives no values, so NaN.
            let stat = |f: &dyn Fn(&FrameResult) -> Option<f64>| {
                let mut v: Vec<f64> = inside.iter().filter_map(|r| f(r)).collect();
                if focal {
                    median(&mut v)
                } else {
                    mean(v.into_iter())
                }
            };
            ReliabilityRow {
                lo: e[0],
                hi: e[1],
                n: inside.len(),
                input: stat(&|r| {
                    Some(match initial_fov {
                        Some(fov) => (fov - r.true_fov_deg).abs(),
                        None => r.absrel_input,
                    })
                }),
                solver: stat(&|r| r.method("planes").map(error)),
                networks: stat(&|r| r.method("converge").map(error)),
                auto: stat(&|r| Some(error(r.main()))),
            }
        })
        .collect()
}

/// Every predictor's focal figures from one initial FOV.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepRow {
    pub initial_fov: f64,
    pub rows: Vec<FocalRow>,
}

pub(crate) fn row<'a>(rows: &'a [FocalRow], key: &str) -> &'a FocalRow {
    rows.iter().find(|r| r.key == key).expect("every predictor has a row")
}

impl SweepRow {
    pub fn row(&self, key: &str) -> &FocalRow {
        row(&self.rows, key)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    /// The kind of the test maps (the networks'): depth, or disparity (the input is then
    /// scored as its plain inversion 1 / q).
    #[serde(default)]
    pub map: crate::sample::MapKind,
    pub frames: usize,
    pub skipped: usize,
    pub shift: TestShift,
    pub scale_range: [f64; 2],
    pub crops: Vec<f64>,
    pub initial_fov: f64,
    /// The constant-shift predictor's T (the mean training target; per map at most the
    /// shift cap, as the network's output).
    pub constant_target: f64,
    /// The shift network's training target range, which its outputs are clamped to: maps
    /// whose true T lies beyond it cannot be corrected by the networks alone.
    #[serde(default)]
    pub shift_range: [f64; 2],
    /// All maps first, then by true-shift bin.
    pub shift_rows: Vec<ShiftRow>,
    /// By crop (only when several crops are evaluated).
    pub crop_rows: Vec<ShiftRow>,
    /// By source (only when several sources are evaluated): per sensor and scene set.
    #[serde(default)]
    pub source_rows: Vec<ShiftRow>,
    /// Errors by the plane solver's focal and shift confidence.
    #[serde(default)]
    pub focal_reliability: Vec<ReliabilityRow>,
    #[serde(default)]
    pub shift_reliability: Vec<ReliabilityRow>,
    /// Every recovery of [`super::methods`] from `initial_fov`, then the initial guess itself and
    /// the best constant FOV.
    pub focal_rows: Vec<FocalRow>,
    /// Share of maps where the plane solver's planes agreed on a focal.
    pub solver_share: f64,
    pub best_constant_fov: f64,
    pub sweep: Vec<SweepRow>,
    /// Pictures of a few maps (best, median, worst by AbsRel), written to `gallery/`.
    #[serde(default)]
    pub gallery: Vec<GalleryEntry>,
    /// The gallery's pictures, in `gallery`'s order (not in the JSON).
    #[serde(skip)]
    pub gallery_images: Vec<image::RgbImage>,
    pub per_frame: Vec<FrameResult>,
}

/// One map of the gallery: which, its figures as drawn, and its picture's file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GalleryEntry {
    /// `best`, `median` or `worst` by the default recovery's AbsRel.
    pub rank: String,
    pub source: String,
    pub id: String,
    pub crop: f64,
    pub absrel_input: f64,
    pub absrel_corrected: f64,
    pub fov_error_deg: f64,
    /// Relative to the report.
    pub file: String,
}

/// A table cell: `x * scale` to two decimals with its unit, or "-" where there is no figure.
fn cell(x: f64, scale: f64, unit: &str) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{:.2}{unit}", scale * x)
    }
}

/// The rows of a reliability table, each figure times `scale` with its unit.
fn reliability_rows(s: &mut String, rows: &[ReliabilityRow], scale: f64, unit: &str) {
    for r in rows {
        let cells = [r.input, r.solver, r.networks, r.auto].map(|x| cell(x, scale, unit));
        let _ = writeln!(s, "| {:.2} .. {:.2} | {} | {} |", r.lo, r.hi, r.n, cells.join(" | "));
    }
}

impl Report {
    /// The figures over all maps.
    pub fn overall(&self) -> &ShiftRow {
        &self.shift_rows[0]
    }

    pub fn focal_row(&self, key: &str) -> &FocalRow {
        row(&self.focal_rows, key)
    }

    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "## Shift recovery through the user's path ({} {} maps, {}, scale ~ logU({}, {}), crops {:?}, from {:.0} deg)\n",
            self.frames,
            self.map,
            self.shift.describe(),
            self.scale_range[0],
            self.scale_range[1],
            self.crops,
            self.initial_fov
        );
        if self.map == crate::sample::MapKind::Disparity {
            let _ = writeln!(s, "Disparity maps q = a / d + c: the recovered depth 1 / (q - shift) is scored; \"input\" is the plain inversion 1 / q.\n");
        }
        let _ = writeln!(s, "Scale-aligned AbsRel against the truth; in brackets the share of the input's AbsRel removed. Networks: the reference's focal, shift, focal, and passes until the focal settles; planes: the plane solver alone; both: the solver where its planes agree, the networks elsewhere; auto (the default of pcmf infer): the solver where it is sure, the networks elsewhere, their shift replaced by the one between 0 and theirs that leaves the planes flattest.\n");
        let row = |s: &mut String, r: &ShiftRow| {
            // The change relative to the input means nothing when the input is already right.
            let pc = |a: f64| {
                if a.is_nan() {
                    return "-".to_string();
                }
                let change = if r.absrel_input > 1e-6 { format!(" ({:+.0} %)", -100.0 * (1.0 - a / r.absrel_input)) } else { String::new() };
                format!("{:.2} %{change}", 100.0 * a)
            };
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} % | {} | {} | {} | {} | {} | {} | {:.6} % | {:.4} | {:.4} |",
                r.label,
                r.n,
                100.0 * r.absrel_input,
                pc(r.absrel_reference),
                pc(r.absrel_converge),
                pc(r.absrel_planes),
                pc(r.absrel_both),
                pc(r.absrel_corrected),
                pc(r.absrel_constant),
                100.0 * r.absrel_true_target,
                r.target_l1,
                r.target_l1_constant
            );
        };
        let head = "| maps | n | input | networks, reference | networks, converged | planes | both | auto (default) | constant T = {c} | true target | T L1 auto | T L1 constant |\n|---|---|---|---|---|---|---|---|---|---|---|---|";
        let _ = writeln!(s, "{}", head.replace("{c}", &format!("{:.3}", self.constant_target)).replacen("maps", "true shift", 1));
        for r in &self.shift_rows {
            row(&mut s, r);
        }
        if !self.crop_rows.is_empty() {
            let _ = writeln!(s, "\n{}", head.replace("{c}", &format!("{:.3}", self.constant_target)).replacen("maps", "crop", 1));
            for r in &self.crop_rows {
                row(&mut s, r);
            }
        }
        if !self.source_rows.is_empty() {
            let _ = writeln!(s, "\n{}", head.replace("{c}", &format!("{:.3}", self.constant_target)).replacen("maps", "source", 1));
            for r in &self.source_rows {
                row(&mut s, r);
            }
        }
        let _ = writeln!(
            s,
            "\n## Focal recovery from {:.0} deg ({} maps; true vertical FOVs {:.1} .. {:.1} deg; the solver's planes agreed on {:.0} % of them)\n",
            self.initial_fov,
            self.frames,
            self.fov_min(),
            self.fov_max(),
            100.0 * self.solver_share
        );
        let _ = writeln!(
            s,
            "| predictor | focal error mean | median | FOV error mean (deg) | median | AUC 1 deg | AUC 5 deg | AUC 10 deg |\n|---|---|---|---|---|---|---|---|"
        );
        for r in &self.focal_rows {
            if r.rel_median.is_nan() {
                continue;
            }
            let _ = writeln!(
                s,
                "| {} | {:.2} % | {:.2} % | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} |",
                r.label,
                100.0 * r.rel_mean,
                100.0 * r.rel_median,
                r.fov_mean,
                r.fov_median,
                r.auc[0],
                r.auc[1],
                r.auc[2]
            );
        }
        if !self.focal_reliability.is_empty() {
            let _ = writeln!(s, "\n## How sure the plane solver is, and how right\n");
            let _ = writeln!(s, "Maps binned by the solver's focal confidence: median |vertical FOV error| (deg) of the {:.0}-degree guess, the solver, the converged networks and the auto recovery (default; it takes the solver's focal from confidence {:.2}).\n", self.initial_fov, crate::infer::DEFAULT_TRUST_FOCAL);
            let _ = writeln!(s, "| focal confidence | n | guess | solver | networks | auto |\n|---|---|---|---|---|---|");
            reliability_rows(&mut s, &self.focal_reliability, 1.0, "");
            let _ = writeln!(s, "\nMaps binned by the solver's shift confidence (0: the planes do not constrain the shift, or the map is as flat as given): mean scale-aligned AbsRel.\n");
            let _ = writeln!(s, "| shift confidence | n | input | solver | networks | auto |\n|---|---|---|---|---|---|");
            reliability_rows(&mut s, &self.shift_reliability, 100.0, " %");
        }
        if let Some(first) = self.sweep.first() {
            let _ = writeln!(s, "\nFrom each initial FOV: median relative focal error / median |FOV error| (deg).\n");
            let keys: Vec<&str> = first.rows.iter().map(|r| r.key.as_str()).collect();
            let _ = writeln!(s, "| initial FOV (deg) | {} |\n|---|{}", keys.join(" | "), "---|".repeat(keys.len()));
            for w in &self.sweep {
                let cells: Vec<String> = w.rows.iter().map(|r| format!("{:.1} % / {:.2}", 100.0 * r.rel_median, r.fov_median)).collect();
                let _ = writeln!(s, "| {:.0} | {} |", w.initial_fov, cells.join(" | "));
            }
        }
        if !self.gallery.is_empty() {
            let _ = writeln!(s, "\n## Gallery\n\nThe best, median and worst map by the default recovery's AbsRel: the input, the recovered cloud and the truth, from above and from the side (orthographic; each cloud at its own scale).\n");
            for g in &self.gallery {
                let _ = writeln!(
                    s,
                    "- {}: {} {} (crop {}), AbsRel {:.2} % -> {:.2} %, vFOV error {:.2} deg: [{}]({})",
                    g.rank,
                    g.source,
                    g.id,
                    g.crop,
                    100.0 * g.absrel_input,
                    100.0 * g.absrel_corrected,
                    g.fov_error_deg,
                    g.file,
                    g.file
                );
            }
        }
        s
    }

    fn fov_min(&self) -> f64 {
        self.per_frame.iter().map(|r| r.true_fov_deg).fold(f64::INFINITY, f64::min)
    }

    fn fov_max(&self) -> f64 {
        self.per_frame.iter().map(|r| r.true_fov_deg).fold(f64::NEG_INFINITY, f64::max)
    }

    /// report.json, report.md and the plots, in `dir` (created by the atomic writer).
    pub fn write(&self, dir: &Path) -> Result<()> {
        crate::util::atomic::write_bytes(&dir.join("report.json"), serde_json::to_string_pretty(self)?.as_bytes())?;
        crate::util::atomic::write_bytes(&dir.join("report.md"), self.markdown().as_bytes())?;
        for (g, img) in self.gallery.iter().zip(&self.gallery_images) {
            let path = dir.join(&g.file);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)?;
            }
            crate::infer::preview::save_png(&path, img)?;
        }
        let bins: Vec<&ShiftRow> = self.shift_rows.iter().skip(1).filter(|r| r.n > 0).collect();
        if !bins.is_empty() {
            let centre = |r: &ShiftRow| {
                let v: Vec<f64> = r.label.split(" .. ").filter_map(|x| x.parse().ok()).collect();
                0.5 * (v[0] + v[1])
            };
            let series =
                |name: &str, f: fn(&ShiftRow) -> f64| Series::new(name, bins.iter().map(|r| (centre(r), 100.0 * f(r))).filter(|p| p.1.is_finite()).collect());
            LinePlot {
                title: "shift recovery through the user's path: AbsRel by true shift",
                x_label: "true shift",
                y_label: "scale-aligned AbsRel (%)",
                series: vec![
                    series("input", |r| r.absrel_input),
                    series("networks, converged", |r| r.absrel_converge),
                    series("planes", |r| r.absrel_planes),
                    series("auto (default)", |r| r.absrel_corrected),
                    series("constant shift", |r| r.absrel_constant),
                ]
                .into_iter()
                .filter(|s| !s.points.is_empty())
                .collect(),
                log_y: false,
            }
            .write_png(&dir.join("shift-absrel.png"))?;
        }
        LinePlot {
            title: "focal recovery from a fixed initial FOV",
            x_label: "initial vertical FOV (degrees)",
            y_label: "median |vertical FOV error| (degrees)",
            series: ["reference", "converge", "planes", "both", "auto", "guess"]
                .iter()
                .filter(|&&k| self.sweep.iter().all(|r| r.rows.iter().any(|row| row.key == k)))
                .map(|&k| Series::new(k, self.sweep.iter().map(|r| (r.initial_fov, r.row(k).fov_median)).collect()))
                .collect(),
            log_y: false,
        }
        .write_png(&dir.join("focal-initial-fov.png"))?;
        // The reliability diagrams: error against the solver's confidence (bin centres).
        for (rows, file, title, y_label, scale) in [
            (&self.focal_reliability, "reliability-focal.png", "focal error by the plane solver's confidence", "median |vertical FOV error| (degrees)", 1.0),
            (&self.shift_reliability, "reliability-shift.png", "shift error by the plane solver's confidence", "mean scale-aligned AbsRel (%)", 100.0),
        ] {
            let filled: Vec<&ReliabilityRow> = rows.iter().filter(|r| r.n > 0).collect();
            if filled.is_empty() {
                continue;
            }
            let series = |name: &str, f: fn(&ReliabilityRow) -> f64| {
                Series::new(name, filled.iter().map(|r| (0.5 * (r.lo + r.hi), scale * f(r))).filter(|p| p.1.is_finite()).collect())
            };
            LinePlot {
                title,
                x_label: "plane solver's confidence (bin centre)",
                y_label,
                series: vec![
                    series("input / guess", |r| r.input),
                    series("solver", |r| r.solver),
                    series("networks", |r| r.networks),
                    series("auto (default)", |r| r.auto),
                ],
                log_y: false,
            }
            .write_png(&dir.join(file))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map whose recoveries left these |FOV errors| and AbsRels (planes, converge, auto).
    fn map(focal_confidence: f64, shift_confidence: f64, fov: [f64; 3], absrel: [f64; 3]) -> FrameResult {
        let method = |key: &str, i: usize| {
            serde_json::json!({"key": key, "target": 0.0, "absrel": absrel[i], "focal_rel_error": 0.0, "fov_error_deg": fov[i],
                "recovered_fov_deg": 50.0, "passes": 1, "converged": true, "sweep_rel_error": [], "sweep_fov_error_deg": [], "focal_by": "planes", "shift_by": "planes"})
        };
        serde_json::from_value(serde_json::json!({
            "source": "s", "id": "x", "crop": 1.0, "width": 64, "height": 48, "true_fov_deg": 50.0, "shift_draw": 0.0, "scale": 1.0,
            "true_target": 0.0, "predicted_target": 0.0, "constant_target": 0.0, "absrel_input": 0.1, "absrel_corrected": absrel[2],
            "absrel_true_target": 0.0, "absrel_constant": 0.0, "lost_pixels": 0, "focal_rel_error": 0.0, "fov_error_deg": fov[2],
            "recovered_fov_deg": 50.0, "methods": [method("planes", 0), method("converge", 1), method(super::super::MAIN, 2)],
            "solver_focal_confidence": focal_confidence, "solver_shift_confidence": shift_confidence, "solver_bend": 1.0
        }))
        .unwrap()
    }

    #[test]
    fn reliability_tables_bin_maps_by_the_solvers_confidence() {
        let maps = vec![
            map(0.0, 0.0, [30.0, 8.0, 8.0], [0.1, 0.05, 0.05]),
            map(0.9, 1.0, [1.0, 12.0, 1.0], [0.02, 0.04, 0.02]),
            map(1.0, 0.8, [3.0, 10.0, 3.0], [0.04, 0.06, 0.04]),
            map(0.6, 0.3, [2.0, 5.0, 2.0], [0.0, 0.1, 0.0]),
        ];
        // Focal: medians per bin; the guess's error is |60 - 50| for every map.
        let f = reliability(&maps, |r| r.solver_focal_confidence, Some(60.0));
        assert_eq!(f.iter().map(|r| r.n).collect::<Vec<_>>(), [1, 0, 0, 1, 2], "1.0 falls in the last bin");
        let last = &f[4];
        assert_eq!((last.input, last.solver, last.networks, last.auto), (10.0, 2.0, 11.0, 2.0));
        assert_eq!((f[0].solver, f[0].networks), (30.0, 8.0));
        assert!(f[1].solver.is_nan(), "an empty bin has no figure");
        // Shift: means per bin.
        let s = reliability(&maps, |r| r.solver_shift_confidence, None);
        assert_eq!(s.iter().map(|r| r.n).collect::<Vec<_>>(), [1, 0, 1, 0, 2]);
        assert!((s[4].solver - 0.03).abs() < 1e-12 && (s[4].networks - 0.05).abs() < 1e-12 && (s[4].input - 0.1).abs() < 1e-12);
    }
}
