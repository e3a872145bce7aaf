//! A study's comparison: for every evaluation set and figure, each variant's mean over its
//! seeds with a 95 % interval, the paired difference against the first variant (the
//! baseline) with its interval, and a verdict; beside them the constant predictors on the
//! same maps. Markdown, JSON and one PNG per set and figure (seeds as points).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::intervals::{Interval, Verdict};
use super::{StudyConfig, VariantResult};
use crate::util::plot::{Strip, StripPlot};
use crate::workflows::eval::{Report, MAIN};
use crate::workflows::Result;

/// A figure read off one evaluation report.
struct Figure {
    key: &'static str,
    label: &'static str,
    unit: &'static str,
    lower_is_better: bool,
    value: fn(&Report) -> f64,
}

const FIGURES: [Figure; 6] = [
    Figure { key: "absrel", label: "AbsRel, default recovery", unit: "%", lower_is_better: true, value: |r| 100.0 * r.overall().absrel_corrected },
    Figure {
        key: "absrel-constant",
        label: "AbsRel, constant shift (the mean training target)",
        unit: "%",
        lower_is_better: true,
        value: |r| 100.0 * r.overall().absrel_constant,
    },
    Figure {
        key: "focal-error",
        label: "median focal error, default recovery",
        unit: "%",
        lower_is_better: true,
        value: |r| 100.0 * r.focal_row(MAIN).rel_median,
    },
    Figure {
        key: "focal-error-networks",
        label: "median focal error, networks alone (passes until the focal settles)",
        unit: "%",
        lower_is_better: true,
        value: |r| 100.0 * r.focal_row("converge").rel_median,
    },
    Figure {
        key: "fov-error",
        label: "median |vertical FOV error|, default recovery",
        unit: "deg",
        lower_is_better: true,
        value: |r| r.focal_row(MAIN).fov_median,
    },
    Figure { key: "auc", label: "AUC of the vFOV error up to 10 deg, default recovery", unit: "", lower_is_better: false, value: |r| r.focal_row(MAIN).auc[2] },
];

/// One variant's figure.
#[derive(Clone, Debug, Serialize)]
pub struct VariantFigure {
    pub variant: String,
    /// Per seed, in the study's seed order.
    pub values: Vec<f64>,
    pub interval: Interval,
    /// Against the baseline, seed by seed (absent for the baseline itself).
    pub difference: Option<Interval>,
    pub verdict: Verdict,
}

#[derive(Clone, Debug, Serialize)]
pub struct FigureComparison {
    pub key: String,
    pub label: String,
    pub unit: String,
    pub lower_is_better: bool,
    pub variants: Vec<VariantFigure>,
}

/// One evaluation set's comparison and the constant predictors on its maps.
#[derive(Clone, Debug, Serialize)]
pub struct SetComparison {
    pub name: String,
    pub maps: usize,
    pub shift: String,
    pub crops: Vec<f64>,
    /// Mean AbsRel of the maps as given (%), the same for every variant.
    pub absrel_input: f64,
    /// Median |vertical FOV error| of the initial guess and of the best constant FOV (deg).
    pub fov_error_guess: f64,
    pub fov_error_constant: f64,
    /// Median relative focal error of the best constant FOV (%), the figure the networks
    /// alone are read against.
    pub focal_error_constant: f64,
    pub figures: Vec<FigureComparison>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub study: String,
    pub baseline: String,
    pub seeds: Vec<u64>,
    pub initial_fov: f64,
    pub sets: Vec<SetComparison>,
}

impl Comparison {
    pub fn of(study: &StudyConfig, results: &[VariantResult]) -> Self {
        let baseline = results.first().map_or(String::new(), |r| r.name.clone());
        let seeds = results.first().map_or(Vec::new(), |r| r.seeds.iter().map(|s| s.seed).collect());
        let sets = study
            .eval
            .sets
            .iter()
            .enumerate()
            .map(|(i, set)| {
                let first = results.first().and_then(|r| r.seeds.first()).map(|s| &s.reports[i]);
                let figures = FIGURES
                    .iter()
                    .map(|f| {
                        let values = |r: &VariantResult| r.seeds.iter().map(|s| (f.value)(&s.reports[i])).collect::<Vec<f64>>();
                        let base = results.first().map(values).unwrap_or_default();
                        let variants = results
                            .iter()
                            .enumerate()
                            .map(|(k, r)| {
                                let v = values(r);
                                let (difference, verdict) = if k == 0 {
                                    (None, Verdict::Baseline)
                                } else {
                                    let d = Interval::paired(&v, &base);
                                    (Some(d), Verdict::of(&d, f.lower_is_better))
                                };
                                VariantFigure { variant: r.name.clone(), interval: Interval::of(&v), values: v, difference, verdict }
                            })
                            .collect();
                        let label = if f.key == "absrel" && set.unshifted() { "AbsRel of maps that need no correction, default recovery" } else { f.label };
                        FigureComparison { key: f.key.into(), label: label.into(), unit: f.unit.into(), lower_is_better: f.lower_is_better, variants }
                    })
                    .collect();
                SetComparison {
                    name: set.name.clone(),
                    maps: first.map_or(0, |r| r.frames),
                    shift: set.shift().describe(),
                    crops: set.crops.clone(),
                    absrel_input: first.map_or(f64::NAN, |r| 100.0 * r.overall().absrel_input),
                    fov_error_guess: first.map_or(f64::NAN, |r| r.focal_row("guess").fov_median),
                    fov_error_constant: first.map_or(f64::NAN, |r| r.focal_row("constant").fov_median),
                    focal_error_constant: first.map_or(f64::NAN, |r| 100.0 * r.focal_row("constant").rel_median),
                    figures,
                }
            })
            .collect();
        Self { study: study.name.clone(), baseline, seeds, initial_fov: study.eval.initial_fov, sets }
    }
}

fn number(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2}")
    } else {
        "-".into()
    }
}

fn interval(i: &Interval) -> String {
    if i.is_defined() {
        format!("{} [{}, {}]", number(i.mean), number(i.lo), number(i.hi))
    } else {
        number(i.mean)
    }
}

fn signed(i: &Interval) -> String {
    let s = |x: f64| if x.is_finite() { format!("{x:+.2}") } else { "-".into() };
    if i.is_defined() {
        format!("{} [{}, {}]", s(i.mean), s(i.lo), s(i.hi))
    } else {
        s(i.mean)
    }
}

/// The comparison as markdown.
pub fn comparison_markdown(c: &Comparison) -> String {
    let mut s = String::new();
    let n_variants = c.sets.first().and_then(|s| s.figures.first()).map_or(0, |f| f.variants.len());
    let _ = writeln!(
        s,
        "## Study {}: {} variants x {} seeds ({}), through the user's path\n\nEvery trained pair recovers every map with `pcmf infer`'s default recovery from a {}-degree initial FOV. \
         Each figure: the mean over the seeds and its 95 % interval (Student's t); the difference against `{}` is paired by seed. \
         A verdict needs the whole interval of the difference on one side of 0.\n",
        c.study,
        n_variants,
        c.seeds.len(),
        c.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
        c.initial_fov,
        c.baseline
    );
    for set in &c.sets {
        let crops = set.crops.iter().map(f64::to_string).collect::<Vec<_>>().join(" / ");
        let _ = writeln!(s, "### {}: {} maps (crops {crops}), {}\n", set.name, set.maps, set.shift);
        let _ = writeln!(
            s,
            "Constant predictors on these maps: AbsRel as given {} %; median |vFOV error| of the {}-degree guess {} deg, of the best constant FOV {} deg (median focal error {} %).\n",
            number(set.absrel_input),
            c.initial_fov,
            number(set.fov_error_guess),
            number(set.fov_error_constant),
            number(set.focal_error_constant)
        );
        let _ = writeln!(s, "| figure | variant | mean [95 % interval] | per seed | against {} [95 % interval] | verdict |", c.baseline);
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for f in &set.figures {
            let unit = if f.unit.is_empty() { String::new() } else { format!(" ({})", f.unit) };
            for v in &f.variants {
                let _ = writeln!(
                    s,
                    "| {}{unit} | {} | {} | {} | {} | {} |",
                    f.label,
                    v.variant,
                    interval(&v.interval),
                    v.values.iter().map(|x| number(*x)).collect::<Vec<_>>().join(", "),
                    v.difference.as_ref().map_or("-".into(), signed),
                    v.verdict.text()
                );
            }
        }
        let _ = writeln!(s);
    }
    s
}

/// Writes `comparison.md`, `comparison.json` and `<set>-<figure>.png` into `out`.
pub fn write(study: &StudyConfig, out: &Path, results: &[VariantResult]) -> Result<()> {
    let c = Comparison::of(study, results);
    crate::util::atomic::write_bytes(&out.join("comparison.md"), comparison_markdown(&c).as_bytes())?;
    crate::util::atomic::write_bytes(&out.join("comparison.json"), serde_json::to_string_pretty(&c)?.as_bytes())?;
    for set in &c.sets {
        for f in &set.figures {
            let unit = if f.unit.is_empty() { String::new() } else { format!(" ({})", f.unit) };
            StripPlot {
                title: &format!("{}: {} ({} maps)", set.name, f.label, set.maps),
                y_label: &format!("{}{unit}", f.key),
                strips: f
                    .variants
                    .iter()
                    .map(|v| Strip { name: v.variant.clone(), values: v.values.clone(), interval: (v.interval.mean, v.interval.lo, v.interval.hi) })
                    .collect(),
            }
            .write_png(&out.join(format!("{}-{}.png", set.name, f.key)))?;
        }
    }
    Ok(())
}
