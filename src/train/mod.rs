//! `pcmf train`: fits one task's network (shift or focal, separately as the paper found
//! better) on a store's training split and validates on its held-out split every epoch.
//!
//! Output folder:
//! - `checkpoints/epoch-NNNN.{json,safetensors,optim.safetensors}`: the last `keep_last` epochs
//!   (with `optim.ema_decay` > 0 the weights are the moving average and the raw SGD weights
//!   are `epoch-NNNN.train.safetensors`);
//! - `best.{json,safetensors}`: the epoch with the lowest validation error;
//! - `last.json`: a copy of the newest epoch's JSON (where `--resume` continues);
//! - `metrics.jsonl` (one line per epoch) and `curves.png` (loss and validation curves).

pub mod balance;
pub mod bench;
pub mod checkpoint;
pub mod config;
mod ema;
pub mod sgd;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use tch::{nn, Device, Kind, Tensor};

use crate::model::{parameter_count, FocalOutput, Pvcnn};
use crate::sample::Task;
use crate::store::loader::{epoch_batches, make_batch, mirror_x, Augment, Batch, PointDraw, Prefetcher};
use crate::store::{StoreReader, TaskSamples};
use crate::util::plot::{LinePlot, Series};
use crate::util::PathError;
use checkpoint::{CheckpointMeta, EpochMetrics, StoreInfo};
pub use config::{Loss, Preset, Schedule, TrainConfig};
use ema::Ema;
use sgd::Sgd;

pub struct TrainOptions {
    pub task: Task,
    pub store: PathBuf,
    pub config: TrainConfig,
    pub out: PathBuf,
    pub resume: bool,
    pub device: Device,
    pub quiet: bool,
}

#[derive(Debug)]
pub struct TrainSummary {
    pub parameters: i64,
    pub metrics: Vec<EpochMetrics>,
    pub best: EpochMetrics,
    pub out: PathBuf,
}

/// The epoch tag of validation draws: the same point subsets every epoch, so validation
/// errors of different epochs compare the network, not the draw.
const VALIDATION_EPOCH: u64 = u64::MAX;

/// What can stop training, validation or loading a network. The CLI shows each as one line
/// naming the file or setting at fault.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A store, config or run folder that cannot be used: what is wrong and the file.
    #[error(transparent)]
    File(#[from] crate::util::PathError),
    /// A checkpoint that cannot be loaded; its kind tells a missing file, a bad format, an
    /// old version and another architecture apart.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// A model config that cannot be built.
    #[error(transparent)]
    Model(#[from] crate::model::pvcnn::ModelError),
    /// A `--device` that names no device.
    #[error("unknown device '{0}' (auto, cpu, cuda, cuda:N)")]
    Device(String),
    /// Settings that cannot train together, or a store too small for them; the message
    /// names the setting.
    #[error("{0}")]
    Setting(String),
    #[error("training diverged at epoch {epoch} batch {batch} (loss {loss}); lower optim.lr")]
    Diverged { epoch: u64, batch: usize, loss: f64 },
    /// The PyTorch twin of `pcmf bench-train` could not be run or gave no figures.
    #[error("{0}")]
    Twin(String),
    #[error(transparent)]
    Write(#[from] crate::util::atomic::WriteError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;

/// The device a `--device` flag names: auto (CUDA when present), cpu, cuda or cuda:N.
pub fn parse_device(s: &str) -> Result<Device> {
    Ok(match s {
        "auto" => Device::cuda_if_available(),
        "cpu" => Device::Cpu,
        "cuda" => Device::Cuda(0),
        s if s.starts_with("cuda:") => Device::Cuda(s[5..].parse().map_err(|_| TrainError::Device(s.to_string()))?),
        s => return Err(TrainError::Device(s.to_string())),
    })
}

/// A batch as tensors on a device: the network's input, xyz `[B, 3, N]` (with the voxel
/// normals when the batch has them, `[B, 6, N]`), target `[B]`, the views' tan(vfov / 2) `[B]`.
pub fn batch_tensors(b: &Batch, device: Device) -> (Tensor, Tensor, Tensor) {
    let n = b.samples.len() as i64;
    let mut xyz = Tensor::from_slice(&b.xyz).view([n, 3, b.points as i64]);
    if !b.normals.is_empty() {
        xyz = Tensor::cat(&[xyz, Tensor::from_slice(&b.normals).view([n, 3, b.points as i64])], 1);
    }
    let xyz = xyz.to_device(device);
    (xyz, Tensor::from_slice(&b.target).to_device(device), Tensor::from_slice(&b.view).to_device(device))
}

/// Predictions for samples (in eval mode), the mean over `views` views of each: view v
/// draws its own points (seeded by v) and is mirrored when v is odd. One view is what the
/// trainer validates with.
#[allow(clippy::too_many_arguments)]
pub fn predict(
    model: &Pvcnn,
    samples: &TaskSamples,
    ids: &[u64],
    points: usize,
    batch_size: usize,
    seed: u64,
    views: usize,
    device: Device,
) -> Result<Vec<f32>> {
    let _no_grad = tch::no_grad_guard();
    let views = views.max(1);
    let draw = PointDraw { points, normal_radius: model.config.voxel_normals as usize };
    let mut out = Vec::with_capacity(ids.len());
    for (i, chunk) in ids.chunks(batch_size.max(1)).enumerate() {
        let mut sum = vec![0f64; chunk.len()];
        for v in 0..views {
            let mut b = make_batch(samples, chunk, i, draw, seed, VALIDATION_EPOCH - v as u64, &Augment::NONE)?;
            if v % 2 == 1 {
                b.xyz.chunks_exact_mut(3 * points).for_each(mirror_x);
                b.normals.chunks_exact_mut(3 * points).for_each(mirror_x);
            }
            let (xyz, _, view) = batch_tensors(&b, device);
            let pred = Vec::<f32>::try_from(model.predict_t(&xyz, &view, false).to_device(Device::Cpu))?;
            sum.iter_mut().zip(pred).for_each(|(s, p)| *s += p as f64);
        }
        out.extend(sum.into_iter().map(|s| (s / views as f64) as f32));
    }
    Ok(out)
}

/// The mean training target, the held-out targets and the held-out error of always
/// predicting that mean (the baseline every ratio divides by).
fn held_out_targets(samples: &TaskSamples, train_ids: &[u64], val_ids: &[u64]) -> (f64, Vec<f32>, f64) {
    let target_mean = train_ids.iter().map(|&i| samples.target[i as usize] as f64).sum::<f64>() / train_ids.len() as f64;
    let targets: Vec<f32> = val_ids.iter().map(|&i| samples.target[i as usize]).collect();
    let baseline = mean_abs(&targets, |_| target_mean);
    (target_mean, targets, baseline)
}

/// The best constant true FOV of the training samples, as tan(vfov / 2): the median of the
/// true views' tangents a* tan(vfov_input / 2) (the constant ln tan with the least L1 in log
/// space). Focal samples only.
pub fn constant_fov(samples: &TaskSamples, train_ids: &[u64]) -> f64 {
    let mut t: Vec<f64> = train_ids.iter().map(|&i| samples.target[i as usize] as f64 * samples.view[i as usize] as f64).collect();
    t.sort_by(f64::total_cmp);
    if t.is_empty() {
        return 1.0;
    }
    t[t.len() / 2]
}

/// The held-out error of the focal ratio a constant FOV gives: c / tan(vfov_input / 2)
/// with c from [`constant_fov`] (None for the shift): the focal's constant predictor, the one
/// the user's path scores every focal network against (`docs/training.md`, "The input FOV as a
/// shortcut").
fn constant_fov_baseline(samples: &TaskSamples, train_ids: &[u64], val_ids: &[u64]) -> Option<f64> {
    if samples.task != Task::Focal {
        return None;
    }
    let c = constant_fov(samples, train_ids);
    let err: Vec<f32> = val_ids.iter().map(|&i| (c / samples.view[i as usize] as f64) as f32).collect();
    Some(mean_abs(&err, |k| samples.target[val_ids[k] as usize] as f64))
}

/// `data.balance_fov`'s loss weight of every sample (by id; training samples only), from
/// [`balance::independence_weights`] over (ln tan(vfov_input / 2), ln a*) in 8 x 8 bins, each
/// weight at most 8; None when off.
fn fov_balance(cfg: &TrainConfig, opts: &TrainOptions, samples: &TaskSamples, train_ids: &[u64]) -> Result<Option<Vec<f32>>> {
    if !cfg.data.balance_fov {
        return Ok(None);
    }
    if opts.task != Task::Focal {
        return Err(TrainError::Setting(format!("data.balance_fov applies to the focal network only (this run trains {})", opts.task.name())));
    }
    if cfg.data.augment_focal_redraw {
        return Err(TrainError::Setting("data.balance_fov weighs the stored focal draws; data.augment_focal_redraw replaces them every epoch: use one".into()));
    }
    let ln = |v: f32| (v as f64).max(1e-12).ln();
    let x: Vec<f64> = train_ids.iter().map(|&i| ln(samples.view[i as usize])).collect();
    let r: Vec<f64> = train_ids.iter().map(|&i| ln(samples.target[i as usize])).collect();
    let w = balance::independence_weights(&x, &r, 8, 8.0);
    if !opts.quiet {
        eprintln!(
            "focal loss weights (balance_fov): {:.0} effective samples of {}, largest weight {:.2}",
            balance::effective_samples(&w),
            w.len(),
            w.iter().cloned().fold(0.0, f64::max)
        );
    }
    let mut out = vec![0f32; samples.len()];
    for (&i, &v) in train_ids.iter().zip(&w) {
        out[i as usize] = v as f32;
    }
    Ok(Some(out))
}

/// The smallest and largest training target: `pcmf infer` clamps the network's output to
/// them (under contract v2 the shift targets are no longer the drawn D* range).
fn target_range(samples: &TaskSamples, train_ids: &[u64]) -> [f64; 2] {
    train_ids.iter().map(|&i| samples.target[i as usize] as f64).fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], t| [lo.min(t), hi.max(t)])
}

/// A checkpoint's error on a store's held-out samples of its task.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Validation {
    pub task: String,
    pub samples: usize,
    pub views: usize,
    pub points: usize,
    pub l1: f64,
    /// The error of always predicting the mean training target.
    pub baseline: f64,
    pub ratio: f64,
    /// Focal: the error of the best constant FOV of the training samples.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constant_fov: Option<f64>,
}

impl std::fmt::Display for Validation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} network on {} held-out samples ({} view(s) of {} points): L1 {:.4}, mean predictor {:.4}, ratio {:.4}",
            self.task, self.samples, self.views, self.points, self.l1, self.baseline, self.ratio
        )?;
        if let Some(c) = self.constant_fov {
            write!(f, "; constant FOV {c:.4}, ratio {:.4}", self.l1 / c.max(1e-12))?;
        }
        Ok(())
    }
}

/// Scores a checkpoint (a run folder or its JSON) on `store`'s held-out split, as the
/// trainer's validation does (`views` = 1, the checkpoint's points) or averaged over views.
pub fn validate(checkpoint: &Path, store: &Path, views: usize, points: Option<usize>, device: Device) -> Result<Validation> {
    let loaded = checkpoint::load(checkpoint, device)?;
    let task = loaded.meta.task;
    let (samples, train_ids, val_ids, _) = open_task(store, task)?;
    let (_, targets, baseline) = held_out_targets(&samples, &train_ids, &val_ids);
    let t = &loaded.meta.train;
    let points = points.unwrap_or(t.data.points);
    let pred = predict(&loaded.model, &samples, &val_ids, points, t.data.batch_size, t.seed, views, device)?;
    let l1 = mean_abs(&pred, |i| targets[i] as f64);
    let constant_fov = constant_fov_baseline(&samples, &train_ids, &val_ids);
    Ok(Validation { task: task.name().into(), samples: val_ids.len(), views: views.max(1), points, l1, baseline, ratio: l1 / baseline, constant_fov })
}

fn mean_abs(a: &[f32], b: impl Fn(usize) -> f64) -> f64 {
    a.iter().enumerate().map(|(i, &x)| (x as f64 - b(i)).abs()).sum::<f64>() / a.len().max(1) as f64
}

/// A task's samples, its training and held-out sample ids, and the store's build config.
pub type OpenTask = (Arc<TaskSamples>, Vec<u64>, Vec<u64>, serde_json::Value);

/// Opens a store for one task and splits it, with clear errors for the wrong kind of store.
pub fn open_task(store: &Path, task: Task) -> Result<OpenTask> {
    let reader = StoreReader::open(store)?;
    let samples = reader.task_samples(task)?;
    let (train, val) = (samples.ids(false), samples.ids(true));
    if train.is_empty() {
        return Err(PathError::new(store, format!("store has no {} training samples", task.name())).into());
    }
    if val.is_empty() {
        return Err(PathError::new(store, format!("store has no held-out {} samples (build it with [split] held_out_fraction > 0)", task.name())).into());
    }
    Ok((Arc::new(samples), train, val, reader.build_config()))
}

/// The focal distribution `augment_focal_redraw` draws from: the store's own [focal] config.
fn focal_redraw(cfg: &TrainConfig, task: Task, build_config: &serde_json::Value, store: &Path) -> Result<Option<crate::sample::TaskConfig>> {
    if !cfg.data.augment_focal_redraw {
        return Ok(None);
    }
    if task != Task::Focal {
        return Err(TrainError::Setting(format!("data.augment_focal_redraw applies to the focal network only (this run trains {})", task.name())));
    }
    if cfg.model.voxel_normals > 0 {
        // The redraw rescales x and y after the draw; the normals were made from the stored cloud.
        return Err(TrainError::Setting("data.augment_focal_redraw rescales the drawn points, model.voxel_normals are of the stored cloud: use one".into()));
    }
    let focal = build_config.get("focal").cloned().ok_or_else(|| PathError::new(store, "store config has no [focal] section"))?;
    let focal: crate::sample::TaskConfig =
        serde_json::from_value(focal).map_err(|e| PathError::new(store, format!("store's [focal] config is malformed ({e})")))?;
    Ok(Some(focal))
}

pub fn train(opts: &TrainOptions) -> Result<TrainSummary> {
    train_until(opts, u64::MAX)
}

/// [`train`], stopping once `stop_after` epochs are done (as an interrupted run would; the
/// schedule still follows the planned `optim.epochs`).
pub fn train_until(opts: &TrainOptions, stop_after: u64) -> Result<TrainSummary> {
    let cfg = &opts.config;
    let (samples, train_ids, val_ids, build_config) = open_task(&opts.store, opts.task)?;
    let (target_mean, val_targets, val_baseline) = held_out_targets(&samples, &train_ids, &val_ids);
    if cfg.optim.loss == Loss::LogL1 && (opts.task != Task::Focal || cfg.model.focal_output == FocalOutput::Ratio) {
        return Err(TrainError::Setting(format!(
            "optim.loss = \"log-l1\" needs a focal network whose output cannot be negative ([model] focal_output = \"log-ratio\" or \"true-fov\"; this run trains the {} network{})",
            opts.task.name(),
            if opts.task == Task::Focal { " with \"ratio\"" } else { "" }
        )));
    }
    let val_constant_fov = constant_fov_baseline(&samples, &train_ids, &val_ids);
    let weights = fov_balance(cfg, opts, &samples, &train_ids)?;
    let store_info = StoreInfo {
        path: opts.store.display().to_string(),
        build_config,
        train_samples: train_ids.len(),
        val_samples: val_ids.len(),
        target_mean,
        target_range: target_range(&samples, &train_ids),
        contract: crate::store::CONTRACT_VERSION,
    };

    let ckpt_dir = opts.out.join("checkpoints");
    let last_json = opts.out.join("last.json");
    if last_json.exists() && !opts.resume {
        return Err(PathError::new(&opts.out, "a training run is already here (use --resume to continue it, or another --out)").into());
    }
    std::fs::create_dir_all(&ckpt_dir).map_err(|e| PathError::new(&ckpt_dir, format!("cannot create output folder ({e})")))?;

    // The initial weights come from libtorch's one global generator: trainings running at
    // once in one process (a study's jobs) take turns here, so each gets its seed's weights.
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let (mut vs, model) = {
        let _turn = INIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        tch::manual_seed(cfg.seed as i64);
        let vs = nn::VarStore::new(opts.device);
        let model = Pvcnn::new(&vs.root(), opts.task, &cfg.model)?;
        match model.output() {
            // Start at the constant FOV, which the network is to learn to beat.
            FocalOutput::TrueFov => model.start_at(constant_fov(&samples, &train_ids).ln()),
            FocalOutput::LogRatio => model.start_at(target_mean.ln()),
            FocalOutput::Ratio => {}
        }
        (vs, model)
    };
    let parameters = parameter_count(&vs);
    let mut sgd = Sgd::new(&vs, cfg.optim.momentum, cfg.optim.weight_decay);
    let mut metrics: Vec<EpochMetrics> = Vec::new();
    let mut ema = None;

    if opts.resume && last_json.exists() {
        (metrics, ema) = resume(opts, &store_info, &mut vs, &mut sgd)?;
    }
    if !opts.quiet {
        eprintln!(
            "{} network: {} parameters; {} training / {} held-out samples; device {:?}",
            opts.task.name(),
            parameters,
            train_ids.len(),
            val_ids.len(),
            opts.device
        );
    }

    if ema.is_none() && cfg.optim.ema_decay > 0.0 {
        ema = Some(Ema::new(&vs, cfg.optim.ema_decay));
    }
    let augment = cfg.data.augment(focal_redraw(cfg, opts.task, &store_info.build_config, &opts.store)?);
    let start_epoch = metrics.last().map_or(0, |m| m.epoch);
    for epoch in start_epoch..cfg.optim.epochs.min(stop_after) {
        let t0 = Instant::now();
        let batches = epoch_batches(&train_ids, cfg.data.batch_size, cfg.seed, epoch, true, true);
        if batches.is_empty() {
            return Err(TrainError::Setting(format!("fewer training samples ({}) than one batch ({})", train_ids.len(), cfg.data.batch_size)));
        }
        let (loss_sum, seen, lr, data_wait_s) = train_epoch(opts, &model, &mut sgd, ema.as_mut(), &samples, batches, epoch, augment, weights.as_deref())?;
        let train_seconds = t0.elapsed().as_secs_f64();
        // With averaging, the raw weights are saved for --resume, and the averaged ones are
        // validated and saved as the epoch's weights.
        let raw_weights = match &mut ema {
            Some(ema) => {
                let name = format!("epoch-{:04}.train.safetensors", epoch + 1);
                checkpoint::save_weights(&vs, &ckpt_dir.join(&name))?;
                ema.swap();
                Some(name)
            }
            None => None,
        };
        let pred = predict(&model, &samples, &val_ids, cfg.data.points, cfg.data.batch_size, cfg.seed, 1, opts.device)?;
        let val_l1 = mean_abs(&pred, |i| val_targets[i] as f64);
        let m = EpochMetrics {
            epoch: epoch + 1,
            train_loss: loss_sum / seen as f64,
            val_l1,
            val_baseline,
            val_ratio: val_l1 / val_baseline.max(1e-12),
            val_constant_fov,
            lr,
            seconds: t0.elapsed().as_secs_f64(),
            samples_per_s: seen as f64 / train_seconds,
            data_wait_s,
        };
        if !opts.quiet {
            let fov = m.val_constant_fov.map(|c| format!("; constant FOV {c:.4}, ratio {:.3}", m.val_l1 / c.max(1e-12))).unwrap_or_default();
            eprintln!(
                "{} epoch {:>3}: train loss {:.4}  val L1 {:.4}  (mean predictor {:.4}, ratio {:.3}{fov})  {:.0} samples/s  {:.1} s ({:.1} s waiting for data)",
                opts.task.name(),
                m.epoch,
                m.train_loss,
                m.val_l1,
                m.val_baseline,
                m.val_ratio,
                m.samples_per_s,
                m.seconds,
                m.data_wait_s
            );
        }
        metrics.push(m.clone());
        save_epoch(opts, &vs, &sgd, &model, parameters, &store_info, &metrics, raw_weights)?;
        if let Some(ema) = &mut ema {
            ema.swap();
        }
    }
    let best = best_of(&metrics).clone();
    Ok(TrainSummary { parameters, metrics, best, out: opts.out.clone() })
}

/// Loads a run's last checkpoint into the network and optimiser for `--resume`; returns the
/// epochs done so far and the moving average, when the run keeps one.
fn resume(opts: &TrainOptions, store_info: &StoreInfo, vs: &mut nn::VarStore, sgd: &mut Sgd) -> Result<(Vec<EpochMetrics>, Option<Ema>)> {
    let (cfg, ckpt_dir, last_json) = (&opts.config, opts.out.join("checkpoints"), opts.out.join("last.json"));
    let meta = CheckpointMeta::read(&last_json)?;
    if !meta.continued_by(opts.task, cfg, &store_info.build_config) {
        return Err(PathError::new(&last_json, "cannot resume: the task, the training config or the store differ from the run's").into());
    }
    let mut ema = None;
    if cfg.optim.ema_decay > 0.0 {
        // The checkpoint's weights are the average: they seed it, then the raw SGD weights
        // go into the network.
        checkpoint::load_weights(vs, &ckpt_dir.join(&meta.weights))?;
        ema = Some(Ema::new(vs, cfg.optim.ema_decay));
    }
    checkpoint::load_weights(vs, &ckpt_dir.join(meta.training_weights.as_ref().unwrap_or(&meta.weights)))?;
    let optim = meta.optimizer.as_deref().ok_or_else(|| checkpoint::CheckpointError::NoOptimizer { path: last_json.clone() })?;
    sgd.load(&ckpt_dir.join(optim))?;
    let metrics = read_metrics(&opts.out.join("metrics.jsonl"))?.into_iter().filter(|m| m.epoch <= meta.metrics.epoch).collect();
    Ok((metrics, ema))
}

/// One epoch of SGD over `batches` (prepared ahead on the loader threads), with a progress
/// bar; returns the summed loss (times batch sizes), the samples seen, the last learning
/// rate and the seconds spent waiting for batches.
#[allow(clippy::too_many_arguments)]
fn train_epoch(
    opts: &TrainOptions,
    model: &Pvcnn,
    sgd: &mut Sgd,
    mut ema: Option<&mut Ema>,
    samples: &Arc<TaskSamples>,
    batches: Vec<Vec<u64>>,
    epoch: u64,
    augment: crate::store::loader::Augment,
    weights: Option<&[f32]>,
) -> Result<(f64, usize, f64, f64)> {
    let (cfg, t0) = (&opts.config, Instant::now());
    let n_batches = batches.len();
    let pb = progress(opts.quiet, n_batches as u64, &format!("{} epoch {}/{}", opts.task.name(), epoch + 1, cfg.optim.epochs));
    let loader = Prefetcher::start(
        samples.clone(),
        batches,
        PointDraw { points: cfg.data.points, normal_radius: cfg.model.voxel_normals as usize },
        cfg.seed,
        epoch,
        augment,
        cfg.data.loader_threads,
        cfg.data.prefetch_batches,
    );
    let (mut loss_sum, mut seen, mut lr, mut wait) = (0.0, 0usize, 0.0, 0.0);
    let mut batches = loader.enumerate();
    loop {
        let waiting = Instant::now();
        let Some((i, batch)) = batches.next() else { break };
        wait += waiting.elapsed().as_secs_f64();
        let batch = batch?;
        lr = cfg.lr_at(epoch as f64 + i as f64 / n_batches as f64);
        let (xyz, target, view) = batch_tensors(&batch, opts.device);
        let weight = weights.map(|w| Tensor::from_slice(&batch.samples.iter().map(|&i| w[i as usize]).collect::<Vec<f32>>()).to_device(opts.device));
        let loss = accumulated_step(model, sgd, &xyz, &target, &view, weight.as_ref(), cfg.optim.loss, cfg.data.accumulate, lr);
        if let Some(ema) = ema.as_deref_mut() {
            ema.update(epoch * n_batches as u64 + i as u64);
        }
        let l = loss.double_value(&[]);
        if !l.is_finite() {
            return Err(TrainError::Diverged { epoch: epoch + 1, batch: i, loss: l });
        }
        loss_sum += l * batch.samples.len() as f64;
        seen += batch.samples.len();
        pb.inc(1);
        pb.set_message(format!("loss {:.4}  {:.1} samples/s", loss_sum / seen as f64, seen as f64 / t0.elapsed().as_secs_f64()));
    }
    pb.finish_and_clear();
    Ok((loss_sum, seen, lr, wait))
}

/// One SGD step on a batch in `parts` micro-batches (fewer where the batch is too small to
/// give each at least 2 samples): each part's loss ([`Loss`]), weighted by its share of the batch, is
/// backpropagated on its own, the gradients add up to the whole batch's mean-loss gradient,
/// and one step follows. Returns the batch's mean loss (a scalar tensor).
#[allow(clippy::too_many_arguments)]
pub(crate) fn accumulated_step(
    model: &Pvcnn,
    sgd: &mut Sgd,
    xyz: &Tensor,
    target: &Tensor,
    view: &Tensor,
    weight: Option<&Tensor>,
    loss: Loss,
    parts: usize,
    lr: f64,
) -> Tensor {
    let n = xyz.size()[0];
    let parts = (parts as i64).min(n / 2).max(1);
    sgd.zero_grad();
    let mut total = Tensor::zeros([], (Kind::Float, xyz.device()));
    // Balanced sizes (7 in 3: 3, 2, 2), never a part of one.
    let sizes: Vec<i64> = (0..parts).map(|i| n / parts + i64::from(i < n % parts)).collect();
    let (targets, views) = (target.split_with_sizes(&sizes, 0), view.split_with_sizes(&sizes, 0));
    let weights = weight.map(|w| w.split_with_sizes(&sizes, 0));
    for (p, ((x, t), v)) in xyz.split_with_sizes(&sizes, 0).iter().zip(&targets).zip(&views).enumerate() {
        let share = x.size()[0] as f64 / n as f64;
        let pred = model.predict_t(x, v, true);
        let err = match loss {
            Loss::L1 => pred - t,
            Loss::LogL1 => pred.log() - t.log(),
        };
        let err = match &weights {
            Some(w) => err.abs() * &w[p],
            None => err.abs(),
        };
        let loss = err.mean(Kind::Float) * share;
        loss.backward();
        total += loss.detach();
    }
    sgd.step(lr);
    total
}

fn best_of(metrics: &[EpochMetrics]) -> &EpochMetrics {
    // The earliest of equal errors, so the choice is stable.
    metrics.iter().fold(&metrics[0], |b, m| if m.val_l1 < b.val_l1 { m } else { b })
}

#[allow(clippy::too_many_arguments)]
fn save_epoch(
    opts: &TrainOptions,
    vs: &nn::VarStore,
    sgd: &Sgd,
    model: &Pvcnn,
    parameters: i64,
    store: &StoreInfo,
    metrics: &[EpochMetrics],
    training_weights: Option<String>,
) -> Result<()> {
    let m = metrics.last().expect("an epoch just ended");
    let dir = opts.out.join("checkpoints");
    let stem = format!("epoch-{:04}", m.epoch);
    let meta = CheckpointMeta {
        format: checkpoint::FORMAT.into(),
        format_version: checkpoint::FORMAT_VERSION,
        task: opts.task,
        model: model.config.clone(),
        parameters,
        train: opts.config.clone(),
        store: store.clone(),
        metrics: m.clone(),
        weights: format!("{stem}.safetensors"),
        optimizer: Some(format!("{stem}.optim.safetensors")),
        training_weights,
    };
    checkpoint::save_weights(vs, &dir.join(&meta.weights))?;
    let optim = dir.join(meta.optimizer.as_ref().unwrap());
    crate::util::atomic::write_via(&optim, |tmp| sgd.save(tmp))?;
    checkpoint::write_json(&dir.join(format!("{stem}.json")), &meta)?;

    if best_of(metrics).epoch == m.epoch {
        let best = CheckpointMeta { weights: "best.safetensors".into(), optimizer: None, training_weights: None, ..meta.clone() };
        crate::util::atomic::write_via(&opts.out.join("best.safetensors"), |tmp| std::fs::copy(dir.join(&meta.weights), tmp).map(|_| ()))?;
        checkpoint::write_json(&opts.out.join("best.json"), &best)?;
    }
    let last = CheckpointMeta { weights: meta.weights.clone(), ..meta };
    checkpoint::write_json(&opts.out.join("last.json"), &last)?;

    // Metrics and curves are rewritten whole, so a resumed run never duplicates a line.
    let lines: String = metrics.iter().map(|m| serde_json::to_string(m).unwrap() + "\n").collect();
    crate::util::atomic::write_bytes(&opts.out.join("metrics.jsonl"), lines.as_bytes())?;
    plot_curves(&opts.out.join("curves.png"), opts.task, metrics)?;

    // Older epochs beyond keep_last go (the best is kept under best.*).
    let keep_from = m.epoch.saturating_sub(opts.config.checkpoints.keep_last.max(1) as u64);
    for e in 1..=keep_from {
        for ext in ["json", "safetensors", "optim.safetensors", "train.safetensors"] {
            let _ = std::fs::remove_file(dir.join(format!("epoch-{e:04}.{ext}")));
        }
    }
    Ok(())
}

/// The epochs of a run's `metrics.jsonl`, one JSON object per line.
pub fn read_metrics(path: &Path) -> Result<Vec<EpochMetrics>> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(Vec::new()) };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).map_err(|e| PathError::new(path, format!("bad metrics line ({e})")).into()))
        .collect()
}

pub fn plot_curves(path: &Path, task: Task, metrics: &[EpochMetrics]) -> Result<()> {
    let pts = |f: fn(&EpochMetrics) -> f64| metrics.iter().map(|m| (m.epoch as f64, f(m))).collect();
    LinePlot {
        title: &format!("{} network: L1 per epoch", task.name()),
        x_label: "epoch",
        y_label: "mean |prediction - target|",
        series: vec![
            Series::new("train loss", pts(|m| m.train_loss)),
            Series::new("validation", pts(|m| m.val_l1)),
            Series::new("mean predictor (validation)", pts(|m| m.val_baseline)),
        ],
        log_y: true,
    }
    .write_png(path)?;
    Ok(())
}

fn progress(quiet: bool, n: u64, prefix: &str) -> ProgressBar {
    let pb = crate::util::progress::bar(n, !quiet);
    pb.set_style(ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} batches, {msg} (eta {eta})").unwrap().progress_chars("=> "));
    pb.set_prefix(prefix.to_string());
    pb
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ModelConfig, Pool};
    use tch::nn;

    fn model_and_sgd(seed: i64) -> (nn::VarStore, Pvcnn, Sgd) {
        tch::manual_seed(seed);
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = ModelConfig {
            blocks: vec![[8, 1, 4], [16, 1, 0]],
            width: 1.0,
            resolution_multiplier: 1.0,
            squeeze_excitation: false,
            pool: Pool::Max,
            head: vec![8],
            normals: 0,
            voxel_normals: 0,
            focal_output: Default::default(),
        };
        let model = Pvcnn::new(&vs.root(), Task::Shift, &cfg).unwrap();
        let sgd = Sgd::new(&vs, 0.9, 1e-4);
        (vs, model, sgd)
    }

    #[test]
    fn micro_batches_of_copies_step_as_the_whole_batch() {
        // A batch made of k copies of one part: every part's batch-norm statistics are the
        // whole batch's, so the summed gradients, and the step, are the whole batch's.
        tch::manual_seed(7);
        let part = Tensor::rand([3, 3, 64], (Kind::Float, Device::Cpu)) + Tensor::from_slice(&[0f32, 0.0, 1.0]).view([1, 3, 1]);
        let target = Tensor::rand([3], (Kind::Float, Device::Cpu));
        let (xyz, t) = (Tensor::cat(&[&part, &part, &part], 0), Tensor::cat(&[&target, &target, &target], 0));
        let (vs1, m1, mut s1) = model_and_sgd(1);
        let (mut vs3, m3, mut s3) = model_and_sgd(1);
        // The same weights (other tests may draw from libtorch's generator meanwhile).
        vs3.copy(&vs1).unwrap();
        let l1 = accumulated_step(&m1, &mut s1, &xyz, &t, &t.ones_like(), None, Loss::L1, 1, 0.1).double_value(&[]);
        let l3 = accumulated_step(&m3, &mut s3, &xyz, &t, &t.ones_like(), None, Loss::L1, 3, 0.1).double_value(&[]);
        assert!((l1 - l3).abs() < 1e-6 * l1.abs().max(1.0), "loss {l1} vs {l3}");
        let (a, b) = (vs1.variables(), vs3.variables());
        for (name, w) in &a {
            if !w.requires_grad() {
                continue; // running statistics: updated once per part
            }
            let d = (w - &b[name]).abs().max().double_value(&[]);
            assert!(d < 1e-5, "{name} differs by {d}");
        }
        // Different parts give a different step than the whole batch (the statistics differ).
        let other = Tensor::cat(&[&part, &(&part * 2.0), &(&part + 0.5)], 0);
        let (vs_a, ma, mut sa) = model_and_sgd(1);
        let (mut vs_b, mb, mut sb) = model_and_sgd(1);
        vs_b.copy(&vs_a).unwrap();
        let _ = accumulated_step(&ma, &mut sa, &other, &t, &t.ones_like(), None, Loss::L1, 1, 0.1);
        let _ = accumulated_step(&mb, &mut sb, &other, &t, &t.ones_like(), None, Loss::L1, 3, 0.1);
        let moved = vs_a.variables().iter().filter(|(_, w)| w.requires_grad()).any(|(n, w)| (w - &vs_b.variables()[n]).abs().max().double_value(&[]) > 1e-6);
        assert!(moved, "parts with their own statistics should step differently");
    }

    #[test]
    fn a_batch_too_small_for_its_parts_is_split_into_fewer_never_one_sample() {
        let (_vs, m, mut s) = model_and_sgd(2);
        let xyz = Tensor::rand([5, 3, 32], (Kind::Float, Device::Cpu)) + 0.5;
        let t = Tensor::rand([5], (Kind::Float, Device::Cpu));
        // 4 parts asked of 5 samples: 2 parts (3 + 2), each fine for batch norm.
        let l = accumulated_step(&m, &mut s, &xyz, &t, &t.ones_like(), None, Loss::L1, 4, 0.1).double_value(&[]);
        assert!(l.is_finite());
    }
}
