//! Subcommands of `pcmf`, each a thin wrapper over the library.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use pcm_factory::factory::{build, BuildOptions};
use pcm_factory::factory::config::BuildConfig;
use pcm_factory::store::inspect;
use pcm_factory::sources::SourceConfig;
use pcm_factory::render::{render_frame, write_frame, Scene};
use pcm_factory::store::StoreReader;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

#[derive(Parser)]
#[command(name = "pcmf", version, about = "Training data for the point cloud module (PCM) of single-image 3D shape recovery")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build a sample store from RGB-D sources.
    Build {
        /// Build config (TOML); every key not given keeps its default.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output store folder (default: out/<config name>.zarr).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Build only part I of N (shards g with g % N == I), e.g. 0/4.
        #[arg(long, value_name = "I/N")]
        part: Option<String>,
        /// Extra source, KIND:PATH (taskonomy:DIR, kenburns:DIR, boxrooms:COUNT); repeatable.
        #[arg(long = "source", value_name = "KIND:PATH")]
        sources: Vec<String>,
        /// Fail on the first bad frame instead of skipping it.
        #[arg(long)]
        strict: bool,
        /// Rebuild finished shards that hold skipped frames (after mending the frames' files).
        #[arg(long)]
        retry_skipped: bool,
        /// List and select the frames, print the counts, build nothing.
        #[arg(long)]
        dry_run: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Render frames of a scene file to RGB-D in the 3D Ken Burns layout.
    Render {
        /// Scene file (scenes/*.toml).
        #[arg(long)]
        scene: PathBuf,
        #[arg(long, default_value_t = 10)]
        count: usize,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// First frame index (to extend an earlier render).
        #[arg(long, default_value_t = 0)]
        start: usize,
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long)]
        quiet: bool,
    },
    /// Benchmark the ray caster: rays per second on a 50,000-triangle mesh at 512x512, 60 deg.
    BenchRender {
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
    },
    /// Summarise a store: counts, targets, points per sample, bytes, config.
    Inspect {
        store: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Train the shift or the focal network on a store (needs the `train` feature).
    #[cfg(feature = "train")]
    Train {
        #[arg(long, value_parser = ["shift", "focal"], required_unless_present = "print_config")]
        task: Option<String>,
        #[arg(long, required_unless_present = "print_config")]
        store: Option<PathBuf>,
        /// Built-in preset: tiny (2 CPU cores, minutes) or paper (about 5.3 M parameters).
        #[arg(long, conflicts_with = "config")]
        preset: Option<String>,
        /// Training config (TOML) merged over its preset; configs/train/reference.toml lists every key.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Overrides optim.epochs.
        #[arg(long)]
        epochs: Option<u64>,
        #[arg(long, required_unless_present = "print_config")]
        out: Option<PathBuf>,
        /// Print the resolved training config (preset, file and --epochs merged; every key) as TOML and exit.
        #[arg(long)]
        print_config: bool,
        /// Continue the run in --out from its last checkpoint.
        #[arg(long)]
        resume: bool,
        #[command(flatten)]
        device: DeviceArg,
        /// Compute threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long)]
        quiet: bool,
    },
    /// Recover the focal length and depth shift of depth maps with trained networks; write JSON and a PLY cloud.
    #[cfg(feature = "train")]
    Infer {
        /// Depth or disparity maps (16-bit PNG, EXR, .npy), folders of them, or .txt lists.
        #[arg(long = "depth", required = true, num_args = 1..)]
        depth: Vec<PathBuf>,
        /// The maps hold inverse depth (disparity), as most monocular depth models output.
        #[arg(long)]
        disparity: bool,
        /// Multiplies the stored values (e.g. 0.001 for millimetre PNGs).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
        /// Colour image for the cloud (one input), or a folder of images named like the inputs.
        #[arg(long)]
        rgb: Option<PathBuf>,
        /// Initial vertical field of view in degrees (the reference's 60).
        #[arg(long, default_value_t = 60.0, conflicts_with = "focal")]
        fov: f64,
        /// Initial focal length in pixels instead of a FOV.
        #[arg(long)]
        focal: Option<f64>,
        #[arg(long)]
        shift_model: PathBuf,
        #[arg(long)]
        focal_model: PathBuf,
        /// One input: the PLY to write (JSON beside). Several: a folder. Default: beside each input.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        recover: RecoverArgs,
        #[command(flatten)]
        views: ViewsArg,
        #[command(flatten)]
        device: DeviceArg,
        #[arg(long)]
        quiet: bool,
    },
    /// Evaluate trained networks: shift recovery (AbsRel), focal recovery, initial-FOV robustness.
    #[cfg(feature = "train")]
    Eval {
        /// A store: its held-out frames, re-read from its recorded sources.
        #[arg(long, conflicts_with = "sources")]
        store: Option<PathBuf>,
        /// Frames of any source instead, KIND:PATH; repeatable.
        #[arg(long = "source", value_name = "KIND:PATH")]
        sources: Vec<String>,
        #[arg(long)]
        shift_model: PathBuf,
        #[arg(long)]
        focal_model: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// A build config whose sources are evaluated (every frame), e.g. a `custom` layout.
        #[arg(long, conflicts_with = "store")]
        config: Option<PathBuf>,
        #[arg(long)]
        max_frames: Option<usize>,
        /// Seed of the test perturbations.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A metric shift in metres added to the true depth, LO,HI (uniform) or one value,
        /// instead of D* drawn from the shift network's training distribution.
        #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "M")]
        shift_m: Option<Vec<f64>>,
        /// Centre crops to evaluate, as fractions of the frame (e.g. 1,0.7,0.5): narrower FOVs.
        #[arg(long, value_delimiter = ',', default_value = "1")]
        crop: Vec<f64>,
        /// Initial vertical FOV of the recovery, degrees.
        #[arg(long, default_value_t = 60.0)]
        fov: f64,
        #[command(flatten)]
        views: ViewsArg,
        #[command(flatten)]
        device: DeviceArg,
        #[arg(long)]
        quiet: bool,
    },
    /// Score a trained network on a store's held-out samples (the trainer's validation, or averaged over views).
    #[cfg(feature = "train")]
    Validate {
        /// A run folder (its best checkpoint) or a checkpoint JSON.
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        store: PathBuf,
        /// Points per view (default: the checkpoint's training setting).
        #[arg(long)]
        points: Option<usize>,
        #[command(flatten)]
        views: ViewsArg,
        #[command(flatten)]
        device: DeviceArg,
    },
    /// Augmentation-range study: build, train and evaluate each variant; compare them.
    #[cfg(feature = "train")]
    Study {
        /// Study file (configs/study-<name>.toml).
        #[arg(long)]
        config: PathBuf,
        /// Output folder (default: out/<study file name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        device: DeviceArg,
        #[arg(long)]
        quiet: bool,
    },
    /// End to end on the built-in scenes: render + build, train both networks (tiny), evaluate.
    #[cfg(feature = "train")]
    Demo {
        #[arg(long, default_value = "configs/default.toml")]
        config: PathBuf,
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        #[arg(long, default_value_t = 24)]
        shift_epochs: u64,
        #[arg(long, default_value_t = 11)]
        focal_epochs: u64,
        /// Held-out frames evaluated (all when absent).
        #[arg(long)]
        max_eval_frames: Option<usize>,
        #[command(flatten)]
        device: DeviceArg,
    },
    /// Benchmark a training step here and with the PyTorch module (tools/pvcnn.py), same run.
    #[cfg(feature = "train")]
    BenchTrain {
        /// Blocks as OUT,N,RES (RES 0 = point-only); default: the S3DIS block list.
        #[arg(long, num_args = 1.., default_values = ["64,1,32", "64,2,16", "128,1,16", "1024,1,0"])]
        blocks: Vec<String>,
        /// Width multipliers to measure (one line each).
        #[arg(long, value_delimiter = ',', default_value = "0.25")]
        width: Vec<f64>,
        #[arg(long, value_delimiter = ',', default_value = "4096")]
        points: Vec<i64>,
        #[arg(long, default_value_t = 8)]
        batch: i64,
        #[arg(long, default_value_t = 3)]
        steps: usize,
        /// Python with torch (default: the project venv).
        #[arg(long)]
        python: Option<PathBuf>,
        #[arg(long, default_value = "cpu")]
        device: String,
    },
    /// Benchmark the factory on one Taskonomy frame: decode-only and whole-path ms/frame.
    Bench {
        /// Folder with the Taskonomy frame (e.g. ../shared/data/real/taskonomy).
        #[arg(long)]
        taskonomy: PathBuf,
        /// Frames per measurement (the one frame, repeated with distinct ids).
        #[arg(long, default_value_t = 256)]
        frames: usize,
        /// Thread counts to measure.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Build config to measure (its sources are ignored; default: the defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Measurements of each figure; the best is reported (a shared machine is noisy).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
}

/// `--views` of the commands that run trained networks.
#[cfg(feature = "train")]
#[derive(clap::Args)]
struct ViewsArg {
    /// Views averaged per prediction: each draws its own points, odd ones mirrored (1: a single draw, as in training).
    #[arg(long = "views", default_value_t = 1)]
    n: usize,
}

/// How `pcmf infer` recovers the focal and shift.
#[cfg(feature = "train")]
#[derive(clap::Args)]
struct RecoverArgs {
    /// net (the networks), planes (the plane solver, no training) or both (the solver where its planes agree, the networks elsewhere).
    #[arg(long, default_value = "net")]
    focal_method: String,
    /// converge (focal and shift passes until the focal settles) or reference (focal, shift, focal).
    #[arg(long, default_value = "converge")]
    order: String,
    /// Converged when a focal pass changes the focal by less than this fraction.
    #[arg(long, default_value_t = 0.01)]
    tolerance: f64,
    /// Focal passes at most (converge).
    #[arg(long, default_value_t = 10)]
    max_passes: usize,
}

#[cfg(feature = "train")]
impl RecoverArgs {
    fn options(&self) -> Result<pcm_factory::apps::infer::RecoverOptions> {
        if !(self.tolerance > 0.0) || self.max_passes == 0 {
            bail!("--tolerance must be positive and --max-passes at least 1");
        }
        Ok(pcm_factory::apps::infer::RecoverOptions {
            focal_method: self.focal_method.parse()?,
            order: self.order.parse()?,
            tolerance: self.tolerance,
            max_passes: self.max_passes,
            planes: Default::default(),
        })
    }
}

/// `--device` of the commands that run the networks.
#[cfg(feature = "train")]
#[derive(clap::Args)]
struct DeviceArg {
    /// auto (CUDA when present), cpu, cuda, cuda:N.
    #[arg(long, default_value = "auto")]
    device: String,
}

#[cfg(feature = "train")]
impl DeviceArg {
    fn parse(&self) -> Result<tch::Device> {
        pcm_factory::train::parse_device(&self.device)
    }
}

pub fn run() -> Result<()> {
    match Cli::parse().command {
        Command::Build { config, out, threads, part, sources, strict, retry_skipped, quiet, dry_run } => {
            let mut cfg = match &config {
                Some(p) => BuildConfig::from_file(p)?,
                None => BuildConfig::defaults(),
            };
            for s in &sources {
                cfg.sources.push(SourceConfig::parse_cli(s)?.into());
            }
            let out = out.unwrap_or_else(|| {
                let stem = config.as_ref().and_then(|p| p.file_stem()).map_or("store".into(), |s| s.to_string_lossy().to_string());
                PathBuf::from("out").join(format!("{stem}.zarr"))
            });
            let mut opts = BuildOptions::new(&out);
            opts.threads = threads;
            opts.strict = strict;
            opts.retry_skipped = retry_skipped;
            opts.progress = !quiet;
            if let Some(p) = part {
                opts.part = parse_part(&p)?;
            }
            if dry_run {
                let t0 = std::time::Instant::now();
                let (srcs, listed) = pcm_factory::factory::list_sources(&cfg, !quiet)?;
                for (i, s) in srcs.iter().enumerate() {
                    let mine = listed.iter().filter(|l| l.source as usize == i);
                    let (n, held) = mine.fold((0, 0), |(n, h), l| (n + 1, h + l.held_out as usize));
                    println!("{}: {n} frames ({held} held out)", s.name());
                }
                return print_out(&format!("{} frames in {:.2} s (nothing built)", listed.len(), t0.elapsed().as_secs_f64()));
            }
            let summary = build(&cfg, &opts)?;
            println!("{summary}");
            println!("store: {}", out.display());
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::Train { task, store, preset, config, epochs, out, print_config, resume, device, threads, quiet } => {
            use pcm_factory::train::{self, TrainConfig, TrainOptions};
            pcm_factory::util::keep_freed_memory();
            let mut cfg = match (&preset, &config) {
                (_, Some(path)) => TrainConfig::from_file(path)?,
                (p, None) => TrainConfig::preset(p.as_deref().unwrap_or("tiny"))?,
            };
            if let Some(e) = epochs {
                cfg.optim.epochs = e;
            }
            if print_config {
                print!("{}", toml::to_string(&cfg)?);
                return Ok(());
            }
            let (Some(task), Some(store), Some(out)) = (task, store, out) else { unreachable!("clap requires --task, --store and --out") };
            if let Some(t) = threads {
                tch::set_num_threads(t as i32);
            }
            let task = if task == "shift" { pcm_factory::sample::Task::Shift } else { pcm_factory::sample::Task::Focal };
            let opts = TrainOptions { task, store, config: cfg, out, resume, device: device.parse()?, quiet };
            let s = train::train(&opts)?;
            let b = &s.best;
            println!(
                "best epoch {}: held-out L1 {:.4}, mean predictor {:.4}, ratio {:.3}; {} epochs, {} parameters",
                b.epoch, b.val_l1, b.val_baseline, b.val_ratio, s.metrics.len(), s.parameters
            );
            println!("checkpoint: {}", s.out.join("best.json").display());
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::Infer { depth, disparity, scale, rgb, fov, focal, shift_model, focal_model, out, recover, views, device, quiet } => {
            use pcm_factory::apps::infer::{expand_inputs, infer_paths, InferOptions, MapKind, Pcm};
            pcm_factory::util::keep_freed_memory();
            let mut pcm = Pcm::load(&shift_model, &focal_model, device.parse()?)?;
            pcm.views = views.n;
            let inputs = expand_inputs(&depth)?;
            let kind = if disparity { MapKind::Disparity } else { MapKind::Depth };
            let opts = InferOptions { kind, scale, fov_deg: fov, focal_px: focal, rgb, out, recover: recover.options()?, progress: !quiet };
            let results = infer_paths(&pcm, &inputs, &opts);
            let mut failed = 0;
            for r in &results {
                match r {
                    Ok(o) => {
                        let r = &o.recovery;
                        println!(
                            "{}: shift {:.4} (normalised; {:.4} in input units), focal {:.1} px, FOV {:.1} deg vertical / {:.1} horizontal -> {}",
                            o.input.display(), r.shift, r.shift_input_units, r.focal_px, r.fov_vertical_deg, r.fov_horizontal_deg, o.ply.display()
                        );
                        if inputs.len() == 1 {
                            print_out(&std::fs::read_to_string(&o.json)?)?;
                        }
                    }
                    Err(e) => {
                        failed += 1;
                        eprintln!("error: {e:#}");
                    }
                }
            }
            if failed > 0 {
                bail!("{failed} of {} inputs failed", results.len());
            }
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::Eval { store, sources, config, shift_model, focal_model, out, max_frames, seed, shift_m, crop, fov, views, device, quiet } => {
            use pcm_factory::apps::eval::{evaluate, frame_readers, store_build_config, EvalOptions, TestShift};
            pcm_factory::util::keep_freed_memory();
            let mut pcm = pcm_factory::apps::infer::Pcm::load(&shift_model, &focal_model, device.parse()?)?;
            pcm.views = views.n;
            let readers = match &store {
                Some(s) => frame_readers(&store_build_config(s)?, true, max_frames)?,
                None => {
                    let mut cfg = match &config {
                        Some(c) => BuildConfig::from_file(c)?,
                        None => BuildConfig::defaults(),
                    };
                    for s in &sources {
                        cfg.sources.push(SourceConfig::parse_cli(s)?.into());
                    }
                    if cfg.sources.is_empty() {
                        bail!("nothing to evaluate: give --store, --source or a --config with [[sources]]");
                    }
                    frame_readers(&cfg, false, max_frames)?
                }
            };
            // By default the test shifts come from the distribution the shift network was trained on.
            let shift = match shift_m.as_deref() {
                Some([b]) => TestShift::Metric([*b, *b]),
                Some([lo, hi]) if lo <= hi => TestShift::Metric([*lo, *hi]),
                Some(v) => bail!("--shift-m {v:?} is not LO,HI"),
                None => TestShift::Relative(pcm.shift_draws),
            };
            if crop.iter().any(|&c| !(c > 0.0 && c <= 1.0)) {
                bail!("--crop {crop:?}: each crop is a fraction in (0, 1]");
            }
            let mut opts = EvalOptions::new(out.clone(), seed, shift, !quiet);
            opts.crops = crop;
            opts.initial_fov = fov;
            let report = evaluate(&pcm, readers, &opts)?;
            report.write(&out)?;
            print_out(&report.markdown())?;
            println!("report: {}", out.join("report.md").display());
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::Validate { model, store, points, views, device } => {
            let v = pcm_factory::train::validate(&model, &store, views.n, points, device.parse()?)?;
            print_out(&format!(
                "{} network on {} held-out samples ({} view(s) of {} points): L1 {:.4}, mean predictor {:.4}, ratio {:.4}",
                v.task, v.samples, v.views, v.points, v.l1, v.baseline, v.ratio
            ))
        }
        #[cfg(feature = "train")]
        Command::Study { config, out, device, quiet } => {
            use pcm_factory::apps::study::{comparison_markdown, run, StudyConfig};
            pcm_factory::util::keep_freed_memory();
            let study = StudyConfig::from_file(&config)?;
            let out = out.unwrap_or_else(|| PathBuf::from("out").join(config.file_stem().unwrap_or_default()));
            let results = run(&study, &out, device.parse()?, !quiet)?;
            print_out(&comparison_markdown(&study, &results))?;
            println!("comparison: {} (plots beside it)", out.join("comparison.md").display());
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::Demo { config, out, shift_epochs, focal_epochs, max_eval_frames, device } => {
            use pcm_factory::apps::demo::{demo, DemoOptions};
            pcm_factory::util::keep_freed_memory();
            let t0 = std::time::Instant::now();
            let o = DemoOptions { config, out: out.clone(), shift_epochs, focal_epochs, max_eval_frames, device: device.parse()? };
            let report = demo(&o)?;
            print_out(&report.markdown())?;
            println!("total {:.1} min; report, plots and checkpoints under {}", t0.elapsed().as_secs_f64() / 60.0, out.display());
            Ok(())
        }
        #[cfg(feature = "train")]
        Command::BenchTrain { blocks, width, points, batch, steps, python, device } => {
            use pcm_factory::train::bench::{python_step_seconds, rust_step_seconds, BenchSpec};
            pcm_factory::util::keep_freed_memory();
            let blocks = blocks
                .iter()
                .map(|b| {
                    let v: Vec<i64> = b.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>().with_context(|| format!("bad block '{b}'"))?;
                    anyhow::ensure!(v.len() == 3, "bad block '{b}' (OUT,N,RES)");
                    Ok([v[0], v[1], v[2]])
                })
                .collect::<Result<Vec<_>>>()?;
            let device = pcm_factory::train::parse_device(&device)?;
            let python = python.unwrap_or_else(pcm_factory::util::venv_python);
            let threads = tch::get_num_threads() as usize;
            println!("blocks {blocks:?}, batch {batch}, {threads} threads, device {device:?}; median of {steps} SGD steps");
            for &w in &width {
                for &n in &points {
                    let spec = BenchSpec { blocks: blocks.clone(), width: w, points: n, batch, steps, warmup: 1 };
                    let (rust, params) = rust_step_seconds(&spec, device);
                    let py = if device == tch::Device::Cpu { python_step_seconds(&python, &spec, threads) } else { Err(anyhow::anyhow!("CPU only")) };
                    match py {
                        Ok((py, py_params)) => println!(
                            "width {w:<5} points {n:<6} params {params:>9}: pcmf {rust:.3} s/step, PyTorch {py:.3} s/step ({py_params} params): {:.2}x",
                            rust / py
                        ),
                        Err(e) => println!("width {w:<5} points {n:<6} params {params:>9}: pcmf {rust:.3} s/step, PyTorch: {e}"),
                    }
                }
            }
            Ok(())
        }
        Command::Inspect { store, json } => {
            let r = StoreReader::open(&store)?;
            let rep = inspect::report(&r)?;
            let text = if json { serde_json::to_string_pretty(&rep)? } else { rep.to_string() };
            print_out(&text)
        }
        Command::Render { scene, count, out, seed, start, threads, quiet } => {
            let scene = Scene::load(&scene)?;
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.unwrap_or(0)).build()?;
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(count as u64) };
            bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames {per_sec} ETA {eta}")?.progress_chars("=> "));
            let t0 = std::time::Instant::now();
            let (normals, ids) = (scene.file.render.write_normals, scene.file.render.write_ids);
            pool.install(|| {
                (start..start + count).into_par_iter().try_for_each(|i| -> Result<()> {
                    let f = render_frame(&scene, seed, i, false)?;
                    write_frame(&out, &f, normals, ids).map_err(anyhow::Error::msg)?;
                    bar.inc(1);
                    Ok(())
                })
            })?;
            bar.finish_and_clear();
            let secs = t0.elapsed().as_secs_f64();
            print_out(&format!("rendered {count} frames of {} to {} in {secs:.1} s ({:.2} frames/s)", scene.name, out.display(), count as f64 / secs))
        }
        Command::BenchRender { threads } => bench_render(&threads),
        Command::Bench { taskonomy, frames, threads, config, repeat } => {
            let cfg = match &config {
                Some(p) => BuildConfig::from_file(p)?,
                None => BuildConfig::defaults(),
            };
            let b = pcm_factory::factory::bench::FactoryBench::run(cfg, &taskonomy, frames, &threads, repeat)?;
            print!("{}", b.report(repeat));
            Ok(())
        }
    }
}

/// Prints to stdout; a closed pipe (`| head`) ends the output quietly instead of panicking.
fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    match writeln!(std::io::stdout(), "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

fn parse_part(s: &str) -> Result<(u64, u64)> {
    let (i, n) = s.split_once('/').context("--part wants I/N, e.g. 0/4")?;
    let (i, n): (u64, u64) = (i.trim().parse().context("--part I")?, n.trim().parse().context("--part N")?);
    if n == 0 || i >= n {
        bail!("--part {i}/{n}: want 0 <= I < N");
    }
    Ok((i, n))
}

fn bench_render(threads: &[usize]) -> Result<()> {
    let b = pcm_factory::render::bench::MeshBench::new(50_000);
    println!("mesh: {} triangles; 512x512 rays, 60 deg FOV, every ray hits", b.triangles());
    for &n in threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
        let base = pool.install(|| b.rays_per_second(pcm_factory::render::bench::Method::PlainLoop));
        let depth = pool.install(|| b.rays_per_second(pcm_factory::render::bench::Method::DepthTiled));
        let normal = pool.install(|| b.rays_per_second(pcm_factory::render::bench::Method::NormalTiled));
        let fast = pool.install(|| b.rays_per_second(pcm_factory::render::bench::Method::MeshBvhTiled));
        println!(
            "{n:>2} thread(s): parry plain loop (TriMesh::cast_local_ray_and_get_normal) {:5.2} M rays/s | parry depth-only tiled {:5.2} | parry with normals tiled {:5.2} | MeshBvh (obvhs CWBVH) tiled {:5.2} M rays/s ({:.2}x the plain loop)",
            base / 1e6, depth / 1e6, normal / 1e6, fast / 1e6, fast / base
        );
    }
    Ok(())
}
