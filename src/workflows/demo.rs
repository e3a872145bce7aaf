//! `pcmf demo`: the main job end to end on the built-in scenes: render and build a store,
//! train both networks, evaluate them through the user's path.

use std::path::PathBuf;

use super::Result;

use crate::factory::config::BuildConfig;
use crate::factory::{build, BuildOptions};
use crate::infer::Pcm;
use crate::sample::Task;
use crate::train::{train, TrainConfig, TrainOptions};
use crate::workflows::eval::{evaluate, frame_readers, EvalOptions, Report, TestShift};
use crate::workflows::study::trained;

/// Settings of the end-to-end demo (`pcmf demo`).
pub struct DemoOptions {
    pub config: PathBuf,
    pub out: PathBuf,
    pub shift_epochs: u64,
    pub focal_epochs: u64,
    /// The focal network's voxel resolution multiplier instead of the tiny preset's (0.5:
    /// grids of 16 / 8 / 4 voxels). 1.0, the paper's grids, brings the focal of the
    /// validation sensors closer, costs the 7-Scenes frames theirs, and takes the demo's
    /// training and evaluation past its 20 minutes (`docs/training.md`, "Finer voxel grids
    /// for the focal network").
    pub focal_resolution: Option<f64>,
    pub max_eval_frames: Option<usize>,
    pub device: tch::Device,
}

/// Render + build (the config's sources), train both networks with the tiny preset,
/// evaluate them on the store's held-out frames; every step is kept and reused on a rerun.
pub fn demo(o: &DemoOptions) -> Result<Report> {
    let t0 = std::time::Instant::now();
    let cfg = BuildConfig::from_file(&o.config)?;
    if cfg.split.held_out_fraction <= 0.0 {
        return Err(crate::util::PathError::new(&o.config, "the demo needs held-out frames ([split] held_out_fraction > 0)").into());
    }
    let store = o.out.join("store.zarr");
    eprintln!("[1/4] rendering and building {} ...", store.display());
    let mut bo = BuildOptions::new(&store);
    bo.progress = true;
    let s = build(&cfg, &bo)?;
    eprintln!("      {} frames, {:.0} s", s.frames_total, t0.elapsed().as_secs_f64());
    for (step, task, epochs) in [(2, Task::Shift, o.shift_epochs), (3, Task::Focal, o.focal_epochs)] {
        let dir = o.out.join(task.name());
        let mut tc = TrainConfig::preset(crate::train::Preset::Tiny)?;
        tc.optim.epochs = epochs;
        if let (Task::Focal, Some(r)) = (task, o.focal_resolution) {
            tc.model.resolution_multiplier = r;
        }
        let grids = tc.model.voxel_grids().filter(|&r| r > 0).map(|r| r.to_string()).collect::<Vec<_>>().join(" / ");
        eprintln!("[{step}/4] training the {} network (tiny preset, voxel grids {grids}, {epochs} epochs) into {} ...", task.name(), dir.display());
        if !trained(&dir, task, &tc, &store) {
            train(&TrainOptions { task, store: store.clone(), config: tc, out: dir.clone(), resume: true, device: o.device, quiet: false })?;
        }
        eprintln!("      done at {:.0} s", t0.elapsed().as_secs_f64());
    }
    eprintln!("[4/4] evaluating on the held-out renders ...");
    let pcm = Pcm::load(&o.out.join("shift"), &o.out.join("focal"), o.device)?;
    let readers = frame_readers(&cfg, true, o.max_eval_frames)?;
    let opts = EvalOptions::new(o.out.join("eval"), 0, TestShift::Relative(cfg.shift), true);
    let report = evaluate(&pcm, readers, &opts)?;
    report.write(&opts.out)?;
    eprintln!("      done at {:.0} s", t0.elapsed().as_secs_f64());
    Ok(report)
}
