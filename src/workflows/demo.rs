//! `pcmf demo`: the main job end to end on the built-in scenes: render and build a store,
//! train both networks, evaluate them through the user's path.

use std::path::PathBuf;

use super::Result;

use crate::factory::config::{BuildConfig, DemoConfig, TINY};
use crate::factory::{build, BuildOptions};
use crate::infer::{ModelSet, Pcm};
use crate::sample::{MapKind, Task};
use crate::train::{train, TrainConfig, TrainOptions};
use crate::workflows::eval::{evaluate, frame_readers, sources_of_kind, EvalOptions, Report, TestShift};
use crate::workflows::study::trained;

/// Settings of the end-to-end demo (`pcmf demo`).
#[derive(Clone)]
pub struct DemoOptions {
    pub config: PathBuf,
    /// The kind of maps to train for; a config made for the other kind is turned into this
    /// one's (see [`for_map`]).
    pub map: MapKind,
    pub out: PathBuf,
    pub shift_epochs: u64,
    /// Focal epochs: 11 with the tiny preset, the config's own with `focal_config`, when absent.
    pub focal_epochs: Option<u64>,
    /// A training config for the focal network instead of the tiny preset (for instance
    /// `configs/train/focal-redraw.toml`: docs/training.md, "Sixty epochs of fresh focal
    /// draws"), or `tiny`; when absent, the job's `[demo] focal_config` (see
    /// [`DemoOptions::for_job`]).
    pub focal_config: Option<PathBuf>,
    /// The focal network's voxel resolution multiplier instead of the tiny preset's (0.5:
    /// grids of 16 / 8 / 4 voxels). 1.0, the paper's grids, brings the focal of the
    /// validation sensors closer, costs the 7-Scenes frames theirs, and takes the demo's
    /// training and evaluation past its 20 minutes (`docs/training.md`, "Finer voxel grids
    /// for the focal network").
    pub focal_resolution: Option<f64>,
    /// Focal networks trained, seeds `seed`, `seed + 1`, ... of the focal config, and
    /// evaluated as one ensemble (outputs averaged): one seed's figures through the user's path
    /// are one training's luck, three of `configs/train/focal-redraw.toml` meet the focal
    /// targets on the validation sensors (docs/training.md, "The mixed demo's own store").
    /// When absent, the job's `[demo] focal_seeds`.
    pub focal_seeds: Option<u64>,
    pub max_eval_frames: Option<usize>,
    pub device: tch::Device,
}

impl DemoOptions {
    /// These options with what they leave open taken from the job's `[demo]` table: a job
    /// such as `configs/real-mix.toml` names the focal networks it was measured with, and
    /// the flags still win.
    pub fn for_job(&self, job: &DemoConfig) -> DemoOptions {
        DemoOptions {
            focal_config: Some(self.focal_config.clone().unwrap_or_else(|| job.focal_config.clone().into())),
            focal_seeds: Some(self.focal_seeds.unwrap_or(job.focal_seeds)),
            ..self.clone()
        }
    }
}

/// How long each phase of a demo took, and on what: written to `timings.json` and printed,
/// so a README can quote a run's own times. A phase reused from an earlier run (its store or
/// training already done) takes about nothing and says so.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Timings {
    /// The CPU model (`/proc/cpuinfo`), the cores this process may use and libtorch's
    /// intra-op threads.
    pub cpu: String,
    pub cores: usize,
    pub torch_threads: i32,
    /// (phase, seconds, reused).
    pub phases: Vec<(String, f64, bool)>,
    pub total_s: f64,
}

impl Timings {
    fn new() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|m| m.trim().to_string()))
            .unwrap_or_else(|| "unknown CPU".into());
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self { cpu, cores, torch_threads: tch::get_num_threads(), phases: Vec::new(), total_s: 0.0 }
    }

    /// One line per phase and the total, in minutes.
    pub fn summary(&self) -> String {
        let phases: Vec<String> =
            self.phases.iter().map(|(name, s, reused)| format!("{name} {:.1}{}", s / 60.0, if *reused { " (reused)" } else { "" })).collect();
        format!("{:.1} min on {} cores ({}, libtorch {} threads): {}", self.total_s / 60.0, self.cores, self.cpu, self.torch_threads, phases.join(", "))
    }
}

/// Render + build (the config's sources), train the shift network with the tiny preset and
/// the focal network(s) the options or the job's `[demo]` name (the tiny preset when neither
/// does), evaluate them on the store's held-out frames (rendered and recorded ones apart, when the
/// config has both); every step is kept and reused on a rerun. The phases' times go to
/// `timings.json` in the run's folder.
pub fn demo(o: &DemoOptions) -> Result<(Vec<(String, Report)>, Timings)> {
    let t0 = std::time::Instant::now();
    let mut times = Timings::new();
    let mut lap = std::time::Instant::now();
    let mut phase = |times: &mut Timings, name: String, reused: bool| {
        times.phases.push((name, lap.elapsed().as_secs_f64(), reused));
        lap = std::time::Instant::now();
    };
    let cfg = for_map(BuildConfig::from_file(&o.config)?, o.map);
    let o = &o.for_job(&cfg.demo);
    if cfg.split.held_out_fraction <= 0.0 && cfg.sources.iter().all(|s| s.select.held_out_scenes.is_none()) {
        return Err(crate::util::PathError::new(&o.config, "the demo needs held-out frames ([split] held_out_fraction > 0, or held_out_scenes)").into());
    }
    let store = o.out.join("store.zarr");
    eprintln!("[1/4] rendering and building {} ...", store.display());
    let mut bo = BuildOptions::new(&store);
    bo.progress = true;
    let s = build(&cfg, &bo)?;
    phase(&mut times, "rendering and building".into(), s.shards_written == 0);
    eprintln!("      {} frames, {:.0} s", s.frames_total, t0.elapsed().as_secs_f64());
    for (reason, n) in &s.skip_reasons {
        eprintln!("      skipped {n} x {reason}");
    }
    let (shift_tc, shift_origin) = network_config(o, Task::Shift)?;
    let (focal_tc, focal_origin) = network_config(o, Task::Focal)?;
    let focal_runs = seed_runs(&o.out, &focal_tc, o.focal_seeds.unwrap_or(1));
    let focal_dirs: Vec<PathBuf> = focal_runs.iter().map(|(dir, _)| dir.clone()).collect();
    let steps = [(2, Task::Shift, shift_origin, vec![(o.out.join(Task::Shift.name()), shift_tc)]), (3, Task::Focal, focal_origin, focal_runs)];
    for (step, task, origin, runs) in steps {
        for (dir, tc) in runs {
            let grids = tc.model.voxel_grids().filter(|&r| r > 0).map(|r| r.to_string()).collect::<Vec<_>>().join(" / ");
            eprintln!(
                "[{step}/4] training the {} network ({origin}, seed {}, voxel grids {grids}, {} epochs) into {} ...",
                task.name(),
                tc.seed,
                tc.optim.epochs,
                dir.display()
            );
            let reused = trained(&dir, task, &tc, &store);
            if !reused {
                train(&TrainOptions { task, store: store.clone(), config: tc, out: dir.clone(), resume: true, device: o.device, quiet: false })?;
            }
            phase(&mut times, format!("{} training", dir.file_name().and_then(|n| n.to_str()).unwrap_or(task.name())), reused);
            eprintln!("      done at {:.0} s", t0.elapsed().as_secs_f64());
        }
    }
    // What the evaluation below scores, named once for `pcmf infer --run` and the benches.
    let models = ModelSet { shift: vec![o.out.join(Task::Shift.name())], focal: focal_dirs };
    models.write(&o.out)?;
    let pcm = Pcm::load_ensembles(&models.shift, &models.focal, o.device)?;
    let sets = eval_sets(&cfg)?;
    let mut reports = Vec::new();
    for (name, set) in &sets {
        eprintln!("[4/4] evaluating on the held-out {} ...", name.replace('-', " "));
        let readers = frame_readers(set, true, o.max_eval_frames)?;
        let dir = if sets.len() == 1 { o.out.join("eval") } else { o.out.join("eval").join(name) };
        let opts = EvalOptions::new(dir, 0, TestShift::Relative(cfg.shift), true);
        let report = evaluate(&pcm, readers, &opts)?;
        report.write(&opts.out)?;
        phase(&mut times, format!("evaluation ({})", name.replace('-', " ")), false);
        eprintln!(
            "      done at {:.0} s; report in {}, pictures in {}",
            t0.elapsed().as_secs_f64(),
            opts.out.join("report.md").display(),
            opts.out.join("gallery").display()
        );
        reports.push((name.to_string(), report));
    }
    times.total_s = t0.elapsed().as_secs_f64();
    crate::util::atomic::write_bytes(&o.out.join("timings.json"), (serde_json::to_string_pretty(&times)? + "\n").as_bytes())?;
    Ok((reports, times))
}

/// The training config of one network and where it came from: the tiny preset with the
/// demo's epochs, or for the focal network `focal_config` (its epochs unless `focal_epochs`
/// is given); `focal_resolution` applies to either.
pub fn network_config(o: &DemoOptions, task: Task) -> Result<(TrainConfig, String)> {
    const TINY_FOCAL_EPOCHS: u64 = 11;
    let (mut tc, origin, epochs) = match (task, o.focal_config.as_ref().filter(|p| p.as_os_str() != TINY)) {
        (Task::Focal, Some(path)) => (TrainConfig::from_file(path)?, path.display().to_string(), o.focal_epochs),
        (Task::Focal, None) => (TrainConfig::preset(crate::train::Preset::Tiny)?, "tiny preset".into(), Some(o.focal_epochs.unwrap_or(TINY_FOCAL_EPOCHS))),
        (Task::Shift, _) => (TrainConfig::preset(crate::train::Preset::Tiny)?, "tiny preset".into(), Some(o.shift_epochs)),
    };
    if let Some(e) = epochs {
        tc.optim.epochs = e;
    }
    if let (Task::Focal, Some(r)) = (task, o.focal_resolution) {
        tc.model.resolution_multiplier = r;
    }
    Ok((tc, origin))
}

/// The focal trainings of an ensemble of `seeds` networks: the config's own seed into
/// `out/focal` (where a one-network demo puts it, so a rerun with more seeds keeps it), each
/// further seed k into `out/focal-seed-k`.
pub fn seed_runs(out: &std::path::Path, tc: &TrainConfig, seeds: u64) -> Vec<(PathBuf, TrainConfig)> {
    (0..seeds.max(1))
        .map(|k| {
            let mut c = tc.clone();
            c.seed = tc.seed + k;
            (if k == 0 { out.join("focal") } else { out.join(format!("focal-seed-{}", c.seed)) }, c)
        })
        .collect()
}

/// The demo's evaluation sets: the held-out renders and the held-out recorded frames apart,
/// when the config has both (a mixed build: the sets then show whether what the networks
/// learn carries to held-out real sequences), else all held-out frames as one set.
pub fn eval_sets(cfg: &BuildConfig) -> Result<Vec<(&'static str, BuildConfig)>> {
    let rendered = cfg.sources.iter().filter(|s| s.config.is_rendered()).count();
    if cfg.mix_frames > 0 || rendered == 0 || rendered == cfg.sources.len() {
        return Ok(vec![(if rendered == 0 { "frames" } else { "renders" }, cfg.clone())]);
    }
    Ok(vec![("renders", sources_of_kind(cfg, true)?), ("real-frames", sources_of_kind(cfg, false)?)])
}

/// A build config turned to maps of `map`: a depth config given for disparity networks gets
/// the disparity job's normalisation (the median, a scale-only mode) and shift range
/// (`configs/disparity.toml`), so `pcmf demo --map disparity --config C` trains C's frames
/// as disparity maps; a config already of that kind is kept as it is. A turned config's
/// `[demo]` goes back to the defaults: the networks it names were chosen for the job's own
/// kind of maps.
pub fn for_map(mut cfg: BuildConfig, map: MapKind) -> BuildConfig {
    if cfg.normalisation.map == map {
        return cfg;
    }
    let defaults = BuildConfig::defaults();
    cfg.normalisation.map = map;
    cfg.demo = defaults.demo;
    match map {
        MapKind::Disparity => {
            cfg.normalisation.mode = crate::sample::NormMode::Median;
            cfg.shift.range = DISPARITY_SHIFT_RANGE;
        }
        MapKind::Depth => {
            cfg.normalisation.mode = defaults.normalisation.mode;
            cfg.shift.range = defaults.shift.range;
        }
    }
    cfg
}

/// The disparity job's shift range (`configs/disparity.toml`, docs/disparity.md).
pub const DISPARITY_SHIFT_RANGE: [f64; 2] = [-0.25, 1.0];

#[cfg(test)]
mod tests {
    use super::*;

    fn options(focal_config: Option<&str>, focal_epochs: Option<u64>) -> DemoOptions {
        DemoOptions {
            config: "configs/real-mix.toml".into(),
            map: MapKind::Depth,
            out: "unused".into(),
            shift_epochs: 24,
            focal_epochs,
            focal_config: focal_config.map(|c| concat!(env!("CARGO_MANIFEST_DIR"), "/").to_string() + c).map(PathBuf::from),
            focal_resolution: None,
            focal_seeds: None,
            max_eval_frames: None,
            device: tch::Device::Cpu,
        }
    }

    #[test]
    fn focal_config_replaces_the_tiny_preset_for_the_focal_network_only() {
        let tiny = TrainConfig::preset(crate::train::Preset::Tiny).unwrap();
        let (f, _) = network_config(&options(None, None), Task::Focal).unwrap();
        assert_eq!((f.optim.epochs, f.data.points, f.data.augment_focal_redraw), (11, tiny.data.points, false));
        let o = options(Some("configs/train/focal-redraw.toml"), None);
        let (f, origin) = network_config(&o, Task::Focal).unwrap();
        assert_eq!((f.optim.epochs, f.data.points, f.data.augment_focal_redraw), (60, 1024, true));
        assert!(origin.ends_with("focal-redraw.toml"), "{origin}");
        let (s, _) = network_config(&o, Task::Shift).unwrap();
        assert_eq!((s.optim.epochs, s.data.points, s.data.augment_focal_redraw), (24, tiny.data.points, false));
        // --focal-epochs still wins over the file's.
        let (f, _) = network_config(&options(Some("configs/train/focal-redraw.toml"), Some(5)), Task::Focal).unwrap();
        assert_eq!((f.optim.epochs, f.data.points), (5, 1024));
    }

    #[test]
    fn focal_seeds_train_consecutive_seeds_into_their_own_folders() {
        let (f, _) = network_config(&options(Some("configs/train/focal-redraw.toml"), None), Task::Focal).unwrap();
        let runs = seed_runs(std::path::Path::new("run"), &f, 3);
        let got: Vec<(String, u64)> = runs.iter().map(|(d, c)| (d.display().to_string(), c.seed)).collect();
        assert_eq!(got, [("run/focal".to_string(), 0), ("run/focal-seed-1".into(), 1), ("run/focal-seed-2".into(), 2)]);
        // Nothing but the seed differs, so each is the training `pcmf train` gives that seed.
        let mut c = runs[2].1.clone();
        c.seed = f.seed;
        assert_eq!(c, f);
        // One network (or 0, read as 1) is the plain demo's.
        assert_eq!(seed_runs(std::path::Path::new("run"), &f, 0).len(), 1);
    }

    #[test]
    fn a_jobs_demo_table_names_its_focal_networks_and_the_flags_win() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mix = BuildConfig::from_file(&root.join("configs/real-mix.toml")).unwrap();
        let o = options(None, None).for_job(&mix.demo);
        assert_eq!((o.focal_config.as_deref(), o.focal_seeds), (Some(std::path::Path::new("configs/train/focal-redraw.toml")), Some(3)));
        let (f, origin) = network_config(&o, Task::Focal).unwrap();
        assert_eq!((f.optim.epochs, f.data.augment_focal_redraw, origin.as_str()), (60, true, "configs/train/focal-redraw.toml"));
        // Flags win over the job's table.
        let mut flagged = options(Some("configs/train/focal-normals.toml"), None);
        flagged.focal_seeds = Some(1);
        let o = flagged.for_job(&mix.demo);
        assert!(o.focal_config.unwrap().ends_with("configs/train/focal-normals.toml"));
        assert_eq!(o.focal_seeds, Some(1));
        // The default job trains one tiny focal network.
        let default = BuildConfig::from_file(&root.join("configs/default.toml")).unwrap();
        let o = options(None, None).for_job(&default.demo);
        assert_eq!((o.focal_config.as_deref(), o.focal_seeds), (Some(std::path::Path::new("tiny")), Some(1)));
        let tiny = TrainConfig::preset(crate::train::Preset::Tiny).unwrap();
        let (f, origin) = network_config(&o, Task::Focal).unwrap();
        assert_eq!((f.optim.epochs, f.data.points, origin.as_str()), (11, tiny.data.points, "tiny preset"));
        // --focal-config tiny takes the tiny preset back for a job that names another.
        let mut back = options(None, None);
        back.focal_config = Some("tiny".into());
        let (f, _) = network_config(&back.for_job(&mix.demo), Task::Focal).unwrap();
        assert_eq!(f.optim.epochs, 11);
        // Turned into disparity maps the job trains the tiny pair, as docs/disparity.md measured.
        assert_eq!(for_map(mix.clone(), MapKind::Disparity).demo, BuildConfig::defaults().demo);
        assert_eq!(for_map(mix.clone(), MapKind::Depth).demo, mix.demo);
        let e = BuildConfig::from_toml("[demo]\nfocal_seeds = 0\n", "job.toml").unwrap_err().to_string();
        assert!(e.contains("job.toml") && e.contains("demo.focal_seeds 0") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn a_missing_focal_config_is_one_line_naming_the_file() {
        let e = network_config(&options(Some("configs/train/no-such.toml"), None), Task::Focal).unwrap_err().to_string();
        assert!(e.contains("no-such.toml") && !e.contains('\n'), "{e}");
    }
}
