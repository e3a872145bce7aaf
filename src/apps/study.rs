//! `pcmf study`: augmentation-range studies. A study lists variants (changes to the build
//! config: shift and focal ranges and distributions, normalisation, voxel sizes; and to the
//! training config: preset, points per sample, ...). For each variant it builds (or reuses)
//! the store, trains both networks and evaluates them on one fixed held-out set: the
//! held-out frames of the base config, with test perturbations from fixed ranges. Finished
//! steps are kept, so an interrupted study picks up where it stopped.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{AppError, Result};
use serde::Deserialize;

use crate::apps::eval::{evaluate, frame_readers, EvalOptions, Report, TestShift};
use crate::apps::infer::Pcm;
use crate::factory::config::BuildConfig;
use crate::factory::{build, BuildOptions};
use crate::sample::Task;
use crate::train::checkpoint::CheckpointMeta;
use crate::train::{train, TrainConfig, TrainOptions};
use crate::util::plot::{LinePlot, Series};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub name: String,
    /// Build config every variant starts from (relative to the study file).
    pub base: PathBuf,
    /// Training preset for every variant (a variant's `[variants.train]` merges over it).
    #[serde(default = "default_preset")]
    pub preset: crate::train::Preset,
    /// Epochs of each network (overrides the preset's).
    pub epochs: Option<u64>,
    #[serde(default)]
    pub eval: StudyEval,
    pub variants: Vec<Variant>,
}

fn default_preset() -> crate::train::Preset {
    crate::train::Preset::Tiny
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StudyEval {
    /// Held-out frames of the base config evaluated (all when absent).
    pub max_frames: Option<usize>,
    pub seed: u64,
    /// Test shifts D* ~ U(shift_range) on the scale-free truth, the same for every variant
    /// (default: the paper's range), or metric shifts in metres (`shift_m = [lo, hi]`).
    pub shift_range: [f64; 2],
    pub shift_m: Option<[f64; 2]>,
    /// Centre crops of the held-out frames (1 = as they are) and the initial FOV.
    pub crops: Vec<f64>,
    pub initial_fov: f64,
}

impl Default for StudyEval {
    fn default() -> Self {
        Self { max_frames: None, seed: 0, shift_range: [-0.25, 0.8], shift_m: None, crops: vec![1.0], initial_fov: 60.0 }
    }
}

impl StudyEval {
    fn options(&self, out: PathBuf, progress: bool) -> EvalOptions {
        let shift = match self.shift_m {
            Some(r) => TestShift::Metric(r),
            // The default [shift] distribution (uniform) over the study's range.
            None => TestShift::Relative(crate::sample::TaskConfig { range: self.shift_range, ..BuildConfig::defaults().shift }),
        };
        let mut o = EvalOptions::new(out, self.seed, shift, progress);
        o.crops = self.crops.clone();
        o.initial_fov = self.initial_fov;
        o
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub name: String,
    /// Build-config keys merged over the base (tables merge).
    #[serde(default)]
    pub build: toml::Table,
    /// Training-config keys merged over the preset.
    #[serde(default)]
    pub train: toml::Table,
}

impl StudyConfig {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| AppError::Run(format!("cannot read study ({e}): {}", path.display())))?;
        let mut s: StudyConfig = toml::from_str(&text).map_err(|e| AppError::Run(format!("bad study ({}): {}", e.message().trim(), path.display())))?;
        s.base = path.parent().unwrap_or(Path::new(".")).join(&s.base);
        if s.variants.is_empty() {
            return Err(AppError::Run(format!("study has no [[variants]]: {}", path.display())));
        }
        for v in &s.variants {
            if v.name.is_empty() || v.name.contains(['/', '\\']) {
                return Err(AppError::Run(format!("variant name '{}' must be a plain folder name: {}", v.name, path.display())));
            }
            for k in ["sources", "split", "seed", "mix_frames"] {
                if v.build.contains_key(k) {
                    return Err(AppError::Run(format!(
                        "variant '{}' changes '{k}': the held-out set must be the same for every variant: {}",
                        v.name,
                        path.display()
                    )));
                }
            }
        }
        Ok(s)
    }

    /// A variant's build and training configs.
    pub fn variant_configs(&self, v: &Variant) -> Result<(BuildConfig, TrainConfig)> {
        let base_text = std::fs::read_to_string(&self.base).map_err(|e| AppError::Run(format!("cannot read base config ({e}): {}", self.base.display())))?;
        let mut t: toml::Table =
            base_text.parse().map_err(|e: toml::de::Error| AppError::Run(format!("bad TOML ({}): {}", e.message().trim(), self.base.display())))?;
        crate::factory::config::merge(&mut t, v.build.clone());
        let origin = format!("{} (variant {})", self.base.display(), v.name);
        // Source paths in the base are relative to where the study runs (as for `pcmf build`).
        let b = BuildConfig::from_toml(&toml::to_string(&t)?, &origin)?;
        let mut tt: toml::Table = toml::Table::new();
        tt.insert("preset".into(), self.preset.name().into());
        crate::factory::config::merge(&mut tt, v.train.clone());
        let mut tc = TrainConfig::from_toml(&toml::to_string(&tt)?, &format!("study {} variant {}", self.name, v.name))?;
        if let Some(e) = self.epochs {
            tc.optim.epochs = e;
        }
        Ok((b, tc))
    }
}

/// One variant's evaluation, for the comparison table.
pub struct VariantResult {
    pub name: String,
    pub report: Report,
    pub shift_ratio: f64,
    pub focal_ratio: f64,
}

/// Whether a training run in `dir` has finished `epochs` epochs.
pub(crate) fn trained(dir: &Path, epochs: u64) -> bool {
    CheckpointMeta::read(&dir.join("last.json")).is_ok_and(|m| m.metrics.epoch >= epochs)
}

/// Runs (or finishes) a study into `out`; returns the per-variant results.
pub fn run(study: &StudyConfig, out: &Path, device: tch::Device, progress: bool) -> Result<Vec<VariantResult>> {
    std::fs::create_dir_all(out).map_err(|e| AppError::Run(format!("cannot create ({e}): {}", out.display())))?;
    let base = BuildConfig::from_file(&study.base)?;
    let mut results = Vec::new();
    for v in &study.variants {
        let (bc, tc) = study.variant_configs(v)?;
        let dir = out.join(&v.name);
        let store = dir.join("store.zarr");
        if progress {
            eprintln!("variant {}: store {}", v.name, store.display());
        }
        // A finished store is kept as is (build resumes and skips done shards).
        let mut bo = BuildOptions::new(&store);
        bo.progress = progress;
        build(&bc, &bo)?;
        for task in [Task::Shift, Task::Focal] {
            let tdir = dir.join(task.name());
            if !trained(&tdir, tc.optim.epochs) {
                train(&TrainOptions { task, store: store.clone(), config: tc.clone(), out: tdir, resume: true, device, quiet: !progress })?;
            }
        }
        let report_path = dir.join("eval/report.json");
        let pcm = Pcm::load(&dir.join("shift"), &dir.join("focal"), device)?;
        let report = match load_report(&report_path) {
            Ok(r) => r,
            Err(_) => {
                let readers = frame_readers(&base, true, study.eval.max_frames)?;
                let opts = study.eval.options(dir.join("eval"), progress);
                let r = evaluate(&pcm, readers, &opts)?;
                r.write(&dir.join("eval"))?;
                r
            }
        };
        let ratio = |task: &str| CheckpointMeta::read(&dir.join(task).join("best.json")).map(|m| m.metrics.val_ratio).unwrap_or(f64::NAN);
        results.push(VariantResult { name: v.name.clone(), report, shift_ratio: ratio("shift"), focal_ratio: ratio("focal") });
    }
    write_comparison(study, out, &results)?;
    Ok(results)
}

fn load_report(path: &Path) -> Result<Report> {
    let text = std::fs::read_to_string(path)?;
    serde_json::from_str(&text).map_err(|e| AppError::Run(format!("bad report ({e}): {}", path.display())))
}

/// The comparison table (markdown) and plots.
pub fn comparison_markdown(study: &StudyConfig, results: &[VariantResult]) -> String {
    let mut s = String::new();
    let frames = results.first().map_or(0, |r| r.report.frames);
    let shift = results.first().map(|r| r.report.shift_rows[0].clone());
    let _ = writeln!(s, "## Study {}: {} held-out maps through the user's path (pcmf eval)\n", study.name, frames);
    let _ = writeln!(s, "| variant | AbsRel input | AbsRel network (cut) | AbsRel constant shift (cut) | focal error mean / median | FOV error mean / median (deg) | val ratio shift / focal |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for r in results {
        let (o, f) = (r.report.overall(), r.report.focal_row(crate::apps::eval::MAIN));
        let _ = writeln!(
            s,
            "| {} | {:.2} % | {:.2} % ({:.0} %) | {:.2} % ({:.0} %) | {:.2} % / {:.2} % | {:.2} / {:.2} | {:.3} / {:.3} |",
            r.name,
            100.0 * o.absrel_input,
            100.0 * o.absrel_corrected,
            100.0 * o.cut(),
            100.0 * o.absrel_constant,
            100.0 * o.cut_constant(),
            100.0 * f.rel_mean,
            100.0 * f.rel_median,
            f.fov_mean,
            f.fov_median,
            r.shift_ratio,
            r.focal_ratio
        );
    }
    if let (Some(first), Some(_)) = (results.first(), shift) {
        let (g, c) = (first.report.focal_row("guess"), first.report.focal_row("constant"));
        let _ = writeln!(
            s,
            "\nConstant predictors on the same maps: {}: FOV error mean {:.2}, median {:.2} deg; {}: {:.2} / {:.2} deg.",
            g.label, g.fov_mean, g.fov_median, c.label, c.fov_mean, c.fov_median
        );
    }
    s
}

fn write_comparison(study: &StudyConfig, out: &Path, results: &[VariantResult]) -> Result<()> {
    crate::store::write_atomic(&out.join("comparison.md"), comparison_markdown(study, results).as_bytes())?;
    let centre = |label: &str| {
        let v: Vec<f64> = label.split(" .. ").filter_map(|x| x.parse().ok()).collect();
        if v.len() == 2 {
            0.5 * (v[0] + v[1])
        } else {
            f64::NAN
        }
    };
    // One curve per variant on each plot: (file, title, x label, y label, the variant's points).
    type Curve = fn(&VariantResult, &dyn Fn(&str) -> f64) -> Vec<(f64, f64)>;
    let plots: [(&str, &str, &str, &str, Curve); 2] = [
        ("shift-absrel.png", "AbsRel with the recovered shift, by true shift", "true shift", "AbsRel (%)", |r, c| {
            r.report.shift_rows.iter().skip(1).filter(|b| b.n > 0).map(|b| (c(&b.label), 100.0 * b.absrel_corrected)).collect()
        }),
        ("focal-initial-fov.png", "FOV error from a fixed initial FOV", "initial vertical FOV (degrees)", "median |FOV error| (degrees)", |r, _| {
            r.report.sweep.iter().map(|w| (w.initial_fov, w.row(crate::apps::eval::MAIN).fov_median)).collect()
        }),
    ];
    for (file, title, x_label, y_label, curve) in plots {
        LinePlot {
            title: &format!("study {}: {title}", study.name),
            x_label,
            y_label,
            series: results.iter().map(|r| Series::new(&r.name, curve(r, &centre))).collect(),
            log_y: false,
        }
        .write_png(&out.join(file))?;
    }
    Ok(())
}
