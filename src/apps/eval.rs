//! `pcmf eval`: the trained PCM measured through the user's path (contract v2, I5;
//! `docs/contract.md`, "Evaluation").
//!
//! Each ground-truth frame (optionally centre-cropped to a narrower FOV) is perturbed the
//! way a depth model errs: a random scale and an unknown shift, either drawn from the
//! shift network's training distribution on the scale-free truth (as the factory draws
//! D*) or a metric shift in metres. The perturbed map goes through the very recovery
//! `pcmf infer` runs ([`Pcm::prepare`] and [`Pcm::recover`]: normalise, focal, shift,
//! focal, from a fixed initial FOV that knows nothing of the frame), and the corrected
//! depth is scored against the truth after a scale-only fit (paper, Table 2). Beside the
//! network: the input itself, the true-target correction (0 by construction) and a
//! constant-shift predictor (the mean training target); for the focal, the initial guess
//! itself and the best constant FOV.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{AppError, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::apps::infer::{FocalMethod, Pcm, RecoverOptions};
use crate::factory::config::BuildConfig;
use crate::geometry::camera::{focal_from_fov, fov_from_focal, Intrinsics};
use crate::sample::{percentile, NetworkMap, TaskConfig};
use crate::sources::decode::Plane;
use crate::sources::frame::Frame;
use crate::util::plot::{LinePlot, Series};

/// How the unknown shift of a test map is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TestShift {
    /// p = scale * (d* / s + D*), D* from this distribution and s the truth's scale
    /// statistic: the factory's perturbation (the store's `[shift]` config).
    Relative(TaskConfig),
    /// p = scale * (d* + b), b ~ U(lo, hi) metres (lo = hi: a fixed shift).
    Metric([f64; 2]),
}

impl TestShift {
    /// `--shift-m`: one value (a fixed metric shift) or LO,HI; without it, `trained` (the
    /// distribution the shift network was trained on).
    pub fn from_metres(shift_m: Option<&[f64]>, trained: TaskConfig) -> Result<Self> {
        Ok(match shift_m {
            Some([b]) => TestShift::Metric([*b, *b]),
            Some([lo, hi]) if lo <= hi => TestShift::Metric([*lo, *hi]),
            Some(v) => return Err(AppError::Run(format!("--shift-m {v:?} is not LO,HI"))),
            None => TestShift::Relative(trained),
        })
    }

    fn range(&self) -> [f64; 2] {
        match self {
            TestShift::Relative(t) => t.range,
            TestShift::Metric(r) => *r,
        }
    }

    pub fn describe(&self) -> String {
        match self {
            TestShift::Relative(t) => format!("D* ~ {:?}({}, {}) on the scale-free truth", t.distribution, t.range[0], t.range[1]),
            TestShift::Metric([lo, hi]) if lo == hi => format!("a metric shift of {lo} m"),
            TestShift::Metric([lo, hi]) => format!("a metric shift b ~ U({lo}, {hi}) m"),
        }
    }
}

pub struct EvalOptions {
    pub out: PathBuf,
    pub seed: u64,
    pub shift: TestShift,
    /// The test map's unknown scale: log-uniform over this range.
    pub scale_range: [f64; 2],
    /// The initial vertical FOV of the recovery (degrees; the reference's 60).
    pub initial_fov: f64,
    /// Initial FOVs (degrees) of the robustness sweep, each a whole recovery.
    pub initial_fovs: Vec<f64>,
    /// Centre crops, as fractions of width and height (1 = the frame as it is): frames of
    /// narrower FOV from the same data.
    pub crops: Vec<f64>,
    pub bins: usize,
    pub progress: bool,
}

impl EvalOptions {
    /// The standard evaluation: from 60 degrees, a sweep over 20, 30, .., 70 degrees, the
    /// frames uncropped, scales log-uniform in [0.5, 2], five bins.
    pub fn new(out: PathBuf, seed: u64, shift: TestShift, progress: bool) -> Self {
        Self {
            out,
            seed,
            shift,
            scale_range: [0.5, 2.0],
            initial_fov: 60.0,
            initial_fovs: (0..=5).map(|i| 20.0 + 10.0 * i as f64).collect(),
            crops: vec![1.0],
            bins: 5,
            progress,
        }
    }
}

/// The recoveries every map goes through, in table order: the keys of [`MethodResult`],
/// with their labels and options. The reference's single round comes first; the default
/// recovery (`pcmf infer` without options) is `auto`, last.
pub fn methods() -> Vec<(&'static str, &'static str, RecoverOptions)> {
    vec![
        ("reference", "networks: focal, shift, focal (the reference)", RecoverOptions::reference()),
        ("converge", "networks: passes until the focal settles", RecoverOptions::with_method(FocalMethod::Net)),
        ("planes", "plane solver (no training)", RecoverOptions::with_method(FocalMethod::Planes)),
        ("both", "solver where its planes agree, else the networks", RecoverOptions::with_method(FocalMethod::Both)),
        ("auto", "auto: solver where it is sure, networks elsewhere (default)", RecoverOptions::default()),
    ]
}

/// The key of the default recovery in [`methods`].
pub const MAIN: &str = "auto";

/// One recovery of one map.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodResult {
    pub key: String,
    /// The recovered shift T (normalised units) and the scale-aligned AbsRel it leaves.
    pub target: f64,
    pub absrel: f64,
    /// From `initial_fov`: relative focal error, |vertical FOV error| (deg), the FOV found.
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
    pub recovered_fov_deg: f64,
    /// Passes run (network and solver) and whether the recovery converged (see
    /// [`crate::apps::infer::Recovery::converged`]).
    pub passes: usize,
    pub converged: bool,
    /// From each initial FOV of the sweep.
    pub sweep_rel_error: Vec<f64>,
    pub sweep_fov_error_deg: Vec<f64>,
    /// Who decided the focal and the shift (`planes`, `networks`, `guess` / `none`).
    pub focal_by: String,
    pub shift_by: String,
}

/// One evaluated map's figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameResult {
    pub source: String,
    pub id: String,
    pub crop: f64,
    pub width: usize,
    pub height: usize,
    pub true_fov_deg: f64,
    /// D* (relative) or b in metres (metric).
    pub shift_draw: f64,
    pub scale: f64,
    /// The true target T of the map after the inference normalisation, and the default
    /// recovery's.
    pub true_target: f64,
    pub predicted_target: f64,
    /// The constant predictor's T for this map (the mean training target, capped).
    pub constant_target: f64,
    /// Scale-aligned AbsRel against the truth: the input map, the default recovery's
    /// correction, the true-target correction and the constant predictor's.
    pub absrel_input: f64,
    pub absrel_corrected: f64,
    pub absrel_true_target: f64,
    pub absrel_constant: f64,
    /// Pixels with true depth that the perturbation left without data (p <= 0).
    pub lost_pixels: usize,
    /// The default recovery from `initial_fov`: relative error and |vertical FOV error| (deg).
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
    pub recovered_fov_deg: f64,
    /// Every recovery of [`methods`], in order.
    pub methods: Vec<MethodResult>,
    /// The plane solver's confidences for this map (see [`crate::apps::planes::Solution`]).
    pub solver_focal_confidence: f64,
    pub solver_shift_confidence: f64,
    pub solver_bend: f64,
}

impl FrameResult {
    pub fn method(&self, key: &str) -> &MethodResult {
        self.methods.iter().find(|m| m.key == key).expect("every method is evaluated")
    }
}

/// AbsRel of `pred` after the least-squares scale s = <pred, gt> / <pred, pred>.
pub fn absrel_scale_aligned(pred: &[f64], gt: &[f64]) -> f64 {
    let (pg, pp) = pred.iter().zip(gt).fold((0.0, 0.0), |(pg, pp), (p, g)| (pg + p * g, pp + p * p));
    let s = if pp > 0.0 { pg / pp } else { 0.0 };
    pred.iter().zip(gt).map(|(p, g)| (s * p - g).abs() / g).sum::<f64>() / gt.len().max(1) as f64
}

/// Scale-aligned AbsRel of the corrected map N(p) - `t` against `truth`, over the pixels
/// where both the map `p` and the truth have data. N(p) is recomputed in f64 from `p`
/// and the map's normalisation, so the true target scores 0 to rounding.
pub fn absrel_of_correction(p: &[f32], map: &NetworkMap, t: f64, truth: &[f32]) -> f64 {
    let (o, s) = (map.norm.offset, map.norm.scale);
    let (pred, gt): (Vec<f64>, Vec<f64>) = p.iter().zip(truth).filter(|(&p, &g)| p > 0.0 && g > 0.0).map(|(&p, &g)| ((p as f64 - o) / s - t, g as f64)).unzip();
    absrel_scale_aligned(&pred, &gt)
}

/// Scale-aligned AbsRel of the map `p` itself.
pub fn absrel_of_map(p: &[f32], truth: &[f32]) -> f64 {
    let (pred, gt): (Vec<f64>, Vec<f64>) = p.iter().zip(truth).filter(|(&p, &g)| p > 0.0 && g > 0.0).map(|(&p, &g)| (p as f64, g as f64)).unzip();
    absrel_scale_aligned(&pred, &gt)
}

/// The centre `fraction` of a frame (width and height), with its intrinsics: the same
/// focal over a smaller image, so a narrower FOV.
pub fn crop_centre(frame: &Frame, fraction: f64) -> Frame {
    if fraction >= 1.0 {
        return frame.clone();
    }
    let (w, h) = (((frame.width as f64 * fraction).round() as usize).max(1), ((frame.height as f64 * fraction).round() as usize).max(1));
    frame.cropped((frame.width - w) / 2, (frame.height - h) / 2, w, h)
}

/// The test map of a frame: its perturbed depth and the shift in the map's units.
pub fn perturbed_map(pcm: &Pcm, frame: &Frame, shift: &TestShift, scale: f64, rng: &mut impl rand::Rng) -> (Vec<f32>, f64, f64) {
    let mode = pcm.normalisation.mode;
    let (s0, draw) = match shift {
        TestShift::Relative(t) => (percentile(&frame.depth_m, mode.truth_quantile()), t.draw(rng)),
        TestShift::Metric([lo, hi]) => (1.0, if lo == hi { *lo } else { rng.random_range(*lo..*hi) }),
    };
    let p = frame.depth_m.iter().map(|&d| {
        let v = scale * (d as f64 / s0 + draw);
        if d > 0.0 && v > 0.0 {
            v as f32
        } else {
            0.0
        }
    });
    (p.collect(), draw, scale * draw)
}

/// Evaluates one (cropped) frame through the user's path.
pub fn eval_frame(pcm: &Pcm, frame: &Frame, crop: f64, opts: &EvalOptions) -> Result<FrameResult> {
    let path = Path::new(&frame.id);
    let mut rng = crate::util::seed::rng(opts.seed, &[b"eval", frame.source.as_bytes(), frame.id.as_bytes(), &crop.to_le_bytes()]);
    let [lo, hi] = opts.scale_range;
    let scale = if lo == hi { lo } else { rng.random_range(lo.ln()..hi.ln()).exp() };
    let (p, shift_draw, shift_p) = perturbed_map(pcm, frame, &opts.shift, scale, &mut rng);
    let plane = Plane { width: frame.width, height: frame.height, data: p };
    let map = pcm.prepare(&plane, path)?;
    let p = &plane.data;
    let true_target = map.norm.target_for(shift_p);

    let (w, h) = (frame.width, frame.height);
    let truth = &frame.depth_m;
    let fy = frame.intrinsics.fy;
    let fov_true = fov_from_focal(fy, h);
    let errors = |f: f64| ((f - fy).abs() / fy, (fov_from_focal(f, h) - fov_true).abs());
    let mut methods = Vec::new();
    // The solver does not depend on the initial guess: solved once, reused by every method
    // and every initial FOV of the sweep.
    let f_main = focal_from_fov(opts.initial_fov, h);
    let solution = pcm.solve_planes(&map, &Intrinsics::centred(f_main, f_main, w, h), &RecoverOptions::default().planes);
    for (key, _, o) in crate::apps::eval::methods() {
        let recover_from = |fov: f64| {
            let f0 = focal_from_fov(fov, h);
            pcm.recover_with(&map, &Intrinsics::centred(f0, f0, w, h), &o, Some(&solution))
        };
        let r = recover_from(opts.initial_fov)?;
        let (mut sweep_rel, mut sweep_fov) = (Vec::new(), Vec::new());
        for &fov0 in &opts.initial_fovs {
            let f = if fov0 == opts.initial_fov { r.focal_px } else { recover_from(fov0)?.focal_px };
            let (rel, fov) = errors(f);
            sweep_rel.push(rel);
            sweep_fov.push(fov);
        }
        let (focal_rel_error, fov_error_deg) = errors(r.focal_px);
        methods.push(MethodResult {
            key: key.to_string(),
            target: r.shift,
            absrel: absrel_of_correction(p, &map, r.shift, truth),
            focal_rel_error,
            fov_error_deg,
            recovered_fov_deg: r.fov_vertical_deg,
            passes: r.steps.len(),
            converged: r.converged,
            sweep_rel_error: sweep_rel,
            sweep_fov_error_deg: sweep_fov,
            focal_by: r.decision.focal.to_string(),
            shift_by: r.decision.shift.to_string(),
        });
    }
    let main = methods.iter().find(|m| m.key == MAIN).expect("the default recovery is evaluated").clone();
    // The constant predictor replaces the shift network inside the same recovery, cap included.
    let constant = pcm.shift_mean.clamp(pcm.shift_range[0], pcm.shift_range[1]).min(pcm.shift_cap(&map));
    Ok(FrameResult {
        source: frame.source.clone(),
        id: frame.id.clone(),
        crop,
        width: w,
        height: h,
        true_fov_deg: fov_true,
        shift_draw,
        scale,
        true_target,
        predicted_target: main.target,
        constant_target: constant,
        absrel_input: absrel_of_map(p, truth),
        absrel_corrected: main.absrel,
        absrel_true_target: absrel_of_correction(p, &map, true_target, truth),
        absrel_constant: absrel_of_correction(p, &map, constant, truth),
        lost_pixels: truth.iter().zip(p).filter(|(&d, &q)| d > 0.0 && q <= 0.0).count(),
        focal_rel_error: main.focal_rel_error,
        fov_error_deg: main.fov_error_deg,
        recovered_fov_deg: main.recovered_fov_deg,
        methods,
        solver_focal_confidence: solution.focal_confidence,
        solver_shift_confidence: solution.shift_confidence,
        solver_bend: solution.bend,
    })
}

/// Shift figures of a group of maps (all, a true-shift bin, a crop).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShiftRow {
    pub label: String,
    pub n: usize,
    pub absrel_input: f64,
    /// The default recovery's.
    pub absrel_corrected: f64,
    /// The other recoveries': the reference order, the converged networks, the plane solver,
    /// both.
    pub absrel_reference: f64,
    pub absrel_converge: f64,
    pub absrel_planes: f64,
    pub absrel_both: f64,
    pub absrel_constant: f64,
    pub absrel_true_target: f64,
    /// Mean |T_hat - T| of the default recovery and of the constant predictor.
    pub target_l1: f64,
    pub target_l1_constant: f64,
}

impl ShiftRow {
    fn of(label: String, rs: &[&FrameResult]) -> Self {
        Self {
            label,
            n: rs.len(),
            absrel_input: mean(rs.iter().map(|r| r.absrel_input)),
            absrel_corrected: mean(rs.iter().map(|r| r.absrel_corrected)),
            absrel_reference: mean(rs.iter().map(|r| r.method("reference").absrel)),
            absrel_converge: mean(rs.iter().map(|r| r.method("converge").absrel)),
            absrel_planes: mean(rs.iter().map(|r| r.method("planes").absrel)),
            absrel_both: mean(rs.iter().map(|r| r.method("both").absrel)),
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
    /// `reference`, `converge`, `planes`, `both` (see [`methods`]), `guess` or `constant`.
    pub key: String,
    pub label: String,
    pub rel_mean: f64,
    pub rel_median: f64,
    pub fov_mean: f64,
    pub fov_median: f64,
    pub auc: [f64; 3],
}

/// AUC of the error curve up to `t`: the mean of max(0, 1 - e / t).
pub fn auc(errors: &[f64], t: f64) -> f64 {
    mean(errors.iter().map(|e| (1.0 - e / t).max(0.0)))
}

impl FocalRow {
    fn of(key: &str, label: String, rel: impl Iterator<Item = f64>, fov: impl Iterator<Item = f64>) -> Self {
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
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
    pub input: f64,
    pub solver: f64,
    pub networks: f64,
    pub auto: f64,
}

/// The confidence bins of the reliability tables (the last edge takes in 1).
pub const CONFIDENCE_EDGES: [f64; 6] = [0.0, 0.01, 0.25, 0.5, 0.75, 1.0];

/// The rows of one reliability table: the focal's (`initial_fov` given: the guess's error is
/// the input's) or the shift's.
fn reliability(results: &[FrameResult], confidence: fn(&FrameResult) -> f64, initial_fov: Option<f64>) -> Vec<ReliabilityRow> {
    let focal = initial_fov.is_some();
    let error = |m: &MethodResult| if focal { m.fov_error_deg } else { m.absrel };
    CONFIDENCE_EDGES
        .windows(2)
        .enumerate()
        .map(|(b, e)| {
            let last = b + 2 == CONFIDENCE_EDGES.len();
            let inside: Vec<&FrameResult> =
                results.iter().filter(|r| confidence(r) >= e[0] && (confidence(r) < e[1] || last && confidence(r) <= e[1])).collect();
            let stat = |f: &dyn Fn(&FrameResult) -> f64| {
                let mut v: Vec<f64> = inside.iter().map(|r| f(r)).collect();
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
                input: stat(&|r| match initial_fov {
                    Some(fov) => (fov - r.true_fov_deg).abs(),
                    None => r.absrel_input,
                }),
                solver: stat(&|r| error(r.method("planes"))),
                networks: stat(&|r| error(r.method("converge"))),
                auto: stat(&|r| error(r.method(MAIN))),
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

fn row<'a>(rows: &'a [FocalRow], key: &str) -> &'a FocalRow {
    rows.iter().find(|r| r.key == key).expect("every predictor has a row")
}

impl SweepRow {
    pub fn row(&self, key: &str) -> &FocalRow {
        row(&self.rows, key)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    pub frames: usize,
    pub skipped: usize,
    pub shift: TestShift,
    pub scale_range: [f64; 2],
    pub crops: Vec<f64>,
    pub initial_fov: f64,
    /// The constant-shift predictor's T (the mean training target; per map at most the
    /// shift cap, as the network's output).
    pub constant_target: f64,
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
    /// Every recovery of [`methods`] from `initial_fov`, then the initial guess itself and
    /// the best constant FOV.
    pub focal_rows: Vec<FocalRow>,
    /// Share of maps where the plane solver's planes agreed on a focal.
    pub solver_share: f64,
    pub best_constant_fov: f64,
    pub sweep: Vec<SweepRow>,
    pub per_frame: Vec<FrameResult>,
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

/// The constant vertical FOV (0.25-degree steps, 5-150) with the lowest mean |FOV error|.
fn best_constant_fov(results: &[FrameResult]) -> f64 {
    (20..=600)
        .map(|i| i as f64 * 0.25)
        .min_by(|a, b| {
            let cost = |c: f64| mean(results.iter().map(|r| (c - r.true_fov_deg).abs()));
            cost(*a).total_cmp(&cost(*b))
        })
        .unwrap_or(60.0)
}

/// Evaluates frames in parallel (decoding and clouds; the networks run one at a time).
pub fn evaluate(pcm: &Pcm, frames: Vec<Box<dyn Fn() -> Result<Frame> + Send + Sync + '_>>, opts: &EvalOptions) -> Result<Report> {
    let pb = if opts.progress { ProgressBar::new((frames.len() * opts.crops.len()) as u64) } else { ProgressBar::hidden() };
    pb.set_style(ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} maps ({per_sec}, eta {eta})").expect("template").progress_chars("=> "));
    let outcomes: Vec<Vec<Result<FrameResult>>> = frames
        .par_iter()
        .map(|read| match read() {
            Ok(f) => opts
                .crops
                .iter()
                .map(|&c| {
                    let r = eval_frame(pcm, &crop_centre(&f, c), c, opts);
                    pb.inc(1);
                    r
                })
                .collect(),
            Err(e) => {
                pb.inc(opts.crops.len() as u64);
                vec![Err(e)]
            }
        })
        .collect();
    pb.finish_and_clear();
    let mut results = Vec::new();
    let mut skipped = 0;
    for o in outcomes.into_iter().flatten() {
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
    if results.is_empty() {
        return Err(AppError::Run(format!("no frame could be evaluated ({skipped} skipped)")));
    }
    let constant = pcm.shift_mean.clamp(pcm.shift_range[0], pcm.shift_range[1]);
    let all: Vec<&FrameResult> = results.iter().collect();
    let mut shift_rows = vec![ShiftRow::of("all".into(), &all)];
    let [lo, hi] = opts.shift.range();
    if hi > lo {
        let w = (hi - lo) / opts.bins as f64;
        for b in 0..opts.bins {
            let (a, z) = (lo + b as f64 * w, lo + (b + 1) as f64 * w);
            let inside: Vec<&FrameResult> =
                results.iter().filter(|r| r.shift_draw >= a && (r.shift_draw < z || (b == opts.bins - 1 && r.shift_draw <= z))).collect();
            shift_rows.push(ShiftRow::of(format!("{a:.2} .. {z:.2}"), &inside));
        }
    }
    let crop_rows = if opts.crops.len() > 1 {
        opts.crops.iter().map(|&c| ShiftRow::of(format!("crop {c}"), &results.iter().filter(|r| r.crop == c).collect::<Vec<_>>())).collect()
    } else {
        Vec::new()
    };
    let mut names: Vec<&str> = Vec::new();
    for r in &results {
        if !names.contains(&r.source.as_str()) {
            names.push(&r.source);
        }
    }
    let source_rows = if names.len() > 1 {
        names.iter().map(|&n| ShiftRow::of(format!("source {n}"), &results.iter().filter(|r| r.source == n).collect::<Vec<_>>())).collect()
    } else {
        Vec::new()
    };
    let focal_reliability = reliability(&results, |r| r.solver_focal_confidence, Some(opts.initial_fov));
    let shift_reliability = reliability(&results, |r| r.solver_shift_confidence, None);
    let guess_errors = |fov0: f64| {
        let rel: Vec<f64> = results
            .iter()
            .map(|r| {
                let (f, ft) = (focal_from_fov(fov0, r.height), focal_from_fov(r.true_fov_deg, r.height));
                (f - ft).abs() / ft
            })
            .collect();
        let fov: Vec<f64> = results.iter().map(|r| (fov0 - r.true_fov_deg).abs()).collect();
        (rel, fov)
    };
    let best = best_constant_fov(&results);
    let rows_from = |fov0: f64, sweep: Option<usize>| {
        let mut rows: Vec<FocalRow> = methods()
            .into_iter()
            .map(|(key, label, _)| {
                let pick = |r: &FrameResult| {
                    let m = r.method(key);
                    match sweep {
                        Some(i) => (m.sweep_rel_error[i], m.sweep_fov_error_deg[i]),
                        None => (m.focal_rel_error, m.fov_error_deg),
                    }
                };
                FocalRow::of(key, label.to_string(), results.iter().map(|r| pick(r).0), results.iter().map(|r| pick(r).1))
            })
            .collect();
        let (g_rel, g_fov) = guess_errors(fov0);
        rows.push(FocalRow::of("guess", format!("the {fov0:.0}-degree guess itself"), g_rel.into_iter(), g_fov.into_iter()));
        rows
    };
    let mut focal_rows = rows_from(opts.initial_fov, None);
    let (b_rel, b_fov) = guess_errors(best);
    focal_rows.push(FocalRow::of("constant", format!("best constant FOV ({best:.2} deg, chosen on these frames)"), b_rel.into_iter(), b_fov.into_iter()));
    let sweep = opts.initial_fovs.iter().enumerate().map(|(i, &fov0)| SweepRow { initial_fov: fov0, rows: rows_from(fov0, Some(i)) }).collect();
    let solver_share = mean(results.iter().map(|r| r.method("planes").converged as u8 as f64));
    Ok(Report {
        frames: results.len(),
        skipped,
        shift: opts.shift.clone(),
        scale_range: opts.scale_range,
        crops: opts.crops.clone(),
        initial_fov: opts.initial_fov,
        constant_target: constant,
        shift_rows,
        crop_rows,
        source_rows,
        focal_reliability,
        shift_reliability,
        focal_rows,
        solver_share,
        best_constant_fov: best,
        sweep,
        per_frame: results,
    })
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
            "## Shift recovery through the user's path ({} maps, {}, scale ~ logU({}, {}), crops {:?}, from {:.0} deg)\n",
            self.frames,
            self.shift.describe(),
            self.scale_range[0],
            self.scale_range[1],
            self.crops,
            self.initial_fov
        );
        let _ = writeln!(s, "Scale-aligned AbsRel against the truth; in brackets the share of the input's AbsRel removed. Networks: the reference's focal, shift, focal, and passes until the focal settles; planes: the plane solver alone; both: the solver where its planes agree, the networks elsewhere; auto (the default of pcmf infer): the solver where it is sure, the networks elsewhere, their shift turned down where it bends the planes.\n");
        let row = |s: &mut String, r: &ShiftRow| {
            // The change relative to the input means nothing when the input is already right.
            let pc = |a: f64| {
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
            let _ = writeln!(s, "Maps binned by the solver's focal confidence: median |vertical FOV error| (deg) of the {:.0}-degree guess, the solver, the converged networks and the auto recovery (default; it takes the solver's focal from confidence {:.2}).\n", self.initial_fov, crate::apps::infer::DEFAULT_TRUST_FOCAL);
            let _ = writeln!(s, "| focal confidence | n | guess | solver | networks | auto |\n|---|---|---|---|---|---|");
            for r in &self.focal_reliability {
                let _ = writeln!(s, "| {:.2} .. {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.2} |", r.lo, r.hi, r.n, r.input, r.solver, r.networks, r.auto);
            }
            let _ = writeln!(s, "\nMaps binned by the solver's shift confidence (0: the planes do not constrain the shift, or the map is as flat as given): mean scale-aligned AbsRel.\n");
            let _ = writeln!(s, "| shift confidence | n | input | solver | networks | auto |\n|---|---|---|---|---|---|");
            for r in &self.shift_reliability {
                let _ = writeln!(
                    s,
                    "| {:.2} .. {:.2} | {} | {:.2} % | {:.2} % | {:.2} % | {:.2} % |",
                    r.lo,
                    r.hi,
                    r.n,
                    100.0 * r.input,
                    100.0 * r.solver,
                    100.0 * r.networks,
                    100.0 * r.auto
                );
            }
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
        s
    }

    fn fov_min(&self) -> f64 {
        self.per_frame.iter().map(|r| r.true_fov_deg).fold(f64::INFINITY, f64::min)
    }

    fn fov_max(&self) -> f64 {
        self.per_frame.iter().map(|r| r.true_fov_deg).fold(f64::NEG_INFINITY, f64::max)
    }

    /// report.json, report.md and the plots, in `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| AppError::Run(format!("cannot create ({e}): {}", dir.display())))?;
        crate::util::atomic::write_bytes(&dir.join("report.json"), serde_json::to_string_pretty(self)?.as_bytes())?;
        crate::util::atomic::write_bytes(&dir.join("report.md"), self.markdown().as_bytes())?;
        let bins: Vec<&ShiftRow> = self.shift_rows.iter().skip(1).filter(|r| r.n > 0).collect();
        if !bins.is_empty() {
            let centre = |r: &ShiftRow| {
                let v: Vec<f64> = r.label.split(" .. ").filter_map(|x| x.parse().ok()).collect();
                0.5 * (v[0] + v[1])
            };
            let series = |name: &str, f: fn(&ShiftRow) -> f64| Series::new(name, bins.iter().map(|r| (centre(r), 100.0 * f(r))).collect());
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
                ],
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
            let series = |name: &str, f: fn(&ReliabilityRow) -> f64| Series::new(name, filled.iter().map(|r| (0.5 * (r.lo + r.hi), scale * f(r))).collect());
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

/// The frames `pcmf eval` scores: a store's held-out frames (re-read from its recorded
/// sources), else every frame of a build config (`config`, or the defaults) plus `sources`
/// (`KIND:PATH`); at most `max_frames`.
pub fn readers_for(store: Option<&Path>, config: Option<&Path>, sources: &[String], max_frames: Option<usize>) -> Result<Vec<Reader>> {
    if let Some(s) = store {
        return frame_readers(&store_build_config(s)?, true, max_frames);
    }
    let mut cfg = match config {
        Some(c) => BuildConfig::from_file(c)?,
        None => BuildConfig::defaults(),
    };
    let parsed: Vec<crate::sources::SourceConfig> =
        sources.iter().map(|s| crate::sources::SourceConfig::parse_cli(s)).collect::<std::result::Result<_, _>>()?;
    let threedmatch = parsed.iter().filter(|c| matches!(c, crate::sources::SourceConfig::ThreeDMatch(_))).count();
    for mut c in parsed {
        // Several 3DMatch-layout folders (one per sensor, as ../shared/data/real/validation):
        // each keeps its folder's name, so the report has a row per sensor.
        if let crate::sources::SourceConfig::ThreeDMatch(t) = &mut c {
            if threedmatch > 1 {
                if let Some(dir) = t.path.file_name().and_then(|n| n.to_str()) {
                    t.name = format!("{}/{dir}", t.name);
                }
            }
        }
        cfg.sources.push(c.into());
    }
    if cfg.sources.is_empty() {
        return Err(AppError::Run("nothing to evaluate: give --store, --source or a --config with [[sources]]".into()));
    }
    frame_readers(&cfg, false, max_frames)
}

/// A reader of one frame to evaluate.
pub type Reader = Box<dyn Fn() -> Result<Frame> + Send + Sync>;

/// Readers for the frames of a build config (see [`crate::factory::frame_readers`]).
pub fn frame_readers(cfg: &BuildConfig, held_out_only: bool, max_frames: Option<usize>) -> Result<Vec<Reader>> {
    let readers = crate::factory::frame_readers(cfg, held_out_only, max_frames)?;
    Ok(readers.into_iter().map(|r| Box::new(move || Ok(r()?)) as Reader).collect())
}

/// The build config a store was made with (see [`crate::factory::store_build_config`]).
pub fn store_build_config(store: &Path) -> Result<BuildConfig> {
    Ok(crate::factory::store_build_config(store)?)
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
            "recovered_fov_deg": 50.0, "methods": [method("planes", 0), method("converge", 1), method(MAIN, 2)],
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
