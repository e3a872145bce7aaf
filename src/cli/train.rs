use std::path::PathBuf;

use anyhow::Result;

use super::args::{print_out, DeviceArg};
use pcm_factory::sample::Task;
use pcm_factory::train::{self, Preset, TrainConfig, TrainOptions};

/// Train the shift or the focal network on a store (needs the `train` feature).
#[derive(clap::Args)]
pub struct Args {
    #[arg(long, value_enum, required_unless_present = "print_config")]
    task: Option<super::args::TaskArg>,
    #[arg(long, required_unless_present = "print_config")]
    store: Option<PathBuf>,
    /// Built-in preset: tiny (2 CPU cores, minutes) or paper (about 5.3 M parameters).
    #[arg(long, value_enum, conflicts_with = "config")]
    preset: Option<super::args::PresetArg>,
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
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let mut cfg = match &a.config {
        Some(path) => TrainConfig::from_file(path)?,
        None => TrainConfig::preset(a.preset.map_or(Preset::Tiny, Preset::from))?,
    };
    if let Some(e) = a.epochs {
        cfg.optim.epochs = e;
    }
    if a.print_config {
        print!("{}", toml::to_string(&cfg)?);
        return Ok(());
    }
    let (Some(task), Some(store), Some(out)) = (a.task.map(Task::from), a.store, a.out) else { unreachable!("clap requires --task, --store and --out") };
    if let Some(t) = a.threads {
        tch::set_num_threads(t as i32);
    }
    let s = train::train(&TrainOptions { task, store, config: cfg, out, resume: a.resume, device: a.device.device, quiet: a.quiet })?;
    let b = &s.best;
    print_out(&format!(
        "best epoch {}: held-out L1 {:.4}, mean predictor {:.4}, ratio {:.3}; {} epochs, {} parameters\ncheckpoint: {}",
        b.epoch,
        b.val_l1,
        b.val_baseline,
        b.val_ratio,
        s.metrics.len(),
        s.parameters,
        s.out.join("best.json").display()
    ))
}
