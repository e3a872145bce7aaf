use std::path::PathBuf;

use anyhow::Result;

use super::args::{build_config, print_out};

/// Benchmark the factory on one Taskonomy frame: decode-only and whole-path ms/frame.
#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(a: Args) -> Result<()> {
    let b = pcm_factory::factory::bench::FactoryBench::run(build_config(a.config.as_deref())?, &a.taskonomy, a.frames, &a.threads, a.repeat)?;
    print_out(b.report(a.repeat).trim_end())
}

/// Benchmark the training loader on a store: samples/s it delivers with no network, for the tiny and paper presets' points and batch.
#[derive(clap::Args)]
pub struct LoaderArgs {
    #[arg(long)]
    store: PathBuf,
    #[arg(long, value_enum, default_value = "shift")]
    task: super::args::TaskArg,
    /// Loader threads to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Batches per measurement (at most one epoch).
    #[arg(long, default_value_t = 40)]
    batches: usize,
    /// Also time each preset's training step on this device (cpu, cuda, cuda:N; auto: CUDA
    /// when present) and print what it consumes beside what the loader delivers; none: skip.
    /// The paper preset's step takes about a minute on 2 CPU cores.
    #[arg(long, default_value = "auto")]
    step_device: String,
    /// Training steps timed per preset (after one unmeasured).
    #[arg(long, default_value_t = 2)]
    steps: usize,
}

pub fn run_loader(a: LoaderArgs) -> Result<()> {
    use pcm_factory::store::loader::{measure_speed, Augment, PointDraw};
    let task = pcm_factory::sample::Task::from(a.task);
    let samples = std::sync::Arc::new(pcm_factory::store::StoreReader::open(&a.store)?.task_samples(task)?);
    let ids = samples.ids(false);
    let augment = Augment { roll_deg: 15.0, mirror: true, focal_redraw: None };
    print_out(&format!("{} {} training samples; roll and mirror on", ids.len(), task.name()))?;
    // Unmeasured: the first pass pays for cold pages and allocator growth.
    measure_speed(samples.clone(), &ids, PointDraw::points(2048), 16, 1, a.batches, augment)?;
    let mut delivered = Vec::new();
    for (preset, points, batch) in [("tiny", 2048, 16), ("paper", 20_000, 40)] {
        for &t in &a.threads {
            let s = measure_speed(samples.clone(), &ids, PointDraw::points(points), batch, t, a.batches, augment)?;
            print_out(&format!("{preset:<5} {s}"))?;
            delivered.push((preset, t, s.samples_per_s));
        }
    }
    // What `[model] voxel_normals` adds to the loader's work (the normals of the drawn points
    // from each sample's whole cloud), in the same run.
    for &t in &a.threads {
        let s = measure_speed(samples.clone(), &ids, PointDraw { points: 2048, normal_radius: 3 }, 16, t, a.batches, augment)?;
        print_out(&format!("tiny  {s}"))?;
    }
    #[cfg(not(feature = "train"))]
    let _ = (&a.step_device, a.steps); // the training step needs the trainer
    #[cfg(feature = "train")]
    if a.step_device != "none" {
        use pcm_factory::train::Preset;
        let device = pcm_factory::train::parse_device(&a.step_device)?;
        for preset in [Preset::Tiny, Preset::Paper] {
            let s = pcm_factory::train::bench::preset_step(preset, device, a.steps)?;
            let rss = s.peak_rss_mib.map_or("?".into(), |m| format!("{:.1} GB", m / 1024.0));
            print_out(&format!(
                "{:<5} training step on {device:?}: batch {} in {} micro-batch(es) of {} points, {:.2} s a step, consumes {:.1} samples/s, peak RSS {rss}",
                preset.name(),
                s.batch_size,
                s.accumulate,
                s.points,
                s.seconds,
                s.samples_per_s
            ))?;
            for (_, t, d) in delivered.iter().filter(|(p, _, _)| *p == preset.name()) {
                print_out(&format!("      the loader on {t} thread(s) delivers {d:.1} samples/s: {:.1} times what the step consumes", d / s.samples_per_s))?;
            }
        }
    }
    Ok(())
}

/// Benchmark the ray caster: rays per second at 512x512, 60 deg, on a 50,000-triangle grid or a given mesh.
#[derive(clap::Args)]
pub struct RenderArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// A mesh (OBJ or PLY) to cast at instead of the built-in 50,000-triangle grid, seen whole from its front.
    #[arg(long, conflicts_with = "scene")]
    mesh: Option<PathBuf>,
    /// Whole frames of a scene file instead, in memory as a build's `scene:` source renders them (and file writing apart).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Frames per round with --scene.
    #[arg(long, default_value_t = 40)]
    frames: usize,
}

pub fn run_render(a: RenderArgs) -> Result<()> {
    if let Some(scene) = &a.scene {
        return print_out(pcm_factory::render::bench::scene_report(&a.threads, scene, a.frames)?.trim_end());
    }
    print_out(pcm_factory::render::bench::report(&a.threads, a.mesh.as_deref())?.trim_end())
}

/// Benchmark a training step here and with the PyTorch module (tools/pvcnn.py), same run.
#[cfg(feature = "train")]
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Blocks as OUT,N,RES (RES 0 = point-only); default: the S3DIS block list.
    #[arg(long, num_args = 1.., value_parser = parse_block, default_values = ["64,1,32", "64,2,16", "128,1,16", "1024,1,0"])]
    blocks: Vec<[i64; 3]>,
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
    #[arg(long, default_value = "cpu", value_parser = pcm_factory::train::parse_device)]
    device: tch::Device,
}

#[cfg(feature = "train")]
fn parse_block(b: &str) -> Result<[i64; 3], String> {
    let v: Vec<i64> = b.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>().map_err(|_| format!("bad block '{b}' (OUT,N,RES)"))?;
    <[i64; 3]>::try_from(v).map_err(|_| format!("bad block '{b}' (OUT,N,RES)"))
}

#[cfg(feature = "train")]
pub fn run_train(a: TrainArgs) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let python = a.python.unwrap_or_else(pcm_factory::util::venv_python);
    print_out(pcm_factory::train::bench::report(&a.blocks, &a.width, &a.points, a.batch, a.steps, &python, a.device).trim_end())
}
