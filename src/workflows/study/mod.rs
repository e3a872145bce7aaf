//! `pcmf study`: augmentation-range studies. A study lists variants (changes to the build
//! config: shift and focal ranges and distributions, the share of unshifted samples, crops,
//! sensor models and render FOVs of every source, normalisation, voxel sizes; and to the
//! training config). Each variant's store is built once; both networks are trained on it
//! once per seed (several trainings at once with `jobs`); every trained pair is evaluated
//! through the user's path (`Pcm::recover`) on the study's evaluation sets, the same maps for
//! every variant. The report gives each figure's mean and 95 % interval over the seeds, the
//! paired difference against the first variant and a verdict (`report`, `intervals`).
//! Finished steps are kept, so an interrupted study picks up where it stopped.

pub mod intervals;
mod report;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::{Result, WorkflowError};
use indicatif::ProgressStyle;
use serde::Deserialize;

use crate::factory::config::BuildConfig;
use crate::factory::{build, BuildOptions};
use crate::infer::Pcm;
use crate::sample::Task;
use crate::train::checkpoint::CheckpointMeta;
use crate::train::{train, TrainConfig, TrainOptions};
use crate::util::PathError;
use crate::workflows::eval::{evaluate, frame_readers, readers_for, EvalOptions, Reader, Report, TestShift};

pub use report::{comparison_markdown, Comparison};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub name: String,
    /// Build config every variant starts from (relative to the study file).
    pub base: PathBuf,
    /// Training preset for every variant (a variant's `[variants.train]` merges over it).
    #[serde(default = "default_preset")]
    pub preset: crate::train::Preset,
    /// Epochs of each network (overrides the preset's): one number for both, or
    /// `{ shift = N, focal = M }`.
    pub epochs: Option<Epochs>,
    /// Training seeds: every variant is trained once per seed (default: the training
    /// config's own seed, one training).
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Trainings run at once, each on an equal share of the cores (default 1).
    #[serde(default = "one_job")]
    pub jobs: usize,
    #[serde(default)]
    pub eval: StudyEval,
    pub variants: Vec<Variant>,
}

fn default_preset() -> crate::train::Preset {
    crate::train::Preset::Tiny
}

fn one_job() -> usize {
    1
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(untagged)]
pub enum Epochs {
    Both(u64),
    Each { shift: u64, focal: u64 },
}

impl Epochs {
    fn of(&self, task: Task) -> u64 {
        match (*self, task) {
            (Epochs::Both(e), _) => e,
            (Epochs::Each { shift, .. }, Task::Shift) => shift,
            (Epochs::Each { focal, .. }, Task::Focal) => focal,
        }
    }
}

/// How every trained pair is scored: the recovery's initial FOV and the evaluation sets.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StudyEval {
    /// The recovery's initial vertical FOV (degrees).
    pub initial_fov: f64,
    /// Initial FOVs of a robustness sweep in each set's report (none by default: a sweep
    /// point is a whole recovery of every map).
    pub initial_fovs: Vec<f64>,
    /// The sets; none given: the base config's held-out frames with D* ~ U(-0.25, 0.8).
    pub sets: Vec<EvalSet>,
}

impl Default for StudyEval {
    fn default() -> Self {
        Self { initial_fov: 60.0, initial_fovs: Vec::new(), sets: Vec::new() }
    }
}

/// One evaluation set: maps, crops and a shift protocol, the same for every variant and seed.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSet {
    /// A plain name (the report's heading, and the folder of each run's report).
    pub name: String,
    /// `held-out` (the base config's held-out frames) and `KIND:PATH` sources as for
    /// `pcmf eval --source`, relative to where the study runs; a PATH ending in `/*` stands
    /// for every folder in it (e.g. `3dmatch:../shared/data/real/validation/*`, one row per sensor).
    #[serde(default = "held_out")]
    pub sources: Vec<String>,
    /// At most this many frames of each reader list (all when absent).
    pub max_frames: Option<usize>,
    /// Seed of the test perturbations (scales, shifts).
    #[serde(default)]
    pub seed: u64,
    /// Centre crops of every frame (1 = as it is).
    #[serde(default = "whole")]
    pub crops: Vec<f64>,
    /// Shifts D* ~ U(lo, hi) on the scale-free truth (the default: the paper's range) ...
    pub shift_range: Option<[f64; 2]>,
    /// ... or metric shifts: b ~ U(lo, hi) metres, or one fixed b (0: maps that need no correction) ...
    pub shift_m: Option<MetricShift>,
    /// ... or shifts as a share of the map's median, k ~ U(lo, hi) or one fixed k: for a
    /// disparity study (`[normalisation] map = "disparity"`) the disparity shift
    /// c = k median(1 / d) (0: maps that need no correction).
    pub shift_share: Option<MetricShift>,
}

fn held_out() -> Vec<String> {
    vec![HELD_OUT.into()]
}

fn whole() -> Vec<f64> {
    vec![1.0]
}

/// The recoveries a study's report reads (beside the constants): the default, and the
/// networks alone (passes until the focal settles), so that what a variant does to the
/// focal network shows apart from the plane solver. In `METHOD_KEYS` order.
pub const STUDY_METHODS: [&str; 2] = ["converge", crate::workflows::eval::MAIN];

/// The name of the base config's held-out frames in a set's `sources`.
pub const HELD_OUT: &str = "held-out";

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum MetricShift {
    Fixed(f64),
    Range([f64; 2]),
}

impl EvalSet {
    fn default_set() -> Self {
        Self { name: HELD_OUT.into(), sources: held_out(), max_frames: None, seed: 0, crops: whole(), shift_range: None, shift_m: None, shift_share: None }
    }

    /// The set's test shift.
    pub fn shift(&self) -> TestShift {
        let range = |m: MetricShift| match m {
            MetricShift::Fixed(b) => [b, b],
            MetricShift::Range(r) => r,
        };
        if let Some(k) = self.shift_share {
            return TestShift::Share(range(k));
        }
        match (self.shift_m, self.shift_range) {
            (Some(m), _) => TestShift::Metric(range(m)),
            // The default [shift] distribution (uniform, the paper's range) or its shape over
            // the range given.
            (None, r) => {
                let shift = BuildConfig::defaults().shift;
                TestShift::Relative(crate::sample::TaskConfig { range: r.unwrap_or(shift.range), ..shift })
            }
        }
    }

    /// Whether the set's maps need no correction (a fixed metric shift, or share, of 0).
    pub fn unshifted(&self) -> bool {
        matches!(self.shift(), TestShift::Metric([0.0, 0.0]) | TestShift::Share([0.0, 0.0]))
    }

    fn options(&self, eval: &StudyEval, out: PathBuf, progress: bool) -> EvalOptions {
        let mut o = EvalOptions::new(out, self.seed, self.shift(), progress);
        o.crops = self.crops.clone();
        o.initial_fov = eval.initial_fov;
        o.initial_fovs = eval.initial_fovs.clone();
        o.methods = STUDY_METHODS.to_vec();
        o.gallery = false;
        o
    }

    /// Whether `report` was made by this set's protocol (shift, crops, initial FOVs) and
    /// holds every recovery the study reads.
    fn made(&self, report: &Report, eval: &StudyEval) -> bool {
        let has = |key: &str| report.focal_rows.iter().any(|r| r.key == key && (report.frames == 0 || r.rel_median.is_finite()));
        STUDY_METHODS.iter().all(|&k| has(k))
            && report.shift == self.shift()
            && report.crops == self.crops
            && report.initial_fov == eval.initial_fov
            && report.sweep.iter().map(|w| w.initial_fov).eq(eval.initial_fovs.iter().copied())
    }

    /// The frames of the set: the base's held-out frames and the listed sources.
    pub fn readers(&self, base: &BuildConfig) -> Result<Vec<Reader>> {
        let mut readers = Vec::new();
        if self.sources.iter().any(|s| s == HELD_OUT) {
            readers.extend(frame_readers(base, true, self.max_frames)?);
        }
        let mut sources = Vec::new();
        for s in self.sources.iter().filter(|s| *s != HELD_OUT) {
            match s.strip_suffix("/*") {
                Some(prefix) => {
                    let (kind, dir) =
                        prefix.split_once(':').ok_or_else(|| WorkflowError::Usage(format!("eval set '{}': source '{s}' is not KIND:PATH", self.name)))?;
                    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
                        .map_err(|e| PathError::new(dir, format!("eval set '{}': cannot list ({e})", self.name)))?
                        .filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| p.is_dir())
                        .collect();
                    dirs.sort();
                    if dirs.is_empty() {
                        return Err(PathError::new(dir, format!("eval set '{}': no folders", self.name)).into());
                    }
                    sources.extend(dirs.iter().map(|d| format!("{kind}:{}", d.display())));
                }
                None => sources.push(s.clone()),
            }
        }
        if !sources.is_empty() {
            readers.extend(readers_for(None, None, &sources, self.max_frames)?);
        }
        Ok(readers)
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub name: String,
    /// Build-config keys merged over the base (tables merge).
    #[serde(default)]
    pub build: toml::Table,
    /// Keys merged over every `[[sources]]` table of the base (e.g. `crop`, `sensor`, and for
    /// scene sources `fov_deg`, `fov_distribution`, `fov_list_deg`); with `kinds = [...]`,
    /// over the sources of those kinds only.
    #[serde(default)]
    pub sources: toml::Table,
    /// Training-config keys merged over the preset, for both networks; a `shift` or `focal`
    /// table inside it (`[variants.train.focal.model]`) changes that network's config only,
    /// e.g. the focal network's voxel grids.
    #[serde(default)]
    pub train: toml::Table,
}

/// A variant's training configs, one per network.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfigs {
    pub shift: TrainConfig,
    pub focal: TrainConfig,
}

impl TrainConfigs {
    pub fn of(&self, task: Task) -> &TrainConfig {
        match task {
            Task::Shift => &self.shift,
            Task::Focal => &self.focal,
        }
    }
}

fn plain_name(name: &str) -> bool {
    !name.is_empty() && !name.contains(['/', '\\']) && name != "." && name != ".."
}

impl StudyConfig {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| PathError::new(path, format!("cannot read study ({e})")))?;
        let mut s: StudyConfig = toml::from_str(&text).map_err(|e| PathError::new(path, format!("bad study ({})", e.message().trim())))?;
        s.base = path.parent().unwrap_or(Path::new(".")).join(&s.base);
        let bad = |why: String| Err(PathError::new(path, why).into());
        if s.variants.is_empty() {
            return bad("study has no [[variants]]".into());
        }
        if s.jobs == 0 {
            return bad("jobs must be at least 1".into());
        }
        if s.eval.sets.is_empty() {
            s.eval.sets.push(EvalSet::default_set());
        }
        for (i, v) in s.variants.iter().enumerate() {
            if !plain_name(&v.name) {
                return bad(format!("variant name '{}' must be a plain folder name", v.name));
            }
            if s.variants[..i].iter().any(|w| w.name == v.name) {
                return bad(format!("two variants are named '{}'", v.name));
            }
            for k in ["sources", "split", "seed", "mix_frames"] {
                if v.build.contains_key(k) {
                    return bad(format!("variant '{}' changes '{k}': the held-out set must be the same for every variant", v.name));
                }
            }
            if v.sources.contains_key("kind") || v.sources.contains_key("path") {
                return bad(format!("variant '{}': [variants.sources] may not change a source's kind or path", v.name));
            }
            // held_out_only keeps a source's held-out frames; these would change which they are.
            for k in ["held_out_scenes", "step", "list", "max_frames", "fraction", "weight"] {
                if v.sources.contains_key(k) {
                    return bad(format!("variant '{}' changes sources.{k}: the held-out set must be the same for every variant", v.name));
                }
            }
        }
        for (i, e) in s.eval.sets.iter().enumerate() {
            if !plain_name(&e.name) || s.eval.sets[..i].iter().any(|f| f.name == e.name) {
                return bad(format!("eval set name '{}' must be a plain folder name, used once", e.name));
            }
            if [e.shift_m.is_some(), e.shift_range.is_some(), e.shift_share.is_some()].iter().filter(|&&x| x).count() > 1 {
                return bad(format!("eval set '{}' gives more than one of shift_m, shift_range and shift_share", e.name));
            }
            if e.sources.is_empty() || e.crops.is_empty() || e.crops.iter().any(|c| !(*c > 0.0 && *c <= 1.0)) {
                return bad(format!("eval set '{}' needs sources and crops in (0, 1]", e.name));
            }
        }
        let mut seen = Vec::new();
        if s.seeds.iter().any(|x| {
            let dup = seen.contains(x);
            seen.push(*x);
            dup
        }) {
            return bad("seeds are listed twice".into());
        }
        Ok(s)
    }

    /// A variant's build config and its networks' training configs (the training seed: the
    /// config's own).
    pub fn variant_configs(&self, v: &Variant) -> Result<(BuildConfig, TrainConfigs)> {
        let base_text = std::fs::read_to_string(&self.base).map_err(|e| PathError::new(&self.base, format!("cannot read base config ({e})")))?;
        let mut t: toml::Table = base_text.parse().map_err(|e: toml::de::Error| PathError::new(&self.base, format!("bad TOML ({})", e.message().trim())))?;
        crate::factory::config::merge(&mut t, v.build.clone());
        let origin = format!("{} (variant {})", self.base.display(), v.name);
        if !v.sources.is_empty() {
            let mut over = v.sources.clone();
            let kinds: Option<Vec<String>> = match over.remove("kinds") {
                Some(k) => Some(k.try_into().map_err(|_| PathError::new(&origin, format!("variant '{}': sources.kinds must be a list of kinds", v.name)))?),
                None => None,
            };
            let Some(toml::Value::Array(sources)) = t.get_mut("sources") else {
                return Err(PathError::new(&origin, format!("variant '{}' changes [variants.sources] but the base has no [[sources]]", v.name)).into());
            };
            let mut changed = 0;
            for src in sources.iter_mut().filter_map(toml::Value::as_table_mut) {
                let kind = src.get("kind").and_then(toml::Value::as_str).unwrap_or_default().to_string();
                if kinds.as_ref().is_none_or(|k| k.contains(&kind)) {
                    crate::factory::config::merge(src, over.clone());
                    changed += 1;
                }
            }
            if changed == 0 {
                return Err(PathError::new(&origin, format!("variant '{}': no source of kinds {kinds:?} in the base", v.name)).into());
            }
        }
        // Source paths in the base are relative to where the study runs (as for `pcmf build`).
        let b = BuildConfig::from_toml(&toml::to_string(&t)?, &origin)?;
        // Keys for both networks, then each network's own table over them.
        let is_task = |k: &str| k == Task::Shift.name() || k == Task::Focal.name();
        let both: toml::Table = v.train.iter().filter(|(k, _)| !is_task(k)).map(|(k, x)| (k.clone(), x.clone())).collect();
        let config = |task: Task| -> Result<TrainConfig> {
            let own = match v.train.get(task.name()) {
                None => toml::Table::new(),
                Some(toml::Value::Table(t)) => t.clone(),
                Some(_) => return Err(PathError::new(&origin, format!("variant '{}': train.{} must be a table", v.name, task.name())).into()),
            };
            // Both networks of a variant train with the study's seeds and preset.
            if own.contains_key("seed") || own.contains_key("preset") {
                return Err(
                    PathError::new(&origin, format!("variant '{}': train.{} sets seed or preset, which both networks share", v.name, task.name())).into()
                );
            }
            let mut tt: toml::Table = toml::Table::new();
            tt.insert("preset".into(), self.preset.name().into());
            crate::factory::config::merge(&mut tt, both.clone());
            crate::factory::config::merge(&mut tt, own);
            Ok(TrainConfig::from_toml(&toml::to_string(&tt)?, &format!("study {} variant {} ({} network)", self.name, v.name, task.name()))?)
        };
        let (shift, focal) = (config(Task::Shift)?, config(Task::Focal)?);
        Ok((b, TrainConfigs { shift, focal }))
    }

    /// The seeds every variant is trained with.
    pub fn seeds_or(&self, config_seed: u64) -> Vec<u64> {
        if self.seeds.is_empty() {
            vec![config_seed]
        } else {
            self.seeds.clone()
        }
    }
}

/// One trained pair's evaluation: a report per evaluation set, in the study's set order.
pub struct SeedResult {
    pub seed: u64,
    pub reports: Vec<Report>,
}

/// One variant's results over its seeds.
pub struct VariantResult {
    pub name: String,
    pub seeds: Vec<SeedResult>,
}

/// Whether `dir` holds a finished training of `task` with `config` on `store`: a run that
/// `train --resume` would continue ([`CheckpointMeta::continued_by`]), with all its epochs.
pub fn trained(dir: &Path, task: Task, config: &crate::train::TrainConfig, store: &Path) -> bool {
    // A run of another config (a changed default) or on a store rebuilt in the same folder
    // from another build config is not this training: resuming it refuses, in one line
    // naming its checkpoint.
    let (Ok(m), Ok(reader)) = (CheckpointMeta::read(&dir.join("last.json")), crate::store::StoreReader::open(store)) else { return false };
    m.metrics.epoch >= config.optim.epochs && m.continued_by(task, config, &reader.build_config())
}

/// Where one variant's training with one seed lives.
pub fn run_dir(out: &Path, variant: &str, seed: u64) -> PathBuf {
    out.join(variant).join(format!("seed-{seed}"))
}

/// One training still to run.
struct Job {
    task: Task,
    store: PathBuf,
    config: TrainConfig,
    out: PathBuf,
    label: String,
}

/// Runs the trainings, `jobs` at a time, each on cores / jobs threads; the first error wins.
fn run_trainings(queue: Vec<Job>, jobs: usize, device: tch::Device, progress: bool) -> Result<()> {
    let pb = crate::util::progress::bar(queue.len() as u64, progress);
    pb.set_style(ProgressStyle::with_template("trainings [{bar:30}] {pos}/{len} ({elapsed}, eta {eta}) {msg}").expect("template").progress_chars("=> "));
    let queue = Mutex::new(VecDeque::from(queue));
    let failed: Mutex<Option<WorkflowError>> = Mutex::new(None);
    let threads = (std::thread::available_parallelism().map_or(1, |n| n.get()) / jobs).max(1);
    let work = || {
        if jobs > 1 {
            // libtorch's intra-op threads are set per calling thread.
            tch::set_num_threads(threads as i32);
        }
        loop {
            if failed.lock().expect("lock").is_some() {
                return;
            }
            let Some(job) = queue.lock().expect("lock").pop_front() else { return };
            pb.set_message(job.label.clone());
            let r = train(&TrainOptions {
                task: job.task,
                store: job.store.clone(),
                config: job.config.clone(),
                out: job.out.clone(),
                resume: true,
                device,
                quiet: true,
            });
            match r {
                Ok(_) => pb.inc(1),
                Err(e) => {
                    failed.lock().expect("lock").get_or_insert(WorkflowError::Job { label: job.label.clone(), source: Box::new(e.into()) });
                }
            }
        }
    };
    if jobs == 1 {
        work();
    } else {
        std::thread::scope(|s| {
            for _ in 0..jobs {
                s.spawn(work);
            }
        });
    }
    pb.finish_and_clear();
    match failed.into_inner().expect("lock") {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Runs (or finishes) a study into `out`: every variant's store, its trainings (one pair
/// per seed) and their evaluations; writes the comparison (`comparison.md`, `.json`, one
/// PNG per set and figure) and returns the per-variant results.
pub fn run(study: &StudyConfig, out: &Path, device: tch::Device, progress: bool) -> Result<Vec<VariantResult>> {
    std::fs::create_dir_all(out).map_err(|e| PathError::new(out, format!("cannot create ({e})")))?;
    let base = BuildConfig::from_file(&study.base)?;
    // Stores first (each build uses every core), then the trainings, then the evaluations.
    let mut queue = Vec::new();
    let mut seeds_of = Vec::new();
    for v in &study.variants {
        let (bc, tcs) = study.variant_configs(v)?;
        let store = out.join(&v.name).join("store.zarr");
        if progress {
            eprintln!("variant {}: store {}", v.name, store.display());
        }
        // A finished store is kept as is (build resumes and skips done shards).
        let mut bo = BuildOptions::new(&store);
        bo.progress = progress;
        build(&bc, &bo)?;
        let seeds = study.seeds_or(tcs.shift.seed);
        for &seed in &seeds {
            for task in [Task::Shift, Task::Focal] {
                let mut config = tcs.of(task).clone();
                config.seed = seed;
                if let Some(e) = study.epochs {
                    config.optim.epochs = e.of(task);
                }
                let dir = run_dir(out, &v.name, seed).join(task.name());
                if !trained(&dir, task, &config, &store) {
                    queue.push(Job { task, store: store.clone(), label: format!("{} seed {seed} {}", v.name, task.name()), config, out: dir });
                }
            }
        }
        seeds_of.push(seeds);
    }
    run_trainings(queue, study.jobs, device, progress)?;
    let mut results = Vec::new();
    for (v, seeds) in study.variants.iter().zip(seeds_of) {
        let mut per_seed = Vec::new();
        for seed in seeds {
            let dir = run_dir(out, &v.name, seed);
            let pcm = Pcm::load(&dir.join("shift"), &dir.join("focal"), device)?;
            let mut reports = Vec::new();
            for set in &study.eval.sets {
                if pcm.map_kind() == crate::sample::MapKind::Disparity && matches!(set.shift(), TestShift::Metric(_)) {
                    return Err(WorkflowError::Usage(format!(
                        "eval set '{}' gives metric shifts (depth, in metres) to disparity networks: give shift_share (a share of the median disparity)",
                        set.name
                    )));
                }
                let edir = dir.join(format!("eval-{}", set.name));
                let report = match load_report(&edir.join("report.json")) {
                    // A report of the set as it is now (a changed set is evaluated again).
                    Ok(r) if set.made(&r, &study.eval) => r,
                    _ => {
                        if progress {
                            eprintln!("evaluating {} seed {seed} on {}", v.name, set.name);
                        }
                        let r = evaluate(&pcm, set.readers(&base)?, &set.options(&study.eval, edir.clone(), progress))?;
                        r.write(&edir)?;
                        r
                    }
                };
                reports.push(report);
            }
            per_seed.push(SeedResult { seed, reports });
        }
        results.push(VariantResult { name: v.name.clone(), seeds: per_seed });
    }
    report::write(study, out, &results)?;
    Ok(results)
}

fn load_report(path: &Path) -> Result<Report> {
    let text = std::fs::read_to_string(path)?;
    Ok(serde_json::from_str(&text).map_err(|e| PathError::new(path, format!("bad report ({e})")))?)
}
