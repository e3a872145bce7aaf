//! `pcmf eval`: the paper's evaluations of a trained PCM on ground-truth RGB-D frames (a
//! store's held-out scenes, re-read from its recorded sources, or any source).
//!
//! - Shift recovery (paper, Table 2): each frame's normalised depth is shifted by a drawn
//!   D*; AbsRel after a scale-only least-squares alignment to the ground-truth depth,
//!   without (d_n + D*) and with (d_n + D* - D) the recovered shift, and with the true shift
//!   (d_n: the floor set by the normalisation itself), overall and by true-shift bin.
//! - Focal recovery: the cloud is unprojected with a* f* for a drawn a*; relative focal error
//!   and vertical-FOV error, overall and by a* bin; and from a fixed initial FOV of 20 to 70
//!   degrees regardless of the true one (paper, Fig. 4 right).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::build::list_sources;
use crate::camera::{focal_from_fov, fov_from_focal, Intrinsics};
use crate::config::BuildConfig;
use crate::frame::Frame;
use crate::infer::Pcm;
use crate::plot::{LinePlot, Series};
use crate::sample::Task;
use crate::sources::decode::Plane;
use crate::store::StoreReader;

pub struct EvalOptions {
    pub out: PathBuf,
    pub seed: u64,
    /// Ranges the test perturbations are drawn from (default: the training ranges).
    pub shift_range: [f64; 2],
    pub focal_range: [f64; 2],
    /// Initial FOVs (degrees) of the robustness sweep.
    pub initial_fovs: Vec<f64>,
    pub bins: usize,
    pub progress: bool,
}

impl EvalOptions {
    /// The standard evaluation: initial FOVs 20, 25, .., 70 degrees, five bins.
    pub fn new(out: PathBuf, seed: u64, shift_range: [f64; 2], focal_range: [f64; 2], progress: bool) -> Self {
        Self { out, seed, shift_range, focal_range, initial_fovs: (0..=10).map(|i| 20.0 + 5.0 * i as f64).collect(), bins: 5, progress }
    }
}

/// One frame's results.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameResult {
    pub source: String,
    pub id: String,
    pub true_shift: f64,
    pub predicted_shift: f64,
    pub absrel_without: f64,
    pub absrel_with: f64,
    pub absrel_true_shift: f64,
    pub true_scale: f64,
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
    /// Relative focal error from each initial FOV of the sweep.
    pub sweep_rel_error: Vec<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Bin {
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
    pub absrel_without: f64,
    pub absrel_with: f64,
    pub shift_l1: f64,
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    pub frames: usize,
    pub skipped: usize,
    pub shift_range: [f64; 2],
    pub focal_range: [f64; 2],
    pub absrel_without: f64,
    pub absrel_with: f64,
    pub absrel_true_shift: f64,
    pub shift_l1: f64,
    /// Mean |D* - mean D*|: the error of always predicting the mean shift.
    pub shift_l1_mean_predictor: f64,
    pub focal_rel_error_mean: f64,
    pub focal_rel_error_median: f64,
    pub fov_error_deg_mean: f64,
    pub fov_error_deg_median: f64,
    /// Relative focal error of always predicting the mean a*.
    pub focal_rel_error_mean_predictor: f64,
    pub shift_bins: Vec<Bin>,
    pub focal_bins: Vec<Bin>,
    pub initial_fovs: Vec<f64>,
    pub sweep_rel_error_median: Vec<f64>,
    pub sweep_rel_error_mean: Vec<f64>,
    pub per_frame: Vec<FrameResult>,
}

/// AbsRel of `pred` after the least-squares scale s = <pred, gt> / <pred, pred>.
pub fn absrel_scale_aligned(pred: &[f64], gt: &[f64]) -> f64 {
    let (pg, pp) = pred.iter().zip(gt).fold((0.0, 0.0), |(pg, pp), (p, g)| (pg + p * g, pp + p * p));
    let s = if pp > 0.0 { pg / pp } else { 0.0 };
    pred.iter().zip(gt).map(|(p, g)| (s * p - g).abs() / g).sum::<f64>() / gt.len().max(1) as f64
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Evaluates one frame (its depth in metres, its true intrinsics).
pub fn eval_frame(pcm: &Pcm, frame: &Frame, opts: &EvalOptions) -> Result<FrameResult> {
    let path = Path::new(&frame.id);
    let plane = Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() };
    let p = pcm.prepare(&plane, path)?;
    let mut rng = crate::seed::rng(opts.seed, &[b"eval", frame.source.as_bytes(), frame.id.as_bytes()]);
    let true_shift = rng.random_range(opts.shift_range[0]..=opts.shift_range[1]);
    let true_scale = rng.random_range(opts.focal_range[0]..=opts.focal_range[1]);
    let k = frame.intrinsics;

    // Shift: the network sees d_n + D* with the true focal.
    let (d, _) = pcm.predict(Task::Shift, &p, true_shift as f32, &k)?;
    let d = d.clamp(pcm.shift_range[0], pcm.shift_range[1]);
    let (mut gt, mut without, mut with, mut oracle) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (&z, &dm) in p.dn.iter().zip(&frame.depth_m) {
        if z.is_finite() && dm > 0.0 {
            gt.push(dm as f64);
            without.push(z as f64 + true_shift);
            with.push(z as f64 + true_shift - d);
            oracle.push(z as f64);
        }
    }

    // Focal: the network sees d_n unprojected with a* f*; f = a* f* / a.
    let (a, _) = pcm.predict(Task::Focal, &p, 0.0, &k.with_focal_scaled(true_scale))?;
    let clamp_a = |a: f64| a.clamp(pcm.focal_range[0], pcm.focal_range[1]);
    let f_hat = k.fy * true_scale / clamp_a(a);
    let rel = |f: f64| (f - k.fy).abs() / k.fy;
    let fov_true = fov_from_focal(k.fy, frame.height);
    let mut sweep = Vec::with_capacity(opts.initial_fovs.len());
    for &fov0 in &opts.initial_fovs {
        let f0 = focal_from_fov(fov0, frame.height);
        let k0 = Intrinsics { fx: f0 * k.fx / k.fy, fy: f0, ..k };
        let (a0, _) = pcm.predict(Task::Focal, &p, 0.0, &k0)?;
        sweep.push(rel(f0 / clamp_a(a0)));
    }
    Ok(FrameResult {
        source: frame.source.clone(),
        id: frame.id.clone(),
        true_shift,
        predicted_shift: d,
        absrel_without: absrel_scale_aligned(&without, &gt),
        absrel_with: absrel_scale_aligned(&with, &gt),
        absrel_true_shift: absrel_scale_aligned(&oracle, &gt),
        true_scale,
        focal_rel_error: rel(f_hat),
        fov_error_deg: (fov_from_focal(f_hat, frame.height) - fov_true).abs(),
        sweep_rel_error: sweep,
    })
}

fn bins(results: &[FrameResult], range: [f64; 2], n: usize, key: impl Fn(&FrameResult) -> f64) -> Vec<Bin> {
    let w = (range[1] - range[0]) / n as f64;
    (0..n)
        .map(|b| {
            let (lo, hi) = (range[0] + b as f64 * w, range[0] + (b + 1) as f64 * w);
            let inside: Vec<&FrameResult> = results.iter().filter(|r| {
                let k = key(r);
                k >= lo && (k < hi || (b == n - 1 && k <= hi))
            }).collect();
            Bin {
                lo,
                hi,
                n: inside.len(),
                absrel_without: mean(inside.iter().map(|r| r.absrel_without)),
                absrel_with: mean(inside.iter().map(|r| r.absrel_with)),
                shift_l1: mean(inside.iter().map(|r| (r.predicted_shift - r.true_shift).abs())),
                focal_rel_error: mean(inside.iter().map(|r| r.focal_rel_error)),
                fov_error_deg: mean(inside.iter().map(|r| r.fov_error_deg)),
            }
        })
        .collect()
}

/// Evaluates frames in parallel (decoding and clouds; the networks run one at a time).
pub fn evaluate(pcm: &Pcm, frames: Vec<Box<dyn Fn() -> Result<Frame> + Send + Sync + '_>>, opts: &EvalOptions) -> Result<Report> {
    let pb = if opts.progress { ProgressBar::new(frames.len() as u64) } else { ProgressBar::hidden() };
    pb.set_style(ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} frames ({per_sec}, eta {eta})")?.progress_chars("=> "));
    let outcomes: Vec<Result<FrameResult>> = frames
        .par_iter()
        .map(|read| {
            let r = read().and_then(|f| eval_frame(pcm, &f, opts));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let mut results = Vec::new();
    let mut skipped = 0;
    for o in outcomes {
        match o {
            Ok(r) => results.push(r),
            Err(e) => {
                skipped += 1;
                if opts.progress {
                    eprintln!("skipped: {e:#}");
                }
            }
        }
    }
    anyhow::ensure!(!results.is_empty(), "no frame could be evaluated ({skipped} skipped)");
    let mean_shift = mean(results.iter().map(|r| r.true_shift));
    let mean_scale = mean(results.iter().map(|r| r.true_scale));
    let n_fov = opts.initial_fovs.len();
    let report = Report {
        frames: results.len(),
        skipped,
        shift_range: opts.shift_range,
        focal_range: opts.focal_range,
        absrel_without: mean(results.iter().map(|r| r.absrel_without)),
        absrel_with: mean(results.iter().map(|r| r.absrel_with)),
        absrel_true_shift: mean(results.iter().map(|r| r.absrel_true_shift)),
        shift_l1: mean(results.iter().map(|r| (r.predicted_shift - r.true_shift).abs())),
        shift_l1_mean_predictor: mean(results.iter().map(|r| (r.true_shift - mean_shift).abs())),
        focal_rel_error_mean: mean(results.iter().map(|r| r.focal_rel_error)),
        focal_rel_error_median: median(&mut results.iter().map(|r| r.focal_rel_error).collect::<Vec<_>>()),
        fov_error_deg_mean: mean(results.iter().map(|r| r.fov_error_deg)),
        fov_error_deg_median: median(&mut results.iter().map(|r| r.fov_error_deg).collect::<Vec<_>>()),
        // Predicting a = mean a* gives f = a* f* / mean: relative error |a* / mean - 1|.
        focal_rel_error_mean_predictor: mean(results.iter().map(|r| (r.true_scale / mean_scale - 1.0).abs())),
        shift_bins: bins(&results, opts.shift_range, opts.bins, |r| r.true_shift),
        focal_bins: bins(&results, opts.focal_range, opts.bins, |r| r.true_scale),
        initial_fovs: opts.initial_fovs.clone(),
        sweep_rel_error_median: (0..n_fov).map(|i| median(&mut results.iter().map(|r| r.sweep_rel_error[i]).collect::<Vec<_>>())).collect(),
        sweep_rel_error_mean: (0..n_fov).map(|i| mean(results.iter().map(|r| r.sweep_rel_error[i]))).collect(),
        per_frame: results,
    };
    Ok(report)
}

impl Report {
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "## Shift recovery ({} frames, D* ~ U({}, {}))\n", self.frames, self.shift_range[0], self.shift_range[1]);
        let _ = writeln!(s, "| | AbsRel (scale-aligned) |\n|---|---|");
        let _ = writeln!(s, "| without shift recovery | {:.2} % |", 100.0 * self.absrel_without);
        let _ = writeln!(s, "| with the recovered shift | {:.2} % |", 100.0 * self.absrel_with);
        let _ = writeln!(s, "| with the true shift (floor) | {:.2} % |", 100.0 * self.absrel_true_shift);
        let _ = writeln!(s, "\nShift L1 {:.4} (mean predictor {:.4}, ratio {:.3}).\n", self.shift_l1, self.shift_l1_mean_predictor, self.shift_l1 / self.shift_l1_mean_predictor);
        let _ = writeln!(s, "| true shift | frames | AbsRel without | AbsRel with | shift L1 |\n|---|---|---|---|---|");
        for b in &self.shift_bins {
            let _ = writeln!(s, "| {:.2} .. {:.2} | {} | {:.2} % | {:.2} % | {:.4} |", b.lo, b.hi, b.n, 100.0 * b.absrel_without, 100.0 * b.absrel_with, b.shift_l1);
        }
        let _ = writeln!(s, "\n## Focal recovery (a* ~ U({}, {}))\n", self.focal_range[0], self.focal_range[1]);
        let _ = writeln!(
            s,
            "Relative focal error: mean {:.2} %, median {:.2} % (mean predictor {:.2} %); vertical FOV error: mean {:.2}, median {:.2} degrees.\n",
            100.0 * self.focal_rel_error_mean,
            100.0 * self.focal_rel_error_median,
            100.0 * self.focal_rel_error_mean_predictor,
            self.fov_error_deg_mean,
            self.fov_error_deg_median
        );
        let _ = writeln!(s, "| true scale a* | frames | focal error | FOV error (deg) |\n|---|---|---|---|");
        for b in &self.focal_bins {
            let _ = writeln!(s, "| {:.3} .. {:.3} | {} | {:.2} % | {:.2} |", b.lo, b.hi, b.n, 100.0 * b.focal_rel_error, b.fov_error_deg);
        }
        let _ = writeln!(s, "\n| initial FOV (deg) | median focal error | mean focal error |\n|---|---|---|");
        for (i, f) in self.initial_fovs.iter().enumerate() {
            let _ = writeln!(s, "| {f:.0} | {:.2} % | {:.2} % |", 100.0 * self.sweep_rel_error_median[i], 100.0 * self.sweep_rel_error_mean[i]);
        }
        s
    }

    /// report.json, report.md and the plots, in `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        crate::store::write_atomic(&dir.join("report.json"), serde_json::to_string_pretty(self)?.as_bytes())?;
        crate::store::write_atomic(&dir.join("report.md"), self.markdown().as_bytes())?;
        let centre = |b: &Bin| 0.5 * (b.lo + b.hi);
        LinePlot {
            title: "shift recovery: AbsRel by true shift",
            x_label: "true shift D*",
            y_label: "AbsRel (%)",
            series: vec![
                Series::new("without shift recovery", self.shift_bins.iter().map(|b| (centre(b), 100.0 * b.absrel_without)).collect()),
                Series::new("with the recovered shift", self.shift_bins.iter().map(|b| (centre(b), 100.0 * b.absrel_with)).collect()),
            ],
            log_y: false,
        }
        .write_png(&dir.join("shift-absrel.png"))?;
        LinePlot {
            title: "focal recovery: error by true focal scale",
            x_label: "true scale a*",
            y_label: "relative focal error (%)",
            series: vec![Series::new("recovered focal", self.focal_bins.iter().map(|b| (centre(b), 100.0 * b.focal_rel_error)).collect())],
            log_y: false,
        }
        .write_png(&dir.join("focal-error.png"))?;
        LinePlot {
            title: "focal recovery from a fixed initial FOV",
            x_label: "initial vertical FOV (degrees)",
            y_label: "relative focal error (%)",
            series: vec![
                Series::new("median", self.initial_fovs.iter().zip(&self.sweep_rel_error_median).map(|(f, e)| (*f, 100.0 * e)).collect()),
                Series::new("mean", self.initial_fovs.iter().zip(&self.sweep_rel_error_mean).map(|(f, e)| (*f, 100.0 * e)).collect()),
            ],
            log_y: false,
        }
        .write_png(&dir.join("focal-initial-fov.png"))?;
        Ok(())
    }
}

/// The build config a store was made with (its sources included), from its attributes.
pub fn store_build_config(store: &Path) -> Result<BuildConfig> {
    let r = StoreReader::open(store)?;
    let attrs = r.attributes();
    let mut cfg = attrs.get("config").cloned().context("store has no recorded config")?;
    let sources: Vec<serde_json::Value> = attrs
        .get("sources")
        .and_then(|s| s.as_array())
        .map(|a| a.iter().filter_map(|s| s.get("config").cloned()).collect())
        .unwrap_or_default();
    cfg.as_object_mut().context("store config is not a table")?.insert("sources".into(), sources.into());
    let text = toml::to_string(&cfg).with_context(|| format!("store config cannot be re-read: {}", store.display()))?;
    Ok(BuildConfig::from_toml(&text, &store.display().to_string())?)
}

/// Readers for the frames of a build config: the held-out ones only (`held_out_only`), at
/// most `max_frames`, in listing order.
pub fn frame_readers(cfg: &BuildConfig, held_out_only: bool, max_frames: Option<usize>) -> Result<Vec<Box<dyn Fn() -> Result<Frame> + Send + Sync>>> {
    let (sources, listed) = list_sources(cfg, false)?;
    let sources: std::sync::Arc<Vec<Box<dyn crate::sources::Source>>> = std::sync::Arc::new(sources);
    let mut out: Vec<Box<dyn Fn() -> Result<Frame> + Send + Sync>> = Vec::new();
    for l in listed.into_iter().filter(|l| !held_out_only || l.held_out) {
        if max_frames.is_some_and(|m| out.len() >= m) {
            break;
        }
        let sources = sources.clone();
        out.push(Box::new(move || Ok(sources[l.source as usize].read(&l.frame, false)?)));
    }
    Ok(out)
}
