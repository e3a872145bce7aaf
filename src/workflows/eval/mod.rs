//! `pcmf eval`: the trained PCM measured through the user's path (contract v2, I5;
//! `docs/contract.md`, "Evaluation").
//!
//! Each ground-truth frame (optionally centre-cropped to a narrower FOV) is perturbed the
//! way a depth model errs: a random scale and an unknown shift, either drawn from the
//! shift network's training distribution on the scale-free truth (as the factory draws
//! D*) or a metric shift in metres. The perturbed map goes through the very recovery
//! `pcmf infer` runs ([`crate::infer::Pcm::prepare`] and [`crate::infer::Pcm::recover`]: normalise, focal, shift,
//! focal, from a fixed initial FOV that knows nothing of the frame), and the corrected
//! depth is scored against the truth after a scale-only fit (paper, Table 2). Beside the
//! network: the input itself, the true-target correction (0 by construction) and a
//! constant-shift predictor (the mean training target); for the focal, the initial guess
//! itself and the best constant FOV.
//!
//! `run` perturbs, recovers and scores the maps, `metrics` holds the figures, `report` the
//! tables, markdown, JSON and plots.

mod metrics;
mod report;
mod results;
mod run;

pub use metrics::{absrel_of_correction, absrel_of_map, absrel_scale_aligned, auc};
pub use report::{FocalRow, GalleryEntry, ReliabilityRow, Report, ShiftRow, SweepRow, CONFIDENCE_EDGES};
pub use results::{FrameResult, MethodResult};
pub use run::{crop_centre, eval_frame, evaluate, perturbed_map};

use std::path::{Path, PathBuf};

use super::{Result, WorkflowError};
use serde::{Deserialize, Serialize};

use crate::factory::config::BuildConfig;
use crate::infer::{FocalMethod, RecoverOptions};
use crate::sample::TaskConfig;
use crate::sources::frame::Frame;

/// How the unknown shift of a test map is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TestShift {
    /// p = scale * (d* / s + D*), D* from this distribution and s the truth's scale
    /// statistic: the factory's perturbation (the store's `[shift]` config).
    Relative(TaskConfig),
    /// p = scale * (d* + b), b ~ U(lo, hi) metres (lo = hi: a fixed shift). Depth maps only.
    Metric([f64; 2]),
    /// p = scale * (m / median(m) + k), k ~ U(lo, hi), with m the truth as the networks'
    /// kind of map shows it (depth, or disparity 1 / d*): a shift as a share of the map's
    /// median, e.g. a disparity shift c = k median(1 / d*) (lo = hi: a fixed share; 0: the
    /// map is right).
    Share([f64; 2]),
}

impl TestShift {
    /// `--shift-m` (metres, depth maps), `--shift-share` (a share of the map's median) or
    /// `--shift-draw` (D* over another range, drawn as `trained` draws it), each one value or
    /// LO,HI; none: `trained`, the shift network's own training distribution. A fixed
    /// `--shift-draw` lets networks trained on different ranges be scored on the same maps.
    pub fn from_cli(shift_m: Option<&[f64]>, share: Option<&[f64]>, draw: Option<&[f64]>, trained: TaskConfig) -> Result<Self> {
        let range = |v: &[f64], flag: &str| match v {
            [b] => Ok([*b, *b]),
            [lo, hi] if lo <= hi => Ok([*lo, *hi]),
            v => Err(WorkflowError::Usage(format!("{flag} {v:?} is not LO,HI"))),
        };
        Ok(match (shift_m, share, draw) {
            (Some(v), None, None) => TestShift::Metric(range(v, "--shift-m")?),
            (None, Some(v), None) => TestShift::Share(range(v, "--shift-share")?),
            (None, None, Some(v)) => TestShift::Relative(TaskConfig { range: range(v, "--shift-draw")?, ..trained }),
            (None, None, None) => TestShift::Relative(trained),
            _ => return Err(WorkflowError::Usage("give one of --shift-m, --shift-share, --shift-draw".into())),
        })
    }

    fn range(&self) -> [f64; 2] {
        match self {
            TestShift::Relative(t) => t.range,
            TestShift::Metric(r) | TestShift::Share(r) => *r,
        }
    }

    pub fn describe(&self) -> String {
        match self {
            TestShift::Relative(t) => format!("D* ~ {:?}({}, {}) on the scale-free truth", t.distribution, t.range[0], t.range[1]),
            TestShift::Metric([lo, hi]) if lo == hi => format!("a metric shift of {lo} m"),
            TestShift::Metric([lo, hi]) => format!("a metric shift b ~ U({lo}, {hi}) m"),
            TestShift::Share([lo, hi]) if lo == hi => format!("a shift of {lo} times the map's median"),
            TestShift::Share([lo, hi]) => format!("a shift k ~ U({lo}, {hi}) times the map's median"),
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
    /// The options of the `auto` recovery (default: `pcmf infer`'s).
    pub auto: RecoverOptions,
    /// The recoveries to run, keys of [`methods`] (default: all; `auto`, the default
    /// recovery whose figures head the report, always runs). The others' figures are left
    /// out of the tables (NaN in the JSON's rows, null once written).
    pub methods: Vec<&'static str>,
    /// Pictures of the best, median and worst map by the default recovery's AbsRel, before,
    /// after and the truth (`gallery/` beside the report).
    pub gallery: bool,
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
            auto: RecoverOptions::default(),
            methods: METHOD_KEYS.to_vec(),
            gallery: true,
        }
    }

    /// Runs only the recoveries named (keys of [`methods`]; `auto` is added): the figures of
    /// those that run are the same, bit for bit, as in an evaluation of all of them.
    pub fn with_methods(mut self, keys: &[String]) -> Result<Self> {
        let mut chosen = vec![MAIN];
        for k in keys {
            let key = METHOD_KEYS
                .iter()
                .find(|m| **m == k.as_str())
                .ok_or_else(|| WorkflowError::Usage(format!("unknown recovery method '{k}' (known: {})", METHOD_KEYS.join(", "))))?;
            if !chosen.contains(key) {
                chosen.push(key);
            }
        }
        self.methods = METHOD_KEYS.iter().copied().filter(|k| chosen.contains(k)).collect();
        Ok(self)
    }

    /// The recoveries this evaluation runs, in table order (see [`methods`]).
    pub fn chosen_methods(&self) -> Vec<(&'static str, &'static str, RecoverOptions)> {
        methods(&self.auto).into_iter().filter(|(k, _, _)| *k == MAIN || self.methods.contains(k)).collect()
    }
}

/// The recoveries every map goes through, in table order: the keys of [`MethodResult`],
/// with their labels and options. The reference's single round comes first; the default
/// recovery (`pcmf infer` without options) is `auto`, last, with the options `auto` (the
/// defaults, or as `pcmf eval --focal-views` sets them).
pub fn methods(auto: &RecoverOptions) -> Vec<(&'static str, &'static str, RecoverOptions)> {
    vec![
        ("reference", "networks: focal, shift, focal (the reference)", RecoverOptions::reference()),
        ("converge", "networks: passes until the focal settles", RecoverOptions::with_method(FocalMethod::Net)),
        ("planes", "plane solver (no training)", RecoverOptions::with_method(FocalMethod::Planes)),
        ("both", "solver where its planes agree, else the networks", RecoverOptions::with_method(FocalMethod::Both)),
        ("auto", "auto: solver where it is sure, networks elsewhere (default)", auto.clone()),
    ]
}

/// The key of the default recovery in [`methods`].
pub const MAIN: &str = "auto";

/// The keys of [`methods`], in table order.
pub const METHOD_KEYS: [&str; 5] = ["reference", "converge", "planes", "both", MAIN];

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
    let parsed: Vec<crate::factory::SourceConfig> =
        sources.iter().map(|s| crate::factory::SourceConfig::parse_cli(s)).collect::<std::result::Result<_, _>>()?;
    let threedmatch = parsed.iter().filter(|c| matches!(c, crate::factory::SourceConfig::ThreeDMatch(_))).count();
    for mut c in parsed {
        // Several 3DMatch-layout folders (one per sensor, as ../shared/data/real/validation):
        // each keeps its folder's name, so the report has a row per sensor.
        if let crate::factory::SourceConfig::ThreeDMatch(t) = &mut c {
            if threedmatch > 1 {
                if let Some(dir) = t.path.file_name().and_then(|n| n.to_str()) {
                    t.name = format!("{}/{dir}", t.name);
                }
            }
        }
        cfg.sources.push(c.into());
    }
    if cfg.sources.is_empty() {
        return Err(WorkflowError::Usage("nothing to evaluate: give --store, --source or a --config with [[sources]]".into()));
    }
    frame_readers(&cfg, false, max_frames)
}

/// The build config with only its rendered (scene files, box rooms) or only its recorded
/// sources: the held-out frames of one kind. A source's held-out frames do not depend on
/// the others' unless `mix_frames` shares frames between them, which is refused.
pub fn sources_of_kind(cfg: &BuildConfig, rendered: bool) -> Result<BuildConfig> {
    if cfg.mix_frames > 0 {
        return Err(WorkflowError::Usage(
            "a mixed build (mix_frames > 0) shares its frames between sources: its held-out frames cannot be split by kind".into(),
        ));
    }
    let sources: Vec<_> = cfg.sources.iter().filter(|s| s.config.is_rendered() == rendered).cloned().collect();
    if sources.is_empty() {
        return Err(WorkflowError::Usage(format!("the build has no {} sources", if rendered { "rendered" } else { "recorded" })));
    }
    Ok(BuildConfig { sources, ..cfg.clone() })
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
