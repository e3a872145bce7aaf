//! `pcmf bench-train`: seconds per SGD step (forward, L1 loss, backward, step) of a fixed
//! network on random clouds, here and with the PyTorch module (`tools/pvcnn.py bench`) in
//! the same run, so the two figures compare the glue only (the same libtorch runs both).

use std::path::Path;
use std::time::Instant;

use super::{Result, TrainError};
use tch::{nn, Device, Kind, Tensor};

use super::sgd::Sgd;
use crate::model::{parameter_count, ModelConfig, Pvcnn};
use crate::sample::Task;

pub struct BenchSpec {
    pub blocks: Vec<[i64; 3]>,
    pub width: f64,
    pub points: i64,
    pub batch: i64,
    pub steps: usize,
    pub warmup: usize,
}

/// Median seconds per step of the Rust network, and its parameter count.
pub fn rust_step_seconds(spec: &BenchSpec, device: Device) -> (f64, i64) {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let cfg = ModelConfig {
        blocks: spec.blocks.clone(),
        width: spec.width,
        resolution_multiplier: 1.0,
        squeeze_excitation: false,
        pool: crate::model::Pool::Max,
        head: vec![],
        normals: 0,
        voxel_normals: 0,
        focal_output: Default::default(),
    };
    let model = Pvcnn::new(&vs.root(), Task::Shift, &cfg).expect("valid bench model");
    let mut sgd = Sgd::new(&vs, 0.9, 1e-4);
    let (xyz, target) = random_batch(spec.batch, spec.points, device);
    let seconds = median_step_seconds(spec.warmup, spec.steps, || {
        super::accumulated_step(&model, &mut sgd, &xyz, &target, &target.ones_like(), None, super::config::Loss::L1, 1, 0.01)
    });
    (seconds, parameter_count(&vs))
}

/// A batch of random clouds in front of the camera ([b, 3, n]) and random targets ([b]).
fn random_batch(b: i64, n: i64, device: Device) -> (Tensor, Tensor) {
    let xyz = (Tensor::rand([b, 3, n], (Kind::Float, device)) * 2.0 + Tensor::from_slice(&[0f32, 0.0, 0.5]).view([1, 3, 1]).to_device(device)).detach();
    (xyz, Tensor::rand([b], (Kind::Float, device)))
}

/// The median seconds of `steps` calls of `step` (its loss read back, which waits for the
/// device) after `warmup` unmeasured ones.
fn median_step_seconds(warmup: usize, steps: usize, mut step: impl FnMut() -> Tensor) -> f64 {
    let mut times = Vec::new();
    for i in 0..warmup + steps.max(1) {
        let t0 = Instant::now();
        let _ = step().double_value(&[]);
        if i >= warmup {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// One training step of a preset as `pcmf train` takes it.
pub struct PresetStep {
    pub batch_size: usize,
    pub accumulate: usize,
    pub points: usize,
    /// Median seconds per step (forward and backward of every micro-batch, one SGD step).
    pub seconds: f64,
    /// Samples a second the step consumes: what the loader must deliver to keep up.
    pub samples_per_s: f64,
    /// Peak resident memory of the process during the steps (VmHWM, reset first), MiB; on
    /// CUDA this is host memory only.
    pub peak_rss_mib: Option<f64>,
}

/// Times `steps` training steps (after one unmeasured) of a preset's network, at its points,
/// batch and micro-batches, on random clouds, with the trainer's own step.
pub fn preset_step(preset: crate::train::Preset, device: Device, steps: usize) -> Result<PresetStep> {
    let cfg = crate::train::TrainConfig::from_toml(&format!("preset = \"{}\"", preset.name()), "preset")?;
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let model = Pvcnn::new(&vs.root(), Task::Shift, &cfg.model)?;
    let mut sgd = Sgd::new(&vs, cfg.optim.momentum, cfg.optim.weight_decay);
    let (xyz, target) = random_batch(cfg.data.batch_size as i64, cfg.data.points as i64, device);
    crate::util::reset_peak_rss();
    let seconds = median_step_seconds(1, steps, || {
        super::accumulated_step(&model, &mut sgd, &xyz, &target, &target.ones_like(), None, super::config::Loss::L1, cfg.data.accumulate, 0.01)
    });
    Ok(PresetStep {
        batch_size: cfg.data.batch_size,
        accumulate: cfg.data.accumulate,
        points: cfg.data.points,
        seconds,
        samples_per_s: cfg.data.batch_size as f64 / seconds,
        peak_rss_mib: crate::util::peak_rss_mib(),
    })
}

/// The same measurement with the PyTorch module; None when Python cannot be run.
pub fn python_step_seconds(python: &Path, spec: &BenchSpec, threads: usize) -> Result<(f64, i64)> {
    let script = crate::util::tool_script("pvcnn.py").map_err(|e| TrainError::Twin(e.to_string()))?;
    let blocks: Vec<String> = spec.blocks.iter().map(|b| format!("{},{},{}", b[0], b[1], b[2])).collect();
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg("bench")
        .arg("--blocks")
        .args(&blocks)
        .args(["--width", &spec.width.to_string(), "--points", &spec.points.to_string(), "--batch", &spec.batch.to_string()])
        .args(["--steps", &spec.steps.to_string(), "--warmup", &spec.warmup.to_string(), "--threads", &threads.to_string()])
        .output()
        .map_err(|e| TrainError::Twin(format!("cannot run ({e}): {}", python.display())))?;
    if !(out.status.success()) {
        return Err(TrainError::Twin(format!("tools/pvcnn.py bench failed: {}", String::from_utf8_lossy(&out.stderr).trim())));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| TrainError::Twin(format!("tools/pvcnn.py bench printed no JSON ({e})")))?;
    Ok((v["step_seconds"].as_f64().unwrap_or(f64::NAN), v["parameters"].as_i64().unwrap_or(0)))
}

/// `pcmf bench-train`'s table: seconds per SGD step here and with the PyTorch module (CPU
/// only; `python` runs it), for every width and point count.
pub fn report(blocks: &[[i64; 3]], widths: &[f64], points: &[i64], batch: i64, steps: usize, python: &Path, device: tch::Device) -> String {
    use std::fmt::Write as _;
    let threads = tch::get_num_threads() as usize;
    let mut out = format!("blocks {blocks:?}, batch {batch}, {threads} threads, device {device:?}; median of {steps} SGD steps\n");
    for &w in widths {
        for &n in points {
            let spec = BenchSpec { blocks: blocks.to_vec(), width: w, points: n, batch, steps, warmup: 1 };
            let (rust, params) = rust_step_seconds(&spec, device);
            let py = if device == tch::Device::Cpu { python_step_seconds(python, &spec, threads) } else { Err(TrainError::Twin("CPU only".to_string())) };
            let _ = match py {
                Ok((py, py_params)) => writeln!(
                    out,
                    "width {w:<5} points {n:<6} params {params:>9}: pcmf {rust:.3} s/step, PyTorch {py:.3} s/step ({py_params} params): {:.2}x",
                    rust / py
                ),
                Err(e) => writeln!(out, "width {w:<5} points {n:<6} params {params:>9}: pcmf {rust:.3} s/step, PyTorch: {e}"),
            };
        }
    }
    out
}
