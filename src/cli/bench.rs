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

/// Benchmark the ray caster: rays per second on a 50,000-triangle mesh at 512x512, 60 deg.
#[derive(clap::Args)]
pub struct RenderArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
}

pub fn run_render(a: RenderArgs) -> Result<()> {
    print_out(pcm_factory::render::bench::report(&a.threads)?.trim_end())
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
